//! The data-association-aware semantic SLAM belief of Ch. 3 (3.4)–(3.18),
//! Alg. 3.1: hypotheses over class realizations and data-association
//! histories, each with its Gaussian pose belief.

mod assignments;
mod belief;
mod measurement;
#[cfg(test)]
mod tests;

pub use assignments::injective_assignments;
pub use belief::{
    ln_visible_probability, DaBelief, DaComponent, DaOptions, DaStepReport, WeightIntegral,
    MAX_SAMPLES,
};
pub use measurement::{Detection, Geometric};
