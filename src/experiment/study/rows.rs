//! Result rows as CSV: the number formats every study's files share, and
//! the one writer of a CSV file.

use crate::fs::write_atomic;
use crate::{Error, Result};
use serde::Serialize;
use std::io::Write;
use std::path::Path;

/// A finite number as Rust prints it; NaN and ±∞ as an empty field.
pub fn number<S: serde::Serializer>(v: &f64, s: S) -> std::result::Result<S::Ok, S::Error> {
    if v.is_finite() {
        s.serialize_str(&format!("{v}"))
    } else {
        s.serialize_str("")
    }
}

/// [`number`], and an empty field for `None`.
pub fn optional_number<S: serde::Serializer>(
    v: &Option<f64>,
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    number(&v.unwrap_or(f64::NAN), s)
}

/// A number as Rust prints it (csv's own float format is shorter).
pub fn plain<S: serde::Serializer>(v: &f64, s: S) -> std::result::Result<S::Ok, S::Error> {
    s.serialize_str(&format!("{v}"))
}

/// Writes `rows` as CSV with the header of `T`'s fields, whole or not at
/// all; no rows give the header alone.
pub fn write_rows<T: Serialize + Default>(path: &Path, rows: &[T]) -> Result<()> {
    let failed = |e: csv::Error| Error::io(path, std::io::Error::other(e));
    let mut w = csv::Writer::from_writer(Vec::new());
    if rows.is_empty() {
        w.serialize(T::default()).map_err(failed)?;
    }
    for row in rows {
        w.serialize(row).map_err(failed)?;
    }
    let mut bytes = w.into_inner().map_err(|e| failed(e.into_error().into()))?;
    if rows.is_empty() {
        let header = bytes.iter().position(|&b| b == b'\n').map_or(0, |i| i + 1);
        bytes.truncate(header);
    }
    write_atomic(path, |f| f.write_all(&bytes))
}
