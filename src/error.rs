//! The library's error type: every failure names what was wrong and where.

use std::path::PathBuf;

/// Errors returned by the eusbsp library, by what failed: bad input names
/// what it refers to (a file and line, a file, or a field); a numerical
/// failure names what failed and why, and keeps its data for a caller
/// ([`Error::detail`]); I/O names the file. [`Error::Context`] and
/// [`Error::InFile`] add where. Each prints as one line that says it all:
/// a wrapper prints its part and what it wraps, and is not also a `source()`
/// (so a printer of the chain repeats nothing, with no matching of text).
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
    /// (a covariance that lost positive definiteness, a singular system);
    /// `detail`, where there is one, is the failure as data (the graph's
    /// `SingularSystem` names the variable no factor constrains).
    #[error("{what}: {why}")]
    Numerical {
        what: String,
        why: String,
        detail: Option<Box<dyn std::error::Error + Send + Sync>>,
    },
    /// An error with where it happened (`step 3: object 2`).
    #[error("{context}: {inner}")]
    Context { context: String, inner: Box<Error> },
    /// An error found while checking a file: the file named.
    #[error("{}: {inner}", path.display())]
    InFile { path: PathBuf, inner: Box<Error> },
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }

    /// Shorthand for [`Error::Numerical`] without data.
    pub fn numerical(what: impl Into<String>, why: impl Into<String>) -> Self {
        Error::Numerical {
            what: what.into(),
            why: why.into(),
            detail: None,
        }
    }

    /// A numerical failure of `what` whose data is `detail` (its message is `why`).
    pub fn numerical_with(
        what: impl Into<String>,
        detail: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        Error::Numerical {
            what: what.into(),
            why: detail.to_string(),
            detail: Some(Box::new(detail)),
        }
    }

    /// The error this one wraps at its core (itself when it wraps none).
    pub fn root(&self) -> &Error {
        match self {
            Error::InFile { inner, .. } | Error::Context { inner, .. } => inner.root(),
            other => other,
        }
    }

    /// A numerical failure's data of type `T`, through any wrapping (e.g.
    /// the graph's `SingularSystem`, to learn which variable is unconstrained).
    pub fn detail<T: std::error::Error + 'static>(&self) -> Option<&T> {
        match self.root() {
            Error::Numerical {
                detail: Some(d), ..
            } => d.downcast_ref::<T>(),
            _ => None,
        }
    }

    /// `self`, found in `path` (see [`Error::InFile`]).
    pub fn in_file(self, path: impl Into<PathBuf>) -> Self {
        Error::InFile {
            path: path.into(),
            inner: Box::new(self),
        }
    }

    /// `self`, with where it happened (see [`Error::Context`]).
    pub fn context(self, context: impl Into<String>) -> Self {
        Error::Context {
            context: context.into(),
            inner: Box::new(self),
        }
    }

    /// Whether this is a numerical failure rather than bad input.
    pub fn is_numerical(&self) -> bool {
        matches!(self.root(), Error::Numerical { .. })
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

/// How the binaries print an error: the error and each of its sources,
/// joined by ": " (the library's errors say all in their own message and
/// have no source; the binary's context, anyhow's, has the library's as its source).
pub fn chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut out = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        out.push_str(": ");
        out.push_str(&s.to_string());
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

/// A number as an error line shows it: plain when it reads well, else in
/// exponent form (1e308 as `1e308`, not as its 309 digits).
pub fn readable(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-4..1e6).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// Refuses a count outside 1 to `max`: every count a file or a flag sets
/// (steps, samples, simulations, components, points) has one bound, so a
/// typo (1e12) is refused at its field instead of filling the memory.
pub fn check_count(field: impl Into<String>, value: usize, max: usize) -> Result<()> {
    if (1..=max).contains(&value) {
        return Ok(());
    }
    Err(Error::invalid(
        field,
        format!("expected 1 to {max}, got {value}"),
    ))
}

thread_local! {
    static CATCHING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs a third-party parser that may panic on malformed data (a MAT-file,
/// a recording's decoder) and turns its panic into `Err(why)`. While it
/// runs, [`panics_are_caught`] is true on this thread, so that a panic hook
/// prints nothing (the binary's does not): a bad file gives one error line,
/// never a backtrace.
pub fn caught<T>(f: impl FnOnce() -> T) -> std::result::Result<T, String> {
    let before = CATCHING.with(|c| c.replace(true));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    CATCHING.with(|c| c.set(before));
    result.map_err(|panic| {
        panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_default()
    })
}

/// Whether this thread is inside [`caught`], whose panics become errors.
pub fn panics_are_caught() -> bool {
    CATCHING.with(std::cell::Cell::get)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    /// Numbers in error lines: plain in [10⁻⁴, 10⁶), exponent form outside;
    /// every form parses back to the same f64.
    #[test]
    fn numbers_print_readably_and_exactly() {
        for (v, shown) in [
            (1e308, "1e308"),
            (-1e300, "-1e300"),
            (0.5, "0.5"),
            (-7.0, "-7"),
            (0.0, "0"),
            (1e-300, "1e-300"),
            (123456.0, "123456"),
            (1e6, "1e6"),
            (f64::NAN, "NaN"),
        ] {
            assert_eq!(readable(v), shown);
            if v.is_finite() {
                assert_eq!(shown.parse::<f64>().ok(), Some(v));
            }
        }
        assert!(check_count("x", 1, 1).is_ok());
        for bad in [0, 2] {
            let err = check_count("x", bad, 1).unwrap_err().to_string();
            assert_eq!(err, format!("x: expected 1 to 1, got {bad}"));
        }
    }

    /// A failure's data, for a caller that branches on it.
    #[derive(Debug, PartialEq)]
    struct Unconstrained(u32);
    impl std::fmt::Display for Unconstrained {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "x{} is not constrained", self.0)
        }
    }
    impl std::error::Error for Unconstrained {}

    #[test]
    fn kinds_and_data_survive_wrapping_and_print_once() -> std::result::Result<(), &'static str> {
        let numerical = Error::numerical_with("factor graph", Unconstrained(3));
        assert!(numerical.is_numerical());
        let wrapped = numerical.context("step 3: object 2").in_file("run.jsonl");
        assert!(wrapped.is_numerical());
        assert_eq!(wrapped.detail::<Unconstrained>(), Some(&Unconstrained(3)));
        assert_eq!(wrapped.detail::<std::io::Error>().map(|_| ()), None);
        let text = "run.jsonl: step 3: object 2: factor graph: x3 is not constrained";
        assert_eq!(wrapped.to_string(), text);
        // No source repeats what the message says: the chain prints it once.
        assert!(wrapped.source().is_none());
        assert_eq!(chain(&wrapped), text);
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
