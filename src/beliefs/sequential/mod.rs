//! The sequential classifier of thesis Ch. 5: for one object seen in a
//! sequence of images, a belief over its posterior class probability vector
//! λ_k = P(c | γ_{1:k}) rather than a point estimate (5.7), held as a cloud
//! of points propagated by λ_t^i ∝ λ_{t−1}^i L_i(γ_t) (5.11), (5.14) in log
//! space (the Remark after (5.14)). The four methods of Sec. 5.3 are one
//! update with two choices ([`SequentialMethod`]): which likelihood (γ
//! itself, naive Bayes, or the Dirichlet model L_i) and which pairs of old
//! points and new vectors survive (all, or N_ss drawn without replacement,
//! Alg. 5.1).

mod cloud;
mod update;

pub use cloud::{CloudSummary, LambdaCloud};
pub use update::{ImageEvidence, SequentialBelief, SequentialMethod};
