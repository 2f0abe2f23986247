//! Reading a TOML config file into its serde struct, with the file named in
//! every error.

use crate::{Error, Result};
use std::path::Path;

/// Reads and parses `path`; a syntax or field error names the file (and
/// toml's message gives the line and the field).
pub(crate) fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = super::read_text(path)?;
    parse_toml(&text, path, "")
}

/// Parses TOML `text` from `origin`; an error is one line, `origin: line L,
/// column C: <prefix>message` (toml's own message quotes the source over
/// several lines, and an error prints as one line).
pub(crate) fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    origin: &Path,
    prefix: &str,
) -> Result<T> {
    ::toml::from_str(text).map_err(|e| Error::File {
        path: origin.to_path_buf(),
        message: format!("{}{prefix}{}", position(text, e.span()), e.message().trim()),
    })
}

/// `line L, column C: ` of the start of `span` in `text` (1-based), or nothing.
fn position(text: &str, span: Option<std::ops::Range<usize>>) -> String {
    let Some(start) = span.map(|s| s.start.min(text.len())) else {
        return String::new();
    };
    let before = text.get(..start).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    format!("line {line}, column {column}: ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_toml_error_is_one_line_with_its_position() {
        let text = "a = 1\nb = [1, 2\nc = 3\n";
        let err = parse_toml::<::toml::Table>(text, Path::new("x.toml"), "")
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("x.toml: line 3, column 1: "), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
    }
}
