//! The posterior-log interchange format (`*.posterior.jsonl`, DESIGN.md):
//! one line per step and method.

use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::Path;

/// The robot's marginal at a step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotPosterior {
    pub mean: [f64; 3],
    pub cov: Vec<Vec<f64>>,
}

/// One object's classification posterior at a step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectPosterior {
    pub id: u32,
    pub expected_lambda: Vec<f64>,
    /// H(λ) (Lemma 6.4.1) for JLP and MH; H(E(λ)) for WEU.
    pub entropy: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub msde: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_llambda: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cov_llambda: Option<Vec<Vec<f64>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lambda_samples: Option<Vec<Vec<f64>>>,
}

/// One line: a method's posterior after a step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PosteriorStep {
    pub step: usize,
    pub method: String,
    pub step_seconds: f64,
    pub robot: RobotPosterior,
    /// Objects seen so far.
    pub objects: Vec<ObjectPosterior>,
    /// JLP's approximation monitor (see [`crate::jlp::covariance_gap`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jlp_gap: Option<f64>,
}

/// Writes the lines to `path` atomically (temporary file, then rename).
pub fn write(path: &Path, lines: &[PosteriorStep]) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let tmp = dir.join(format!(
        ".{}.tmp",
        path.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    ));
    let result = (|| -> Result<()> {
        let file = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        let mut w = std::io::BufWriter::new(file);
        for line in lines {
            serde_json::to_writer(&mut w, line)
                .map_err(|e| Error::invalid("posterior", e.to_string()))?;
            w.write_all(b"\n").map_err(|e| Error::io(&tmp, e))?;
        }
        w.flush().map_err(|e| Error::io(&tmp, e))?;
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
