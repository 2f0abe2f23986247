//! What a learned classifier uncertainty model's networks are, apart from
//! any framework: the viewpoint encoding, the layer widths and nonlinearity
//! stored in the manifest, and the packing of the Cholesky factor. The
//! training (burn, `network`) and the f64 evaluation (`dense`) share it.

use crate::math::geometry::Viewpoint;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// The viewpoint encoding fed to every network: ψ enters periodically so
/// the model is continuous at ±180°.
pub const INPUT_ENCODING: &str = "cos-psi,sin-psi,theta";

/// Width of the encoded input.
pub const INPUT_WIDTH: usize = 3;

/// The encoded input of one viewpoint.
pub fn encode(viewpoint: &Viewpoint) -> [f64; INPUT_WIDTH] {
    [viewpoint.psi.cos(), viewpoint.psi.sin(), viewpoint.theta]
}

/// Hidden-layer nonlinearity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    Tanh,
    Relu,
}

impl Activation {
    pub(crate) fn apply_f64(self, x: f64) -> f64 {
        match self {
            Activation::Tanh => x.tanh(),
            Activation::Relu => x.max(0.0),
        }
    }
}

/// The shape of the networks, stored in the manifest so a model can be
/// rebuilt before its weights are loaded.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Architecture {
    /// Number of classes m (2m networks).
    pub classes: usize,
    /// Widths of the hidden layers, the same for every network.
    pub hidden: Vec<usize>,
    pub activation: Activation,
}

/// The widest hidden layer a model may have, and the most hidden layers: a
/// bound that turns an absurd width into an error rather than an aborted
/// allocation (2m networks of this size stay below a few GB).
pub const MAX_HIDDEN_WIDTH: usize = 4096;
pub const MAX_HIDDEN_LAYERS: usize = 16;

impl Architecture {
    /// Checks the hidden widths: 1 to [`MAX_HIDDEN_LAYERS`] layers of 1 to
    /// [`MAX_HIDDEN_WIDTH`]; `field` names them in the error.
    pub fn check_hidden(hidden: &[usize], field: &str) -> Result<()> {
        if hidden.is_empty()
            || hidden.len() > MAX_HIDDEN_LAYERS
            || hidden.iter().any(|w| !(1..=MAX_HIDDEN_WIDTH).contains(w))
        {
            return Err(Error::invalid(
                field,
                format!(
                    "{hidden:?}: expected 1 to {MAX_HIDDEN_LAYERS} layers, each of width 1 to {MAX_HIDDEN_WIDTH}"
                ),
            ));
        }
        Ok(())
    }

    /// Logit dimensions d = m − 1 (the width of h_c).
    pub fn logit_dim(&self) -> usize {
        self.classes.saturating_sub(1)
    }

    /// Entries of the Cholesky factor, d(d+1)/2 (the width of the Σ_c output).
    pub fn cholesky_len(&self) -> usize {
        let d = self.logit_dim();
        d * (d + 1) / 2
    }
}

/// Index of L[i][j] (i ≥ j) in the Σ network's output.
pub fn tril_index(i: usize, j: usize) -> usize {
    i * (i + 1) / 2 + j
}

impl Architecture {
    /// Widths of one network's layers, input to output: the encoded
    /// viewpoint, the hidden layers, then `outputs`.
    pub fn widths(&self, outputs: usize) -> Vec<usize> {
        let mut w = vec![INPUT_WIDTH];
        w.extend(&self.hidden);
        w.push(outputs);
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoding_is_continuous_at_the_back() {
        let a = encode(&Viewpoint {
            psi: std::f64::consts::PI - 1e-9,
            theta: 0.2,
        });
        let b = encode(&Viewpoint {
            psi: -std::f64::consts::PI + 1e-9,
            theta: 0.2,
        });
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-8);
        }
    }
}
