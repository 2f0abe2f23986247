//! Running a sequential study: every run's sequences, every method on every
//! object, the subsampling comparison, then the files.

use super::config::{SequentialExperiment, SequentialMethodEntry};
use super::model::object_model;
use super::plots::{expected_plot, simplex_plot, subsampling_plot};
use super::results::{
    kept_from, paired_outcomes, summarise_methods, ClassRow, MethodSummaryRow, OutcomeRow, StepRow,
    SubsamplingRow,
};
use super::trace::{trace, TraceStep};
use crate::beliefs::sequential::SequentialMethod;
use crate::experiment::study::stats::{mean_std, median};
use crate::experiment::study::{Progress, StudyContext, StudyKind, StudyOverrides, Written};
use crate::math::simplex::msde;
use crate::models::{ClassFit, DirichletClassifierModel};
use crate::viz::record::SequenceRecorder;
use crate::worlds::sequences::{stream_seed, ObjectSequence, SequenceSet};
use crate::{Error, Result};
use serde::Serialize;
use std::collections::BTreeMap;

/// What a sequential study tells its caller.
#[derive(Debug, Clone)]
pub struct SequentialReport {
    /// `summary.csv`: each method over every run and object.
    pub methods: Vec<MethodSummaryRow>,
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
fn check_sizes(methods: &[SequentialMethodEntry], set: &SequenceSet) -> Result<()> {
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

/// Everything a study gathers over its runs (one run's, or all of them).
#[derive(Default)]
pub struct Gathered {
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

/// The sequential study (docs/design.md#sequential-classification): per
/// run, every method on every object's sequence, and the subsampling
/// comparison; then the files.
impl StudyKind for SequentialExperiment {
    type Unit = u64;
    type Run = Gathered;
    type Report = SequentialReport;
    const KIND: &'static str = "sequential classification (Ch. 5)";

    fn name(&self) -> &str {
        &self.name
    }

    fn runs_and_seed(&self) -> (usize, u64) {
        (self.study.runs, self.study.seed)
    }

    fn units(&self, seeds: &[u64]) -> Vec<u64> {
        seeds.to_vec()
    }

    fn prepare(&self, first: &u64) -> Result<Progress> {
        let set = self.source.generate(*first)?;
        check_sizes(&self.study.methods, &set)?;
        Ok(Progress {
            per_unit: set.objects.len(),
            label: "runs×objects",
        })
    }

    fn parallel(&self, _: &StudyOverrides) -> bool {
        // The step times are part of the results: one run at a time.
        false
    }

    fn run_unit(&self, run_seed: &u64, context: &StudyContext) -> Result<Gathered> {
        let run_seed = *run_seed;
        let set = self.source.generate(run_seed)?;
        let mut gathered = Gathered::default();
        for (o, object) in set.objects.iter().enumerate() {
            context.show(format!(
                "run {}, object {}",
                run_seed - context.seed + 1,
                object.id
            ));
            let (model, fits) = object_model(&self.model, &set, o)?;
            gathered
                .models
                .extend(model_rows(run_seed, object.id, &set.classes, &model, &fits));
            run_object(
                self,
                &set.classes,
                object,
                &model,
                run_seed,
                run_seed == context.seed,
                &mut gathered,
            )?;
            context.tick();
        }
        Ok(gathered)
    }

    fn finish(
        &self,
        runs: Vec<(u64, Gathered)>,
        context: &StudyContext,
        written: &mut Written,
    ) -> Result<SequentialReport> {
        let mut all = Gathered::default();
        for (_, run) in runs {
            all.steps.extend(run.steps);
            all.classes.extend(run.classes);
            all.outcomes.extend(run.outcomes);
            all.models.extend(run.models);
            for (key, cell) in run.subsampling {
                let into = all.subsampling.entry(key).or_default();
                into.seconds.extend(cell.seconds);
                into.mse.extend(cell.mse);
            }
            all.first.extend(run.first);
        }
        write_outputs(self, context, all, written)
    }

    fn table(&self, report: &SequentialReport) -> String {
        sequential_table(report)
    }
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
        .position(|m| matches!(m, SequentialMethodEntry::SeqAp { .. }));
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
    context: &StudyContext,
    gathered: Gathered,
    written: &mut Written,
) -> Result<SequentialReport> {
    let Gathered {
        steps,
        classes,
        outcomes,
        models,
        subsampling,
        first,
    } = gathered;
    let (out, seed, figures) = (&context.layout.out, context.seed, context.figures());
    let names: &[String] = &experiment
        .study
        .methods
        .iter()
        .map(SequentialMethodEntry::name)
        .collect::<Vec<_>>();
    let methods = summarise_methods(names, &outcomes, &steps);
    let layout = context.layout;
    written.csv(layout.steps_csv(), &steps)?;
    written.csv(out.join("classes.csv"), &classes)?;
    written.csv(out.join("outcomes.csv"), &outcomes)?;
    written.csv(layout.summary_csv(), &methods)?;
    written.csv(
        layout.paired_csv(),
        &paired_outcomes(names, &outcomes, seed),
    )?;
    written.csv(out.join("models.csv"), &models)?;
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
        written.csv(out.join("subsampling.csv"), &sub_rows)?;
    }
    let classes_names = experiment.source.classes().to_vec();
    let clouds = out.join("clouds.csv");
    write_clouds(&clouds, seed, names, &classes_names, &first)?;
    written.file(clouds);
    let palette = crate::viz::style::Palette::new(names);
    for (object, traces) in &first {
        let path = out.join(format!("expected-object-{}-run-{seed}.png", object.id));
        let panels = expected_plot(&experiment.name, &classes_names, object, names, traces);
        written.figure(&path, &panels, figures);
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
                written.figure(&path, &panels, figures);
            }
        }
    }
    if !sub_rows.is_empty() {
        let path = out.join("subsampling.png");
        written.figure(
            &path,
            &subsampling_plot(&experiment.name, &sub_rows, &palette),
            figures,
        );
    }
    if let Some(mut recorder) = SequenceRecorder::open(
        &context.recording(),
        &experiment.name,
        seed,
        &classes_names,
        names,
    )? {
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
        if let Some(path) = recorder.finish()? {
            written.file(path);
        }
    }
    Ok(SequentialReport { methods })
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
