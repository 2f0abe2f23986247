//! Every file name a study or an inference writes, in one place
//! (docs/design.md#results).

pub use crate::fs::{
    check_folder_spares_inputs, check_output_path, check_outputs_spare_inputs, reads_during,
};
use crate::viz::record::RecordingTarget;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// Every study kind's summary file.
pub const SUMMARY_CSV: &str = "summary.csv";
/// Every study kind's paired comparisons.
pub const PAIRED_CSV: &str = "paired.csv";

/// A study's hold on its output folder ([`RunPaths::lock`]): an advisory
/// lock (`flock`) on `.eusbsp-run.lock`, which the operating system
/// releases when the process ends however it ends (a crash, a kill, a
/// scheduler's preemption), so a dead run never blocks the next one.
#[derive(Debug)]
pub struct OutputLock {
    path: PathBuf,
    /// Held open: the lock lives as long as this handle.
    file: std::fs::File,
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        // Removed while still locked: a run that opened the old file and
        // locks it after us finds it unlinked and retries ([`RunPaths::lock`]).
        let _ = std::fs::remove_file(&self.path);
        let _ = self.file.unlock();
    }
}

/// The files of a study's folder (`results/<study>/` or `--out`).
#[derive(Debug, Clone, PartialEq)]
pub struct RunPaths {
    pub out: PathBuf,
}

impl RunPaths {
    pub fn new(out: impl Into<PathBuf>) -> Self {
        RunPaths { out: out.into() }
    }

    /// Refuses, before a study writes anything, a folder that is a file and
    /// a recording (`recording`, the default `run-{seed}.rrd` when `None`)
    /// that cannot be written for run `seed`.
    pub fn check_writable(&self, recording: Option<&RecordingTarget>, seed: u64) -> Result<()> {
        check_output_path("--out", &self.out, true)?;
        let default = RecordingTarget::File(self.recording_template());
        if let Some(file) = recording.unwrap_or(&default).file_for(seed) {
            check_output_path("--rrd", &file, false)?;
        }
        Ok(())
    }

    /// The one output rule for a study (docs/design.md#outputs): its folder
    /// holds none of `inputs`, and the recordings of the runs `recorded`
    /// (the default `run-{seed}.rrd` when `recording` is `None`) are
    /// distinct files, none of them an input.
    pub fn check_outputs(
        &self,
        recording: Option<&RecordingTarget>,
        recorded: &[u64],
        inputs: &[PathBuf],
    ) -> Result<()> {
        check_folder_spares_inputs("--out", &self.out, inputs)?;
        let default = RecordingTarget::File(self.recording_template());
        let files: Vec<PathBuf> = recorded
            .iter()
            .filter_map(|seed| recording.unwrap_or(&default).file_for(*seed))
            .collect();
        let outputs: Vec<(&str, &Path)> = files.iter().map(|f| ("--rrd", f.as_path())).collect();
        check_outputs_spare_inputs(inputs, &outputs)
    }

    /// Takes the folder for one run of a study: creates it and locks
    /// `.eusbsp-run.lock` (holding the process id, for the message another
    /// run gets), so two runs never mix their files. The lock goes when the
    /// guard is dropped or the process ends (a killed run's lock file, left
    /// behind, is taken over: docs/design.md#results).
    pub fn lock(&self) -> Result<OutputLock> {
        std::fs::create_dir_all(&self.out).map_err(|e| Error::io(&self.out, e))?;
        let path = self.out.join(".eusbsp-run.lock");
        // A few tries: a holder that ends between our open and our lock
        // unlinks the file we opened; the next try opens the new one.
        for _ in 0..8 {
            let file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(|e| Error::io(&path, e))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => {
                    let holder = std::fs::read_to_string(&path).unwrap_or_default();
                    return Err(Error::invalid(
                        "--out",
                        format!(
                            "{} is being written by another run (process {}, lock file {}): \
                             wait for it or choose another --out",
                            self.out.display(),
                            holder.trim(),
                            path.display()
                        ),
                    ));
                }
                Err(std::fs::TryLockError::Error(e)) => return Err(Error::io(&path, e)),
            }
            if !same_file(&file, &path) {
                continue;
            }
            use std::io::Write;
            let mut handle = &file;
            file.set_len(0)
                .and_then(|()| writeln!(handle, "{}", std::process::id()))
                .map_err(|e| Error::io(&path, e))?;
            return Ok(OutputLock { path, file });
        }
        Err(Error::invalid(
            "--out",
            format!(
                "{}: the lock file {} kept changing; is another run starting and stopping there?",
                self.out.display(),
                path.display()
            ),
        ))
    }

    /// `results/<study>/`, where a study writes unless told otherwise.
    pub fn of_study(study: &str) -> Self {
        RunPaths::new(Path::new("results").join(study))
    }

    /// The log the inference-only methods share: `run-<seed>.measurements.jsonl`.
    pub fn shared_log(&self, seed: u64) -> PathBuf {
        self.out.join(format!("run-{seed}.measurements.jsonl"))
    }

    /// The path a planning method chose: `run-<seed>.<method>.measurements.jsonl`.
    pub fn method_log(&self, seed: u64, method: &str) -> PathBuf {
        self.out
            .join(format!("run-{seed}.{method}.measurements.jsonl"))
    }

    /// `run-<seed>.<method>.posterior.jsonl`.
    pub fn posterior(&self, seed: u64, method: &str) -> PathBuf {
        self.out
            .join(format!("run-{seed}.{method}.posterior.jsonl"))
    }

    /// The recording of each run, `{seed}` standing for the run's seed.
    pub fn recording_template(&self) -> PathBuf {
        self.out.join("run-{seed}.rrd")
    }

    /// `<method>.csv`.
    pub fn method_csv(&self, method: &str) -> PathBuf {
        self.out.join(format!("{method}.csv"))
    }

    /// Every study kind's summary: per method (and step, α or metric).
    pub fn summary_csv(&self) -> PathBuf {
        self.out.join(SUMMARY_CSV)
    }

    /// The per-step rows of the DA, multi-robot and sequential studies.
    pub fn steps_csv(&self) -> PathBuf {
        self.out.join("steps.csv")
    }

    pub fn objects_csv(&self) -> PathBuf {
        self.out.join("objects.csv")
    }

    /// Every study kind's paired comparisons ([`crate::experiment::study::PairedRow`]).
    pub fn paired_csv(&self) -> PathBuf {
        self.out.join(PAIRED_CSV)
    }

    pub fn summary_plot(&self) -> PathBuf {
        self.out.join("msde.png")
    }

    /// `objects-<method>-run-<seed>.png`.
    pub fn objects_plot(&self, method: &str, seed: u64) -> PathBuf {
        self.out.join(format!("objects-{method}-run-{seed}.png"))
    }

    /// `trajectories-run-<seed>.png`.
    pub fn trajectories_plot(&self, seed: u64) -> PathBuf {
        self.out.join(format!("trajectories-run-{seed}.png"))
    }

    /// `final-probabilities-run-<seed>.png`.
    pub fn final_probabilities_plot(&self, seed: u64) -> PathBuf {
        self.out.join(format!("final-probabilities-run-{seed}.png"))
    }
}

/// Whether the open `file` is what `path` names now (not a file unlinked
/// after it was opened).
fn same_file(file: &std::fs::File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

/// What `eusbsp infer` writes beside a measurement log `<stem>.measurements.jsonl`.
#[derive(Debug, Clone, PartialEq)]
pub struct LogPaths {
    log: PathBuf,
    stem: String,
}

impl LogPaths {
    pub fn of(log: &Path) -> Self {
        let name = log
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let stem = name
            .strip_suffix(".measurements.jsonl")
            .unwrap_or(&name)
            .to_string();
        LogPaths {
            log: log.to_path_buf(),
            stem,
        }
    }

    /// `<stem>.posterior.jsonl`.
    pub fn posterior(&self) -> PathBuf {
        self.log
            .with_file_name(format!("{}.posterior.jsonl", self.stem))
    }

    /// `<stem>.<method>.rrd`.
    pub fn recording(&self, method: &str) -> PathBuf {
        self.log
            .with_file_name(format!("{}.{method}.rrd", self.stem))
    }

    /// The study a recording is named after: the log's folder
    /// (`results/<study>/`), else the stem.
    pub fn study(&self) -> String {
        self.log
            .parent()
            .and_then(|p| p.file_name())
            .map_or_else(|| self.stem.clone(), |n| n.to_string_lossy().into_owned())
    }

    /// The run's seed of a log a study wrote (`run-<seed>`), else 0.
    pub fn seed(&self) -> u64 {
        self.stem
            .strip_prefix("run-")
            .and_then(|s| s.parse().ok())
            .unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestResult;

    #[test]
    fn outputs_that_cannot_be_written_are_refused_up_front() -> TestResult {
        let dir = tempfile::tempdir()?;
        let file = dir.path().join("a-file");
        std::fs::write(&file, "x")?;
        let refused = |path: &Path, folder| {
            check_output_path("--plot", path, folder)
                .unwrap_err()
                .to_string()
        };
        assert!(refused(dir.path(), false).contains("is a folder: name a file"));
        assert!(refused(&file, true).contains("is a file: name a folder"));
        assert!(refused(&file.join("deeper/x.png"), false).contains("which is a file"));
        check_output_path("--plot", &dir.path().join("new/sub/x.png"), false)?;
        check_output_path("--out", &dir.path().join("new"), true)?;
        // One run at a time per folder; the lock goes with its guard.
        let layout = RunPaths::new(dir.path().join("study"));
        let lock = layout.lock()?;
        let err = layout.lock().unwrap_err().to_string();
        assert!(err.contains("is being written by another run"), "{err}");
        drop(lock);
        drop(layout.lock()?);
        check_output_path("--out", &file, false)?;
        Ok(())
    }

    #[test]
    fn names_round_trip() {
        let run = RunPaths::new("results/x");
        let log = run.shared_log(7);
        assert_eq!(log, Path::new("results/x/run-7.measurements.jsonl"));
        let paths = LogPaths::of(&log);
        assert_eq!(paths.seed(), 7);
        assert_eq!(paths.study(), "x");
        assert_eq!(
            paths.posterior(),
            Path::new("results/x/run-7.posterior.jsonl")
        );
        assert_eq!(paths.recording("jlp"), Path::new("results/x/run-7.jlp.rrd"));
        assert_eq!(
            run.final_probabilities_plot(3),
            Path::new("results/x/final-probabilities-run-3.png")
        );
    }
}
