//! The integration tests, as one test binary: each module was a binary of
//! its own, and every binary linked the whole library and its dependencies
//! again (docs/design.md#build). Modules share the helpers of [`common`] and
//! run in one process, so process-wide state (the panic hook, burn's
//! generator) is set up once and guarded where tests could race.

mod common;

mod avd;
mod bigbird;
mod classifier;
mod da_slam;
mod dependencies;
mod fuzz;
mod infer;
mod layers;
mod learned;
mod measurement_log;
mod multirobot;
mod profiles;
mod real_data;
mod record;
mod replay;
mod report;
mod seqclass;
mod simulate;
mod studies;
mod study;
