//! Layer 1, mathematics: SE(2) geometry and the camera's field of view,
//! probability vectors on the simplex (logit, logistic-Gaussian, Dirichlet,
//! entropies, MSDE, cloud moments), seeds of random streams, what a
//! covariance read from a file must be. Uses nothing of the crate but errors.

pub mod camera;
pub mod covariance;
pub mod geometry;
pub mod random;
pub mod simplex;
