//! Training eusbsp's classifier uncertainty models (Sec. 5.C) with burn:
//! the 2m networks as burn modules ([`network`]), the losses (6.110)-(6.113)
//! and the training loop ([`train`]), and writing the model folder
//! ([`save`]). The binary `eusbsp-train` (which `eusbsp train` runs) drives
//! it. Everything that uses a trained model — loading it, the f64 networks,
//! the grid, evaluation — is eusbsp's, without burn (docs/design.md#build).

pub mod network;
pub mod save;
pub mod train;

pub use train::train;

use eusbsp::models::learned::store::{check_replaceable, data_hash, DataProvenance};
use eusbsp::models::learned::{LearnedModel, TrainingConfig};
use eusbsp::models::training_set::TrainingSet;
use eusbsp::{Error, Result};
use std::path::Path;

#[cfg(test)]
pub(crate) type TestResult = std::result::Result<(), Box<dyn std::error::Error>>;

/// `eusbsp train`: reads the training set at `data`, trains, and writes the
/// model folder `out` (an existing model folder gets the new manifest and
/// weights, its other files kept; anything else at `out` is refused).
/// Returns the loaded model and the files kept.
pub fn train_to_folder(
    data: &Path,
    config: &TrainingConfig,
    out: &Path,
    progress: &indicatif::ProgressBar,
) -> Result<(LearnedModel, Vec<std::path::PathBuf>)> {
    // Before the training, so that a refusal costs nothing.
    check_replaceable(out)?;
    let bytes = std::fs::read(data).map_err(|e| Error::io(data, e))?;
    let set = TrainingSet::read_csv(data)?;
    let trained = train(&set, config, progress)?;
    let theta = set.samples.iter().map(|s| s.viewpoint.theta);
    let theta_range = [
        theta.clone().fold(f64::INFINITY, f64::min),
        theta.fold(f64::NEG_INFINITY, f64::max),
    ];
    let provenance = DataProvenance {
        path: data.display().to_string(),
        hash: data_hash(&bytes),
        theta_range,
    };
    let saved = save::save(
        out,
        trained,
        set.classes.clone(),
        config.clone(),
        provenance,
    )?;
    // Read back as every later run reads it.
    Ok((LearnedModel::load(out)?, saved.kept))
}
