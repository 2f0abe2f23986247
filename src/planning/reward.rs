//! Rewards over the objects' class posteriors: R1 (6.108) and R2 (6.109).

use crate::math::simplex::lg::{Accuracy, LogisticGaussian};
use crate::math::simplex::shannon_entropy;
use serde::{Deserialize, Serialize};

/// An object's class posterior as a reward sees it.
pub trait ClassPosterior {
    /// E(λ).
    fn expected_lambda(&self) -> Vec<f64>;
    /// H(λ): the differential entropy of b[λ] (Lemma 6.4.1 for a
    /// logistic-Gaussian), or the Shannon entropy of a categorical belief,
    /// which has no spread over λ.
    fn entropy(&self) -> f64;
}

/// A logistic-Gaussian seen by a reward: E(λ) and H(λ) to
/// [`Accuracy::PLANNING`].
impl ClassPosterior for LogisticGaussian {
    fn expected_lambda(&self) -> Vec<f64> {
        LogisticGaussian::expected_lambda(self, Accuracy::PLANNING).value
    }
    fn entropy(&self) -> f64 {
        LogisticGaussian::entropy(self, Accuracy::PLANNING).value
    }
}

/// A class posterior whose E(λ) and H(λ) were computed once (the l-λ prior
/// of the objects not seen yet, shared by every predicted belief).
#[derive(Debug, Clone, PartialEq)]
pub struct Summarised {
    pub expected_lambda: Vec<f64>,
    pub entropy: f64,
}

impl Summarised {
    pub fn of(posterior: &dyn ClassPosterior) -> Self {
        Summarised {
            expected_lambda: posterior.expected_lambda(),
            entropy: posterior.entropy(),
        }
    }
}

impl ClassPosterior for Summarised {
    fn expected_lambda(&self) -> Vec<f64> {
        self.expected_lambda.clone()
    }
    fn entropy(&self) -> f64 {
        self.entropy
    }
}

/// A class posterior without epistemic spread (WEU): the class marginal.
#[derive(Debug, Clone, PartialEq)]
pub struct Categorical(pub Vec<f64>);

impl ClassPosterior for Categorical {
    fn expected_lambda(&self) -> Vec<f64> {
        self.0.clone()
    }
    fn entropy(&self) -> f64 {
        shannon_entropy(&self.0)
    }
}

/// A reward over the class posteriors of the objects seen so far.
pub trait Reward: Send + Sync {
    fn name(&self) -> String;
    fn reward(&self, objects: &[Box<dyn ClassPosterior>]) -> f64;
}

/// R1 (6.108): Σ_o min(−H(λ^o), R_max).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct R1 {
    pub r_max: f64,
}

impl Reward for R1 {
    fn name(&self) -> String {
        RewardSpec::R1.name().into()
    }
    fn reward(&self, objects: &[Box<dyn ClassPosterior>]) -> f64 {
        // NaN stays NaN (f64::min would return R_max for it).
        objects
            .iter()
            .map(|o| {
                let v = -o.entropy();
                if v.is_nan() {
                    v
                } else {
                    v.min(self.r_max)
                }
            })
            .sum()
    }
}

/// R2 (6.109): −Σ_o H(E(λ^o)), the Shannon entropy of the expected class
/// vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct R2;

impl Reward for R2 {
    fn name(&self) -> String {
        RewardSpec::R2.name().into()
    }
    fn reward(&self, objects: &[Box<dyn ClassPosterior>]) -> f64 {
        objects
            .iter()
            .map(|o| -shannon_entropy(&o.expected_lambda()))
            .sum()
    }
}

/// A reward named in a config.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RewardSpec {
    R1,
    R2,
}

impl RewardSpec {
    /// The name in configs and method names: `r1`, `r2`.
    pub fn name(self) -> &'static str {
        match self {
            RewardSpec::R1 => "r1",
            RewardSpec::R2 => "r2",
        }
    }

    pub fn build(self, r_max: f64) -> Box<dyn Reward> {
        match self {
            RewardSpec::R1 => Box::new(R1 { r_max }),
            RewardSpec::R2 => Box::new(R2),
        }
    }
}
