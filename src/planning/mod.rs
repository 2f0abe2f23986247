//! Layer 6, belief space planning (thesis Sec. 6.4): for a candidate action the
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
//!   Every reward carries its numerical error; a [`Decision`] refines the
//!   rewards of the actions overlapping the leader and says whether it is
//!   settled, a tie or unsettled ([`Settlement`]).
//!
//! May use `math`, `graph`, `models`, `io` and `beliefs`.

pub mod predict;
pub mod reward;
pub mod search;
#[cfg(test)]
mod tests;

pub use predict::hybrid::{HybridContext, HybridPrediction, Particles};
pub use predict::jlp::{JlpContext, JlpPrediction};
pub use predict::{PlanningBelief, PredictionContext};
pub use reward::{Categorical, ClassPosterior, Reward, RewardSpec, WithError, R1, R2};
pub use search::{decide, Decision, Planner, Settlement};
