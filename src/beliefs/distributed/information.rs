//! A Gaussian over stacked SE(2) pose blocks in information form, written
//! about a point: p(x) ∝ exp(−½ δᵀΛδ + ηᵀδ) with δ = x ⊖ point (the
//! additive chart of [`Pose2::retract`], yaw differences wrapped).
//!
//! This is the form the distributed belief (4.22) needs: factors from other
//! robots (ξ of (4.30)) multiply by adding Λ and η, and divide out by
//! subtracting them, and robot poses are marginalised by a Schur complement.
//! Writing every factor about its own point keeps the yaw of an object in
//! one branch whatever the sender's: [`PoseInformation::absorb`] re-expresses
//! a factor at the receiver's point (δ' = δ + (point ⊖ point'), so η' = η − Λd),
//! which in the linear-Gaussian case is exact.

use crate::graph::{Key, Linearized, Value, Values};
use crate::math::geometry::Pose2;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};

/// Information-form Gaussian over pose blocks (3 rows each), about `point`.
/// Serialised as its keys, point, the upper triangle of Λ row by row and
/// η; reading one back checks every size and value
/// ([`PoseInformation::from_parts`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "WireInformation", into = "WireInformation")]
pub struct PoseInformation {
    keys: Vec<Key>,
    point: Vec<Pose2>,
    info: DMatrix<f64>,
    gradient: DVector<f64>,
}

impl Default for PoseInformation {
    fn default() -> Self {
        Self::new()
    }
}

impl PoseInformation {
    /// No blocks.
    pub fn new() -> Self {
        Self {
            keys: Vec::new(),
            point: Vec::new(),
            info: DMatrix::zeros(0, 0),
            gradient: DVector::zeros(0),
        }
    }

    /// From its parts; an error when the sizes disagree or Λ is not
    /// symmetric and finite (what a received message must satisfy).
    pub fn from_parts(
        keys: Vec<Key>,
        point: Vec<Pose2>,
        info: DMatrix<f64>,
        gradient: DVector<f64>,
    ) -> Result<Self> {
        let n = 3 * keys.len();
        let mut sorted = keys.clone();
        sorted.sort();
        sorted.dedup();
        if point.len() != keys.len()
            || info.shape() != (n, n)
            || gradient.len() != n
            || sorted.len() != keys.len()
        {
            return Err(Error::invalid(
                "information factor",
                format!(
                    "expected {} distinct keys, as many points, a {n}×{n} information \
                     matrix and {n} gradient entries",
                    keys.len()
                ),
            ));
        }
        let asymmetric = (0..n).any(|i| (0..i).any(|j| info[(i, j)] != info[(j, i)]));
        let finite = info.iter().chain(gradient.iter()).all(|v| v.is_finite())
            && point
                .iter()
                .all(|p| p.to_array().iter().all(|v| v.is_finite()));
        if asymmetric || !finite {
            return Err(Error::invalid(
                "information factor",
                "expected a finite symmetric information matrix and finite entries",
            ));
        }
        Ok(Self {
            keys,
            point,
            info,
            gradient,
        })
    }

    pub fn keys(&self) -> &[Key] {
        &self.keys
    }
    pub fn point(&self) -> &[Pose2] {
        &self.point
    }
    pub fn info(&self) -> &DMatrix<f64> {
        &self.info
    }
    pub fn gradient(&self) -> &DVector<f64> {
        &self.gradient
    }
    pub fn dim(&self) -> usize {
        self.info.nrows()
    }

    pub fn index(&self, key: Key) -> Option<usize> {
        self.keys.iter().position(|k| *k == key)
    }

    pub fn contains(&self, key: Key) -> bool {
        self.index(key).is_some()
    }

    fn block(&self, key: Key) -> Result<usize> {
        self.index(key)
            .map(|i| 3 * i)
            .ok_or_else(|| Error::invalid("information factor", format!("no block for {key}")))
    }

    /// The point as [`Values`] (for linearising factors there).
    pub fn values(&self) -> Values {
        let mut values = Values::new();
        for (k, p) in self.keys.iter().zip(&self.point) {
            values.insert(*k, Value::Pose(*p));
        }
        values
    }

    /// The point of one block.
    pub fn pose(&self, key: Key) -> Result<Pose2> {
        Ok(self.point[self.block(key)? / 3])
    }

    /// Appends a block with no information (a flat factor) at `point`.
    pub fn add_block(&mut self, key: Key, point: Pose2) -> Result<()> {
        if self.contains(key) {
            return Err(Error::invalid(
                "information factor",
                format!("{key} is there already"),
            ));
        }
        let n = self.dim();
        self.info = self.info.clone().resize(n + 3, n + 3, 0.0);
        self.gradient = self.gradient.clone().resize_vertically(n + 3, 0.0);
        self.keys.push(key);
        self.point.push(point);
        Ok(())
    }

    /// Multiplies by the prior N(mean, cov) on `key`: Λ₀ = cov⁻¹ and,
    /// about the point, η += −Λ₀ (point ⊖ mean).
    pub fn add_prior(&mut self, key: Key, mean: &Pose2, cov: &DMatrix<f64>) -> Result<()> {
        self.multiply_prior(key, mean, cov, 1.0)
    }

    /// Divides the prior N(mean, cov) on `key` out (ξ of (4.30)).
    pub fn remove_prior(&mut self, key: Key, mean: &Pose2, cov: &DMatrix<f64>) -> Result<()> {
        self.multiply_prior(key, mean, cov, -1.0)
    }

    fn multiply_prior(
        &mut self,
        key: Key,
        mean: &Pose2,
        cov: &DMatrix<f64>,
        sign: f64,
    ) -> Result<()> {
        let i = self.block(key)?;
        let lambda = cov.clone().try_inverse().ok_or_else(|| {
            Error::numerical("pose prior", format!("the covariance of {key} is singular"))
        })?;
        let d = DVector::from_column_slice(&mean.local(&self.point[i / 3]));
        let g = -(&lambda * d);
        let mut view = self.info.view_mut((i, i), (3, 3));
        view += sign * &lambda;
        let mut gv = self.gradient.rows_mut(i, 3);
        gv += sign * g;
        Ok(())
    }

    /// Multiplies by the linearised factor exp(−½‖r + Σ J_k δ_k‖²) over
    /// `keys` (its whitened residual at the point and Jacobians):
    /// Λ += JᵀJ, η += −Jᵀr.
    pub fn add_linearized(&mut self, keys: &[Key], lin: &Linearized) -> Result<()> {
        let blocks: Vec<usize> = keys.iter().map(|k| self.block(*k)).collect::<Result<_>>()?;
        for (a, ja) in blocks.iter().zip(&lin.jacobians) {
            let g = -(ja.transpose() * &lin.residual);
            let mut gv = self.gradient.rows_mut(*a, 3);
            gv += g;
            for (b, jb) in blocks.iter().zip(&lin.jacobians) {
                let mut view = self.info.view_mut((*a, *b), (3, 3));
                view += ja.transpose() * jb;
            }
        }
        Ok(())
    }

    /// Multiplies (`sign` = 1) or divides (−1) by `other`, re-expressed at
    /// this point: every key of `other` must have a block here.
    pub fn absorb(&mut self, other: &PoseInformation, sign: f64) -> Result<()> {
        let blocks: Vec<usize> = other
            .keys
            .iter()
            .map(|k| self.block(*k))
            .collect::<Result<_>>()?;
        // d = other's point ⊖ ... : δ_other = (this point ⊖ other's point) + δ.
        let mut d = DVector::zeros(other.dim());
        for (j, &b) in blocks.iter().enumerate() {
            let local = other.point[j].local(&self.point[b / 3]);
            d.rows_mut(3 * j, 3).copy_from_slice(&local);
        }
        let g = &other.gradient - &other.info * d;
        for (j, &a) in blocks.iter().enumerate() {
            let mut gv = self.gradient.rows_mut(a, 3);
            gv += sign * g.rows(3 * j, 3);
            for (l, &b) in blocks.iter().enumerate() {
                let mut view = self.info.view_mut((a, b), (3, 3));
                view += sign * other.info.view((3 * j, 3 * l), (3, 3));
            }
        }
        Ok(())
    }

    /// The chart offset of the mean, Λ⁻¹η; an error when Λ is not positive
    /// definite (the belief has no proper mean).
    pub fn offset(&self) -> Result<DVector<f64>> {
        let chol = self.cholesky()?;
        Ok(chol.solve(&self.gradient))
    }

    fn cholesky(&self) -> Result<nalgebra::Cholesky<f64, nalgebra::Dyn>> {
        self.info.clone().cholesky().ok_or_else(|| {
            Error::numerical(
                "information-form belief",
                "the information matrix is not positive definite",
            )
        })
    }

    /// The mean, block by block.
    pub fn mean(&self) -> Result<Vec<Pose2>> {
        let delta = self.offset()?;
        Ok(self.retracted(&delta))
    }

    /// The point moved by a chart offset, block by block.
    pub fn retracted(&self, delta: &DVector<f64>) -> Vec<Pose2> {
        self.point
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let d = [delta[3 * i], delta[3 * i + 1], delta[3 * i + 2]];
                let q = p.retract(&d);
                Pose2::new(q.x, q.y, q.yaw)
            })
            .collect()
    }

    /// Re-expresses the same Gaussian about `point` (one pose per block):
    /// η ← η − Λ (point ⊖ old point).
    pub fn move_to(&mut self, point: &[Pose2]) -> Result<()> {
        if point.len() != self.keys.len() {
            return Err(Error::invalid(
                "information factor",
                "expected one pose per block",
            ));
        }
        let mut d = DVector::zeros(self.dim());
        for (i, (old, new)) in self.point.iter().zip(point).enumerate() {
            d.rows_mut(3 * i, 3).copy_from_slice(&old.local(new));
        }
        self.gradient -= &self.info * d;
        self.point = point.to_vec();
        Ok(())
    }

    /// Moves the point to the mean (η = 0 there).
    pub fn recenter(&mut self) -> Result<()> {
        let mean = self.mean()?;
        self.move_to(&mean)
    }

    /// Integrates `key` out (the Schur complement of its block).
    pub fn marginalize(&mut self, key: Key) -> Result<()> {
        let i = self.block(key)?;
        let n = self.dim();
        let keep: Vec<usize> = (0..n).filter(|r| *r < i || *r >= i + 3).collect();
        let laa = self.info.view((i, i), (3, 3)).clone_owned();
        let inv = laa.try_inverse().ok_or_else(|| {
            Error::numerical("marginalisation", format!("the block of {key} is singular"))
        })?;
        let lba = DMatrix::from_fn(keep.len(), 3, |r, c| self.info[(keep[r], i + c)]);
        let lbb = DMatrix::from_fn(keep.len(), keep.len(), |r, c| self.info[(keep[r], keep[c])]);
        let gb = DVector::from_fn(keep.len(), |r, _| self.gradient[keep[r]]);
        let ga = self.gradient.rows(i, 3).clone_owned();
        let k = &lba * &inv;
        let mut info = lbb - &k * lba.transpose();
        // Symmetrise what rounding left.
        info = (&info + info.transpose()) * 0.5;
        self.gradient = gb - k * ga;
        self.info = info;
        let b = i / 3;
        self.keys.remove(b);
        self.point.remove(b);
        Ok(())
    }

    /// The marginal over `keys` (every other block integrated out).
    pub fn marginal(&self, keys: &[Key]) -> Result<PoseInformation> {
        let mut out = self.clone();
        for k in self.keys.iter().filter(|k| !keys.contains(k)) {
            out.marginalize(*k)?;
        }
        Ok(out)
    }

    /// The covariance of the blocks `keys`, stacked in that order (columns
    /// of Λ⁻¹ by one Cholesky solve).
    pub fn covariance(&self, keys: &[Key]) -> Result<DMatrix<f64>> {
        Ok(self.mean_and_covariance(keys)?.1)
    }

    /// The mean and the covariance of the blocks `keys` from one Cholesky
    /// factorisation (what a weight integral over ψ needs).
    pub fn mean_and_covariance(&self, keys: &[Key]) -> Result<(Vec<Pose2>, DMatrix<f64>)> {
        let chol = self.cholesky()?;
        let rows: Vec<usize> = keys
            .iter()
            .map(|k| self.block(*k))
            .collect::<Result<Vec<_>>>()?
            .into_iter()
            .flat_map(|b| b..b + 3)
            .collect();
        let mut e = DMatrix::zeros(self.dim(), rows.len());
        for (c, r) in rows.iter().enumerate() {
            e[(*r, c)] = 1.0;
        }
        let cols = chol.solve(&e);
        let cov = DMatrix::from_fn(rows.len(), rows.len(), |a, b| cols[(rows[a], b)]);
        Ok((self.retracted(&chol.solve(&self.gradient)), cov))
    }

    /// Every block's mean and 3×3 marginal covariance (one inverse of Λ).
    pub fn block_marginals(&self) -> Result<Vec<(Key, Pose2, DMatrix<f64>)>> {
        let chol = self.cholesky()?;
        let mean = self.retracted(&chol.solve(&self.gradient));
        let inv = chol.inverse();
        Ok(self
            .keys
            .iter()
            .enumerate()
            .map(|(i, k)| (*k, mean[i], inv.view((3 * i, 3 * i), (3, 3)).clone_owned()))
            .collect())
    }

    /// ln |Λ|.
    pub fn ln_det(&self) -> Result<f64> {
        let chol = self.cholesky()?;
        Ok(2.0 * chol.l().diagonal().iter().map(|v| v.ln()).sum::<f64>())
    }

    /// ½ (δ − m)ᵀ Λ (δ − m) with m = Λ⁻¹η: the Gaussian's quadratic form
    /// at the chart offset `delta`.
    pub fn half_mahalanobis(&self, delta: &DVector<f64>) -> Result<f64> {
        let m = self.offset()?;
        let e = delta - m;
        Ok(0.5 * (e.transpose() * &self.info * e)[(0, 0)])
    }
}

#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct WireInformation {
    keys: Vec<Key>,
    point: Vec<Pose2>,
    info_upper: Vec<f64>,
    gradient: Vec<f64>,
}

impl From<PoseInformation> for WireInformation {
    fn from(p: PoseInformation) -> Self {
        let n = p.dim();
        let info_upper = (0..n)
            .flat_map(|i| (i..n).map(move |j| (i, j)))
            .map(|(i, j)| p.info[(i, j)])
            .collect();
        Self {
            keys: p.keys,
            point: p.point,
            info_upper,
            gradient: p.gradient.iter().copied().collect(),
        }
    }
}

impl TryFrom<WireInformation> for PoseInformation {
    type Error = Error;
    fn try_from(w: WireInformation) -> Result<Self> {
        let n = 3 * w.keys.len();
        if w.info_upper.len() != n * (n + 1) / 2 {
            return Err(Error::invalid(
                "information factor",
                format!(
                    "expected {} upper-triangle entries for {} keys, got {}",
                    n * (n + 1) / 2,
                    w.keys.len(),
                    w.info_upper.len()
                ),
            ));
        }
        let mut info = DMatrix::zeros(n, n);
        let mut entries = w.info_upper.iter();
        for i in 0..n {
            for j in i..n {
                let v = entries.next().copied().unwrap_or(f64::NAN);
                info[(i, j)] = v;
                info[(j, i)] = v;
            }
        }
        Self::from_parts(w.keys, w.point, info, DVector::from_vec(w.gradient))
    }
}
