//! Choosing an action: exhaustive myopic search and Monte-Carlo tree search
//! (UCT), maximising the expected cumulative reward (Alg. 6.2/6.4).

use crate::math::geometry::Pose2;
use crate::math::simplex::lg::Accuracy;
use crate::planning::predict::PlanningBelief;
use crate::planning::reward::{ClassPosterior, Reward, Summarised, WithError};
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
        /// Actions whose values may differ by at most this much are a tie.
        #[serde(default = "default_tie")]
        tie: f64,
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
        /// Actions whose values may differ by at most this much are a tie.
        #[serde(default = "default_tie")]
        tie: f64,
    },
}

impl Planner {
    /// Checks the planner's settings; `field` names it in errors
    /// (`study.planner`, `study.methods[2].planner`).
    pub fn validate(&self, field: &str) -> Result<()> {
        let bad = |name: &str, what: &str| Err(Error::invalid(format!("{field}.{name}"), what));
        if !(self.tie().is_finite() && self.tie() >= 0.0) {
            return bad("tie", "expected a finite number ≥ 0");
        }
        match *self {
            Planner::Myopic { samples, .. } => {
                crate::error::check_count(format!("{field}.samples"), samples, MAX_SAMPLES)
            }
            Planner::Mcts {
                horizon,
                samples,
                simulations,
                exploration,
                ..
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

    /// The tie tolerance on the actions' values.
    pub fn tie(&self) -> f64 {
        match *self {
            Planner::Myopic { tie, .. } | Planner::Mcts { tie, .. } => tie,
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
            tie: default_tie(),
        }
    }
}
/// The default tie tolerance: a thousandth of a nat of summed entropy.
pub const DEFAULT_TIE: f64 = 1e-3;
fn default_tie() -> f64 {
    DEFAULT_TIE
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

/// A decision: the chosen action, the value estimated for each action and
/// the numerical error of that value (from the rewards' errors; the
/// spread of the sampled measurements is not in it).
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    pub action: usize,
    /// Expected cumulative reward per action (NaN where never tried).
    pub values: Vec<f64>,
    /// The estimated numerical error of each value (NaN where never tried).
    pub errors: Vec<f64>,
    pub settlement: Settlement,
}

/// Whether a decision's leader is the argmax of the exact values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Settlement {
    /// The leader's interval lies above every other action's.
    Settled,
    /// The actions still overlapping the leader are within the tie
    /// tolerance of it.
    Tie,
    /// Neither, at the finest accuracy or at the refinement's work budget.
    Unsettled,
}

impl Settlement {
    /// The name in results files: `settled`, `tie`, `unsettled`.
    pub fn name(self) -> &'static str {
        match self {
            Settlement::Settled => "settled",
            Settlement::Tie => "tie",
            Settlement::Unsettled => "unsettled",
        }
    }
}

/// The accuracy each reward is first computed to (per object).
const SEARCH_ACCURACY: Accuracy = Accuracy::PLANNING;
/// The finest a decision refines a reward to: the prior's summary's.
const FINEST_ACCURACY: Accuracy = Summarised::ACCURACY;
/// The least integrand evaluations a decision's refinement may spend
/// (about 4 ms at m = 5, 2^14 ≈ 1 ms at [`Accuracy::PLANNING`]); beyond
/// it, as many as the search itself spent, so that settling at most
/// doubles a decision's quadrature.
const MIN_REFINEMENT_EVALUATIONS: usize = 1 << 16;

/// Picks the action that maximises the expected cumulative reward from
/// `belief`: an index into the belief's available actions, or into
/// `actions` when the belief has none of its own. The search runs on
/// rewards at [`SEARCH_ACCURACY`]; then the rewards of the actions whose
/// value intervals overlap the leader's are refined until it separates,
/// the overlap is a tie, or refinement is spent.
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
    let mut terms = Terms {
        reward,
        terms: Vec::new(),
    };
    let visits = match *planner {
        Planner::Myopic { samples, .. } => {
            let samples = samples.max(1);
            for (a, motion) in root_actions.iter().enumerate() {
                for _ in 0..samples {
                    let next = belief.predict(motion, rng)?;
                    terms.add(a, &next)?;
                }
            }
            vec![samples as u32; root_actions.len()]
        }
        Planner::Mcts {
            horizon,
            samples,
            simulations,
            exploration,
            ..
        } => {
            let mut tree = Tree {
                default: actions,
                terms: &mut terms,
                root_action: 0,
                horizon: horizon.max(1),
                samples: samples.max(1),
                exploration,
                ranges: vec![(f64::INFINITY, f64::NEG_INFINITY); horizon.max(1)],
            };
            let mut root = Node::new(root_actions.to_vec());
            for _ in 0..simulations.max(1) {
                tree.simulate(&mut root, belief, 0, rng)?;
            }
            let visits: Vec<u32> = root.children.iter().map(|a| a.visits).collect();
            // The terms' bookkeeping reproduces the tree's own totals.
            if cfg!(debug_assertions) {
                let (values, _) = terms.values(&visits);
                for (v, a) in values.iter().zip(&root.children) {
                    let mean = a.total / a.visits as f64;
                    assert!(a.visits == 0 || (v - mean).abs() <= 1e-9 * (1.0 + mean.abs()));
                }
            }
            visits
        }
    };
    terms.settle(&visits, planner.tie())
}

/// One reward a decision rests on: a predicted belief's class posteriors,
/// their reward at the accuracy reached, and how often its root action's
/// value counts it (MCTS counts a step's reward once per simulation
/// through it).
struct Term {
    action: usize,
    count: u32,
    posteriors: Vec<Box<dyn ClassPosterior>>,
    accuracy: Accuracy,
    reward: WithError<f64>,
}

/// The rewards of one decision.
struct Terms<'a> {
    reward: &'a dyn Reward,
    terms: Vec<Term>,
}

impl Terms<'_> {
    /// Scores a predicted belief under root action `action`; returns the
    /// term's index and its reward.
    fn add<B: PlanningBelief>(&mut self, action: usize, belief: &B) -> Result<(usize, f64)> {
        let posteriors = belief.class_posteriors()?;
        let reward = finite_reward(self.reward, &posteriors, SEARCH_ACCURACY)?;
        let value = reward.value;
        self.terms.push(Term {
            action,
            count: 1,
            posteriors,
            accuracy: SEARCH_ACCURACY,
            reward,
        });
        Ok((self.terms.len() - 1, value))
    }

    /// Each root action's value Σ count·r / visits and its error.
    fn values(&self, visits: &[u32]) -> (Vec<f64>, Vec<f64>) {
        let (mut values, mut errors) = (vec![0.0; visits.len()], vec![0.0; visits.len()]);
        for t in &self.terms {
            values[t.action] += t.count as f64 * t.reward.value;
            errors[t.action] += t.count as f64 * t.reward.error;
        }
        for (a, &n) in visits.iter().enumerate() {
            let n = if n == 0 { f64::NAN } else { n as f64 };
            values[a] /= n;
            errors[a] /= n;
        }
        (values, errors)
    }

    /// Refines the rewards of the leader and of the actions overlapping it
    /// (largest count·error first) until the leader separates, the overlap
    /// is a tie, or refinement is spent.
    fn settle(mut self, visits: &[u32], tie: f64) -> Result<Decision> {
        let searched: usize = self.terms.iter().map(|t| t.reward.evaluations).sum();
        let budget = searched.max(MIN_REFINEMENT_EVALUATIONS);
        let mut spent = 0;
        loop {
            let (values, errors) = self.values(visits);
            let action = argmax(&values);
            let (lead, lead_error) = (values[action], errors[action]);
            let open: Vec<usize> = (0..values.len())
                .filter(|&a| a != action && values[a] + errors[a] >= lead - lead_error)
                .collect();
            let settlement = if open.is_empty() {
                Some(Settlement::Settled)
            } else if open
                .iter()
                .all(|&a| lead - values[a] + lead_error + errors[a] <= tie)
            {
                Some(Settlement::Tie)
            } else if spent >= budget {
                Some(Settlement::Unsettled)
            } else {
                None
            };
            if let Some(settlement) = settlement {
                return Ok(Decision {
                    action,
                    values,
                    errors,
                    settlement,
                });
            }
            let mut order: Vec<usize> = (0..self.terms.len())
                .filter(|&i| {
                    let t = &self.terms[i];
                    (t.action == action || open.contains(&t.action))
                        && t.reward.error > 0.0
                        && finer(t.accuracy).is_some()
                })
                .collect();
            if order.is_empty() {
                spent = budget;
                continue;
            }
            let weight = |t: &Term| t.count as f64 * t.reward.error;
            order.sort_by(|&i, &j| weight(&self.terms[j]).total_cmp(&weight(&self.terms[i])));
            for i in order {
                if spent >= budget {
                    break;
                }
                let t = &mut self.terms[i];
                let Some(accuracy) = finer(t.accuracy) else {
                    continue;
                };
                let refined = finite_reward(self.reward, &t.posteriors, accuracy)?;
                spent += refined.evaluations;
                t.accuracy = accuracy;
                // A budget-limited level may estimate a larger error than
                // the coarser one; keep the smaller.
                if refined.error < t.reward.error {
                    t.reward = refined;
                }
            }
        }
    }
}

/// The next accuracy of a refinement: a tenth of the tolerance on four
/// times the work, down to [`FINEST_ACCURACY`]; `None` there.
fn finer(accuracy: Accuracy) -> Option<Accuracy> {
    let next = Accuracy {
        tolerance: (accuracy.tolerance / 10.0).max(FINEST_ACCURACY.tolerance),
        max_evaluations: (accuracy.max_evaluations * 4).min(FINEST_ACCURACY.max_evaluations),
    };
    (next != accuracy).then_some(next)
}

/// The reward of a predicted belief's class posteriors; an error if it is
/// not finite (a failed fit or entropy would otherwise steer the search).
fn finite_reward(
    reward: &dyn Reward,
    posteriors: &[Box<dyn ClassPosterior>],
    accuracy: Accuracy,
) -> Result<WithError<f64>> {
    let r = reward.reward(posteriors, accuracy);
    if r.value.is_finite() {
        Ok(r)
    } else {
        Err(Error::invalid(
            "planning",
            format!(
                "the reward {} of a predicted belief is {}",
                reward.name(),
                r.value
            ),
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
    /// (the step's term and reward, belief after it, its subtree).
    outcomes: Vec<(usize, f64, B, Node<B>)>,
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

struct Tree<'a, 'r> {
    /// The action set of beliefs without their own.
    default: &'a [Pose2],
    terms: &'a mut Terms<'r>,
    /// The root action of the current simulation.
    root_action: usize,
    horizon: usize,
    samples: usize,
    exploration: f64,
    /// Range of the returns seen at each depth, to normalise UCT's
    /// exploitation term (returns from depth d span L − d steps).
    ranges: Vec<(f64, f64)>,
}

impl Tree<'_, '_> {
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
        if depth == 0 {
            self.root_action = a;
        }
        let value = if node.children[a].outcomes.len() < self.samples {
            let next = belief.predict(&node.actions[a], rng)?;
            let (term, r) = self.terms.add(self.root_action, &next)?;
            let rest = self.rollout(&next, depth + 1, rng)?;
            let child = Node::new(self.actions_of(&next));
            node.children[a].outcomes.push((term, r, next, child));
            r + rest
        } else {
            let i = rng.random_range(0..node.children[a].outcomes.len());
            let (term, r, next, child) = &mut node.children[a].outcomes[i];
            self.terms.terms[*term].count += 1;
            *r + self.simulate(child, next, depth + 1, rng)?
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
        &mut self,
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
            total += self.terms.add(self.root_action, &next)?.1;
            current = Some(next);
        }
        Ok(total)
    }
}
