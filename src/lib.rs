//! # eusbsp
//!
//! Epistemic-uncertainty-aware semantic belief space planning (Tchuiev, 2021).
//! The library holds every stage of the pipeline; the `eusbsp` binary only
//! drives it. Equation numbers such as (6.49) refer to the thesis; see
//! `DESIGN.md` of the project for conventions and errata.
//!
//! Modules, in pipeline order:
//! - [`simplex`]: probability vectors — logit (6.14), logistic-Gaussian,
//!   Dirichlet, entropies, MSDE;
//! - [`geometry`]: SE(2) poses, relative poses and viewpoints;
//! - [`classifier_model`]: viewpoint-dependent classifier uncertainty models (6.15);
//! - [`training_set`]: training sets D_c of the classifier uncertainty models (CSV);
//! - [`learned`]: learned classifier uncertainty models — training with the
//!   Frobenius soft constraint, loading, evaluation;
//! - [`world`]: the simulated world and its experiment configs;
//! - [`prep`]: data preparation — AVD scenes (MAT v5 camera poses,
//!   annotations, classifier summaries) into [`scene_file`]s;
//! - [`measurement_log`]: the measurement-log interchange format;
//! - [`graph`]: the factor-graph engine (values, factors, solver) and the
//!   covariance-form [`graph::belief::GaussianBelief`];
//! - [`jlp`]: the JLP factor (6.49) and its approximation monitor;
//! - [`hybrid`]: hybrid beliefs (class realizations with pose beliefs), the
//!   core of WEU and MH;
//! - [`infer`]: inference over a measurement log: JLP (6.50)/(6.51), WEU, MH;
//! - [`study`]: studies — runs × methods, results as CSV and PNG;
//! - [`posterior_log`]: the posterior-log format;
//! - [`plot`]: PNG line charts of the results;
//! - [`record`]: Rerun recordings (`.rrd`) of runs, and reading them back.

mod atomic_file;
pub mod classifier;
pub mod classifier_model;
pub mod error;
pub mod geometry;
pub mod graph;
pub mod hybrid;
pub mod infer;
pub mod inspect;
pub mod jlp;
pub mod learned;
pub mod measurement_log;
pub mod planning;
pub mod plot;
pub mod posterior_log;
pub mod prep;
pub mod record;
pub mod replay;
pub mod scene_file;
pub mod simplex;
pub mod study;
mod toml_file;
pub mod training_set;
pub mod world;

pub use error::{Error, Result};
