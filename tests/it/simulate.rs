//! The simulated five-object study end to end: the log the simulator writes
//! is accepted by the reader, is reproducible byte for byte, sees each object
//! from the intended viewpoint, and corrupted copies are rejected by
//! `eusbsp inspect` with a clear message and a non-zero exit.

use eusbsp::experiment::ExperimentConfig;
use eusbsp::io::measurement_log::MeasurementLog;
use eusbsp::math::geometry::{relative_pose, Pose2, Viewpoint};
use eusbsp::worlds::sim::simulate;
use std::path::{Path, PathBuf};
use std::process::Command;

fn experiment(name: &str) -> ExperimentConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("experiments")
        .join(name);
    ExperimentConfig::load(&path).expect("experiment config is valid")
}

fn eusbsp(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .args(args)
        .output()
        .expect("run eusbsp")
}

#[test]
fn five_object_log_is_valid_and_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.measurements.jsonl");
    let b = dir.path().join("b.measurements.jsonl");
    for out in [&a, &b] {
        let o = eusbsp(&["simulate", "--seed", "7", "--out", out.to_str().unwrap()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert_eq!(
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        "same seed, same bytes"
    );
    let c = dir.path().join("c.measurements.jsonl");
    assert!(
        eusbsp(&["simulate", "--seed", "8", "--out", c.to_str().unwrap()])
            .status
            .success()
    );
    assert_ne!(
        std::fs::read(&a).unwrap(),
        std::fs::read(&c).unwrap(),
        "another seed differs"
    );

    let log = MeasurementLog::read(&a).expect("the reader accepts the simulator's log");
    assert_eq!(log.steps.len(), 20);
    assert_eq!(log.cloud_size(), Some(100));
    let summary = log.summary();
    assert_eq!(summary.objects.len(), 5);
    assert!(
        summary.objects.iter().all(|o| o.observations >= 5),
        "{summary}"
    );
    let o = eusbsp(&["inspect", a.to_str().unwrap()]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("objects: 5"));

    let p = dir.path().join("a.posterior.jsonl");
    let png = dir.path().join("a.png");
    let o = eusbsp(&[
        "infer",
        "--log",
        a.to_str().unwrap(),
        "--summary",
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("MSDE"));
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
    let o = eusbsp(&["inspect", p.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && text.contains("posterior log") && text.contains("object 3"),
        "{text}"
    );
}

#[test]
fn the_embedded_default_is_the_experiment_file() {
    assert_eq!(
        ExperimentConfig::embedded_default().unwrap(),
        experiment("sim-inference-five-objects.toml")
    );
}

/// Mean viewpoint ψ (degrees, circular mean) of each object over the run.
fn mean_viewpoints(log: &MeasurementLog) -> Vec<(u32, f64)> {
    let gt = log.header.ground_truth.as_ref().unwrap();
    gt.objects
        .iter()
        .map(|o| {
            let (mut s, mut c) = (0.0, 0.0);
            for step in &log.steps {
                if step.observations.iter().any(|ob| ob.object == o.id) {
                    let robot = Pose2::from(step.gt_robot.unwrap());
                    let psi = Viewpoint::from_relative_pose(
                        &relative_pose(&Pose2::from(o.pose), &robot),
                        0.0,
                    )
                    .psi;
                    s += psi.sin();
                    c += psi.cos();
                }
            }
            (o.id, s.atan2(c).to_degrees())
        })
        .collect()
}

#[test]
fn objects_are_seen_from_the_thesis_viewpoints() {
    let log = simulate(&experiment("sim-inference-five-objects.toml").world, 1).unwrap();
    let wanted = [(1, 180.0), (2, 180.0), (3, 0.0), (4, 90.0), (5, -90.0)];
    for ((id, psi), (wid, want)) in mean_viewpoints(&log).into_iter().zip(wanted) {
        assert_eq!(id, wid);
        let diff = eusbsp::math::geometry::wrap_angle((psi - want).to_radians()).to_degrees();
        assert!(
            diff.abs() < 15.0,
            "object {id}: mean ψ {psi:.1}°, wanted {want}°"
        );
    }
    let classes: Vec<usize> = log
        .header
        .ground_truth
        .unwrap()
        .objects
        .iter()
        .map(|o| o.class)
        .collect();
    assert_eq!(classes, vec![0, 0, 1, 1, 0]);
}

#[test]
fn random_variant_draws_poses_from_the_seed() {
    let cfg = experiment("sim-inference-random.toml");
    let a = simulate(&cfg.world, 3).unwrap();
    let b = simulate(&cfg.world, 3).unwrap();
    let c = simulate(&cfg.world, 4).unwrap();
    assert_eq!(a, b);
    let poses = |l: &MeasurementLog| l.header.ground_truth.clone().unwrap().objects;
    assert_ne!(poses(&a), poses(&c));
    assert_eq!(poses(&a).len(), 5);
}

/// Writes `text` with line `line` (1-based) replaced by `edit(line)`.
fn corrupt(
    src: &Path,
    dir: &Path,
    name: &str,
    line: usize,
    edit: impl Fn(&str) -> String,
) -> PathBuf {
    let text = std::fs::read_to_string(src).unwrap();
    let lines: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i + 1 == line {
                edit(l)
            } else {
                l.to_string()
            }
        })
        .collect();
    let path = dir.join(name);
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    path
}

#[test]
fn inspect_rejects_corrupted_copies() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.measurements.jsonl");
    let log = simulate(&experiment("sim-inference-five-objects.toml").world, 2).unwrap();
    log.write(&good).unwrap();
    // Step 2 has observations (objects 1 and 2 are in view from the start).
    let step2 = std::fs::read_to_string(&good)
        .unwrap()
        .lines()
        .nth(2)
        .unwrap()
        .to_string();
    assert!(step2.contains("\"gamma\""));
    let first_p = {
        let v: serde_json::Value = serde_json::from_str(&step2).unwrap();
        v["observations"][0]["gamma"][0][0].as_f64().unwrap()
    };
    let p_text = serde_json::to_string(&first_p).unwrap();
    type Case = (
        &'static str,
        usize,
        Box<dyn Fn(&str) -> String>,
        &'static str,
    );
    let cases: Vec<Case> = vec![
        (
            "json",
            3,
            Box::new(|l: &str| l[..l.len() / 2].to_string()),
            "malformed json",
        ),
        (
            "format",
            1,
            Box::new(|l: &str| l.replace("eusbsp-measurements", "other")),
            "format",
        ),
        (
            "version",
            1,
            Box::new(|l: &str| l.replace("\"version\":1", "\"version\":9")),
            "version",
        ),
        (
            "negative",
            3,
            Box::new({
                let p = p_text.clone();
                move |l: &str| l.replacen(&format!("[[{p}"), "[[-0.5", 1)
            }),
            "negative",
        ),
        (
            "sum",
            3,
            Box::new({
                let p = p_text.clone();
                move |l: &str| l.replacen(&format!("[[{p}"), "[[0.999", 1)
            }),
            "sum",
        ),
        (
            "size",
            3,
            Box::new(|l: &str| l.replacen("]]}", "],[0.5,0.5]]}", 1)),
            "cloud size",
        ),
        (
            "classes",
            3,
            Box::new(|l: &str| l.replacen("[[", "[[0.0,", 1)),
            "class",
        ),
        (
            "unknown-id",
            3,
            Box::new(|l: &str| l.replacen("\"object\":1", "\"object\":99", 1)),
            "unknown object",
        ),
        (
            "twice",
            3,
            Box::new(|l: &str| {
                // Repeat the step's first observation.
                let start = l.find("[{\"object\"").unwrap() + 1;
                let end = l[start..].find("]]}").unwrap() + start + 3;
                let first = l[start..end].to_string();
                format!("{}{},{}", &l[..start], first, &l[start..])
            }),
            "observed twice",
        ),
        (
            "non-finite",
            3,
            Box::new(|l: &str| l.replacen("\"odometry\":[", "\"odometry\":[1e999,", 1)),
            "finite",
        ),
    ];
    let truncated = corrupt(&good, dir.path(), "header.jsonl", 1, |l: &str| {
        l[..40].to_string()
    });
    let o = eusbsp(&["inspect", truncated.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("header.jsonl:1") && err.contains("column"),
        "{err}"
    );
    // `infer` refuses a log whose model is unknown or disagrees with its classes, before solving.
    for (name, from, to, needle) in [
        (
            "model",
            "\"name\":\"sim-equal-cov\"",
            "\"name\":\"sim-nope\"",
            "unknown analytic model",
        ),
        (
            "count",
            "\"name\":\"sim-equal-cov\"",
            "\"name\":\"sim-mclass\",\"m\":3",
            "3 classes",
        ),
    ] {
        let bad = corrupt(
            &good,
            dir.path(),
            &format!("infer-{name}.jsonl"),
            1,
            |l: &str| l.replace(from, to),
        );
        let o = eusbsp(&["infer", "--log", bad.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(needle) && err.contains(":1:"),
            "{name}: {err}"
        );
    }
    for (name, line, edit, needle) in cases {
        let bad = corrupt(&good, dir.path(), &format!("{name}.jsonl"), line, edit);
        let o = eusbsp(&["inspect", bad.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{name}: accepted");
        assert!(
            err.contains(&format!("{name}.jsonl:{line}")),
            "{name}: no file:line in {err}"
        );
        assert!(
            err.to_lowercase().contains(needle),
            "{name}: {err:?} lacks {needle:?}"
        );
    }
}

/// `tests/fixtures/five-objects-seed3-6steps.measurements.jsonl`, which the
/// planning unit tests read (they sit below the simulation's layer), is the
/// first 6 steps of the embedded five-object study with seed 3, and that
/// study's camera is the default one they assume.
#[test]
fn the_planning_fixture_is_the_five_object_study() {
    let config = ExperimentConfig::embedded_default().unwrap();
    assert_eq!(
        config.world.camera,
        eusbsp::math::camera::CameraConfig::default()
    );
    let mut log = simulate(&config.world, 3).unwrap();
    log.steps.truncate(6);
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/five-objects-seed3-6steps.measurements.jsonl");
    assert_eq!(MeasurementLog::read(&path).unwrap(), log);
}
