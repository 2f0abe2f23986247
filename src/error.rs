//! The library's error type: every failure names what was wrong and where.

use std::path::PathBuf;

/// Errors returned by the eusbsp library. Each variant names the input it
/// refers to (a file and line, a file, or a field) so the binary can print
/// one clear line.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading or writing a file failed. (The I/O error is part of the
    /// message, not a separate source, so `{:#}` does not print it twice.)
    #[error("{}: {error}", path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A line of a line-oriented file (JSON Lines) is invalid.
    #[error("{}:{line}: {message}", path.display())]
    Line {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// A whole file (a TOML config, a model) is invalid.
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
    /// A value handed to a function is invalid; `field` names it.
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }

    /// Shorthand for [`Error::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            error: source,
        }
    }
}

/// Result alias of the library.
pub type Result<T, E = Error> = std::result::Result<T, E>;
