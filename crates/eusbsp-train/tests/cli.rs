//! The binary `eusbsp-train` (what `eusbsp train` runs): it trains on a
//! training set and writes a model folder that eusbsp loads; bad input is one
//! error line and writes nothing.

use eusbsp::models::learned::LearnedModel;
use eusbsp::models::training_set::{simulate, ViewpointLayout};
use eusbsp::models::SimMClass;
use rand::SeedableRng;
use std::process::Command;

type TestResult = Result<(), Box<dyn std::error::Error>>;

fn train(args: &[&std::ffi::OsStr]) -> std::io::Result<std::process::Output> {
    Command::new(env!("CARGO_BIN_EXE_eusbsp-train"))
        .args(args)
        .output()
}

#[test]
fn the_binary_writes_a_model_that_eusbsp_loads() -> TestResult {
    let dir = tempfile::tempdir()?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    let set = simulate(
        &SimMClass::new(3)?,
        vec!["a".into(), "b".into(), "c".into()],
        ViewpointLayout::Random {
            count: 20,
            theta_max: 0.3,
        },
        10,
        &mut rng,
    )?;
    let data = dir.path().join("d.csv");
    set.write_csv(&data)?;
    let config = dir.path().join("t.toml");
    std::fs::write(&config, "hidden = [4]\nmax_epochs = 3\n")?;
    let model = dir.path().join("m");
    let out = train(&[
        "--data".as_ref(),
        data.as_os_str(),
        "--config".as_ref(),
        config.as_os_str(),
        "--seed".as_ref(),
        "5".as_ref(),
        "--out".as_ref(),
        model.as_os_str(),
    ])?;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.starts_with(&format!("wrote {}", model.display())),
        "{stdout}"
    );
    let loaded = LearnedModel::load(&model)?;
    assert_eq!(loaded.manifest().architecture.hidden, vec![4]);
    assert_eq!(loaded.manifest().training.seed, 5);
    assert_eq!(loaded.manifest().metrics.epochs, 3);
    Ok(())
}

#[test]
fn bad_input_is_one_error_line_and_writes_nothing() -> TestResult {
    let dir = tempfile::tempdir()?;
    let data = dir.path().join("d.csv");
    std::fs::write(&data, "not,a,training,set\n1,2\n")?;
    let model = dir.path().join("m");
    let out = train(&[
        "--data".as_ref(),
        data.as_os_str(),
        "--out".as_ref(),
        model.as_os_str(),
    ])?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.starts_with("error: training on "), "{stderr}");
    assert!(stderr.contains("d.csv"), "{stderr}");
    assert!(!model.exists());
    Ok(())
}
