//! The factor trait: a term ½‖r(x)‖² of the negative log-posterior that knows
//! its variables, its whitened residual and the residual's Jacobians.

use super::{Key, Values};
use crate::Result;
use nalgebra::{DMatrix, DVector};

/// A linearised factor: whitened residual r and ∂r/∂(each key).
#[derive(Debug, Clone)]
pub struct Linearized {
    pub residual: DVector<f64>,
    pub jacobians: Vec<DMatrix<f64>>,
}

/// A factor: a term ½‖r(x)‖² of the negative log-posterior, r whitened.
pub trait Factor: Send + Sync {
    /// The variables, in the order of [`Linearized::jacobians`].
    fn keys(&self) -> &[Key];
    /// The whitened residual and its Jacobians at `values`.
    fn linearize(&self, values: &Values) -> Result<Linearized>;
    /// The whitened residual alone (defaults to [`Factor::linearize`]).
    fn residual(&self, values: &Values) -> Result<DVector<f64>> {
        Ok(self.linearize(values)?.residual)
    }
    /// The factor's own contribution (JᵀJ, Jᵀr, ½‖r‖²) to the normal
    /// equations, for factors that hold it directly (GTSAM's
    /// HessianFactor); `None` lets the solver form it from [`Factor::linearize`].
    fn hessian(&self, _values: &Values) -> Option<Result<Hessian>> {
        None
    }
}

/// A factor's contribution to the normal equations over its stacked keys.
#[derive(Debug, Clone)]
pub struct Hessian {
    pub information: DMatrix<f64>,
    pub gradient: DVector<f64>,
    pub error: f64,
}
