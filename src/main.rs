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
        Command::Inspect { file } => {
            println!("{}", eusbsp::inspect::inspect(&file)?);
        }
    }
    Ok(())
}
