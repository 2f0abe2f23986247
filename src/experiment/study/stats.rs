//! The statistics every study kind reports: mean and σ, median, and the
//! paired bootstrap interval (docs/design.md#results).

use crate::math::random::stream_seed;
use rand::{RngExt, SeedableRng};

/// Mean and sample σ of the finite values (NaN, NaN when there are none).
pub fn mean_std(values: &[f64]) -> (f64, f64) {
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
pub fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    match values.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => values[n / 2],
        n => 0.5 * (values[n / 2 - 1] + values[n / 2]),
    }
}

/// Bootstrap resamples of a paired interval.
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// The mean of `differences` and its 95 % percentile-bootstrap interval
/// (seeded by `seed`; NaN for no values).
pub fn paired_interval(differences: &[f64], seed: u64) -> (f64, f64, f64) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bootstrap_interval_covers_the_mean_and_shrinks() {
        let d: Vec<f64> = (0..50).map(|i| (i as f64 * 0.37).sin()).collect();
        let (mean, lo, hi) = paired_interval(&d, 1);
        assert!(lo < mean && mean < hi, "{lo} {mean} {hi}");
        let sd = mean_std(&d).1 / (50f64).sqrt();
        // The percentile interval is about ±1.96 standard errors.
        assert!(
            ((hi - lo) / (2.0 * 1.96 * sd) - 1.0).abs() < 0.2,
            "{} vs {}",
            hi - lo,
            2.0 * 1.96 * sd
        );
        assert!(paired_interval(&[], 1).0.is_nan());
    }
}
