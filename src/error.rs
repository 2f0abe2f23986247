//! The library's error type: every failure names what was wrong and where.

use std::path::PathBuf;

/// Errors returned by the eusbsp library. Bad input names what it refers to
/// (a file and line, a file, or a field); a numerical failure names what
/// failed and why; [`Error::Context`] and [`Error::InFile`] add where, keeping
/// the error as their source. Each prints as one line.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading or writing a file failed. (The I/O error is part of the
    /// message, not a separate source, so a printer of the chain does not
    /// print it twice.)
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
    /// Bad input: a value (from a file, a flag or a caller) is invalid;
    /// `field` names it.
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
    /// A numerical failure on valid input: `what` failed, `why` says how
    /// (a covariance that lost positive definiteness, a singular system).
    #[error("{what}: {why}")]
    Numerical { what: String, why: String },
    /// An error with where it happened (`step 3: object 2`), the error kept
    /// as the source (its message repeated, as for [`Error::InFile`]).
    #[error("{context}: {source}")]
    Context {
        context: String,
        #[source]
        source: Box<Error>,
    },
    /// An error found while checking a file: the file named, the error kept
    /// as the source. (The message repeats the source's, so a printer that
    /// walks the chain skips a source its parent already says, as the
    /// binary does.)
    #[error("{}: {source}", path.display())]
    InFile {
        path: PathBuf,
        #[source]
        source: Box<Error>,
    },
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }

    /// Shorthand for [`Error::Numerical`].
    pub fn numerical(what: impl Into<String>, why: impl Into<String>) -> Self {
        Error::Numerical {
            what: what.into(),
            why: why.into(),
        }
    }

    /// `self`, found in `path` (see [`Error::InFile`]).
    pub fn in_file(self, path: impl Into<PathBuf>) -> Self {
        Error::InFile {
            path: path.into(),
            source: Box::new(self),
        }
    }

    /// `self`, with where it happened (see [`Error::Context`]).
    pub fn context(self, context: impl Into<String>) -> Self {
        Error::Context {
            context: context.into(),
            source: Box::new(self),
        }
    }

    /// Whether this is a numerical failure rather than bad input.
    pub fn is_numerical(&self) -> bool {
        match self {
            Error::Numerical { .. } => true,
            Error::InFile { source, .. } | Error::Context { source, .. } => source.is_numerical(),
            _ => false,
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

/// How the binaries end on an error: one line `error: …` ([`chain`]) and
/// exit status 1; a reader that stopped reading (`eusbsp inspect … | head`,
/// a broken pipe anywhere in the chain) is not an error, and exits 0.
pub fn exit_with(e: &(dyn std::error::Error + 'static)) -> ! {
    let mut cause = Some(e);
    while let Some(c) = cause {
        if c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
        {
            std::process::exit(0);
        }
        cause = c.source();
    }
    eprintln!("error: {}", chain(e));
    std::process::exit(1);
}

/// How the binaries print an error: the error and its sources, each source left out when the message above
/// it already says it (the library's errors repeat their source's message).
pub fn chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut out = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let text = s.to_string();
        // The library's errors end with their source's message.
        if !out.ends_with(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
        source = s.source();
    }
    // One line, whatever the message quotes (a key with a newline in it).
    out.replace('\n', "\\n").replace('\r', "\\r")
}

/// `message` on one line of at most 400 characters: errors of other crates
/// (Rerun's, serde_json's) can quote input over many lines.
pub(crate) fn one_line(message: &str) -> String {
    let line = message.split_whitespace().collect::<Vec<_>>().join(" ");
    if line.chars().count() > 400 {
        line.chars().take(400).collect::<String>() + " …"
    } else {
        line
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    #[test]
    fn kinds_survive_wrapping_and_sources_chain() -> std::result::Result<(), &'static str> {
        let numerical = Error::numerical("JLP factor", "singular whitening");
        assert!(numerical.is_numerical());
        let wrapped = numerical.context("step 3: object 2").in_file("run.jsonl");
        assert!(wrapped.is_numerical());
        assert_eq!(
            wrapped.to_string(),
            "run.jsonl: step 3: object 2: JLP factor: singular whitening"
        );
        // The chain keeps every level as a source.
        let context = wrapped.source().ok_or("no source")?;
        assert_eq!(
            context.to_string(),
            "step 3: object 2: JLP factor: singular whitening"
        );
        let inner = context.source().ok_or("no inner source")?;
        assert_eq!(inner.to_string(), "JLP factor: singular whitening");
        assert!(!Error::invalid("study.runs", "expected at least 1").is_numerical());
        Ok(())
    }

    #[test]
    fn decoder_messages_are_folded_to_one_short_line() {
        assert_eq!(
            one_line("Chunk is not sorted:\n[\n  [1, 2],\n]"),
            "Chunk is not sorted: [ [1, 2], ]"
        );
        let long = one_line(&"x ".repeat(1000));
        assert!(
            long.ends_with(" …") && long.chars().count() == 402,
            "{long}"
        );
    }
}
