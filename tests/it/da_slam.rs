//! The DA-aware SLAM studies (thesis Ch. 3) end to end, at CI size: every
//! output written, the same seed giving the same results, the baseline
//! paired across α, and bad study files refused with one clear error.

use crate::common;

use common::{
    csv_without_timing, edited_toml, overrides, prepared_scene, repo, set, shared_data, CsvTable,
    TestResult,
};
use eusbsp::experiment::da_slam::DaSlamExperiment;
use eusbsp::experiment::study;
use std::path::Path;

/// A field the edit must name in its error, and the edit.
type BadEdit = (&'static str, Box<dyn Fn(&mut toml::Table)>);

/// steps.csv without its timing column.
fn steps_without_timing(dir: &Path) -> Result<CsvTable, Box<dyn std::error::Error>> {
    csv_without_timing(&dir.join("steps.csv"))
}

#[test]
fn aliased_study_writes_every_output_and_reproduces() -> TestResult {
    let dir = tempfile::tempdir()?;
    let experiment = DaSlamExperiment::load(&repo("experiments/da-slam-aliased.toml"))?;
    let a = study::run(&experiment, &overrides(&dir.path().join("a"), 2))?;
    let b = study::run(&experiment, &overrides(&dir.path().join("b"), 2))?;
    for file in ["steps.csv", "summary.csv", "paired.csv", "run-1.rrd"] {
        assert!(a.out.join(file).is_file(), "{file} missing");
    }
    if a.written.warnings.iter().all(|w| !w.contains("font")) {
        for file in [
            "metrics-alpha-0.25-run-1.png",
            "da-bars-alpha-0.25-run-1.png",
            "components-alpha-0.25-run-1.png",
        ] {
            assert!(a.out.join(file).is_file(), "{file} missing");
        }
    }
    // The recording reads back with every method's components, DA bars and
    // curves over the 30 steps, and the layout.
    let summary = eusbsp::io::inspect::inspect(&a.out.join("run-1.rrd"))?;
    for entity in [
        "world/semantic/components [LineStrips2D]: 30 row(s)",
        "world/geometric/components [LineStrips2D]: 30 row(s)",
        "da/semantic/marginal [BarChart]: 30 row(s)",
        "metrics/geometric/da_entropy [Scalars]: 30 row(s)",
        "world/truth/robot [Points2D]: 30 row(s)",
        "world/objects/fronts [Arrows2D]",
    ] {
        assert!(summary.contains(entity), "{entity} missing from\n{summary}");
    }
    assert!(!summary.contains("blueprint: 0 chunks"), "{summary}");
    // 2 methods × 2 runs × 30 steps.
    let (header, rows) = steps_without_timing(&a.out)?;
    assert_eq!(rows.len(), 120);
    assert_eq!(steps_without_timing(&a.out)?, steps_without_timing(&b.out)?);
    assert_eq!(a.report.summary.len(), 2);
    assert!(a
        .report
        .paired
        .iter()
        .all(|p| p.method == "semantic" && p.baseline == "geometric"));
    // Every DA marginal is a distribution and every count is sane.
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .ok_or(format!("no column {name}"))
    };
    let (w, h, comps) = (
        col("da_heaviest_weight")?,
        col("da_entropy")?,
        col("components")?,
    );
    for r in &rows {
        let weight: f64 = r[w].parse()?;
        let entropy: f64 = r[h].parse()?;
        let components: usize = r[comps].parse()?;
        assert!(weight > 0.0 && weight <= 1.0 + 1e-12, "{r:?}");
        assert!(
            entropy >= 0.0 && entropy <= (components as f64).ln() + 1e-9,
            "{r:?}"
        );
        assert!((1..=2000).contains(&components), "{r:?}");
    }
    Ok(())
}

/// The geometric baseline ignores α, and its tracks and geometric noise come
/// from streams of their own: its rows are identical at every α (the
/// comparisons are paired), while the semantic method's differ.
#[test]
fn the_alpha_sweep_pairs_the_baseline_across_alpha() -> TestResult {
    let dir = tempfile::tempdir()?;
    let config = dir.path().join("sweep.toml");
    edited_toml(
        &repo("experiments/da-slam-alpha-sweep.toml"),
        &config,
        |t| {
            let study = t["da_slam"].as_table_mut().unwrap();
            set(
                study,
                "alphas",
                toml::Value::Array(vec![0.0.into(), 0.5.into()]),
            );
        },
    )?;
    let experiment = DaSlamExperiment::load(&config)?;
    let report = study::run(&experiment, &overrides(&dir.path().join("out"), 2))?;
    let (header, rows) = steps_without_timing(&report.out)?;
    let col = |name: &str| header.iter().position(|h| h == name).unwrap_or(0);
    let (alpha, method) = (col("alpha"), col("method"));
    let of = |a: &str, m: &str| -> Vec<Vec<String>> {
        rows.iter()
            .filter(|r| r[alpha] == a && r[method] == m)
            .map(|r| {
                r.iter()
                    .enumerate()
                    .filter(|(i, _)| *i != alpha)
                    .map(|(_, v)| v.clone())
                    .collect()
            })
            .collect()
    };
    assert_eq!(of("0", "geometric").len(), 20);
    assert_eq!(of("0", "geometric"), of("0.5", "geometric"));
    assert_ne!(of("0", "semantic"), of("0.5", "semantic"));
    assert!(report.out.join("alpha-sweep.png").is_file() || !report.written.warnings.is_empty());
    Ok(())
}

#[test]
fn bad_study_files_are_one_clear_error() -> TestResult {
    let dir = tempfile::tempdir()?;
    let cases: [BadEdit; 5] = [
        (
            "da_slam.alphas: expected at least one α",
            Box::new(|t| {
                set(
                    t["da_slam"].as_table_mut().unwrap(),
                    "alphas",
                    toml::Value::Array(vec![]),
                )
            }),
        ),
        (
            "da_slam.alphas[0]",
            Box::new(|t| {
                set(
                    t["da_slam"].as_table_mut().unwrap(),
                    "alphas",
                    toml::Value::Array(vec![1.5.into()]),
                )
            }),
        ),
        (
            "world.range_bearing_variances",
            Box::new(|t| {
                set(
                    t["world"].as_table_mut().unwrap(),
                    "range_bearing_variances",
                    toml::Value::Array(vec![0.1.into(), (-1.0).into()]),
                )
            }),
        ),
        (
            "unknown field",
            Box::new(|t| {
                t["da_slam"]
                    .as_table_mut()
                    .unwrap()
                    .insert("prune".into(), 0.5.into());
            }),
        ),
        (
            "da_slam.belief.prune_ratio",
            Box::new(|t| {
                let belief = t["da_slam"].as_table_mut().unwrap()["belief"]
                    .as_table_mut()
                    .unwrap();
                set(belief, "prune_ratio", 2.0);
            }),
        ),
    ];
    for (expected, edit) in cases {
        let config = dir.path().join("bad.toml");
        edited_toml(&repo("experiments/da-slam-aliased.toml"), &config, |t| {
            edit(t)
        })?;
        let err = DaSlamExperiment::load(&config)
            .err()
            .ok_or(format!("{expected}: the bad file must be refused"))?
            .to_string();
        assert!(
            err.contains(expected) && err.contains("bad.toml"),
            "{expected}: {err}"
        );
        assert_eq!(err.lines().count(), 1, "{err}");
    }
    Ok(())
}

/// The real scene with DA hidden, at CI size: one path of five images.
#[test]
#[ignore = "needs the shared data: EUSBSP_SHARED_DATA (scripts/test sets it where ../shared/data exists)"]
fn real_scene_with_hidden_da_is_scored_against_the_instance_ids() -> TestResult {
    let _ = shared_data("avd-home005");
    let dir = tempfile::tempdir()?;
    let scene = prepared_scene(dir.path())?;
    let config = dir.path().join("study.toml");
    edited_toml(
        &repo("experiments/da-slam-avd-home005.toml"),
        &config,
        |t| {
            common::use_prepared_scene(t["scene"].as_table_mut().unwrap(), &scene);
            let p = t["paths"].as_table_mut().unwrap();
            set(
                p,
                "start_images",
                toml::Value::Array(vec!["000510000580101.jpg".into()]),
            );
            set(p, "steps", 5);
        },
    )?;
    let experiment = DaSlamExperiment::load(&config)?;
    let report = study::run(&experiment, &overrides(&dir.path().join("out"), 1))?;
    let (header, rows) = steps_without_timing(&report.out)?;
    assert_eq!(rows.len(), 10, "2 methods × 5 steps");
    let detections = header
        .iter()
        .position(|h| h == "detections")
        .ok_or("no detections column")?;
    assert!(
        rows.iter().any(|r| r[detections] != "0"),
        "the path sees objects"
    );
    assert!(
        report
            .report
            .summary
            .iter()
            .all(|s| (0.0..=1.0).contains(&s.da_correct_share)),
        "{:?}",
        report.report.summary
    );
    Ok(())
}
