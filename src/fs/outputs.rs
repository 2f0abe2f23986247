//! Checks of a command's outputs before anything is written: an output is
//! never one of the inputs nor another output, and can be written where it
//! is named.

use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// Where `path` leads: its canonical path, or (not there yet) its folder's
/// canonical path and its name, so that `a/../x` and `x` compare equal.
fn resolved(path: &Path) -> PathBuf {
    if let Ok(p) = std::fs::canonicalize(path) {
        return p;
    }
    match (path.parent(), path.file_name()) {
        (Some(parent), Some(name)) => {
            let parent = if parent.as_os_str().is_empty() {
                Path::new(".")
            } else {
                parent
            };
            resolved(parent).join(name)
        }
        _ => path.to_path_buf(),
    }
}

/// Refuses an output that is one of the inputs (also under another name):
/// writing it would destroy the input; and two outputs onto one path (the
/// second would replace the first). `outputs` pairs what names each output
/// in the error (e.g. its flag) with its path; pass only the outputs given.
pub fn check_outputs_spare_inputs(inputs: &[&Path], outputs: &[(&str, &Path)]) -> Result<()> {
    for (i, &(what, out)) in outputs.iter().enumerate() {
        let here = resolved(out);
        if let Some(&(other, other_path)) = outputs[..i]
            .iter()
            .find(|(_, earlier)| resolved(earlier) == here)
        {
            return Err(Error::invalid(
                what,
                format!(
                    "{} is also the output of {other} ({}): one would replace the other; \
                     choose another path",
                    out.display(),
                    other_path.display()
                ),
            ));
        }
    }
    let canonical = |p: &Path| std::fs::canonicalize(p).ok();
    for &(what, out) in outputs {
        // An output that does not exist yet cannot be an input.
        let Some(out_path) = canonical(out) else {
            continue;
        };
        if let Some(input) = inputs
            .iter()
            .find(|i| canonical(i).as_ref() == Some(&out_path))
        {
            return Err(Error::invalid(
                what,
                format!(
                    "{} is also an input ({}): writing it would destroy it; choose another path",
                    out.display(),
                    input.display()
                ),
            ));
        }
    }
    Ok(())
}

/// Refuses, before anything is written, an output that cannot be written
/// where it is named: `path` an existing folder (when a file is wanted) or
/// a file (when `folder`), or a path under a file. `what` names it (its flag).
pub fn check_output_path(what: &str, path: &Path, folder: bool) -> Result<()> {
    let refuse = |why: String| Err(Error::invalid(what, why));
    if path.is_dir() && !folder {
        return refuse(format!("{} is a folder: name a file", path.display()));
    }
    if path.exists() && !path.is_dir() && folder {
        return refuse(format!("{} is a file: name a folder", path.display()));
    }
    let mut ancestor = path.parent();
    while let Some(a) = ancestor.filter(|a| !a.as_os_str().is_empty()) {
        if a.exists() {
            if !a.is_dir() {
                return refuse(format!(
                    "{} is under {}, which is a file",
                    path.display(),
                    a.display()
                ));
            }
            break;
        }
        ancestor = a.parent();
    }
    Ok(())
}
