//! Rerun recordings (`.rrd`) as files: the application id and timeline every
//! recording of eusbsp uses, and reading one back into a summary (with the
//! decoder of the SDK's release) for `eusbsp inspect`.

use crate::{Error, Result};
use std::collections::{BTreeMap, BTreeSet};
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

thread_local! {
    static DECODING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Whether this thread is in [`inspect_rrd`]'s decoder, whose panics are
/// caught and become errors: a panic hook may stay quiet then (the binary's
/// does, so that a corrupt file gives one error line).
pub fn decoding_recording() -> bool {
    DECODING.with(std::cell::Cell::get)
}

/// Checks the framing of an `.rrd` file before the decoder sees it: a
/// stream header (`RRF2`, 12 bytes), then messages of a 16-byte header
/// (kind, length, little-endian u64) and `length` bytes, up to an end
/// message (kind 0) and its footer. A corrupt length would make the decoder
/// allocate it (exabytes: the process aborts); here it is an error.
fn check_framing(bytes: &[u8]) -> std::result::Result<(), String> {
    let mut pos = 0usize;
    let u64_at = |at: usize| -> Option<u64> {
        bytes
            .get(at..at + 8)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
    };
    while pos < bytes.len() {
        if bytes.get(pos..pos + 4) == Some(b"RRF2".as_slice()) {
            pos += 12;
            continue;
        }
        let (Some(kind), Some(length)) = (u64_at(pos), u64_at(pos + 8)) else {
            return Err(format!("a message header at byte {pos} is cut off"));
        };
        pos += 16;
        let left = (bytes.len() - pos.min(bytes.len())) as u64;
        if length > left {
            return Err(format!(
                "the message at byte {} claims {length} bytes, {left} are left",
                pos - 16
            ));
        }
        pos += length as usize;
        if kind == 0 {
            // The end message; a footer (the recording's index) follows.
            return Ok(());
        }
    }
    Ok(())
}

/// Reads a recording and summarises it; errors name the file. A corrupt
/// file is an error, never a crash: the framing is checked first, and a
/// panic of the decoder (which trusts its input) becomes an error.
pub fn inspect_rrd(path: &Path) -> Result<RecordingSummary> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if bytes.get(..4) == Some(b"RRF2".as_slice()) {
        check_framing(&bytes).map_err(|message| Error::File {
            path: path.to_path_buf(),
            message: format!("not a readable Rerun recording: {message}"),
        })?;
    }
    DECODING.with(|d| d.set(true));
    let decoded = std::panic::catch_unwind(|| decode_rrd(path));
    DECODING.with(|d| d.set(false));
    decoded.unwrap_or_else(|panic| {
        let why = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        Err(Error::File {
            path: path.to_path_buf(),
            message: format!("not a readable Rerun recording: the decoder failed ({why})"),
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
