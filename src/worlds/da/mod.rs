//! Worlds of the DA-aware SLAM studies (Ch. 3): a run is a scenario, the
//! priors and every step's odometry and detections, with the truth kept
//! beside them for scoring (the belief never sees an object id).
//! [`sim`]: the aliased layout of Sec. 3.3 with range–bearing and (3.19)
//! measurements; [`avd`]: the prepared Home_005_1 scene along fixed paths.

pub mod avd;
pub mod sim;

use crate::beliefs::da::Detection;
use crate::math::camera::CameraConfig;
use crate::math::geometry::Pose2;
use nalgebra::DMatrix;

/// An object of the world, with its true pose and class.
#[derive(Debug, Clone, PartialEq)]
pub struct TrueObject {
    pub id: u32,
    pub pose: Pose2,
    pub class: usize,
}

/// One step: the motion measured, the detections (ids hidden), the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct DaStep {
    pub odometry: Pose2,
    pub detections: Vec<Detection>,
    /// The object each detection is of (the true β_k), for scoring.
    pub truth: Vec<u32>,
    pub true_robot: Pose2,
}

/// One run of a DA study.
#[derive(Debug, Clone)]
pub struct DaScenario {
    /// What the run is (e.g. its start image).
    pub label: String,
    pub classes: Vec<String>,
    pub objects: Vec<TrueObject>,
    pub robot_prior: (Pose2, DMatrix<f64>),
    pub object_priors: Vec<(u32, Pose2, DMatrix<f64>)>,
    pub motion_sigmas: [f64; 3],
    pub camera: CameraConfig,
    pub true_start: Pose2,
    pub steps: Vec<DaStep>,
}

/// diag(v) as a covariance.
pub(crate) fn diagonal(v: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(v))
}
