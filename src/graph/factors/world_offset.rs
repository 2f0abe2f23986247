//! The world-frame offset factor: b − a measured in the world frame (a
//! robot with a compass, or GPS-like displacements), r = diag(1/σ)·((b − a)
//! − z), the yaw difference wrapped. Unlike [`super::RelativePose`] it is
//! linear in the chart of [`Pose2::retract`], so a belief built from it
//! alone is linear-Gaussian: the case in which the distributed belief of
//! Ch. 4 must equal the centralised one exactly.

use super::{dense, sqrt_information};
use crate::graph::{Factor, Key, Linearized, Values};
use crate::math::geometry::{wrap_angle, Pose2};
use crate::Result;
use nalgebra::{DVector, Matrix3, Vector3};

/// A world-frame offset z of `to` from `from`.
pub struct WorldOffset {
    keys: [Key; 2],
    measured: Pose2,
    whitening: Matrix3<f64>,
}

impl WorldOffset {
    /// `from` sees `to` displaced by `measured` (world axes) with noise `sigmas`.
    pub fn new(from: Key, to: Key, measured: Pose2, sigmas: [f64; 3]) -> Self {
        Self {
            keys: [from, to],
            measured,
            whitening: sqrt_information(&sigmas),
        }
    }
}

/// (b − a) in world axes, the yaw difference wrapped: what the factor
/// measures (and what a simulator draws around).
pub fn world_offset(a: &Pose2, b: &Pose2) -> Pose2 {
    Pose2::new(b.x - a.x, b.y - a.y, wrap_angle(b.yaw - a.yaw))
}

impl Factor for WorldOffset {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn linearize(&self, values: &Values) -> Result<Linearized> {
        let a = values.pose(self.keys[0])?;
        let b = values.pose(self.keys[1])?;
        let d = world_offset(&a, &b);
        let e = self.whitening
            * Vector3::new(
                d.x - self.measured.x,
                d.y - self.measured.y,
                wrap_angle(d.yaw - self.measured.yaw),
            );
        Ok(Linearized {
            residual: DVector::from_column_slice(e.as_slice()),
            jacobians: vec![dense(&(-self.whitening)), dense(&self.whitening)],
        })
    }
}
