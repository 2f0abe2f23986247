//! Checks on the real MC-dropout classifier summaries of AVD Home_005_1
//! (`../shared/data/avd-home005/classification_data_vgg.json`, 1 861
//! detections, 5 candidate classes). The data's path comes from the
//! environment variable `EUSBSP_SHARED_DATA` (the `shared/data` folder),
//! which `.ci/run` sets; without it the test says it is skipped.

use crate::common;

use eusbsp::math::simplex::lg::{Accuracy, LogisticGaussian};
use nalgebra::DMatrix;

/// The 4×4 Σ(lγ) from its upper triangle, row by row (the file's layout).
fn from_upper(u: &[f64]) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(4, 4);
    let mut k = 0;
    for i in 0..4 {
        for j in i..4 {
            m[(i, j)] = u[k];
            m[(j, i)] = u[k];
            k += 1;
        }
    }
    m
}

#[test]
#[ignore = "needs the shared data: EUSBSP_SHARED_DATA (scripts/test sets it where ../shared/data exists)"]
fn real_classifier_clouds_as_logistic_gaussians() {
    let root = common::shared_data("");
    let path = root.join("avd-home005/classification_data_vgg.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let data: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
    let as_vecs = |v: &serde_json::Value| -> Vec<Vec<f64>> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect()
            })
            .collect()
    };
    let mut detections = 0;
    let mut worst_mean_gap: f64 = 0.0;
    for (image, entry) in data.as_object().expect("object keyed by image") {
        let means = as_vecs(&entry["LG expectation"]);
        let covs = as_vecs(&entry["LG covariance"]);
        let cpvs = as_vecs(&entry["CPV"]);
        for ((mean, cov), cpv) in means.iter().zip(&covs).zip(&cpvs) {
            detections += 1;
            let lg = LogisticGaussian::new(mean.clone(), from_upper(cov))
                .unwrap_or_else(|e| panic!("{image}: {e}"));
            let h = lg.entropy(Accuracy::REPORTING).value;
            assert!(h.is_finite(), "{image}");
            assert!(
                lg.entropy_upper_bound() >= h - 1e-9,
                "{image}: upper bound below H"
            );
            assert!(
                lg.entropy_lower_bound() <= h + 1e-9,
                "{image}: lower bound above H"
            );
            // E(λ) of the fitted LG against the cloud's own mean vector: the
            // same class order and reference class (the last) make them agree
            // up to the cloud's departure from an LG.
            let e = lg.expected_lambda(Accuracy::REPORTING).value;
            assert!((e.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            let gap = e
                .iter()
                .zip(cpv)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            worst_mean_gap = worst_mean_gap.max(gap);
        }
    }
    assert_eq!(
        detections, 1861,
        "docs/guides/data-preparation.md counts 1 861 detections"
    );
    eprintln!("largest |E_LG(λ) − CPV| over all detections: {worst_mean_gap:.4}");
    assert!(
        worst_mean_gap < 0.1,
        "LG means disagree with the clouds: {worst_mean_gap}"
    );
}
