//! Studies: files, formats, aggregation and reproducibility of `eusbsp run`.

use eusbsp::beliefs::infer::{BeliefForm, HybridMethod};
use eusbsp::experiment::closed_loop::config::{InferenceSpec, MethodSpec};
use eusbsp::experiment::ExperimentConfig;
use eusbsp::experiment::StudyOverrides;
use std::path::Path;

/// The five-object study, shortened, with three methods and two runs.
fn small_study() -> ExperimentConfig {
    let mut config = ExperimentConfig::embedded_default().unwrap();
    config.world.trajectory = vec!["forward*10".into()];
    config.study.runs = 2;
    config.study.seed = 4;
    config.study.methods = vec![
        MethodSpec::inference_only(InferenceSpec::Jlp {
            form: BeliefForm::Latest,
        }),
        MethodSpec::inference_only(InferenceSpec::Hybrid(HybridMethod::Weu)),
        MethodSpec::inference_only(InferenceSpec::Hybrid(HybridMethod::Mh { beliefs: 3 })),
    ];
    config.study.validate().unwrap();
    config
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Drops the step_seconds column (the only one that may differ between runs).
fn without_times(csv: &str, column: usize) -> Vec<String> {
    csv.lines()
        .map(|l| {
            let mut f: Vec<&str> = l.split(',').collect();
            f.remove(column);
            f.join(",")
        })
        .collect()
}

#[test]
fn a_study_writes_its_results_and_reproduces_them() {
    let config = small_study();
    let dir = tempfile::tempdir().unwrap();
    let overrides = |out: &Path| StudyOverrides {
        out: Some(out.to_path_buf()),
        ..StudyOverrides::default()
    };
    let a = crate::common::run_closed_loop(&config, &overrides(&dir.path().join("a"))).unwrap();
    let b = crate::common::run_closed_loop(&config, &overrides(&dir.path().join("b"))).unwrap();
    for name in ["jlp-latest.csv", "weu.csv", "mh-3.csv"] {
        let text = read(&a.out.join(name));
        let mut lines = text.lines();
        assert_eq!(
            lines.next().unwrap(),
            "run,step,method,reward,decision,msde,entropy_sum,step_seconds,robot_x,robot_y,robot_yaw"
        );
        assert_eq!(lines.count(), 2 * 10, "{name}: one row per run and step");
        assert_eq!(
            without_times(&text, 7),
            without_times(&read(&b.out.join(name)), 7)
        );
    }
    for name in [
        "summary.csv",
        "objects.csv",
        "msde.png",
        "objects-weu-run-4.png",
        "run-5.measurements.jsonl",
        "run-5.mh-3.posterior.jsonl",
    ] {
        assert!(a.out.join(name).is_file(), "{name} missing");
    }
    assert_eq!(
        read(&a.out.join("objects.csv")),
        read(&b.out.join("objects.csv"))
    );

    // summary.csv: the mean and σ over the two runs of the per-run rows.
    let weu = read(&a.out.join("weu.csv"));
    let msde_at = |run: &str, step: &str| -> f64 {
        weu.lines()
            .map(|l| l.split(',').collect::<Vec<_>>())
            .find(|f| f[0] == run && f[1] == step)
            .unwrap()[5]
            .parse()
            .unwrap()
    };
    let (x, y) = (msde_at("4", "10"), msde_at("5", "10"));
    let row = a
        .report
        .summary
        .iter()
        .find(|r| r.method == "weu" && r.step == 10)
        .unwrap();
    assert_eq!(row.runs, 2);
    assert!((row.msde_mean - (x + y) / 2.0).abs() < 1e-12);
    assert!((row.msde_std - (x - y).abs() / 2f64.sqrt()).abs() < 1e-12);

    // paired.csv: per-run final differences, each method against those after it.
    let jlp = read(&a.out.join("jlp-latest.csv"));
    let final_msde = |text: &str, run: &str| -> f64 {
        text.lines()
            .map(|l| l.split(',').collect::<Vec<_>>())
            .find(|f| f[0] == run && f[1] == "10")
            .unwrap()[5]
            .parse()
            .unwrap()
    };
    let paired = read(&a.out.join("paired.csv"));
    let mut lines = paired.lines();
    assert_eq!(
        lines.next().unwrap(),
        "scope,metric,method,baseline,samples,mean,low,high,lower"
    );
    let row: Vec<&str> = lines
        .find(|l| l.starts_with("final,msde,jlp-latest,weu,"))
        .unwrap()
        .split(',')
        .collect();
    assert_eq!(row[4], "2");
    let expected = ((final_msde(&jlp, "4") - msde_at("4", "10"))
        + (final_msde(&jlp, "5") - msde_at("5", "10")))
        / 2.0;
    let (mean, low, high): (f64, f64, f64) = (
        row[5].parse().unwrap(),
        row[6].parse().unwrap(),
        row[7].parse().unwrap(),
    );
    assert!((mean - expected).abs() < 1e-12, "{mean} vs {expected}");
    assert!(low <= mean && mean <= high);
    assert_eq!(paired.lines().count(), 1 + 3 * 2, "3 pairs × 2 metrics");
    assert!(a.written.warnings.is_empty(), "{:?}", a.written.warnings);
    let table = eusbsp::experiment::final_table(&a.report.summary);
    assert!(
        table.contains("mh-3") && table.contains("jlp-latest"),
        "{table}"
    );

    // --runs and --seed override the study's own.
    let c = crate::common::run_closed_loop(
        &config,
        &StudyOverrides {
            runs: Some(1),
            seed: Some(9),
            ..overrides(&dir.path().join("c"))
        },
    )
    .unwrap();
    assert_eq!(read(&c.out.join("weu.csv")).lines().count(), 1 + 10);
    assert!(c.out.join("run-9.measurements.jsonl").is_file());
}

#[test]
fn bad_study_settings_are_refused_with_the_field() {
    let base = eusbsp::experiment::closed_loop::config::DEFAULT_EXPERIMENT.to_string();
    let start = base.find("[study]").unwrap();
    for (study, needle) in [
        ("[study]\nmethods = [{ kind = \"magic\" }]\n", "magic"),
        ("[study]\nmethods = [{ kind = \"mh\" }]\n", "beliefs"),
        ("[study]\nrunz = 3\n", "runz"),
        // A misspelt table, and a field that does not apply to the method.
        ("[studdy]\nruns = 3\n", "unknown field `studdy`"),
        (
            "[study]\nmethods = [{ kind = \"weu\", beliefs = 3 }]\n",
            "unknown field `beliefs`",
        ),
        (
            "[study]\nmethods = [{ kind = \"jlp-bsp\", reward = \"r1\", beliefs = 3 }]\n",
            "unknown field `beliefs`",
        ),
    ] {
        let text = format!("{}{study}", &base[..start]);
        let err = ExperimentConfig::from_toml(&text, Path::new("bad.toml")).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("bad.toml") && msg.contains(needle), "{msg}");
    }
    let text = format!(
        "{}[study]\nmethods = [{{ kind = \"weu\" }}, {{ kind = \"weu\" }}]\n",
        &base[..start]
    );
    let config = ExperimentConfig::from_toml(&text, Path::new("twice.toml")).unwrap();
    // A report accuracy may set its tolerance alone.
    let coarse = format!(
        "{}[study]\nreport_accuracy = {{ tolerance = 1e-4 }}\n",
        &base[..start]
    );
    let accuracy = ExperimentConfig::from_toml(&coarse, Path::new("coarse.toml"))
        .unwrap()
        .study
        .report_accuracy;
    assert_eq!(accuracy.tolerance, 1e-4);
    assert_eq!(
        accuracy.max_evaluations,
        eusbsp::math::simplex::lg::Accuracy::REPORTING.max_evaluations
    );
    let err = crate::common::run_closed_loop(&config, &StudyOverrides::default()).unwrap_err();
    assert!(err.to_string().contains("study.methods[1]"), "{err}");
    for (study, field) in [
        ("runs = 0", "study.runs"),
        (
            "steps = 0\nmethods = [{ kind = \"jlp-bsp\", reward = \"r1\" }]",
            "study.steps",
        ),
        ("r_max = nan", "study.r_max"),
        (
            "planner = { kind = \"mcts\", simulations = 0 }",
            "study.planner.simulations",
        ),
        (
            "planner = { kind = \"mcts\", exploration = -1.0 }",
            "study.planner.exploration",
        ),
        (
            "methods = [{ kind = \"weu-bsp\", planner = { kind = \"myopic\", samples = 0 } }]",
            "study.methods[0].planner.samples",
        ),
        (
            "methods = [{ kind = \"mh-bsp\", reward = \"r1\", beliefs = 0 }]",
            "study.methods[0].beliefs",
        ),
        ("hybrid = { prune_ratio = 2.0 }", "study.hybrid.prune_ratio"),
        (
            "report_accuracy = { tolerance = 0.0, max_evaluations = 64 }",
            "study.report_accuracy.tolerance",
        ),
        (
            "report_accuracy = { tolerance = 1e-4, max_evaluations = 100000000000 }",
            "study.report_accuracy.max_evaluations",
        ),
    ] {
        let text = format!("{}[study]\n{study}\n", &base[..start]);
        let err = ExperimentConfig::from_toml(&text, Path::new("bad.toml")).unwrap_err();
        assert!(err.to_string().contains(field), "{field}: {err}");
    }
    // More MH beliefs than cloud members: refused before planning, saying what to change.
    let text = format!(
        "{}[study]\nsteps = 1\nmethods = [{{ kind = \"mh-bsp\", reward = \"r1\", beliefs = 500 }}]\n",
        &base[..start]
    );
    let config = ExperimentConfig::from_toml(&text, Path::new("mh.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let overrides = StudyOverrides {
        out: Some(dir.path().to_path_buf()),
        ..StudyOverrides::default()
    };
    let err = crate::common::run_closed_loop(&config, &overrides).unwrap_err();
    assert!(err.to_string().contains("world.cloud_size"), "{err}");
}

#[test]
fn eusbsp_run_drives_a_study_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("small.toml");
    let mut config = ExperimentConfig::embedded_default().unwrap();
    config.world.trajectory = vec!["forward*6".into()];
    config.study.runs = 3;
    config.study.methods = vec![
        MethodSpec::inference_only(InferenceSpec::Jlp {
            form: BeliefForm::Smoothing,
        }),
        MethodSpec::inference_only(InferenceSpec::Hybrid(HybridMethod::WeuSingle { member: 0 })),
    ];
    std::fs::write(&study, toml::to_string(&config).unwrap()).unwrap();
    let out = dir.path().join("results");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .args([
            "run",
            study.to_str().unwrap(),
            "--runs",
            "2",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        stdout.contains("weu-single") && stdout.contains("final MSDE"),
        "{stdout}"
    );
    assert_eq!(read(&out.join("jlp.csv")).lines().count(), 1 + 2 * 6);

    // Without a font the plots are skipped with a warning; the results stay.
    let bare = dir.path().join("no-font");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .args([
            "run",
            study.to_str().unwrap(),
            "--runs",
            "1",
            "--out",
            bare.to_str().unwrap(),
        ])
        .env("EUSBSP_FONT", dir.path().join("missing.ttf"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning") && stderr.contains("EUSBSP_FONT"),
        "{stderr}"
    );
    assert!(bare.join("summary.csv").is_file() && !bare.join("msde.png").exists());
}

/// A short closed-loop planning study: every planning method moves the
/// robot by its own choices, writes its own log with the reward column, and
/// the embedded default study parses.
#[test]
fn planning_methods_drive_their_own_runs() {
    #[derive(serde::Deserialize)]
    struct StudyTable {
        study: eusbsp::experiment::StudyConfig,
    }
    let mut config = ExperimentConfig::embedded_study().unwrap();
    let table: StudyTable = toml::from_str(
        "[study]\nsteps = 4\nr_max = 5.0\nplanner = { kind = \"myopic\", samples = 2 }\nmethods = [\n  { kind = \"jlp-bsp\", reward = \"r1\" },\n  { kind = \"jlp-bsp\", reward = \"r2\", planner = { kind = \"mcts\", horizon = 3, samples = 2, simulations = 20 } },\n  { kind = \"mh-bsp\", reward = \"r1\", beliefs = 3 },\n  { kind = \"weu-bsp\" },\n  { kind = \"jlp\" },\n]\n",
    )
    .unwrap();
    config.study = table.study;
    config.study.validate().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let run = |out: &str| {
        crate::common::run_closed_loop(
            &config,
            &StudyOverrides {
                out: Some(dir.path().join(out)),
                ..StudyOverrides::default()
            },
        )
        .unwrap()
    };
    let (a, b) = (run("a"), run("b"));
    for name in ["jlp-bsp-r1", "jlp-bsp-r2", "mh-bsp-3-r1", "weu-r2"] {
        let text = read(&a.out.join(format!("{name}.csv")));
        let rows: Vec<Vec<&str>> = text
            .lines()
            .skip(1)
            .map(|l| l.split(',').collect())
            .collect();
        assert_eq!(rows.len(), 4, "{name}: one row per planned step");
        assert!(
            rows.iter().all(|r| r[3].parse::<f64>().is_ok()),
            "{name}: reward column"
        );
        assert!(
            rows.iter()
                .all(|r| ["settled", "tie", "unsettled"].contains(&r[4])),
            "{name}: decision column"
        );
        let log = eusbsp::io::measurement_log::MeasurementLog::read(
            &a.out.join(format!("run-1.{name}.measurements.jsonl")),
        )
        .unwrap();
        assert_eq!(log.steps.len(), 4);
        // Same seed, same choices: the runs reproduce (step times aside).
        assert_eq!(
            without_times(&text, 7),
            without_times(&read(&b.out.join(format!("{name}.csv"))), 7)
        );
    }
    // summary.csv counts the decisions of planning methods only.
    for row in &a.report.summary {
        let counted = row.decisions_settled.zip(row.decisions_tied);
        if row.method == "jlp" {
            assert_eq!(counted, None);
        } else {
            let (settled, tied) = counted.unwrap();
            assert!(settled + tied <= row.runs, "{row:?}");
        }
    }
    // The inference-only method follows the study's fixed trajectory.
    assert_eq!(read(&a.out.join("jlp.csv")).lines().count(), 1 + 20);
    assert!(a.out.join("trajectories-run-1.png").is_file());
    assert!(a.out.join("final-probabilities-run-1.png").is_file());
    let on_a_log = config.study.methods[0].infer(
        &eusbsp::worlds::sim::simulate(&config.world, 1).unwrap(),
        &Default::default(),
        Default::default(),
    );
    assert!(on_a_log
        .unwrap_err()
        .to_string()
        .contains("plans its own path"));
    ExperimentConfig::embedded_study().unwrap();
}

/// A bad study file is refused by the CLI in one line that names the file
/// and the field once (the library's errors keep their sources; the binary
/// does not print a source its parent already says).
#[test]
fn the_cli_names_a_bad_field_once() {
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("bad.toml");
    let base = eusbsp::experiment::closed_loop::config::DEFAULT_EXPERIMENT.to_string();
    let start = base.find("[study]").unwrap();
    std::fs::write(&study, format!("{}[study]\nruns = 0\n", &base[..start])).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .args(["run", study.to_str().unwrap(), "--no-rrd"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with("error: ") && err.contains("bad.toml"),
        "{err}"
    );
    assert_eq!(err.matches("study.runs").count(), 1, "{err}");
}

/// `infer`'s report accuracy: a bad value is refused naming its flag, and
/// nothing is written; a coarse one is used (its reports are met).
#[test]
fn infer_takes_the_report_accuracy_from_its_flags() {
    let dir = tempfile::tempdir().unwrap();
    let log = simulated_log(dir.path());
    let out = dir.path().join("coarse.posterior.jsonl");
    let (l, o) = (log.to_str().unwrap(), out.to_str().unwrap());
    for (flag, value) in [("--report-tolerance", "0"), ("--report-evaluations", "0")] {
        let run = eusbsp(&["infer", "--log", l, "--out", o, "--no-rrd", flag, value]);
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success() && err.contains(flag), "{err}");
        assert!(!out.exists());
    }
    let run = eusbsp(&[
        "infer",
        "--log",
        l,
        "--out",
        o,
        "--no-rrd",
        "--report-tolerance",
        "0.01",
        "--report-evaluations",
        "64",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let text = read(&out);
    assert!(text.contains("\"entropy_met\":true") && !text.contains("\"entropy_met\":false"));
}

/// Runs the binary.
fn eusbsp(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .args(args)
        .output()
        .unwrap()
}

/// `run-1.measurements.jsonl` in `dir`, simulated by the binary.
fn simulated_log(dir: &Path) -> std::path::PathBuf {
    let log = dir.join("run-1.measurements.jsonl");
    assert!(eusbsp(&["simulate", "--out", log.to_str().unwrap()])
        .status
        .success());
    log
}

/// An output that is one of the inputs is refused before anything is
/// written, and the input is left as it was.
#[test]
fn an_output_never_overwrites_an_input() {
    let dir = tempfile::tempdir().unwrap();
    let log = simulated_log(dir.path());
    let log_s = log.to_str().unwrap();
    let before = std::fs::read(&log).unwrap();
    for flag in ["--out", "--plot", "--rrd"] {
        let o = eusbsp(&["infer", "--log", log_s, flag, log_s]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{flag}: {err}");
        assert!(
            err.contains(flag) && err.contains("is also an input"),
            "{err}"
        );
        assert_eq!(
            std::fs::read(&log).unwrap(),
            before,
            "{flag} changed the log"
        );
    }
    let config = dir.path().join("s.toml");
    std::fs::write(
        &config,
        eusbsp::experiment::closed_loop::config::DEFAULT_EXPERIMENT,
    )
    .unwrap();
    let config_s = config.to_str().unwrap();
    let o = eusbsp(&["simulate", "--config", config_s, "--out", config_s]);
    assert!(!o.status.success());
    assert_eq!(
        std::fs::read_to_string(&config).unwrap(),
        eusbsp::experiment::closed_loop::config::DEFAULT_EXPERIMENT
    );
}

/// The outputs of `run` and `infer` are checked after `{seed}` is put in,
/// against the study file itself and against what the output folder holds;
/// one recording file for every run of a study that records each is
/// refused. Every refusal comes before anything is written, and the files
/// keep their bytes.
#[test]
fn outputs_are_checked_after_templates_and_against_the_study_file() {
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("r1.toml");
    std::fs::copy(
        crate::common::repo("experiments/sim-inference-five-objects.toml"),
        &study,
    )
    .unwrap();
    let log = dir.path().join("x0.jsonl");
    assert!(eusbsp(&["simulate", "--out", log.to_str().unwrap()])
        .status
        .success());
    let before = [std::fs::read(&study).unwrap(), std::fs::read(&log).unwrap()];
    let (s, l) = (study.to_str().unwrap(), log.to_str().unwrap());
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    let template = dir.path().join("r{seed}.toml");
    let x_template = dir.path().join("x{seed}.jsonl");
    let one = dir.path().join("one.rrd");
    let folder = dir.path().to_str().unwrap();
    let cases: [(Vec<&str>, &str); 5] = [
        (
            vec!["run", s, "--runs", "1", "--out", o, "--rrd", s],
            "is also an input",
        ),
        (
            vec![
                "run",
                s,
                "--runs",
                "1",
                "--seed",
                "1",
                "--out",
                o,
                "--rrd",
                template.to_str().unwrap(),
            ],
            "is also an input",
        ),
        (
            vec!["infer", "--log", l, "--rrd", x_template.to_str().unwrap()],
            "is also an input",
        ),
        (
            vec![
                "run",
                s,
                "--runs",
                "2",
                "--out",
                o,
                "--rrd",
                one.to_str().unwrap(),
            ],
            "is written more than once",
        ),
        (
            vec!["run", s, "--runs", "1", "--out", folder],
            "which this command reads",
        ),
    ];
    for (args, expected) in cases {
        let o = eusbsp(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(
            err.contains(expected) && err.lines().count() == 1,
            "{args:?}: {err}"
        );
        assert_eq!(
            std::fs::read(&study).unwrap(),
            before[0],
            "{args:?} changed the study"
        );
        assert_eq!(
            std::fs::read(&log).unwrap(),
            before[1],
            "{args:?} changed the log"
        );
        assert!(!out.exists() && !one.exists(), "{args:?} wrote outputs");
    }
}

/// Two outputs onto one path (also under another spelling) are refused
/// before anything is written: neither replaces the other, and a file
/// already there keeps its bytes.
#[test]
fn two_outputs_never_share_a_path() {
    let dir = tempfile::tempdir().unwrap();
    let log = simulated_log(dir.path());
    let log_s = log.to_str().unwrap();
    let target = dir.path().join("same.out");
    std::fs::write(&target, "keep").unwrap();
    let same = target.to_str().unwrap();
    let respelt = dir.path().join("sub/../same.out");
    std::fs::create_dir(dir.path().join("sub")).unwrap();
    for (flag, second) in [("--rrd", same), ("--plot", respelt.to_str().unwrap())] {
        let o = eusbsp(&["infer", "--log", log_s, "--out", same, flag, second]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{flag}: {err}");
        assert!(
            err.contains(flag) && err.contains("is also the output of --out"),
            "{err}"
        );
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "keep", "{flag}");
    }
    // A model's weights are an input of evaluate-model: --plot cannot replace them.
    let model = dir.path().join("model");
    let committed = crate::common::repo("models/home005-scene");
    std::fs::create_dir(&model).unwrap();
    for f in ["manifest.json", "weights.bpk"] {
        std::fs::copy(committed.join(f), model.join(f)).unwrap();
    }
    let weights = model.join("weights.bpk");
    let before = std::fs::read(&weights).unwrap();
    let o = eusbsp(&[
        "evaluate-model",
        model.to_str().unwrap(),
        "--data",
        log_s,
        "--plot",
        weights.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("is also an input"),
        "{err}"
    );
    assert_eq!(std::fs::read(&weights).unwrap(), before);
}

/// Absurd sizes and seeds are refused with a message, never an aborted
/// allocation or a wrapped seed.
#[test]
fn absurd_sizes_and_seeds_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d.csv");
    let out = out.to_str().unwrap();
    let cases: [(&[&str], &str); 6] = [
        (
            &[
                "simulate-training-set",
                "--model",
                "sim-equal-cov",
                "--theta-max",
                "7",
                "--out",
                out,
            ],
            "theta_max: 7 rad: expected an elevation from 0 to π/2",
        ),
        (
            &[
                "simulate-training-set",
                "--model",
                "sim-equal-cov",
                "--cloud-size",
                "10000000000",
                "--out",
                out,
            ],
            "cloud_size",
        ),
        (
            &[
                "simulate-training-set",
                "--model",
                "sim-mclass",
                "--m",
                "100000",
                "--out",
                out,
            ],
            "m ≤ 64",
        ),
        (
            &[
                "simulate-training-set",
                "--model",
                "sim-equal-cov",
                "--viewpoints",
                "100000000000",
                "--out",
                out,
            ],
            "fewer viewpoints",
        ),
        (
            &[
                "simulate-training-set",
                "--model",
                "sim-equal-cov",
                "--theta-max",
                "nan",
                "--out",
                out,
            ],
            "theta_max",
        ),
        (
            &[
                "run",
                "--seed",
                "18446744073709551615",
                "--runs",
                "2",
                "--no-rrd",
                "--out",
                out,
            ],
            "largest seed",
        ),
    ];
    for (args, want) in cases {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_eusbsp"))
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.starts_with("error: ") && err.contains(want),
            "{args:?}: {err}"
        );
        assert!(!std::path::Path::new(out).exists(), "{args:?} wrote {out}");
    }
}

/// Every count a study file sets has one bound, refused at its field with
/// the bound (a typo such as 1e12 used to run on to many gigabytes).
#[test]
fn every_count_of_a_study_file_is_bounded() {
    use crate::common::{edited_toml, repo};
    let dir = tempfile::tempdir().unwrap();
    let huge = toml::Value::Integer(1_000_000_000_000);
    type Edit = Box<dyn Fn(&mut toml::Table)>;
    let at = |path: &'static [&'static str]| -> Edit {
        let huge = huge.clone();
        Box::new(move |t: &mut toml::Table| {
            let mut table = t;
            for key in &path[..path.len() - 1] {
                table = table[*key].as_table_mut().unwrap();
            }
            table.insert(path[path.len() - 1].into(), huge.clone());
        })
    };
    let seq_ap: Edit = Box::new(move |t: &mut toml::Table| {
        let methods = t["study"]["methods"].as_array_mut().unwrap();
        let ap = methods
            .iter_mut()
            .find(|m| m["kind"].as_str() == Some("seq-ap"))
            .unwrap();
        ap.as_table_mut()
            .unwrap()
            .insert("max_points".into(), toml::Value::Integer(1_000_000_000_000));
    });
    let cases: Vec<(&str, Edit, &str)> = vec![
        (
            "experiments/sim-planning-multi-object.toml",
            at(&["study", "steps"]),
            "study.steps",
        ),
        (
            "experiments/sim-planning-multi-object.toml",
            at(&["study", "planner", "simulations"]),
            "study.planner.simulations",
        ),
        (
            "experiments/sim-planning-multi-object.toml",
            at(&["study", "planner", "samples"]),
            "study.planner.samples",
        ),
        (
            "experiments/sim-planning-multi-object.toml",
            at(&["study", "planner", "horizon"]),
            "study.planner.horizon",
        ),
        ("experiments/seqclass-sim.toml", seq_ap, "max_points"),
        (
            "experiments/da-slam-aliased.toml",
            at(&["da_slam", "belief", "max_components"]),
            "max_components",
        ),
        (
            "experiments/da-slam-aliased.toml",
            at(&["da_slam", "belief", "max_assignments"]),
            "max_assignments",
        ),
        (
            "experiments/multirobot-sim.toml",
            at(&["multirobot", "belief", "max_components"]),
            "multirobot.belief.max_components",
        ),
    ];
    for (i, (file, edit, field)) in cases.into_iter().enumerate() {
        let path = dir.path().join(format!("case-{i}.toml"));
        edited_toml(&repo(file), &path, |t| edit(t)).unwrap();
        let err = match eusbsp::experiment::load(&path) {
            Ok(_) => panic!("{file}: {field} = 1e12 accepted"),
            Err(e) => e.to_string(),
        };
        assert!(
            err.contains(field) && err.contains("expected 1 to") && err.contains("1000000000000"),
            "{file}: {err}"
        );
    }
    // From the command line too: --runs beyond the one bound of every study.
    let o = eusbsp(&[
        "run",
        "--runs",
        "1000000000000",
        "--no-rrd",
        "--out",
        dir.path().join("o").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("expected 1 to 100000 runs"),
        "{err}"
    );
}

/// An output that cannot be written (a folder where a file is wanted, a
/// path under a file) is refused before the first write: nothing is left
/// behind (issue 21, item 7).
#[test]
fn unwritable_outputs_are_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let log = simulated_log(dir.path());
    let log_s = log.to_str().unwrap();
    let folder = dir.path().join("a-folder");
    std::fs::create_dir(&folder).unwrap();
    let posterior = dir.path().join("p.posterior.jsonl");
    for flag in ["--plot", "--rrd"] {
        let o = eusbsp(&[
            "infer",
            "--log",
            log_s,
            "--out",
            posterior.to_str().unwrap(),
            flag,
            folder.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{flag}: {err}");
        assert!(err.contains(flag) && err.contains("is a folder"), "{err}");
        assert!(!posterior.exists(), "{flag}: the posterior was written");
    }
    // A study whose recording goes under a file writes nothing.
    let out = dir.path().join("study");
    let o = eusbsp(&[
        "run",
        "tests/fixtures/recording-check.toml",
        "--out",
        out.to_str().unwrap(),
        "--rrd",
        log.join("run-{seed}.rrd").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("which is a file"),
        "{err}"
    );
    assert!(!out.exists(), "the study wrote {out:?}");
    // MH with more beliefs than cloud members is refused before the study's first file.
    let config = dir.path().join("mh.toml");
    let text = eusbsp::experiment::closed_loop::config::DEFAULT_EXPERIMENT.replacen(
        "{ kind = \"mh\", beliefs = 5 }",
        "{ kind = \"mh\", beliefs = 1000 }",
        1,
    );
    assert!(text.contains("beliefs = 1000"), "fixture changed");
    std::fs::write(&config, text).unwrap();
    let o = eusbsp(&[
        "run",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("study.methods[1].beliefs"),
        "{err}"
    );
    assert!(!out.exists(), "the study wrote {out:?}");
}
