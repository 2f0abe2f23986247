//! What a training is asked to do and what it measured, apart from the
//! training itself (burn, the crate `eusbsp-train`): the
//! hyper-parameters of `eusbsp train --config`, the loss values and metrics
//! stored in a model's manifest, and the validation split by viewpoint, which
//! `evaluate-model` repeats.

use super::architecture::{Activation, Architecture};
use crate::models::training_set::TrainingSample;
use crate::{Error, Result};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Hyper-parameters (`eusbsp train --config FILE.toml`; every field optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainingConfig {
    /// Hidden-layer widths of every network.
    pub hidden: Vec<usize>,
    pub activation: Activation,
    /// κ of (6.111); the thesis uses 0.005.
    pub kappa: f64,
    pub learning_rate: f64,
    /// Rows per Adam step.
    pub batch_size: usize,
    pub max_epochs: usize,
    /// Stop after this many epochs without a better validation loss.
    pub patience: usize,
    /// Share of the viewpoints held out for validation.
    pub validation_fraction: f64,
    pub seed: u64,
}

impl Default for TrainingConfig {
    fn default() -> Self {
        Self {
            hidden: vec![32, 32],
            activation: Activation::Tanh,
            kappa: 0.005,
            learning_rate: 3e-3,
            batch_size: 250,
            max_epochs: 400,
            patience: 40,
            validation_fraction: 0.2,
            seed: 0,
        }
    }
}

/// The largest Frobenius weight κ (6.111): far above any useful value (the
/// thesis' is 0.005), low enough that the loss stays finite in f32.
pub const MAX_KAPPA: f64 = 1e6;

impl TrainingConfig {
    /// Reads a TOML file of hyper-parameters.
    pub fn read_toml(path: &std::path::Path) -> Result<Self> {
        crate::fs::read_toml(path)
    }

    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, msg: String| Err(Error::invalid(format!("training.{field}"), msg));
        Architecture::check_hidden(&self.hidden, "training.hidden")?;
        if !(0.0..=MAX_KAPPA).contains(&self.kappa) {
            return bad(
                "kappa",
                format!(
                    "must lie in [0, {MAX_KAPPA:e}] (the thesis uses 0.005), got {}",
                    self.kappa
                ),
            );
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad(
                "learning_rate",
                format!("must be > 0, got {}", self.learning_rate),
            );
        }
        if self.batch_size == 0 || self.max_epochs == 0 {
            return bad("batch_size", "batch_size and max_epochs must be ≥ 1".into());
        }
        if !(0.0..1.0).contains(&self.validation_fraction) {
            return bad(
                "validation_fraction",
                format!("must lie in [0, 1), got {}", self.validation_fraction),
            );
        }
        Ok(())
    }
}

/// The three loss terms, averaged as in [`loss`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LossValues {
    /// (6.110), mean over rows.
    pub mean: f64,
    /// (6.112), mean over rows.
    pub cov: f64,
    /// (6.113), mean over viewpoints (before κ).
    pub frobenius: f64,
    /// mean + cov + κ·frobenius.
    pub total: f64,
}

/// What training measured, stored in the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingMetrics {
    pub rows: usize,
    pub train_viewpoints: usize,
    pub validation_viewpoints: usize,
    pub epochs: usize,
    pub best_epoch: usize,
    pub train: LossValues,
    /// `None` without a validation split.
    pub validation: Option<LossValues>,
    pub seconds: f64,
}

/// Row indices of the training and validation parts. Rows that share a
/// viewpoint (ψ, θ) — the classes' clouds of one turntable position — land
/// on the same side, so validation measures generalisation to new viewpoints.
pub fn split_by_viewpoint(
    samples: &[TrainingSample],
    validation_fraction: f64,
    seed: u64,
) -> (Vec<usize>, Vec<usize>) {
    let mut keys: Vec<(u64, u64)> = Vec::new();
    let mut groups: HashMap<(u64, u64), Vec<usize>> = HashMap::new();
    for (i, s) in samples.iter().enumerate() {
        let key = (s.viewpoint.psi.to_bits(), s.viewpoint.theta.to_bits());
        groups
            .entry(key)
            .or_insert_with(|| {
                keys.push(key);
                Vec::new()
            })
            .push(i);
    }
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    keys.shuffle(&mut rng);
    let n_val = if validation_fraction > 0.0 && keys.len() >= 2 {
        ((validation_fraction * keys.len() as f64).round() as usize).clamp(1, keys.len() - 1)
    } else {
        0
    };
    let collect = |ks: &[(u64, u64)]| {
        let mut rows: Vec<usize> = ks.iter().flat_map(|k| groups[k].iter().copied()).collect();
        rows.sort_unstable();
        rows
    };
    (collect(&keys[n_val..]), collect(&keys[..n_val]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::training_set::{simulate, ViewpointLayout};
    use crate::models::SimMClass;

    use crate::TestResult;

    #[test]
    fn the_split_keeps_viewpoints_whole() -> TestResult {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let set = simulate(
            &SimMClass::new(4)?,
            (0..4).map(|c| c.to_string()).collect(),
            ViewpointLayout::Random {
                count: 50,
                theta_max: 0.3,
            },
            5,
            &mut rng,
        )?;
        let (train, val) = split_by_viewpoint(&set.samples, 0.2, 7);
        assert_eq!(train.len() + val.len(), 200);
        assert_eq!(val.len(), 40, "10 of 50 viewpoints, 4 rows each");
        let key = |i: &usize| {
            (
                set.samples[*i].viewpoint.psi.to_bits(),
                set.samples[*i].viewpoint.theta.to_bits(),
            )
        };
        let held: std::collections::HashSet<_> = val.iter().map(key).collect();
        assert!(train.iter().all(|i| !held.contains(&key(i))));
        assert_eq!(split_by_viewpoint(&set.samples, 0.2, 7), (train, val));
        Ok(())
    }
}
