//! Rerun recordings (`.rrd`) as files: the application id and timeline every
//! recording of eusbsp uses, and reading one back into a summary (with the
//! decoder of the SDK's release) for `eusbsp inspect`.

use crate::{Error, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// The recordings' application id.
pub const APPLICATION_ID: &str = "eusbsp";
/// The recordings' one timeline: the step index k (a sequence).
pub const TIMELINE: &str = "step";
/// What a recording holds, as `eusbsp inspect FILE.rrd` prints it.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct RecordingSummary {
    pub application_ids: BTreeSet<String>,
    pub recordings: BTreeSet<String>,
    /// Each timeline's first and last time.
    pub timelines: BTreeMap<String, (i64, i64)>,
    pub entities: BTreeMap<String, EntitySummary>,
    /// `metrics/<method>/<metric>`: the value at the last step, per method.
    pub final_metrics: BTreeMap<String, BTreeMap<String, f64>>,
    /// Chunks of the blueprint (the layout), counted apart from the data.
    pub blueprint_chunks: usize,
}

/// One entity path of a recording.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct EntitySummary {
    pub archetypes: BTreeSet<String>,
    /// Rows logged on the `step` timeline.
    pub rows: usize,
    /// Rows logged as static.
    pub static_rows: usize,
    /// Rows per step.
    pub rows_per_step: BTreeMap<i64, usize>,
    /// The colours logged (`#rrggbb`, `#rrggbbaa` when see-through).
    pub colours: BTreeSet<String>,
}

/// The framing of an `.rrd` file, walked before the decoder sees it and
/// reading only the frames' headers (never more than the file holds): a
/// stream header (`RRF2`, 12 bytes), then messages of a 16-byte header
/// (kind, length, little-endian u64) and `length` bytes, up to an end
/// message (kind 0) and the stream footer. A corrupt length or footer
/// would make the decoder allocate what it claims (102 GB for one flipped
/// byte of the footer: the process aborts); here it is an error. Returns
/// whether the end message was reached.
fn framing(file: &mut (impl Read + Seek), len: u64) -> std::result::Result<bool, String> {
    let mut read_at = |at: u64, n: usize| -> std::result::Result<Option<Vec<u8>>, String> {
        if at.saturating_add(n as u64) > len {
            return Ok(None);
        }
        let mut buf = vec![0; n];
        file.seek(SeekFrom::Start(at))
            .and_then(|_| file.read_exact(&mut buf))
            .map_err(|e| e.to_string())?;
        Ok(Some(buf))
    };
    let u64_of =
        |b: &[u8], at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap_or([0; 8]));
    let mut pos = 0u64;
    while pos < len {
        if read_at(pos, 12)?.is_some_and(|h| &h[..4] == b"RRF2") {
            pos += 12;
            continue;
        }
        let Some(head) = read_at(pos, 16)? else {
            return Err(format!("a message header at byte {pos} is cut off"));
        };
        let (kind, length) = (u64_of(&head, 0), u64_of(&head, 8));
        pos += 16;
        let left = len - pos;
        if length > left {
            return Err(format!(
                "the message at byte {} claims {length} bytes, {left} are left",
                pos - 16
            ));
        }
        let start = pos;
        pos += length;
        if kind == 0 {
            // The end message (the recording's index) and the stream footer
            // pointing at it: one entry (start, length, checksum), then
            // "RRF2", "FOOT" and the entry count, which the decoder
            // allocates: it must be 1, and the entry the end message.
            if pos == len {
                return Ok(true);
            }
            let footer = read_at(pos, 32)?.filter(|_| len - pos == 32);
            let whole = footer.is_some_and(|f| {
                &f[20..28] == b"RRF2FOOT"
                    && f[28..32] == 1u32.to_le_bytes()
                    && (u64_of(&f, 0), u64_of(&f, 8)) == (start, length)
            });
            return if whole {
                Ok(true)
            } else {
                Err(format!(
                    "the stream footer after byte {pos} is not the one entry pointing at the \
                     end message"
                ))
            };
        }
    }
    Ok(false)
}

/// A regular file opened for reading, and its length (a device such as
/// /dev/zero never ends: refused).
fn open_regular(path: &Path) -> Result<(std::fs::File, u64)> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: "not a regular file".into(),
        });
    }
    Ok((file, meta.len()))
}

/// Checks that a recording just written is whole: framed right up to its
/// end message (a file cut short by a full disk lacks it).
pub fn check_complete(path: &Path) -> Result<()> {
    let (mut file, len) = open_regular(path)?;
    let mut magic = [0u8; 4];
    let why = if len < 4 || file.read_exact(&mut magic).is_err() || &magic != b"RRF2" {
        Err("no stream header".to_string())
    } else {
        match framing(&mut file, len) {
            Ok(true) => Ok(()),
            Ok(false) => Err(format!("it ends after {len} bytes without its end message")),
            Err(e) => Err(e),
        }
    };
    why.map_err(|message| Error::File {
        path: path.to_path_buf(),
        message,
    })
}

/// Reads a recording and summarises it; errors name the file. A corrupt
/// file is an error, never a crash: the framing is checked first, and a
/// panic of the decoder (which trusts its input) becomes an error.
pub fn inspect_rrd(path: &Path) -> Result<RecordingSummary> {
    let (mut file, len) = open_regular(path)?;
    crate::fs::note_read(path);
    let mut magic = [0u8; 4];
    if file.read_exact(&mut magic).is_ok() && &magic == b"RRF2" {
        framing(&mut file, len).map_err(|message| Error::File {
            path: path.to_path_buf(),
            message: format!("not a readable Rerun recording: {message}"),
        })?;
    }
    crate::error::caught(|| decode_rrd(path)).unwrap_or_else(|why| {
        Err(Error::File {
            path: path.to_path_buf(),
            message: format!(
                "not a readable Rerun recording: the decoder failed ({})",
                crate::error::one_line(&why)
            ),
        })
    })
}

fn decode_rrd(path: &Path) -> Result<RecordingSummary> {
    use rerun::external::re_log_encoding::DecoderApp;
    use rerun::log::{Chunk, LogMsg};
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let size = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let bad = |message: String| Error::File {
        path: path.to_path_buf(),
        message: crate::error::one_line(&message),
    };
    let mut summary = RecordingSummary::default();
    // (step, value) of the latest row of each metric.
    let mut last: BTreeMap<(String, String), (i64, f64)> = BTreeMap::new();
    let timeline = rerun::TimelineName::from_static_str(TIMELINE);
    let scalars = rerun::ComponentIdentifier::from("Scalars:scalars");
    let mut messages = 0usize;
    let mut decoder = DecoderApp::decode_lazy(std::io::BufReader::new(file));
    for msg in decoder.by_ref() {
        let msg = msg.map_err(|e| {
            bad(format!(
                "not a readable Rerun recording (after {messages} messages): {e}"
            ))
        })?;
        messages += 1;
        match msg {
            LogMsg::SetStoreInfo(info) => {
                let id = &info.info.store_id;
                if id.kind() == rerun::StoreKind::Recording {
                    summary
                        .application_ids
                        .insert(id.application_id().to_string());
                    summary.recordings.insert(id.recording_id().to_string());
                }
            }
            LogMsg::ArrowMsg(store, arrow) => {
                if store.kind() != rerun::StoreKind::Recording {
                    summary.blueprint_chunks += 1;
                    continue;
                }
                let chunk = Chunk::from_arrow_msg(&arrow)
                    .map_err(|e| bad(format!("invalid chunk: {e}")))?;
                let path = chunk.entity_path().to_string();
                let path = path.strip_prefix('/').unwrap_or(&path).to_string();
                for (name, column) in chunk.timelines() {
                    let range = column.time_range();
                    let entry = summary
                        .timelines
                        .entry(name.to_string())
                        .or_insert((i64::MAX, i64::MIN));
                    entry.0 = entry.0.min(range.min().as_i64());
                    entry.1 = entry.1.max(range.max().as_i64());
                }
                let entity = summary.entities.entry(path.clone()).or_default();
                for d in chunk.component_descriptors() {
                    if let Some(a) = d.archetype {
                        entity.archetypes.insert(a.short_name().to_string());
                    }
                    if d.component.as_str().ends_with(":colors") {
                        for colours in chunk.iter_slices::<u32>(d.component) {
                            entity
                                .colours
                                .extend(colours.iter().map(|&c| colour_hex(c)));
                        }
                    }
                }
                if chunk.is_static() {
                    entity.static_rows += chunk.num_rows();
                    continue;
                }
                let times: Vec<i64> = chunk
                    .iter_indices(&timeline)
                    .map(|(t, _)| t.as_i64())
                    .collect();
                entity.rows += times.len();
                for t in &times {
                    *entity.rows_per_step.entry(*t).or_default() += 1;
                }
                let mut parts = path.split('/');
                if let (Some("metrics"), Some(method), Some(metric), None) =
                    (parts.next(), parts.next(), parts.next(), parts.next())
                {
                    for (t, values) in times.iter().zip(chunk.iter_slices::<f64>(scalars)) {
                        if let Some(&v) = values.first() {
                            let key = (method.to_string(), metric.to_string());
                            if last.get(&key).is_none_or(|(s, _)| *t >= *s) {
                                last.insert(key, (*t, v));
                            }
                        }
                    }
                }
            }
            LogMsg::BlueprintActivationCommand(_) => {}
        }
    }
    if messages == 0 {
        return Err(bad("empty: no Rerun messages".into()));
    }
    // The decoder stops quietly at a partial message (a stream still being
    // written); a file must decode to its end.
    let decoded = decoder.num_bytes_processed();
    if decoded < size {
        return Err(bad(format!(
            "truncated: only the first {decoded} of {size} bytes decode \
             (was the run interrupted while writing it?)"
        )));
    }
    for ((method, metric), (_, v)) in last {
        summary
            .final_metrics
            .entry(method)
            .or_default()
            .insert(metric, v);
    }
    Ok(summary)
}

/// A Rerun colour (0xRRGGBBAA) as `#rrggbb`, with `aa` when not opaque.
fn colour_hex(rgba: u32) -> String {
    let [r, g, b, a] = rgba.to_be_bytes();
    if a == 255 {
        format!("#{r:02x}{g:02x}{b:02x}")
    } else {
        format!("#{r:02x}{g:02x}{b:02x}{a:02x}")
    }
}

impl std::fmt::Display for RecordingSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let join = |s: &BTreeSet<String>| s.iter().cloned().collect::<Vec<_>>().join(", ");
        writeln!(f, "application id: {}", join(&self.application_ids))?;
        writeln!(f, "recordings: {}", join(&self.recordings))?;
        for (name, (a, b)) in &self.timelines {
            writeln!(f, "timeline {name}: {a}..={b}")?;
        }
        writeln!(
            f,
            "entities: {} (blueprint: {} chunks)",
            self.entities.len(),
            self.blueprint_chunks
        )?;
        for (path, e) in &self.entities {
            let archetypes = join(&e.archetypes);
            let mut parts = Vec::new();
            if e.rows > 0 {
                parts.push(format!(
                    "{} row(s) over {} step(s)",
                    e.rows,
                    e.rows_per_step.len()
                ));
            }
            if e.static_rows > 0 {
                parts.push(format!("{} static row(s)", e.static_rows));
            }
            if !e.colours.is_empty() {
                parts.push(format!("colours {}", join(&e.colours)));
            }
            writeln!(f, "  {path} [{archetypes}]: {}", parts.join(", "))?;
        }
        writeln!(f, "final metrics:")?;
        for (method, metrics) in &self.final_metrics {
            let values: Vec<String> = metrics.iter().map(|(k, v)| format!("{k} {v:.6}")).collect();
            writeln!(f, "  {method}: {}", values.join(", "))?;
        }
        Ok(())
    }
}
