//! Running a study: every run's log, every method on it, then the files.

use crate::beliefs::infer::HybridMethod;
use crate::experiment::closed_loop::{closed_loop, observe_log};
use crate::experiment::config::{InferenceSpec, MethodSpec, StudyOverrides, StudySource};
use crate::experiment::paths::RunPaths;
use crate::experiment::plots::{
    final_probabilities, observed_objects, summary_plots, trajectories_plot, Observed,
};
use crate::experiment::results::{
    paired_finals, plot_or_warn, summarise, write_rows, MethodRow, ObjectRow, StudyReport,
};
use crate::io::measurement_log::MeasurementLog;
use crate::io::posterior_log::PosteriorStep;
use crate::math::geometry::Pose2;
use crate::viz::plot::Series;
use crate::viz::record::{Recorder, RecordingTarget, StepObserver};
use crate::viz::style::Palette;
use crate::{Error, Result};
use std::collections::{BTreeMap, HashSet};
use std::path::PathBuf;

/// What the runs of a study gather for its files.
#[derive(Default)]
struct Gathered {
    files: Vec<PathBuf>,
    warnings: Vec<String>,
    /// First run: each planning method's true path.
    paths: Vec<Series>,
    /// First run: each method's last posterior step.
    finals: Vec<(String, PosteriorStep)>,
    /// First run: the true classes, and the classes' names.
    first_truth: BTreeMap<u32, usize>,
    classes: Vec<String>,
    /// First run: the objects each method observed, for the final plot.
    observed: Observed,
    /// Per method (in the study's order): its rows of `<method>.csv`.
    rows: Vec<Vec<MethodRow>>,
    object_rows: Vec<ObjectRow>,
}

/// Runs the study: every run's log, every method on it, then the files.
pub fn run_study(source: &dyn StudySource, overrides: &StudyOverrides) -> Result<StudyReport> {
    let study = source.study();
    let name = source.name();
    let (runs, seed, layout) = study_outputs(name, study.runs, study.seed, overrides)?;
    check_methods(source, &study.methods, source.world(seed)?.cloud_size())?;
    let _lock = layout.lock()?;
    let bar = progress_bar(
        overrides.progress,
        runs.saturating_mul(study.methods.len()),
        "runs×methods",
    )?;
    let mut gathered = Gathered {
        rows: vec![Vec::new(); study.methods.len()],
        ..Gathered::default()
    };
    for r in 0..runs as u64 {
        run_once(
            source,
            overrides,
            &layout,
            r,
            seed.wrapping_add(r),
            &bar,
            &mut gathered,
        )?;
    }
    bar.finish_and_clear();
    let Gathered {
        mut files,
        mut warnings,
        paths,
        finals,
        first_truth,
        classes,
        observed,
        rows,
        object_rows,
    } = gathered;
    let palette = Palette::new(&method_names(source));
    let figures = overrides.figures;
    if !paths.is_empty() {
        let plot = trajectories_plot(source, seed, paths, &finals, &observed, &palette)?;
        plot_or_warn(
            &layout.trajectories_plot(seed),
            &[plot],
            figures,
            &mut files,
            &mut warnings,
        );
    }
    let mut summary = Vec::new();
    for (method, method_rows) in study.methods.iter().zip(&rows) {
        let method = method.name();
        let path = layout.method_csv(&method);
        write_rows(&path, method_rows)?;
        files.push(path);
        summary.extend(summarise(&method, method_rows)?);
    }
    write_rows(&layout.summary_csv(), &summary)?;
    files.push(layout.summary_csv());
    let named: Vec<(String, &[MethodRow])> = study
        .methods
        .iter()
        .zip(&rows)
        .map(|(m, r)| (m.name(), r.as_slice()))
        .collect();
    write_rows(&layout.paired_csv(), &paired_finals(&named, seed))?;
    files.push(layout.paired_csv());
    write_rows(&layout.objects_csv(), &object_rows)?;
    files.push(layout.objects_csv());
    let panels = summary_plots(name, &summary, runs, &palette);
    plot_or_warn(
        &layout.summary_plot(),
        &panels,
        figures,
        &mut files,
        &mut warnings,
    );
    if !first_truth.is_empty() {
        let panel = final_probabilities(name, &finals, &first_truth, &classes, &observed, &palette);
        plot_or_warn(
            &layout.final_probabilities_plot(seed),
            &[panel],
            figures,
            &mut files,
            &mut warnings,
        );
    }
    Ok(StudyReport {
        out: layout.out,
        summary,
        warnings,
        files,
    })
}

/// The study's methods, checked before any run: at least one, names unique,
/// and inference-only methods only where the source has a fixed path.
fn check_methods(
    source: &dyn StudySource,
    methods: &[MethodSpec],
    cloud_size: usize,
) -> Result<()> {
    if methods.is_empty() {
        return Err(Error::invalid("study.methods", "name at least one method"));
    }
    let mut names = HashSet::new();
    for (i, m) in methods.iter().enumerate() {
        // MH feeds member w of every cloud to belief w.
        if let InferenceSpec::Hybrid(HybridMethod::Mh { beliefs }) = m.inference() {
            if beliefs > cloud_size {
                return Err(Error::invalid(
                    format!("study.methods[{i}].beliefs"),
                    format!(
                        "{} has beliefs = {beliefs}: it needs 1 ≤ beliefs ≤ world.cloud_size \
                         ({cloud_size}, the members of a cloud); lower beliefs or raise cloud_size",
                        m.name()
                    ),
                ));
            }
        }
        if !names.insert(m.name()) {
            return Err(Error::invalid(
                format!("study.methods[{i}]"),
                format!(
                    "{} is listed twice (its results would overwrite each other)",
                    m.name()
                ),
            ));
        }
    }
    // A source without a shared path (a replayed scene) cannot run them.
    if !source.has_shared_log() {
        if let Some((i, m)) = methods.iter().enumerate().find(|(_, m)| !m.plans()) {
            return Err(Error::invalid(
                format!("study.methods[{i}]"),
                format!(
                    "{} infers along a fixed path, and this study has none (a replayed \
                     scene): use planning methods (jlp-bsp, weu-bsp, mh-bsp)",
                    m.name()
                ),
            ));
        }
    }
    Ok(())
}

/// Refuses no runs, and runs whose seeds S + r would wrap around.
/// A study's runs and first seed (the file's, or the overrides') and its
/// output folder, checked: the seeds fit, the outputs can be written.
pub(super) fn study_outputs(
    name: &str,
    runs: usize,
    seed: u64,
    overrides: &StudyOverrides,
) -> Result<(usize, u64, RunPaths)> {
    let runs = overrides.runs.unwrap_or(runs);
    let seed = overrides.seed.unwrap_or(seed);
    check_seed_range(seed, runs)?;
    let layout = match &overrides.out {
        Some(out) => RunPaths::new(out.clone()),
        None => RunPaths::of_study(name),
    };
    layout.check_writable(overrides.recording.as_ref(), seed)?;
    Ok((runs, seed, layout))
}

pub(super) fn check_seed_range(seed: u64, runs: usize) -> Result<()> {
    if runs == 0 {
        return Err(Error::invalid("runs", "at least one run is needed"));
    }
    if u64::try_from(runs - 1)
        .ok()
        .and_then(|last| seed.checked_add(last))
        .is_none()
    {
        return Err(Error::invalid(
            "seed",
            format!("seed {seed} + {runs} runs passes the largest seed (2^64 − 1)"),
        ));
    }
    Ok(())
}

/// A bar over `total` `unit`s (hidden unless `shown`).
pub(super) fn progress_bar(
    shown: bool,
    total: usize,
    unit: &str,
) -> Result<indicatif::ProgressBar> {
    let bar = if shown {
        indicatif::ProgressBar::new(total as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{bar:40}} {{pos}}/{{len}} {unit}  {{msg}}  [{{elapsed}}<{{eta}}]"
        ))
        .map_err(|e| Error::invalid("progress bar", e.to_string()))?,
    );
    Ok(bar)
}

/// Run `r` (seed `run_seed`): the shared log, every method, the recording.
fn run_once(
    source: &dyn StudySource,
    overrides: &StudyOverrides,
    layout: &RunPaths,
    r: u64,
    run_seed: u64,
    bar: &indicatif::ProgressBar,
    gathered: &mut Gathered,
) -> Result<()> {
    let study = source.study();
    let header = source.world(run_seed)?.header().clone();
    let log = source.shared_log(run_seed)?;
    if let Some(log) = &log {
        let path = layout.shared_log(run_seed);
        log.write(&path)?;
        gathered.files.push(path);
    }
    let truth = header.true_classes();
    let method_names = method_names(source);
    let target = match &overrides.recording {
        Some(t) => t.clone(),
        None => RecordingTarget::File(layout.recording_template()),
    };
    let mut recorder = Recorder::open(&target, source.name(), run_seed, &header, &method_names)?;
    if let Some(rec) = &recorder {
        rec.floor_plan(&source.floor_plan())?;
    }
    for (i, method) in study.methods.iter().enumerate() {
        let name = method.name();
        bar.set_message(format!("seed {run_seed}: {name}"));
        let context = |e: Error| e.context(format!("run seed {run_seed}, method {name}"));
        let (posterior, rewards) = if method.plans() {
            let observer: &mut dyn StepObserver = match recorder.as_mut() {
                Some(rec) => rec,
                None => &mut (),
            };
            let mut world = source.world(run_seed)?;
            let run =
                closed_loop(study, world.as_mut(), method, run_seed, observer).map_err(context)?;
            let path = layout.method_log(run_seed, &name);
            run.log.write(&path)?;
            gathered.files.push(path);
            if r == 0 {
                gathered
                    .paths
                    .push(Series::line(name.clone(), true_path(&run.log)));
                gathered
                    .observed
                    .insert(name.clone(), observed_objects(&run.log));
            }
            (run.posterior, Some(run.rewards))
        } else {
            let log = log
                .as_ref()
                .ok_or_else(|| Error::invalid(format!("study.methods[{i}]"), "no shared log"))?;
            let posterior = method.infer(log, &study.hybrid).map_err(context)?;
            if let Some(rec) = recorder.as_mut() {
                observe_log(rec, &name, log, &posterior)?;
            }
            if r == 0 {
                gathered
                    .observed
                    .insert(name.clone(), observed_objects(log));
            }
            (posterior, None)
        };
        if r == 0 {
            if let Some(last) = posterior.last() {
                gathered.finals.push((name.clone(), last.clone()));
            }
            gathered.first_truth.clone_from(&truth);
            gathered.classes.clone_from(&header.classes);
        }
        let path = layout.posterior(run_seed, &name);
        crate::io::posterior_log::write(&path, &posterior)?;
        gathered.files.push(path);
        if r == 0
            && posterior
                .iter()
                .all(|s| s.objects.iter().all(|o| o.msde.is_some()))
        {
            let panels = crate::viz::plot::classification_curves(&posterior)?;
            let Gathered {
                files, warnings, ..
            } = gathered;
            plot_or_warn(
                &layout.objects_plot(&name, run_seed),
                &panels,
                overrides.figures,
                files,
                warnings,
            );
        }
        gathered
            .object_rows
            .extend(object_rows(run_seed, &name, &posterior, &truth));
        gathered.rows[i].extend(posterior.iter().enumerate().map(|(t, s)| {
            let mut row = MethodRow::of(run_seed, &name, s);
            row.reward = rewards.as_ref().and_then(|r| r.get(t).copied());
            row
        }));
        bar.inc(1);
    }
    if let Some(path) = recorder.map(Recorder::finish).transpose()?.flatten() {
        gathered.files.push(path);
    }
    Ok(())
}

/// The study's method names, in its order (their colours' order).
fn method_names(source: &dyn StudySource) -> Vec<String> {
    source.study().methods.iter().map(|m| m.name()).collect()
}

/// A closed loop's true path, from its start.
fn true_path(log: &MeasurementLog) -> Vec<(f64, f64)> {
    let start = Pose2::from(log.header.prior.robot.mean);
    let mut path = vec![(start.x, start.y)];
    path.extend(
        log.steps
            .iter()
            .filter_map(|s| s.gt_robot.map(|p| (p[0], p[1]))),
    );
    path
}

/// The rows of `objects.csv` of one method's run.
fn object_rows(
    run_seed: u64,
    method: &str,
    posterior: &[PosteriorStep],
    truth: &BTreeMap<u32, usize>,
) -> Vec<ObjectRow> {
    let mut rows = Vec::new();
    for s in posterior {
        for o in &s.objects {
            let class = truth.get(&o.id).copied();
            rows.push(ObjectRow {
                run: run_seed,
                step: s.step,
                method: method.to_string(),
                object: o.id,
                true_class: class,
                expected_lambda_true: class.map(|c| o.expected_lambda[c]),
                msde: o.msde,
                entropy: o.entropy,
                entropy_error: o.entropy_error,
                entropy_dirichlet: o.entropy_dirichlet,
                jlp_gap: s.jlp_gap,
            });
        }
    }
    rows
}
