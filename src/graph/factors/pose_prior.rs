//! The Gaussian prior on a pose.

use super::{dense, sqrt_information, whitened_pose_error};
use crate::graph::{Factor, Key, Linearized, Values};
use crate::math::geometry::Pose2;
use crate::Result;
use nalgebra::Matrix3;

/// A Gaussian prior on a pose: r = diag(1/σ)·(x ⊖ mean), yaw wrapped.
pub struct PosePrior {
    keys: [Key; 1],
    mean: Pose2,
    whitening: Matrix3<f64>,
}

impl PosePrior {
    pub fn new(key: Key, mean: Pose2, sigmas: [f64; 3]) -> Self {
        Self {
            keys: [key],
            mean,
            whitening: sqrt_information(&sigmas),
        }
    }
}

impl Factor for PosePrior {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn linearize(&self, values: &Values) -> Result<Linearized> {
        let x = values.pose(self.keys[0])?;
        Ok(Linearized {
            residual: whitened_pose_error(&self.whitening, &self.mean, &x),
            jacobians: vec![dense(&self.whitening)],
        })
    }
}
