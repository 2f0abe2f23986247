//! The Dirichlet classifier model of the sequential classifier (thesis
//! Ch. 5, (5.4)-(5.6)): P(γ | c = i) = L_i(γ) = Dir(γ; θ_i), one parameter
//! vector θ_i ∈ R^m per class, over the classifier's probability vector γ
//! itself (not its logit). Given, or fitted by maximum likelihood (Minka's
//! fixed point) to the outputs for objects of known class.

use crate::math::simplex::dirichlet::{Dirichlet, FitOptions};
use crate::math::simplex::validate_probability_vector;
use crate::{Error, Result};

/// Floor of every γ_j before its logarithm in [`DirichletClassifierModel::ln_likelihoods_into`]
/// (docs/design.md#sequential-classification): an exact zero (a softmax
/// that underflowed) would make ln L_i = +∞ for θ_ij < 1 (the thesis' real
/// model has θ = 0.143) and −∞ for θ_ij > 1. At 1e-12 a zero contributes
/// (θ_ij − 1)·(−27.6): finite, and far beyond anything a float32 softmax
/// resolves next to its largest entry. The vector is not renormalised
/// (the change is below m·1e-12).
pub const GAMMA_FLOOR: f64 = 1e-12;

/// Fewer training vectors than this for a class and its model is not
/// fitted but uniform, Dir(1, …, 1), said in [`ClassFit::uniform`].
pub const MIN_FIT_SAMPLES: usize = 2;

/// One Dirichlet per class, L_i = Dir(θ_i) (5.4).
#[derive(Debug, Clone, PartialEq)]
pub struct DirichletClassifierModel {
    classes: Vec<Dirichlet>,
    /// −ln B(θ_i), the log normaliser ln C(θ_i) of (5.5).
    ln_normalisers: Vec<f64>,
}

/// How one class's θ was fitted by [`DirichletClassifierModel::fit`].
#[derive(Debug, Clone, PartialEq)]
pub struct ClassFit {
    /// Training vectors of the class.
    pub samples: usize,
    pub iterations: usize,
    pub converged: bool,
    /// Fewer than [`MIN_FIT_SAMPLES`] vectors: θ = (1, …, 1), no evidence.
    pub uniform: bool,
}

impl DirichletClassifierModel {
    /// The model with θ_i = `theta[i]`: m rows of m entries, all finite and > 0.
    pub fn new(theta: &[Vec<f64>]) -> Result<Self> {
        let m = theta.len();
        if m < 2 {
            return Err(Error::invalid(
                "theta",
                "expected one row per class, at least 2",
            ));
        }
        let classes = theta
            .iter()
            .enumerate()
            .map(|(i, row)| {
                if row.len() != m {
                    return Err(Error::invalid(
                        format!("theta[{i}]"),
                        format!("has {} entries, expected one per class ({m})", row.len()),
                    ));
                }
                Dirichlet::new(row.clone()).map_err(|e| match e {
                    Error::Invalid { message, .. } => {
                        Error::invalid(format!("theta[{i}]"), message)
                    }
                    other => other,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self::of(classes))
    }

    fn of(classes: Vec<Dirichlet>) -> Self {
        let ln_normalisers = classes.iter().map(|d| -d.ln_beta()).collect();
        Self {
            classes,
            ln_normalisers,
        }
    }

    /// The maximum-likelihood model of `per_class[i]`, the classifier
    /// outputs γ for objects of class i (the thesis fits its real model so,
    /// one γ per image). A class with fewer than [`MIN_FIT_SAMPLES`] vectors
    /// gets the uniform Dir(1, …, 1), marked in its [`ClassFit`].
    pub fn fit(per_class: &[Vec<Vec<f64>>], options: &FitOptions) -> Result<(Self, Vec<ClassFit>)> {
        let m = per_class.len();
        let mut classes = Vec::with_capacity(m);
        let mut fits = Vec::with_capacity(m);
        for (i, samples) in per_class.iter().enumerate() {
            if let Some((w, g)) = samples.iter().enumerate().find(|(_, g)| g.len() != m) {
                return Err(Error::invalid(
                    format!("class {i}: vector {w}"),
                    format!("has {} entries, expected {m}", g.len()),
                ));
            }
            if samples.len() < MIN_FIT_SAMPLES {
                classes.push(Dirichlet::new(vec![1.0; m])?);
                fits.push(ClassFit {
                    samples: samples.len(),
                    iterations: 0,
                    converged: false,
                    uniform: true,
                });
                continue;
            }
            let fit = Dirichlet::fit_mle(samples, options)?;
            fits.push(ClassFit {
                samples: samples.len(),
                iterations: fit.iterations,
                converged: fit.converged,
                uniform: false,
            });
            classes.push(fit.dirichlet);
        }
        Ok((Self::of(classes), fits))
    }

    /// m, the number of classes.
    pub fn num_classes(&self) -> usize {
        self.classes.len()
    }

    /// θ_i of every class, row i for class i.
    pub fn theta(&self) -> Vec<Vec<f64>> {
        self.classes.iter().map(|d| d.alpha().to_vec()).collect()
    }

    /// ln L_i(γ) = ln C(θ_i) + Σ_j (θ_ij − 1) ln max(γ_j, [`GAMMA_FLOOR`])
    /// for every class i (5.5), into `out` (length m). Finite for every
    /// probability vector γ of length m, whatever θ.
    pub fn ln_likelihoods_into(&self, gamma: &[f64], out: &mut [f64]) {
        for ((o, d), c) in out.iter_mut().zip(&self.classes).zip(&self.ln_normalisers) {
            *o = c + d
                .alpha()
                .iter()
                .zip(gamma)
                .map(|(a, g)| (a - 1.0) * g.max(GAMMA_FLOOR).ln())
                .sum::<f64>();
        }
    }

    /// Checks that `gamma` is a probability vector over this model's classes;
    /// `field` names it in the error.
    pub fn check_gamma(&self, gamma: &[f64], field: &str) -> Result<()> {
        if gamma.len() != self.num_classes() {
            return Err(Error::invalid(
                field,
                format!(
                    "has {} entries, the model has {} classes",
                    gamma.len(),
                    self.num_classes()
                ),
            ));
        }
        validate_probability_vector(gamma, field)
    }
}

#[cfg(test)]
impl DirichletClassifierModel {
    /// The thesis' simulated model (5.16), for tests.
    pub(crate) fn thesis_simulation() -> Result<Self> {
        Self::new(&[
            vec![6.0, 1.0, 1.0],
            vec![2.0, 7.0, 2.0],
            vec![1.0, 1.5, 2.0],
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestResult;
    use rand::SeedableRng;

    fn thesis() -> Result<DirichletClassifierModel> {
        DirichletClassifierModel::thesis_simulation()
    }

    #[test]
    fn likelihoods_match_the_closed_forms_of_5_16() -> TestResult {
        // C(θ) by hand: Γ(8)/Γ(6) = 42; Γ(11)/(Γ(7)) = 5040;
        // Γ(4.5)/Γ(1.5) = 3.5·2.5·1.5 = 13.125.
        let model = thesis()?;
        let mut out = [0.0; 3];
        for g in [[0.3, 0.4, 0.3], [0.7, 0.2, 0.1], [0.05, 0.15, 0.8]] {
            model.ln_likelihoods_into(&g, &mut out);
            let want = [
                42.0 * g[0].powi(5),
                5040.0 * g[0] * g[1].powi(6) * g[2],
                13.125 * g[1].sqrt() * g[2],
            ];
            for (o, w) in out.iter().zip(want) {
                assert!(
                    (o.exp() - w).abs() < 1e-12 * w.max(1.0),
                    "{g:?}: {} vs {w}",
                    o.exp()
                );
            }
        }
        Ok(())
    }

    #[test]
    fn small_theta_and_zero_gamma_stay_finite() -> TestResult {
        // The thesis' real model (5.17), θ_2 has 0.143.
        let model = DirichletClassifierModel::new(&[
            vec![5.103, 1.699, 1.239],
            vec![0.143, 208.7, 5.31],
            vec![0.993, 14.31, 25.21],
        ])?;
        let mut out = [0.0; 3];
        for g in [
            [0.0, 1.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 0.5, 0.5],
            [1e-300, 0.9, 0.1],
        ] {
            model.ln_likelihoods_into(&g, &mut out);
            assert!(out.iter().all(|v| v.is_finite()), "{g:?}: {out:?}");
        }
        Ok(())
    }

    #[test]
    fn fit_recovers_theta_and_falls_back_to_uniform() -> TestResult {
        let truth = thesis()?;
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut per_class: Vec<Vec<Vec<f64>>> = truth
            .theta()
            .iter()
            .map(|t| -> Result<Vec<Vec<f64>>> {
                let d = Dirichlet::new(t.clone())?;
                Ok((0..5000).map(|_| d.sample(&mut rng)).collect())
            })
            .collect::<Result<_>>()?;
        per_class[2].truncate(1);
        let (model, fits) = DirichletClassifierModel::fit(&per_class, &FitOptions::default())?;
        for i in 0..2 {
            assert!(fits[i].converged && !fits[i].uniform);
            for (a, b) in model.theta()[i].iter().zip(&truth.theta()[i]) {
                assert!((a - b).abs() < 0.06 * b, "class {i}: {a} vs {b}");
            }
        }
        assert!(fits[2].uniform && fits[2].samples == 1);
        assert_eq!(model.theta()[2], vec![1.0; 3]);
        Ok(())
    }

    #[test]
    fn bad_theta_names_the_row() {
        for (theta, want) in [
            (vec![vec![1.0, 1.0]], "theta"),
            (vec![vec![1.0, 1.0], vec![1.0]], "theta[1]"),
            (vec![vec![1.0, 0.0], vec![1.0, 1.0]], "theta[0]"),
            (vec![vec![1.0, f64::NAN], vec![1.0, 1.0]], "theta[0]"),
        ] {
            let err = DirichletClassifierModel::new(&theta)
                .unwrap_err()
                .to_string();
            assert!(err.starts_with(want), "{want}: {err}");
        }
    }
}
