//! `eusbsp infer`: one inference-only method over a measurement log, with
//! its posterior log, recording, figure and summary. Every output is
//! checked before the log is read.

use crate::beliefs::infer::summary_table;
use crate::experiment::closed_loop::{observe_log, MethodSpec};
use crate::experiment::paths::LogPaths;
use crate::fs::{check_output_path, check_outputs_spare_inputs};
use crate::io::measurement_log::MeasurementLog;
use crate::math::simplex::lg::Accuracy;
use crate::viz::record::{Recorder, RecordingTarget};
use crate::Result;
use std::path::PathBuf;

/// What `eusbsp infer` is asked.
#[derive(Debug, Clone)]
pub struct InferRequest {
    pub method: MethodSpec,
    pub log: PathBuf,
    /// The posterior log; default beside the log ([`LogPaths::posterior`]).
    pub out: Option<PathBuf>,
    /// A PNG of the classification curves.
    pub plot: Option<PathBuf>,
    /// The recording; `None`: the default file beside the log.
    pub recording: Option<RecordingTarget>,
    /// Make the summary table.
    pub summary: bool,
    /// Accuracy of JLP's reported E(λ) and H(λ).
    pub report: Accuracy,
}

/// What `eusbsp infer` wrote and found.
#[derive(Debug, Clone)]
pub struct Inferred {
    pub posterior: PathBuf,
    pub steps: usize,
    pub recording: Option<PathBuf>,
    pub plot: Option<PathBuf>,
    pub warnings: Vec<String>,
    pub summary: Option<String>,
}

/// Runs the request: reads the log (and the model it names), checks every
/// output against every file read, infers, writes.
pub fn infer_log(request: &InferRequest) -> Result<Inferred> {
    let InferRequest {
        method,
        log,
        out,
        plot,
        recording,
        summary,
        report,
    } = request;
    report.validate_as("--report-tolerance", "--report-evaluations")?;
    let paths = LogPaths::of(log);
    let out = out.clone().unwrap_or_else(|| paths.posterior());
    let target = recording
        .clone()
        .unwrap_or_else(|| RecordingTarget::File(paths.recording(&method.name())));
    let rrd = target.file_for(paths.seed());
    let mut outputs = vec![("--out", out.as_path())];
    outputs.extend(plot.as_deref().map(|p| ("--plot", p)));
    outputs.extend(rrd.as_deref().map(|p| ("--rrd", p)));
    for &(flag, path) in &outputs {
        check_output_path(flag, path, false)?;
    }
    if plot.is_some() {
        crate::viz::plot::check_font()?;
    }
    // The model the log names is loaded too, so that its manifest and
    // weights are among the files read (and protected).
    let (measurements, reads) = crate::fs::reads_during(|| -> Result<MeasurementLog> {
        let measurements = MeasurementLog::read(log)?;
        measurements.header.classifier_model.build()?;
        Ok(measurements)
    });
    let measurements = measurements?;
    check_outputs_spare_inputs(&reads, &outputs)?;
    let posterior = method
        .infer(&measurements, &Default::default(), *report)
        .map_err(|e| e.context(format!("{} inference on {}", method.name(), log.display())))?;
    crate::io::posterior_log::write(&out, &posterior)?;
    let mut warnings = Vec::new();
    let unconverged: Vec<String> = posterior
        .iter()
        .filter(|s| s.solver_unconverged == Some(true))
        .map(|s| s.step.to_string())
        .collect();
    if !unconverged.is_empty() {
        warnings.push(format!(
            "the least-squares solve stopped before its minimum at step(s) {} \
             (solver_unconverged in the posterior log)",
            unconverged.join(", ")
        ));
    }
    let methods = [method.name()];
    let mut recorded = None;
    if let Some(mut recorder) = Recorder::open(
        &target,
        &paths.study(),
        paths.seed(),
        &measurements.header,
        &methods,
    )? {
        observe_log(&mut recorder, &methods[0], &measurements, &posterior)?;
        recorded = recorder.finish()?;
    }
    if let Some(png) = plot {
        let panels = crate::viz::plot::classification_curves(&posterior)?;
        crate::viz::plot::write_png(png, &panels)?;
    }
    Ok(Inferred {
        posterior: out,
        steps: posterior.len(),
        recording: recorded,
        plot: plot.clone(),
        warnings,
        summary: summary.then(|| summary_table(&measurements, &posterior)),
    })
}
