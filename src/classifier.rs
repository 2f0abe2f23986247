//! The image classifier with MC-dropout (ONNX models through `ort`): a crop
//! in, a cloud {γ_w}, w ∈ W, of candidate-class probability vectors out.
//!
//! MH (and the clouds' statistics) need the weight realizations w to be the
//! **same for every image**. Two set-ups give that:
//!
//! - **split** (the fast one): a trunk ONNX (image → features) runs once per
//!   crop; a head ONNX takes the features and one explicit input per dropout
//!   layer (`Mul(h, mask)`), and runs |W| fixed masks, drawn once from a seeded
//!   RNG, in one batch;
//! - **ensemble**: one ONNX file per realization (image → outputs).
//!
//! ONNX Runtime's own `Dropout` nodes are not used: its graph optimiser
//! removes them even in training mode, and their masks would differ per call.
//!
//! The library is loaded at run time (ort's `load-dynamic`): the
//! `libonnxruntime.so` of the PyPI wheel `onnxruntime` (≥ 1.31), named by the
//! config's `onnxruntime` or the environment variable `ORT_DYLIB_PATH`.

use crate::{Error, Result};
use image::RgbImage;
use ort::session::Session;
use ort::value::{Tensor, ValueType};
use rand::{RngExt, SeedableRng};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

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
        let mut config: ClassifierConfig = crate::toml_file::read_toml(path)?;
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
        config.validate().map_err(|e| Error::File {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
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

/// The process-wide ONNX Runtime environment (ort allows one per process):
/// the first classifier loaded picks the library, and a failure to load it
/// stays the answer for the rest of the process.
fn environment(library: Option<&Path>) -> Result<ort::environment::Environment> {
    static ENVIRONMENT: OnceLock<std::result::Result<ort::environment::Environment, String>> =
        OnceLock::new();
    ENVIRONMENT
        .get_or_init(|| {
            let path = library
                .map(Path::to_path_buf)
                .or_else(|| std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from))
                .ok_or_else(|| {
                    "ONNX Runtime is loaded at run time and none was named: `pip install \
                     onnxruntime==1.32.0` and set ORT_DYLIB_PATH to its \
                     site-packages/onnxruntime/capi/libonnxruntime.so.1.32.0 (or set \
                     `onnxruntime` in the classifier spec)"
                        .to_string()
                })?;
            ort::init_from(&path)
                .map_err(|e| format!("{}: cannot load ONNX Runtime: {e}", path.display()))?
                .with_name("eusbsp")
                .build()
                .map_err(|e| format!("{}: cannot start ONNX Runtime: {e}", path.display()))
        })
        .clone()
        .map_err(|message| Error::invalid("onnxruntime", message))
}

/// One loaded ONNX model, with its file for errors.
struct Model {
    path: PathBuf,
    session: Session,
}

impl Model {
    fn load(path: &Path, threads: usize, library: Option<&Path>) -> Result<Self> {
        let env = environment(library)?;
        let err = |e: ort::Error| Error::File {
            path: path.to_path_buf(),
            message: format!("cannot load the ONNX model: {e}"),
        };
        let mut builder = Session::builder(&env).map_err(err)?;
        if threads > 0 {
            builder = builder
                .with_intra_threads(threads)
                .map_err(|e| err(e.into()))?;
        }
        let session = builder.commit_from_file(path).map_err(err)?;
        if session.outputs().is_empty() || session.inputs().is_empty() {
            return Err(Error::File {
                path: path.to_path_buf(),
                message: "the model needs at least one input and one output".into(),
            });
        }
        Ok(Model {
            path: path.to_path_buf(),
            session,
        })
    }

    fn error(&self, message: impl Into<String>) -> Error {
        Error::File {
            path: self.path.clone(),
            message: message.into(),
        }
    }

    /// The shape of an input or output after the batch dimension (−1: dynamic).
    fn dims(&self, dtype: &ValueType) -> Vec<i64> {
        match dtype {
            ValueType::Tensor { shape, .. } => shape.iter().skip(1).copied().collect(),
            _ => Vec::new(),
        }
    }

    /// Size of the first output's last axis, where the model states it.
    fn output_size(&self) -> Option<usize> {
        let dims = self.dims(self.session.outputs()[0].dtype());
        dims.last().and_then(|d| usize::try_from(*d).ok())
    }

    /// Runs named f32 inputs of batch `batch`; the first output, row-major.
    fn run(&mut self, inputs: Vec<(String, Vec<i64>, Vec<f32>)>) -> Result<(Vec<i64>, Vec<f32>)> {
        let path = self.path.clone();
        let err = move |e: ort::Error| Error::File {
            path: path.clone(),
            message: format!("inference failed: {e}"),
        };
        let mut values = Vec::with_capacity(inputs.len());
        for (name, shape, data) in inputs {
            let tensor = Tensor::from_array((shape, data)).map_err(&err)?;
            values.push((name, tensor));
        }
        let outputs = self.session.run(values).map_err(&err)?;
        let (shape, data) = outputs[0].try_extract_tensor::<f32>().map_err(&err)?;
        Ok((shape.to_vec(), data.to_vec()))
    }
}

/// The dropout masks of the split set-up: per realization, one mask per
/// mask input of the head.
#[derive(Debug, Clone, PartialEq)]
pub struct DropoutMasks {
    /// The head's mask inputs and their sizes.
    pub inputs: Vec<(String, usize)>,
    /// `values[w][k]`: realization w's mask for input k.
    pub values: Vec<Vec<Vec<f32>>>,
}

impl DropoutMasks {
    /// |W| realizations of inverted dropout with probability `p`, seeded.
    pub fn draw(inputs: Vec<(String, usize)>, p: f64, realizations: usize, seed: u64) -> Self {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let keep = (1.0 / (1.0 - p)) as f32;
        let values = (0..realizations)
            .map(|_| {
                inputs
                    .iter()
                    .map(|(_, n)| {
                        (0..*n)
                            .map(|_| if rng.random::<f64>() < p { 0.0 } else { keep })
                            .collect()
                    })
                    .collect()
            })
            .collect();
        DropoutMasks { inputs, values }
    }
}

enum Realizations {
    Split {
        trunk: Model,
        head: Model,
        features_input: String,
        masks: DropoutMasks,
    },
    Ensemble(Vec<Model>),
}

/// A classifier with fixed weight realizations W: each crop gives |W|
/// probability vectors over the candidate classes.
pub struct MonteCarloClassifier {
    realizations: Realizations,
    candidates: Vec<usize>,
    output: Output,
    preprocess: Preprocess,
}

impl MonteCarloClassifier {
    /// Loads the networks of a spec and checks them against it.
    pub fn load(config: &ClassifierConfig) -> Result<Self> {
        let lib = config.onnxruntime.as_deref();
        config.validate()?;
        let realizations = match &config.networks {
            Networks::Split {
                trunk,
                head,
                features_input,
                dropout,
                realizations,
                seed,
            } => {
                let trunk = Model::load(trunk, config.threads, lib)?;
                let head = Model::load(head, config.threads, lib)?;
                let features_input = features_input
                    .clone()
                    .unwrap_or_else(|| head.session.inputs()[0].name().to_string());
                let mut mask_inputs = Vec::new();
                let mut found = false;
                for input in head.session.inputs() {
                    if input.name() == features_input {
                        found = true;
                        continue;
                    }
                    // Masks of fully connected layers: [N, k].
                    let dims = head.dims(input.dtype());
                    let size = match dims.as_slice() {
                        [k] => usize::try_from(*k).ok().filter(|k| *k > 0),
                        _ => None,
                    }
                    .ok_or_else(|| {
                        head.error(format!(
                            "mask input {:?} must have the shape [N, k] with a fixed k, got [N, {dims:?}]",
                            input.name()
                        ))
                    })?;
                    mask_inputs.push((input.name().to_string(), size));
                }
                if !found {
                    return Err(head.error(format!("no input named {features_input:?}")));
                }
                if mask_inputs.is_empty() {
                    return Err(head.error(
                        "the head has no dropout-mask input, so every realization would be the same",
                    ));
                }
                let masks = DropoutMasks::draw(mask_inputs, *dropout, *realizations, *seed);
                Realizations::Split {
                    trunk,
                    head,
                    features_input,
                    masks,
                }
            }
            Networks::Ensemble { members } => Realizations::Ensemble(
                members
                    .iter()
                    .map(|m| Model::load(m, config.threads, lib))
                    .collect::<Result<_>>()?,
            ),
        };
        let classifier = MonteCarloClassifier {
            realizations,
            candidates: config.candidates.clone(),
            output: config.output,
            preprocess: config.preprocess.clone(),
        };
        for model in classifier.output_models() {
            if let Some(n) = model.output_size() {
                classifier.check_candidates(model, n)?;
            }
        }
        Ok(classifier)
    }

    fn output_models(&self) -> Vec<&Model> {
        match &self.realizations {
            Realizations::Split { head, .. } => vec![head],
            Realizations::Ensemble(members) => members.iter().collect(),
        }
    }

    fn check_candidates(&self, model: &Model, outputs: usize) -> Result<()> {
        match self
            .candidates
            .iter()
            .enumerate()
            .find(|(_, c)| **c >= outputs)
        {
            Some((k, c)) => Err(model.error(format!(
                "the output has {outputs} entries but candidate class {k} is output index {c}"
            ))),
            None => Ok(()),
        }
    }

    /// |W|.
    pub fn realizations(&self) -> usize {
        match &self.realizations {
            Realizations::Split { masks, .. } => masks.values.len(),
            Realizations::Ensemble(members) => members.len(),
        }
    }

    /// The number of candidate classes m.
    pub fn num_classes(&self) -> usize {
        self.candidates.len()
    }

    /// Checks that the classifier has the `m` candidate classes of `source`
    /// (a scene config, a class map).
    pub fn expect_classes(&self, m: usize, source: &str) -> Result<()> {
        if self.num_classes() == m {
            return Ok(());
        }
        Err(Error::invalid(
            "classifier candidates",
            format!(
                "the classifier has {} candidate classes, {source} {m}",
                self.num_classes()
            ),
        ))
    }

    /// The split set-up's masks (`None` for an ensemble).
    pub fn masks(&self) -> Option<&DropoutMasks> {
        match &self.realizations {
            Realizations::Split { masks, .. } => Some(masks),
            Realizations::Ensemble(_) => None,
        }
    }

    /// Replaces the split set-up's masks (e.g. to reproduce another tool's).
    pub fn set_masks(&mut self, values: Vec<Vec<Vec<f32>>>) -> Result<()> {
        let Realizations::Split { masks, .. } = &mut self.realizations else {
            return Err(Error::invalid("masks", "an ensemble has no dropout masks"));
        };
        let ok = values.len() >= 2
            && values.iter().all(|w| {
                w.len() == masks.inputs.len()
                    && w.iter().zip(&masks.inputs).all(|(v, (_, n))| v.len() == *n)
            });
        if !ok {
            return Err(Error::invalid(
                "masks",
                format!(
                    "need ≥ 2 realizations, each with masks of sizes {:?}",
                    masks.inputs
                ),
            ));
        }
        masks.values = values;
        Ok(())
    }

    /// The network input of a crop: [3, height, width], channel-major.
    pub fn input_tensor(&self, crop: &RgbImage) -> Vec<f32> {
        preprocess(&self.preprocess, crop)
    }

    /// The cloud {γ_w} of each crop: `clouds[i][w]` is a probability vector
    /// over the candidates. The split set-up runs the trunk once for all
    /// crops and the head once for all crops × |W|.
    pub fn classify(&mut self, crops: &[RgbImage]) -> Result<Vec<Vec<Vec<f64>>>> {
        use rayon::prelude::*;
        let tensors: Vec<Vec<f32>> = crops.par_iter().map(|c| self.input_tensor(c)).collect();
        let inputs = tensors.concat();
        self.classify_tensors(&inputs, crops.len())
    }

    /// [`classify`](Self::classify) on preprocessed inputs ([`input_tensor`](Self::input_tensor)), `count` of them.
    pub fn classify_tensors(&mut self, inputs: &[f32], count: usize) -> Result<Vec<Vec<Vec<f64>>>> {
        if count == 0 {
            return Ok(Vec::new());
        }
        let image_shape = vec![
            count as i64,
            3,
            i64::from(self.preprocess.height),
            i64::from(self.preprocess.width),
        ];
        let w_count = self.realizations();
        // rows[i * |W| + w]: the outputs of crop i under realization w.
        let (outputs, rows) = match &mut self.realizations {
            Realizations::Split {
                trunk,
                head,
                features_input,
                masks,
            } => {
                let trunk_input = trunk.session.inputs()[0].name().to_string();
                let (shape, features) =
                    trunk.run(vec![(trunk_input, image_shape, inputs.to_vec())])?;
                let f = features.len() / count;
                if shape.first() != Some(&(count as i64)) || f == 0 || f * count != features.len() {
                    return Err(trunk.error(format!(
                        "expected features of {count} crops, got an output of shape {shape:?}"
                    )));
                }
                let batch = count * w_count;
                let mut feature_rows = Vec::with_capacity(batch * f);
                for row in features.chunks(f) {
                    for _ in 0..w_count {
                        feature_rows.extend_from_slice(row);
                    }
                }
                let mut feature_shape = shape;
                feature_shape[0] = batch as i64;
                let mut head_inputs = vec![(features_input.clone(), feature_shape, feature_rows)];
                for (k, (name, size)) in masks.inputs.iter().enumerate() {
                    let mut data = Vec::with_capacity(batch * size);
                    for _ in 0..count {
                        for w in &masks.values {
                            data.extend_from_slice(&w[k]);
                        }
                    }
                    head_inputs.push((name.clone(), vec![batch as i64, *size as i64], data));
                }
                let (shape, out) = head.run(head_inputs)?;
                (out, shape_rows(&shape))
            }
            Realizations::Ensemble(members) => {
                let mut per_member = Vec::with_capacity(members.len());
                for member in members.iter_mut() {
                    let name = member.session.inputs()[0].name().to_string();
                    per_member.push(member.run(vec![(
                        name,
                        image_shape.clone(),
                        inputs.to_vec(),
                    )])?);
                }
                let n = per_member[0].1.len() / count;
                for (member, (_, data)) in members.iter().zip(&per_member) {
                    if n == 0 || data.len() != count * n {
                        return Err(member.error(format!(
                            "expected {count} rows of {n} outputs like the first member, got {} values",
                            data.len()
                        )));
                    }
                }
                let mut out = Vec::with_capacity(count * w_count * n);
                for i in 0..count {
                    for (_, data) in &per_member {
                        out.extend_from_slice(&data[i * n..(i + 1) * n]);
                    }
                }
                (out, count * w_count)
            }
        };
        let n = outputs.len() / rows.max(1);
        if rows != count * w_count || n == 0 {
            return Err(Error::invalid(
                "classifier output",
                format!("expected {} rows of outputs, got {rows}", count * w_count),
            ));
        }
        if let Some(model) = self.output_models().first() {
            self.check_candidates(model, n)?;
        }
        Ok(outputs
            .chunks(n * w_count)
            .map(|crop| {
                crop.chunks(n)
                    .map(|row| candidate_probabilities(row, &self.candidates, self.output))
                    .collect()
            })
            .collect())
    }

    /// The baseline the split set-up replaces: |W| full passes (trunk and
    /// head) per crop, one realization at a time. Same result as
    /// [`classify_tensors`](Self::classify_tensors); kept for the benchmark
    /// and the tests.
    pub fn classify_full_passes(&mut self, input: &[f32]) -> Result<Vec<Vec<f64>>> {
        let image_shape = vec![
            1,
            3,
            i64::from(self.preprocess.height),
            i64::from(self.preprocess.width),
        ];
        let Realizations::Split {
            trunk,
            head,
            features_input,
            masks,
        } = &mut self.realizations
        else {
            let mut cloud = self.classify_tensors(input, 1)?;
            return Ok(cloud.pop().unwrap_or_default());
        };
        let trunk_input = trunk.session.inputs()[0].name().to_string();
        let mut cloud = Vec::with_capacity(masks.values.len());
        for w in &masks.values {
            let (shape, features) = trunk.run(vec![(
                trunk_input.clone(),
                image_shape.clone(),
                input.to_vec(),
            )])?;
            let mut inputs = vec![(features_input.clone(), shape, features)];
            for ((name, size), mask) in masks.inputs.iter().zip(w) {
                inputs.push((name.clone(), vec![1, *size as i64], mask.clone()));
            }
            let (_, out) = head.run(inputs)?;
            cloud.push(candidate_probabilities(&out, &self.candidates, self.output));
        }
        Ok(cloud)
    }
}

/// Number of rows of a [rows, …] output.
fn shape_rows(shape: &[i64]) -> usize {
    shape
        .first()
        .and_then(|r| usize::try_from(*r).ok())
        .unwrap_or(0)
}

/// γ over the candidates: the model's class probabilities at the candidate
/// indices, renormalised to sum to 1 (for logits, a softmax over the
/// candidate logits, which is the same thing).
pub fn candidate_probabilities(outputs: &[f32], candidates: &[usize], kind: Output) -> Vec<f64> {
    let picked: Vec<f64> = candidates
        .iter()
        .map(|c| outputs.get(*c).map_or(f64::NAN, |v| f64::from(*v)))
        .collect();
    match kind {
        Output::Logits => {
            let max = picked.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let exp: Vec<f64> = picked.iter().map(|l| (l - max).exp()).collect();
            let sum: f64 = exp.iter().sum();
            exp.iter().map(|e| e / sum).collect()
        }
        Output::Probabilities => {
            let sum: f64 = picked.iter().sum();
            picked.iter().map(|p| p / sum).collect()
        }
    }
}

/// The crop of a detection: its box grown by `margin` of its size on each
/// side, clamped to the image. `None` for a box outside the image.
pub fn crop(image: &RgbImage, bbox: [u32; 4], margin: f64) -> Option<RgbImage> {
    let [x0, y0, x1, y1] = bbox;
    let (w, h) = (image.width(), image.height());
    if x1 <= x0 || y1 <= y0 || x0 >= w || y0 >= h {
        return None;
    }
    let mx = (f64::from(x1 - x0) * margin).round() as u32;
    let my = (f64::from(y1 - y0) * margin).round() as u32;
    let (left, top) = (x0.saturating_sub(mx), y0.saturating_sub(my));
    let (right, bottom) = (
        x1.min(w).saturating_add(mx).min(w),
        y1.min(h).saturating_add(my).min(h),
    );
    Some(image::imageops::crop_imm(image, left, top, right - left, bottom - top).to_image())
}

/// Weights of a triangle-filter (bilinear, antialiased when shrinking: the
/// filter widens by the shrink factor, as PIL's and the `image` crate's
/// Triangle do) resize of `n_in` samples to `n_out`, for the outputs
/// `first..first + count`: per output, its first tap and normalised weights.
fn triangle_weights(n_in: u32, n_out: u32, first: u32, count: u32) -> Vec<(usize, Vec<f32>)> {
    let ratio = n_in as f32 / n_out as f32;
    let widen = ratio.max(1.0);
    (first..first + count)
        .map(|o| {
            let centre = (o as f32 + 0.5) * ratio;
            let left = ((centre - widen).floor().max(0.0) as u32).min(n_in - 1);
            let right = ((centre + widen).ceil() as u32).clamp(left + 1, n_in);
            let mut w: Vec<f32> = (left..right)
                .map(|i| (1.0 - ((i as f32 - (centre - 0.5)) / widen).abs()).max(0.0))
                .collect();
            let sum: f32 = w.iter().sum();
            if sum > 0.0 {
                w.iter_mut().for_each(|v| *v /= sum);
            }
            (left as usize, w)
        })
        .collect()
}

/// The network input of a crop: resized with a triangle filter, then
/// (scale·v − mean) / std per channel, channel-major [3, height, width].
/// Separable, straight into the f32 planes (the `image` crate's generic
/// resize took 0.9 ms per crop, 6× the classification itself).
pub fn preprocess(p: &Preprocess, crop: &RgbImage) -> Vec<f32> {
    let (w, h) = (crop.width().max(1), crop.height().max(1));
    // The resized size and the window of it that becomes the input.
    let (rw, rh) = match p.resize {
        Resize::Stretch => (p.width, p.height),
        // As torchvision's Resize(int): the shorter side becomes `target`,
        // the longer one int(target · long / short).
        Resize::ShorterSide => {
            let target = p.resize_shorter_to.unwrap_or(p.width.max(p.height));
            let long = |a: u32, b: u32| (u64::from(target) * u64::from(a) / u64::from(b)) as u32;
            let (rw, rh) = if w <= h {
                (target, long(h, w))
            } else {
                (long(w, h), target)
            };
            (rw.max(p.width), rh.max(p.height))
        }
    };
    // CenterCrop's offsets: int(round((size − crop) / 2)), Python's round
    // halving to even.
    let offset = |size: u32, crop: u32| (f64::from(size - crop) / 2.0).round_ties_even() as u32;
    let (plane, width) = ((p.width * p.height) as usize, p.width as usize);
    let mut out = vec![0.0f32; 3 * plane];
    if crop.width() == 0 || crop.height() == 0 {
        return out;
    }
    let xs = triangle_weights(w, rw, offset(rw, p.width), p.width);
    let ys = triangle_weights(h, rh, offset(rh, p.height), p.height);
    // Horizontal pass over every source row: [h][width][3].
    let src = crop.as_raw();
    let mut rows = vec![0.0f32; h as usize * width * 3];
    for y in 0..h as usize {
        let line = &src[y * w as usize * 3..(y + 1) * w as usize * 3];
        for (x, (left, weights)) in xs.iter().enumerate() {
            let mut acc = [0.0f32; 3];
            for (k, wt) in weights.iter().enumerate() {
                let px = &line[(left + k) * 3..(left + k) * 3 + 3];
                for c in 0..3 {
                    acc[c] += wt * f32::from(px[c]);
                }
            }
            rows[(y * width + x) * 3..(y * width + x) * 3 + 3].copy_from_slice(&acc);
        }
    }
    // Vertical pass and normalisation.
    let factor: [f32; 3] = std::array::from_fn(|c| p.scale / p.std[c]);
    let offset: [f32; 3] = std::array::from_fn(|c| p.mean[c] / p.std[c]);
    for (y, (top, weights)) in ys.iter().enumerate() {
        for x in 0..width {
            let mut acc = [0.0f32; 3];
            for (k, wt) in weights.iter().enumerate() {
                let i = ((top + k) * width + x) * 3;
                for c in 0..3 {
                    acc[c] += wt * rows[i + c];
                }
            }
            for c in 0..3 {
                out[c * plane + y * width + x] = acc[c] * factor[c] - offset[c];
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plain() -> Preprocess {
        Preprocess {
            width: 2,
            height: 2,
            resize: Resize::Stretch,
            resize_shorter_to: None,
            margin: 0.0,
            scale: 1.0 / 255.0,
            mean: [0.5, 0.25, 0.0],
            std: [0.5, 0.25, 2.0],
        }
    }

    #[test]
    fn preprocessing_normalises_channel_major() {
        let img = RgbImage::from_fn(2, 2, |x, y| {
            image::Rgb([(x * 255) as u8, (y * 255) as u8, 51])
        });
        let t = preprocess(&plain(), &img);
        // R plane: x = 0 → (0 − 0.5)/0.5 = −1, x = 1 → 1; row-major (y, x).
        assert_eq!(&t[0..4], &[-1.0, 1.0, -1.0, 1.0]);
        // G plane: y = 0 → −1, y = 1 → (1 − 0.25)/0.25 = 3.
        assert_eq!(&t[4..8], &[-1.0, -1.0, 3.0, 3.0]);
        // B: 51/255 = 0.2, /2 = 0.1.
        assert!(t[8..].iter().all(|v| (v - 0.1).abs() < 1e-6));
    }

    /// Against the `image` crate's Triangle resize (which rounds to u8:
    /// within half a grey level), shrinking, growing and mixed.
    #[test]
    fn resize_matches_the_image_crates_triangle_filter() {
        let mut p = plain();
        (p.mean, p.std, p.scale) = ([0.0; 3], [1.0; 3], 1.0);
        let img = RgbImage::from_fn(97, 41, |x, y| {
            image::Rgb([
                (x * 7 + y * 3) as u8,
                ((x * x + y) % 251) as u8,
                ((x as f32 * 0.3).sin() * 120.0 + 128.0) as u8,
            ])
        });
        for (w, h) in [(32, 32), (64, 20), (200, 90), (97, 41), (10, 100)] {
            (p.width, p.height) = (w, h);
            let ours = preprocess(&p, &img);
            let theirs = image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle);
            let plane = (w * h) as usize;
            let worst = theirs
                .pixels()
                .enumerate()
                .flat_map(|(i, px)| (0..3).map(move |c| (c, i, px[c])))
                .map(|(c, i, v)| (ours[c * plane + i] - f32::from(v)).abs())
                .fold(0.0f32, f32::max);
            assert!(worst <= 0.51, "{w}×{h}: off by {worst}");
        }
    }

    #[test]
    fn shorter_side_takes_the_centre() {
        let mut p = plain();
        p.resize = Resize::ShorterSide;
        p.resize_shorter_to = Some(2);
        p.mean = [0.0; 3];
        p.std = [1.0; 3];
        p.scale = 1.0;
        // A 6×2 image whose columns 2, 3 are white: resized to 6×2 (no
        // change), its centre 2×2 is the white part.
        let img = RgbImage::from_fn(6, 2, |x, _| {
            if (2..4).contains(&x) {
                image::Rgb([255; 3])
            } else {
                image::Rgb([0; 3])
            }
        });
        let t = preprocess(&p, &img);
        assert!(t.iter().all(|v| *v == 255.0), "{t:?}");
    }

    #[test]
    fn candidates_renormalise_logits_and_probabilities() {
        let logits = [0.3f32, 2.0, -1.0, 0.7];
        let g = candidate_probabilities(&logits, &[3, 1], Output::Logits);
        // Softmax over all outputs, restricted and renormalised.
        let e: Vec<f64> = logits.iter().map(|l| f64::from(*l).exp()).collect();
        let want = [e[3] / (e[3] + e[1]), e[1] / (e[3] + e[1])];
        assert!((g[0] - want[0]).abs() < 1e-12 && (g[1] - want[1]).abs() < 1e-12);
        let p = candidate_probabilities(&[0.1, 0.2, 0.3, 0.4], &[0, 2], Output::Probabilities);
        assert!((p[0] - 0.25).abs() < 1e-7 && (p[1] - 0.75).abs() < 1e-7);
    }

    #[test]
    fn crop_grows_by_the_margin_and_clamps() -> std::result::Result<(), String> {
        let img = RgbImage::new(100, 50);
        let c = crop(&img, [10, 10, 30, 20], 0.5).ok_or("no crop")?;
        assert_eq!((c.width(), c.height()), (40, 20));
        let c = crop(&img, [0, 40, 100, 50], 0.5).ok_or("no crop")?;
        assert_eq!((c.width(), c.height()), (100, 15));
        assert!(crop(&img, [120, 0, 130, 10], 0.1).is_none());
        assert!(crop(&img, [10, 10, 10, 20], 0.1).is_none());
        Ok(())
    }

    #[test]
    fn masks_are_seeded_inverted_dropout() {
        let a = DropoutMasks::draw(vec![("m".into(), 2000)], 0.5, 3, 7);
        let b = DropoutMasks::draw(vec![("m".into(), 2000)], 0.5, 3, 7);
        assert_eq!(a, b);
        let zeros = a.values[0][0].iter().filter(|v| **v == 0.0).count();
        assert!((900..1100).contains(&zeros), "{zeros}");
        assert!(a.values[0][0].iter().all(|v| *v == 0.0 || *v == 2.0));
        assert_ne!(a.values[0], a.values[1]);
    }
}
