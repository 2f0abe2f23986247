//! A learned classifier uncertainty model on disk (`models/NAME/`) and in
//! use: `manifest.json` says what the networks are, `weights.bpk` holds
//! them (burn's burnpack format).
//!
//! Planning queries the model millions of times, so [`LearnedModel`]
//! answers from a (ψ, θ) grid of the networks' outputs — h_c and the
//! Cholesky factor L_c, interpolated bilinearly (periodic in ψ), so Σ_c =
//! L_c L_cᵀ stays positive definite between nodes. The networks themselves
//! stay available ([`LearnedModel::likelihood_exact`]) and the grid is
//! checked against them in the tests.

use super::architecture::{tril_index, Architecture, INPUT_ENCODING};
use super::burnpack;
use super::dense::{DenseNetworks, WeightsError};
use super::training_config::{TrainingConfig, TrainingMetrics};
use crate::math::geometry::Viewpoint;
use crate::models::{ClassifierModelSpec, ClassifierUncertaintyModel, LogitLikelihood};
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// The `format` field of a manifest.
pub const MANIFEST_FORMAT: &str = "eusbsp-classifier-model";
/// The manifest version this build reads and writes.
pub const MANIFEST_VERSION: u32 = 1;
/// How the Σ networks' output is read.
pub const COV_OUTPUT: &str = "cholesky-lower-rowmajor-exp-diagonal";
/// The manifest's file name in a model folder.
pub const MANIFEST: &str = "manifest.json";
/// The weights file a training writes (the manifest names it).
pub const WEIGHTS: &str = "weights.bpk";

/// Where the training data came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataProvenance {
    pub path: String,
    /// `fnv1a64:<hex>` of the file's bytes.
    pub hash: String,
    /// Range of θ over the rows; outside it the model is clamped to the edge.
    pub theta_range: [f64; 2],
}

/// `models/NAME/manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    /// Candidate classes in logit order (reference class last).
    pub classes: Vec<String>,
    pub input_encoding: String,
    pub cov_output: String,
    pub architecture: Architecture,
    pub kappa: f64,
    pub weights: String,
    /// `fnv1a64:<hex>` of the weights file, checked on load (a flipped byte
    /// changes it). Required to load: a model saved before it existed is
    /// refused (train it again); `None` only while `save` computes it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights_hash: Option<String>,
    pub training: TrainingConfig,
    pub metrics: TrainingMetrics,
    pub data: DataProvenance,
}

/// FNV-1a (64 bit) of a file, to tie a model to its training data.
pub fn data_hash(bytes: &[u8]) -> String {
    let h = bytes.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3)
    });
    format!("fnv1a64:{h:016x}")
}

/// Whether `dir` may receive a model: absent, or a model folder — one whose
/// manifest reads as an eusbsp model's — whose manifest and weights a new
/// model replaces (its other files are kept). Anything else there — a file,
/// a folder of other things, a `manifest.json` of something else — is
/// refused, never deleted.
pub fn check_replaceable(dir: &Path) -> Result<()> {
    match std::fs::symlink_metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(Error::io(dir, e)),
        Ok(meta) if meta.is_dir() && dir.join(MANIFEST).is_file() => match read_manifest(dir) {
            Ok(_) => Ok(()),
            Err(e) => Err(Error::File {
                path: dir.to_path_buf(),
                message: format!(
                    "holds a {MANIFEST} that is not a model's ({e}): it would be replaced; \
                     choose another output folder or move it away"
                ),
            }),
        },
        Ok(_) => Err(Error::File {
            path: dir.to_path_buf(),
            message: format!(
                "exists and is not a model folder (no {MANIFEST}): it would be replaced; \
                 choose another output folder or move it away"
            ),
        }),
    }
}

/// Reads and checks a model folder's manifest.
pub fn read_manifest(dir: &Path) -> Result<Manifest> {
    let path = dir.join(MANIFEST);
    let text = std::fs::read_to_string(&path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => Error::File {
            path: path.clone(),
            message: format!(
                "no manifest: {} is not a model folder (train one with `eusbsp train`)",
                dir.display()
            ),
        },
        _ => Error::io(&path, e),
    })?;
    crate::fs::note_read(&path);
    // A BOM is dropped, as by every reader (crate::fs::read_text).
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let file_error = |message: String| Error::File {
        path: path.clone(),
        message,
    };
    // serde_json quotes a bad key as it is: keep the message on one line.
    let manifest: Manifest =
        serde_json::from_str(text).map_err(|e| file_error(e.to_string().replace('\n', "\\n")))?;
    if manifest.format != MANIFEST_FORMAT || manifest.version != MANIFEST_VERSION {
        return Err(file_error(format!(
            "format {:?} version {}, expected {MANIFEST_FORMAT:?} version {MANIFEST_VERSION}",
            manifest.format, manifest.version
        )));
    }
    if manifest.input_encoding != INPUT_ENCODING {
        return Err(file_error(format!(
            "input_encoding {:?}: this build encodes viewpoints as {INPUT_ENCODING:?}",
            manifest.input_encoding
        )));
    }
    if manifest.cov_output != COV_OUTPUT {
        return Err(file_error(format!(
            "cov_output {:?}: this build reads {COV_OUTPUT:?}",
            manifest.cov_output
        )));
    }
    if manifest.classes.len() != manifest.architecture.classes || manifest.classes.len() < 2 {
        return Err(file_error(format!(
            "{} class names but architecture.classes = {} (need the same number, ≥ 2)",
            manifest.classes.len(),
            manifest.architecture.classes
        )));
    }
    let [lo, hi] = manifest.data.theta_range;
    if !(lo.is_finite() && hi.is_finite() && lo <= hi && lo >= -PI && hi <= PI) {
        return Err(file_error(format!(
            "data.theta_range [{lo}, {hi}] is not a range of elevations within [−π, π]"
        )));
    }
    if manifest.classes.len() > crate::models::MAX_CLASSES {
        return Err(file_error(format!(
            "{} classes, more than {}",
            manifest.classes.len(),
            crate::models::MAX_CLASSES
        )));
    }
    Architecture::check_hidden(&manifest.architecture.hidden, "architecture.hidden")
        .map_err(|e| file_error(e.to_string()))?;
    // The weights lie in the folder: a bare file name, no path that leaves it.
    let mut parts = Path::new(&manifest.weights).components();
    if !matches!(
        (parts.next(), parts.next()),
        (Some(std::path::Component::Normal(_)), None)
    ) {
        return Err(file_error(format!(
            "weights {:?}: expected the name of a file in the model folder",
            manifest.weights
        )));
    }
    Ok(manifest)
}

/// Grid spacing in ψ and θ (1°): interpolation error ~Δ²/8·|f''|, 1e-4 for
/// the curvatures of the thesis' models.
const GRID_STEP: f64 = PI / 180.0;

/// h_c and L_c at the nodes of a (ψ, θ) grid, for every class.
#[derive(Debug, Clone, PartialEq)]
struct LikelihoodGrid {
    psi_nodes: usize,
    theta_nodes: usize,
    theta_lo: f64,
    theta_step: f64,
    /// d + d(d+1)/2 values per node.
    stride: usize,
    /// values[c][(j·psi_nodes + i)·stride + k].
    values: Vec<Vec<f64>>,
}

impl LikelihoodGrid {
    fn new(nets: &DenseNetworks, theta_range: [f64; 2]) -> Self {
        let arch = nets.architecture();
        let d = arch.logit_dim();
        let stride = d + arch.cholesky_len();
        let psi_nodes = (2.0 * PI / GRID_STEP).round() as usize;
        let span = theta_range[1] - theta_range[0];
        let theta_nodes = ((span / GRID_STEP).ceil() as usize + 1).max(1);
        let theta_step = if theta_nodes > 1 {
            span / (theta_nodes - 1) as f64
        } else {
            0.0
        };
        let values = (0..arch.classes)
            .map(|c| {
                let mut v = Vec::with_capacity(psi_nodes * theta_nodes * stride);
                for j in 0..theta_nodes {
                    for i in 0..psi_nodes {
                        let vp = Viewpoint {
                            psi: -PI + 2.0 * PI * i as f64 / psi_nodes as f64,
                            theta: theta_range[0] + theta_step * j as f64,
                        };
                        let out = nets.output(c, &vp);
                        v.extend(out.mean);
                        v.extend(out.cholesky);
                    }
                }
                v
            })
            .collect();
        Self {
            psi_nodes,
            theta_nodes,
            theta_lo: theta_range[0],
            theta_step,
            stride,
            values,
        }
    }

    /// Bilinear interpolation of the node values at a viewpoint, into `out`.
    fn interpolate(&self, class: usize, viewpoint: &Viewpoint, out: &mut [f64]) {
        let n = self.psi_nodes;
        let u = (viewpoint.psi + PI).rem_euclid(2.0 * PI) / (2.0 * PI) * n as f64;
        let i0 = (u.floor() as usize).min(n - 1);
        let a = u - i0 as f64;
        let i1 = (i0 + 1) % n;
        let (j0, b) = if self.theta_nodes > 1 {
            let v = ((viewpoint.theta - self.theta_lo) / self.theta_step)
                .clamp(0.0, (self.theta_nodes - 1) as f64);
            let j0 = (v.floor() as usize).min(self.theta_nodes - 2);
            (j0, v - j0 as f64)
        } else {
            (0, 0.0)
        };
        let j1 = if self.theta_nodes > 1 { j0 + 1 } else { 0 };
        let values = &self.values[class];
        let node = |i: usize, j: usize| &values[(j * n + i) * self.stride..][..self.stride];
        let (v00, v10, v01, v11) = (node(i0, j0), node(i1, j0), node(i0, j1), node(i1, j1));
        for k in 0..self.stride {
            out[k] = (1.0 - b) * ((1.0 - a) * v00[k] + a * v10[k])
                + b * ((1.0 - a) * v01[k] + a * v11[k]);
        }
    }
}

/// A classifier uncertainty model loaded from a model folder.
#[derive(Debug, Clone)]
pub struct LearnedModel {
    dir: PathBuf,
    manifest: Manifest,
    networks: DenseNetworks,
    grid: LikelihoodGrid,
}

impl LearnedModel {
    /// Loads `dir/manifest.json` and `dir/weights.bpk`; a missing or
    /// inconsistent manifest, or weights of another shape, is an error
    /// naming the file.
    pub fn load(dir: &Path) -> Result<Self> {
        let manifest = read_manifest(dir)?;
        let weights = dir.join(&manifest.weights);
        if !weights.is_file() {
            return Err(Error::File {
                path: dir.join(MANIFEST),
                message: format!(
                    "weights {:?}: no such file in {}",
                    manifest.weights,
                    dir.display()
                ),
            });
        }
        let bytes = std::fs::read(&weights).map_err(|e| Error::io(&weights, e))?;
        crate::fs::note_read(&weights);
        // Without the hash a flipped byte of the weights would load silently.
        let Some(want) = &manifest.weights_hash else {
            return Err(Error::File {
                path: dir.join(MANIFEST),
                message: "no weights_hash: the weights cannot be checked; train the model \
                          again with this build (it writes the hash)"
                    .into(),
            });
        };
        {
            let got = data_hash(&bytes);
            if got != *want {
                return Err(Error::File {
                    path: weights.clone(),
                    message: format!(
                        "its hash is {got}, {MANIFEST} says {want}: the file is corrupt or \
                         was replaced; restore it or train the model again"
                    ),
                });
            }
        }
        let tensors = burnpack::parse(&bytes).map_err(|message| Error::File {
            path: weights.clone(),
            message,
        })?;
        let networks =
            DenseNetworks::from_weights(&manifest.architecture, tensors).map_err(|e| match e {
                WeightsError::Architecture(why) => Error::File {
                    path: weights.clone(),
                    message: format!(
                        "cannot load weights for the architecture of {MANIFEST} \
                         ({} classes, hidden {:?}): {why}",
                        manifest.architecture.classes, manifest.architecture.hidden
                    ),
                },
                WeightsError::Value(e) => e.in_file(&weights),
            })?;
        let grid = LikelihoodGrid::new(&networks, manifest.data.theta_range);
        Ok(Self {
            dir: dir.to_path_buf(),
            manifest,
            networks,
            grid,
        })
    }

    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The networks themselves, in f64 (slower than [`likelihood`](ClassifierUncertaintyModel::likelihood)).
    pub fn likelihood_exact(&self, class: usize, viewpoint: &Viewpoint) -> Result<LogitLikelihood> {
        self.check_class(class)?;
        let (mean, cov) = self.networks.likelihood(class, &self.clamped(viewpoint));
        Ok(LogitLikelihood { mean, cov })
    }

    /// θ clamped to the training range, as the grid does.
    fn clamped(&self, viewpoint: &Viewpoint) -> Viewpoint {
        let [lo, hi] = self.manifest.data.theta_range;
        Viewpoint {
            psi: viewpoint.psi,
            theta: viewpoint.theta.clamp(lo, hi),
        }
    }

    fn check_class(&self, class: usize) -> Result<()> {
        let m = self.manifest.classes.len();
        if class >= m {
            return Err(Error::invalid(
                "class",
                format!("class index {class} out of range for a model with {m} classes"),
            ));
        }
        Ok(())
    }
}

impl ClassifierUncertaintyModel for LearnedModel {
    fn spec(&self) -> ClassifierModelSpec {
        ClassifierModelSpec::File {
            path: self.dir.clone(),
        }
    }

    fn num_classes(&self) -> usize {
        self.manifest.classes.len()
    }

    fn class_names(&self) -> Option<&[String]> {
        Some(&self.manifest.classes)
    }

    fn likelihood(&self, class: usize, viewpoint: &Viewpoint) -> Result<LogitLikelihood> {
        self.check_class(class)?;
        let d = self.manifest.architecture.logit_dim();
        let mut buf = [0.0; 64];
        let mut heap;
        let out: &mut [f64] = if self.grid.stride <= buf.len() {
            &mut buf[..self.grid.stride]
        } else {
            heap = vec![0.0; self.grid.stride];
            &mut heap
        };
        self.grid.interpolate(class, viewpoint, out);
        let (mean, cholesky) = out.split_at(d);
        Ok(LogitLikelihood {
            mean: DVector::from_column_slice(mean),
            cov: covariance_packed(cholesky, d),
        })
    }
}

/// Σ = LLᵀ straight from the packed factor, Σ_ab = Σ_{k ≤ min(a,b)} L_ak L_bk
/// (the hot path of planning: no intermediate matrix).
fn covariance_packed(cholesky: &[f64], d: usize) -> DMatrix<f64> {
    let mut sigma = DMatrix::zeros(d, d);
    for a in 0..d {
        for b in 0..=a {
            let v: f64 = (0..=b)
                .map(|k| cholesky[tril_index(a, k)] * cholesky[tril_index(b, k)])
                .sum();
            sigma[(a, b)] = v;
            sigma[(b, a)] = v;
        }
    }
    sigma
}
