//! Paired comparisons (docs/design.md#results): the one row of every study
//! kind's `paired.csv`.

use crate::experiment::study::rows::number;
use crate::experiment::study::stats::paired_interval;
use serde::Serialize;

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
}
