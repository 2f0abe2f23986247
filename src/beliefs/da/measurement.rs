//! A detection as the DA-aware belief consumes it (3.10): a geometric part
//! of either kind and an optional semantic part, with no object id.

use crate::graph::factors::{
    whitened_range_bearing, whitened_relative_pose, RangeBearing, RelativePose,
};
use crate::graph::{FactorGraph, Key};
use crate::math::geometry::Pose2;
use nalgebra::{DMatrix, DVector};

/// z^geo with its noise: N(h^geo(x, x^o), Σ_v), Σ_v = diag(σ²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Geometric {
    /// [range (m), bearing (rad)] of the object position (Sec. 3.3).
    RangeBearing {
        measured: [f64; 2],
        sigmas: [f64; 2],
    },
    /// The object pose in the robot frame, x⁻¹ ∘ x^o.
    RelativePose { measured: Pose2, sigmas: [f64; 3] },
}

/// One detection of a step: which object it is, is not given.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    pub geometric: Geometric,
    /// z^sem (3.1), in the space of the belief's semantic model; `None`
    /// when semantics are not used.
    pub semantic: Option<DVector<f64>>,
}

impl Geometric {
    /// Adds its factor between `robot` and `object` to `graph`.
    pub fn add_factor(&self, graph: &mut FactorGraph, robot: Key, object: Key) {
        match *self {
            Geometric::RangeBearing { measured, sigmas } => {
                graph.add(RangeBearing::new(robot, object, measured, sigmas))
            }
            Geometric::RelativePose { measured, sigmas } => {
                graph.add(RelativePose::new(robot, object, measured, sigmas))
            }
        }
    }

    fn sigmas(&self) -> &[f64] {
        match self {
            Geometric::RangeBearing { sigmas, .. } => sigmas,
            Geometric::RelativePose { sigmas, .. } => sigmas,
        }
    }

    /// ln of the density's constant, −Σ ln σᵢ − (d/2) ln 2π: what the
    /// Laplace evidence of a whitened factor leaves out.
    pub fn ln_normaliser(&self) -> f64 {
        let s = self.sigmas();
        -s.iter().map(|v| v.ln()).sum::<f64>()
            - 0.5 * s.len() as f64 * (2.0 * std::f64::consts::PI).ln()
    }

    /// The whitened innovation diag(1/σ)(h(x, x^o) − z) and its Jacobian
    /// w.r.t. (x, x^o) (d × 6, robot columns first).
    pub fn whitened_innovation(
        &self,
        robot: &Pose2,
        object: &Pose2,
    ) -> (DVector<f64>, DMatrix<f64>) {
        let (e, jr, jo) = match *self {
            Geometric::RangeBearing { measured, sigmas } => {
                whitened_range_bearing(robot, object, measured, sigmas)
            }
            Geometric::RelativePose { measured, sigmas } => {
                whitened_relative_pose(robot, object, &measured, sigmas)
            }
        };
        let mut j = DMatrix::zeros(e.len(), 6);
        j.view_mut((0, 0), (e.len(), 3)).copy_from(&jr);
        j.view_mut((0, 3), (e.len(), 3)).copy_from(&jo);
        (e, j)
    }

    /// ln N(z; h(x, x^o), Σ_v) at the poses.
    pub fn ln_likelihood(&self, robot: &Pose2, object: &Pose2) -> f64 {
        let (e, _) = self.whitened_innovation(robot, object);
        -0.5 * e.norm_squared() + self.ln_normaliser()
    }

    /// The squared Mahalanobis distance of the innovation under a joint
    /// Gaussian of (x, x^o) with covariance `joint`: νᵀ(H P Hᵀ + Σ_v)⁻¹ν,
    /// linearised (the gate of an association); `None` if singular.
    pub fn mahalanobis_squared(
        &self,
        robot: &Pose2,
        object: &Pose2,
        joint: &DMatrix<f64>,
    ) -> Option<f64> {
        let (e, j) = self.whitened_innovation(robot, object);
        let s = &j * joint * j.transpose() + DMatrix::identity(e.len(), e.len());
        let chol = s.cholesky()?;
        Some(e.dot(&chol.solve(&e)))
    }
}
