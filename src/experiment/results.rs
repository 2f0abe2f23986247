//! The result rows of a study and the CSV files they are written to.

use crate::fs::write_atomic;
use crate::io::posterior_log::PosteriorStep;
use crate::math::random::stream_seed;
use crate::{Error, Result};
use rand::{RngExt, SeedableRng};
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// One row of `<method>.csv`: a run (its seed) and step of one method.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MethodRow {
    pub run: u64,
    pub step: usize,
    pub method: String,
    /// The planner's reward of the belief after the step (planning methods).
    #[serde(serialize_with = "optional_number")]
    pub reward: Option<f64>,
    /// Mean MSDE over the objects seen so far (NaN, written empty, before the first).
    #[serde(serialize_with = "number")]
    pub msde: f64,
    #[serde(serialize_with = "number")]
    pub entropy_sum: f64,
    #[serde(serialize_with = "plain")]
    pub step_seconds: f64,
    #[serde(serialize_with = "plain")]
    pub robot_x: f64,
    #[serde(serialize_with = "plain")]
    pub robot_y: f64,
    #[serde(serialize_with = "plain")]
    pub robot_yaw: f64,
}

impl MethodRow {
    /// The row of a posterior step; the reward is set by the caller.
    pub fn of(run: u64, method: &str, s: &PosteriorStep) -> Self {
        MethodRow {
            run,
            step: s.step,
            method: method.to_string(),
            reward: None,
            msde: s.msde_mean(),
            entropy_sum: s.entropy_sum(),
            step_seconds: s.step_seconds,
            robot_x: s.robot.mean[0],
            robot_y: s.robot.mean[1],
            robot_yaw: s.robot.mean[2],
        }
    }
}

/// One row of `summary.csv`: a method's step over the runs.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SummaryRow {
    pub method: String,
    pub step: usize,
    pub runs: usize,
    #[serde(serialize_with = "number")]
    pub msde_mean: f64,
    #[serde(serialize_with = "number")]
    pub msde_std: f64,
    #[serde(serialize_with = "number")]
    pub entropy_sum_mean: f64,
    #[serde(serialize_with = "number")]
    pub entropy_sum_std: f64,
    #[serde(serialize_with = "number")]
    pub reward_mean: f64,
    #[serde(serialize_with = "number")]
    pub reward_std: f64,
    #[serde(serialize_with = "plain")]
    pub step_seconds_median: f64,
}

/// One row of `objects.csv`: an object seen by a method at a run and step.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ObjectRow {
    pub run: u64,
    pub step: usize,
    pub method: String,
    pub object: u32,
    pub true_class: Option<usize>,
    /// E(λ) of the true class.
    #[serde(serialize_with = "optional_number")]
    pub expected_lambda_true: Option<f64>,
    #[serde(serialize_with = "optional_number")]
    pub msde: Option<f64>,
    #[serde(serialize_with = "number")]
    pub entropy: f64,
    /// JLP: the estimated error of `entropy` (the posterior log's).
    #[serde(serialize_with = "optional_number")]
    pub entropy_error: Option<f64>,
    #[serde(serialize_with = "optional_number")]
    pub entropy_dirichlet: Option<f64>,
    #[serde(serialize_with = "optional_number")]
    pub jlp_gap: Option<f64>,
}

/// The summary rows of one method: per step, mean and σ over the runs.
///
/// MSDE and reward may be missing (NaN: no object seen yet, no planner);
/// ΣH(λ) and the step time never are, and a non-finite one is an error
/// naming the run, step and method rather than a value dropped from a mean.
pub(super) fn summarise(method: &str, rows: &[MethodRow]) -> Result<Vec<SummaryRow>> {
    let mut by_step: BTreeMap<usize, Vec<&MethodRow>> = BTreeMap::new();
    for r in rows {
        if !(r.entropy_sum.is_finite() && r.step_seconds.is_finite()) {
            return Err(Error::numerical(
                format!("{method}, run {}, step {}", r.run, r.step),
                format!(
                    "ΣH(λ) = {} and step time {} s: a metric is not finite",
                    r.entropy_sum, r.step_seconds
                ),
            ));
        }
        by_step.entry(r.step).or_default().push(r);
    }
    Ok(by_step
        .into_iter()
        .map(|(step, rs)| {
            let (msde_mean, msde_std) = mean_std(&rs.iter().map(|r| r.msde).collect::<Vec<_>>());
            let (entropy_sum_mean, entropy_sum_std) =
                mean_std(&rs.iter().map(|r| r.entropy_sum).collect::<Vec<_>>());
            let (reward_mean, reward_std) = mean_std(
                &rs.iter()
                    .map(|r| r.reward.unwrap_or(f64::NAN))
                    .collect::<Vec<_>>(),
            );
            SummaryRow {
                method: method.to_string(),
                step,
                runs: rs.len(),
                msde_mean,
                msde_std,
                entropy_sum_mean,
                entropy_sum_std,
                reward_mean,
                reward_std,
                step_seconds_median: median(
                    &mut rs.iter().map(|r| r.step_seconds).collect::<Vec<_>>(),
                ),
            }
        })
        .collect())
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

/// Writes the figure `path` (a PNG, and its SVG as `formats` asks). Plots
/// are for people: a missing font must not lose a study's results.
pub(super) fn plot_or_warn(
    path: &Path,
    panels: &[crate::viz::plot::LinePlot],
    formats: crate::viz::style::FigureFormats,
    files: &mut Vec<PathBuf>,
    warnings: &mut Vec<String>,
) {
    match crate::viz::plot::write_figure(path, panels, formats) {
        Ok(written) => files.extend(written),
        Err(e) => warnings.push(format!("{} not written: {e}", path.display())),
    }
}

/// One row of `paired.csv`: a metric's per-run difference `method −
/// baseline` at the last step, over the runs (same seed: same start, noise
/// and clouds) where both are finite, with its 95 % bootstrap interval.
#[derive(Debug, Clone, Default, Serialize)]
pub struct PairedRow {
    pub metric: String,
    pub method: String,
    pub baseline: String,
    pub runs: usize,
    #[serde(serialize_with = "number")]
    pub mean: f64,
    #[serde(serialize_with = "number")]
    pub low: f64,
    #[serde(serialize_with = "number")]
    pub high: f64,
}

/// Paired final differences of every method against each method after it
/// in the study's list, for the final MSDE and ΣH(λ).
pub(super) fn paired_finals(methods: &[(String, &[MethodRow])], seed: u64) -> Vec<PairedRow> {
    let finals = |rows: &[MethodRow]| -> BTreeMap<u64, (f64, f64)> {
        let mut last: BTreeMap<u64, &MethodRow> = BTreeMap::new();
        for r in rows {
            if last.get(&r.run).is_none_or(|l| r.step >= l.step) {
                last.insert(r.run, r);
            }
        }
        last.into_iter()
            .map(|(run, r)| (run, (r.msde, r.entropy_sum)))
            .collect()
    };
    let mut out = Vec::new();
    for (i, (method, rows)) in methods.iter().enumerate() {
        let mine = finals(rows);
        for (baseline, other) in &methods[i + 1..] {
            let theirs = finals(other);
            for (metric, pick) in [("msde", 0usize), ("entropy_sum", 1)] {
                let differences: Vec<f64> = mine
                    .iter()
                    .filter_map(|(run, a)| {
                        let b = theirs.get(run)?;
                        let (x, y) = if pick == 0 { (a.0, b.0) } else { (a.1, b.1) };
                        Some(x - y).filter(|d| d.is_finite())
                    })
                    .collect();
                let (mean, low, high) = paired_interval(&differences, seed);
                out.push(PairedRow {
                    metric: metric.into(),
                    method: method.clone(),
                    baseline: baseline.clone(),
                    runs: differences.len(),
                    mean,
                    low,
                    high,
                });
            }
        }
    }
    out
}

/// Bootstrap resamples of a paired interval.
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// The mean of `differences` and its 95 % percentile-bootstrap interval
/// (seeded by `seed`; NaN for no values).
pub(crate) fn paired_interval(differences: &[f64], seed: u64) -> (f64, f64, f64) {
    let d: Vec<f64> = differences
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    if d.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let n = d.len();
    let mean = d.iter().sum::<f64>() / n as f64;
    let mut rng = rand::rngs::StdRng::seed_from_u64(stream_seed(seed, &[0xB007]));
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| (0..n).map(|_| d[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| {
        means
            [((q * (BOOTSTRAP_RESAMPLES - 1) as f64).round() as usize).min(BOOTSTRAP_RESAMPLES - 1)]
    };
    (mean, at(0.025), at(0.975))
}

/// Mean and sample σ of the finite values (NaN, NaN when there are none).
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

/// The median (NaN of no values).
pub(super) fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    match values.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => values[n / 2],
        n => 0.5 * (values[n / 2 - 1] + values[n / 2]),
    }
}

/// A finite number as Rust prints it; NaN and ±∞ as an empty field.
pub(super) fn number<S: serde::Serializer>(v: &f64, s: S) -> std::result::Result<S::Ok, S::Error> {
    if v.is_finite() {
        s.serialize_str(&format!("{v}"))
    } else {
        s.serialize_str("")
    }
}

/// [`number`], and an empty field for `None`.
pub(super) fn optional_number<S: serde::Serializer>(
    v: &Option<f64>,
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    number(&v.unwrap_or(f64::NAN), s)
}

/// A number as Rust prints it (csv's own float format is shorter).
pub(super) fn plain<S: serde::Serializer>(v: &f64, s: S) -> std::result::Result<S::Ok, S::Error> {
    s.serialize_str(&format!("{v}"))
}

/// Writes `rows` as CSV with the header of `T`'s fields, whole or not at
/// all; no rows give the header alone.
pub(super) fn write_rows<T: Serialize + Default>(path: &Path, rows: &[T]) -> Result<()> {
    let failed = |e: csv::Error| Error::io(path, std::io::Error::other(e));
    let mut w = csv::Writer::from_writer(Vec::new());
    if rows.is_empty() {
        w.serialize(T::default()).map_err(failed)?;
    }
    for row in rows {
        w.serialize(row).map_err(failed)?;
    }
    let mut bytes = w.into_inner().map_err(|e| failed(e.into_error().into()))?;
    if rows.is_empty() {
        let header = bytes.iter().position(|&b| b == b'\n').map_or(0, |i| i + 1);
        bytes.truncate(header);
    }
    write_atomic(path, |f| f.write_all(&bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_msde_is_left_out_and_a_non_finite_entropy_is_an_error() -> crate::TestResult {
        let row = |run, msde, entropy_sum| MethodRow {
            run,
            step: 1,
            method: "jlp".into(),
            msde,
            entropy_sum,
            ..MethodRow::default()
        };
        let rows = [row(1, 0.2, 1.0), row(2, f64::NAN, 3.0)];
        let summary = summarise("jlp", &rows)?;
        assert_eq!(
            (
                summary[0].runs,
                summary[0].msde_mean,
                summary[0].entropy_sum_mean
            ),
            (2, 0.2, 2.0)
        );
        let err = summarise("jlp", &[row(1, 0.2, 1.0), row(7, 0.1, f64::NAN)])
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("jlp, run 7, step 1: ΣH(λ) = NaN"), "{err}");
        Ok(())
    }
}
