//! Layer 3, classifier uncertainty models (6.15), viewpoint-dependent:
//! `P(lγ | c, x_rel) = N(h_c(ψ, θ), Σ_c(ψ, θ))`, one Gaussian over the logit
//! (6.14) of the classifier's output per class c and viewpoint (ψ, θ).
//!
//! One trait, [`ClassifierUncertaintyModel`], and the analytic models of the
//! simulation section: [`SimEqualCov`] (6.103)-(6.105), [`SimUnequalCov`]
//! (6.106)-(6.107) and the m-class family [`SimMClass`]. Root-information R
//! gives Σ = (RᵀR)⁻¹ (docs/design.md#classifier-uncertainty-models: for one logit, variance 1/R²; the printed
//! (6.105) is wrong). Learned models, their training sets and the factory
//! [`ClassifierModelSpec::build`]. The sequential classifier's (Ch. 5)
//! per-class Dirichlet model over γ, [`DirichletClassifierModel`]. The one
//! interface of Ch. 3's semantic measurements, [`SemanticModel`] (the
//! probability-space model (3.19) and every logit-space model). May use `math` only.

mod analytic;
mod build;
mod dirichlet_model;
pub mod learned;
mod semantic;
mod spec;
pub mod training_set;
mod uncertainty_model;

pub use analytic::{SimEqualCov, SimMClass, SimUnequalCov, MAX_CLASSES};
pub use dirichlet_model::{ClassFit, DirichletClassifierModel, GAMMA_FLOOR, MIN_FIT_SAMPLES};

/// The largest cloud |W| a world or a simulated training set draws: a
/// bound that turns an absurd size into an error rather than an aborted
/// allocation.
pub const MAX_CLOUD_SIZE: usize = 100_000;
pub use semantic::{LogitSpace, ProbabilityGaussian, Profile, SemanticModel};
pub use spec::{ClassifierModelSpec, ANALYTIC_MODELS};
pub use uncertainty_model::{class_informations, ClassifierUncertaintyModel, LogitLikelihood};
