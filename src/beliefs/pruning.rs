//! Normalising and pruning the weights of a mixture belief (the hybrid
//! belief's class realizations, the DA-aware belief's (C, β) components):
//! one rule for both.

use crate::{Error, Result};

/// The most components a mixture belief may be told to keep (its
/// `max_components`): a bound on a typo, not a tuning.
pub const MAX_COMPONENTS: usize = 100_000;

/// A mixture component with a log weight.
pub trait Weighted {
    fn ln_weight(&self) -> f64;
    fn ln_weight_mut(&mut self) -> &mut f64;
}

/// ln Σ exp(tᵢ), stable; −∞ for no terms or all −∞.
pub fn log_sum_exp(terms: &[f64]) -> f64 {
    let max = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !max.is_finite() {
        return max;
    }
    max + terms.iter().map(|t| (t - max).exp()).sum::<f64>().ln()
}

/// Normalises the weights over **all** components, drops those lighter
/// than `prune_ratio` × the heaviest, keeps at most `max_components` (the
/// heaviest first, never none) and renormalises; returns how many were
/// dropped and whether the cap dropped any that the ratio kept. An all-zero
/// update is an error naming the step.
pub fn normalise_and_prune<T: Weighted>(
    components: &mut Vec<T>,
    prune_ratio: f64,
    max_components: usize,
    step: u32,
) -> Result<Pruned> {
    let ln_weights: Vec<f64> = components.iter().map(|c| c.ln_weight()).collect();
    let total = log_sum_exp(&ln_weights);
    if !total.is_finite() {
        return Err(Error::numerical(
            format!("step {step}"),
            "every component of the belief has zero (or undefined) weight: \
             the observations are impossible under every hypothesis",
        ));
    }
    for c in components.iter_mut() {
        *c.ln_weight_mut() -= total;
    }
    components.sort_by(|a, b| b.ln_weight().total_cmp(&a.ln_weight()));
    let floor = components[0].ln_weight() + prune_ratio.max(0.0).ln();
    // A component of weight exactly zero is no hypothesis, whatever the ratio.
    let above = components
        .iter()
        .take_while(|c| c.ln_weight() >= floor && c.ln_weight() > f64::NEG_INFINITY)
        .count();
    let keep = above.clamp(1, max_components.max(1));
    let dropped = components.len() - keep;
    components.truncate(keep);
    let total = log_sum_exp(&components.iter().map(|c| c.ln_weight()).collect::<Vec<_>>());
    for c in components.iter_mut() {
        *c.ln_weight_mut() -= total;
    }
    Ok(Pruned {
        dropped,
        capped: above > keep,
    })
}

/// What a pruning did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Pruned {
    pub dropped: usize,
    /// The component cap dropped components above the ratio's floor.
    pub capped: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    struct W(f64);
    impl Weighted for W {
        fn ln_weight(&self) -> f64 {
            self.0
        }
        fn ln_weight_mut(&mut self) -> &mut f64 {
            &mut self.0
        }
    }

    proptest::proptest! {
        /// Pruning never empties the belief, keeps the heaviest, respects the
        /// cap and the ratio, and leaves weights summing to 1.
        #[test]
        fn pruning_never_empties_and_normalises(
            ln in proptest::collection::vec(-50.0f64..5.0, 1..40),
            ratio in 0.0f64..=1.0,
            cap in 1usize..10,
        ) {
            let best = ln.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let mut c: Vec<W> = ln.iter().map(|v| W(*v)).collect();
            let pruned = normalise_and_prune(&mut c, ratio, cap, 1)
                .map_err(|e| proptest::test_runner::TestCaseError::fail(e.to_string()))?;
            proptest::prop_assert!(!c.is_empty() && c.len() <= cap);
            proptest::prop_assert_eq!(pruned.dropped + c.len(), ln.len());
            let total: f64 = c.iter().map(|w| w.0.exp()).sum();
            proptest::prop_assert!((total - 1.0).abs() < 1e-12);
            let lse = log_sum_exp(&ln);
            proptest::prop_assert!(c[0].0 >= (best - lse) - 1e-12, "the heaviest survives");
            for w in &c {
                proptest::prop_assert!(w.0 - c[0].0 >= ratio.ln() - 1e-12);
            }
        }
    }
}
