//! What every study file is checked for, whatever its kind: its name (the
//! results folder) and its number of runs.

use crate::{Error, Result};
use std::path::Path;

/// The most runs a study may ask for (of one α or path, in DA studies): a
/// bound that catches a typo before it fills a disk.
pub const MAX_RUNS: usize = 100_000;

/// A study's name names the folder `results/<name>/`: letters, digits,
/// '.', '_' or '-', not starting with '.'. `origin` names the file in errors.
pub fn check_name(name: &str, origin: &Path) -> Result<()> {
    let ok = !name.starts_with('.')
        && !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "._-".contains(c));
    if ok {
        return Ok(());
    }
    Err(Error::File {
        path: origin.to_path_buf(),
        message: format!(
            "name {name:?}: expected letters, digits, '.', '_' or '-' (it names the folder results/<name>/)"
        ),
    })
}

/// Refuses no runs, more than [`MAX_RUNS`], and runs whose seeds
/// `seed`, `seed` + 1, … would pass 2⁶⁴ − 1. `field` names the runs in the
/// error (a study file's key, or `runs` for `--runs`).
pub fn check_runs(field: &str, runs: usize, seed: u64) -> Result<()> {
    if runs == 0 || runs > MAX_RUNS {
        return Err(Error::invalid(
            field,
            format!("expected 1 to {MAX_RUNS} runs, got {runs}"),
        ));
    }
    if seed.checked_add(runs as u64 - 1).is_none() {
        return Err(Error::invalid(
            "seed",
            format!("seed {seed} + {runs} runs passes the largest seed (2^64 − 1)"),
        ));
    }
    Ok(())
}

/// The seeds of `runs` runs from `seed`: `seed`, `seed` + 1, … (checked by
/// [`check_runs`]; a range past 2⁶⁴ − 1 is cut there).
pub fn seeds(runs: usize, seed: u64) -> Vec<u64> {
    (0..runs as u64)
        .map_while(|r| seed.checked_add(r))
        .collect()
}
