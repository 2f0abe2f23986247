//! Belief space planning (thesis Sec. 6.4): for a candidate action the
//! robot predicts its future measurements from the classifier uncertainty
//! model and the belief, predicts the future belief, and scores it with a
//! reward over the objects' class posteriors.
//!
//! - [`PlanningBelief`]: what a method's belief must offer a planner —
//!   sampled prediction of the next belief under a motion, and the class
//!   posteriors a reward reads. [`JlpPrediction`] implements it for JLP
//!   (Alg. 6.3) on the latest-form Gaussian, with linearised updates.
//! - [`Reward`]: R1 (6.108) and R2 (6.109); users can add their own.
//! - [`Planner`]: exhaustive myopic search and Monte-Carlo tree search (UCT,
//!   horizon L, N_s sampled measurement sets per action node, a budget of
//!   simulations), maximising the expected cumulative reward (Alg. 6.2/6.4).

use crate::classifier_model::ClassifierUncertaintyModel;
use crate::geometry::{relative_pose, Pose2, Viewpoint};
use crate::graph::belief::GaussianBelief;
use crate::graph::factors::RelativePose;
use crate::graph::{FactorGraph, Key, Solver, SolverOptions, Value, Values};
use crate::jlp::JlpFactor;
use crate::simplex::lg::LogisticGaussian;
use crate::simplex::{inverse_logit, shannon_entropy};
use crate::world::CameraConfig;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

/// An object's class posterior as a reward sees it.
pub trait ClassPosterior {
    /// E(λ).
    fn expected_lambda(&self) -> Vec<f64>;
    /// H(λ): the differential entropy of b[λ] (Lemma 6.4.1 for a
    /// logistic-Gaussian), or the Shannon entropy of a categorical belief,
    /// which has no spread over λ.
    fn entropy(&self) -> f64;
}

impl ClassPosterior for LogisticGaussian {
    fn expected_lambda(&self) -> Vec<f64> {
        LogisticGaussian::expected_lambda(self)
    }
    fn entropy(&self) -> f64 {
        LogisticGaussian::entropy(self)
    }
}

/// A class posterior without epistemic spread (WEU): the class marginal.
#[derive(Debug, Clone, PartialEq)]
pub struct Categorical(pub Vec<f64>);

impl ClassPosterior for Categorical {
    fn expected_lambda(&self) -> Vec<f64> {
        self.0.clone()
    }
    fn entropy(&self) -> f64 {
        shannon_entropy(&self.0)
    }
}

/// A reward over the class posteriors of the objects seen so far.
pub trait Reward: Send + Sync {
    fn name(&self) -> String;
    fn reward(&self, objects: &[Box<dyn ClassPosterior>]) -> f64;
}

/// R1 (6.108): Σ_o min(−H(λ^o), R_max).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct R1 {
    pub r_max: f64,
}

impl Reward for R1 {
    fn name(&self) -> String {
        "r1".into()
    }
    fn reward(&self, objects: &[Box<dyn ClassPosterior>]) -> f64 {
        // NaN stays NaN (f64::min would return R_max for it).
        objects
            .iter()
            .map(|o| {
                let v = -o.entropy();
                if v.is_nan() {
                    v
                } else {
                    v.min(self.r_max)
                }
            })
            .sum()
    }
}

/// R2 (6.109): −Σ_o H(E(λ^o)), the Shannon entropy of the expected class
/// vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct R2;

impl Reward for R2 {
    fn name(&self) -> String {
        "r2".into()
    }
    fn reward(&self, objects: &[Box<dyn ClassPosterior>]) -> f64 {
        objects
            .iter()
            .map(|o| -shannon_entropy(&o.expected_lambda()))
            .sum()
    }
}

/// A reward named in a config.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RewardSpec {
    R1,
    R2,
}

impl RewardSpec {
    pub fn build(self, r_max: f64) -> Box<dyn Reward> {
        match self {
            RewardSpec::R1 => Box::new(R1 { r_max }),
            RewardSpec::R2 => Box::new(R2),
        }
    }
}

/// A belief a planner can roll forward.
pub trait PlanningBelief: Sized + Send + Sync {
    /// The belief after `motion` with measurements sampled from the belief
    /// itself and the classifier uncertainty model.
    fn predict(&self, motion: &Pose2, rng: &mut dyn Rng) -> Result<Self>;
    /// The class posteriors of every object of the map, the objects not
    /// seen yet at their prior: a reward must not gain by looking away.
    fn class_posteriors(&self) -> Result<Vec<Box<dyn ClassPosterior>>>;
    /// The motions available from this belief, when they depend on where
    /// it is (the moves of an image-graph node, for AVD); `None`: the
    /// planner's whole action set (the simulation's motion primitives).
    fn available_actions(&self) -> Option<Vec<Pose2>> {
        None
    }
}

/// What JLP prediction needs besides the belief.
pub struct JlpContext {
    pub model: Arc<dyn ClassifierUncertaintyModel>,
    pub camera: CameraConfig,
    pub motion_sigmas: [f64; 3],
    pub geometric_sigmas: [f64; 3],
    pub llambda0: DVector<f64>,
    pub llambda0_cov: DMatrix<f64>,
    pub epsilon: f64,
    /// Gauss–Newton iterations of a predicted update: 1 is the plain
    /// linearised update (l-λ within ~1.4 % of the converged re-solve in
    /// the tests), 2 relinearises once (within 6e-5).
    pub iterations: usize,
}

impl JlpContext {
    /// The model and l-λ prior of `inference`, with the log's noise and
    /// the world's camera.
    pub fn of(
        inference: &crate::infer::JlpInference,
        noise: &crate::measurement_log::Noise,
        camera: CameraConfig,
        epsilon: f64,
        iterations: usize,
    ) -> Self {
        let (llambda0, llambda0_cov) = inference.llambda_prior();
        Self {
            model: inference.model().clone(),
            camera,
            motion_sigmas: noise.motion_sigmas,
            geometric_sigmas: noise.geometric_sigmas,
            llambda0: llambda0.clone(),
            llambda0_cov: llambda0_cov.clone(),
            epsilon,
            iterations,
        }
    }
}

/// JLP's belief for planning (Alg. 6.3): the latest-form Gaussian over the
/// robot pose x_k, the object poses and each seen object's latest l-λ.
#[derive(Clone)]
pub struct JlpPrediction {
    pub belief: GaussianBelief,
    /// Each seen object's latest l-λ key.
    pub llambda: BTreeMap<u32, Key>,
    /// The index k of the current robot pose.
    pub step: u32,
    /// The object ids of the belief's object poses.
    pub objects: Vec<u32>,
    pub context: Arc<JlpContext>,
}

fn sample_normal(cov: &DMatrix<f64>, rng: &mut dyn Rng) -> Result<DVector<f64>> {
    let l = cov
        .clone()
        .cholesky()
        .ok_or_else(|| Error::invalid("planning", "a marginal is not positive definite"))?
        .l();
    let z = DVector::from_fn(cov.nrows(), |_, _| StandardNormal.sample(&mut *rng));
    Ok(l * z)
}

fn noisy(pose: &Pose2, sigmas: &[f64; 3], rng: &mut dyn Rng) -> Pose2 {
    let mut d = [0.0; 3];
    for (v, s) in d.iter_mut().zip(sigmas) {
        let z: f64 = StandardNormal.sample(&mut *rng);
        *v = s * z;
    }
    pose.retract(&d)
}

impl JlpPrediction {
    /// The current belief of a latest-form `inference` after `step` steps,
    /// over the map's `objects`.
    pub fn current(
        inference: &crate::infer::JlpInference,
        step: u32,
        objects: Vec<u32>,
        context: Arc<JlpContext>,
    ) -> Result<Self> {
        let (belief, llambda) = inference
            .latest_belief()
            .ok_or_else(|| Error::invalid("planning", "JLP-BSP needs the latest form"))?;
        Ok(Self {
            belief: belief.clone(),
            llambda,
            step,
            objects,
            context,
        })
    }

    /// One draw of the world from the belief: the robot pose, every object
    /// pose (jointly), and the class of each object from Cat(E(λ^o)) (6.74)
    /// — drawn as c ~ Cat(softmax(l-λ)) with l-λ sampled from its marginal,
    /// which has the same law.
    fn sample_world(&self, rng: &mut dyn Rng) -> Result<(Pose2, Vec<Pose2>, Vec<usize>)> {
        let robot = Key::Robot(self.step);
        let mut keys = vec![robot];
        keys.extend(self.objects.iter().map(|&o| Key::Object(o)));
        let joint = self.belief.joint_marginal(&keys)?;
        let d = sample_normal(&joint, rng)?;
        let values = self.belief.values();
        let x = values.pose(robot)?.retract(&[d[0], d[1], d[2]]);
        let mut poses = Vec::with_capacity(self.objects.len());
        let mut classes = Vec::with_capacity(self.objects.len());
        for (i, &o) in self.objects.iter().enumerate() {
            let s = 3 + 3 * i;
            poses.push(
                values
                    .pose(Key::Object(o))?
                    .retract(&[d[s], d[s + 1], d[s + 2]]),
            );
            let (mean, cov) = match self.llambda.get(&o) {
                Some(&k) => (values.vector(k)?.clone(), self.belief.marginal(k)?),
                None => (
                    self.context.llambda0.clone(),
                    self.context.llambda0_cov.clone(),
                ),
            };
            let ll = mean + sample_normal(&cov, rng)?;
            let class = sample_categorical(&inverse_logit(ll.as_slice()), rng);
            classes.push(class);
        }
        Ok((x, poses, classes))
    }
}

impl PlanningBelief for JlpPrediction {
    fn predict(&self, motion: &Pose2, rng: &mut dyn Rng) -> Result<Self> {
        let ctx = &self.context;
        let (x, poses, classes) = self.sample_world(rng)?;
        let moved = x.compose(&noisy(motion, &ctx.motion_sigmas, rng));
        let (k0, k1) = (Key::Robot(self.step), Key::Robot(self.step + 1));
        let mut next = self.clone();
        let mut factors = FactorGraph::new();
        let mut new = Values::new();
        let mut old = vec![k0];
        let guess = self.belief.values().pose(k0)?.compose(motion);
        new.insert(k1, Value::Pose(guess));
        factors.add(RelativePose::new(k0, k1, *motion, ctx.motion_sigmas));
        for ((&o, pose), &class) in self.objects.iter().zip(&poses).zip(&classes) {
            if !ctx.camera.sees(&moved, pose) {
                continue;
            }
            let z = noisy(&moved.between(pose), &ctx.geometric_sigmas, rng);
            factors.add(RelativePose::new(
                k1,
                Key::Object(o),
                z,
                ctx.geometric_sigmas,
            ));
            // The predicted cloud statistics: h_c and Σ_c at the viewpoint.
            let vp = Viewpoint::from_relative_pose(&relative_pose(pose, &moved), 0.0);
            let lik = ctx.model.likelihood(class, &vp)?;
            let previous = match next.llambda.get(&o) {
                Some(&k) => k,
                None => {
                    let k = Key::Llambda {
                        object: o,
                        version: 0,
                    };
                    next.belief.add_independent(
                        k,
                        Value::Vector(ctx.llambda0.clone()),
                        &ctx.llambda0_cov,
                    )?;
                    k
                }
            };
            let Key::Llambda { version, .. } = previous else {
                return Err(Error::invalid("planning", "an l-λ key is expected"));
            };
            let current = Key::Llambda {
                object: o,
                version: version + 1,
            };
            let factor = JlpFactor::new(
                [current, previous, k1, Key::Object(o)],
                lik.mean,
                lik.cov,
                ctx.model.clone(),
                ctx.epsilon,
            )?;
            let vp_guess = Viewpoint::from_relative_pose(
                &relative_pose(&self.belief.values().pose(Key::Object(o))?, &guess),
                0.0,
            );
            let (increment, _) = factor.increment(&vp_guess)?;
            new.insert(
                current,
                Value::Vector(next.belief.values().vector(previous)? + increment),
            );
            factors.add(factor);
            old.push(previous);
            next.llambda.insert(o, current);
        }
        let mut solver = Solver::new(SolverOptions {
            max_iterations: ctx.iterations.max(1),
            ..SolverOptions::default()
        });
        next.belief.update(factors, new, &old, &mut solver)?;
        next.step += 1;
        Ok(next)
    }

    fn class_posteriors(&self) -> Result<Vec<Box<dyn ClassPosterior>>> {
        let values = self.belief.values();
        let prior = || {
            LogisticGaussian::new(
                self.context.llambda0.iter().copied().collect(),
                self.context.llambda0_cov.clone(),
            )
        };
        self.objects
            .iter()
            .map(|o| {
                let lg = match self.llambda.get(o) {
                    Some(&k) => LogisticGaussian::new(
                        values.vector(k)?.iter().copied().collect(),
                        self.belief.marginal(k)?,
                    )?,
                    None => prior()?,
                };
                Ok(Box::new(lg.for_planning()) as Box<dyn ClassPosterior>)
            })
            .collect()
    }
}

/// What hybrid-belief prediction needs besides the beliefs.
pub struct HybridContext {
    pub model: Arc<dyn ClassifierUncertaintyModel>,
    /// The prior N(l-λ₀) that scores objects not seen yet: MH's particles
    /// of an unseen object all sit at the class prior, whose fit would have
    /// no spread at all.
    pub llambda0: DVector<f64>,
    pub llambda0_cov: DMatrix<f64>,
    pub camera: CameraConfig,
    pub motion_sigmas: [f64; 3],
    pub geometric_sigmas: [f64; 3],
    /// |W|: WEU is fed the logit mean of a cloud of |W| draws, whose law
    /// under the model is N(h_c, Σ_c/|W|); MH's beliefs each get one draw.
    pub cloud_size: usize,
}

/// WEU's (one belief) or MH's (|W| beliefs) belief for planning (Alg. 6.1):
/// a sampled belief w, component C, poses and classes give each visible
/// object a predicted vector per belief — for MH a predicted cloud of |W|
/// draws lγ ~ N(h_c(x_rel), Σ_c(x_rel)), belief w fed member w; for WEU
/// the law of the cloud's logit mean it is fed, N(h_c, Σ_c/|W|).
#[derive(Clone)]
pub struct HybridPrediction {
    pub beliefs: Vec<crate::hybrid::HybridBelief>,
    pub objects: Vec<u32>,
    pub context: Arc<HybridContext>,
}

/// MH's class posterior: the particles λ_w; H(λ) from a logistic-Gaussian
/// fit of them.
pub struct Particles(pub Vec<Vec<f64>>);

impl ClassPosterior for Particles {
    fn expected_lambda(&self) -> Vec<f64> {
        let m = self.0.first().map_or(0, Vec::len);
        let n = self.0.len().max(1) as f64;
        (0..m)
            .map(|c| self.0.iter().map(|p| p[c]).sum::<f64>() / n)
            .collect()
    }
    fn entropy(&self) -> f64 {
        crate::infer::particle_lg_fit(&self.0)
            .map(|lg| lg.for_planning().entropy())
            .unwrap_or(f64::NAN)
    }
}

impl PlanningBelief for HybridPrediction {
    fn predict(&self, motion: &Pose2, rng: &mut dyn Rng) -> Result<Self> {
        use crate::hybrid::SemanticObservation;
        let ctx = &self.context;
        let w = rng.random_range(0..self.beliefs.len());
        let hybrid = &self.beliefs[w];
        let (classes, belief) = hybrid.sample_component(rng);
        let robot = Key::Robot(hybrid.step_index());
        let mut keys = vec![robot];
        keys.extend(self.objects.iter().map(|&o| Key::Object(o)));
        let d = sample_normal(&belief.joint_marginal(&keys)?, rng)?;
        let values = belief.values();
        let x = values.pose(robot)?.retract(&[d[0], d[1], d[2]]);
        let moved = x.compose(&noisy(motion, &ctx.motion_sigmas, rng));
        let prior = hybrid.class_prior();
        let mut fed: Vec<Vec<SemanticObservation>> = vec![Vec::new(); self.beliefs.len()];
        for (i, &o) in self.objects.iter().enumerate() {
            let s = 3 + 3 * i;
            let pose = values
                .pose(Key::Object(o))?
                .retract(&[d[s], d[s + 1], d[s + 2]]);
            if !ctx.camera.sees(&moved, &pose) {
                continue;
            }
            let class = match classes.get(&o) {
                Some(&c) => c,
                None => sample_categorical(&prior, rng),
            };
            let z = noisy(&moved.between(&pose), &ctx.geometric_sigmas, rng);
            let vp = Viewpoint::from_relative_pose(&relative_pose(&pose, &moved), 0.0);
            let lik = ctx.model.likelihood(class, &vp)?;
            let spread = if fed.len() == 1 {
                lik.cov / ctx.cloud_size.max(1) as f64
            } else {
                lik.cov
            };
            for observations in fed.iter_mut() {
                observations.push(SemanticObservation {
                    object: o,
                    relative_pose: z,
                    llambda_gamma: &lik.mean + sample_normal(&spread, rng)?,
                });
            }
        }
        let mut next = self.clone();
        for (belief, observations) in next.beliefs.iter_mut().zip(&fed) {
            belief.step(
                *motion,
                ctx.motion_sigmas,
                ctx.geometric_sigmas,
                observations,
            )?;
        }
        Ok(next)
    }

    fn class_posteriors(&self) -> Result<Vec<Box<dyn ClassPosterior>>> {
        self.objects
            .iter()
            .map(|&o| {
                let particles: Vec<Vec<f64>> = self
                    .beliefs
                    .iter()
                    .filter_map(|b| b.class_marginal(o))
                    .collect();
                Ok(match particles.len() {
                    0 if self.beliefs.len() == 1 => {
                        Box::new(Categorical(self.beliefs[0].class_prior()))
                            as Box<dyn ClassPosterior>
                    }
                    0 => Box::new(
                        LogisticGaussian::new(
                            self.context.llambda0.iter().copied().collect(),
                            self.context.llambda0_cov.clone(),
                        )?
                        .for_planning(),
                    ),
                    1 => Box::new(Categorical(particles[0].clone())),
                    _ => Box::new(Particles(particles)),
                })
            })
            .collect()
    }
}

/// A draw from Cat(p).
fn sample_categorical(p: &[f64], rng: &mut dyn Rng) -> usize {
    let u: f64 = rng.random();
    let mut acc = 0.0;
    for (c, v) in p.iter().enumerate() {
        acc += v;
        if u < acc {
            return c;
        }
    }
    p.len() - 1
}

/// A planner as configured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Planner {
    /// Every action once, `samples` predicted measurement sets each.
    Myopic {
        #[serde(default = "default_samples")]
        samples: usize,
    },
    /// UCT over action sequences of length `horizon`.
    Mcts {
        #[serde(default = "default_horizon")]
        horizon: usize,
        /// N_s: sampled measurement sets per action node.
        #[serde(default = "default_samples")]
        samples: usize,
        /// Simulations (root-to-horizon rollouts) per decision.
        #[serde(default = "default_simulations")]
        simulations: usize,
        /// UCT constant, on returns normalised to [0, 1].
        #[serde(default = "default_exploration")]
        exploration: f64,
    },
}

fn default_samples() -> usize {
    5
}
fn default_horizon() -> usize {
    10
}
fn default_simulations() -> usize {
    1000
}
fn default_exploration() -> f64 {
    std::f64::consts::SQRT_2
}

/// A decision: the chosen action and the value estimated for each.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    pub action: usize,
    /// Expected cumulative reward per action (NaN where never tried).
    pub values: Vec<f64>,
}

/// Picks the action that maximises the expected cumulative reward from
/// `belief`: an index into the belief's available actions, or into
/// `actions` when the belief has none of its own.
pub fn decide<B: PlanningBelief>(
    belief: &B,
    actions: &[Pose2],
    reward: &dyn Reward,
    planner: &Planner,
    rng: &mut dyn Rng,
) -> Result<Decision> {
    let own = belief.available_actions();
    let root_actions: &[Pose2] = own.as_deref().unwrap_or(actions);
    if root_actions.is_empty() {
        return Err(Error::invalid("planning", "the action set is empty"));
    }
    match *planner {
        Planner::Myopic { samples } => {
            let mut values = Vec::with_capacity(root_actions.len());
            for motion in root_actions {
                let mut total = 0.0;
                for _ in 0..samples.max(1) {
                    let next = belief.predict(motion, rng)?;
                    total += finite_reward(reward, &next)?;
                }
                values.push(total / samples.max(1) as f64);
            }
            Ok(Decision {
                action: argmax(&values),
                values,
            })
        }
        Planner::Mcts {
            horizon,
            samples,
            simulations,
            exploration,
        } => {
            let mut tree = Tree {
                default: actions,
                reward,
                horizon: horizon.max(1),
                samples: samples.max(1),
                exploration,
                ranges: vec![(f64::INFINITY, f64::NEG_INFINITY); horizon.max(1)],
            };
            let mut root = Node::new(root_actions.to_vec());
            for _ in 0..simulations.max(1) {
                tree.simulate(&mut root, belief, 0, rng)?;
            }
            let values: Vec<f64> = root
                .children
                .iter()
                .map(|a| {
                    if a.visits == 0 {
                        f64::NAN
                    } else {
                        a.total / a.visits as f64
                    }
                })
                .collect();
            Ok(Decision {
                action: argmax(&values),
                values,
            })
        }
    }
}

/// The reward of a predicted belief; an error if it is not finite (a
/// failed fit or entropy would otherwise steer the search).
fn finite_reward<B: PlanningBelief>(reward: &dyn Reward, belief: &B) -> Result<f64> {
    let r = reward.reward(&belief.class_posteriors()?);
    if r.is_finite() {
        Ok(r)
    } else {
        Err(Error::invalid(
            "planning",
            format!("the reward {} of a predicted belief is {r}", reward.name()),
        ))
    }
}

/// Index of the largest finite value (the first on ties).
fn argmax(values: &[f64]) -> usize {
    let mut best = 0;
    for (i, v) in values.iter().enumerate() {
        if v.is_finite() && (!values[best].is_finite() || *v > values[best]) {
            best = i;
        }
    }
    best
}

struct Node<B> {
    visits: u32,
    /// The motions available at this node, one child each.
    actions: Vec<Pose2>,
    children: Vec<ActionNode<B>>,
}

struct ActionNode<B> {
    visits: u32,
    total: f64,
    /// (reward of the step, belief after it, its subtree).
    outcomes: Vec<(f64, B, Node<B>)>,
}

impl<B> Node<B> {
    fn new(actions: Vec<Pose2>) -> Self {
        Self {
            visits: 0,
            children: actions
                .iter()
                .map(|_| ActionNode {
                    visits: 0,
                    total: 0.0,
                    outcomes: Vec::new(),
                })
                .collect(),
            actions,
        }
    }
}

struct Tree<'a> {
    /// The action set of beliefs without their own.
    default: &'a [Pose2],
    reward: &'a dyn Reward,
    horizon: usize,
    samples: usize,
    exploration: f64,
    /// Range of the returns seen at each depth, to normalise UCT's
    /// exploitation term (returns from depth d span L − d steps).
    ranges: Vec<(f64, f64)>,
}

impl Tree<'_> {
    fn actions_of<B: PlanningBelief>(&self, belief: &B) -> Vec<Pose2> {
        belief
            .available_actions()
            .unwrap_or_else(|| self.default.to_vec())
    }

    /// One simulation from `node` (holding `belief`) at `depth`; returns
    /// the cumulative reward to the horizon.
    fn simulate<B: PlanningBelief>(
        &mut self,
        node: &mut Node<B>,
        belief: &B,
        depth: usize,
        rng: &mut dyn Rng,
    ) -> Result<f64> {
        if depth >= self.horizon || node.actions.is_empty() {
            return Ok(0.0);
        }
        let a = self.select(node, depth);
        let value = if node.children[a].outcomes.len() < self.samples {
            let next = belief.predict(&node.actions[a], rng)?;
            let r = finite_reward(self.reward, &next)?;
            let rest = self.rollout(&next, depth + 1, rng)?;
            let child = Node::new(self.actions_of(&next));
            node.children[a].outcomes.push((r, next, child));
            r + rest
        } else {
            let i = rng.random_range(0..node.children[a].outcomes.len());
            let (r, next, child) = &mut node.children[a].outcomes[i];
            let r = *r;
            r + self.simulate(child, next, depth + 1, rng)?
        };
        node.visits += 1;
        node.children[a].visits += 1;
        node.children[a].total += value;
        let range = &mut self.ranges[depth];
        *range = (range.0.min(value), range.1.max(value));
        Ok(value)
    }

    /// UCT: an untried action first, else the largest normalised mean
    /// plus c·√(ln N / n_a).
    fn select<B>(&self, node: &Node<B>, depth: usize) -> usize {
        if let Some(a) = node.children.iter().position(|c| c.visits == 0) {
            return a;
        }
        let (low, high) = self.ranges[depth];
        let span = (high - low).max(1e-12);
        let ln_n = (node.visits.max(1) as f64).ln();
        let score = |c: &ActionNode<B>| {
            let mean = (c.total / c.visits as f64 - low) / span;
            mean + self.exploration * (ln_n / c.visits as f64).sqrt()
        };
        let mut best = 0;
        for (i, c) in node.children.iter().enumerate() {
            if score(c) > score(&node.children[best]) {
                best = i;
            }
        }
        best
    }

    /// Random actions to the horizon, summing the predicted rewards.
    fn rollout<B: PlanningBelief>(
        &self,
        belief: &B,
        depth: usize,
        rng: &mut dyn Rng,
    ) -> Result<f64> {
        let mut total = 0.0;
        let mut current: Option<B> = None;
        for _ in depth..self.horizon {
            let from = current.as_ref().unwrap_or(belief);
            let actions = self.actions_of(from);
            if actions.is_empty() {
                break;
            }
            let a = rng.random_range(0..actions.len());
            let next = from.predict(&actions[a], rng)?;
            total += finite_reward(self.reward, &next)?;
            current = Some(next);
        }
        Ok(total)
    }
}

#[cfg(test)]
mod tests {
    type TestResult = std::result::Result<(), Box<dyn std::error::Error>>;

    use super::*;
    use rand::SeedableRng;

    /// ∫ f(x) N(x; μ, s²) dx by the trapezoid rule on ±12 s (error far
    /// below the tolerances used).
    fn expect_1d(mu: f64, s: f64, f: impl Fn(f64) -> f64) -> f64 {
        let n = 200_000;
        let (a, b) = (mu - 12.0 * s, mu + 12.0 * s);
        let h = (b - a) / n as f64;
        (0..=n)
            .map(|i| {
                let x = a + i as f64 * h;
                let w = if i == 0 || i == n { 0.5 } else { 1.0 };
                let z = (x - mu) / s;
                w * f(x) * (-0.5 * z * z).exp() / (s * (2.0 * std::f64::consts::PI).sqrt())
            })
            .sum::<f64>()
            * h
    }

    #[test]
    fn rewards_by_hand_on_two_classes() -> TestResult {
        // R2 of a categorical belief: −H(p).
        let p = Categorical(vec![0.8, 0.2]);
        let by_hand = 0.8 * 0.8f64.ln() + 0.2 * 0.2f64.ln();
        let objects: Vec<Box<dyn ClassPosterior>> = vec![Box::new(p.clone())];
        assert!((R2.reward(&objects) - by_hand).abs() < 1e-15);
        // A logistic-Gaussian, m = 2: H(λ) = H(lλ) + E(lλ) − 2 E ln(1 + e^{lλ}),
        // E(λ_0) = E[σ(lλ)], by dense quadrature here.
        let (mu, var): (f64, f64) = (1.0, 0.5);
        let s = var.sqrt();
        let h_logit = 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E * var).ln();
        let e_lse = expect_1d(mu, s, |x| (1.0 + x.exp()).ln());
        let h = h_logit + mu - 2.0 * e_lse;
        let e0 = expect_1d(mu, s, |x| 1.0 / (1.0 + (-x).exp()));
        let lg = LogisticGaussian::new(vec![mu], DMatrix::from_element(1, 1, var))?;
        let objects: Vec<Box<dyn ClassPosterior>> = vec![Box::new(lg.clone()), Box::new(lg)];
        let r1 = R1 { r_max: 500.0 }.reward(&objects);
        assert!((r1 - 2.0 * (-h)).abs() < 1e-7, "{r1} vs {}", -2.0 * h);
        let r2 = R2.reward(&objects);
        let h_mean = -(e0 * e0.ln() + (1.0 - e0) * (1.0 - e0).ln());
        assert!(
            (r2 + 2.0 * h_mean).abs() < 1e-7,
            "{r2} vs {}",
            -2.0 * h_mean
        );
        // The cap R_max.
        assert!((R1 { r_max: 0.1 }.reward(&objects) - 0.2).abs() < 1e-15);
        assert_eq!(RewardSpec::R1.build(3.0).name(), "r1");
        Ok(())
    }

    /// c ~ Cat(softmax(l-λ)) with l-λ sampled has the law Cat(E(λ)).
    #[test]
    fn sampled_classes_follow_the_expected_lambda() -> TestResult {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let lg = LogisticGaussian::new(vec![0.7], DMatrix::from_element(1, 1, 2.0))?;
        let e0 = lg.expected_lambda()[0];
        let n = 40_000;
        let mut zeros = 0;
        for _ in 0..n {
            let ll = DVector::from_element(1, 0.7)
                + sample_normal(&DMatrix::from_element(1, 1, 2.0), &mut rng)?;
            if sample_categorical(&inverse_logit(ll.as_slice()), &mut rng) == 0 {
                zeros += 1;
            }
        }
        let freq = zeros as f64 / n as f64;
        let se = (e0 * (1.0 - e0) / n as f64).sqrt();
        assert!((freq - e0).abs() < 4.0 * se, "{freq} vs {e0} ± {se}");
        Ok(())
    }

    /// Predicted vectors lγ ~ N(h_c, Σ_c) (WEU, MH): sample moments of the
    /// model's likelihood at a viewpoint, m = 3.
    #[test]
    fn predicted_vectors_have_the_model_moments() -> TestResult {
        let model = crate::classifier_model::SimMClass::new(3)?;
        let vp = Viewpoint {
            psi: 0.4,
            theta: 0.0,
        };
        let lik = model.likelihood(1, &vp)?;
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        let n = 50_000;
        let draws: Vec<DVector<f64>> = (0..n)
            .map(|_| Ok(&lik.mean + sample_normal(&lik.cov, &mut rng)?))
            .collect::<Result<_>>()?;
        let mean = draws.iter().fold(DVector::zeros(2), |a, x| a + x) / n as f64;
        let cov = draws.iter().fold(DMatrix::zeros(2, 2), |a, x| {
            a + (x - &mean) * (x - &mean).transpose()
        }) / (n - 1) as f64;
        for i in 0..2 {
            let se = (lik.cov[(i, i)] / n as f64).sqrt();
            assert!(
                (mean[i] - lik.mean[i]).abs() < 4.0 * se,
                "mean {mean} vs {}",
                lik.mean
            );
            for j in 0..2 {
                let se = ((lik.cov[(i, i)] * lik.cov[(j, j)] + lik.cov[(i, j)].powi(2)) / n as f64)
                    .sqrt();
                assert!(
                    (cov[(i, j)] - lik.cov[(i, j)]).abs() < 4.0 * se,
                    "cov {cov} vs {}",
                    lik.cov
                );
            }
        }
        Ok(())
    }

    /// A belief 6 steps into the five-object study, for prediction tests.
    fn jlp_state(
        iterations: usize,
    ) -> std::result::Result<JlpPrediction, Box<dyn std::error::Error>> {
        use crate::infer::{BeliefForm, JlpInference, JlpOptions};
        let config = crate::world::ExperimentConfig::embedded_default()?;
        let log = crate::world::simulate(&config, 3)?;
        let options = JlpOptions {
            form: BeliefForm::Latest,
            ..JlpOptions::default()
        };
        let mut inference = JlpInference::new(&log.header, &options)?;
        for step in &log.steps[..6] {
            inference.step(step)?;
        }
        let context = JlpContext::of(
            &inference,
            &log.header.noise,
            config.world.camera,
            options.epsilon,
            iterations,
        );
        let objects = log.header.prior.objects.iter().map(|o| o.id).collect();
        Ok(JlpPrediction::current(
            &inference,
            6,
            objects,
            Arc::new(context),
        )?)
    }

    /// Sampled worlds follow the belief: object i's sampled pose averages
    /// to the mean of `Key::Object(objects[i])` (the joint sample is
    /// stacked robot first, then the objects in order).
    #[test]
    fn sampled_worlds_follow_the_belief() -> TestResult {
        let state = jlp_state(2)?;
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let n = 4000;
        let mut sums = vec![[0.0; 2]; state.objects.len()];
        let mut robot = [0.0; 2];
        for _ in 0..n {
            let (x, poses, _) = state.sample_world(&mut rng)?;
            robot[0] += x.x / n as f64;
            robot[1] += x.y / n as f64;
            for (s, p) in sums.iter_mut().zip(&poses) {
                s[0] += p.x / n as f64;
                s[1] += p.y / n as f64;
            }
        }
        let values = state.belief.values();
        let check = |key: Key, got: [f64; 2]| -> TestResult {
            let mean = values.pose(key)?;
            let cov = state.belief.marginal(key)?;
            for (i, m) in [mean.x, mean.y].iter().enumerate() {
                let se = (cov[(i, i)] / n as f64).sqrt();
                assert!(
                    (got[i] - m).abs() < 5.0 * se + 1e-12,
                    "{key}: {got:?} vs {mean:?}"
                );
            }
            Ok(())
        };
        check(Key::Robot(state.step), robot)?;
        for (o, s) in state.objects.iter().zip(&sums) {
            check(Key::Object(*o), *s)?;
        }
        Ok(())
    }

    /// The predicted update with one and two Gauss–Newton iterations
    /// against the converged re-solve of the same sampled measurements (20
    /// cases, 6 steps into the five-object study, object poses still
    /// uncertain by ~1 m).
    #[test]
    fn linearised_prediction_agrees_with_the_full_solve() -> TestResult {
        let full = jlp_state(50)?;
        let motion = Pose2::new(1.0, 0.0, 0.0);
        for (iterations, tolerance) in [(1, 3e-2), (2, 1e-4)] {
            let linear = jlp_state(iterations)?;
            let mut worst_mean: f64 = 0.0;
            let mut worst_cov: f64 = 0.0;
            for seed in 0..20 {
                let a = linear.predict(&motion, &mut rand::rngs::StdRng::seed_from_u64(seed))?;
                let b = full.predict(&motion, &mut rand::rngs::StdRng::seed_from_u64(seed))?;
                for (k, kb) in a.llambda.values().zip(b.llambda.values()) {
                    assert_eq!(k, kb);
                    let (ma, mb) = (a.belief.values().vector(*k)?, b.belief.values().vector(*k)?);
                    worst_mean = worst_mean.max((ma - mb).abs().max() / mb.abs().max().max(1.0));
                    let (ca, cb) = (a.belief.marginal(*k)?, b.belief.marginal(*k)?);
                    worst_cov = worst_cov.max((&ca - &cb).abs().max() / cb.abs().max());
                }
            }
            eprintln!("{iterations} iteration(s) vs full: l-λ mean {worst_mean:.1e}, covariance {worst_cov:.1e} (relative)");
            assert!(
                worst_mean < tolerance && worst_cov < tolerance,
                "{worst_mean} {worst_cov}"
            );
        }
        Ok(())
    }

    /// A deterministic toy: action a at depth d earns TABLE[d][a], except
    /// that action 1 first unlocks a large reward later.
    #[derive(Clone)]
    struct Toy {
        history: Vec<usize>,
        last: f64,
    }

    const TABLE: [[f64; 3]; 3] = [[0.6, 0.1, 0.3], [0.2, 0.5, 0.4], [0.1, 0.3, 0.2]];

    fn toy_reward(history: &[usize]) -> f64 {
        let d = history.len() - 1;
        let a = history[d];
        let bonus = if history[0] == 1 && d == 2 && a == 2 {
            0.9
        } else {
            0.0
        };
        TABLE[d][a] + bonus
    }

    impl PlanningBelief for Toy {
        fn predict(&self, motion: &Pose2, _: &mut dyn Rng) -> Result<Self> {
            let mut history = self.history.clone();
            history.push(motion.x as usize);
            let last = toy_reward(&history);
            Ok(Toy { history, last })
        }
        fn class_posteriors(&self) -> Result<Vec<Box<dyn ClassPosterior>>> {
            Ok(vec![Box::new(Categorical(vec![
                self.last,
                1.0 - self.last,
            ]))])
        }
    }

    /// Reads the toy's step reward back.
    struct ToyReward;
    impl Reward for ToyReward {
        fn name(&self) -> String {
            "toy".into()
        }
        fn reward(&self, objects: &[Box<dyn ClassPosterior>]) -> f64 {
            objects[0].expected_lambda()[0]
        }
    }

    #[test]
    fn mcts_finds_the_exhaustive_optimum_and_myopic_the_greedy_action() -> TestResult {
        let actions: Vec<Pose2> = (0..3).map(|a| Pose2::new(a as f64, 0.0, 0.0)).collect();
        // Exhaustive search over the 27 sequences.
        let mut best = (f64::NEG_INFINITY, 0);
        for a in 0..3 {
            for b in 0..3 {
                for c in 0..3 {
                    let h = [a, b, c];
                    let total: f64 = (1..=3).map(|d| toy_reward(&h[..d])).sum();
                    if total > best.0 {
                        best = (total, a);
                    }
                }
            }
        }
        assert_eq!(
            best.1, 1,
            "the toy's optimum starts with the unlocking action"
        );
        let root = Toy {
            history: Vec::new(),
            last: 0.0,
        };
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let mcts = Planner::Mcts {
            horizon: 3,
            samples: 1,
            simulations: 3000,
            exploration: 1.0,
        };
        let d = decide(&root, &actions, &ToyReward, &mcts, &mut rng)?;
        assert_eq!(d.action, 1, "{:?}", d.values);
        assert!(
            (d.values[1] - best.0).abs() < 0.2,
            "{:?} vs {}",
            d.values,
            best.0
        );
        let myopic = Planner::Myopic { samples: 1 };
        assert_eq!(
            decide(&root, &actions, &ToyReward, &myopic, &mut rng)?.action,
            0
        );
        assert!(decide(&root, &[], &ToyReward, &myopic, &mut rng).is_err());
        Ok(())
    }

    /// A belief with its own moves (as on an image graph): only action 2
    /// exists at the root, so the planner's set is ignored there.
    #[derive(Clone)]
    struct OnGraph(
        Toy,
        Arc<std::sync::Mutex<std::collections::BTreeSet<Vec<usize>>>>,
    );
    impl PlanningBelief for OnGraph {
        fn predict(&self, motion: &Pose2, rng: &mut dyn Rng) -> Result<Self> {
            let next = self.0.predict(motion, rng)?;
            if let Ok(mut seen) = self.1.lock() {
                seen.insert(next.history.clone());
            }
            Ok(OnGraph(next, self.1.clone()))
        }
        fn class_posteriors(&self) -> Result<Vec<Box<dyn ClassPosterior>>> {
            self.0.class_posteriors()
        }
        fn available_actions(&self) -> Option<Vec<Pose2>> {
            self.0
                .history
                .is_empty()
                .then(|| vec![Pose2::new(2.0, 0.0, 0.0)])
        }
    }

    #[test]
    fn beliefs_may_bring_their_own_actions() -> TestResult {
        let actions: Vec<Pose2> = (0..3).map(|a| Pose2::new(a as f64, 0.0, 0.0)).collect();
        let seen = Arc::new(std::sync::Mutex::new(std::collections::BTreeSet::new()));
        let root = OnGraph(
            Toy {
                history: Vec::new(),
                last: 0.0,
            },
            seen.clone(),
        );
        let mut rng = rand::rngs::StdRng::seed_from_u64(2);
        let mcts = Planner::Mcts {
            horizon: 3,
            samples: 1,
            simulations: 200,
            exploration: 1.0,
        };
        let d = decide(&root, &actions, &ToyReward, &mcts, &mut rng)?;
        assert_eq!((d.action, d.values.len()), (0, 1));
        // After the forced move 2 (0.3) the returns lie between the worst
        // continuation (0.2 + 0.1) and the best (0.5 + 0.3); the mean over
        // the simulations sits inside.
        assert!(
            d.values[0] > 0.6 && d.values[0] <= 1.1 + 1e-12,
            "{:?}",
            d.values
        );
        // Below the root, the planner's whole set is used again.
        let seen = seen.lock().map_err(|e| e.to_string())?;
        for a in 0..3 {
            assert!(
                seen.contains(&vec![2, a]),
                "depth-1 action {a} never tried: {seen:?}"
            );
        }
        assert!(seen.iter().all(|h| h[0] == 2));
        Ok(())
    }
}
