//! The logistic-Gaussian distribution LG(μ, Σ) on the simplex (6.16): λ is
//! LG(μ, Σ) when its logit lλ (6.14) is N(μ, Σ).
//!
//! Its moments and its differential entropy have no closed form; they are
//! Gaussian expectations of the log-normaliser and of the softmax, computed
//! by deterministic quadrature whose scheme and order adapt to Σ
//! ([`super::gaussian_softmax`]).

use crate::math::simplex::gaussian_softmax::{GaussianSoftmax, Quantity};
use crate::math::simplex::{inverse_logit_into, logit_into, max_with_zero};
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Default upper bound on the number of integrand evaluations for m ≥ 3.
pub const DEFAULT_NODE_BUDGET: usize = 1 << 18;
/// Budget of the fast mode for planning ([`LogisticGaussian::for_planning`]).
pub const PLANNING_NODE_BUDGET: usize = 1 << 12;

/// A logistic-Gaussian LG(μ, Σ) over m-class probability vectors, with
/// μ = E(lλ) ∈ R^{m−1} and Σ = Cov(lλ) positive definite.
#[derive(Debug, Clone)]
pub struct LogisticGaussian {
    mean: Vec<f64>,
    cov: DMatrix<f64>,
    chol_lower: DMatrix<f64>,
    ln_det: f64,
    /// Eigen-axes of Σ: (standard deviation, unit direction), largest first.
    axes: Vec<(f64, Vec<f64>)>,
    node_budget: usize,
}

impl LogisticGaussian {
    /// LG(μ, Σ). `cov` must be (m−1)×(m−1), symmetric and positive definite.
    pub fn new(mean: Vec<f64>, cov: DMatrix<f64>) -> Result<Self> {
        let d = mean.len();
        if d == 0 {
            return Err(Error::invalid("mean", "needs m − 1 ≥ 1 entries"));
        }
        if cov.nrows() != d || cov.ncols() != d {
            return Err(Error::invalid(
                "cov",
                format!("expected {d}×{d}, got {}×{}", cov.nrows(), cov.ncols()),
            ));
        }
        if mean.iter().chain(cov.iter()).any(|v| !v.is_finite()) {
            return Err(Error::invalid("mean/cov", "entries must be finite"));
        }
        let asym = (&cov - cov.transpose()).abs().max();
        if asym > 1e-9 * cov.abs().max().max(1.0) {
            return Err(Error::invalid(
                "cov",
                format!("not symmetric (max |Σ − Σᵀ| = {asym:e})"),
            ));
        }
        let sym = (&cov + cov.transpose()) * 0.5;
        let chol = sym
            .clone()
            .cholesky()
            .ok_or_else(|| Error::numerical("cov", "not positive definite"))?;
        let chol_lower = chol.l();
        let ln_det = 2.0 * chol_lower.diagonal().iter().map(|v| v.ln()).sum::<f64>();
        let eig = sym.clone().symmetric_eigen();
        let mut axes: Vec<(f64, Vec<f64>)> = (0..d)
            .map(|i| {
                (
                    eig.eigenvalues[i].max(0.0).sqrt(),
                    eig.eigenvectors.column(i).iter().copied().collect(),
                )
            })
            .collect();
        axes.sort_by(|a, b| b.0.total_cmp(&a.0));
        Ok(Self {
            mean,
            cov: sym,
            chol_lower,
            ln_det,
            axes,
            node_budget: DEFAULT_NODE_BUDGET,
        })
    }

    /// LG(μ, Σ) with Σ given as rows (as in the JSON formats).
    pub fn from_rows(mean: Vec<f64>, cov: &[Vec<f64>]) -> Result<Self> {
        let d = mean.len();
        if cov.len() != d || cov.iter().any(|r| r.len() != d) {
            return Err(Error::invalid(
                "cov",
                format!("expected {d} rows of {d} entries"),
            ));
        }
        Self::new(mean, DMatrix::from_fn(d, d, |i, j| cov[i][j]))
    }

    /// Sets the maximal number of tensor quadrature nodes used for m ≥ 3
    /// (default [`DEFAULT_NODE_BUDGET`]); smaller is faster and less accurate.
    pub fn with_node_budget(mut self, budget: usize) -> Self {
        self.node_budget = budget.max(1);
        self
    }

    /// The fast mode for planning, which evaluates H(λ) millions of times:
    /// the quadrature budget drops to [`PLANNING_NODE_BUDGET`] evaluations.
    /// Error of H (tested): m = 2 unchanged (< 1e-8, the line scheme is
    /// cheap); m = 3 < 1e-5 for eigenvalues ≤ 3; m = 5 < 5e-6 for
    /// eigenvalues ≤ 1 and < 1e-3 for eigenvalues ≤ 3.
    pub fn for_planning(self) -> Self {
        self.with_node_budget(PLANNING_NODE_BUDGET)
    }

    /// Number of classes m.
    pub fn num_classes(&self) -> usize {
        self.mean.len() + 1
    }

    /// E(lλ) = μ.
    pub fn mean_logit(&self) -> &[f64] {
        &self.mean
    }

    /// Cov(lλ) = Σ.
    pub fn cov_logit(&self) -> &DMatrix<f64> {
        &self.cov
    }

    /// ln of the pdf (6.16) at the probability vector `lambda` (m entries),
    /// w.r.t. the first m−1 coordinates: ln N(lλ; μ, Σ) − Σ_i ln λ_i.
    /// −∞ on the boundary of the simplex.
    pub fn ln_pdf(&self, lambda: &[f64]) -> f64 {
        if lambda.len() != self.num_classes() {
            return f64::NAN;
        }
        if lambda.iter().any(|&v| v <= 0.0) {
            return f64::NEG_INFINITY;
        }
        let mut l = Vec::with_capacity(self.mean.len());
        logit_into(lambda, &mut l);
        self.ln_pdf_logit(&l) - lambda.iter().map(|v| v.ln()).sum::<f64>()
    }

    /// The pdf (6.16).
    pub fn pdf(&self, lambda: &[f64]) -> f64 {
        self.ln_pdf(lambda).exp()
    }

    /// ln N(lλ; μ, Σ), the Gaussian log-density of the logit (NaN for a
    /// vector of the wrong length).
    pub fn ln_pdf_logit(&self, llambda: &[f64]) -> f64 {
        let d = self.mean.len();
        if llambda.len() != d {
            return f64::NAN;
        }
        let r = DVector::from_iterator(d, llambda.iter().zip(&self.mean).map(|(a, b)| a - b));
        let w = self
            .chol_lower
            .solve_lower_triangular(&r)
            .unwrap_or_else(|| DVector::from_element(d, f64::NAN));
        -0.5 * (d as f64 * (2.0 * std::f64::consts::PI).ln() + self.ln_det + w.norm_squared())
    }

    /// A sample lλ ~ N(μ, Σ).
    pub fn sample_logit<R: Rng + ?Sized>(&self, rng: &mut R) -> Vec<f64> {
        let d = self.mean.len();
        let z = DVector::from_fn(d, |_, _| StandardNormal.sample(rng));
        let x = &self.chol_lower * z;
        x.iter().zip(&self.mean).map(|(a, b)| a + b).collect()
    }

    /// A sample λ ~ LG(μ, Σ): the inverse logit of [`Self::sample_logit`].
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> Vec<f64> {
        let l = self.sample_logit(rng);
        let mut p = vec![0.0; l.len() + 1];
        inverse_logit_into(&l, &mut p);
        p
    }

    /// H(lλ) = ½ ln((2πe)^{m−1} |Σ|), the entropy of the Gaussian logit, the
    /// first term of (6.78).
    pub fn logit_entropy(&self) -> f64 {
        let d = self.mean.len() as f64;
        0.5 * (d * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln() + self.ln_det)
    }

    /// E[ln(1 + Σ_j e^{lλ_j})], the expected log-normaliser of (6.78).
    pub fn expected_log_normaliser(&self) -> f64 {
        let mut out = [0.0];
        self.quadrature()
            .expectation(Quantity::LogNormaliser, &mut out);
        out[0]
    }

    fn quadrature(&self) -> GaussianSoftmax<'_> {
        GaussianSoftmax {
            mean: &self.mean,
            axes: &self.axes,
            budget: self.node_budget,
        }
    }

    /// The quadrature scheme used for the entropy at this Σ (diagnostics).
    pub fn quadrature_scheme(&self) -> String {
        self.quadrature().describe(Quantity::LogNormaliser)
    }

    /// Differential entropy H(λ), Lemma 6.4.1 (6.78) with the factor m of (6.86):
    /// `H(λ) = H(lλ) + Σ_i E(lλ_i) − m·E[ln(1 + Σ_j e^{lλ_j})]`.
    ///
    /// Accuracy (absolute error of H, tested against independent references):
    /// - m = 2: < 1e-8 for every σ² ≤ 10³ and |μ| ≤ 50 (line scheme);
    /// - m = 3: < 1e-6 for every eigenvalue of Σ ≤ 10³ and |μ| ≤ 50 (tensor
    ///   rule up to eigenvalues ≈ 30, nested rule beyond);
    /// - m = 4, 5: < 1e-6 while every eigenvalue of Σ is ≤ 3; beyond, the
    ///   tensor rule is limited by its budget: at Σ = 10·I and 100·I (m = 5)
    ///   it agrees with 4·10⁶-sample Monte Carlo within the standard error
    ///   (2.5e-3 and 1e-2), so the 1e-6 target is not met there.
    pub fn entropy(&self) -> f64 {
        let m = self.num_classes() as f64;
        self.logit_entropy() + self.mean.iter().sum::<f64>() - m * self.expected_log_normaliser()
    }

    /// Upper bound (6.87) of Lemma 6.4.2:
    /// `H(λ) ≤ H(lλ) + Σ_i E(lλ_i) − m·max(0, max_i E(lλ_i))`,
    /// from `ln(1 + Σ e^{x_j}) ≥ max(0, max_j x_j)` and Jensen.
    pub fn entropy_upper_bound(&self) -> f64 {
        let m = self.num_classes() as f64;
        let max_mean = max_with_zero(&self.mean);
        self.logit_entropy() + self.mean.iter().sum::<f64>() - m * max_mean
    }

    /// A proved lower bound on H(λ); it replaces the printed (6.88), which
    /// fails (docs/design.md#errata):
    /// `H(λ) ≥ H(lλ) + Σ_i μ_i − m·[ln m + max(0, max_i μ_i) + Σ_i √(Σ_ii / 2π)]`.
    ///
    /// Proof: `ln(1 + Σ_j e^{x_j}) ≤ ln m + max(0, max_j x_j)` (each of the m
    /// terms is at most the largest). With x_j = μ_j + y_j,
    /// `max(0, max_j x_j) ≤ max(0, max_j μ_j) + max_j y_j⁺ ≤ max(0, max_j μ_j) + Σ_j y_j⁺`,
    /// and `E[y_j⁺] = √(Σ_jj / 2π)` for y_j ~ N(0, Σ_jj). Substitute into (6.86).
    pub fn entropy_lower_bound(&self) -> f64 {
        let m = self.num_classes() as f64;
        let max_mean = max_with_zero(&self.mean);
        let spread: f64 = (0..self.mean.len())
            .map(|i| (self.cov[(i, i)] / (2.0 * std::f64::consts::PI)).sqrt())
            .sum();
        self.logit_entropy() + self.mean.iter().sum::<f64>() - m * (m.ln() + max_mean + spread)
    }

    /// E(λ), the expected probability vector (by quadrature).
    pub fn expected_lambda(&self) -> Vec<f64> {
        self.moments().0
    }

    /// E(λ) and Cov(λ) (m×m) of LG(μ, Σ) (6.16), by quadrature: λ is the
    /// inverse logit (6.79) of lλ ~ N(μ, Σ).
    pub fn moments(&self) -> (Vec<f64>, DMatrix<f64>) {
        let m = self.num_classes();
        let mut out = vec![0.0; Quantity::Moments.len(m)];
        self.quadrature().expectation(Quantity::Moments, &mut out);
        let mean = out[..m].to_vec();
        let mut cov = DMatrix::<f64>::zeros(m, m);
        for i in 0..m {
            for j in 0..=i {
                let c = out[m + i * m + j] - mean[i] * mean[j];
                cov[(i, j)] = c;
                cov[(j, i)] = c;
            }
        }
        (mean, cov)
    }
}

#[cfg(test)]
mod tests {
    use crate::TestResult;

    use super::*;
    use crate::math::simplex::log_normaliser;
    use crate::math::simplex::quadrature::composite_legendre;
    use proptest::prelude::*;
    use rand::SeedableRng;

    /// Plain tensor Gauss–Hermite of a fixed order on the Cholesky factor,
    /// without pruning: an implementation independent of the library's.
    pub(super) fn plain_tensor_reference(mean: &[f64], cov: &DMatrix<f64>, order: usize) -> f64 {
        let d = mean.len();
        let l = cov.clone().cholesky().unwrap().l();
        let rule = crate::math::simplex::quadrature::gauss_hermite(order);
        let mut idx = vec![0usize; d];
        let mut acc = 0.0;
        loop {
            let z = DVector::from_iterator(d, idx.iter().map(|&i| rule.nodes[i]));
            let w: f64 = idx.iter().map(|&i| rule.weights[i]).product();
            let x: Vec<f64> = (&l * z).iter().zip(mean).map(|(a, b)| a + b).collect();
            acc += w * log_normaliser(&x);
            let mut k = 0;
            while k < d {
                idx[k] += 1;
                if idx[k] < order {
                    break;
                }
                idx[k] = 0;
                k += 1;
            }
            if k == d {
                return acc;
            }
        }
    }

    fn logistic(x: f64) -> f64 {
        1.0 / (1.0 + (-x).exp())
    }

    fn lg1(mu: f64, var: f64) -> LogisticGaussian {
        LogisticGaussian::new(vec![mu], DMatrix::from_element(1, 1, var)).expect("valid")
    }

    /// Independent reference for m = 2: the full integrands (no splitting)
    /// against the Gaussian density by fine composite Gauss–Legendre in
    /// logit space (panels of 0.05 logit units, far below the bend width).
    fn reference_1d(mu: f64, var: f64) -> [f64; 3] {
        let s = var.sqrt();
        let mut acc = [0.0; 3];
        composite_legendre(
            mu - 12.0 * s,
            mu + 12.0 * s,
            0.05f64.min(s / 4.0),
            10,
            |x, w| {
                let g = w * (-0.5 * (x - mu).powi(2) / var).exp()
                    / (2.0 * std::f64::consts::PI * var).sqrt();
                let p = logistic(x);
                acc[0] += g * log_normaliser(&[x]);
                acc[1] += g * p;
                acc[2] += g * p * p;
            },
        );
        acc
    }

    #[test]
    fn entropy_of_the_thesis_prior() {
        // −H(λ) for LG(1.218, 1.219), m = 2: 0.42580509733 (adaptive
        // quadrature, scipy.integrate.quad, error estimate 1e-10).
        let h = lg1(1.218, 1.219).entropy();
        assert!((-h - 0.425_805_097_33).abs() < 1e-8, "−H = {}", -h);
    }

    #[test]
    fn entropy_accuracy_m2_over_the_whole_range() {
        for &var in &[
            1e-4, 0.01, 0.5, 1.0, 1.0001, 2.0, 10.0, 50.0, 100.0, 500.0, 1000.0,
        ] {
            for &mu in &[-50.0, -20.0, -3.0, -0.7, 0.0, 0.3, 1.0, 8.0, 35.0, 50.0] {
                let lg = lg1(mu, var);
                let r = reference_1d(mu, var);
                let e = lg.expected_log_normaliser();
                assert!(
                    (e - r[0]).abs() < 1e-9,
                    "E ln Z: mu={mu} var={var}: {e} vs {}",
                    r[0]
                );
                let (mean, cov) = lg.moments();
                assert!(
                    (mean[0] - r[1]).abs() < 1e-9,
                    "E λ0: mu={mu} var={var}: {} vs {}",
                    mean[0],
                    r[1]
                );
                let var_ref = r[2] - r[1] * r[1];
                assert!(
                    (cov[(0, 0)] - var_ref).abs() < 1e-9,
                    "Var λ0: mu={mu} var={var}"
                );
                assert!((mean[0] + mean[1] - 1.0).abs() < 1e-10);
            }
        }
    }

    #[test]
    fn pdf_integrates_to_one_m2() {
        // ∫_0^1 p(λ0) dλ0 with λ0 = σ(x): substitute back to logit space
        // would be circular, so integrate in λ0 on a fine graded grid.
        for (mu, var) in [(0.0, 1.0), (1.5, 0.3), (-2.0, 4.0)] {
            let lg = lg1(mu, var);
            let mut total = 0.0;
            // Split (0, 1) into panels dense near the ends where the mass sits.
            let edges: Vec<f64> = (0..=400)
                .map(|i| {
                    let t = i as f64 / 400.0;
                    0.5 - 0.5 * (std::f64::consts::PI * t).cos()
                })
                .collect();
            for w in edges.windows(2) {
                composite_legendre(w[0], w[1], 1.0, 12, |l0, wt| {
                    total += wt * lg.pdf(&[l0, 1.0 - l0])
                });
            }
            assert!((total - 1.0).abs() < 1e-6, "mu={mu} var={var}: {total}");
        }
    }

    /// Monte-Carlo estimate of −E ln p(λ) and its standard error.
    pub(super) fn mc_entropy(lg: &LogisticGaussian, n: usize, seed: u64) -> (f64, f64) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut s = 0.0;
        let mut s2 = 0.0;
        for _ in 0..n {
            let l = lg.sample_logit(&mut rng);
            // −ln p(λ) = −ln N(lλ) + Σ_i ln λ_i = −ln N(lλ) + Σ_i lλ_i − m ln(1 + Σ e^{lλ})  (6.84)
            let v = -lg.ln_pdf_logit(&l) + l.iter().sum::<f64>()
                - lg.num_classes() as f64 * log_normaliser(&l);
            s += v;
            s2 += v * v;
        }
        let mean = s / n as f64;
        let var = (s2 / n as f64 - mean * mean).max(0.0);
        (mean, (var / n as f64).sqrt())
    }

    fn random_spd(d: usize, scale: f64, rng: &mut impl Rng) -> DMatrix<f64> {
        let a = DMatrix::from_fn(d, d, |_, _| rng.random_range(-1.0..1.0));
        (&a * a.transpose() + DMatrix::identity(d, d) * 0.2) * scale
    }

    #[test]
    fn entropy_agrees_with_monte_carlo_m3_m5() -> TestResult {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for (m, scale) in [(3, 0.5), (3, 2.0), (5, 0.5), (5, 1.5)] {
            let mean: Vec<f64> = (0..m - 1).map(|_| rng.random_range(-2.0..2.0)).collect();
            let lg = LogisticGaussian::new(mean, random_spd(m - 1, scale, &mut rng))?;
            let h = lg.entropy();
            let (mc, se) = mc_entropy(&lg, 200_000, 11 + m as u64);
            assert!(
                (h - mc).abs() < 4.0 * se,
                "m={m}: quadrature {h}, MC {mc} ± {se}"
            );
        }
        Ok(())
    }

    /// Panel edges on [lo, hi]: width `fine` within `reach` of each centre
    /// (where the bends are), `coarse` elsewhere.
    fn graded_edges(
        lo: f64,
        hi: f64,
        centres: &[f64],
        reach: f64,
        fine: f64,
        coarse: f64,
    ) -> Vec<f64> {
        let mut edges = vec![lo];
        let mut x = lo;
        while x < hi {
            let near = centres.iter().any(|c| (x - c).abs() < reach + coarse);
            x = (x + if near { fine } else { coarse }).min(hi);
            edges.push(x);
        }
        edges
    }

    /// Independent reference for m = 3 at any variance: the full integrand
    /// against the joint Gaussian density by composite Gauss–Legendre in
    /// logit space over ±9σ, with 0.25-wide panels within 40 logit units of
    /// the bends (x₁ = 0, x₂ = 0, x₁ = x₂) and σ/4 elsewhere.
    fn reference_2d(lg: &LogisticGaussian) -> [f64; 4] {
        let mu = lg.mean_logit();
        let cov = lg.cov_logit();
        let (s0, s1) = (cov[(0, 0)].sqrt(), cov[(1, 1)].sqrt());
        let coarse = |s: f64| (s / 4.0).max(0.25);
        let mut acc = [0.0; 4];
        let outer = graded_edges(
            mu[1] - 9.0 * s1,
            mu[1] + 9.0 * s1,
            &[0.0],
            40.0,
            0.25,
            coarse(s1),
        );
        for pair in outer.windows(2) {
            composite_legendre(pair[0], pair[1], 1e9, 8, |y, wy| {
                let inner = graded_edges(
                    mu[0] - 9.0 * s0,
                    mu[0] + 9.0 * s0,
                    &[0.0, y],
                    40.0,
                    0.25,
                    coarse(s0),
                );
                for q in inner.windows(2) {
                    composite_legendre(q[0], q[1], 1e9, 8, |x, wx| {
                        let w = wx * wy * lg.ln_pdf_logit(&[x, y]).exp();
                        let p = crate::math::simplex::inverse_logit(&[x, y]);
                        acc[0] += w * log_normaliser(&[x, y]);
                        acc[1] += w * p[0];
                        acc[2] += w * p[1];
                        acc[3] += w * p[0] * p[1];
                    })
                }
            })
        }
        acc
    }

    #[test]
    fn entropy_accuracy_m3_up_to_variance_1000() -> TestResult {
        // H(λ) = … − 3·E ln Z: an error below 3e-7 in E ln Z keeps H within 1e-6.
        for (mu, c) in [
            (vec![0.3, -0.5], [[1.0, 0.3], [0.3, 0.5]]),
            (vec![2.0, 1.0], [[3.0, -1.0], [-1.0, 4.0]]),
            (vec![-1.0, 0.5], [[10.0, 0.0], [0.0, 10.0]]),
            (vec![20.0, -5.0], [[30.0, 12.0], [12.0, 25.0]]),
            (vec![0.4, -0.8], [[100.0, 30.0], [30.0, 80.0]]),
            (vec![50.0, -50.0], [[1000.0, -400.0], [-400.0, 600.0]]),
            (vec![0.0, 0.0], [[1000.0, 0.0], [0.0, 1000.0]]),
        ] {
            let lg = LogisticGaussian::from_rows(mu, &[c[0].to_vec(), c[1].to_vec()])?;
            let r = reference_2d(&lg);
            let e = lg.expected_log_normaliser();
            let scheme = lg.quadrature_scheme();
            assert!(
                (e - r[0]).abs() < 3e-7,
                "{c:?} ({scheme}): E ln Z {e} vs {} (diff {:e})",
                r[0],
                e - r[0]
            );
            let (mean, cov) = lg.moments();
            assert!(
                (mean[0] - r[1]).abs() < 1e-7,
                "{c:?} ({scheme}): E λ0 {} vs {}",
                mean[0],
                r[1]
            );
            assert!(
                (mean[1] - r[2]).abs() < 1e-7,
                "{c:?} ({scheme}): E λ1 {} vs {}",
                mean[1],
                r[2]
            );
            let cov01 = r[3] - r[1] * r[2];
            assert!(
                (cov[(0, 1)] - cov01).abs() < 1e-7,
                "{c:?} ({scheme}): Cov λ0λ1 {} vs {cov01}",
                cov[(0, 1)]
            );
        }
        Ok(())
    }

    #[test]
    fn entropy_accuracy_m5_small_variance() -> TestResult {
        // Against a plain (unpruned, Cholesky-axes) tensor rule of order 30.
        for var in [0.3, 1.0, 3.0] {
            let mean = vec![0.5, -0.2, 1.0, -1.5];
            let cov = DMatrix::from_fn(4, 4, |i, j| if i == j { var } else { 0.2 * var });
            let lg = LogisticGaussian::new(mean.clone(), cov.clone())?;
            let r = plain_tensor_reference(&mean, &cov, 30);
            let e = lg.expected_log_normaliser();
            // H error = 5 × this.
            assert!(
                (e - r).abs() < 2e-7,
                "var {var}: {e} vs {r} (diff {:e})",
                e - r
            );
        }
        Ok(())
    }

    #[test]
    fn planning_mode_error_is_as_stated() -> TestResult {
        for (var, bound) in [(0.3, 5e-6), (1.0, 5e-6), (3.0, 1e-3)] {
            let mean = vec![0.5, -0.2, 1.0, -1.5];
            let cov = DMatrix::from_fn(4, 4, |i, j| if i == j { var } else { 0.2 * var });
            let fast = LogisticGaussian::new(mean.clone(), cov.clone())?.for_planning();
            let exact = fast.logit_entropy() + mean.iter().sum::<f64>()
                - 5.0 * plain_tensor_reference(&mean, &cov, 30);
            let h = fast.entropy();
            assert!(
                (h - exact).abs() < bound,
                "m=5 var {var}: {h} vs {exact} ({:e})",
                h - exact
            );
        }
        for var in [1.0, 3.0] {
            let fast = LogisticGaussian::from_rows(
                vec![0.7, -0.4],
                &[vec![var, 0.2 * var], vec![0.2 * var, 0.7 * var]],
            )?
            .for_planning();
            let exact = LogisticGaussian::from_rows(
                vec![0.7, -0.4],
                &[vec![var, 0.2 * var], vec![0.2 * var, 0.7 * var]],
            )?;
            let r = reference_2d(&exact)[0];
            let h_exact = exact.logit_entropy() + 0.3 - 3.0 * r;
            assert!(
                (fast.entropy() - h_exact).abs() < 1e-5,
                "m=3 var {var}: {:e}",
                fast.entropy() - h_exact
            );
        }
        Ok(())
    }

    #[test]
    fn moments_are_consistent_m4() -> TestResult {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let lg = LogisticGaussian::new(vec![0.5, -1.0, 0.2], random_spd(3, 1.0, &mut rng))?;
        let (mean, cov) = lg.moments();
        assert!((mean.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        for i in 0..4 {
            let row: f64 = (0..4).map(|j| cov[(i, j)]).sum();
            assert!(row.abs() < 1e-12, "Cov(λ) rows sum to 0");
        }
        // Against Monte Carlo: 4 standard errors.
        let n = 100_000;
        let mut acc = [0.0; 4];
        let mut acc2 = [0.0; 4];
        for _ in 0..n {
            let p = lg.sample(&mut rng);
            for i in 0..4 {
                acc[i] += p[i];
                acc2[i] += p[i] * p[i];
            }
        }
        for i in 0..4 {
            let mc = acc[i] / n as f64;
            let se = ((acc2[i] / n as f64 - mc * mc) / n as f64).sqrt();
            assert!(
                (mean[i] - mc).abs() < 4.0 * se,
                "E λ{i}: {} vs {mc} ± {se}",
                mean[i]
            );
            assert!(cov[(i, i)] > 0.0);
        }
        Ok(())
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(LogisticGaussian::new(vec![], DMatrix::zeros(0, 0)).is_err());
        assert!(LogisticGaussian::new(vec![0.0], DMatrix::from_element(1, 1, -1.0)).is_err());
        assert!(LogisticGaussian::new(
            vec![0.0, 0.0],
            DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 0.0, 1.0])
        )
        .is_err());
        assert!(LogisticGaussian::new(vec![f64::NAN], DMatrix::from_element(1, 1, 1.0)).is_err());
        assert!(LogisticGaussian::from_rows(vec![0.0, 0.0], &[vec![1.0]]).is_err());
    }

    fn arb_lg() -> impl Strategy<Value = LogisticGaussian> {
        (1usize..4, any::<u64>()).prop_map(|(d, seed)| {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            let mean: Vec<f64> = (0..d).map(|_| rng.random_range(-20.0..20.0)).collect();
            let scale = 10f64.powf(rng.random_range(-2.0..2.0));
            LogisticGaussian::new(mean, random_spd(d, scale, &mut rng)).expect("spd")
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn bounds_bracket_the_entropy(lg in arb_lg()) {
            let h = lg.entropy();
            prop_assert!(lg.entropy_upper_bound() >= h - 1e-9, "upper {} < H {}", lg.entropy_upper_bound(), h);
            prop_assert!(lg.entropy_lower_bound() <= h + 1e-9, "lower {} > H {}", lg.entropy_lower_bound(), h);
        }

        #[test]
        fn expected_lambda_is_a_probability_vector(lg in arb_lg()) {
            let e = lg.expected_lambda();
            prop_assert!((e.iter().sum::<f64>() - 1.0).abs() < 1e-10);
            prop_assert!(e.iter().all(|&v| (-1e-12..=1.0 + 1e-12).contains(&v)));
        }

        #[test]
        fn samples_are_probability_vectors(lg in arb_lg(), seed in any::<u64>()) {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            let p = lg.sample(&mut rng);
            prop_assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn printed_lower_bound_6_88_fails_where_ours_holds() {
        // (6.88) as printed: H(lλ) + Σμ − m·max(0, μ) − m ln m − √(σ²_max / 2π).
        let lg = lg1(0.0, 1000.0);
        let m: f64 = 2.0;
        let printed =
            lg.logit_entropy() - m * m.ln() - (1000.0 / (2.0 * std::f64::consts::PI)).sqrt();
        let h = lg.entropy();
        assert!(printed > h, "the erratum is real: {printed} > {h}");
        assert!(lg.entropy_lower_bound() <= h);
    }
}

#[cfg(test)]
mod slow_tests {
    use super::*;

    /// The stated m = 5 accuracy at large variance: agreement with Monte
    /// Carlo within 4 standard errors (the quadrature error is below the
    /// Monte-Carlo resolution, not below 1e-6).
    #[test]
    #[ignore = "slow: 4·10⁶ Monte-Carlo samples per case; run with --ignored"]
    fn entropy_m5_large_variance_agrees_with_monte_carlo() -> crate::Result<()> {
        for var in [10.0, 100.0] {
            let mean = vec![0.5, -0.2, 1.0, -1.5];
            let cov = DMatrix::from_fn(4, 4, |i, j| if i == j { var } else { 0.2 * var });
            let lg = LogisticGaussian::new(mean, cov)?;
            let (mc, se) = tests::mc_entropy(&lg, 4_000_000, 1);
            let h = lg.entropy();
            eprintln!(
                "m=5 Σ={var}·(0.8 I + 0.2 11ᵀ): {} H {h} vs MC {mc} ± {se}",
                lg.quadrature_scheme()
            );
            assert!((h - mc).abs() < 4.0 * se, "var {var}: {h} vs {mc} ± {se}");
        }
        Ok(())
    }
}
