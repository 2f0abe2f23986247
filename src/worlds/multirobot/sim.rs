//! The simulated scenario of Sec. 4.3: robots moving along piecewise-linear
//! tracks among N scattered objects of M = 2 classes, relative-pose
//! odometry (Σ_w) and relative-pose measurements (Σ_v) of every object
//! within the sensing range, and class scores from the viewpoint model of
//! lines 717–719 ([`ProbabilityGaussian`] with the sine profile).
//!
//! Where the thesis is silent (docs/design.md#multi-robot): the layout is
//! drawn once from `layout_seed` (uniform positions in `area`, uniform
//! yaws, classes with probability ½) and kept for every run, as the thesis
//! varies only the measurements over its 100 runs; a robot's heading is the
//! direction of its current segment, and each step moves it the segment's
//! speed (or to the next waypoint); robots see all around (no field of
//! view). Measurements of robot i at step k draw from the stream
//! (seed, i, k), so one robot's data is the same in every process.

use super::{MultiRobotScenario, RobotTrack};
use crate::beliefs::distributed::{MeasurementFrame, Observation, RobotModels, RobotStep};
use crate::math::geometry::{perturb, relative_pose, Pose2, Viewpoint};
use crate::math::random::stream_seed;
use crate::models::{ProbabilityGaussian, Profile, SemanticModel};
use crate::worlds::da::TrueObject;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use serde::Deserialize;
use std::sync::Arc;

/// One robot's track: waypoints [x, y] and the speed (m per step) along
/// each segment.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackConfig {
    pub waypoints: Vec<[f64; 2]>,
    pub speeds: Vec<f64>,
}

/// The `[world]` table of a simulated multi-robot study; covariances are
/// diagonal, given by their variances as the thesis prints them.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MultiSimConfig {
    /// N, the objects of the layout.
    pub objects: usize,
    /// [x_min, x_max, y_min, y_max] the objects are drawn in.
    pub area: [f64; 4],
    pub layout_seed: u64,
    pub robots: Vec<TrackConfig>,
    pub steps: usize,
    /// Objects within this distance (m) are observed.
    pub sensing_range: f64,
    pub communication_range: f64,
    /// Σ_w.
    pub motion_variances: [f64; 3],
    /// Σ_v^geo.
    pub geometric_variances: [f64; 3],
    /// The robots' start prior (centred on the true start).
    pub robot_prior_variances: [f64; 3],
    /// The pose prior of every object, the same on every robot.
    pub object_prior_mean: [f64; 3],
    pub object_prior_variances: [f64; 3],
    /// α and K of the classifier model (0.25 and 1.5 in the thesis).
    pub classifier_alpha: f64,
    pub classifier_k: f64,
}

/// The most objects and steps a simulated world takes.
pub const MAX_OBJECTS: usize = 200;
pub const MAX_STEPS: usize = 10_000;

fn positive3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| *x > 0.0 && x.is_finite())
}

impl MultiSimConfig {
    /// Checks the table; `field` names it in errors.
    pub fn validate(&self, field: &str) -> Result<()> {
        let bad = |name: &str, what: &str| Err(Error::invalid(format!("{field}.{name}"), what));
        if !(1..=MAX_OBJECTS).contains(&self.objects) {
            return bad("objects", "expected 1 to 200 objects");
        }
        let [x0, x1, y0, y1] = self.area;
        if !(x0 < x1 && y0 < y1 && self.area.iter().all(|v| v.is_finite())) {
            return bad(
                "area",
                "expected [x_min, x_max, y_min, y_max] with min < max",
            );
        }
        if !(1..=16).contains(&self.robots.len()) {
            return bad("robots", "expected 1 to 16 robots");
        }
        for (i, r) in self.robots.iter().enumerate() {
            if r.waypoints.len() < 2
                || r.speeds.len() != r.waypoints.len() - 1
                || r.speeds.iter().any(|s| !(*s > 0.0 && s.is_finite()))
                || r.waypoints.iter().flatten().any(|v| !v.is_finite())
            {
                return bad(
                    &format!("robots[{i}]"),
                    "expected at least 2 waypoints and one positive speed per segment",
                );
            }
        }
        if !(1..=MAX_STEPS).contains(&self.steps) {
            return bad("steps", "expected 1 to 10000 steps");
        }
        for (name, v) in [
            ("sensing_range", self.sensing_range),
            ("communication_range", self.communication_range),
            ("classifier_k", self.classifier_k),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return bad(name, "expected a positive number");
            }
        }
        for (name, v) in [
            ("motion_variances", &self.motion_variances),
            ("geometric_variances", &self.geometric_variances),
            ("robot_prior_variances", &self.robot_prior_variances),
            ("object_prior_variances", &self.object_prior_variances),
        ] {
            if !positive3(v) {
                return bad(name, "expected three positive variances");
            }
        }
        ProbabilityGaussian::new(self.classifier_alpha, self.classifier_k, field)?;
        Ok(())
    }

    /// The models every robot runs.
    pub fn models(&self) -> Result<RobotModels> {
        let semantic = ProbabilityGaussian::new(self.classifier_alpha, self.classifier_k, "world")?
            .with_profile(Profile::Sine);
        Ok(RobotModels {
            semantic: Arc::new(semantic),
            class_prior: vec![0.5, 0.5],
            object_prior: (
                Pose2::from(self.object_prior_mean),
                diagonal(&self.object_prior_variances),
            ),
            motion_sigmas: self.motion_variances.map(f64::sqrt),
            geometric_sigmas: self.geometric_variances.map(f64::sqrt),
            frame: MeasurementFrame::Body,
        })
    }

    /// The layout (the same for every run).
    pub fn layout(&self) -> Vec<TrueObject> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(stream_seed(self.layout_seed, &[0]));
        let [x0, x1, y0, y1] = self.area;
        (0..self.objects)
            .map(|i| {
                let x = x0 + (x1 - x0) * rng.random::<f64>();
                let y = y0 + (y1 - y0) * rng.random::<f64>();
                let yaw = std::f64::consts::PI * (2.0 * rng.random::<f64>() - 1.0);
                let class = usize::from(rng.random::<f64>() < 0.5);
                TrueObject {
                    id: i as u32 + 1,
                    pose: Pose2::new(x, y, yaw),
                    class,
                }
            })
            .collect()
    }

    /// The true poses of robot `i`: the start and one per step.
    pub fn track(&self, i: usize) -> Vec<Pose2> {
        let t = &self.robots[i];
        let heading = |s: usize| {
            let (a, b) = (t.waypoints[s], t.waypoints[s + 1]);
            (b[1] - a[1]).atan2(b[0] - a[0])
        };
        let mut at = t.waypoints[0];
        let mut segment = 0;
        let mut out = vec![Pose2::new(at[0], at[1], heading(0))];
        for _ in 0..self.steps {
            let mut left = t.speeds[segment];
            // Moves the segment's speed; a waypoint reached ends the step.
            let target = t.waypoints[segment + 1];
            let (dx, dy) = (target[0] - at[0], target[1] - at[1]);
            let d = dx.hypot(dy);
            if d <= left {
                at = target;
                if segment + 2 < t.waypoints.len() {
                    segment += 1;
                }
                left = 0.0;
            }
            if left > 0.0 {
                at = [at[0] + dx / d * left, at[1] + dy / d * left];
            }
            out.push(Pose2::new(at[0], at[1], heading(segment)));
        }
        out
    }

    /// One run: every robot's odometry and observations with noise from `seed`.
    pub fn generate(&self, seed: u64) -> Result<MultiRobotScenario> {
        let models = self.models()?;
        let objects = self.layout();
        let mut robots = Vec::with_capacity(self.robots.len());
        for i in 0..self.robots.len() {
            let truth = self.track(i);
            let mut steps = Vec::with_capacity(self.steps);
            for k in 1..truth.len() {
                let mut rng =
                    rand::rngs::StdRng::seed_from_u64(stream_seed(seed, &[i as u64, k as u64]));
                let x = truth[k];
                let odometry = perturb(&truth[k - 1].between(&x), &models.motion_sigmas, &mut rng);
                let mut observations = Vec::new();
                for o in &objects {
                    if (o.pose.x - x.x).hypot(o.pose.y - x.y) > self.sensing_range {
                        continue;
                    }
                    let geometric =
                        perturb(&x.between(&o.pose), &models.geometric_sigmas, &mut rng);
                    observations.push(Observation {
                        object: o.id,
                        geometric,
                        semantic: semantic_measurement(models.semantic.as_ref(), o, &x, &mut rng)?,
                    });
                }
                steps.push(RobotStep {
                    odometry,
                    observations,
                });
            }
            robots.push(RobotTrack {
                id: i as u32 + 1,
                prior: (truth[0], diagonal(&self.robot_prior_variances)),
                truth,
                steps,
            });
        }
        Ok(MultiRobotScenario {
            label: "sim".into(),
            classes: vec!["class-1".into(), "class-2".into()],
            objects,
            robots,
            communication_range: self.communication_range,
            models,
        })
    }
}

/// z^sem ~ N(h_c(ψ), Σ_c) at the true viewpoint.
fn semantic_measurement(
    model: &dyn SemanticModel,
    object: &TrueObject,
    camera: &Pose2,
    rng: &mut dyn rand::Rng,
) -> Result<DVector<f64>> {
    let vp = Viewpoint::from_relative_pose(&relative_pose(&object.pose, camera), 0.0);
    let lik = model.likelihood(object.class, &vp)?;
    let chol = lik
        .cov
        .cholesky()
        .ok_or_else(|| Error::numerical("classifier model", "Σ_c is not positive definite"))?;
    let z = DVector::from_fn(lik.mean.len(), |_, _| StandardNormal.sample(&mut *rng));
    Ok(lik.mean + chol.l() * z)
}

/// diag(v) as a covariance.
pub(crate) fn diagonal(v: &[f64; 3]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&DVector::from_column_slice(v))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestResult;

    fn config() -> Result<MultiSimConfig> {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/experiments/multirobot-sim.toml"
        ))
        .map_err(|e| Error::io("experiments/multirobot-sim.toml", e))?;
        #[derive(Deserialize)]
        struct File {
            world: MultiSimConfig,
        }
        let file: File = toml::from_str(&text)
            .map_err(|e| Error::invalid("experiments/multirobot-sim.toml", e.to_string()))?;
        file.world.validate("world")?;
        Ok(file.world)
    }

    /// The study's tracks give the contacts of Table A.1: r2–r3 from k = 6,
    /// r1 with both from k = 13, all three in contact to the end.
    #[test]
    fn tracks_resemble_table_a1() -> TestResult {
        let world = config()?.generate(1)?;
        let first = |a: usize, b: usize| (1..=60).find(|k| world.in_contact(a, b, *k));
        assert_eq!(first(1, 2), Some(6));
        assert_eq!(first(0, 1), Some(13));
        assert_eq!(first(0, 2), Some(13));
        for k in 13..=60 {
            assert_eq!(world.contacts(k).len(), 3, "step {k}");
        }
        for k in 6..=60 {
            assert!(world.in_contact(1, 2, k), "step {k}");
        }
        Ok(())
    }

    /// The same seed gives the same run; robot i's data depends only on
    /// (seed, i).
    #[test]
    fn runs_are_reproducible() -> TestResult {
        let c = config()?;
        let (a, b) = (c.generate(5)?, c.generate(5)?);
        assert_eq!(a.robots[1].steps, b.robots[1].steps);
        assert_ne!(a.robots[1].steps, c.generate(6)?.robots[1].steps);
        Ok(())
    }
}
