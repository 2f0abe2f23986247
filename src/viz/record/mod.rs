//! Rerun recordings of experiment runs (docs/design.md#recordings): one
//! `.rrd` per run, application id `eusbsp`, every method on the one `step`
//! timeline, so methods can be compared side by side in the viewer.
//!
//! The experiment loop reports each method's step through [`StepObserver`]
//! ([`MethodStep`]: what was measured, the posterior, the planner's choice);
//! the inference and planning code never sees Rerun. [`Recorder`] turns
//! those reports into archetypes; [`SequenceRecorder`] records a sequential
//! study (Ch. 5), [`DaRecorder`] a DA-aware SLAM study (Ch. 3); [`crate::io::rrd`] reads a recording back.

mod blueprint;
mod da;
mod multirobot;
mod observer;
mod recorder;
mod sequence;

pub use da::{DaFrame, DaRecorder};
pub use multirobot::{MultiRobotFrame, MultiRobotRecorder};
pub use observer::{MethodStep, PlanRecord, StepObserver};
pub use recorder::{Recorder, RecordingTarget, DEFAULT_VIEWER};
pub use sequence::SequenceRecorder;

/// JLP's approximation monitor above this logs a warning event: the
/// classes' Σ⁻¹ differ enough that Lemma 6.3.1 is far from holding.
pub const JLP_GAP_WARNING: f64 = 0.5;
/// LG samples drawn per object and step to show JLP's λ belief on the simplex.
pub(crate) const SIMPLEX_SAMPLES: usize = 64;
