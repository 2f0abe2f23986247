//! Predicting a belief after an action: the interface a planner rolls
//! forward, and its JLP and hybrid (WEU, MH) implementations.

use crate::math::camera::CameraConfig;
use crate::math::geometry::Pose2;
use crate::math::simplex::lg::LogisticGaussian;
use crate::models::ClassifierUncertaintyModel;
use crate::planning::reward::{ClassPosterior, Summarised};
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};
use std::sync::Arc;

pub mod hybrid;
pub mod jlp;

/// What every prediction needs besides the belief: the classifier
/// uncertainty model, the camera, the noise of motion and of geometric
/// measurements, and the l-λ prior N(l-λ₀, Σ₀) (which scores objects not
/// seen yet).
pub struct PredictionContext {
    pub model: Arc<dyn ClassifierUncertaintyModel>,
    pub camera: CameraConfig,
    pub motion_sigmas: [f64; 3],
    pub geometric_sigmas: [f64; 3],
    pub llambda0: DVector<f64>,
    pub llambda0_cov: DMatrix<f64>,
    /// E(λ) and H(λ) of the l-λ prior, computed on first use (`None`: the
    /// prior is not a logistic-Gaussian).
    prior_summary: std::sync::OnceLock<Option<Summarised>>,
}

impl PredictionContext {
    /// The context of a log's `noise`, a `camera` and the l-λ prior.
    pub fn new(
        model: Arc<dyn ClassifierUncertaintyModel>,
        camera: CameraConfig,
        noise: &crate::io::measurement_log::Noise,
        llambda0: DVector<f64>,
        llambda0_cov: DMatrix<f64>,
    ) -> Self {
        PredictionContext {
            model,
            camera,
            motion_sigmas: noise.motion_sigmas,
            geometric_sigmas: noise.geometric_sigmas,
            llambda0,
            llambda0_cov,
            prior_summary: std::sync::OnceLock::new(),
        }
    }

    /// The class posterior of an object not seen yet: the l-λ prior's E(λ)
    /// and H(λ), integrated once for the whole planning run.
    pub fn prior_posterior(&self) -> Result<Box<dyn ClassPosterior>> {
        self.prior_summary
            .get_or_init(|| {
                LogisticGaussian::new(
                    self.llambda0.iter().copied().collect(),
                    self.llambda0_cov.clone(),
                )
                .ok()
                .map(|lg| Summarised::of(&lg))
            })
            .clone()
            .map(|s| Box::new(s) as Box<dyn ClassPosterior>)
            .ok_or_else(|| {
                Error::numerical(
                    "llambda0_cov",
                    "the l-λ prior is not a logistic-Gaussian (Σ₀ not positive definite)",
                )
            })
    }
}

/// A belief a planner can roll forward.
pub trait PlanningBelief: Sized + Send + Sync {
    /// The belief after `motion` with measurements sampled from the belief
    /// itself and the classifier uncertainty model.
    fn predict(&self, motion: &Pose2, rng: &mut dyn Rng) -> Result<Self>;
    /// The class posteriors of every object of the map, the objects not
    /// seen yet at their prior: a reward must not gain by looking away.
    fn class_posteriors(&self) -> Result<Vec<Box<dyn ClassPosterior>>>;
    /// The motions available from this belief, when they depend on where
    /// it is (the moves of an image-graph node, for AVD); `None`: the
    /// planner's whole action set (the simulation's motion primitives).
    fn available_actions(&self) -> Option<Vec<Pose2>> {
        None
    }
}

/// A draw from Cat(p).
pub(in crate::planning) fn sample_categorical(p: &[f64], rng: &mut dyn Rng) -> usize {
    let u: f64 = rng.random();
    let mut acc = 0.0;
    for (c, v) in p.iter().enumerate() {
        acc += v;
        if u < acc {
            return c;
        }
    }
    p.len() - 1
}

/// A draw from N(0, cov) by its Cholesky factor.
pub(in crate::planning) fn sample_normal(
    cov: &DMatrix<f64>,
    rng: &mut dyn Rng,
) -> Result<DVector<f64>> {
    let l = cov
        .clone()
        .cholesky()
        .ok_or_else(|| Error::numerical("planning", "a marginal is not positive definite"))?
        .l();
    let z = DVector::from_fn(cov.nrows(), |_, _| StandardNormal.sample(&mut *rng));
    Ok(l * z)
}
