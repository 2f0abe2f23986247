//! Layer 8, experiments: an experiment's simulated world run for several seeds, with
//! several inference methods side by side on the same measurement logs.
//! Results go to `results/<study>/` (docs/design.md#results): `<method>.csv` (one row per
//! run and step), `summary.csv` (per method and step over the runs),
//! `objects.csv` (one row per run, step, method and object), PNG plots and
//! the posterior logs, and one Rerun recording per run (`run-<seed>.rrd`,
//! written through [`crate::viz::record`]'s small observer interface).
//! May use every layer, `viz` included.

pub mod closed_loop;
pub mod config;
pub mod da_slam;
pub mod multirobot;
pub mod paths;
mod plots;
pub mod report;
pub mod results;
mod run;
pub mod sequential;
mod study;

pub use closed_loop::{closed_loop, observe_log, ClosedLoop};
pub use config::{
    ExperimentConfig, MethodSpec, ReplayExperiment, StudyConfig, StudyOverrides, StudySource,
};
pub use paths::{LogPaths, RunPaths};
pub use plots::final_table;
pub use results::{MethodRow, ObjectRow, StudyReport, SummaryRow};
pub use run::run_study;
pub use study::{load, Study};
