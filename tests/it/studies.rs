//! The study driver's contract, held by every kind of study (one small
//! world per kind, shared shapes of output): `Study::run` writes the
//! kind's files plus `summary.csv`, `paired.csv` in the one paired schema,
//! the provenance, the final table, the study file's copy and the report;
//! every file it lists is in the folder; and outputs that cannot be
//! written are refused before anything is.

use crate::common::{edited_toml, overrides, repo, set, TestResult};
use eusbsp::experiment::report::Provenance;
use std::path::{Path, PathBuf};

/// One small study of each kind, written into `dir`: each chapter's own
/// study file, shortened.
fn small_studies(dir: &Path) -> Result<Vec<(&'static str, PathBuf)>, Box<dyn std::error::Error>> {
    let mut out = Vec::new();
    let path = dir.join("closed-loop.toml");
    edited_toml(
        &repo("experiments/sim-inference-five-objects.toml"),
        &path,
        |t| {
            set(
                t["world"].as_table_mut().unwrap(),
                "trajectory",
                vec!["forward*3"],
            );
            let study = t["study"].as_table_mut().unwrap();
            let mut jlp = toml::Table::new();
            jlp.insert("kind".into(), "jlp".into());
            let mut weu = toml::Table::new();
            weu.insert("kind".into(), "weu".into());
            set(
                study,
                "methods",
                toml::Value::Array(vec![jlp.into(), weu.into()]),
            );
        },
    )?;
    out.push(("closed-loop classification (Ch. 6)", path));
    out.push((
        "sequential classification (Ch. 5)",
        repo("experiments/seqclass-sim.toml"),
    ));
    out.push((
        "DA-aware semantic SLAM (Ch. 3)",
        repo("experiments/da-slam-aliased.toml"),
    ));
    let path = dir.join("multirobot.toml");
    edited_toml(&repo("experiments/multirobot-sim.toml"), &path, |t| {
        set(t["world"].as_table_mut().unwrap(), "steps", 8);
    })?;
    out.push(("multi-robot classification (Ch. 4)", path));
    Ok(out)
}

#[test]
fn every_kind_writes_the_shared_outputs_through_one_driver() -> TestResult {
    let dir = tempfile::tempdir()?;
    for (kind, file) in small_studies(dir.path())? {
        let study = eusbsp::experiment::load(&file)?;
        assert_eq!(study.kind(), kind);
        let out = dir.path().join(study.name());
        let outcome = study.run(&overrides(&out, 1), vec!["eusbsp".into(), "run".into()])?;
        assert_eq!(outcome.out, out);
        for f in &outcome.written.files {
            assert!(
                f.is_file() && f.starts_with(&out),
                "{kind}: {}",
                f.display()
            );
        }
        for name in [
            "summary.csv",
            "paired.csv",
            "provenance.json",
            "final-table.txt",
            "study.toml",
            "report.html",
        ] {
            assert!(
                outcome.written.files.contains(&out.join(name)),
                "{kind}: {name} not written"
            );
        }
        let paired = std::fs::read_to_string(out.join("paired.csv"))?;
        assert_eq!(
            paired.lines().next(),
            Some("scope,metric,method,baseline,samples,mean,low,high,lower"),
            "{kind}"
        );
        assert!(paired.lines().count() > 1, "{kind}: no paired row");
        let provenance = Provenance::read(&out)?.ok_or("no provenance")?;
        assert_eq!(
            (provenance.kind.as_str(), provenance.seeds.clone()),
            (kind, vec![1])
        );
        assert_eq!(
            std::fs::read_to_string(out.join("final-table.txt"))?,
            outcome.table,
            "{kind}"
        );
        assert!(!out.join(".eusbsp-run.lock").exists(), "{kind}: lock left");
    }
    Ok(())
}

#[test]
fn every_kind_refuses_an_unwritable_output_before_writing() -> TestResult {
    let dir = tempfile::tempdir()?;
    let file = dir.path().join("a-file");
    std::fs::write(&file, "keep")?;
    for (kind, study) in small_studies(dir.path())? {
        let study = eusbsp::experiment::load(&study)?;
        let out = file.join("results");
        let err = study
            .run(&overrides(&out, 1), Vec::new())
            .err()
            .ok_or_else(|| format!("{kind}: a folder under a file was accepted"))?;
        assert!(err.to_string().contains("which is a file"), "{kind}: {err}");
        assert_eq!(std::fs::read_to_string(&file)?, "keep", "{kind}");
    }
    Ok(())
}

/// A run killed by a signal (a timeout, a scheduler's preemption) leaves
/// its lock file behind; the operating system released its lock with the
/// process, so the next run takes the folder over. A live run still keeps
/// it.
#[test]
fn a_killed_runs_lock_is_taken_over_and_a_live_one_is_not() -> TestResult {
    use eusbsp::experiment::RunPaths;
    let dir = tempfile::tempdir()?;
    let out = dir.path().join("default");
    // The embedded default study runs for minutes: long enough to be killed mid-run.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .args(["run", "--no-rrd", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()?;
    let lock = out.join(".eusbsp-run.lock");
    let started = std::time::Instant::now();
    let live = loop {
        // The holder writes its process id once it holds the lock.
        let pid = std::fs::read_to_string(&lock).unwrap_or_default();
        if pid.trim() == child.id().to_string() {
            break RunPaths::new(&out).lock();
        }
        if started.elapsed() > std::time::Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            return Err("the run took no lock within 60 s".into());
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    child.kill()?;
    child.wait()?;
    let err = live
        .err()
        .ok_or("a live run's folder was taken")?
        .to_string();
    assert!(err.contains("is being written by another run"), "{err}");
    assert!(
        lock.exists(),
        "the killed run's lock file is expected to be left"
    );
    let taken = RunPaths::new(&out).lock()?;
    assert_eq!(
        std::fs::read_to_string(&lock)?.trim(),
        std::process::id().to_string()
    );
    drop(taken);
    assert!(!lock.exists());
    Ok(())
}
