//! The measurement log (`*.measurements.jsonl`): the replayable record of one
//! run — a header line (classes, classifier model, noise, priors, optional
//! ground truth) followed by one line per time step k = 1, 2, … with the
//! odometry and the observations (geometric measurement and γ cloud) of that
//! step. See "Interchange formats" in `DESIGN.md`.
//!
//! Every log is validated both when read and before it is written, so a file
//! this module accepts or produces is always usable by the inference code.

use crate::classifier_model::ClassifierModelSpec;
use crate::simplex::validate_probability_vector;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::fmt;
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;

/// Value of the header's `format` field.
pub const FORMAT: &str = "eusbsp-measurements";
/// Format version this module reads and writes.
pub const VERSION: u32 = 1;

/// Relative tolerance for the symmetry of the prior l-λ covariance.
const SYMMETRY_TOLERANCE: f64 = 1e-9;

/// Line 1 of a measurement log: what every step line refers to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasurementHeader {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`VERSION`].
    pub version: u32,
    /// Names of the m candidate classes, in class-index order.
    pub classes: Vec<String>,
    /// The classifier uncertainty model the clouds are interpreted with.
    pub classifier_model: ClassifierModelSpec,
    /// Measurement noise of odometry and geometric measurements.
    pub noise: Noise,
    /// Prior belief over robot pose, object poses and l-λ.
    pub prior: Prior,
    /// True object poses and classes, when known (simulation, labelled data).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_truth: Option<GroundTruth>,
}

/// Standard deviations (σx, σy, σyaw) of the Gaussian measurement noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Noise {
    /// Odometry noise, in the previous robot frame.
    pub motion_sigmas: [f64; 3],
    /// Noise of the geometric measurement z^g (object pose in the robot frame).
    pub geometric_sigmas: [f64; 3],
}

/// Prior belief at time 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Prior {
    /// Prior over the initial robot pose.
    pub robot: PosePrior,
    /// Prior over each object's pose; lists every object id the log may use.
    pub objects: Vec<ObjectPrior>,
    /// Gaussian prior over l-λ (logit of the class vector), shared by all objects.
    pub llambda: LlambdaPrior,
}

/// Gaussian prior over an SE(2) pose with independent components.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PosePrior {
    /// Mean (x, y, yaw).
    pub mean: [f64; 3],
    /// Standard deviations (σx, σy, σyaw).
    pub sigmas: [f64; 3],
}

/// Pose prior of one object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectPrior {
    /// Object id, unique within the log.
    pub id: u32,
    /// Mean pose (x, y, yaw).
    pub mean: [f64; 3],
    /// Standard deviations (σx, σy, σyaw).
    pub sigmas: [f64; 3],
}

/// Gaussian prior N(mean, cov) over l-λ ∈ R^{m-1}.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LlambdaPrior {
    /// Mean, length m − 1.
    pub mean: Vec<f64>,
    /// Covariance, (m − 1) × (m − 1), symmetric positive definite.
    pub cov: Vec<Vec<f64>>,
}

/// Ground truth of the objects (a subset of the prior's objects).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    /// True pose and class per object.
    pub objects: Vec<GroundTruthObject>,
}

/// True pose and class of one object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthObject {
    /// Object id, one of the prior's.
    pub id: u32,
    /// True pose (x, y, yaw).
    pub pose: [f64; 3],
    /// True class index, < m.
    pub class: usize,
}

/// One time step k (lines 2, 3, … of the file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// Step number k; the steps of a log are 1, 2, 3, … in order.
    pub step: usize,
    /// Noisy motion (dx, dy, dyaw) measured in the previous robot frame.
    pub odometry: [f64; 3],
    /// True robot pose after the motion, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gt_robot: Option<[f64; 3]>,
    /// Objects observed at this step.
    pub observations: Vec<Observation>,
}

/// One observation of one object at one step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Id of the observed object.
    pub object: u32,
    /// Noisy geometric measurement z^g: the object pose in the robot frame.
    pub relative_pose: [f64; 3],
    /// The classifier's cloud: one probability vector (length m) per weight
    /// realization w, in the same w order (and so of the same size |W|) at
    /// every step.
    pub gamma: Vec<Vec<f64>>,
}

/// A whole measurement log in memory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasurementLog {
    /// Line 1.
    pub header: MeasurementHeader,
    /// Lines 2, 3, …: steps 1, 2, ….
    pub steps: Vec<Step>,
}

/// Minimal view of the header, read before the full header so that a file of
/// another format or version gets a message about that, not about fields.
#[derive(Deserialize)]
struct HeaderProbe {
    format: Option<String>,
    version: Option<u64>,
}

impl MeasurementHeader {
    /// The ground-truth class of every object, when the log has it.
    pub fn true_classes(&self) -> std::collections::BTreeMap<u32, usize> {
        self.ground_truth
            .iter()
            .flat_map(|g| g.objects.iter().map(|o| (o.id, o.class)))
            .collect()
    }

    /// Checks format, version, classes, noise, priors and ground truth.
    pub fn validate(&self) -> Result<()> {
        if self.format != FORMAT {
            return Err(Error::invalid(
                "format",
                format!("found {:?}, expected {FORMAT:?}", self.format),
            ));
        }
        if self.version != VERSION {
            return Err(unsupported_version(u64::from(self.version)));
        }
        let m = self.classes.len();
        if m < 2 {
            return Err(Error::invalid(
                "classes",
                format!("found {m} class(es), expected at least 2"),
            ));
        }
        let mut names = HashSet::new();
        if let Some(dup) = self.classes.iter().find(|c| !names.insert(c.as_str())) {
            return Err(Error::invalid(
                "classes",
                format!("duplicate class name {dup:?}"),
            ));
        }
        // Learned models (kind "file") are checked where they are loaded.
        if let ClassifierModelSpec::Analytic { .. } = self.classifier_model {
            self.classifier_model.build_for(m, "classifier_model")?;
        }
        check_sigmas(&self.noise.motion_sigmas, "noise.motion_sigmas")?;
        check_sigmas(&self.noise.geometric_sigmas, "noise.geometric_sigmas")?;
        let prior = &self.prior;
        check_finite(&prior.robot.mean, "prior.robot.mean")?;
        check_sigmas(&prior.robot.sigmas, "prior.robot.sigmas")?;
        let mut ids = HashSet::new();
        for (i, o) in prior.objects.iter().enumerate() {
            if !ids.insert(o.id) {
                return Err(Error::invalid(
                    format!("prior.objects[{i}].id"),
                    format!("duplicate object id {}", o.id),
                ));
            }
            check_finite(
                &o.mean,
                &format!("prior.objects[{i}] (object {}).mean", o.id),
            )?;
            check_sigmas(
                &o.sigmas,
                &format!("prior.objects[{i}] (object {}).sigmas", o.id),
            )?;
        }
        check_llambda_prior(
            &prior.llambda,
            m - 1,
            "prior.llambda.mean",
            "prior.llambda.cov",
        )?;
        if let Some(gt) = &self.ground_truth {
            let mut seen = HashSet::new();
            for (i, o) in gt.objects.iter().enumerate() {
                let field = format!("ground_truth.objects[{i}]");
                if !ids.contains(&o.id) {
                    return Err(Error::invalid(
                        format!("{field}.id"),
                        format!("unknown object id {}, expected one of prior.objects", o.id),
                    ));
                }
                if !seen.insert(o.id) {
                    return Err(Error::invalid(
                        format!("{field}.id"),
                        format!("duplicate object id {}", o.id),
                    ));
                }
                check_finite(&o.pose, &format!("{field}.pose"))?;
                if o.class >= m {
                    return Err(Error::invalid(
                        format!("{field}.class"),
                        format!(
                            "class {} out of range, expected < {m} (the number of classes)",
                            o.class
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Checks step lines one at a time against a (valid) header, carrying what
/// must stay the same across steps: the next step number and the cloud size.
struct StepChecker {
    m: usize,
    ids: HashSet<u32>,
    next_step: usize,
    /// |W| and where it was first seen (step, object).
    cloud: Option<(usize, usize, u32)>,
}

impl StepChecker {
    fn new(header: &MeasurementHeader) -> Self {
        StepChecker {
            m: header.classes.len(),
            ids: header.prior.objects.iter().map(|o| o.id).collect(),
            next_step: 1,
            cloud: None,
        }
    }

    fn check(&mut self, step: &Step) -> Result<()> {
        let k = step.step;
        if k != self.next_step {
            return Err(Error::invalid(
                "step",
                format!(
                    "found step number {k}, expected {} (steps are 1, 2, 3, … in order)",
                    self.next_step
                ),
            ));
        }
        self.next_step += 1;
        check_finite(&step.odometry, &format!("step {k}: odometry"))?;
        if let Some(gt) = &step.gt_robot {
            check_finite(gt, &format!("step {k}: gt_robot"))?;
        }
        let mut observed = HashSet::new();
        for (i, obs) in step.observations.iter().enumerate() {
            let id = obs.object;
            let at = format!("step {k}: observations[{i}] (object {id})");
            if !self.ids.contains(&id) {
                return Err(Error::invalid(
                    format!("{at}.object"),
                    format!("unknown object id {id}, expected one of prior.objects"),
                ));
            }
            // One detection per object and step: each is one l-λ update.
            if !observed.insert(id) {
                return Err(Error::invalid(
                    format!("{at}.object"),
                    "the object is observed twice in this step; merge its detections",
                ));
            }
            check_finite(&obs.relative_pose, &format!("{at}.relative_pose"))?;
            let size = obs.gamma.len();
            if size < 2 {
                return Err(Error::invalid(
                    format!("{at}.gamma"),
                    format!(
                        "cloud of {size} vector(s), expected at least 2 \
                         (the cloud's covariance needs |W| ≥ 2)"
                    ),
                ));
            }
            match self.cloud {
                None => self.cloud = Some((size, k, id)),
                Some((w, k0, id0)) if w != size => {
                    return Err(Error::invalid(
                        format!("{at}.gamma"),
                        format!(
                            "cloud size {size}, expected {w} (the size of the first cloud, \
                             step {k0} object {id0}; the w order is the same at every step)"
                        ),
                    ))
                }
                Some(_) => {}
            }
            for (j, p) in obs.gamma.iter().enumerate() {
                let field = format!("{at}.gamma[{j}]");
                if p.len() != self.m {
                    return Err(Error::invalid(
                        field,
                        format!(
                            "{} class probabilities, expected {} (the number of classes)",
                            p.len(),
                            self.m
                        ),
                    ));
                }
                validate_probability_vector(p, &field)?;
            }
        }
        Ok(())
    }
}

impl MeasurementLog {
    /// Checks the header and every step; errors name the step and field.
    pub fn validate(&self) -> Result<()> {
        self.header.validate()?;
        let mut checker = StepChecker::new(&self.header);
        self.steps.iter().try_for_each(|s| checker.check(s))
    }

    /// Validates the log, then writes it to `path` atomically: into a
    /// temporary file in the same folder, renamed over `path` once complete,
    /// so readers never see a half-written log. Creates missing parent folders.
    pub fn write(&self, path: &Path) -> Result<()> {
        self.validate()?;
        crate::atomic_file::write_atomic(path, |w| self.write_lines(w))
    }

    /// Validates the log and writes it as JSON Lines to `w` (deterministic:
    /// the same log always gives the same bytes). I/O errors name the path
    /// `<writer>`.
    pub fn to_writer<W: Write>(&self, mut w: W) -> Result<()> {
        self.validate()?;
        self.write_lines(&mut w)
            .and_then(|()| w.flush())
            .map_err(|e| Error::io("<writer>", e))
    }

    fn write_lines<W: Write>(&self, w: &mut W) -> std::io::Result<()> {
        serde_json::to_writer(&mut *w, &self.header)?;
        w.write_all(b"\n")?;
        for step in &self.steps {
            serde_json::to_writer(&mut *w, step)?;
            w.write_all(b"\n")?;
        }
        Ok(())
    }

    /// Reads and validates a log, line by line. Every problem is reported as
    /// [`Error::Line`] with the 1-based line number; blank lines are allowed
    /// only at the end of the file.
    pub fn read(path: &Path) -> Result<MeasurementLog> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        read_lines(BufReader::new(file), path)
    }

    /// Counts and names for a quick look at a log (`eusbsp inspect`).
    pub fn summary(&self) -> MeasurementSummary {
        let mut counts: BTreeMap<u32, usize> = BTreeMap::new();
        for obs in self.steps.iter().flat_map(|s| &s.observations) {
            *counts.entry(obs.object).or_default() += 1;
        }
        let truth = |id: u32| {
            self.header
                .ground_truth
                .as_ref()
                .and_then(|gt| gt.objects.iter().find(|o| o.id == id))
                .map(|o| o.class)
        };
        MeasurementSummary {
            classes: self.header.classes.clone(),
            classifier_model: self.header.classifier_model.clone(),
            steps: self.steps.len(),
            objects: self
                .header
                .prior
                .objects
                .iter()
                .map(|o| ObjectSummary {
                    id: o.id,
                    true_class: truth(o.id),
                    observations: counts.get(&o.id).copied().unwrap_or(0),
                })
                .collect(),
            cloud_size: self.cloud_size(),
        }
    }

    /// Number of candidate classes m.
    pub fn num_classes(&self) -> usize {
        self.header.classes.len()
    }

    /// Cloud size |W| (of the first observation; all are equal in a valid
    /// log), or `None` if nothing is observed.
    pub fn cloud_size(&self) -> Option<usize> {
        self.steps
            .iter()
            .flat_map(|s| &s.observations)
            .next()
            .map(|o| o.gamma.len())
    }
}

/// Reads a log from `reader`; `path` only names the file in errors.
fn read_lines<R: BufRead>(reader: R, path: &Path) -> Result<MeasurementLog> {
    let at = |line: usize, message: String| Error::Line {
        path: path.to_path_buf(),
        line,
        message,
    };
    let from_invalid = |line: usize, e: Error| match e {
        Error::Invalid { field, message } => at(line, format!("{field}: {message}")),
        other => other,
    };
    let mut header: Option<(MeasurementHeader, StepChecker)> = None;
    let mut steps = Vec::new();
    let mut first_blank: Option<usize> = None;
    for (i, text) in reader.lines().enumerate() {
        let n = i + 1;
        let text = text.map_err(|e| match e.kind() {
            std::io::ErrorKind::InvalidData => at(n, format!("not valid UTF-8 text: {e}")),
            _ => Error::io(path, e),
        })?;
        if text.trim().is_empty() {
            first_blank.get_or_insert(n);
            continue;
        }
        if let Some(b) = first_blank {
            let what = if header.is_some() {
                "a step line"
            } else {
                "the header"
            };
            return Err(at(
                b,
                format!("blank line, expected {what} (blank lines are allowed only at the end)"),
            ));
        }
        let json_err = |e: serde_json::Error, what: &str| {
            // Each line is parsed alone, so serde_json's "line 1" is noise.
            let full = e.to_string();
            let msg = full
                .strip_suffix(&format!(" at line {} column {}", e.line(), e.column()))
                .unwrap_or(&full);
            let hint = if msg.contains("out of range") {
                " (numbers must be finite)"
            } else {
                ""
            };
            at(
                n,
                format!(
                    "malformed JSON at column {}, expected {what}: {msg}{hint}",
                    e.column()
                ),
            )
        };
        match &mut header {
            None => {
                let probe: HeaderProbe =
                    serde_json::from_str(&text).map_err(|e| json_err(e, "the header object"))?;
                match probe.format.as_deref() {
                    Some(FORMAT) => {}
                    found => {
                        return Err(at(
                            n,
                            format!(
                                "format: found {found:?}, expected {FORMAT:?} in the header line"
                            ),
                        ))
                    }
                }
                match probe.version {
                    Some(v) if v == u64::from(VERSION) => {}
                    Some(v) => return Err(from_invalid(n, unsupported_version(v))),
                    None => return Err(at(n, format!("version: missing, expected {VERSION}"))),
                }
                let h: MeasurementHeader =
                    serde_json::from_str(&text).map_err(|e| json_err(e, "the header object"))?;
                h.validate().map_err(|e| from_invalid(n, e))?;
                let checker = StepChecker::new(&h);
                header = Some((h, checker));
            }
            Some((_, checker)) => {
                let step: Step =
                    serde_json::from_str(&text).map_err(|e| json_err(e, "a step object"))?;
                checker.check(&step).map_err(|e| from_invalid(n, e))?;
                steps.push(step);
            }
        }
    }
    match header {
        Some((header, _)) => Ok(MeasurementLog { header, steps }),
        None => Err(at(
            first_blank.unwrap_or(1),
            format!("empty file, expected a header line with \"format\": {FORMAT:?}"),
        )),
    }
}

fn unsupported_version(found: u64) -> Error {
    Error::invalid(
        "version",
        format!("found version {found}, this reader supports version {VERSION}"),
    )
}

fn check_finite(values: &[f64], field: &str) -> Result<()> {
    match values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        Some((i, v)) => Err(Error::invalid(
            format!("{field}[{i}]"),
            format!("found {v}, expected a finite number"),
        )),
        None => Ok(()),
    }
}

/// Checks that every sigma is finite and > 0; `field` names them in errors.
pub(crate) fn check_sigmas(sigmas: &[f64], field: &str) -> Result<()> {
    check_finite(sigmas, field)?;
    match sigmas.iter().enumerate().find(|(_, s)| **s <= 0.0) {
        Some((i, s)) => Err(Error::invalid(
            format!("{field}[{i}]"),
            format!("sigma {s}, expected a positive standard deviation"),
        )),
        None => Ok(()),
    }
}

/// Mean of length `d`; covariance d × d, finite, symmetric and positive
/// definite (checked by a Cholesky factorisation). `mean_field` and
/// `cov_field` name the two in errors.
pub(crate) fn check_llambda_prior(
    prior: &LlambdaPrior,
    d: usize,
    mean_field: &str,
    cov_field: &str,
) -> Result<()> {
    if prior.mean.len() != d {
        return Err(Error::invalid(
            mean_field,
            format!(
                "length {}, expected {d} (number of classes − 1)",
                prior.mean.len()
            ),
        ));
    }
    check_finite(&prior.mean, mean_field)?;
    let cov = &prior.cov;
    if cov.len() != d || cov.iter().any(|row| row.len() != d) {
        let shape: Vec<_> = cov.iter().map(Vec::len).collect();
        return Err(Error::invalid(
            cov_field,
            format!("row lengths {shape:?}, expected a {d}×{d} matrix (number of classes − 1)"),
        ));
    }
    for (i, row) in cov.iter().enumerate() {
        check_finite(row, &format!("{cov_field}[{i}]"))?;
        for (j, &a) in row.iter().enumerate().skip(i + 1) {
            let b = cov[j][i];
            if (a - b).abs() > SYMMETRY_TOLERANCE * a.abs().max(b.abs()).max(1.0) {
                return Err(Error::invalid(
                    cov_field,
                    format!("[{i}][{j}] = {a} but [{j}][{i}] = {b}, expected a symmetric matrix"),
                ));
            }
        }
    }
    // Cholesky L Lᵀ = cov; a non-positive pivot means not positive definite.
    let mut l = vec![vec![0.0; d]; d];
    for i in 0..d {
        for j in 0..=i {
            let s = cov[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                if s.is_nan() || s <= 0.0 {
                    return Err(Error::invalid(
                        cov_field,
                        format!("not positive definite (Cholesky pivot {i} is {s}), expected a positive definite covariance"),
                    ));
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    Ok(())
}

/// A short description of a log, for people: see its [`fmt::Display`].
#[derive(Debug, Clone, PartialEq)]
pub struct MeasurementSummary {
    /// Class names, in index order.
    pub classes: Vec<String>,
    /// The classifier model the log names.
    pub classifier_model: ClassifierModelSpec,
    /// Number of steps.
    pub steps: usize,
    /// Every object of the prior, in prior order.
    pub objects: Vec<ObjectSummary>,
    /// Cloud size |W|, if anything was observed.
    pub cloud_size: Option<usize>,
}

/// One object's line of a [`MeasurementSummary`].
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectSummary {
    /// Object id.
    pub id: u32,
    /// True class index, when the log has ground truth for it.
    pub true_class: Option<usize>,
    /// Number of observations (steps that saw it).
    pub observations: usize,
}

impl fmt::Display for MeasurementSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "classes: {} ({})",
            self.classes.len(),
            self.classes.join(", ")
        )?;
        match &self.classifier_model {
            ClassifierModelSpec::Analytic { name, m: Some(m) } => {
                writeln!(f, "classifier model: analytic {name} (m = {m})")?
            }
            ClassifierModelSpec::Analytic { name, m: None } => {
                writeln!(f, "classifier model: analytic {name}")?
            }
            ClassifierModelSpec::File { path } => {
                writeln!(f, "classifier model: file {}", path.display())?
            }
        }
        writeln!(f, "steps: {}", self.steps)?;
        writeln!(f, "objects: {}", self.objects.len())?;
        for o in &self.objects {
            let class = match o.true_class {
                Some(c) => format!("{} ({c})", self.classes.get(c).map_or("?", String::as_str)),
                None => "unknown".to_owned(),
            };
            writeln!(
                f,
                "  object {}: true class {class}, {} observation(s)",
                o.id, o.observations
            )?;
        }
        match self.cloud_size {
            Some(w) => write!(f, "cloud size |W|: {w}"),
            None => write!(f, "cloud size |W|: none (no observations)"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A valid log: 2 classes, 2 objects, 3 steps, clouds of 4.
    fn log() -> MeasurementLog {
        let cloud = vec![
            vec![0.7, 0.3],
            vec![0.6, 0.4],
            vec![0.8, 0.2],
            vec![0.5, 0.5],
        ];
        let obs = |object| Observation {
            object,
            relative_pose: [1.0, 0.5, 0.1],
            gamma: cloud.clone(),
        };
        MeasurementLog {
            header: MeasurementHeader {
                format: FORMAT.into(),
                version: VERSION,
                classes: vec!["cup".into(), "bottle".into()],
                classifier_model: ClassifierModelSpec::Analytic {
                    name: "sim-equal-cov".into(),
                    m: None,
                },
                noise: Noise {
                    motion_sigmas: [0.1, 0.1, 0.05],
                    geometric_sigmas: [0.2, 0.2, 0.03],
                },
                prior: Prior {
                    robot: PosePrior {
                        mean: [0.0; 3],
                        sigmas: [0.01; 3],
                    },
                    objects: vec![
                        ObjectPrior {
                            id: 1,
                            mean: [2.0, 0.0, 0.0],
                            sigmas: [0.5; 3],
                        },
                        ObjectPrior {
                            id: 2,
                            mean: [0.0, 3.0, 1.5],
                            sigmas: [0.5; 3],
                        },
                    ],
                    llambda: LlambdaPrior {
                        mean: vec![0.0],
                        cov: vec![vec![1.0]],
                    },
                },
                ground_truth: Some(GroundTruth {
                    objects: vec![GroundTruthObject {
                        id: 1,
                        pose: [2.1, -0.1, 0.05],
                        class: 0,
                    }],
                }),
            },
            steps: (1..=3)
                .map(|k| Step {
                    step: k,
                    odometry: [1.0, 0.0, 0.1],
                    gt_robot: (k != 2).then_some([k as f64, 0.0, 0.1]),
                    observations: if k == 2 {
                        vec![obs(1), obs(2)]
                    } else {
                        vec![obs(1)]
                    },
                })
                .collect(),
        }
    }

    fn err(log: &MeasurementLog) -> String {
        match log.validate() {
            Err(e) => e.to_string(),
            Ok(()) => panic!("expected a validation error"),
        }
    }

    #[test]
    fn good_log_validates_and_summarises() {
        let l = log();
        l.validate().unwrap();
        assert_eq!(l.num_classes(), 2);
        assert_eq!(l.cloud_size(), Some(4));
        let s = l.summary();
        assert_eq!(
            s.objects[0],
            ObjectSummary {
                id: 1,
                true_class: Some(0),
                observations: 3
            }
        );
        assert_eq!(
            s.objects[1],
            ObjectSummary {
                id: 2,
                true_class: None,
                observations: 1
            }
        );
        let text = s.to_string();
        for want in [
            "classes: 2 (cup, bottle)",
            "analytic sim-equal-cov",
            "steps: 3",
            "object 1: true class cup (0), 3 observation(s)",
            "object 2: true class unknown",
            "|W|: 4",
        ] {
            assert!(text.contains(want), "{want:?} not in\n{text}");
        }
    }

    #[test]
    fn rejects_non_finite_numbers_everywhere() {
        for v in [f64::INFINITY, f64::NEG_INFINITY, f64::NAN] {
            let mut l = log();
            l.steps[1].odometry[2] = v;
            assert!(err(&l).contains("step 2: odometry[2]"));
            let mut l = log();
            l.steps[0].observations[0].relative_pose[0] = v;
            assert!(err(&l).contains("finite"));
            let mut l = log();
            l.steps[2].observations[0].gamma[1][0] = v;
            assert!(err(&l).contains("gamma[1]"));
            let mut l = log();
            l.header.prior.llambda.mean[0] = v;
            assert!(err(&l).contains("prior.llambda.mean"));
            let mut l = log();
            l.header.prior.llambda.cov[0][0] = v;
            assert!(err(&l).contains("prior.llambda.cov"));
            let mut l = log();
            l.header.noise.motion_sigmas[1] = v;
            assert!(err(&l).contains("noise.motion_sigmas[1]"));
            let mut l = log();
            l.steps[0].gt_robot = Some([0.0, v, 0.0]);
            assert!(err(&l).contains("gt_robot[1]"));
        }
    }

    #[test]
    fn rejects_bad_steps() {
        let mut l = log();
        l.steps[2].step = 4;
        assert!(err(&l).contains("found step number 4, expected 3"));
        let mut l = log();
        l.steps[1].observations[1].object = 9;
        let e = err(&l);
        assert!(
            e.contains("step 2") && e.contains("unknown object id 9"),
            "{e}"
        );
        let mut l = log();
        l.steps[2].observations[0].gamma.pop();
        let e = err(&l);
        assert!(e.contains("cloud size 3, expected 4"), "{e}");
        let mut l = log();
        l.steps[0].observations[0].gamma[2] = vec![0.5, 0.3, 0.2];
        let e = err(&l);
        assert!(e.contains("gamma[2]") && e.contains("expected 2"), "{e}");
        let mut l = log();
        l.steps[0].observations[0].gamma[3] = vec![0.5, 0.6];
        assert!(err(&l).contains("sum"));
        let mut l = log();
        l.steps[0].observations[0].gamma[3] = vec![1.5, -0.5];
        assert!(err(&l).contains("non-negative"));
        let mut l = log();
        l.steps[0].observations[0].gamma.clear();
        assert!(err(&l).contains("cloud of 0 vector(s)"));
        let mut l = log();
        l.steps[0].observations[0].gamma.truncate(1);
        assert!(err(&l).contains("at least 2"));
    }

    #[test]
    fn rejects_bad_headers() {
        type Corrupt = fn(&mut MeasurementHeader);
        let cases: Vec<(Corrupt, &str)> = vec![
            (|h| h.format = "other".into(), "format"),
            (|h| h.version = 2, "version 2"),
            (|h| h.classes.truncate(1), "at least 2"),
            (|h| h.classes[1] = "cup".into(), "duplicate class"),
            (
                |h| {
                    h.classifier_model = ClassifierModelSpec::Analytic {
                        name: "sim-mclass".into(),
                        m: Some(3),
                    }
                },
                "the model has 3 classes, expected 2",
            ),
            (
                |h| {
                    h.classifier_model = ClassifierModelSpec::Analytic {
                        name: "no-such-model".into(),
                        m: None,
                    }
                },
                "unknown analytic model",
            ),
            (|h| h.prior.objects[1].id = 1, "duplicate object id 1"),
            (|h| h.prior.objects[0].sigmas[2] = 0.0, "positive"),
            (|h| h.prior.robot.sigmas[0] = -1.0, "prior.robot.sigmas[0]"),
            (
                |h| h.noise.geometric_sigmas[0] = 0.0,
                "noise.geometric_sigmas[0]",
            ),
            (|h| h.prior.llambda.mean.push(0.0), "length 2, expected 1"),
            (|h| h.prior.llambda.cov[0].push(0.0), "1×1"),
            (|h| h.prior.llambda.cov[0][0] = 0.0, "positive definite"),
            (
                |h| h.ground_truth.as_mut().unwrap().objects[0].class = 2,
                "out of range",
            ),
            (
                |h| h.ground_truth.as_mut().unwrap().objects[0].id = 5,
                "unknown object id 5",
            ),
        ];
        for (corrupt, want) in cases {
            let mut l = log();
            corrupt(&mut l.header);
            let e = err(&l);
            assert!(e.contains(want), "{want:?} not in {e:?}");
        }
    }

    #[test]
    fn covariance_checks_for_three_classes() {
        let prior = |cov: Vec<Vec<f64>>| LlambdaPrior {
            mean: vec![0.0, 0.0],
            cov,
        };
        assert!(check_llambda_prior(
            &prior(vec![vec![2.0, 0.5], vec![0.5, 1.0]]),
            2,
            "prior.llambda.mean",
            "prior.llambda.cov"
        )
        .is_ok());
        let e = check_llambda_prior(
            &prior(vec![vec![2.0, 0.5], vec![0.4, 1.0]]),
            2,
            "prior.llambda.mean",
            "prior.llambda.cov",
        )
        .unwrap_err();
        assert!(e.to_string().contains("symmetric"));
        // Positive diagonal but indefinite: eigenvalues 3 and −1.
        let e = check_llambda_prior(
            &prior(vec![vec![1.0, 2.0], vec![2.0, 1.0]]),
            2,
            "prior.llambda.mean",
            "prior.llambda.cov",
        )
        .unwrap_err();
        assert!(e.to_string().contains("positive definite"));
    }

    #[test]
    fn serialisation_is_deterministic_and_skips_missing_ground_truth() {
        let mut l = log();
        l.header.ground_truth = None;
        let (mut a, mut b) = (Vec::new(), Vec::new());
        l.to_writer(&mut a).unwrap();
        l.to_writer(&mut b).unwrap();
        assert_eq!(a, b);
        let text = String::from_utf8(a).unwrap();
        assert_eq!(text.lines().count(), 4);
        assert!(!text.contains("ground_truth"));
        assert_eq!(text.matches("gt_robot").count(), 2);
        assert_eq!(read_lines(text.as_bytes(), Path::new("mem")).unwrap(), l);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Arbitrary finite numbers survive write → read exactly.
        #[test]
        fn round_trip_is_exact(pose in prop::array::uniform3(-1e300f64..1e300),
                               p in 1e-300f64..1.0, tiny in prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL) {
            let mut l = log();
            l.steps[0].odometry = pose;
            l.steps[1].observations[0].relative_pose = [tiny, -tiny, pose[0]];
            l.steps[2].observations[0].gamma[0] = vec![p, 1.0 - p];
            let mut bytes = Vec::new();
            l.to_writer(&mut bytes).unwrap();
            let back = read_lines(bytes.as_slice(), Path::new("mem")).unwrap();
            prop_assert_eq!(back, l);
        }
    }
}
