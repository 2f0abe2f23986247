//! A study's report (docs/design.md#report): `report.html` beside its
//! results, from the files alone, with the run's provenance.

mod html;
mod provenance;

pub use html::{check_report_replaceable, write_report, FINAL_TABLE, REPORT, STUDY_COPY};
pub use provenance::{git_commit, utc_timestamp, Provenance};

use crate::fs::write_atomic;
use crate::Result;
use std::path::{Path, PathBuf};

/// What `eusbsp run` keeps for the report beside the results: the
/// provenance, the printed final table and the study file's text; then the
/// report. Returns these four files, the report last.
pub fn record_run(
    out: &Path,
    provenance: &Provenance,
    final_table: &str,
    study_text: &str,
) -> Result<Vec<PathBuf>> {
    provenance.write(out)?;
    let write = |name: &str, text: &str| -> Result<PathBuf> {
        let path = out.join(name);
        write_atomic(&path, |w| std::io::Write::write_all(w, text.as_bytes()))?;
        Ok(path)
    };
    Ok(vec![
        Provenance::path(out),
        write(FINAL_TABLE, final_table)?,
        write(STUDY_COPY, study_text)?,
        write_report(out, &out.display().to_string())?,
    ])
}
