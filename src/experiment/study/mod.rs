//! What every kind of study shares (docs/design.md#studies): the
//! [`StudyKind`] a chapter implements, the driver that runs any kind, the
//! overrides, the checks of a study file, and the rows, statistics and
//! files every kind writes.

mod driver;
pub mod file;
mod kind;
mod overrides;
pub mod paired;
pub mod rows;
pub mod stats;
mod written;

pub use driver::{run, run_with_inputs, Finished};
pub use kind::{Progress, StudyContext, StudyKind};
pub use overrides::{StudyOverrides, TransportKind};
pub use paired::PairedRow;
pub use written::Written;
