//! Layer 8, experiments: the studies of the four chapters, each a
//! [`study::StudyKind`] run by one driver ([`study::run`]): several runs
//! (seeds), several methods side by side on the same worlds, then their
//! files (docs/design.md#studies, #results): per-run rows, `summary.csv`,
//! `paired.csv`, figures, Rerun recordings and `report.html`.
//! May use every layer, `viz` included.

pub mod closed_loop;
pub mod da_slam;
pub mod evaluate_model;
pub mod infer;
mod load;
pub mod multirobot;
pub mod paths;
pub mod report;
pub mod sequential;
pub mod study;

pub use closed_loop::{
    closed_loop, final_table, observe_log, ClosedLoop, ClosedLoopStudy, ExperimentConfig,
    MethodSpec, ReplayExperiment, StudyConfig, StudySource,
};
pub use load::{load, Study, StudyOutcome};
pub use paths::{LogPaths, RunPaths};
pub use study::{StudyOverrides, TransportKind};
