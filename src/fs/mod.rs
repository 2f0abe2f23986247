//! File helpers every layer may use, like `error`: atomic writes (nothing is
//! ever half-written), reading text (a BOM dropped) and a TOML file into its serde struct.

mod atomic;
mod text;
mod toml;

pub(crate) use atomic::write_atomic;
pub(crate) use text::read_text;
pub(crate) use toml::{parse_toml, read_toml};
