//! The `eusbsp` command line: a thin driver over the library. One argument
//! struct per subcommand (`cli.rs`) and one function each here; the library holds every rule
//! (file names in `eusbsp::experiment::paths`, defaults in the library's
//! types), this file only parses flags and prints.

mod cli;

use anyhow::Context;
use clap::Parser;
use cli::{
    Cli, Command, EvaluateModelArgs, InferArgs, InspectArgs, Method, PrepAvdArgs, PrepBigbirdArgs,
    PrepCommand, ReportArgs, RobotArgs, RunArgs, SimulateArgs, SimulateTrainingSetArgs, Transport,
};
use eusbsp::experiment::paths::{check_output_path, check_outputs_spare_inputs};
use eusbsp::experiment::{
    ExperimentConfig, LogPaths, RunPaths, Study, StudyOverrides, TransportKind,
};
use eusbsp::models::ClassifierUncertaintyModel as _;
use eusbsp::prep::classifier::ClassifierChoice;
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
    // A corrupt recording's decoder panic is caught and reported as an
    // error (eusbsp::io::rrd): print nothing for it here.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !eusbsp::io::rrd::decoding_recording() {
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
    let experiment = match &config {
        Some(path) => ExperimentConfig::load(path)?,
        None => ExperimentConfig::embedded_default()?,
    };
    let log = simulate(&experiment.world, seed)
        .with_context(|| format!("simulating {}", experiment.name))?;
    let out = out.unwrap_or_else(|| RunPaths::of_study(&experiment.name).shared_log(seed));
    check_outputs_spare_inputs(&inputs(&[config.as_deref()]), &[("--out", &out)])?;
    log.write(&out)?;
    say!("wrote {}\n{}", out.display(), log.summary());
    Ok(())
}

/// `eusbsp run`.
fn run_study(args: RunArgs) -> anyhow::Result<()> {
    let RunArgs {
        study,
        runs,
        seed,
        out,
        recording,
        transport,
        figures,
    } = args;
    let study = match &study {
        Some(path) => eusbsp::experiment::load(path)?,
        None => Study::embedded_default()?,
    };
    if transport == Transport::Zenoh && !study.uses_transport() {
        eprintln!("warning: --transport applies to multi-robot studies only; ignored");
    }
    let overrides = StudyOverrides {
        runs,
        seed,
        out,
        progress: true,
        recording: recording.target(),
        figures,
        transport: match transport {
            Transport::InProcess => TransportKind::InProcess,
            Transport::Zenoh => TransportKind::Zenoh,
        },
    };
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
    use eusbsp::experiment::multirobot::{
        run_robot_over_zenoh, write_robot_output, MultiRobotExperiment,
    };
    let RobotArgs {
        config,
        id,
        seed,
        out,
        frames,
        port_base,
        timeout_s,
    } = args;
    let experiment = MultiRobotExperiment::load(&config)?;
    let mut options = experiment.study.zenoh;
    if let Some(p) = port_base {
        options.port_base = p;
    }
    if let Some(t) = timeout_s {
        options.timeout_s = t;
    }
    let seed = seed.unwrap_or(experiment.study.seed);
    check_outputs_spare_inputs(&inputs(&[Some(config.as_path())]), &[("--out", &out)])?;
    let progress = |k: usize| eprintln!("robot {id}: step {k}");
    let output = run_robot_over_zenoh(&experiment, id, seed, options, frames.is_some(), &progress)
        .with_context(|| format!("robot {id} of {}, run {seed}", experiment.name))?;
    for (r, k) in &output.silenced {
        eprintln!(
            "warning: robot {id}: robot {r} silent after step {k}; out of range from then on"
        );
    }
    for m in &output.rejected {
        eprintln!("warning: robot {id}: {m}");
    }
    write_robot_output(&output, &out, frames.as_deref())?;
    let bytes: usize = output.message_bytes.iter().sum();
    say!(
        "robot {id}: {} rows to {}; sent {} messages, {bytes} bytes; silent: {:?}; refused: {}",
        output.rows.len(),
        out.display(),
        output.message_bytes.len(),
        output.silenced.iter().map(|(r, _)| *r).collect::<Vec<_>>(),
        output.rejected.len()
    );
    Ok(())
}

/// `eusbsp infer`.
fn infer(args: InferArgs) -> anyhow::Result<()> {
    let InferArgs {
        method,
        beliefs,
        log,
        out,
        summary,
        form,
        plot,
        recording,
    } = args;
    use eusbsp::beliefs::infer::HybridMethod;
    use eusbsp::experiment::closed_loop::config::{InferenceSpec, MethodSpec};
    let spec = MethodSpec::inference_only(match method {
        Method::Jlp => InferenceSpec::Jlp { form },
        Method::Weu => InferenceSpec::Hybrid(HybridMethod::Weu),
        Method::WeuSingle => InferenceSpec::Hybrid(HybridMethod::WeuSingle { member: 0 }),
        Method::Mh => InferenceSpec::Hybrid(HybridMethod::Mh { beliefs }),
    });
    let paths = LogPaths::of(&log);
    let out = out.unwrap_or_else(|| paths.posterior());
    let rrd = match recording.target() {
        Some(eusbsp::viz::record::RecordingTarget::File(p)) => Some(p),
        _ => None,
    };
    check_outputs_spare_inputs(
        &[&log],
        &[
            ("--out", &out),
            ("--plot", plot.as_deref().unwrap_or(&out)),
            ("--rrd", rrd.as_deref().unwrap_or(&out)),
        ],
    )?;
    for (flag, path) in [
        ("--out", Some(&out)),
        ("--plot", plot.as_ref()),
        ("--rrd", rrd.as_ref()),
    ] {
        if let Some(path) = path {
            check_output_path(flag, path, false)?;
        }
    }
    if plot.is_some() {
        eusbsp::viz::plot::check_font()?;
    }
    let measurements = eusbsp::io::measurement_log::MeasurementLog::read(&log)?;
    let posterior = spec
        .infer(&measurements, &Default::default())
        .with_context(|| format!("{} inference on {}", spec.name(), log.display()))?;
    eusbsp::io::posterior_log::write(&out, &posterior)?;
    say!("wrote {} ({} steps)", out.display(), posterior.len());
    let unconverged: Vec<String> = posterior
        .iter()
        .filter(|s| s.solver_unconverged == Some(true))
        .map(|s| s.step.to_string())
        .collect();
    if !unconverged.is_empty() {
        eprintln!(
            "warning: the least-squares solve stopped before its minimum at step(s) {} \
             (solver_unconverged in the posterior log)",
            unconverged.join(", ")
        );
    }
    let target = recording.target().unwrap_or_else(|| {
        eusbsp::viz::record::RecordingTarget::File(paths.recording(&spec.name()))
    });
    let study = paths.study();
    let methods = [spec.name()];
    let seed = paths.seed();
    if let Some(mut recorder) =
        eusbsp::viz::record::Recorder::open(&target, &study, seed, &measurements.header, &methods)?
    {
        eusbsp::experiment::observe_log(&mut recorder, &methods[0], &measurements, &posterior)?;
        if let Some(path) = recorder.finish()? {
            say!("wrote {}", path.display());
        }
    }
    if let Some(png) = plot {
        let panels = eusbsp::viz::plot::classification_curves(&posterior)?;
        eusbsp::viz::plot::write_png(&png, &panels)?;
        say!("wrote {}", png.display());
    }
    if summary {
        say_raw!(
            "{}",
            eusbsp::beliefs::infer::summary_table(&measurements, &posterior)
        );
    }
    Ok(())
}

/// `eusbsp simulate-training-set`.
fn simulate_training_set(args: SimulateTrainingSetArgs) -> anyhow::Result<()> {
    let SimulateTrainingSetArgs {
        model,
        m,
        viewpoints,
        grid,
        theta_max,
        cloud_size,
        seed,
        out,
    } = args;
    use eusbsp::models::training_set::{simulate, ViewpointLayout};
    use rand::SeedableRng;
    let spec = eusbsp::models::ClassifierModelSpec::Analytic { name: model, m };
    let model = spec.build()?;
    let classes = (0..model.num_classes())
        .map(|c| format!("class-{c}"))
        .collect();
    let layout = if grid {
        ViewpointLayout::Grid { count: viewpoints }
    } else {
        ViewpointLayout::Random {
            count: viewpoints,
            theta_max,
        }
    };
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let set = simulate(model.as_ref(), classes, layout, cloud_size, &mut rng)?;
    set.write_csv(&out)?;
    say!(
        "wrote {} ({} rows, {} classes)",
        out.display(),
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
    let EvaluateModelArgs {
        model,
        data,
        reference,
        plot,
        json,
    } = args;
    let png = plot.unwrap_or_else(|| model.join("model-over-psi.png"));
    check_outputs_spare_inputs(&[&data, &model.join("manifest.json")], &[("--plot", &png)])?;
    let learned = eusbsp::models::learned::LearnedModel::load(&model)?;
    let bytes = std::fs::read(&data).with_context(|| data.display().to_string())?;
    let set = eusbsp::models::training_set::TrainingSet::read_csv(&data)?;
    let reference = match reference {
        Some(name) => Some(
            eusbsp::models::ClassifierModelSpec::Analytic {
                name,
                m: Some(learned.num_classes()),
            }
            .build()?,
        ),
        None => None,
    };
    let reference = reference.as_deref();
    let report = eusbsp::models::learned::evaluate::evaluate(&learned, &set, &bytes, reference)
        .with_context(|| {
            format!(
                "evaluating {} on --data {}",
                model.display(),
                data.display()
            )
        })?;
    let panels = eusbsp::viz::model_plots::model_plots(&learned, &set, reference)?;
    eusbsp::viz::plot::write_png(&png, &panels)?;
    if json {
        say!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        say_raw!("{report}");
        say!("wrote {}", png.display());
    }
    Ok(())
}

/// `eusbsp prep avd`.
fn prep_avd(args: PrepAvdArgs) -> anyhow::Result<()> {
    let PrepAvdArgs {
        scene,
        config,
        classifications,
        classifier,
        positions,
        cameras,
        fusion_floor,
        out,
        training_set,
        cloud_size,
        planar_viewpoints,
        hold_out_every,
        stand_in,
    } = args;
    use eusbsp::prep::avd::{AvdOptions, ClassifierSource, PositionSource, SceneConfig};
    let spec = match &classifier {
        Some(ClassifierChoice::Spec(p)) => Some(p.as_path()),
        _ => None,
    };
    let given = [
        Some(config.as_path()),
        classifications.as_deref(),
        cameras.as_deref(),
        spec,
    ];
    let mut outputs = vec![("--out", out.as_path())];
    if let Some(csv) = &training_set {
        outputs.push(("--training-set", csv.as_path()));
    }
    check_outputs_spare_inputs(&inputs(&given), &outputs)?;
    let positions = PositionSource::or_default(positions, classifications.is_some());
    let options = AvdOptions {
        positions,
        cameras,
        scene_dir: scene.clone(),
        config: SceneConfig::read(&config)?,
        classifier: match (classifications, classifier) {
            (Some(file), _) => ClassifierSource::Summaries(file),
            (None, None | Some(ClassifierChoice::None)) => ClassifierSource::None,
            (None, Some(ClassifierChoice::Spec(spec))) => {
                ClassifierSource::Onnx(eusbsp::prep::classifier::ClassifierConfig::read(&spec)?)
            }
        },
        fusion_floor,
    };
    let bar = progress_bar("preparing images");
    let prepared = eusbsp::prep::avd::prepare_with_progress(&options, &bar)
        .with_context(|| format!("preparing {}", scene.display()))?;
    bar.finish_and_clear();
    // The training set first: a bad option then leaves no scene file.
    let set = match &training_set {
        None => None,
        Some(_) => {
            let options = eusbsp::prep::avd::SceneTrainingOptions {
                cloud_size,
                planar: planar_viewpoints,
                hold_out_every,
                stand_ins: stand_in,
            };
            Some(eusbsp::prep::avd::training_set(&prepared, &options)?)
        }
    };
    prepared.write(&out)?;
    say!("wrote {}\n{prepared}", out.display());
    if let (Some(csv), Some(set)) = (training_set, set) {
        set.write_csv(&csv)?;
        say!("wrote {} ({} rows)", csv.display(), set.samples.len());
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

/// The inputs that are given.
fn inputs<'a>(paths: &[Option<&'a std::path::Path>]) -> Vec<&'a std::path::Path> {
    paths.iter().flatten().copied().collect()
}

/// A bar for work counted in items (images, crops); its length is set by the work.
fn progress_bar(message: &'static str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(0);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} [{elapsed}, eta {eta}]")
    {
        bar.set_style(style);
    }
    bar.set_message(message);
    bar
}

/// `eusbsp prep bigbird` (feature `bigbird`, which needs libhdf5-dev).
#[cfg(feature = "bigbird")]
fn prep_bigbird(args: PrepBigbirdArgs) -> anyhow::Result<()> {
    let PrepBigbirdArgs {
        objects,
        classes,
        classifier,
        object_height,
        out,
    } = args;
    let (objects, classes, out) = (objects.as_path(), classes.as_path(), out.as_path());
    let spec = match &classifier {
        ClassifierChoice::Spec(p) => Some(p.as_path()),
        ClassifierChoice::None => None,
    };
    check_outputs_spare_inputs(&inputs(&[Some(classes), spec]), &[("--out", out)])?;
    use eusbsp::prep::bigbird::{classify_views, viewpoints, write_viewpoints, BigbirdClasses};
    let map = BigbirdClasses::read(classes)?;
    let found = viewpoints(objects, &map, object_height)?;
    if let ClassifierChoice::Spec(spec) = &classifier {
        let config = eusbsp::prep::classifier::ClassifierConfig::read(spec)?;
        let mut model = eusbsp::prep::classifier::MonteCarloClassifier::load(&config)?;
        let bar = progress_bar("classifying crops");
        let (set, empty) = classify_views(
            objects,
            &found.rows,
            &map,
            &mut model,
            config.preprocess.margin,
            &bar,
        )?;
        bar.finish_and_clear();
        set.write_csv(out)?;
        say!(
            "wrote {} ({} rows, |W| = {}; {empty} images with an empty mask skipped)",
            out.display(),
            set.samples.len(),
            model.realizations()
        );
    } else {
        write_viewpoints(out, &found.rows)?;
        say!("wrote {} ({} images)", out.display(), found.rows.len());
    }
    if !found.approximate_objects.is_empty() {
        eprintln!(
            "warning: APPROXIMATE viewpoints (no calibration.h5: ψ from the turntable angle, θ from nominal camera elevations) for {}",
            found.approximate_objects.join(", ")
        );
    }
    if !found.unmapped_objects.is_empty() {
        eprintln!(
            "note: skipped {} folders not in {}: {}",
            found.unmapped_objects.len(),
            classes.display(),
            found.unmapped_objects.join(", ")
        );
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
