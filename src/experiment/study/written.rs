//! What a study wrote, and what it could not write without failing.

use crate::experiment::study::rows::write_rows;
use crate::viz::plot::LinePlot;
use crate::viz::style::FigureFormats;
use crate::Result;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The files a study (or one of its runs) wrote, in the order written, and
/// its warnings: what could not be written without failing the study
/// (figures when no font is found; CSV files and logs always are).
#[derive(Debug, Clone, Default)]
pub struct Written {
    pub files: Vec<PathBuf>,
    pub warnings: Vec<String>,
}

impl Written {
    /// Writes `rows` to `path` as CSV ([`write_rows`]).
    pub fn csv<T: Serialize + Default>(&mut self, path: PathBuf, rows: &[T]) -> Result<()> {
        write_rows(&path, rows)?;
        self.files.push(path);
        Ok(())
    }

    /// Writes the figure `path` (a PNG, and its SVG as `formats` asks).
    /// Figures are for people: a missing font warns and loses no result.
    pub fn figure(&mut self, path: &Path, panels: &[LinePlot], formats: FigureFormats) {
        match crate::viz::plot::write_figure(path, panels, formats) {
            Ok(written) => self.files.extend(written),
            Err(e) => self
                .warnings
                .push(format!("{} not written: {e}", path.display())),
        }
    }

    /// A file written by other means (a log, a recording).
    pub fn file(&mut self, path: PathBuf) {
        self.files.push(path);
    }

    pub fn warn(&mut self, warning: impl Into<String>) {
        self.warnings.push(warning.into());
    }

    /// Takes `other`'s files and warnings after its own.
    pub fn append(&mut self, other: Written) {
        self.files.extend(other.files);
        self.warnings.extend(other.warnings);
    }
}
