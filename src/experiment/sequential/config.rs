//! The file of a sequential-classification study (thesis Ch. 5,
//! docs/design.md#sequential-classification): where the image sequences
//! come from (`[sequence]`, simulated, or `[detections]`, real summaries),
//! the classifier model (`[model]`) and the `[study]`.

use crate::beliefs::sequential::SequentialMethod;
use crate::models::DirichletClassifierModel;
use crate::worlds::sequences::avd::{AvdSequences, DetectionsConfig};
use crate::worlds::sequences::sim::SimSequenceConfig;
use crate::worlds::sequences::SequenceSet;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::path::Path;

/// The default cap on AP's cloud: 10⁷ points (m = 3: 240 MB of ln λ).
pub const DEFAULT_MAX_POINTS: usize = 10_000_000;
/// The largest N_ss a study may ask for.
pub const MAX_SUBSAMPLES: usize = 1_000_000;
/// The most points AP may keep (10 times the default).
pub const MAX_POINTS: usize = 100_000_000;

/// The file as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct SequentialFile {
    name: String,
    #[serde(default)]
    description: String,
    sequence: Option<SimSequenceConfig>,
    detections: Option<DetectionsConfig>,
    model: ModelConfig,
    study: SequentialStudyConfig,
}

/// The classifier model L_i = Dir(θ_i) (5.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ModelConfig {
    /// θ_i given, row i for class i (the thesis' (5.16)).
    Given { theta: Vec<Vec<f64>> },
    /// θ_i fitted by maximum likelihood, for each object, to the vectors of
    /// every detection of the *other* objects of class i (leave one object
    /// out), as the thesis fits its real model on unrelated images.
    LeaveOneOut {
        #[serde(default)]
        vectors: TrainingVectors,
    },
}

/// Which vectors of a detection a fitted model is trained on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainingVectors {
    /// The single γ of a pass without dropout (the thesis' choice).
    #[default]
    Single,
    /// Every member of the MC-dropout cloud.
    Cloud,
}

/// One method of the `[study]`, and the images it sees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SequentialMethodEntry {
    SeqNaive {
        images: Option<usize>,
    },
    SeqModel {
        images: Option<usize>,
    },
    SeqAp {
        #[serde(default = "default_max_points")]
        max_points: usize,
        images: Option<usize>,
    },
    SeqSs {
        samples: usize,
        images: Option<usize>,
    },
}

fn default_max_points() -> usize {
    DEFAULT_MAX_POINTS
}

impl SequentialMethodEntry {
    /// The belief's method.
    pub fn method(&self) -> SequentialMethod {
        match *self {
            Self::SeqNaive { .. } => SequentialMethod::Naive,
            Self::SeqModel { .. } => SequentialMethod::Model,
            Self::SeqAp { max_points, .. } => SequentialMethod::AllPairs { max_points },
            Self::SeqSs { samples, .. } => SequentialMethod::SubSampled { samples },
        }
    }

    /// At most this many images of each sequence (the thesis runs AP on the
    /// first five); `None`: all.
    pub fn images(&self) -> Option<usize> {
        match *self {
            Self::SeqNaive { images }
            | Self::SeqModel { images }
            | Self::SeqAp { images, .. }
            | Self::SeqSs { images, .. } => images,
        }
    }

    /// The method's name in files: the belief's name.
    pub fn name(&self) -> String {
        self.method().name()
    }
}

/// `subsampling`: Fig. 5.9, SS against AP at several N_ss.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubsamplingConfig {
    /// The N_ss compared with the study's `seq-ap`, on the images it sees.
    pub samples: Vec<usize>,
}

/// The `[study]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequentialStudyConfig {
    /// Run r draws its clouds with seed `seed + r`.
    pub runs: usize,
    pub seed: u64,
    pub methods: Vec<SequentialMethodEntry>,
    pub subsampling: Option<SubsamplingConfig>,
}

impl SequentialStudyConfig {
    /// Checks the methods and sizes, naming the field.
    pub fn validate(&self) -> Result<()> {
        crate::experiment::study::file::check_runs("study.runs", self.runs, self.seed)?;
        if self.methods.is_empty() {
            return Err(Error::invalid("study.methods", "name at least one method"));
        }
        let mut names = HashSet::new();
        for (i, m) in self.methods.iter().enumerate() {
            let field = format!("study.methods[{i}]");
            if !names.insert(m.name()) {
                return Err(Error::invalid(
                    field,
                    format!("{} is listed twice", m.name()),
                ));
            }
            if m.images() == Some(0) {
                return Err(Error::invalid(
                    format!("{field}.images"),
                    "expected at least 1",
                ));
            }
            match *m {
                SequentialMethodEntry::SeqSs { samples, .. }
                    if !(1..=MAX_SUBSAMPLES).contains(&samples) =>
                {
                    return Err(Error::invalid(
                        format!("{field}.samples"),
                        format!("expected 1 to {MAX_SUBSAMPLES}"),
                    ))
                }
                SequentialMethodEntry::SeqAp { max_points, .. } => {
                    crate::error::check_count(
                        format!("{field}.max_points"),
                        max_points,
                        MAX_POINTS,
                    )?;
                }
                _ => {}
            }
        }
        if let Some(s) = &self.subsampling {
            if self.all_pairs().is_none() {
                return Err(Error::invalid(
                    "study.subsampling",
                    "compares SS with AP: add a { kind = \"seq-ap\" } method",
                ));
            }
            if s.samples.is_empty() {
                return Err(Error::invalid(
                    "study.subsampling.samples",
                    "name at least one N_ss",
                ));
            }
            if let Some(bad) = s
                .samples
                .iter()
                .find(|n| !(1..=MAX_SUBSAMPLES).contains(*n))
            {
                return Err(Error::invalid(
                    "study.subsampling.samples",
                    format!("{bad}: expected 1 to {MAX_SUBSAMPLES}"),
                ));
            }
        }
        Ok(())
    }

    /// The study's AP method, if any.
    pub fn all_pairs(&self) -> Option<SequentialMethodEntry> {
        self.methods
            .iter()
            .copied()
            .find(|m| matches!(m, SequentialMethodEntry::SeqAp { .. }))
    }
}

/// Where a study's sequences come from.
#[derive(Debug, Clone)]
pub enum SequenceSource {
    Simulated(SimSequenceConfig),
    Detections(AvdSequences),
}

impl SequenceSource {
    /// The candidate classes.
    pub fn classes(&self) -> &[String] {
        match self {
            Self::Simulated(s) => &s.classes,
            Self::Detections(d) => d.classes(),
        }
    }

    /// The sequences of run `seed`.
    pub fn generate(&self, seed: u64) -> Result<SequenceSet> {
        match self {
            Self::Simulated(s) => s.generate(seed),
            Self::Detections(d) => d.generate(seed),
        }
    }
}

/// A loaded, checked sequential-classification study.
#[derive(Debug, Clone)]
pub struct SequentialExperiment {
    pub name: String,
    pub description: String,
    pub source: SequenceSource,
    pub model: ModelConfig,
    pub study: SequentialStudyConfig,
}

impl SequentialExperiment {
    /// Reads and checks a study file; paths in it are relative to its folder.
    pub fn load(path: &Path) -> Result<Self> {
        let file: SequentialFile = crate::fs::read_toml(path)?;
        crate::experiment::study::file::check_name(&file.name, path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        let in_file = |e: Error| e.in_file(path);
        let source = match (file.sequence, file.detections) {
            (Some(s), None) => {
                s.validate().map_err(in_file)?;
                SequenceSource::Simulated(s)
            }
            (None, Some(d)) => SequenceSource::Detections(AvdSequences::load(&d, base).map_err(in_file)?),
            _ => {
                return Err(Error::File {
                    path: path.to_path_buf(),
                    message: "expected exactly one of [sequence] (simulated) and [detections] (real summaries)".into(),
                })
            }
        };
        file.study.validate().map_err(in_file)?;
        if let ModelConfig::Given { theta } = &file.model {
            let model = DirichletClassifierModel::new(theta)
                .map_err(|e| e.context("model").in_file(path))?;
            let m = source.classes().len();
            if model.num_classes() != m {
                return Err(Error::invalid(
                    "model.theta",
                    format!("has {} classes, the sequences {m}", model.num_classes()),
                )
                .in_file(path));
            }
        }
        Ok(Self {
            name: file.name,
            description: file.description,
            source,
            model: file.model,
            study: file.study,
        })
    }
}
