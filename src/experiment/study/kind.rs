//! What a kind of study implements; the driver (`study::run`) does the rest.

use crate::experiment::paths::RunPaths;
use crate::experiment::study::overrides::StudyOverrides;
use crate::experiment::study::written::Written;
use crate::viz::record::RecordingTarget;
use crate::viz::style::FigureFormats;
use crate::Result;

/// One kind of study (docs/design.md#studies): a chapter's experiment, told
/// by how it runs one unit of work and how it summarises them. The
/// driver owns the rest: the seeds, the output folder and its lock, the
/// progress bar, running the units (in parallel where the kind allows) in
/// a fixed order, and the report.
pub trait StudyKind: Sync {
    /// One unit of work: a run (its seed), or a run at one α or path.
    type Unit: Send + Sync;
    /// What running a unit gives: its rows, and what the figures need.
    type Run: Send;
    /// What the finished study tells its caller (its summaries).
    type Report;

    /// The kind, in words (the provenance's `kind`).
    const KIND: &'static str;
    /// Whether the study's robots talk over a transport (`--transport`).
    const USES_TRANSPORT: bool = false;
    /// Whether every run writes a recording (else only the first run's):
    /// then `--rrd` must name one file per run (`{seed}`).
    const RECORDS_EVERY_RUN: bool = false;

    /// The study's name: its results folder.
    fn name(&self) -> &str;
    /// The file's runs and first seed, before any override.
    fn runs_and_seed(&self) -> (usize, u64);
    /// The units of work of these seeds, in the order their rows are written.
    fn units(&self, seeds: &[u64]) -> Vec<Self::Unit>;
    /// Checks what needs the first unit (a bad world fails here, before
    /// anything is written), and says what the progress bar counts.
    fn prepare(&self, first: &Self::Unit) -> Result<Progress>;
    /// Whether units may run at once (`overrides` may decide, e.g. the transport).
    fn parallel(&self, overrides: &StudyOverrides) -> bool;
    /// Runs one unit; it may write its own files (logs, recordings) through
    /// `context`, and ticks the bar once per counted step.
    fn run_unit(&self, unit: &Self::Unit, context: &StudyContext) -> Result<Self::Run>;
    /// Every unit's run, in unit order → the study's files and its report.
    fn finish(
        &self,
        runs: Vec<(Self::Unit, Self::Run)>,
        context: &StudyContext,
        written: &mut Written,
    ) -> Result<Self::Report>;
    /// The table `eusbsp run` prints and the report shows.
    fn table(&self, report: &Self::Report) -> String;
}

/// What the progress bar counts: `per_unit` steps of `label` per unit.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    pub per_unit: usize,
    pub label: &'static str,
}

impl Progress {
    /// One step per unit: the bar counts runs.
    pub const RUNS: Progress = Progress {
        per_unit: 1,
        label: "runs",
    };
}

/// What a study's units and its summary share: where to write, the seeds,
/// the overrides, and the progress bar.
pub struct StudyContext<'a> {
    pub layout: &'a RunPaths,
    /// The first run's seed (the runs whose figures and recording are kept).
    pub seed: u64,
    pub overrides: &'a StudyOverrides,
    pub(super) bar: indicatif::ProgressBar,
}

impl StudyContext<'_> {
    /// One counted step done.
    pub fn tick(&self) {
        self.bar.inc(1);
    }

    /// What the bar shows beside it (the run and method going).
    pub fn show(&self, message: String) {
        self.bar.set_message(message);
    }

    pub fn figures(&self) -> FigureFormats {
        self.overrides.figures
    }

    /// Where recordings go: `--rrd`'s target, else `<out>/run-{seed}.rrd`.
    pub fn recording(&self) -> RecordingTarget {
        match &self.overrides.recording {
            Some(t) => t.clone(),
            None => RecordingTarget::File(self.layout.recording_template()),
        }
    }
}
