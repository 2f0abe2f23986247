//! The checks of a measurement log: header, steps, numbers.

use super::{LlambdaPrior, MeasurementHeader, Noise, Step, FORMAT, SYMMETRY_TOLERANCE, VERSION};
use crate::math::simplex::validate_probability_vector;
use crate::models::ClassifierModelSpec;
use crate::{Error, Result};
use std::collections::HashSet;

impl Noise {
    /// Checks both sigma triples; `prefix` names the table in errors.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        check_sigmas(&self.motion_sigmas, &format!("{prefix}.motion_sigmas"))?;
        check_sigmas(
            &self.geometric_sigmas,
            &format!("{prefix}.geometric_sigmas"),
        )
    }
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
        self.noise.validate("noise")?;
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
pub(super) struct StepChecker {
    m: usize,
    ids: HashSet<u32>,
    next_step: usize,
    /// |W| and where it was first seen (step, object).
    cloud: Option<(usize, usize, u32)>,
}

impl StepChecker {
    pub(super) fn new(header: &MeasurementHeader) -> Self {
        StepChecker {
            m: header.classes.len(),
            ids: header.prior.objects.iter().map(|o| o.id).collect(),
            next_step: 1,
            cloud: None,
        }
    }

    pub(super) fn check(&mut self, step: &Step) -> Result<()> {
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

/// The largest magnitude of a number in a log (metres, radians, logits): a
/// 1e308 would pass as finite and overflow in the solver, far from its line.
pub const MAX_MAGNITUDE: f64 = 1e6;
/// The largest standard deviation: beyond it an information of 1/σ² is lost
/// next to the others in f64, and the solver sees an unconstrained variable.
pub const MAX_SIGMA: f64 = 1e4;

pub(super) fn check_finite(values: &[f64], field: &str) -> Result<()> {
    match values
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && v.abs() <= MAX_MAGNITUDE))
    {
        Some((i, v)) => Err(Error::invalid(
            format!("{field}[{i}]"),
            format!(
                "found {}, expected a finite number of magnitude at most {MAX_MAGNITUDE:e}",
                crate::error::readable(*v)
            ),
        )),
        None => Ok(()),
    }
}

/// Checks that every sigma is in (0, [`MAX_SIGMA`]]; `field` names them in errors.
pub(crate) fn check_sigmas(sigmas: &[f64], field: &str) -> Result<()> {
    check_finite(sigmas, field)?;
    match sigmas
        .iter()
        .enumerate()
        .find(|(_, s)| !(**s > 0.0 && **s <= MAX_SIGMA))
    {
        Some((i, s)) => Err(Error::invalid(
            format!("{field}[{i}]"),
            format!("sigma {s}, expected a positive standard deviation of at most {MAX_SIGMA:e}"),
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

/// The error of a log whose `version` this build cannot read.
pub(super) fn unsupported_version(found: u64) -> Error {
    Error::invalid(
        "version",
        format!("found version {found}, this reader supports version {VERSION}"),
    )
}
