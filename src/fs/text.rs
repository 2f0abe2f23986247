//! Reading a text file the same way in every reader: UTF-8, with a leading
//! byte-order mark (as some editors write) dropped, so that a BOM is
//! accepted in every format alike.

use crate::{Error, Result};
use std::path::Path;

/// The UTF-8 text of `path` without a leading BOM.
pub(crate) fn read_text(path: &Path) -> Result<String> {
    let mut text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    super::note_read(path);
    if text.starts_with('\u{feff}') {
        text.drain(..'\u{feff}'.len_utf8());
    }
    Ok(text)
}
