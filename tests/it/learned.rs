//! Learned classifier uncertainty models: training on simulated sets,
//! recovery of the analytic model, the effect of κ, saving and reloading,
//! bad model folders, and a study driven by a learned model.

use crate::common;
use common::TestResult;

use eusbsp::math::geometry::Viewpoint;
use eusbsp::models::learned::evaluate::evaluate;
use eusbsp::models::learned::{LearnedModel, TrainingConfig};
use eusbsp::models::training_set::{simulate, ViewpointLayout};
use eusbsp::models::{ClassifierModelSpec, ClassifierUncertaintyModel};
use eusbsp_train::train_to_folder;
use rand::{RngExt, SeedableRng};
use std::error::Error;
use std::path::{Path, PathBuf};

/// A simulated training set written to `dir/name.csv`.
fn simulated_set(
    dir: &Path,
    name: &str,
    model: &str,
    viewpoints: usize,
    seed: u64,
) -> Result<PathBuf, Box<dyn Error>> {
    let spec = ClassifierModelSpec::Analytic {
        name: model.into(),
        m: None,
    };
    let model = spec.build()?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let set = simulate(
        model.as_ref(),
        vec!["a".into(), "b".into()],
        ViewpointLayout::Random {
            count: viewpoints,
            theta_max: 0.0,
        },
        10,
        &mut rng,
    )?;
    let path = dir.join(format!("{name}.csv"));
    set.write_csv(&path)?;
    Ok(path)
}

fn quick_config(kappa: f64, epochs: usize) -> TrainingConfig {
    TrainingConfig {
        hidden: vec![16, 16],
        kappa,
        max_epochs: epochs,
        patience: 30,
        batch_size: 100,
        learning_rate: 1e-2,
        ..Default::default()
    }
}

fn hidden_bar() -> indicatif::ProgressBar {
    indicatif::ProgressBar::hidden()
}

fn reference(name: &str) -> Result<Box<dyn ClassifierUncertaintyModel>, Box<dyn Error>> {
    Ok(ClassifierModelSpec::Analytic {
        name: name.into(),
        m: None,
    }
    .build()?)
}

#[test]
fn training_recovers_the_analytic_model() -> TestResult {
    let dir = tempfile::tempdir()?;
    // The defaults of `eusbsp train` on 1000 viewpoints × 2 classes.
    let data = simulated_set(dir.path(), "d", "sim-equal-cov", 1000, 1)?;
    let model = train_to_folder(
        &data,
        &TrainingConfig::default(),
        &dir.path().join("m"),
        &hidden_bar(),
    )?
    .0;
    let truth = reference("sim-equal-cov")?;
    let set = eusbsp::models::training_set::TrainingSet::read_csv(&data)?;
    let report = evaluate(&model, &set, &std::fs::read(&data)?, Some(truth.as_ref()))?;
    let r = report.reference.as_ref().ok_or("no reference error")?;
    // h ranges over [−1, 1] and Σ over [0.25, 1.56]; clouds of 10 make
    // the targets noisy (sd of a sample variance ≈ 0.47σ²). Measured: RMS
    // h 0.041, RMS Σ 0.036.
    assert!(r.rms_mean < 0.06, "RMS h {}", r.rms_mean);
    assert!(r.rms_cov < 0.06, "RMS Σ {}", r.rms_cov);
    // Calibrated on held-out viewpoints: the 1σ and 2σ coverage of the
    // cloud means near their χ²₁ values (0.683, 0.954).
    for c in &report.coverage {
        assert!((c.observed - c.expected).abs() < 0.1, "{c:?}");
    }
    Ok(())
}

#[test]
fn a_larger_kappa_closes_the_lemma_gap() -> TestResult {
    // sim-unequal-cov violates Lemma 6.3.1 on purpose: κ = 0 fits the two
    // covariances apart, κ = 0.5 pulls them together.
    let dir = tempfile::tempdir()?;
    let data = simulated_set(dir.path(), "d", "sim-unequal-cov", 300, 2)?;
    let set = eusbsp::models::training_set::TrainingSet::read_csv(&data)?;
    let bytes = std::fs::read(&data)?;
    let truth = reference("sim-unequal-cov")?;
    let mut gaps = Vec::new();
    for (k, kappa) in [0.0, 0.5].into_iter().enumerate() {
        let model = train_to_folder(
            &data,
            &quick_config(kappa, 150),
            &dir.path().join(format!("m{k}")),
            &hidden_bar(),
        )?
        .0;
        let report = evaluate(&model, &set, &bytes, Some(truth.as_ref()))?;
        let r = report.reference.ok_or("no reference error")?;
        gaps.push((r.model_gap_mean, r.rms_cov, r.reference_gap_mean));
    }
    let (gap0, fit0, truth_gap) = gaps[0];
    let (gap5, fit5, _) = gaps[1];
    assert!(
        gap0 > 0.5 * truth_gap,
        "κ = 0 should keep most of the true gap {truth_gap}: {gap0}"
    );
    assert!(gap5 < 0.5 * gap0, "κ = 0.5 gap {gap5} vs κ = 0 gap {gap0}");
    assert!(
        fit5 > fit0,
        "the constraint costs fit: RMS Σ {fit5} vs {fit0}"
    );
    Ok(())
}

#[test]
fn a_saved_model_reloads_bit_identically_and_training_reproduces() -> TestResult {
    let dir = tempfile::tempdir()?;
    let data = simulated_set(dir.path(), "d", "sim-equal-cov", 60, 3)?;
    let config = quick_config(0.005, 5);
    let trained = train_to_folder(&data, &config, &dir.path().join("m"), &hidden_bar())?.0;
    let loaded = LearnedModel::load(&dir.path().join("m"))?;
    let again = train_to_folder(&data, &config, &dir.path().join("m2"), &hidden_bar())?.0;
    let other = train_to_folder(
        &data,
        &TrainingConfig { seed: 9, ..config },
        &dir.path().join("m3"),
        &hidden_bar(),
    )?
    .0;
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    let mut differs = false;
    for _ in 0..50 {
        let vp = Viewpoint {
            psi: rng.random_range(-3.2..3.2),
            theta: 0.0,
        };
        for c in 0..2 {
            let a = trained.likelihood_exact(c, &vp)?;
            assert_eq!(a, loaded.likelihood_exact(c, &vp)?);
            assert_eq!(trained.likelihood(c, &vp)?, loaded.likelihood(c, &vp)?);
            assert_eq!(a, again.likelihood_exact(c, &vp)?, "same seed, same model");
            differs |= a != other.likelihood_exact(c, &vp)?;
        }
    }
    assert!(differs, "another seed gave the same model");
    Ok(())
}

/// Training is a function of its seed alone: models trained at the same time
/// in several threads (same seed, and other seeds interleaving their draws)
/// are bit-identical to one trained alone.
#[test]
fn trainings_in_parallel_threads_reproduce_bit_for_bit() -> TestResult {
    let dir = tempfile::tempdir()?;
    let data = simulated_set(dir.path(), "d", "sim-unequal-cov", 60, 7)?;
    let config = quick_config(0.005, 30);
    let alone = train_to_folder(&data, &config, &dir.path().join("alone"), &hidden_bar())?.0;
    let models = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..6u64)
            .map(|i| {
                let (data, dir, base) = (&data, dir.path(), &config);
                scope.spawn(move || {
                    // Odd threads train with another seed in between.
                    let seed = if i % 2 == 0 { base.seed } else { 100 + i };
                    let config = TrainingConfig {
                        seed,
                        ..base.clone()
                    };
                    let out = dir.join(format!("t{i}"));
                    train_to_folder(data, &config, &out, &hidden_bar()).map(|(m, _)| (seed, m))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().map_err(|_| "a training thread panicked"))
            .collect::<Vec<_>>()
    });
    let mut rng = rand::rngs::StdRng::seed_from_u64(8);
    let viewpoints: Vec<Viewpoint> = (0..40)
        .map(|_| Viewpoint {
            psi: rng.random_range(-3.2..3.2),
            theta: 0.0,
        })
        .collect();
    let mut compared = 0;
    for model in models {
        let (seed, model) = model??;
        if seed != config.seed {
            continue;
        }
        for vp in &viewpoints {
            for c in 0..2 {
                assert_eq!(
                    alone.likelihood_exact(c, vp)?,
                    model.likelihood_exact(c, vp)?,
                    "a training in a thread differs from the one alone"
                );
            }
        }
        compared += 1;
    }
    assert_eq!(compared, 3);
    Ok(())
}

#[test]
fn the_grid_agrees_with_the_networks() -> TestResult {
    let dir = tempfile::tempdir()?;
    let data = simulated_set(dir.path(), "d", "sim-unequal-cov", 100, 5)?;
    let model = train_to_folder(
        &data,
        &quick_config(0.005, 40),
        &dir.path().join("m"),
        &hidden_bar(),
    )?
    .0;
    let mut rng = rand::rngs::StdRng::seed_from_u64(6);
    let mut worst: f64 = 0.0;
    for i in 0..2000 {
        // Include the seam at ±π.
        let psi = if i < 10 {
            std::f64::consts::PI - 1e-3 * i as f64
        } else {
            rng.random_range(-3.2..3.2)
        };
        let vp = Viewpoint { psi, theta: 0.0 };
        for c in 0..2 {
            let fast = model.likelihood(c, &vp)?;
            let exact = model.likelihood_exact(c, &vp)?;
            worst = worst
                .max((&fast.mean - &exact.mean).amax())
                .max((&fast.cov - &exact.cov).amax());
        }
    }
    assert!(worst < 1e-3, "grid vs network: {worst}");
    Ok(())
}

fn expect_error(dir: &Path, needle: &str) -> TestResult {
    let err = LearnedModel::load(dir)
        .err()
        .ok_or("accepted a bad model folder")?;
    let msg = err.to_string();
    assert!(msg.contains(needle), "{msg:?} lacks {needle:?}");
    Ok(())
}

#[test]
fn bad_model_folders_are_rejected_with_the_file_named() -> TestResult {
    let dir = tempfile::tempdir()?;
    let data = simulated_set(dir.path(), "d", "sim-equal-cov", 30, 7)?;
    let model_dir = dir.path().join("m");
    train_to_folder(&data, &quick_config(0.005, 2), &model_dir, &hidden_bar())?;
    let manifest_path = model_dir.join("manifest.json");
    let original = std::fs::read_to_string(&manifest_path)?;

    expect_error(&dir.path().join("nothing"), "no manifest")?;

    let edit = |from: &str, to: &str| -> TestResult {
        assert!(original.contains(from), "manifest lacks {from:?}");
        std::fs::write(&manifest_path, original.replacen(from, to, 1))?;
        Ok(())
    };
    edit(
        "\"classes\": [\n    \"a\",",
        "\"classes\": [\n    \"z\",\n    \"a\",",
    )?;
    expect_error(
        &model_dir,
        "manifest.json: 3 class names but architecture.classes = 2",
    )?;
    edit("\"cos-psi,sin-psi,theta\"", "\"psi,theta\"")?;
    expect_error(&model_dir, "manifest.json: input_encoding \"psi,theta\"")?;
    edit("\"hidden\": [\n      16,", "\"hidden\": [\n      17,")?;
    expect_error(&model_dir, "weights.bpk: cannot load weights")?;
    std::fs::write(&manifest_path, "{")?;
    expect_error(&model_dir, "manifest.json: EOF")?;
    // Paths that leave the folder, absurd sizes (issue 21, items 4 and 6).
    edit(
        "\"weights\": \"weights.bpk\"",
        "\"weights\": \"../../../etc/passwd\"",
    )?;
    expect_error(
        &model_dir,
        "expected the name of a file in the model folder",
    )?;
    edit("\"hidden\": [\n      16,", "\"hidden\": [\n      100000,")?;
    expect_error(&model_dir, "architecture.hidden: [100000")?;
    let range = original
        .split("\"theta_range\": ")
        .nth(1)
        .and_then(|r| r.split(']').next())
        .ok_or("no theta_range")?
        .to_string()
        + "]";
    edit(&range, "[0.0, 1000000000.0]")?;
    expect_error(&model_dir, "data.theta_range [0, 1000000000]")?;

    // Weights with a flipped byte fail the hash (NaN weights behind a
    // matching hash: `dense.rs`'s tests).
    std::fs::write(&manifest_path, &original)?;
    let weights_path = model_dir.join("weights.bpk");
    let weights = std::fs::read(&weights_path)?;
    let mut flipped = weights.clone();
    let middle = flipped.len() / 2;
    flipped[middle] ^= 0x01;
    std::fs::write(&weights_path, &flipped)?;
    expect_error(&model_dir, "weights.bpk: its hash is fnv1a64:")?;
    std::fs::write(&weights_path, &weights)?;
    LearnedModel::load(&model_dir)?;

    // A study whose class list differs from the model's class count.
    std::fs::write(&manifest_path, &original)?;
    let spec = ClassifierModelSpec::File {
        path: model_dir.clone(),
    };
    let err = spec
        .build_for(3, "world.classifier_model")
        .err()
        .ok_or("accepted 3 classes")?;
    assert!(
        err.to_string()
            .contains("the model has 2 classes, expected 3"),
        "{err}"
    );
    Ok(())
}

#[test]
fn a_learned_model_drives_simulation_and_inference() -> TestResult {
    let dir = tempfile::tempdir()?;
    let data = simulated_set(dir.path(), "d", "sim-equal-cov", 200, 8)?;
    let model_dir = dir.path().join("m");
    train_to_folder(&data, &quick_config(0.005, 60), &model_dir, &hidden_bar())?;
    let mut config = eusbsp::experiment::ExperimentConfig::embedded_default()?;
    config.world.classifier_model = ClassifierModelSpec::File {
        path: model_dir.clone(),
    };
    let log = eusbsp::worlds::sim::simulate(&config.world, 1)?;
    assert_eq!(
        log.header.classifier_model,
        ClassifierModelSpec::File {
            path: model_dir.clone()
        }
    );
    use eusbsp::experiment::closed_loop::config::{InferenceSpec, MethodSpec};
    let posterior = MethodSpec::inference_only(InferenceSpec::Jlp {
        form: eusbsp::beliefs::infer::BeliefForm::Latest,
    })
    .infer(&log, &Default::default(), Default::default())?;
    let last = posterior.last().ok_or("no steps")?;
    assert!(!last.objects.is_empty());
    for o in &last.objects {
        let sum: f64 = o.expected_lambda.iter().sum();
        assert!((sum - 1.0).abs() < 1e-9);
    }
    Ok(())
}

/// `train --out` replaces a model folder but never anything else: a folder
/// of other files, a plain file, or a folder whose `manifest.json` is not a
/// model's at `--out` is refused before training, and left as it was. A
/// model folder gets the new manifest and weights; its other files (notes,
/// plots) are kept and listed.
#[test]
fn training_never_replaces_what_is_not_a_model_folder() -> TestResult {
    let dir = tempfile::tempdir()?;
    let data = simulated_set(dir.path(), "d", "sim-equal-cov", 20, 3)?;
    let config = quick_config(0.0, 2);
    let notes = dir.path().join("notes");
    std::fs::create_dir(&notes)?;
    std::fs::write(notes.join("todo.txt"), "keep me")?;
    let file = dir.path().join("file.txt");
    std::fs::write(&file, "keep me too")?;
    let extension = dir.path().join("extension");
    std::fs::create_dir(&extension)?;
    let foreign = r#"{"manifest_version": 3, "name": "a browser extension"}"#;
    std::fs::write(extension.join("manifest.json"), foreign)?;
    std::fs::write(extension.join("background.js"), "keep")?;
    for (out, expected) in [
        (&notes, "is not a model folder"),
        (&file, "is not a model folder"),
        (&extension, "holds a manifest.json that is not a model's"),
    ] {
        let err = train_to_folder(&data, &config, out, &hidden_bar())
            .err()
            .ok_or("replaced what is not a model folder")?
            .to_string();
        assert!(err.contains(expected), "{err}");
    }
    assert_eq!(std::fs::read_to_string(notes.join("todo.txt"))?, "keep me");
    assert_eq!(std::fs::read_to_string(&file)?, "keep me too");
    assert_eq!(
        std::fs::read_to_string(extension.join("manifest.json"))?,
        foreign
    );
    assert_eq!(
        std::fs::read_to_string(extension.join("background.js"))?,
        "keep"
    );
    // A model folder: new manifest and weights, the user's files kept.
    let model = dir.path().join("m");
    let (_, kept) = train_to_folder(&data, &config, &model, &hidden_bar())?;
    assert!(kept.is_empty());
    std::fs::write(model.join("notes.txt"), "my notes")?;
    let (_, kept) = train_to_folder(&data, &quick_config(0.5, 2), &model, &hidden_bar())?;
    assert_eq!(kept, vec![model.join("notes.txt")]);
    assert_eq!(
        std::fs::read_to_string(model.join("notes.txt"))?,
        "my notes"
    );
    assert_eq!(LearnedModel::load(&model)?.manifest().kappa, 0.5);
    Ok(())
}

/// Every output is checked against every file a command reads — the model
/// that a study, its world or a log names (manifest and weights) too, not
/// only the files on the command line — and refused before anything is
/// written, the model's bytes unchanged.
#[test]
fn no_output_lands_on_the_model_a_command_reads() -> TestResult {
    let dir = tempfile::tempdir()?;
    let data = simulated_set(dir.path(), "d", "sim-equal-cov", 20, 3)?;
    let model = dir.path().join("m");
    train_to_folder(&data, &quick_config(0.0, 2), &model, &hidden_bar())?;
    let study = dir.path().join("s.toml");
    common::edited_toml(
        &common::repo("experiments/sim-inference-five-objects.toml"),
        &study,
        |t| {
            let mut spec = toml::Table::new();
            spec.insert("kind".into(), "file".into());
            spec.insert("path".into(), model.display().to_string().into());
            common::set(t["world"].as_table_mut().unwrap(), "classifier_model", spec);
        },
    )?;
    let log = dir.path().join("run-1.measurements.jsonl");
    let eusbsp = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_eusbsp"))
            .args(args)
            .output()
    };
    let made = eusbsp(&[
        "simulate",
        "--config",
        study.to_str().ok_or("path")?,
        "--out",
        log.to_str().ok_or("path")?,
    ])?;
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let files = [model.join("weights.bpk"), model.join("manifest.json")];
    let before: Vec<Vec<u8>> = files.iter().map(std::fs::read).collect::<Result<_, _>>()?;
    let (s, l) = (study.display().to_string(), log.display().to_string());
    let (weights, manifest) = (
        files[0].display().to_string(),
        files[1].display().to_string(),
    );
    let r = dir.path().join("r").display().to_string();
    let m = model.display().to_string();
    let cases: [(&[&str], &str); 6] = [
        (
            &["simulate", "--config", &s, "--out", &weights],
            "is also an input",
        ),
        (
            &["simulate", "--config", &s, "--out", &manifest],
            "is also an input",
        ),
        (
            &["infer", "--log", &l, "--rrd", &weights],
            "is also an input",
        ),
        (
            &["infer", "--log", &l, "--out", &manifest],
            "is also an input",
        ),
        (
            &["run", &s, "--runs", "1", "--out", &r, "--rrd", &weights],
            "is also an input",
        ),
        (
            &["run", &s, "--runs", "1", "--out", &m],
            "which this command reads",
        ),
    ];
    for (args, expected) in cases {
        let out = eusbsp(args)?;
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
        for (file, bytes) in files.iter().zip(&before) {
            assert_eq!(
                &std::fs::read(file)?,
                bytes,
                "{args:?} changed {}",
                file.display()
            );
        }
    }
    Ok(())
}

/// `eusbsp train` runs the binary `eusbsp-train` beside it (built by
/// `scripts/test`, which builds the workspace): the training's own error for a
/// training set that does not exist; without that binary, one line that says
/// how to build it. Nothing is written either way.
#[test]
fn eusbsp_train_runs_the_training_binary_or_says_how_to_build_it() -> TestResult {
    let dir = tempfile::tempdir()?;
    let exe = std::path::PathBuf::from(env!("CARGO_BIN_EXE_eusbsp"));
    let out = std::process::Command::new(&exe)
        .arg("train")
        .arg("--data")
        .arg(dir.path().join("absent.csv"))
        .arg("--out")
        .arg(dir.path().join("m"))
        .output()?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    if exe.with_file_name("eusbsp-train").is_file() {
        assert!(stderr.starts_with("error: training on "), "{stderr}");
        assert!(stderr.contains("absent.csv"), "{stderr}");
    } else {
        assert!(
            stderr.contains("`eusbsp train` runs the binary eusbsp-train, which is not built")
                && stderr.contains("cargo build --release -p eusbsp-train"),
            "{stderr}"
        );
    }
    assert!(!dir.path().join("m").exists());
    Ok(())
}
