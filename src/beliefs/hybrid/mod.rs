//! Hybrid beliefs (class realizations with Gaussian pose beliefs, (6.15)–
//! (6.28)): the belief, its weight update and pruning ([`belief`]), and WEU
//! and MH inference with it over a measurement log ([`inference`]).

pub mod belief;
pub mod inference;

pub use belief::{HybridBelief, HybridOptions, SemanticObservation};
pub use inference::{infer_hybrid, HybridInference, HybridMethod};
