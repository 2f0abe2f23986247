//! The `eusbsp` command line: a thin driver over the library. One argument
//! struct per subcommand (`cli.rs`) and one function each here; the library holds every rule
//! (file names in `eusbsp::experiment::paths`, defaults in the library's
//! types), this file only parses flags and prints.

mod cli;

use anyhow::Context;
use clap::Parser;
use cli::{
    Cli, Command, EvaluateModelArgs, InferArgs, InspectArgs, PrepAvdArgs, PrepBigbirdArgs,
    PrepCommand, ReportArgs, RobotArgs, RunArgs, SimulateArgs, SimulateTrainingSetArgs,
};
use eusbsp::experiment::paths::check_outputs_spare_inputs;
use eusbsp::experiment::{ExperimentConfig, RunPaths, Study, TransportKind};
use eusbsp::worlds::sim::simulate;

/// Prints a line to stdout, returning the error (a closed pipe, as in
/// `eusbsp inspect run.rrd | head`) instead of panicking.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($arg)*)?
    }};
}

/// [`say!`] without the newline.
macro_rules! say_raw {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        write!(std::io::stdout(), $($arg)*)?
    }};
}

fn main() {
    // A parser's panic on a malformed file (a recording's decoder, the
    // MAT-file reader) is caught and reported as one error line
    // (eusbsp::error::caught): print nothing for it here.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !eusbsp::error::panics_are_caught() {
            default_hook(info);
        }
    }));
    if let Err(e) = run(Cli::parse()) {
        eusbsp::error::exit_with(e.as_ref());
    }
}

/// Runs the subcommand.
fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Simulate(args) => simulate_log(args),
        Command::Run(args) => run_study(args),
        Command::Robot(args) => robot(args),
        Command::Infer(args) => infer(args),
        Command::SimulateTrainingSet(args) => simulate_training_set(args),
        Command::Train { args } => train(args),
        Command::EvaluateModel(args) => evaluate_model(args),
        Command::Prep(PrepCommand::Bigbird(args)) => prep_bigbird(args),
        Command::Prep(PrepCommand::Avd(args)) => prep_avd(args),
        Command::Inspect(args) => inspect(args),
        Command::Report(args) => report(args),
    }
}

/// `eusbsp simulate`.
fn simulate_log(args: SimulateArgs) -> anyhow::Result<()> {
    let SimulateArgs { config, seed, out } = args;
    // Everything read (the config, the model it names) is noted: the
    // output is checked against all of it before it is written.
    let (simulated, inputs) = eusbsp::experiment::paths::reads_during(|| -> anyhow::Result<_> {
        let experiment = match &config {
            Some(path) => ExperimentConfig::load(path)?,
            None => ExperimentConfig::embedded_default()?,
        };
        let log = simulate(&experiment.world, seed)
            .with_context(|| format!("simulating {}", experiment.name))?;
        Ok((experiment, log))
    });
    let (experiment, log) = simulated?;
    let out = out.unwrap_or_else(|| RunPaths::of_study(&experiment.name).shared_log(seed));
    check_outputs_spare_inputs(&inputs, &[("--out", &out)])?;
    log.write(&out)?;
    say!("wrote {}\n{}", out.display(), log.summary());
    Ok(())
}

/// `eusbsp run`.
fn run_study(args: RunArgs) -> anyhow::Result<()> {
    let study = match &args.study {
        Some(path) => eusbsp::experiment::load(path)?,
        None => Study::embedded_default()?,
    };
    let overrides = args.overrides();
    if overrides.transport == TransportKind::Zenoh && !study.uses_transport() {
        eprintln!("warning: --transport applies to multi-robot studies only; ignored");
    }
    let outcome = study.run(&overrides, std::env::args().collect())?;
    say!(
        "{}: wrote {} files to {}; the report: {}",
        study.name(),
        outcome.written.files.len(),
        outcome.out.display(),
        outcome
            .out
            .join(eusbsp::experiment::report::REPORT)
            .display()
    );
    for w in &outcome.written.warnings {
        eprintln!("warning: {w}");
    }
    say_raw!("{}", outcome.table);
    Ok(())
}

/// `eusbsp report`.
fn report(args: ReportArgs) -> anyhow::Result<()> {
    let path =
        eusbsp::experiment::report::write_report(&args.dir, &args.dir.display().to_string())?;
    say!("wrote {}", path.display());
    Ok(())
}

/// `eusbsp robot`: one robot of a multi-robot study over Zenoh.
fn robot(args: RobotArgs) -> anyhow::Result<()> {
    let id = args.id;
    let request = args.into();
    let progress = |k: usize| eprintln!("robot {id}: step {k}");
    let output = eusbsp::experiment::multirobot::run_robot(&request, &progress)?;
    for w in output.warnings(id) {
        eprintln!("warning: {w}");
    }
    say!("{}", output.summary(id, &request.out));
    Ok(())
}

/// `eusbsp infer`.
fn infer(args: InferArgs) -> anyhow::Result<()> {
    let done = eusbsp::experiment::infer::infer_log(&args.into())?;
    say!("wrote {} ({} steps)", done.posterior.display(), done.steps);
    for w in &done.warnings {
        eprintln!("warning: {w}");
    }
    for path in done.recording.iter().chain(&done.plot) {
        say!("wrote {}", path.display());
    }
    if let Some(table) = &done.summary {
        say_raw!("{table}");
    }
    Ok(())
}

/// `eusbsp simulate-training-set`.
fn simulate_training_set(args: SimulateTrainingSetArgs) -> anyhow::Result<()> {
    let spec = eusbsp::models::ClassifierModelSpec::Analytic {
        name: args.model.clone(),
        m: args.m,
    };
    let set = eusbsp::models::training_set::simulate_from_spec(
        &spec,
        args.layout(),
        args.cloud_size,
        args.seed,
    )?;
    set.write_csv(&args.out)?;
    say!(
        "wrote {} ({} rows, {} classes)",
        args.out.display(),
        set.samples.len(),
        set.classes.len()
    );
    Ok(())
}

/// `eusbsp train`: training needs burn, which this binary is built
/// without (docs/design.md#build); the binary `eusbsp-train` beside it trains.
fn train(args: Vec<std::ffi::OsString>) -> anyhow::Result<()> {
    let exe = std::env::current_exe()?.with_file_name("eusbsp-train");
    if !exe.is_file() {
        anyhow::bail!(
            "`eusbsp train` runs the binary eusbsp-train, which is not built beside {}: \
             build it with `cargo build --release -p eusbsp-train` (or run `cargo run --release \
             -p eusbsp-train -- ARGS`); training needs burn, which eusbsp is built without \
             (docs/design.md#build)",
            exe.with_file_name("").display()
        );
    }
    let status = std::process::Command::new(&exe)
        .args(args)
        .status()
        .with_context(|| format!("running {}", exe.display()))?;
    // Its own error line is printed already: pass its exit status on.
    std::process::exit(status.code().unwrap_or(1))
}

/// `eusbsp evaluate-model`.
fn evaluate_model(args: EvaluateModelArgs) -> anyhow::Result<()> {
    let json = args.json;
    let done = eusbsp::experiment::evaluate_model::evaluate_model(&args.into())?;
    if json {
        say!("{}", serde_json::to_string_pretty(&done.report)?);
    } else {
        say_raw!("{}", done.report);
        say!("wrote {}", done.plot.display());
    }
    Ok(())
}

/// `eusbsp prep avd`.
fn prep_avd(args: PrepAvdArgs) -> anyhow::Result<()> {
    let bar = eusbsp::viz::progress::items("preparing images");
    let done = eusbsp::prep::avd::prepare_avd(&args.into(), &bar)?;
    say!("wrote {}\n{}", done.out.display(), done.description);
    if let Some((csv, rows)) = &done.training_set {
        say!("wrote {} ({rows} rows)", csv.display());
    }
    Ok(())
}

/// `eusbsp inspect`.
fn inspect(args: InspectArgs) -> anyhow::Result<()> {
    let InspectArgs { file, json } = args;
    if json {
        if !eusbsp::io::inspect::is_recording(&file)? {
            anyhow::bail!("{}: --json is for .rrd recordings", file.display());
        }
        let summary = eusbsp::io::rrd::inspect_rrd(&file)?;
        say!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        say!("{}", eusbsp::io::inspect::inspect(&file)?);
    }
    Ok(())
}

/// `eusbsp prep bigbird` (feature `bigbird`, which needs libhdf5-dev).
#[cfg(feature = "bigbird")]
fn prep_bigbird(args: PrepBigbirdArgs) -> anyhow::Result<()> {
    // Only a classifier's crops are counted.
    let bar = match &args.classifier {
        eusbsp::prep::classifier::ClassifierChoice::Spec(_) => {
            eusbsp::viz::progress::items("classifying crops")
        }
        eusbsp::prep::classifier::ClassifierChoice::None => indicatif::ProgressBar::hidden(),
    };
    let done = eusbsp::prep::bigbird::prepare_bigbird(&args.into(), &bar)?;
    say!("wrote {} ({})", done.out.display(), done.description);
    for w in &done.warnings {
        eprintln!("warning: {w}");
    }
    Ok(())
}

/// Without the `bigbird` feature there is no HDF5 reader: say how to get one.
#[cfg(not(feature = "bigbird"))]
fn prep_bigbird(_args: PrepBigbirdArgs) -> anyhow::Result<()> {
    anyhow::bail!(
        "this eusbsp was built without BigBIRD support (it reads HDF5): install libhdf5-dev \
         (Debian/Ubuntu) and rebuild with `cargo build --release --features bigbird`"
    )
}
