//! Reading and writing measurement logs (JSON Lines), whole or not at all.

use super::validate::{unsupported_version, StepChecker};
use super::{
    MeasurementHeader, MeasurementLog, MeasurementSummary, ObjectSummary, Step, FORMAT, VERSION,
};
use crate::{Error, Result};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;

/// Minimal view of the header, read before the full header so that a file of
/// another format or version gets a message about that, not about fields.
#[derive(Deserialize)]
pub(super) struct HeaderProbe {
    format: Option<String>,
    version: Option<u64>,
}

impl MeasurementLog {
    /// Checks the header and every step; errors name the step and field.
    pub fn validate(&self) -> Result<()> {
        self.header.validate()?;
        let mut checker = StepChecker::new(&self.header);
        self.steps.iter().try_for_each(|s| checker.check(s))
    }

    /// Validates the log, then writes it to `path` atomically: into a
    /// temporary file in the same folder, renamed over `path` once complete,
    /// so readers never see a half-written log. Creates missing parent folders.
    pub fn write(&self, path: &Path) -> Result<()> {
        self.validate()?;
        crate::fs::write_atomic(path, |w| self.write_lines(w))
    }

    /// Validates the log and writes it as JSON Lines to `w` (deterministic:
    /// the same log always gives the same bytes). I/O errors name the path
    /// `<writer>`.
    pub fn to_writer<W: Write>(&self, mut w: W) -> Result<()> {
        self.validate()?;
        self.write_lines(&mut w)
            .and_then(|()| w.flush())
            .map_err(|e| Error::io("<writer>", e))
    }

    fn write_lines<W: Write>(&self, w: &mut W) -> std::io::Result<()> {
        serde_json::to_writer(&mut *w, &self.header)?;
        w.write_all(b"\n")?;
        for step in &self.steps {
            serde_json::to_writer(&mut *w, step)?;
            w.write_all(b"\n")?;
        }
        Ok(())
    }

    /// Reads and validates a log, line by line. Every problem is reported as
    /// [`Error::Line`] with the 1-based line number; blank lines are allowed
    /// only at the end of the file.
    pub fn read(path: &Path) -> Result<MeasurementLog> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        crate::fs::note_read(path);
        read_lines(BufReader::new(file), path)
    }

    /// Counts and names for a quick look at a log (`eusbsp inspect`).
    pub fn summary(&self) -> MeasurementSummary {
        let mut counts: BTreeMap<u32, usize> = BTreeMap::new();
        for obs in self.steps.iter().flat_map(|s| &s.observations) {
            *counts.entry(obs.object).or_default() += 1;
        }
        let truth = |id: u32| {
            self.header
                .ground_truth
                .as_ref()
                .and_then(|gt| gt.objects.iter().find(|o| o.id == id))
                .map(|o| o.class)
        };
        MeasurementSummary {
            classes: self.header.classes.clone(),
            classifier_model: self.header.classifier_model.clone(),
            steps: self.steps.len(),
            objects: self
                .header
                .prior
                .objects
                .iter()
                .map(|o| ObjectSummary {
                    id: o.id,
                    true_class: truth(o.id),
                    observations: counts.get(&o.id).copied().unwrap_or(0),
                })
                .collect(),
            cloud_size: self.cloud_size(),
        }
    }

    /// Number of candidate classes m.
    pub fn num_classes(&self) -> usize {
        self.header.classes.len()
    }

    /// Cloud size |W| (of the first observation; all are equal in a valid
    /// log), or `None` if nothing is observed.
    pub fn cloud_size(&self) -> Option<usize> {
        self.steps
            .iter()
            .flat_map(|s| &s.observations)
            .next()
            .map(|o| o.gamma.len())
    }
}

/// Reads a log from `reader`; `path` only names the file in errors.
pub(super) fn read_lines<R: BufRead>(reader: R, path: &Path) -> Result<MeasurementLog> {
    let at = |line: usize, message: String| Error::Line {
        path: path.to_path_buf(),
        line,
        message,
    };
    let from_invalid = |line: usize, e: Error| match e {
        Error::Invalid { field, message } => at(line, format!("{field}: {message}")),
        other => other.context(format!("{}:{line}", path.display())),
    };
    let mut header: Option<(MeasurementHeader, StepChecker)> = None;
    let mut steps = Vec::new();
    let mut first_blank: Option<usize> = None;
    for (i, text) in reader.lines().enumerate() {
        let n = i + 1;
        let text = text.map_err(|e| match e.kind() {
            std::io::ErrorKind::InvalidData => at(n, format!("not valid UTF-8 text: {e}")),
            _ => Error::io(path, e),
        })?;
        // A BOM before the header is dropped, as by every reader (crate::fs::read_text).
        let text = match text.strip_prefix('\u{feff}') {
            Some(rest) if n == 1 => rest.to_string(),
            _ => text,
        };
        if text.trim().is_empty() {
            first_blank.get_or_insert(n);
            continue;
        }
        if let Some(b) = first_blank {
            let what = if header.is_some() {
                "a step line"
            } else {
                "the header"
            };
            return Err(at(
                b,
                format!("blank line, expected {what} (blank lines are allowed only at the end)"),
            ));
        }
        let json_err = |e: serde_json::Error, what: &str| {
            // Each line is parsed alone, so serde_json's "line 1" is noise.
            let full = e.to_string();
            let msg = full
                .strip_suffix(&format!(" at line {} column {}", e.line(), e.column()))
                .unwrap_or(&full);
            let hint = if msg.contains("out of range") {
                " (numbers must be finite)"
            } else {
                ""
            };
            at(
                n,
                format!(
                    "malformed JSON at column {}, expected {what}: {msg}{hint}",
                    e.column()
                ),
            )
        };
        match &mut header {
            None => {
                let probe: HeaderProbe =
                    serde_json::from_str(&text).map_err(|e| json_err(e, "the header object"))?;
                match probe.format.as_deref() {
                    Some(FORMAT) => {}
                    found => {
                        return Err(at(
                            n,
                            format!(
                                "format: found {found:?}, expected {FORMAT:?} in the header line"
                            ),
                        ))
                    }
                }
                match probe.version {
                    Some(v) if v == u64::from(VERSION) => {}
                    Some(v) => return Err(from_invalid(n, unsupported_version(v))),
                    None => return Err(at(n, format!("version: missing, expected {VERSION}"))),
                }
                let h: MeasurementHeader =
                    serde_json::from_str(&text).map_err(|e| json_err(e, "the header object"))?;
                h.validate().map_err(|e| from_invalid(n, e))?;
                let checker = StepChecker::new(&h);
                header = Some((h, checker));
            }
            Some((_, checker)) => {
                let step: Step =
                    serde_json::from_str(&text).map_err(|e| json_err(e, "a step object"))?;
                checker.check(&step).map_err(|e| from_invalid(n, e))?;
                steps.push(step);
            }
        }
    }
    match header {
        Some((header, _)) => Ok(MeasurementLog { header, steps }),
        None => Err(at(
            first_blank.unwrap_or(1),
            format!("empty file, expected a header line with \"format\": {FORMAT:?}"),
        )),
    }
}
