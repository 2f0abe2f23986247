//! JLP (thesis Sec. 3.C): the JLP factor (6.49) over consecutive l-λ nodes
//! and the poses ([`factor`]), and inference with it over a measurement log
//! in the smoothing (6.50) or latest (6.51) form ([`inference`]).

pub mod factor;
pub mod inference;

pub(crate) use factor::viewpoint_jacobians;
pub use factor::{pairwise_information_gap, phi, JlpFactor};
pub use inference::{infer_jlp, BeliefForm, JlpInference, JlpOptions};
