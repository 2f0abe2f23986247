//! Pictures of results: PNG and SVG figures in one style (`style`), shapes shared by plots and recordings, and
//! Rerun recordings. Beside the pipeline: may use `math`, `models` and `io`;
//! used by `experiment` and the binary.

pub mod model_plots;
pub mod plot;
pub mod progress;
pub mod record;
pub mod shapes;
pub mod style;
