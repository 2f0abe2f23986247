//! The semantic measurement as the beliefs use it, for every
//! [`SemanticModel`]: its factor over (x, x^o) (6.15)/(3.10), ln N of a
//! measurement, the law of the viewpoint ψ under a pose belief, and the
//! weight integral of a semantic measurement over that law ((6.23), (3.17)).

use crate::beliefs::jlp::viewpoint_jacobians;
use crate::graph::{Factor, Key, Linearized, Values};
use crate::math::geometry::{relative_pose, Pose2, Viewpoint};
use crate::math::simplex::quadrature::gauss_hermite;
use crate::models::SemanticModel;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;

/// The semantic factor of one observation under class `class`:
/// r = L_c(ψ)⁻¹ (z^sem − h_c(ψ)) with L_c L_cᵀ = Σ_c(ψ), over (x, x^o)
/// ((6.15) in logit space, (3.2) in probability space).
pub struct SemanticFactor {
    keys: [Key; 2],
    measurement: DVector<f64>,
    class: usize,
    model: Arc<dyn SemanticModel>,
}

impl SemanticFactor {
    /// `robot` and `object` keys; the observed z^sem.
    pub fn new(
        robot: Key,
        object: Key,
        measurement: DVector<f64>,
        class: usize,
        model: Arc<dyn SemanticModel>,
    ) -> Self {
        Self {
            keys: [robot, object],
            measurement,
            class,
            model,
        }
    }

    fn residual_at(&self, viewpoint: &Viewpoint) -> Result<DVector<f64>> {
        let lik = self.model.likelihood(self.class, viewpoint)?;
        let l = lik
            .cov
            .cholesky()
            .ok_or_else(|| Error::numerical("semantic factor", "Σ_c is not positive definite"))?;
        l.l()
            .solve_lower_triangular(&(&self.measurement - lik.mean))
            .ok_or_else(|| Error::numerical("semantic factor", "singular Σ_c"))
    }
}

impl Factor for SemanticFactor {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn linearize(&self, values: &Values) -> Result<Linearized> {
        let robot = values.pose(self.keys[0])?;
        let object = values.pose(self.keys[1])?;
        let vp = Viewpoint::from_relative_pose(&relative_pose(&object, &robot), 0.0);
        let residual = self.residual_at(&vp)?;
        let (j_robot, j_object) =
            viewpoint_jacobians(&robot, &object, &vp, |v| self.residual_at(v))?;
        Ok(Linearized {
            residual,
            jacobians: vec![j_robot, j_object],
        })
    }
    fn residual(&self, values: &Values) -> Result<DVector<f64>> {
        let robot = values.pose(self.keys[0])?;
        let object = values.pose(self.keys[1])?;
        self.residual_at(&Viewpoint::from_relative_pose(
            &relative_pose(&object, &robot),
            0.0,
        ))
    }
}

/// ln N(x; μ, Σ).
pub fn ln_normal(x: &DVector<f64>, mean: &DVector<f64>, cov: DMatrix<f64>) -> Result<f64> {
    let d = x.len() as f64;
    let chol = cov
        .cholesky()
        .ok_or_else(|| Error::numerical("classifier model", "Σ_c is not positive definite"))?;
    let l = chol.l();
    let z = l
        .solve_lower_triangular(&(x - mean))
        .ok_or_else(|| Error::numerical("classifier model", "singular Σ_c"))?;
    let ln_det: f64 = l.diagonal().iter().map(|v| v.ln()).sum::<f64>() * 2.0;
    Ok(-0.5 * (z.norm_squared() + ln_det + d * (2.0 * std::f64::consts::PI).ln()))
}

/// ln P(z^sem | c, x, x^o) at the poses (3.2).
pub fn ln_semantic_likelihood(
    model: &dyn SemanticModel,
    class: usize,
    measurement: &DVector<f64>,
    robot: &Pose2,
    object: &Pose2,
) -> Result<f64> {
    let vp = Viewpoint::from_relative_pose(&relative_pose(object, robot), 0.0);
    let lik = model.likelihood(class, &vp)?;
    ln_normal(measurement, &lik.mean, lik.cov)
}

/// ln ∫ N(z; h_c(ψ), Σ_c(ψ)) N(ψ; ψ̂, s²) dψ by Gauss–Hermite on `nodes`
/// nodes (the weight integral of (6.23) and (3.17), with ψ's law linearised).
pub fn ln_semantic_evidence(
    model: &dyn SemanticModel,
    class: usize,
    measurement: &DVector<f64>,
    psi_mean: f64,
    psi_variance: f64,
    nodes: usize,
) -> Result<f64> {
    let s = psi_variance.max(0.0).sqrt();
    let rule = gauss_hermite(if s > 0.0 { nodes.max(1) } else { 1 });
    let mut terms = Vec::with_capacity(rule.nodes.len());
    for (&z, &w) in rule.nodes.iter().zip(&rule.weights) {
        let vp = Viewpoint {
            psi: crate::math::geometry::wrap_angle(psi_mean + s * z),
            theta: 0.0,
        };
        let lik = model.likelihood(class, &vp)?;
        terms.push(w.ln() + ln_normal(measurement, &lik.mean, lik.cov)?);
    }
    Ok(crate::beliefs::pruning::log_sum_exp(&terms))
}

/// ψ̂ and the linearised variance J P Jᵀ of ψ(x^o⁻¹ ∘ x) under a joint
/// Gaussian of (x, x^o) with covariance `joint` (robot rows first).
pub fn psi_marginal(robot: &Pose2, object: &Pose2, joint: &DMatrix<f64>) -> (f64, f64) {
    let vp = Viewpoint::from_relative_pose(&relative_pose(object, robot), 0.0);
    let (g_object, g_robot) = Viewpoint::psi_jacobians(object, robot);
    let j = DVector::from_iterator(6, g_robot.iter().chain(g_object.iter()).copied());
    (vp.psi, (j.transpose() * joint * &j)[(0, 0)])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::{LogitSpace, SimEqualCov};
    use crate::TestResult;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// The weight integral against dense sampling of the 6-D pose marginal.
    #[test]
    fn weight_integral_matches_dense_sampling() -> TestResult {
        let model = LogitSpace(Arc::new(SimEqualCov));
        let robot = Pose2::new(0.0, 0.0, 0.1);
        let object = Pose2::new(4.0, 1.5, 2.2);
        let sigmas = [0.15, 0.15, 0.05, 0.3, 0.3, 0.08];
        let mut joint =
            DMatrix::from_diagonal(&DVector::from_iterator(6, sigmas.iter().map(|s| s * s)));
        joint[(0, 3)] = 0.01;
        joint[(3, 0)] = 0.01;
        let (psi, variance) = psi_marginal(&robot, &object, &joint);
        assert!(
            variance > 1e-3,
            "the test needs real ψ uncertainty: {variance}"
        );
        let chol = joint.clone().cholesky().ok_or("cholesky() is None")?.l();
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for (class, lg) in [(0usize, 0.4), (1, -0.2), (0, 1.1)] {
            let lg = DVector::from_element(1, lg);
            let n = 200_000;
            let (mut sum, mut sum_sq) = (0.0, 0.0);
            for _ in 0..n {
                let z = DVector::from_fn(6, |_, _| StandardNormal.sample(&mut rng));
                let d = &chol * z;
                let r = robot.retract(&[d[0], d[1], d[2]]);
                let o = object.retract(&[d[3], d[4], d[5]]);
                let vp = Viewpoint::from_relative_pose(&relative_pose(&o, &r), 0.0);
                let lik = model.likelihood(class, &vp)?;
                let v = ln_normal(&lg, &lik.mean, lik.cov)?.exp();
                sum += v;
                sum_sq += v * v;
            }
            let mean = sum / n as f64;
            let se = ((sum_sq / n as f64 - mean * mean) / n as f64).sqrt();
            let quadrature = ln_semantic_evidence(&model, class, &lg, psi, variance, 16)?.exp();
            eprintln!(
                "class {class}: quadrature {quadrature:.6}, sampling {mean:.6} ± {se:.1e} (ψ σ = {:.3} rad)",
                variance.sqrt()
            );
            assert!(
                (quadrature - mean).abs() < 4.0 * se,
                "class {class}: {quadrature} vs {mean} ± {se}"
            );
        }
        Ok(())
    }

    proptest::proptest! {
        /// The semantic factor's pose Jacobians (through ψ) against finite
        /// differences, for a 2-class and a 3-class model.
        #[test]
        fn semantic_jacobians_match_finite_differences(
            rx in -5.0f64..5.0, ry in -5.0f64..5.0, rt in -3.0f64..3.0,
            ox in 6.0f64..9.0, oy in -3.0f64..3.0, ot in -3.0f64..3.0,
            g0 in -2.0f64..2.0, g1 in -2.0f64..2.0, class in 0usize..2,
        ) {
            use crate::graph::testing::assert_jacobians;
            use crate::graph::Value;
            let (robot, object) = (Key::Robot(1), Key::Object(1));
            let mut values = Values::new();
            values.insert(robot, Value::Pose(Pose2::new(rx, ry, rt)));
            values.insert(object, Value::Pose(Pose2::new(ox, oy, ot)));
            let two = SemanticFactor::new(robot, object, DVector::from_element(1, g0), class, Arc::new(LogitSpace(Arc::new(SimEqualCov))));
            assert_jacobians(&two, &values)?;
            let three = crate::models::SimMClass::new(3).map_err(|e| proptest::test_runner::TestCaseError::fail(e.to_string()))?;
            let three = SemanticFactor::new(robot, object, DVector::from_vec(vec![g0, g1]), class, Arc::new(LogitSpace(Arc::new(three))));
            assert_jacobians(&three, &values)?;
        }
    }
}
