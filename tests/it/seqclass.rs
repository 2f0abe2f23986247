//! The sequential-classification studies (thesis Ch. 5) end to end, at CI size.

use crate::common;

use common::{edited_toml, overrides, repo, set, shared_data, TestResult};
use eusbsp::experiment::sequential::SequentialExperiment;
use eusbsp::experiment::study;
use eusbsp::models::DirichletClassifierModel;
use std::path::Path;

/// The CSV files of a study folder with the timing columns cut.
fn results_without_timing(dir: &Path) -> Result<Vec<(String, String)>, Box<dyn std::error::Error>> {
    let mut out = Vec::new();
    for name in [
        "steps.csv",
        "classes.csv",
        "outcomes.csv",
        "summary.csv",
        "paired.csv",
        "models.csv",
        "clouds.csv",
        "subsampling.csv",
    ] {
        let (_, rows) = common::csv_without_timing(&dir.join(name))?;
        let mut text = String::new();
        for row in rows {
            text += &row.join(",");
            text.push('\n');
        }
        out.push((name.to_string(), text));
    }
    Ok(out)
}

#[test]
fn simulated_study_writes_every_output_and_reproduces() -> TestResult {
    let dir = tempfile::tempdir()?;
    let experiment = SequentialExperiment::load(&repo("experiments/seqclass-sim.toml"))?;
    let a = study::run(&experiment, &overrides(&dir.path().join("a"), 3))?;
    let b = study::run(&experiment, &overrides(&dir.path().join("b"), 3))?;
    for file in [
        "expected-object-1-run-1.png",
        "simplex-seq-ap-object-1-run-1.png",
        "subsampling.png",
        "run-1.rrd",
    ] {
        assert!(a.out.join(file).is_file(), "{file} not written");
    }
    assert_eq!(
        results_without_timing(&a.out)?,
        results_without_timing(&b.out)?
    );
    // Four methods over 3 runs of one object; AP holds 100·10⁴ points after image 5.
    assert_eq!(a.report.methods.len(), 4);
    assert!(a.report.methods.iter().all(|m| m.sequences == 3));
    let steps = std::fs::read_to_string(a.out.join("steps.csv"))?;
    assert!(
        steps
            .lines()
            .any(|l| l.contains(",seq-ap,5,image 5,1000000,")),
        "AP's last cloud"
    );
    assert!(
        steps
            .lines()
            .any(|l| l.contains(",seq-ss-100,5,image 5,100,")),
        "SS's last cloud"
    );
    // SS agrees with AP within a stated bound: mean max |ΔE(λ)| below 0.1.
    let ss = a
        .report
        .methods
        .iter()
        .find(|m| m.method == "seq-ss-100")
        .ok_or("no SS")?;
    assert!(ss.mean_max_diff_to_ap < 0.1, "{}", ss.mean_max_diff_to_ap);
    // paired.csv against outcomes.csv, recomputed here: every pair of methods
    // (each against those after it) on the per-(run, object) final MSDE.
    let read = |name: &str| -> Result<Vec<Vec<String>>, Box<dyn std::error::Error>> {
        let text = std::fs::read_to_string(a.out.join(name))?;
        Ok(text
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect())
    };
    let outcomes = read("outcomes.csv")?;
    let final_msde = |method: &str| -> Vec<f64> {
        outcomes
            .iter()
            .filter(|r| r[3] == method)
            .map(|r| r[8].parse().unwrap_or(f64::NAN))
            .collect()
    };
    let methods = ["seq-naive", "seq-model", "seq-ap", "seq-ss-100"];
    let paired = read("paired.csv")?;
    assert_eq!(paired.len(), 6 * 2, "6 pairs × 2 metrics");
    for (i, method) in methods.iter().enumerate() {
        for baseline in &methods[i + 1..] {
            let d: Vec<f64> = final_msde(method)
                .iter()
                .zip(final_msde(baseline))
                .map(|(x, y)| x - y)
                .collect();
            let mean = d.iter().sum::<f64>() / d.len() as f64;
            let row = paired
                .iter()
                .find(|r| r[1] == "final_msde" && r[2] == *method && r[3] == *baseline)
                .ok_or_else(|| format!("no row {method} − {baseline}"))?;
            assert_eq!(row[4], d.len().to_string());
            let got: f64 = row[5].parse()?;
            assert!(
                (got - mean).abs() < 1e-12,
                "{method} − {baseline}: {got} vs {mean}"
            );
            let lower = d.iter().filter(|v| **v < 0.0).count();
            assert_eq!(row[8], lower.to_string(), "{method} − {baseline}");
        }
    }
    Ok(())
}

/// The documented generator of `seqclass-sim.toml`: every image mean favours
/// a wrong class while the true class's model L_3 is the largest there.
#[test]
fn simulated_image_means_are_ambiguous_as_documented() -> TestResult {
    let table: toml::Table = toml::from_str(&std::fs::read_to_string(repo(
        "experiments/seqclass-sim.toml",
    ))?)?;
    let theta: Vec<Vec<f64>> = table["model"]["theta"].clone().try_into()?;
    let model = DirichletClassifierModel::new(&theta)?;
    let truth = usize::try_from(
        table["sequence"]["true_class"]
            .as_integer()
            .ok_or("true_class")?,
    )?;
    let means: Vec<Vec<f64>> = table["sequence"]["image_means"].clone().try_into()?;
    let argmax = |v: &[f64]| {
        (0..v.len())
            .max_by(|&a, &b| v[a].total_cmp(&v[b]))
            .unwrap_or(0)
    };
    for mu in &means {
        let mut ln_l = vec![0.0; mu.len()];
        model.ln_likelihoods_into(mu, &mut ln_l);
        assert_ne!(argmax(mu), truth, "{mu:?} favours the true class");
        assert_eq!(
            argmax(&ln_l),
            truth,
            "{mu:?}: L is largest for another class"
        );
    }
    Ok(())
}

#[test]
fn all_pairs_over_its_limit_is_refused_before_anything_is_written() -> TestResult {
    let dir = tempfile::tempdir()?;
    let config = dir.path().join("study.toml");
    edited_toml(&repo("experiments/seqclass-sim.toml"), &config, |t| {
        let study = t["study"].as_table_mut().unwrap();
        let methods = study["methods"].as_array_mut().unwrap();
        methods[2] = toml::Value::Table(toml::toml! { kind = "seq-ap"
        max_points = 50000 });
        set(study, "runs", 1);
    })?;
    let experiment = SequentialExperiment::load(&config)?;
    let out = dir.path().join("out");
    let err = study::run(&experiment, &overrides(&out, 1)).unwrap_err();
    let message = format!("{err:#}");
    assert!(
        message.contains("after image 4") && message.contains("max_points = 50000"),
        "{message}"
    );
    assert!(!out.exists(), "files written before the refusal");
    Ok(())
}

#[test]
fn bad_study_files_name_the_field() -> TestResult {
    let dir = tempfile::tempdir()?;
    let text = std::fs::read_to_string(repo("experiments/seqclass-sim.toml"))?;
    let cases = [
        ("{ kind = \"seq-ss\", samples = 100 }", "{ kind = \"seq-ss\", samples = 0 }", "study.methods[3].samples"),
        ("{ kind = \"seq-ss\", samples = 100 }", "{ kind = \"seq-ss\", beliefs = 3 }", "unknown field `beliefs`"),
        ("{ kind = \"seq-ap\" },", "", "add a { kind = \"seq-ap\" } method"),
        ("[6.0, 1.0, 1.0]", "[6.0, 1.0]", "theta[0]"),
        ("[6.0, 1.0, 1.0]", "[6.0, 0.0, 1.0]", "theta[0]"),
        ("true_class = 2", "true_class = 3", "sequence.true_class"),
        ("concentration = 20.0", "concentration = -1.0", "sequence.concentration"),
        ("[0.30, 0.40, 0.30]", "[0.30, 0.40, 0.40]", "sequence.image_means[0]"),
        ("[study]", "[detections]\nsummaries = \"x\"\nground_truth = \"y\"\nclasses = []\ncloud_size = 10\n[study]", "exactly one of [sequence]"),
        ("[study]", "[studdy]", "unknown field `studdy`"),
    ];
    for (from, to, want) in cases {
        assert!(text.contains(from), "fixture lacks {from:?}");
        let path = dir.path().join("bad.toml");
        std::fs::write(&path, text.replacen(from, to, 1))?;
        let err = SequentialExperiment::load(&path).unwrap_err().to_string();
        assert!(
            err.starts_with(&path.display().to_string()) && err.contains(want),
            "{want:?} not in {err:?}"
        );
    }
    Ok(())
}

/// The real-data study at CI size (one run): every object of Home_005 that
/// has a true class, classified with a model that never saw it.
#[test]
#[ignore = "needs the shared data (../shared/data/avd-home005); scripts/test runs it"]
fn real_avd_sequential_study_runs_on_the_shared_summaries() -> TestResult {
    let dir = tempfile::tempdir()?;
    let config = dir.path().join("study.toml");
    let summaries = shared_data("avd-home005/classification_data_vgg.json");
    edited_toml(
        &repo("experiments/seqclass-avd-home005.toml"),
        &config,
        |t| {
            let detections = t["detections"].as_table_mut().unwrap();
            set(detections, "summaries", summaries.display().to_string());
            set(
                detections,
                "ground_truth",
                repo("data-prep/avd-home005.toml").display().to_string(),
            );
        },
    )?;
    let experiment = SequentialExperiment::load(&config)?;
    let report = study::run(&experiment, &overrides(&dir.path().join("out"), 1))?;
    // 11 instances have a true class (instance 10 has none).
    assert!(
        report.report.methods.iter().all(|m| m.sequences == 11),
        "{:?}",
        report.report.methods
    );
    let models = std::fs::read_to_string(report.out.join("models.csv"))?;
    // Instance 23 is Home_005's only soap dispenser: left out, its class has no data.
    assert!(
        models
            .lines()
            .any(|l| l.starts_with("1,23,soap dispenser,1 1 1,0,false,true")),
        "{models}"
    );
    let outcomes = std::fs::read_to_string(report.out.join("outcomes.csv"))?;
    assert!(
        outcomes.lines().any(|l| l.contains(",seq-ap,5,")),
        "AP sees 5 images"
    );
    Ok(())
}
