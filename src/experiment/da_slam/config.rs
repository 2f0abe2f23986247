//! A DA-aware SLAM study file (docs/design.md#da-aware-slam): the `[da_slam]`
//! table (runs, methods, belief options, α values, snapshot steps) and a
//! world, simulated (`[world]`) or the real scene (`[scene]` and `[paths]`).

use crate::beliefs::da::DaOptions;
use crate::worlds::avd_replay::SceneWorldConfig;
use crate::worlds::da::avd::{DaAvdWorld, PathConfig};
use crate::worlds::da::sim::DaSimConfig;
use crate::worlds::da::DaScenario;
use crate::{Error, Result};
use serde::Deserialize;
use std::path::Path;

/// A method compared: the same belief with or without semantic measurements.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaMethod {
    pub name: String,
    /// `false`: the geometric baseline (passive DA-BSP).
    pub semantics: bool,
}

/// The `[da_slam]` table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaStudyConfig {
    /// Runs per α (simulation) or per path (real data).
    pub runs: usize,
    pub seed: u64,
    pub methods: Vec<DaMethod>,
    /// The belief's options, the same for every method.
    #[serde(default)]
    pub belief: DaOptions,
    /// α of the classifier model (3.19), simulation only (absent: 0.25;
    /// an empty list is refused, not read as the default).
    #[serde(default)]
    pub alphas: Option<Vec<f64>>,
    /// Steps whose DA bars and component ellipses are plotted (first run).
    #[serde(default)]
    pub snapshots: Vec<usize>,
}

impl DaStudyConfig {
    fn validate(&self) -> Result<()> {
        crate::experiment::study::file::check_runs("da_slam.runs", self.runs, self.seed)?;
        if self.methods.is_empty() {
            return Err(Error::invalid(
                "da_slam.methods",
                "expected at least one method",
            ));
        }
        for (i, m) in self.methods.iter().enumerate() {
            if m.name.is_empty()
                || !m
                    .name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
            {
                return Err(Error::invalid(
                    format!("da_slam.methods[{i}].name"),
                    "expected letters, digits, '-' or '_'",
                ));
            }
            if self.methods[..i].iter().any(|o| o.name == m.name) {
                return Err(Error::invalid(
                    format!("da_slam.methods[{i}].name"),
                    format!("{:?} is listed twice", m.name),
                ));
            }
        }
        self.belief.validate("da_slam.belief")?;
        if self.alphas.as_ref().is_some_and(Vec::is_empty) {
            return Err(Error::invalid(
                "da_slam.alphas",
                "expected at least one α (leave the key out for the default 0.25)",
            ));
        }
        for (i, a) in self.alphas.iter().flatten().enumerate() {
            if !(0.0..=1.0).contains(a) {
                return Err(Error::invalid(
                    format!("da_slam.alphas[{i}]"),
                    "expected α in [0, 1]",
                ));
            }
        }
        Ok(())
    }
}

/// Where the runs come from.
pub enum DaWorld {
    Simulated(DaSimConfig),
    Real(Box<DaAvdWorld>),
}

/// A loaded, checked DA study.
pub struct DaSlamExperiment {
    pub name: String,
    pub description: String,
    pub study: DaStudyConfig,
    pub world: DaWorld,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DaFile {
    name: String,
    #[serde(default)]
    description: String,
    da_slam: DaStudyConfig,
    world: Option<DaSimConfig>,
    scene: Option<SceneWorldConfig>,
    paths: Option<PathConfig>,
}

/// One run's scenario and what it is: α (simulation) and the run's seed.
pub struct RunSpec {
    pub alpha: Option<f64>,
    pub path: usize,
    pub seed: u64,
}

impl DaSlamExperiment {
    /// Reads and checks a study file; paths in it are relative to its folder.
    pub fn load(path: &Path) -> Result<Self> {
        let file: DaFile = crate::fs::read_toml(path)?;
        crate::experiment::study::file::check_name(&file.name, path)?;
        let in_file = |e: Error| e.in_file(path);
        file.da_slam.validate().map_err(in_file)?;
        let world = match (file.world, file.scene, file.paths) {
            (Some(w), None, None) => {
                w.validate("world").map_err(in_file)?;
                DaWorld::Simulated(w)
            }
            (None, Some(scene), Some(paths)) => {
                if file.da_slam.alphas.is_some() {
                    return Err(in_file(Error::invalid(
                        "da_slam.alphas",
                        "α sets the simulated classifier (3.19); real data has its own",
                    )));
                }
                DaWorld::Real(Box::new(DaAvdWorld::load(scene, paths, path)?))
            }
            _ => return Err(Error::File {
                path: path.to_path_buf(),
                message:
                    "expected either [world] (simulated) or both [scene] and [paths] (real data)"
                        .into(),
            }),
        };
        Ok(Self {
            name: file.name,
            description: file.description,
            study: file.da_slam,
            world,
        })
    }

    /// The α values of a simulated study (the thesis' 0.25 by default).
    pub fn alphas(&self) -> Vec<Option<f64>> {
        match &self.world {
            DaWorld::Simulated(_) => match &self.study.alphas {
                None => vec![Some(0.25)],
                Some(alphas) => alphas.iter().map(|a| Some(*a)).collect(),
            },
            DaWorld::Real(_) => vec![None],
        }
    }

    /// Every run: (α or path) × the seeds.
    pub fn runs(&self, seeds: &[u64]) -> Vec<RunSpec> {
        let paths = match &self.world {
            DaWorld::Simulated(_) => 1,
            DaWorld::Real(w) => w.paths.start_images.len(),
        };
        let mut out = Vec::new();
        for alpha in self.alphas() {
            for path in 0..paths {
                for &seed in seeds {
                    out.push(RunSpec { alpha, path, seed });
                }
            }
        }
        out
    }

    pub fn scenario(&self, run: &RunSpec) -> Result<DaScenario> {
        match &self.world {
            DaWorld::Simulated(w) => w.generate(run.seed, run.alpha.unwrap_or(0.25)),
            DaWorld::Real(w) => w.generate(run.path, run.seed),
        }
    }
}
