//! The command line of the `eusbsp` binary: one argument struct per
//! subcommand (clap's derive); `main.rs` runs them.

use clap::{Parser, Subcommand};
use eusbsp::beliefs::infer::BeliefForm;
use eusbsp::math::simplex::lg::Accuracy;
use eusbsp::prep::classifier::ClassifierChoice;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "eusbsp",
    version,
    about = "Epistemic-uncertainty-aware semantic belief space planning"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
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
pub struct RecordingArgs {
    /// Write the recording here instead (`{seed}` is replaced by the run's seed).
    #[arg(long, value_name = "PATH", conflicts_with_all = ["no_rrd", "connect"])]
    pub rrd: Option<PathBuf>,
    /// Write no recording.
    #[arg(long, conflicts_with = "connect")]
    pub no_rrd: bool,
    /// Stream to a running Rerun viewer instead of a file (default
    /// 127.0.0.1:9876; start one with `rerun`).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "")]
    pub connect: Option<String>,
}

impl RecordingArgs {
    /// `None`: the command's default file.
    pub fn target(&self) -> Option<eusbsp::viz::record::RecordingTarget> {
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
pub enum Command {
    /// Simulate an experiment's world and write its measurement log.
    Simulate(SimulateArgs),
    /// Run a study: simulate its runs (or replay a prepared AVD scene) and
    /// infer with each of its methods; writes CSV, PNG plots, logs and
    /// recordings to results/<study>/.
    Run(RunArgs),
    /// Run one robot of a multi-robot study (Ch. 4) as its own process,
    /// exchanging stacks with the others over Zenoh on 127.0.0.1 (what
    /// `run --transport zenoh` starts, one per robot).
    Robot(RobotArgs),
    /// Infer object classes (and poses) from a measurement log.
    Infer(InferArgs),
    /// Write a training set (CSV, the format `eusbsp train` reads) drawn
    /// from an analytic classifier uncertainty model: a cloud per viewpoint
    /// and class, summarised by E(lγ) and Σ(lγ).
    SimulateTrainingSet(SimulateTrainingSetArgs),
    /// Train a classifier uncertainty model (h_c and Σ_c networks for every
    /// class, loss (6.110)-(6.113)) and write models/NAME/: runs the binary
    /// `eusbsp-train` beside this one with the arguments (`eusbsp train
    /// --help` lists them; build it with `cargo build --release -p eusbsp-train`).
    #[command(disable_help_flag = true)]
    Train {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Evaluate a model on a training set: held-out NLL, σ-ellipse
    /// coverage, Lemma 6.3.1 gap; plots h_c and Σ_c over ψ.
    EvaluateModel(EvaluateModelArgs),
    /// Prepare a dataset for the later stages.
    #[command(subcommand)]
    Prep(PrepCommand),
    /// Print a summary of a file eusbsp wrote (measurement or posterior
    /// log, `.rrd` recording), or why it is invalid.
    Inspect(InspectArgs),
    /// Rebuild a study's report.html from the files of its results folder.
    Report(ReportArgs),
}

#[derive(Subcommand)]
pub enum PrepCommand {
    /// BigBIRD objects (one folder each): the viewpoint (ψ, θ) of every
    /// image from calibration.h5 and poses/NP5_<a>_pose.h5.
    Bigbird(PrepBigbirdArgs),
    /// An Active Vision Dataset scene (annotations.json, image_structs.mat)
    /// into a prepared scene file: floor-plane poses, the action graph,
    /// detections with viewpoints, object positions.
    Avd(PrepAvdArgs),
}

#[derive(clap::Args)]
pub struct SimulateArgs {
    /// Experiment TOML (default: the embedded sim-inference-five-objects study).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output file (default: results/<study>/run-<seed>.measurements.jsonl).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct RunArgs {
    /// Study TOML: a `[world]` to simulate or a `[scene]` to replay (e.g.
    /// experiments/avd-home005.toml); default: the embedded
    /// sim-planning-multi-object study.
    pub study: Option<PathBuf>,
    /// Number of runs (default: the study's).
    #[arg(long, value_parser = at_least_one)]
    pub runs: Option<usize>,
    /// Seed of the first run (default: the study's); run r uses seed + r.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output folder (default: results/<study>/).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Recording of each run (default: <out>/run-<seed>.rrd).
    #[command(flatten)]
    pub recording: RecordingArgs,
    /// How the robots of a multi-robot study talk: all in this process, or
    /// one `eusbsp robot` process per robot over Zenoh on 127.0.0.1.
    #[arg(long, value_enum, default_value_t = Transport::InProcess)]
    pub transport: Transport,
    /// The figures' files: png, svg, or png,svg (both, the default).
    #[arg(long, default_value = "png,svg")]
    pub figures: eusbsp::viz::style::FigureFormats,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    InProcess,
    Zenoh,
}

#[derive(clap::Args)]
pub struct RobotArgs {
    /// The multi-robot study file (`[multirobot]`).
    #[arg(long)]
    pub config: PathBuf,
    /// This robot's id (1, 2, …).
    #[arg(long)]
    pub id: u32,
    /// The run's seed (default: the study's first).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Where this robot's rows go (CSV, the columns of steps.csv).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the recording's frames of this robot here (JSON).
    #[arg(long)]
    pub frames: Option<PathBuf>,
    /// Robot i listens on tcp/127.0.0.1:(port_base + i) (default: the study's).
    #[arg(long)]
    pub port_base: Option<u16>,
    /// Seconds to wait for another robot before treating it as out of range
    /// (default: the study's).
    #[arg(long)]
    pub timeout_s: Option<f64>,
    /// Fail (exit 1, no rows written) as soon as a robot in range is not
    /// heard: the rows could differ from the in-process run. `eusbsp run
    /// --transport zenoh` starts its robots with it.
    #[arg(long)]
    pub strict: bool,
    /// Exit when this process (the run's parent) is gone.
    #[arg(long, hide = true)]
    pub parent: Option<u32>,
}

#[derive(clap::Args)]
pub struct InferArgs {
    /// Inference method.
    #[arg(long, value_enum, default_value_t = Method::Jlp)]
    pub method: Method,
    /// Number of hybrid beliefs of MH (at most the cloud size).
    #[arg(long, default_value_t = 10)]
    pub beliefs: usize,
    /// The measurement log (`*.measurements.jsonl`).
    #[arg(long)]
    pub log: PathBuf,
    /// Output posterior log (default: beside the log, `*.posterior.jsonl`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print a per-object table at the end.
    #[arg(long)]
    pub summary: bool,
    /// Keep every l-λ node and robot pose (smoothing, 6.50) or only the
    /// latest, marginalising the rest after each step (latest, 6.51).
    #[arg(long, value_enum, default_value_t = BeliefForm::Smoothing)]
    pub form: BeliefForm,
    /// Also draw the per-object MSDE and H(λ) curves into this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Absolute tolerance of JLP's reported E(λ) and H(λ) (a study's
    /// `report_accuracy.tolerance`).
    #[arg(long, default_value_t = Accuracy::REPORTING.tolerance)]
    pub report_tolerance: f64,
    /// The most integrand evaluations one reported value may spend.
    #[arg(long, default_value_t = Accuracy::REPORTING.max_evaluations)]
    pub report_evaluations: usize,
    /// Recording (default: beside the log, `*.<method>.rrd`).
    #[command(flatten)]
    pub recording: RecordingArgs,
}

#[derive(clap::Args)]
pub struct SimulateTrainingSetArgs {
    /// Analytic model: sim-equal-cov, sim-unequal-cov or sim-mclass.
    #[arg(long)]
    pub model: String,
    /// Number of classes (sim-mclass only).
    #[arg(long)]
    pub m: Option<usize>,
    /// Number of viewpoints.
    #[arg(long, default_value_t = 1000)]
    pub viewpoints: usize,
    /// Viewpoints evenly spaced in ψ at θ = 0 (default: uniform random ψ).
    #[arg(long)]
    pub grid: bool,
    /// Random viewpoints: θ uniform in [0, THETA_MAX] radians.
    #[arg(long, default_value_t = 0.0, conflicts_with = "grid")]
    pub theta_max: f64,
    /// Members per cloud |W|.
    #[arg(long, default_value_t = 10)]
    pub cloud_size: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output CSV.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(clap::Args)]
pub struct EvaluateModelArgs {
    /// The model folder.
    pub model: PathBuf,
    /// Training set CSV (the training file: its held-out viewpoints).
    #[arg(long)]
    pub data: PathBuf,
    /// Compare with the analytic model the data came from (e.g. sim-unequal-cov).
    #[arg(long)]
    pub reference: Option<String>,
    /// PNG of h_c and Σ_c over ψ (default: <model>/model-over-psi.png).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args)]
pub struct InspectArgs {
    /// The file (e.g. run-1.measurements.jsonl, run-1.rrd).
    pub file: PathBuf,
    /// For a recording: print the summary as JSON, for scripts.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args)]
pub struct ReportArgs {
    /// The study's results folder (e.g. results/sim-planning-multi-object).
    pub dir: PathBuf,
}

#[derive(clap::Args)]
pub struct PrepBigbirdArgs {
    /// The folder holding the object folders.
    pub objects: PathBuf,
    /// Candidate classes and the object → class map.
    #[arg(long, default_value = "data-prep/bigbird-classes.toml")]
    pub classes: PathBuf,
    /// A classifier spec (TOML, e.g. data-prep/classifier-vgg16.toml):
    /// classify each image's mask crop and write the training set (the
    /// CSV of `eusbsp train`); `none`: the viewpoints only
    /// (`object,class,image,psi,theta`).
    #[arg(long, value_name = "SPEC|none")]
    pub classifier: ClassifierChoice,
    /// Height of the object centre above the table frame's origin, metres.
    #[arg(long, default_value_t = 0.0)]
    pub object_height: f64,
    /// Output CSV.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(clap::Args)]
pub struct PrepAvdArgs {
    /// The scene folder (e.g. Home_005_1/).
    pub scene: PathBuf,
    /// Candidate classes and ground truth (e.g. data-prep/avd-home005.toml).
    #[arg(long)]
    pub config: PathBuf,
    /// Precomputed classifier summaries per detection (the format of
    /// classification_data_vgg.json); their ranges place the objects.
    #[arg(long, value_name = "FILE", conflicts_with = "classifier")]
    pub classifications: Option<PathBuf>,
    /// A classifier spec (TOML, e.g. data-prep/classifier-vgg16.toml):
    /// classify every box's crop of jpg_rgb/ (a cloud `gamma` per
    /// detection); `none`: geometry only, no class evidence.
    #[arg(long, value_name = "SPEC|none")]
    pub classifier: Option<ClassifierChoice>,
    /// Place objects by triangulating the summaries' bearings (default
    /// with --classifications), along their ranges, or from the depth
    /// images (high_res_depth/ and cameras.txt; default without).
    #[arg(long, value_enum)]
    pub positions: Option<eusbsp::prep::avd::PositionSource>,
    /// cameras.txt for --positions depth (default: in the scene folder).
    #[arg(long)]
    pub cameras: Option<PathBuf>,
    /// Inlier radius floor of the position fusion, metres.
    #[arg(long, default_value_t = 0.25)]
    pub fusion_floor: f64,
    /// Output (e.g. Home_005_1.scene.json).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write a training set (CSV of `eusbsp train`) from the
    /// scene's detections with a ground-truth class.
    #[arg(long, value_name = "CSV")]
    pub training_set: Option<PathBuf>,
    /// Cloud size |W| the summaries of --classifications were computed
    /// with (the file does not say; a classifier run knows its own).
    #[arg(long)]
    pub cloud_size: Option<usize>,
    /// Training set: θ = 0 in every row (a model over ψ alone, as planar
    /// inference evaluates it).
    #[arg(long, requires = "training_set")]
    pub planar_viewpoints: bool,
    /// Training set: leave out the capture points p with p mod N = 0
    /// (held out from the model that replays the scene).
    #[arg(long, value_name = "N", requires = "training_set")]
    pub hold_out_every: Option<u32>,
    /// Training set: rows for a class the scene never shows, borrowed
    /// from a present class with the two exchanged (an assumption), as
    /// "ABSENT=PRESENT"; repeatable.
    #[arg(long, value_name = "ABSENT=PRESENT", requires = "training_set")]
    pub stand_in: Vec<eusbsp::prep::avd::StandIn>,
}

/// `--runs`: a count of at least one.
fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("at least one run is needed".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}

impl From<PrepAvdArgs> for eusbsp::prep::avd::PrepAvdRequest {
    fn from(args: PrepAvdArgs) -> Self {
        eusbsp::prep::avd::PrepAvdRequest {
            scene: args.scene,
            config: args.config,
            classifications: args.classifications,
            classifier: args.classifier,
            positions: args.positions,
            cameras: args.cameras,
            fusion_floor: args.fusion_floor,
            out: args.out,
            training_set: args.training_set,
            training: eusbsp::prep::avd::SceneTrainingOptions {
                cloud_size: args.cloud_size,
                planar: args.planar_viewpoints,
                hold_out_every: args.hold_out_every,
                stand_ins: args.stand_in,
            },
        }
    }
}

#[cfg(feature = "bigbird")]
impl From<PrepBigbirdArgs> for eusbsp::prep::bigbird::PrepBigbirdRequest {
    fn from(args: PrepBigbirdArgs) -> Self {
        eusbsp::prep::bigbird::PrepBigbirdRequest {
            objects: args.objects,
            classes: args.classes,
            classifier: args.classifier,
            object_height: args.object_height,
            out: args.out,
        }
    }
}

impl From<EvaluateModelArgs> for eusbsp::experiment::evaluate_model::EvaluateModelRequest {
    fn from(args: EvaluateModelArgs) -> Self {
        eusbsp::experiment::evaluate_model::EvaluateModelRequest {
            model: args.model,
            data: args.data,
            reference: args.reference,
            plot: args.plot,
        }
    }
}

impl From<RobotArgs> for eusbsp::experiment::multirobot::RobotRequest {
    fn from(args: RobotArgs) -> Self {
        eusbsp::experiment::multirobot::RobotRequest {
            config: args.config,
            id: args.id,
            seed: args.seed,
            out: args.out,
            frames: args.frames,
            port_base: args.port_base,
            timeout_s: args.timeout_s,
            strict: args.strict,
            parent: args.parent,
        }
    }
}

impl SimulateTrainingSetArgs {
    /// Where the simulated viewpoints lie.
    pub fn layout(&self) -> eusbsp::models::training_set::ViewpointLayout {
        use eusbsp::models::training_set::ViewpointLayout;
        if self.grid {
            ViewpointLayout::Grid {
                count: self.viewpoints,
            }
        } else {
            ViewpointLayout::Random {
                count: self.viewpoints,
                theta_max: self.theta_max,
            }
        }
    }
}

impl RunArgs {
    /// What the flags change of the study file's own settings.
    pub fn overrides(&self) -> eusbsp::experiment::StudyOverrides {
        use eusbsp::experiment::TransportKind;
        eusbsp::experiment::StudyOverrides {
            runs: self.runs,
            seed: self.seed,
            out: self.out.clone(),
            progress: true,
            recording: self.recording.target(),
            figures: self.figures,
            transport: match self.transport {
                Transport::InProcess => TransportKind::InProcess,
                Transport::Zenoh => TransportKind::Zenoh,
            },
        }
    }
}

impl From<InferArgs> for eusbsp::experiment::infer::InferRequest {
    fn from(args: InferArgs) -> Self {
        use eusbsp::beliefs::infer::HybridMethod;
        use eusbsp::experiment::closed_loop::config::{InferenceSpec, MethodSpec};
        let inference = match args.method {
            Method::Jlp => InferenceSpec::Jlp { form: args.form },
            Method::Weu => InferenceSpec::Hybrid(HybridMethod::Weu),
            Method::WeuSingle => InferenceSpec::Hybrid(HybridMethod::WeuSingle { member: 0 }),
            Method::Mh => InferenceSpec::Hybrid(HybridMethod::Mh {
                beliefs: args.beliefs,
            }),
        };
        eusbsp::experiment::infer::InferRequest {
            method: MethodSpec::inference_only(inference),
            log: args.log,
            out: args.out,
            plot: args.plot,
            recording: args.recording.target(),
            summary: args.summary,
            report: Accuracy {
                tolerance: args.report_tolerance,
                max_evaluations: args.report_evaluations,
            },
        }
    }
}
