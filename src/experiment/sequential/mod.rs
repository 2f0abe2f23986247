//! Sequential-classification studies (thesis Ch. 5,
//! docs/design.md#sequential-classification): objects seen in sequences of
//! images, simulated or real, classified by the four methods of Sec. 5.3
//! side by side on the same clouds, with the subsampling comparison of
//! Fig. 5.9.

mod config;
mod model;
mod plots;
mod results;
mod run;
mod trace;

pub use config::{
    ModelConfig, SequenceSource, SequentialExperiment, SequentialMethodEntry,
    SequentialStudyConfig, SubsamplingConfig, TrainingVectors, DEFAULT_MAX_POINTS,
};
pub use model::object_model;
pub use results::{MethodSummaryRow, OutcomeRow, StepRow, SubsamplingRow};
pub use run::{sequential_table, SequentialReport};
pub use trace::SHOWN_POINTS;
