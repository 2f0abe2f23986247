//! The range–bearing factor of Ch. 3 (Sec. 3.3): a robot measures the range
//! and bearing of an object's position, z^geo ~ N(h^geo(x, x^o), Σ_v).

use crate::graph::{Factor, Key, Linearized, Values};
use crate::math::geometry::{range_bearing_with_jacobians, wrap_angle, Pose2};
use crate::Result;
use nalgebra::{DMatrix, DVector};

/// r = diag(1/σ)·(h^geo(x, x^o) − z), the bearing difference wrapped.
pub struct RangeBearing {
    keys: [Key; 2],
    measured: [f64; 2],
    sigmas: [f64; 2],
}

impl RangeBearing {
    /// `robot` measures `object` at `measured` = [range (m), bearing (rad)]
    /// with independent noise `sigmas`.
    pub fn new(robot: Key, object: Key, measured: [f64; 2], sigmas: [f64; 2]) -> Self {
        Self {
            keys: [robot, object],
            measured,
            sigmas,
        }
    }
}

impl Factor for RangeBearing {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn linearize(&self, values: &Values) -> Result<Linearized> {
        let robot = values.pose(self.keys[0])?;
        let object = values.pose(self.keys[1])?;
        let (residual, j_robot, j_object) =
            whitened_range_bearing(&robot, &object, self.measured, self.sigmas);
        Ok(Linearized {
            residual,
            jacobians: vec![j_robot, j_object],
        })
    }
}

/// The factor's residual diag(1/σ)(h^geo(x, x^o) − z), the bearing
/// difference wrapped, and its Jacobians w.r.t. the robot and the object
/// pose: the one place the range–bearing error is written (the factor and
/// the DA weights use it).
pub fn whitened_range_bearing(
    robot: &Pose2,
    object: &Pose2,
    measured: [f64; 2],
    sigmas: [f64; 2],
) -> (DVector<f64>, DMatrix<f64>, DMatrix<f64>) {
    let (h, j_robot, j_object) = range_bearing_with_jacobians(robot, object);
    let residual = DVector::from_vec(vec![
        (h[0] - measured[0]) / sigmas[0],
        wrap_angle(h[1] - measured[1]) / sigmas[1],
    ]);
    let whiten = |j: [[f64; 3]; 2]| DMatrix::from_fn(2, 3, |i, c| j[i][c] / sigmas[i]);
    (residual, whiten(j_robot), whiten(j_object))
}
