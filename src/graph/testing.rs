//! The shared Jacobian check for factors (public, so that every factor's
//! tests, in the crate and outside it, use the same one): analytic
//! Jacobians against central finite differences of the residual, stepping
//! each variable by [`crate::graph::Value::retract`].

use super::{Factor, Values};
use crate::Result;
use nalgebra::DMatrix;

/// Finite-difference step.
pub const STEP: f64 = 1e-6;
/// Largest allowed |analytic − numeric|, relative to max(1, max |analytic|).
pub const TOLERANCE: f64 = 1e-5;

/// Central finite differences of `factor`'s residual w.r.t. each of its keys.
pub fn numeric_jacobians(factor: &dyn Factor, values: &Values) -> Result<Vec<DMatrix<f64>>> {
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
                d[i] = STEP;
                if let Some(v) = plus.entries.get_mut(&k) {
                    v.retract(&d);
                }
                d[i] = -STEP;
                if let Some(v) = minus.entries.get_mut(&k) {
                    v.retract(&d);
                }
                let col = (factor.residual(&plus)? - factor.residual(&minus)?) / (2.0 * STEP);
                j.set_column(i, &col);
            }
            Ok(j)
        })
        .collect()
}

/// Why a Jacobian check failed.
#[derive(Debug, thiserror::Error)]
pub enum JacobianError {
    /// The analytic Jacobian disagrees with finite differences.
    #[error("Jacobian {index} of the factor: analytic {analytic} vs numeric {numeric}")]
    Mismatch {
        index: usize,
        analytic: DMatrix<f64>,
        numeric: DMatrix<f64>,
    },
    /// The factor could not be evaluated.
    #[error(transparent)]
    Factor(#[from] crate::Error),
}

/// Checks every Jacobian of `factor` at `values` against finite differences
/// within [`TOLERANCE`].
pub fn assert_jacobians(
    factor: &dyn Factor,
    values: &Values,
) -> std::result::Result<(), JacobianError> {
    let lin = factor.linearize(values)?;
    for (index, (a, n)) in lin
        .jacobians
        .iter()
        .zip(numeric_jacobians(factor, values)?)
        .enumerate()
    {
        let scale = a.abs().max().max(1.0);
        if (a - &n).abs().max() > TOLERANCE * scale {
            return Err(JacobianError::Mismatch {
                index,
                analytic: a.clone(),
                numeric: n,
            });
        }
    }
    Ok(())
}
