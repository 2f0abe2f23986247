//! Learned classifier uncertainty models (Sec. 5.C): 2m small networks
//! predicting h_c(ψ, θ) and Σ_c(ψ, θ) of (6.15) from MC-dropout clouds,
//! trained with the Frobenius soft constraint (6.111)-(6.113).
//!
//! - [`architecture`]: the networks' shape and input encoding;
//! - [`training_config`]: the hyper-parameters, the metrics a manifest
//!   stores, the validation split;
//! - `network` and `train` (feature `train`, burn): the burn modules, the
//!   batched small-matrix algebra, the losses and the training loop;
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
#[cfg(feature = "train")]
pub mod network;
pub mod store;
#[cfg(feature = "train")]
pub mod train;
pub mod training_config;

pub use store::LearnedModel;
#[cfg(feature = "train")]
pub use train::train;
pub use training_config::TrainingConfig;

#[cfg(feature = "train")]
use crate::models::training_set::TrainingSet;
use crate::{Error, Result};
use std::path::Path;

/// `eusbsp train`: reads the training set at `data`, trains, and writes the
/// model folder `out` (whole or not at all; an existing model folder is
/// replaced, anything else at `out` refused). Returns the loaded model.
/// Without the `train` feature (burn), an error that says how to build it.
#[cfg(feature = "train")]
pub fn train_to_folder(
    data: &Path,
    config: &TrainingConfig,
    out: &Path,
    progress: &indicatif::ProgressBar,
) -> Result<LearnedModel> {
    // Before the training, so that a refusal costs nothing.
    store::check_replaceable(out)?;
    let bytes = std::fs::read(data).map_err(|e| Error::io(data, e))?;
    let set = TrainingSet::read_csv(data)?;
    let trained = train(&set, config, progress)?;
    let theta = set.samples.iter().map(|s| s.viewpoint.theta);
    let theta_range = [
        theta.clone().fold(f64::INFINITY, f64::min),
        theta.fold(f64::NEG_INFINITY, f64::max),
    ];
    let provenance = store::DataProvenance {
        path: data.display().to_string(),
        hash: store::data_hash(&bytes),
        theta_range,
    };
    store::save(
        out,
        trained,
        set.classes.clone(),
        config.clone(),
        provenance,
    )?;
    // Read back as every later run reads it.
    LearnedModel::load(out)
}

/// See the `train` build's [`train_to_folder`].
#[cfg(not(feature = "train"))]
pub fn train_to_folder(
    _data: &Path,
    _config: &TrainingConfig,
    _out: &Path,
    _progress: &indicatif::ProgressBar,
) -> Result<LearnedModel> {
    Err(Error::NotBuilt {
        what: "training (`eusbsp train`)",
        feature: "train",
    })
}
