//! `eusbsp inspect`: recognise any file eusbsp writes and summarise it.

use crate::measurement_log::{MeasurementLog, FORMAT as MEASUREMENTS};
use crate::{Error, Result};
use std::io::BufRead;
use std::path::Path;

/// Reads `path`, recognises its format from its header and returns a
/// human-readable summary, or the reader's error for an invalid file.
pub fn inspect(path: &Path) -> Result<String> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut first = String::new();
    std::io::BufReader::new(file)
        .read_line(&mut first)
        .map_err(|e| Error::io(path, e))?;
    let format = serde_json::from_str::<serde_json::Value>(&first)
        .ok()
        .and_then(|v| v.get("format").and_then(|f| f.as_str()).map(String::from));
    match format.as_deref() {
        Some(MEASUREMENTS) => {
            let log = MeasurementLog::read(path)?;
            Ok(format!("{}: measurement log (format {MEASUREMENTS}, version {})\n{}",
                path.display(), log.header.version, log.summary()))
        }
        Some(other) => Err(Error::Line {
            path: path.to_path_buf(),
            line: 1,
            message: format!("unknown format {other:?}; this version reads {MEASUREMENTS:?}"),
        }),
        None => Err(Error::Line {
            path: path.to_path_buf(),
            line: 1,
            message: format!(
                "not an eusbsp file: expected a JSON header line with a \"format\" field (e.g. {MEASUREMENTS:?})"
            ),
        }),
    }
}
