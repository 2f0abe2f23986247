//! The joint Gaussian prior over several variables (what marginalisation
//! leaves behind).

use crate::graph::{Factor, Key, Linearized, Values};
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};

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
                Error::numerical("Gaussian prior", "information is not positive definite")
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
                Error::numerical(
                    "Gaussian prior",
                    "joint covariance is not positive definite",
                )
            })?
            .l();
        let sqrt_information = l
            .solve_lower_triangular(&DMatrix::identity(dim, dim))
            .ok_or_else(|| Error::numerical("Gaussian prior", "singular joint covariance"))?;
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
