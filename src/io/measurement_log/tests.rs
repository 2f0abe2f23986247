//! The measurement log: validation, summaries and exact round trips.

use super::file::read_lines;
use super::*;
use crate::TestResult;
use proptest::prelude::*;
use std::path::Path;

/// A valid log: 2 classes, 2 objects, 3 steps, clouds of 4.
fn log() -> MeasurementLog {
    let cloud = vec![
        vec![0.7, 0.3],
        vec![0.6, 0.4],
        vec![0.8, 0.2],
        vec![0.5, 0.5],
    ];
    let obs = |object| Observation {
        object,
        relative_pose: [1.0, 0.5, 0.1],
        gamma: cloud.clone(),
    };
    MeasurementLog {
        header: MeasurementHeader {
            format: FORMAT.into(),
            version: VERSION,
            classes: vec!["cup".into(), "bottle".into()],
            classifier_model: ClassifierModelSpec::Analytic {
                name: "sim-equal-cov".into(),
                m: None,
            },
            noise: Noise {
                motion_sigmas: [0.1, 0.1, 0.05],
                geometric_sigmas: [0.2, 0.2, 0.03],
            },
            prior: Prior {
                robot: PosePrior {
                    mean: [0.0; 3],
                    sigmas: [0.01; 3],
                },
                objects: vec![
                    ObjectPrior {
                        id: 1,
                        mean: [2.0, 0.0, 0.0],
                        sigmas: [0.5; 3],
                    },
                    ObjectPrior {
                        id: 2,
                        mean: [0.0, 3.0, 1.5],
                        sigmas: [0.5; 3],
                    },
                ],
                llambda: LlambdaPrior {
                    mean: vec![0.0],
                    cov: vec![vec![1.0]],
                },
            },
            ground_truth: Some(GroundTruth {
                objects: vec![GroundTruthObject {
                    id: 1,
                    pose: [2.1, -0.1, 0.05],
                    class: 0,
                }],
            }),
        },
        steps: (1..=3)
            .map(|k| Step {
                step: k,
                odometry: [1.0, 0.0, 0.1],
                gt_robot: (k != 2).then_some([k as f64, 0.0, 0.1]),
                observations: if k == 2 {
                    vec![obs(1), obs(2)]
                } else {
                    vec![obs(1)]
                },
            })
            .collect(),
    }
}

fn err(log: &MeasurementLog) -> String {
    match log.validate() {
        Err(e) => e.to_string(),
        Ok(()) => panic!("expected a validation error"),
    }
}

#[test]
fn good_log_validates_and_summarises() -> TestResult {
    let l = log();
    l.validate()?;
    assert_eq!(l.num_classes(), 2);
    assert_eq!(l.cloud_size(), Some(4));
    let s = l.summary();
    assert_eq!(
        s.objects[0],
        ObjectSummary {
            id: 1,
            true_class: Some(0),
            observations: 3
        }
    );
    assert_eq!(
        s.objects[1],
        ObjectSummary {
            id: 2,
            true_class: None,
            observations: 1
        }
    );
    let text = s.to_string();
    for want in [
        "classes: 2 (cup, bottle)",
        "analytic sim-equal-cov",
        "steps: 3",
        "object 1: true class cup (0), 3 observation(s)",
        "object 2: true class unknown",
        "|W|: 4",
    ] {
        assert!(text.contains(want), "{want:?} not in\n{text}");
    }
    Ok(())
}

#[test]
fn rejects_non_finite_numbers_everywhere() {
    for v in [f64::INFINITY, f64::NEG_INFINITY, f64::NAN] {
        let mut l = log();
        l.steps[1].odometry[2] = v;
        assert!(err(&l).contains("step 2: odometry[2]"));
        let mut l = log();
        l.steps[0].observations[0].relative_pose[0] = v;
        assert!(err(&l).contains("finite"));
        let mut l = log();
        l.steps[2].observations[0].gamma[1][0] = v;
        assert!(err(&l).contains("gamma[1]"));
        let mut l = log();
        l.header.prior.llambda.mean[0] = v;
        assert!(err(&l).contains("prior.llambda.mean"));
        let mut l = log();
        l.header.prior.llambda.cov[0][0] = v;
        assert!(err(&l).contains("prior.llambda.cov"));
        let mut l = log();
        l.header.noise.motion_sigmas[1] = v;
        assert!(err(&l).contains("noise.motion_sigmas[1]"));
        let mut l = log();
        l.steps[0].gt_robot = Some([0.0, v, 0.0]);
        assert!(err(&l).contains("gt_robot[1]"));
    }
}

#[test]
fn rejects_bad_steps() {
    let mut l = log();
    l.steps[2].step = 4;
    assert!(err(&l).contains("found step number 4, expected 3"));
    let mut l = log();
    l.steps[1].observations[1].object = 9;
    let e = err(&l);
    assert!(
        e.contains("step 2") && e.contains("unknown object id 9"),
        "{e}"
    );
    let mut l = log();
    l.steps[2].observations[0].gamma.pop();
    let e = err(&l);
    assert!(e.contains("cloud size 3, expected 4"), "{e}");
    let mut l = log();
    l.steps[0].observations[0].gamma[2] = vec![0.5, 0.3, 0.2];
    let e = err(&l);
    assert!(e.contains("gamma[2]") && e.contains("expected 2"), "{e}");
    let mut l = log();
    l.steps[0].observations[0].gamma[3] = vec![0.5, 0.6];
    assert!(err(&l).contains("sum"));
    let mut l = log();
    l.steps[0].observations[0].gamma[3] = vec![1.5, -0.5];
    assert!(err(&l).contains("non-negative"));
    let mut l = log();
    l.steps[0].observations[0].gamma.clear();
    assert!(err(&l).contains("cloud of 0 vector(s)"));
    let mut l = log();
    l.steps[0].observations[0].gamma.truncate(1);
    assert!(err(&l).contains("at least 2"));
}

#[test]
fn rejects_bad_headers() {
    type Corrupt = fn(&mut MeasurementHeader);
    let cases: Vec<(Corrupt, &str)> = vec![
        (|h| h.format = "other".into(), "format"),
        (|h| h.version = 2, "version 2"),
        (|h| h.classes.truncate(1), "at least 2"),
        (|h| h.classes[1] = "cup".into(), "duplicate class"),
        (
            |h| {
                h.classifier_model = ClassifierModelSpec::Analytic {
                    name: "sim-mclass".into(),
                    m: Some(3),
                }
            },
            "the model has 3 classes, expected 2",
        ),
        (
            |h| {
                h.classifier_model = ClassifierModelSpec::Analytic {
                    name: "no-such-model".into(),
                    m: None,
                }
            },
            "unknown analytic model",
        ),
        (|h| h.prior.objects[1].id = 1, "duplicate object id 1"),
        (|h| h.prior.objects[0].sigmas[2] = 0.0, "positive"),
        (|h| h.prior.robot.sigmas[0] = -1.0, "prior.robot.sigmas[0]"),
        (
            |h| h.noise.geometric_sigmas[0] = 0.0,
            "noise.geometric_sigmas[0]",
        ),
        (|h| h.prior.llambda.mean.push(0.0), "length 2, expected 1"),
        (|h| h.prior.llambda.cov[0].push(0.0), "1×1"),
        (|h| h.prior.llambda.cov[0][0] = 0.0, "positive definite"),
        (
            |h| {
                if let Some(g) = h.ground_truth.as_mut() {
                    g.objects[0].class = 2;
                }
            },
            "out of range",
        ),
        (
            |h| {
                if let Some(g) = h.ground_truth.as_mut() {
                    g.objects[0].id = 5;
                }
            },
            "unknown object id 5",
        ),
    ];
    for (corrupt, want) in cases {
        let mut l = log();
        corrupt(&mut l.header);
        let e = err(&l);
        assert!(e.contains(want), "{want:?} not in {e:?}");
    }
}

#[test]
fn covariance_checks_for_three_classes() {
    let prior = |cov: Vec<Vec<f64>>| LlambdaPrior {
        mean: vec![0.0, 0.0],
        cov,
    };
    assert!(check_llambda_prior(
        &prior(vec![vec![2.0, 0.5], vec![0.5, 1.0]]),
        2,
        "prior.llambda.mean",
        "prior.llambda.cov"
    )
    .is_ok());
    let e = check_llambda_prior(
        &prior(vec![vec![2.0, 0.5], vec![0.4, 1.0]]),
        2,
        "prior.llambda.mean",
        "prior.llambda.cov",
    )
    .unwrap_err();
    assert!(e.to_string().contains("symmetric"));
    // Positive diagonal but indefinite: eigenvalues 3 and −1.
    let e = check_llambda_prior(
        &prior(vec![vec![1.0, 2.0], vec![2.0, 1.0]]),
        2,
        "prior.llambda.mean",
        "prior.llambda.cov",
    )
    .unwrap_err();
    assert!(e.to_string().contains("positive definite"));
}

#[test]
fn serialisation_is_deterministic_and_skips_missing_ground_truth() -> TestResult {
    let mut l = log();
    l.header.ground_truth = None;
    let (mut a, mut b) = (Vec::new(), Vec::new());
    l.to_writer(&mut a)?;
    l.to_writer(&mut b)?;
    assert_eq!(a, b);
    let text = String::from_utf8(a)?;
    assert_eq!(text.lines().count(), 4);
    assert!(!text.contains("ground_truth"));
    assert_eq!(text.matches("gt_robot").count(), 2);
    assert_eq!(read_lines(text.as_bytes(), Path::new("mem"))?, l);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Arbitrary numbers a log accepts (magnitude ≤ 1e6) survive write → read exactly.
    #[test]
    fn round_trip_is_exact(pose in prop::array::uniform3(-1e6f64..1e6),
                           p in 1e-300f64..1.0,
                           tiny in (prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL)
                               .prop_filter("a log's magnitude bound", |v| v.abs() <= 1e6)) {
        let mut l = log();
        l.steps[0].odometry = pose;
        l.steps[1].observations[0].relative_pose = [tiny, -tiny, pose[0]];
        l.steps[2].observations[0].gamma[0] = vec![p, 1.0 - p];
        let mut bytes = Vec::new();
        l.to_writer(&mut bytes)?;
        let back = read_lines(bytes.as_slice(), Path::new("mem"))?;
        prop_assert_eq!(back, l);
    }
}
