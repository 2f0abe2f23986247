//! Running a study: every run's log, every method on it, then the files.

use crate::beliefs::hybrid::HybridOptions;
use crate::experiment::closed_loop::{closed_loop, observe_log};
use crate::experiment::config::{StudyOverrides, StudySource};
use crate::experiment::paths::RunPaths;
use crate::experiment::plots::{final_probabilities, observed_objects, summary_plots};
use crate::experiment::results::{
    csv_number, mean_std, median, plot_or_warn, step_row, write_csv, StepRow, StudyReport,
    SummaryRow,
};
use crate::io::posterior_log::PosteriorStep;
use crate::math::geometry::Pose2;
use crate::viz::record::{Recorder, RecordingTarget, StepObserver};
use crate::{Error, Result};
use std::collections::BTreeMap;

/// Runs the study: every run's log, every method on it, then the files.
pub fn run_study(source: &dyn StudySource, overrides: &StudyOverrides) -> Result<StudyReport> {
    let study = source.study();
    let name = source.name();
    let runs = overrides.runs.unwrap_or(study.runs);
    let seed = overrides.seed.unwrap_or(study.seed);
    if runs == 0 {
        return Err(Error::invalid("runs", "at least one run is needed"));
    }
    if study.methods.is_empty() {
        return Err(Error::invalid("study.methods", "name at least one method"));
    }
    let mut names = std::collections::HashSet::new();
    for (i, m) in study.methods.iter().enumerate() {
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
    // Inference-only methods follow the shared path: a source without one
    // (a replayed scene) cannot run them; say so before any run.
    if !source.has_shared_log() {
        if let Some((i, m)) = study.methods.iter().enumerate().find(|(_, m)| !m.plans()) {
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
    let layout = match &overrides.out {
        Some(out) => RunPaths::new(out.clone()),
        None => RunPaths::of_study(name),
    };
    let out = layout.out.clone();
    let hybrid: HybridOptions = study.hybrid;
    let bar = if overrides.progress {
        indicatif::ProgressBar::new(runs.saturating_mul(study.methods.len()) as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} runs×methods  {msg}  [{elapsed}<{eta}]",
        )
        .map_err(|e| Error::invalid("progress bar", e.to_string()))?,
    );
    let mut files = Vec::new();
    let mut warnings = Vec::new();
    let mut paths = Vec::new();
    let mut finals: Vec<(String, PosteriorStep)> = Vec::new();
    let mut first_truth = BTreeMap::new();
    let mut rows: BTreeMap<usize, Vec<StepRow>> = BTreeMap::new();
    let mut object_rows = Vec::new();
    // Per method (first run): the objects it observed, for the final plot.
    let mut observed: BTreeMap<String, std::collections::BTreeSet<u32>> = BTreeMap::new();
    for r in 0..runs as u64 {
        let run_seed = seed.wrapping_add(r);
        let header = source.world(run_seed)?.header().clone();
        let log = source.shared_log(run_seed)?;
        if let Some(log) = &log {
            let path = layout.shared_log(run_seed);
            log.write(&path)?;
            files.push(path);
        }
        let truth = header.true_classes();
        let method_names: Vec<String> = study.methods.iter().map(|m| m.name()).collect();
        let target = match &overrides.recording {
            Some(t) => t.clone(),
            None => RecordingTarget::File(layout.recording_template()),
        };
        let mut recorder = Recorder::open(&target, name, run_seed, &header, &method_names)?;
        if let Some(r) = &recorder {
            r.floor_plan(&source.floor_plan())?;
        }
        for (i, method) in study.methods.iter().enumerate() {
            let name = method.name();
            bar.set_message(format!("seed {run_seed}: {name}"));
            let context = |e: Error| e.context(format!("run seed {run_seed}, method {name}"));
            let (posterior, rewards) = if method.plans() {
                let observer: &mut dyn StepObserver = match recorder.as_mut() {
                    Some(r) => r,
                    None => &mut (),
                };
                let mut world = source.world(run_seed)?;
                let run = closed_loop(study, world.as_mut(), method, run_seed, observer)
                    .map_err(context)?;
                let path = layout.method_log(run_seed, &name);
                run.log.write(&path)?;
                files.push(path);
                if r == 0 {
                    let start = Pose2::from(run.log.header.prior.robot.mean);
                    let mut path = vec![(start.x, start.y)];
                    path.extend(
                        run.log
                            .steps
                            .iter()
                            .filter_map(|s| s.gt_robot.map(|p| (p[0], p[1]))),
                    );
                    paths.push(crate::viz::plot::Series::line(name.clone(), path));
                    observed.insert(name.clone(), observed_objects(&run.log));
                }
                (run.posterior, Some(run.rewards))
            } else {
                let log = log.as_ref().ok_or_else(|| {
                    Error::invalid(format!("study.methods[{i}]"), "no shared log")
                })?;
                let posterior = method.infer(log, &hybrid).map_err(context)?;
                if let Some(r) = recorder.as_mut() {
                    observe_log(r, &name, log, &posterior)?;
                }
                if r == 0 {
                    observed.insert(name.clone(), observed_objects(log));
                }
                (posterior, None)
            };
            if r == 0 {
                if let Some(last) = posterior.last() {
                    finals.push((name.clone(), last.clone()));
                }
                first_truth.clone_from(&truth);
            }
            let path = layout.posterior(run_seed, &name);
            crate::io::posterior_log::write(&path, &posterior)?;
            files.push(path);
            if r == 0
                && posterior
                    .iter()
                    .all(|s| s.objects.iter().all(|o| o.msde.is_some()))
            {
                let path = layout.objects_plot(&name, run_seed);
                let panels = crate::viz::plot::classification_curves(&posterior)?;
                plot_or_warn(&path, &panels, &mut files, &mut warnings);
            }
            for s in &posterior {
                for o in &s.objects {
                    let class = truth.get(&o.id);
                    object_rows.push(format!(
                        "{run_seed},{},{name},{},{},{},{},{},{},{}",
                        s.step,
                        o.id,
                        class.map_or(String::new(), |c| c.to_string()),
                        class.map_or(String::new(), |&c| csv_number(o.expected_lambda[c])),
                        o.msde.map_or(String::new(), csv_number),
                        csv_number(o.entropy),
                        o.entropy_dirichlet.map_or(String::new(), csv_number),
                        s.jlp_gap.map_or(String::new(), csv_number),
                    ));
                }
            }
            rows.entry(i)
                .or_default()
                .extend(posterior.iter().enumerate().map(|(t, s)| {
                    let mut row = step_row(run_seed, s);
                    row.reward = rewards.as_ref().and_then(|r| r.get(t).copied());
                    row
                }));
            bar.inc(1);
        }
        if let Some(path) = recorder.map(Recorder::finish).transpose()?.flatten() {
            files.push(path);
        }
    }
    bar.finish_and_clear();
    if !paths.is_empty() {
        let world = source.world(seed)?;
        let poses: Vec<Pose2> = world
            .header()
            .ground_truth
            .iter()
            .flat_map(|g| g.objects.iter().map(|o| Pose2::from(o.pose)))
            .collect();
        let mut series = Vec::new();
        let floor_plan = source.floor_plan();
        if !floor_plan.is_empty() {
            series.push(crate::viz::plot::Series::markers(
                "capture points",
                floor_plan,
            ));
        }
        for trajectory in paths {
            let method = trajectory.label.clone();
            series.push(trajectory);
            // The method's final object estimates with 3σ ellipses, unlabelled
            // so that they take the colour of its trajectory.
            let Some((_, last)) = finals.iter().find(|(m, _)| *m == method) else {
                continue;
            };
            let estimates: Vec<&crate::io::posterior_log::PosePosterior> = last
                .objects
                .iter()
                .filter_map(|o| o.pose.as_ref())
                .collect();
            series.push(crate::viz::plot::Series::markers(
                "",
                estimates.iter().map(|p| (p.mean[0], p.mean[1])).collect(),
            ));
            for pose in estimates {
                if let Some(e) = crate::viz::shapes::covariance_ellipse(pose, 3.0, 48) {
                    series.push(crate::viz::plot::Series::outline(
                        e.iter()
                            .map(|p| (f64::from(p[0]), f64::from(p[1])))
                            .collect(),
                    ));
                }
            }
        }
        series.push(crate::viz::plot::Series::markers(
            "objects",
            poses.iter().map(|p| (p.x, p.y)).collect(),
        ));
        // Along each object's front, the direction ψ = 0 (where the
        // simulation models classify best): 2 m on maps of 10 m and more,
        // less in a room.
        let points: Vec<(f64, f64)> = poses.iter().map(|p| (p.x, p.y)).collect();
        let front = 2.0 * crate::viz::shapes::map_scale(&points);
        series.push(crate::viz::plot::Series::markers(
            format!("ψ = 0 (front, {front:.1} m)"),
            poses
                .iter()
                .map(|p| (p.x + front * p.yaw.cos(), p.y + front * p.yaw.sin()))
                .collect(),
        ));
        let plot = crate::viz::plot::LinePlot {
            title: format!(
                "{name}: true trajectories and final object estimates (3σ), run seed {seed}"
            ),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            series,
            y_range: None,
        };
        let path = layout.trajectories_plot(seed);
        plot_or_warn(&path, &[plot], &mut files, &mut warnings);
    }

    let mut summary = Vec::new();
    for (i, method) in study.methods.iter().enumerate() {
        let name = method.name();
        let method_rows = &rows[&i];
        let lines: Vec<String> = method_rows
            .iter()
            .map(|r| {
                format!(
                    "{},{},{name},{},{},{},{},{},{},{}",
                    r.run,
                    r.step,
                    r.reward.map_or(String::new(), csv_number),
                    csv_number(r.msde),
                    csv_number(r.entropy_sum),
                    r.step_seconds,
                    r.robot[0],
                    r.robot[1],
                    r.robot[2]
                )
            })
            .collect();
        let path = layout.method_csv(&name);
        write_csv(
            &path,
            "run,step,method,reward,msde,entropy_sum,step_seconds,robot_x,robot_y,robot_yaw",
            &lines,
        )?;
        files.push(path);
        let mut by_step: BTreeMap<usize, Vec<&StepRow>> = BTreeMap::new();
        for r in method_rows {
            by_step.entry(r.step).or_default().push(r);
        }
        for (step, rs) in by_step {
            let (msde_mean, msde_std) = mean_std(&rs.iter().map(|r| r.msde).collect::<Vec<_>>());
            let (entropy_sum_mean, entropy_sum_std) =
                mean_std(&rs.iter().map(|r| r.entropy_sum).collect::<Vec<_>>());
            let (reward_mean, reward_std) = mean_std(
                &rs.iter()
                    .map(|r| r.reward.unwrap_or(f64::NAN))
                    .collect::<Vec<_>>(),
            );
            summary.push(SummaryRow {
                method: name.clone(),
                step,
                runs: rs.len(),
                msde_mean,
                msde_std,
                entropy_sum_mean,
                entropy_sum_std,
                reward_mean,
                reward_std,
                step_seconds_median: median(
                    &mut rs.iter().map(|r| r.step_seconds).collect::<Vec<_>>(),
                ),
            });
        }
    }
    let path = layout.summary_csv();
    write_csv(
        &path,
        "method,step,runs,msde_mean,msde_std,entropy_sum_mean,entropy_sum_std,reward_mean,reward_std,step_seconds_median",
        &summary
            .iter()
            .map(|s| {
                format!(
                    "{},{},{},{},{},{},{},{},{},{}",
                    s.method,
                    s.step,
                    s.runs,
                    csv_number(s.msde_mean),
                    csv_number(s.msde_std),
                    csv_number(s.entropy_sum_mean),
                                        csv_number(s.entropy_sum_std),
                    csv_number(s.reward_mean),
                    csv_number(s.reward_std),
                    s.step_seconds_median
                )
            })
            .collect::<Vec<_>>(),
    )?;
    files.push(path);
    let path = layout.objects_csv();
    write_csv(
        &path,
        "run,step,method,object,true_class,expected_lambda_true,msde,entropy,entropy_dirichlet,jlp_gap",
        &object_rows,
    )?;
    files.push(path);
    let path = layout.summary_plot();
    let panels = summary_plots(name, &summary, runs);
    plot_or_warn(&path, &panels, &mut files, &mut warnings);
    if !first_truth.is_empty() {
        let path = layout.final_probabilities_plot(seed);
        let panel = final_probabilities(name, &finals, &first_truth, &observed);
        plot_or_warn(&path, &[panel], &mut files, &mut warnings);
    }
    Ok(StudyReport {
        out,
        summary,
        warnings,
        files,
    })
}
