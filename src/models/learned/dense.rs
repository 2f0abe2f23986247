//! The trained networks evaluated directly in f64, without burn: the
//! reference against which the fast grid of the model folder (`store`) is checked,
//! and the source of its nodes.

use super::network::{encode, tril_index, Activation, Architecture, UncertaintyNetworks};
use crate::math::geometry::Viewpoint;
use crate::{Error, Result};
use burn::module::Param;
use burn::nn::Linear;
use burn::tensor::Tensor;
use nalgebra::{DMatrix, DVector};

/// One affine layer, y = b + xW, W row-major [inputs][outputs].
#[derive(Debug, Clone, PartialEq)]
struct DenseLayer {
    inputs: usize,
    outputs: usize,
    weight: Vec<f64>,
    bias: Vec<f64>,
}

/// A fully connected network in plain f64.
#[derive(Debug, Clone, PartialEq)]
struct DenseMlp {
    layers: Vec<DenseLayer>,
}

fn values<const D: usize>(p: &Param<Tensor<D>>, what: &str) -> Result<Vec<f64>> {
    p.val()
        .into_data()
        .try_to_vec::<f32>()
        .map(|v| v.into_iter().map(f64::from).collect())
        .map_err(|e| Error::invalid(what, format!("cannot read the weights: {e:?}")))
}

impl DenseLayer {
    fn from_linear(layer: &Linear, what: &str) -> Result<Self> {
        let [inputs, outputs] = layer.weight.val().dims();
        let weight = values(&layer.weight, what)?;
        let bias = match &layer.bias {
            Some(b) => values(b, what)?,
            None => vec![0.0; outputs],
        };
        if weight.len() != inputs * outputs || bias.len() != outputs {
            return Err(Error::invalid(what, "weight and bias sizes disagree"));
        }
        if let Some(v) = weight.iter().chain(&bias).find(|v| !v.is_finite()) {
            return Err(Error::invalid(
                what,
                format!("holds the non-finite weight {v}: the weights file is corrupt"),
            ));
        }
        Ok(Self {
            inputs,
            outputs,
            weight,
            bias,
        })
    }
}

impl DenseMlp {
    fn forward(&self, input: &[f64], activation: Activation, out: &mut Vec<f64>) {
        let mut x: Vec<f64> = input.to_vec();
        let last = self.layers.len().saturating_sub(1);
        for (k, layer) in self.layers.iter().enumerate() {
            let mut y = layer.bias.clone();
            for (i, xi) in x.iter().enumerate().take(layer.inputs) {
                let row = &layer.weight[i * layer.outputs..(i + 1) * layer.outputs];
                for (yj, w) in y.iter_mut().zip(row) {
                    *yj += xi * w;
                }
            }
            if k < last {
                y.iter_mut().for_each(|v| *v = activation.apply_f64(*v));
            }
            x = y;
        }
        *out = x;
    }
}

/// The 2m networks in f64.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseNetworks {
    arch: Architecture,
    mean: Vec<DenseMlp>,
    cov: Vec<DenseMlp>,
}

/// h_c and the Cholesky factor L_c at one viewpoint.
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkOutput {
    pub mean: Vec<f64>,
    /// L's lower triangle row by row, diagonal already positive.
    pub cholesky: Vec<f64>,
}

impl DenseNetworks {
    /// Copies the weights out of the burn modules.
    pub fn from_networks(arch: &Architecture, nets: &UncertaintyNetworks) -> Result<Self> {
        let convert = |mlps: &[super::network::Mlp], kind: &str| -> Result<Vec<DenseMlp>> {
            mlps.iter()
                .enumerate()
                .map(|(c, mlp)| {
                    let layers = mlp
                        .layers
                        .iter()
                        .enumerate()
                        .map(|(k, l)| {
                            DenseLayer::from_linear(l, &format!("{kind}[{c}].layers[{k}]"))
                        })
                        .collect::<Result<Vec<_>>>()?;
                    Ok(DenseMlp { layers })
                })
                .collect()
        };
        Ok(Self {
            arch: arch.clone(),
            mean: convert(&nets.mean, "mean")?,
            cov: convert(&nets.cov, "cov")?,
        })
    }

    pub fn architecture(&self) -> &Architecture {
        &self.arch
    }

    /// The networks' raw output at a viewpoint, the Cholesky diagonal through exp.
    pub fn output(&self, class: usize, viewpoint: &Viewpoint) -> NetworkOutput {
        let x = encode(viewpoint);
        let mut mean = Vec::new();
        let mut cholesky = Vec::new();
        self.mean[class].forward(&x, self.arch.activation, &mut mean);
        self.cov[class].forward(&x, self.arch.activation, &mut cholesky);
        let d = self.arch.logit_dim();
        for i in 0..d {
            let k = tril_index(i, i);
            cholesky[k] = cholesky[k].exp();
        }
        NetworkOutput { mean, cholesky }
    }

    /// h_c and Σ_c = L_c L_cᵀ at a viewpoint, straight from the networks.
    pub fn likelihood(&self, class: usize, viewpoint: &Viewpoint) -> (DVector<f64>, DMatrix<f64>) {
        let out = self.output(class, viewpoint);
        let d = self.arch.logit_dim();
        (DVector::from_vec(out.mean), covariance(&out.cholesky, d))
    }
}

/// Σ = L Lᵀ from L's packed lower triangle.
pub fn covariance(cholesky: &[f64], d: usize) -> DMatrix<f64> {
    let l = DMatrix::from_fn(d, d, |i, j| {
        if j <= i {
            cholesky[tril_index(i, j)]
        } else {
            0.0
        }
    });
    &l * l.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::LinearConfig;

    /// A NaN in a layer (a corrupt weights file whose hash was rewritten to
    /// match) is refused when the weights are read, naming the layer.
    #[test]
    fn non_finite_weights_are_refused() {
        let device = burn::tensor::Device::flex();
        let mut layer = LinearConfig::new(2, 3).init(&device);
        assert!(DenseLayer::from_linear(&layer, "mean[0].layers[0]").is_ok());
        let values = vec![0.5, f32::NAN, 0.1, 0.2, 0.3, 0.4];
        layer.weight = Param::from_tensor(super::super::network::tensor2(values, 2, 3, &device));
        let err = DenseLayer::from_linear(&layer, "mean[0].layers[0]")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("mean[0].layers[0]: holds the non-finite weight NaN"),
            "{err}"
        );
    }
}
