//! A study file of any kind, told apart by its tables.

use crate::experiment::config::{ExperimentConfig, ReplayExperiment, StudySource};
use crate::experiment::da_slam::DaSlamExperiment;
use crate::experiment::multirobot::MultiRobotExperiment;
use crate::experiment::sequential::SequentialExperiment;
use crate::Result;
use std::path::Path;

/// Loads a study file: a multi-robot study when it has `[multirobot]`, a
/// DA-aware SLAM study when it has `[da_slam]`, a
/// sequential study when it has `[sequence]` or `[detections]`, a replayed scene when it has `[scene]`
/// ([`ReplayExperiment`]), else a simulated world.
pub fn load(path: &Path) -> Result<Study> {
    let text = crate::fs::read_text(path)?;
    let table: toml::Table = crate::fs::parse_toml(&text, path, "invalid experiment config: ")?;
    if table.contains_key("multirobot") {
        Ok(Study::MultiRobot(Box::new(MultiRobotExperiment::load(
            path,
        )?)))
    } else if table.contains_key("da_slam") {
        Ok(Study::DaSlam(Box::new(DaSlamExperiment::load(path)?)))
    } else if table.contains_key("sequence") || table.contains_key("detections") {
        Ok(Study::Sequential(Box::new(SequentialExperiment::load(
            path,
        )?)))
    } else if table.contains_key("scene") {
        Ok(Study::ClosedLoop(Box::new(ReplayExperiment::load(path)?)))
    } else {
        Ok(Study::ClosedLoop(Box::new(ExperimentConfig::from_toml(
            &text, path,
        )?)))
    }
}

/// A study file of any kind: a closed loop in a world (Ch. 6), sequences
/// of images of single objects (Ch. 5), DA-aware SLAM (Ch. 3), or several
/// robots (Ch. 4).
pub enum Study {
    ClosedLoop(Box<dyn StudySource>),
    Sequential(Box<SequentialExperiment>),
    DaSlam(Box<DaSlamExperiment>),
    MultiRobot(Box<MultiRobotExperiment>),
}

impl Study {
    /// The study's kind, in words.
    pub fn kind(&self) -> &'static str {
        match self {
            Study::ClosedLoop(_) => "closed-loop classification (Ch. 6)",
            Study::Sequential(_) => "sequential classification (Ch. 5)",
            Study::DaSlam(_) => "DA-aware semantic SLAM (Ch. 3)",
            Study::MultiRobot(_) => "multi-robot classification (Ch. 4)",
        }
    }

    /// The seeds a run with `overrides` uses: S, S + 1, … for its runs.
    pub fn seeds(&self, overrides: &crate::experiment::StudyOverrides) -> Vec<u64> {
        let (runs, seed) = match self {
            Study::ClosedLoop(s) => (s.study().runs, s.study().seed),
            Study::Sequential(s) => (s.study.runs, s.study.seed),
            Study::DaSlam(s) => (s.study.runs, s.study.seed),
            Study::MultiRobot(s) => (s.study.runs, s.study.seed),
        };
        let (runs, seed) = (
            overrides.runs.unwrap_or(runs),
            overrides.seed.unwrap_or(seed),
        );
        (0..runs as u64)
            .map_while(|r| seed.checked_add(r))
            .collect()
    }

    /// The study's name (its results folder).
    pub fn name(&self) -> &str {
        match self {
            Study::ClosedLoop(s) => s.name(),
            Study::Sequential(s) => &s.name,
            Study::DaSlam(s) => &s.name,
            Study::MultiRobot(s) => &s.name,
        }
    }
}
