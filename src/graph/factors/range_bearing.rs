//! The range–bearing factor of Ch. 3 (Sec. 3.3): a robot measures the range
//! and bearing of an object's position, z^geo ~ N(h^geo(x, x^o), Σ_v).

use crate::graph::{Factor, Key, Linearized, Values};
use crate::math::geometry::{range_bearing_with_jacobians, wrap_angle};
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
        let (h, j_robot, j_object) = range_bearing_with_jacobians(&robot, &object);
        let residual = DVector::from_vec(vec![
            (h[0] - self.measured[0]) / self.sigmas[0],
            wrap_angle(h[1] - self.measured[1]) / self.sigmas[1],
        ]);
        let whiten = |j: [[f64; 3]; 2]| DMatrix::from_fn(2, 3, |i, c| j[i][c] / self.sigmas[i]);
        Ok(Linearized {
            residual,
            jacobians: vec![whiten(j_robot), whiten(j_object)],
        })
    }
}
