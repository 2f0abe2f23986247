//! The relative-pose factor: odometry (x_{k−1}⁻¹ ∘ x_k) and geometric
//! measurements of objects (x⁻¹ ∘ x^o).

use super::{dense, sqrt_information, whitened_pose_error};
use crate::graph::{Factor, Key, Linearized, Values};
use crate::math::geometry::Pose2;
use crate::Result;
use nalgebra::{DMatrix, DVector, Matrix3};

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
        let (residual, ja, jb) = whitened(&self.whitening, &self.measured, &a, &b);
        Ok(Linearized {
            residual,
            jacobians: vec![ja, jb],
        })
    }
}

fn whitened(
    whitening: &Matrix3<f64>,
    measured: &Pose2,
    a: &Pose2,
    b: &Pose2,
) -> (DVector<f64>, DMatrix<f64>, DMatrix<f64>) {
    let (rel, ja, jb) = a.between_with_jacobians(b);
    (
        whitened_pose_error(whitening, measured, &rel),
        dense(&(whitening * ja)),
        dense(&(whitening * jb)),
    )
}

/// The factor's residual diag(1/σ)(a⁻¹∘b ⊖ z) and its Jacobians w.r.t. a
/// and b: the one place the relative-pose error is written (the factor and
/// the DA weights use it).
pub fn whitened_relative_pose(
    a: &Pose2,
    b: &Pose2,
    measured: &Pose2,
    sigmas: [f64; 3],
) -> (DVector<f64>, DMatrix<f64>, DMatrix<f64>) {
    whitened(&sqrt_information(&sigmas), measured, a, b)
}
