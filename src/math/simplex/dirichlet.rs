//! The Dirichlet distribution Dir(α) over probability vectors (6.98), its
//! normaliser (6.99), differential entropy (6.101), sampling, and the
//! maximum-likelihood fit to a cloud of probability vectors by Minka's fixed
//! point (6.100).
//!
//! Densities are with respect to Lebesgue measure on the first m−1
//! coordinates of λ (the last being 1 − Σ of the others), the same measure as
//! the logistic-Gaussian pdf (6.16); entropies are in nats with that measure,
//! so Dir(1, …, 1) has entropy −ln((m−1)!).

use rand::RngExt;
use rand_distr::{Distribution, Gamma};

use super::special::{digamma, inverse_digamma, ln_gamma};
use super::SUM_TOLERANCE;
use crate::{Error, Result};

/// Floor applied to each λ_i before its logarithm in [`Dirichlet::fit_mle`]:
/// an entry of exactly 0 would make ln λ_i = −∞.
pub const LN_FLOOR: f64 = 1e-300;

/// Upper cap on every α_i during [`Dirichlet::fit_mle`]; a cloud whose MLE
/// diverges (all vectors equal) cannot push α to infinity.
pub const ALPHA_CAP: f64 = 1e12;

/// A Dirichlet distribution Dir(α), α_i > 0, m = α.len() ≥ 2 (6.98).
#[derive(Debug, Clone, PartialEq)]
pub struct Dirichlet {
    alpha: Vec<f64>,
    /// The Gamma(α_i, 1) variates of [`Dirichlet::sample`] (shape α_i + 1
    /// when α_i < 1), built once by [`Dirichlet::new`].
    gammas: Vec<Gamma<f64>>,
}

/// Options of [`Dirichlet::fit_mle`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Maximum number of fixed-point iterations (6.100).
    pub max_iterations: usize,
    /// Convergence when the maximum relative change of any α_i in one
    /// iteration is at most this.
    pub tolerance: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            max_iterations: 1000,
            tolerance: 1e-10,
        }
    }
}

/// Result of [`Dirichlet::fit_mle`].
#[derive(Debug, Clone, PartialEq)]
pub struct DirichletFit {
    /// The fitted distribution (the last iterate when not converged).
    pub dirichlet: Dirichlet,
    /// Fixed-point iterations performed.
    pub iterations: usize,
    /// Whether the tolerance was met with no α_i at [`ALPHA_CAP`]. `false` for a
    /// degenerate cloud (e.g. all vectors equal), whose MLE does not exist.
    pub converged: bool,
}

impl Dirichlet {
    /// Dir(α); α needs at least 2 entries, all finite and > 0.
    pub fn new(alpha: Vec<f64>) -> Result<Self> {
        if alpha.len() < 2 {
            return Err(Error::invalid(
                "alpha",
                format!(
                    "a Dirichlet needs at least 2 parameters, got {}",
                    alpha.len()
                ),
            ));
        }
        if let Some((i, a)) = alpha
            .iter()
            .enumerate()
            .find(|(_, a)| !(a.is_finite() && **a > 0.0))
        {
            return Err(Error::invalid(
                "alpha",
                format!("entry {i} is {a}, expected a finite number > 0"),
            ));
        }
        let gammas = alpha
            .iter()
            .enumerate()
            .map(|(i, &a)| {
                let shape = if a < 1.0 { a + 1.0 } else { a };
                Gamma::new(shape, 1.0)
                    .map_err(|e| Error::invalid("alpha", format!("entry {i}: {e}")))
            })
            .collect::<Result<_>>()?;
        Ok(Dirichlet { alpha, gammas })
    }

    /// The parameters α.
    pub fn alpha(&self) -> &[f64] {
        &self.alpha
    }

    /// α₀ = Σ α_i.
    fn alpha0(&self) -> f64 {
        self.alpha.iter().sum()
    }

    /// ln B(α) = Σ ln Γ(α_i) − ln Γ(α₀) (6.99).
    pub fn ln_beta(&self) -> f64 {
        self.alpha.iter().map(|&a| ln_gamma(a)).sum::<f64>() - ln_gamma(self.alpha0())
    }

    /// ln Dir(λ; α) = Σ (α_i − 1) ln λ_i − ln B(α) (6.98), a density w.r.t. the
    /// first m−1 coordinates. `−∞` outside the simplex (an entry outside
    /// [0, 1] or not finite, or Σ λ_i off 1 by more than [`SUM_TOLERANCE`]);
    /// NaN when `lambda.len() != m`. On the boundary (some λ_i = 0) the value is
    /// the limit: +∞ for α_i < 1, −∞ for α_i > 1, and the factor 1 for α_i = 1.
    pub fn ln_pdf(&self, lambda: &[f64]) -> f64 {
        if lambda.len() != self.alpha.len() {
            return f64::NAN;
        }
        let in_support = lambda.iter().all(|l| (0.0..=1.0).contains(l))
            && (lambda.iter().sum::<f64>() - 1.0).abs() <= SUM_TOLERANCE;
        if !in_support {
            return f64::NEG_INFINITY;
        }
        let mut s = -self.ln_beta();
        for (&a, &l) in self.alpha.iter().zip(lambda) {
            if a != 1.0 {
                s += (a - 1.0) * l.ln();
            }
        }
        s
    }

    /// Dir(λ; α) (6.98); see [`Dirichlet::ln_pdf`].
    pub fn pdf(&self, lambda: &[f64]) -> f64 {
        self.ln_pdf(lambda).exp()
    }

    /// E(λ) = α / α₀.
    pub fn mean(&self) -> Vec<f64> {
        let a0 = self.alpha0();
        self.alpha.iter().map(|&a| a / a0).collect()
    }

    /// Differential entropy (6.101):
    /// H = ln B(α) + (α₀ − m) ψ(α₀) − Σ (α_i − 1) ψ(α_i).
    pub fn entropy(&self) -> f64 {
        let a0 = self.alpha0();
        let m = self.alpha.len() as f64;
        self.ln_beta() + (a0 - m) * digamma(a0)
            - self
                .alpha
                .iter()
                .map(|&a| (a - 1.0) * digamma(a))
                .sum::<f64>()
    }

    /// One draw λ ~ Dir(α): λ_i = G_i / Σ G_j with G_i ~ Gamma(α_i, 1).
    ///
    /// The variates are combined in log space so that small α (where G_i
    /// underflows) still gives a probability vector: for α_i < 1,
    /// ln G_i = ln G'_i + ln(U)/α_i with G'_i ~ Gamma(α_i + 1, 1), U ~ U(0, 1).
    /// The result sums to 1 up to rounding and every entry is in [0, 1].
    pub fn sample<R: rand::Rng + ?Sized>(&self, rng: &mut R) -> Vec<f64> {
        let mut out: Vec<f64> = self
            .alpha
            .iter()
            .zip(&self.gammas)
            .map(|(&a, gamma)| {
                let ln_g = gamma.sample(rng).ln();
                if a < 1.0 {
                    // 1 − U ∈ (0, 1]: ln is finite.
                    ln_g + (1.0 - rng.random::<f64>()).ln() / a
                } else {
                    ln_g
                }
            })
            .collect();
        let max = out.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mut sum = 0.0;
        for v in &mut out {
            *v = (*v - max).exp();
            sum += *v;
        }
        out.iter_mut().for_each(|v| *v /= sum);
        out
    }

    /// Maximum-likelihood fit by Minka's fixed point (6.100):
    /// ψ(α_i^new) = ψ(Σ_j α_j^old) + ln λ̂_i, where ln λ̂_i is the mean over the
    /// cloud of ln λ_i; ψ⁻¹ by Newton ([`inverse_digamma`]).
    ///
    /// The cloud must be non-empty, its vectors of one length m ≥ 2, with finite
    /// entries in [0, 1] summing to 1 within [`SUM_TOLERANCE`]. Each λ_i is
    /// floored at [`LN_FLOOR`] before the logarithm, so zeros give a finite
    /// (very negative) ln λ̂_i. The mean logs are computed in one pass over the
    /// data; each iteration then costs O(m).
    ///
    /// Initialisation by Minka's method of moments, s = (E λ_1 − E λ_1²) /
    /// Var λ_1, α = s · E(λ); all ones if that is degenerate (zero variance, a
    /// zero mean component, an α_i above the cap). Iterates are capped at
    /// [`ALPHA_CAP`]. When the MLE does not exist (all vectors equal: α grows
    /// without bound along the common vector) the fit stops at
    /// `max_iterations` with `converged = false` and a finite α.
    pub fn fit_mle(cloud: &[Vec<f64>], options: &FitOptions) -> Result<DirichletFit> {
        if options.tolerance.is_nan() || options.tolerance < 0.0 {
            return Err(Error::invalid(
                "options.tolerance",
                format!("{} is not a non-negative number", options.tolerance),
            ));
        }
        let Some(first) = cloud.first() else {
            return Err(Error::invalid("cloud", "no vectors to fit"));
        };
        let m = first.len();
        let mut mean_log = vec![0.0; m];
        let mut mean = vec![0.0; m];
        // Welford mean / sum of squared deviations of the first component.
        let (mut mean0, mut m2_0) = (0.0, 0.0);
        for (w, v) in cloud.iter().enumerate() {
            if v.len() != m {
                return Err(Error::invalid(
                    format!("cloud[{w}]"),
                    format!("has {} entries, cloud[0] has {m}", v.len()),
                ));
            }
            super::validate_probability_vector(v, &format!("cloud[{w}]"))?;
            if let Some((i, l)) = v.iter().enumerate().find(|(_, l)| **l > 1.0) {
                return Err(Error::invalid(
                    format!("cloud[{w}]"),
                    format!("entry {i} is {l}, expected a probability in [0, 1]"),
                ));
            }
            for ((ml, mu), &l) in mean_log.iter_mut().zip(&mut mean).zip(v) {
                *ml += l.max(LN_FLOOR).ln();
                *mu += l;
            }
            let d = v[0] - mean0;
            mean0 += d / (w + 1) as f64;
            m2_0 += d * (v[0] - mean0);
        }
        let n = cloud.len() as f64;
        mean_log.iter_mut().for_each(|v| *v /= n);
        mean.iter_mut().for_each(|v| *v /= n);

        // Method of moments: s = E1 (1 − E1) / Var1 − 1 = (E1 − E[λ1²]) / Var1.
        let var0 = m2_0 / n;
        let s = mean0 * (1.0 - mean0) / var0 - 1.0;
        let mut alpha: Vec<f64> = mean.iter().map(|&mu| s * mu).collect();
        if !alpha
            .iter()
            .all(|a| a.is_finite() && *a > 0.0 && *a <= ALPHA_CAP)
        {
            alpha.iter_mut().for_each(|a| *a = 1.0);
        }
        Self::fixed_point(alpha, &mean_log, options)
    }

    /// [`Dirichlet::fit_mle`] of a cloud given by its logarithms `ln λ`
    /// (each row's exponentials summing to 1), such as a sequential λ belief
    /// whose entries underflow in linear space: the mean logs are taken
    /// as they are, with no floor. Initialised at α = 1.
    pub fn fit_mle_ln<'a>(
        ln_cloud: impl IntoIterator<Item = &'a [f64]>,
        options: &FitOptions,
    ) -> Result<DirichletFit> {
        let mut mean_log: Vec<f64> = Vec::new();
        let mut n = 0usize;
        for (w, v) in ln_cloud.into_iter().enumerate() {
            if w == 0 {
                mean_log = vec![0.0; v.len()];
            }
            let m = mean_log.len();
            let total: f64 = v.iter().map(|l| l.exp()).sum();
            if v.len() != m || !v.iter().all(|l| *l <= 0.0) || (total - 1.0).abs() > SUM_TOLERANCE {
                return Err(Error::invalid(
                    format!("cloud[{w}]"),
                    format!("expected {m} logarithms ≤ 0 of probabilities summing to 1"),
                ));
            }
            mean_log.iter_mut().zip(v).for_each(|(ml, l)| *ml += l);
            n += 1;
        }
        if n == 0 {
            return Err(Error::invalid("cloud", "no vectors to fit"));
        }
        mean_log.iter_mut().for_each(|v| *v /= n as f64);
        Self::fixed_point(vec![1.0; mean_log.len()], &mean_log, options)
    }

    /// Minka's fixed point (6.100) from `alpha` for the mean logs `mean_log`.
    fn fixed_point(
        mut alpha: Vec<f64>,
        mean_log: &[f64],
        options: &FitOptions,
    ) -> Result<DirichletFit> {
        if options.tolerance.is_nan() || options.tolerance < 0.0 {
            return Err(Error::invalid(
                "options.tolerance",
                format!("{} is not a non-negative number", options.tolerance),
            ));
        }
        let mut iterations = 0;
        let mut converged = false;
        while iterations < options.max_iterations {
            iterations += 1;
            let psi0 = digamma(alpha.iter().sum());
            let mut max_rel: f64 = 0.0;
            let mut capped = false;
            for (a, &ml) in alpha.iter_mut().zip(mean_log) {
                let new = inverse_digamma(psi0 + ml).clamp(f64::MIN_POSITIVE, ALPHA_CAP);
                capped |= new >= ALPHA_CAP;
                max_rel = max_rel.max((new - *a).abs() / *a);
                *a = new;
            }
            if max_rel <= options.tolerance && !capped {
                converged = true;
                break;
            }
        }
        Ok(DirichletFit {
            dirichlet: Dirichlet::new(alpha)?,
            iterations,
            converged,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    /// Tanh-sinh (double-exponential) rule on (0, 1): (x, 1 − x, weight),
    /// step 1/32 on t ∈ [−4.5, 4.5]. Handles the algebraic endpoint
    /// singularities of α_i < 1; both x and 1 − x are computed without
    /// cancellation.
    fn tanh_sinh() -> Vec<(f64, f64, f64)> {
        let h = 1.0 / 32.0;
        (-144..=144)
            .map(|k| {
                let t = k as f64 * h;
                let u = std::f64::consts::FRAC_PI_2 * t.sinh();
                let x = 1.0 / (1.0 + (-2.0 * u).exp());
                let y = 1.0 / (1.0 + (2.0 * u).exp());
                let w = h * std::f64::consts::FRAC_PI_2 * t.cosh() / (2.0 * u.cosh().powi(2));
                (x, y, w)
            })
            .collect()
    }

    fn d(alpha: &[f64]) -> Dirichlet {
        Dirichlet::new(alpha.to_vec()).unwrap()
    }

    #[test]
    fn pdf_integrates_to_one_for_m2() {
        let rule = tanh_sinh();
        for alpha in [[1.0, 1.0], [2.0, 3.0], [0.7, 0.5], [5.0, 0.7], [30.0, 10.0]] {
            let dir = d(&alpha);
            let total: f64 = rule.iter().map(|&(x, y, w)| w * dir.pdf(&[x, y])).sum();
            assert!((total - 1.0).abs() < 1e-9, "{alpha:?}: {total}");
            // Entropy (6.101) against −∫ p ln p.
            let h: f64 = rule
                .iter()
                .map(|&(x, y, w)| {
                    let lp = dir.ln_pdf(&[x, y]);
                    -w * lp.exp() * lp
                })
                .sum();
            assert!(
                (h - dir.entropy()).abs() < 1e-8,
                "{alpha:?}: {h} vs {}",
                dir.entropy()
            );
        }
    }

    #[test]
    fn pdf_integrates_to_one_over_the_triangle() {
        // λ1 = x, λ2 = (1 − x) v, λ3 = (1 − x)(1 − v); Jacobian (1 − x).
        let rule = tanh_sinh();
        for alpha in [[2.0, 3.0, 4.0], [0.8, 1.5, 0.6]] {
            let dir = d(&alpha);
            let mut total = 0.0;
            for &(x, x1, wx) in &rule {
                for &(v, v1, wv) in &rule {
                    total += wx * wv * x1 * dir.pdf(&[x, x1 * v, x1 * v1]);
                }
            }
            assert!((total - 1.0).abs() < 1e-8, "{alpha:?}: {total}");
        }
    }

    #[test]
    fn entropy_of_uniform_is_minus_ln_simplex_volume() {
        let mut ln_fact = 0.0; // ln((m−1)!)
        for m in 2..=6 {
            ln_fact += ((m - 1) as f64).ln();
            let h = d(&vec![1.0; m]).entropy();
            assert!((h + ln_fact).abs() < 1e-13, "m={m}: {h} vs {}", -ln_fact);
        }
    }

    #[test]
    fn entropy_matches_monte_carlo() {
        let dir = d(&[2.0, 5.0, 0.7]);
        let mut rng = StdRng::seed_from_u64(7);
        let n = 100_000;
        let lp: Vec<f64> = (0..n).map(|_| -dir.ln_pdf(&dir.sample(&mut rng))).collect();
        let mean = lp.iter().sum::<f64>() / n as f64;
        let var = lp.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let se = (var / n as f64).sqrt();
        let h = dir.entropy();
        assert!((mean - h).abs() < 4.0 * se, "MC {mean} ± {se} vs {h}");
    }

    #[test]
    fn sample_mean_matches_alpha_over_alpha0() {
        let alpha = [2.0, 5.0, 0.7, 0.05];
        let dir = d(&alpha);
        let mut rng = StdRng::seed_from_u64(11);
        let n = 20_000;
        let mut sum = vec![0.0; alpha.len()];
        for _ in 0..n {
            for (s, v) in sum.iter_mut().zip(dir.sample(&mut rng)) {
                *s += v;
            }
        }
        let a0: f64 = alpha.iter().sum();
        for (i, (&a, &mu)) in alpha.iter().zip(&dir.mean()).enumerate() {
            assert!((mu - a / a0).abs() < 1e-15);
            let sd = (a * (a0 - a) / (a0 * a0 * (a0 + 1.0)) / n as f64).sqrt();
            let got = sum[i] / n as f64;
            assert!(
                (got - mu).abs() < 4.0 * sd,
                "component {i}: {got} vs {mu} (sd {sd})"
            );
        }
    }

    #[test]
    fn fit_recovers_alpha() {
        for (seed, alpha) in [
            (1u64, vec![2.0, 5.0, 0.7]),
            (2, vec![30.0, 10.0, 5.0, 1.0, 0.5]),
        ] {
            let dir = d(&alpha);
            let mut rng = StdRng::seed_from_u64(seed);
            let cloud: Vec<Vec<f64>> = (0..10_000).map(|_| dir.sample(&mut rng)).collect();
            let fit = Dirichlet::fit_mle(&cloud, &FitOptions::default()).unwrap();
            assert!(fit.converged, "{fit:?}");
            for (a, b) in fit.dirichlet.alpha().iter().zip(&alpha) {
                assert!(
                    (a - b).abs() < 0.05 * b,
                    "{alpha:?} -> {:?}",
                    fit.dirichlet.alpha()
                );
            }
            println!(
                "alpha {alpha:?} -> {:?} in {} iterations",
                fit.dirichlet.alpha(),
                fit.iterations
            );
        }
    }

    #[test]
    fn fit_of_logarithms_agrees_with_the_linear_fit() -> crate::TestResult {
        let dir = d(&[2.0, 5.0, 0.7]);
        let mut rng = StdRng::seed_from_u64(3);
        let cloud: Vec<Vec<f64>> = (0..2000).map(|_| dir.sample(&mut rng)).collect();
        let logs: Vec<Vec<f64>> = cloud
            .iter()
            .map(|v| v.iter().map(|x| x.ln()).collect())
            .collect();
        let options = FitOptions::default();
        let (linear, log) = (
            Dirichlet::fit_mle(&cloud, &options)?,
            Dirichlet::fit_mle_ln(logs.iter().map(Vec::as_slice), &options)?,
        );
        assert!(linear.converged && log.converged);
        for (a, b) in linear.dirichlet.alpha().iter().zip(log.dirichlet.alpha()) {
            assert!((a - b).abs() < 1e-8 * a, "{a} vs {b}");
        }
        // ln λ_i = −1000 underflows to 0 in linear space; the log fit sees it.
        let far: Vec<Vec<f64>> = (0..50)
            .map(|k| {
                let q = 0.2 + 0.012 * k as f64;
                vec![-1000.0 - k as f64, q.ln(), (1.0 - q).ln()]
            })
            .collect();
        let fit = Dirichlet::fit_mle_ln(far.iter().map(Vec::as_slice), &options)?;
        assert!(fit.dirichlet.alpha()[0] < 1e-2, "{fit:?}");
        assert!(Dirichlet::fit_mle_ln([&[0.1, -1.0][..]], &options).is_err());
        assert!(Dirichlet::fit_mle_ln(std::iter::empty(), &options).is_err());
        Ok(())
    }

    #[test]
    fn fit_of_degenerate_cloud_terminates() {
        let options = FitOptions::default();
        let same = vec![vec![0.2, 0.3, 0.5]; 50];
        let one = vec![vec![0.6, 0.4]];
        let with_zeros = vec![vec![1.0, 0.0]; 10];
        for cloud in [same, one, with_zeros] {
            let fit = Dirichlet::fit_mle(&cloud, &options).unwrap();
            assert!(!fit.converged, "{fit:?}");
            assert_eq!(fit.iterations, options.max_iterations);
            assert!(
                fit.dirichlet
                    .alpha()
                    .iter()
                    .all(|a| a.is_finite() && *a > 0.0),
                "{fit:?}"
            );
        }
        // The diverging iterates keep the direction of the common vector.
        let fit = Dirichlet::fit_mle(&vec![vec![0.2, 0.3, 0.5]; 50], &options).unwrap();
        for (mu, p) in fit.dirichlet.mean().iter().zip([0.2, 0.3, 0.5]) {
            assert!((mu - p).abs() < 1e-2, "{fit:?}");
        }
        // A zero in one vector of a spread cloud only gives a small α_i.
        let cloud = vec![
            vec![0.5, 0.5],
            vec![0.2, 0.8],
            vec![0.0, 1.0],
            vec![0.7, 0.3],
        ];
        let fit = Dirichlet::fit_mle(&cloud, &options).unwrap();
        assert!(
            fit.converged && fit.dirichlet.alpha().iter().all(|a| a.is_finite()),
            "{fit:?}"
        );
    }

    #[test]
    fn invalid_inputs_are_errors() {
        for alpha in [
            vec![],
            vec![1.0],
            vec![1.0, 0.0],
            vec![1.0, -2.0],
            vec![f64::NAN, 1.0],
            vec![f64::INFINITY, 1.0],
        ] {
            assert!(Dirichlet::new(alpha.clone()).is_err(), "{alpha:?}");
        }
        let o = FitOptions::default();
        let bad: [Vec<Vec<f64>>; 6] = [
            vec![],
            vec![vec![1.0]],
            vec![vec![0.5, 0.5], vec![0.2, 0.3, 0.5]],
            vec![vec![f64::NAN, 0.5]],
            vec![vec![-0.5, 1.5]],
            vec![vec![0.5, 0.6]],
        ];
        for cloud in bad {
            assert!(Dirichlet::fit_mle(&cloud, &o).is_err(), "{cloud:?}");
        }
        let nan_tol = FitOptions {
            tolerance: f64::NAN,
            ..o
        };
        assert!(Dirichlet::fit_mle(&[vec![0.5, 0.5]], &nan_tol).is_err());
        // ln_pdf outside the simplex / of the wrong length.
        let dir = d(&[2.0, 3.0]);
        assert_eq!(dir.ln_pdf(&[0.7, 0.7]), f64::NEG_INFINITY);
        assert_eq!(dir.ln_pdf(&[-0.1, 1.1]), f64::NEG_INFINITY);
        assert!(dir.ln_pdf(&[1.0]).is_nan());
        assert_eq!(dir.pdf(&[0.0, 1.0]), 0.0);
    }

    proptest! {
        #[test]
        fn samples_are_probability_vectors(
            alpha in prop::collection::vec(1e-3f64..1e3, 2..7),
            seed in any::<u64>(),
        ) {
            let dir = Dirichlet::new(alpha).unwrap();
            let mut rng = StdRng::seed_from_u64(seed);
            for _ in 0..20 {
                let l = dir.sample(&mut rng);
                prop_assert!((l.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{l:?}");
                prop_assert!(l.iter().all(|v| (0.0..=1.0).contains(v)), "{l:?}");
            }
        }
    }
}
