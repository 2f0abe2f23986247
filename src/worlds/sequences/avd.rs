//! Real image sequences: every object of an AVD scene seen in its
//! detections in capture order (image names sort so), each detection's
//! cloud with exactly the summary's logit moments (the replay's
//! [`cloud_with_moments`]).
//!
//! The summaries score all the scene's candidate classes; a study keeps a
//! few of them (Home_005's objects are of three). As the thesis does with
//! AlexNet's 1000 classes (Sec. 5.3.B), every γ is restricted to the kept
//! classes and renormalised. The single γ of a pass without dropout, which
//! a summary does not keep, is the softmax of the summary's mean logit
//! E(lγ), the same stand-in as WEU's.

use super::{stream_seed, ObjectSequence, SequenceSet};
use crate::beliefs::sequential::ImageEvidence;
use crate::io::classifications::read_classifications;
use crate::io::scene_config::SceneConfig;
use crate::math::simplex::inverse_logit;
use crate::models::MAX_CLOUD_SIZE;
use crate::worlds::avd_replay::cloud_with_moments;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The `[detections]` table of a real-data sequential study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectionsConfig {
    /// Classifier summaries in the format of `classification_data_vgg.json`
    /// (relative to the experiment file): any classifier's output on the scene.
    pub summaries: PathBuf,
    /// The scene manifest (`data-prep/avd-<scene>.toml`): candidate classes
    /// in the summaries' order and each instance's true class.
    pub ground_truth: PathBuf,
    /// The classes kept, by name; each object's true class must be one.
    pub classes: Vec<String>,
    /// |{γ_t}| per detection, at least the number of logits + 1.
    pub cloud_size: usize,
}

/// One detection kept: its image and summary.
#[derive(Debug, Clone)]
struct Detection {
    image: String,
    mean: DVector<f64>,
    cov: DMatrix<f64>,
}

/// The scene's detections, read and checked once; [`AvdSequences::generate`]
/// draws the clouds of a run.
#[derive(Debug, Clone)]
pub struct AvdSequences {
    classes: Vec<String>,
    /// Indices of the kept classes among the summaries' candidates.
    kept: Vec<usize>,
    cloud_size: usize,
    /// Per object id: its true class (among `classes`) and detections in order.
    objects: BTreeMap<u32, (usize, Vec<Detection>)>,
}

impl AvdSequences {
    /// Reads the summaries and the manifest named by `config`, paths
    /// relative to `base` (the experiment file's folder).
    pub fn load(config: &DetectionsConfig, base: &Path) -> Result<Self> {
        let manifest_path = base.join(&config.ground_truth);
        let manifest = SceneConfig::read(&manifest_path).map_err(|e| {
            e.context(
                "detections.ground_truth (the scene manifest, e.g. data-prep/avd-home005.toml)",
            )
        })?;
        let m = manifest.classes.len();
        let mut kept = Vec::new();
        for (i, name) in config.classes.iter().enumerate() {
            let index = manifest
                .classes
                .iter()
                .position(|c| c == name)
                .ok_or_else(|| {
                    Error::invalid(
                        format!("detections.classes[{i}]"),
                        format!(
                            "{name:?} is not a class of {}: {:?}",
                            manifest_path.display(),
                            manifest.classes
                        ),
                    )
                })?;
            if kept.contains(&index) {
                return Err(Error::invalid(
                    format!("detections.classes[{i}]"),
                    format!("{name:?} is listed twice"),
                ));
            }
            kept.push(index);
        }
        if kept.len() < 2 {
            return Err(Error::invalid(
                "detections.classes",
                "expected at least 2 classes",
            ));
        }
        if !(m..=MAX_CLOUD_SIZE).contains(&config.cloud_size) {
            return Err(Error::invalid(
                "detections.cloud_size",
                format!("expected {m} to {MAX_CLOUD_SIZE}: a cloud with given moments of {} logits needs {m} vectors", m - 1),
            ));
        }
        let summaries_path = base.join(&config.summaries);
        let summaries = read_classifications(&summaries_path, m).map_err(|e| {
            e.context("detections.summaries (a classifier summaries file, e.g. the shared \
                 data's avd-home005/classification_data_vgg.json; paths are relative to the study file)")
        })?;
        let mut objects: BTreeMap<u32, (usize, Vec<Detection>)> = BTreeMap::new();
        // BTreeMap order: image names, i.e. capture order.
        for (image, detections) in &summaries {
            for det in detections {
                let Some(instance) = manifest.instance(det.instance) else {
                    continue;
                };
                let class = config
                    .classes
                    .iter()
                    .position(|c| *c == instance.class)
                    .ok_or_else(|| Error::File {
                        path: manifest_path.clone(),
                        message: format!(
                            "instances.{}: class {:?} is not among the study's classes {:?}",
                            det.instance, instance.class, config.classes
                        ),
                    })?;
                let d = m - 1;
                let cov = DMatrix::from_fn(d, d, |i, j| det.logit_gamma_cov[i][j]);
                objects
                    .entry(det.instance)
                    .or_insert((class, Vec::new()))
                    .1
                    .push(Detection {
                        image: image.clone(),
                        mean: DVector::from_column_slice(&det.logit_gamma_mean),
                        cov,
                    });
            }
        }
        if objects.is_empty() {
            return Err(Error::File {
                path: summaries_path,
                message: format!("no detection of an instance of {}", manifest_path.display()),
            });
        }
        Ok(Self {
            classes: config.classes.clone(),
            kept,
            cloud_size: config.cloud_size,
            objects,
        })
    }

    /// The kept classes, in the study's order.
    pub fn classes(&self) -> &[String] {
        &self.classes
    }

    /// `gamma` over all candidates restricted to the kept classes, renormalised.
    fn restrict(&self, gamma: &[f64]) -> Vec<f64> {
        let kept: Vec<f64> = self.kept.iter().map(|&i| gamma[i]).collect();
        let z: f64 = kept.iter().sum();
        kept.iter().map(|g| g / z).collect()
    }

    /// The sequences of run `seed`: fresh clouds with the summaries' moments.
    pub fn generate(&self, seed: u64) -> Result<SequenceSet> {
        let mut objects = Vec::with_capacity(self.objects.len());
        for (&id, (class, detections)) in &self.objects {
            let mut rng = rand::rngs::StdRng::seed_from_u64(stream_seed(seed, &[u64::from(id)]));
            let mut images = Vec::with_capacity(detections.len());
            for det in detections {
                let cloud = cloud_with_moments(&det.mean, &det.cov, self.cloud_size, &mut rng)
                    .map_err(|e| {
                        Error::invalid(format!("{}: instance {id}", det.image), e.to_string())
                    })?;
                images.push(ImageEvidence {
                    cloud: cloud.iter().map(|g| self.restrict(g)).collect(),
                    single: self.restrict(&inverse_logit(det.mean.as_slice())),
                });
            }
            objects.push(ObjectSequence {
                id,
                true_class: *class,
                image_names: detections.iter().map(|d| d.image.clone()).collect(),
                images,
            });
        }
        Ok(SequenceSet {
            classes: self.classes.clone(),
            objects,
        })
    }
}
