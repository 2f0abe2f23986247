//! Layer 2, the factor-graph engine, in the spirit of GTSAM, sized for eusbsp: the
//! estimate ([`Values`]), factors that each know their variables, their
//! whitened error and its Jacobians ([`Factor`]), and a Levenberg–Marquardt
//! solver on the sparse normal equations with faer's sparse Cholesky
//! ([`Solver`]), which also gives marginal covariances of chosen variables
//! without inverting the whole information matrix.
//!
//! Variables are SE(2) poses, perturbed additively on (x, y, yaw) as
//! [`crate::math::geometry::Pose2::retract`] does, and vectors of R^d (the l-λ nodes).
//! May use `math` only; knows nothing of classes or classifiers.

pub mod belief;
mod factor;
mod factor_graph;
pub mod factors;
mod solver;
pub mod testing;
mod values;

pub use factor::{Factor, Hessian, Linearized};
pub use factor_graph::FactorGraph;
pub use solver::{SingularSystem, SolveReport, Solver, SolverOptions};
pub use values::{Key, Value, Values};
