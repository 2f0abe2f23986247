//! The geometric factors: priors on poses and vectors, the relative-pose
//! factor used both for odometry (x_{k−1}⁻¹ ∘ x_k) and for geometric
//! measurements of objects (x⁻¹ ∘ x^o, docs/design.md#conventions), and the
//! range–bearing factor of Ch. 3.

use crate::math::geometry::Pose2;
use nalgebra::{DMatrix, DVector, Matrix3};

mod gaussian_prior;
mod pose_prior;
mod range_bearing;
mod relative_pose;
#[cfg(test)]
mod tests;
mod vector_prior;
mod world_offset;

pub use gaussian_prior::GaussianPrior;
pub use pose_prior::PosePrior;
pub use range_bearing::{whitened_range_bearing, RangeBearing};
pub use relative_pose::{whitened_relative_pose, RelativePose};
pub use vector_prior::VectorPrior;
pub use world_offset::{world_offset, WorldOffset};

/// Whitening by independent sigmas: diag(1/σ).
fn sqrt_information(sigmas: &[f64; 3]) -> Matrix3<f64> {
    Matrix3::from_diagonal(&nalgebra::Vector3::new(
        1.0 / sigmas[0],
        1.0 / sigmas[1],
        1.0 / sigmas[2],
    ))
}

/// diag(1/σ)·(actual ⊖ expected), the yaw difference wrapped.
fn whitened_pose_error(whitening: &Matrix3<f64>, expected: &Pose2, actual: &Pose2) -> DVector<f64> {
    let e = whitening * nalgebra::Vector3::from(expected.local(actual));
    DVector::from_column_slice(e.as_slice())
}

fn dense(m: &Matrix3<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(3, 3, |i, j| m[(i, j)])
}
