//! What a command changes of a study file's own settings.

use crate::viz::record::RecordingTarget;
use std::path::PathBuf;

/// Overrides of a study's own settings.
#[derive(Debug, Clone, Default)]
pub struct StudyOverrides {
    pub runs: Option<usize>,
    pub seed: Option<u64>,
    /// Default `results/<study>/`.
    pub out: Option<PathBuf>,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// Where each run's recording goes; default `<out>/run-<seed>.rrd`.
    pub recording: Option<RecordingTarget>,
    /// The figures' files: PNG and SVG beside it unless asked otherwise.
    pub figures: crate::viz::style::FigureFormats,
    /// How the robots of a multi-robot study talk (other kinds have one robot).
    pub transport: TransportKind,
}

/// How the robots of a run talk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TransportKind {
    /// All robots in this process, stacks handed over directly.
    #[default]
    InProcess,
    /// One `eusbsp robot` process per robot, over Zenoh on 127.0.0.1.
    Zenoh,
}
