//! Statistics of point clouds on the simplex: the logit moments of an
//! MC-dropout cloud, and the logistic-Gaussian and Dirichlet fits of MH's
//! particles.

use super::dirichlet::{Dirichlet, FitOptions};
use super::lg::{Accuracy, LogisticGaussian};
use super::logit_into;
use crate::Result;
use nalgebra::{DMatrix, DVector};

/// E(lγ) and the unbiased Σ(lγ) of a cloud's logits (docs/design.md#cloud-statistics).
pub fn cloud_statistics(cloud: &[Vec<f64>]) -> (DVector<f64>, DMatrix<f64>) {
    let d = cloud.first().map_or(0, |p| p.len().saturating_sub(1));
    let n = cloud.len() as f64;
    let mut logits = Vec::with_capacity(cloud.len());
    let mut buf = Vec::new();
    for p in cloud {
        logit_into(p, &mut buf);
        logits.push(DVector::from_column_slice(&buf));
    }
    let mean = logits.iter().fold(DVector::zeros(d), |a, l| a + l) / n;
    let mut cov = DMatrix::zeros(d, d);
    for l in &logits {
        let e = l - &mean;
        cov += &e * e.transpose();
    }
    (mean, cov / (n - 1.0).max(1.0))
}

/// Floor on a class probability before a logit or a Dirichlet fit: pruning
/// makes class marginals exactly 0 or 1.
const FIT_FLOOR: f64 = 1e-12;

/// MH's particles floored at [`FIT_FLOOR`] and renormalised.
fn floored(particles: &[Vec<f64>]) -> Vec<Vec<f64>> {
    particles
        .iter()
        .map(|p| {
            let q: Vec<f64> = p.iter().map(|v| v.max(FIT_FLOOR)).collect();
            let total: f64 = q.iter().sum();
            q.into_iter().map(|v| v / total).collect()
        })
        .collect()
}

/// The logistic-Gaussian fitted to MH's particles (logit mean and
/// covariance). When the particles agree (pruning makes that common) the
/// fit is degenerate: its entropy then reflects [`FIT_FLOOR`] and the small
/// ridge, not data — very negative values mean "no spread" rather than a
/// precise number.
pub fn particle_lg_fit(particles: &[Vec<f64>]) -> Result<LogisticGaussian> {
    let (mean, mut cov) = cloud_statistics(&floored(particles));
    // Identical particles have no spread: a small ridge keeps the LG proper.
    for i in 0..cov.nrows() {
        cov[(i, i)] += 1e-9;
    }
    LogisticGaussian::new(mean.iter().copied().collect(), cov)
}

/// H(λ) of a logistic-Gaussian and of a Dirichlet fitted to MH's particles
/// (both degenerate when the particles agree, see [`particle_lg_fit`]).
pub fn particle_entropies(particles: &[Vec<f64>]) -> Result<(f64, f64)> {
    let lg = particle_lg_fit(particles)?;
    let dirichlet = Dirichlet::fit_mle(&floored(particles), &FitOptions::default())?;
    Ok((
        lg.entropy(Accuracy::REPORTING).value,
        dirichlet.dirichlet.entropy(),
    ))
}
