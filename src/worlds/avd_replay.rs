//! The AVD experiment (thesis Sec. 6.5, real data): a prepared scene
//! (`eusbsp prep avd`) replayed as a closed-loop world. The robot's state is
//! an image of the scene's graph, an action is one of that image's moves,
//! and taking it yields the new image's detections with their real class
//! evidence.
//!
//! - **Class evidence** is the detection's cloud (`gamma`, a classifier run)
//!   or, for precomputed summaries, a cloud of |W| vectors whose logits have
//!   exactly the summary's E(lγ) and Σ(lγ) ([`cloud_with_moments`]): JLP sees
//!   the summary itself, WEU and MH a cloud with its first two moments.
//! - **Geometry** comes from the prepared scene: odometry is the motion
//!   between the two camera poses, and z^g the object pose (fused position,
//!   configured front) in the camera frame, each with configured Gaussian
//!   noise. Viewpoints are planar (θ = 0), as everywhere in inference.
//! - **Ground truth**: the objects with a class in the ground-truth config;
//!   the others are left out of the map.

use crate::io::measurement_log::{
    GroundTruth, GroundTruthObject, MeasurementHeader, Noise, ObjectPrior, Observation, PosePrior,
    Prior, Step, FORMAT, VERSION,
};
use crate::io::scene_file::SceneFile;
use crate::math::camera::CameraConfig;
use crate::math::geometry::perturb;
use crate::math::geometry::Pose2;
use crate::models::ClassifierModelSpec;
use crate::worlds::sim::{PriorConfig, WorldObject};
use crate::worlds::ClosedLoopWorld;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use serde::Deserialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The `[scene]` table of a replay experiment.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneWorldConfig {
    /// The prepared scene file (`eusbsp prep avd … --out`).
    pub scene: PathBuf,
    /// Classes and ground truth (e.g. data-prep/avd-home005.toml).
    pub ground_truth: PathBuf,
    /// The classifier uncertainty model of inference and planning.
    pub classifier_model: ClassifierModelSpec,
    /// The image the robot starts at.
    pub start_image: String,
    /// |W| of the clouds made from summaries and of predicted clouds.
    #[serde(default = "super::default_cloud_size")]
    pub cloud_size: usize,
    /// The camera planning predicts visibility with.
    #[serde(default = "avd_camera")]
    pub camera: CameraConfig,
    pub noise: Noise,
    pub prior: PriorConfig,
}

/// AVD's Kinect: ±50° across the image (the summaries' bearing scale);
/// detections lie within 3.8 m on Home_005_1.
fn avd_camera() -> CameraConfig {
    CameraConfig {
        range: 4.0,
        field_of_view_deg: 100.0,
    }
}

/// A loaded scene to replay: the prepared scene, its map and the settings.
pub struct AvdScene {
    pub config: SceneWorldConfig,
    scene: Arc<SceneFile>,
    /// Image name → index into the scene's images.
    index: Arc<HashMap<String, usize>>,
    /// The map: scene objects with a ground-truth class.
    pub objects: Vec<WorldObject>,
    /// Scene objects without a ground-truth class, left out of the map.
    pub unmapped: Vec<u32>,
}

impl AvdScene {
    /// Loads the `[scene]` table of the experiment file `path`; its paths
    /// are relative to the file. Everything is checked before any run: the
    /// prepared scene exists and has the ground truth's classes, the model
    /// has them too, the start image is in the scene.
    pub fn load(mut config: SceneWorldConfig, path: &Path) -> Result<Self> {
        let at = |e: Error| e.in_file(path);
        let dir = path.parent().unwrap_or(Path::new("."));
        let resolve = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = dir.join(&*p);
            }
        };
        resolve(&mut config.scene);
        resolve(&mut config.ground_truth);
        if let ClassifierModelSpec::File { path } = &mut config.classifier_model {
            resolve(path);
        }
        let c = &config;
        if !c.scene.exists() {
            return Err(at(Error::invalid(
                "scene.scene",
                format!(
                    "the prepared scene {} does not exist: prepare it first, e.g. `eusbsp prep avd \
                     ../shared/data/avd-home005 --config data-prep/avd-home005.toml \
                     --classifications ../shared/data/avd-home005/classification_data_vgg.json \
                     --out {}`",
                    c.scene.display(),
                    c.scene.display()
                ),
            )));
        }
        let scene = SceneFile::read(&c.scene)?;
        let truth = crate::io::scene_config::SceneConfig::read(&c.ground_truth)?;
        if truth.classes != scene.classes {
            return Err(at(Error::invalid(
                "scene.ground_truth",
                format!(
                    "{} lists the classes {:?}, the scene {} {:?}",
                    c.ground_truth.display(),
                    truth.classes,
                    c.scene.display(),
                    scene.classes
                ),
            )));
        }
        let m = scene.classes.len();
        if m < 2 {
            return Err(at(Error::invalid(
                "scene.scene",
                format!(
                    "{} has {m} classes; at least 2 are needed",
                    c.scene.display()
                ),
            )));
        }
        let model = c
            .classifier_model
            .build_for(m, "scene.classifier_model")
            .map_err(at)?;
        if let Some(names) = model.class_names() {
            if names != scene.classes.as_slice() {
                return Err(at(Error::invalid(
                    "scene.classifier_model",
                    format!(
                        "the model's classes {names:?} differ from the experiment's {:?} (same names in the same order are needed)",
                        scene.classes
                    ),
                )));
            }
        }
        if c.cloud_size < m {
            return Err(at(Error::invalid(
                "scene.cloud_size",
                format!("clouds with the summaries' moments need at least m = {m} vectors"),
            )));
        }
        c.camera.validate("scene.camera").map_err(at)?;
        c.noise.validate("scene.noise").map_err(at)?;
        c.prior.validate("scene.prior", m).map_err(at)?;
        let index: HashMap<String, usize> = scene
            .images
            .iter()
            .enumerate()
            .map(|(i, img)| (img.name.clone(), i))
            .collect();
        if !index.contains_key(&c.start_image) {
            return Err(at(Error::invalid(
                "scene.start_image",
                format!(
                    "{:?} is not an image of {}",
                    c.start_image,
                    c.scene.display()
                ),
            )));
        }
        // Every move leads to an image of the scene, and every summary's
        // Σ(lγ) can colour a cloud: checked now, not mid-run.
        for img in &scene.images {
            for (m, target) in img.moves.iter().filter_map(|(m, t)| Some((m, t.as_ref()?))) {
                if !index.contains_key(target) {
                    return Err(at(Error::invalid(
                        "scene.scene",
                        format!(
                            "{}: move {m} leads to {target}, which is not in the scene",
                            img.name
                        ),
                    )));
                }
            }
            for det in img.detections.iter().filter(|d| d.gamma.is_none()) {
                if let Some(cov) = &det.logit_gamma_cov {
                    let d = cov.len();
                    if DMatrix::from_fn(d, d, |i, j| cov[i][j])
                        .cholesky()
                        .is_none()
                    {
                        return Err(at(Error::invalid(
                            "scene.scene",
                            format!(
                                "{}, instance {}: Σ(lγ) is not positive definite",
                                img.name, det.instance
                            ),
                        )));
                    }
                }
            }
        }
        let mut objects = Vec::new();
        let mut unmapped = Vec::new();
        for o in &scene.objects {
            let class = truth
                .instance(o.instance)
                .and_then(|i| scene.classes.iter().position(|k| *k == i.class));
            match class {
                Some(class) => objects.push(WorldObject {
                    id: o.instance,
                    pose: Pose2::new(o.position[0], o.position[1], o.yaw),
                    class,
                }),
                None => unmapped.push(o.instance),
            }
        }
        if objects.is_empty() {
            return Err(at(Error::invalid(
                "scene.ground_truth",
                "no object of the scene has a ground-truth class",
            )));
        }
        Ok(AvdScene {
            config,
            scene: Arc::new(scene),
            index: Arc::new(index),
            objects,
            unmapped,
        })
    }

    /// The capture points: the distinct positions of the scene's images.
    pub fn floor_plan(&self) -> Vec<(f64, f64)> {
        let mut points: Vec<(f64, f64)> = Vec::new();
        for img in &self.scene.images {
            let p = (img.pose[0], img.pose[1]);
            if !points.iter().any(|q| (q.0 - p.0).hypot(q.1 - p.1) < 0.15) {
                points.push(p);
            }
        }
        points
    }

    /// A fresh replay for one run: the robot at the start image, the
    /// object priors drawn from `seed`.
    pub fn replay(&self, seed: u64) -> Result<AvdReplay> {
        self.replay_from(&self.config.start_image, seed)
    }

    /// A fresh replay from `start_image` (an error if the scene lacks it).
    pub fn replay_from(&self, start_image: &str, seed: u64) -> Result<AvdReplay> {
        let c = &self.config;
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let start = *self.index.get(start_image).ok_or_else(|| {
            Error::invalid(
                "scene.start_image",
                format!("{start_image:?} is not in the scene"),
            )
        })?;
        let robot = Pose2::from(self.scene.images[start].pose);
        let header = MeasurementHeader {
            format: FORMAT.to_string(),
            version: VERSION,
            classes: self.scene.classes.clone(),
            classifier_model: c.classifier_model.clone(),
            noise: c.noise.clone(),
            prior: Prior {
                robot: PosePrior {
                    mean: robot.to_array(),
                    sigmas: c.prior.robot_sigmas,
                },
                objects: self
                    .objects
                    .iter()
                    .map(|o| ObjectPrior {
                        id: o.id,
                        mean: perturb(&o.pose, &c.prior.object_sigmas, &mut rng).to_array(),
                        sigmas: c.prior.object_sigmas,
                    })
                    .collect(),
                llambda: c.prior.llambda_prior(self.scene.classes.len()),
            },
            ground_truth: Some(GroundTruth {
                objects: self
                    .objects
                    .iter()
                    .map(|o| GroundTruthObject {
                        id: o.id,
                        pose: o.pose.to_array(),
                        class: o.class,
                    })
                    .collect(),
            }),
        };
        header.validate()?;
        Ok(AvdReplay {
            scene: self.scene.clone(),
            index: self.index.clone(),
            objects: self.objects.clone(),
            header,
            config: c.clone(),
            current: start,
            step: 0,
            rng,
        })
    }
}

/// One run through a scene: where the robot is, and the noise it draws.
pub struct AvdReplay {
    scene: Arc<SceneFile>,
    index: Arc<HashMap<String, usize>>,
    objects: Vec<WorldObject>,
    header: MeasurementHeader,
    config: SceneWorldConfig,
    /// The current image.
    current: usize,
    step: usize,
    rng: rand::rngs::StdRng,
}

impl AvdReplay {
    /// The current image's name.
    pub fn image(&self) -> &str {
        &self.scene.images[self.current].name
    }

    fn pose(&self, image: usize) -> Pose2 {
        Pose2::from(self.scene.images[image].pose)
    }

    /// The moves available at the current image, with their target images.
    fn moves(&self) -> Result<Vec<(String, usize)>> {
        let name = self.image();
        let moves = self
            .scene
            .available_moves(name)
            .ok_or_else(|| Error::invalid("replay", format!("{name} is not in the scene")))?;
        moves
            .into_iter()
            .map(|(m, target)| {
                let i = self.index.get(target).copied().ok_or_else(|| {
                    Error::invalid(
                        "scene",
                        format!("{name}: move {m} leads to {target}, which is not in the scene"),
                    )
                })?;
                Ok((m.to_string(), i))
            })
            .collect()
    }
}

impl ClosedLoopWorld for AvdReplay {
    fn header(&self) -> &MeasurementHeader {
        &self.header
    }
    fn camera(&self) -> CameraConfig {
        self.config.camera
    }
    fn cloud_size(&self) -> usize {
        self.config.cloud_size
    }
    fn actions(&self) -> Result<Vec<(String, Pose2)>> {
        let here = self.pose(self.current);
        let moves = self.moves()?;
        if moves.is_empty() {
            return Err(Error::invalid(
                "replay",
                format!("image {} has no moves", self.image()),
            ));
        }
        Ok(moves
            .into_iter()
            .map(|(m, i)| (m, here.between(&self.pose(i))))
            .collect())
    }
    fn step(&mut self, action: &str) -> Result<Step> {
        let moves = self.moves()?;
        let Some(&(_, target)) = moves.iter().find(|(m, _)| m == action) else {
            let names: Vec<&str> = moves.iter().map(|(m, _)| m.as_str()).collect();
            return Err(Error::invalid(
                "action",
                format!(
                    "{action:?} is not available at {}; its moves are {names:?}",
                    self.image()
                ),
            ));
        };
        let (from, to) = (self.pose(self.current), self.pose(target));
        let noise = &self.config.noise;
        let odometry = perturb(&from.between(&to), &noise.motion_sigmas, &mut self.rng);
        let mut observations: Vec<Observation> = Vec::new();
        let d = self.scene.classes.len() - 1;
        for det in &self.scene.images[target].detections {
            let Some(object) = self.objects.iter().find(|o| o.id == det.instance) else {
                continue;
            };
            if observations.iter().any(|o| o.object == det.instance) {
                continue;
            }
            let gamma = match (&det.gamma, &det.logit_gamma_mean, &det.logit_gamma_cov) {
                (Some(cloud), _, _) => cloud.clone(),
                (None, Some(mean), Some(cov)) => cloud_with_moments(
                    &DVector::from_column_slice(mean),
                    &DMatrix::from_fn(d, d, |i, j| cov[i][j]),
                    self.config.cloud_size,
                    &mut self.rng,
                )?,
                _ => continue,
            };
            let z = perturb(
                &to.between(&object.pose),
                &noise.geometric_sigmas,
                &mut self.rng,
            );
            observations.push(Observation {
                object: det.instance,
                relative_pose: z.to_array(),
                gamma,
            });
        }
        self.current = target;
        self.step += 1;
        Ok(Step {
            step: self.step,
            odometry: odometry.to_array(),
            gt_robot: Some(to.to_array()),
            observations,
        })
    }
}

/// A cloud of `n` probability vectors whose logits lγ_w have exactly the
/// sample mean `mean` and unbiased sample covariance `cov` (n ≥ d + 1):
/// standard normal draws, centred and whitened to an identity sample
/// covariance, then coloured by the Cholesky factor of `cov`. It stands in
/// for a cloud known only by its summary.
pub fn cloud_with_moments(
    mean: &DVector<f64>,
    cov: &DMatrix<f64>,
    n: usize,
    rng: &mut dyn Rng,
) -> Result<Vec<Vec<f64>>> {
    let d = mean.len();
    if cov.shape() != (d, d) || n < d + 1 {
        return Err(Error::invalid(
            "cloud",
            format!("need a {d}×{d} covariance and at least {} members", d + 1),
        ));
    }
    let colour = cov
        .clone()
        .cholesky()
        .ok_or_else(|| Error::numerical("cloud", "Σ(lγ) is not positive definite"))?
        .l();
    // Draws until the centred sample covariance is non-singular (almost surely the first).
    let white = loop {
        let mut z: DMatrix<f64> = DMatrix::from_fn(n, d, |_, _| StandardNormal.sample(&mut *rng));
        for j in 0..d {
            let m = z.column(j).mean();
            z.column_mut(j).add_scalar_mut(-m);
        }
        let s = z.transpose() * &z / (n as f64 - 1.0);
        if let Some(l) = s.cholesky() {
            // z L⁻ᵀ has the sample covariance L⁻¹ S L⁻ᵀ = I.
            let l_inv_t = l.l().try_inverse().map(|i| i.transpose());
            if let Some(t) = l_inv_t {
                break z * t;
            }
        }
    };
    let logits = white * colour.transpose();
    Ok((0..n)
        .map(|w| {
            let l: Vec<f64> = (0..d).map(|i| mean[i] + logits[(w, i)]).collect();
            crate::math::simplex::inverse_logit(&l)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clouds_have_exactly_the_summary_moments(
    ) -> std::result::Result<(), Box<dyn std::error::Error>> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let mean = DVector::from_vec(vec![1.5, -0.3, 0.2, -2.0]);
        let a = DMatrix::from_fn(4, 4, |i, j| ((i * 3 + j * 5) % 7) as f64 / 7.0 - 0.4);
        let cov = &a * a.transpose() + DMatrix::identity(4, 4) * 0.05;
        for n in [5, 10, 40] {
            let cloud = cloud_with_moments(&mean, &cov, n, &mut rng)?;
            assert_eq!(cloud.len(), n);
            for g in &cloud {
                assert!((g.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            }
            let (m, c) = crate::math::simplex::cloud::cloud_statistics(&cloud);
            assert!((m - &mean).amax() < 1e-9, "n = {n}");
            assert!((c - &cov).amax() < 1e-9, "n = {n}");
        }
        assert!(cloud_with_moments(&mean, &cov, 4, &mut rng).is_err());
        assert!(cloud_with_moments(&mean, &(-cov), 10, &mut rng).is_err());
        Ok(())
    }
}
