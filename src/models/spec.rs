//! Which classifier uncertainty model a file names (data only: the model
//! itself is built by [`ClassifierModelSpec::build`], `build.rs`).

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Which classifier uncertainty model a log or a config refers to, as written
/// in files: `{"kind": "analytic", "name": "sim-equal-cov"}`,
/// `{"kind": "analytic", "name": "sim-mclass", "m": 3}` or
/// `{"kind": "file", "path": "models/NAME"}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum ClassifierModelSpec {
    /// One of the analytic simulation models.
    Analytic {
        name: String,
        /// Number of classes, for the m-class family.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        m: Option<usize>,
    },
    /// A learned model stored in a folder with a manifest.
    File { path: PathBuf },
}

/// Names of the analytic models, as accepted in [`ClassifierModelSpec::Analytic`].
pub const ANALYTIC_MODELS: [&str; 3] = ["sim-equal-cov", "sim-unequal-cov", "sim-mclass"];
