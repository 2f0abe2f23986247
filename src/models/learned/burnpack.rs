//! Reading burn's burnpack files (`weights.bpk`) without burn, so that
//! eusbsp loads the models that training (`crates/eusbsp-train`) wrote
//! without building burn (docs/design.md#model-folder, #build).
//!
//! The format (burnpack version 1, as burn 0.22 writes it; all integers
//! little-endian): a 10-byte header — magic `0x4255524E` ("BURN") as u32,
//! the format version as u16, the byte length of the metadata as u32 — then
//! the metadata in CBOR, `{tensors: {name: {dtype, shape, data_offsets:
//! [start, end], param_id?}}, metadata?, scalars?}`, then the data section,
//! which starts at the next multiple of 256 bytes after the metadata; each
//! tensor's bytes lie at `data_offsets` relative to it. Only f32 tensors
//! are read (what `eusbsp train` writes). burn's own loader reads the same
//! files to the same bits: the tests of `crates/eusbsp-train/src/save.rs`.

use serde::Deserialize;
use std::collections::BTreeMap;

const MAGIC: u32 = 0x4255_524E;
const VERSION: u16 = 1;
const HEADER: usize = 10;
const ALIGNMENT: usize = 256;

/// One tensor of a burnpack file, its values in row-major order.
#[derive(Debug, Clone, PartialEq)]
pub struct PackedTensor {
    pub shape: Vec<usize>,
    pub values: Vec<f32>,
}

#[derive(Deserialize)]
struct Metadata {
    tensors: BTreeMap<String, Descriptor>,
}

#[derive(Deserialize)]
struct Descriptor {
    dtype: ciborium::Value,
    shape: Vec<u64>,
    data_offsets: (u64, u64),
}

/// The tensors of a burnpack file's bytes, by name; the error says what is
/// wrong with the bytes (the caller names the file).
pub fn parse(bytes: &[u8]) -> Result<BTreeMap<String, PackedTensor>, String> {
    let header = bytes.get(..HEADER).ok_or_else(|| {
        format!(
            "{} bytes, shorter than a burnpack header ({HEADER})",
            bytes.len()
        )
    })?;
    let u32_at =
        |i: usize| u32::from_le_bytes([header[i], header[i + 1], header[i + 2], header[i + 3]]);
    if u32_at(0) != MAGIC {
        return Err("not a burnpack file (its first 4 bytes are not \"NRUB\")".into());
    }
    let version = u16::from_le_bytes([header[4], header[5]]);
    if version != VERSION {
        return Err(format!(
            "burnpack format version {version}; this build reads version {VERSION}"
        ));
    }
    let metadata_len = u32_at(6) as usize;
    let metadata = bytes.get(HEADER..HEADER + metadata_len).ok_or_else(|| {
        format!(
            "its header announces {metadata_len} bytes of metadata, the file holds {}",
            bytes.len() - HEADER
        )
    })?;
    let metadata: Metadata =
        ciborium::from_reader(metadata).map_err(|e| format!("its metadata is not valid: {e}"))?;
    let data_start = (HEADER + metadata_len).div_ceil(ALIGNMENT) * ALIGNMENT;
    let data = bytes.get(data_start..).unwrap_or_default();
    metadata
        .tensors
        .into_iter()
        .map(|(name, d)| {
            let tensor = tensor(&d, data).map_err(|e| format!("tensor {name:?}: {e}"))?;
            Ok((name, tensor))
        })
        .collect()
}

fn tensor(d: &Descriptor, data: &[u8]) -> Result<PackedTensor, String> {
    if d.dtype.as_text() != Some("F32") {
        return Err(format!("dtype {:?}; only F32 is read", d.dtype));
    }
    let shape = d
        .shape
        .iter()
        .map(|&n| usize::try_from(n).map_err(|_| format!("dimension {n} is too large")))
        .collect::<Result<Vec<_>, _>>()?;
    let count = shape
        .iter()
        .try_fold(1usize, |acc, &n| acc.checked_mul(n))
        .ok_or_else(|| format!("shape {shape:?} overflows"))?;
    let (start, end) = d.data_offsets;
    let range = usize::try_from(start).ok().zip(usize::try_from(end).ok());
    let raw = range
        .filter(|(s, e)| s <= e)
        .and_then(|(s, e)| data.get(s..e))
        .ok_or_else(|| {
            format!(
                "data_offsets [{start}, {end}] lie outside the data section of {} bytes",
                data.len()
            )
        })?;
    if Some(raw.len()) != count.checked_mul(4) {
        return Err(format!(
            "{} bytes of data for shape {shape:?} (4 bytes per f32 value)",
            raw.len()
        ));
    }
    let values = raw
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok(PackedTensor { shape, values })
}

#[cfg(test)]
pub(crate) mod testing {
    //! A burnpack writer for the tests of the reader (burn writes the real ones).

    use super::*;
    use ciborium::Value;

    /// The bytes of a burnpack file holding `tensors` (f32, row-major).
    pub fn pack(tensors: &[(&str, Vec<usize>, Vec<f32>)]) -> Result<Vec<u8>, String> {
        let mut data = Vec::new();
        let mut entries = Vec::new();
        for (name, shape, values) in tensors {
            while data.len() % ALIGNMENT != 0 {
                data.push(0);
            }
            let start = data.len() as u64;
            data.extend(values.iter().flat_map(|v| v.to_le_bytes()));
            let descriptor = Value::Map(vec![
                (Value::Text("dtype".into()), Value::Text("F32".into())),
                (
                    Value::Text("shape".into()),
                    Value::Array(shape.iter().map(|&n| Value::from(n as u64)).collect()),
                ),
                (
                    Value::Text("data_offsets".into()),
                    Value::Array(vec![Value::from(start), Value::from(data.len() as u64)]),
                ),
            ]);
            entries.push((Value::Text(name.to_string()), descriptor));
        }
        let metadata = Value::Map(vec![(Value::Text("tensors".into()), Value::Map(entries))]);
        let mut cbor = Vec::new();
        ciborium::into_writer(&metadata, &mut cbor).map_err(|e| e.to_string())?;
        let mut bytes = MAGIC.to_le_bytes().to_vec();
        bytes.extend(VERSION.to_le_bytes());
        bytes.extend((cbor.len() as u32).to_le_bytes());
        bytes.extend(cbor);
        bytes.resize(bytes.len().div_ceil(ALIGNMENT) * ALIGNMENT, 0);
        bytes.extend(data);
        Ok(bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::testing::pack;
    use super::*;

    fn two() -> Result<Vec<u8>, String> {
        pack(&[
            (
                "a.weight",
                vec![2, 3],
                vec![1.0, -2.5, 3.0, 0.0, 1e-30, 7.0],
            ),
            ("a.bias", vec![3], vec![0.5, f32::MIN_POSITIVE, -0.0]),
        ])
    }

    #[test]
    fn tensors_are_read_back_exactly() -> Result<(), String> {
        let tensors = parse(&two()?)?;
        assert_eq!(tensors.len(), 2);
        assert_eq!(tensors["a.weight"].shape, vec![2, 3]);
        assert_eq!(
            tensors["a.weight"].values,
            vec![1.0, -2.5, 3.0, 0.0, 1e-30, 7.0]
        );
        let bias = &tensors["a.bias"].values;
        assert_eq!(bias[1].to_bits(), f32::MIN_POSITIVE.to_bits());
        assert_eq!(bias[2].to_bits(), (-0.0f32).to_bits());
        Ok(())
    }

    #[test]
    fn the_checked_in_model_is_read() -> Result<(), String> {
        // The model folder of the main job, written by burn's writer.
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/models/home005-scene/weights.bpk"
        );
        let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
        let tensors = parse(&bytes)?;
        let weight = &tensors["mean.0.layers.0.weight"];
        assert_eq!(weight.shape[0], 3, "the encoded viewpoint's width");
        assert_eq!(weight.values.len(), weight.shape.iter().product::<usize>());
        Ok(())
    }

    #[test]
    fn damaged_files_are_refused_with_what_is_wrong() -> Result<(), String> {
        let good = two()?;
        let err = |bytes: &[u8]| parse(bytes).err().unwrap_or_default();
        assert!(err(&good[..7]).contains("shorter than a burnpack header"));
        let mut bad = good.clone();
        bad[0] = b'X';
        assert!(err(&bad).starts_with("not a burnpack file"));
        let mut bad = good.clone();
        bad[4] = 2;
        assert!(err(&bad).contains("format version 2"));
        let mut bad = good.clone();
        bad[6..10].copy_from_slice(&1_000_000u32.to_le_bytes());
        assert!(err(&bad).contains("announces 1000000 bytes of metadata"));
        let mut bad = good.clone();
        bad[12] ^= 0xff;
        assert!(err(&bad).contains("metadata is not valid"), "{}", err(&bad));
        // Cut inside the last tensor's data.
        assert!(
            err(&good[..good.len() - 2]).contains("lie outside the data section"),
            "{}",
            err(&good[..good.len() - 2])
        );
        let wrong_shape = pack(&[("w", vec![2, 2], vec![1.0; 3])])?;
        assert_eq!(
            err(&wrong_shape),
            "tensor \"w\": 12 bytes of data for shape [2, 2] (4 bytes per f32 value)"
        );
        let overflow = pack(&[("w", vec![usize::MAX, 4], vec![])])?;
        assert!(err(&overflow).contains("overflows"));
        Ok(())
    }
}
