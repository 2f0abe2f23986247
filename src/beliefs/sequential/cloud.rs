//! A cloud of λ points in log space and its moments.

use crate::math::simplex::dirichlet::{Dirichlet, DirichletFit, FitOptions};
use crate::math::simplex::validate_probability_vector;
use crate::{Error, Result};

/// Points λ of the (m−1)-simplex, equally weighted, stored as ln λ (each
/// row's exponentials sum to 1), so that classes driven to e^{−1000} by a
/// long sequence keep their value.
#[derive(Debug, Clone, PartialEq)]
pub struct LambdaCloud {
    m: usize,
    /// n × m, row-major.
    ln: Vec<f64>,
}

/// E(λ) (5.8) and σ_i = √Var(λ^i) (5.15) of a cloud.
#[derive(Debug, Clone, PartialEq)]
pub struct CloudSummary {
    pub expected: Vec<f64>,
    pub sigma: Vec<f64>,
}

impl LambdaCloud {
    /// λ_0 = P(c), the one-point cloud of the prior (Alg. 5.1 line 1).
    pub fn prior(prior: &[f64]) -> Result<Self> {
        validate_probability_vector(prior, "prior")?;
        if prior.len() < 2 || prior.contains(&0.0) {
            return Err(Error::invalid(
                "prior",
                "expected at least 2 classes, each with a positive prior",
            ));
        }
        Ok(Self {
            m: prior.len(),
            ln: prior.iter().map(|p| p.ln()).collect(),
        })
    }

    /// An empty cloud over `m` classes with room for `n` points.
    pub(super) fn with_capacity(m: usize, n: usize) -> Self {
        Self {
            m,
            ln: Vec::with_capacity(n.saturating_mul(m)),
        }
    }

    /// Appends the point λ ∝ exp(`ln_prior` + `ln_likelihood`), normalised
    /// by log-sum-exp (5.11).
    pub(super) fn push_product(&mut self, ln_prior: &[f64], ln_likelihood: &[f64]) {
        let start = self.ln.len();
        self.ln
            .extend(ln_prior.iter().zip(ln_likelihood).map(|(a, b)| a + b));
        let row = &mut self.ln[start..];
        let max = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let z = max + row.iter().map(|v| (v - max).exp()).sum::<f64>().ln();
        row.iter_mut().for_each(|v| *v -= z);
    }

    /// The number of points.
    pub fn len(&self) -> usize {
        self.ln.len() / self.m
    }

    pub fn is_empty(&self) -> bool {
        self.ln.is_empty()
    }

    /// m, the number of classes.
    pub fn num_classes(&self) -> usize {
        self.m
    }

    /// ln λ of point `k`.
    pub fn ln_point(&self, k: usize) -> &[f64] {
        &self.ln[k * self.m..(k + 1) * self.m]
    }

    /// Every point's ln λ, in order.
    pub fn ln_points(&self) -> impl Iterator<Item = &[f64]> {
        self.ln.chunks_exact(self.m)
    }

    /// Every point λ in linear space.
    pub fn points(&self) -> Vec<Vec<f64>> {
        self.ln_points()
            .map(|p| p.iter().map(|l| l.exp()).collect())
            .collect()
    }

    /// E(λ) and σ over the points, equally weighted (two passes).
    pub fn summary(&self) -> CloudSummary {
        let n = self.len().max(1) as f64;
        let mut expected = vec![0.0; self.m];
        for p in self.ln_points() {
            expected.iter_mut().zip(p).for_each(|(e, l)| *e += l.exp());
        }
        expected.iter_mut().for_each(|e| *e /= n);
        let mut var = vec![0.0; self.m];
        for p in self.ln_points() {
            for ((v, e), l) in var.iter_mut().zip(&expected).zip(p) {
                *v += (l.exp() - e).powi(2);
            }
        }
        let sigma = var.iter().map(|v| (v / n).sqrt()).collect();
        CloudSummary { expected, sigma }
    }

    /// The maximum-likelihood Dirichlet of the points (6.100), from their
    /// logarithms; `None` for fewer than two points, which have no fit.
    pub fn dirichlet_fit(&self) -> Option<Result<DirichletFit>> {
        (self.len() >= 2).then(|| Dirichlet::fit_mle_ln(self.ln_points(), &FitOptions::default()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestResult;

    #[test]
    fn products_normalise_and_moments_match_a_direct_computation() -> TestResult {
        let prior = LambdaCloud::prior(&[0.2, 0.3, 0.5])?;
        let mut cloud = LambdaCloud::with_capacity(3, 2);
        cloud.push_product(prior.ln_point(0), &[0.0, (2f64).ln(), 0.0]);
        cloud.push_product(prior.ln_point(0), &[-2000.0, -2000.0, -2000.0]);
        // 0.2, 0.6, 0.5 normalised by 1.3; the second is the prior again.
        let points = cloud.points();
        let first = [0.2 / 1.3, 0.6 / 1.3, 0.5 / 1.3];
        let second = [0.2, 0.3, 0.5];
        for i in 0..3 {
            assert!((points[0][i] - first[i]).abs() < 1e-15);
            // ln λ shifted by 2000 and back keeps 2000·ε of it.
            assert!((points[1][i] - second[i]).abs() < 1e-12);
        }
        let s = cloud.summary();
        for i in 0..3 {
            let mean = 0.5 * (first[i] + second[i]);
            let sd = 0.5 * (first[i] - second[i]).abs();
            assert!((s.expected[i] - mean).abs() < 1e-12);
            assert!((s.sigma[i] - sd).abs() < 1e-12);
        }
        assert!(prior.dirichlet_fit().is_none());
        assert!(cloud.dirichlet_fit().is_some());
        assert!(LambdaCloud::prior(&[1.0, 0.0]).is_err());
        Ok(())
    }
}
