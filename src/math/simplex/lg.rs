//! The logistic-Gaussian distribution LG(μ, Σ) on the simplex (6.16): λ is
//! LG(μ, Σ) when its logit lλ (6.14) is N(μ, Σ).
//!
//! Its moments and its differential entropy have no closed form; they are
//! Gaussian expectations of the log-normaliser and of the softmax, computed
//! by deterministic quadrature whose scheme and order adapt to Σ and to the
//! requested [`Accuracy`] ([`super::gaussian_softmax`]); each comes as an
//! [`Estimate`] with its error estimate.

pub use crate::math::simplex::gaussian_softmax::Scheme;
use crate::math::simplex::gaussian_softmax::{eigen_axes, GaussianSoftmax, Integral, Quantity};
use crate::math::simplex::{inverse_logit_into, logit_into, max_with_zero};
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// The accuracy a caller asks of an expectation: an absolute tolerance on
/// the value it reports (H(λ); every entry of E(λ) or Cov(λ)) and the most
/// integrand evaluations it may spend. In a file, a field left out is the
/// default's ([`Accuracy::REPORTING`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Accuracy {
    pub tolerance: f64,
    pub max_evaluations: usize,
}

impl Accuracy {
    /// Planning: H(λ) to 1e-4 within 2^14 evaluations (≈ 1 ms at m = 5).
    pub const PLANNING: Accuracy = Accuracy {
        tolerance: 1e-4,
        max_evaluations: 1 << 14,
    };
    /// Reporting (posterior logs, study tables): 1e-6 within 2^18 evaluations.
    pub const REPORTING: Accuracy = Accuracy {
        tolerance: 1e-6,
        max_evaluations: 1 << 18,
    };

    /// The most evaluations a config may ask of one expectation: bounded
    /// work (about a second at m = 5, scaled from [`Self::PLANNING`]'s
    /// 2^14 ≈ 1 ms; not measured itself).
    pub const MAX_EVALUATIONS: usize = 1 << 24;

    /// Checks the fields (for accuracies read from a config).
    pub fn validate(&self, field: &str) -> Result<()> {
        self.validate_as(
            &format!("{field}.tolerance"),
            &format!("{field}.max_evaluations"),
        )
    }

    /// Checks the fields, named `tolerance` and `evaluations` (e.g. the
    /// command line's flags).
    pub fn validate_as(&self, tolerance: &str, evaluations: &str) -> Result<()> {
        if !(self.tolerance > 0.0 && self.tolerance.is_finite()) {
            return Err(Error::invalid(
                tolerance,
                format!("must be a positive number, got {}", self.tolerance),
            ));
        }
        crate::error::check_count(evaluations, self.max_evaluations, Self::MAX_EVALUATIONS)
    }
}

impl Default for Accuracy {
    fn default() -> Self {
        Accuracy::REPORTING
    }
}

/// A value computed to a requested [`Accuracy`].
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate<T> {
    pub value: T,
    /// Estimated absolute error: the change from the scheme's level below
    /// times a safety factor (tested to bound the true error), or a proved
    /// bound where that is smaller.
    pub error: f64,
    /// Whether `error` is within the requested tolerance; `false` when the
    /// work limit stopped the refinement first.
    pub met: bool,
    /// Integrand evaluations spent.
    pub evaluations: usize,
    pub scheme: Scheme,
}

impl<T> Estimate<T> {
    fn from_integral(value: T, error: f64, integral: &Integral, accuracy: Accuracy) -> Self {
        Estimate {
            value,
            error,
            met: error <= accuracy.tolerance,
            evaluations: integral.evaluations,
            scheme: integral.scheme,
        }
    }
}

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
        let axes = eigen_axes(sym.clone());
        Ok(Self {
            mean,
            cov: sym,
            chol_lower,
            ln_det,
            axes,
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

    /// E[ln(1 + Σ_j e^{lλ_j})], the expected log-normaliser of (6.78), to
    /// the accuracy asked.
    /// The error never exceeds the gap of the proved bounds
    /// `max(0, max_i μ_i) ≤ E ln Z ≤ ln m + max(0, max_i μ_i) + Σ_i √(Σ_ii/2π)`
    /// (Jensen; the proof at [`Self::entropy_lower_bound`]).
    pub fn expected_log_normaliser(&self, accuracy: Accuracy) -> Estimate<f64> {
        let integral = self.integrate(Quantity::LogNormaliser, accuracy.tolerance, accuracy);
        let m = self.num_classes() as f64;
        let spread: f64 = (0..self.mean.len())
            .map(|i| (self.cov[(i, i)] / (2.0 * std::f64::consts::PI)).sqrt())
            .sum();
        let error = integral.error.min(m.ln() + spread);
        Estimate::from_integral(integral.values[0], error, &integral, accuracy)
    }

    fn integrate(&self, quantity: Quantity, tolerance: f64, accuracy: Accuracy) -> Integral {
        GaussianSoftmax {
            mean: &self.mean,
            axes: &self.axes,
        }
        .integrate(quantity, tolerance, accuracy.max_evaluations)
    }

    /// Differential entropy H(λ), Lemma 6.4.1 (6.78) with the factor m of (6.86):
    /// `H(λ) = H(lλ) + Σ_i E(lλ_i) − m·E[ln(1 + Σ_j e^{lλ_j})]`, to the
    /// accuracy asked (E ln Z to tolerance / m). The estimate is kept within
    /// the proved bounds [`Self::entropy_lower_bound`],
    /// [`Self::entropy_upper_bound`], and its error never exceeds their gap.
    ///
    /// Measured (tests against brute force, converged tensor rules and
    /// 10⁸-sample Monte Carlo; the error estimate bounded the true error in
    /// every case): m = 2 to 1e-10 at any variance; at the reporting limit
    /// m = 3 meets 1e-6 up to λ_max = 100, m = 5 at λ_max = 1 but not at 3
    /// or beyond (`met` false), m = 10 at λ_max = 1.
    pub fn entropy(&self, accuracy: Accuracy) -> Estimate<f64> {
        let m = self.num_classes() as f64;
        let integral = self.integrate(Quantity::LogNormaliser, accuracy.tolerance / m, accuracy);
        let (lower, upper) = (self.entropy_lower_bound(), self.entropy_upper_bound());
        let h = self.logit_entropy() + self.mean.iter().sum::<f64>() - m * integral.values[0];
        let error = (m * integral.error).min(upper - lower);
        Estimate::from_integral(h.clamp(lower, upper), error, &integral, accuracy)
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

    /// E(λ), the expected probability vector, to the accuracy asked (each
    /// entry); the second moments are not computed.
    pub fn expected_lambda(&self, accuracy: Accuracy) -> Estimate<Vec<f64>> {
        let integral = self.integrate(Quantity::Mean, accuracy.tolerance, accuracy);
        let error = integral.error.min(1.0);
        let mut estimate = Estimate::from_integral(Vec::new(), error, &integral, accuracy);
        estimate.value = integral.values;
        estimate
    }

    /// E(λ) and Cov(λ) (m×m) of LG(μ, Σ) (6.16), by quadrature: λ is the
    /// inverse logit (6.79) of lλ ~ N(μ, Σ). The tolerance holds for every
    /// entry of both: Cov = E[λλᵀ] − E λ E λᵀ carries up to three times the
    /// error of one moment, so the moments are integrated to a third of it.
    pub fn moments(&self, accuracy: Accuracy) -> Estimate<(Vec<f64>, DMatrix<f64>)> {
        let m = self.num_classes();
        let integral = self.integrate(Quantity::Moments, accuracy.tolerance / 3.0, accuracy);
        let out = &integral.values;
        let mean = out[..m].to_vec();
        let mut cov = DMatrix::<f64>::zeros(m, m);
        for i in 0..m {
            for j in 0..=i {
                let c = out[m + i * m + j] - mean[i] * mean[j];
                cov[(i, j)] = c;
                cov[(j, i)] = c;
            }
        }
        let error = (3.0 * integral.error).min(1.0);
        Estimate::from_integral((mean, cov), error, &integral, accuracy)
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

    /// Plain tensor Gauss–Hermite of a fixed order on the Cholesky factor
    /// (an implementation independent of the library's): [E ln Z, E λ,
    /// E λλᵀ row-major]. Nodes of weight below 1e-20 are skipped.
    fn plain_tensor(mean: &[f64], cov: &DMatrix<f64>, order: usize) -> Vec<f64> {
        let d = mean.len();
        let m = d + 1;
        let l = cov.clone().cholesky().unwrap().l();
        let rule = crate::math::simplex::quadrature::gauss_hermite(order);
        let mut idx = vec![0usize; d];
        let mut acc = vec![0.0; 1 + m + m * m];
        loop {
            let w: f64 = idx.iter().map(|&i| rule.weights[i]).product();
            if w > 1e-20 {
                let z = DVector::from_iterator(d, idx.iter().map(|&i| rule.nodes[i]));
                let x: Vec<f64> = (&l * z).iter().zip(mean).map(|(a, b)| a + b).collect();
                acc[0] += w * log_normaliser(&x);
                let p = crate::math::simplex::inverse_logit(&x);
                for i in 0..m {
                    acc[1 + i] += w * p[i];
                    for j in 0..m {
                        acc[1 + m + i * m + j] += w * p[i] * p[j];
                    }
                }
            }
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

    /// The plain tensor rule with its order raised ×1.5 until no value moves
    /// by more than 1e-10: the converged reference and the order reached.
    fn converged_tensor(mean: &[f64], cov: &DMatrix<f64>) -> (Vec<f64>, usize) {
        let mut order = 20;
        let mut previous = plain_tensor(mean, cov, order);
        loop {
            order = order * 3 / 2;
            let current = plain_tensor(mean, cov, order);
            let change = previous
                .iter()
                .zip(&current)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            if change < 1e-10 {
                return (current, order);
            }
            assert!(
                order < 225,
                "the reference did not converge (change {change:e})"
            );
            previous = current;
        }
    }

    /// Σ with largest eigenvalue `largest`: λ_max·(0.8 I + 0.2·11ᵀ)/(0.8 +
    /// 0.2 d), the benchmarks' shape, or a random rotation of eigenvalues
    /// largest·(1, 1/2, 1/4, …).
    fn shaped_cov(d: usize, largest: f64, rotated: Option<u64>) -> DMatrix<f64> {
        match rotated {
            None => {
                let scale = largest / (0.8 + 0.2 * d as f64);
                DMatrix::from_fn(d, d, |i, j| scale * (0.2 + if i == j { 0.8 } else { 0.0 }))
            }
            Some(seed) => {
                let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
                let q = DMatrix::from_fn(d, d, |_, _| rng.random_range(-1.0..1.0))
                    .qr()
                    .q();
                let eigs = DVector::from_fn(d, |i, _| largest * 0.5f64.powi(i as i32));
                &q * DMatrix::from_diagonal(&eigs) * q.transpose()
            }
        }
    }

    fn bench_mean(d: usize) -> Vec<f64> {
        (0..d).map(|i| [0.5, -0.2, 1.0, -1.5][i % 4]).collect()
    }

    /// Checks one LG against reference values [E ln Z, E λ, E λλᵀ] (each
    /// with an allowance `slack` for the reference's own error) at both
    /// accuracies: the error estimate bounds the true error, and a met
    /// tolerance holds. Returns the largest true error of H seen.
    fn check_against(lg: &LogisticGaussian, reference: &[f64], slack: f64, label: &str) -> f64 {
        let m = lg.num_classes();
        let mut worst = 0.0_f64;
        for accuracy in [Accuracy::PLANNING, Accuracy::REPORTING] {
            let tol = accuracy.tolerance;
            let h = lg.entropy(accuracy);
            let h_ref =
                lg.logit_entropy() + lg.mean_logit().iter().sum::<f64>() - m as f64 * reference[0];
            let true_h = (h.value - h_ref).abs();
            worst = worst.max(true_h);
            assert!(
                true_h <= h.error + m as f64 * slack,
                "{label} tol {tol:e}: H error {true_h:e} above its estimate {:e} ({})",
                h.error,
                h.scheme
            );
            assert!(
                !h.met || true_h <= tol + m as f64 * slack,
                "{label}: met but {true_h:e}"
            );
            let mean = lg.expected_lambda(accuracy);
            let (moments_mean, cov) = lg.moments(accuracy).value;
            let moments = lg.moments(accuracy);
            for i in 0..m {
                let e = (mean.value[i] - reference[1 + i]).abs();
                assert!(
                    e <= mean.error + slack,
                    "{label} tol {tol:e}: E λ{i} error {e:e} above {:e} ({})",
                    mean.error,
                    mean.scheme
                );
                assert!(
                    !mean.met || e <= tol + slack,
                    "{label}: E λ{i} met but {e:e}"
                );
                assert!((moments_mean[i] - reference[1 + i]).abs() <= moments.error + slack);
                for j in 0..m {
                    let c_ref = reference[1 + m + i * m + j] - reference[1 + i] * reference[1 + j];
                    let e = (cov[(i, j)] - c_ref).abs();
                    assert!(
                        e <= moments.error + 3.0 * slack,
                        "{label} tol {tol:e}: Cov λ{i}λ{j} error {e:e} above {:e} ({})",
                        moments.error,
                        moments.scheme
                    );
                    assert!(
                        !moments.met || e <= tol + 3.0 * slack,
                        "{label}: Cov met but {e:e}"
                    );
                }
            }
        }
        worst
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
        let h = lg1(1.218, 1.219).entropy(Accuracy::REPORTING).value;
        assert!((-h - 0.425_805_097_33).abs() < 1e-8, "−H = {}", -h);
    }

    /// m = 2 against brute force over the whole range: every integrand
    /// within its error estimate (the line scheme's 1e-10) and the tolerance.
    #[test]
    fn error_control_m2_over_the_whole_range() {
        for &var in &[
            1e-4, 0.01, 0.5, 1.0, 1.0001, 2.0, 10.0, 50.0, 100.0, 500.0, 1000.0,
        ] {
            for &mu in &[-50.0, -20.0, -3.0, -0.7, 0.0, 0.3, 1.0, 8.0, 35.0, 50.0] {
                let lg = lg1(mu, var);
                let [z, p, pp] = reference_1d(mu, var);
                let q = 1.0 - p;
                let reference = [z, p, q, pp, p - pp, p - pp, 1.0 - 2.0 * p + pp];
                check_against(&lg, &reference, 1e-10, &format!("m=2 μ={mu} σ²={var}"));
                let mean = lg.expected_lambda(Accuracy::REPORTING).value;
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
            let h = lg.entropy(Accuracy::REPORTING).value;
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
    fn reference_2d(lg: &LogisticGaussian) -> Vec<f64> {
        let mu = lg.mean_logit();
        let cov = lg.cov_logit();
        let (s0, s1) = (cov[(0, 0)].sqrt(), cov[(1, 1)].sqrt());
        let coarse = |s: f64| (s / 4.0).max(0.25);
        let mut acc = vec![0.0; 1 + 3 + 9];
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
                        for i in 0..3 {
                            acc[1 + i] += w * p[i];
                            for j in 0..3 {
                                acc[4 + 3 * i + j] += w * p[i] * p[j];
                            }
                        }
                    })
                }
            })
        }
        acc
    }

    /// m = 3 against brute force in logit space, eigenvalues up to 10³.
    #[test]
    fn error_control_m3_up_to_variance_1000() -> TestResult {
        let mut cases: Vec<(Vec<f64>, DMatrix<f64>)> = [
            (vec![0.3, -0.5], [[1.0, 0.3], [0.3, 0.5]]),
            (vec![2.0, 1.0], [[3.0, -1.0], [-1.0, 4.0]]),
            (vec![-1.0, 0.5], [[10.0, 0.0], [0.0, 10.0]]),
            (vec![20.0, -5.0], [[30.0, 12.0], [12.0, 25.0]]),
            (vec![0.4, -0.8], [[100.0, 30.0], [30.0, 80.0]]),
            (vec![50.0, -50.0], [[1000.0, -400.0], [-400.0, 600.0]]),
            (vec![0.0, 0.0], [[1000.0, 0.0], [0.0, 1000.0]]),
        ]
        .into_iter()
        .map(|(mu, c)| {
            (
                mu,
                DMatrix::from_row_slice(2, 2, &[c[0][0], c[0][1], c[1][0], c[1][1]]),
            )
        })
        .collect();
        for largest in [1.0, 10.0, 100.0] {
            cases.push((bench_mean(2), shaped_cov(2, largest, None)));
            cases.push((bench_mean(2), shaped_cov(2, largest, Some(3))));
        }
        for (mu, cov) in cases {
            let lg = LogisticGaussian::new(mu.clone(), cov.clone())?;
            let reference = reference_2d(&lg);
            check_against(&lg, &reference, 2e-9, &format!("m=3 μ={mu:?} Σ={cov:?}"));
        }
        Ok(())
    }

    /// m = 4 and 5 against the converged plain tensor rule (eigenvalues up
    /// to 10 at m = 4 and 3 at m = 5: beyond, the reference itself needs
    /// orders whose 4-D grids take minutes; Monte Carlo covers them).
    #[test]
    fn error_control_m4_m5_against_converged_tensor() -> TestResult {
        for (d, largest, rotated) in [
            (3, 1.0, None),
            (3, 10.0, Some(5)),
            (4, 0.3, None),
            (4, 1.0, None),
            (4, 1.0, Some(7)),
            (4, 3.0, None),
        ] {
            let (mean, cov) = (bench_mean(d), shaped_cov(d, largest, rotated));
            let lg = LogisticGaussian::new(mean.clone(), cov.clone())?;
            let (reference, order) = converged_tensor(&mean, &cov);
            let worst = check_against(
                &lg,
                &reference,
                1e-10,
                &format!("m={} λ_max={largest} {rotated:?}", d + 1),
            );
            eprintln!(
                "m={} λ_max={largest}: reference order {order}, worst H error {worst:e}",
                d + 1
            );
        }
        Ok(())
    }

    /// Classes 3–4 σ below the leader whose bounds are too large to drop
    /// them: E ln Z is the race classes' plus the tail's share (one class at
    /// m = 3, a pair at m = 4), against brute force and the converged tensor
    /// rule.
    #[test]
    fn tail_classes_against_references() -> TestResult {
        let lg3 = LogisticGaussian::new(
            vec![-20.0, 0.3],
            DMatrix::from_row_slice(2, 2, &[40.0, 2.0, 2.0, 1.5]),
        )?;
        let reference = reference_2d(&lg3);
        check_against(&lg3, &reference, 2e-9, "m=3 tail");
        let (mean, cov) = (
            vec![-12.0, -14.0, 0.5],
            DMatrix::from_row_slice(3, 3, &[9.0, 1.0, 0.5, 1.0, 10.0, 0.3, 0.5, 0.3, 1.0]),
        );
        let lg4 = LogisticGaussian::new(mean.clone(), cov.clone())?;
        let (reference, _) = converged_tensor(&mean, &cov);
        check_against(&lg4, &reference, 1e-10, "m=4 tail pair");
        for lg in [&lg3, &lg4] {
            let h = lg.entropy(Accuracy::PLANNING);
            assert!(h.met, "{h:?}");
        }
        Ok(())
    }

    /// Σ → 0: the plug-in values ln Z(μ) and softmax(μ).
    #[test]
    fn small_variance_gives_the_plug_in_values() -> TestResult {
        for d in [1, 2, 4, 9] {
            let mean = bench_mean(d);
            let lg = LogisticGaussian::new(mean.clone(), DMatrix::identity(d, d) * 1e-14)?;
            let z = lg.expected_log_normaliser(Accuracy::REPORTING);
            assert!(
                (z.value - log_normaliser(&mean)).abs() < 1e-9 && z.met,
                "d={d}: {z:?}"
            );
            let e = lg.expected_lambda(Accuracy::REPORTING);
            let p = crate::math::simplex::inverse_logit(&mean);
            for (a, b) in e.value.iter().zip(&p) {
                assert!((a - b).abs() < 1e-9, "d={d}: {a} vs {b}");
            }
        }
        Ok(())
    }

    /// A tolerance that cannot be met within the work limit says so, and its
    /// error estimate stays within the proved bounds' gap.
    #[test]
    fn an_unmet_tolerance_is_reported() -> TestResult {
        let lg = LogisticGaussian::new(bench_mean(4), shaped_cov(4, 100.0, None))?;
        let h = lg.entropy(Accuracy::REPORTING);
        assert!(!h.met && h.error > 1e-6, "{h:?}");
        assert!(h.error <= lg.entropy_upper_bound() - lg.entropy_lower_bound());
        assert!(h.evaluations <= Accuracy::REPORTING.max_evaluations + 2 * 100_000);
        let tiny = Accuracy {
            tolerance: 1e-8,
            max_evaluations: 10,
        };
        let lg3 = LogisticGaussian::new(bench_mean(2), shaped_cov(2, 10.0, None))?;
        let h = lg3.entropy(tiny);
        assert!(!h.met, "{h:?}");
        assert!(Accuracy {
            tolerance: 0.0,
            max_evaluations: 1
        }
        .validate("a")
        .is_err());
        assert!(Accuracy {
            tolerance: 1e-4,
            max_evaluations: 0
        }
        .validate("a")
        .is_err());
        Ok(())
    }

    /// A class far below the others is dropped with its bound: an
    /// AVD-like posterior (means tens of σ apart) against the same LG with
    /// those classes' logits lowered further, which moves nothing.
    #[test]
    fn classes_out_of_the_race_are_dropped_within_their_bound() -> TestResult {
        let mean = vec![-117.2, -8.5, -14.7, -78.4];
        let cov = shaped_cov(4, 274.0, Some(3)) * 0.05 + DMatrix::identity(4, 4) * 2.0;
        let lg = LogisticGaussian::new(mean.clone(), cov.clone())?;
        let h = lg.entropy(Accuracy::REPORTING);
        assert!(h.met, "{h:?}");
        let mut lower = mean.clone();
        lower[0] -= 100.0;
        lower[3] -= 100.0;
        let lg2 = LogisticGaussian::new(lower, cov)?;
        let z1 = lg.expected_log_normaliser(Accuracy::REPORTING);
        let z2 = lg2.expected_log_normaliser(Accuracy::REPORTING);
        assert!(
            (z1.value - z2.value).abs() <= z1.error + z2.error,
            "{z1:?} {z2:?}"
        );
        Ok(())
    }

    #[test]
    fn moments_are_consistent_m4() -> TestResult {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let lg = LogisticGaussian::new(vec![0.5, -1.0, 0.2], random_spd(3, 1.0, &mut rng))?;
        let (mean, cov) = lg.moments(Accuracy::REPORTING).value;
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
            let h = lg.entropy(Accuracy::REPORTING).value;
            prop_assert!(lg.entropy_upper_bound() >= h - 1e-9, "upper {} < H {}", lg.entropy_upper_bound(), h);
            prop_assert!(lg.entropy_lower_bound() <= h + 1e-9, "lower {} > H {}", lg.entropy_lower_bound(), h);
        }

        #[test]
        fn expected_lambda_is_a_probability_vector(lg in arb_lg()) {
            let e = lg.expected_lambda(Accuracy::REPORTING).value;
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
        let h = lg.entropy(Accuracy::REPORTING).value;
        assert!(printed > h, "the erratum is real: {printed} > {h}");
        assert!(lg.entropy_lower_bound() <= h);
    }
}

#[cfg(test)]
mod monte_carlo_tests {
    use super::*;
    use crate::math::simplex::log_normaliser;
    use rand::SeedableRng;
    use rayon::prelude::*;

    /// Monte Carlo over n draws (chunks of 10⁶ with seeds seed + chunk, in
    /// parallel): means and standard errors of [ln Z, λ_0 … λ_{m−1}].
    fn monte_carlo(lg: &LogisticGaussian, n: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
        let m = lg.num_classes();
        let chunk = 1_000_000;
        let sums = (0..n.div_ceil(chunk))
            .into_par_iter()
            .map(|c| {
                let mut rng = rand::rngs::StdRng::seed_from_u64(seed + c as u64);
                let mut acc = vec![0.0; 2 * (m + 1)];
                let mut p = vec![0.0; m];
                for _ in 0..chunk.min(n - c * chunk) {
                    let l = lg.sample_logit(&mut rng);
                    crate::math::simplex::inverse_logit_into(&l, &mut p);
                    let z = log_normaliser(&l);
                    acc[0] += z;
                    acc[m + 1] += z * z;
                    for i in 0..m {
                        acc[1 + i] += p[i];
                        acc[m + 2 + i] += p[i] * p[i];
                    }
                }
                acc
            })
            .reduce(
                || vec![0.0; 2 * (m + 1)],
                |a, b| a.iter().zip(&b).map(|(x, y)| x + y).collect(),
            );
        let nf = n as f64;
        let mean: Vec<f64> = sums[..=m].iter().map(|s| s / nf).collect();
        let se = (0..=m)
            .map(|i| ((sums[m + 1 + i] / nf - mean[i] * mean[i]).max(0.0) / nf).sqrt())
            .collect();
        (mean, se)
    }

    /// The sanity check at m = 5 and 10, eigenvalues up to 100 (10⁸ draws
    /// for two cases, 10⁷ for the others): H(λ) and E(λ) agree with Monte
    /// Carlo within their error estimates plus 4.5 standard errors.
    #[test]
    fn expectations_agree_with_monte_carlo_at_m5_and_m10() -> crate::Result<()> {
        for (d, largest, n) in [
            (4, 10.0, 10_000_000),
            (4, 100.0, 100_000_000),
            (9, 1.0, 10_000_000),
            (9, 10.0, 100_000_000),
            (9, 100.0, 10_000_000),
        ] {
            let mean: Vec<f64> = (0..d).map(|i| [0.5, -0.2, 1.0, -1.5][i % 4]).collect();
            let scale = largest / (0.8 + 0.2 * d as f64);
            let cov = DMatrix::from_fn(d, d, |i, j| scale * (0.2 + if i == j { 0.8 } else { 0.0 }));
            let lg = LogisticGaussian::new(mean, cov)?;
            let (mc, se) = monte_carlo(&lg, n, 1000 * d as u64);
            let m = (d + 1) as f64;
            for accuracy in [Accuracy::PLANNING, Accuracy::REPORTING] {
                let h = lg.entropy(accuracy);
                let h_mc = lg.logit_entropy() + lg.mean_logit().iter().sum::<f64>() - m * mc[0];
                let diff = (h.value - h_mc).abs();
                eprintln!(
                    "m={} λ_max={largest} tol {:e}: H {} ± {:e} ({}, met {}) vs MC {h_mc} ± {:e}",
                    d + 1,
                    accuracy.tolerance,
                    h.value,
                    h.error,
                    h.scheme,
                    h.met,
                    m * se[0]
                );
                assert!(diff <= h.error + 4.5 * m * se[0], "H: {diff:e}");
                let e = lg.expected_lambda(accuracy);
                for i in 0..=d {
                    let diff = (e.value[i] - mc[1 + i]).abs();
                    assert!(
                        diff <= e.error + 4.5 * se[1 + i],
                        "E λ{i}: {diff:e} ({e:?})"
                    );
                }
            }
        }
        Ok(())
    }

    /// A JLP posterior of the AVD replay (Home_005, JLP-BSP R2, step 4; l-λ
    /// eigenvalues 1.2 … 47): at the planning accuracy two coarse grid
    /// levels once agreed to 2e-5 while both were 0.47 nats off, and the
    /// estimate said 3e-4. Now every accuracy's error covers Monte Carlo
    /// (10⁷ draws, 4.5 standard errors).
    #[test]
    fn coarse_levels_agreeing_by_chance_do_not_hide_the_error() -> crate::Result<()> {
        let lg = LogisticGaussian::from_rows(
            vec![-14.688565, 0.638436, -1.746366, -8.958798],
            &[
                vec![42.891557, 8.109927, 2.589333, 6.669213],
                vec![8.109927, 3.236856, 1.055013, 1.755761],
                vec![2.589333, 1.055013, 2.919681, -1.601597],
                vec![6.669213, 1.755761, -1.601597, 24.635827],
            ],
        )?;
        let (mc, se) = monte_carlo(&lg, 10_000_000, 41);
        let m = lg.num_classes() as f64;
        let h_mc = lg.logit_entropy() + lg.mean_logit().iter().sum::<f64>() - m * mc[0];
        for accuracy in [Accuracy::PLANNING, Accuracy::REPORTING] {
            let h = lg.entropy(accuracy);
            assert!(
                (h.value - h_mc).abs() <= h.error + 4.5 * m * se[0],
                "{accuracy:?}: {h:?} against Monte Carlo {h_mc} ± {:e}",
                m * se[0]
            );
        }
        Ok(())
    }

    /// A JLP posterior of the AVD replay (JLP-BSP R2, step 4) with two
    /// classes 4 σ below the leader: their share of E ln Z is integrated, not
    /// bounded, so the reporting accuracy has an estimate of 1e-4 or better
    /// (before: the bounds' gap, 42 nats). Against Monte Carlo with the race
    /// classes' E ln Z (the m = 3 schemes, brute-force tested) as control
    /// variate: the tail's share by 10⁷ draws of ln Z(x) − ln Z(x_race).
    #[test]
    fn a_rare_tail_is_integrated_not_bounded() -> crate::Result<()> {
        let cov = [
            [57.364996, 11.276875, 3.395369, 10.615353],
            [11.276875, 4.107282, 1.375401, 3.191059],
            [3.395369, 1.375401, 3.476162, -2.225476],
            [10.615353, 3.191059, -2.225476, 32.950980],
        ];
        let mean = vec![-26.016103, -0.044660, -2.341570, -17.278909];
        let lg = LogisticGaussian::from_rows(mean.clone(), &cov.map(|r| r.to_vec()))?;
        let race = [1, 2];
        let race_lg = LogisticGaussian::new(
            race.iter().map(|&i| mean[i]).collect(),
            DMatrix::from_fn(2, 2, |a, b| cov[race[a]][race[b]]),
        )?;
        let race_z = race_lg.expected_log_normaliser(Accuracy::REPORTING);
        assert!(race_z.met, "{race_z:?}");
        let n = 10_000_000usize;
        let chunk = 1_000_000;
        let (sum, sum2) = (0..n / chunk)
            .into_par_iter()
            .map(|c| {
                let mut rng = rand::rngs::StdRng::seed_from_u64(7 + c as u64);
                let (mut a, mut b) = (0.0, 0.0);
                for _ in 0..chunk {
                    let x = lg.sample_logit(&mut rng);
                    let share = log_normaliser(&x) - log_normaliser(&[x[1], x[2]]);
                    a += share;
                    b += share * share;
                }
                (a, b)
            })
            .reduce(|| (0.0, 0.0), |x, y| (x.0 + y.0, x.1 + y.1));
        let nf = n as f64;
        let share = sum / nf;
        let se = ((sum2 / nf - share * share).max(0.0) / nf).sqrt();
        let m = lg.num_classes() as f64;
        let h_mc = lg.logit_entropy() + mean.iter().sum::<f64>() - m * (race_z.value + share);
        let h = lg.entropy(Accuracy::REPORTING);
        assert!(h.error <= 1e-4, "{h:?}");
        assert!(
            (h.value - h_mc).abs() <= h.error + m * (race_z.error + 4.5 * se),
            "{h:?} against {h_mc} ± {:e}",
            m * se
        );
        Ok(())
    }
}
