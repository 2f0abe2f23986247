//! JLP inference against its closed form: with exactly known poses, the l-λ
//! posterior is N(μ₀ + Σ_t (Φ_t E(lγ_t) − φ_t/2), Σ₀ + Σ_t (Φ_t Σ(lγ_t) Φ_tᵀ + εI)).

use eusbsp::beliefs::infer::{infer_jlp, BeliefForm, JlpOptions};
use eusbsp::beliefs::jlp::phi;
use eusbsp::experiment::ExperimentConfig;
use eusbsp::math::geometry::{Pose2, Viewpoint};
use eusbsp::math::simplex::cloud::cloud_statistics;
use eusbsp::models::ClassifierModelSpec;
use eusbsp::models::ClassifierUncertaintyModel;
use eusbsp::worlds::sim::simulate;
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;

/// The five-object study with every pose noise and prior sigma at 1e-7, the
/// analytic model `model` and its classes.
fn nearly_known_poses(model: ClassifierModelSpec) -> ExperimentConfig {
    let m = model.build().expect("an analytic model").num_classes();
    let mut config = ExperimentConfig::embedded_default().expect("the embedded study");
    let w = &mut config.world;
    w.classes = (0..m).map(|c| format!("class-{c}")).collect();
    w.classifier_model = model;
    w.noise.motion_sigmas = [1e-7; 3];
    w.noise.geometric_sigmas = [1e-7; 3];
    w.prior.robot_sigmas = [1e-7; 3];
    w.prior.object_sigmas = [1e-7; 3];
    w.validate().expect("valid world");
    config
}

fn analytic(name: &str, m: Option<usize>) -> ClassifierModelSpec {
    ClassifierModelSpec::Analytic {
        name: name.into(),
        m,
    }
}

/// ψ of the camera in the object frame, written out by hand: rotate the
/// camera position into the object frame and take its bearing.
fn psi_by_hand(object: [f64; 3], camera: [f64; 3]) -> f64 {
    let (dx, dy) = (camera[0] - object[0], camera[1] - object[1]);
    let (c, s) = (object[2].cos(), object[2].sin());
    (-s * dx + c * dy).atan2(c * dx + s * dy)
}

/// Sample mean and unbiased covariance of the logits ln(γ_i / γ_{m−1}).
fn logit_stats_by_hand(cloud: &[Vec<f64>]) -> (DVector<f64>, DMatrix<f64>) {
    let m = cloud[0].len();
    let logits: Vec<DVector<f64>> = cloud
        .iter()
        .map(|p| DVector::from_fn(m - 1, |i, _| (p[i] / p[m - 1]).ln()))
        .collect();
    let n = logits.len() as f64;
    let mean = logits.iter().fold(DVector::zeros(m - 1), |a, l| a + l) / n;
    let cov = logits.iter().fold(DMatrix::zeros(m - 1, m - 1), |a, l| {
        a + (l - &mean) * (l - &mean).transpose()
    }) / (n - 1.0);
    (mean, cov)
}

/// Every observation of the log with its viewpoint at the true poses.
fn true_viewpoints<'a>(
    log: &'a eusbsp::io::measurement_log::MeasurementLog,
    objects: &'a BTreeMap<u32, Pose2>,
) -> impl Iterator<Item = (&'a eusbsp::io::measurement_log::Observation, Viewpoint)> + 'a {
    log.steps.iter().flat_map(move |step| {
        let robot = Pose2::from(
            step.gt_robot
                .expect("simulated logs carry the true robot pose"),
        );
        step.observations.iter().map(move |obs| {
            let psi = psi_by_hand(objects[&obs.object].to_array(), robot.to_array());
            (obs, Viewpoint { psi, theta: 0.0 })
        })
    })
}

fn check_closed_form(model: ClassifierModelSpec, form: BeliefForm) {
    let config = nearly_known_poses(model);
    let log = simulate(&config.world, 5).unwrap();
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
    let d = log.header.classes.len() - 1;
    let mut mean: BTreeMap<u32, DVector<f64>> = BTreeMap::new();
    let mut cov: BTreeMap<u32, DMatrix<f64>> = BTreeMap::new();
    for (obs, vp) in true_viewpoints(&log, &objects) {
        let (big, small) = phi(model.as_ref() as &dyn ClassifierUncertaintyModel, &vp).unwrap();
        let (e, s) = logit_stats_by_hand(&obs.gamma);
        let (e2, s2) = cloud_statistics(&obs.gamma);
        assert!(
            (&e - e2).norm() < 1e-9 && (&s - s2).norm() < 1e-9,
            "cloud statistics"
        );
        let mu = mean
            .entry(obs.object)
            .or_insert_with(|| DVector::from_vec(log.header.prior.llambda.mean.clone()));
        *mu += &big * e - small * 0.5;
        let c = cov
            .entry(obs.object)
            .or_insert_with(|| DMatrix::from_fn(d, d, |i, j| log.header.prior.llambda.cov[i][j]));
        *c += &big * s * big.transpose() + DMatrix::identity(d, d) * options.epsilon;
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
    check_closed_form(analytic("sim-equal-cov", None), BeliefForm::Smoothing);
    check_closed_form(analytic("sim-equal-cov", None), BeliefForm::Latest);
}

#[test]
fn jlp_matches_the_closed_form_with_known_poses_m3() {
    check_closed_form(analytic("sim-mclass", Some(3)), BeliefForm::Smoothing);
    check_closed_form(analytic("sim-mclass", Some(3)), BeliefForm::Latest);
}

#[test]
fn latest_form_agrees_with_smoothing_under_pose_noise() {
    let config = ExperimentConfig::embedded_default().unwrap();
    let log = simulate(&config.world, 11).unwrap();
    let smooth = infer_jlp(&log, &JlpOptions::default()).unwrap();
    let latest = infer_jlp(
        &log,
        &JlpOptions {
            form: BeliefForm::Latest,
            ..JlpOptions::default()
        },
    )
    .unwrap();
    let mut worst: f64 = 0.0;
    let mut worst_cov: f64 = 0.0;
    for (a, b) in smooth.iter().zip(&latest) {
        assert_eq!(a.step, b.step);
        for (p, q) in a.robot.mean.iter().zip(&b.robot.mean) {
            assert!(
                (p - q).abs() < 1e-2,
                "step {}: robot {:?} vs {:?}",
                a.step,
                a.robot.mean,
                b.robot.mean
            );
        }
        for (x, y) in a.objects.iter().zip(&b.objects) {
            assert_eq!(x.id, y.id);
            for (p, q) in x.expected_lambda.iter().zip(&y.expected_lambda) {
                worst = worst.max((p - q).abs());
            }
            let (cx, cy) = (
                x.cov_llambda.as_ref().unwrap(),
                y.cov_llambda.as_ref().unwrap(),
            );
            worst_cov = worst_cov.max((cx[0][0] - cy[0][0]).abs() / cx[0][0]);
        }
    }
    eprintln!("largest relative Cov(l-λ) difference over all steps: {worst_cov:e}");
    // The forms differ only in linearisation points (the closed-form tests
    // above hold both to 1e-6 with known poses); through ∂r/∂ψ the pose
    // uncertainty moves Cov(l-λ) by about 1 %.
    assert!(worst_cov < 3e-2, "{worst_cov}");
    eprintln!("largest |E(λ) smoothing − E(λ) latest| over all steps: {worst:e}");
    // Filtering freezes old linearisation points; with this noise the
    // class posteriors still agree closely.
    assert!(worst < 1e-3, "{worst}");
}

/// The PNG of the per-object curves: decodable, the expected size, and the
/// first object's curve drawn in its colour; a log without ground truth is
/// refused with a reason.
#[test]
fn classification_curves_are_drawn_and_need_ground_truth() {
    let log = simulate(&ExperimentConfig::embedded_default().unwrap().world, 3).unwrap();
    let posterior = infer_jlp(&log, &JlpOptions::default()).unwrap();
    let panels = eusbsp::viz::plot::classification_curves(&posterior).unwrap();
    assert_eq!(panels[0].series.len(), 5);
    let first_seen = posterior
        .iter()
        .find(|s| s.objects.iter().any(|o| o.id == 1))
        .unwrap()
        .step;
    assert_eq!(panels[0].series[0].points[0].0, first_seen as f64);
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("curves.png");
    eusbsp::viz::plot::write_png(&png, &panels).unwrap();
    let image = image::open(&png).unwrap().to_rgb8();
    assert_eq!(image.dimensions(), (1100, 880));
    // Object 1's curve: the dark end of the sequential scale of 5 objects.
    let first = eusbsp::viz::style::sequential(0, 5).rgb();
    let drawn = image.pixels().filter(|p| p.0 == first).count();
    assert!(drawn > 200, "object 1's curve: {drawn} pixels");
    // Nothing but the PNG is left in the folder (written atomically).
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);

    let mut no_truth = posterior.clone();
    for step in &mut no_truth {
        for o in &mut step.objects {
            o.msde = None;
        }
    }
    let err = eusbsp::viz::plot::classification_curves(&no_truth).unwrap_err();
    assert!(err.to_string().contains("no ground truth"), "{err}");
}

/// With (nearly) known poses, MH's particle λ_w is the per-w Bayes update
/// (6.22) P(c | lγ_{1:t,w}) ∝ P(c) Π_t N(lγ_{t,w}; h_c(ψ_t), Σ_c(ψ_t)),
/// computed here directly (m = 2, scalar normals written out).
#[test]
fn mh_particles_are_the_per_member_bayes_update_with_known_poses() {
    use eusbsp::beliefs::hybrid::HybridOptions;
    use eusbsp::beliefs::infer::{infer_hybrid, HybridMethod};
    let log = simulate(
        &nearly_known_poses(analytic("sim-equal-cov", None)).world,
        8,
    )
    .unwrap();
    let options = HybridOptions {
        prune_ratio: 0.0,
        ..HybridOptions::default()
    };
    let beliefs = 4;
    let posterior = infer_hybrid(&log, HybridMethod::Mh { beliefs }, &options).unwrap();
    let model = log.header.classifier_model.build().unwrap();
    let objects: BTreeMap<u32, Pose2> = log
        .header
        .ground_truth
        .as_ref()
        .unwrap()
        .objects
        .iter()
        .map(|o| (o.id, Pose2::from(o.pose)))
        .collect();
    // ln P(c | ...) per (object, w), from the uniform prior.
    let mut ln_post: BTreeMap<(u32, usize), [f64; 2]> = BTreeMap::new();
    for (obs, vp) in true_viewpoints(&log, &objects) {
        for w in 0..beliefs {
            let g = &obs.gamma[w];
            let x = (g[0] / g[1]).ln();
            let entry = ln_post.entry((obs.object, w)).or_insert([0.0; 2]);
            for (c, e) in entry.iter_mut().enumerate() {
                let lik = model.likelihood(c, &vp).unwrap();
                let (h, var) = (lik.mean[0], lik.cov[(0, 0)]);
                *e += -0.5 * (x - h).powi(2) / var - 0.5 * (2.0 * std::f64::consts::PI * var).ln();
            }
        }
    }
    let last = posterior.last().unwrap();
    assert_eq!(last.method, "mh-4");
    assert_eq!(last.objects.len(), 5);
    let mut worst: f64 = 0.0;
    for o in &last.objects {
        let samples = o.lambda_samples.as_ref().unwrap();
        assert_eq!(samples.len(), beliefs);
        for (w, particle) in samples.iter().enumerate() {
            let [a, b] = ln_post[&(o.id, w)];
            let p0 = 1.0 / (1.0 + (b - a).exp());
            worst = worst.max((particle[0] - p0).abs());
        }
        let mean0 = samples.iter().map(|p| p[0]).sum::<f64>() / beliefs as f64;
        assert!((o.expected_lambda[0] - mean0).abs() < 1e-12);
        assert!(o.entropy.is_finite() && o.entropy_dirichlet.is_some());
    }
    assert!(worst < 1e-6, "largest particle error {worst:e}");

    // WEU-single is MH's belief 0; WEU is the same update fed each cloud's
    // mean logit.
    let single = infer_hybrid(&log, HybridMethod::WeuSingle { member: 0 }, &options).unwrap();
    let weu = infer_hybrid(&log, HybridMethod::Weu, &options).unwrap();
    let mut ln_weu: BTreeMap<u32, [f64; 2]> = BTreeMap::new();
    for (obs, vp) in true_viewpoints(&log, &objects) {
        let x = obs.gamma.iter().map(|g| (g[0] / g[1]).ln()).sum::<f64>() / obs.gamma.len() as f64;
        let entry = ln_weu.entry(obs.object).or_insert([0.0; 2]);
        for (c, e) in entry.iter_mut().enumerate() {
            let lik = model.likelihood(c, &vp).unwrap();
            let (h, var) = (lik.mean[0], lik.cov[(0, 0)]);
            *e += -0.5 * (x - h).powi(2) / var - 0.5 * var.ln();
        }
    }
    let (single, weu) = (single.last().unwrap(), weu.last().unwrap());
    assert_eq!(
        (single.method.as_str(), weu.method.as_str()),
        ("weu-single", "weu")
    );
    for ((s, w), o) in single.objects.iter().zip(&weu.objects).zip(&last.objects) {
        let particle = &o.lambda_samples.as_ref().unwrap()[0];
        assert!(
            (s.expected_lambda[0] - particle[0]).abs() < 1e-9,
            "object {}",
            o.id
        );
        let [a, b] = ln_weu[&w.id];
        let p0 = 1.0 / (1.0 + (b - a).exp());
        assert!(
            (w.expected_lambda[0] - p0).abs() < 1e-6,
            "object {}: {} vs {p0}",
            w.id,
            w.expected_lambda[0]
        );
        let h = -w
            .expected_lambda
            .iter()
            .filter(|p| **p > 0.0)
            .map(|p| p * p.ln())
            .sum::<f64>();
        assert!((w.entropy - h).abs() < 1e-12);
    }
}

/// WEU on a noisy run: class marginals are probability vectors; MH with
/// more beliefs than cloud members is refused.
#[test]
fn weu_runs_under_pose_noise_and_mh_needs_enough_members() {
    use eusbsp::beliefs::hybrid::HybridOptions;
    use eusbsp::beliefs::infer::{infer_hybrid, HybridMethod};
    let log = simulate(&ExperimentConfig::embedded_default().unwrap().world, 2).unwrap();
    for method in [HybridMethod::Weu, HybridMethod::WeuSingle { member: 3 }] {
        let posterior = infer_hybrid(&log, method, &HybridOptions::default()).unwrap();
        assert_eq!(posterior.len(), log.steps.len());
        for step in &posterior {
            for o in &step.objects {
                assert!((o.expected_lambda.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                assert!(o.expected_lambda.iter().all(|p| (0.0..=1.0).contains(p)));
            }
        }
    }
    // More members than the clouds hold: refused, saying why.
    let err = infer_hybrid(
        &log,
        HybridMethod::Mh { beliefs: 1000 },
        &HybridOptions::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("cloud members"), "{err}");
}

/// The report accuracy a study sets reaches JLP's reports (m = 5, where it
/// matters): each coarse report says it met the coarse tolerance exactly
/// when its error is within it, the coarse run reports differently, and
/// each coarse value lies within the two errors of the default report's.
#[test]
fn the_report_accuracy_reaches_every_report_m5() -> Result<(), Box<dyn std::error::Error>> {
    use eusbsp::experiment::closed_loop::config::{InferenceSpec, MethodSpec};
    use eusbsp::math::simplex::lg::Accuracy;
    let mut config = ExperimentConfig::embedded_default()?;
    config.world.classes = (0..5).map(|c| format!("class-{c}")).collect();
    config.world.classifier_model = analytic("sim-mclass", Some(5));
    config.world.trajectory = vec!["forward*12".into()];
    config.world.validate()?;
    let log = simulate(&config.world, 2)?;
    let method = MethodSpec::inference_only(InferenceSpec::Jlp {
        form: BeliefForm::Latest,
    });
    let coarse = Accuracy {
        tolerance: 0.05,
        max_evaluations: 1 << 12,
    };
    let fine = method.infer(&log, &Default::default(), Accuracy::default())?;
    let rough = method.infer(&log, &Default::default(), coarse)?;
    let (mut reports, mut differ, mut met) = (0, 0, 0);
    for (f, r) in fine.iter().zip(&rough) {
        for (a, b) in f.objects.iter().zip(&r.objects) {
            let (ea, eb) = (
                a.entropy_error.ok_or("no error")?,
                b.entropy_error.ok_or("no error")?,
            );
            assert_eq!(
                b.entropy_met,
                Some(eb <= coarse.tolerance),
                "object {} at step {}",
                b.id,
                r.step
            );
            assert!(
                (a.entropy - b.entropy).abs() <= ea + eb,
                "step {} object {}: {} ± {ea} vs {} ± {eb}",
                r.step,
                b.id,
                a.entropy,
                b.entropy
            );
            reports += 1;
            differ += usize::from(a.entropy != b.entropy || ea != eb);
            met += usize::from(eb <= coarse.tolerance && eb > Accuracy::default().tolerance);
        }
    }
    assert!(
        reports > 10 && differ > 0,
        "{reports} reports, {differ} differ"
    );
    // Some report is met only because less was asked of it.
    assert!(met > 0, "{reports} reports");
    Ok(())
}
