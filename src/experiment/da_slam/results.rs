//! The rows of a DA study's CSV files (docs/design.md#da-aware-slam), the
//! metrics of Sec. 3.3 and their aggregates, with paired comparisons
//! against the baseline.

use crate::experiment::study::rows::{number, plain};
use crate::experiment::study::stats::mean_std;
use crate::experiment::study::PairedRow;
use serde::Serialize;
use std::collections::BTreeMap;

/// The weight the heaviest DA history must keep for the DA to count as
/// resolved (docs/design.md#da-aware-slam).
pub const RESOLVED_WEIGHT: f64 = 0.95;

/// One row of `steps.csv`: one method after one step of one run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct StepRow {
    /// The run's world: its seed, or its start image on real data.
    pub world: String,
    #[serde(serialize_with = "crate::experiment::study::rows::optional_number")]
    pub alpha: Option<f64>,
    pub method: String,
    pub run: u64,
    pub step: usize,
    pub detections: usize,
    pub components: usize,
    /// H(w) of the DA marginal (3.8).
    #[serde(serialize_with = "number")]
    pub da_entropy: f64,
    /// Weight of the heaviest DA history.
    #[serde(serialize_with = "number")]
    pub da_heaviest_weight: f64,
    /// Whether the heaviest DA history is the true one.
    pub da_heaviest_true: bool,
    /// The share of this step's detections whose most likely association
    /// (the marginal of β_{k,i}) is the true object; empty with none.
    #[serde(serialize_with = "number")]
    pub da_correct_share: f64,
    /// Mean over the objects detected so far of P(c_o = true class) (3.7).
    #[serde(serialize_with = "number")]
    pub class_true_mean: f64,
    /// det Σ of the x–y block of x_k in the heaviest component.
    #[serde(serialize_with = "number")]
    pub det_sigma: f64,
    /// ‖x̂_k − x_k‖ of the heaviest component (m).
    #[serde(serialize_with = "number")]
    pub error_wmax: f64,
    /// Σ_i w_i ‖x̂_k^i − x_k‖ over the components (m).
    #[serde(serialize_with = "number")]
    pub error_wavg: f64,
    pub pruned: usize,
    /// Hypotheses given weight 0 because their update was numerically singular.
    pub failed_branches: usize,
    pub capped: bool,
    pub unconverged: bool,
    #[serde(serialize_with = "plain")]
    pub step_seconds: f64,
}

/// One row of `summary.csv`: a method at one α (or on the real scene)
/// over its runs.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SummaryRow {
    #[serde(serialize_with = "crate::experiment::study::rows::optional_number")]
    pub alpha: Option<f64>,
    pub method: String,
    pub runs: usize,
    #[serde(serialize_with = "number")]
    pub da_entropy_mean_over_k: f64,
    #[serde(serialize_with = "number")]
    pub da_entropy_last: f64,
    #[serde(serialize_with = "number")]
    pub det_sigma_mean_over_k: f64,
    #[serde(serialize_with = "number")]
    pub det_sigma_last: f64,
    #[serde(serialize_with = "number")]
    pub error_wmax_mean_over_k: f64,
    #[serde(serialize_with = "number")]
    pub error_wmax_last: f64,
    #[serde(serialize_with = "number")]
    pub error_wavg_mean_over_k: f64,
    #[serde(serialize_with = "number")]
    pub error_wavg_last: f64,
    #[serde(serialize_with = "number")]
    pub components_mean_over_k: f64,
    /// The share of all detections whose most likely association is right.
    #[serde(serialize_with = "number")]
    pub da_correct_share: f64,
    /// Mean over the runs that reach it of the first step at which the
    /// heaviest DA history has ≥ 0.95 of the weight.
    #[serde(serialize_with = "number")]
    pub resolved_first_step: f64,
    /// Mean over the runs that resolve of the step from which the heaviest
    /// DA history keeps ≥ 0.95 of the weight to the end.
    #[serde(serialize_with = "number")]
    pub resolved_from_step: f64,
    /// Runs that end resolved, on the true history.
    pub resolved_true_runs: usize,
    /// Runs in which the component cap was hit at some step.
    pub capped_runs: usize,
    #[serde(serialize_with = "plain")]
    pub step_seconds_median: f64,
}

/// One row of `objects.csv`: how often one method associated the
/// detections of one object right, over every run (and path).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ObjectRow {
    #[serde(serialize_with = "crate::experiment::study::rows::optional_number")]
    pub alpha: Option<f64>,
    pub method: String,
    pub object: u32,
    pub class: String,
    pub detections: usize,
    /// The share of its detections whose most likely association is it.
    #[serde(serialize_with = "number")]
    pub correct_share: f64,
}

/// The state of one method after one step, kept for the first run's
/// figures and recording.
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub step: usize,
    /// (weight, robot pose, its 3×3 covariance) per component, heaviest first.
    pub components: Vec<(f64, crate::math::geometry::Pose2, nalgebra::DMatrix<f64>)>,
    /// The DA marginal (3.8), heaviest first.
    pub histories: Vec<(Vec<Vec<u32>>, f64)>,
    pub true_history: Vec<Vec<u32>>,
    pub da_entropy: f64,
    pub true_robot: crate::math::geometry::Pose2,
}

/// One run's per-run values of every summarised metric.
#[derive(Debug, Clone, Default)]
pub struct RunMetrics {
    pub values: BTreeMap<&'static str, f64>,
    pub resolved_first: Option<usize>,
    pub resolved_from: Option<usize>,
    pub resolved_true: bool,
    pub capped: bool,
    pub correct: f64,
    pub detections: usize,
}

/// The metrics summarised per run, in `summary.csv` and `paired.csv`.
pub const METRICS: [&str; 9] = [
    "da_entropy_mean_over_k",
    "da_entropy_last",
    "det_sigma_mean_over_k",
    "det_sigma_last",
    "error_wmax_mean_over_k",
    "error_wmax_last",
    "error_wavg_mean_over_k",
    "error_wavg_last",
    "components_mean_over_k",
];

/// A run's metrics from its rows (in step order).
pub fn run_metrics(rows: &[&StepRow]) -> RunMetrics {
    let mean =
        |f: &dyn Fn(&StepRow) -> f64| mean_std(&rows.iter().map(|r| f(r)).collect::<Vec<_>>()).0;
    let last = rows.last();
    let at_last = |f: &dyn Fn(&StepRow) -> f64| last.map_or(f64::NAN, |r| f(r));
    let mut values = BTreeMap::new();
    values.insert("da_entropy_mean_over_k", mean(&|r| r.da_entropy));
    values.insert("da_entropy_last", at_last(&|r| r.da_entropy));
    values.insert("det_sigma_mean_over_k", mean(&|r| r.det_sigma));
    values.insert("det_sigma_last", at_last(&|r| r.det_sigma));
    values.insert("error_wmax_mean_over_k", mean(&|r| r.error_wmax));
    values.insert("error_wmax_last", at_last(&|r| r.error_wmax));
    values.insert("error_wavg_mean_over_k", mean(&|r| r.error_wavg));
    values.insert("error_wavg_last", at_last(&|r| r.error_wavg));
    values.insert("components_mean_over_k", mean(&|r| r.components as f64));
    // Resolved from the first step after which the heaviest history keeps
    // ≥ RESOLVED_WEIGHT to the end; steps before the first detection are
    // trivially "resolved" and skipped (for both resolution steps).
    let active: Vec<&StepRow> = rows
        .iter()
        .copied()
        .skip_while(|r| r.detections == 0)
        .collect();
    let resolved_from = match active
        .iter()
        .rposition(|r| r.da_heaviest_weight < RESOLVED_WEIGHT)
    {
        None => active.first().map(|r| r.step),
        Some(i) => active.get(i + 1).map(|r| r.step),
    };
    let (mut correct, mut detections) = (0.0, 0);
    for r in rows {
        if r.detections > 0 && r.da_correct_share.is_finite() {
            correct += r.da_correct_share * r.detections as f64;
            detections += r.detections;
        }
    }
    RunMetrics {
        values,
        resolved_first: active
            .iter()
            .find(|r| r.da_heaviest_weight >= RESOLVED_WEIGHT)
            .map(|r| r.step),
        resolved_from,
        resolved_true: last
            .is_some_and(|r| r.da_heaviest_true && r.da_heaviest_weight >= RESOLVED_WEIGHT),
        capped: rows.iter().any(|r| r.capped),
        correct,
        detections,
    }
}

/// The summary row of one method over its runs.
pub fn summarise(
    alpha: Option<f64>,
    method: &str,
    runs: &[RunMetrics],
    seconds: &mut [f64],
) -> SummaryRow {
    let m = |name: &str| {
        mean_std(
            &runs
                .iter()
                .map(|r| r.values.get(name).copied().unwrap_or(f64::NAN))
                .collect::<Vec<_>>(),
        )
        .0
    };
    let resolved: Vec<f64> = runs
        .iter()
        .filter_map(|r| r.resolved_from.map(|s| s as f64))
        .collect();
    let first: Vec<f64> = runs
        .iter()
        .filter_map(|r| r.resolved_first.map(|s| s as f64))
        .collect();
    let detections: usize = runs.iter().map(|r| r.detections).sum();
    SummaryRow {
        alpha,
        method: method.to_string(),
        runs: runs.len(),
        da_entropy_mean_over_k: m("da_entropy_mean_over_k"),
        da_entropy_last: m("da_entropy_last"),
        det_sigma_mean_over_k: m("det_sigma_mean_over_k"),
        det_sigma_last: m("det_sigma_last"),
        error_wmax_mean_over_k: m("error_wmax_mean_over_k"),
        error_wmax_last: m("error_wmax_last"),
        error_wavg_mean_over_k: m("error_wavg_mean_over_k"),
        error_wavg_last: m("error_wavg_last"),
        components_mean_over_k: m("components_mean_over_k"),
        da_correct_share: if detections == 0 {
            f64::NAN
        } else {
            runs.iter().map(|r| r.correct).sum::<f64>() / detections as f64
        },
        resolved_first_step: mean_std(&first).0,
        resolved_from_step: mean_std(&resolved).0,
        resolved_true_runs: runs.iter().filter(|r| r.resolved_true).count(),
        capped_runs: runs.iter().filter(|r| r.capped).count(),
        step_seconds_median: crate::experiment::study::stats::median(seconds),
    }
}

/// The scope of a DA study's paired row: `alpha=<α>`, empty on the real scene.
pub fn alpha_scope(alpha: Option<f64>) -> String {
    alpha.map_or_else(String::new, |a| format!("alpha={a}"))
}

/// The paired rows of `method` against `baseline` (runs in the same order).
pub fn paired_rows(
    alpha: Option<f64>,
    method: &str,
    baseline: &str,
    ours: &[RunMetrics],
    theirs: &[RunMetrics],
    seed: u64,
) -> Vec<PairedRow> {
    let mut rows = Vec::new();
    // Lower is better everywhere: the error share, not the correct share.
    let value = |r: &RunMetrics, name: &str| match name {
        "da_error_share" if r.detections > 0 => 1.0 - r.correct / r.detections as f64,
        _ => r.values.get(name).copied().unwrap_or(f64::NAN),
    };
    for name in METRICS.iter().chain(&["da_error_share"]) {
        let d: Vec<f64> = ours
            .iter()
            .zip(theirs)
            .map(|(a, b)| value(a, name) - value(b, name))
            .collect();
        rows.push(PairedRow::of(
            alpha_scope(alpha),
            *name,
            method,
            baseline,
            &d,
            seed,
        ));
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolution_step_is_the_first_of_the_final_run_above_the_threshold() {
        let row = |step, w| StepRow {
            step,
            detections: 1,
            da_heaviest_weight: w,
            da_heaviest_true: true,
            ..StepRow::default()
        };
        let rows = [
            row(1, 0.5),
            row(2, 0.97),
            row(3, 0.6),
            row(4, 0.99),
            row(5, 0.96),
        ];
        let refs: Vec<&StepRow> = rows.iter().collect();
        let m = run_metrics(&refs);
        assert_eq!(m.resolved_from, Some(4));
        assert_eq!(m.resolved_first, Some(2));
        assert!(m.resolved_true);
        let never = [row(1, 0.99), row(2, 0.5)];
        assert_eq!(
            run_metrics(&never.iter().collect::<Vec<_>>()).resolved_from,
            None
        );
        // Steps before the first detection count for neither.
        let late = [
            StepRow {
                detections: 0,
                ..row(1, 1.0)
            },
            row(2, 0.5),
            row(3, 0.99),
        ];
        let m = run_metrics(&late.iter().collect::<Vec<_>>());
        assert_eq!((m.resolved_first, m.resolved_from), (Some(3), Some(3)));
        let always = [row(1, 0.99), row(2, 0.99)];
        assert_eq!(
            run_metrics(&always.iter().collect::<Vec<_>>()).resolved_from,
            Some(1)
        );
    }
}
