//! The classifier spec (TOML): the networks, preprocessing, candidates, dropout.

use crate::{Error, Result};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// How a crop becomes the network's input tensor.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preprocess {
    /// Input width and height of the network, pixels.
    pub width: u32,
    pub height: u32,
    /// `stretch`: resize the crop to width × height; `shorter-side`: resize
    /// its shorter side to `resize_shorter_to`, then take the centre.
    #[serde(default)]
    pub resize: Resize,
    /// For `shorter-side` (torchvision's Resize(256) + CenterCrop(224)).
    pub resize_shorter_to: Option<u32>,
    /// The box grows by this fraction of its size on each side (clamped to the image).
    #[serde(default = "default_margin")]
    pub margin: f64,
    /// Pixel value factor before normalisation (1/255: values in [0, 1]).
    #[serde(default = "default_scale")]
    pub scale: f32,
    /// Per-channel (R, G, B) mean and standard deviation: (scale·v − mean) / std.
    pub mean: [f32; 3],
    pub std: [f32; 3],
}

fn default_margin() -> f64 {
    0.1
}

fn default_scale() -> f32 {
    1.0 / 255.0
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Resize {
    #[default]
    Stretch,
    ShorterSide,
}

/// What the model's (first) output holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Output {
    /// Unnormalised scores (torchvision's classifiers).
    #[default]
    Logits,
    /// Probabilities (a softmax inside the model).
    Probabilities,
}

/// Which networks make the realizations.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Networks {
    /// A trunk run once per crop and a head run for |W| dropout masks.
    Split {
        trunk: PathBuf,
        head: PathBuf,
        /// The head input fed with the trunk's output (default: its first
        /// input). Every other head input is a dropout mask.
        features_input: Option<String>,
        /// Dropout probability p: a mask entry is 0 with probability p, else
        /// 1/(1 − p) (inverted dropout, as in PyTorch's training mode).
        dropout: f64,
        /// |W|.
        realizations: usize,
        /// Seed of the masks.
        #[serde(default)]
        seed: u64,
    },
    /// One ONNX file per realization.
    Ensemble { members: Vec<PathBuf> },
}

/// A classifier spec (`--classifier FILE.toml`); paths are relative to
/// the file's folder. (Unknown keys are rejected by [`Networks`], which
/// receives every key this struct does not name.)
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ClassifierConfig {
    #[serde(flatten)]
    pub networks: Networks,
    /// Model output index of each candidate class, in the classes' order
    /// (e.g. ImageNet 921 book jacket, 692 packet, 737 pop bottle, 530
    /// digital clock, 804 soap dispenser).
    pub candidates: Vec<usize>,
    #[serde(default)]
    pub output: Output,
    pub preprocess: Preprocess,
    /// libonnxruntime.so (default: the environment variable ORT_DYLIB_PATH).
    pub onnxruntime: Option<PathBuf>,
    /// Threads inside ONNX Runtime (0: its default, all cores).
    #[serde(default)]
    pub threads: usize,
}

impl ClassifierConfig {
    /// Reads a spec and makes its paths absolute against its folder.
    pub fn read(path: &Path) -> Result<Self> {
        let mut config: ClassifierConfig = crate::fs::read_toml(path)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let resolve = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = dir.join(&*p);
            }
        };
        match &mut config.networks {
            Networks::Split { trunk, head, .. } => {
                resolve(trunk);
                resolve(head);
            }
            Networks::Ensemble { members } => members.iter_mut().for_each(resolve),
        }
        if let Some(lib) = &mut config.onnxruntime {
            resolve(lib);
        }
        config.validate().map_err(|e| e.in_file(path))?;
        Ok(config)
    }

    /// Checks what the spec alone decides (the networks are checked when loaded).
    pub fn validate(&self) -> Result<()> {
        if self.candidates.len() < 2 {
            return Err(Error::invalid(
                "candidates",
                "at least two candidate classes are needed",
            ));
        }
        let p = &self.preprocess;
        if p.width == 0 || p.height == 0 || p.std.iter().any(|s| !(*s > 0.0)) {
            return Err(Error::invalid(
                "preprocess",
                "width and height must be positive and std entries > 0",
            ));
        }
        if p.resize == Resize::ShorterSide
            && p.resize_shorter_to
                .is_none_or(|s| s < p.width.max(p.height))
        {
            return Err(Error::invalid(
                "preprocess.resize_shorter_to",
                "shorter-side resizing needs resize_shorter_to ≥ width and height",
            ));
        }
        if !(0.0..=1.0).contains(&p.margin) {
            return Err(Error::invalid(
                "preprocess.margin",
                "expected 0 ≤ margin ≤ 1",
            ));
        }
        match &self.networks {
            Networks::Split {
                dropout,
                realizations,
                ..
            } => {
                // p = 0 would make every realization the same network.
                if !(*dropout > 0.0 && *dropout < 1.0) || *realizations < 2 {
                    return Err(Error::invalid(
                        "dropout, realizations",
                        "need 0 < dropout < 1 and at least 2 realizations",
                    ));
                }
            }
            Networks::Ensemble { members } => {
                if members.len() < 2 {
                    return Err(Error::invalid(
                        "members",
                        "an ensemble needs at least two members",
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The `--classifier SPEC|none` choice of `eusbsp prep`: a classifier spec
/// file, or none (geometry or viewpoints only).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ClassifierChoice {
    None,
    Spec(PathBuf),
}

impl std::str::FromStr for ClassifierChoice {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        Ok(match s {
            "none" => ClassifierChoice::None,
            path => ClassifierChoice::Spec(PathBuf::from(path)),
        })
    }
}
