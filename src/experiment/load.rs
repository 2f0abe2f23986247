//! A study file of any kind, told apart by its tables, and running it
//! with its report.

use crate::experiment::closed_loop::{
    ClosedLoopStudy, ExperimentConfig, ReplayExperiment, DEFAULT_STUDY,
};
use crate::experiment::da_slam::DaSlamExperiment;
use crate::experiment::multirobot::MultiRobotExperiment;
use crate::experiment::paths::RunPaths;
use crate::experiment::report::{check_report_replaceable, record_run, Provenance};
use crate::experiment::sequential::SequentialExperiment;
use crate::experiment::study::{self, StudyKind, StudyOverrides, Written};
use crate::Result;
use std::path::{Path, PathBuf};

/// A study file of any kind: a closed loop in a world (Ch. 6), sequences
/// of images of single objects (Ch. 5), DA-aware SLAM (Ch. 3), or several
/// robots (Ch. 4); with the file it came from and its text, for the report.
pub struct Study {
    kind: Box<dyn AnyStudy>,
    /// `None`: the embedded default study.
    file: Option<PathBuf>,
    text: String,
    /// Every file read loading it (the study file, scenes, models): no
    /// output may be one of them.
    inputs: Vec<PathBuf>,
}

/// What `eusbsp run` wrote: the folder, every file (the report's last), the
/// warnings, and the printed table.
#[derive(Debug, Clone)]
pub struct StudyOutcome {
    pub out: PathBuf,
    pub written: Written,
    pub table: String,
}

/// Loads a study file: a multi-robot study when it has `[multirobot]`, a
/// DA-aware SLAM study when it has `[da_slam]`, a sequential study when it
/// has `[sequence]` or `[detections]`, a replayed scene when it has
/// `[scene]` ([`ReplayExperiment`]), else a simulated world.
pub fn load(path: &Path) -> Result<Study> {
    let (study, inputs) = crate::fs::reads_during(|| load_kind(path));
    let (kind, text) = study?;
    Ok(Study {
        kind,
        file: Some(path.to_path_buf()),
        text,
        inputs,
    })
}

/// A study file's kind, loaded, and its text.
fn load_kind(path: &Path) -> Result<(Box<dyn AnyStudy>, String)> {
    let text = crate::fs::read_text(path)?;
    let table: toml::Table = crate::fs::parse_toml(&text, path, "invalid experiment config: ")?;
    let kind: Box<dyn AnyStudy> = if table.contains_key("multirobot") {
        Box::new(MultiRobotExperiment::load(path)?)
    } else if table.contains_key("da_slam") {
        Box::new(DaSlamExperiment::load(path)?)
    } else if table.contains_key("sequence") || table.contains_key("detections") {
        Box::new(SequentialExperiment::load(path)?)
    } else if table.contains_key("scene") {
        Box::new(ClosedLoopStudy(ReplayExperiment::load(path)?))
    } else {
        Box::new(ClosedLoopStudy(ExperimentConfig::from_toml(&text, path)?))
    };
    Ok((kind, text))
}

impl Study {
    /// The embedded default study of `eusbsp run` ([`DEFAULT_STUDY`]).
    pub fn embedded_default() -> Result<Study> {
        Ok(Study {
            kind: Box::new(ClosedLoopStudy(ExperimentConfig::embedded_study()?)),
            file: None,
            text: DEFAULT_STUDY.to_string(),
            inputs: Vec::new(),
        })
    }

    /// The study's kind, in words.
    pub fn kind(&self) -> &'static str {
        self.kind.kind()
    }

    /// The study's name (its results folder).
    pub fn name(&self) -> &str {
        self.kind.name()
    }

    /// Whether `--transport` applies (a multi-robot study).
    pub fn uses_transport(&self) -> bool {
        self.kind.uses_transport()
    }

    /// Runs the study through the driver ([`study::run`]), then keeps
    /// its provenance (`command`: the command line), the table and the
    /// study file beside the results, and writes `report.html`.
    pub fn run(&self, overrides: &StudyOverrides, command: Vec<String>) -> Result<StudyOutcome> {
        let started = std::time::SystemTime::now();
        // A foreign report.html is refused before the study runs, not after.
        let out = match &overrides.out {
            Some(out) => out.clone(),
            None => RunPaths::of_study(self.name()).out,
        };
        check_report_replaceable(&out)?;
        let finished = self
            .kind
            .run(overrides, &self.inputs)
            .map_err(|e| e.context(format!("running the study {}", self.name())))?;
        let mut written = finished.written;
        let provenance = Provenance::of_run(
            self.name(),
            self.kind(),
            finished.seeds,
            self.file.as_deref(),
            command,
            started,
            &written.files,
            &finished.out,
        );
        let kept = record_run(&finished.out, &provenance, &finished.table, &self.text)?;
        written.files.extend(kept);
        Ok(StudyOutcome {
            out: finished.out,
            written,
            table: finished.table,
        })
    }
}

/// A [`StudyKind`] behind one type: what [`Study`] needs of any kind.
trait AnyStudy {
    fn kind(&self) -> &'static str;
    fn name(&self) -> &str;
    fn uses_transport(&self) -> bool;
    fn run(&self, overrides: &StudyOverrides, inputs: &[PathBuf]) -> Result<study::Finished<()>>;
}

impl<K: StudyKind> AnyStudy for K {
    fn kind(&self) -> &'static str {
        K::KIND
    }
    fn name(&self) -> &str {
        StudyKind::name(self)
    }
    fn uses_transport(&self) -> bool {
        K::USES_TRANSPORT
    }
    fn run(&self, overrides: &StudyOverrides, inputs: &[PathBuf]) -> Result<study::Finished<()>> {
        let f = study::run_with_inputs(self, overrides, inputs)?;
        Ok(study::Finished {
            out: f.out,
            seeds: f.seeds,
            written: f.written,
            table: f.table,
            report: (),
        })
    }
}
