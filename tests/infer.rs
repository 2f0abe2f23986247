//! JLP inference against its closed form: with exactly known poses, the l-λ
//! posterior is N(μ₀ + Σ_t (Φ_t E(lγ_t) − φ_t/2), Σ₀ + Σ_t (Φ_t Σ(lγ_t) Φ_tᵀ + εI)).

use eusbsp::classifier_model::ClassifierUncertaintyModel;
use eusbsp::geometry::{relative_pose, Pose2, Viewpoint};
use eusbsp::infer::{cloud_statistics, infer_jlp, BeliefForm, JlpOptions};
use eusbsp::jlp::phi;
use eusbsp::world::{simulate, ExperimentConfig, DEFAULT_EXPERIMENT};
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;
use std::path::Path;

/// The five-object study with every pose noise and prior sigma at 1e-7, the
/// analytic model `model` and `m` classes.
fn nearly_known_poses(model: &str, m: usize) -> ExperimentConfig {
    let classes: Vec<String> = (0..m).map(|c| format!("\"class-{c}\"")).collect();
    let text = DEFAULT_EXPERIMENT
        .replace(
            "classes = [\"class-1\", \"class-2\"]",
            &format!("classes = [{}]", classes.join(", ")),
        )
        .replace(
            "motion_sigmas = [0.05, 0.05, 0.01]",
            "motion_sigmas = [1e-7, 1e-7, 1e-7]",
        )
        .replace(
            "geometric_sigmas = [0.1, 0.1, 0.02]",
            "geometric_sigmas = [1e-7, 1e-7, 1e-7]",
        )
        .replace(
            "robot_sigmas = [0.01, 0.01, 0.001]",
            "robot_sigmas = [1e-7, 1e-7, 1e-7]",
        )
        .replace(
            "object_sigmas = [1.0, 1.0, 0.1]",
            "object_sigmas = [1e-7, 1e-7, 1e-7]",
        )
        .replace("name = \"sim-equal-cov\"", model);
    ExperimentConfig::from_toml(&text, Path::new("known-poses.toml")).expect("valid config")
}

fn check_closed_form(model_spec: &str, m: usize, form: BeliefForm) {
    let config = nearly_known_poses(model_spec, m);
    let log = simulate(&config, 5).unwrap();
    let options = JlpOptions {
        form,
        ..JlpOptions::default()
    };
    let posterior = infer_jlp(&log, &options).unwrap();
    let model = log.header.classifier_model.build().unwrap();
    let gt = log.header.ground_truth.clone().unwrap();
    let objects: BTreeMap<u32, Pose2> = gt
        .objects
        .iter()
        .map(|o| (o.id, Pose2::from(o.pose)))
        .collect();
    let d = m - 1;
    let mut mean: BTreeMap<u32, DVector<f64>> = BTreeMap::new();
    let mut cov: BTreeMap<u32, DMatrix<f64>> = BTreeMap::new();
    for step in &log.steps {
        let robot = Pose2::from(step.gt_robot.unwrap());
        for obs in &step.observations {
            let vp =
                Viewpoint::from_relative_pose(&relative_pose(&objects[&obs.object], &robot), 0.0);
            let (big, small) = phi(model.as_ref() as &dyn ClassifierUncertaintyModel, &vp).unwrap();
            let (e, s) = cloud_statistics(&obs.gamma);
            let mu = mean
                .entry(obs.object)
                .or_insert_with(|| DVector::from_vec(log.header.prior.llambda.mean.clone()));
            *mu += &big * e - small * 0.5;
            let c = cov.entry(obs.object).or_insert_with(|| {
                DMatrix::from_fn(d, d, |i, j| log.header.prior.llambda.cov[i][j])
            });
            *c += &big * s * big.transpose() + DMatrix::identity(d, d) * options.epsilon;
        }
    }
    let last = posterior.last().unwrap();
    assert_eq!(last.objects.len(), 5);
    for o in &last.objects {
        let got_mean = DVector::from_vec(o.mean_llambda.clone().unwrap());
        let rows = o.cov_llambda.clone().unwrap();
        let got_cov = DMatrix::from_fn(d, d, |i, j| rows[i][j]);
        let (want_mean, want_cov) = (&mean[&o.id], &cov[&o.id]);
        let rel_mean = (&got_mean - want_mean).norm() / want_mean.norm().max(1.0);
        let rel_cov = (&got_cov - want_cov).norm() / want_cov.norm();
        assert!(
            rel_mean < 1e-6,
            "object {}: mean {got_mean} vs {want_mean} ({rel_mean:e})",
            o.id
        );
        assert!(
            rel_cov < 1e-6,
            "object {}: cov {got_cov} vs {want_cov} ({rel_cov:e})",
            o.id
        );
        assert!((o.expected_lambda.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    }
}

#[test]
fn jlp_matches_the_closed_form_with_known_poses_m2() {
    check_closed_form("name = \"sim-equal-cov\"", 2, BeliefForm::Smoothing);
    check_closed_form("name = \"sim-equal-cov\"", 2, BeliefForm::Latest);
}

#[test]
fn jlp_matches_the_closed_form_with_known_poses_m3() {
    check_closed_form("name = \"sim-mclass\", m = 3", 3, BeliefForm::Smoothing);
    check_closed_form("name = \"sim-mclass\", m = 3", 3, BeliefForm::Latest);
}

#[test]
fn latest_form_agrees_with_smoothing_under_pose_noise() {
    let config = ExperimentConfig::embedded_default().unwrap();
    let log = simulate(&config, 11).unwrap();
    let smooth = infer_jlp(&log, &JlpOptions::default()).unwrap();
    let latest = infer_jlp(
        &log,
        &JlpOptions {
            form: BeliefForm::Latest,
            ..JlpOptions::default()
        },
    )
    .unwrap();
    let (a, b) = (smooth.last().unwrap(), latest.last().unwrap());
    let mut worst: f64 = 0.0;
    for (x, y) in a.objects.iter().zip(&b.objects) {
        assert_eq!(x.id, y.id);
        for (p, q) in x.expected_lambda.iter().zip(&y.expected_lambda) {
            worst = worst.max((p - q).abs());
        }
    }
    eprintln!("largest |E(λ) smoothing − E(λ) latest| at the last step: {worst:e}");
    // Filtering freezes old linearisation points; with this noise the
    // class posteriors still agree closely.
    assert!(worst < 1e-3, "{worst}");
}
