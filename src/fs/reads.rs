//! The files a command reads, noted where they are opened (every reader
//! opens its files through this module's [`note`]), so that its outputs can
//! be checked against every one of them — the study file, and the scenes,
//! logs, manifests and weights that it refers to — and not only against
//! the files named on the command line (docs/design.md#outputs).
//!
//! Noting is per thread and only inside [`reads_during`]: a command wraps
//! its loading (and a study its first unit's preparation, which builds a
//! world from everything a unit reads) in it.

use std::cell::RefCell;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

thread_local! {
    static NOTED: RefCell<Option<BTreeSet<PathBuf>>> = const { RefCell::new(None) };
}

/// Notes that `path` is read, by its canonical path (a file being read exists).
pub(crate) fn note(path: &Path) {
    NOTED.with(|noted| {
        if let Some(set) = noted.borrow_mut().as_mut() {
            set.insert(std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf()));
        }
    });
}

/// Runs `f` and returns, beside its result, the canonical paths of every
/// file read on this thread meanwhile (an enclosing call sees them too).
pub fn reads_during<T>(f: impl FnOnce() -> T) -> (T, Vec<PathBuf>) {
    let outer = NOTED.with(|noted| noted.replace(Some(BTreeSet::new())));
    let result = f();
    let mine = NOTED.with(|noted| noted.replace(outer)).unwrap_or_default();
    NOTED.with(|noted| {
        if let Some(set) = noted.borrow_mut().as_mut() {
            set.extend(mine.iter().cloned());
        }
    });
    (result, mine.into_iter().collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestResult;

    #[test]
    fn reads_are_noted_canonically_and_nested_calls_see_them() -> TestResult {
        let dir = tempfile::tempdir()?;
        let file = dir.path().join("a.toml");
        std::fs::write(&file, "x = 1")?;
        note(&file); // outside any recording: not noted anywhere
        let ((_, inner), outer) =
            reads_during(|| reads_during(|| note(&dir.path().join(".").join("a.toml"))));
        let canonical = std::fs::canonicalize(&file)?;
        assert_eq!(inner, vec![canonical.clone()]);
        assert_eq!(outer, vec![canonical]);
        Ok(())
    }
}
