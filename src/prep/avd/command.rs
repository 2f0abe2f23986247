//! `eusbsp prep avd`: a scene folder → the prepared scene file, and with
//! `--training-set` the scene's training set. Outputs are checked against
//! the inputs before any work, and the training set is made before the
//! scene file is written, so that a bad option leaves no scene file.

use crate::fs::check_outputs_spare_inputs;
use crate::prep::avd::{
    prepare_with_progress, training_set, AvdOptions, ClassifierSource, PositionSource, SceneConfig,
    SceneTrainingOptions,
};
use crate::prep::classifier::{ClassifierChoice, ClassifierConfig};
use crate::Result;
use std::path::{Path, PathBuf};

/// What `eusbsp prep avd` is asked.
#[derive(Debug, Clone)]
pub struct PrepAvdRequest {
    pub scene: PathBuf,
    pub config: PathBuf,
    /// Precomputed classifier summaries (instead of `classifier`).
    pub classifications: Option<PathBuf>,
    pub classifier: Option<ClassifierChoice>,
    /// Default: [`PositionSource::or_default`].
    pub positions: Option<PositionSource>,
    pub cameras: Option<PathBuf>,
    pub fusion_floor: f64,
    pub out: PathBuf,
    /// Also write the scene's training set here.
    pub training_set: Option<PathBuf>,
    pub training: SceneTrainingOptions,
}

/// What `eusbsp prep avd` wrote.
#[derive(Debug, Clone)]
pub struct PreparedAvd {
    pub out: PathBuf,
    /// The prepared scene, in words.
    pub description: String,
    /// The training set's file and rows.
    pub training_set: Option<(PathBuf, usize)>,
}

/// Runs the request, showing the images' progress on `bar`.
pub fn prepare_avd(request: &PrepAvdRequest, bar: &indicatif::ProgressBar) -> Result<PreparedAvd> {
    let spec = match &request.classifier {
        Some(ClassifierChoice::Spec(p)) => Some(p.as_path()),
        _ => None,
    };
    let inputs: Vec<&Path> = [
        Some(request.config.as_path()),
        request.classifications.as_deref(),
        request.cameras.as_deref(),
        spec,
    ]
    .into_iter()
    .flatten()
    .collect();
    let mut outputs = vec![("--out", request.out.as_path())];
    if let Some(csv) = &request.training_set {
        outputs.push(("--training-set", csv.as_path()));
    }
    check_outputs_spare_inputs(&inputs, &outputs)?;
    let options = AvdOptions {
        positions: PositionSource::or_default(request.positions, request.classifications.is_some()),
        cameras: request.cameras.clone(),
        scene_dir: request.scene.clone(),
        config: SceneConfig::read(&request.config)?,
        classifier: match (&request.classifications, &request.classifier) {
            (Some(file), _) => ClassifierSource::Summaries(file.clone()),
            (None, None | Some(ClassifierChoice::None)) => ClassifierSource::None,
            (None, Some(ClassifierChoice::Spec(spec))) => {
                ClassifierSource::Onnx(ClassifierConfig::read(spec)?)
            }
        },
        fusion_floor: request.fusion_floor,
    };
    let (prepared, read) = crate::fs::reads_during(|| prepare_with_progress(&options, bar));
    let prepared =
        prepared.map_err(|e| e.context(format!("preparing {}", request.scene.display())))?;
    bar.finish_and_clear();
    // Again, now against the dataset's own files too (image_structs.mat,
    // annotations.json), read while preparing.
    check_outputs_spare_inputs(&read, &outputs)?;
    let set = match &request.training_set {
        None => None,
        Some(_) => Some(training_set(&prepared, &request.training)?),
    };
    prepared.write(&request.out)?;
    let training_set = match (&request.training_set, set) {
        (Some(csv), Some(set)) => {
            set.write_csv(csv)?;
            Some((csv.clone(), set.samples.len()))
        }
        _ => None,
    };
    Ok(PreparedAvd {
        out: request.out.clone(),
        description: prepared.to_string(),
        training_set,
    })
}
