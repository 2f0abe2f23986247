//! Distributed multi-robot semantic SLAM without double counting (Ch. 4,
//! (4.1)–(4.48)), data association given: each robot's local and
//! distributed hybrid beliefs ([`MultiRobotBelief`], one type, the three
//! approaches of Sec. 4.3 by [`Fusion`]), the stack of slots robots exchange
//! ([`Stack`], (4.30)) and one robot's bookkeeping of the three
//! ([`RobotBeliefs`]). The pose parts are information-form Gaussians
//! ([`PoseInformation`]), so slots multiply in and divide out exactly.

mod belief;
mod information;
mod robot;
mod stack;
#[cfg(test)]
mod tests;

pub use belief::{
    DistributedOptions, Fusion, MeasurementFrame, MultiRobotBelief, Observation,
    RealizationEstimate, RobotModels, RobotStep, StepReport,
};
pub use information::PoseInformation;
pub use robot::RobotBeliefs;
pub use stack::{Slot, SlotRealization, Stack};
