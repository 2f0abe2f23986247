//! The closed loop of a planning method: plan, move, measure, infer, score.
//! It lives here, above `worlds`, because it drives a world.

use crate::beliefs::infer::{BeliefForm, HybridMethod, JlpInference, JlpOptions};
use crate::experiment::closed_loop::config::{InferenceSpec, MethodSpec, StudyConfig};
use crate::io::measurement_log::MeasurementLog;
use crate::io::posterior_log::PosteriorStep;
use crate::math::geometry::Pose2;
use crate::math::simplex::lg::Accuracy;
use crate::planning::{
    decide, HybridContext, HybridPrediction, JlpContext, JlpPrediction, Planner, PlanningBelief,
    PredictionContext, Settlement,
};
use crate::viz::record::{MethodStep, PlanRecord, StepObserver};
use crate::worlds::ClosedLoopWorld;
use crate::{Error, Result};
use std::sync::Arc;

/// A closed-loop run of a planning method: its own measurement log (the
/// path it chose), its posterior, and the reward of the belief after each
/// step.
pub struct ClosedLoop {
    pub log: MeasurementLog,
    pub posterior: Vec<PosteriorStep>,
    pub rewards: Vec<f64>,
    pub actions: Vec<String>,
    /// Whether each step's decision was settled by its rewards' errors.
    pub decisions: Vec<Settlement>,
}

/// An inference a closed loop can plan with.
trait LoopInference {
    type Belief: PlanningBelief;
    /// The current belief, as the planner rolls it forward.
    fn planning_belief(&self) -> Result<Self::Belief>;
    fn step(&mut self, step: &crate::io::measurement_log::Step) -> Result<PosteriorStep>;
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
    fn step(&mut self, step: &crate::io::measurement_log::Step) -> Result<PosteriorStep> {
        self.step += 1;
        self.inference.step(step)
    }
}

struct HybridLoop {
    inference: crate::beliefs::infer::HybridInference,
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
    fn step(&mut self, step: &crate::io::measurement_log::Step) -> Result<PosteriorStep> {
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
    let Some(plan) = method.plan() else {
        return Err(Error::invalid(
            "method",
            format!("{} does not plan", method.name()),
        ));
    };
    let planner = plan.planner.unwrap_or(study.planner);
    let reward = plan.reward.build(study.r_max);
    let header = world.header().clone();
    let objects: Vec<u32> = header.prior.objects.iter().map(|o| o.id).collect();
    let settings = LoopSettings {
        steps: study.steps,
        reward: reward.as_ref(),
        planner,
        seed,
        name: method.name(),
    };
    match method.inference() {
        // JLP-BSP predicts on the latest form (Alg. 6.3).
        InferenceSpec::Jlp { .. } => {
            let options = JlpOptions {
                form: BeliefForm::Latest,
                accuracy: study.report_accuracy,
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
        InferenceSpec::Hybrid(hybrid_method) => {
            let model: Arc<dyn crate::models::ClassifierUncertaintyModel> = Arc::from(
                header
                    .classifier_model
                    .build_for(header.classes.len(), "classifier_model")?,
            );
            let inference =
                crate::beliefs::infer::HybridInference::new(&header, hybrid_method, &study.hybrid)?;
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
                shared: PredictionContext::new(
                    model,
                    world.camera(),
                    &header.noise,
                    llambda0,
                    llambda0_cov,
                ),
                cloud_size: world.cloud_size(),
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

/// What a closed loop runs with, whichever the inference.
struct LoopSettings<'a> {
    steps: usize,
    reward: &'a dyn crate::planning::Reward,
    planner: Planner,
    seed: u64,
    name: String,
}

/// The loop itself: plan, move, measure, infer, score.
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
        decisions: Vec::new(),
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
        let value = reward
            .reward(
                &inference.planning_belief()?.class_posteriors()?,
                Accuracy::PLANNING,
            )
            .value;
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
                errors: &decision.errors,
                settlement: decision.settlement.name(),
                chosen: decision.action,
            }),
        })?;
        robot = Pose2::from(posterior.robot.mean);
        out.rewards.push(value);
        out.actions.push(action.clone());
        out.decisions.push(decision.settlement);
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
