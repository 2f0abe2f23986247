//! The one skeleton every study runs through: seeds, output folder and its
//! lock, progress, the units (in parallel where the kind allows), the
//! kind's summary. Written once, for every [`StudyKind`].

use crate::experiment::paths::RunPaths;
use crate::experiment::study::file::{check_runs, seeds};
use crate::experiment::study::kind::{StudyContext, StudyKind};
use crate::experiment::study::overrides::StudyOverrides;
use crate::experiment::study::written::Written;
use crate::{Error, Result};
use std::path::PathBuf;

/// A finished study: where it wrote, what it wrote, its printed table and
/// the kind's report.
#[derive(Debug, Clone)]
pub struct Finished<R> {
    pub out: PathBuf,
    pub seeds: Vec<u64>,
    pub written: Written,
    pub table: String,
    pub report: R,
}

/// Runs the study `kind` with `overrides` and writes its files
/// (docs/design.md#studies), its outputs checked against the files its
/// first unit reads; [`run_with_inputs`] adds those read when it was loaded.
pub fn run<K: StudyKind>(kind: &K, overrides: &StudyOverrides) -> Result<Finished<K::Report>> {
    run_with_inputs(kind, overrides, &[])
}

/// Runs the study `kind` with `overrides` and writes its files
/// (docs/design.md#studies). Nothing is written before the seeds, the
/// first unit and the outputs are checked: the outputs against `inputs`
/// (the files read when the study was loaded) and every file the first
/// unit's preparation reads (docs/design.md#outputs).
pub fn run_with_inputs<K: StudyKind>(
    kind: &K,
    overrides: &StudyOverrides,
    inputs: &[PathBuf],
) -> Result<Finished<K::Report>> {
    use rayon::prelude::*;
    let (runs, seed) = kind.runs_and_seed();
    let (runs, seed) = (
        overrides.runs.unwrap_or(runs),
        overrides.seed.unwrap_or(seed),
    );
    check_runs("runs", runs, seed)?;
    let layout = match &overrides.out {
        Some(out) => RunPaths::new(out.clone()),
        None => RunPaths::of_study(kind.name()),
    };
    layout.check_writable(overrides.recording.as_ref(), seed)?;
    let seeds = seeds(runs, seed);
    let units = kind.units(&seeds);
    let first = units
        .first()
        .ok_or_else(|| Error::invalid("runs", "the study has no runs"))?;
    let (progress, prepared_reads) = crate::fs::reads_during(|| kind.prepare(first));
    let progress = progress?;
    let recorded = if K::RECORDS_EVERY_RUN {
        &seeds[..]
    } else {
        &seeds[..1]
    };
    let reads: Vec<PathBuf> = inputs.iter().cloned().chain(prepared_reads).collect();
    layout.check_outputs(overrides.recording.as_ref(), recorded, &reads)?;
    let _lock = layout.lock()?;
    let context = StudyContext {
        layout: &layout,
        seed,
        overrides,
        bar: crate::viz::progress::counted(
            overrides.progress,
            units.len().saturating_mul(progress.per_unit),
            progress.label,
        )?,
    };
    let runs: Vec<K::Run> = if kind.parallel(overrides) {
        units
            .par_iter()
            .map(|u| kind.run_unit(u, &context))
            .collect::<Result<_>>()?
    } else {
        units
            .iter()
            .map(|u| kind.run_unit(u, &context))
            .collect::<Result<_>>()?
    };
    context.bar.finish_and_clear();
    let mut written = Written::default();
    let report = kind.finish(
        units.into_iter().zip(runs).collect(),
        &context,
        &mut written,
    )?;
    let table = kind.table(&report);
    Ok(Finished {
        out: layout.out.clone(),
        seeds,
        written,
        table,
        report,
    })
}
