//! The trait every classifier uncertainty model implements (6.15).

use super::ClassifierModelSpec;
use crate::math::geometry::Viewpoint;
use crate::math::simplex::lg::LogisticGaussian;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};

/// The Gaussian N(h_c(ψ,θ), Σ_c(ψ,θ)) over the logit of a classifier output
/// for one class and viewpoint (6.15).
#[derive(Debug, Clone, PartialEq)]
pub struct LogitLikelihood {
    /// h_c(ψ, θ) ∈ R^{m−1}.
    pub mean: DVector<f64>,
    /// Σ_c(ψ, θ), (m−1)×(m−1), positive definite.
    pub cov: DMatrix<f64>,
}

/// A viewpoint-dependent classifier uncertainty model (6.15).
pub trait ClassifierUncertaintyModel: Send + Sync {
    /// The spec that names this model in logs and configs.
    fn spec(&self) -> ClassifierModelSpec;

    /// Number of candidate classes m.
    fn num_classes(&self) -> usize;

    /// The class names the model was trained for, when it knows them
    /// (learned models do; the analytic ones are nameless).
    fn class_names(&self) -> Option<&[String]> {
        None
    }

    /// h_c and Σ_c at a viewpoint. Errors if `class ≥ m`.
    fn likelihood(&self, class: usize, viewpoint: &Viewpoint) -> Result<LogitLikelihood>;

    /// A cloud of `size` probability vectors for one image of an object of
    /// `class` seen from `viewpoint`: each member is drawn from the
    /// logistic-Gaussian LG(h_c, Σ_c) of (6.15)-(6.16), the spread standing
    /// for the classifier's epistemic uncertainty.
    fn sample_cloud(
        &self,
        class: usize,
        viewpoint: &Viewpoint,
        size: usize,
        rng: &mut dyn rand::Rng,
    ) -> Result<Vec<Vec<f64>>> {
        let lik = self.likelihood(class, viewpoint)?;
        let lg = LogisticGaussian::new(lik.mean.iter().copied().collect(), lik.cov)
            .map_err(|e| e.context(format!("classifier model: class {class} at {viewpoint:?}")))?;
        let cloud = (0..size).map(|_| lg.sample(rng)).collect();
        Ok(cloud)
    }
}

/// Σ_c(ψ, θ)⁻¹ of every class c at a viewpoint (the two Lemma 6.3.1 gap
/// monitors compare them).
pub fn class_informations(
    model: &dyn ClassifierUncertaintyModel,
    viewpoint: &Viewpoint,
) -> Result<Vec<DMatrix<f64>>> {
    (0..model.num_classes())
        .map(|c| {
            model
                .likelihood(c, viewpoint)?
                .cov
                .try_inverse()
                .ok_or_else(|| {
                    Error::numerical(
                        "classifier model",
                        format!("Σ_{c} is singular at {viewpoint:?}"),
                    )
                })
        })
        .collect()
}
