//! The closed-loop study (Ch. 6) as a [`StudyKind`]: per run, the shared
//! log, every method on it (planning methods in their own closed loop), the
//! recording; then the per-method CSVs, the summary, the paired
//! comparisons and the figures.

use crate::beliefs::infer::HybridMethod;
use crate::experiment::closed_loop::config::{InferenceSpec, MethodSpec, StudySource};
use crate::experiment::closed_loop::episode::{closed_loop, observe_log};
use crate::experiment::closed_loop::plots::{
    final_probabilities, observed_objects, summary_plots, trajectories_plot, Observed,
};
use crate::experiment::closed_loop::results::{
    paired_finals, summarise, MethodRow, ObjectRow, SummaryRow,
};
use crate::experiment::study::stats::median;
use crate::experiment::study::{Progress, StudyContext, StudyKind, StudyOverrides, Written};
use crate::io::measurement_log::MeasurementLog;
use crate::io::posterior_log::PosteriorStep;
use crate::math::geometry::Pose2;
use crate::viz::plot::Series;
use crate::viz::record::{Recorder, StepObserver};
use crate::viz::style::Palette;
use crate::{Error, Result};
use std::collections::{BTreeMap, HashSet};

/// A closed-loop study: a simulated world or a replayed scene (any
/// [`StudySource`], borrowed ones too).
pub struct ClosedLoopStudy<S>(pub S);

/// What a closed-loop study tells its caller: `summary.csv`'s rows.
#[derive(Debug, Clone)]
pub struct ClosedLoopReport {
    pub summary: Vec<SummaryRow>,
}

/// What one run gives for the study's files.
#[derive(Default)]
pub struct ClosedLoopRun {
    written: Written,
    /// First run: each planning method's true path.
    paths: Vec<Series>,
    /// First run: each method's last posterior step.
    finals: Vec<(String, PosteriorStep)>,
    /// First run: the true classes.
    truth: BTreeMap<u32, usize>,
    /// First run: the classes' names.
    classes: Vec<String>,
    /// First run: the objects each method observed, for the final plot.
    observed: Observed,
    /// Per method (in the study's order): its rows of `<method>.csv`.
    rows: Vec<Vec<MethodRow>>,
    object_rows: Vec<ObjectRow>,
}

impl<S: StudySource> StudyKind for ClosedLoopStudy<S> {
    type Unit = u64;
    type Run = ClosedLoopRun;
    type Report = ClosedLoopReport;
    const KIND: &'static str = "closed-loop classification (Ch. 6)";
    const RECORDS_EVERY_RUN: bool = true;

    fn name(&self) -> &str {
        self.0.name()
    }

    fn runs_and_seed(&self) -> (usize, u64) {
        (self.0.study().runs, self.0.study().seed)
    }

    fn units(&self, seeds: &[u64]) -> Vec<u64> {
        seeds.to_vec()
    }

    fn prepare(&self, first: &u64) -> Result<Progress> {
        let methods = &self.0.study().methods;
        check_methods(&self.0, methods, self.0.world(*first)?.cloud_size())?;
        Ok(Progress {
            per_unit: methods.len(),
            label: "runs×methods",
        })
    }

    fn parallel(&self, _: &StudyOverrides) -> bool {
        // Runs record and print in seed order, and the planners use the cores.
        false
    }

    fn run_unit(&self, seed: &u64, context: &StudyContext) -> Result<ClosedLoopRun> {
        run_once(&self.0, context, *seed)
    }

    fn finish(
        &self,
        runs: Vec<(u64, ClosedLoopRun)>,
        context: &StudyContext,
        written: &mut Written,
    ) -> Result<ClosedLoopReport> {
        let source = &self.0;
        let study = source.study();
        let (name, seed, layout, figures) = (
            source.name(),
            context.seed,
            context.layout,
            context.figures(),
        );
        let run_count = runs.len();
        let mut rows = vec![Vec::new(); study.methods.len()];
        let mut object_rows = Vec::new();
        let mut first = None;
        for (s, mut run) in runs {
            written.append(std::mem::take(&mut run.written));
            for (all, mine) in rows.iter_mut().zip(std::mem::take(&mut run.rows)) {
                all.extend(mine);
            }
            object_rows.append(&mut run.object_rows);
            if s == seed {
                first = Some(run);
            }
        }
        let first = first.unwrap_or_default();
        let palette = Palette::new(&method_names(source));
        if !first.paths.is_empty() {
            let plot = trajectories_plot(
                source,
                seed,
                first.paths,
                &first.finals,
                &first.observed,
                &palette,
            )?;
            written.figure(&layout.trajectories_plot(seed), &[plot], figures);
        }
        let mut summary = Vec::new();
        for (method, method_rows) in study.methods.iter().zip(&rows) {
            let method = method.name();
            written.csv(layout.method_csv(&method), method_rows)?;
            summary.extend(summarise(&method, method_rows)?);
        }
        written.csv(layout.summary_csv(), &summary)?;
        let named: Vec<(String, &[MethodRow])> = study
            .methods
            .iter()
            .zip(&rows)
            .map(|(m, r)| (m.name(), r.as_slice()))
            .collect();
        written.csv(layout.paired_csv(), &paired_finals(&named, seed))?;
        written.csv(layout.objects_csv(), &object_rows)?;
        let panels = summary_plots(name, &summary, run_count, &palette);
        written.figure(&layout.summary_plot(), &panels, figures);
        if !first.truth.is_empty() {
            let panel = final_probabilities(
                name,
                &first.finals,
                &first.truth,
                &first.classes,
                &first.observed,
                &palette,
            );
            written.figure(&layout.final_probabilities_plot(seed), &[panel], figures);
        }
        Ok(ClosedLoopReport { summary })
    }

    fn table(&self, report: &ClosedLoopReport) -> String {
        final_table(&report.summary)
    }
}

/// The final step of every method: MSDE mean ± σ over runs, ΣH(λ), and the
/// median step time over all steps.
pub fn final_table(summary: &[SummaryRow]) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<14} {:>6} {:>20} {:>14} {:>14}",
        "method", "runs", "final MSDE (±σ)", "final ΣH(λ)", "step (ms)"
    );
    let mut methods: Vec<&str> = Vec::new();
    for r in summary {
        if !methods.contains(&r.method.as_str()) {
            methods.push(&r.method);
        }
    }
    for m in methods {
        let rows: Vec<&SummaryRow> = summary.iter().filter(|r| r.method == m).collect();
        let Some(last) = rows.last() else { continue };
        let time = median(
            &mut rows
                .iter()
                .map(|r| r.step_seconds_median)
                .collect::<Vec<_>>(),
        );
        let _ = writeln!(
            s,
            "{:<14} {:>6} {:>11.4} ± {:<6.4} {:>14.3} {:>14.3}",
            m,
            last.runs,
            last.msde_mean,
            last.msde_std,
            last.entropy_sum_mean,
            time * 1e3
        );
    }
    s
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

/// One run (seed `run_seed`): the shared log, every method, the recording.
fn run_once(
    source: &dyn StudySource,
    context: &StudyContext,
    run_seed: u64,
) -> Result<ClosedLoopRun> {
    let study = source.study();
    let layout = context.layout;
    let first_run = run_seed == context.seed;
    let mut run = ClosedLoopRun {
        rows: vec![Vec::new(); study.methods.len()],
        ..ClosedLoopRun::default()
    };
    let header = source.world(run_seed)?.header().clone();
    let log = source.shared_log(run_seed)?;
    if let Some(log) = &log {
        let path = layout.shared_log(run_seed);
        log.write(&path)?;
        run.written.file(path);
    }
    let truth = header.true_classes();
    let method_names = method_names(source);
    let mut recorder = Recorder::open(
        &context.recording(),
        source.name(),
        run_seed,
        &header,
        &method_names,
    )?;
    if let Some(rec) = &recorder {
        rec.floor_plan(&source.floor_plan())?;
    }
    for (i, method) in study.methods.iter().enumerate() {
        let name = method.name();
        context.show(format!("seed {run_seed}: {name}"));
        let in_run = |e: Error| e.context(format!("run seed {run_seed}, method {name}"));
        let (posterior, rewards) = if method.plans() {
            let observer: &mut dyn StepObserver = match recorder.as_mut() {
                Some(rec) => rec,
                None => &mut (),
            };
            let mut world = source.world(run_seed)?;
            let episode =
                closed_loop(study, world.as_mut(), method, run_seed, observer).map_err(in_run)?;
            let path = layout.method_log(run_seed, &name);
            episode.log.write(&path)?;
            run.written.file(path);
            if first_run {
                run.paths
                    .push(Series::line(name.clone(), true_path(&episode.log)));
                run.observed
                    .insert(name.clone(), observed_objects(&episode.log));
            }
            (
                episode.posterior,
                Some((episode.rewards, episode.decisions)),
            )
        } else {
            let log = log
                .as_ref()
                .ok_or_else(|| Error::invalid(format!("study.methods[{i}]"), "no shared log"))?;
            let posterior = method
                .infer(log, &study.hybrid, study.report_accuracy)
                .map_err(in_run)?;
            if let Some(rec) = recorder.as_mut() {
                observe_log(rec, &name, log, &posterior)?;
            }
            if first_run {
                run.observed.insert(name.clone(), observed_objects(log));
            }
            (posterior, None)
        };
        if first_run {
            if let Some(last) = posterior.last() {
                run.finals.push((name.clone(), last.clone()));
            }
            run.truth.clone_from(&truth);
            run.classes.clone_from(&header.classes);
        }
        let path = layout.posterior(run_seed, &name);
        crate::io::posterior_log::write(&path, &posterior)?;
        run.written.file(path);
        if first_run
            && posterior
                .iter()
                .all(|s| s.objects.iter().all(|o| o.msde.is_some()))
        {
            let panels = crate::viz::plot::classification_curves(&posterior)?;
            run.written.figure(
                &layout.objects_plot(&name, run_seed),
                &panels,
                context.figures(),
            );
        }
        run.object_rows
            .extend(object_rows(run_seed, &name, &posterior, &truth));
        run.rows[i].extend(posterior.iter().enumerate().map(|(t, s)| {
            let mut row = MethodRow::of(run_seed, &name, s);
            if let Some((rewards, decisions)) = &rewards {
                row.reward = rewards.get(t).copied();
                row.decision = decisions.get(t).map(|d| d.name());
            }
            row
        }));
        context.tick();
    }
    if let Some(path) = recorder.map(Recorder::finish).transpose()?.flatten() {
        run.written.file(path);
    }
    Ok(run)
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
