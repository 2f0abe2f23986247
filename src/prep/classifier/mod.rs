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
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
mod config;
mod crops;

pub use config::{ClassifierChoice, ClassifierConfig, Networks, Output, Preprocess, Resize};
pub use crops::{crop, preprocess};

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
        crate::fs::note_read(path);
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

// One per classifier, never in a hot collection: the size gap does not matter.
#[allow(clippy::large_enum_variant)]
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
