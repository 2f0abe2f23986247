//! Running a multi-robot study: every run's robots, in one process (the
//! default) or as one process per robot over Zenoh, lock-stepped so both
//! give the same beliefs; then the rows, summaries, paired differences,
//! figures and the recording.

use super::config::MultiRobotExperiment;
use super::plots::{metrics_plot, per_robot_plot, tracks_plot};
use super::results::{paired, step_row, summarise, StepRow, SummaryRow};
use crate::beliefs::distributed::{Fusion, RealizationEstimate, RobotBeliefs, Stack};
use crate::experiment::study::rows::write_rows;
use crate::experiment::study::PairedRow;
use crate::experiment::study::{
    Progress, StudyContext, StudyKind, StudyOverrides, TransportKind, Written,
};
use crate::graph::Key;
use crate::transport::{MessageKey, Silence, ZenohLink, ZenohOptions, KEY_VARIABLE};
use crate::viz::record::{MultiRobotFrame, MultiRobotRecorder};
use crate::worlds::multirobot::MultiRobotScenario;
use crate::{Error, Result};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// What one robot produced over a run.
#[derive(Debug, Clone, Default)]
pub struct RobotOutput {
    pub rows: Vec<StepRow>,
    /// Per step, per belief: what the recording draws (first run only).
    pub frames: Vec<MultiRobotFrame>,
    /// Robots this one stopped hearing from (Zenoh), with the step and why.
    pub silenced: Vec<(u32, usize, Silence)>,
    /// The run's key was derived from the study file, not handed by a
    /// parent: messages are checked for the same world, not authenticated.
    pub derived_key: bool,
    /// Messages refused (Zenoh).
    pub rejected: Vec<String>,
    /// Bytes of each message sent (Zenoh).
    pub message_bytes: Vec<usize>,
}

impl RobotOutput {
    /// What robot `id`'s user should know: robots it stopped hearing, messages refused.
    pub fn warnings(&self, id: u32) -> Vec<String> {
        let silenced = self.silenced.iter().map(|(r, k, why)| {
            format!(
                "robot {id}: robot {r} {} after step {k}; out of range from then on",
                why.describe()
            )
        });
        let refused = self.rejected.iter().map(|m| format!("robot {id}: {m}"));
        let key = self.derived_key.then(|| {
            format!(
                "robot {id}: no {KEY_VARIABLE}: messages are checked against the study file and \
                 seed, but not authenticated (`eusbsp run --transport zenoh` hands its robots a key)"
            )
        });
        key.into_iter().chain(silenced).chain(refused).collect()
    }

    /// One line on what robot `id` did, its rows written to `rows`.
    pub fn summary(&self, id: u32, rows: &Path) -> String {
        let bytes: usize = self.message_bytes.iter().sum();
        format!(
            "robot {id}: {} rows to {}; sent {} messages, {bytes} bytes; silent: {:?}; refused: {}",
            self.rows.len(),
            rows.display(),
            self.message_bytes.len(),
            self.silenced.iter().map(|(r, _, _)| *r).collect::<Vec<_>>(),
            self.rejected.len()
        )
    }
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
/// each robot receives the stacks of those in range. Returns the stacks
/// sent (robot index order; none after the last step): what a robot over
/// Zenoh publishes after step `k`.
#[allow(clippy::too_many_arguments)]
pub fn team_step(
    experiment: &MultiRobotExperiment,
    scenario: &MultiRobotScenario,
    robots: &mut [RobotBeliefs],
    k: usize,
    run: u64,
    keep: bool,
    outputs: &mut [RobotOutput],
) -> Result<Vec<Stack>> {
    for (i, (robot, out)) in robots.iter_mut().zip(outputs.iter_mut()).enumerate() {
        advance(experiment, scenario, i, robot, k, run, keep, out)?;
    }
    if k == scenario.num_steps() {
        return Ok(Vec::new());
    }
    let sent: Vec<Stack> = robots.iter().map(|r| r.stack().clone()).collect();
    for (i, robot) in robots.iter_mut().enumerate() {
        for j in contacts_of(scenario, i, k) {
            robot.receive(&sent[j]);
        }
    }
    Ok(sent)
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

/// The Zenoh key chunk of a run: the study's name, the seed and the
/// study file's digest (robots of another world under the same name are
/// on other keys).
pub fn run_key(experiment: &MultiRobotExperiment, seed: u64) -> String {
    let digest: String = experiment.digest[..6]
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    format!("{}-{seed}-{digest}", experiment.name)
}

/// How one robot process joins its run over Zenoh.
#[derive(Debug, Clone)]
pub struct RobotLink {
    pub id: u32,
    pub seed: u64,
    pub options: ZenohOptions,
    /// Signs and checks the run's messages.
    pub key: MessageKey,
    /// A robot in range not heard is an error, not a warning (the rows
    /// could differ from the in-process run).
    pub strict: bool,
}

/// One robot of a run over Zenoh (the `eusbsp robot` command): the same
/// steps as [`run_in_process`], its stacks sent and received over Zenoh.
pub fn run_robot_over_zenoh(
    experiment: &MultiRobotExperiment,
    link: &RobotLink,
    keep: bool,
    progress: &dyn Fn(usize),
) -> Result<RobotOutput> {
    let RobotLink {
        id,
        seed,
        options,
        ref key,
        strict,
    } = *link;
    let scenario = experiment.scenario(seed)?;
    let i = scenario
        .index_of(id)
        .ok_or_else(|| Error::invalid("--id", format!("the study has no robot {id}")))?;
    let ids: Vec<u32> = scenario.robots.iter().map(|r| r.id).collect();
    let mut zenoh = ZenohLink::open(&run_key(experiment, seed), id, &ids, options, key.clone())?;
    let mut robot = robot_beliefs(experiment, &scenario, i)?;
    let mut out = RobotOutput::default();
    let silenced = |out: &mut RobotOutput, r: u32, k: usize, why: Silence| {
        if strict {
            return Err(Error::invalid(
                "zenoh",
                format!(
                    "robot {r} {} after step {k}: the rows could differ from the in-process \
                     run, so this robot stops",
                    why.describe()
                ),
            ));
        }
        out.silenced.push((r, k, why));
        Ok(())
    };
    for r in zenoh.silent().clone() {
        silenced(&mut out, r, 0, Silence::NeverCame)?;
    }
    let steps = scenario.num_steps();
    for k in 1..=steps {
        advance(
            experiment, &scenario, i, &mut robot, k, seed, keep, &mut out,
        )?;
        progress(k);
        if k < steps {
            out.message_bytes
                .push(zenoh.publish(k as u32, robot.stack())?);
            let from: Vec<u32> = contacts_of(&scenario, i, k)
                .iter()
                .map(|j| ids[*j])
                .collect();
            let collected = zenoh.collect(k as u32, &from)?;
            for (_, stack) in &collected.stacks {
                robot.receive(stack);
            }
            for (r, why) in collected.silenced {
                silenced(&mut out, r, k, why)?;
            }
        }
    }
    out.rejected = std::mem::take(&mut zenoh.rejected);
    zenoh.close()?;
    Ok(out)
}

/// What a multi-robot study wrote and found.
pub struct MultiRobotReport {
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

/// The robot processes of a run; those still running are killed (and
/// reaped) when this is dropped: on a robot's failure, or the parent's error.
struct Children(Vec<(u32, std::process::Child)>);

impl Drop for Children {
    fn drop(&mut self) {
        for (_, child) in &mut self.0 {
            // Already ended is the one error here, and then nothing is left to do.
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// The ports a run's robots listen on, held for the run: one advisory
/// lock file per port in the temporary folder (the operating system drops
/// the locks with this process), so that two runs on one machine (two
/// shards of a study) never take the same port.
struct PortBlock {
    base: u16,
    _locks: Vec<std::fs::File>,
}

/// A block of ports, from the study's `port_base` up in steps of the
/// robots' ids, that no other run holds and no process listens on now. A
/// port taken by another program between this check and a robot's start
/// makes that robot, and so the run, fail with the robot's error.
fn free_ports(options: &ZenohOptions, ids: &[u32]) -> Result<PortBlock> {
    const BLOCKS: u32 = 64;
    let top = ids.iter().max().copied().unwrap_or(0);
    'blocks: for block in 0..BLOCKS {
        let base = u32::from(options.port_base) + block * (top + 1);
        let Ok(base) = u16::try_from(base) else { break };
        if u32::from(base) + top > 65535 {
            break;
        }
        let mut locks = Vec::new();
        for id in ids {
            let port = u32::from(base) + id;
            let path = std::env::temp_dir().join(format!("eusbsp-zenoh-port-{port}.lock"));
            let file = std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&path)
                .map_err(|e| Error::io(&path, e))?;
            match file.try_lock() {
                Ok(()) => locks.push(file),
                Err(std::fs::TryLockError::WouldBlock) => continue 'blocks,
                Err(std::fs::TryLockError::Error(e)) => return Err(Error::io(&path, e)),
            }
        }
        let listeners: std::io::Result<Vec<_>> = ids
            .iter()
            .map(|id| std::net::TcpListener::bind(("127.0.0.1", (u32::from(base) + id) as u16)))
            .collect();
        if listeners.is_ok() {
            return Ok(PortBlock {
                base,
                _locks: locks,
            });
        }
    }
    Err(Error::invalid(
        "multirobot.zenoh.port_base",
        format!(
            "no free ports on 127.0.0.1 for robots {ids:?} from port {} ({BLOCKS} blocks tried): \
             other runs over Zenoh on this machine? set another port_base",
            options.port_base
        ),
    ))
}

/// One run over Zenoh: one `eusbsp robot` child per robot, on free ports,
/// with a fresh key, strict (a robot in range not heard fails it) and tied
/// to this process. Any robot's failure fails the run and stops the others.
fn run_over_zenoh(
    experiment: &MultiRobotExperiment,
    seed: u64,
    keep: bool,
    dir: &Path,
) -> Result<Vec<RobotOutput>> {
    let exe = std::env::current_exe().map_err(|e| Error::io("the eusbsp executable", e))?;
    let ids = experiment.robot_ids();
    let ports = free_ports(&experiment.study.zenoh, &ids)?;
    let key = MessageKey::random()?;
    let mut children = Children(Vec::new());
    for &id in &ids {
        let (rows, frames) = robot_files(dir, id, seed);
        let mut cmd = std::process::Command::new(&exe);
        cmd.arg("robot")
            .arg("--config")
            .arg(&experiment.path)
            .arg("--id")
            .arg(id.to_string())
            .arg("--seed")
            .arg(seed.to_string())
            .arg("--port-base")
            .arg(ports.base.to_string())
            .arg("--strict")
            .arg("--parent")
            .arg(std::process::id().to_string())
            .arg("--out")
            .arg(&rows)
            .env(KEY_VARIABLE, key.to_hex())
            // Its summary line is for a user running it by hand; its
            // progress, warnings and errors (stderr) are shown.
            .stdout(std::process::Stdio::null());
        if keep {
            cmd.arg("--frames").arg(&frames);
        }
        let child = cmd
            .spawn()
            .map_err(|e| Error::io(&exe, e).context(format!("starting robot {id}")))?;
        children.0.push((id, child));
    }
    let mut running: Vec<usize> = (0..children.0.len()).collect();
    while !running.is_empty() {
        let mut still = Vec::new();
        for i in running {
            let (id, child) = &mut children.0[i];
            let status = child
                .try_wait()
                .map_err(|e| Error::io(&exe, e).context(format!("waiting for robot {id}")))?;
            match status {
                None => still.push(i),
                Some(status) if status.success() => {}
                Some(status) => {
                    return Err(Error::invalid(
                        format!("run {seed} over Zenoh"),
                        format!(
                            "robot {id} ended with {status} (its error is above); the other \
                             robots were stopped and the run fails, since its rows could differ \
                             from the in-process run"
                        ),
                    ));
                }
            }
        }
        running = still;
        if !running.is_empty() {
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }
    ids.iter()
        .map(|&id| {
            let (rows, frames) = robot_files(dir, id, seed);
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
            Ok(out)
        })
        .collect()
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

/// What `eusbsp robot` is asked: one robot of a multi-robot study, over Zenoh.
#[derive(Debug, Clone)]
pub struct RobotRequest {
    pub config: PathBuf,
    pub id: u32,
    /// Default: the study's seed.
    pub seed: Option<u64>,
    /// Its rows (CSV).
    pub out: PathBuf,
    /// Its recording frames (JSON), for the first run.
    pub frames: Option<PathBuf>,
    pub port_base: Option<u16>,
    pub timeout_s: Option<f64>,
    /// A robot in range not heard fails this one.
    pub strict: bool,
    /// Exit when this process (the run's parent) is gone.
    pub parent: Option<u32>,
}

/// Runs one robot process: loads the study, checks the outputs, runs the
/// robot over Zenoh (`progress` after each step) and writes its rows and
/// frames. Returns what it did (what it heard, refused and sent). Its key
/// is [`KEY_VARIABLE`]'s, or derived from the study file and seed.
pub fn run_robot(request: &RobotRequest, progress: &dyn Fn(usize)) -> Result<RobotOutput> {
    let RobotRequest {
        config,
        id,
        seed,
        out,
        frames,
        port_base,
        timeout_s,
        strict,
        parent,
    } = request;
    if let Some(pid) = parent {
        exit_with_parent(*id, *pid);
    }
    let (experiment, inputs) = crate::fs::reads_during(|| MultiRobotExperiment::load(config));
    let experiment = experiment?;
    let mut options = experiment.study.zenoh;
    if let Some(p) = port_base {
        options.port_base = *p;
    }
    if let Some(t) = timeout_s {
        options.timeout_s = *t;
    }
    let seed = seed.unwrap_or(experiment.study.seed);
    let mut outputs = vec![("--out", out.as_path())];
    if let Some(f) = frames {
        outputs.push(("--frames", f.as_path()));
    }
    crate::fs::check_outputs_spare_inputs(&inputs, &outputs)?;
    let handed = MessageKey::from_environment()?;
    let derived_key = handed.is_none();
    let link = RobotLink {
        id: *id,
        seed,
        options,
        key: handed.unwrap_or_else(|| MessageKey::derived(&experiment.digest, seed)),
        strict: *strict,
    };
    let mut output = run_robot_over_zenoh(&experiment, &link, frames.is_some(), progress)
        .map_err(|e| e.context(format!("robot {id} of {}, run {seed}", experiment.name)))?;
    output.derived_key = derived_key;
    write_robot_output(&output, out, frames.as_deref())?;
    Ok(output)
}

/// Ends this process when process `parent` is no longer its parent (it
/// died, even by SIGKILL): a robot never outlives its run, holding its port.
fn exit_with_parent(id: u32, parent: u32) {
    let watch = move || loop {
        if std::os::unix::process::parent_id() != parent {
            eprintln!("robot {id}: the run's process {parent} is gone; stopping");
            std::process::exit(1);
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    };
    std::thread::spawn(watch);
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

/// One run of a multi-robot study: every robot's output.
pub struct MultiRobotRun {
    outputs: Vec<RobotOutput>,
}

/// The multi-robot study (docs/design.md#multi-robot): per run, every
/// robot with every fusion method, in this process or over Zenoh.
impl StudyKind for MultiRobotExperiment {
    type Unit = u64;
    type Run = MultiRobotRun;
    type Report = MultiRobotReport;
    const KIND: &'static str = "multi-robot classification (Ch. 4)";
    const USES_TRANSPORT: bool = true;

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
        self.scenario(*first)?;
        Ok(Progress::RUNS)
    }

    fn parallel(&self, overrides: &StudyOverrides) -> bool {
        // Over Zenoh, a run's robots are processes on fixed ports: one run at a time.
        overrides.transport == TransportKind::InProcess
    }

    fn run_unit(&self, seed: &u64, context: &StudyContext) -> Result<MultiRobotRun> {
        let keep = *seed == context.seed;
        let outputs = match context.overrides.transport {
            TransportKind::InProcess => {
                let scenario = self.scenario(*seed)?;
                run_in_process(self, &scenario, *seed, keep)?
            }
            TransportKind::Zenoh => {
                let dir = robots_dir(context);
                std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
                run_over_zenoh(self, *seed, keep, &dir)?
            }
        };
        context.tick();
        Ok(MultiRobotRun { outputs })
    }

    fn finish(
        &self,
        runs: Vec<(u64, MultiRobotRun)>,
        context: &StudyContext,
        written: &mut Written,
    ) -> Result<MultiRobotReport> {
        let dir = robots_dir(context);
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        }
        let results: Vec<(u64, Vec<RobotOutput>)> = runs
            .into_iter()
            .map(|(seed, run)| (seed, run.outputs))
            .collect();
        write_outputs(self, &results, context, written)
    }

    fn table(&self, report: &MultiRobotReport) -> String {
        multirobot_table(report)
    }
}

/// Where the robot processes of a run over Zenoh write for their parent.
fn robots_dir(context: &StudyContext) -> PathBuf {
    context.layout.out.join(".robots")
}

/// The rows, summaries, paired differences, figures and the recording.
fn write_outputs(
    experiment: &MultiRobotExperiment,
    results: &[(u64, Vec<RobotOutput>)],
    context: &StudyContext,
    written: &mut Written,
) -> Result<MultiRobotReport> {
    let study = &experiment.study;
    let (out, seed, figures) = (&context.layout.out, context.seed, context.figures());
    let first = experiment.scenario(seed)?;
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
    written.csv(context.layout.steps_csv(), &rows)?;
    written.csv(context.layout.summary_csv(), &summary)?;
    written.csv(context.layout.paired_csv(), &paired_rows)?;
    if rows.iter().any(|r| r.capped) {
        written.warn(format!(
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
        written.figure(&out.join(file), &panels, figures);
    }
    let target = context.recording();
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
            if let Some(path) = recorder.finish()? {
                written.file(path);
            }
        }
    }
    Ok(MultiRobotReport {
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
                p.baseline, p.metric, p.scope, p.mean, p.low, p.high, p.lower, p.samples
            ));
        }
    }
    s
}
