//! The camera model: a field of view and a range around the robot's heading.

use super::geometry::{bearing, Pose2};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// The camera: it looks along the robot's heading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Maximal range in metres.
    pub range: f64,
    /// Full opening angle in degrees.
    pub field_of_view_deg: f64,
}

impl CameraConfig {
    /// Checks the range and the opening; `prefix` names the table in errors.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        if !(self.range.is_finite() && self.range > 0.0) {
            return Err(Error::invalid(
                format!("{prefix}.range"),
                "must be finite and > 0",
            ));
        }
        if !(self.field_of_view_deg > 0.0 && self.field_of_view_deg <= 360.0) {
            return Err(Error::invalid(
                format!("{prefix}.field_of_view_deg"),
                "must be in (0, 360]",
            ));
        }
        Ok(())
    }

    /// Whether a camera at `robot` sees `object`: within range and within
    /// the field of view around the heading.
    pub fn sees(&self, robot: &Pose2, object: &Pose2) -> bool {
        let rel = robot.between(object);
        rel.x.hypot(rel.y) <= self.range
            && bearing([rel.x, rel.y]).abs() <= 0.5 * self.field_of_view_deg.to_radians()
    }
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            range: 10.0,
            field_of_view_deg: 120.0,
        }
    }
}
