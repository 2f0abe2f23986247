//! The simulated world of the thesis' simulation section: objects with poses
//! and true classes, a robot moving by named motion primitives with Gaussian
//! odometry noise, a forward camera (range 10 m, field of view 120°) giving
//! noisy geometric measurements and γ clouds drawn from the classifier
//! uncertainty model of each object's true class.
//!
//! Worlds come from the `[world]` table of an experiment TOML file in
//! `experiments/` (read by the experiment layer); [`simulate`] turns one
//! into a measurement log.

use super::ClosedLoopWorld;
use crate::io::measurement_log::{
    check_llambda_prior, check_sigmas, GroundTruth, GroundTruthObject, LlambdaPrior,
    MeasurementHeader, MeasurementLog, Noise, ObjectPrior, Observation, PosePrior, Prior, Step,
    FORMAT, VERSION,
};
use crate::math::camera::CameraConfig;
use crate::math::geometry::{perturb, relative_pose, Pose2, Viewpoint};
use crate::models::{ClassifierModelSpec, ClassifierUncertaintyModel};
use crate::{Error, Result};
use rand::{Rng, RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

/// The `[world]` table of an experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// Candidate class names; their count is m.
    pub classes: Vec<String>,
    pub classifier_model: ClassifierModelSpec,
    /// |W|, the number of probability vectors per detection.
    #[serde(default = "super::default_cloud_size")]
    pub cloud_size: usize,
    #[serde(default)]
    pub camera: CameraConfig,
    pub noise: Noise,
    pub prior: PriorConfig,
    #[serde(default)]
    pub actions: MotionPrimitives,
    /// Start pose of the robot `[x, y, yaw]` (yaw in radians).
    pub start: [f64; 3],
    /// Action names executed at steps 1, 2, …; `"forward*5"` repeats.
    pub trajectory: Vec<String>,
    /// Objects with fixed poses …
    #[serde(default)]
    pub objects: Vec<ObjectConfig>,
    /// … or objects drawn at random from the seed.
    #[serde(default)]
    pub random_objects: Option<RandomObjects>,
}

/// Prior uncertainties written into the measurement log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriorConfig {
    pub robot_sigmas: [f64; 3],
    /// Prior sigmas of every object pose; the prior mean is the true pose
    /// perturbed by a draw with these sigmas.
    pub object_sigmas: [f64; 3],
    /// Prior of every object's lλ; default N(0, I) (E(λ) uniform).
    #[serde(default)]
    pub llambda_mean: Option<Vec<f64>>,
    #[serde(default)]
    pub llambda_cov: Option<Vec<Vec<f64>>>,
}

/// One object with a fixed pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectConfig {
    pub id: u32,
    /// `[x, y, yaw]`; the yaw is the object's front (ψ = 0).
    pub pose: [f64; 3],
    /// True class index, 0-based.
    pub class: usize,
}

/// Objects drawn uniformly in a rectangle with uniform yaw; ids 1..=count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomObjects {
    pub count: u32,
    pub x_range: [f64; 2],
    pub y_range: [f64; 2],
    /// True classes of objects 1..=count; drawn uniformly when absent.
    #[serde(default)]
    pub classes: Option<Vec<usize>>,
}

/// A named set of actions that moves a robot pose (motion primitives here;
/// image-graph moves on real data).
pub trait ActionSet {
    /// Names of the actions, in a fixed order.
    fn names(&self) -> Vec<String>;
    /// The motion of `action` in the robot frame, or an error naming the
    /// valid actions.
    fn motion(&self, action: &str) -> Result<Pose2>;
}

/// The five motion primitives of the planning study: circular arcs of
/// `step_length` metres turning by each of `turns_deg`, named
/// `sharp-right, right, forward, left, sharp-left` by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionPrimitives {
    pub step_length: f64,
    pub names: Vec<String>,
    pub turns_deg: Vec<f64>,
}

impl Default for MotionPrimitives {
    fn default() -> Self {
        Self {
            step_length: 1.0,
            names: ["sharp-right", "right", "forward", "left", "sharp-left"]
                .map(String::from)
                .to_vec(),
            turns_deg: vec![-60.0, -30.0, 0.0, 30.0, 60.0],
        }
    }
}

impl ActionSet for MotionPrimitives {
    fn names(&self) -> Vec<String> {
        self.names.clone()
    }

    fn motion(&self, action: &str) -> Result<Pose2> {
        let i = self.names.iter().position(|n| n == action).ok_or_else(|| {
            Error::invalid(
                "action",
                format!(
                    "unknown action {action:?}; expected one of {:?}",
                    self.names
                ),
            )
        })?;
        let turn = self.turns_deg[i].to_radians();
        let l = self.step_length;
        // End point of an arc of length l turning by `turn` (straight if 0).
        let (dx, dy) = if turn.abs() < 1e-12 {
            (l, 0.0)
        } else {
            (l * turn.sin() / turn, l * (1.0 - turn.cos()) / turn)
        };
        Ok(Pose2::new(dx, dy, turn))
    }
}

/// Upper limits on sizes a config may ask for (far above any study; they
/// keep a typo from exhausting memory).
const MAX_STEPS: usize = 1_000_000;
use crate::models::MAX_CLOUD_SIZE;
const MAX_OBJECTS: u32 = 100_000;

/// Expands `"name*count"` entries of a trajectory.
fn expand_trajectory(entries: &[String]) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for (i, e) in entries.iter().enumerate() {
        match e.split_once('*') {
            Some((name, count)) => {
                let n: usize = count.trim().parse().map_err(|_| {
                    Error::invalid(
                        format!("world.trajectory[{i}]"),
                        format!("{e:?}: expected NAME*COUNT with a whole number COUNT"),
                    )
                })?;
                if out.len().saturating_add(n) > MAX_STEPS {
                    return Err(Error::invalid(
                        format!("world.trajectory[{i}]"),
                        format!("{e:?}: the trajectory would exceed {MAX_STEPS} steps"),
                    ));
                }
                out.extend(std::iter::repeat_n(name.trim().to_string(), n));
            }
            None => out.push(e.trim().to_string()),
        }
    }
    Ok(out)
}

impl WorldConfig {
    /// Checks the whole world; errors name the offending field.
    pub fn validate(&self) -> Result<()> {
        let m = self.classes.len();
        if m < 2 {
            return Err(Error::invalid(
                "world.classes",
                format!("needs at least 2 classes, got {m}"),
            ));
        }
        self.classifier_model
            .build_for(m, "world.classifier_model")?;
        if !(2..=MAX_CLOUD_SIZE).contains(&self.cloud_size) {
            return Err(Error::invalid(
                "world.cloud_size",
                format!(
                    "got {}, expected 2 ≤ |W| ≤ {MAX_CLOUD_SIZE} (|W| ≥ 2 to estimate a covariance)",
                    self.cloud_size
                ),
            ));
        }
        self.camera.validate("world.camera")?;
        self.noise.validate("world.noise")?;
        self.prior.validate("world.prior", m)?;
        let a = &self.actions;
        if a.names.len() != a.turns_deg.len() || a.names.is_empty() {
            return Err(Error::invalid(
                "world.actions",
                "names and turns_deg must be non-empty lists of the same length",
            ));
        }
        if !(a.step_length.is_finite() && a.step_length >= 0.0)
            || a.turns_deg.iter().any(|t| !t.is_finite())
        {
            return Err(Error::invalid(
                "world.actions",
                "step_length and turns_deg must be finite",
            ));
        }
        for (i, entry) in self.trajectory.iter().enumerate() {
            let name = entry
                .split_once('*')
                .map_or(entry.as_str(), |(n, _)| n)
                .trim();
            a.motion(name)
                .map_err(|e| e.context(format!("world.trajectory[{i}]")))?;
        }
        expand_trajectory(&self.trajectory)?;
        if self.start.iter().any(|v| !v.is_finite()) {
            return Err(Error::invalid("world.start", "must be finite"));
        }
        match (&self.random_objects, self.objects.is_empty()) {
            (Some(_), false) => {
                return Err(Error::invalid(
                    "world",
                    "give either [[world.objects]] or [world.random_objects], not both",
                ))
            }
            (None, true) => {
                return Err(Error::invalid(
                    "world",
                    "no objects: add [[world.objects]] or [world.random_objects]",
                ))
            }
            _ => {}
        }
        let mut ids = std::collections::BTreeSet::new();
        for (i, o) in self.objects.iter().enumerate() {
            if !ids.insert(o.id) {
                return Err(Error::invalid(
                    format!("world.objects[{i}].id"),
                    format!("duplicate object id {}", o.id),
                ));
            }
            if o.class >= m {
                return Err(Error::invalid(
                    format!("world.objects[{i}].class"),
                    format!("class {} out of range for {m} classes (0-based)", o.class),
                ));
            }
            if o.pose.iter().any(|v| !v.is_finite()) {
                return Err(Error::invalid(
                    format!("world.objects[{i}].pose"),
                    "must be finite",
                ));
            }
        }
        if let Some(r) = &self.random_objects {
            if !(1..=MAX_OBJECTS).contains(&r.count) {
                return Err(Error::invalid(
                    "world.random_objects.count",
                    format!("got {}, expected 1 ≤ count ≤ {MAX_OBJECTS}", r.count),
                ));
            }
            for (name, range) in [("x_range", r.x_range), ("y_range", r.y_range)] {
                if !((range[1] - range[0]).is_finite() && range[0] < range[1]) {
                    return Err(Error::invalid(
                        format!("world.random_objects.{name}"),
                        "expected [min, max] with min < max",
                    ));
                }
            }
            if let Some(cl) = &r.classes {
                if cl.len() != r.count as usize || cl.iter().any(|&c| c >= m) {
                    return Err(Error::invalid(
                        "world.random_objects.classes",
                        format!("expected {} class indices below {m}", r.count),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The lλ prior of every object, N(0, I) unless configured (checked by
    /// [`Self::validate`]).
    pub fn llambda_prior(&self) -> LlambdaPrior {
        self.prior.llambda_prior(self.classes.len())
    }
}

impl PriorConfig {
    /// Checks the sigmas and the lλ prior for `m` classes; `prefix` names
    /// the table in errors (`world.prior`).
    pub fn validate(&self, prefix: &str, m: usize) -> Result<()> {
        check_sigmas(&self.robot_sigmas, &format!("{prefix}.robot_sigmas"))?;
        check_sigmas(&self.object_sigmas, &format!("{prefix}.object_sigmas"))?;
        check_llambda_prior(
            &self.llambda_prior(m),
            m - 1,
            &format!("{prefix}.llambda_mean"),
            &format!("{prefix}.llambda_cov"),
        )
    }

    /// The lλ prior of every object for `m` classes, N(0, I) unless configured.
    pub fn llambda_prior(&self, m: usize) -> LlambdaPrior {
        let d = m.saturating_sub(1);
        let mean = self.llambda_mean.clone().unwrap_or_else(|| vec![0.0; d]);
        let cov = self.llambda_cov.clone().unwrap_or_else(|| {
            (0..d)
                .map(|i| (0..d).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
                .collect()
        });
        LlambdaPrior { mean, cov }
    }
}

/// An object of a built world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldObject {
    pub id: u32,
    pub pose: Pose2,
    pub class: usize,
}

/// A world ready to simulate: objects placed, model built.
pub struct World {
    pub objects: Vec<WorldObject>,
    pub camera: CameraConfig,
    pub model: Box<dyn ClassifierUncertaintyModel>,
    pub cloud_size: usize,
    pub geometric_sigmas: [f64; 3],
}

impl World {
    /// Builds the world of a validated config; random objects are drawn from `rng`.
    pub fn build(config: &WorldConfig, rng: &mut dyn Rng) -> Result<World> {
        let m = config.classes.len();
        let objects = match &config.random_objects {
            None => config
                .objects
                .iter()
                .map(|o| WorldObject {
                    id: o.id,
                    pose: Pose2::from(o.pose),
                    class: o.class,
                })
                .collect(),
            Some(r) => (1..=r.count)
                .map(|id| {
                    let pose = Pose2::new(
                        rng.random_range(r.x_range[0]..r.x_range[1]),
                        rng.random_range(r.y_range[0]..r.y_range[1]),
                        rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
                    );
                    let class = match &r.classes {
                        Some(c) => c[id as usize - 1],
                        None => rng.random_range(0..m),
                    };
                    WorldObject { id, pose, class }
                })
                .collect(),
        };
        Ok(World {
            objects,
            camera: config.camera,
            model: config.classifier_model.build()?,
            cloud_size: config.cloud_size,
            geometric_sigmas: config.noise.geometric_sigmas,
        })
    }

    /// Whether the camera at `robot` sees `object`: within range and within
    /// the field of view around the heading.
    pub fn sees(&self, robot: &Pose2, object: &Pose2) -> bool {
        self.camera.sees(robot, object)
    }

    /// The observations taken at the true pose `robot`: for every visible
    /// object, the geometric measurement z^g = x⁻¹ ∘ x^o plus Gaussian noise
    /// (docs/design.md#viewpoints), and a γ cloud from the classifier uncertainty model (6.15)
    /// of its true class at the true viewpoint.
    pub fn observe(&self, robot: &Pose2, rng: &mut dyn Rng) -> Result<Vec<Observation>> {
        let mut out = Vec::new();
        for o in &self.objects {
            if !self.sees(robot, &o.pose) {
                continue;
            }
            let z = perturb(&robot.between(&o.pose), &self.geometric_sigmas, rng);
            let viewpoint = Viewpoint::from_relative_pose(&relative_pose(&o.pose, robot), 0.0);
            let gamma = self
                .model
                .sample_cloud(o.class, &viewpoint, self.cloud_size, rng)?;
            out.push(Observation {
                object: o.id,
                relative_pose: z.to_array(),
                gamma,
            });
        }
        Ok(out)
    }
}

/// A simulated run driven one action at a time (planning picks them; a
/// fixed trajectory is [`simulate`]). One seeded RNG draws everything.
pub struct Simulation {
    world: World,
    config: WorldConfig,
    rng: rand::rngs::StdRng,
    header: MeasurementHeader,
    robot: Pose2,
    step: usize,
}

impl Simulation {
    /// Builds the world and the log header (priors drawn from the seed).
    pub fn new(w: &WorldConfig, seed: u64) -> Result<Self> {
        w.validate()?;
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let world = World::build(w, &mut rng)?;
        let prior_objects = world
            .objects
            .iter()
            .map(|o| ObjectPrior {
                id: o.id,
                mean: perturb(&o.pose, &w.prior.object_sigmas, &mut rng).to_array(),
                sigmas: w.prior.object_sigmas,
            })
            .collect();
        let header = MeasurementHeader {
            format: FORMAT.to_string(),
            version: VERSION,
            classes: w.classes.clone(),
            classifier_model: world.model.spec(),
            noise: w.noise.clone(),
            prior: Prior {
                robot: PosePrior {
                    mean: Pose2::from(w.start).to_array(),
                    sigmas: w.prior.robot_sigmas,
                },
                objects: prior_objects,
                llambda: w.llambda_prior(),
            },
            ground_truth: Some(GroundTruth {
                objects: world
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
        Ok(Self {
            world,
            config: w.clone(),
            rng,
            header,
            robot: Pose2::from(w.start),
            step: 0,
        })
    }

    /// The log header: classes, model, noise, priors, ground truth.
    pub fn header(&self) -> &MeasurementHeader {
        &self.header
    }

    /// The true robot pose.
    pub fn robot(&self) -> Pose2 {
        self.robot
    }

    /// The world's action set.
    pub fn actions(&self) -> &MotionPrimitives {
        &self.config.actions
    }

    /// Moves the true robot by `action`; returns the step's noisy odometry
    /// and observations.
    pub fn step(&mut self, action: &str) -> Result<Step> {
        let motion = self.config.actions.motion(action)?;
        self.robot = self.robot.compose(&motion);
        let odometry = perturb(&motion, &self.config.noise.motion_sigmas, &mut self.rng);
        let observations = self.world.observe(&self.robot, &mut self.rng)?;
        self.step += 1;
        Ok(Step {
            step: self.step,
            odometry: odometry.to_array(),
            gt_robot: Some(self.robot.to_array()),
            observations,
        })
    }
}

impl ClosedLoopWorld for Simulation {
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
        let primitives = &self.config.actions;
        primitives
            .names()
            .into_iter()
            .map(|n| Ok((n.clone(), primitives.motion(&n)?)))
            .collect()
    }
    fn step(&mut self, action: &str) -> Result<Step> {
        Simulation::step(self, action)
    }
}

/// Simulates the experiment's trajectory with one seeded RNG and returns
/// its measurement log. The same config and seed give the same log.
pub fn simulate(world: &WorldConfig, seed: u64) -> Result<MeasurementLog> {
    let actions = expand_trajectory(&world.trajectory)?;
    if actions.is_empty() {
        return Err(Error::invalid(
            "world.trajectory",
            "is empty: a simulated log (and every inference-only method) needs at least one step, \
             e.g. trajectory = [\"forward*20\"]",
        ));
    }
    let mut sim = Simulation::new(world, seed)?;
    let mut steps = Vec::new();
    for action in actions {
        steps.push(sim.step(&action)?);
    }
    let log = MeasurementLog {
        header: sim.header,
        steps,
    };
    log.validate()?;
    Ok(log)
}

#[cfg(test)]
mod tests {
    use crate::TestResult;

    use super::*;

    /// The world of experiments/sim-inference-five-objects.toml.
    fn five_objects_world() -> std::result::Result<WorldConfig, Box<dyn std::error::Error>> {
        #[derive(serde::Deserialize)]
        struct File {
            world: WorldConfig,
        }
        let text = include_str!("../../experiments/sim-inference-five-objects.toml");
        Ok(toml::from_str::<File>(text)?.world)
    }

    #[test]
    fn motion_primitives_are_arcs() -> TestResult {
        let a = MotionPrimitives::default();
        let f = a.motion("forward")?;
        assert_eq!(f.to_array(), [1.0, 0.0, 0.0]);
        let l = a.motion("left")?;
        let t = 30f64.to_radians();
        // Chord of a unit-length arc: length 2 sin(t/2)/t, direction t/2.
        let chord = 2.0 * (t / 2.0).sin() / t;
        assert!((l.x.hypot(l.y) - chord).abs() < 1e-12);
        assert!((l.y.atan2(l.x) - t / 2.0).abs() < 1e-12);
        assert!((l.yaw - t).abs() < 1e-15);
        let r = a.motion("right")?;
        assert!((r.y + l.y).abs() < 1e-15 && (r.yaw + l.yaw).abs() < 1e-15);
        assert!(a
            .motion("jump")
            .unwrap_err()
            .to_string()
            .contains("forward"));
        Ok(())
    }

    #[test]
    fn trajectory_repeats_expand() -> TestResult {
        let t = expand_trajectory(&["forward*3".into(), "left".into()])?;
        assert_eq!(t, vec!["forward", "forward", "forward", "left"]);
        assert!(expand_trajectory(&["forward*x".into()]).is_err());
        Ok(())
    }

    #[test]
    fn field_of_view_and_range() -> TestResult {
        let config = five_objects_world()?;
        let mut rng = rand::rngs::StdRng::seed_from_u64(0);
        let world = World::build(&config, &mut rng)?;
        let robot = Pose2::new(0.0, 0.0, 0.0);
        assert!(world.sees(&robot, &Pose2::new(5.0, 0.0, 0.0)));
        assert!(world.sees(&robot, &Pose2::new(5.0, 8.0, 0.0))); // bearing 58°
        assert!(!world.sees(&robot, &Pose2::new(5.0, 9.0, 0.0))); // bearing 61°
        assert!(!world.sees(&robot, &Pose2::new(10.1, 0.0, 0.0)));
        assert!(!world.sees(&robot, &Pose2::new(-3.0, 0.0, 0.0)));
        Ok(())
    }
}
