//! Learned classifier uncertainty models (Sec. 5.C): 2m small networks
//! predicting h_c(ψ, θ) and Σ_c(ψ, θ) of (6.15) from MC-dropout clouds,
//! trained with the Frobenius soft constraint (6.111)-(6.113).
//!
//! - [`architecture`]: the networks' shape and input encoding;
//! - [`training_config`]: the hyper-parameters, the metrics a manifest
//!   stores, the validation split;
//! - training itself (burn: the networks as modules, the losses, the loop,
//!   writing the folder) is the crate `eusbsp-train` (`crates/eusbsp-train`),
//!   so that this library builds without burn (docs/design.md#build);
//! - [`store`]: the model folder (manifest and weights) and
//!   [`store::LearnedModel`], the [`crate::models::ClassifierUncertaintyModel`]
//!   that inference and planning use;
//! - [`burnpack`]: burn's weights format, read without burn;
//! - [`dense`]: the networks evaluated in f64 without burn;
//! - [`evaluate`]: held-out NLL, calibration, the Lemma 6.3.1 gap (the
//!   plots are drawn by the viz layer's `model_plots`).

pub mod architecture;
pub mod burnpack;
pub mod dense;
pub mod evaluate;
pub mod store;
pub mod training_config;

pub use store::LearnedModel;
pub use training_config::TrainingConfig;
