//! A joint Gaussian belief in covariance form over keyed variables, updated
//! by local re-solves: the filtering counterpart of the smoothing
//! [`Solver`](crate::graph::Solver).
//!
//! An update brings new factors and new variables. Only the variables those
//! factors touch (the *involved* set a) are re-solved, with the belief's
//! marginal N(x̂_a, P_aa) as their prior and the solver iterating to
//! convergence, so every new factor is relinearised at the new estimate.
//! Every other variable u depends on a through the belief's linear-Gaussian
//! conditional p(u | a), which the new factors leave untouched; it is
//! carried over exactly:
//!
//!   x̂_u ← x̂_u ⊕ K_u δ_a,   P ← P − K (P_aa − S_aa) Kᵀ,   K = P_{·a} P_aa⁻¹,
//!
//! with δ_a the move of a and S the local posterior covariance. This is the
//! Schur-complement marginalisation of (6.51) done in the order that keeps
//! the cost O(n²·|a|) per update (n the belief's dimension) instead of
//! O(n³): the step's solve is bounded by what it observes, and only the
//! rank-|a| correction touches the whole belief. Variables marginalised out
//! are simply dropped, as in covariance form marginals are sub-blocks.
//!
//! A variable added independent of all others stays *detached* (its own
//! covariance, outside the joint matrix) until a factor first touches it:
//! its cross-covariances are zero until then, and every update leaves them
//! zero. So a prior over many objects never seen costs each update nothing,
//! and adding it costs linear, not cubic, time (docs/design.md#never-seen-variables).
//! The stacking order that orders an update's involved set is each
//! variable's *rank* (the order of addition, a new variable taking the rank
//! of the one it replaces), not its place in storage: rounding is the same
//! whether a variable was detached or not.

use crate::graph::factors::GaussianPrior;
use crate::graph::{FactorGraph, Key, SolveReport, Solver, Value, Values};
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use std::collections::HashMap;

/// What an update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Update {
    pub report: SolveReport,
    /// The Laplace approximation of ln p(new measurements | belief): −E* +
    /// ½ ln|S| − ½ ln|P_aa| with E* the minimised ½Σ‖r‖² (prior included)
    /// and S the local posterior covariance — exact for linear-Gaussian
    /// factors, up to a constant fixed by the new factors' noise models
    /// and the number of new variables (so it compares beliefs fed the same
    /// factors, e.g. the components of a hybrid belief).
    pub ln_evidence: f64,
}

/// Mean and joint covariance of a set of variables, stacked in the order
/// of their ranks (see the module doc).
#[derive(Debug, Clone, Default)]
pub struct GaussianBelief {
    values: Values,
    /// (key, offset, dim) of the variables held in `cov`, in storage order.
    layout: Vec<(Key, usize, usize)>,
    index: HashMap<Key, usize>,
    cov: DMatrix<f64>,
    /// The covariance of each detached variable.
    detached: HashMap<Key, DMatrix<f64>>,
    /// Each variable's place in the stacking order.
    rank: HashMap<Key, u64>,
    next_rank: u64,
}

/// Where a row of a joint marginal comes from.
#[derive(Clone, Copy)]
enum Row<'a> {
    /// A row of the joint matrix.
    Joint(usize),
    /// Row `row` of detached variable `key`'s own covariance (`of`).
    Detached {
        key: Key,
        row: usize,
        of: &'a DMatrix<f64>,
    },
}

impl GaussianBelief {
    pub fn new() -> Self {
        Self::default()
    }

    /// The estimate.
    pub fn values(&self) -> &Values {
        &self.values
    }

    /// Total tangent dimension.
    pub fn dim(&self) -> usize {
        self.cov.nrows() + self.detached.values().map(DMatrix::nrows).sum::<usize>()
    }

    pub fn contains(&self, key: Key) -> bool {
        self.rank.contains_key(&key)
    }

    /// Adds a variable independent of all others, N(value, cov): detached,
    /// so in constant time besides the copy of `cov`.
    pub fn add_independent(&mut self, key: Key, value: Value, cov: &DMatrix<f64>) -> Result<()> {
        let dim = value.dim();
        if self.contains(key) {
            return Err(Error::invalid("belief", format!("{key} is already in it")));
        }
        if cov.nrows() != dim || cov.ncols() != dim {
            return Err(Error::invalid(
                "belief",
                format!("{key}: covariance is not {dim}×{dim}"),
            ));
        }
        self.detached.insert(key, cov.clone());
        self.rank.insert(key, self.next_rank);
        self.next_rank += 1;
        self.values.insert(key, value);
        Ok(())
    }

    /// Moves the detached variables among `keys` into the joint matrix,
    /// with zero cross-covariances: the distribution is unchanged.
    fn attach(&mut self, keys: &[Key]) {
        let moving: Vec<(Key, DMatrix<f64>)> = keys
            .iter()
            .filter_map(|k| self.detached.remove(k).map(|c| (*k, c)))
            .collect();
        if moving.is_empty() {
            return;
        }
        let n = self.cov.nrows();
        let added: usize = moving.iter().map(|(_, c)| c.nrows()).sum();
        let mut grown = DMatrix::zeros(n + added, n + added);
        grown.view_mut((0, 0), (n, n)).copy_from(&self.cov);
        let mut offset = n;
        for (key, cov) in moving {
            let dim = cov.nrows();
            grown.view_mut((offset, offset), (dim, dim)).copy_from(&cov);
            self.index.insert(key, self.layout.len());
            self.layout.push((key, offset, dim));
            offset += dim;
        }
        self.cov = grown;
    }

    fn rows_of(&self, keys: &[Key]) -> Result<Vec<Row<'_>>> {
        let mut rows = Vec::new();
        for &key in keys {
            if let Some(&i) = self.index.get(&key) {
                let (_, offset, dim) = self.layout[i];
                rows.extend((offset..offset + dim).map(Row::Joint));
            } else if let Some(of) = self.detached.get(&key) {
                rows.extend((0..of.nrows()).map(|row| Row::Detached { key, row, of }));
            } else {
                return Err(Error::invalid(
                    "belief",
                    format!("{key} is not in the belief"),
                ));
            }
        }
        Ok(rows)
    }

    /// The joint marginal covariance of `keys`, stacked in that order (a
    /// sub-block: no solve in covariance form).
    pub fn joint_marginal(&self, keys: &[Key]) -> Result<DMatrix<f64>> {
        let rows = self.rows_of(keys)?;
        let block = DMatrix::from_fn(rows.len(), rows.len(), |i, j| match (rows[i], rows[j]) {
            (Row::Joint(a), Row::Joint(b)) => self.cov[(a, b)],
            (
                Row::Detached { key, row, of },
                Row::Detached {
                    key: other,
                    row: col,
                    ..
                },
            ) if key == other => of[(row, col)],
            _ => 0.0,
        });
        // In-place updates keep P symmetric only up to rounding.
        Ok((&block + block.transpose()) * 0.5)
    }

    /// The marginal covariance of one variable.
    pub fn marginal(&self, key: Key) -> Result<DMatrix<f64>> {
        self.joint_marginal(&[key])
    }

    /// A draw of the deviation from the estimate of `keys`, stacked in that
    /// order: L z with L the Cholesky factor of [`Self::joint_marginal`]
    /// and z standard normal, drawn in that order. The factor is taken per
    /// independent block (the joint variables, each detached one), which
    /// gives the same numbers as the whole factor, whose other entries are
    /// exact zeros, at a cost cubic in the joint variables only.
    pub fn sample_deviation(&self, keys: &[Key], rng: &mut dyn Rng) -> Result<DVector<f64>> {
        let rows = self.rows_of(keys)?;
        let z = DVector::from_fn(rows.len(), |_, _| StandardNormal.sample(&mut *rng));
        // The blocks: the joint keys together, each detached key alone.
        let mut blocks: Vec<Vec<Key>> = vec![Vec::new()];
        let mut block_rows: Vec<Vec<usize>> = vec![Vec::new()];
        let mut at = 0;
        for &key in keys {
            let dim = self.values.get(key)?.dim();
            let b = if self.index.contains_key(&key) {
                0
            } else {
                blocks.push(Vec::new());
                block_rows.push(Vec::new());
                blocks.len() - 1
            };
            blocks[b].push(key);
            block_rows[b].extend(at..at + dim);
            at += dim;
        }
        let mut draw = DVector::zeros(rows.len());
        for (keys, rows) in blocks.iter().zip(&block_rows) {
            if keys.is_empty() {
                continue;
            }
            let l = self
                .joint_marginal(keys)?
                .cholesky()
                .ok_or_else(|| Error::numerical("belief", "a marginal is not positive definite"))?
                .l();
            let part = l * DVector::from_fn(rows.len(), |i, _| z[rows[i]]);
            for (i, &r) in rows.iter().enumerate() {
                draw[r] = part[i];
            }
        }
        Ok(draw)
    }

    /// Adds `factors` over belief variables and the `new` ones, re-solves
    /// the involved variables (see the module doc), then marginalises out
    /// `marginalise`. The belief (its estimate and distribution) is
    /// unchanged if any part fails; the detached variables it involves may
    /// have moved into the joint matrix, which changes no number.
    pub fn update(
        &mut self,
        mut factors: FactorGraph,
        new: Values,
        marginalise: &[Key],
        solver: &mut Solver,
    ) -> Result<Update> {
        // The involved variables, in stacking order.
        let mut involved: Vec<Key> = Vec::new();
        for factor in &factors.factors {
            for k in factor.keys() {
                if self.contains(*k) {
                    if !involved.contains(k) {
                        involved.push(*k);
                    }
                } else if !new.contains(*k) {
                    return Err(Error::invalid(
                        "belief",
                        format!("a factor refers to {k}, which is neither in the belief nor new"),
                    ));
                }
            }
        }
        involved.sort_by_key(|k| self.rank[k]);
        for k in new.keys() {
            if self.contains(k) {
                return Err(Error::invalid("belief", format!("{k} is already in it")));
            }
        }
        if let Some((_, k)) = marginalise
            .iter()
            .enumerate()
            .find(|(i, k)| marginalise[..*i].contains(k))
        {
            return Err(Error::invalid(
                "belief",
                format!("{k} is listed twice to be marginalised"),
            ));
        }
        if let Some(k) = marginalise.iter().find(|k| !self.contains(**k)) {
            return Err(Error::invalid(
                "belief",
                format!("cannot marginalise {k}: it is not in the belief"),
            ));
        }
        // From here on a failure leaves the same distribution: attaching
        // only moves variables into the joint matrix.
        self.attach(&involved);
        let a_rows: Vec<usize> = involved
            .iter()
            .flat_map(|k| {
                let (_, offset, dim) = self.layout[self.index[k]];
                offset..offset + dim
            })
            .collect();
        let p_aa = self.joint_marginal(&involved)?;
        let mut local = new.clone();
        let mut prior_mean = Vec::with_capacity(involved.len());
        for k in &involved {
            let v = self.values.get(*k)?.clone();
            local.insert(*k, v.clone());
            prior_mean.push(v);
        }
        if !involved.is_empty() {
            factors.add(GaussianPrior::from_covariance(
                involved.clone(),
                prior_mean,
                p_aa.clone(),
            )?);
        }
        let new_keys: Vec<Key> = new.keys().collect();
        let mut stacked = involved.clone();
        stacked.extend(&new_keys);
        let (report, s) = solver.optimize_with_marginal(&factors, &mut local, &stacked)?;
        let na = a_rows.len();

        // δ_a, and the gain K = P_{·a} P_aa⁻¹ over all rows of the belief.
        let mut delta_a = Vec::with_capacity(na);
        for k in &involved {
            match (self.values.get(*k)?, local.get(*k)?) {
                (Value::Pose(old), Value::Pose(now)) => delta_a.extend(old.local(now)),
                (Value::Vector(old), Value::Vector(now)) => delta_a.extend((now - old).iter()),
                _ => return Err(Error::invalid("belief", format!("{k} changed type"))),
            }
        }
        let delta_a = nalgebra::DVector::from_vec(delta_a);
        let n = self.cov.nrows();
        let p_na = DMatrix::from_fn(n, na, |i, j| self.cov[(i, a_rows[j])]);
        // P_aa⁻¹ explicitly: |a| is small, and every product with the n
        // rows of the belief then runs as one matrix multiplication.
        let not_pd =
            |what: &str| Error::numerical("belief", format!("{what} is not positive definite"));
        let p_aa_chol = p_aa
            .clone()
            .cholesky()
            .ok_or_else(|| not_pd("the marginal of the involved variables"))?;
        let p_aa_inv = p_aa_chol.inverse();
        let ln_det = |c: &nalgebra::Cholesky<f64, nalgebra::Dyn>| -> f64 {
            2.0 * c.l_dirty().diagonal().iter().map(|v| v.ln()).sum::<f64>()
        };
        let s_chol = s
            .clone()
            .cholesky()
            .ok_or_else(|| not_pd("the local posterior covariance"))?;
        let ln_evidence = -report.final_error + 0.5 * (ln_det(&s_chol) - ln_det(&p_aa_chol));
        let gain = &p_na * &p_aa_inv;
        let moved = &gain * &delta_a;
        let nn = s.nrows() - na;
        let core = {
            let m = &p_aa_inv * (&p_aa - s.view((0, 0), (na, na))) * &p_aa_inv;
            (&m + m.transpose()) * 0.5
        };
        // P_{·n} = K S_an for the rows of the belief.
        let cross = &gain * s.view((0, na), (na, nn));
        let s_nn = s.view((na, na), (nn, nn));

        // A new variable takes the rank of a marginalised one of its size
        // where it can (the robot pose x_k that of x_{k−1}, a new l-λ that
        // of the one it replaces), and its slot too if it had one, so the
        // covariance is updated in place; the others are appended.
        let mut free: Vec<(u64, Option<usize>, usize)> = Vec::with_capacity(marginalise.len());
        for k in marginalise {
            let slot = self.index.get(k).map(|&i| self.layout[i].1);
            free.push((self.rank[k], slot, self.values.get(*k)?.dim()));
        }
        let new_values: Vec<Value> = new_keys
            .iter()
            .map(|k| local.get(*k).cloned())
            .collect::<Result<_>>()?;
        let solved: Vec<Value> = involved
            .iter()
            .map(|k| local.get(*k).cloned())
            .collect::<Result<_>>()?;
        let dims: Vec<usize> = new_values.iter().map(Value::dim).collect();
        let mut positions = Vec::with_capacity(new_keys.len());
        let mut ranks = Vec::with_capacity(new_keys.len());
        let mut next_rank = self.next_rank;
        let mut appended = 0;
        for &dim in &dims {
            let (rank, slot) = match free.iter().position(|&(_, _, d)| d == dim) {
                Some(i) => {
                    let (rank, slot, _) = free.swap_remove(i);
                    (rank, slot)
                }
                None => {
                    next_rank += 1;
                    (next_rank - 1, None)
                }
            };
            ranks.push(rank);
            positions.push(slot.unwrap_or_else(|| {
                appended += dim;
                n + appended - dim
            }));
        }
        // Nothing below can fail: the belief changes from here on.
        if appended > 0 {
            let mut grown = DMatrix::zeros(n + appended, n + appended);
            grown.view_mut((0, 0), (n, n)).copy_from(&self.cov);
            self.cov = grown;
        }
        // P ← P − K (P_aa − S_aa) Kᵀ = P − P_{·a} M P_{a·}.
        self.cov
            .view_mut((0, 0), (n, n))
            .gemm(-1.0, &(&p_na * core), &p_na.transpose(), 1.0);
        let mut column = 0;
        for (&pos, &dim) in positions.iter().zip(&dims) {
            let block = cross.columns(column, dim);
            self.cov.view_mut((0, pos), (n, dim)).copy_from(&block);
            self.cov
                .view_mut((pos, 0), (dim, n))
                .copy_from(&block.transpose());
            column += dim;
        }
        let mut row = 0;
        for (&pi, &di) in positions.iter().zip(&dims) {
            let mut col = 0;
            for (&pj, &dj) in positions.iter().zip(&dims) {
                self.cov
                    .view_mut((pi, pj), (di, dj))
                    .copy_from(&s_nn.view((row, col), (di, dj)));
                col += dj;
            }
            row += di;
        }

        for (key, offset, dim) in &self.layout {
            if let Some(v) = self.values.entries.get_mut(key) {
                v.retract(&moved.as_slice()[*offset..offset + dim]);
            }
        }
        // The involved variables take the local solution itself (the same
        // point up to rounding of ⊕ K δ).
        for (k, v) in involved.iter().zip(solved) {
            self.values.insert(*k, v);
        }
        for k in marginalise {
            self.values.entries.remove(k);
            self.detached.remove(k);
            self.rank.remove(k);
        }
        let mut layout: Vec<(Key, usize, usize)> = self
            .layout
            .iter()
            .filter(|(k, _, _)| !marginalise.contains(k))
            .copied()
            .collect();
        for (((k, &pos), v), rank) in new_keys.iter().zip(&positions).zip(new_values).zip(ranks) {
            layout.push((*k, pos, v.dim()));
            self.values.insert(*k, v);
            self.rank.insert(*k, rank);
        }
        self.next_rank = next_rank;
        layout.sort_by_key(|&(_, offset, _)| offset);
        if free.iter().any(|(_, slot, _)| slot.is_some()) {
            // Slots left over: compact the covariance.
            let rows: Vec<usize> = layout.iter().flat_map(|&(_, o, d)| o..o + d).collect();
            self.cov = sub_block(&self.cov, &rows);
            let mut offset = 0;
            for entry in &mut layout {
                entry.1 = offset;
                offset += entry.2;
            }
        }
        self.index = layout
            .iter()
            .enumerate()
            .map(|(i, (k, _, _))| (*k, i))
            .collect();
        self.layout = layout;
        Ok(Update {
            report,
            ln_evidence,
        })
    }
}

fn sub_block(cov: &DMatrix<f64>, rows: &[usize]) -> DMatrix<f64> {
    DMatrix::from_fn(rows.len(), rows.len(), |i, j| cov[(rows[i], rows[j])])
}

#[cfg(test)]
mod tests {
    use crate::TestResult;

    use super::*;
    use crate::graph::factors::{PosePrior, RelativePose};
    use crate::math::geometry::Pose2;
    use nalgebra::DVector;
    use rand::{RngExt, SeedableRng};

    fn vector(key: Key, values: &Values) -> Result<DVector<f64>> {
        values.vector(key).cloned()
    }

    fn random_spd(n: usize, rng: &mut impl rand::Rng) -> DMatrix<f64> {
        let a = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
        &a * a.transpose() + DMatrix::identity(n, n) * 0.5
    }

    /// The vector state of step k.
    fn state(k: u32) -> Key {
        Key::Robot(k)
    }

    /// Vector landmark j.
    fn landmark(j: u32) -> Key {
        Key::Llambda {
            object: j,
            version: 0,
        }
    }

    fn vec2(rng: &mut rand::rngs::StdRng) -> Value {
        Value::Vector(DVector::from_fn(2, |_, _| rng.random_range(-3.0..3.0)))
    }

    /// With linear factors filtering is exact: a chain of vector states,
    /// each step marginalising the previous one, against one batch solve
    /// of the whole graph and its joint marginal.
    #[test]
    fn filtering_matches_batch_on_a_linear_problem() -> TestResult {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut belief = GaussianBelief::new();
        let mut batch = FactorGraph::new();
        let mut batch_values = Values::new();
        let mut solver = Solver::default();
        for key in [state(0), landmark(1), landmark(2), landmark(3)] {
            let (mean, cov) = (vec2(&mut rng), random_spd(2, &mut rng));
            belief.add_independent(key, mean.clone(), &cov)?;
            batch.add(GaussianPrior::from_covariance(
                vec![key],
                vec![mean.clone()],
                cov,
            )?);
            batch_values.insert(key, mean);
        }
        for k in 1..=12u32 {
            let mut factors = FactorGraph::new();
            let mut pairs = vec![(state(k - 1), state(k))];
            // Landmark 3 is marginalised at step 9 and not seen after it;
            // landmark 4 joins at step 6 (an appended variable).
            if k < 9 || k % 3 != 2 {
                pairs.push((state(k), landmark(1 + k % 3)));
            }
            if k % 4 == 0 {
                pairs.push((landmark(1), landmark(2)));
            }
            if k >= 6 {
                pairs.push((landmark(4), state(k)));
            }
            for (a, b) in pairs {
                let mean = vec![vec2(&mut rng), vec2(&mut rng)];
                let cov = random_spd(4, &mut rng);
                for f in [&mut factors, &mut batch] {
                    f.add(GaussianPrior::from_covariance(
                        vec![a, b],
                        mean.clone(),
                        cov.clone(),
                    )?);
                }
            }
            let mut new = Values::new();
            new.insert(state(k), vec2(&mut rng));
            batch_values.insert(state(k), vec2(&mut rng));
            if k == 6 {
                new.insert(landmark(4), vec2(&mut rng));
                batch_values.insert(landmark(4), vec2(&mut rng));
            }
            let mut gone = vec![state(k - 1)];
            if k == 9 {
                gone.push(landmark(3));
            }
            belief.update(factors, new, &gone, &mut solver)?;
        }
        Solver::default().optimize(&batch, &mut batch_values)?;
        let kept = [state(12), landmark(1), landmark(2), landmark(4)];
        let joint = Solver::default().joint_marginal(&batch, &batch_values, &kept)?;
        let filtered = belief.joint_marginal(&kept)?;
        assert!(
            (&joint - &filtered).abs().max() < 1e-9 * joint.abs().max(),
            "batch {joint} vs filtered {filtered}"
        );
        for key in kept {
            let (a, b) = (vector(key, &batch_values)?, vector(key, belief.values())?);
            assert!(
                (&a - &b).abs().max() < 1e-9 * a.abs().max().max(1.0),
                "{key}: {a} vs {b}"
            );
        }
        assert!(!belief.contains(state(11)) && !belief.contains(landmark(3)));
        assert_eq!(belief.dim(), 8);
        Ok(())
    }

    /// Variables no factor has touched (detached) change no number: a
    /// chain with 32 prior variables, of which 4 are seen from the start,
    /// one first at step 5 and one is marginalised unseen, plus one new
    /// variable, equals bit for bit the run that stores every variable
    /// jointly from the start (as the belief did before it kept them
    /// apart), and the unseen ones stay apart.
    #[test]
    fn never_seen_variables_change_no_number() -> TestResult {
        let run = |joint: bool| -> Result<GaussianBelief> {
            let mut rng = rand::rngs::StdRng::seed_from_u64(11);
            let mut belief = GaussianBelief::new();
            for key in std::iter::once(state(0)).chain((0..32).map(landmark)) {
                let (mean, cov) = (vec2(&mut rng), random_spd(2, &mut rng));
                belief.add_independent(key, mean, &cov)?;
                if joint {
                    belief.attach(&[key]);
                }
            }
            for k in 1..=10u32 {
                let mut pairs = vec![(state(k - 1), state(k)), (state(k), landmark(k % 4))];
                if k >= 5 {
                    pairs.push((landmark(20), state(k)));
                }
                if k >= 6 {
                    pairs.push((state(k), landmark(40)));
                }
                let mut factors = FactorGraph::new();
                for (a, b) in pairs {
                    let mean = vec![vec2(&mut rng), vec2(&mut rng)];
                    factors.add(GaussianPrior::from_covariance(
                        vec![a, b],
                        mean,
                        random_spd(4, &mut rng),
                    )?);
                }
                let mut new = Values::new();
                new.insert(state(k), vec2(&mut rng));
                if k == 6 {
                    new.insert(landmark(40), vec2(&mut rng));
                }
                let mut gone = vec![state(k - 1)];
                if k == 7 {
                    gone.push(landmark(30));
                }
                belief.update(factors, new, &gone, &mut Solver::default())?;
            }
            Ok(belief)
        };
        let (apart, joint) = (run(false)?, run(true)?);
        let keys: Vec<Key> = joint.values().keys().collect();
        assert_eq!(keys.len(), 1 + 32 - 1 + 1);
        assert_eq!(apart.values(), joint.values());
        assert_eq!(apart.joint_marginal(&keys)?, joint.joint_marginal(&keys)?);
        assert_eq!(apart.dim(), joint.dim());
        // Seen: 0..4, 20 and 40; the other 26 of the 32 stay apart.
        assert_eq!(apart.detached.len(), 26);
        assert_eq!(apart.cov.nrows(), 2 * (1 + 4 + 1 + 1));
        Ok(())
    }

    /// A draw of joint and detached variables, interleaved, is the draw of
    /// the whole joint marginal's Cholesky factor, bit for bit.
    #[test]
    fn a_blockwise_draw_is_the_whole_factor_draw() -> TestResult {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let mut belief = GaussianBelief::new();
        let keys: Vec<Key> = (0..6).map(Key::Object).collect();
        for &key in &keys {
            let cov = random_spd(3, &mut rng);
            belief.add_independent(key, Value::Pose(Pose2::new(0.0, 0.0, 0.0)), &cov)?;
        }
        // Objects 1 and 4 become joint (correlated by one measurement).
        let mut factors = FactorGraph::new();
        factors.add(RelativePose::new(
            Key::Object(1),
            Key::Object(4),
            Pose2::new(1.0, 0.5, 0.2),
            [0.1, 0.2, 0.05],
        ));
        belief.update(factors, Values::new(), &[], &mut Solver::default())?;
        assert_eq!(belief.detached.len(), 4);
        let order = [keys[3], keys[1], keys[0], keys[4], keys[5]];
        let got = belief.sample_deviation(&order, &mut rand::rngs::StdRng::seed_from_u64(9))?;
        let l = belief
            .joint_marginal(&order)?
            .cholesky()
            .ok_or("not positive definite")?
            .l();
        let mut draws = rand::rngs::StdRng::seed_from_u64(9);
        let z = DVector::from_fn(15, |_, _| StandardNormal.sample(&mut draws));
        assert_eq!(got, l * z);
        Ok(())
    }

    /// Poses with noise-free measurements: batch and filter linearise at
    /// the same (true) point, so even the nonlinear problem agrees.
    #[test]
    fn filtering_matches_batch_on_consistent_pose_measurements() -> TestResult {
        let truth: Vec<Pose2> = (0..8)
            .map(|k| Pose2::new(k as f64, 0.3 * (k as f64).sin(), 0.2 * k as f64))
            .collect();
        let landmark = Pose2::new(3.0, 4.0, 1.0);
        let sigmas = [0.1, 0.2, 0.05];
        let mut belief = GaussianBelief::new();
        let mut batch = FactorGraph::new();
        let mut batch_values = Values::new();
        let prior_cov = DMatrix::from_diagonal(&DVector::from_vec(vec![0.01, 0.01, 0.001]));
        belief.add_independent(Key::Robot(0), Value::Pose(truth[0]), &prior_cov)?;
        batch.add(PosePrior::new(
            Key::Robot(0),
            truth[0],
            [0.1, 0.1, 0.001f64.sqrt()],
        ));
        batch_values.insert(Key::Robot(0), Value::Pose(truth[0]));
        let far = DMatrix::from_diagonal(&DVector::from_vec(vec![4.0, 4.0, 0.25]));
        belief.add_independent(Key::Object(1), Value::Pose(landmark), &far)?;
        batch.add(PosePrior::new(Key::Object(1), landmark, [2.0, 2.0, 0.5]));
        batch_values.insert(Key::Object(1), Value::Pose(landmark));
        let mut solver = Solver::default();
        for k in 1..truth.len() as u32 {
            let (a, b) = (truth[k as usize - 1], truth[k as usize]);
            let odometry =
                RelativePose::new(Key::Robot(k - 1), Key::Robot(k), a.between(&b), sigmas);
            let seen =
                RelativePose::new(Key::Robot(k), Key::Object(1), b.between(&landmark), sigmas);
            let mut factors = FactorGraph::new();
            factors.add(odometry);
            factors.add(seen);
            batch.add(RelativePose::new(
                Key::Robot(k - 1),
                Key::Robot(k),
                a.between(&b),
                sigmas,
            ));
            batch.add(RelativePose::new(
                Key::Robot(k),
                Key::Object(1),
                b.between(&landmark),
                sigmas,
            ));
            let mut new = Values::new();
            // Start away from the truth: the local solve must converge.
            new.insert(Key::Robot(k), Value::Pose(b.retract(&[0.2, -0.1, 0.05])));
            batch_values.insert(Key::Robot(k), Value::Pose(b));
            belief.update(factors, new, &[Key::Robot(k - 1)], &mut solver)?;
        }
        Solver::default().optimize(&batch, &mut batch_values)?;
        let last = Key::Robot(truth.len() as u32 - 1);
        let kept = [last, Key::Object(1)];
        let joint = Solver::default().joint_marginal(&batch, &batch_values, &kept)?;
        let filtered = belief.joint_marginal(&kept)?;
        assert!(
            (&joint - &filtered).abs().max() < 1e-8 * joint.abs().max(),
            "batch {joint} vs filtered {filtered}"
        );
        let d = belief.values().pose(last)?.local(&truth[truth.len() - 1]);
        assert!(d.iter().all(|v| v.abs() < 1e-8), "{d:?}");
        Ok(())
    }

    /// The Laplace evidence of a linear-Gaussian update is exact:
    /// differences between priors equal those of ln N(z; μ, P + R).
    #[test]
    fn update_evidence_is_the_marginal_likelihood_for_linear_factors() -> TestResult {
        let key = Key::Robot(0);
        let z = DVector::from_row_slice(&[0.7, -0.2]);
        let r = DMatrix::from_row_slice(2, 2, &[0.3, 0.05, 0.05, 0.2]);
        let exact = |mu: &DVector<f64>,
                     p: &DMatrix<f64>|
         -> std::result::Result<f64, Box<dyn std::error::Error>> {
            let c = p + &r;
            let e = &z - mu;
            let q = (e.transpose() * c.clone().try_inverse().ok_or("try_inverse() is None")? * &e)
                [(0, 0)];
            Ok(-0.5 * (q + c.determinant().ln()))
        };
        let mut got = Vec::new();
        let mut want = Vec::new();
        for (mu, p) in [
            (
                DVector::from_row_slice(&[0.0, 0.0]),
                DMatrix::identity(2, 2),
            ),
            (
                DVector::from_row_slice(&[1.5, 0.4]),
                DMatrix::from_row_slice(2, 2, &[0.5, -0.1, -0.1, 2.0]),
            ),
        ] {
            let mut belief = GaussianBelief::new();
            belief.add_independent(key, Value::Vector(mu.clone()), &p)?;
            let mut factors = FactorGraph::new();
            factors.add(GaussianPrior::from_covariance(
                vec![key],
                vec![Value::Vector(z.clone())],
                r.clone(),
            )?);
            let update = belief.update(factors, Values::new(), &[], &mut Solver::default())?;
            got.push(update.ln_evidence);
            want.push(exact(&mu, &p)?);
        }
        assert!(
            ((got[0] - got[1]) - (want[0] - want[1])).abs() < 1e-10,
            "{got:?} vs {want:?}"
        );
        Ok(())
    }

    #[test]
    fn a_failed_update_leaves_the_belief_unchanged() -> TestResult {
        let mut belief = GaussianBelief::new();
        let cov = DMatrix::identity(3, 3);
        belief.add_independent(Key::Robot(0), Value::Pose(Pose2::new(0.0, 0.0, 0.0)), &cov)?;
        let before = (
            belief.values().clone(),
            belief.joint_marginal(&[Key::Robot(0)])?,
        );
        let mut factors = FactorGraph::new();
        factors.add(RelativePose::new(
            Key::Robot(0),
            Key::Object(9),
            Pose2::new(1.0, 0.0, 0.0),
            [0.1, 0.1, 0.1],
        ));
        let err = belief
            .update(factors, Values::new(), &[], &mut Solver::default())
            .unwrap_err();
        assert!(
            err.to_string().contains("neither in the belief nor new"),
            "{err}"
        );
        let err = belief
            .update(
                FactorGraph::new(),
                Values::new(),
                &[Key::Robot(4)],
                &mut Solver::default(),
            )
            .unwrap_err();
        assert!(err.to_string().contains("cannot marginalise"), "{err}");
        // A solve that fails (a non-finite measurement) changes nothing.
        let mut factors = FactorGraph::new();
        factors.add(RelativePose::new(
            Key::Robot(0),
            Key::Robot(1),
            Pose2::new(f64::NAN, 0.0, 0.0),
            [0.1, 0.1, 0.1],
        ));
        let mut new = Values::new();
        new.insert(Key::Robot(1), Value::Pose(Pose2::new(1.0, 0.0, 0.0)));
        assert!(belief
            .update(factors, new, &[Key::Robot(0)], &mut Solver::default())
            .is_err());
        let err = belief
            .update(
                FactorGraph::new(),
                Values::new(),
                &[Key::Robot(0), Key::Robot(0)],
                &mut Solver::default(),
            )
            .unwrap_err();
        assert!(err.to_string().contains("twice"), "{err}");
        assert_eq!(belief.values(), &before.0);
        assert_eq!(belief.dim(), 3);
        assert_eq!(belief.joint_marginal(&[Key::Robot(0)])?, before.1);
        assert!(belief
            .add_independent(Key::Robot(0), Value::Pose(Pose2::new(0.0, 0.0, 0.0)), &cov)
            .is_err());
        Ok(())
    }
}
