//! The multi-robot studies (thesis Ch. 4) end to end, at CI size: every
//! output written and reproduced; robots as processes over Zenoh giving the
//! same beliefs as the in-process run; corrupt messages and a killed robot
//! survived; the real scene.

use crate::common;

use common::{
    csv_without_timing, edited_toml, overrides, prepared_scene, repo, set, shared_data, TestResult,
};
use eusbsp::experiment::multirobot::MultiRobotExperiment;
use eusbsp::experiment::study;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// A port base no other test of this process uses (each test its own
/// offset) and unlikely to be taken by another process.
fn port_base(offset: u16) -> i64 {
    20000 + i64::from((std::process::id() % 400) as u16) * 100 + i64::from(offset)
}

/// The simulated study with `steps` steps and its Zenoh table set, written to `dir`.
fn sim_study(
    dir: &Path,
    steps: i64,
    port: i64,
    timeout_s: f64,
) -> Result<PathBuf, Box<dyn std::error::Error>> {
    let path = dir.join("multirobot-sim.toml");
    edited_toml(&repo("experiments/multirobot-sim.toml"), &path, |t| {
        set(t["world"].as_table_mut().unwrap(), "steps", steps);
        let m = t["multirobot"].as_table_mut().unwrap();
        let mut zenoh = toml::Table::new();
        zenoh.insert("port_base".into(), port.into());
        zenoh.insert("timeout_s".into(), timeout_s.into());
        m.insert("zenoh".into(), zenoh.into());
    })?;
    Ok(path)
}

#[test]
fn sim_study_writes_every_output_and_reproduces() -> TestResult {
    let dir = tempfile::tempdir()?;
    let study = sim_study(dir.path(), 20, port_base(0), 10.0)?;
    let experiment = MultiRobotExperiment::load(&study)?;
    let a = study::run(&experiment, &overrides(&dir.path().join("a"), 1))?;
    let b = study::run(&experiment, &overrides(&dir.path().join("b"), 1))?;
    for file in ["steps.csv", "summary.csv", "paired.csv", "run-1.rrd"] {
        assert!(a.out.join(file).is_file(), "{file} missing");
    }
    if a.written.warnings.iter().all(|w| !w.contains("font")) {
        for file in [
            "metrics.png",
            "msde-per-robot.png",
            "robot-error-per-robot.png",
            "tracks.png",
        ] {
            assert!(a.out.join(file).is_file(), "{file} missing");
        }
    }
    let (header, rows) = csv_without_timing(&a.out.join("steps.csv"))?;
    assert_eq!(rows.len(), 3 * 3 * 20, "3 robots × 3 methods × 20 steps");
    assert_eq!(
        csv_without_timing(&b.out.join("steps.csv"))?,
        (header.clone(), rows.clone())
    );
    // Table A.1: r2 holds r3's slot from step 7 (sent after 6), stamped k − 1.
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .ok_or(format!("no {name}"))
    };
    let (robot, step, stamps) = (col("robot")?, col("step")?, col("stamps")?);
    let at = |r: &str, k: &str| {
        rows.iter()
            .find(|row| row[robot] == r && row[step] == k)
            .map(|row| row[stamps].clone())
    };
    assert_eq!(at("2", "6").as_deref(), Some("2:6"));
    assert_eq!(at("2", "7").as_deref(), Some("2:7;3:6"));
    assert_eq!(at("2", "14").as_deref(), Some("1:13;2:14;3:13"));
    let summary = eusbsp::io::inspect::inspect(&a.out.join("run-1.rrd"))?;
    for entity in [
        "world/distributed/r1/pose [Points2D]: 20 row(s)",
        "world/local/r3/objects [Points2D]: 20 row(s)",
        "world/truth/links [LineStrips2D]: 21 row(s)",
        "metrics/r2/double-counting/msde_all [Scalars]: 20 row(s)",
    ] {
        assert!(summary.contains(entity), "{entity} missing from\n{summary}");
    }
    Ok(())
}

/// One robot process per robot over Zenoh gives exactly the rows of the
/// in-process run (timing aside).
#[test]
fn zenoh_processes_equal_the_in_process_run() -> TestResult {
    let dir = tempfile::tempdir()?;
    let study = sim_study(dir.path(), 16, port_base(10), 20.0)?;
    let experiment = MultiRobotExperiment::load(&study)?;
    let local = study::run(&experiment, &overrides(&dir.path().join("in-process"), 1))?;
    let out = dir.path().join("zenoh");
    let status = Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .args([
            "run",
            &study.display().to_string(),
            "--transport",
            "zenoh",
            "--runs",
            "1",
            "--out",
        ])
        .arg(&out)
        .status()?;
    assert!(status.success(), "eusbsp run --transport zenoh: {status}");
    let a = csv_without_timing(&local.out.join("steps.csv"))?;
    let b = csv_without_timing(&out.join("steps.csv"))?;
    assert_eq!(a.1.len(), 3 * 3 * 16);
    assert_eq!(a, b, "the Zenoh run differs from the in-process run");
    Ok(())
}

/// Robots 1 and 2 as processes, robot 3 played by the test: it joins the
/// Zenoh mesh, sends corrupt, truncated, wrong-version and forged messages
/// and never a valid stack. Robot 2 waits for robot 3 at step 6 (in range
/// from then on) and is killed while it waits. Robot 1 refuses the messages,
/// treats robots 2 and 3 as out of range after the timeout (step 13, when it
/// comes in range) and finishes every step.
#[test]
fn corrupt_messages_and_a_killed_robot_are_survived() -> TestResult {
    use eusbsp::transport::{ZenohLink, ZenohOptions};
    let dir = tempfile::tempdir()?;
    let port = port_base(20);
    let study = sim_study(dir.path(), 20, port, 3.0)?;
    let spawn = |id: u32| {
        Command::new(env!("CARGO_BIN_EXE_eusbsp"))
            .args([
                "robot",
                "--config",
                &study.display().to_string(),
                "--id",
                &id.to_string(),
                "--out",
            ])
            .arg(dir.path().join(format!("robot-{id}.csv")))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
    };
    let robot1 = spawn(1)?;
    let mut robot2 = spawn(2)?;
    let options = ZenohOptions {
        port_base: u16::try_from(port)?,
        timeout_s: 20.0,
        ..ZenohOptions::default()
    };
    let mut robot3 = ZenohLink::open("multirobot-sim-1", 3, &[1, 2, 3], options)?;
    let good =
        br#"{"version":1,"run":"multirobot-sim-1","sender":3,"step":6,"stack":{"slots":{}}}"#;
    for bad in [
        b"\x00\xffnot json".to_vec(),
        good[..good.len() / 2].to_vec(),
        String::from_utf8_lossy(good)
            .replace("\"version\":1", "\"version\":7")
            .into_bytes(),
        String::from_utf8_lossy(good)
            .replace("\"sender\":3", "\"sender\":1")
            .into_bytes(),
    ] {
        robot3.publish_raw(bad)?;
    }
    // Robot 2 prints step 6, then waits (3 s) for robot 3's stack: kill it then.
    let stderr = robot2.stderr.take().ok_or("no stderr")?;
    let mut reached = false;
    for line in std::io::BufReader::new(stderr).lines() {
        if line?.starts_with("robot 2: step 6") {
            reached = true;
            break;
        }
    }
    assert!(reached, "robot 2 never reached step 6");
    robot2.kill()?;
    robot2.wait()?;
    let out = robot1.wait_with_output()?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "robot 1 failed:\n{stderr}");
    assert!(stdout.contains("robot 1: 60 rows"), "{stdout}");
    assert!(stdout.contains("silent: [2, 3]"), "{stdout}\n{stderr}");
    let refused: usize = stdout
        .rsplit("refused: ")
        .next()
        .and_then(|s| s.trim().parse().ok())
        .ok_or("no refusal count")?;
    assert_eq!(
        refused, 4,
        "robot 1 refused {refused} of the 4 bad messages:\n{stderr}"
    );
    robot3.close()?;
    Ok(())
}

/// The real scene at CI size: three robots, five images each.
#[test]
#[ignore = "needs the shared data: EUSBSP_SHARED_DATA (scripts/test sets it where ../shared/data exists)"]
fn real_scene_three_robots_run_all_three_beliefs() -> TestResult {
    let _ = shared_data("avd-home005");
    let dir = tempfile::tempdir()?;
    let scene = prepared_scene(dir.path())?;
    let config = dir.path().join("study.toml");
    edited_toml(
        &repo("experiments/multirobot-avd-home005.toml"),
        &config,
        |t| {
            common::use_prepared_scene(t["scene"].as_table_mut().unwrap(), &scene);
            set(t["robots"].as_table_mut().unwrap(), "steps", 5);
        },
    )?;
    let experiment = MultiRobotExperiment::load(&config)?;
    let report = study::run(&experiment, &overrides(&dir.path().join("out"), 1))?;
    let (header, rows) = csv_without_timing(&report.out.join("steps.csv"))?;
    assert_eq!(rows.len(), 3 * 3 * 5, "3 robots × 3 methods × 5 steps");
    let known = header
        .iter()
        .position(|h| h == "objects_known")
        .ok_or("no objects_known")?;
    assert!(
        rows.iter().any(|r| r[known] != "0"),
        "the robots see objects"
    );
    assert!(report
        .report
        .summary
        .iter()
        .filter(|s| s.metric == "msde_all")
        .all(|s| (0.0..=1.0).contains(&s.final_mean)));
    Ok(())
}
