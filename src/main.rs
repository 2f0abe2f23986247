//! The `eusbsp` command line: a thin driver over the library. One argument
//! struct and one function per subcommand; the library holds every rule
//! (file names in `eusbsp::experiment::paths`, defaults in the library's
//! types), this file only parses flags and prints.

use anyhow::Context;
use clap::{Parser, Subcommand};
use eusbsp::beliefs::infer::BeliefForm;
use eusbsp::experiment::{ExperimentConfig, LogPaths, RunPaths};
use eusbsp::models::ClassifierUncertaintyModel as _;
use eusbsp::prep::classifier::ClassifierChoice;
use eusbsp::worlds::sim::simulate;
use std::path::PathBuf;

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

#[derive(Parser)]
#[command(
    name = "eusbsp",
    version,
    about = "Epistemic-uncertainty-aware semantic belief space planning"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Method {
    /// Joint Lambda Pose (Sec. 3.C).
    Jlp,
    /// Without epistemic uncertainty, fed the logit mean of each cloud.
    Weu,
    /// Without epistemic uncertainty, fed the first member of each cloud.
    WeuSingle,
    /// Multi-Hybrid (Sec. 3.B), one hybrid belief per cloud member.
    Mh,
}

/// Where a run's Rerun recording goes.
#[derive(clap::Args)]
struct RecordingArgs {
    /// Write the recording here instead (`{seed}` is replaced by the run's seed).
    #[arg(long, value_name = "PATH", conflicts_with_all = ["no_rrd", "connect"])]
    rrd: Option<PathBuf>,
    /// Write no recording.
    #[arg(long, conflicts_with = "connect")]
    no_rrd: bool,
    /// Stream to a running Rerun viewer instead of a file (default
    /// 127.0.0.1:9876; start one with `rerun`).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "")]
    connect: Option<String>,
}

impl RecordingArgs {
    /// `None`: the command's default file.
    fn target(&self) -> Option<eusbsp::viz::record::RecordingTarget> {
        use eusbsp::viz::record::RecordingTarget;
        if self.no_rrd {
            Some(RecordingTarget::Off)
        } else if let Some(addr) = &self.connect {
            Some(RecordingTarget::connect(Some(addr)))
        } else {
            self.rrd.clone().map(RecordingTarget::File)
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Simulate an experiment's world and write its measurement log.
    Simulate(SimulateArgs),
    /// Run a study: simulate its runs (or replay a prepared AVD scene) and
    /// infer with each of its methods; writes CSV, PNG plots, logs and
    /// recordings to results/<study>/.
    Run(RunArgs),
    /// Infer object classes (and poses) from a measurement log.
    Infer(InferArgs),
    /// Write a training set (CSV, the format `eusbsp train` reads) drawn
    /// from an analytic classifier uncertainty model: a cloud per viewpoint
    /// and class, summarised by E(lγ) and Σ(lγ).
    SimulateTrainingSet(SimulateTrainingSetArgs),
    /// Train a classifier uncertainty model (h_c and Σ_c networks for every
    /// class, loss (6.110)-(6.113)) and write models/NAME/.
    Train(TrainArgs),
    /// Evaluate a model on a training set: held-out NLL, σ-ellipse
    /// coverage, Lemma 6.3.1 gap; plots h_c and Σ_c over ψ.
    EvaluateModel(EvaluateModelArgs),
    /// Prepare a dataset for the later stages.
    #[command(subcommand)]
    Prep(PrepCommand),
    /// Print a summary of a file eusbsp wrote (measurement or posterior
    /// log, `.rrd` recording), or why it is invalid.
    Inspect(InspectArgs),
}

#[derive(Subcommand)]
enum PrepCommand {
    /// BigBIRD objects (one folder each): the viewpoint (ψ, θ) of every
    /// image from calibration.h5 and poses/NP5_<a>_pose.h5.
    Bigbird(PrepBigbirdArgs),
    /// An Active Vision Dataset scene (annotations.json, image_structs.mat)
    /// into a prepared scene file: floor-plane poses, the action graph,
    /// detections with viewpoints, object positions.
    Avd(PrepAvdArgs),
}

#[derive(clap::Args)]
struct SimulateArgs {
    /// Experiment TOML (default: the embedded sim-inference-five-objects study).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output file (default: results/<study>/run-<seed>.measurements.jsonl).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(clap::Args)]
struct RunArgs {
    /// Study TOML: a `[world]` to simulate or a `[scene]` to replay (e.g.
    /// experiments/avd-home005.toml); default: the embedded
    /// sim-planning-multi-object study.
    study: Option<PathBuf>,
    /// Number of runs (default: the study's).
    #[arg(long, value_parser = at_least_one)]
    runs: Option<usize>,
    /// Seed of the first run (default: the study's); run r uses seed + r.
    #[arg(long)]
    seed: Option<u64>,
    /// Output folder (default: results/<study>/).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Recording of each run (default: <out>/run-<seed>.rrd).
    #[command(flatten)]
    recording: RecordingArgs,
}

#[derive(clap::Args)]
struct InferArgs {
    /// Inference method.
    #[arg(long, value_enum, default_value_t = Method::Jlp)]
    method: Method,
    /// Number of hybrid beliefs of MH (at most the cloud size).
    #[arg(long, default_value_t = 10)]
    beliefs: usize,
    /// The measurement log (`*.measurements.jsonl`).
    #[arg(long)]
    log: PathBuf,
    /// Output posterior log (default: beside the log, `*.posterior.jsonl`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print a per-object table at the end.
    #[arg(long)]
    summary: bool,
    /// Keep every l-λ node and robot pose (smoothing, 6.50) or only the
    /// latest, marginalising the rest after each step (latest, 6.51).
    #[arg(long, value_enum, default_value_t = BeliefForm::Smoothing)]
    form: BeliefForm,
    /// Also draw the per-object MSDE and H(λ) curves into this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Recording (default: beside the log, `*.<method>.rrd`).
    #[command(flatten)]
    recording: RecordingArgs,
}

#[derive(clap::Args)]
struct SimulateTrainingSetArgs {
    /// Analytic model: sim-equal-cov, sim-unequal-cov or sim-mclass.
    #[arg(long)]
    model: String,
    /// Number of classes (sim-mclass only).
    #[arg(long)]
    m: Option<usize>,
    /// Number of viewpoints.
    #[arg(long, default_value_t = 1000)]
    viewpoints: usize,
    /// Viewpoints evenly spaced in ψ at θ = 0 (default: uniform random ψ).
    #[arg(long)]
    grid: bool,
    /// Random viewpoints: θ uniform in [0, THETA_MAX] radians.
    #[arg(long, default_value_t = 0.0, conflicts_with = "grid")]
    theta_max: f64,
    /// Members per cloud |W|.
    #[arg(long, default_value_t = 10)]
    cloud_size: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output CSV.
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args)]
struct TrainArgs {
    /// Training set CSV (from `eusbsp prep` or `simulate-training-set`).
    #[arg(long)]
    data: PathBuf,
    /// Hyper-parameters (TOML, fields of the training config; see README).
    #[arg(long)]
    config: Option<PathBuf>,
    /// κ of the Frobenius soft constraint (overrides the config).
    #[arg(long)]
    kappa: Option<f64>,
    /// Seed (overrides the config).
    #[arg(long)]
    seed: Option<u64>,
    /// Model folder to write (replaced whole).
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args)]
struct EvaluateModelArgs {
    /// The model folder.
    model: PathBuf,
    /// Training set CSV (the training file: its held-out viewpoints).
    #[arg(long)]
    data: PathBuf,
    /// Compare with the analytic model the data came from (e.g. sim-unequal-cov).
    #[arg(long)]
    reference: Option<String>,
    /// PNG of h_c and Σ_c over ψ (default: <model>/model-over-psi.png).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct InspectArgs {
    /// The file (e.g. run-1.measurements.jsonl, run-1.rrd).
    file: PathBuf,
    /// For a recording: print the summary as JSON, for scripts.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct PrepBigbirdArgs {
    /// The folder holding the object folders.
    objects: PathBuf,
    /// Candidate classes and the object → class map.
    #[arg(long, default_value = "data-prep/bigbird-classes.toml")]
    classes: PathBuf,
    /// A classifier spec (TOML, e.g. data-prep/classifier-vgg16.toml):
    /// classify each image's mask crop and write the training set (the
    /// CSV of `eusbsp train`); `none`: the viewpoints only
    /// (`object,class,image,psi,theta`).
    #[arg(long, value_name = "SPEC|none")]
    classifier: ClassifierChoice,
    /// Height of the object centre above the table frame's origin, metres.
    #[arg(long, default_value_t = 0.0)]
    object_height: f64,
    /// Output CSV.
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args)]
struct PrepAvdArgs {
    /// The scene folder (e.g. Home_005_1/).
    scene: PathBuf,
    /// Candidate classes and ground truth (e.g. data-prep/avd-home005.toml).
    #[arg(long)]
    config: PathBuf,
    /// Precomputed classifier summaries per detection (the format of
    /// classification_data_vgg.json); their ranges place the objects.
    #[arg(long, value_name = "FILE", conflicts_with = "classifier")]
    classifications: Option<PathBuf>,
    /// A classifier spec (TOML, e.g. data-prep/classifier-vgg16.toml):
    /// classify every box's crop of jpg_rgb/ (a cloud `gamma` per
    /// detection); `none`: geometry only, no class evidence.
    #[arg(long, value_name = "SPEC|none")]
    classifier: Option<ClassifierChoice>,
    /// Place objects by triangulating the summaries' bearings (default
    /// with --classifications), along their ranges, or from the depth
    /// images (high_res_depth/ and cameras.txt; default without).
    #[arg(long, value_enum)]
    positions: Option<eusbsp::prep::avd::PositionSource>,
    /// cameras.txt for --positions depth (default: in the scene folder).
    #[arg(long)]
    cameras: Option<PathBuf>,
    /// Inlier radius floor of the position fusion, metres.
    #[arg(long, default_value_t = 0.25)]
    fusion_floor: f64,
    /// Output (e.g. Home_005_1.scene.json).
    #[arg(long)]
    out: PathBuf,
    /// Also write a training set (CSV of `eusbsp train`) from the
    /// scene's detections with a ground-truth class.
    #[arg(long, value_name = "CSV")]
    training_set: Option<PathBuf>,
    /// Cloud size |W| the summaries of --classifications were computed
    /// with (the file does not say; a classifier run knows its own).
    #[arg(long)]
    cloud_size: Option<usize>,
    /// Training set: θ = 0 in every row (a model over ψ alone, as planar
    /// inference evaluates it).
    #[arg(long, requires = "training_set")]
    planar_viewpoints: bool,
    /// Training set: leave out the capture points p with p mod N = 0
    /// (held out from the model that replays the scene).
    #[arg(long, value_name = "N", requires = "training_set")]
    hold_out_every: Option<u32>,
    /// Training set: rows for a class the scene never shows, borrowed
    /// from a present class with the two exchanged (an assumption), as
    /// "ABSENT=PRESENT"; repeatable.
    #[arg(long, value_name = "ABSENT=PRESENT", requires = "training_set")]
    stand_in: Vec<eusbsp::prep::avd::StandIn>,
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        // A reader that stopped reading (`| head`) is not an error.
        if e.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
        {
            return;
        }
        eprintln!("error: {}", error_chain(e.as_ref()));
        std::process::exit(1);
    }
}

/// The error and its sources, each source left out when the message above
/// it already says it (the library's errors repeat their source's message).
fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut out = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let text = s.to_string();
        // The library's errors end with their source's message.
        if !out.ends_with(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
        source = s.source();
    }
    out
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Simulate(args) => simulate_log(args),
        Command::Run(args) => run_study(args),
        Command::Infer(args) => infer(args),
        Command::SimulateTrainingSet(args) => simulate_training_set(args),
        Command::Train(args) => train(args),
        Command::EvaluateModel(args) => evaluate_model(args),
        Command::Prep(PrepCommand::Bigbird(args)) => prep_bigbird(args),
        Command::Prep(PrepCommand::Avd(args)) => prep_avd(args),
        Command::Inspect(args) => inspect(args),
    }
}

fn simulate_log(args: SimulateArgs) -> anyhow::Result<()> {
    let SimulateArgs { config, seed, out } = args;
    let experiment = match &config {
        Some(path) => ExperimentConfig::load(path)?,
        None => ExperimentConfig::embedded_default()?,
    };
    let log = simulate(&experiment.world, seed)
        .with_context(|| format!("simulating {}", experiment.name))?;
    let out = out.unwrap_or_else(|| RunPaths::of_study(&experiment.name).shared_log(seed));
    log.write(&out)?;
    say!("wrote {}\n{}", out.display(), log.summary());
    Ok(())
}

fn run_study(args: RunArgs) -> anyhow::Result<()> {
    let RunArgs {
        study,
        runs,
        seed,
        out,
        recording,
    } = args;
    let experiment: Box<dyn eusbsp::experiment::StudySource> = match &study {
        Some(path) => eusbsp::experiment::load(path)?,
        None => Box::new(ExperimentConfig::embedded_study()?),
    };
    let overrides = eusbsp::experiment::StudyOverrides {
        runs,
        seed,
        out,
        progress: true,
        recording: recording.target(),
    };
    let report = eusbsp::experiment::run_study(experiment.as_ref(), &overrides)
        .with_context(|| format!("running the study {}", experiment.name()))?;
    say!(
        "{}: wrote {} files to {}",
        experiment.name(),
        report.files.len(),
        report.out.display()
    );
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    say_raw!("{}", eusbsp::experiment::final_table(&report));
    Ok(())
}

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
    use eusbsp::experiment::config::{InferenceSpec, MethodSpec};
    let spec = MethodSpec::inference_only(match method {
        Method::Jlp => InferenceSpec::Jlp { form },
        Method::Weu => InferenceSpec::Hybrid(HybridMethod::Weu),
        Method::WeuSingle => InferenceSpec::Hybrid(HybridMethod::WeuSingle { member: 0 }),
        Method::Mh => InferenceSpec::Hybrid(HybridMethod::Mh { beliefs }),
    });
    let measurements = eusbsp::io::measurement_log::MeasurementLog::read(&log)?;
    let posterior = spec
        .infer(&measurements, &Default::default())
        .with_context(|| format!("{} inference on {}", spec.name(), log.display()))?;
    let paths = LogPaths::of(&log);
    let out = out.unwrap_or_else(|| paths.posterior());
    eusbsp::io::posterior_log::write(&out, &posterior)?;
    say!("wrote {} ({} steps)", out.display(), posterior.len());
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

fn train(args: TrainArgs) -> anyhow::Result<()> {
    let TrainArgs {
        data,
        config,
        kappa,
        seed,
        out,
    } = args;
    let mut training = match &config {
        Some(path) => eusbsp::models::learned::TrainingConfig::read_toml(path)?,
        None => Default::default(),
    };
    if let Some(k) = kappa {
        training.kappa = k;
    }
    if let Some(s) = seed {
        training.seed = s;
    }
    let bar = indicatif::ProgressBar::new(training.max_epochs as u64);
    bar.set_style(indicatif::ProgressStyle::with_template(
        "{bar:40} epoch {pos}/{len}  {msg}  [{elapsed}]",
    )?);
    let model = eusbsp::models::learned::train_to_folder(&data, &training, &out, &bar)
        .with_context(|| format!("training on {}", data.display()))?;
    let metrics = &model.manifest().metrics;
    say!(
        "wrote {} ({} epochs, best {}, {:.1} s)",
        out.display(),
        metrics.epochs,
        metrics.best_epoch,
        metrics.seconds
    );
    say!("train      {:?}", metrics.train);
    if let Some(v) = &metrics.validation {
        say!("validation {v:?}");
    }
    Ok(())
}

fn evaluate_model(args: EvaluateModelArgs) -> anyhow::Result<()> {
    let EvaluateModelArgs {
        model,
        data,
        reference,
        plot,
        json,
    } = args;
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
    let png = plot.unwrap_or_else(|| model.join("model-over-psi.png"));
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

/// `--runs`: a count of at least one.
fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("at least one run is needed".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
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
