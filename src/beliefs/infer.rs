//! Inference over a measurement log, every method in one place for callers:
//! JLP ([`crate::beliefs::jlp`]) and WEU and MH ([`crate::beliefs::hybrid`]).

pub use crate::beliefs::hybrid::{infer_hybrid, HybridInference, HybridMethod};
pub use crate::beliefs::jlp::{infer_jlp, BeliefForm, JlpInference, JlpOptions};
pub use crate::beliefs::report::summary_table;
