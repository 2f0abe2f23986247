//! Studies: an experiment's simulated world run for several seeds, with
//! several inference methods side by side on the same measurement logs.
//! Results go to `results/<study>/` (DESIGN.md): `<method>.csv` (one row per
//! run and step), `summary.csv` (per method and step over the runs),
//! `objects.csv` (one row per run, step, method and object), PNG plots and
//! the posterior logs, and one Rerun recording per run (`run-<seed>.rrd`,
//! written through [`crate::record`]'s small observer interface).

use crate::atomic_file::write_atomic;
use crate::geometry::Pose2;
use crate::hybrid::HybridOptions;
use crate::infer::{infer_hybrid, infer_jlp, BeliefForm, HybridMethod, JlpInference, JlpOptions};
use crate::measurement_log::MeasurementLog;
use crate::planning::{
    decide, HybridContext, HybridPrediction, JlpContext, JlpPrediction, Planner, PlanningBelief,
    RewardSpec,
};
use crate::posterior_log::PosteriorStep;
use crate::record::{MethodStep, PlanRecord, Recorder, RecordingTarget, StepObserver};
use crate::world::{simulate, ClosedLoopWorld, ExperimentConfig, Simulation};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The `[study]` table of an experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyConfig {
    /// Number of runs; run r simulates with seed `seed + r`.
    #[serde(default = "one")]
    pub runs: usize,
    #[serde(default = "one_u64")]
    pub seed: u64,
    #[serde(default = "default_methods")]
    pub methods: Vec<MethodSpec>,
    /// Pruning of the hybrid beliefs (WEU, MH).
    #[serde(default)]
    pub hybrid: HybridConfig,
    /// Closed-loop steps T of the planning methods.
    #[serde(default = "default_steps")]
    pub steps: usize,
    /// R_max of R1 (6.108).
    #[serde(default = "default_r_max")]
    pub r_max: f64,
    /// The planner of planning methods that name none.
    #[serde(default = "default_planner")]
    pub planner: Planner,
}

fn default_steps() -> usize {
    20
}
fn default_r_max() -> f64 {
    500.0
}
fn default_planner() -> Planner {
    Planner::Myopic { samples: 5 }
}

fn one() -> usize {
    1
}
fn one_u64() -> u64 {
    1
}
fn default_methods() -> Vec<MethodSpec> {
    vec![MethodSpec::Jlp {
        form: FormSpec::Smoothing,
    }]
}

impl StudyConfig {
    /// Checks every number a user sets, naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: String, what: &str| Err(Error::invalid(field, what.to_string()));
        if self.runs == 0 {
            return bad("study.runs".into(), "at least one run is needed");
        }
        if self.steps == 0 && self.methods.iter().any(MethodSpec::plans) {
            return bad(
                "study.steps".into(),
                "planning methods need at least one step",
            );
        }
        if !(self.r_max.is_finite() && self.r_max > 0.0) {
            return bad("study.r_max".into(), "expected a finite number > 0");
        }
        let h = &self.hybrid;
        if !(0.0..=1.0).contains(&h.prune_ratio) {
            return bad(
                "study.hybrid.prune_ratio".into(),
                "expected a number in [0, 1]",
            );
        }
        if h.max_components == 0 {
            return bad("study.hybrid.max_components".into(), "expected at least 1");
        }
        if !(1..=crate::simplex::quadrature::MAX_ORDER).contains(&h.psi_nodes) {
            return bad(
                "study.hybrid.psi_nodes".into(),
                &format!("expected 1 to {}", crate::simplex::quadrature::MAX_ORDER),
            );
        }
        let mut planners = vec![("study.planner".to_string(), self.planner)];
        for (i, m) in self.methods.iter().enumerate() {
            match *m {
                MethodSpec::JlpBsp {
                    planner: Some(p), ..
                }
                | MethodSpec::MhBsp {
                    planner: Some(p), ..
                }
                | MethodSpec::WeuBsp { planner: Some(p) } => {
                    planners.push((format!("study.methods[{i}].planner"), p))
                }
                MethodSpec::Mh { beliefs: 0 } | MethodSpec::MhBsp { beliefs: 0, .. } => {
                    return bad(format!("study.methods[{i}].beliefs"), "expected at least 1");
                }
                _ => {}
            }
        }
        for (field, planner) in planners {
            match planner {
                Planner::Myopic { samples: 0 } => {
                    return bad(format!("{field}.samples"), "expected at least 1")
                }
                Planner::Mcts {
                    horizon,
                    samples,
                    simulations,
                    exploration,
                } => {
                    for (name, v) in [
                        ("horizon", horizon),
                        ("samples", samples),
                        ("simulations", simulations),
                    ] {
                        if v == 0 {
                            return bad(format!("{field}.{name}"), "expected at least 1");
                        }
                    }
                    if !(exploration.is_finite() && exploration >= 0.0) {
                        return bad(
                            format!("{field}.exploration"),
                            "expected a finite number ≥ 0",
                        );
                    }
                }
                Planner::Myopic { .. } => {}
            }
        }
        Ok(())
    }
}

impl Default for StudyConfig {
    fn default() -> Self {
        Self {
            runs: 1,
            seed: 1,
            methods: default_methods(),
            hybrid: HybridConfig::default(),
            steps: default_steps(),
            r_max: default_r_max(),
            planner: default_planner(),
        }
    }
}

/// [`HybridOptions`] as configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HybridConfig {
    pub prune_ratio: f64,
    pub max_components: usize,
    pub psi_nodes: usize,
}

impl Default for HybridConfig {
    fn default() -> Self {
        let o = HybridOptions::default();
        Self {
            prune_ratio: o.prune_ratio,
            max_components: o.max_components,
            psi_nodes: o.psi_nodes,
        }
    }
}

impl From<HybridConfig> for HybridOptions {
    fn from(c: HybridConfig) -> Self {
        HybridOptions {
            prune_ratio: c.prune_ratio,
            max_components: c.max_components,
            psi_nodes: c.psi_nodes,
        }
    }
}

/// The JLP belief form, as configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FormSpec {
    #[default]
    Smoothing,
    Latest,
}

/// One inference method of a study.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum MethodSpec {
    Jlp {
        #[serde(default)]
        form: FormSpec,
    },
    Weu,
    WeuSingle {
        #[serde(default)]
        member: usize,
    },
    Mh {
        beliefs: usize,
    },
    /// JLP-BSP: the robot moves by the planner's choices, JLP (latest form)
    /// infers, the planner predicts with JLP (Alg. 6.3).
    JlpBsp {
        reward: RewardSpec,
        #[serde(default)]
        planner: Option<Planner>,
    },
    /// MH-BSP: MH inference with `beliefs` hybrid beliefs, planning with
    /// predicted clouds (Alg. 6.1).
    MhBsp {
        reward: RewardSpec,
        #[serde(default = "default_mh_beliefs")]
        beliefs: usize,
        #[serde(default)]
        planner: Option<Planner>,
    },
    /// WEU planning over R2 (R1 needs epistemic uncertainty, which WEU
    /// does not model).
    WeuBsp {
        #[serde(default)]
        planner: Option<Planner>,
    },
}

fn default_mh_beliefs() -> usize {
    10
}

fn reward_name(r: RewardSpec) -> &'static str {
    match r {
        RewardSpec::R1 => "r1",
        RewardSpec::R2 => "r2",
    }
}

impl MethodSpec {
    /// Whether the method chooses the robot's actions (closed loop).
    pub fn plans(&self) -> bool {
        matches!(
            self,
            MethodSpec::JlpBsp { .. } | MethodSpec::MhBsp { .. } | MethodSpec::WeuBsp { .. }
        )
    }

    /// The name in results and posterior logs.
    pub fn name(&self) -> String {
        match self {
            MethodSpec::Jlp {
                form: FormSpec::Smoothing,
            } => "jlp".into(),
            MethodSpec::Jlp {
                form: FormSpec::Latest,
            } => "jlp-latest".into(),
            MethodSpec::Weu => HybridMethod::Weu.name(),
            MethodSpec::WeuSingle { member } => HybridMethod::WeuSingle { member: *member }.name(),
            MethodSpec::Mh { beliefs } => HybridMethod::Mh { beliefs: *beliefs }.name(),
            MethodSpec::JlpBsp { reward, .. } => format!("jlp-bsp-{}", reward_name(*reward)),
            // The thesis' 10 beliefs keep the plain name; others say how many.
            MethodSpec::MhBsp {
                reward,
                beliefs: 10,
                ..
            } => format!("mh-bsp-{}", reward_name(*reward)),
            MethodSpec::MhBsp {
                reward, beliefs, ..
            } => {
                format!("mh-bsp-{beliefs}-{}", reward_name(*reward))
            }
            MethodSpec::WeuBsp { .. } => "weu-r2".into(),
        }
    }

    /// Runs the method over a log.
    pub fn infer(
        &self,
        log: &MeasurementLog,
        hybrid: &HybridOptions,
    ) -> Result<Vec<PosteriorStep>> {
        let hybrid_method = match *self {
            MethodSpec::Jlp { form } => {
                let options = JlpOptions {
                    form: match form {
                        FormSpec::Smoothing => BeliefForm::Smoothing,
                        FormSpec::Latest => BeliefForm::Latest,
                    },
                    ..JlpOptions::default()
                };
                let mut posterior = infer_jlp(log, &options)?;
                let name = self.name();
                for step in &mut posterior {
                    step.method.clone_from(&name);
                }
                return Ok(posterior);
            }
            MethodSpec::Weu => HybridMethod::Weu,
            MethodSpec::WeuSingle { member } => HybridMethod::WeuSingle { member },
            MethodSpec::Mh { beliefs } => HybridMethod::Mh { beliefs },
            MethodSpec::JlpBsp { .. } | MethodSpec::MhBsp { .. } | MethodSpec::WeuBsp { .. } => {
                return Err(Error::invalid(
                    "method",
                    format!(
                        "{} plans its own path: it runs in a study (eusbsp run), not on a log",
                        self.name()
                    ),
                ))
            }
        };
        infer_hybrid(log, hybrid_method, hybrid)
    }
}

/// Overrides of a study's own settings.
#[derive(Debug, Clone, Default)]
pub struct StudyOverrides {
    pub runs: Option<usize>,
    pub seed: Option<u64>,
    /// Default `results/<study>/`.
    pub out: Option<PathBuf>,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// Where each run's recording goes; default `<out>/run-<seed>.rrd`.
    pub recording: Option<RecordingTarget>,
}

/// One row of `summary.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryRow {
    pub method: String,
    pub step: usize,
    pub runs: usize,
    pub msde_mean: f64,
    pub msde_std: f64,
    pub entropy_sum_mean: f64,
    pub entropy_sum_std: f64,
    pub reward_mean: f64,
    pub reward_std: f64,
    pub step_seconds_median: f64,
}

/// What a study wrote.
#[derive(Debug, Clone)]
pub struct StudyReport {
    pub out: PathBuf,
    pub summary: Vec<SummaryRow>,
    pub files: Vec<PathBuf>,
    /// What could not be written without failing the study (plots when no
    /// font is found); the CSV files and logs are always written.
    pub warnings: Vec<String>,
}

/// Plots are for people: a missing font must not lose a study's results.
fn plot_or_warn(
    path: &Path,
    panels: &[crate::plot::LinePlot],
    files: &mut Vec<PathBuf>,
    warnings: &mut Vec<String>,
) {
    match crate::plot::write_png(path, panels) {
        Ok(()) => files.push(path.to_path_buf()),
        Err(e) => warnings.push(format!("{} not written: {e}", path.display())),
    }
}

/// Per run and step of one method: the mean MSDE over the objects seen so
/// far (NaN before the first), ΣH(λ), the step time and the robot pose.
struct StepRow {
    run: u64,
    step: usize,
    /// The planner's reward of the belief after the step (planning methods).
    reward: Option<f64>,
    msde: f64,
    entropy_sum: f64,
    step_seconds: f64,
    robot: [f64; 3],
}

fn step_row(run: u64, s: &PosteriorStep) -> StepRow {
    StepRow {
        run,
        step: s.step,
        reward: None,
        msde: s.msde_mean(),
        entropy_sum: s.entropy_sum(),
        step_seconds: s.step_seconds,
        robot: s.robot.mean,
    }
}

fn mean_std(values: &[f64]) -> (f64, f64) {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    match values.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => values[n / 2],
        n => 0.5 * (values[n / 2 - 1] + values[n / 2]),
    }
}

fn csv_number(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        String::new()
    }
}

fn write_csv(path: &Path, header: &str, rows: &[String]) -> Result<()> {
    write_atomic(path, |w| {
        writeln!(w, "{header}")?;
        for r in rows {
            writeln!(w, "{r}")?;
        }
        Ok(())
    })
}

/// A closed-loop run of a planning method: its own measurement log (the
/// path it chose), its posterior, and the reward of the belief after each
/// step.
pub struct ClosedLoop {
    pub log: MeasurementLog,
    pub posterior: Vec<PosteriorStep>,
    pub rewards: Vec<f64>,
    pub actions: Vec<String>,
}

/// An inference a closed loop can plan with.
trait LoopInference {
    type Belief: PlanningBelief;
    /// The current belief, as the planner rolls it forward.
    fn planning_belief(&self) -> Result<Self::Belief>;
    fn step(&mut self, step: &crate::measurement_log::Step) -> Result<PosteriorStep>;
}

struct JlpLoop {
    inference: JlpInference,
    context: Arc<JlpContext>,
    objects: Vec<u32>,
    step: u32,
}

impl LoopInference for JlpLoop {
    type Belief = JlpPrediction;
    fn planning_belief(&self) -> Result<JlpPrediction> {
        JlpPrediction::current(
            &self.inference,
            self.step,
            self.objects.clone(),
            self.context.clone(),
        )
    }
    fn step(&mut self, step: &crate::measurement_log::Step) -> Result<PosteriorStep> {
        self.step += 1;
        self.inference.step(step)
    }
}

struct HybridLoop {
    inference: crate::infer::HybridInference,
    context: Arc<HybridContext>,
    objects: Vec<u32>,
}

impl LoopInference for HybridLoop {
    type Belief = HybridPrediction;
    fn planning_belief(&self) -> Result<HybridPrediction> {
        Ok(HybridPrediction {
            beliefs: self.inference.beliefs().to_vec(),
            objects: self.objects.clone(),
            context: self.context.clone(),
        })
    }
    fn step(&mut self, step: &crate::measurement_log::Step) -> Result<PosteriorStep> {
        self.inference.step(step)
    }
}

/// Drives the robot of `world` with `method`'s planner for `study.steps`
/// steps; planning draws from its own RNG, seeded from `seed`.
pub fn closed_loop(
    study: &StudyConfig,
    world: &mut dyn ClosedLoopWorld,
    method: &MethodSpec,
    seed: u64,
    observer: &mut dyn StepObserver,
) -> Result<ClosedLoop> {
    let (reward, planner) = match *method {
        MethodSpec::JlpBsp { reward, planner }
        | MethodSpec::MhBsp {
            reward, planner, ..
        } => (reward, planner),
        MethodSpec::WeuBsp { planner } => (RewardSpec::R2, planner),
        _ => {
            return Err(Error::invalid(
                "method",
                format!("{} does not plan", method.name()),
            ))
        }
    };
    let planner = planner.unwrap_or(study.planner);
    let reward = reward.build(study.r_max);
    let header = world.header().clone();
    let objects: Vec<u32> = header.prior.objects.iter().map(|o| o.id).collect();
    let model: Arc<dyn crate::classifier_model::ClassifierUncertaintyModel> = Arc::from(
        header
            .classifier_model
            .build_for(header.classes.len(), "classifier_model")?,
    );
    let settings = LoopSettings {
        steps: study.steps,
        reward: reward.as_ref(),
        planner,
        seed,
        name: method.name(),
    };
    match *method {
        MethodSpec::JlpBsp { .. } => {
            let options = JlpOptions {
                form: BeliefForm::Latest,
                ..JlpOptions::default()
            };
            let inference = JlpInference::new(&header, &options)?;
            let context = Arc::new(JlpContext::of(
                &inference,
                &header.noise,
                world.camera(),
                options.epsilon,
                2,
            ));
            let inference = JlpLoop {
                inference,
                context,
                objects,
                step: 0,
            };
            drive(world, inference, &settings, observer)
        }
        _ => {
            let hybrid_method = match *method {
                MethodSpec::MhBsp { beliefs, .. } => HybridMethod::Mh { beliefs },
                _ => HybridMethod::Weu,
            };
            let inference =
                crate::infer::HybridInference::new(&header, hybrid_method, &study.hybrid.into())?;
            let llambda0 = nalgebra::DVector::from_vec(header.prior.llambda.mean.clone());
            let d = llambda0.len();
            let llambda0_cov =
                nalgebra::DMatrix::from_fn(d, d, |i, j| header.prior.llambda.cov[i][j]);
            if let HybridMethod::Mh { beliefs } = hybrid_method {
                if beliefs == 0 || beliefs > world.cloud_size() {
                    return Err(Error::invalid(
                        "study.methods",
                        format!(
                            "{} has beliefs = {beliefs}: it needs 1 ≤ beliefs ≤ world.cloud_size ({}); \
                             lower beliefs or raise cloud_size",
                            method.name(),
                            world.cloud_size()
                        ),
                    ));
                }
            }
            let context = Arc::new(HybridContext {
                model,
                cloud_size: world.cloud_size(),
                llambda0,
                llambda0_cov,
                camera: world.camera(),
                motion_sigmas: header.noise.motion_sigmas,
                geometric_sigmas: header.noise.geometric_sigmas,
            });
            let inference = HybridLoop {
                inference,
                context,
                objects,
            };
            drive(world, inference, &settings, observer)
        }
    }
}

/// The loop itself: plan, move, measure, infer, score.
/// What a closed loop runs with, whichever the inference.
struct LoopSettings<'a> {
    steps: usize,
    reward: &'a dyn crate::planning::Reward,
    planner: Planner,
    seed: u64,
    name: String,
}

fn drive<I: LoopInference>(
    world: &mut dyn ClosedLoopWorld,
    mut inference: I,
    settings: &LoopSettings<'_>,
    observer: &mut dyn StepObserver,
) -> Result<ClosedLoop> {
    use rand::SeedableRng;
    let LoopSettings {
        steps,
        reward,
        ref planner,
        seed,
        ref name,
    } = *settings;
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let mut out = ClosedLoop {
        log: MeasurementLog {
            header: world.header().clone(),
            steps: Vec::new(),
        },
        posterior: Vec::new(),
        rewards: Vec::new(),
        actions: Vec::new(),
    };
    let mut robot = Pose2::from(world.header().prior.robot.mean);
    for _ in 0..steps {
        let started = std::time::Instant::now();
        // The world's actions here: its primitives, or the moves of the
        // current image on real data.
        let (names, motions): (Vec<String>, Vec<Pose2>) = world.actions()?.into_iter().unzip();
        let belief = inference.planning_belief()?;
        // The world names the actions; a belief with moves of its own
        // could not be executed by it.
        if belief.available_actions().is_some() {
            return Err(Error::invalid(
                "planning",
                "this belief brings its own actions, which the world cannot execute",
            ));
        }
        let decision = decide(&belief, &motions, reward, planner, &mut rng)?;
        let action = &names[decision.action];
        let step = world.step(action)?;
        let mut posterior = inference.step(&step)?;
        posterior.step_seconds = started.elapsed().as_secs_f64();
        posterior.method = name.to_string();
        let value = reward.reward(&inference.planning_belief()?.class_posteriors()?);
        observer.observe(&MethodStep {
            method: name,
            measured: &step,
            own_path: true,
            posterior: &posterior,
            reward: Some(value),
            plan: Some(PlanRecord {
                names: &names,
                targets: motions.iter().map(|m| robot.compose(m)).collect(),
                values: &decision.values,
                chosen: decision.action,
            }),
        })?;
        robot = Pose2::from(posterior.robot.mean);
        out.rewards.push(value);
        out.actions.push(action.clone());
        out.log.steps.push(step);
        out.posterior.push(posterior);
    }
    Ok(out)
}

/// Reports an inference method's posterior over a shared measurement log,
/// step by step.
pub fn observe_log(
    observer: &mut dyn StepObserver,
    method: &str,
    log: &MeasurementLog,
    posterior: &[PosteriorStep],
) -> Result<()> {
    for (measured, line) in log.steps.iter().zip(posterior) {
        observer.observe(&MethodStep {
            method,
            measured,
            own_path: false,
            posterior: line,
            reward: None,
            plan: None,
        })?;
    }
    Ok(())
}

/// Where a study's runs come from: the simulated world of an experiment
/// file, or a replayed AVD scene ([`crate::replay::ReplayExperiment`]).
pub trait StudySource {
    /// The study's name; results go to `results/<name>/`.
    fn name(&self) -> &str;
    fn study(&self) -> &StudyConfig;
    /// A fresh world for one run (priors drawn from `seed`).
    fn world(&self, seed: u64) -> Result<Box<dyn ClosedLoopWorld>>;
    /// The measurement log that the inference-only methods share; `None`
    /// where there is no fixed path (a replayed scene).
    fn shared_log(&self, seed: u64) -> Result<Option<MeasurementLog>>;
    /// Whether [`Self::shared_log`] gives a log.
    fn has_shared_log(&self) -> bool;
    /// Points drawn under the trajectories (a scene's capture positions).
    fn floor_plan(&self) -> Vec<(f64, f64)> {
        Vec::new()
    }
}

impl StudySource for ExperimentConfig {
    fn name(&self) -> &str {
        &self.name
    }
    fn study(&self) -> &StudyConfig {
        &self.study
    }
    fn world(&self, seed: u64) -> Result<Box<dyn ClosedLoopWorld>> {
        Ok(Box::new(Simulation::new(self, seed)?))
    }
    fn shared_log(&self, seed: u64) -> Result<Option<MeasurementLog>> {
        simulate(self, seed).map(Some)
    }
    fn has_shared_log(&self) -> bool {
        true
    }
}

/// Loads a study file: a replayed scene when it has a `[scene]` table
/// ([`crate::replay::ReplayExperiment`]), else a simulated world.
pub fn load(path: &Path) -> Result<Box<dyn StudySource>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| Error::File {
        path: path.to_path_buf(),
        message: format!("invalid experiment config: {e}"),
    })?;
    if table.contains_key("scene") {
        Ok(Box::new(crate::replay::ReplayExperiment::load(path)?))
    } else {
        Ok(Box::new(ExperimentConfig::from_toml(&text, path)?))
    }
}

/// Runs the study: every run's log, every method on it, then the files.
pub fn run_study(source: &dyn StudySource, overrides: &StudyOverrides) -> Result<StudyReport> {
    let study = source.study();
    let name = source.name();
    let runs = overrides.runs.unwrap_or(study.runs);
    let seed = overrides.seed.unwrap_or(study.seed);
    if runs == 0 {
        return Err(Error::invalid("--runs", "at least one run is needed"));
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
    let out = overrides
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("results").join(name));
    let hybrid: HybridOptions = study.hybrid.into();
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
            let path = out.join(format!("run-{run_seed}.measurements.jsonl"));
            log.write(&path)?;
            files.push(path);
        }
        let truth = header.true_classes();
        let method_names: Vec<String> = study.methods.iter().map(|m| m.name()).collect();
        let target = match &overrides.recording {
            Some(t) => t.clone(),
            None => RecordingTarget::File(out.join("run-{seed}.rrd")),
        };
        let mut recorder = Recorder::open(&target, name, run_seed, &header, &method_names)?;
        if let Some(r) = &recorder {
            r.floor_plan(&source.floor_plan())?;
        }
        for (i, method) in study.methods.iter().enumerate() {
            let name = method.name();
            bar.set_message(format!("seed {run_seed}: {name}"));
            let context = |e: Error| {
                Error::invalid(format!("run seed {run_seed}, method {name}"), e.to_string())
            };
            let (posterior, rewards) = if method.plans() {
                let observer: &mut dyn StepObserver = match recorder.as_mut() {
                    Some(r) => r,
                    None => &mut (),
                };
                let mut world = source.world(run_seed)?;
                let run = closed_loop(study, world.as_mut(), method, run_seed, observer)
                    .map_err(context)?;
                let path = out.join(format!("run-{run_seed}.{name}.measurements.jsonl"));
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
                    paths.push(crate::plot::Series::line(name.clone(), path));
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
            let path = out.join(format!("run-{run_seed}.{name}.posterior.jsonl"));
            crate::posterior_log::write(&path, &posterior)?;
            files.push(path);
            if r == 0
                && posterior
                    .iter()
                    .all(|s| s.objects.iter().all(|o| o.msde.is_some()))
            {
                let path = out.join(format!("objects-{name}-run-{run_seed}.png"));
                let panels = crate::plot::classification_curves(&posterior)?;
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
            series.push(crate::plot::Series::markers("capture points", floor_plan));
        }
        for trajectory in paths {
            let method = trajectory.label.clone();
            series.push(trajectory);
            // The method's final object estimates with 3σ ellipses, unlabelled
            // so that they take the colour of its trajectory.
            let Some((_, last)) = finals.iter().find(|(m, _)| *m == method) else {
                continue;
            };
            let estimates: Vec<&crate::posterior_log::PosePosterior> = last
                .objects
                .iter()
                .filter_map(|o| o.pose.as_ref())
                .collect();
            series.push(crate::plot::Series::markers(
                "",
                estimates.iter().map(|p| (p.mean[0], p.mean[1])).collect(),
            ));
            for pose in estimates {
                if let Some(e) = crate::record::covariance_ellipse(pose, 3.0, 48) {
                    series.push(crate::plot::Series::outline(
                        e.iter()
                            .map(|p| (f64::from(p[0]), f64::from(p[1])))
                            .collect(),
                    ));
                }
            }
        }
        series.push(crate::plot::Series::markers(
            "objects",
            poses.iter().map(|p| (p.x, p.y)).collect(),
        ));
        // Along each object's front, the direction ψ = 0 (where the
        // simulation models classify best): 2 m on maps of 10 m and more,
        // less in a room.
        let points: Vec<(f64, f64)> = poses.iter().map(|p| (p.x, p.y)).collect();
        let front = 2.0 * crate::plot::map_scale(&points);
        series.push(crate::plot::Series::markers(
            format!("ψ = 0 (front, {front:.1} m)"),
            poses
                .iter()
                .map(|p| (p.x + front * p.yaw.cos(), p.y + front * p.yaw.sin()))
                .collect(),
        ));
        let plot = crate::plot::LinePlot {
            title: format!(
                "{name}: true trajectories and final object estimates (3σ), run seed {seed}"
            ),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            series,
            y_range: None,
        };
        let path = out.join(format!("trajectories-run-{seed}.png"));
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
        let path = out.join(format!("{name}.csv"));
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
    let path = out.join("summary.csv");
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
    let path = out.join("objects.csv");
    write_csv(
        &path,
        "run,step,method,object,true_class,expected_lambda_true,msde,entropy,entropy_dirichlet,jlp_gap",
        &object_rows,
    )?;
    files.push(path);
    let path = out.join("msde.png");
    let panels = summary_plots(name, &summary, runs);
    plot_or_warn(&path, &panels, &mut files, &mut warnings);
    if !first_truth.is_empty() {
        let path = out.join(format!("final-probabilities-run-{seed}.png"));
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

/// Mean MSDE per step and median step time, one curve per method.
fn summary_plots(study: &str, summary: &[SummaryRow], runs: usize) -> [crate::plot::LinePlot; 3] {
    let mut msde: Vec<crate::plot::Series> = Vec::new();
    let mut entropy: Vec<crate::plot::Series> = Vec::new();
    let mut time: Vec<crate::plot::Series> = Vec::new();
    for s in summary {
        if msde.last().is_none_or(|l| l.label != s.method) {
            for list in [&mut msde, &mut entropy, &mut time] {
                list.push(crate::plot::Series::line(s.method.clone(), Vec::new()));
            }
        }
        if let Some(l) = entropy.last_mut() {
            l.points.push((s.step as f64, s.entropy_sum_mean));
        }
        if s.msde_mean.is_finite() {
            if let Some(l) = msde.last_mut() {
                l.points.push((s.step as f64, s.msde_mean));
            }
        }
        if let Some(l) = time.last_mut() {
            l.points.push((s.step as f64, s.step_seconds_median * 1e3));
        }
    }
    let ceiling = msde
        .iter()
        .flat_map(|s| s.points.iter())
        .fold(0.3f64, |a, p| a.max(p.1 * 1.05));
    [
        crate::plot::LinePlot {
            title: format!("{study}: MSDE, mean over objects seen and {runs} run(s)"),
            x_label: "step".into(),
            y_label: "MSDE".into(),
            series: msde,
            y_range: Some((0.0, ceiling)),
        },
        crate::plot::LinePlot {
            title: format!("{study}: ΣH(λ), mean over runs (WEU: Shannon entropy of E(λ))"),
            x_label: "step".into(),
            y_label: "ΣH(λ)".into(),
            series: entropy,
            y_range: None,
        },
        crate::plot::LinePlot {
            title: format!("{study}: time per step (median over runs)"),
            x_label: "step".into(),
            y_label: "ms".into(),
            series: time,
            y_range: None,
        },
    ]
}

/// The objects a log observed at least once.
fn observed_objects(log: &MeasurementLog) -> std::collections::BTreeSet<u32> {
    log.steps
        .iter()
        .flat_map(|s| s.observations.iter().map(|o| o.object))
        .collect()
}

/// E(λ) of the true class ± σ per object at the last step, one series per
/// method; an X at 0 marks an object the method never observed.
fn final_probabilities(
    study: &str,
    finals: &[(String, PosteriorStep)],
    truth: &BTreeMap<u32, usize>,
    observed: &BTreeMap<String, std::collections::BTreeSet<u32>>,
) -> crate::plot::LinePlot {
    let n = finals.len().max(1) as f64;
    let mut series = Vec::new();
    for (i, (name, last)) in finals.iter().enumerate() {
        let offset = (i as f64 - (n - 1.0) / 2.0) * 0.6 / n;
        let seen = observed.get(name);
        let mut points = Vec::new();
        let mut errors = Vec::new();
        let mut unseen = Vec::new();
        for (&id, &c) in truth {
            let estimate = last.objects.iter().find(|o| o.id == id);
            match estimate {
                Some(o) if seen.is_none_or(|s| s.contains(&id)) => {
                    points.push((id as f64 + offset, o.expected_lambda[c]));
                    errors.push(o.lambda_sigmas().get(c).copied().unwrap_or(f64::NAN));
                }
                _ => unseen.push((id as f64 + offset, 0.0)),
            }
        }
        series.push(crate::plot::Series {
            errors: Some(errors),
            ..crate::plot::Series::markers(name.clone(), points)
        });
        if !unseen.is_empty() {
            // Unlabelled: drawn in the method's colour (see plot::Series::outline).
            series.push(crate::plot::Series {
                marker: crate::plot::Marker::Cross,
                ..crate::plot::Series::markers("", unseen)
            });
        }
    }
    crate::plot::LinePlot {
        title: format!(
            "{study}: E(λ) of the true class ± σ at the last step (first run; X: never seen)"
        ),
        x_label: "object".into(),
        y_label: "E(λ_true)".into(),
        series,
        y_range: Some((0.0, 1.05)),
    }
}

/// The final step of every method: MSDE mean ± σ over runs, ΣH(λ), and the
/// median step time over all steps.
pub fn final_table(report: &StudyReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<14} {:>6} {:>20} {:>14} {:>14}",
        "method", "runs", "final MSDE (±σ)", "final ΣH(λ)", "step (ms)"
    );
    let mut methods: Vec<&str> = Vec::new();
    for r in &report.summary {
        if !methods.contains(&r.method.as_str()) {
            methods.push(&r.method);
        }
    }
    for m in methods {
        let rows: Vec<&SummaryRow> = report.summary.iter().filter(|r| r.method == m).collect();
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
