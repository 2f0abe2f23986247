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

/// The one rule for every command's outputs (docs/design.md#outputs):
/// refuses an output that is one of the inputs (also under another name):
/// writing it would destroy the input; and two outputs onto one path (the
/// second would replace the first). `inputs` are every file the command
/// reads (its [`super::reads_during`] reads, with those named on the command
/// line); `outputs` pairs what names each output in the error (e.g. its
/// flag) with its path, after any `{seed}` is substituted.
pub fn check_outputs_spare_inputs<P: AsRef<Path>>(
    inputs: &[P],
    outputs: &[(&str, &Path)],
) -> Result<()> {
    for (i, &(what, out)) in outputs.iter().enumerate() {
        let here = resolved(out);
        if let Some(&(other, other_path)) = outputs[..i]
            .iter()
            .find(|(_, earlier)| resolved(earlier) == here)
        {
            let message = if other == what {
                format!(
                    "{} is written more than once (another run's {other} is {}): one would \
                     replace the other; put {{seed}} in the name",
                    out.display(),
                    other_path.display()
                )
            } else {
                format!(
                    "{} is also the output of {other} ({}): one would replace the other; \
                     choose another path",
                    out.display(),
                    other_path.display()
                )
            };
            return Err(Error::invalid(what, message));
        }
    }
    let canonical = |p: &Path| std::fs::canonicalize(p).ok();
    let inputs: Vec<(&Path, Option<PathBuf>)> = inputs
        .iter()
        .map(|p| (p.as_ref(), canonical(p.as_ref())))
        .collect();
    for &(what, out) in outputs {
        // An output that does not exist yet cannot be an input.
        let Some(out_path) = canonical(out) else {
            continue;
        };
        if let Some((input, _)) = inputs.iter().find(|(_, c)| c.as_ref() == Some(&out_path)) {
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

/// Refuses an output folder that directly holds one of the inputs: the
/// files a command writes there (fixed names, `study.toml` among them)
/// could replace it. `what` names the folder (its flag).
pub fn check_folder_spares_inputs<P: AsRef<Path>>(
    what: &str,
    folder: &Path,
    inputs: &[P],
) -> Result<()> {
    let here = resolved(folder);
    for input in inputs {
        let input = input.as_ref();
        let Ok(canonical) = std::fs::canonicalize(input) else {
            continue;
        };
        if canonical.parent() == Some(here.as_path()) {
            return Err(Error::invalid(
                what,
                format!(
                    "{} holds {}, which this command reads: what it writes there could \
                     replace it; choose another folder",
                    folder.display(),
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
