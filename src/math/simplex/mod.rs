//! The mathematics of probability vectors (the simplex).
//!
//! - [`logit`] / [`inverse_logit`]: the logit transform (6.14) with the last
//!   class as reference, and its inverse (6.79);
//! - [`lg`]: the logistic-Gaussian distribution LG(μ, Σ) (6.16), its moments and
//!   differential entropy (Lemma 6.4.1, (6.78)) by adaptive quadrature, and bounds;
//! - [`dirichlet`]: the Dirichlet distribution (6.98), its entropy (6.101) and
//!   maximum-likelihood fit (6.100);
//! - [`shannon_entropy`] and [`msde`] (6.102).

pub mod cloud;
pub mod dirichlet;
mod gaussian_softmax;
pub(crate) use gaussian_softmax::std_normal_cdf;
pub mod lg;
pub mod quadrature;
pub mod special;

use crate::{Error, Result};

/// Tolerance on `Σ γ_i = 1` accepted for a probability vector read from a user.
pub const SUM_TOLERANCE: f64 = 1e-6;

/// Checks that `p` is a probability vector: at least two entries, all finite
/// and non-negative, summing to 1 within [`SUM_TOLERANCE`]. `field` names the
/// vector in the error.
pub fn validate_probability_vector(p: &[f64], field: &str) -> Result<()> {
    if p.len() < 2 {
        return Err(Error::invalid(
            field,
            format!(
                "a probability vector needs at least 2 entries, got {}",
                p.len()
            ),
        ));
    }
    if let Some((i, v)) = p.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(Error::invalid(
            field,
            format!("entry {i} is {v}, expected a finite number"),
        ));
    }
    if let Some((i, v)) = p.iter().enumerate().find(|(_, v)| **v < 0.0) {
        return Err(Error::invalid(
            field,
            format!(
                "entry {i} is {}, expected a non-negative probability",
                crate::error::readable(*v)
            ),
        ));
    }
    let sum: f64 = p.iter().sum();
    if (sum - 1.0).abs() > SUM_TOLERANCE {
        return Err(Error::invalid(
            field,
            format!("entries sum to {sum}, expected 1 (tolerance {SUM_TOLERANCE:e})"),
        ));
    }
    Ok(())
}

/// Logit transform (6.14): `lγ_i = ln(γ_i / γ_{m-1})` for `i < m-1`, the last
/// class being the reference, so `lγ ∈ R^{m-1}`.
///
/// Computed as a difference of logarithms, so probabilities near 0 or 1 keep
/// their precision. A zero entry, which has no finite logit, is floored at
/// [`LOGIT_FLOOR`] (ln ≈ −87.3): the result is always finite for a valid
/// probability vector, never NaN.
pub fn logit(gamma: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(gamma.len().saturating_sub(1));
    logit_into(gamma, &mut out);
    out
}

/// [`logit`] into a caller-owned buffer (cleared first); avoids allocation in loops.
pub fn logit_into(gamma: &[f64], out: &mut Vec<f64>) {
    out.clear();
    let Some((&last, head)) = gamma.split_last() else {
        return;
    };
    let ln_ref = safe_ln(last);
    out.extend(head.iter().map(|&g| safe_ln(g) - ln_ref));
}

/// The floor of a probability before its logarithm in [`logit`]: the
/// smallest positive normal float32, 1.2e-38 (docs/design.md#choices-where-the-thesis-is-silent).
/// A classifier's float32 softmax gives exactly 0 only below it, so a zero
/// becomes the most extreme value the classifier could have reported, not
/// the f64 limit (ln ≈ −708) that would dominate E(lγ) and Σ(lγ).
pub const LOGIT_FLOOR: f64 = f32::MIN_POSITIVE as f64;

/// How many entries of `gamma` are below [`LOGIT_FLOOR`] (floored by [`logit`]).
pub fn floored_entries(gamma: &[f64]) -> usize {
    gamma.iter().filter(|g| **g < LOGIT_FLOOR).count()
}

fn safe_ln(p: f64) -> f64 {
    p.max(LOGIT_FLOOR).ln()
}

/// Inverse logit (6.79): the softmax of `[lγ, 0]`, i.e. of the logits with the
/// reference class's fixed 0 appended. Shifted by the maximum so that no
/// exponential overflows.
pub fn inverse_logit(llambda: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; llambda.len() + 1];
    inverse_logit_into(llambda, &mut out);
    out
}

/// [`inverse_logit`] into `out`, which must have length `llambda.len() + 1`
/// (crate-internal: every caller sizes `out` from `llambda`).
pub(crate) fn inverse_logit_into(llambda: &[f64], out: &mut [f64]) {
    assert_eq!(
        out.len(),
        llambda.len() + 1,
        "inverse_logit_into: out needs m entries"
    );
    let max = max_with_zero(llambda);
    let mut sum = 0.0;
    for (o, &l) in out.iter_mut().zip(llambda) {
        *o = (l - max).exp();
        sum += *o;
    }
    let last = (-max).exp();
    sum += last;
    out[llambda.len()] = last;
    out.iter_mut().for_each(|o| *o /= sum);
}

/// `max(0, max_j x_j)`: the largest logit including the reference class's 0.
pub(crate) fn max_with_zero(x: &[f64]) -> f64 {
    x.iter().fold(0.0_f64, |a, &b| a.max(b))
}

/// `ln(1 + Σ_j e^{x_j})`, the log-normaliser of the inverse logit, computed
/// without overflow (log-sum-exp with the implicit 0 of the reference class).
pub fn log_normaliser(x: &[f64]) -> f64 {
    let max = max_with_zero(x);
    let sum: f64 = (-max).exp() + x.iter().map(|&v| (v - max).exp()).sum::<f64>();
    max + sum.ln()
}

/// Shannon entropy `−Σ p_i ln p_i` (nats) of a probability vector, with
/// `0 ln 0 = 0`. Used for H(E(λ)) in reward R2 (6.109).
pub fn shannon_entropy(p: &[f64]) -> f64 {
    -p.iter()
        .filter(|&&v| v > 0.0)
        .map(|&v| v * v.ln())
        .sum::<f64>()
}

/// MSDE (6.102): `(1/m) Σ_i (λ_gt,i − E(λ_i))²`, with `λ_gt` the one-hot
/// vector of `true_class`. 0 is ideal; the uniform vector scores `(m−1)/m²`.
/// Errors if `true_class` is not one of the m classes.
pub fn msde(true_class: usize, expected_lambda: &[f64]) -> Result<f64> {
    let m = expected_lambda.len();
    if true_class >= m {
        return Err(Error::invalid(
            "true class",
            format!("class {true_class} out of range for {m} classes"),
        ));
    }
    let m = m as f64;
    Ok(expected_lambda
        .iter()
        .enumerate()
        .map(|(i, &e)| {
            let gt = if i == true_class { 1.0 } else { 0.0 };
            (gt - e).powi(2)
        })
        .sum::<f64>()
        / m)
}

#[cfg(test)]
mod tests {
    use crate::TestResult;

    use super::*;
    use proptest::prelude::*;

    #[test]
    fn logit_of_known_vector() {
        let l = logit(&[0.2, 0.3, 0.5]);
        assert!((l[0] - (0.4f64).ln()).abs() < 1e-15);
        assert!((l[1] - (0.6f64).ln()).abs() < 1e-15);
    }

    #[test]
    fn logit_is_finite_at_the_edges() {
        for p in [
            vec![1.0, 0.0],
            vec![0.0, 1.0],
            vec![1e-320, 1.0 - 1e-16],
            vec![0.0, 0.0, 1.0],
        ] {
            let l = logit(&p);
            assert!(l.iter().all(|v| v.is_finite()), "{p:?} -> {l:?}");
            let back = inverse_logit(&l);
            assert!(back.iter().all(|v| v.is_finite()));
        }
        // Precision near 0 is kept down to the floor: ln(1e-30 / 1) exactly.
        let l = logit(&[1e-30, 1.0]);
        assert!((l[0] - (1e-30f64).ln()).abs() < 1e-12);
        // A zero (and anything below the floor) becomes the floor, counted.
        let floor = LOGIT_FLOOR.ln();
        assert!((floor + 87.336).abs() < 1e-3, "{floor}");
        assert_eq!(logit(&[0.0, 1.0]), vec![floor]);
        assert_eq!(logit(&[1e-200, 1.0]), vec![floor]);
        assert_eq!(floored_entries(&[0.0, 1e-200, 1e-30, 1.0]), 2);
    }

    #[test]
    fn inverse_logit_survives_huge_logits() {
        let p = inverse_logit(&[800.0, -800.0]);
        assert_eq!(p, vec![1.0, 0.0, 0.0]);
        let p = inverse_logit(&[-800.0]);
        assert!(p[0] == 0.0 && p[1] == 1.0);
    }

    #[test]
    fn log_normaliser_matches_direct_formula() {
        let x = [0.3, -1.2, 2.0];
        let direct = (1.0 + x.iter().map(|v: &f64| v.exp()).sum::<f64>()).ln();
        assert!((log_normaliser(&x) - direct).abs() < 1e-14);
        assert!((log_normaliser(&[1000.0]) - 1000.0).abs() < 1e-12);
    }

    #[test]
    fn msde_of_uniform_is_m_minus_1_over_m_squared() -> TestResult {
        for m in 2..8 {
            let u = vec![1.0 / m as f64; m];
            let expected = (m as f64 - 1.0) / (m * m) as f64;
            assert!((msde(0, &u)? - expected).abs() < 1e-15);
        }
        assert_eq!(msde(1, &[0.0, 1.0])?, 0.0);
        assert!((msde(0, &[0.25, 0.75])? - 0.5625).abs() < 1e-15);
        assert!(msde(2, &[0.5, 0.5]).is_err());
        Ok(())
    }

    #[test]
    fn shannon_entropy_closed_forms() {
        assert!((shannon_entropy(&[0.5, 0.5]) - 2f64.ln()).abs() < 1e-15);
        assert_eq!(shannon_entropy(&[1.0, 0.0, 0.0]), 0.0);
        let u = vec![0.2; 5];
        assert!((shannon_entropy(&u) - 5f64.ln()).abs() < 1e-14);
    }

    #[test]
    fn validation_rejects_bad_vectors() {
        assert!(validate_probability_vector(&[0.5, 0.5], "g").is_ok());
        assert!(validate_probability_vector(&[-0.1, 1.1], "g").is_err());
        assert!(validate_probability_vector(&[0.5, 0.4], "g").is_err());
        assert!(validate_probability_vector(&[f64::NAN, 1.0], "g").is_err());
        assert!(validate_probability_vector(&[1.0], "g").is_err());
    }

    proptest! {
        #[test]
        fn inverse_logit_is_a_probability_vector(l in prop::collection::vec(-60.0f64..60.0, 1..6)) {
            let p = inverse_logit(&l);
            prop_assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            prop_assert!(p.iter().all(|&v| (0.0..=1.0).contains(&v)));
        }

        #[test]
        fn logit_round_trips(l in prop::collection::vec(-30.0f64..30.0, 1..6)) {
            let back = logit(&inverse_logit(&l));
            for (a, b) in l.iter().zip(&back) {
                prop_assert!((a - b).abs() < 1e-9, "{a} vs {b}");
            }
        }
    }
}
