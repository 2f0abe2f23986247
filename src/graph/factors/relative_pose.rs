//! The relative-pose factor: odometry (x_{k−1}⁻¹ ∘ x_k) and geometric
//! measurements of objects (x⁻¹ ∘ x^o).

use super::{dense, sqrt_information, whitened_pose_error};
use crate::graph::{Factor, Key, Linearized, Values};
use crate::math::geometry::Pose2;
use crate::Result;
use nalgebra::Matrix3;

/// A relative-pose measurement z of b seen from a: r = diag(1/σ)·(a⁻¹∘b ⊖ z).
pub struct RelativePose {
    keys: [Key; 2],
    measured: Pose2,
    whitening: Matrix3<f64>,
}

impl RelativePose {
    /// `from` sees `to` at `measured` (in `from`'s frame) with noise `sigmas`.
    pub fn new(from: Key, to: Key, measured: Pose2, sigmas: [f64; 3]) -> Self {
        Self {
            keys: [from, to],
            measured,
            whitening: sqrt_information(&sigmas),
        }
    }
}

impl Factor for RelativePose {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn linearize(&self, values: &Values) -> Result<Linearized> {
        let a = values.pose(self.keys[0])?;
        let b = values.pose(self.keys[1])?;
        let (rel, ja, jb) = a.between_with_jacobians(&b);
        Ok(Linearized {
            residual: whitened_pose_error(&self.whitening, &self.measured, &rel),
            jacobians: vec![dense(&(self.whitening * ja)), dense(&(self.whitening * jb))],
        })
    }
}
