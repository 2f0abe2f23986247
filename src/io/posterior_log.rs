//! The posterior-log interchange format (`*.posterior.jsonl`, docs/design.md#posterior-log):
//! one line per step and method.

use crate::math::covariance::check_covariance;
use crate::math::simplex::lg::Accuracy;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::Path;

/// A pose's marginal at a step: (x, y, yaw) and its 3×3 covariance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PosePosterior {
    pub mean: [f64; 3],
    pub cov: Vec<Vec<f64>>,
}

/// One object's classification posterior at a step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectPosterior {
    pub id: u32,
    pub expected_lambda: Vec<f64>,
    /// H(λ) (Lemma 6.4.1) for JLP and MH; H(E(λ)) for WEU.
    pub entropy: f64,
    /// JLP: the estimated absolute error of `entropy` (its quadrature).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub entropy_error: Option<f64>,
    /// JLP: whether that error is within the requested tolerance (`false`
    /// when the work limit stopped the quadrature first).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub entropy_met: Option<bool>,
    /// Absent when the true class is unknown; an explicit `null` is refused.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "present_number"
    )]
    pub msde: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_llambda: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cov_llambda: Option<Vec<Vec<f64>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lambda_samples: Option<Vec<Vec<f64>>>,
    /// MH only: H(λ) of a Dirichlet fitted to `lambda_samples` (`entropy`
    /// is then that of a logistic-Gaussian fit).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub entropy_dirichlet: Option<f64>,
    /// The object's pose estimate (hybrid methods: that of the heaviest
    /// component).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<PosePosterior>,
}

impl ObjectPosterior {
    /// σ of each λ_c: from Cov(λ) of JLP's logistic-Gaussian (one
    /// quadrature for all classes), the spread of MH's particles, 0 for WEU
    /// (no epistemic model); NaN for an invalid LG.
    pub fn lambda_sigmas(&self) -> Vec<f64> {
        let m = self.expected_lambda.len();
        if let (Some(mean), Some(cov)) = (&self.mean_llambda, &self.cov_llambda) {
            return match crate::math::simplex::lg::LogisticGaussian::from_rows(mean.clone(), cov) {
                Ok(lg) => {
                    let cov = lg.moments(Accuracy::REPORTING).value.1;
                    (0..m).map(|c| cov[(c, c)].max(0.0).sqrt()).collect()
                }
                Err(_) => vec![f64::NAN; m],
            };
        }
        match &self.lambda_samples {
            Some(p) if p.len() > 1 => (0..m)
                .map(|c| {
                    let n = p.len() as f64;
                    let mean = p.iter().map(|v| v[c]).sum::<f64>() / n;
                    let var = p.iter().map(|v| (v[c] - mean).powi(2)).sum::<f64>() / (n - 1.0);
                    var.sqrt()
                })
                .collect(),
            _ => vec![0.0; m],
        }
    }
}

/// A hybrid belief's components after a step, summed over its beliefs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComponentCount {
    pub kept: usize,
    /// Dropped by the pruning of this step.
    pub pruned: usize,
}

/// One line: a method's posterior after a step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PosteriorStep {
    pub step: usize,
    pub method: String,
    pub step_seconds: f64,
    pub robot: PosePosterior,
    /// Objects seen so far.
    pub objects: Vec<ObjectPosterior>,
    /// JLP's approximation monitor, the largest ‖Σ_i⁻¹ − Σ_j⁻¹‖_F over class pairs
    /// (docs/design.md#gap-monitors).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jlp_gap: Option<f64>,
    /// Hybrid methods (WEU, MH) only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub components: Option<ComponentCount>,
    /// `true` when a least-squares solve of the step (JLP's, or one of a
    /// hybrid component's) stopped before its minimum: the estimate is the
    /// best found. Absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver_unconverged: Option<bool>,
}

impl PosteriorStep {
    /// The mean MSDE over the objects seen whose true class is known; NaN
    /// when there are none.
    pub fn msde_mean(&self) -> f64 {
        let msdes: Vec<f64> = self.objects.iter().filter_map(|o| o.msde).collect();
        if msdes.is_empty() {
            f64::NAN
        } else {
            msdes.iter().sum::<f64>() / msdes.len() as f64
        }
    }

    /// ΣH(λ) over the objects seen.
    pub fn entropy_sum(&self) -> f64 {
        self.objects.iter().map(|o| o.entropy).sum()
    }
}

/// Writes the lines to `path` atomically (temporary file, then rename).
pub fn write(path: &Path, lines: &[PosteriorStep]) -> Result<()> {
    crate::fs::write_atomic(path, |w| {
        for line in lines {
            serde_json::to_writer(&mut *w, line)?;
            w.write_all(b"\n")?;
        }
        Ok(())
    })
}

/// Reads a posterior log; errors name the file and line.
pub fn read(path: &Path) -> Result<Vec<PosteriorStep>> {
    let text = crate::fs::read_text(path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let step: PosteriorStep = serde_json::from_str(line).map_err(|e| Error::Line {
            path: path.to_path_buf(),
            line: i + 1,
            message: format!("expected a posterior line (step, method, robot, objects): {e}"),
        })?;
        let previous = out
            .iter()
            .rev()
            .find(|p: &&PosteriorStep| p.method == step.method)
            .map(|p| p.step);
        check_line(&step, previous).map_err(|message| Error::Line {
            path: path.to_path_buf(),
            line: i + 1,
            message,
        })?;
        out.push(step);
    }
    if out.is_empty() {
        return Err(Error::Line {
            path: path.to_path_buf(),
            line: 1,
            message: "empty posterior log".into(),
        });
    }
    Ok(out)
}

/// A summary for people: methods, steps, and each method's last line per object.
/// An optional number that, when the field is there, is a number: `null`
/// is refused (the writer leaves the field out instead).
fn present_number<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> std::result::Result<Option<f64>, D::Error> {
    f64::deserialize(d).map(Some)
}

/// What a posterior line must satisfy beyond its shape: finite numbers, a
/// positive semi-definite-looking 3×3 robot covariance, each object once
/// with a probability vector E(λ) of the line's m ≥ 2 classes and an MSDE
/// in [0, 1], and steps that increase within a method (`previous`: that
/// method's last step).
fn check_line(step: &PosteriorStep, previous: Option<usize>) -> std::result::Result<(), String> {
    if let Some(p) = previous.filter(|p| step.step <= *p) {
        return Err(format!(
            "{} step {} after step {p}: steps must increase",
            step.method, step.step
        ));
    }
    if !(step.step_seconds.is_finite() && step.step_seconds >= 0.0) {
        return Err(format!("step_seconds {} is not a time", step.step_seconds));
    }
    let robot = &step.robot;
    if !robot.mean.iter().all(|v| v.is_finite()) {
        return Err("robot: expected a finite mean".into());
    }
    check_covariance(&robot.cov, 3).map_err(|e| format!("robot: the covariance {e}"))?;
    let m = step.objects.first().map_or(2, |o| o.expected_lambda.len());
    let mut ids = std::collections::BTreeSet::new();
    for o in &step.objects {
        let at = |what: String| format!("object {}: {what}", o.id);
        if !ids.insert(o.id) {
            return Err(at("listed twice".into()));
        }
        if o.expected_lambda.len() < 2 || o.expected_lambda.len() != m {
            return Err(at(format!(
                "expected_lambda has {} entries, expected a probability vector of the line's m = {m} ≥ 2",
                o.expected_lambda.len()
            )));
        }
        crate::math::simplex::validate_probability_vector(&o.expected_lambda, "expected_lambda")
            .map_err(|e| at(e.to_string()))?;
        if !o.entropy.is_finite() {
            return Err(at(format!("entropy {} is not finite", o.entropy)));
        }
        if let Some(v) = o.msde.filter(|v| !(0.0..=1.0).contains(v)) {
            return Err(at(format!(
                "msde {} is outside [0, 1]",
                crate::error::readable(v)
            )));
        }
        for (name, value) in [
            ("entropy_error", o.entropy_error),
            ("jlp_gap", step.jlp_gap),
        ] {
            if let Some(v) = value.filter(|v| !(v.is_finite() && *v >= 0.0)) {
                return Err(at(format!(
                    "{name} {} is not a finite number ≥ 0",
                    crate::error::readable(v)
                )));
            }
        }
        if let Some(cov) = &o.cov_llambda {
            check_covariance(cov, m - 1).map_err(|e| at(format!("cov_llambda {e}")))?;
        }
        if let Some(pose) = &o.pose {
            if !pose.mean.iter().all(|v| v.is_finite()) {
                return Err(at("pose.mean: expected finite numbers".into()));
            }
            check_covariance(&pose.cov, 3).map_err(|e| at(format!("pose.cov {e}")))?;
        }
    }
    Ok(())
}

pub fn summary(lines: &[PosteriorStep]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let mut methods: Vec<&str> = lines.iter().map(|l| l.method.as_str()).collect();
    methods.dedup();
    methods.sort_unstable();
    methods.dedup();
    let _ = writeln!(s, "lines: {}, methods: {}", lines.len(), methods.join(", "));
    for method in methods {
        let of: Vec<&PosteriorStep> = lines.iter().filter(|l| l.method == method).collect();
        let Some(last) = of.last() else { continue };
        let mut times: Vec<f64> = of.iter().map(|l| l.step_seconds).collect();
        times.sort_by(f64::total_cmp);
        let _ = writeln!(
            s,
            "{method}: steps {}..{}, median step {:.3} ms; after step {}:",
            of[0].step,
            last.step,
            1e3 * times[times.len() / 2],
            last.step
        );
        for o in &last.objects {
            let best = (0..o.expected_lambda.len())
                .max_by(|&a, &b| o.expected_lambda[a].total_cmp(&o.expected_lambda[b]))
                .unwrap_or(0);
            let msde = o.msde.map_or("-".into(), |v| format!("{v:.4}"));
            let _ = writeln!(
                s,
                "  object {}: most likely class {best} (E(λ) = {:.4}), H = {:.4}, MSDE {msde}",
                o.id, o.expected_lambda[best], o.entropy
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn object(expected_lambda: Vec<f64>) -> ObjectPosterior {
        ObjectPosterior {
            id: 1,
            expected_lambda,
            entropy: 0.0,
            msde: None,
            mean_llambda: None,
            cov_llambda: None,
            lambda_samples: None,
            entropy_dirichlet: None,
            entropy_error: None,
            entropy_met: None,
            pose: None,
        }
    }

    /// JLP: σ(λ_c) from the LG moments against the spread of 2·10⁵ draws
    /// (standard error of σ ≈ σ/√(2n) ≈ 0.16 %; tolerance 1 %).
    #[test]
    fn lg_sigmas_agree_with_monte_carlo() -> crate::Result<()> {
        let mean = vec![0.4, -0.3];
        let cov = vec![vec![0.8, 0.2], vec![0.2, 0.5]];
        let lg = crate::math::simplex::lg::LogisticGaussian::from_rows(mean.clone(), &cov)?;
        let mut o = object(lg.expected_lambda(Accuracy::REPORTING).value);
        o.mean_llambda = Some(mean);
        o.cov_llambda = Some(cov);
        let sigmas = o.lambda_sigmas();
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let draws: Vec<Vec<f64>> = (0..200_000).map(|_| lg.sample(&mut rng)).collect();
        for (c, sigma) in sigmas.iter().enumerate() {
            let n = draws.len() as f64;
            let m = draws.iter().map(|d| d[c]).sum::<f64>() / n;
            let v = draws.iter().map(|d| (d[c] - m).powi(2)).sum::<f64>() / (n - 1.0);
            assert!(
                (sigma - v.sqrt()).abs() < 0.01 * v.sqrt(),
                "class {c}: {sigma} vs {}",
                v.sqrt()
            );
        }
        Ok(())
    }

    /// MH: the sample standard deviation of the particles, by hand; WEU: 0.
    #[test]
    fn particle_sigmas_are_the_sample_spread() {
        let mut o = object(vec![0.4, 0.6]);
        o.lambda_samples = Some(vec![vec![0.2, 0.8], vec![0.4, 0.6], vec![0.6, 0.4]]);
        // Deviations ∓0.2, 0: variance 0.08 / 2.
        for s in o.lambda_sigmas() {
            assert!((s - 0.2).abs() < 1e-12, "{s}");
        }
        assert_eq!(object(vec![0.4, 0.6]).lambda_sigmas(), vec![0.0, 0.0]);
    }
}
