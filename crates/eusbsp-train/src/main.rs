//! `eusbsp-train` (also run as `eusbsp train`): trains a classifier
//! uncertainty model on a training set and writes its model folder.

use anyhow::Context;
use clap::Parser;
use std::path::PathBuf;

/// Prints a line to stdout, returning the error (a closed pipe) instead of
/// panicking.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($arg)*)?
    }};
}

/// Train a classifier uncertainty model (h_c and Σ_c networks for every
/// class, loss (6.110)-(6.113)) and write models/NAME/.
#[derive(Parser)]
#[command(name = "eusbsp train", version)]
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
    /// Model folder to write (a model folder there is replaced whole; anything
    /// else there is refused).
    #[arg(long)]
    out: PathBuf,
}

fn main() {
    if let Err(e) = run(TrainArgs::parse()) {
        eusbsp::error::exit_with(e.as_ref());
    }
}

/// Trains and writes the model folder.
fn run(args: TrainArgs) -> anyhow::Result<()> {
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
    let (model, kept) = eusbsp_train::train_to_folder(&data, &training, &out, &bar)
        .with_context(|| format!("training on {}", data.display()))?;
    for file in &kept {
        eprintln!(
            "note: kept {} (not written by train; it may describe the model before)",
            file.display()
        );
    }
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
