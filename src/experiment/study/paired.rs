//! Paired comparisons (docs/design.md#results): the one row of every study
//! kind's `paired.csv`.

use crate::experiment::study::rows::number;
use crate::experiment::study::stats::paired_interval;
use serde::Serialize;
use std::collections::BTreeMap;

/// One row of `paired.csv`: on one metric, `method − baseline` per paired
/// sample (a run: same seed, same world, noise and clouds; or a run and a
/// robot; or a run and an object), with the mean and its 95 % percentile
/// bootstrap interval over the samples where both are finite.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PairedRow {
    /// What the comparison is restricted to, where a kind has more than one
    /// (`alpha=0.25`; `final` or `from-step-10`; `final` for the last step).
    pub scope: String,
    pub metric: String,
    pub method: String,
    pub baseline: String,
    /// Paired samples with both values finite.
    pub samples: usize,
    #[serde(serialize_with = "number")]
    pub mean: f64,
    #[serde(serialize_with = "number")]
    pub low: f64,
    #[serde(serialize_with = "number")]
    pub high: f64,
    /// Samples where the method is lower than the baseline.
    pub lower: usize,
}

impl PairedRow {
    /// The row of `differences` (`method − baseline` per sample; the
    /// non-finite ones are left out), its interval seeded by `seed`.
    pub fn of(
        scope: impl Into<String>,
        metric: impl Into<String>,
        method: impl Into<String>,
        baseline: impl Into<String>,
        differences: &[f64],
        seed: u64,
    ) -> Self {
        let finite: Vec<f64> = differences
            .iter()
            .copied()
            .filter(|d| d.is_finite())
            .collect();
        let (mean, low, high) = paired_interval(&finite, seed);
        PairedRow {
            scope: scope.into(),
            metric: metric.into(),
            method: method.into(),
            baseline: baseline.into(),
            samples: finite.len(),
            mean,
            low,
            high,
            lower: finite.iter().filter(|d| **d < 0.0).count(),
        }
    }
}

/// A method's values per paired sample (keyed by `K`: a run, a run and an
/// object), one value per metric.
pub type SampleValues<K> = (String, BTreeMap<K, Vec<f64>>);

/// Every method against each listed after it, on each of `metrics`,
/// paired by sample: `methods` gives per method (in the study's order) its
/// values per sample key, one value per metric in `metrics`' order.
pub fn each_against_later<K: Ord>(
    scope: &str,
    metrics: &[&str],
    methods: &[SampleValues<K>],
    seed: u64,
) -> Vec<PairedRow> {
    let mut rows = Vec::new();
    for (i, (method, mine)) in methods.iter().enumerate() {
        for (baseline, theirs) in &methods[i + 1..] {
            for (m, metric) in metrics.iter().enumerate() {
                let differences: Vec<f64> = mine
                    .iter()
                    .filter_map(|(key, a)| Some(a[m] - theirs.get(key)?[m]))
                    .collect();
                rows.push(PairedRow::of(
                    scope,
                    *metric,
                    method,
                    baseline,
                    &differences,
                    seed,
                ));
            }
        }
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_differences_are_left_out_and_lower_counts_the_rest() {
        let row = PairedRow::of("final", "msde", "a", "b", &[-1.0, f64::NAN, 2.0, -3.0], 1);
        assert_eq!((row.samples, row.lower), (3, 2));
        assert!((row.mean - (-2.0 / 3.0)).abs() < 1e-15, "{}", row.mean);
        assert!(row.low <= row.mean && row.mean <= row.high);
        let none = PairedRow::of("", "msde", "a", "b", &[f64::NAN], 1);
        assert_eq!(none.samples, 0);
        assert!(none.mean.is_nan() && none.low.is_nan());
    }

    #[test]
    fn each_method_meets_each_later_one_on_the_samples_both_have() {
        let values = |pairs: &[(u32, f64)]| -> BTreeMap<u32, Vec<f64>> {
            pairs.iter().map(|&(k, v)| (k, vec![v, 2.0 * v])).collect()
        };
        let methods = [
            ("a".to_string(), values(&[(1, 1.0), (2, 5.0)])),
            ("b".to_string(), values(&[(1, 3.0), (3, 9.0)])),
            ("c".to_string(), values(&[(2, 1.0)])),
        ];
        let rows = each_against_later("final", &["x", "twice"], &methods, 1);
        let pairs: Vec<(&str, &str, &str, usize)> = rows
            .iter()
            .map(|r| {
                (
                    r.method.as_str(),
                    r.baseline.as_str(),
                    r.metric.as_str(),
                    r.samples,
                )
            })
            .collect();
        assert_eq!(
            pairs,
            [
                ("a", "b", "x", 1),
                ("a", "b", "twice", 1),
                ("a", "c", "x", 1),
                ("a", "c", "twice", 1),
                ("b", "c", "x", 0),
                ("b", "c", "twice", 0),
            ]
        );
        assert_eq!(
            (rows[0].mean, rows[1].mean, rows[2].mean),
            (-2.0, -4.0, 4.0)
        );
    }
}
