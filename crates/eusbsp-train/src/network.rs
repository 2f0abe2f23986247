//! The 2m fully connected networks of a learned classifier uncertainty model
//! (Sec. 5.C), as burn modules: for each class c an h_c network and a Σ_c
//! network, both fed the encoded viewpoint (cos ψ, sin ψ, θ).
//!
//! The Σ_c network outputs the lower triangle of a Cholesky factor L_c, row
//! by row, with the diagonal through exp: Σ_c = L_c L_cᵀ is positive
//! definite by construction. Small-matrix algebra (Σ = LLᵀ, Σ⁻¹ = L⁻ᵀL⁻¹)
//! is written entry by entry on [B, 1] columns so it runs batched under
//! autodiff for any m.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation;
use burn::tensor::{Device, Tensor, TensorData};
use eusbsp::math::geometry::Viewpoint;
use eusbsp::models::learned::architecture::{
    encode, tril_index, Activation, Architecture, INPUT_WIDTH,
};
use eusbsp::models::learned::burnpack::PackedTensor;
use std::collections::BTreeMap;

/// A fully connected network.
#[derive(Module, Debug)]
pub struct Mlp {
    pub layers: Vec<Linear>,
}

impl Mlp {
    fn new(widths: &[usize], device: &Device) -> Self {
        let layers = widths
            .windows(2)
            .map(|w| LinearConfig::new(w[0], w[1]).init(device))
            .collect();
        Self { layers }
    }

    fn forward(&self, mut x: Tensor<2>, activation: Activation) -> Tensor<2> {
        let last = self.layers.len().saturating_sub(1);
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if i < last {
                x = match activation {
                    Activation::Tanh => activation::tanh(x),
                    Activation::Relu => activation::relu(x),
                };
            }
        }
        x
    }
}

/// The 2m networks: `mean[c]` computes h_c, `cov[c]` the Cholesky factor of Σ_c.
#[derive(Module, Debug)]
pub struct UncertaintyNetworks {
    pub mean: Vec<Mlp>,
    pub cov: Vec<Mlp>,
}

/// A batch of Σ_c as its d×d entries, each a [B, 1] column (row-major).
pub type MatrixColumns = Vec<Tensor<2>>;

/// burn's generator is one per process: trainings in parallel threads would
/// interleave their draws (and a seed would not fix a model), so every
/// seeding and initialisation holds this lock.
static GENERATOR: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// burn's autodiff keeps process-wide state (node ids, the graph server):
/// two trainings in parallel threads were measured to give different models
/// for the same seed (`tests/it/learned.rs`). A training holds this lock from
/// start to end, so that it is a function of its seed alone.
pub(crate) static TRAINING: std::sync::Mutex<()> = std::sync::Mutex::new(());

impl UncertaintyNetworks {
    /// Fresh networks, weights drawn from burn's generator as it stands.
    pub fn new(arch: &Architecture, device: &Device) -> Self {
        let _guard = GENERATOR.lock().unwrap_or_else(|e| e.into_inner());
        Self::initialised(arch, device)
    }

    /// Fresh networks whose weights depend on `seed` alone.
    pub fn seeded(arch: &Architecture, device: &Device, seed: u64) -> Self {
        let _guard = GENERATOR.lock().unwrap_or_else(|e| e.into_inner());
        device.seed(seed);
        Self::initialised(arch, device)
    }

    fn initialised(arch: &Architecture, device: &Device) -> Self {
        Self {
            mean: (0..arch.classes)
                .map(|_| Mlp::new(&arch.widths(arch.logit_dim()), device))
                .collect(),
            cov: (0..arch.classes)
                .map(|_| Mlp::new(&arch.widths(arch.cholesky_len()), device))
                .collect(),
        }
    }

    /// h_c at a batch of encoded viewpoints: [B, d].
    pub fn mean(&self, class: usize, x: Tensor<2>, activation: Activation) -> Tensor<2> {
        self.mean[class].forward(x, activation)
    }

    /// The Cholesky factor of Σ_c as columns `l[i][j]` (i ≥ j), each [B, 1],
    /// the diagonal made positive through exp.
    pub fn cholesky(
        &self,
        class: usize,
        x: Tensor<2>,
        activation: Activation,
        d: usize,
    ) -> Vec<Vec<Tensor<2>>> {
        let raw = self.cov[class].forward(x, activation);
        (0..d)
            .map(|i| {
                (0..=i)
                    .map(|j| {
                        let v = raw.clone().narrow(1, tril_index(i, j), 1);
                        if i == j {
                            v.exp()
                        } else {
                            v
                        }
                    })
                    .collect()
            })
            .collect()
    }
}

/// The weights of `nets` under the names burn's writer gives them
/// (`mean.{c}.layers.{k}.weight`, `[inputs, outputs]`, and `.bias`), read
/// from the modules themselves: with `DenseNetworks::from_weights`, the
/// networks in f64 without a file.
pub fn packed_tensors(
    nets: &UncertaintyNetworks,
) -> eusbsp::Result<BTreeMap<String, PackedTensor>> {
    fn packed<const D: usize>(p: &burn::module::Param<Tensor<D>>) -> eusbsp::Result<PackedTensor> {
        let shape = p.val().dims().to_vec();
        let values = p.val().into_data().try_to_vec::<f32>().map_err(|e| {
            eusbsp::Error::invalid("networks", format!("cannot read the weights: {e:?}"))
        })?;
        Ok(PackedTensor { shape, values })
    }
    let mut tensors = BTreeMap::new();
    for (kind, mlps) in [("mean", &nets.mean), ("cov", &nets.cov)] {
        for (c, mlp) in mlps.iter().enumerate() {
            for (k, layer) in mlp.layers.iter().enumerate() {
                let name = format!("{kind}.{c}.layers.{k}");
                tensors.insert(format!("{name}.weight"), packed(&layer.weight)?);
                if let Some(bias) = &layer.bias {
                    tensors.insert(format!("{name}.bias"), packed(bias)?);
                }
            }
        }
    }
    Ok(tensors)
}

/// Σ = L Lᵀ, entry by entry: Σ_ab = Σ_{k ≤ min(a,b)} L_ak L_bk.
pub fn covariance_from_cholesky(l: &[Vec<Tensor<2>>]) -> MatrixColumns {
    let d = l.len();
    let mut out = Vec::with_capacity(d * d);
    for a in 0..d {
        for b in 0..d {
            let terms = (0..=a.min(b)).map(|k| l[a][k].clone() * l[b][k].clone());
            out.push(sum(&l[0][0], terms));
        }
    }
    out
}

/// Σ⁻¹ = L⁻ᵀ L⁻¹, with M = L⁻¹ by forward substitution:
/// M_ii = 1/L_ii, M_ij = −(Σ_{j ≤ k < i} L_ik M_kj)/L_ii, and
/// (Σ⁻¹)_ab = Σ_{k ≥ max(a,b)} M_ka M_kb.
pub fn information_from_cholesky(l: &[Vec<Tensor<2>>]) -> MatrixColumns {
    let d = l.len();
    let mut m: Vec<Vec<Option<Tensor<2>>>> = vec![vec![None; d]; d];
    for i in 0..d {
        let inv_diag = l[i][i].clone().recip();
        for j in 0..i {
            let terms = (j..i).filter_map(|k| m[k][j].clone().map(|mkj| l[i][k].clone() * mkj));
            m[i][j] = Some(-(sum(&inv_diag, terms) * inv_diag.clone()));
        }
        m[i][i] = Some(inv_diag);
    }
    let mut out = Vec::with_capacity(d * d);
    for a in 0..d {
        for b in 0..d {
            let terms = (a.max(b)..d).filter_map(|k| match (&m[k][a], &m[k][b]) {
                (Some(x), Some(y)) => Some(x.clone() * y.clone()),
                _ => None,
            });
            out.push(sum(&l[0][0], terms));
        }
    }
    out
}

/// The sum of matrix-entry terms; `zero` shapes the (never needed) empty sum.
fn sum(zero: &Tensor<2>, terms: impl Iterator<Item = Tensor<2>>) -> Tensor<2> {
    let mut acc: Option<Tensor<2>> = None;
    for t in terms {
        acc = Some(match acc {
            Some(a) => a + t,
            None => t,
        });
    }
    acc.unwrap_or_else(|| zero.zeros_like())
}

/// A [rows, cols] float tensor from row-major values.
pub fn tensor2(values: Vec<f32>, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(values, [rows, cols]), device)
}

/// Encoded viewpoints as a [B, 3] tensor.
pub fn encode_batch(viewpoints: &[Viewpoint], device: &Device) -> Tensor<2> {
    let values = viewpoints
        .iter()
        .flat_map(|v| encode(v).map(|x| x as f32))
        .collect();
    tensor2(values, viewpoints.len(), INPUT_WIDTH, device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use rand::{RngExt, SeedableRng};

    use crate::TestResult;

    fn values(t: Tensor<2>) -> Result<Vec<f32>, Box<dyn std::error::Error>> {
        t.into_data()
            .try_to_vec::<f32>()
            .map_err(|e| format!("{e:?}").into())
    }

    #[test]
    fn small_matrix_algebra_matches_nalgebra() -> TestResult {
        // Batches of random Cholesky factors for d = 1..4: LLᵀ and (LLᵀ)⁻¹
        // entry by entry against nalgebra's dense product and inverse.
        let device = Device::flex();
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for d in 1..=4 {
            let b = 5;
            let ls: Vec<DMatrix<f64>> = (0..b)
                .map(|_| {
                    DMatrix::from_fn(d, d, |i, j| match i.cmp(&j) {
                        std::cmp::Ordering::Greater => rng.random_range(-1.0..1.0),
                        std::cmp::Ordering::Equal => rng.random_range(0.5..1.5),
                        std::cmp::Ordering::Less => 0.0,
                    })
                })
                .collect();
            let cols: Vec<Vec<Tensor<2>>> = (0..d)
                .map(|i| {
                    (0..=i)
                        .map(|j| {
                            tensor2(ls.iter().map(|l| l[(i, j)] as f32).collect(), b, 1, &device)
                        })
                        .collect()
                })
                .collect();
            let sigma = values(Tensor::cat(covariance_from_cholesky(&cols), 1))?;
            let info = values(Tensor::cat(information_from_cholesky(&cols), 1))?;
            for (r, l) in ls.iter().enumerate() {
                let s = l * l.transpose();
                let p = s.clone().try_inverse().ok_or("singular")?;
                for a in 0..d {
                    for c in 0..d {
                        let k = r * d * d + a * d + c;
                        assert!(
                            (f64::from(sigma[k]) - s[(a, c)]).abs() < 1e-5,
                            "d={d} Σ[{a},{c}]"
                        );
                        let tol = 1e-4 * p[(a, c)].abs().max(1.0);
                        assert!(
                            (f64::from(info[k]) - p[(a, c)]).abs() < tol,
                            "d={d} Σ⁻¹[{a},{c}]"
                        );
                    }
                }
            }
        }
        Ok(())
    }
}
