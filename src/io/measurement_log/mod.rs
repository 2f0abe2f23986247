//! The measurement log (`*.measurements.jsonl`): the replayable record of one
//! run — a header line (classes, classifier model, noise, priors, optional
//! ground truth) followed by one line per time step k = 1, 2, … with the
//! odometry and the observations (geometric measurement and γ cloud) of that
//! step. See docs/design.md#measurement-log.
//!
//! Every log is validated both when read and before it is written, so a file
//! this module accepts or produces is always usable by the inference code.

use crate::models::ClassifierModelSpec;
use serde::{Deserialize, Serialize};
mod file;
mod summary;
mod validate;

pub use summary::{MeasurementSummary, ObjectSummary};
pub(crate) use validate::{check_llambda_prior, check_sigmas};

/// Value of the header's `format` field.
pub const FORMAT: &str = "eusbsp-measurements";

/// Format version this module reads and writes.
pub const VERSION: u32 = 1;

/// Relative tolerance for the symmetry of the prior l-λ covariance.
const SYMMETRY_TOLERANCE: f64 = 1e-9;

/// Line 1 of a measurement log: what every step line refers to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeasurementHeader {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`VERSION`].
    pub version: u32,
    /// Names of the m candidate classes, in class-index order.
    pub classes: Vec<String>,
    /// The classifier uncertainty model the clouds are interpreted with.
    pub classifier_model: ClassifierModelSpec,
    /// Measurement noise of odometry and geometric measurements.
    pub noise: Noise,
    /// Prior belief over robot pose, object poses and l-λ.
    pub prior: Prior,
    /// True object poses and classes, when known (simulation, labelled data).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_truth: Option<GroundTruth>,
}

/// Standard deviations (σx, σy, σyaw) of the Gaussian measurement noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Noise {
    /// Odometry noise, in the previous robot frame.
    pub motion_sigmas: [f64; 3],
    /// Noise of the geometric measurement z^g (object pose in the robot frame).
    pub geometric_sigmas: [f64; 3],
}

/// Prior belief at time 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Prior {
    /// Prior over the initial robot pose.
    pub robot: PosePrior,
    /// Prior over each object's pose; lists every object id the log may use.
    pub objects: Vec<ObjectPrior>,
    /// Gaussian prior over l-λ (logit of the class vector), shared by all objects.
    pub llambda: LlambdaPrior,
}

/// Gaussian prior over an SE(2) pose with independent components.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PosePrior {
    /// Mean (x, y, yaw).
    pub mean: [f64; 3],
    /// Standard deviations (σx, σy, σyaw).
    pub sigmas: [f64; 3],
}

/// Pose prior of one object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectPrior {
    /// Object id, unique within the log.
    pub id: u32,
    /// Mean pose (x, y, yaw).
    pub mean: [f64; 3],
    /// Standard deviations (σx, σy, σyaw).
    pub sigmas: [f64; 3],
}

/// Gaussian prior N(mean, cov) over l-λ ∈ R^{m-1}.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LlambdaPrior {
    /// Mean, length m − 1.
    pub mean: Vec<f64>,
    /// Covariance, (m − 1) × (m − 1), symmetric positive definite.
    pub cov: Vec<Vec<f64>>,
}

/// Ground truth of the objects (a subset of the prior's objects).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundTruth {
    /// True pose and class per object.
    pub objects: Vec<GroundTruthObject>,
}

/// True pose and class of one object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundTruthObject {
    /// Object id, one of the prior's.
    pub id: u32,
    /// True pose (x, y, yaw).
    pub pose: [f64; 3],
    /// True class index, < m.
    pub class: usize,
}

/// One time step k (lines 2, 3, … of the file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// Step number k; the steps of a log are 1, 2, 3, … in order.
    pub step: usize,
    /// Noisy motion (dx, dy, dyaw) measured in the previous robot frame.
    pub odometry: [f64; 3],
    /// True robot pose after the motion, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gt_robot: Option<[f64; 3]>,
    /// Objects observed at this step.
    pub observations: Vec<Observation>,
}

/// One observation of one object at one step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Observation {
    /// Id of the observed object.
    pub object: u32,
    /// Noisy geometric measurement z^g: the object pose in the robot frame.
    pub relative_pose: [f64; 3],
    /// The classifier's cloud: one probability vector (length m) per weight
    /// realization w, in the same w order (and so of the same size |W|) at
    /// every step.
    pub gamma: Vec<Vec<f64>>,
}

/// A whole measurement log in memory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasurementLog {
    /// Line 1.
    pub header: MeasurementHeader,
    /// Lines 2, 3, …: steps 1, 2, ….
    pub steps: Vec<Step>,
}

#[cfg(test)]
mod tests;
