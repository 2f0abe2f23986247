//! Where a study's results came from (`provenance.json` beside them): the
//! crate and commit that made them, the command, the seeds, when and how
//! long. Written by `eusbsp run`, read back by `eusbsp report`.

use crate::fs::write_atomic;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::SystemTime;

/// The provenance of one `eusbsp run`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    pub study: String,
    /// closed loop, sequential, DA-aware SLAM or multi-robot.
    pub kind: String,
    pub crate_version: String,
    /// `git describe --always --dirty` of the checkout the binary was
    /// built from, when it is one.
    pub git_commit: Option<String>,
    /// The command line, as run.
    pub command: Vec<String>,
    /// The study file (`None`: the embedded default study).
    pub config_file: Option<String>,
    pub seeds: Vec<u64>,
    /// Start, UTC, `YYYY-MM-DDTHH:MM:SSZ`.
    pub started_utc: String,
    pub seconds: f64,
    /// Worker threads (rayon's pool: the cores used).
    pub threads: usize,
    /// The files the run wrote (names in the folder): the report shows
    /// these, not what an earlier run left beside them (empty: the folder's).
    #[serde(default)]
    pub files: Vec<String>,
}

impl Provenance {
    /// The provenance of the study `name` of `kind` run over `seeds` from
    /// `config_file` (`None`: the embedded default) by `command`, started
    /// at `started` and ending now, having written `files` (those in `out`
    /// are kept).
    #[allow(clippy::too_many_arguments)]
    pub fn of_run(
        name: &str,
        kind: &str,
        seeds: Vec<u64>,
        config_file: Option<&Path>,
        command: Vec<String>,
        started: SystemTime,
        files: &[PathBuf],
        out: &Path,
    ) -> Self {
        Provenance {
            study: name.to_string(),
            kind: kind.to_string(),
            crate_version: env!("CARGO_PKG_VERSION").to_string(),
            git_commit: git_commit(),
            command,
            config_file: config_file.map(|p| p.display().to_string()),
            seeds,
            started_utc: utc_timestamp(
                started
                    .duration_since(SystemTime::UNIX_EPOCH)
                    .map_or(0, |d| d.as_secs()),
            ),
            seconds: started.elapsed().map_or(0.0, |d| d.as_secs_f64()),
            threads: rayon::current_num_threads(),
            files: files
                .iter()
                .filter_map(|f| f.strip_prefix(out).ok())
                .map(|f| f.display().to_string())
                .collect(),
        }
    }

    /// The provenance file of a study folder.
    pub fn path(out: &Path) -> PathBuf {
        out.join("provenance.json")
    }

    pub fn write(&self, out: &Path) -> Result<()> {
        let path = Self::path(out);
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| Error::invalid("provenance", e.to_string()))?;
        write_atomic(&path, |w| std::io::Write::write_all(w, text.as_bytes()))
    }

    /// Reads `out/provenance.json`; `None` when there is none (results of
    /// an older release), an error naming the file when it is malformed.
    pub fn read(out: &Path) -> Result<Option<Self>> {
        let path = Self::path(out);
        if !path.exists() {
            return Ok(None);
        }
        let text = crate::fs::read_text(&path)?;
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| Error::File {
                path: path.clone(),
                message: format!(
                    "not a provenance file (line {}, column {}): {e}",
                    e.line(),
                    e.column()
                ),
            })
    }
}

/// `git describe --always --dirty` of the source checkout this crate was
/// built from, or `None` (no git, not a checkout: an installed binary).
pub fn git_commit() -> Option<String> {
    let out = std::process::Command::new("git")
        .args(["-C", env!("CARGO_MANIFEST_DIR")])
        .args(["describe", "--always", "--dirty", "--abbrev=12"])
        .stderr(std::process::Stdio::null())
        .output()
        .ok()?;
    let text = String::from_utf8(out.stdout).ok()?;
    (out.status.success() && !text.trim().is_empty()).then(|| text.trim().to_string())
}

/// Seconds since the Unix epoch as `YYYY-MM-DDTHH:MM:SSZ` (proleptic
/// Gregorian, UTC), by the days-to-civil algorithm of H. Hinnant.
pub fn utc_timestamp(unix_seconds: u64) -> String {
    let days = (unix_seconds / 86_400) as i64;
    let rem = unix_seconds % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3_600,
        rem % 3_600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_match_known_dates() {
        assert_eq!(utc_timestamp(0), "1970-01-01T00:00:00Z");
        // `date -u -d @951782400`: the leap day of 2000.
        assert_eq!(utc_timestamp(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(utc_timestamp(1_798_761_599), "2026-12-31T23:59:59Z");
        assert_eq!(utc_timestamp(4_107_542_400), "2100-03-01T00:00:00Z");
    }

    #[test]
    fn provenance_round_trips_and_a_bad_file_names_itself(
    ) -> std::result::Result<(), Box<dyn std::error::Error>> {
        let dir = tempfile::tempdir()?;
        let p = Provenance {
            study: "s".into(),
            kind: "closed loop".into(),
            crate_version: "0.1.0".into(),
            git_commit: None,
            command: vec!["eusbsp".into(), "run".into()],
            config_file: None,
            seeds: vec![1, 2],
            started_utc: utc_timestamp(0),
            seconds: 1.5,
            threads: 2,
            files: vec!["summary.csv".into()],
        };
        assert_eq!(Provenance::read(dir.path())?, None);
        p.write(dir.path())?;
        assert_eq!(Provenance::read(dir.path())?, Some(p));
        std::fs::write(Provenance::path(dir.path()), "{\"study\": 3}")?;
        let e = match Provenance::read(dir.path()) {
            Ok(_) => return Err("a malformed provenance.json was accepted".into()),
            Err(e) => e.to_string(),
        };
        assert!(e.contains("provenance.json") && e.contains("line 1"), "{e}");
        Ok(())
    }
}
