//! The geometric factors: priors on poses and vectors, and the relative-pose
//! factor used both for odometry (x_{k−1}⁻¹ ∘ x_k) and for geometric
//! measurements of objects (x⁻¹ ∘ x^o, DESIGN.md).

use super::{Factor, Key, Linearized, Values};
use crate::geometry::Pose2;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector, Matrix3};

/// Whitening by independent sigmas: diag(1/σ).
fn sqrt_information(sigmas: &[f64; 3]) -> Matrix3<f64> {
    Matrix3::from_diagonal(&nalgebra::Vector3::new(
        1.0 / sigmas[0],
        1.0 / sigmas[1],
        1.0 / sigmas[2],
    ))
}

/// diag(1/σ)·(actual ⊖ expected), the yaw difference wrapped.
fn whitened_pose_error(whitening: &Matrix3<f64>, expected: &Pose2, actual: &Pose2) -> DVector<f64> {
    let e = whitening * nalgebra::Vector3::from(expected.local(actual));
    DVector::from_column_slice(e.as_slice())
}

fn dense(m: &Matrix3<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(3, 3, |i, j| m[(i, j)])
}

/// A Gaussian prior on a pose: r = diag(1/σ)·(x ⊖ mean), yaw wrapped.
pub struct PosePrior {
    keys: [Key; 1],
    mean: Pose2,
    whitening: Matrix3<f64>,
}

impl PosePrior {
    pub fn new(key: Key, mean: Pose2, sigmas: [f64; 3]) -> Self {
        Self {
            keys: [key],
            mean,
            whitening: sqrt_information(&sigmas),
        }
    }
}

impl Factor for PosePrior {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn linearize(&self, values: &Values) -> Result<Linearized> {
        let x = values.pose(self.keys[0])?;
        Ok(Linearized {
            residual: whitened_pose_error(&self.whitening, &self.mean, &x),
            jacobians: vec![dense(&self.whitening)],
        })
    }
}

/// A Gaussian prior N(mean, cov) on a vector: r = L⁻¹(x − mean), cov = L Lᵀ.
pub struct VectorPrior {
    keys: [Key; 1],
    mean: DVector<f64>,
    whitening: DMatrix<f64>,
}

impl VectorPrior {
    /// Errors if `cov` is not positive definite or the sizes differ.
    pub fn new(key: Key, mean: DVector<f64>, cov: DMatrix<f64>) -> Result<Self> {
        if cov.nrows() != mean.len() || cov.ncols() != mean.len() {
            return Err(Error::invalid(
                "vector prior",
                "covariance size differs from the mean's",
            ));
        }
        let l = cov
            .cholesky()
            .ok_or_else(|| Error::invalid("vector prior", "covariance is not positive definite"))?
            .l();
        let whitening = l
            .try_inverse()
            .ok_or_else(|| Error::invalid("vector prior", "covariance is singular"))?;
        Ok(Self {
            keys: [key],
            mean,
            whitening,
        })
    }
}

impl Factor for VectorPrior {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn linearize(&self, values: &Values) -> Result<Linearized> {
        let x = values.vector(self.keys[0])?;
        Ok(Linearized {
            residual: &self.whitening * (x - &self.mean),
            jacobians: vec![self.whitening.clone()],
        })
    }
}

/// A relative-pose measurement z of b seen from a: r = diag(1/σ)·(a⁻¹∘b ⊖ z).
pub struct RelativePose {
    keys: [Key; 2],
    measured: Pose2,
    whitening: Matrix3<f64>,
}

impl RelativePose {
    /// `from` sees `to` at `measured` (in `from`'s frame) with noise `sigmas`.
    pub fn new(from: Key, to: Key, measured: Pose2, sigmas: [f64; 3]) -> Self {
        Self {
            keys: [from, to],
            measured,
            whitening: sqrt_information(&sigmas),
        }
    }
}

impl Factor for RelativePose {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn linearize(&self, values: &Values) -> Result<Linearized> {
        let a = values.pose(self.keys[0])?;
        let b = values.pose(self.keys[1])?;
        let (rel, ja, jb) = a.between_with_jacobians(&b);
        Ok(Linearized {
            residual: whitened_pose_error(&self.whitening, &self.measured, &rel),
            jacobians: vec![dense(&(self.whitening * ja)), dense(&(self.whitening * jb))],
        })
    }
}

/// A dense Gaussian prior over several variables, r = U (x ⊖ x̂) with
/// Λ = UᵀU: what marginalising variables out of a graph leaves on the
/// variables that remain (the Schur complement, linearised at x̂).
pub struct GaussianPrior {
    keys: Vec<Key>,
    mean: Vec<crate::graph::Value>,
    sqrt_information: DMatrix<f64>,
    /// Λ = UᵀU, constant: the solver adds it directly.
    information: DMatrix<f64>,
}

impl GaussianPrior {
    /// The prior with information Λ (= Σ⁻¹) on the stacked `keys` around
    /// `mean`: with Λ = L Lᵀ, r = Lᵀ (x ⊖ x̂) and ‖r‖² = eᵀ Λ e.
    pub fn from_information(
        keys: Vec<Key>,
        mean: Vec<crate::graph::Value>,
        information: DMatrix<f64>,
    ) -> Result<Self> {
        let dim: usize = mean.iter().map(|v| v.dim()).sum();
        if keys.len() != mean.len() || information.nrows() != dim || information.ncols() != dim {
            return Err(Error::invalid(
                "Gaussian prior",
                "keys, means and information disagree in size",
            ));
        }
        let sym = (&information + information.transpose()) * 0.5;
        let l = sym
            .clone()
            .cholesky()
            .ok_or_else(|| {
                Error::invalid("Gaussian prior", "information is not positive definite")
            })?
            .l();
        Ok(Self {
            keys,
            mean,
            sqrt_information: l.transpose(),
            information: sym,
        })
    }

    /// The prior N(x̂, Σ) on the stacked `keys` with means `mean` (their
    /// current values) and joint covariance `cov`.
    pub fn from_covariance(
        keys: Vec<Key>,
        mean: Vec<crate::graph::Value>,
        cov: DMatrix<f64>,
    ) -> Result<Self> {
        let dim: usize = mean.iter().map(|v| v.dim()).sum();
        if keys.len() != mean.len() || cov.nrows() != dim || cov.ncols() != dim {
            return Err(Error::invalid(
                "Gaussian prior",
                "keys, means and covariance disagree in size",
            ));
        }
        // Σ = L Lᵀ ⇒ Λ = L⁻ᵀ L⁻¹, so U = L⁻¹ whitens: ‖L⁻¹ e‖² = eᵀ Λ e.
        let l = cov
            .cholesky()
            .ok_or_else(|| {
                Error::invalid(
                    "Gaussian prior",
                    "joint covariance is not positive definite",
                )
            })?
            .l();
        let sqrt_information = l
            .solve_lower_triangular(&DMatrix::identity(dim, dim))
            .ok_or_else(|| Error::invalid("Gaussian prior", "singular joint covariance"))?;
        let information = sqrt_information.tr_mul(&sqrt_information);
        Ok(Self {
            keys,
            mean,
            sqrt_information,
            information,
        })
    }
}

impl Factor for GaussianPrior {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn residual(&self, values: &Values) -> Result<DVector<f64>> {
        use crate::graph::Value;
        let mut e = Vec::with_capacity(self.sqrt_information.nrows());
        for (k, mean) in self.keys.iter().zip(&self.mean) {
            match (mean, values.get(*k)?) {
                (Value::Pose(m), Value::Pose(x)) => e.extend(m.local(x)),
                (Value::Vector(m), Value::Vector(x)) => e.extend((x - m).iter()),
                _ => {
                    return Err(Error::invalid(
                        "Gaussian prior",
                        format!("{k} changed type"),
                    ))
                }
            }
        }
        Ok(&self.sqrt_information * DVector::from_vec(e))
    }

    fn hessian(&self, values: &Values) -> Option<Result<crate::graph::Hessian>> {
        Some(self.residual(values).map(|r| crate::graph::Hessian {
            information: self.information.clone(),
            gradient: self.sqrt_information.tr_mul(&r),
            error: 0.5 * r.norm_squared(),
        }))
    }

    fn linearize(&self, values: &Values) -> Result<Linearized> {
        let residual = self.residual(values)?;
        let mut jacobians = Vec::with_capacity(self.keys.len());
        let mut offset = 0;
        for mean in &self.mean {
            let dim = mean.dim();
            jacobians.push(self.sqrt_information.columns(offset, dim).into_owned());
            offset += dim;
        }
        Ok(Linearized {
            residual,
            jacobians,
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    type TestResult = std::result::Result<(), Box<dyn std::error::Error>>;

    use super::*;
    use crate::graph::Value;
    use proptest::prelude::*;

    /// Central finite differences of a factor's residual w.r.t. each key.
    pub(crate) fn numeric_jacobians(
        factor: &dyn Factor,
        values: &Values,
    ) -> Result<Vec<DMatrix<f64>>> {
        const H: f64 = 1e-6;
        factor
            .keys()
            .iter()
            .map(|&k| {
                let dim = values.get(k)?.dim();
                let r0 = factor.residual(values)?;
                let mut j = DMatrix::zeros(r0.len(), dim);
                for i in 0..dim {
                    let mut plus = values.clone();
                    let mut minus = values.clone();
                    let mut d = vec![0.0; dim];
                    d[i] = H;
                    if let Some(v) = plus.entries.get_mut(&k) {
                        v.retract(&d);
                    }
                    d[i] = -H;
                    if let Some(v) = minus.entries.get_mut(&k) {
                        v.retract(&d);
                    }
                    let col = (factor.residual(&plus)? - factor.residual(&minus)?) / (2.0 * H);
                    j.set_column(i, &col);
                }
                Ok(j)
            })
            .collect()
    }

    pub(crate) fn assert_jacobians(
        factor: &dyn Factor,
        values: &Values,
    ) -> std::result::Result<(), TestCaseError> {
        let fail = |e: crate::Error| TestCaseError::fail(e.to_string());
        let lin = factor.linearize(values).map_err(fail)?;
        for (a, n) in lin
            .jacobians
            .iter()
            .zip(numeric_jacobians(factor, values).map_err(fail)?)
        {
            let scale = a.abs().max().max(1.0);
            prop_assert!(
                (a - &n).abs().max() <= 1e-5 * scale,
                "analytic {a} vs numeric {n}"
            );
        }
        Ok(())
    }

    fn pose() -> impl Strategy<Value = Pose2> {
        (-10.0f64..10.0, -10.0f64..10.0, -3.0f64..3.0).prop_map(|(x, y, t)| Pose2::new(x, y, t))
    }

    #[test]
    fn gaussian_prior_hessian_is_its_jacobian_product() -> TestResult {
        let keys = vec![
            Key::Robot(3),
            Key::Llambda {
                object: 2,
                version: 1,
            },
        ];
        let mean = vec![
            Value::Pose(Pose2::new(1.0, 2.0, 0.3)),
            Value::Vector(DVector::from_vec(vec![0.5, -0.5])),
        ];
        let cov = DMatrix::from_fn(5, 5, |i, j| if i == j { 1.0 + i as f64 } else { 0.2 });
        let prior = GaussianPrior::from_covariance(keys.clone(), mean, cov.clone())?;
        let mut values = Values::new();
        values.insert(keys[0], Value::Pose(Pose2::new(1.3, 1.8, 0.1)));
        values.insert(keys[1], Value::Vector(DVector::from_vec(vec![0.1, 0.2])));
        let lin = prior.linearize(&values)?;
        let j = DMatrix::from_fn(5, 5, |r, c| {
            if c < 3 {
                lin.jacobians[0][(r, c)]
            } else {
                lin.jacobians[1][(r, c - 3)]
            }
        });
        let h = prior
            .hessian(&values)
            .ok_or("the prior holds its Hessian")??;
        assert!((j.tr_mul(&j) - &h.information).abs().max() < 1e-12);
        assert!((j.tr_mul(&lin.residual) - &h.gradient).abs().max() < 1e-12);
        // Λ is the inverse of the covariance.
        assert!(
            (&h.information * &cov - DMatrix::identity(5, 5))
                .abs()
                .max()
                < 1e-10
        );
        assert_jacobians(&prior, &values).map_err(|e| e.to_string())?;
        Ok(())
    }

    proptest! {
        #[test]
        fn jacobians_match_finite_differences(a in pose(), b in pose(), z in pose(), v in prop::collection::vec(-5.0f64..5.0, 2)) {
            let mut values = Values::new();
            values.insert(Key::Robot(0), Value::Pose(a));
            values.insert(Key::Object(1), Value::Pose(b));
            values.insert(Key::Llambda { object: 1, version: 0 }, Value::Vector(DVector::from_vec(v)));
            assert_jacobians(&PosePrior::new(Key::Robot(0), z, [0.1, 0.2, 0.05]), &values)?;
            assert_jacobians(&RelativePose::new(Key::Robot(0), Key::Object(1), z, [0.1, 0.2, 0.05]), &values)?;
            let cov = DMatrix::from_row_slice(2, 2, &[2.0, 0.3, 0.3, 1.0]);
            let prior = VectorPrior::new(Key::Llambda { object: 1, version: 0 }, DVector::from_vec(vec![0.5, -1.0]), cov).map_err(|e| TestCaseError::fail(e.to_string()))?;
            assert_jacobians(&prior, &values)?;
        }
    }
}
