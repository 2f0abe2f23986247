//! Writing a trained model's folder (docs/design.md#model-folder): the
//! manifest and burn's weights file, whole or not at all.

use crate::train::TrainedNetworks;
use burn::module::Module;
use eusbsp::models::learned::architecture::INPUT_ENCODING;
use eusbsp::models::learned::store::{
    check_replaceable, data_hash, DataProvenance, Manifest, COV_OUTPUT, MANIFEST, MANIFEST_FORMAT,
    MANIFEST_VERSION, WEIGHTS,
};
use eusbsp::models::learned::TrainingConfig;
use eusbsp::{Error, Result};
use std::path::{Path, PathBuf};

/// What [`save`] wrote, and the files it found in a replaced model folder
/// and left there (the user's notes, plots of the old model).
pub struct Saved {
    pub manifest: Manifest,
    pub kept: Vec<PathBuf>,
}

/// Writes a trained model to `dir`. The files go to a temporary sibling
/// folder first; a new `dir` is that folder renamed into place, and a
/// model folder already there gets the new weights and then the new
/// manifest renamed over its own (a crash between the two leaves weights
/// that fail the old manifest's hash: refused on load, never used). Its
/// other files are kept and listed. Anything at `dir` that is not a model
/// folder is refused.
pub fn save(
    dir: &Path,
    trained: TrainedNetworks,
    classes: Vec<String>,
    training: TrainingConfig,
    data: DataProvenance,
) -> Result<Saved> {
    check_replaceable(dir)?;
    let mut manifest = Manifest {
        format: MANIFEST_FORMAT.into(),
        version: MANIFEST_VERSION,
        classes,
        input_encoding: INPUT_ENCODING.into(),
        cov_output: COV_OUTPUT.into(),
        architecture: trained.arch.clone(),
        kappa: training.kappa,
        weights: WEIGHTS.into(),
        weights_hash: None,
        training,
        metrics: trained.metrics.clone(),
        data,
    };
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(|e| Error::io(&parent, e))?;
    let name = dir
        .file_name()
        .ok_or_else(|| {
            Error::invalid("model folder", format!("{} names no folder", dir.display()))
        })?
        .to_string_lossy()
        .into_owned();
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
    let result = (|| {
        trained
            .networks
            .save_file(tmp.join(WEIGHTS))
            .map_err(|e| Error::File {
                path: tmp.join(WEIGHTS),
                message: format!("cannot write the weights: {e:?}"),
            })?;
        let weights = tmp.join(WEIGHTS);
        let bytes = std::fs::read(&weights).map_err(|e| Error::io(&weights, e))?;
        manifest.weights_hash = Some(data_hash(&bytes));
        let json = serde_json::to_string_pretty(&manifest)
            .map_err(|e| Error::invalid("manifest", e.to_string()))?;
        std::fs::write(tmp.join(MANIFEST), json).map_err(|e| Error::io(tmp.join(MANIFEST), e))?;
        if !dir.exists() {
            std::fs::rename(&tmp, dir).map_err(|e| Error::io(dir, e))?;
            return Ok(Vec::new());
        }
        let mut kept: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| Error::io(dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.file_name().is_some_and(|n| n != WEIGHTS && n != MANIFEST))
            .collect();
        kept.sort();
        for file in [WEIGHTS, MANIFEST] {
            std::fs::rename(tmp.join(file), dir.join(file))
                .map_err(|e| Error::io(dir.join(file), e))?;
        }
        std::fs::remove_dir(&tmp).map_err(|e| Error::io(&tmp, e))?;
        Ok(kept)
    })();
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result.map(|kept| Saved { manifest, kept })
}

#[cfg(test)]
mod tests {
    use crate::network::{packed_tensors, UncertaintyNetworks};
    use eusbsp::models::learned::architecture::{Activation, Architecture};
    use eusbsp::models::learned::burnpack;
    use eusbsp::models::learned::dense::DenseNetworks;
    use eusbsp::models::learned::store::read_manifest;

    /// eusbsp reads weights files without burn (`burnpack.rs`): what it reads
    /// is the bits burn's own loader gives, for the checked-in model and for
    /// networks just initialised and written by burn's writer.
    #[test]
    fn the_reader_without_burn_gives_what_burn_loads() -> crate::TestResult {
        use burn::module::Module;
        let device = burn::tensor::Device::flex();
        let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/home005-scene");
        let manifest = read_manifest(std::path::Path::new(model))?;
        let file = std::path::Path::new(model).join("weights.bpk");
        let by_burn = UncertaintyNetworks::new(&manifest.architecture, &device)
            .try_load_file(&file)
            .map_err(|e| format!("{e:?}"))?;
        let by_burn =
            DenseNetworks::from_weights(&manifest.architecture, packed_tensors(&by_burn)?)
                .map_err(|e| e.into_error("networks"))?;
        let read = burnpack::parse(&std::fs::read(&file)?)?;
        let without = DenseNetworks::from_weights(&manifest.architecture, read)
            .map_err(|e| e.into_error("weights"))?;
        assert_eq!(without, by_burn);

        let dir = tempfile::tempdir()?;
        let arch = Architecture {
            classes: 4,
            hidden: vec![6, 5],
            activation: Activation::Relu,
        };
        let nets = UncertaintyNetworks::seeded(&arch, &device, 9);
        let file = dir.path().join("w.bpk");
        nets.clone()
            .save_file(&file)
            .map_err(|e| format!("{e:?}"))?;
        let read = burnpack::parse(&std::fs::read(&file)?)?;
        let without =
            DenseNetworks::from_weights(&arch, read).map_err(|e| e.into_error("weights"))?;
        assert_eq!(
            without,
            DenseNetworks::from_weights(&arch, packed_tensors(&nets)?)
                .map_err(|e| e.into_error("networks"))?
        );
        Ok(())
    }
}
