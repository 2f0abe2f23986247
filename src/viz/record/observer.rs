//! What the experiment loop reports of each method's step; the inference
//! and planning code never sees Rerun.

use crate::io::measurement_log::Step;
use crate::io::posterior_log::PosteriorStep;
use crate::math::geometry::Pose2;
use crate::Result;

/// A planner's choice at one step: every root action, the pose it would
/// reach from the current estimate, its expected cumulative reward (NaN
/// where never tried), and the one taken.
#[derive(Debug, Clone)]
pub struct PlanRecord<'a> {
    pub names: &'a [String],
    pub targets: Vec<Pose2>,
    pub values: &'a [f64],
    /// The values' error bounds.
    pub errors: &'a [f64],
    /// Whether the decision was settled, a tie or unsettled.
    pub settlement: &'static str,
    pub chosen: usize,
}

/// One method's step as the experiment loop saw it.
#[derive(Debug, Clone)]
pub struct MethodStep<'a> {
    pub method: &'a str,
    /// The measured step; its ground truth (robot pose) is drawn.
    pub measured: &'a Step,
    /// Whether `measured` is this method's own path (a closed loop) rather
    /// than the run's shared measurement log.
    pub own_path: bool,
    pub posterior: &'a PosteriorStep,
    /// The reward of the belief after the step (planning methods).
    pub reward: Option<f64>,
    pub plan: Option<PlanRecord<'a>>,
}

/// Where the experiment loop reports each method's steps.
pub trait StepObserver {
    fn observe(&mut self, step: &MethodStep<'_>) -> Result<()>;
}

/// Observes nothing: a run without a recording.
impl StepObserver for () {
    fn observe(&mut self, _: &MethodStep<'_>) -> Result<()> {
        Ok(())
    }
}
