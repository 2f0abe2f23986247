//! Layer 7, worlds a robot acts in: the simulated world and the replayed AVD
//! scene, behind one closed-loop interface; and the image sequences of
//! single objects that the sequential classifier reads ([`sequences`]). May
//! use the layers below it; today it uses `math`, `models`, `io` and `beliefs`.

pub mod avd_replay;
pub mod da;
pub mod multirobot;
pub mod sequences;
pub mod sim;

use crate::io::measurement_log::{MeasurementHeader, Step};

/// |W| of a world's clouds when its file does not say.
pub const DEFAULT_CLOUD_SIZE: usize = 10;

pub(crate) fn default_cloud_size() -> usize {
    DEFAULT_CLOUD_SIZE
}
use crate::math::camera::CameraConfig;
use crate::math::geometry::Pose2;
use crate::Result;

/// A world a closed loop acts in, one action at a time: the simulation, or
/// a replayed AVD scene (`avd_replay`).
pub trait ClosedLoopWorld {
    /// The log header: classes, model, noise, priors, ground truth.
    fn header(&self) -> &MeasurementHeader;
    /// The camera planning predicts visibility with.
    fn camera(&self) -> CameraConfig;
    /// |W| of the clouds planning predicts.
    fn cloud_size(&self) -> usize;
    /// The actions available now, each with its motion in the robot frame
    /// (the motion primitives; an image's moves on real data).
    fn actions(&self) -> Result<Vec<(String, Pose2)>>;
    /// Takes `action`: the step's odometry and observations.
    fn step(&mut self, action: &str) -> Result<Step>;
}
