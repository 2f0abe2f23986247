//! Viewpoint-dependent classifier uncertainty models (6.15):
//! `P(lγ | c, x_rel) = N(h_c(ψ, θ), Σ_c(ψ, θ))`, one Gaussian over the logit
//! (6.14) of the classifier's output per class c and viewpoint (ψ, θ).
//!
//! One trait, [`ClassifierUncertaintyModel`], and the analytic models of the
//! simulation section: [`SimEqualCov`] (6.103)-(6.105), [`SimUnequalCov`]
//! (6.106)-(6.107) and the m-class family [`SimMClass`]. Root-information R
//! gives Σ = (RᵀR)⁻¹ (DESIGN.md: for one logit, variance 1/R²; the printed
//! (6.105) is wrong).

use crate::geometry::Viewpoint;
use crate::simplex::lg::LogisticGaussian;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Which classifier uncertainty model a log or a config refers to, as written
/// in files: `{"kind": "analytic", "name": "sim-equal-cov"}`,
/// `{"kind": "analytic", "name": "sim-mclass", "m": 3}` or
/// `{"kind": "file", "path": "models/NAME"}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum ClassifierModelSpec {
    /// One of the analytic simulation models.
    Analytic {
        name: String,
        /// Number of classes, for the m-class family.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        m: Option<usize>,
    },
    /// A learned model stored in a folder with a manifest.
    File { path: PathBuf },
}

/// Names of the analytic models, as accepted in [`ClassifierModelSpec::Analytic`].
pub const ANALYTIC_MODELS: [&str; 3] = ["sim-equal-cov", "sim-unequal-cov", "sim-mclass"];

impl ClassifierModelSpec {
    /// Builds the model and checks that it has `m` classes (the length of
    /// the class list beside it); `field` names the spec in errors.
    pub fn build_for(&self, m: usize, field: &str) -> Result<Box<dyn ClassifierUncertaintyModel>> {
        let model = self.build()?;
        if model.num_classes() != m {
            return Err(Error::invalid(
                field,
                format!(
                    "the model has {} classes, expected {m} (the length of the class list)",
                    model.num_classes()
                ),
            ));
        }
        Ok(model)
    }

    /// Builds the model this spec names.
    pub fn build(&self) -> Result<Box<dyn ClassifierUncertaintyModel>> {
        match self {
            ClassifierModelSpec::Analytic { name, m } => match (name.as_str(), m) {
                ("sim-equal-cov", None | Some(2)) => Ok(Box::new(SimEqualCov)),
                ("sim-unequal-cov", None | Some(2)) => Ok(Box::new(SimUnequalCov)),
                ("sim-equal-cov" | "sim-unequal-cov", Some(m)) => Err(Error::invalid(
                    "classifier_model.m",
                    format!("model {name} has 2 classes, got m = {m}"),
                )),
                ("sim-mclass", Some(m)) => Ok(Box::new(SimMClass::new(*m)?)),
                ("sim-mclass", None) => Err(Error::invalid(
                    "classifier_model.m",
                    "sim-mclass needs the number of classes m (e.g. m = 3)",
                )),
                _ => Err(Error::invalid(
                    "classifier_model.name",
                    format!("unknown analytic model {name:?}; expected one of {ANALYTIC_MODELS:?}"),
                )),
            },
            ClassifierModelSpec::File { path } => {
                Ok(Box::new(crate::learned::LearnedModel::load(path)?))
            }
        }
    }
}

/// The Gaussian N(h_c(ψ,θ), Σ_c(ψ,θ)) over the logit of a classifier output
/// for one class and viewpoint (6.15).
#[derive(Debug, Clone, PartialEq)]
pub struct LogitLikelihood {
    /// h_c(ψ, θ) ∈ R^{m−1}.
    pub mean: DVector<f64>,
    /// Σ_c(ψ, θ), (m−1)×(m−1), positive definite.
    pub cov: DMatrix<f64>,
}

/// A viewpoint-dependent classifier uncertainty model (6.15).
pub trait ClassifierUncertaintyModel: Send + Sync {
    /// The spec that names this model in logs and configs.
    fn spec(&self) -> ClassifierModelSpec;

    /// Number of candidate classes m.
    fn num_classes(&self) -> usize;

    /// The class names the model was trained for, when it knows them
    /// (learned models do; the analytic ones are nameless).
    fn class_names(&self) -> Option<&[String]> {
        None
    }

    /// h_c and Σ_c at a viewpoint. Errors if `class ≥ m`.
    fn likelihood(&self, class: usize, viewpoint: &Viewpoint) -> Result<LogitLikelihood>;

    /// A cloud of `size` probability vectors for one image of an object of
    /// `class` seen from `viewpoint`: each member is drawn from the
    /// logistic-Gaussian LG(h_c, Σ_c) of (6.15)-(6.16), the spread standing
    /// for the classifier's epistemic uncertainty.
    fn sample_cloud(
        &self,
        class: usize,
        viewpoint: &Viewpoint,
        size: usize,
        rng: &mut dyn rand::Rng,
    ) -> Result<Vec<Vec<f64>>> {
        let lik = self.likelihood(class, viewpoint)?;
        let lg =
            LogisticGaussian::new(lik.mean.iter().copied().collect(), lik.cov).map_err(|e| {
                Error::invalid(
                    "classifier model",
                    format!("class {class} at {viewpoint:?}: {e}"),
                )
            })?;
        let cloud = (0..size).map(|_| lg.sample(rng)).collect();
        Ok(cloud)
    }
}

fn check_class(class: usize, m: usize) -> Result<()> {
    if class >= m {
        return Err(Error::invalid(
            "class",
            format!("class index {class} out of range for a model with {m} classes"),
        ));
    }
    Ok(())
}

/// Root-information of the simulation models (6.104): R(ψ) = 1.4 + 0.6 cos ψ.
fn root_information(psi: f64) -> f64 {
    1.4 + 0.6 * psi.cos()
}

fn scalar(mean: f64, root_information: f64) -> LogitLikelihood {
    LogitLikelihood {
        mean: DVector::from_element(1, mean),
        cov: DMatrix::from_element(1, 1, 1.0 / (root_information * root_information)),
    }
}

/// The two-class model with equal covariances, (6.103)-(6.105):
/// h_0 = ½cos 2ψ + ½, h_1 = −h_0, R_0 = R_1 = 1.4 + 0.6 cos ψ, Σ = 1/R².
/// ψ = 0: well separated, low uncertainty; ψ = ±90°: no separation;
/// ψ = 180°: separated but uncertain. Satisfies Lemma 6.3.1 (JLP exact).
#[derive(Debug, Clone, Copy, Default)]
pub struct SimEqualCov;

impl ClassifierUncertaintyModel for SimEqualCov {
    fn spec(&self) -> ClassifierModelSpec {
        ClassifierModelSpec::Analytic {
            name: "sim-equal-cov".into(),
            m: None,
        }
    }
    fn num_classes(&self) -> usize {
        2
    }
    fn likelihood(&self, class: usize, viewpoint: &Viewpoint) -> Result<LogitLikelihood> {
        check_class(class, 2)?;
        let h0 = 0.5 * (2.0 * viewpoint.psi).cos() + 0.5;
        let h = if class == 0 { h0 } else { -h0 };
        Ok(scalar(h, root_information(viewpoint.psi)))
    }
}

/// The two-class model with unequal covariances, (6.106)-(6.107):
/// h_0 = 0.3 cos 2ψ + 0.3, h_1 = −h_0, R_0 = 1.4 + 0.6 cos ψ,
/// R_1 = 1.4 − 0.6 cos ψ. Violates Lemma 6.3.1 on purpose.
#[derive(Debug, Clone, Copy, Default)]
pub struct SimUnequalCov;

impl ClassifierUncertaintyModel for SimUnequalCov {
    fn spec(&self) -> ClassifierModelSpec {
        ClassifierModelSpec::Analytic {
            name: "sim-unequal-cov".into(),
            m: None,
        }
    }
    fn num_classes(&self) -> usize {
        2
    }
    fn likelihood(&self, class: usize, viewpoint: &Viewpoint) -> Result<LogitLikelihood> {
        check_class(class, 2)?;
        let h0 = 0.3 * (2.0 * viewpoint.psi).cos() + 0.3;
        Ok(if class == 0 {
            scalar(h0, root_information(viewpoint.psi))
        } else {
            scalar(-h0, 1.4 - 0.6 * viewpoint.psi.cos())
        })
    }
}

/// An analytic m-class family with the viewpoint structure of
/// [`SimEqualCov`]: class scores s ∈ R^m with s_c = a(ψ), the others 0,
/// a(ψ) = ½cos 2ψ + ½, plus i.i.d. score noise of variance 1/(2R(ψ)²).
/// In logits (reference class m−1): h_c = a(ψ)(e_c − e_{m−1}) restricted to
/// the first m−1 entries, Σ_c = (I + 11ᵀ)/(2R(ψ)²), equal for all classes.
/// For m = 2 it coincides with [`SimEqualCov`].
#[derive(Debug, Clone, Copy)]
pub struct SimMClass {
    m: usize,
}

impl SimMClass {
    /// The family with `m ≥ 2` classes.
    pub fn new(m: usize) -> Result<Self> {
        if m < 2 {
            return Err(Error::invalid(
                "classifier_model.m",
                format!("needs m ≥ 2 classes, got {m}"),
            ));
        }
        Ok(Self { m })
    }
}

impl ClassifierUncertaintyModel for SimMClass {
    fn spec(&self) -> ClassifierModelSpec {
        ClassifierModelSpec::Analytic {
            name: "sim-mclass".into(),
            m: Some(self.m),
        }
    }
    fn num_classes(&self) -> usize {
        self.m
    }
    fn likelihood(&self, class: usize, viewpoint: &Viewpoint) -> Result<LogitLikelihood> {
        check_class(class, self.m)?;
        let d = self.m - 1;
        let a = 0.5 * (2.0 * viewpoint.psi).cos() + 0.5;
        let mean = if class == d {
            DVector::from_element(d, -a)
        } else {
            let mut v = DVector::zeros(d);
            v[class] = a;
            v
        };
        let r = root_information(viewpoint.psi);
        let cov = DMatrix::from_fn(d, d, |i, j| if i == j { 2.0 } else { 1.0 }) / (2.0 * r * r);
        Ok(LogitLikelihood { mean, cov })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simplex::logit;
    use rand::SeedableRng;

    fn vp(deg: f64) -> Viewpoint {
        Viewpoint {
            psi: deg.to_radians(),
            theta: 0.0,
        }
    }

    #[test]
    fn equal_cov_closed_values() {
        let m = SimEqualCov;
        let l = m.likelihood(0, &vp(0.0)).unwrap();
        assert!((l.mean[0] - 1.0).abs() < 1e-15 && (l.cov[(0, 0)] - 0.25).abs() < 1e-15);
        let l = m.likelihood(1, &vp(90.0)).unwrap();
        assert!(l.mean[0].abs() < 1e-15);
        assert!((l.cov[(0, 0)] - 1.0 / 1.96).abs() < 1e-12);
        let l = m.likelihood(1, &vp(180.0)).unwrap();
        assert!((l.mean[0] + 1.0).abs() < 1e-15 && (l.cov[(0, 0)] - 1.0 / 0.64).abs() < 1e-12);
        assert!(m.likelihood(2, &vp(0.0)).is_err());
    }

    #[test]
    fn unequal_cov_matches_design_note() {
        // DESIGN.md: at ψ = 0 the second model has h = 0.6, R = 2: N(0.6, 0.25).
        let l = SimUnequalCov.likelihood(0, &vp(0.0)).unwrap();
        assert!((l.mean[0] - 0.6).abs() < 1e-15 && (l.cov[(0, 0)] - 0.25).abs() < 1e-15);
        let l = SimUnequalCov.likelihood(1, &vp(0.0)).unwrap();
        assert!((l.mean[0] + 0.6).abs() < 1e-15 && (l.cov[(0, 0)] - 1.0 / 0.64).abs() < 1e-12);
    }

    #[test]
    fn mclass_with_two_classes_is_equal_cov() {
        let fam = SimMClass::new(2).unwrap();
        for deg in [0.0, 30.0, 90.0, 145.0, 180.0, -60.0] {
            for c in 0..2 {
                assert_eq!(
                    fam.likelihood(c, &vp(deg)).unwrap(),
                    SimEqualCov.likelihood(c, &vp(deg)).unwrap()
                );
            }
        }
    }

    #[test]
    fn mclass_favours_the_true_class_at_zero() {
        let fam = SimMClass::new(4).unwrap();
        for c in 0..4 {
            let l = fam.likelihood(c, &vp(0.0)).unwrap();
            let p = crate::simplex::inverse_logit(l.mean.as_slice());
            let best = (0..4).max_by(|&i, &j| p[i].total_cmp(&p[j])).unwrap();
            assert_eq!(best, c);
            assert!(l.cov.clone().cholesky().is_some());
        }
        // At 90° the means coincide: no separation.
        let a = fam.likelihood(0, &vp(90.0)).unwrap();
        let b = fam.likelihood(3, &vp(90.0)).unwrap();
        assert!((a.mean - b.mean).norm() < 1e-15);
    }

    #[test]
    fn clouds_follow_the_model() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let fam = SimMClass::new(3).unwrap();
        let view = vp(20.0);
        let cloud = fam.sample_cloud(1, &view, 20_000, &mut rng).unwrap();
        let lik = fam.likelihood(1, &view).unwrap();
        let n = cloud.len() as f64;
        let logits: Vec<Vec<f64>> = cloud.iter().map(|p| logit(p)).collect();
        for i in 0..2 {
            let mean = logits.iter().map(|l| l[i]).sum::<f64>() / n;
            let se = (lik.cov[(i, i)] / n).sqrt();
            assert!((mean - lik.mean[i]).abs() < 4.0 * se);
            for j in 0..2 {
                let mj = logits.iter().map(|l| l[j]).sum::<f64>() / n;
                let c = logits
                    .iter()
                    .map(|l| (l[i] - mean) * (l[j] - mj))
                    .sum::<f64>()
                    / (n - 1.0);
                assert!(
                    (c - lik.cov[(i, j)]).abs() < 0.05 * lik.cov[(i, i)],
                    "cov {i}{j}: {c}"
                );
            }
        }
        for p in &cloud {
            assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn specs_round_trip_and_reject_unknown() {
        for spec in [
            ClassifierModelSpec::Analytic {
                name: "sim-equal-cov".into(),
                m: None,
            },
            ClassifierModelSpec::Analytic {
                name: "sim-unequal-cov".into(),
                m: None,
            },
            ClassifierModelSpec::Analytic {
                name: "sim-mclass".into(),
                m: Some(5),
            },
        ] {
            assert_eq!(spec.build().unwrap().spec(), spec);
            let json = serde_json::to_string(&spec).unwrap();
            assert_eq!(
                serde_json::from_str::<ClassifierModelSpec>(&json).unwrap(),
                spec
            );
        }
        let bad = ClassifierModelSpec::Analytic {
            name: "nope".into(),
            m: None,
        };
        assert!(bad
            .build()
            .err()
            .unwrap()
            .to_string()
            .contains("sim-equal-cov"));
        assert!(ClassifierModelSpec::Analytic {
            name: "sim-mclass".into(),
            m: None
        }
        .build()
        .is_err());
        assert!(ClassifierModelSpec::Analytic {
            name: "sim-mclass".into(),
            m: Some(1)
        }
        .build()
        .is_err());
        assert!(ClassifierModelSpec::File {
            path: "models/x".into()
        }
        .build()
        .is_err());
    }
}
