//! Rerun recordings: a short study writes `run-<seed>.rrd`, and
//! `eusbsp inspect` reads it back, consistent with the CSV results.

use crate::common;
use common::TestResult;

use eusbsp::experiment::closed_loop::ClosedLoopReport;
use eusbsp::experiment::study::Finished;
use eusbsp::experiment::StudyOverrides;
use eusbsp::experiment::{ExperimentConfig, StudyConfig};
use eusbsp::viz::record::RecordingTarget;
use std::error::Error;
use std::path::Path;
use std::process::Command;

const STEPS: usize = 4;

/// The default planning study, shortened: two planning methods (their own
/// paths) and two inference methods (the shared path).
fn short_study() -> Result<ExperimentConfig, Box<dyn Error>> {
    default_world_with(&format!(
        "[study]\nruns = 1\nseed = 3\nsteps = {STEPS}\nplanner = {{ kind = \"myopic\", samples = 2 }}\n\
         methods = [{{ kind = \"jlp-bsp\", reward = \"r2\" }}, {{ kind = \"weu-bsp\" }}, {{ kind = \"jlp\", form = \"latest\" }}, {{ kind = \"weu\" }}]\n"
    ))
}

/// The default study's world (its fixed path cut to `STEPS`) with `study`
/// (a `[study]` table) as its study.
fn default_world_with(study: &str) -> Result<ExperimentConfig, Box<dyn Error>> {
    #[derive(serde::Deserialize)]
    struct StudyTable {
        study: StudyConfig,
    }
    let mut config = ExperimentConfig::embedded_study()?;
    config.world.trajectory = vec![format!("forward*{STEPS}")];
    config.study = toml::from_str::<StudyTable>(study)?.study;
    config.study.validate()?;
    Ok(config)
}

/// Runs `config` into `out`, its recording going to `recording` (default:
/// `out/run-<seed>.rrd`).
fn study_into(
    config: &ExperimentConfig,
    out: &Path,
    recording: Option<RecordingTarget>,
) -> eusbsp::Result<Finished<ClosedLoopReport>> {
    crate::common::run_closed_loop(
        config,
        &StudyOverrides {
            out: Some(out.to_path_buf()),
            recording,
            ..StudyOverrides::default()
        },
    )
}

/// Runs the short study into `out`, its recording going to `recording`
/// (default: `out/run-3.rrd`).
fn run_short_study(out: &Path, recording: Option<RecordingTarget>) -> TestResult {
    study_into(&short_study()?, out, recording)?;
    Ok(())
}

fn inspect_json(path: &Path) -> Result<serde_json::Value, Box<dyn Error>> {
    let out = Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .args(["inspect", "--json"])
        .arg(path)
        .output()?;
    if !out.status.success() {
        return Err(format!("inspect failed: {}", String::from_utf8_lossy(&out.stderr)).into());
    }
    Ok(serde_json::from_slice(&out.stdout)?)
}

/// The last step's value of `column` per method, from `<method>.csv`.
fn final_csv(dir: &Path, method: &str, column: &str) -> Result<f64, Box<dyn Error>> {
    let text = std::fs::read_to_string(dir.join(format!("{method}.csv")))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().ok_or("empty csv")?.split(',').collect();
    let i = header
        .iter()
        .position(|h| *h == column)
        .ok_or("no column")?;
    let last = lines.last().ok_or("no rows")?;
    Ok(last.split(',').nth(i).ok_or("short row")?.parse()?)
}

#[test]
fn a_study_recording_reads_back_with_inspect() -> TestResult {
    let config = short_study()?;
    let dir = tempfile::tempdir()?;
    let report = study_into(&config, dir.path(), None)?;
    let rrd = dir.path().join("run-3.rrd");
    assert!(
        report.written.files.contains(&rrd),
        "the report lists the recording"
    );
    let summary = inspect_json(&rrd)?;
    assert_eq!(summary["application_ids"], serde_json::json!(["eusbsp"]));
    assert_eq!(summary["timelines"]["step"], serde_json::json!([1, STEPS]));
    let entities = summary["entities"].as_object().ok_or("entities")?;
    // Ground truth: static, one row per object.
    for id in 1..=9 {
        let e = &entities[&format!("world/ground_truth/objects/{id}")];
        assert_eq!(e["static_rows"], 1, "object {id}");
        assert_eq!(e["archetypes"], serde_json::json!(["Arrows2D"]));
    }
    let methods = ["jlp-bsp-r2", "weu-r2", "jlp-latest", "weu"];
    for m in methods {
        // One row per step for every per-step entity.
        for path in [
            format!("world/{m}/trajectory"),
            format!("world/{m}/robot"),
            format!("metrics/{m}/entropy_sum"),
            format!("metrics/{m}/step_seconds"),
        ] {
            let e = entities.get(&path).ok_or(format!("{path} missing"))?;
            assert_eq!(e["rows"], STEPS, "{path}");
            let per_step = e["rows_per_step"].as_object().ok_or("rows_per_step")?;
            assert_eq!(per_step.len(), STEPS, "{path}");
            assert!(per_step.values().all(|v| v == 1), "{path}: {per_step:?}");
        }
        // The recorded final metrics are the CSV's.
        for (metric, column) in [("entropy_sum", "entropy_sum"), ("msde", "msde")] {
            let recorded = summary["final_metrics"][m][metric]
                .as_f64()
                .ok_or(format!("{m}: final {metric} missing"))?;
            let csv = final_csv(dir.path(), m, column)?;
            assert!(
                (recorded - csv).abs() <= 1e-12 * csv.abs().max(1.0),
                "{m} {metric}: recorded {recorded}, csv {csv}"
            );
        }
    }
    // Planning methods: their own true path, their candidates, their reward.
    for m in ["jlp-bsp-r2", "weu-r2"] {
        for path in [
            format!("world/{m}/true_robot"),
            format!("world/{m}/plan/candidates"),
            format!("metrics/{m}/reward"),
        ] {
            assert_eq!(entities[&path]["rows"], STEPS, "{path}");
        }
        let reward = summary["final_metrics"][m]["reward"]
            .as_f64()
            .ok_or("reward")?;
        assert!((reward - final_csv(dir.path(), m, "reward")?).abs() < 1e-12);
    }
    // The inference methods follow the shared path, logged once per step.
    assert_eq!(entities["world/ground_truth/robot"]["rows"], STEPS);
    assert!(!entities.contains_key("world/jlp-latest/plan/candidates"));
    // Per object: E(λ) and σ bars, H(λ), the simplex picture, the pose.
    let seen: Vec<&String> = entities
        .keys()
        .filter(|k| {
            k.starts_with("classification/jlp-latest/objects/") && k.ends_with("/expected_lambda")
        })
        .collect();
    assert!(!seen.is_empty(), "JLP saw no object in {STEPS} steps");
    for path in seen {
        let object = path.trim_end_matches("/expected_lambda");
        assert_eq!(
            entities[path.as_str()]["archetypes"],
            serde_json::json!(["BarChart"])
        );
        for child in ["sigma", "entropy", "simplex"] {
            assert!(
                entities.contains_key(&format!("{object}/{child}")),
                "{object}/{child}"
            );
        }
        let id = object.rsplit('/').next().ok_or("id")?;
        let pose = format!("world/jlp-latest/objects/{id}/covariance");
        assert_eq!(
            entities[&pose]["archetypes"],
            serde_json::json!(["LineStrips2D"])
        );
    }
    assert!(entities.contains_key("events"), "first-seen events");

    // The same recording as text, for people.
    let out = Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .arg("inspect")
        .arg(&rrd)
        .output()?;
    let text = String::from_utf8(out.stdout)?;
    assert!(out.status.success());
    assert!(text.contains("application id: eusbsp"), "{text}");
    assert!(text.contains("timeline step: 1..=4"), "{text}");
    Ok(())
}

#[test]
fn no_rrd_writes_no_recording_and_a_seed_pattern_names_the_file() -> TestResult {
    let dir = tempfile::tempdir()?;
    run_short_study(&dir.path().join("off"), Some(RecordingTarget::Off))?;
    let written: Vec<_> = std::fs::read_dir(dir.path().join("off"))?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "rrd"))
        .collect();
    assert!(written.is_empty(), "{written:?}");
    let pattern = dir.path().join("elsewhere/rec-{seed}.rrd");
    run_short_study(&dir.path().join("on"), Some(RecordingTarget::File(pattern)))?;
    assert!(dir.path().join("elsewhere/rec-3.rrd").is_file());
    // No temporary file is left behind.
    let left: Vec<_> = std::fs::read_dir(dir.path().join("elsewhere"))?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name())
        .collect();
    assert_eq!(left.len(), 1, "{left:?}");
    Ok(())
}

#[test]
fn inspect_rejects_a_damaged_recording_with_the_file_name() -> TestResult {
    let dir = tempfile::tempdir()?;
    run_short_study(dir.path(), None)?;
    let bytes = std::fs::read(dir.path().join("run-3.rrd"))?;
    for (name, content) in [
        ("truncated.rrd", &bytes[..bytes.len() / 2]),
        ("text.rrd", &b"not a recording at all\n"[..]),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, content)?;
        let err = eusbsp::io::rrd::inspect_rrd(&path)
            .err()
            .ok_or(format!("{name} was accepted"))?;
        assert!(err.to_string().contains(name), "{err}");
    }
    Ok(())
}

#[test]
fn a_failed_run_leaves_no_recording_behind() -> TestResult {
    // MH-BSP with more beliefs than cloud members fails after JLP-BSP ran.
    let config = default_world_with(
        "[study]\nsteps = 2\nplanner = { kind = \"myopic\", samples = 1 }\n\
         methods = [{ kind = \"jlp-bsp\", reward = \"r2\" }, { kind = \"mh-bsp\", reward = \"r2\", beliefs = 50 }]\n",
    )?;
    let dir = tempfile::tempdir()?;
    let err = study_into(&config, dir.path(), None)
        .err()
        .ok_or("the study should fail")?;
    assert!(err.to_string().contains("beliefs"), "{err}");
    let left: Vec<String> = std::fs::read_dir(dir.path())?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".rrd"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    Ok(())
}
