//! The real Home_005_1 scene with several robots: each robot is one replay
//! of the prepared scene from its own start image along the image graph
//! (the DA world's paths, [`DaAvdWorld`]), here with data association given
//! (each detection's annotated instance id). Its semantic measurements are
//! the detections' real VGG summaries E(lγ), scored by the scene's
//! logit-space model; its geometric ones the configured relative-pose
//! measurement. Robot i's noise is drawn from the stream (seed, i).

use super::sim::diagonal;
use super::{MultiRobotScenario, RobotTrack};
use crate::beliefs::da::Geometric;
use crate::beliefs::distributed::{MeasurementFrame, Observation, RobotModels, RobotStep};
use crate::math::geometry::Pose2;
use crate::math::random::stream_seed;
use crate::worlds::avd_replay::SceneWorldConfig;
use crate::worlds::da::avd::{DaAvdWorld, PathConfig};
use crate::{Error, Result};
use serde::Deserialize;
use std::path::Path;

/// The `[robots]` table of a real-data multi-robot study.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AvdRobotsConfig {
    /// One robot per start image.
    pub start_images: Vec<String>,
    /// At each image, the first of these moves that it has is taken.
    pub moves: Vec<String>,
    pub steps: usize,
    /// Robots within this distance (m, true positions) exchange stacks.
    pub communication_range: f64,
    /// The pose prior of every object, the same on every robot.
    pub object_prior_mean: [f64; 3],
    pub object_prior_variances: [f64; 3],
}

/// A loaded real-data multi-robot world.
pub struct MultiAvdWorld {
    scene: DaAvdWorld,
    pub robots: AvdRobotsConfig,
}

impl MultiAvdWorld {
    /// Loads the scene (paths relative to the study file `path`) and checks
    /// the robots' start images.
    pub fn load(scene: SceneWorldConfig, robots: AvdRobotsConfig, path: &Path) -> Result<Self> {
        let at = |e: Error| e.in_file(path);
        if !(1..=16).contains(&robots.start_images.len()) {
            return Err(at(Error::invalid(
                "robots.start_images",
                "expected 1 to 16 robots (one start image each)",
            )));
        }
        if !(robots.communication_range > 0.0 && robots.communication_range.is_finite()) {
            return Err(at(Error::invalid(
                "robots.communication_range",
                "expected a positive number of metres",
            )));
        }
        if !robots
            .object_prior_variances
            .iter()
            .all(|v| *v > 0.0 && v.is_finite())
            || !robots.object_prior_mean.iter().all(|v| v.is_finite())
        {
            return Err(at(Error::invalid(
                "robots.object_prior_variances",
                "expected a finite mean and three positive variances",
            )));
        }
        crate::worlds::da::avd::check_move_names(&robots.moves, "robots.moves").map_err(at)?;
        let paths = PathConfig {
            start_images: robots.start_images.clone(),
            moves: robots.moves.clone(),
            steps: robots.steps,
        };
        Ok(Self {
            scene: DaAvdWorld::load(scene, paths, path)?,
            robots,
        })
    }

    /// One run: every robot's replay with noise from `seed`.
    pub fn generate(&self, seed: u64) -> Result<MultiRobotScenario> {
        let mut robots = Vec::with_capacity(self.robots.start_images.len());
        let mut first = None;
        let mut geometric_sigmas = [0.0; 3];
        for i in 0..self.robots.start_images.len() {
            let replay = self.scene.generate(i, stream_seed(seed, &[i as u64]))?;
            let mut truth = vec![replay.true_start];
            let mut steps = Vec::with_capacity(replay.steps.len());
            for step in &replay.steps {
                let mut observations = Vec::with_capacity(step.detections.len());
                for (d, object) in step.detections.iter().zip(&step.truth) {
                    let Geometric::RelativePose { measured, sigmas } = d.geometric else {
                        return Err(Error::invalid(
                            "scene",
                            "expected relative-pose geometric measurements",
                        ));
                    };
                    geometric_sigmas = sigmas;
                    let semantic = d.semantic.clone().ok_or_else(|| {
                        Error::invalid("scene", "a detection without its classifier summary")
                    })?;
                    observations.push(Observation {
                        object: *object,
                        geometric: measured,
                        semantic,
                    });
                }
                truth.push(step.true_robot);
                steps.push(RobotStep {
                    odometry: step.odometry,
                    observations,
                });
            }
            robots.push(RobotTrack {
                id: i as u32 + 1,
                prior: replay.robot_prior.clone(),
                truth,
                steps,
            });
            if first.is_none() {
                first = Some(replay);
            }
        }
        let first = first.ok_or_else(|| Error::invalid("robots", "no robot"))?;
        let m = first.classes.len();
        Ok(MultiRobotScenario {
            label: "Home_005_1".into(),
            classes: first.classes.clone(),
            objects: first.objects.clone(),
            robots,
            communication_range: self.robots.communication_range,
            models: RobotModels {
                semantic: self.scene.semantic_model(),
                class_prior: vec![1.0 / m as f64; m],
                object_prior: (
                    Pose2::from(self.robots.object_prior_mean),
                    diagonal(&self.robots.object_prior_variances),
                ),
                motion_sigmas: first.motion_sigmas,
                geometric_sigmas,
                frame: MeasurementFrame::Body,
            },
        })
    }
}
