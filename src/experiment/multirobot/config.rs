//! A multi-robot study file (docs/design.md#multi-robot): the `[multirobot]`
//! table (runs, methods, belief options, Zenoh options) and a world,
//! simulated (`[world]`) or the real scene (`[scene]` and `[robots]`).

use crate::beliefs::distributed::{DistributedOptions, Fusion};
use crate::transport::ZenohOptions;
use crate::worlds::avd_replay::SceneWorldConfig;
use crate::worlds::multirobot::avd::{AvdRobotsConfig, MultiAvdWorld};
use crate::worlds::multirobot::sim::MultiSimConfig;
use crate::worlds::multirobot::MultiRobotScenario;
use crate::{Error, Result};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The `[multirobot]` table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MultiRobotStudyConfig {
    pub runs: usize,
    pub seed: u64,
    /// The beliefs compared (the local one is always run: it makes the slots).
    pub methods: Vec<Fusion>,
    /// The same options for every belief.
    #[serde(default)]
    pub belief: DistributedOptions,
    /// How `--transport zenoh` connects the robot processes.
    #[serde(default)]
    pub zenoh: ZenohOptions,
}

impl MultiRobotStudyConfig {
    fn validate(&self, robots: &[u32]) -> Result<()> {
        crate::experiment::study::file::check_runs("multirobot.runs", self.runs, self.seed)?;
        if self.methods.is_empty() {
            return Err(Error::invalid(
                "multirobot.methods",
                "expected at least one method",
            ));
        }
        for (i, m) in self.methods.iter().enumerate() {
            if self.methods[..i].contains(m) {
                return Err(Error::invalid(
                    format!("multirobot.methods[{i}]"),
                    format!("{:?} is listed twice", m.name()),
                ));
            }
        }
        self.belief.validate("multirobot.belief")?;
        self.zenoh.validate("multirobot.zenoh", robots)
    }
}

/// Where the runs come from.
pub enum MultiRobotWorld {
    Simulated(Box<MultiSimConfig>),
    Real(Box<MultiAvdWorld>),
}

/// A loaded, checked multi-robot study.
pub struct MultiRobotExperiment {
    pub name: String,
    pub description: String,
    pub study: MultiRobotStudyConfig,
    pub world: MultiRobotWorld,
    /// The study file (robot processes read it again).
    pub path: PathBuf,
    /// SHA-256 of the study file's bytes: part of a run's Zenoh key, so
    /// robots of two different files never exchange messages.
    pub digest: [u8; 32],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MultiRobotFile {
    name: String,
    #[serde(default)]
    description: String,
    multirobot: MultiRobotStudyConfig,
    world: Option<MultiSimConfig>,
    scene: Option<SceneWorldConfig>,
    robots: Option<AvdRobotsConfig>,
}

impl MultiRobotExperiment {
    /// Reads and checks a study file; paths in it are relative to its folder.
    pub fn load(path: &Path) -> Result<Self> {
        let text = crate::fs::read_text(path)?;
        let file: MultiRobotFile = crate::fs::parse_toml(&text, path, "")?;
        crate::experiment::study::file::check_name(&file.name, path)?;
        let in_file = |e: Error| e.in_file(path);
        let world = match (file.world, file.scene, file.robots) {
            (Some(w), None, None) => {
                w.validate("world").map_err(in_file)?;
                MultiRobotWorld::Simulated(Box::new(w))
            }
            (None, Some(scene), Some(robots)) => {
                MultiRobotWorld::Real(Box::new(MultiAvdWorld::load(scene, robots, path)?))
            }
            _ => {
                return Err(Error::File {
                    path: path.to_path_buf(),
                    message: "expected either [world] (simulated) or both [scene] and [robots] \
                              (real data)"
                        .into(),
                })
            }
        };
        let experiment = Self {
            name: file.name,
            description: file.description,
            study: file.multirobot,
            world,
            path: path.to_path_buf(),
            digest: crate::transport::auth::file_digest(text.as_bytes()),
        };
        experiment
            .study
            .validate(&experiment.robot_ids())
            .map_err(in_file)?;
        Ok(experiment)
    }

    /// The robots' ids (1, 2, …).
    pub fn robot_ids(&self) -> Vec<u32> {
        let n = match &self.world {
            MultiRobotWorld::Simulated(w) => w.robots.len(),
            MultiRobotWorld::Real(w) => w.robots.start_images.len(),
        };
        (1..=n as u32).collect()
    }

    /// The run of seed `seed`.
    pub fn scenario(&self, seed: u64) -> Result<MultiRobotScenario> {
        match &self.world {
            MultiRobotWorld::Simulated(w) => w.generate(seed),
            MultiRobotWorld::Real(w) => w.generate(seed),
        }
    }
}
