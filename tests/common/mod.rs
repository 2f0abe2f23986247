//! Helpers shared by the integration tests (each test file includes this
//! module with `mod common;`, so not every file uses every helper).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The result of a test that returns errors with `?`.
pub type TestResult = Result<(), Box<dyn std::error::Error>>;

/// A path inside the repository.
pub fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// `$EUSBSP_SHARED_DATA/<sub>` (the shared real data), or `None` after
/// printing that the test is skipped; `what` names what needs the data.
pub fn shared_data(sub: &str, what: &str) -> Option<PathBuf> {
    match std::env::var_os("EUSBSP_SHARED_DATA") {
        Some(p) => Some(PathBuf::from(p).join(sub)),
        None => {
            eprintln!("skipped: set EUSBSP_SHARED_DATA to the shared/data folder to run {what}");
            None
        }
    }
}
