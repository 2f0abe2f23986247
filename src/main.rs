//! The `eusbsp` command line: a thin driver over the library.

use anyhow::Context;
use clap::{Parser, Subcommand};
use eusbsp::classifier_model::ClassifierUncertaintyModel as _;
use eusbsp::world::{simulate, ExperimentConfig};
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

#[derive(Clone, Copy, clap::ValueEnum)]
enum Form {
    Smoothing,
    Latest,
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
    fn target(&self) -> Option<eusbsp::record::RecordingTarget> {
        use eusbsp::record::RecordingTarget;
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
    Simulate {
        /// Experiment TOML (default: the embedded sim-inference-five-objects study).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Seed of every random draw.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output file (default: results/<study>/run-<seed>.measurements.jsonl).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Run a study: simulate its runs (or replay a prepared AVD scene) and
    /// infer with each of its methods; writes CSV, PNG plots, logs and
    /// recordings to results/<study>/.
    Run {
        /// Study TOML: a `[world]` to simulate or a `[scene]` to replay (e.g.
        /// experiments/avd-home005.toml); default: the embedded
        /// sim-planning-multi-object study.
        study: Option<PathBuf>,
        /// Number of runs (default: the study's).
        #[arg(long)]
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
    },
    /// Infer object classes (and poses) from a measurement log.
    Infer {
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
        #[arg(long, value_enum, default_value_t = Form::Smoothing)]
        form: Form,
        /// Also draw the per-object MSDE and H(λ) curves into this PNG.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Recording (default: beside the log, `*.<method>.rrd`).
        #[command(flatten)]
        recording: RecordingArgs,
    },
    /// Write a training set (CSV, the format `eusbsp train` reads) drawn
    /// from an analytic classifier uncertainty model: a cloud per viewpoint
    /// and class, summarised by E(lγ) and Σ(lγ).
    SimulateTrainingSet {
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
    },
    /// Train a classifier uncertainty model (h_c and Σ_c networks for every
    /// class, loss (6.110)-(6.113)) and write models/NAME/.
    Train {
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
    },
    /// Evaluate a model on a training set: held-out NLL, σ-ellipse
    /// coverage, Lemma 6.3.1 gap; plots h_c and Σ_c over ψ.
    EvaluateModel {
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
    },
    /// Prepare a dataset for the later stages.
    Prep {
        #[command(subcommand)]
        dataset: PrepCommand,
    },
    /// Print a summary of a file eusbsp wrote (measurement or posterior
    /// log, `.rrd` recording), or why it is invalid.
    Inspect {
        /// The file (e.g. run-1.measurements.jsonl, run-1.rrd).
        file: PathBuf,
        /// For a recording: print the summary as JSON, for scripts.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Positions {
    Bearings,
    Ranges,
    Depth,
}

#[derive(Subcommand)]
enum PrepCommand {
    /// BigBIRD objects (one folder each): the viewpoint (ψ, θ) of every
    /// image from calibration.h5 and poses/NP5_<a>_pose.h5.
    Bigbird {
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
        classifier: String,
        /// Height of the object centre above the table frame's origin, metres.
        #[arg(long, default_value_t = 0.0)]
        object_height: f64,
        /// Output CSV.
        #[arg(long)]
        out: PathBuf,
    },
    /// An Active Vision Dataset scene (annotations.json, image_structs.mat)
    /// into a prepared scene file: floor-plane poses, the action graph,
    /// detections with viewpoints, object positions.
    Avd {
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
        classifier: Option<String>,
        /// Place objects by triangulating the summaries' bearings (default
        /// with --classifications), along their ranges, or from the depth
        /// images (high_res_depth/ and cameras.txt; default without).
        #[arg(long, value_enum)]
        positions: Option<Positions>,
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
        stand_in: Vec<String>,
    },
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        // A reader that stopped reading (`| head`) is not an error.
        if e.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
        {
            return;
        }
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Simulate { config, seed, out } => {
            let experiment = match &config {
                Some(path) => ExperimentConfig::load(path)?,
                None => ExperimentConfig::embedded_default()?,
            };
            let log = simulate(&experiment, seed)
                .with_context(|| format!("simulating {}", experiment.name))?;
            let out = out.unwrap_or_else(|| {
                PathBuf::from("results")
                    .join(&experiment.name)
                    .join(format!("run-{seed}.measurements.jsonl"))
            });
            log.write(&out)?;
            say!("wrote {}\n{}", out.display(), log.summary());
        }
        Command::Run {
            study,
            runs,
            seed,
            out,
            recording,
        } => {
            let experiment: Box<dyn eusbsp::study::StudySource> = match &study {
                Some(path) => eusbsp::study::load(path)?,
                None => Box::new(ExperimentConfig::embedded_study()?),
            };
            let overrides = eusbsp::study::StudyOverrides {
                runs,
                seed,
                out,
                progress: true,
                recording: recording.target(),
            };
            let report = eusbsp::study::run_study(experiment.as_ref(), &overrides)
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
            say_raw!("{}", eusbsp::study::final_table(&report));
        }
        Command::Infer {
            method,
            beliefs,
            log,
            out,
            summary,
            form,
            plot,
            recording,
        } => {
            use eusbsp::study::{FormSpec, MethodSpec};
            let spec = match method {
                Method::Jlp => MethodSpec::Jlp {
                    form: match form {
                        Form::Smoothing => FormSpec::Smoothing,
                        Form::Latest => FormSpec::Latest,
                    },
                },
                Method::Weu => MethodSpec::Weu,
                Method::WeuSingle => MethodSpec::WeuSingle { member: 0 },
                Method::Mh => MethodSpec::Mh { beliefs },
            };
            let measurements = eusbsp::measurement_log::MeasurementLog::read(&log)?;
            let posterior = spec
                .infer(&measurements, &Default::default())
                .with_context(|| format!("{} inference on {}", spec.name(), log.display()))?;
            let name = log
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let stem = name.strip_suffix(".measurements.jsonl").unwrap_or(&name);
            let out = out.unwrap_or_else(|| log.with_file_name(format!("{stem}.posterior.jsonl")));
            eusbsp::posterior_log::write(&out, &posterior)?;
            say!("wrote {} ({} steps)", out.display(), posterior.len());
            let target = recording.target().unwrap_or_else(|| {
                eusbsp::record::RecordingTarget::File(
                    log.with_file_name(format!("{stem}.{}.rrd", spec.name())),
                )
            });
            // The recording is named after the log's folder (results/<study>/).
            let study = log
                .parent()
                .and_then(|p| p.file_name())
                .map_or_else(|| stem.to_string(), |n| n.to_string_lossy().into_owned());
            let methods = [spec.name()];
            // Logs a study wrote are named run-<seed>.
            let seed = stem
                .strip_prefix("run-")
                .and_then(|s| s.parse().ok())
                .unwrap_or(0);
            if let Some(mut recorder) = eusbsp::record::Recorder::open(
                &target,
                &study,
                seed,
                &measurements.header,
                &methods,
            )? {
                eusbsp::study::observe_log(&mut recorder, &methods[0], &measurements, &posterior)?;
                if let Some(path) = recorder.finish()? {
                    say!("wrote {}", path.display());
                }
            }
            if let Some(png) = plot {
                let panels = eusbsp::plot::classification_curves(&posterior)?;
                eusbsp::plot::write_png(&png, &panels)?;
                say!("wrote {}", png.display());
            }
            if summary {
                say_raw!(
                    "{}",
                    eusbsp::infer::summary_table(&measurements, &posterior)
                );
            }
        }
        Command::SimulateTrainingSet {
            model,
            m,
            viewpoints,
            grid,
            theta_max,
            cloud_size,
            seed,
            out,
        } => {
            use eusbsp::training_set::{simulate, ViewpointLayout};
            use rand::SeedableRng;
            let spec = eusbsp::classifier_model::ClassifierModelSpec::Analytic { name: model, m };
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
        }
        Command::Train {
            data,
            config,
            kappa,
            seed,
            out,
        } => {
            let mut training = match &config {
                Some(path) => eusbsp::learned::TrainingConfig::read_toml(path)?,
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
            let model = eusbsp::learned::train_to_folder(&data, &training, &out, &bar)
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
        }
        Command::EvaluateModel {
            model,
            data,
            reference,
            plot,
            json,
        } => {
            let learned = eusbsp::learned::LearnedModel::load(&model)?;
            let bytes = std::fs::read(&data).with_context(|| data.display().to_string())?;
            let set = eusbsp::training_set::TrainingSet::read_csv(&data)?;
            let reference = match reference {
                Some(name) => Some(
                    eusbsp::classifier_model::ClassifierModelSpec::Analytic {
                        name,
                        m: Some(learned.num_classes()),
                    }
                    .build()?,
                ),
                None => None,
            };
            let reference = reference.as_deref();
            let report = eusbsp::learned::evaluate::evaluate(&learned, &set, &bytes, reference)?;
            let png = plot.unwrap_or_else(|| model.join("model-over-psi.png"));
            let panels = eusbsp::learned::evaluate::model_plots(&learned, &set, reference)?;
            eusbsp::plot::write_png(&png, &panels)?;
            if json {
                say!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                say_raw!("{report}");
                say!("wrote {}", png.display());
            }
        }
        Command::Prep {
            dataset:
                PrepCommand::Bigbird {
                    objects,
                    classes,
                    classifier,
                    object_height,
                    out,
                },
        } => prep_bigbird(&objects, &classes, &classifier, object_height, &out)?,
        Command::Prep {
            dataset:
                PrepCommand::Avd {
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
                },
        } => {
            use eusbsp::prep::avd::{AvdOptions, ClassifierSource, PositionSource, SceneConfig};
            let positions = match (positions, &classifications) {
                (Some(Positions::Bearings), _) | (None, Some(_)) => PositionSource::Bearings,
                (Some(Positions::Ranges), _) => PositionSource::Ranges,
                (Some(Positions::Depth), _) | (None, None) => PositionSource::Depth,
            };
            let options = AvdOptions {
                positions,
                cameras,
                scene_dir: scene.clone(),
                config: SceneConfig::read(&config)?,
                classifier: match (classifications, classifier.as_deref()) {
                    (Some(file), _) => ClassifierSource::Summaries(file),
                    (None, None | Some("none")) => ClassifierSource::None,
                    (None, Some(spec)) => ClassifierSource::Onnx(
                        eusbsp::classifier::ClassifierConfig::read(std::path::Path::new(spec))?,
                    ),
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
                    let stand_ins = stand_in
                        .iter()
                        .map(|pair| {
                            pair.split_once('=')
                                .map(|(a, p)| (a.trim().to_string(), p.trim().to_string()))
                                .ok_or_else(|| {
                                    anyhow::anyhow!("--stand-in {pair:?}: expected ABSENT=PRESENT")
                                })
                        })
                        .collect::<anyhow::Result<_>>()?;
                    let options = eusbsp::prep::avd::SceneTrainingOptions {
                        cloud_size,
                        planar: planar_viewpoints,
                        hold_out_every,
                        stand_ins,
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
        }
        Command::Inspect { file, json } => {
            if json {
                if !eusbsp::inspect::is_recording(&file)? {
                    anyhow::bail!("{}: --json is for .rrd recordings", file.display());
                }
                let summary = eusbsp::record::inspect_rrd(&file)?;
                say!("{}", serde_json::to_string_pretty(&summary)?);
            } else {
                say!("{}", eusbsp::inspect::inspect(&file)?);
            }
        }
    }
    Ok(())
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
fn prep_bigbird(
    objects: &std::path::Path,
    classes: &std::path::Path,
    classifier: &str,
    object_height: f64,
    out: &std::path::Path,
) -> anyhow::Result<()> {
    use eusbsp::prep::bigbird::{classify_views, viewpoints, write_viewpoints, BigbirdClasses};
    let map = BigbirdClasses::read(classes)?;
    let found = viewpoints(objects, &map, object_height)?;
    if classifier == "none" {
        write_viewpoints(out, &found.rows)?;
        say!("wrote {} ({} images)", out.display(), found.rows.len());
    } else {
        let config = eusbsp::classifier::ClassifierConfig::read(std::path::Path::new(classifier))?;
        let mut model = eusbsp::classifier::MonteCarloClassifier::load(&config)?;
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
fn prep_bigbird(
    _objects: &std::path::Path,
    _classes: &std::path::Path,
    _classifier: &str,
    _object_height: f64,
    _out: &std::path::Path,
) -> anyhow::Result<()> {
    anyhow::bail!(
        "this eusbsp was built without BigBIRD support (it reads HDF5): install libhdf5-dev \
         (Debian/Ubuntu) and rebuild with `cargo build --release --features bigbird`"
    )
}
