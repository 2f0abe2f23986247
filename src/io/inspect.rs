//! `eusbsp inspect`: recognise a file eusbsp writes (measurement or
//! posterior log, Rerun recording) and summarise it.

use crate::io::measurement_log::{MeasurementLog, FORMAT as MEASUREMENTS};
use crate::{Error, Result};
use std::io::BufRead;
use std::path::Path;

/// The most of a file read to find its header.
const HEADER_LIMIT: u64 = 16 << 20;

/// Reads `path`, recognises its format from its header and returns a
/// human-readable summary, or the reader's error for an invalid file.
pub fn inspect(path: &Path) -> Result<String> {
    // A device (/dev/zero) never ends: every read below is bounded by a
    // regular file's size.
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: "not a regular file".into(),
        });
    }
    if is_recording(path)? {
        let summary = crate::io::rrd::inspect_rrd(path)?;
        return Ok(format!("{}: Rerun recording\n{summary}", path.display()));
    }
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut first = Vec::new();
    // The header line, at most HEADER_LIMIT bytes (a file of zeros has no
    // line end: it would be read whole).
    std::io::BufReader::new(std::io::Read::take(file, HEADER_LIMIT))
        .read_until(b'\n', &mut first)
        .map_err(|e| Error::io(path, e))?;
    let first = first.strip_prefix("\u{feff}".as_bytes()).unwrap_or(&first);
    let header: Option<serde_json::Value> = serde_json::from_slice(first).ok();
    let format = header
        .as_ref()
        .and_then(|v| v.get("format"))
        .and_then(|f| f.as_str());
    match (format, &header) {
        (Some(MEASUREMENTS), _) => {
            let log = MeasurementLog::read(path)?;
            Ok(format!(
                "{}: measurement log (format {MEASUREMENTS}, version {})\n{}",
                path.display(),
                log.header.version,
                log.summary()
            ))
        }
        (Some(crate::io::scene_file::SCENE_FORMAT), _) => {
            let scene = crate::io::scene_file::SceneFile::read(path)?;
            Ok(format!("{}: prepared scene\n{scene}", path.display()))
        }
        (Some(other), _) => Err(Error::Line {
            path: path.to_path_buf(),
            line: 1,
            message: format!(
                "unknown format {other:?}; this version reads {MEASUREMENTS:?} and {:?}",
                crate::io::scene_file::SCENE_FORMAT
            ),
        }),
        // Not a JSON header at all: the measurement-log reader says why
        // (column of the syntax error, empty file, invalid UTF-8).
        (None, None) if first.len() as u64 >= HEADER_LIMIT => Err(Error::Line {
            path: path.to_path_buf(),
            line: 1,
            message: format!(
                "not an eusbsp file: no line end in the first {} MiB",
                HEADER_LIMIT >> 20
            ),
        }),
        (None, None) => Err(MeasurementLog::read(path)
            .err()
            .unwrap_or_else(|| not_eusbsp(path))),
        (None, Some(v)) if v.get("step").is_some() && v.get("method").is_some() => {
            let lines = crate::io::posterior_log::read(path)?;
            Ok(format!(
                "{}: posterior log\n{}",
                path.display(),
                crate::io::posterior_log::summary(&lines)
            ))
        }
        (None, Some(_)) => Err(not_eusbsp(path)),
    }
}

/// A Rerun recording: named `.rrd`, or starting with its magic bytes.
pub fn is_recording(path: &Path) -> Result<bool> {
    use std::io::Read;
    if path.extension().is_some_and(|e| e == "rrd") {
        return Ok(true);
    }
    let mut magic = [0u8; 4];
    let mut file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let n = file.read(&mut magic).map_err(|e| Error::io(path, e))?;
    Ok(n == 4 && &magic[..3] == b"RRF")
}

fn not_eusbsp(path: &Path) -> Error {
    Error::Line {
        path: path.to_path_buf(),
        line: 1,
        message: format!(
            "not an eusbsp file: expected a JSON header with a \"format\" field (e.g. {MEASUREMENTS:?})"
        ),
    }
}
