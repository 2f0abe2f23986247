//! The `eusbsp` command line: a thin driver over the library.

use anyhow::Context;
use clap::{Parser, Subcommand};
use eusbsp::world::{simulate, ExperimentConfig};
use std::path::PathBuf;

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
    /// Run a study: simulate its runs and infer with each of its methods;
    /// writes CSV, PNG plots and logs to results/<study>/.
    Run {
        /// Study TOML (default: the embedded sim-planning-multi-object study).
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
    },
    /// Print a summary of a file eusbsp wrote, or why it is invalid.
    Inspect {
        /// The file (e.g. run.measurements.jsonl).
        file: PathBuf,
    },
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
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
            println!("wrote {}\n{}", out.display(), log.summary());
        }
        Command::Run {
            study,
            runs,
            seed,
            out,
        } => {
            let experiment = match &study {
                Some(path) => ExperimentConfig::load(path)?,
                None => ExperimentConfig::embedded_study()?,
            };
            let overrides = eusbsp::study::StudyOverrides {
                runs,
                seed,
                out,
                progress: true,
            };
            let report = eusbsp::study::run_study(&experiment, &overrides)
                .with_context(|| format!("running the study {}", experiment.name))?;
            println!(
                "{}: wrote {} files to {}",
                experiment.name,
                report.files.len(),
                report.out.display()
            );
            for w in &report.warnings {
                eprintln!("warning: {w}");
            }
            print!("{}", eusbsp::study::final_table(&report));
        }
        Command::Infer {
            method,
            beliefs,
            log,
            out,
            summary,
            form,
            plot,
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
            let out = out.unwrap_or_else(|| {
                let name = log
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let stem = name.strip_suffix(".measurements.jsonl").unwrap_or(&name);
                log.with_file_name(format!("{stem}.posterior.jsonl"))
            });
            eusbsp::posterior_log::write(&out, &posterior)?;
            println!("wrote {} ({} steps)", out.display(), posterior.len());
            if let Some(png) = plot {
                let panels = eusbsp::plot::classification_curves(&posterior)?;
                eusbsp::plot::write_png(&png, &panels)?;
                println!("wrote {}", png.display());
            }
            if summary {
                print!(
                    "{}",
                    eusbsp::infer::summary_table(&measurements, &posterior)
                );
            }
        }
        Command::Inspect { file } => {
            println!("{}", eusbsp::inspect::inspect(&file)?);
        }
    }
    Ok(())
}
