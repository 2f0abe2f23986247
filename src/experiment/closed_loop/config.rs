//! The experiment file: a name, a simulated `[world]` or a replayed `[scene]`,
//! and the `[study]` (runs, seeds, methods), and where a study's runs come
//! from ([`StudySource`]).

use crate::beliefs::hybrid::HybridOptions;
use crate::beliefs::infer::{infer_hybrid, infer_jlp, BeliefForm, HybridMethod, JlpOptions};
use crate::experiment::study::file::{check_name, check_runs};
use crate::io::measurement_log::MeasurementLog;
use crate::io::posterior_log::PosteriorStep;
use crate::math::simplex::lg::Accuracy;
use crate::planning::{Planner, RewardSpec};
use crate::worlds::avd_replay::{AvdScene, SceneWorldConfig};
use crate::worlds::sim::{simulate, Simulation, WorldConfig};
use crate::worlds::ClosedLoopWorld;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The five-object inference study, embedded so that `eusbsp simulate` runs
/// without any file.
pub const DEFAULT_EXPERIMENT: &str =
    include_str!("../../../experiments/sim-inference-five-objects.toml");

/// The most closed-loop steps of a planning run.
pub const MAX_STEPS: usize = 100_000;

/// The embedded default study of `eusbsp run`: planning among nine objects
/// with three overlapping low-uncertainty zones (JLP-BSP against WEU).
pub const DEFAULT_STUDY: &str = include_str!("../../../experiments/sim-planning-multi-object.toml");

/// A simulated experiment file: its name, `[world]` and `[study]`; any other
/// key (a typo such as `[studdy]`) is refused, naming the valid ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Study name; results go to `results/<name>/`.
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub world: WorldConfig,
    /// Runs, seeds and methods of `eusbsp run` (defaults: one run, seed 1, JLP).
    #[serde(default)]
    pub study: StudyConfig,
}

impl ExperimentConfig {
    /// Parses and validates an experiment from TOML text; `origin` names the
    /// source in errors.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self> {
        let config: ExperimentConfig =
            crate::fs::parse_toml(text, origin, "invalid experiment config: ")?;
        check_name(&config.name, origin)?;
        config.world.validate().map_err(|e| e.in_file(origin))?;
        config.study.validate().map_err(|e| e.in_file(origin))?;
        Ok(config)
    }

    /// Reads, parses and validates an experiment file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = crate::fs::read_text(path)?;
        Self::from_toml(&text, path)
    }

    /// The embedded default study ([`DEFAULT_EXPERIMENT`]).
    pub fn embedded_default() -> Result<Self> {
        Self::from_toml(
            DEFAULT_EXPERIMENT,
            Path::new("<embedded sim-inference-five-objects.toml>"),
        )
    }

    /// The embedded default of `eusbsp run` ([`DEFAULT_STUDY`]).
    pub fn embedded_study() -> Result<Self> {
        Self::from_toml(
            DEFAULT_STUDY,
            Path::new("<embedded sim-planning-multi-object.toml>"),
        )
    }
}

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
    pub hybrid: HybridOptions,
    /// Closed-loop steps T of the planning methods.
    #[serde(default = "default_steps")]
    pub steps: usize,
    /// R_max of R1 (6.108).
    #[serde(default = "default_r_max")]
    pub r_max: f64,
    /// The planner of planning methods that name none.
    #[serde(default = "default_planner")]
    pub planner: Planner,
    /// Accuracy of JLP's reported E(λ) and H(λ) (posterior logs, tables,
    /// recordings); each report carries its error and whether it met this.
    #[serde(default)]
    pub report_accuracy: Accuracy,
}

fn default_steps() -> usize {
    20
}
fn default_r_max() -> f64 {
    500.0
}
fn default_planner() -> Planner {
    Planner::default()
}

fn one() -> usize {
    1
}
fn one_u64() -> u64 {
    1
}
fn default_methods() -> Vec<MethodSpec> {
    vec![MethodSpec::inference_only(InferenceSpec::Jlp {
        form: BeliefForm::Smoothing,
    })]
}

impl StudyConfig {
    /// Checks every number a user sets, naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: String, what: &str| Err(Error::invalid(field, what.to_string()));
        check_runs("study.runs", self.runs, self.seed)?;
        if self.steps == 0 && self.methods.iter().any(MethodSpec::plans) {
            return bad(
                "study.steps".into(),
                "planning methods need at least one step",
            );
        }
        if self.steps > MAX_STEPS {
            return crate::error::check_count("study.steps", self.steps, MAX_STEPS);
        }
        if !(self.r_max.is_finite() && self.r_max > 0.0) {
            return bad("study.r_max".into(), "expected a finite number > 0");
        }
        self.hybrid.validate("study.hybrid")?;
        self.report_accuracy.validate("study.report_accuracy")?;
        let mut planners = vec![("study.planner".to_string(), self.planner)];
        for (i, m) in self.methods.iter().enumerate() {
            if let InferenceSpec::Hybrid(HybridMethod::Mh { beliefs: 0 }) = m.inference {
                return bad(format!("study.methods[{i}].beliefs"), "expected at least 1");
            }
            if let Some(PlanSpec {
                planner: Some(p), ..
            }) = m.plan
            {
                planners.push((format!("study.methods[{i}].planner"), p));
            }
        }
        for (field, planner) in planners {
            planner.validate(&field)?;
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
            hybrid: HybridOptions::default(),
            steps: default_steps(),
            r_max: default_r_max(),
            planner: default_planner(),
            report_accuracy: Accuracy::default(),
        }
    }
}

/// How a method infers: JLP in one of its forms, or a hybrid belief (WEU, MH).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InferenceSpec {
    Jlp { form: BeliefForm },
    Hybrid(HybridMethod),
}

/// How a planning method chooses the robot's actions: its reward, and its
/// planner when it is not the study's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanSpec {
    pub reward: RewardSpec,
    pub planner: Option<Planner>,
}

/// One method of a study: an inference and, for a planning method, its plan.
/// Files write it flat, as a [`MethodEntry`] (`{ kind = "jlp-bsp", reward = "r1" }`);
/// a spec is built from an entry or as an inference-only method, so every
/// spec has its file form (the fields are private for that reason).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "MethodEntry", into = "MethodEntry")]
pub struct MethodSpec {
    inference: InferenceSpec,
    /// `None`: the method infers on the study's shared log.
    plan: Option<PlanSpec>,
}

/// A method as written in a study file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum MethodEntry {
    Jlp {
        #[serde(default)]
        form: BeliefForm,
    },
    // `{}`: a struct variant, so that a field that does not apply (say
    // `beliefs`) is refused rather than ignored.
    Weu {},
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

impl From<MethodEntry> for MethodSpec {
    fn from(entry: MethodEntry) -> Self {
        let infer = |inference| MethodSpec {
            inference,
            plan: None,
        };
        let plan = |inference, reward, planner| MethodSpec {
            inference,
            plan: Some(PlanSpec { reward, planner }),
        };
        match entry {
            MethodEntry::Jlp { form } => infer(InferenceSpec::Jlp { form }),
            MethodEntry::Weu {} => infer(InferenceSpec::Hybrid(HybridMethod::Weu)),
            MethodEntry::WeuSingle { member } => {
                infer(InferenceSpec::Hybrid(HybridMethod::WeuSingle { member }))
            }
            MethodEntry::Mh { beliefs } => {
                infer(InferenceSpec::Hybrid(HybridMethod::Mh { beliefs }))
            }
            // Planning predicts on the latest form (Alg. 6.3).
            MethodEntry::JlpBsp { reward, planner } => plan(
                InferenceSpec::Jlp {
                    form: BeliefForm::Latest,
                },
                reward,
                planner,
            ),
            MethodEntry::MhBsp {
                reward,
                beliefs,
                planner,
            } => plan(
                InferenceSpec::Hybrid(HybridMethod::Mh { beliefs }),
                reward,
                planner,
            ),
            MethodEntry::WeuBsp { planner } => plan(
                InferenceSpec::Hybrid(HybridMethod::Weu),
                RewardSpec::R2,
                planner,
            ),
        }
    }
}

impl From<MethodSpec> for MethodEntry {
    fn from(spec: MethodSpec) -> Self {
        match (spec.inference, spec.plan) {
            (InferenceSpec::Jlp { form }, None) => MethodEntry::Jlp { form },
            (InferenceSpec::Hybrid(HybridMethod::Weu), None) => MethodEntry::Weu {},
            (InferenceSpec::Hybrid(HybridMethod::WeuSingle { member }), None) => {
                MethodEntry::WeuSingle { member }
            }
            (InferenceSpec::Hybrid(HybridMethod::Mh { beliefs }), None) => {
                MethodEntry::Mh { beliefs }
            }
            (InferenceSpec::Jlp { .. }, Some(p)) => MethodEntry::JlpBsp {
                reward: p.reward,
                planner: p.planner,
            },
            (InferenceSpec::Hybrid(HybridMethod::Mh { beliefs }), Some(p)) => MethodEntry::MhBsp {
                reward: p.reward,
                beliefs,
                planner: p.planner,
            },
            // Only `weu-bsp` plans with WEU (over R2): no other spec is built.
            (InferenceSpec::Hybrid(_), Some(p)) => MethodEntry::WeuBsp { planner: p.planner },
        }
    }
}

impl MethodSpec {
    /// An inference-only method.
    pub fn inference_only(inference: InferenceSpec) -> Self {
        MethodSpec {
            inference,
            plan: None,
        }
    }

    /// How the method infers.
    pub fn inference(&self) -> InferenceSpec {
        self.inference
    }

    /// How a planning method chooses its actions; `None` for an
    /// inference-only method.
    pub fn plan(&self) -> Option<PlanSpec> {
        self.plan
    }

    /// Whether the method chooses the robot's actions (closed loop).
    pub fn plans(&self) -> bool {
        self.plan.is_some()
    }

    /// The name in results and posterior logs.
    pub fn name(&self) -> String {
        match (self.inference, self.plan) {
            (
                InferenceSpec::Jlp {
                    form: BeliefForm::Smoothing,
                },
                None,
            ) => "jlp".into(),
            (
                InferenceSpec::Jlp {
                    form: BeliefForm::Latest,
                },
                None,
            ) => "jlp-latest".into(),
            (InferenceSpec::Hybrid(method), None) => method.name(),
            (InferenceSpec::Jlp { .. }, Some(p)) => format!("jlp-bsp-{}", p.reward.name()),
            // The thesis' 10 beliefs keep the plain name; others say how many.
            (InferenceSpec::Hybrid(HybridMethod::Mh { beliefs: 10 }), Some(p)) => {
                format!("mh-bsp-{}", p.reward.name())
            }
            (InferenceSpec::Hybrid(HybridMethod::Mh { beliefs }), Some(p)) => {
                format!("mh-bsp-{beliefs}-{}", p.reward.name())
            }
            (InferenceSpec::Hybrid(_), Some(_)) => "weu-r2".into(),
        }
    }

    /// Runs an inference-only method over a log; JLP reports E(λ) and
    /// H(λ) to `report`.
    pub fn infer(
        &self,
        log: &MeasurementLog,
        hybrid: &HybridOptions,
        report: Accuracy,
    ) -> Result<Vec<PosteriorStep>> {
        if log.steps.is_empty() {
            return Err(Error::invalid(
                "log",
                "has a header and no steps: there is nothing to infer",
            ));
        }
        if self.plans() {
            return Err(Error::invalid(
                "method",
                format!(
                    "{} plans its own path: it runs in a study (eusbsp run), not on a log",
                    self.name()
                ),
            ));
        }
        match self.inference {
            InferenceSpec::Jlp { form } => {
                let options = JlpOptions {
                    form,
                    accuracy: report,
                    ..JlpOptions::default()
                };
                let mut posterior = infer_jlp(log, &options)?;
                let name = self.name();
                for step in &mut posterior {
                    step.method.clone_from(&name);
                }
                Ok(posterior)
            }
            InferenceSpec::Hybrid(method) => infer_hybrid(log, method, hybrid),
        }
    }
}

/// A replay experiment file: name, `[scene]`, `[study]` (as in simulation).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct ReplayFile {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub scene: SceneWorldConfig,
    #[serde(default)]
    pub study: StudyConfig,
}

/// A loaded replay experiment: the scene to replay and the study.
pub struct ReplayExperiment {
    pub name: String,
    pub description: String,
    pub scene: AvdScene,
    pub study: StudyConfig,
}

impl ReplayExperiment {
    /// Reads an experiment file with a `[scene]` table and checks it whole.
    pub fn load(path: &Path) -> Result<Self> {
        let file: ReplayFile = crate::fs::read_toml(path)?;
        check_name(&file.name, path)?;
        let scene = AvdScene::load(file.scene, path)?;
        file.study.validate().map_err(|e| e.in_file(path))?;
        Ok(ReplayExperiment {
            name: file.name,
            description: file.description,
            scene,
            study: file.study,
        })
    }
}

impl StudySource for ReplayExperiment {
    fn name(&self) -> &str {
        &self.name
    }
    fn study(&self) -> &StudyConfig {
        &self.study
    }
    fn world(&self, seed: u64) -> Result<Box<dyn ClosedLoopWorld>> {
        Ok(Box::new(self.scene.replay(seed)?))
    }
    fn shared_log(&self, _seed: u64) -> Result<Option<MeasurementLog>> {
        Ok(None)
    }
    fn has_shared_log(&self) -> bool {
        false
    }
    fn floor_plan(&self) -> Vec<(f64, f64)> {
        self.scene.floor_plan()
    }
}

/// Where a study's runs come from: the simulated world of an experiment
/// file, or a replayed AVD scene ([`ReplayExperiment`]).
pub trait StudySource: Sync {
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

/// A borrowed source is a source: a caller keeps its study while running it.
impl<S: StudySource + ?Sized> StudySource for &S {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn study(&self) -> &StudyConfig {
        (**self).study()
    }
    fn world(&self, seed: u64) -> Result<Box<dyn ClosedLoopWorld>> {
        (**self).world(seed)
    }
    fn shared_log(&self, seed: u64) -> Result<Option<MeasurementLog>> {
        (**self).shared_log(seed)
    }
    fn has_shared_log(&self) -> bool {
        (**self).has_shared_log()
    }
    fn floor_plan(&self) -> Vec<(f64, f64)> {
        (**self).floor_plan()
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
        Ok(Box::new(Simulation::new(&self.world, seed)?))
    }
    fn shared_log(&self, seed: u64) -> Result<Option<MeasurementLog>> {
        simulate(&self.world, seed).map(Some)
    }
    fn has_shared_log(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestResult;

    #[test]
    fn bad_configs_name_the_field() -> TestResult {
        let cases = [
            (
                "name = \"sim-inference-five-objects\"",
                "name = \"../escape\"",
                "name \"../escape\"",
            ),
            ("cloud_size = 100\n", "cloud_size = 1\n", "world.cloud_size"),
            (
                "cloud_size = 100\n",
                "cloud_size = 100000000\n",
                "world.cloud_size",
            ),
            (
                "[\"forward*20\"]",
                "[\"forward*18446744073709551615\"]",
                "world.trajectory[0]",
            ),
            (
                "[\"forward*20\"]",
                "[\"forward*2\", \"jump\"]",
                "world.trajectory[1]",
            ),
            (
                "object_sigmas = [1.0, 1.0, 0.1]",
                "object_sigmas = [1.0, 1.0, 0.1], llambda_mean = [0.0, 0.0]",
                "world.prior.llambda_mean",
            ),
            (
                "object_sigmas = [1.0, 1.0, 0.1]",
                "object_sigmas = [1.0, 1.0, 0.1], llambda_cov = [[-1.0]]",
                "world.prior.llambda_cov",
            ),
            (
                "object_sigmas = [1.0, 1.0, 0.1]",
                "object_sigmas = [1.0, 1.0, 0.0]",
                "world.prior.object_sigmas[2]",
            ),
            ("class = 1\n", "class = 2\n", "class 2 out of range"),
            (
                "name = \"sim-equal-cov\"",
                "name = \"sim-mclass\", m = 3",
                "world.classifier_model",
            ),
            ("[world]", "[world]\nbogus = 1", "unknown field"),
        ];
        for (from, to, want) in cases {
            assert!(DEFAULT_EXPERIMENT.contains(from), "fixture lacks {from:?}");
            let text = DEFAULT_EXPERIMENT.replacen(from, to, 1);
            let err = ExperimentConfig::from_toml(&text, Path::new("x.toml"))
                .unwrap_err()
                .to_string();
            assert!(
                err.starts_with("x.toml: ") && err.contains(want),
                "{want:?} not in {err:?}"
            );
        }
        let random = DEFAULT_EXPERIMENT.split("[[world.objects]]").next().ok_or("next() is None")?.to_string()
            + "[world.random_objects]\ncount = 3\nx_range = [-1e308, 1e308]\ny_range = [0.0, 1.0]\n";
        let err = ExperimentConfig::from_toml(&random, Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("world.random_objects.x_range"), "{err}");
        Ok(())
    }
}
