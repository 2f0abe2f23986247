//! The closed-loop study (Ch. 6): robots that plan where to look (JLP-BSP,
//! WEU-BSP, MH-BSP) or infer along a fixed path (JLP, WEU, MH), in a
//! simulated world or a replayed AVD scene (docs/design.md#results).

pub mod config;
mod episode;
mod plots;
pub mod results;
mod run;

pub use config::{
    ExperimentConfig, MethodSpec, ReplayExperiment, StudyConfig, StudySource, DEFAULT_EXPERIMENT,
    DEFAULT_STUDY,
};
pub use episode::{closed_loop, observe_log, ClosedLoop};
pub use results::{MethodRow, ObjectRow, SummaryRow};
pub use run::{final_table, ClosedLoopReport, ClosedLoopRun, ClosedLoopStudy};
