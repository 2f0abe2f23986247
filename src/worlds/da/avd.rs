//! The real Home_005_1 scene with data association hidden: the prepared
//! scene ([`AvdScene`]) replayed along fixed paths through its image graph,
//! one path per start image, each step taking the first available of a
//! priority list of moves. A detection brings its configured geometric
//! measurement (the object pose in the camera frame with the scene's noise)
//! and its real VGG summary as z^sem = E(lγ) of the detection's cloud (the
//! summary's own mean for precomputed summaries); its instance id is kept
//! only for scoring.

use super::{diagonal, DaScenario, DaStep, TrueObject};
use crate::beliefs::da::{Detection, Geometric};
use crate::math::geometry::Pose2;
use crate::models::{ClassifierUncertaintyModel, LogitSpace, SemanticModel};
use crate::worlds::avd_replay::{AvdScene, SceneWorldConfig};
use crate::worlds::ClosedLoopWorld;
use crate::{Error, Result};
use nalgebra::DVector;
use serde::Deserialize;
use std::path::Path;
use std::sync::Arc;

/// The `[paths]` table: where the replays start and how they move.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathConfig {
    /// One path per start image.
    pub start_images: Vec<String>,
    /// At each image, the first of these moves that it has is taken.
    pub moves: Vec<String>,
    /// Steps per path (a path stops early at an image with none of the moves).
    pub steps: usize,
}

/// Refuses a move that is not one of a scene's (a typo would make every
/// path stop at once: 0 steps, NaN tables).
pub fn check_move_names(moves: &[String], field: &str) -> Result<()> {
    use crate::io::scene_file::SCENE_MOVES;
    match moves
        .iter()
        .enumerate()
        .find(|(_, m)| !SCENE_MOVES.contains(&m.as_str()))
    {
        Some((i, m)) => Err(Error::invalid(
            format!("{field}[{i}]"),
            format!("unknown move {m:?}; expected one of {SCENE_MOVES:?}"),
        )),
        None => Ok(()),
    }
}

/// A loaded real-data DA world.
pub struct DaAvdWorld {
    scene: AvdScene,
    pub paths: PathConfig,
    model: Arc<dyn ClassifierUncertaintyModel>,
}

impl DaAvdWorld {
    /// Loads the scene (paths relative to the study file `path`) and checks
    /// the paths: every start image is in the scene, some move is named.
    pub fn load(scene: SceneWorldConfig, paths: PathConfig, path: &Path) -> Result<Self> {
        let scene = AvdScene::load(scene, path)?;
        let at = |e: Error| e.in_file(path);
        if paths.start_images.is_empty() || paths.moves.is_empty() {
            return Err(at(Error::invalid(
                "paths",
                "expected at least one start image and one move",
            )));
        }
        check_move_names(&paths.moves, "paths.moves").map_err(at)?;
        if !(1..=10_000).contains(&paths.steps) {
            return Err(at(Error::invalid(
                "paths.steps",
                "expected 1 to 10000 steps",
            )));
        }
        for image in &paths.start_images {
            scene
                .replay_from(image, 0)
                .map_err(|e| at(e.context(format!("paths.start_images: {image:?}"))))?;
        }
        let model = scene
            .config
            .classifier_model
            .build_for(classes_of(&scene)?.len(), "scene.classifier_model")
            .map_err(at)?;
        Ok(Self {
            scene,
            paths,
            model: Arc::from(model),
        })
    }

    /// The semantic model inference uses (logit space).
    pub fn semantic_model(&self) -> Arc<dyn SemanticModel> {
        Arc::new(LogitSpace(self.model.clone()))
    }

    /// The run along path `path` (its start image) with noise from `seed`.
    pub fn generate(&self, path: usize, seed: u64) -> Result<DaScenario> {
        let start = self
            .paths
            .start_images
            .get(path)
            .ok_or_else(|| Error::invalid("paths", format!("path {path} is not configured")))?;
        let mut replay = self.scene.replay_from(start, seed)?;
        let header = replay.header().clone();
        let prior = &header.prior;
        let sigmas = prior.robot.sigmas;
        let robot_prior = (
            Pose2::from(prior.robot.mean),
            diagonal(&sigmas.map(|s| s * s)),
        );
        let object_priors = prior
            .objects
            .iter()
            .map(|o| {
                (
                    o.id,
                    Pose2::from(o.mean),
                    diagonal(&o.sigmas.map(|s| s * s)),
                )
            })
            .collect();
        let objects = self
            .scene
            .objects
            .iter()
            .map(|o| TrueObject {
                id: o.id,
                pose: o.pose,
                class: o.class,
            })
            .collect();
        let geometric_sigmas = header.noise.geometric_sigmas;
        let mut steps = Vec::new();
        for _ in 0..self.paths.steps {
            let available = replay.actions()?;
            let Some(next) = self
                .paths
                .moves
                .iter()
                .find(|m| available.iter().any(|(a, _)| a == *m))
            else {
                break;
            };
            let step = replay.step(next)?;
            let mut detections = Vec::with_capacity(step.observations.len());
            let mut truth = Vec::with_capacity(step.observations.len());
            for o in &step.observations {
                detections.push(Detection {
                    geometric: Geometric::RelativePose {
                        measured: Pose2::from(o.relative_pose),
                        sigmas: geometric_sigmas,
                    },
                    semantic: Some(mean_logit(&o.gamma)?),
                });
                truth.push(o.object);
            }
            steps.push(DaStep {
                odometry: Pose2::from(step.odometry),
                detections,
                truth,
                true_robot: step.gt_robot.map(Pose2::from).unwrap_or(robot_prior.0),
            });
        }
        Ok(DaScenario {
            label: start.clone(),
            classes: header.classes.clone(),
            objects,
            robot_prior,
            object_priors,
            motion_sigmas: header.noise.motion_sigmas,
            camera: self.scene.config.camera,
            true_start: Pose2::from(prior.robot.mean),
            steps,
        })
    }
}

fn classes_of(scene: &AvdScene) -> Result<Vec<String>> {
    Ok(scene
        .replay_from(&scene.config.start_image, 0)?
        .header()
        .classes
        .clone())
}

/// E(lγ) of a cloud (docs/design.md#cloud-statistics), what WEU is fed too.
fn mean_logit(cloud: &[Vec<f64>]) -> Result<DVector<f64>> {
    if cloud.is_empty() {
        return Err(Error::invalid("detection", "an empty classifier cloud"));
    }
    Ok(crate::math::simplex::cloud::cloud_statistics(cloud).0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A move that no scene has is refused at its index (it made every path
    /// stop at once: 0 steps and NaN tables).
    #[test]
    fn unknown_moves_are_refused_at_their_index() {
        let moves = |m: &[&str]| m.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert!(check_move_names(&moves(&["forward", "rotate_cw"]), "paths.moves").is_ok());
        let err = check_move_names(&moves(&["forward", "jump"]), "paths.moves")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("paths.moves[1]: unknown move \"jump\""),
            "{err}"
        );
    }
}
