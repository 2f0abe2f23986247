//! Learned classifier uncertainty models (Sec. 5.C): 2m small networks
//! predicting h_c(ψ, θ) and Σ_c(ψ, θ) of (6.15) from MC-dropout clouds,
//! trained with the Frobenius soft constraint (6.111)-(6.113).
//!
//! - [`network`]: the burn modules and the batched small-matrix algebra;
//! - [`train`]: the losses, the training loop and its config;
//! - [`store`]: the model folder (manifest and weights) and
//!   [`store::LearnedModel`], the [`crate::models::ClassifierUncertaintyModel`]
//!   that inference and planning use;
//! - [`dense`]: the networks evaluated in f64 without burn;
//! - [`evaluate`]: held-out NLL, calibration, the Lemma 6.3.1 gap (the
//!   plots are drawn by the viz layer's `model_plots`).

pub mod dense;
pub mod evaluate;
pub mod network;
pub mod store;
pub mod train;

pub use store::LearnedModel;
pub use train::{train, TrainingConfig};

use crate::models::training_set::TrainingSet;
use crate::{Error, Result};
use std::path::Path;

/// `eusbsp train`: reads the training set at `data`, trains, and writes the
/// model folder `out` (whole or not at all; an existing model folder is
/// replaced, anything else at `out` refused). Returns the loaded model.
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
    let nets = trained.networks.clone();
    let manifest = store::save(
        out,
        trained,
        set.classes.clone(),
        config.clone(),
        provenance,
    )?;
    LearnedModel::from_networks(out.to_path_buf(), manifest, &nets)
}
