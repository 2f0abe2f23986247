//! Choosing an action: exhaustive myopic search and Monte-Carlo tree search
//! (UCT), maximising the expected cumulative reward (Alg. 6.2/6.4).

use crate::math::geometry::Pose2;
use crate::planning::predict::PlanningBelief;
use crate::planning::reward::Reward;
use crate::{Error, Result};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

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

impl Planner {
    /// Checks the planner's settings; `field` names it in errors
    /// (`study.planner`, `study.methods[2].planner`).
    pub fn validate(&self, field: &str) -> Result<()> {
        let bad = |name: &str, what: &str| Err(Error::invalid(format!("{field}.{name}"), what));
        match *self {
            Planner::Myopic { samples } => {
                crate::error::check_count(format!("{field}.samples"), samples, MAX_SAMPLES)
            }
            Planner::Mcts {
                horizon,
                samples,
                simulations,
                exploration,
            } => {
                for (name, v, max) in [
                    ("horizon", horizon, MAX_HORIZON),
                    ("samples", samples, MAX_SAMPLES),
                    ("simulations", simulations, MAX_SIMULATIONS),
                ] {
                    crate::error::check_count(format!("{field}.{name}"), v, max)?;
                }
                if !(exploration.is_finite() && exploration >= 0.0) {
                    return bad("exploration", "expected a finite number ≥ 0");
                }
                Ok(())
            }
        }
    }
}

/// The most predicted measurement sets per action.
pub const MAX_SAMPLES: usize = 10_000;
/// The deepest MCTS look-ahead, in steps.
pub const MAX_HORIZON: usize = 1_000;
/// The most MCTS simulations per decision.
pub const MAX_SIMULATIONS: usize = 1_000_000;

fn default_samples() -> usize {
    5
}

impl Default for Planner {
    /// Myopic, 5 predicted measurement sets per action.
    fn default() -> Self {
        Planner::Myopic {
            samples: default_samples(),
        }
    }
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
