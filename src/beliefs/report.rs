//! What the inference methods share in their reports: the per-object table
//! of `eusbsp infer --summary`, prior pose covariances, MSDE of an object.

use crate::io::measurement_log::MeasurementLog;
use crate::io::posterior_log::PosteriorStep;
use crate::math::simplex::lg::{Accuracy, LogisticGaussian};
use crate::math::simplex::msde;
use crate::Result;
use nalgebra::DMatrix;
use std::collections::BTreeMap;

pub(crate) fn pose_cov(sigmas: [f64; 3]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        3,
        sigmas.iter().map(|s| s * s),
    ))
}

/// MSDE (6.102) of an object whose true class is known.
pub(crate) fn msde_of(
    truth: &BTreeMap<u32, usize>,
    id: u32,
    expected: &[f64],
) -> Result<Option<f64>> {
    truth.get(&id).map(|&c| msde(c, expected)).transpose()
}

pub(crate) fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| m.row(i).iter().copied().collect())
        .collect()
}

/// A per-object table of the last step: true class, E(λ) of the true class,
/// its σ (from Cov(λ) when available), H(λ) and MSDE.
pub fn summary_table(log: &MeasurementLog, posterior: &[PosteriorStep]) -> String {
    use std::fmt::Write;
    let truth = log.header.true_classes();
    let mut s = String::new();
    let Some(last) = posterior.last() else {
        return "no steps\n".into();
    };
    let _ = writeln!(s, "step {} ({}):", last.step, last.method);
    let _ = writeln!(
        s,
        "{:>6}  {:<16} {:>10} {:>8} {:>10} {:>8}",
        "object", "true class", "E(λ_true)", "σ", "H(λ)", "MSDE"
    );
    for o in &last.objects {
        let (class, e, sigma) = match truth.get(&o.id) {
            Some(&c) => {
                let sigma = match (&o.mean_llambda, &o.cov_llambda) {
                    (Some(mean), Some(cov)) => LogisticGaussian::from_rows(mean.clone(), cov)
                        .map(|lg| {
                            lg.moments(Accuracy::REPORTING).value.1[(c, c)]
                                .max(0.0)
                                .sqrt()
                        })
                        .unwrap_or(f64::NAN),
                    _ => f64::NAN,
                };
                (
                    log.header.classes.get(c).cloned().unwrap_or_default(),
                    o.expected_lambda[c],
                    sigma,
                )
            }
            None => ("?".into(), f64::NAN, f64::NAN),
        };
        let msde = o.msde.map_or("-".to_string(), |v| format!("{v:.4}"));
        let _ = writeln!(
            s,
            "{:>6}  {:<16} {:>10.4} {:>8.4} {:>10.4} {:>8}",
            o.id, class, e, sigma, o.entropy, msde
        );
    }
    s
}
