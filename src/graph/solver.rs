//! The Levenberg–Marquardt solver on the sparse normal equations (faer's
//! sparse Cholesky, or nalgebra's dense one for small systems), and marginal
//! covariances of chosen variables without inverting the whole information
//! matrix.

use super::{FactorGraph, Key, Value, Values};
use crate::{Error, Result};
use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, SymbolicSparseColMat, Triplet};
use faer::Side;
use nalgebra::{DMatrix, DVector};
use std::collections::{BTreeMap, HashMap};

/// Options of the Levenberg–Marquardt solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverOptions {
    pub max_iterations: usize,
    /// Stop when the relative decrease of the error is below this.
    pub relative_tolerance: f64,
    /// Initial damping λ (relative to diag(H)).
    pub initial_lambda: f64,
    /// Systems of at most this many unknowns are assembled and factorised
    /// densely (nalgebra's Cholesky), larger ones sparsely (faer's sparse
    /// Cholesky with its fill-reducing ordering): below a few hundred
    /// unknowns the dense path is faster.
    pub dense_limit: usize,
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            relative_tolerance: 1e-12,
            initial_lambda: 1e-9,
            dense_limit: 200,
        }
    }
}

/// What a solve did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveReport {
    pub iterations: usize,
    pub initial_error: f64,
    pub final_error: f64,
    /// Whether the last factorisation reused a symbolic factorisation.
    pub reused_symbolic: bool,
    /// Whether the minimum was reached: a step changed the error by less
    /// than the relative tolerance. `false` when the iterations ran out, or
    /// the damping passed 1e8 while the model still promised a decrease:
    /// the estimate is the best found, not a minimum.
    pub converged: bool,
}

/// Column layout of the variables.
struct Ordering {
    offsets: HashMap<Key, usize>,
    keys: Vec<(Key, usize, usize)>,
    dim: usize,
}

impl Ordering {
    fn new(values: &Values) -> Self {
        let mut offsets = HashMap::new();
        let mut keys = Vec::new();
        let mut dim = 0;
        for (k, v) in &values.entries {
            offsets.insert(*k, dim);
            keys.push((*k, dim, v.dim()));
            dim += v.dim();
        }
        Self { offsets, keys, dim }
    }
}

/// The information matrix H = JᵀJ: dense, or its lower triangle by blocks.
enum Information {
    Dense(DMatrix<f64>),
    /// (column offset, row offset) → block, row offset ≥ column offset.
    Sparse(BTreeMap<(usize, usize), DMatrix<f64>>),
}

impl Information {
    /// Adds `block` at rows `oa`, columns `ob` (the sparse form keeps the
    /// lower triangle only).
    fn add(&mut self, oa: usize, ob: usize, block: nalgebra::DMatrixView<'_, f64>) {
        match self {
            Information::Dense(h) => {
                let mut view = h.view_mut((oa, ob), (block.nrows(), block.ncols()));
                view += block;
            }
            Information::Sparse(blocks) if oa >= ob => {
                blocks
                    .entry((ob, oa))
                    .and_modify(|m| *m += block)
                    .or_insert_with(|| block.into_owned());
            }
            Information::Sparse(_) => {}
        }
    }

    /// Adds J_aᵀ J_b at rows `oa`, columns `ob`, in place where dense.
    fn add_product(&mut self, oa: usize, ob: usize, ja: &DMatrix<f64>, jb: &DMatrix<f64>) {
        match self {
            Information::Dense(h) => h
                .view_mut((oa, ob), (ja.ncols(), jb.ncols()))
                .gemm_tr(1.0, ja, jb, 1.0),
            Information::Sparse(_) if oa >= ob => {
                let block = ja.tr_mul(jb);
                self.add(oa, ob, block.as_view());
            }
            Information::Sparse(_) => {}
        }
    }

    fn diagonal(&self, i: usize, ordering: &Ordering) -> f64 {
        match self {
            Information::Dense(h) => h[(i, i)],
            Information::Sparse(blocks) => ordering
                .keys
                .iter()
                .find(|(_, o, d)| (*o..o + d).contains(&i))
                .and_then(|(_, o, _)| blocks.get(&(*o, *o)).map(|b| b[(i - o, i - o)]))
                .unwrap_or(0.0),
        }
    }
}

/// The normal equations H δ = −g at a linearisation point.
struct Normal {
    h: Information,
    g: DVector<f64>,
    error: f64,
}

/// A factorisation of H + λ·diag(H).
enum Factorisation {
    Dense(nalgebra::Cholesky<f64, nalgebra::Dyn>),
    Sparse(faer::sparse::linalg::solvers::Llt<usize, f64>),
}

impl Factorisation {
    /// Solves in place for the columns of `rhs`.
    fn solve(&self, rhs: &mut DMatrix<f64>) {
        match self {
            Factorisation::Dense(c) => c.solve_mut(rhs),
            Factorisation::Sparse(llt) => {
                let mut m = faer::Mat::<f64>::from_fn(rhs.nrows(), rhs.ncols(), |i, j| rhs[(i, j)]);
                llt.solve_in_place(m.as_mut());
                for j in 0..rhs.ncols() {
                    for i in 0..rhs.nrows() {
                        rhs[(i, j)] = m[(i, j)];
                    }
                }
            }
        }
    }
}

type SymbolicCache = (
    SymbolicSparseColMat<usize>,
    faer::sparse::linalg::solvers::SymbolicLlt<usize>,
);

/// Levenberg–Marquardt on the normal equations, warm-started from the
/// values it is given. For sparse systems the symbolic Cholesky
/// factorisation is kept and reused while the sparsity pattern does not
/// change (between iterations, for the marginals, and between steps that
/// add no structure).
#[derive(Default)]
pub struct Solver {
    pub options: SolverOptions,
    symbolic: Option<SymbolicCache>,
}

impl Solver {
    pub fn new(options: SolverOptions) -> Self {
        Self {
            options,
            symbolic: None,
        }
    }

    fn normal(&self, graph: &FactorGraph, values: &Values, ordering: &Ordering) -> Result<Normal> {
        self.assemble(
            graph,
            values,
            ordering,
            ordering.dim <= self.options.dense_limit,
        )
    }

    fn assemble(
        &self,
        graph: &FactorGraph,
        values: &Values,
        ordering: &Ordering,
        dense: bool,
    ) -> Result<Normal> {
        let n = ordering.dim;
        let mut h = if dense {
            Information::Dense(DMatrix::zeros(n, n))
        } else {
            Information::Sparse(BTreeMap::new())
        };
        let mut g = DVector::zeros(n);
        let mut error = 0.0;
        for factor in &graph.factors {
            let keys = factor.keys();
            let offsets: Vec<usize> = keys
                .iter()
                .map(|k| {
                    ordering.offsets.get(k).copied().ok_or_else(|| {
                        Error::invalid(
                            "factor graph",
                            format!("a factor refers to {k}, which has no value"),
                        )
                    })
                })
                .collect::<Result<_>>()?;
            if let Some(hessian) = factor.hessian(values) {
                let hessian = hessian?;
                error += hessian.error;
                let dims: Vec<usize> = keys
                    .iter()
                    .map(|k| values.get(*k).map(Value::dim))
                    .collect::<Result<_>>()?;
                let starts: Vec<usize> = dims
                    .iter()
                    .scan(0, |s, d| {
                        let o = *s;
                        *s += d;
                        Some(o)
                    })
                    .collect();
                for (&oa, (&sa, &da)) in offsets.iter().zip(starts.iter().zip(&dims)) {
                    let mut ga = g.rows_mut(oa, da);
                    ga += hessian.gradient.rows(sa, da);
                    for (&ob, (&sb, &db)) in offsets.iter().zip(starts.iter().zip(&dims)) {
                        h.add(oa, ob, hessian.information.view((sa, sb), (da, db)));
                    }
                }
                continue;
            }
            let lin = factor.linearize(values)?;
            if lin.residual.iter().any(|v| !v.is_finite()) {
                return Err(Error::numerical(
                    "factor graph",
                    "a factor's residual is not finite",
                ));
            }
            error += 0.5 * lin.residual.norm_squared();
            for (&oa, ja) in offsets.iter().zip(&lin.jacobians) {
                g.rows_mut(oa, ja.ncols())
                    .gemv_tr(1.0, ja, &lin.residual, 1.0);
                for (&ob, jb) in offsets.iter().zip(&lin.jacobians) {
                    h.add_product(oa, ob, ja, jb);
                }
            }
        }
        Ok(Normal { h, g, error })
    }

    /// Factorises H + λ·diag(H).
    fn factorise(
        &mut self,
        normal: &Normal,
        lambda: f64,
        ordering: &Ordering,
        reused: &mut bool,
    ) -> Result<Factorisation> {
        let n = ordering.dim;
        match &normal.h {
            Information::Dense(h) => {
                let mut damped = h.clone();
                for i in 0..n {
                    damped[(i, i)] *= 1.0 + lambda;
                }
                *reused = false;
                nalgebra::Cholesky::new(damped)
                    .map(Factorisation::Dense)
                    .ok_or_else(|| singular(normal, ordering))
            }
            Information::Sparse(blocks) => {
                // Blocks keyed (column offset, row offset): emit the lower triangle.
                let mut triplets = Vec::new();
                for (&(oc, or), block) in blocks {
                    for c in 0..block.ncols() {
                        for r in 0..block.nrows() {
                            let (row, col) = (or + r, oc + c);
                            if row < col {
                                continue;
                            }
                            let v = if row == col {
                                block[(r, c)] * (1.0 + lambda)
                            } else {
                                block[(r, c)]
                            };
                            triplets.push(Triplet::new(row, col, v));
                        }
                    }
                }
                let h = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets)
                    .map_err(|e| {
                        Error::invalid("factor graph", format!("cannot assemble H: {e:?}"))
                    })?;
                let symbolic = match &self.symbolic {
                    Some((pattern, sym)) if pattern_equal(pattern, h.symbolic()) => {
                        *reused = true;
                        sym.clone()
                    }
                    _ => {
                        let sym = faer::sparse::linalg::solvers::SymbolicLlt::try_new(
                            h.symbolic(),
                            Side::Lower,
                        )
                        .map_err(|e| {
                            Error::numerical(
                                "factor graph",
                                format!("symbolic Cholesky failed: {e:?}"),
                            )
                        })?;
                        let pattern = h
                            .symbolic()
                            .to_owned()
                            .map_err(|e| Error::invalid("factor graph", format!("{e:?}")))?;
                        self.symbolic = Some((pattern, sym.clone()));
                        *reused = false;
                        sym
                    }
                };
                faer::sparse::linalg::solvers::Llt::try_new_with_symbolic(
                    symbolic,
                    h.as_ref(),
                    Side::Lower,
                )
                .map(Factorisation::Sparse)
                .map_err(|_| singular(normal, ordering))
            }
        }
    }

    /// Minimises ½ Σ ‖r‖² over `values` (updated in place).
    pub fn optimize(&mut self, graph: &FactorGraph, values: &mut Values) -> Result<SolveReport> {
        Ok(self.minimise(graph, values)?.0)
    }

    /// [`Self::optimize`], then the joint marginal covariance of `keys` at
    /// the solution ([`Self::joint_marginal`]) from the normal equations
    /// the last iteration already assembled.
    pub fn optimize_with_marginal(
        &mut self,
        graph: &FactorGraph,
        values: &mut Values,
        keys: &[Key],
    ) -> Result<(SolveReport, DMatrix<f64>)> {
        let (report, normal, ordering) = self.minimise(graph, values)?;
        let joint = self.marginal_of(&normal, &ordering, values, keys)?;
        Ok((report, joint))
    }

    /// Levenberg–Marquardt; returns the normal equations at the solution.
    fn minimise(
        &mut self,
        graph: &FactorGraph,
        values: &mut Values,
    ) -> Result<(SolveReport, Normal, Ordering)> {
        let ordering = Ordering::new(values);
        for factor in &graph.factors {
            for k in factor.keys() {
                if !ordering.offsets.contains_key(k) {
                    return Err(Error::invalid(
                        "factor graph",
                        format!("a factor refers to {k}, which has no value"),
                    ));
                }
            }
        }
        let mut normal = self.normal(graph, values, &ordering)?;
        let initial_error = normal.error;
        let mut lambda = self.options.initial_lambda;
        let mut iterations = 0;
        let mut reused = false;
        let mut converged = false;
        while iterations < self.options.max_iterations {
            iterations += 1;
            let factorisation = match self.factorise(&normal, lambda, &ordering, &mut reused) {
                Ok(f) => f,
                // Not positive definite at this damping: damp more, give up
                // (with the error naming the weak variable) past 1e8.
                Err(e) if lambda <= 1e8 => {
                    let _ = e;
                    lambda = (lambda * 10.0).max(1e-6);
                    continue;
                }
                Err(e) => return Err(e),
            };
            let mut step = DMatrix::from_column_slice(ordering.dim, 1, (-&normal.g).as_slice());
            factorisation.solve(&mut step);
            // −gᵀδ bounds the decrease the quadratic model predicts.
            let predicted = -normal.g.dot(&step.column(0));
            let mut candidate = values.clone();
            for (key, offset, dim) in &ordering.keys {
                if let Some(v) = candidate.entries.get_mut(key) {
                    v.retract(&step.as_slice()[*offset..offset + dim]);
                }
            }
            // A trial point where a factor cannot be evaluated is a rejected step.
            let new_error = graph
                .error(&candidate)
                .ok()
                .filter(|e| e.is_finite())
                .unwrap_or(f64::INFINITY);
            if new_error <= normal.error {
                let tolerance = self.options.relative_tolerance * normal.error.max(1e-300);
                // Done when this step changed (or could change) the error
                // by less than the tolerance: another would not move it.
                let done = normal.error - new_error <= tolerance || predicted <= tolerance;
                *values = candidate;
                normal = self.normal(graph, values, &ordering)?;
                lambda = (lambda * 0.1).max(1e-12);
                if done {
                    converged = true;
                    break;
                }
            } else {
                lambda *= 10.0;
                if lambda > 1e8 {
                    // No step helps: a minimum if the model promises none either.
                    let tolerance = self.options.relative_tolerance * normal.error.max(1e-300);
                    converged = predicted <= tolerance;
                    break;
                }
            }
        }
        let report = SolveReport {
            iterations,
            initial_error,
            final_error: normal.error,
            reused_symbolic: reused,
            converged,
        };
        Ok((report, normal, ordering))
    }

    /// The information of the marginal over `keep` (stacked in that order)
    /// after every other variable is marginalised out, linearised at
    /// `values`: the Schur complement Λ = H_kk − H_km H_mm⁻¹ H_mk. Cheap when
    /// few variables are marginalised (H_mm is small).
    ///
    /// Also returns the reduced gradient g̃ = g_k − H_km H_mm⁻¹ g_m, zero at
    /// a converged estimate; −Λ⁻¹ g̃ is where the quadratic model puts the
    /// minimum over the kept variables.
    pub fn marginal_information(
        &self,
        graph: &FactorGraph,
        values: &Values,
        keep: &[Key],
    ) -> Result<(DMatrix<f64>, DVector<f64>)> {
        let ordering = Ordering::new(values);
        let normal = self.assemble(graph, values, &ordering, true)?;
        let Information::Dense(h) = &normal.h else {
            return Err(Error::invalid("marginalisation", "dense assembly expected"));
        };
        let mut kept = Vec::new();
        for k in keep {
            let offset = *ordering
                .offsets
                .get(k)
                .ok_or_else(|| Error::invalid("marginalisation", format!("no value for {k}")))?;
            kept.extend(offset..offset + values.get(*k)?.dim());
        }
        let is_kept: std::collections::HashSet<usize> = kept.iter().copied().collect();
        let gone: Vec<usize> = (0..ordering.dim).filter(|i| !is_kept.contains(i)).collect();
        let pick = |rows: &[usize], cols: &[usize]| {
            DMatrix::from_fn(rows.len(), cols.len(), |i, j| h[(rows[i], cols[j])])
        };
        let h_kk = pick(&kept, &kept);
        let g_k = DVector::from_iterator(kept.len(), kept.iter().map(|&i| normal.g[i]));
        if gone.is_empty() {
            return Ok((h_kk, g_k));
        }
        let h_km = pick(&kept, &gone);
        let g_m = DVector::from_iterator(gone.len(), gone.iter().map(|&i| normal.g[i]));
        let chol = nalgebra::Cholesky::new(pick(&gone, &gone))
            .ok_or_else(|| singular(&normal, &ordering))?;
        let x = chol.solve(&h_km.transpose());
        let reduced = g_k - &h_km * chol.solve(&g_m);
        Ok((h_kk - h_km * x, reduced))
    }

    /// Marginal covariances of `keys` at `values`: the diagonal blocks of
    /// [`Self::joint_marginal`].
    pub fn marginals(
        &mut self,
        graph: &FactorGraph,
        values: &Values,
        keys: &[Key],
    ) -> Result<Vec<DMatrix<f64>>> {
        let joint = self.joint_marginal(graph, values, keys)?;
        let mut out = Vec::with_capacity(keys.len());
        let mut offset = 0;
        for k in keys {
            let dim = values.get(*k)?.dim();
            out.push(joint.view((offset, offset), (dim, dim)).into_owned());
            offset += dim;
        }
        Ok(out)
    }

    /// The joint marginal covariance of `keys` (stacked in that order): the
    /// block of H⁻¹ on their rows and columns, from solves against those
    /// unit columns only — H itself is never inverted.
    pub fn joint_marginal(
        &mut self,
        graph: &FactorGraph,
        values: &Values,
        keys: &[Key],
    ) -> Result<DMatrix<f64>> {
        let ordering = Ordering::new(values);
        let normal = self.normal(graph, values, &ordering)?;
        self.marginal_of(&normal, &ordering, values, keys)
    }

    fn marginal_of(
        &mut self,
        normal: &Normal,
        ordering: &Ordering,
        values: &Values,
        keys: &[Key],
    ) -> Result<DMatrix<f64>> {
        let mut reused = false;
        let factorisation = self.factorise(normal, 0.0, ordering, &mut reused)?;
        let mut rows = Vec::new();
        for k in keys {
            let offset = *ordering
                .offsets
                .get(k)
                .ok_or_else(|| Error::invalid("marginals", format!("no value for {k}")))?;
            rows.extend(offset..offset + values.get(*k)?.dim());
        }
        let mut rhs = DMatrix::zeros(ordering.dim, rows.len());
        for (c, &r) in rows.iter().enumerate() {
            rhs[(r, c)] = 1.0;
        }
        factorisation.solve(&mut rhs);
        let joint = DMatrix::from_fn(rows.len(), rows.len(), |i, j| rhs[(rows[i], j)]);
        Ok((&joint + joint.transpose()) * 0.5)
    }
}

fn pattern_equal(
    a: &SymbolicSparseColMat<usize>,
    b: faer::sparse::SymbolicSparseColMatRef<'_, usize>,
) -> bool {
    a.nrows() == b.nrows() && a.col_ptr() == b.col_ptr() && a.row_idx() == b.row_idx()
}

/// A numerically singular system, as data: the variable that no factor
/// constrains, where one is found (what GTSAM's `nearbyVariable()` gives).
/// A caller gets it back with `error.detail::<SingularSystem>()`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SingularSystem {
    pub unconstrained: Option<Key>,
}

impl std::fmt::Display for SingularSystem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.unconstrained {
            Some(key) => write!(
                f,
                "the system is numerically singular: {key} is not constrained by any factor"
            ),
            None => write!(
                f,
                "the system is numerically singular (not positive definite)"
            ),
        }
    }
}

impl std::error::Error for SingularSystem {}

/// The error for a singular system, naming a variable with no information.
fn singular(normal: &Normal, ordering: &Ordering) -> Error {
    let unconstrained = ordering
        .keys
        .iter()
        .find(|(_, offset, dim)| {
            (0..*dim).any(|i| normal.h.diagonal(offset + i, ordering) <= 1e-12)
        })
        .map(|(key, _, _)| *key);
    Error::numerical_with("factor graph", SingularSystem { unconstrained })
}

#[cfg(test)]
mod tests {
    use crate::TestResult;

    use super::*;
    use crate::graph::factors::{PosePrior, RelativePose};
    use crate::math::geometry::Pose2;

    /// A chain of poses with odometry and a loop of relative measurements.
    fn chain(n: u32) -> (FactorGraph, Values) {
        let mut graph = FactorGraph::new();
        let mut values = Values::new();
        graph.add(PosePrior::new(
            Key::Robot(0),
            Pose2::new(0.0, 0.0, 0.0),
            [0.1, 0.1, 0.05],
        ));
        for k in 0..n {
            values.insert(
                Key::Robot(k),
                Value::Pose(Pose2::new(k as f64 * 0.9, 0.1 * k as f64, 0.02 * k as f64)),
            );
            if k > 0 {
                graph.add(RelativePose::new(
                    Key::Robot(k - 1),
                    Key::Robot(k),
                    Pose2::new(1.0, 0.0, 0.05),
                    [0.05, 0.05, 0.01],
                ));
            }
        }
        values.insert(Key::Object(1), Value::Pose(Pose2::new(3.0, 2.0, 0.0)));
        for k in (0..n).step_by(3) {
            graph.add(RelativePose::new(
                Key::Robot(k),
                Key::Object(1),
                Pose2::new(3.0 - k as f64, 2.0, -0.05 * k as f64),
                [0.2, 0.2, 0.05],
            ));
        }
        (graph, values)
    }

    #[test]
    fn dense_and_sparse_paths_agree() -> TestResult {
        let (graph, values) = chain(40);
        let mut dense = Solver::new(SolverOptions {
            dense_limit: 1000,
            ..SolverOptions::default()
        });
        let mut sparse = Solver::new(SolverOptions {
            dense_limit: 0,
            ..SolverOptions::default()
        });
        let (mut a, mut b) = (values.clone(), values.clone());
        dense.optimize(&graph, &mut a)?;
        let report = sparse.optimize(&graph, &mut b)?;
        assert!(
            report.reused_symbolic,
            "iterations reuse the symbolic factorisation"
        );
        assert!(report.final_error < report.initial_error);
        for k in a.keys() {
            let (p, q) = (a.pose(k)?, b.pose(k)?);
            assert!(
                p.local(&q).iter().all(|v| v.abs() < 1e-9),
                "{k}: {p:?} vs {q:?}"
            );
        }
        let keys = [Key::Robot(39), Key::Object(1)];
        let ma = dense.joint_marginal(&graph, &a, &keys)?;
        let mb = sparse.joint_marginal(&graph, &b, &keys)?;
        assert!((&ma - &mb).abs().max() < 1e-9 * ma.abs().max());
        // Against the dense inverse of H, computed independently.
        let ordering = Ordering::new(&a);
        let Information::Dense(h) = dense.normal(&graph, &a, &ordering)?.h else {
            panic!("dense")
        };
        let inv = h.try_inverse().ok_or("try_inverse() is None")?;
        let o = ordering.offsets[&Key::Robot(39)];
        assert!(
            (inv.view((o, o), (3, 3)) - ma.view((0, 0), (3, 3)))
                .abs()
                .max()
                < 1e-9
        );
        Ok(())
    }

    /// A solve cut short is reported as not converged; the full one as converged.
    #[test]
    fn an_unconverged_solve_is_reported() -> TestResult {
        let (graph, values) = chain(12);
        let mut full = values.clone();
        let report = Solver::default().optimize(&graph, &mut full)?;
        assert!(report.converged, "{report:?}");
        let mut short = values;
        let mut one = Solver::new(SolverOptions {
            max_iterations: 1,
            ..SolverOptions::default()
        });
        let report = one.optimize(&graph, &mut short)?;
        assert!(!report.converged && report.iterations == 1, "{report:?}");
        Ok(())
    }

    #[test]
    fn schur_complement_is_the_inverse_of_the_joint_marginal() -> TestResult {
        let (graph, mut values) = chain(12);
        let mut solver = Solver::default();
        solver.optimize(&graph, &mut values)?;
        let keep = [Key::Robot(11), Key::Object(1)];
        let (information, gradient) = solver.marginal_information(&graph, &values, &keep)?;
        assert!(gradient.norm() < 1e-6, "converged: {gradient}");
        let cov = solver.joint_marginal(&graph, &values, &keep)?;
        assert!((&information * &cov - DMatrix::identity(6, 6)).abs().max() < 1e-8);
        Ok(())
    }

    #[test]
    fn an_unconstrained_variable_is_reported() {
        let (graph, mut values) = chain(5);
        values.insert(Key::Object(7), Value::Pose(Pose2::default()));
        for limit in [0, 1000] {
            let mut solver = Solver::new(SolverOptions {
                dense_limit: limit,
                ..SolverOptions::default()
            });
            let err = solver.optimize(&graph, &mut values.clone()).unwrap_err();
            // The key comes back as data, and the message names it.
            assert_eq!(
                err.detail::<SingularSystem>(),
                Some(&SingularSystem {
                    unconstrained: Some(Key::Object(7))
                }),
                "{err}"
            );
            assert!(err.is_numerical());
            assert!(err.to_string().contains("pose of object 7"), "{err}");
        }
    }
}
