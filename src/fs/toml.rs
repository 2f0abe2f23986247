//! Reading a TOML config file into its serde struct, with the file named in
//! every error.

use crate::{Error, Result};
use std::path::Path;

/// Reads and parses `path`; a syntax or field error names the file (and
/// toml's message gives the line and the field).
pub(crate) fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    ::toml::from_str(&text).map_err(|e| Error::File {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}
