//! The measurement-log file format through the public API: round trips, and
//! one corrupted file per rejection rule (a good file with one line edited).

use eusbsp::io::measurement_log::*;
use eusbsp::models::ClassifierModelSpec;
use eusbsp::Error;
use std::fs;
use std::path::PathBuf;
use tempfile::TempDir;

/// A probability cloud of |W| = 4 vectors over `m` classes (2 or 3).
fn cloud(m: usize) -> Vec<Vec<f64>> {
    match m {
        2 => vec![
            vec![0.7, 0.3],
            vec![0.6, 0.4],
            vec![0.8, 0.2],
            vec![0.25, 0.75],
        ],
        _ => vec![
            vec![0.5, 0.3, 0.2],
            vec![0.4, 0.4, 0.2],
            vec![0.6, 0.2, 0.2],
            vec![0.5, 0.25, 0.25],
        ],
    }
}

/// A small valid log: `m` classes, objects 1 and 2, steps 1..=3.
/// Step 1 sees object 1, step 2 objects 1 and 2, step 3 object 2.
fn good_log(m: usize) -> MeasurementLog {
    let d = m - 1;
    let cov = match d {
        1 => vec![vec![1.5]],
        _ => vec![vec![1.5, 0.5], vec![0.5, 2.5]],
    };
    let obs = |object, x: f64| Observation {
        object,
        relative_pose: [x, 0.25, -0.125],
        gamma: cloud(m),
    };
    MeasurementLog {
        header: MeasurementHeader {
            format: FORMAT.into(),
            version: VERSION,
            classes: ["cup", "bottle", "box"][..m]
                .iter()
                .map(|s| s.to_string())
                .collect(),
            classifier_model: if m == 2 {
                ClassifierModelSpec::Analytic {
                    name: "sim-equal-cov".into(),
                    m: None,
                }
            } else {
                ClassifierModelSpec::Analytic {
                    name: "sim-mclass".into(),
                    m: Some(m),
                }
            },
            noise: Noise {
                motion_sigmas: [0.1, 0.1, 0.05],
                geometric_sigmas: [0.2, 0.2, 0.03],
            },
            prior: Prior {
                robot: PosePrior {
                    mean: [0.0, 0.0, 0.0],
                    sigmas: [0.01, 0.01, 0.01],
                },
                objects: vec![
                    ObjectPrior {
                        id: 1,
                        mean: [2.0, 0.0, 0.0],
                        sigmas: [0.5, 0.5, 0.3],
                    },
                    ObjectPrior {
                        id: 2,
                        mean: [0.0, 3.0, 1.5],
                        sigmas: [0.5, 0.5, 0.3],
                    },
                ],
                llambda: LlambdaPrior {
                    mean: vec![0.0; d],
                    cov,
                },
            },
            ground_truth: Some(GroundTruth {
                objects: vec![
                    GroundTruthObject {
                        id: 1,
                        pose: [2.1, -0.1, 0.05],
                        class: 0,
                    },
                    GroundTruthObject {
                        id: 2,
                        pose: [0.2, 2.9, 1.4],
                        class: 1,
                    },
                ],
            }),
        },
        steps: vec![
            Step {
                step: 1,
                odometry: [1.0, 0.0, 0.125],
                gt_robot: Some([1.0, 0.0, 0.125]),
                observations: vec![obs(1, 1.5)],
            },
            Step {
                step: 2,
                odometry: [0.5, 0.5, 0.25],
                gt_robot: None,
                observations: vec![obs(1, 1.75), obs(2, 2.5)],
            },
            Step {
                step: 3,
                odometry: [0.0, 1.0, 0.5],
                gt_robot: Some([1.5, 1.5, 0.875]),
                observations: vec![obs(2, 3.5)],
            },
        ],
    }
}

/// Writes `log` into a fresh folder; returns the folder and the file path.
fn written(log: &MeasurementLog) -> (TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.measurements.jsonl");
    log.write(&path).unwrap();
    (dir, path)
}

/// The good `m`-class file's text with the first `from` on 1-based `line`
/// replaced by `to`; the result is written back and read.
fn read_corrupted(m: usize, line: usize, from: &str, to: &str) -> eusbsp::Result<MeasurementLog> {
    let (_dir, path) = written(&good_log(m));
    let text = fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    assert!(
        lines[line - 1].contains(from),
        "{from:?} not on line {line}: {}",
        lines[line - 1]
    );
    lines[line - 1] = lines[line - 1].replacen(from, to, 1);
    fs::write(&path, lines.join("\n") + "\n").unwrap();
    MeasurementLog::read(&path)
}

/// Asserts `result` is a line error at `line` whose message contains every
/// one of `words`.
fn assert_line_error(result: eusbsp::Result<MeasurementLog>, line: usize, words: &[&str]) {
    match result {
        Err(Error::Line {
            line: got, message, ..
        }) => {
            assert_eq!(got, line, "wrong line in {message:?}");
            for w in words {
                assert!(message.contains(w), "{w:?} not in {message:?}");
            }
        }
        other => panic!("expected a line error at line {line}, got {other:?}"),
    }
}

fn rejects(line: usize, from: &str, to: &str, words: &[&str]) {
    assert_line_error(read_corrupted(2, line, from, to), line, words);
}

#[test]
fn round_trip_and_byte_identical_rewrite() {
    let log = good_log(2);
    let (dir, path) = written(&log);
    let back = MeasurementLog::read(&path).unwrap();
    assert_eq!(back, log);
    assert_eq!(back.num_classes(), 2);
    assert_eq!(back.cloud_size(), Some(4));

    let again = dir.path().join("nested/folder/again.measurements.jsonl");
    back.write(&again).unwrap();
    assert_eq!(fs::read(&path).unwrap(), fs::read(&again).unwrap());

    let mut bytes = Vec::new();
    log.to_writer(&mut bytes).unwrap();
    assert_eq!(bytes, fs::read(&path).unwrap());
    // Only the two logs: no temporary files are left behind.
    assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 2);

    let text = String::from_utf8(bytes).unwrap();
    assert_eq!(text.lines().count(), 4);
    assert!(text.starts_with(r#"{"format":"eusbsp-measurements","version":1,"#));
    // Optional ground truth is skipped when absent.
    assert!(!text.lines().nth(2).unwrap().contains("gt_robot"));

    let summary = back.summary().to_string();
    for want in [
        "classes: 2 (cup, bottle)",
        "steps: 3",
        "object 1: true class cup (0), 2 observation(s)",
        "object 2: true class bottle (1), 2 observation(s)",
        "|W|: 4",
    ] {
        assert!(summary.contains(want), "{want:?} not in\n{summary}");
    }
}

#[test]
fn three_class_round_trip() {
    let log = good_log(3);
    let (_dir, path) = written(&log);
    assert_eq!(MeasurementLog::read(&path).unwrap(), log);
}

#[test]
fn write_refuses_an_invalid_log_and_leaves_nothing() {
    let mut log = good_log(2);
    log.steps[1].observations[0].gamma[0] = vec![0.9, 0.3];
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.measurements.jsonl");
    let err = log.write(&path).unwrap_err().to_string();
    assert!(err.contains("step 2") && err.contains("sum"), "{err}");
    assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn accepts_trailing_blank_lines_and_refuses_unknown_fields() {
    let (_dir, path) = written(&good_log(2));
    let text = fs::read_to_string(&path).unwrap();
    fs::write(&path, text.clone() + "\n  \n\n").unwrap();
    assert_eq!(MeasurementLog::read(&path).unwrap(), good_log(2));
    // A misspelt or foreign field is refused, naming it and the valid ones.
    let text = text.replacen(r#"{"step":2,"#, r#"{"extra":{"by":"tool"},"step":2,"#, 1);
    assert!(text.contains("\"extra\""), "fixture changed");
    fs::write(&path, text).unwrap();
    let err = MeasurementLog::read(&path).unwrap_err().to_string();
    assert!(
        err.contains(":3: ") && err.contains("unknown field `extra`, expected one of"),
        "{err}"
    );
}

#[test]
fn rejects_a_missing_file() {
    let dir = tempfile::tempdir().unwrap();
    let err = MeasurementLog::read(&dir.path().join("none.jsonl")).unwrap_err();
    assert!(matches!(err, Error::Io { .. }), "{err:?}");
}

#[test]
fn rejects_malformed_json() {
    rejects(
        3,
        r#""observations":"#,
        r#""observations""#,
        &["malformed JSON", "step"],
    );
    rejects(
        1,
        r#""noise":{"#,
        r#""noise":{{"#,
        &["malformed JSON", "header"],
    );
}

#[test]
fn rejects_a_missing_required_field() {
    rejects(
        2,
        r#""odometry":[1.0,0.0,0.125],"#,
        "",
        &["missing field `odometry`"],
    );
    rejects(
        1,
        r#""classes":["cup","bottle"],"#,
        "",
        &["missing field `classes`"],
    );
}

#[test]
fn rejects_an_empty_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.jsonl");
    for text in ["", "\n \n"] {
        fs::write(&path, text).unwrap();
        assert_line_error(MeasurementLog::read(&path), 1, &["empty"]);
    }
}

#[test]
fn rejects_a_blank_line_between_steps() {
    let (_dir, path) = written(&good_log(2));
    let text = fs::read_to_string(&path).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.insert(2, "");
    fs::write(&path, lines.join("\n")).unwrap();
    assert_line_error(MeasurementLog::read(&path), 3, &["blank"]);
}

#[test]
fn rejects_a_wrong_format() {
    rejects(
        1,
        r#""format":"eusbsp-measurements""#,
        r#""format":"eusbsp-posterior""#,
        &["format", "eusbsp-posterior", "eusbsp-measurements"],
    );
}

#[test]
fn rejects_a_wrong_version() {
    rejects(
        1,
        r#""version":1"#,
        r#""version":2"#,
        &["version 2", "version 1"],
    );
}

#[test]
fn rejects_negative_probabilities() {
    rejects(
        3,
        "[0.6,0.4]",
        "[1.4,-0.4]",
        &["step 2", "object 1", "gamma[1]", "non-negative"],
    );
}

#[test]
fn rejects_probabilities_not_summing_to_one() {
    rejects(
        4,
        "[0.8,0.2]",
        "[0.8,0.2000011]",
        &["step 3", "object 2", "gamma[2]", "sum"],
    );
}

#[test]
fn rejects_inconsistent_cloud_size() {
    rejects(
        4,
        ",[0.25,0.75]]",
        "]",
        &["step 3", "object 2", "cloud size 3", "expected 4"],
    );
}

#[test]
fn rejects_wrong_class_count() {
    rejects(
        2,
        "[0.7,0.3]",
        "[0.7,0.2,0.1]",
        &["step 1", "gamma[0]", "class", "expected 2"],
    );
}

#[test]
fn rejects_unknown_object_ids() {
    rejects(
        3,
        r#""object":2"#,
        r#""object":7"#,
        &["step 2", "unknown object id 7"],
    );
    rejects(
        1,
        r#"{"id":2,"pose""#,
        r#"{"id":9,"pose""#,
        &["ground_truth", "unknown object id 9"],
    );
}

#[test]
fn rejects_non_finite_numbers() {
    // serde_json either refuses the number or parses it as infinity: both
    // must end as an error naming the line.
    let result = read_corrupted(2, 2, "[1.0,0.0,0.125]", "[1e999,0.0,0.125]");
    assert_line_error(result, 2, &["finite"]);
    let result = read_corrupted(2, 1, r#""sigmas":[0.01,"#, r#""sigmas":[-1e999,"#);
    assert_line_error(result, 1, &["finite"]);
    rejects(3, "[0.6,0.4]", "[NaN,0.4]", &["malformed JSON"]);
}

#[test]
fn rejects_step_numbers_out_of_order() {
    rejects(
        3,
        r#""step":2"#,
        r#""step":5"#,
        &["step number 5", "expected 2"],
    );
    rejects(
        2,
        r#""step":1"#,
        r#""step":0"#,
        &["step number 0", "expected 1"],
    );
    // Swapping steps 2 and 3 breaks the order at line 3.
    let (_dir, path) = written(&good_log(2));
    let text = fs::read_to_string(&path).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.swap(2, 3);
    fs::write(&path, lines.join("\n")).unwrap();
    assert_line_error(
        MeasurementLog::read(&path),
        3,
        &["step number 3", "expected 2"],
    );
}

#[test]
fn rejects_fewer_than_two_classes() {
    rejects(
        1,
        r#"["cup","bottle"]"#,
        r#"["cup"]"#,
        &["classes", "at least 2"],
    );
}

#[test]
fn rejects_duplicate_object_ids() {
    rejects(
        1,
        r#"{"id":2,"mean""#,
        r#"{"id":1,"mean""#,
        &["duplicate object id 1"],
    );
}

#[test]
fn rejects_llambda_mean_of_wrong_length() {
    rejects(
        1,
        r#""llambda":{"mean":[0.0]"#,
        r#""llambda":{"mean":[0.0,0.0]"#,
        &["prior.llambda.mean", "length 2", "expected 1"],
    );
}

#[test]
fn rejects_llambda_cov_of_wrong_shape() {
    rejects(
        1,
        r#""cov":[[1.5]]"#,
        r#""cov":[[1.5,0.0]]"#,
        &["prior.llambda.cov", "1×1"],
    );
    rejects(
        1,
        r#""cov":[[1.5]]"#,
        r#""cov":[[1.5],[0.0]]"#,
        &["prior.llambda.cov", "1×1"],
    );
}

#[test]
fn rejects_asymmetric_llambda_cov() {
    let result = read_corrupted(3, 1, "[[1.5,0.5],[0.5,2.5]]", "[[1.5,0.5],[0.4,2.5]]");
    assert_line_error(result, 1, &["prior.llambda.cov", "symmetric"]);
}

#[test]
fn rejects_llambda_cov_not_positive_definite() {
    rejects(
        1,
        r#""cov":[[1.5]]"#,
        r#""cov":[[-1.5]]"#,
        &["positive definite"],
    );
    // Positive diagonal, but eigenvalues 4 and −2.
    let result = read_corrupted(3, 1, "[[1.5,0.5],[0.5,2.5]]", "[[1.0,3.0],[3.0,1.0]]");
    assert_line_error(result, 1, &["prior.llambda.cov", "positive definite"]);
}

#[test]
fn rejects_non_positive_sigmas() {
    rejects(
        1,
        r#""sigmas":[0.5,0.5,0.3]"#,
        r#""sigmas":[0.5,0.0,0.3]"#,
        &["prior.objects[0] (object 1).sigmas[1]", "positive"],
    );
    rejects(
        1,
        r#""motion_sigmas":[0.1,"#,
        r#""motion_sigmas":[-0.1,"#,
        &["noise.motion_sigmas[0]", "positive"],
    );
}

#[test]
fn rejects_ground_truth_class_out_of_range() {
    rejects(
        1,
        r#""class":1}"#,
        r#""class":2}"#,
        &["ground_truth", "class 2", "< 2"],
    );
}

#[test]
fn error_display_names_file_and_line() {
    let err = read_corrupted(2, 3, r#""step":2"#, r#""step":5"#).unwrap_err();
    let shown = err.to_string();
    assert!(shown.contains("run.measurements.jsonl:3: step"), "{shown}");
}
