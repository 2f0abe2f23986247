//! The Gaussian prior on a vector (an l-λ node).

use crate::graph::{Factor, Key, Linearized, Values};
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};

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
            .ok_or_else(|| Error::numerical("vector prior", "covariance is not positive definite"))?
            .l();
        let whitening = l
            .try_inverse()
            .ok_or_else(|| Error::numerical("vector prior", "covariance is singular"))?;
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
