//! Pictures of results: PNG plots, shapes shared by plots and recordings, and
//! Rerun recordings. Beside the pipeline: may use `math`, `models` and `io`;
//! used by `experiment` and the binary.

pub mod model_plots;
pub mod plot;
pub mod record;
pub mod shapes;
