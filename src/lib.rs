//! # eusbsp
//!
//! Autonomous object classification under uncertainty (Tchuiev, 2021):
//! robots keep a joint belief over their poses, the objects' poses and each
//! object's class probability vector λ with its epistemic uncertainty, and
//! plan where to look next. Four systems, one per chapter: DA-aware semantic
//! SLAM (Ch. 3), its distributed multi-robot form (Ch. 4), sequential
//! classification inferring the distribution of λ (Ch. 5), and JLP / WEU /
//! MH inference with JLP-BSP planning (Ch. 6). The library holds every stage;
//! the `eusbsp` binary only drives it. Equation numbers such as (6.49) refer
//! to the thesis; `docs/design.md` holds the layout (`#layout`), the
//! conventions and the corrections to the thesis.
//!
//! Layers, in pipeline order (imports run one way; `scripts/check-layers`
//! checks it): [`math`], [`graph`], [`models`], [`io`], [`beliefs`],
//! [`planning`], [`worlds`], [`experiment`]; beside them [`viz`],
//! [`transport`] and [`prep`]. What each holds is in `docs/design.md#layout`,
//! written once there.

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
