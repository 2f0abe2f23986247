//! File helpers every layer may use, like `error`: atomic writes (nothing is
//! ever half-written), the checks of outputs before anything is written, reading
//! text (a BOM dropped) and a TOML file into its serde struct.

mod atomic;
mod outputs;
mod text;
mod toml;

pub(crate) use atomic::write_atomic;
pub use outputs::{check_output_path, check_outputs_spare_inputs};
pub(crate) use text::read_text;
pub(crate) use toml::{parse_toml, read_toml};
