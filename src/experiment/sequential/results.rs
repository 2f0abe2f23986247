//! The rows of a sequential study's CSV files
//! (docs/design.md#sequential-classification) and their aggregates.

use crate::experiment::study::paired::{each_against_later, PairedRow, SampleValues};
use crate::experiment::study::rows::{number, optional_number, plain};
use crate::experiment::study::stats::{mean_std, median};
use serde::Serialize;
use std::collections::BTreeMap;

/// One row of `steps.csv`: a method's belief of one object after one image.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct StepRow {
    pub run: u64,
    pub object: u32,
    pub true_class: String,
    pub method: String,
    pub step: usize,
    pub image: String,
    pub cloud_points: usize,
    /// E(λ) of the true class (5.8).
    #[serde(serialize_with = "number")]
    pub expected_true: f64,
    /// σ of the true class (5.15).
    #[serde(serialize_with = "number")]
    pub sigma_true: f64,
    /// The class of largest E(λ).
    pub ranked_first: String,
    #[serde(serialize_with = "number")]
    pub msde: f64,
    /// H of the cloud's Dirichlet fit (6.100)-(6.101); empty for one point.
    #[serde(serialize_with = "optional_number")]
    pub dirichlet_entropy: Option<f64>,
    pub dirichlet_converged: Option<bool>,
    #[serde(serialize_with = "plain")]
    pub step_seconds: f64,
}

/// One row of `classes.csv`: E(λ^i) and σ_i of one class at one step.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ClassRow {
    pub run: u64,
    pub object: u32,
    pub method: String,
    pub step: usize,
    pub class: String,
    #[serde(serialize_with = "number")]
    pub expected: f64,
    #[serde(serialize_with = "number")]
    pub sigma: f64,
}

/// One row of `outcomes.csv`: how one method did on one object in one run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct OutcomeRow {
    pub run: u64,
    pub object: u32,
    pub true_class: String,
    pub method: String,
    pub images: usize,
    /// The first step from which the true class ranks first to the end;
    /// empty when it is not first at the end.
    pub kept_first_from: Option<usize>,
    pub true_first_at_step1: bool,
    pub true_first_at_end: bool,
    #[serde(serialize_with = "number")]
    pub final_msde: f64,
    #[serde(serialize_with = "number")]
    pub sigma_true_step1: f64,
    #[serde(serialize_with = "number")]
    pub sigma_true_final: f64,
    /// Mean over the steps AP also ran of max_i |E(λ^i) − E_AP(λ^i)|; empty
    /// without AP.
    #[serde(serialize_with = "optional_number")]
    pub mean_max_diff_to_ap: Option<f64>,
}

/// One row of `summary.csv`: a method over every run and object.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MethodSummaryRow {
    pub method: String,
    pub sequences: usize,
    #[serde(serialize_with = "plain")]
    pub true_first_at_step1: f64,
    #[serde(serialize_with = "plain")]
    pub true_first_at_end: f64,
    /// Median of `kept_first_from` over the sequences that keep it.
    #[serde(serialize_with = "number")]
    pub kept_first_from_median: f64,
    #[serde(serialize_with = "number")]
    pub final_msde_mean: f64,
    #[serde(serialize_with = "number")]
    pub final_msde_std: f64,
    #[serde(serialize_with = "number")]
    pub sigma_true_step1_mean: f64,
    #[serde(serialize_with = "number")]
    pub sigma_true_final_mean: f64,
    /// The fraction whose σ of the true class is smaller at the end than after image 1.
    #[serde(serialize_with = "number")]
    pub sigma_shrank: f64,
    #[serde(serialize_with = "number")]
    pub mean_max_diff_to_ap: f64,
    #[serde(serialize_with = "plain")]
    pub step_seconds_median: f64,
}

/// One row of `subsampling.csv` (Fig. 5.9): AP or SS at one N_ss and step.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SubsamplingRow {
    pub method: String,
    /// N_ss; empty for AP.
    pub samples: Option<usize>,
    pub step: usize,
    pub sequences: usize,
    #[serde(serialize_with = "plain")]
    pub step_seconds_median: f64,
    /// Mean over runs and objects of (1/m) Σ_i (E_SS(λ^i) − E_AP(λ^i))².
    #[serde(serialize_with = "number")]
    pub mse_mean: f64,
    #[serde(serialize_with = "number")]
    pub mse_std: f64,
}

/// The summary of each method's outcomes, in the order of `methods`.
pub fn summarise_methods(
    methods: &[String],
    outcomes: &[OutcomeRow],
    steps: &[StepRow],
) -> Vec<MethodSummaryRow> {
    let mut seconds: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    for s in steps {
        seconds.entry(&s.method).or_default().push(s.step_seconds);
    }
    methods
        .iter()
        .map(|method| {
            let rows: Vec<&OutcomeRow> = outcomes.iter().filter(|o| o.method == *method).collect();
            let n = rows.len().max(1) as f64;
            let fraction =
                |f: &dyn Fn(&OutcomeRow) -> bool| rows.iter().filter(|r| f(r)).count() as f64 / n;
            let (final_msde_mean, final_msde_std) =
                mean_std(&rows.iter().map(|r| r.final_msde).collect::<Vec<_>>());
            let mean = |f: &dyn Fn(&OutcomeRow) -> f64| {
                mean_std(&rows.iter().map(|r| f(r)).collect::<Vec<_>>()).0
            };
            MethodSummaryRow {
                method: method.clone(),
                sequences: rows.len(),
                true_first_at_step1: fraction(&|r| r.true_first_at_step1),
                true_first_at_end: fraction(&|r| r.true_first_at_end),
                kept_first_from_median: median(
                    &mut rows
                        .iter()
                        .filter_map(|r| r.kept_first_from.map(|k| k as f64))
                        .collect::<Vec<_>>(),
                ),
                final_msde_mean,
                final_msde_std,
                sigma_true_step1_mean: mean(&|r| r.sigma_true_step1),
                sigma_true_final_mean: mean(&|r| r.sigma_true_final),
                sigma_shrank: fraction(&|r| r.sigma_true_final < r.sigma_true_step1),
                mean_max_diff_to_ap: mean(&|r| r.mean_max_diff_to_ap.unwrap_or(f64::NAN)),
                step_seconds_median: median(
                    seconds
                        .get_mut(method.as_str())
                        .map_or(&mut [][..], |v| &mut v[..]),
                ),
            }
        })
        .collect()
}

/// The first step from which `first[t]` (whether the true class ranks
/// first after image t + 1) holds to the end, 1-based.
pub fn kept_from(first: &[bool]) -> Option<usize> {
    if !*first.last()? {
        return None;
    }
    let misses = first.iter().rposition(|f| !f);
    Some(misses.map_or(1, |t| t + 2))
}

/// `paired.csv`: every method against each listed after it, per (run,
/// object), on the final MSDE and the final σ of the true class (lower is
/// better for both).
pub fn paired_outcomes(methods: &[String], outcomes: &[OutcomeRow], seed: u64) -> Vec<PairedRow> {
    let finals = |method: &str| -> BTreeMap<(u64, u32), Vec<f64>> {
        outcomes
            .iter()
            .filter(|o| o.method == method)
            .map(|o| ((o.run, o.object), vec![o.final_msde, o.sigma_true_final]))
            .collect()
    };
    let methods: Vec<SampleValues<(u64, u32)>> =
        methods.iter().map(|m| (m.clone(), finals(m))).collect();
    each_against_later("final", &["final_msde", "sigma_true_final"], &methods, seed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kept_from_counts_from_the_last_miss() {
        assert_eq!(kept_from(&[]), None);
        assert_eq!(kept_from(&[true, true]), Some(1));
        assert_eq!(kept_from(&[true, false, true, true]), Some(3));
        assert_eq!(kept_from(&[true, true, false]), None);
    }
}
