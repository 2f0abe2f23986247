//! The multi-robot studies (thesis Ch. 4) end to end, at CI size: every
//! output written and reproduced; robots as processes over Zenoh giving the
//! same beliefs as the in-process run, 20 runs of them under load; corrupt,
//! forged and replayed messages refused, a killed robot survived, a robot
//! not heard failing the run; runs side by side on free ports; robots that
//! die with their run; the real scene.

use crate::common;

use common::{
    csv_without_timing, edited_toml, overrides, prepared_scene, repo, set, shared_data, TestResult,
};
use eusbsp::experiment::multirobot::MultiRobotExperiment;
use eusbsp::experiment::study;
use std::io::BufRead;
use std::path::Path;
use std::process::{Command, Stdio};

#[test]
fn sim_study_writes_every_output_and_reproduces() -> TestResult {
    let dir = tempfile::tempdir()?;
    let study = common::multirobot_sim_study(dir.path(), 20, common::test_port_base(0), 10.0)?;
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

/// Soak: 20 runs over Zenoh (one robot process per robot), the last 10
/// beside a CPU hog (a busy thread per core), each giving exactly the rows
/// of the in-process run (timing aside). A lost or late message would make
/// a strict robot, and so the run, fail; a fused wrong one, rows differ.
#[test]
fn soak_twenty_zenoh_runs_equal_the_in_process_runs() -> TestResult {
    use std::sync::atomic::{AtomicBool, Ordering};
    let dir = tempfile::tempdir()?;
    let study = common::multirobot_sim_study(dir.path(), 16, common::test_port_base(10), 20.0)?;
    let experiment = MultiRobotExperiment::load(&study)?;
    let local = study::run(&experiment, &overrides(&dir.path().join("in-process"), 20))?;
    let (header, rows) = csv_without_timing(&local.out.join("steps.csv"))?;
    assert_eq!(rows.len(), 20 * 3 * 3 * 16);
    let zenoh = |seed: u64, out: &Path| -> TestResult {
        let status = Command::new(env!("CARGO_BIN_EXE_eusbsp"))
            .args(["run", &study.display().to_string(), "--transport", "zenoh"])
            .args(["--runs", "10", "--seed", &seed.to_string(), "--out"])
            .arg(out)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()?;
        assert!(
            status.success(),
            "eusbsp run --transport zenoh --seed {seed}: {status}"
        );
        Ok(())
    };
    let (quiet, loaded) = (dir.path().join("quiet"), dir.path().join("loaded"));
    zenoh(1, &quiet)?;
    let stop = AtomicBool::new(false);
    std::thread::scope(|scope| -> TestResult {
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        for _ in 0..cores {
            scope.spawn(|| {
                let mut x = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            });
        }
        let result = zenoh(11, &loaded);
        stop.store(true, Ordering::Relaxed);
        result
    })?;
    let mut zenoh_rows = csv_without_timing(&quiet.join("steps.csv"))?.1;
    let (loaded_header, loaded_rows) = csv_without_timing(&loaded.join("steps.csv"))?;
    assert_eq!(loaded_header, header);
    zenoh_rows.extend(loaded_rows);
    let run = header
        .iter()
        .position(|h| h == "run")
        .ok_or("no run column")?;
    for seed in 1..=20 {
        let of = |rows: &[Vec<String>]| -> Vec<Vec<String>> {
            rows.iter()
                .filter(|r| r[run] == seed.to_string())
                .cloned()
                .collect()
        };
        assert_eq!(of(&zenoh_rows), of(&rows), "run {seed} over Zenoh differs");
    }
    Ok(())
}

/// Robots 1 and 2 as processes, robot 3 played by the test with the run's
/// key: it joins the Zenoh mesh and sends corrupt, truncated, wrong-version,
/// misattributed, forged (unsigned, another run's key) and replayed
/// messages, and one valid stack, for step 5, that is then replayed. Robot 2
/// waits for robot 3 at step 6 (in range from then on) and is killed while
/// it waits. Robot 1 refuses the bad messages, sees robot 2 leave and robot
/// 3 stay quiet when they come in range (step 13), and finishes every step.
#[test]
fn corrupt_forged_replayed_messages_and_a_killed_robot_are_survived() -> TestResult {
    use eusbsp::experiment::multirobot::run_key;
    use eusbsp::transport::{Envelope, MessageKey, ZenohLink, ZenohOptions, MESSAGE_VERSION};
    let dir = tempfile::tempdir()?;
    let port = common::test_port_base(20);
    let study = common::multirobot_sim_study(dir.path(), 20, port, 3.0)?;
    let key = MessageKey::random()?;
    let spawn = |id: u32| common::spawn_robot(&study, id, dir.path(), &key, false);
    let robot1 = spawn(1)?;
    let mut robot2 = spawn(2)?;
    let options = ZenohOptions {
        port_base: u16::try_from(port)?,
        timeout_s: 20.0,
        ..ZenohOptions::default()
    };
    let run = run_key(&MultiRobotExperiment::load(&study)?, 1);
    let mut robot3 = ZenohLink::open(&run, 3, &[1, 2, 3], options, key.clone())?;
    let good = format!(
        r#"{{"version":{MESSAGE_VERSION},"run":"{run}","sender":3,"step":6,"stack":{{"slots":{{}}}}}}"#
    );
    let valid_step_5 = eusbsp::transport::encode(
        &Envelope {
            version: MESSAGE_VERSION,
            run: run.clone(),
            sender: 3,
            step: 5,
            stack: eusbsp::beliefs::distributed::Stack::new(),
        },
        &key,
    )?;
    let bad = [
        key.sign(b"\x00\xffnot json"),
        key.sign(&good.as_bytes()[..good.len() / 2]),
        key.sign(
            good.replace(&format!("\"version\":{MESSAGE_VERSION}"), "\"version\":7")
                .as_bytes(),
        ),
        key.sign(good.replace("\"sender\":3", "\"sender\":1").as_bytes()),
        // Forged: a valid step-6 stack, unsigned and under another key.
        good.clone().into_bytes(),
        MessageKey::random()?.sign(good.as_bytes()),
    ];
    for bytes in bad.iter().cloned() {
        robot3.publish_raw(bytes)?;
    }
    robot3.publish_raw(valid_step_5.clone())?;
    // Replayed: the same message again.
    robot3.publish_raw(valid_step_5)?;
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
    for expected in [
        "robot 2 left (its session closed) before sending its stack after step 13",
        "robot 3 is alive but sent no stack within the timeout after step 13",
        "claims to be from robot 1",
        "format version 7",
        "does not check out",
        "for step 5 after step 5: a replay",
    ] {
        assert!(stderr.contains(expected), "{expected:?} not in\n{stderr}");
    }
    assert!(!stderr.contains(&key.to_hex()), "the key was printed");
    let refused: usize = stdout
        .rsplit("refused: ")
        .next()
        .and_then(|s| s.trim().parse().ok())
        .ok_or("no refusal count")?;
    assert_eq!(
        refused,
        bad.len() + 1,
        "robot 1 refused {refused} of the {} bad messages:\n{stderr}",
        bad.len() + 1
    );
    robot3.close()?;
    Ok(())
}

/// A strict robot (as `eusbsp run --transport zenoh` starts them) stops
/// with an error when a robot in range is not heard, and writes no rows;
/// a run whose robots cannot all be heard fails, with no `steps.csv`.
#[test]
fn a_robot_not_heard_fails_a_strict_robot_and_the_run() -> TestResult {
    let dir = tempfile::tempdir()?;
    let study = common::multirobot_sim_study(dir.path(), 16, common::test_port_base(30), 0.5)?;
    // Robot 2 alone: robots 1 and 3 never come.
    let alone = dir.path().join("alone.toml");
    edited_toml(&study, &alone, |t| {
        let zenoh = t["multirobot"]["zenoh"].as_table_mut().unwrap();
        zenoh.insert("start_timeout_s".into(), 1.0.into());
    })?;
    let rows = dir.path().join("robot-2.csv");
    let out = Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .args([
            "robot",
            "--strict",
            "--config",
            &alone.display().to_string(),
        ])
        .args(["--id", "2", "--out"])
        .arg(&rows)
        .output()?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a strict robot alone succeeded");
    assert!(
        stderr.contains("robot 1 never came up after step 0")
            && stderr.contains("the rows could differ from the in-process run"),
        "{stderr}"
    );
    assert!(!rows.exists(), "a failed robot wrote its rows");
    // A whole run, one of whose robots is killed: the run fails.
    std::fs::create_dir(dir.path().join("long"))?;
    let long = common::multirobot_sim_study(
        &dir.path().join("long"),
        60,
        common::test_port_base(35),
        20.0,
    )?;
    let out_dir = dir.path().join("run");
    let parent = Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .args(["run", &long.display().to_string(), "--transport", "zenoh"])
        .args(["--runs", "1", "--out"])
        .arg(&out_dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()?;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    let victim = loop {
        if let Some(pid) = common::child_processes(parent.id()).first() {
            break *pid;
        }
        assert!(std::time::Instant::now() < deadline, "no robot started");
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    Command::new("kill")
        .args(["-9", &victim.to_string()])
        .status()?;
    let out = parent.wait_with_output()?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the run succeeded:\n{stderr}");
    assert!(stderr.contains("the run fails"), "{stderr}");
    assert!(!out_dir.join("steps.csv").exists(), "steps.csv written");
    Ok(())
}

/// Two runs over Zenoh at once, of one study on one machine (two shards),
/// and a port of the study's block held by another process: each run finds
/// free ports, and both equal the in-process run.
#[test]
fn concurrent_zenoh_runs_get_distinct_free_ports() -> TestResult {
    let dir = tempfile::tempdir()?;
    let port = common::test_port_base(40);
    let study = common::multirobot_sim_study(dir.path(), 12, port, 20.0)?;
    let _held = std::net::TcpListener::bind(("127.0.0.1", u16::try_from(port + 2)?))?;
    let experiment = MultiRobotExperiment::load(&study)?;
    let local = study::run(&experiment, &overrides(&dir.path().join("in-process"), 2))?;
    let start = |seed: &str, out: &Path| {
        Command::new(env!("CARGO_BIN_EXE_eusbsp"))
            .args(["run", &study.display().to_string(), "--transport", "zenoh"])
            .args(["--runs", "1", "--seed", seed, "--out"])
            .arg(out)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
    };
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let runs = [start("1", &a)?, start("2", &b)?];
    for run in runs {
        let out = run.wait_with_output()?;
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let (header, rows) = csv_without_timing(&local.out.join("steps.csv"))?;
    let run_col = header.iter().position(|h| h == "run").ok_or("no run")?;
    for (dir, seed) in [(&a, "1"), (&b, "2")] {
        let (h, zenoh_rows) = csv_without_timing(&dir.join("steps.csv"))?;
        let expected: Vec<_> = rows
            .iter()
            .filter(|r| r[run_col] == seed)
            .cloned()
            .collect();
        assert_eq!((h, zenoh_rows), (header.clone(), expected), "run {seed}");
    }
    Ok(())
}

/// The parent of a run over Zenoh killed (SIGKILL: it cannot clean up)
/// takes its robot processes with it: none is left holding its port.
#[test]
fn robots_die_with_their_run() -> TestResult {
    let dir = tempfile::tempdir()?;
    let study = common::multirobot_sim_study(dir.path(), 60, common::test_port_base(50), 20.0)?;
    let mut parent = Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .args(["run", &study.display().to_string(), "--transport", "zenoh"])
        .args(["--runs", "3", "--out"])
        .arg(dir.path().join("out"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()?;
    let children = || common::child_processes(parent.id());
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while children().len() < 3 {
        assert!(
            std::time::Instant::now() < deadline,
            "the robots never started"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let robots = children();
    parent.kill()?;
    parent.wait()?;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    while robots.iter().any(|pid| common::process_alive(*pid)) {
        assert!(
            std::time::Instant::now() < deadline,
            "robots {robots:?} outlived their run by 10 s"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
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
