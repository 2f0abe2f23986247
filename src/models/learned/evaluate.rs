//! How good a classifier uncertainty model is on a training set
//! (`eusbsp evaluate-model`): the held-out NLL of the clouds under
//! N(h_c, Σ_c), the calibration of the σ-ellipses, the Lemma 6.3.1 gap
//! between the classes' Σ⁻¹, and — for a set simulated from an analytic
//! model — the RMS error to the true h_c and Σ_c. Plots of h_c and Σ_c
//! over ψ like the thesis' model figures.

use super::store::{data_hash, LearnedModel};
use super::training_config::split_by_viewpoint;
use crate::math::geometry::Viewpoint;
use crate::math::simplex::special::chi_square_cdf;
use crate::models::training_set::{TrainingSample, TrainingSet};
use crate::models::{class_informations, ClassifierUncertaintyModel};
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;
use std::f64::consts::PI;
use std::fmt;

/// Which rows were evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum EvaluatedRows {
    /// The training file, its held-out validation viewpoints.
    Validation,
    /// The training file, all rows (the model was trained without a split).
    TrainingRows,
    /// Another file than the training data: every row is new.
    AllRows,
}

/// Observed and expected share of clouds inside the kσ ellipse.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Coverage {
    pub sigmas: f64,
    pub observed: f64,
    pub expected: f64,
}

/// RMS distance of the model to the analytic model the data came from,
/// over a ψ grid of 360 points at θ = `theta`, all classes and entries.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReferenceError {
    pub reference: String,
    pub theta: f64,
    pub rms_mean: f64,
    pub rms_cov: f64,
    /// The reference's own Lemma 6.3.1 gap on the same grid (mean).
    pub reference_gap_mean: f64,
    /// The model's gap on the same grid (mean).
    pub model_gap_mean: f64,
}

/// The report of `eusbsp evaluate-model`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    pub rows: EvaluatedRows,
    pub row_count: usize,
    /// Mean over rows of the per-member NLL of the cloud, nats.
    pub nll: f64,
    pub coverage: Vec<Coverage>,
    /// Over the evaluated viewpoints: max_i ‖Σ_i⁻¹ − Σ_{m−1}⁻¹‖_F, its mean and max.
    pub gap_mean: f64,
    pub gap_max: f64,
    pub reference: Option<ReferenceError>,
}

/// Mean negative log-likelihood per member of a cloud with sample mean x̄,
/// unbiased covariance S and n members under N(h, Σ), from the statistics
/// alone: Σ_w (x_w − h)ᵀΣ⁻¹(x_w − h) = Tr(Σ⁻¹[(n−1)S + n(x̄−h)(x̄−h)ᵀ]), so
/// NLL/n = ½[d ln 2π + ln|Σ| + Tr(Σ⁻¹((n−1)/n S + (x̄−h)(x̄−h)ᵀ))].
pub fn cloud_nll(sample: &TrainingSample, mean: &DVector<f64>, cov: &DMatrix<f64>) -> Result<f64> {
    let d = mean.len() as f64;
    let n = sample.cloud_size as f64;
    let chol = cov
        .clone()
        .cholesky()
        .ok_or_else(|| Error::numerical("model covariance", "not positive definite"))?;
    let e = &sample.logit_gamma_mean - mean;
    let scatter = &sample.logit_gamma_cov * ((n - 1.0) / n) + &e * e.transpose();
    let trace = chol.solve(&scatter).trace();
    let ln_det = 2.0 * chol.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
    Ok(0.5 * (d * (2.0 * PI).ln() + ln_det + trace))
}

/// The Lemma 6.3.1 gap of a model at a viewpoint, as `evaluate-model`
/// reports it: the largest ‖Σ_i⁻¹ − Σ_{m−1}⁻¹‖_F over classes i < m−1, each
/// against the reference class (0 when all classes share Σ). (JLP's own
/// monitor, `pairwise_information_gap` of the beliefs layer, takes all pairs;
/// docs/design.md#gap-monitors.)
pub fn reference_information_gap(
    model: &dyn ClassifierUncertaintyModel,
    viewpoint: &Viewpoint,
) -> Result<f64> {
    let info = class_informations(model, viewpoint)?;
    let m = info.len();
    let reference = &info[m - 1];
    Ok(info[..m - 1]
        .iter()
        .map(|p| (p - reference).norm())
        .fold(0.0, f64::max))
}

/// The ψ grid of the evaluation: 360 cell centres over (−π, π).
pub fn psi_grid() -> Vec<f64> {
    (0..360)
        .map(|i| -PI + 2.0 * PI * (i as f64 + 0.5) / 360.0)
        .collect()
}

/// Evaluates `model` on `set`; `data` is the file's bytes (to tell the
/// training file from another), `reference` an analytic model to compare to.
pub fn evaluate(
    model: &LearnedModel,
    set: &TrainingSet,
    data: &[u8],
    reference: Option<&dyn ClassifierUncertaintyModel>,
) -> Result<Evaluation> {
    let manifest = model.manifest();
    if set.classes != manifest.classes {
        return Err(Error::invalid(
            "training set",
            format!(
                "the training set's classes {:?} differ from the model's {:?}",
                set.classes, manifest.classes
            ),
        ));
    }
    let same_file = data_hash(data) == manifest.data.hash;
    let (rows, indices) = if same_file {
        let (train, val) = split_by_viewpoint(
            &set.samples,
            manifest.training.validation_fraction,
            manifest.training.seed,
        );
        if val.is_empty() {
            (EvaluatedRows::TrainingRows, train)
        } else {
            (EvaluatedRows::Validation, val)
        }
    } else {
        (EvaluatedRows::AllRows, (0..set.samples.len()).collect())
    };
    if indices.is_empty() {
        return Err(Error::invalid("training set", "has no rows to evaluate"));
    }
    let d = set.logit_dim();
    let mut nll = 0.0;
    let sigmas = [1.0, 2.0];
    let mut inside = [0usize; 2];
    let mut viewpoints: Vec<Viewpoint> = Vec::new();
    for &i in &indices {
        let s = &set.samples[i];
        let lik = model.likelihood(s.class, &s.viewpoint)?;
        nll += cloud_nll(s, &lik.mean, &lik.cov)?;
        // x̄ ~ N(h, Σ/n) when the model is right: n·Mahalanobis² ~ χ²_d.
        let e = &s.logit_gamma_mean - &lik.mean;
        let chol = lik
            .cov
            .clone()
            .cholesky()
            .ok_or_else(|| Error::numerical("model covariance", "not positive definite"))?;
        let d2 = s.cloud_size as f64 * (e.transpose() * chol.solve(&e))[(0, 0)];
        for (k, sig) in sigmas.iter().enumerate() {
            if d2 <= sig * sig {
                inside[k] += 1;
            }
        }
        if !viewpoints.iter().any(|v| v == &s.viewpoint) {
            viewpoints.push(s.viewpoint);
        }
    }
    let gaps = viewpoints
        .iter()
        .map(|v| reference_information_gap(model, v))
        .collect::<Result<Vec<_>>>()?;
    let n = indices.len() as f64;
    let reference = match reference {
        Some(r) => Some(reference_error(model, r, median_theta(set))?),
        None => None,
    };
    Ok(Evaluation {
        rows,
        row_count: indices.len(),
        nll: nll / n,
        coverage: sigmas
            .iter()
            .zip(inside)
            .map(|(&sig, k)| Coverage {
                sigmas: sig,
                observed: k as f64 / n,
                expected: chi_square_cdf(d, sig * sig),
            })
            .collect(),
        gap_mean: gaps.iter().sum::<f64>() / gaps.len() as f64,
        gap_max: gaps.iter().copied().fold(0.0, f64::max),
        reference,
    })
}

/// The median θ of a training set (the plots and the reference error are taken there).
pub fn median_theta(set: &TrainingSet) -> f64 {
    let mut t: Vec<f64> = set.samples.iter().map(|s| s.viewpoint.theta).collect();
    t.sort_by(f64::total_cmp);
    t.get(t.len() / 2).copied().unwrap_or(0.0)
}

fn reference_error(
    model: &dyn ClassifierUncertaintyModel,
    reference: &dyn ClassifierUncertaintyModel,
    theta: f64,
) -> Result<ReferenceError> {
    if reference.num_classes() != model.num_classes() {
        return Err(Error::invalid(
            "reference model",
            format!(
                "has {} classes, the model {}",
                reference.num_classes(),
                model.num_classes()
            ),
        ));
    }
    let (mut se_mean, mut n_mean, mut se_cov, mut n_cov) = (0.0, 0usize, 0.0, 0usize);
    let (mut gap_model, mut gap_ref) = (0.0, 0.0);
    let grid = psi_grid();
    for &psi in &grid {
        let vp = Viewpoint { psi, theta };
        for c in 0..model.num_classes() {
            let a = model.likelihood(c, &vp)?;
            let b = reference.likelihood(c, &vp)?;
            se_mean += (&a.mean - &b.mean).norm_squared();
            n_mean += a.mean.len();
            se_cov += (&a.cov - &b.cov).norm_squared();
            n_cov += a.cov.len();
        }
        gap_model += reference_information_gap(model, &vp)?;
        gap_ref += reference_information_gap(reference, &vp)?;
    }
    Ok(ReferenceError {
        reference: match reference.spec() {
            crate::models::ClassifierModelSpec::Analytic { name, m: Some(m) } => {
                format!("{name} (m = {m})")
            }
            crate::models::ClassifierModelSpec::Analytic { name, m: None } => name,
            crate::models::ClassifierModelSpec::File { path } => path.display().to_string(),
        },
        theta,
        rms_mean: (se_mean / n_mean as f64).sqrt(),
        rms_cov: (se_cov / n_cov as f64).sqrt(),
        reference_gap_mean: gap_ref / grid.len() as f64,
        model_gap_mean: gap_model / grid.len() as f64,
    })
}
impl fmt::Display for Evaluation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let rows = match self.rows {
            EvaluatedRows::Validation => "held-out validation viewpoints of the training file",
            EvaluatedRows::TrainingRows => "training rows (the model was trained without a split)",
            EvaluatedRows::AllRows => "all rows (not the training file)",
        };
        writeln!(f, "rows evaluated      {} ({rows})", self.row_count)?;
        writeln!(f, "NLL per member      {:.4} nats", self.nll)?;
        for c in &self.coverage {
            writeln!(
                f,
                "{}σ coverage         {:.3} of cloud means (expected {:.3})",
                c.sigmas, c.observed, c.expected
            )?;
        }
        writeln!(
            f,
            "Lemma 6.3.1 gap     mean {:.4}, max {:.4}  (max_i ‖Σ_i⁻¹ − Σ_m⁻¹‖_F)",
            self.gap_mean, self.gap_max
        )?;
        if let Some(r) = &self.reference {
            writeln!(
                f,
                "against {}  RMS h {:.4}, RMS Σ {:.4} (360 ψ, θ = {:.3}); gap {:.4} vs the reference's {:.4}",
                r.reference, r.rms_mean, r.rms_cov, r.theta, r.model_gap_mean, r.reference_gap_mean
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::simplex::lg::LogisticGaussian;
    use rand::SeedableRng;

    #[test]
    fn cloud_nll_from_statistics_equals_the_sum_over_members() -> Result<()> {
        // A cloud of 7 members in 2 logit dimensions: the statistics-only
        // formula against −(1/n) Σ_w ln N(x_w; h, Σ) member by member.
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let cov = DMatrix::from_row_slice(2, 2, &[0.5, 0.1, 0.1, 0.3]);
        let lg = LogisticGaussian::new(vec![0.2, -0.4], cov.clone())?;
        let members: Vec<Vec<f64>> = (0..7).map(|_| lg.sample_logit(&mut rng)).collect();
        let gamma: Vec<Vec<f64>> = members
            .iter()
            .map(|x| crate::math::simplex::inverse_logit(x))
            .collect();
        let (mean, sample_cov) = crate::math::simplex::cloud::cloud_statistics(&gamma);
        let sample = TrainingSample {
            object: "o".into(),
            image: "i".into(),
            class: 0,
            viewpoint: Viewpoint {
                psi: 0.0,
                theta: 0.0,
            },
            cloud_size: 7,
            logit_gamma_mean: mean,
            logit_gamma_cov: sample_cov,
        };
        let h = DVector::from_vec(vec![0.0, -0.2]);
        let sigma = DMatrix::<f64>::from_row_slice(2, 2, &[0.7, -0.05, -0.05, 0.4]);
        let inv = sigma
            .clone()
            .try_inverse()
            .ok_or_else(|| Error::numerical("test", "singular"))?;
        let direct: f64 = members
            .iter()
            .map(|x| {
                let e = DVector::from_column_slice(x) - &h;
                0.5 * (2.0_f64 * (2.0 * PI).ln()
                    + sigma.determinant().ln()
                    + (e.transpose() * &inv * &e)[(0, 0)])
            })
            .sum::<f64>()
            / 7.0;
        let got = cloud_nll(&sample, &h, &sigma)?;
        assert!((got - direct).abs() < 1e-12, "{got} vs {direct}");
        Ok(())
    }
}
