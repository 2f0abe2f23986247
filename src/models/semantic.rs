//! One interface for semantic measurements (Ch. 3, (3.1)–(3.2)): a model
//! turns a classifier output γ into the measurement z^sem it is a Gaussian
//! over, and gives that Gaussian per class and viewpoint,
//! P(z^sem | c, x, x^o) = N(h_c(ψ), Σ_c(ψ)).
//!
//! Two kinds implement it: the Gaussian over the probability vector itself
//! of Sec. 3.3, [`ProbabilityGaussian`] (3.19), and every logit-space
//! classifier uncertainty model (6.15) through [`LogitSpace`] (z^sem the
//! logit (6.14) of γ).

use super::{ClassifierUncertaintyModel, LogitLikelihood};
use crate::math::geometry::Viewpoint;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;

/// A viewpoint-dependent Gaussian model of a semantic measurement (3.2).
pub trait SemanticModel: Send + Sync {
    /// Number of candidate classes M.
    fn num_classes(&self) -> usize;
    /// A name for logs and tables.
    fn name(&self) -> String;
    /// z^sem of a classifier output γ (a probability vector of length M).
    fn measurement(&self, gamma: &[f64]) -> Result<DVector<f64>>;
    /// N(h_c, Σ_c) over z^sem at a viewpoint; an error for `class ≥ M`.
    fn likelihood(&self, class: usize, viewpoint: &Viewpoint) -> Result<LogitLikelihood>;
}

/// A logit-space classifier uncertainty model (6.15) as a semantic model:
/// z^sem = lγ (6.14).
#[derive(Clone)]
pub struct LogitSpace(pub Arc<dyn ClassifierUncertaintyModel>);

impl SemanticModel for LogitSpace {
    fn num_classes(&self) -> usize {
        self.0.num_classes()
    }
    fn name(&self) -> String {
        serde_json::to_string(&self.0.spec()).unwrap_or_else(|_| "logit-space model".into())
    }
    fn measurement(&self, gamma: &[f64]) -> Result<DVector<f64>> {
        crate::math::simplex::validate_probability_vector(gamma, "classifier output")?;
        if gamma.len() != self.num_classes() {
            return Err(Error::invalid(
                "classifier output",
                format!(
                    "expected {} probabilities, got {}",
                    self.num_classes(),
                    gamma.len()
                ),
            ));
        }
        Ok(DVector::from_vec(crate::math::simplex::logit(gamma)))
    }
    fn likelihood(&self, class: usize, viewpoint: &Viewpoint) -> Result<LogitLikelihood> {
        self.0.likelihood(class, viewpoint)
    }
}

/// The two-class Gaussian over the probability vector, of Sec. 3.3 (3.19)
/// and of Sec. 4.3: h_1 = [α s + (1 − α), α − α s], h_2 the components
/// swapped, Σ_c = (RᵀR)⁻¹ with R = K·[[1, −0.5], [0, 1]], where the
/// [`Profile`] sets s: sin²(θ/2) in (3.19), sin ψ in Ch. 4 (lines 717–719,
/// α = 0.25, K = 1.5, so R = [[1.5, −0.75], [0, 1.5]] as printed); θ, ψ the
/// angle of the camera in the object frame (ψ of [`Viewpoint`]). α sets how
/// strongly the scores depend on the viewpoint (0: not at all).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProbabilityGaussian {
    pub alpha: f64,
    pub k: f64,
    pub profile: Profile,
}

/// How h_c of [`ProbabilityGaussian`] varies with the viewpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Profile {
    /// s = sin²(ψ/2) (3.19): mirror-symmetric, aliased in front (ψ = 0).
    #[default]
    HalfAngleSquared,
    /// s = sin ψ (Ch. 4): aliased at ψ = −90°, where h_c = [0.5, 0.5].
    Sine,
}

impl Default for ProbabilityGaussian {
    /// The thesis' defaults α = 0.25, K = 15.
    fn default() -> Self {
        Self {
            alpha: 0.25,
            k: 15.0,
            profile: Profile::HalfAngleSquared,
        }
    }
}

impl ProbabilityGaussian {
    /// Checks α ∈ [0, 1] and K > 0 (finite), naming `field` in errors.
    pub fn new(alpha: f64, k: f64, field: &str) -> Result<Self> {
        if !(0.0..=1.0).contains(&alpha) {
            return Err(Error::invalid(
                format!("{field}.alpha"),
                "expected a number in [0, 1]",
            ));
        }
        if !(k > 0.0 && k.is_finite() && k <= 1e6) {
            return Err(Error::invalid(
                format!("{field}.k"),
                "expected a number in (0, 1e6]",
            ));
        }
        Ok(Self {
            alpha,
            k,
            profile: Profile::HalfAngleSquared,
        })
    }

    /// The same model with another [`Profile`].
    pub fn with_profile(self, profile: Profile) -> Self {
        Self { profile, ..self }
    }

    /// h_c(θ) of (3.19) or of Sec. 4.3, by the profile.
    pub fn mean(&self, class: usize, theta: f64) -> [f64; 2] {
        let s = match self.profile {
            Profile::HalfAngleSquared => (0.5 * theta).sin().powi(2),
            Profile::Sine => theta.sin(),
        };
        let h = [
            self.alpha * s + (1.0 - self.alpha),
            self.alpha - self.alpha * s,
        ];
        if class == 0 {
            h
        } else {
            [h[1], h[0]]
        }
    }

    /// Σ_c = (RᵀR)⁻¹, R = K·[[1, −0.5], [0, 1]].
    pub fn covariance(&self) -> DMatrix<f64> {
        // (RᵀR)⁻¹ = R⁻¹R⁻ᵀ, R⁻¹ = [[1, 0.5], [0, 1]] / K in closed form.
        let r_inv = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]) / self.k;
        &r_inv * r_inv.transpose()
    }
}

impl SemanticModel for ProbabilityGaussian {
    fn num_classes(&self) -> usize {
        2
    }
    fn name(&self) -> String {
        match self.profile {
            Profile::HalfAngleSquared => {
                format!("probability-gaussian(alpha={}, k={})", self.alpha, self.k)
            }
            Profile::Sine => format!(
                "probability-gaussian(alpha={}, k={}, profile=sine)",
                self.alpha, self.k
            ),
        }
    }
    fn measurement(&self, gamma: &[f64]) -> Result<DVector<f64>> {
        if gamma.len() != 2 || gamma.iter().any(|g| !g.is_finite()) {
            return Err(Error::invalid(
                "classifier output",
                "expected 2 finite scores for the two-class model (3.19)",
            ));
        }
        Ok(DVector::from_column_slice(gamma))
    }
    fn likelihood(&self, class: usize, viewpoint: &Viewpoint) -> Result<LogitLikelihood> {
        if class >= 2 {
            return Err(Error::invalid(
                "class",
                format!("class index {class} out of range for the two-class model (3.19)"),
            ));
        }
        Ok(LogitLikelihood {
            mean: DVector::from_column_slice(&self.mean(class, viewpoint.psi)),
            cov: self.covariance(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn probability_gaussian_matches_the_printed_model() -> crate::TestResult {
        let model = ProbabilityGaussian::default();
        // θ = 0: [1 − α, α]; θ = π: [1, 0]; class 2 swapped.
        let front = model.mean(0, 0.0);
        assert!((front[0] - 0.75).abs() < 1e-15 && (front[1] - 0.25).abs() < 1e-15);
        let back = model.mean(0, std::f64::consts::PI);
        assert!((back[0] - 1.0).abs() < 1e-15 && back[1].abs() < 1e-15);
        assert_eq!(model.mean(1, 0.7), {
            let h = model.mean(0, 0.7);
            [h[1], h[0]]
        });
        // Mirror symmetry.
        assert_eq!(model.mean(0, 0.7), model.mean(0, -0.7));
        // Σ (RᵀR) = I.
        let r = DMatrix::from_row_slice(2, 2, &[15.0, -7.5, 0.0, 15.0]);
        let product = model.covariance() * (r.transpose() * r);
        assert!((product - DMatrix::<f64>::identity(2, 2)).abs().max() < 1e-12);
        assert!(ProbabilityGaussian::new(1.5, 15.0, "m").is_err());
        // Sec. 4.3: h_1(ψ) = [0.25 sin ψ + 0.75, 0.25 (1 − sin ψ)], R = [[1.5, −0.75], [0, 1.5]].
        let ch4 = ProbabilityGaussian::new(0.25, 1.5, "m")?.with_profile(Profile::Sine);
        for psi in [-std::f64::consts::FRAC_PI_2, -0.4, 0.0, 1.1, 3.0] {
            let h = ch4.mean(0, psi);
            assert!((h[0] - (0.25 * psi.sin() + 0.75)).abs() < 1e-15);
            assert!((h[1] - 0.25 * (1.0 - psi.sin())).abs() < 1e-15);
            assert_eq!(ch4.mean(1, psi), [h[1], h[0]]);
        }
        let aliased = ch4.mean(0, -std::f64::consts::FRAC_PI_2);
        assert!((aliased[0] - 0.5).abs() < 1e-15 && (aliased[1] - 0.5).abs() < 1e-15);
        let r = DMatrix::from_row_slice(2, 2, &[1.5, -0.75, 0.0, 1.5]);
        let product = ch4.covariance() * (r.transpose() * r);
        assert!((product - DMatrix::<f64>::identity(2, 2)).abs().max() < 1e-12);
        assert!(ProbabilityGaussian::new(0.5, 0.0, "m").is_err());
        Ok(())
    }
}
