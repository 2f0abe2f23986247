//! The summary `eusbsp simulate` and `inspect` print of a log.

use crate::models::ClassifierModelSpec;
use std::fmt;

/// A short description of a log, for people: see its [`fmt::Display`].
#[derive(Debug, Clone, PartialEq)]
pub struct MeasurementSummary {
    /// Class names, in index order.
    pub classes: Vec<String>,
    /// The classifier model the log names.
    pub classifier_model: ClassifierModelSpec,
    /// Number of steps.
    pub steps: usize,
    /// Every object of the prior, in prior order.
    pub objects: Vec<ObjectSummary>,
    /// Cloud size |W|, if anything was observed.
    pub cloud_size: Option<usize>,
}

/// One object's line of a [`MeasurementSummary`].
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectSummary {
    /// Object id.
    pub id: u32,
    /// True class index, when the log has ground truth for it.
    pub true_class: Option<usize>,
    /// Number of observations (steps that saw it).
    pub observations: usize,
}

impl fmt::Display for MeasurementSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "classes: {} ({})",
            self.classes.len(),
            self.classes.join(", ")
        )?;
        match &self.classifier_model {
            ClassifierModelSpec::Analytic { name, m: Some(m) } => {
                writeln!(f, "classifier model: analytic {name} (m = {m})")?
            }
            ClassifierModelSpec::Analytic { name, m: None } => {
                writeln!(f, "classifier model: analytic {name}")?
            }
            ClassifierModelSpec::File { path } => {
                writeln!(f, "classifier model: file {}", path.display())?
            }
        }
        writeln!(f, "steps: {}", self.steps)?;
        writeln!(f, "objects: {}", self.objects.len())?;
        for o in &self.objects {
            let class = match o.true_class {
                Some(c) => format!("{} ({c})", self.classes.get(c).map_or("?", String::as_str)),
                None => "unknown".to_owned(),
            };
            writeln!(
                f,
                "  object {}: true class {class}, {} observation(s)",
                o.id, o.observations
            )?;
        }
        match self.cloud_size {
            Some(w) => write!(f, "cloud size |W|: {w}"),
            None => write!(f, "cloud size |W|: none (no observations)"),
        }
    }
}
