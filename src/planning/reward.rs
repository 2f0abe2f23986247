//! Rewards over the objects' class posteriors: R1 (6.108) and R2 (6.109).

use crate::math::simplex::lg::{Accuracy, Estimate, LogisticGaussian};
use crate::math::simplex::shannon_entropy;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex};

/// A value with the estimated absolute error of its computation (0 where
/// it is closed-form), and the integrand evaluations it cost. Unlike an
/// [`Estimate`], which is one integral with its scheme and tolerance, this
/// is what a reward combines: several objects' values, some exact, with
/// their errors propagated.
#[derive(Debug, Clone, PartialEq)]
pub struct WithError<T> {
    pub value: T,
    pub error: f64,
    pub evaluations: usize,
}

impl<T> WithError<T> {
    /// A value computed exactly (to rounding).
    pub fn exact(value: T) -> Self {
        WithError {
            value,
            error: 0.0,
            evaluations: 0,
        }
    }
}

impl<T> From<Estimate<T>> for WithError<T> {
    fn from(e: Estimate<T>) -> Self {
        WithError {
            value: e.value,
            error: e.error,
            evaluations: e.evaluations,
        }
    }
}

/// An object's class posterior as a reward sees it, each quantity to the
/// accuracy asked (an exact one ignores it).
pub trait ClassPosterior {
    /// E(λ); the error holds for every entry.
    fn expected_lambda(&self, accuracy: Accuracy) -> WithError<Vec<f64>>;
    /// H(λ): the differential entropy of b[λ] (Lemma 6.4.1 for a
    /// logistic-Gaussian), or the Shannon entropy of a categorical belief,
    /// which has no spread over λ.
    fn entropy(&self, accuracy: Accuracy) -> WithError<f64>;
}

impl ClassPosterior for LogisticGaussian {
    fn expected_lambda(&self, accuracy: Accuracy) -> WithError<Vec<f64>> {
        LogisticGaussian::expected_lambda(self, accuracy).into()
    }
    fn entropy(&self, accuracy: Accuracy) -> WithError<f64> {
        LogisticGaussian::entropy(self, accuracy).into()
    }
}

/// A logistic-Gaussian that keeps what it computed, per accuracy asked, so
/// that the predicted beliefs sharing it (an object whose l-λ marginal a
/// step left bit-identical) compute each quantity once. A quantity
/// recomputed would be the same bits: sharing changes no result.
#[derive(Clone)]
pub struct Memoised(Arc<MemoisedLg>);

struct MemoisedLg {
    lg: LogisticGaussian,
    entropy: Mutex<Vec<(Accuracy, WithError<f64>)>>,
    expected_lambda: Mutex<Vec<(Accuracy, WithError<Vec<f64>>)>>,
}

impl Memoised {
    pub fn new(lg: LogisticGaussian) -> Self {
        Memoised(Arc::new(MemoisedLg {
            lg,
            entropy: Mutex::new(Vec::new()),
            expected_lambda: Mutex::new(Vec::new()),
        }))
    }

    /// Whether this is LG(mean, cov), bit for bit.
    pub fn is(&self, mean: &[f64], cov: &DMatrix<f64>) -> bool {
        self.0.lg.mean_logit() == mean && self.0.lg.cov_logit() == cov
    }
}

/// The value memoised at `accuracy`, or computed (and then kept) by
/// `compute`; a computation repeated for a memo no longer there (a
/// poisoned lock) gives the same value. A memoised value costs no
/// evaluations.
fn memoised<T: Clone>(
    memo: &Mutex<Vec<(Accuracy, WithError<T>)>>,
    accuracy: Accuracy,
    compute: impl FnOnce() -> WithError<T>,
) -> WithError<T> {
    let kept = memo.lock().ok().and_then(|m| {
        m.iter()
            .find(|(a, _)| *a == accuracy)
            .map(|(_, v)| WithError {
                evaluations: 0,
                ..v.clone()
            })
    });
    kept.unwrap_or_else(|| {
        let value = compute();
        if let Ok(mut m) = memo.lock() {
            m.push((accuracy, value.clone()));
        }
        value
    })
}

impl ClassPosterior for Memoised {
    fn expected_lambda(&self, accuracy: Accuracy) -> WithError<Vec<f64>> {
        memoised(&self.0.expected_lambda, accuracy, || {
            ClassPosterior::expected_lambda(&self.0.lg, accuracy)
        })
    }
    fn entropy(&self, accuracy: Accuracy) -> WithError<f64> {
        memoised(&self.0.entropy, accuracy, || {
            ClassPosterior::entropy(&self.0.lg, accuracy)
        })
    }
}

/// A class posterior whose E(λ) and H(λ) were computed once (the l-λ prior
/// of the objects not seen yet, shared by every predicted belief), at
/// [`Summarised::ACCURACY`]: a finer request gets the same values, whose
/// errors say so.
#[derive(Debug, Clone, PartialEq)]
pub struct Summarised {
    pub expected_lambda: WithError<Vec<f64>>,
    pub entropy: WithError<f64>,
}

impl Summarised {
    /// The accuracy of a summary: the finest a decision refines to.
    pub const ACCURACY: Accuracy = Accuracy::REPORTING;

    pub fn of(posterior: &dyn ClassPosterior) -> Self {
        Summarised {
            expected_lambda: posterior.expected_lambda(Self::ACCURACY),
            entropy: posterior.entropy(Self::ACCURACY),
        }
    }
}

impl ClassPosterior for Summarised {
    fn expected_lambda(&self, _: Accuracy) -> WithError<Vec<f64>> {
        WithError {
            evaluations: 0,
            ..self.expected_lambda.clone()
        }
    }
    fn entropy(&self, _: Accuracy) -> WithError<f64> {
        WithError {
            evaluations: 0,
            ..self.entropy.clone()
        }
    }
}

/// A class posterior without epistemic spread (WEU): the class marginal.
#[derive(Debug, Clone, PartialEq)]
pub struct Categorical(pub Vec<f64>);

impl ClassPosterior for Categorical {
    fn expected_lambda(&self, _: Accuracy) -> WithError<Vec<f64>> {
        WithError::exact(self.0.clone())
    }
    fn entropy(&self, _: Accuracy) -> WithError<f64> {
        WithError::exact(shannon_entropy(&self.0))
    }
}

/// A reward over the class posteriors of the objects seen so far. The
/// error sums the objects' errors propagated through the reward; each
/// object's quantity is computed to `accuracy`.
pub trait Reward: Send + Sync {
    fn name(&self) -> String;
    fn reward(&self, objects: &[Box<dyn ClassPosterior>], accuracy: Accuracy) -> WithError<f64>;
}

/// Adds up per-object terms and their errors.
fn sum_terms(terms: impl Iterator<Item = WithError<f64>>) -> WithError<f64> {
    terms.fold(WithError::exact(0.0), |acc, t| WithError {
        value: acc.value + t.value,
        error: acc.error + t.error,
        evaluations: acc.evaluations + t.evaluations,
    })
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
    fn reward(&self, objects: &[Box<dyn ClassPosterior>], accuracy: Accuracy) -> WithError<f64> {
        // The cap is 1-Lipschitz: it keeps each error a bound. NaN stays
        // NaN (f64::min would return R_max for it).
        sum_terms(objects.iter().map(|o| {
            let h = o.entropy(accuracy);
            let v = -h.value;
            WithError {
                value: if v.is_nan() { v } else { v.min(self.r_max) },
                ..h
            }
        }))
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
    fn reward(&self, objects: &[Box<dyn ClassPosterior>], accuracy: Accuracy) -> WithError<f64> {
        sum_terms(objects.iter().map(|o| {
            let p = o.expected_lambda(accuracy);
            WithError {
                value: -shannon_entropy(&p.value),
                error: shannon_entropy_error(&p.value, p.error),
                evaluations: p.evaluations,
            }
        }))
    }
}

/// The most |H(p) − H(p̂)| for a p within `error` of p̂ in every entry:
/// per entry, the largest change of the convex q ln q over the interval,
/// found at its ends or at its minimum 1/e (the true q lies in [0, 1]).
pub(in crate::planning) fn shannon_entropy_error(p: &[f64], error: f64) -> f64 {
    if error == 0.0 {
        return 0.0;
    }
    // As `shannon_entropy` counts an entry: q ln q, 0 for q ≤ 0.
    let f = |q: f64| if q > 0.0 { q * q.ln() } else { 0.0 };
    let min_point = (-1.0f64).exp();
    p.iter()
        .map(|&v| {
            let low = (v - error).max(0.0);
            let high = (v + error).min(1.0).max(low);
            let inner = (low < min_point && min_point < high).then_some(min_point);
            [Some(low), Some(high), inner]
                .into_iter()
                .flatten()
                .map(|q| (f(q) - f(v)).abs())
                .fold(0.0, f64::max)
        })
        .sum()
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
