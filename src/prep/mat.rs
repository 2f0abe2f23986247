//! Reading MATLAB v5 (v7 compressed) MAT-files through `matrw`, with the
//! typed accessors data preparation needs: numbers of any numeric class as
//! f64, char arrays as text, and empty (0×0) arrays told apart from values.

use crate::{Error, Result};
use matrw::MatVariable;
use std::path::Path;

/// A loaded MAT-file and its path, for error messages.
pub struct MatFile {
    pub path: std::path::PathBuf,
    pub file: matrw::MatFile,
}

impl MatFile {
    /// Reads a MAT v5 file (compressed elements included). A truncated or
    /// corrupt file is an error naming it, never a panic.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        crate::fs::note_read(path);
        let file_error = |message: String| Error::File {
            path: path.to_path_buf(),
            message,
        };
        if bytes.len() < 128 {
            return Err(file_error(format!(
                "{} bytes: not a MAT-file (a MAT v5 file starts with a 128-byte header)",
                bytes.len()
            )));
        }
        check_framing(&bytes).map_err(file_error)?;
        // The parser reports malformed data as errors; a panic inside it on
        // data it does not expect is turned into one too.
        let loaded =
            crate::error::caught(|| matrw::load_matfile_from_u8(&bytes)).map_err(|why| {
                file_error(format!(
                    "the MAT-file reader failed on malformed data ({})",
                    crate::error::one_line(&why)
                ))
            })?;
        let file = loaded.map_err(|e| {
            file_error(format!(
                "cannot read the MAT-file (MAT v5 expected, not v7.3/HDF5): {e:?}"
            ))
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
        })
    }

    /// A top-level variable, or an error naming it.
    pub fn variable(&self, name: &str) -> Result<&MatVariable> {
        let v = &self.file[name];
        if matches!(v, MatVariable::Null) {
            return Err(Error::File {
                path: self.path.clone(),
                message: format!("no variable `{name}`"),
            });
        }
        Ok(v)
    }
}

/// Walks the top-level data elements after the header: each tag's size
/// must fit in the file, which catches a truncated download before parsing.
fn check_framing(bytes: &[u8]) -> std::result::Result<(), String> {
    let little = match &bytes[126..128] {
        b"IM" => true,
        b"MI" => false,
        other => {
            return Err(format!(
                "bad endian indicator {other:?} in the header: not a MAT v5 file"
            ))
        }
    };
    let word = |at: usize| -> u32 {
        let b = [bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]];
        if little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        }
    };
    let mut at = 128;
    let mut element = 0;
    while at < bytes.len() {
        if at + 8 > bytes.len() {
            return Err(format!(
                "truncated: element {element} at byte {at} has no complete tag"
            ));
        }
        let (kind, size) = (word(at), word(at + 4) as usize);
        let end = if kind >> 16 != 0 {
            at + 8 // small data element: data in the tag
        } else {
            let padded = if kind == 15 {
                size
            } else {
                size.div_ceil(8) * 8
            };
            at + 8 + padded
        };
        if at + 8 + size > bytes.len() {
            return Err(format!(
                "truncated: element {element} at byte {at} declares {size} bytes, only {} remain",
                bytes.len() - at - 8
            ));
        }
        at = end.min(bytes.len());
        element += 1;
    }
    Ok(())
}

/// The values of a numeric array of any class, as f64 (column-major);
/// `None` for a non-numeric variable.
pub fn numbers(v: &MatVariable) -> Option<Vec<f64>> {
    fn conv<T: Copy + Into<f64>>(v: Option<Vec<T>>) -> Option<Vec<f64>> {
        v.map(|x| x.into_iter().map(Into::into).collect())
    }
    v.to_vec_f64()
        .or_else(|| conv(v.to_vec_f32()))
        .or_else(|| conv(v.to_vec_i32()))
        .or_else(|| conv(v.to_vec_u32()))
        .or_else(|| conv(v.to_vec_i16()))
        .or_else(|| conv(v.to_vec_u16()))
        .or_else(|| conv(v.to_vec_i8()))
        .or_else(|| conv(v.to_vec_u8()))
        .or_else(|| {
            v.to_vec_i64()
                .map(|x| x.into_iter().map(|i| i as f64).collect())
        })
        .or_else(|| {
            v.to_vec_u64()
                .map(|x| x.into_iter().map(|i| i as f64).collect())
        })
}

/// A char array as text; `None` for anything else.
pub fn text(v: &MatVariable) -> Option<String> {
    v.to_vec_char().map(|c| c.into_iter().collect())
}

/// Whether a variable is an empty array (0×0 or any zero dimension).
pub fn is_empty(v: &MatVariable) -> bool {
    matches!(v, MatVariable::Null) || v.dim().contains(&0)
}
