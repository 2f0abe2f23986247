//! Training the 2m networks jointly on a training set (Sec. 5.C), with the
//! losses (6.110)-(6.113): per row, the squared error of h_c to the cloud
//! mean and the MSE of Σ_c to the cloud covariance; over the batch's
//! viewpoints, κ times the Frobenius distance between every class' Σ⁻¹ and
//! the reference class' — the soft constraint that pulls the covariances
//! together so that Lemma 6.3.1 (JLP's Gaussian factor) nearly holds.
//!
//! Adam, mini-batches, a validation split by viewpoint, early stopping on
//! the validation loss; every draw from the configured seed.

use crate::network::{
    covariance_from_cholesky, information_from_cholesky, tensor2, UncertaintyNetworks,
};
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor};
use eusbsp::math::geometry::Viewpoint;
use eusbsp::models::learned::architecture::{encode, Architecture, INPUT_WIDTH};
use eusbsp::models::learned::training_config::{
    split_by_viewpoint, LossValues, TrainingConfig, TrainingMetrics,
};
use eusbsp::models::training_set::{TrainingSample, TrainingSet};
use eusbsp::{Error, Result};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use std::time::Instant;

/// Trained networks and how they came about.
#[derive(Debug)]
pub struct TrainedNetworks {
    pub arch: Architecture,
    pub networks: UncertaintyNetworks,
    pub metrics: TrainingMetrics,
}

/// Rows as tensors: encoded viewpoints [B,3], cloud means [B,d], cloud
/// covariances [B,d²] (row-major) and the class one-hot [B,m].
struct Batch {
    input: Tensor<2>,
    mean: Tensor<2>,
    cov: Tensor<2>,
    class: Tensor<2>,
}

impl Batch {
    fn new(samples: &[&TrainingSample], m: usize, device: &Device) -> Self {
        let d = m - 1;
        let b = samples.len();
        let mut input = Vec::with_capacity(b * INPUT_WIDTH);
        let mut mean = Vec::with_capacity(b * d);
        let mut cov = Vec::with_capacity(b * d * d);
        let mut class = vec![0.0f32; b * m];
        for (r, s) in samples.iter().enumerate() {
            input.extend(encode(&s.viewpoint).map(|v| v as f32));
            mean.extend(s.logit_gamma_mean.iter().map(|v| *v as f32));
            // nalgebra is column-major; Σ is symmetric, so the order is moot.
            cov.extend(s.logit_gamma_cov.iter().map(|v| *v as f32));
            class[r * m + s.class] = 1.0;
        }
        Self {
            input: tensor2(input, b, INPUT_WIDTH, device),
            mean: tensor2(mean, b, d, device),
            cov: tensor2(cov, b, d * d, device),
            class: tensor2(class, b, m, device),
        }
    }
}

/// The loss terms of (6.110)-(6.113) on a batch, as scalar tensors:
/// Σ_rows ‖h_c − E(lγ)‖² / B, Σ_rows ‖Σ_c − Σ(lγ)‖²_F /(d² B) (c the row's
/// class), and Σ_i<m−1 ‖Σ_i⁻¹ − Σ_{m−1}⁻¹‖²_F averaged over the batch's
/// viewpoints — all classes' networks evaluated at every row's viewpoint.
fn loss(
    nets: &UncertaintyNetworks,
    arch: &Architecture,
    batch: &Batch,
    with_frobenius: bool,
) -> [Tensor<1>; 3] {
    let m = arch.classes;
    let d = arch.logit_dim();
    let mut mean_err: Option<Tensor<2>> = None;
    let mut cov_err: Option<Tensor<2>> = None;
    let mut information = Vec::with_capacity(m);
    let add = |acc: Option<Tensor<2>>, t: Tensor<2>| {
        Some(match acc {
            Some(a) => a + t,
            None => t,
        })
    };
    for c in 0..m {
        let mask = batch.class.clone().narrow(1, c, 1);
        let h = nets.mean(c, batch.input.clone(), arch.activation);
        let e = (h - batch.mean.clone()).powi_scalar(2).sum_dim(1);
        mean_err = add(mean_err, e * mask.clone());
        let l = nets.cholesky(c, batch.input.clone(), arch.activation, d);
        let sigma = Tensor::cat(covariance_from_cholesky(&l), 1);
        let e = (sigma - batch.cov.clone()).powi_scalar(2).sum_dim(1) / (d * d) as f64;
        cov_err = add(cov_err, e * mask);
        if with_frobenius {
            information.push(Tensor::cat(information_from_cholesky(&l), 1));
        }
    }
    let zero = || batch.class.clone().narrow(1, 0, 1).zeros_like();
    let frobenius = match information.split_last() {
        Some((reference, others)) if !others.is_empty() => others
            .iter()
            .map(|p| (p.clone() - reference.clone()).powi_scalar(2).sum_dim(1))
            .reduce(|a, b| a + b)
            .unwrap_or_else(zero),
        _ => zero(),
    };
    [
        mean_err.unwrap_or_else(zero).mean(),
        cov_err.unwrap_or_else(zero).mean(),
        frobenius.mean(),
    ]
}

fn scalar(t: Tensor<1>) -> Result<f64> {
    t.into_data()
        .try_to_vec::<f32>()
        .ok()
        .and_then(|v| v.first().copied())
        .map(f64::from)
        .ok_or_else(|| Error::invalid("training", "cannot read a loss value"))
}

fn loss_values(terms: [Tensor<1>; 3], kappa: f64) -> Result<LossValues> {
    let [mean, cov, frobenius] = terms.map(scalar);
    let (mean, cov, frobenius) = (mean?, cov?, frobenius?);
    Ok(LossValues {
        mean,
        cov,
        frobenius,
        total: mean + cov + kappa * frobenius,
    })
}

/// Trains the networks on `set` (its class order fixes the logit
/// coordinates). `progress` shows epochs and the loss terms.
pub fn train(
    set: &TrainingSet,
    config: &TrainingConfig,
    progress: &indicatif::ProgressBar,
) -> Result<TrainedNetworks> {
    config.validate()?;
    set.validate()?;
    // One training at a time in this process (see `TRAINING`).
    let _training = crate::network::TRAINING
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let m = set.classes.len();
    let arch = Architecture {
        classes: m,
        hidden: config.hidden.clone(),
        activation: config.activation,
    };
    let (train_rows, val_rows) =
        split_by_viewpoint(&set.samples, config.validation_fraction, config.seed);
    if train_rows.is_empty() {
        return Err(Error::invalid("training set", "has no rows to train on"));
    }
    if config.validation_fraction > 0.0 && val_rows.is_empty() {
        return Err(Error::invalid(
            "training set",
            format!(
                "has a single viewpoint: validation_fraction = {} holds out whole viewpoints, \
                 so it needs at least 2 (or set validation_fraction = 0 to train without validation)",
                config.validation_fraction
            ),
        ));
    }
    let count_viewpoints = |rows: &[usize]| {
        let mut v: Vec<(u64, u64)> = rows
            .iter()
            .map(|&r| {
                let Viewpoint { psi, theta } = set.samples[r].viewpoint;
                (psi.to_bits(), theta.to_bits())
            })
            .collect();
        v.sort_unstable();
        v.dedup();
        v.len()
    };
    let start = Instant::now();
    let device = Device::flex().autodiff();
    let plain = device.clone().inner();
    let mut nets = UncertaintyNetworks::seeded(&arch, &device, config.seed);
    let mut optim = AdamConfig::new().init();
    let mut rng = rand::rngs::StdRng::seed_from_u64(config.seed ^ 0x5eed_ba7c);
    // The Frobenius term is always reported; it is only differentiated when it counts.
    let train_frobenius = config.kappa > 0.0;
    let rows_of = |idx: &[usize]| idx.iter().map(|&i| &set.samples[i]).collect::<Vec<_>>();
    let train_all = Batch::new(&rows_of(&train_rows), m, &plain);
    let val_all = (!val_rows.is_empty()).then(|| Batch::new(&rows_of(&val_rows), m, &plain));

    progress.set_length(config.max_epochs as u64);
    let mut order = train_rows.clone();
    let mut best: Option<(f64, usize, UncertaintyNetworks)> = None;
    let mut epochs = 0;
    for epoch in 1..=config.max_epochs {
        epochs = epoch;
        order.shuffle(&mut rng);
        for chunk in order.chunks(config.batch_size) {
            let batch = Batch::new(&rows_of(chunk), m, &device);
            let [lh, ls, lf] = loss(&nets, &arch, &batch, train_frobenius);
            let total = lh + ls + lf * config.kappa;
            let grads = GradientsParams::from_grads(total.backward(), &nets);
            nets = optim.step(config.learning_rate, nets, grads);
        }
        let evaluated = nets.valid();
        let score_on = val_all.as_ref().unwrap_or(&train_all);
        let score = loss_values(loss(&evaluated, &arch, score_on, true), config.kappa)?;
        if !score.total.is_finite() {
            return Err(Error::invalid(
                "training",
                format!(
                    "the loss diverged at epoch {epoch} ({score:?}); lower training.learning_rate (or kappa)"
                ),
            ));
        }
        progress.set_position(epoch as u64);
        progress.set_message(format!(
            "{} h {:.4} Σ {:.4} F {:.3}",
            if val_all.is_some() { "val" } else { "train" },
            score.mean,
            score.cov,
            score.frobenius
        ));
        let improved = best.as_ref().is_none_or(|(b, _, _)| score.total < *b);
        if improved {
            best = Some((score.total, epoch, nets.clone()));
        } else if best
            .as_ref()
            .is_some_and(|(_, e, _)| epoch - e >= config.patience)
        {
            break;
        }
    }
    let (_, best_epoch, best_nets) =
        best.ok_or_else(|| Error::invalid("training", "no epoch ran"))?;
    let networks = best_nets.valid();
    let train_loss = loss_values(loss(&networks, &arch, &train_all, true), config.kappa)?;
    let validation = match &val_all {
        Some(v) => Some(loss_values(loss(&networks, &arch, v, true), config.kappa)?),
        None => None,
    };
    progress.finish_and_clear();
    Ok(TrainedNetworks {
        arch,
        networks,
        metrics: TrainingMetrics {
            rows: set.samples.len(),
            train_viewpoints: count_viewpoints(&train_rows),
            validation_viewpoints: count_viewpoints(&val_rows),
            epochs,
            best_epoch,
            train: train_loss,
            validation,
            seconds: start.elapsed().as_secs_f64(),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::packed_tensors;
    use eusbsp::models::learned::architecture::Activation;
    use eusbsp::models::learned::dense::DenseNetworks;
    use eusbsp::models::training_set::{simulate, ViewpointLayout};
    use eusbsp::models::SimMClass;

    use crate::TestResult;

    #[test]
    fn batched_loss_matches_a_dense_computation() -> TestResult {
        // The three terms of (6.110)-(6.113) on a batch of m = 3 rows, from
        // the burn graph (f32) and from the same weights in f64 with
        // nalgebra's inverse: ‖h_c − E(lγ)‖², ‖Σ_c − Σ(lγ)‖²_F/d², and
        // Σ_{i<m−1} ‖Σ_i⁻¹ − Σ_{m−1}⁻¹‖²_F, each averaged over the rows.
        let device = Device::flex();
        let arch = Architecture {
            classes: 3,
            hidden: vec![8],
            activation: Activation::Tanh,
        };
        let nets = UncertaintyNetworks::seeded(&arch, &device, 1);
        let mut rng = rand::rngs::StdRng::seed_from_u64(2);
        let set = simulate(
            &SimMClass::new(3)?,
            vec!["a".into(), "b".into(), "c".into()],
            ViewpointLayout::Random {
                count: 4,
                theta_max: 0.5,
            },
            10,
            &mut rng,
        )?;
        let rows: Vec<&TrainingSample> = set.samples.iter().collect();
        let got = loss_values(
            loss(&nets, &arch, &Batch::new(&rows, 3, &device), true),
            0.1,
        )?;
        let dense = DenseNetworks::from_weights(&arch, packed_tensors(&nets)?)
            .map_err(|e| e.into_error("networks"))?;
        let d = 2.0;
        let (mut lh, mut ls, mut lf) = (0.0, 0.0, 0.0);
        for s in &rows {
            let (h, sigma) = dense.likelihood(s.class, &s.viewpoint);
            lh += (h - &s.logit_gamma_mean).norm_squared();
            ls += (sigma - &s.logit_gamma_cov).norm_squared() / (d * d);
            let info: Vec<_> = (0..3)
                .map(|c| {
                    dense
                        .likelihood(c, &s.viewpoint)
                        .1
                        .try_inverse()
                        .ok_or("singular")
                })
                .collect::<std::result::Result<_, _>>()?;
            lf += (0..2)
                .map(|i| (&info[i] - &info[2]).norm_squared())
                .sum::<f64>();
        }
        let n = rows.len() as f64;
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-4 * b.abs().max(1e-3);
        assert!(close(got.mean, lh / n), "{} vs {}", got.mean, lh / n);
        assert!(close(got.cov, ls / n), "{} vs {}", got.cov, ls / n);
        assert!(
            close(got.frobenius, lf / n),
            "{} vs {}",
            got.frobenius,
            lf / n
        );
        assert!(close(got.total, lh / n + ls / n + 0.1 * lf / n));
        Ok(())
    }
}
