//! The analytic models of the thesis' simulation section.

use super::{ClassifierModelSpec, ClassifierUncertaintyModel, LogitLikelihood};
use crate::math::geometry::Viewpoint;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};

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

/// The most classes of the m-class family: beyond it the logistic-Gaussian
/// quadrature of the reports and rewards is out of reach anyway.
pub const MAX_CLASSES: usize = 64;

impl SimMClass {
    /// The family with `2 ≤ m ≤ MAX_CLASSES` classes.
    pub fn new(m: usize) -> Result<Self> {
        if !(2..=MAX_CLASSES).contains(&m) {
            return Err(Error::invalid(
                "classifier_model.m",
                format!("needs 2 ≤ m ≤ {MAX_CLASSES} classes, got {m}"),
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
    use crate::math::simplex::logit;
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
        // docs/design.md#analytic-models: at ψ = 0 the second model has h = 0.6, R = 2: N(0.6, 0.25).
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
            let p = crate::math::simplex::inverse_logit(l.mean.as_slice());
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
