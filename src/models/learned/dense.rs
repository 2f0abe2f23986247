//! The trained networks evaluated directly in f64, without burn: the
//! reference against which the fast grid of the model folder (`store`) is checked,
//! and the source of its nodes.

use super::architecture::{encode, tril_index, Activation, Architecture};
use super::burnpack::PackedTensor;
use crate::math::geometry::Viewpoint;
use crate::Error;
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;

/// Why a weights file does not give the networks of an architecture.
#[derive(Debug)]
pub enum WeightsError {
    /// A tensor is missing, has another shape, or has no place.
    Architecture(String),
    /// A value is unusable (non-finite), naming the layer.
    Value(Error),
}

impl WeightsError {
    /// As the library's error; `what` names the weights' source.
    pub fn into_error(self, what: &str) -> Error {
        match self {
            WeightsError::Architecture(m) => Error::invalid(what, m),
            WeightsError::Value(e) => e,
        }
    }
}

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

impl DenseLayer {
    /// The layer `{name}.weight` ([inputs, outputs]) and `{name}.bias`
    /// ([outputs]) of `tensors`, taken out of the map; `what` names the
    /// layer in the errors (`mean[0].layers[1]`).
    fn take(
        tensors: &mut BTreeMap<String, PackedTensor>,
        name: &str,
        inputs: usize,
        outputs: usize,
        what: &str,
    ) -> std::result::Result<Self, WeightsError> {
        let mut take = |part: &str, shape: Vec<usize>| {
            let key = format!("{name}.{part}");
            let t = tensors
                .remove(&key)
                .ok_or_else(|| WeightsError::Architecture(format!("no tensor {key:?}")))?;
            if t.shape != shape {
                return Err(WeightsError::Architecture(format!(
                    "{key:?} has shape {:?}, the architecture needs {shape:?}",
                    t.shape
                )));
            }
            Ok(t.values.into_iter().map(f64::from).collect::<Vec<f64>>())
        };
        let weight = take("weight", vec![inputs, outputs])?;
        let bias = take("bias", vec![outputs])?;
        if let Some(v) = weight.iter().chain(&bias).find(|v| !v.is_finite()) {
            return Err(WeightsError::Value(Error::invalid(
                what,
                format!("holds the non-finite weight {v}: the weights file is corrupt"),
            )));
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
    /// The networks of `arch` from the tensors of its weights file (burn's
    /// names: `mean.{c}.layers.{k}.weight`, `[inputs, outputs]`, and `.bias`).
    /// Every tensor must be there with its shape, and no other.
    pub fn from_weights(
        arch: &Architecture,
        mut tensors: BTreeMap<String, PackedTensor>,
    ) -> std::result::Result<Self, WeightsError> {
        let mut networks = |kind: &str, outputs: usize| {
            let widths = arch.widths(outputs);
            (0..arch.classes)
                .map(|c| {
                    let layers = widths
                        .windows(2)
                        .enumerate()
                        .map(|(k, w)| {
                            DenseLayer::take(
                                &mut tensors,
                                &format!("{kind}.{c}.layers.{k}"),
                                w[0],
                                w[1],
                                &format!("{kind}[{c}].layers[{k}]"),
                            )
                        })
                        .collect::<std::result::Result<Vec<_>, _>>()?;
                    Ok(DenseMlp { layers })
                })
                .collect::<std::result::Result<Vec<_>, WeightsError>>()
        };
        let mean = networks("mean", arch.logit_dim())?;
        let cov = networks("cov", arch.cholesky_len())?;
        if let Some(extra) = tensors.keys().next() {
            return Err(WeightsError::Architecture(format!(
                "holds the tensor {extra:?}, which the architecture has no place for"
            )));
        }
        Ok(Self {
            arch: arch.clone(),
            mean,
            cov,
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
    use crate::models::learned::architecture::INPUT_WIDTH;

    /// Tensors of the right shapes for `arch`, every weight `value`.
    fn tensors(arch: &Architecture, value: f32) -> BTreeMap<String, PackedTensor> {
        let mut out = BTreeMap::new();
        for (kind, outputs) in [("mean", arch.logit_dim()), ("cov", arch.cholesky_len())] {
            for c in 0..arch.classes {
                for (k, w) in arch.widths(outputs).windows(2).enumerate() {
                    let name = format!("{kind}.{c}.layers.{k}");
                    let t = |shape: Vec<usize>| PackedTensor {
                        values: vec![value; shape.iter().product()],
                        shape,
                    };
                    out.insert(format!("{name}.weight"), t(vec![w[0], w[1]]));
                    out.insert(format!("{name}.bias"), t(vec![w[1]]));
                }
            }
        }
        out
    }

    fn arch() -> Architecture {
        Architecture {
            classes: 3,
            hidden: vec![4],
            activation: Activation::Tanh,
        }
    }

    fn message(e: WeightsError) -> String {
        e.into_error("weights").to_string()
    }

    /// A NaN in a layer (a corrupt weights file whose hash was rewritten to
    /// match) is refused when the weights are read, naming the layer; a
    /// tensor missing, of another shape or without a place is refused too.
    #[test]
    fn weights_that_do_not_fit_are_refused() -> crate::TestResult {
        let arch = arch();
        DenseNetworks::from_weights(&arch, tensors(&arch, 0.5)).map_err(message)?;
        let mut nan = tensors(&arch, 0.5);
        nan.get_mut("mean.0.layers.0.weight")
            .ok_or("no layer")?
            .values[1] = f32::NAN;
        let err = DenseNetworks::from_weights(&arch, nan)
            .map(|_| ())
            .map_err(message);
        let err = err.err().ok_or("NaN accepted")?;
        assert!(
            err.starts_with("mean[0].layers[0]: holds the non-finite weight NaN"),
            "{err}"
        );
        let mut missing = tensors(&arch, 0.5);
        missing.remove("cov.2.layers.1.bias");
        let err = DenseNetworks::from_weights(&arch, missing)
            .map(|_| ())
            .map_err(message);
        assert_eq!(
            err.err().as_deref(),
            Some("weights: no tensor \"cov.2.layers.1.bias\"")
        );
        let wider = Architecture {
            hidden: vec![5],
            ..arch.clone()
        };
        let err = DenseNetworks::from_weights(&wider, tensors(&arch, 0.5))
            .map(|_| ())
            .map_err(message);
        assert_eq!(
            err.err().as_deref(),
            Some("weights: \"mean.0.layers.0.weight\" has shape [3, 4], the architecture needs [3, 5]")
        );
        let mut extra = tensors(&arch, 0.5);
        extra.insert(
            "mean.3.layers.0.bias".into(),
            PackedTensor {
                shape: vec![2],
                values: vec![0.0; 2],
            },
        );
        let err = DenseNetworks::from_weights(&arch, extra)
            .map(|_| ())
            .map_err(message);
        assert!(err.err().is_some_and(|e| e.contains("no place for")));
        assert_eq!(arch.widths(2), vec![INPUT_WIDTH, 4, 2]);
        Ok(())
    }
}
