//! # eusbsp
//!
//! Epistemic-uncertainty-aware semantic belief space planning (Tchuiev, 2021).
//! The library holds every stage of the pipeline; the `eusbsp` binary only
//! drives it. Equation numbers such as (6.49) refer to the thesis; see
//! `docs/design.md` for conventions and errata.
//!
//! Layers, in pipeline order (imports run one way; `scripts/check-layers`
//! checks it):
//! - [`math`]: SE(2) geometry, the camera, probability vectors on the simplex;
//! - [`graph`]: the factor-graph engine (values, factors, solver) and the
//!   covariance-form Gaussian belief;
//! - [`models`]: classifier uncertainty models (6.15) — analytic, learned —
//!   and their training sets;
//! - [`beliefs`]: JLP (6.49)–(6.51) and the hybrid belief of WEU and MH, and
//!   inference over a measurement log;
//! - [`planning`]: rewards (6.108)/(6.109), belief prediction, myopic and MCTS
//!   search;
//! - [`worlds`]: the simulated world and the replayed AVD scene;
//! - [`experiment`]: experiment files and studies — runs × methods, the
//!   closed loop of a planning method, results.
//!
//! Beside them: [`io`] (log and scene formats), [`viz`] (plots and Rerun
//! recordings), [`prep`] (AVD and BigBIRD data preparation, the ONNX
//! classifier).

pub mod beliefs;
pub mod error;
pub mod experiment;
mod fs;
pub mod graph;
pub mod io;
pub mod math;
pub mod models;
pub mod planning;
pub mod prep;
pub mod transport;
pub mod viz;
pub mod worlds;

pub use error::{Error, Result};

/// The result of a unit test that uses `?`.
#[cfg(test)]
pub(crate) type TestResult = std::result::Result<(), Box<dyn std::error::Error>>;
