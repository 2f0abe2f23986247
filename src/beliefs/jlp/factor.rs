//! The Joint Lambda Pose (JLP) factor (thesis Sec. 3.C): under Lemma 6.3.1
//! (equal class covariances) the log-likelihood-ratio vector of a semantic
//! measurement is affine in the logit, lL = Φ lγ − φ/2 (6.45), so the
//! posterior logit evolves as lλ_k = lλ_{k−1} + Φ lγ_k − φ/2 (6.48) and the
//! classifier's cloud {lγ_k} enters as the Gaussian factor (6.49)
//! N(lλ_k; lλ_{k−1} + Φ E(lγ_k) − φ/2, Φ Σ(lγ_k) Φᵀ + εI) over
//! (lλ_k, lλ_{k−1}, x, x^o), Φ and φ depending on the viewpoint ψ of x_rel.

use crate::graph::{Factor, Key, Linearized, Values};
use crate::math::geometry::{relative_pose, Pose2, Viewpoint};
use crate::models::{class_informations, ClassifierUncertaintyModel};
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;

/// Φ (6.46) and φ (6.47) of the classifier uncertainty model at a viewpoint:
/// row i of Φ is h_iᵀΣ_i⁻¹ − h_{m−1}ᵀΣ_{m−1}⁻¹, φ_i = h_iᵀΣ_i⁻¹h_i − h_{m−1}ᵀΣ_{m−1}⁻¹h_{m−1}
/// (the last class is the reference, docs/design.md#logits).
pub fn phi(
    model: &dyn ClassifierUncertaintyModel,
    viewpoint: &Viewpoint,
) -> Result<(DMatrix<f64>, DVector<f64>)> {
    let m = model.num_classes();
    let d = m - 1;
    let mut rows = Vec::with_capacity(m);
    let mut quad = Vec::with_capacity(m);
    for c in 0..m {
        let lik = model.likelihood(c, viewpoint)?;
        let info = lik.cov.clone().try_inverse().ok_or_else(|| {
            Error::numerical(
                "classifier model",
                format!("Σ_{c} is singular at ψ = {}", viewpoint.psi),
            )
        })?;
        let row = &info * &lik.mean; // Σ_c⁻¹ h_c (Σ symmetric)
        quad.push(lik.mean.dot(&row));
        rows.push(row);
    }
    let big_phi = DMatrix::from_fn(d, d, |i, j| rows[i][j] - rows[d][j]);
    let small_phi = DVector::from_fn(d, |i, _| quad[i] - quad[d]);
    Ok((big_phi, small_phi))
}

/// JLP's approximation monitor (`jlp_gap` of the posterior log): the largest
/// ‖Σ_i⁻¹ − Σ_j⁻¹‖_F over all class pairs at the viewpoint; 0 when Lemma 6.3.1
/// holds and JLP is exact. (Compare
/// [`crate::models::learned::evaluate::reference_information_gap`], which
/// measures each class against the reference class only.)
pub fn pairwise_information_gap(
    model: &dyn ClassifierUncertaintyModel,
    viewpoint: &Viewpoint,
) -> Result<f64> {
    let infos = class_informations(model, viewpoint)?;
    let mut gap: f64 = 0.0;
    for i in 0..infos.len() {
        for j in 0..i {
            gap = gap.max((&infos[i] - &infos[j]).norm());
        }
    }
    Ok(gap)
}

/// The JLP factor (6.49) over (lλ_k, lλ_{k−1}, x, x^o).
///
/// Residual r = L⁻¹ (lλ_k − lλ_{k−1} − Φ E(lγ) + φ/2) with L Lᵀ = Φ Σ(lγ) Φᵀ + εI,
/// both Φ, φ and L depending on ψ(x^o⁻¹ ∘ x). The Jacobians w.r.t. the l-λ
/// nodes are ±L⁻¹. W.r.t. the poses, r depends on them only through ψ:
/// ∂r/∂pose = (∂r/∂ψ)(∂ψ/∂pose), where ∂r/∂ψ — which carries both the
/// change of the mean and the change of the whitening L⁻¹(ψ) — is a central
/// difference in ψ of the model (the model trait gives values, not
/// derivatives), and ∂ψ/∂pose is analytic ([`Viewpoint::psi_jacobians`]).
/// As in GTSAM, the ½ ln|Φ Σ Φᵀ + εI| term that a pose-dependent covariance
/// adds to the negative log-likelihood is not part of the least-squares
/// objective.
pub struct JlpFactor {
    keys: [Key; 4],
    mean_logit_gamma: DVector<f64>,
    cov_logit_gamma: DMatrix<f64>,
    model: Arc<dyn ClassifierUncertaintyModel>,
    epsilon: f64,
}

/// Step in ψ of the central difference of ∂r/∂ψ (radians).
const PSI_STEP: f64 = 1e-6;

/// ∂r/∂(robot pose) and ∂r/∂(object pose) of a residual that depends on the
/// poses only through the viewpoint ψ of x_rel (the JLP and semantic
/// factors): ∂r/∂ψ by a central difference of `residual` in ψ — a
/// classifier model gives values, not derivatives — chained with the
/// analytic ∂ψ/∂pose ([`Viewpoint::psi_jacobians`]).
pub(crate) fn viewpoint_jacobians(
    robot: &Pose2,
    object: &Pose2,
    viewpoint: &Viewpoint,
    residual: impl Fn(&Viewpoint) -> Result<DVector<f64>>,
) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let shifted = |dpsi: f64| Viewpoint {
        psi: crate::math::geometry::wrap_angle(viewpoint.psi + dpsi),
        theta: viewpoint.theta,
    };
    let dr_dpsi =
        (residual(&shifted(PSI_STEP))? - residual(&shifted(-PSI_STEP))?) / (2.0 * PSI_STEP);
    let (g_object, g_robot) = Viewpoint::psi_jacobians(object, robot);
    let d = dr_dpsi.len();
    Ok((
        DMatrix::from_fn(d, 3, |i, j| dr_dpsi[i] * g_robot[j]),
        DMatrix::from_fn(d, 3, |i, j| dr_dpsi[i] * g_object[j]),
    ))
}

impl JlpFactor {
    /// `llambda`, `previous`, `robot`, `object` keys; the cloud's logit mean
    /// and covariance (m − 1 entries); the model; the regulariser ε > 0.
    pub fn new(
        keys: [Key; 4],
        mean_logit_gamma: DVector<f64>,
        cov_logit_gamma: DMatrix<f64>,
        model: Arc<dyn ClassifierUncertaintyModel>,
        epsilon: f64,
    ) -> Result<Self> {
        let d = model.num_classes() - 1;
        if mean_logit_gamma.len() != d
            || cov_logit_gamma.nrows() != d
            || cov_logit_gamma.ncols() != d
        {
            return Err(Error::invalid(
                "JLP factor",
                format!("the cloud's logit statistics must have {d} entries (m − 1 for the model's m classes)"),
            ));
        }
        Ok(Self {
            keys,
            mean_logit_gamma,
            cov_logit_gamma,
            model,
            epsilon,
        })
    }

    /// The predicted increment Φ E(lγ) − φ/2 and the Cholesky factor L of
    /// its covariance at viewpoint ψ.
    pub fn increment(&self, viewpoint: &Viewpoint) -> Result<(DVector<f64>, DMatrix<f64>)> {
        let (big_phi, small_phi) = phi(self.model.as_ref(), viewpoint)?;
        let mean = &big_phi * &self.mean_logit_gamma - small_phi * 0.5;
        let d = mean.len();
        let cov = &big_phi * &self.cov_logit_gamma * big_phi.transpose()
            + DMatrix::identity(d, d) * self.epsilon;
        let l = cov
            .cholesky()
            .ok_or_else(|| {
                Error::numerical("JLP factor", "Φ Σ(lγ) Φᵀ + εI is not positive definite")
            })?
            .l();
        Ok((mean, l))
    }

    fn residual_at(
        &self,
        difference: &DVector<f64>,
        viewpoint: &Viewpoint,
    ) -> Result<(DVector<f64>, DMatrix<f64>)> {
        let (mean, l) = self.increment(viewpoint)?;
        let r = l
            .solve_lower_triangular(&(difference - mean))
            .ok_or_else(|| Error::numerical("JLP factor", "singular whitening"))?;
        Ok((r, l))
    }

    fn viewpoint(robot: &Pose2, object: &Pose2) -> Viewpoint {
        Viewpoint::from_relative_pose(&relative_pose(object, robot), 0.0)
    }
}

impl Factor for JlpFactor {
    fn keys(&self) -> &[Key] {
        &self.keys
    }

    fn linearize(&self, values: &Values) -> Result<Linearized> {
        let current = values.vector(self.keys[0])?;
        let previous = values.vector(self.keys[1])?;
        let robot = values.pose(self.keys[2])?;
        let object = values.pose(self.keys[3])?;
        let difference = current - previous;
        let vp = Self::viewpoint(&robot, &object);
        let (r, l) = self.residual_at(&difference, &vp)?;
        let d = r.len();
        let l_inv = l
            .solve_lower_triangular(&DMatrix::identity(d, d))
            .ok_or_else(|| Error::numerical("JLP factor", "singular whitening"))?;
        let (j_robot, j_object) = viewpoint_jacobians(&robot, &object, &vp, |v| {
            Ok(self.residual_at(&difference, v)?.0)
        })?;
        Ok(Linearized {
            residual: r,
            jacobians: vec![l_inv.clone(), -l_inv, j_robot, j_object],
        })
    }

    fn residual(&self, values: &Values) -> Result<DVector<f64>> {
        let difference = values.vector(self.keys[0])? - values.vector(self.keys[1])?;
        let vp = Self::viewpoint(&values.pose(self.keys[2])?, &values.pose(self.keys[3])?);
        Ok(self.residual_at(&difference, &vp)?.0)
    }
}

#[cfg(test)]
mod tests {
    use crate::TestResult;

    use super::*;
    use crate::graph::testing::assert_jacobians;
    use crate::graph::Value;
    use crate::models::{SimEqualCov, SimMClass, SimUnequalCov};
    use proptest::prelude::*;

    /// The two gap monitors: the pairwise one bounds the reference one from
    /// above and by twice it from below (triangle inequality), equal for
    /// m = 2; `sim-unequal-cov` has the closed form |R₀² − R₁²| = 3.36 |cos ψ|.
    #[test]
    fn the_two_gaps_bound_each_other() -> TestResult {
        use crate::models::learned::evaluate::reference_information_gap;
        use crate::models::{ClassifierModelSpec, LogitLikelihood};
        /// Three classes, each with its own Σ_c = (1 + c + cos²ψ) · [[1, ρ_c], [ρ_c, 1]].
        struct Unequal;
        impl ClassifierUncertaintyModel for Unequal {
            fn spec(&self) -> ClassifierModelSpec {
                ClassifierModelSpec::Analytic {
                    name: "test-unequal".into(),
                    m: Some(3),
                }
            }
            fn num_classes(&self) -> usize {
                3
            }
            fn likelihood(&self, c: usize, vp: &Viewpoint) -> Result<LogitLikelihood> {
                let (scale, rho) = (1.0 + c as f64 + vp.psi.cos().powi(2), 0.3 * c as f64 - 0.2);
                Ok(LogitLikelihood {
                    mean: DVector::zeros(2),
                    cov: DMatrix::from_row_slice(2, 2, &[scale, scale * rho, scale * rho, scale]),
                })
            }
        }
        let three = Unequal;
        for k in 0..24 {
            let vp = Viewpoint {
                psi: -3.0 + 0.25 * f64::from(k),
                theta: 0.0,
            };
            let (p, r) = (
                pairwise_information_gap(&SimUnequalCov, &vp)?,
                reference_information_gap(&SimUnequalCov, &vp)?,
            );
            assert!((p - r).abs() < 1e-12 && (p - 3.36 * vp.psi.cos().abs()).abs() < 1e-9);
            let (p, r) = (
                pairwise_information_gap(&three, &vp)?,
                reference_information_gap(&three, &vp)?,
            );
            assert!(
                r > 0.1 && r <= p + 1e-12 && p <= 2.0 * r + 1e-12,
                "{p} vs {r}"
            );
        }
        Ok(())
    }

    #[test]
    fn phi_is_the_log_likelihood_ratio() -> TestResult {
        // With equal covariances, Φ lγ − φ/2 equals ln N(lγ; h_i, Σ) − ln N(lγ; h_{m−1}, Σ) (6.43)-(6.45).
        let model = SimMClass::new(4)?;
        let vp = Viewpoint {
            psi: 0.4,
            theta: 0.0,
        };
        let (big, small) = phi(&model, &vp)?;
        let lgamma = DVector::from_vec(vec![0.3, -1.2, 0.8]);
        let ln_n = |c: usize| -> std::result::Result<f64, Box<dyn std::error::Error>> {
            let lik = model.likelihood(c, &vp)?;
            let e = &lgamma - &lik.mean;
            let info = lik
                .cov
                .clone()
                .try_inverse()
                .ok_or("try_inverse() is None")?;
            Ok(-0.5 * (e.transpose() * &info * &e)[0] - 0.5 * lik.cov.determinant().ln())
        };
        let lhs = &big * &lgamma - &small * 0.5;
        for i in 0..3 {
            assert!((lhs[i] - (ln_n(i)? - ln_n(3)?)).abs() < 1e-12, "{i}");
        }
        assert!(pairwise_information_gap(&model, &vp)? < 1e-12);
        assert!(
            pairwise_information_gap(
                &SimUnequalCov,
                &Viewpoint {
                    psi: 0.0,
                    theta: 0.0
                }
            )? > 1.0
        );
        Ok(())
    }

    proptest! {
        #[test]
        fn jlp_jacobians_match_finite_differences(
            rx in -5.0f64..5.0, ry in -5.0f64..5.0, rt in -3.0f64..3.0,
            ox in 6.0f64..9.0, oy in -3.0f64..3.0, ot in -3.0f64..3.0,
            l0 in -3.0f64..3.0, l1 in -3.0f64..3.0, g in -2.0f64..2.0,
        ) {
            let keys = [Key::Llambda { object: 1, version: 1 }, Key::Llambda { object: 1, version: 0 }, Key::Robot(1), Key::Object(1)];
            let factor = JlpFactor::new(keys, DVector::from_element(1, g), DMatrix::from_element(1, 1, 0.3), Arc::new(SimEqualCov), 1e-6).map_err(|e| TestCaseError::fail(e.to_string()))?;
            let mut values = Values::new();
            values.insert(keys[0], Value::Vector(DVector::from_element(1, l0)));
            values.insert(keys[1], Value::Vector(DVector::from_element(1, l1)));
            values.insert(keys[2], Value::Pose(Pose2::new(rx, ry, rt)));
            values.insert(keys[3], Value::Pose(Pose2::new(ox, oy, ot)));
            assert_jacobians(&factor, &values)?;
        }
    }
}
