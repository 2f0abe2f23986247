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
    /// Infer object classes (and poses) from a measurement log.
    Infer {
        /// Inference method (only `jlp` in this version).
        #[arg(long, default_value = "jlp")]
        method: String,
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
        Command::Infer {
            method,
            log,
            out,
            summary,
            form,
            plot,
        } => {
            if method != "jlp" {
                anyhow::bail!("unknown method {method:?}: this version infers with \"jlp\"");
            }
            let measurements = eusbsp::measurement_log::MeasurementLog::read(&log)?;
            let options = eusbsp::infer::JlpOptions {
                form: match form {
                    Form::Smoothing => eusbsp::infer::BeliefForm::Smoothing,
                    Form::Latest => eusbsp::infer::BeliefForm::Latest,
                },
                ..Default::default()
            };
            let posterior = eusbsp::infer::infer_jlp(&measurements, &options)
                .with_context(|| format!("JLP inference on {}", log.display()))?;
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
