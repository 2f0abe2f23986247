//! Running a sequential study: every run's sequences, every method on every
//! object, the subsampling comparison, then the files.

use super::config::{MethodEntry, SequentialExperiment};
use super::model::object_model;
use super::plots::{expected_plot, simplex_plot, subsampling_plot};
use super::results::{
    kept_from, summarise_methods, ClassRow, MethodSummaryRow, OutcomeRow, StepRow, SubsamplingRow,
};
use super::trace::{trace, TraceStep};
use crate::beliefs::sequential::SequentialMethod;
use crate::experiment::config::StudyOverrides;
use crate::experiment::paths::RunPaths;
use crate::experiment::results::{mean_std, median, plot_or_warn, write_rows};
use crate::experiment::run::{progress_bar, study_outputs};
use crate::math::simplex::msde;
use crate::models::{ClassFit, DirichletClassifierModel};
use crate::viz::record::{RecordingTarget, SequenceRecorder};
use crate::worlds::sequences::{stream_seed, ObjectSequence, SequenceSet};
use crate::{Error, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// What a sequential study wrote.
#[derive(Debug, Clone)]
pub struct SequentialReport {
    pub out: PathBuf,
    /// `methods.csv`: each method over every run and object.
    pub methods: Vec<MethodSummaryRow>,
    pub files: Vec<PathBuf>,
    pub warnings: Vec<String>,
}

/// The printed summary: per method, how often the true class ranks first
/// after the first image and at the end, the median image from which it
/// stays first, the final MSDE and σ of the true class.
pub fn sequential_table(report: &SequentialReport) -> String {
    let mut out = format!(
        "{:<14} {:>9} {:>11} {:>10} {:>10} {:>17} {:>12} {:>12} {:>10}\n",
        "method",
        "sequences",
        "first@1",
        "first@end",
        "kept from",
        "final MSDE",
        "σ_true@1",
        "σ_true@end",
        "ms/step"
    );
    for m in &report.methods {
        out += &format!(
            "{:<14} {:>9} {:>10.0}% {:>9.0}% {:>10} {:>8.4} ± {:<6.4} {:>12.4} {:>12.4} {:>10.3}\n",
            m.method,
            m.sequences,
            100.0 * m.true_first_at_step1,
            100.0 * m.true_first_at_end,
            if m.kept_first_from_median.is_finite() {
                format!("{}", m.kept_first_from_median)
            } else {
                "never".into()
            },
            m.final_msde_mean,
            m.final_msde_std,
            m.sigma_true_step1_mean,
            m.sigma_true_final_mean,
            1e3 * m.step_seconds_median,
        );
    }
    out
}

fn argmax(v: &[f64]) -> usize {
    v.iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |(i, _)| i)
}

/// Refuses, before anything is written, a method that cannot run the
/// sequences (AP whose cloud would pass its limit).
fn check_sizes(methods: &[MethodEntry], set: &SequenceSet) -> Result<()> {
    for (i, entry) in methods.iter().enumerate() {
        for object in &set.objects {
            let n = entry
                .images()
                .unwrap_or(usize::MAX)
                .min(object.images.len());
            let sizes: Vec<usize> = object.images[..n].iter().map(|im| im.cloud.len()).collect();
            entry
                .method()
                .cloud_sizes(&sizes)
                .map_err(|e| e.context(format!("study.methods[{i}] on object {}", object.id)))?;
        }
    }
    Ok(())
}

/// Everything a study gathers over its runs.
#[derive(Default)]
struct Gathered {
    steps: Vec<StepRow>,
    classes: Vec<ClassRow>,
    outcomes: Vec<OutcomeRow>,
    models: Vec<ModelRow>,
    /// (N_ss, or `None` for AP; step) → what the comparison measured.
    subsampling: BTreeMap<(Option<usize>, usize), SubsamplingCell>,
    /// First run: per object, per method, its trace.
    first: Vec<(ObjectSequence, Vec<Vec<TraceStep>>)>,
}

/// Step times, and MSEs of E(λ) against AP's, over runs and objects.
#[derive(Default)]
struct SubsamplingCell {
    seconds: Vec<f64>,
    mse: Vec<f64>,
}

/// One row of `models.csv`: the θ an object was classified with.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
struct ModelRow {
    run: u64,
    object: u32,
    class: String,
    /// θ_i, space-separated.
    theta: String,
    /// Training vectors of the class (empty for a given model).
    samples: Option<usize>,
    converged: Option<bool>,
    /// No other object of the class: Dir(1, …, 1).
    uniform: Option<bool>,
}

/// Runs the study and writes its files (docs/design.md#sequential-classification).
pub fn run_sequential_study(
    experiment: &SequentialExperiment,
    overrides: &StudyOverrides,
) -> Result<SequentialReport> {
    let study = &experiment.study;
    let (runs, seed, layout) = study_outputs(&experiment.name, study.runs, study.seed, overrides)?;
    let first_set = experiment.source.generate(seed)?;
    check_sizes(&study.methods, &first_set)?;
    let _lock = layout.lock()?;
    let names: Vec<String> = study.methods.iter().map(MethodEntry::name).collect();
    let bar = progress_bar(
        overrides.progress,
        runs.saturating_mul(first_set.objects.len()),
        "runs×objects",
    )?;
    let mut gathered = Gathered::default();
    for r in 0..runs as u64 {
        let run_seed = seed + r;
        let set = if r == 0 {
            first_set.clone()
        } else {
            experiment.source.generate(run_seed)?
        };
        for (o, object) in set.objects.iter().enumerate() {
            bar.set_message(format!("run {}, object {}", r + 1, object.id));
            let (model, fits) = object_model(&experiment.model, &set, o)?;
            gathered
                .models
                .extend(model_rows(run_seed, object.id, &set.classes, &model, &fits));
            run_object(
                experiment,
                &set.classes,
                object,
                &model,
                run_seed,
                r == 0,
                &mut gathered,
            )?;
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let target = match &overrides.recording {
        Some(t) => t.clone(),
        None => RecordingTarget::File(layout.recording_template()),
    };
    write_outputs(
        experiment,
        &layout,
        seed,
        &names,
        &target,
        overrides.figures,
        gathered,
    )
}

fn model_rows(
    run: u64,
    object: u32,
    classes: &[String],
    model: &DirichletClassifierModel,
    fits: &[ClassFit],
) -> Vec<ModelRow> {
    model
        .theta()
        .iter()
        .enumerate()
        .map(|(i, theta)| ModelRow {
            run,
            object,
            class: classes[i].clone(),
            theta: theta
                .iter()
                .map(|t| t.to_string())
                .collect::<Vec<_>>()
                .join(" "),
            samples: fits.get(i).map(|f| f.samples),
            converged: fits.get(i).map(|f| f.converged),
            uniform: fits.get(i).map(|f| f.uniform),
        })
        .collect()
}

/// Every method, and the subsampling comparison, on one object of one run.
fn run_object(
    experiment: &SequentialExperiment,
    classes: &[String],
    object: &ObjectSequence,
    model: &DirichletClassifierModel,
    run_seed: u64,
    first_run: bool,
    gathered: &mut Gathered,
) -> Result<()> {
    let study = &experiment.study;
    let mut traces = Vec::with_capacity(study.methods.len());
    for (k, entry) in study.methods.iter().enumerate() {
        let stream = stream_seed(run_seed, &[u64::from(object.id), k as u64]);
        traces.push(trace(
            entry.method(),
            entry.images(),
            model,
            object,
            stream,
            first_run,
        )?);
    }
    let ap = study
        .methods
        .iter()
        .position(|m| matches!(m, MethodEntry::SeqAp { .. }));
    for (entry, steps) in study.methods.iter().zip(&traces) {
        let name = entry.name();
        let truth = object.true_class;
        let mut first = Vec::with_capacity(steps.len());
        for (t, s) in steps.iter().enumerate() {
            let ranked = argmax(&s.summary.expected);
            first.push(ranked == truth);
            gathered.steps.push(StepRow {
                run: run_seed,
                object: object.id,
                true_class: classes[truth].clone(),
                method: name.clone(),
                step: t + 1,
                image: object.image_names[t].clone(),
                cloud_points: s.points,
                expected_true: s.summary.expected[truth],
                sigma_true: s.summary.sigma[truth],
                ranked_first: classes[ranked].clone(),
                msde: msde(truth, &s.summary.expected)?,
                dirichlet_entropy: s.dirichlet.map(|d| d.0),
                dirichlet_converged: s.dirichlet.map(|d| d.1),
                step_seconds: s.seconds,
            });
            for (i, class) in classes.iter().enumerate() {
                gathered.classes.push(ClassRow {
                    run: run_seed,
                    object: object.id,
                    method: name.clone(),
                    step: t + 1,
                    class: class.clone(),
                    expected: s.summary.expected[i],
                    sigma: s.summary.sigma[i],
                });
            }
        }
        let (Some(first_step), Some(last)) = (steps.first(), steps.last()) else {
            continue;
        };
        let diff_to_ap = ap.map(|a| {
            let diffs: Vec<f64> = traces[a]
                .iter()
                .zip(steps)
                .map(|(x, y)| {
                    x.summary
                        .expected
                        .iter()
                        .zip(&y.summary.expected)
                        .map(|(p, q)| (p - q).abs())
                        .fold(0.0, f64::max)
                })
                .collect();
            mean_std(&diffs).0
        });
        gathered.outcomes.push(OutcomeRow {
            run: run_seed,
            object: object.id,
            true_class: classes[truth].clone(),
            method: name,
            images: steps.len(),
            kept_first_from: kept_from(&first),
            true_first_at_step1: first[0],
            true_first_at_end: first[first.len() - 1],
            final_msde: msde(truth, &last.summary.expected)?,
            sigma_true_step1: first_step.summary.sigma[truth],
            sigma_true_final: last.summary.sigma[truth],
            mean_max_diff_to_ap: diff_to_ap,
        });
    }
    if let (Some(sub), Some(a)) = (&study.subsampling, ap) {
        let ap_entry = study.methods[a];
        for (t, s) in traces[a].iter().enumerate() {
            let cell = gathered.subsampling.entry((None, t + 1)).or_default();
            cell.seconds.push(s.seconds);
        }
        for (k, &samples) in sub.samples.iter().enumerate() {
            let stream = stream_seed(run_seed, &[u64::from(object.id), 1 << 32 | k as u64]);
            let ss = trace(
                SequentialMethod::SubSampled { samples },
                ap_entry.images(),
                model,
                object,
                stream,
                false,
            )?;
            for (t, (s, x)) in ss.iter().zip(&traces[a]).enumerate() {
                let m = s.summary.expected.len() as f64;
                let mse = s
                    .summary
                    .expected
                    .iter()
                    .zip(&x.summary.expected)
                    .map(|(p, q)| (p - q).powi(2))
                    .sum::<f64>()
                    / m;
                let cell = gathered
                    .subsampling
                    .entry((Some(samples), t + 1))
                    .or_default();
                cell.seconds.push(s.seconds);
                cell.mse.push(mse);
            }
        }
    }
    if first_run {
        gathered.first.push((object.clone(), traces));
    }
    Ok(())
}

/// The CSV files, the plots and the recording.
fn write_outputs(
    experiment: &SequentialExperiment,
    layout: &RunPaths,
    seed: u64,
    names: &[String],
    target: &RecordingTarget,
    figures: crate::viz::style::FigureFormats,
    gathered: Gathered,
) -> Result<SequentialReport> {
    let Gathered {
        steps,
        classes,
        outcomes,
        models,
        subsampling,
        first,
    } = gathered;
    let out = &layout.out;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let mut files = Vec::new();
    let mut warnings = Vec::new();
    let methods = summarise_methods(names, &outcomes, &steps);
    let mut csv = |file: &str, write: &dyn Fn(&std::path::Path) -> Result<()>| -> Result<()> {
        let path = out.join(file);
        write(&path)?;
        files.push(path);
        Ok(())
    };
    csv("steps.csv", &|p| write_rows(p, &steps))?;
    csv("classes.csv", &|p| write_rows(p, &classes))?;
    csv("outcomes.csv", &|p| write_rows(p, &outcomes))?;
    csv("methods.csv", &|p| write_rows(p, &methods))?;
    csv("models.csv", &|p| write_rows(p, &models))?;
    let sub_rows: Vec<SubsamplingRow> = subsampling
        .into_iter()
        .map(|((samples, step), SubsamplingCell { mut seconds, mse })| {
            let (mse_mean, mse_std) = mean_std(&mse);
            SubsamplingRow {
                method: samples.map_or("seq-ap".into(), |n| {
                    SequentialMethod::SubSampled { samples: n }.name()
                }),
                samples,
                step,
                sequences: seconds.len(),
                step_seconds_median: median(&mut seconds),
                mse_mean,
                mse_std,
            }
        })
        .collect();
    if experiment.study.subsampling.is_some() {
        csv("subsampling.csv", &|p| write_rows(p, &sub_rows))?;
    }
    let classes_names = experiment.source.classes().to_vec();
    csv("clouds.csv", &|p| {
        write_clouds(p, seed, names, &classes_names, &first)
    })?;
    let palette = crate::viz::style::Palette::new(names);
    for (object, traces) in &first {
        let path = out.join(format!("expected-object-{}-run-{seed}.png", object.id));
        let panels = expected_plot(&experiment.name, &classes_names, object, names, traces);
        plot_or_warn(&path, &panels, figures, &mut files, &mut warnings);
        for (name, (entry, steps)) in names
            .iter()
            .zip(experiment.study.methods.iter().zip(traces))
        {
            if !entry.method().uses_cloud() {
                continue;
            }
            if let Some(panels) = simplex_plot(&classes_names, object, name, steps, &palette) {
                let path = out.join(format!(
                    "simplex-{name}-object-{}-run-{seed}.png",
                    object.id
                ));
                plot_or_warn(&path, &panels, figures, &mut files, &mut warnings);
            }
        }
    }
    if !sub_rows.is_empty() {
        let path = out.join("subsampling.png");
        plot_or_warn(
            &path,
            &subsampling_plot(&experiment.name, &sub_rows, &palette),
            figures,
            &mut files,
            &mut warnings,
        );
    }
    if let Some(mut recorder) =
        SequenceRecorder::open(target, &experiment.name, seed, &classes_names, names)?
    {
        for (object, traces) in &first {
            for (name, steps) in names.iter().zip(traces) {
                for (t, s) in steps.iter().enumerate() {
                    recorder.log_step(
                        object.id,
                        name,
                        t + 1,
                        &s.shown,
                        &s.summary.expected,
                        &s.summary.sigma,
                    )?;
                }
            }
        }
        files.extend(recorder.finish()?);
    }
    Ok(SequentialReport {
        out: out.clone(),
        methods,
        files,
        warnings,
    })
}

/// `clouds.csv`: the first run's clouds, up to `SHOWN_POINTS` (200) per step,
/// one column per class.
fn write_clouds(
    path: &std::path::Path,
    seed: u64,
    names: &[String],
    classes: &[String],
    first: &[(ObjectSequence, Vec<Vec<TraceStep>>)],
) -> Result<()> {
    let failed = |e: csv::Error| Error::io(path, std::io::Error::other(e));
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header = vec![
        "run".to_string(),
        "object".into(),
        "method".into(),
        "step".into(),
        "point".into(),
    ];
    header.extend(classes.iter().map(|c| format!("lambda {c}")));
    w.write_record(&header).map_err(failed)?;
    for (object, traces) in first {
        for (name, steps) in names.iter().zip(traces) {
            for (t, s) in steps.iter().enumerate() {
                for (k, p) in s.shown.iter().enumerate() {
                    let mut record = vec![
                        seed.to_string(),
                        object.id.to_string(),
                        name.clone(),
                        (t + 1).to_string(),
                        k.to_string(),
                    ];
                    record.extend(p.iter().map(|v| v.to_string()));
                    w.write_record(&record).map_err(failed)?;
                }
            }
        }
    }
    let bytes = w.into_inner().map_err(|e| failed(e.into_error().into()))?;
    crate::fs::write_atomic(path, |f| std::io::Write::write_all(f, &bytes))
}
