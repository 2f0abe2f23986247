//! File helpers every layer may use, like `error`: atomic writes (nothing is
//! ever half-written), the checks of outputs before anything is written (against
//! every file a command reads, noted as it is read), reading
//! text (a BOM dropped) and a TOML file into its serde struct.

mod atomic;
mod outputs;
mod reads;
mod text;
mod toml;

pub(crate) use atomic::write_atomic;
pub use outputs::{check_folder_spares_inputs, check_output_path, check_outputs_spare_inputs};
pub(crate) use reads::note as note_read;
pub use reads::reads_during;
pub(crate) use text::read_text;
pub(crate) use toml::{parse_toml, read_toml};
