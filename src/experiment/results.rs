//! The result rows of a study and the CSV files they are written to.

use crate::fs::write_atomic;
use crate::io::posterior_log::PosteriorStep;
use crate::Result;
use std::io::Write;
use std::path::{Path, PathBuf};

/// One row of `summary.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryRow {
    pub method: String,
    pub step: usize,
    pub runs: usize,
    pub msde_mean: f64,
    pub msde_std: f64,
    pub entropy_sum_mean: f64,
    pub entropy_sum_std: f64,
    pub reward_mean: f64,
    pub reward_std: f64,
    pub step_seconds_median: f64,
}

/// What a study wrote.
#[derive(Debug, Clone)]
pub struct StudyReport {
    pub out: PathBuf,
    pub summary: Vec<SummaryRow>,
    pub files: Vec<PathBuf>,
    /// What could not be written without failing the study (plots when no
    /// font is found); the CSV files and logs are always written.
    pub warnings: Vec<String>,
}

/// Plots are for people: a missing font must not lose a study's results.
pub(super) fn plot_or_warn(
    path: &Path,
    panels: &[crate::viz::plot::LinePlot],
    files: &mut Vec<PathBuf>,
    warnings: &mut Vec<String>,
) {
    match crate::viz::plot::write_png(path, panels) {
        Ok(()) => files.push(path.to_path_buf()),
        Err(e) => warnings.push(format!("{} not written: {e}", path.display())),
    }
}

/// Per run and step of one method: the mean MSDE over the objects seen so
/// far (NaN before the first), ΣH(λ), the step time and the robot pose.
pub(super) struct StepRow {
    pub(super) run: u64,
    pub(super) step: usize,
    /// The planner's reward of the belief after the step (planning methods).
    pub(super) reward: Option<f64>,
    pub(super) msde: f64,
    pub(super) entropy_sum: f64,
    pub(super) step_seconds: f64,
    pub(super) robot: [f64; 3],
}

pub(super) fn step_row(run: u64, s: &PosteriorStep) -> StepRow {
    StepRow {
        run,
        step: s.step,
        reward: None,
        msde: s.msde_mean(),
        entropy_sum: s.entropy_sum(),
        step_seconds: s.step_seconds,
        robot: s.robot.mean,
    }
}

pub(super) fn mean_std(values: &[f64]) -> (f64, f64) {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

pub(super) fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    match values.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => values[n / 2],
        n => 0.5 * (values[n / 2 - 1] + values[n / 2]),
    }
}

pub(super) fn csv_number(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        String::new()
    }
}

pub(super) fn write_csv(path: &Path, header: &str, rows: &[String]) -> Result<()> {
    write_atomic(path, |w| {
        writeln!(w, "{header}")?;
        for r in rows {
            writeln!(w, "{r}")?;
        }
        Ok(())
    })
}
