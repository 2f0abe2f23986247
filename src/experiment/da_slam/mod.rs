//! DA-aware semantic SLAM studies (Ch. 3, docs/design.md#da-aware-slam): a
//! simulated aliased world or the real scene with data association hidden,
//! the belief with and without semantic measurements side by side.

pub mod config;
mod plots;
pub mod results;
mod run;

pub use config::{DaMethod, DaSlamExperiment, DaStudyConfig, DaWorld};
pub use results::Snapshot;
pub use run::{da_table, DaReport, DaRun, MethodRun};
