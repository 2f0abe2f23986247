//! A factor-graph engine in the spirit of GTSAM, sized for eusbsp: the
//! estimate ([`Values`]), factors that each know their variables, their
//! whitened error and its Jacobians ([`Factor`]), and a Levenberg–Marquardt
//! solver on the sparse normal equations with faer's sparse Cholesky
//! ([`Solver`]), which also gives marginal covariances of chosen variables
//! without inverting the whole information matrix.
//!
//! Variables are SE(2) poses, perturbed additively on (x, y, yaw) as
//! [`Pose2::retract`] does, and vectors of R^d (the l-λ nodes).

pub mod factors;

use crate::geometry::Pose2;
use crate::{Error, Result};
use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, SymbolicSparseColMat, Triplet};
use faer::Side;
use nalgebra::{DMatrix, DVector};
use std::collections::{BTreeMap, HashMap};

/// A typed variable key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Key {
    /// The robot pose x_k at step k (0 = the prior).
    Robot(u32),
    /// The pose x^o of an object.
    Object(u32),
    /// The `version`-th l-λ node of an object (0 = its prior l-λ₀).
    Llambda { object: u32, version: u32 },
}

impl std::fmt::Display for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Key::Robot(k) => write!(f, "robot pose x_{k}"),
            Key::Object(o) => write!(f, "pose of object {o}"),
            Key::Llambda { object, version } => write!(f, "l-λ_{version} of object {object}"),
        }
    }
}

/// The value of one variable.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Pose(Pose2),
    Vector(DVector<f64>),
}

impl Value {
    /// Tangent dimension.
    pub fn dim(&self) -> usize {
        match self {
            Value::Pose(_) => 3,
            Value::Vector(v) => v.len(),
        }
    }

    fn retract(&mut self, delta: &[f64]) {
        match self {
            Value::Pose(p) => *p = p.retract(&[delta[0], delta[1], delta[2]]),
            Value::Vector(v) => v.iter_mut().zip(delta).for_each(|(a, d)| *a += d),
        }
    }
}

/// The estimate: one value per key, iterated in key order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Values {
    entries: BTreeMap<Key, Value>,
}

impl Values {
    pub fn new() -> Self {
        Self::default()
    }

    /// Inserts or replaces a value.
    pub fn insert(&mut self, key: Key, value: Value) {
        self.entries.insert(key, value);
    }

    pub fn contains(&self, key: Key) -> bool {
        self.entries.contains_key(&key)
    }

    pub fn get(&self, key: Key) -> Result<&Value> {
        self.entries
            .get(&key)
            .ok_or_else(|| Error::invalid("values", format!("no value for {key}")))
    }

    /// The pose stored at `key`.
    pub fn pose(&self, key: Key) -> Result<Pose2> {
        match self.get(key)? {
            Value::Pose(p) => Ok(*p),
            Value::Vector(_) => Err(Error::invalid("values", format!("{key} is not a pose"))),
        }
    }

    /// The vector stored at `key`.
    pub fn vector(&self, key: Key) -> Result<&DVector<f64>> {
        match self.get(key)? {
            Value::Vector(v) => Ok(v),
            Value::Pose(_) => Err(Error::invalid("values", format!("{key} is not a vector"))),
        }
    }

    pub fn keys(&self) -> impl Iterator<Item = Key> + '_ {
        self.entries.keys().copied()
    }
}

/// A linearised factor: whitened residual r and ∂r/∂(each key).
#[derive(Debug, Clone)]
pub struct Linearized {
    pub residual: DVector<f64>,
    pub jacobians: Vec<DMatrix<f64>>,
}

/// A factor: a term ½‖r(x)‖² of the negative log-posterior, r whitened.
pub trait Factor: Send + Sync {
    /// The variables, in the order of [`Linearized::jacobians`].
    fn keys(&self) -> &[Key];
    /// The whitened residual and its Jacobians at `values`.
    fn linearize(&self, values: &Values) -> Result<Linearized>;
    /// The whitened residual alone (defaults to [`Factor::linearize`]).
    fn residual(&self, values: &Values) -> Result<DVector<f64>> {
        Ok(self.linearize(values)?.residual)
    }
}

/// A set of factors.
#[derive(Default)]
pub struct FactorGraph {
    factors: Vec<Box<dyn Factor>>,
}

impl FactorGraph {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn add(&mut self, factor: impl Factor + 'static) {
        self.factors.push(Box::new(factor));
    }

    pub fn len(&self) -> usize {
        self.factors.len()
    }

    pub fn is_empty(&self) -> bool {
        self.factors.is_empty()
    }

    /// ½ Σ ‖r‖², the objective.
    pub fn error(&self, values: &Values) -> Result<f64> {
        let mut e = 0.0;
        for f in &self.factors {
            e += 0.5 * f.residual(values)?.norm_squared();
        }
        Ok(e)
    }
}

/// Options of the Levenberg–Marquardt solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverOptions {
    pub max_iterations: usize,
    /// Stop when the relative decrease of the error is below this.
    pub relative_tolerance: f64,
    /// Initial damping λ (relative to diag(H)).
    pub initial_lambda: f64,
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            relative_tolerance: 1e-12,
            initial_lambda: 1e-9,
        }
    }
}

/// What a solve did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveReport {
    pub iterations: usize,
    pub initial_error: f64,
    pub final_error: f64,
    /// Whether the symbolic factorisation of the last solve was reused.
    pub reused_symbolic: bool,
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

/// The normal equations H δ = −g at a linearisation point.
struct Normal {
    h_lower: BTreeMap<(usize, usize), f64>,
    g: Vec<f64>,
    error: f64,
}

/// Levenberg–Marquardt on the sparse normal equations, warm-started from
/// the values it is given. The symbolic Cholesky factorisation is kept and
/// reused while the sparsity pattern does not change (between iterations,
/// and between steps that add no variable or factor structure).
#[derive(Default)]
pub struct Solver {
    pub options: SolverOptions,
    symbolic: Option<(
        SymbolicSparseColMat<usize>,
        faer::sparse::linalg::solvers::SymbolicLlt<usize>,
    )>,
}

impl Solver {
    pub fn new(options: SolverOptions) -> Self {
        Self {
            options,
            symbolic: None,
        }
    }

    fn normal(graph: &FactorGraph, values: &Values, ordering: &Ordering) -> Result<Normal> {
        let mut h_lower = BTreeMap::new();
        let mut g = vec![0.0; ordering.dim];
        let mut error = 0.0;
        for factor in &graph.factors {
            let lin = factor.linearize(values)?;
            if lin.residual.iter().any(|v| !v.is_finite()) {
                return Err(Error::invalid(
                    "factor graph",
                    "a factor's residual is not finite",
                ));
            }
            error += 0.5 * lin.residual.norm_squared();
            let keys = factor.keys();
            for (a, ja) in keys.iter().zip(&lin.jacobians) {
                let oa = ordering.offsets[a];
                let ga = ja.transpose() * &lin.residual;
                for (i, v) in ga.iter().enumerate() {
                    g[oa + i] += v;
                }
                for (b, jb) in keys.iter().zip(&lin.jacobians) {
                    let ob = ordering.offsets[b];
                    if ob > oa {
                        continue;
                    }
                    let block = ja.transpose() * jb;
                    for r in 0..block.nrows() {
                        for c in 0..block.ncols() {
                            let (row, col) = (oa + r, ob + c);
                            if row >= col {
                                *h_lower.entry((col, row)).or_insert(0.0) += block[(r, c)];
                            }
                        }
                    }
                }
            }
        }
        Ok(Normal { h_lower, g, error })
    }

    /// Factorises H + λ·diag(H) (lower triangle), reusing the symbolic
    /// factorisation when the pattern is unchanged.
    fn factorise(
        &mut self,
        normal: &Normal,
        lambda: f64,
        ordering: &Ordering,
        reused: &mut bool,
    ) -> Result<faer::sparse::linalg::solvers::Llt<usize, f64>> {
        let n = ordering.dim;
        // BTreeMap keys are (col, row): column-major order.
        let triplets: Vec<Triplet<usize, usize, f64>> = normal
            .h_lower
            .iter()
            .map(|(&(col, row), &v)| {
                let v = if row == col {
                    v * (1.0 + lambda) + 1e-12 * lambda
                } else {
                    v
                };
                Triplet::new(row, col, v)
            })
            .collect();
        let h = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets)
            .map_err(|e| Error::invalid("factor graph", format!("cannot assemble H: {e:?}")))?;
        let symbolic = match &self.symbolic {
            Some((pattern, sym)) if pattern_equal(pattern, h.symbolic()) => {
                *reused = true;
                sym.clone()
            }
            _ => {
                let sym =
                    faer::sparse::linalg::solvers::SymbolicLlt::try_new(h.symbolic(), Side::Lower)
                        .map_err(|e| {
                            Error::invalid(
                                "factor graph",
                                format!("symbolic Cholesky failed: {e:?}"),
                            )
                        })?;
                self.symbolic = Some((
                    h.symbolic()
                        .to_owned()
                        .map_err(|e| Error::invalid("factor graph", format!("{e:?}")))?,
                    sym.clone(),
                ));
                *reused = false;
                sym
            }
        };
        faer::sparse::linalg::solvers::Llt::try_new_with_symbolic(symbolic, h.as_ref(), Side::Lower)
            .map_err(|_| singular(normal, ordering))
    }

    /// Minimises ½ Σ ‖r‖² over `values` (updated in place).
    pub fn optimize(&mut self, graph: &FactorGraph, values: &mut Values) -> Result<SolveReport> {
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
        let mut normal = Self::normal(graph, values, &ordering)?;
        let initial_error = normal.error;
        let mut lambda = self.options.initial_lambda;
        let mut iterations = 0;
        let mut reused = false;
        while iterations < self.options.max_iterations {
            iterations += 1;
            let llt = self.factorise(&normal, lambda, &ordering, &mut reused)?;
            let mut rhs = faer::Mat::<f64>::from_fn(ordering.dim, 1, |i, _| -normal.g[i]);
            llt.solve_in_place(rhs.as_mut());
            let mut candidate = values.clone();
            for (key, offset, dim) in &ordering.keys {
                let delta: Vec<f64> = (0..*dim).map(|i| rhs[(offset + i, 0)]).collect();
                if let Some(v) = candidate.entries.get_mut(key) {
                    v.retract(&delta);
                }
            }
            let new_error = graph.error(&candidate)?;
            if new_error <= normal.error {
                let decrease = normal.error - new_error;
                *values = candidate;
                let done = decrease <= self.options.relative_tolerance * normal.error.max(1e-300);
                normal = Self::normal(graph, values, &ordering)?;
                lambda = (lambda * 0.1).max(1e-12);
                if done {
                    break;
                }
            } else {
                lambda *= 10.0;
                if lambda > 1e8 {
                    break;
                }
            }
        }
        Ok(SolveReport {
            iterations,
            initial_error,
            final_error: normal.error,
            reused_symbolic: reused,
        })
    }

    /// Marginal covariances of `keys` at `values`: the corresponding blocks
    /// of H⁻¹, from solves against the needed unit columns only.
    pub fn marginals(
        &mut self,
        graph: &FactorGraph,
        values: &Values,
        keys: &[Key],
    ) -> Result<Vec<DMatrix<f64>>> {
        let ordering = Ordering::new(values);
        let normal = Self::normal(graph, values, &ordering)?;
        let mut reused = false;
        let llt = self.factorise(&normal, 0.0, &ordering, &mut reused)?;
        let mut columns = Vec::new();
        for k in keys {
            let offset = *ordering
                .offsets
                .get(k)
                .ok_or_else(|| Error::invalid("marginals", format!("no value for {k}")))?;
            let dim = values.get(*k)?.dim();
            columns.push((offset, dim));
        }
        let total: usize = columns.iter().map(|c| c.1).sum();
        let mut rhs = faer::Mat::<f64>::zeros(ordering.dim, total);
        let mut c = 0;
        for &(offset, dim) in &columns {
            for i in 0..dim {
                rhs[(offset + i, c)] = 1.0;
                c += 1;
            }
        }
        llt.solve_in_place(rhs.as_mut());
        let mut out = Vec::new();
        let mut c = 0;
        for &(offset, dim) in &columns {
            out.push(DMatrix::from_fn(dim, dim, |i, j| {
                0.5 * (rhs[(offset + i, c + j)] + rhs[(offset + j, c + i)])
            }));
            c += dim;
        }
        Ok(out)
    }
}

fn pattern_equal(
    a: &SymbolicSparseColMat<usize>,
    b: faer::sparse::SymbolicSparseColMatRef<'_, usize>,
) -> bool {
    a.nrows() == b.nrows() && a.col_ptr() == b.col_ptr() && a.row_idx() == b.row_idx()
}

/// The error for a singular system, naming a variable with no information.
fn singular(normal: &Normal, ordering: &Ordering) -> Error {
    let weak = ordering.keys.iter().find(|(_, offset, dim)| {
        (0..*dim).any(|i| {
            normal
                .h_lower
                .get(&(offset + i, offset + i))
                .is_none_or(|v| *v <= 1e-12)
        })
    });
    match weak {
        Some((key, _, _)) => Error::invalid(
            "factor graph",
            format!("the system is numerically singular: {key} is not constrained by any factor"),
        ),
        None => Error::invalid(
            "factor graph",
            "the system is numerically singular (not positive definite)",
        ),
    }
}
