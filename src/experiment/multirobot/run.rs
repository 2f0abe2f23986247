//! Running a multi-robot study: every run's robots, in one process (the
//! default) or as one process per robot over Zenoh, lock-stepped so both
//! give the same beliefs; then the rows, summaries, paired differences,
//! figures and the recording.

use super::config::MultiRobotExperiment;
use super::plots::{metrics_plot, per_robot_plot, tracks_plot};
use super::results::{paired, step_row, summarise, PairedRow, StepRow, SummaryRow};
use crate::beliefs::distributed::{Fusion, RealizationEstimate, RobotBeliefs};
use crate::experiment::config::StudyOverrides;
use crate::experiment::results::{plot_or_warn, write_rows};
use crate::experiment::run::{progress_bar, study_outputs};
use crate::graph::Key;
use crate::transport::{ZenohLink, ZenohOptions};
use crate::viz::record::{MultiRobotFrame, MultiRobotRecorder, RecordingTarget};
use crate::worlds::multirobot::MultiRobotScenario;
use crate::{Error, Result};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// How the robots of a run talk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TransportKind {
    /// All robots in this process, stacks handed over directly.
    #[default]
    InProcess,
    /// One `eusbsp robot` process per robot, over Zenoh on 127.0.0.1.
    Zenoh,
}

/// What one robot produced over a run.
#[derive(Debug, Clone, Default)]
pub struct RobotOutput {
    pub rows: Vec<StepRow>,
    /// Per step, per belief: what the recording draws (first run only).
    pub frames: Vec<MultiRobotFrame>,
    /// Robots this one stopped hearing from (Zenoh), with the step.
    pub silenced: Vec<(u32, usize)>,
    /// Messages refused (Zenoh).
    pub rejected: Vec<String>,
    /// Bytes of each message sent (Zenoh).
    pub message_bytes: Vec<usize>,
}

/// The beliefs of robot index `i` of a scenario.
fn robot_beliefs(
    experiment: &MultiRobotExperiment,
    scenario: &MultiRobotScenario,
    i: usize,
) -> Result<RobotBeliefs> {
    let track = &scenario.robots[i];
    RobotBeliefs::new(
        track.id,
        &experiment.study.methods,
        Arc::new(scenario.models.clone()),
        track.prior.clone(),
        experiment.study.belief,
    )
}

/// Robot index `i`'s step `k` (1-based): its beliefs step, and its rows
/// (and frames when `keep`) are appended to `out`.
#[allow(clippy::too_many_arguments)]
fn advance(
    experiment: &MultiRobotExperiment,
    scenario: &MultiRobotScenario,
    i: usize,
    robot: &mut RobotBeliefs,
    k: usize,
    run: u64,
    keep: bool,
    out: &mut RobotOutput,
) -> Result<()> {
    let step = &scenario.robots[i].steps[k - 1];
    let reports = robot
        .step(step)
        .map_err(|e| e.context(format!("run {run}, robot {}, step {k}", robot.id())))?;
    let stamps = robot.stack().stamps();
    for (belief, report) in robot.beliefs().iter().zip(&reports) {
        if !experiment.study.methods.contains(&belief.fusion()) {
            continue;
        }
        let estimates = belief.estimates()?;
        out.rows.push(step_row(
            scenario, i, belief, &estimates, report, &stamps, run, k,
        )?);
        if keep {
            out.frames.push(frame_of(
                robot.id(),
                belief.fusion(),
                k,
                &estimates,
                out.rows.last(),
            ));
        }
    }
    Ok(())
}

/// What the recording draws of a belief: its heaviest realization.
fn frame_of(
    robot: u32,
    fusion: Fusion,
    k: usize,
    estimates: &[RealizationEstimate],
    row: Option<&StepRow>,
) -> MultiRobotFrame {
    let mut frame = MultiRobotFrame {
        robot,
        method: fusion.name().into(),
        step: k,
        realizations: estimates.len(),
        msde_all: row.map_or(f64::NAN, |r| r.msde_all),
        ..MultiRobotFrame::default()
    };
    if let Some(best) = estimates.first() {
        for (key, (pose, cov)) in &best.poses {
            match key {
                Key::Robot(_) => {
                    frame.robot_pose = pose.to_array();
                    frame.robot_cov = cov.transpose().iter().copied().collect();
                }
                Key::Object(o) => frame.objects.push((*o, pose.to_array())),
                _ => {}
            }
        }
    }
    frame
}

/// Robot indices in contact with robot index `i` after step `k`.
fn contacts_of(scenario: &MultiRobotScenario, i: usize, k: usize) -> Vec<usize> {
    (0..scenario.robots.len())
        .filter(|j| scenario.in_contact(i, *j, k))
        .collect()
}

/// The robots of a run, before their first step.
pub fn team(
    experiment: &MultiRobotExperiment,
    scenario: &MultiRobotScenario,
) -> Result<Vec<RobotBeliefs>> {
    (0..scenario.robots.len())
        .map(|i| robot_beliefs(experiment, scenario, i))
        .collect()
}

/// Step `k` of every robot in this process, then (but after the last step)
/// each robot receives the stacks of those in range.
#[allow(clippy::too_many_arguments)]
pub fn team_step(
    experiment: &MultiRobotExperiment,
    scenario: &MultiRobotScenario,
    robots: &mut [RobotBeliefs],
    k: usize,
    run: u64,
    keep: bool,
    outputs: &mut [RobotOutput],
) -> Result<()> {
    for (i, (robot, out)) in robots.iter_mut().zip(outputs.iter_mut()).enumerate() {
        advance(experiment, scenario, i, robot, k, run, keep, out)?;
    }
    if k < scenario.num_steps() {
        let sent: Vec<_> = robots.iter().map(|r| r.stack().clone()).collect();
        for (i, robot) in robots.iter_mut().enumerate() {
            for j in contacts_of(scenario, i, k) {
                robot.receive(&sent[j]);
            }
        }
    }
    Ok(())
}

/// Every robot of a run in this process.
pub fn run_in_process(
    experiment: &MultiRobotExperiment,
    scenario: &MultiRobotScenario,
    run: u64,
    keep: bool,
) -> Result<Vec<RobotOutput>> {
    let mut robots = team(experiment, scenario)?;
    let mut outputs = vec![RobotOutput::default(); robots.len()];
    for k in 1..=scenario.num_steps() {
        team_step(
            experiment,
            scenario,
            &mut robots,
            k,
            run,
            keep,
            &mut outputs,
        )?;
    }
    Ok(outputs)
}

/// The Zenoh key chunk of a run.
pub fn run_key(study: &str, seed: u64) -> String {
    format!("{study}-{seed}")
}

/// One robot of a run over Zenoh (the `eusbsp robot` command): the same
/// steps as [`run_in_process`], its stacks sent and received over `link`.
pub fn run_robot_over_zenoh(
    experiment: &MultiRobotExperiment,
    id: u32,
    seed: u64,
    options: ZenohOptions,
    keep: bool,
    progress: &dyn Fn(usize),
) -> Result<RobotOutput> {
    let scenario = experiment.scenario(seed)?;
    let i = scenario
        .index_of(id)
        .ok_or_else(|| Error::invalid("--id", format!("the study has no robot {id}")))?;
    let ids: Vec<u32> = scenario.robots.iter().map(|r| r.id).collect();
    let mut link = ZenohLink::open(&run_key(&experiment.name, seed), id, &ids, options)?;
    let mut robot = robot_beliefs(experiment, &scenario, i)?;
    let mut out = RobotOutput::default();
    for r in link.silent() {
        out.silenced.push((*r, 0));
    }
    let steps = scenario.num_steps();
    for k in 1..=steps {
        advance(
            experiment, &scenario, i, &mut robot, k, seed, keep, &mut out,
        )?;
        progress(k);
        if k < steps {
            out.message_bytes
                .push(link.publish(k as u32, robot.stack())?);
            let from: Vec<u32> = contacts_of(&scenario, i, k)
                .iter()
                .map(|j| ids[*j])
                .collect();
            let collected = link.collect(k as u32, &from)?;
            for (_, stack) in &collected.stacks {
                robot.receive(stack);
            }
            out.silenced
                .extend(collected.silenced.iter().map(|r| (*r, k)));
        }
    }
    out.rejected = std::mem::take(&mut link.rejected);
    link.close()?;
    Ok(out)
}

/// What a multi-robot study wrote and found.
pub struct MultiRobotReport {
    pub out: PathBuf,
    pub files: Vec<PathBuf>,
    pub warnings: Vec<String>,
    pub summary: Vec<SummaryRow>,
    pub paired: Vec<PairedRow>,
    /// Median seconds of a belief step, per method.
    pub step_seconds: Vec<(String, f64)>,
}

/// The files a robot process writes for its parent: rows (CSV) and frames (JSON).
pub fn robot_files(dir: &Path, id: u32, seed: u64) -> (PathBuf, PathBuf) {
    (
        dir.join(format!("robot-{id}-run-{seed}.csv")),
        dir.join(format!("robot-{id}-run-{seed}.frames.json")),
    )
}

/// One run over Zenoh: one `eusbsp robot` child per robot, waited for; a
/// robot that fails is reported and the others' rows are kept.
fn run_over_zenoh(
    experiment: &MultiRobotExperiment,
    seed: u64,
    keep: bool,
    dir: &Path,
    warnings: &mut Vec<String>,
) -> Result<Vec<RobotOutput>> {
    let exe = std::env::current_exe().map_err(|e| Error::io("the eusbsp executable", e))?;
    let mut children = Vec::new();
    for id in experiment.robot_ids() {
        let (rows, frames) = robot_files(dir, id, seed);
        let mut cmd = std::process::Command::new(&exe);
        cmd.arg("robot")
            .arg("--config")
            .arg(&experiment.path)
            .arg("--id")
            .arg(id.to_string())
            .arg("--seed")
            .arg(seed.to_string())
            .arg("--out")
            .arg(&rows);
        if keep {
            cmd.arg("--frames").arg(&frames);
        }
        let child = cmd
            .spawn()
            .map_err(|e| Error::io(&exe, e).context(format!("starting robot {id}")))?;
        children.push((id, child));
    }
    let mut outputs = Vec::new();
    for (id, mut child) in children {
        let status = child
            .wait()
            .map_err(|e| Error::io(&exe, e).context(format!("waiting for robot {id}")))?;
        let (rows, frames) = robot_files(dir, id, seed);
        if !status.success() {
            warnings.push(format!(
                "run {seed}: robot {id} ended with {status}; the other robots' rows are kept"
            ));
            continue;
        }
        let mut out = RobotOutput {
            rows: read_rows(&rows)?,
            ..RobotOutput::default()
        };
        if keep {
            let text = crate::fs::read_text(&frames)?;
            out.frames = serde_json::from_str(&text).map_err(|e| Error::File {
                path: frames.clone(),
                message: format!("robot frames: {e}"),
            })?;
        }
        outputs.push(out);
    }
    Ok(outputs)
}

/// Rows written by a robot process.
pub fn read_rows(path: &Path) -> Result<Vec<StepRow>> {
    let text = crate::fs::read_text(path)?;
    csv::Reader::from_reader(text.as_bytes())
        .deserialize()
        .enumerate()
        .map(|(line, r)| {
            r.map_err(|e| Error::File {
                path: path.to_path_buf(),
                message: format!("row {}: {e}", line + 1),
            })
        })
        .collect()
}

/// Writes a robot process's rows and frames (the `robot` command).
pub fn write_robot_output(out: &RobotOutput, rows: &Path, frames: Option<&Path>) -> Result<()> {
    write_rows(rows, &out.rows)?;
    if let Some(path) = frames {
        let text = serde_json::to_string(&out.frames)
            .map_err(|e| Error::invalid("frames", e.to_string()))?;
        crate::fs::write_atomic(path, |f| std::io::Write::write_all(f, text.as_bytes()))?;
    }
    Ok(())
}

/// Runs the study and writes its files (docs/design.md#multi-robot).
pub fn run_multirobot_study(
    experiment: &MultiRobotExperiment,
    overrides: &StudyOverrides,
    transport: TransportKind,
) -> Result<MultiRobotReport> {
    use rayon::prelude::*;
    let study = &experiment.study;
    let (runs, seed, layout) = study_outputs(&experiment.name, study.runs, study.seed, overrides)?;
    // A bad world fails before anything is written.
    let first = experiment.scenario(seed)?;
    let _lock = layout.lock()?;
    let out = &layout.out;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let bar = progress_bar(overrides.progress, runs, "runs")?;
    let mut warnings = Vec::new();
    let seeds: Vec<u64> = (0..runs as u64).map(|r| seed + r).collect();
    let results: Vec<(u64, Vec<RobotOutput>)> = match transport {
        TransportKind::InProcess => seeds
            .par_iter()
            .map(|s| -> Result<_> {
                let scenario = experiment.scenario(*s)?;
                let outputs = run_in_process(experiment, &scenario, *s, *s == seed)?;
                bar.inc(1);
                Ok((*s, outputs))
            })
            .collect::<Result<_>>()?,
        TransportKind::Zenoh => {
            let dir = out.join(".robots");
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            let mut all = Vec::new();
            for s in &seeds {
                all.push((
                    *s,
                    run_over_zenoh(experiment, *s, *s == seed, &dir, &mut warnings)?,
                ));
                bar.inc(1);
            }
            std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            all
        }
    };
    bar.finish_and_clear();
    let mut rows: Vec<StepRow> = results
        .iter()
        .flat_map(|(_, outs)| outs.iter().flat_map(|o| o.rows.iter().cloned()))
        .collect();
    rows.sort_by(|a, b| {
        (a.run, a.robot, a.step)
            .cmp(&(b.run, b.robot, b.step))
            .then_with(|| method_order(&a.method).cmp(&method_order(&b.method)))
    });
    let (summary, step_seconds) = summarise(&rows, &study.methods);
    let paired_rows = paired(&rows, &study.methods, seed);
    let mut files = Vec::new();
    for (file, write) in [
        (
            "steps.csv",
            &(|p: &Path| write_rows(p, &rows)) as &dyn Fn(&Path) -> Result<()>,
        ),
        ("summary.csv", &|p| write_rows(p, &summary)),
        ("paired.csv", &|p| write_rows(p, &paired_rows)),
    ] {
        let path = out.join(file);
        write(&path)?;
        files.push(path);
    }
    if rows.iter().any(|r| r.capped) {
        warnings.push(format!(
            "the realization cap ({}) was hit: see the `capped` column of steps.csv",
            study.belief.max_components
        ));
    }
    let names: Vec<&str> = study.methods.iter().map(|m| m.name()).collect();
    let plots = [
        ("metrics.png", metrics_plot(&experiment.name, &names, &rows)),
        (
            "msde-per-robot.png",
            per_robot_plot(&names, &rows, "MSDE, all objects", |r| r.msde_all),
        ),
        (
            "robot-error-per-robot.png",
            per_robot_plot(&names, &rows, "x̃ w_avg robot (m)", |r| r.robot_error),
        ),
        ("tracks.png", tracks_plot(&first)),
    ];
    for (file, panels) in plots {
        plot_or_warn(
            &out.join(file),
            &panels,
            overrides.figures,
            &mut files,
            &mut warnings,
        );
    }
    let target = match &overrides.recording {
        Some(t) => t.clone(),
        None => RecordingTarget::File(layout.recording_template()),
    };
    if let Some((_, outputs)) = results.iter().find(|(s, _)| *s == seed) {
        if let Some(mut recorder) =
            MultiRobotRecorder::open(&target, &experiment.name, seed, &names)?
        {
            recorder.log_objects(
                &first
                    .objects
                    .iter()
                    .map(|o| (o.id, o.pose, o.class))
                    .collect::<Vec<_>>(),
            )?;
            for k in 0..=first.num_steps() {
                let positions: Vec<(u32, [f64; 2])> = first
                    .robots
                    .iter()
                    .filter_map(|r| r.truth.get(k).map(|p| (r.id, [p.x, p.y])))
                    .collect();
                let links: Vec<(u32, u32)> = first
                    .contacts(k)
                    .into_iter()
                    .map(|(a, b)| (first.robots[a].id, first.robots[b].id))
                    .collect();
                recorder.log_truth(k, &positions, &links)?;
            }
            for o in outputs {
                for f in &o.frames {
                    recorder.log_frame(f)?;
                }
            }
            files.extend(recorder.finish()?);
        }
    }
    Ok(MultiRobotReport {
        out: out.clone(),
        files,
        warnings,
        summary,
        paired: paired_rows,
        step_seconds,
    })
}

fn method_order(name: &str) -> usize {
    Fusion::ALL
        .iter()
        .position(|f| f.name() == name)
        .unwrap_or(usize::MAX)
}

/// The printed table: final metrics per method, the paired differences of
/// the distributed belief, and the thesis' claims checked.
pub fn multirobot_table(report: &MultiRobotReport) -> String {
    let mut s = String::new();
    let get = |method: &str, metric: &str| {
        report
            .summary
            .iter()
            .find(|r| r.method == method && r.metric == metric)
    };
    s.push_str("method            n    MSDE-known  MSDE-all  x̃robot  x̃obj   σrobot  σobj    realiz.  objects  step-ms\n");
    let mut methods: Vec<&str> = Vec::new();
    for r in &report.summary {
        if !methods.contains(&r.method.as_str()) {
            methods.push(&r.method);
        }
    }
    for m in &methods {
        let v = |metric: &str| get(m, metric).map_or(f64::NAN, |r| r.final_mean);
        let n = get(m, "msde_all").map_or(0, |r| r.samples);
        let ms = report
            .step_seconds
            .iter()
            .find(|(name, _)| name == m)
            .map_or(f64::NAN, |t| t.1 * 1e3);
        s.push_str(&format!(
            "{:<16} {:>4}  {:>10.4}  {:>8.4}  {:>6.3}  {:>6.3}  {:>6.3}  {:>6.3}  {:>7.1}  {:>7.1}  {:>7.2}\n",
            m, n, v("msde_known"), v("msde_all"), v("robot_error"), v("object_error"),
            v("robot_sigma"), v("object_sigma"), v("realizations"), v("objects_known"), ms
        ));
    }
    if !report.paired.is_empty() {
        s.push_str("\npaired differences, distributed − baseline per (run, robot): mean [95 % bootstrap interval], lower in n of N\n");
        for p in &report.paired {
            s.push_str(&format!(
                "  − {:<16} {:<14} {:<13} {:>+9.4} [{:+.4}, {:+.4}]  {}/{}\n",
                p.baseline,
                p.metric,
                p.over,
                p.mean_difference,
                p.ci_low,
                p.ci_high,
                p.lower,
                p.samples
            ));
        }
    }
    s
}
