//! The result rows of a closed-loop study (docs/design.md#results).

use crate::experiment::study::paired::{each_against_later, PairedRow, SampleValues};
use crate::experiment::study::rows::{number, optional_number, plain};
use crate::experiment::study::stats::{mean_std, median};
use crate::io::posterior_log::PosteriorStep;
use crate::{Error, Result};
use serde::Serialize;
use std::collections::BTreeMap;

/// One row of `<method>.csv`: a run (its seed) and step of one method.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MethodRow {
    pub run: u64,
    pub step: usize,
    pub method: String,
    /// The planner's reward of the belief after the step (planning methods).
    #[serde(serialize_with = "optional_number")]
    pub reward: Option<f64>,
    /// Whether the step's decision was settled, a tie or unsettled
    /// (planning methods).
    pub decision: Option<&'static str>,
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
            decision: None,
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
    /// Of the runs' decisions at this step, how many were settled and how
    /// many ties (the rest unsettled); empty for inference-only methods.
    pub decisions_settled: Option<usize>,
    pub decisions_tied: Option<usize>,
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
                decisions_settled: decisions(&rs, "settled"),
                decisions_tied: decisions(&rs, "tie"),
            }
        })
        .collect())
}

/// How many of `rows` hold the decision `outcome`; `None` where none holds
/// a decision.
fn decisions(rows: &[&MethodRow], outcome: &str) -> Option<usize> {
    rows.iter()
        .any(|r| r.decision.is_some())
        .then(|| rows.iter().filter(|r| r.decision == Some(outcome)).count())
}

/// Paired final differences of every method against each method after it
/// in the study's list, for the final MSDE and ΣH(λ), per run.
pub(super) fn paired_finals(methods: &[(String, &[MethodRow])], seed: u64) -> Vec<PairedRow> {
    let finals = |rows: &[MethodRow]| -> BTreeMap<u64, Vec<f64>> {
        let mut last: BTreeMap<u64, &MethodRow> = BTreeMap::new();
        for r in rows {
            if last.get(&r.run).is_none_or(|l| r.step >= l.step) {
                last.insert(r.run, r);
            }
        }
        last.into_iter()
            .map(|(run, r)| (run, vec![r.msde, r.entropy_sum]))
            .collect()
    };
    let methods: Vec<SampleValues<u64>> = methods
        .iter()
        .map(|(name, rows)| (name.clone(), finals(rows)))
        .collect();
    each_against_later("final", &["msde", "entropy_sum"], &methods, seed)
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
