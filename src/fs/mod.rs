//! File helpers every layer may use, like `error`: atomic writes (nothing is
//! ever half-written) and reading a TOML file into its serde struct.

mod atomic;
mod toml;

pub(crate) use atomic::write_atomic;
pub(crate) use toml::{parse_toml, read_toml};
