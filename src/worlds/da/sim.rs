//! The simulated world of Sec. 3.3: objects of one class in a perceptually
//! aliased layout, a robot measuring range and bearing (Σ_v) and class
//! scores from the Gaussian model (3.19), odometry with noise Σ_w.
//!
//! Where the thesis is silent (docs/design.md#da-aware-slam): the robot prior is
//! centred on the true start (its spread Σ_p); object prior means are the
//! true poses perturbed by Σ_o; a detection is every object within the
//! camera's range and field of view of the true pose; tracks are either a
//! fixed list of moves or sampled ones (heading turned by N(0, σ²) before
//! each forward step), the same start for all. Geometry and semantics draw
//! from separate seeded streams, so runs at different α share their tracks
//! and geometric noise (paired comparisons).

use super::{diagonal, DaScenario, DaStep, TrueObject};
use crate::beliefs::da::{Detection, Geometric};
use crate::math::camera::CameraConfig;
use crate::math::geometry::{
    perturb, range_bearing_with_jacobians, relative_pose, Pose2, Viewpoint,
};
use crate::math::random::stream_seed;
use crate::models::ProbabilityGaussian;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use serde::Deserialize;

/// An object of the layout.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayoutObject {
    pub id: u32,
    /// [x (m), y (m), yaw (rad)].
    pub pose: [f64; 3],
    /// Class index (0 or 1).
    pub class: usize,
}

/// How the robot moves.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Track {
    /// These moves (dx, dy, dyaw in the robot frame), in order.
    Fixed { moves: Vec<[f64; 3]> },
    /// `steps` steps of `step_length` forward, the heading turned by
    /// N(0, turn_sigma²) before each.
    Sampled {
        steps: usize,
        step_length: f64,
        turn_sigma: f64,
    },
}

/// The `[world]` table of a simulated DA study. Covariances are diagonal,
/// given by their variances as the thesis prints them.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaSimConfig {
    pub objects: Vec<LayoutObject>,
    /// The true start pose [x, y, yaw].
    pub start: [f64; 3],
    pub track: Track,
    pub camera: CameraConfig,
    /// Σ_o, the object prior.
    pub object_prior_variances: [f64; 3],
    /// Σ_p, the robot's start prior.
    pub robot_prior_variances: [f64; 3],
    /// Σ_w, odometry noise.
    pub motion_variances: [f64; 3],
    /// Σ_v, range (m²) and bearing (rad²) noise.
    pub range_bearing_variances: [f64; 2],
    /// K of (3.19); α comes from the study.
    pub classifier_k: f64,
}

/// The largest number of steps a simulated world takes.
pub const MAX_SIZE: usize = 10_000;
/// The most objects: every component holds a dense covariance over all of
/// them, (3N + 3)² numbers.
pub const MAX_OBJECTS: usize = 200;

fn positive<const N: usize>(v: &[f64; N], field: &str) -> Result<()> {
    if v.iter().all(|x| *x > 0.0 && *x <= 1e6) {
        Ok(())
    } else {
        Err(Error::invalid(field, "expected variances in (0, 1e6]"))
    }
}

impl DaSimConfig {
    /// Checks the world; `field` names the table.
    pub fn validate(&self, field: &str) -> Result<()> {
        let f = |name: &str| format!("{field}.{name}");
        if self.objects.is_empty() || self.objects.len() > MAX_OBJECTS {
            return Err(Error::invalid(
                f("objects"),
                format!("expected 1 to {MAX_OBJECTS} objects"),
            ));
        }
        for (i, o) in self.objects.iter().enumerate() {
            if o.class > 1 || o.pose.iter().any(|v| !(v.abs() <= 1e6)) {
                return Err(Error::invalid(
                    format!("{}[{i}]", f("objects")),
                    "expected class 0 or 1 and a finite pose within 1e6",
                ));
            }
            if self.objects[..i].iter().any(|p| p.id == o.id) {
                return Err(Error::invalid(
                    format!("{}[{i}].id", f("objects")),
                    format!("object {} is listed twice", o.id),
                ));
            }
        }
        if self.start.iter().any(|v| !(v.abs() <= 1e6)) {
            return Err(Error::invalid(
                f("start"),
                "expected a finite pose within 1e6",
            ));
        }
        match &self.track {
            Track::Fixed { moves } => {
                if moves.is_empty()
                    || moves.len() > MAX_SIZE
                    || moves.iter().flatten().any(|v| !(v.abs() <= 1e3))
                {
                    return Err(Error::invalid(
                        f("track.moves"),
                        "expected 1 to 10000 moves of finite size (≤ 1e3)",
                    ));
                }
            }
            Track::Sampled {
                steps,
                step_length,
                turn_sigma,
            } => {
                if !(1..=MAX_SIZE).contains(steps) {
                    return Err(Error::invalid(
                        f("track.steps"),
                        "expected 1 to 10000 steps",
                    ));
                }
                if !(step_length.abs() <= 1e3 && (0.0..=10.0).contains(turn_sigma)) {
                    return Err(Error::invalid(
                        f("track"),
                        "expected |step_length| ≤ 1e3 and turn_sigma in [0, 10]",
                    ));
                }
            }
        }
        self.camera.validate(&f("camera"))?;
        positive(&self.object_prior_variances, &f("object_prior_variances"))?;
        positive(&self.robot_prior_variances, &f("robot_prior_variances"))?;
        positive(&self.motion_variances, &f("motion_variances"))?;
        positive(&self.range_bearing_variances, &f("range_bearing_variances"))?;
        ProbabilityGaussian::new(0.0, self.classifier_k, field)
            .map_err(|_| Error::invalid(f("classifier_k"), "expected a number in (0, 1e6]"))?;
        Ok(())
    }

    /// The run of seed `seed` with the classifier's viewpoint dependence α.
    pub fn generate(&self, seed: u64, alpha: f64) -> Result<DaScenario> {
        let model = ProbabilityGaussian::new(alpha, self.classifier_k, "alpha")?;
        let mut geometry = rand::rngs::StdRng::seed_from_u64(stream_seed(seed, &[1]));
        let mut semantics = rand::rngs::StdRng::seed_from_u64(stream_seed(seed, &[2]));
        let mut track_rng = rand::rngs::StdRng::seed_from_u64(stream_seed(seed, &[3]));
        let sd = |v: &[f64; 3]| v.map(f64::sqrt);
        let objects: Vec<TrueObject> = self
            .objects
            .iter()
            .map(|o| TrueObject {
                id: o.id,
                pose: Pose2::from(o.pose),
                class: o.class,
            })
            .collect();
        let object_priors = objects
            .iter()
            .map(|o| {
                let mean = perturb(&o.pose, &sd(&self.object_prior_variances), &mut geometry);
                (o.id, mean, diagonal(&self.object_prior_variances))
            })
            .collect();
        let moves: Vec<Pose2> = match &self.track {
            Track::Fixed { moves } => moves.iter().map(|m| Pose2::from(*m)).collect(),
            Track::Sampled {
                steps,
                step_length,
                turn_sigma,
            } => (0..*steps)
                .map(|_| {
                    let turn: f64 = StandardNormal.sample(&mut track_rng);
                    let turn = turn * turn_sigma;
                    // Turn, then step along the new heading.
                    Pose2::new(step_length * turn.cos(), step_length * turn.sin(), turn)
                })
                .collect(),
        };
        let l = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]) / self.classifier_k;
        let rb_sd = self.range_bearing_variances.map(f64::sqrt);
        let start = Pose2::from(self.start);
        let mut robot = start;
        let mut steps = Vec::with_capacity(moves.len());
        for m in &moves {
            robot = robot.compose(m);
            let odometry = perturb(m, &sd(&self.motion_variances), &mut geometry);
            let (mut detections, mut truth) = (Vec::new(), Vec::new());
            for o in &objects {
                if !self.camera.sees(&robot, &o.pose) {
                    continue;
                }
                let ([r, b], _, _) = range_bearing_with_jacobians(&robot, &o.pose);
                let nr: f64 = StandardNormal.sample(&mut geometry);
                let nb: f64 = StandardNormal.sample(&mut geometry);
                let vp = Viewpoint::from_relative_pose(&relative_pose(&o.pose, &robot), 0.0);
                let e = DVector::from_fn(2, |_, _| StandardNormal.sample(&mut semantics));
                let z = DVector::from_column_slice(&model.mean(o.class, vp.psi)) + &l * e;
                detections.push(Detection {
                    geometric: Geometric::RangeBearing {
                        measured: [
                            r + rb_sd[0] * nr,
                            crate::math::geometry::wrap_angle(b + rb_sd[1] * nb),
                        ],
                        sigmas: rb_sd,
                    },
                    semantic: Some(z),
                });
                truth.push(o.id);
            }
            steps.push(DaStep {
                odometry,
                detections,
                truth,
                true_robot: robot,
            });
        }
        Ok(DaScenario {
            label: format!("seed {seed}"),
            classes: vec!["class 1".into(), "class 2".into()],
            objects,
            robot_prior: (start, diagonal(&self.robot_prior_variances)),
            object_priors,
            motion_sigmas: sd(&self.motion_variances),
            camera: self.camera,
            true_start: start,
            steps,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestResult;

    fn world() -> DaSimConfig {
        DaSimConfig {
            objects: vec![
                LayoutObject {
                    id: 1,
                    pose: [4.0, 1.0, 0.5],
                    class: 0,
                },
                LayoutObject {
                    id: 2,
                    pose: [5.0, -1.5, 2.0],
                    class: 1,
                },
                LayoutObject {
                    id: 3,
                    pose: [-4.0, 0.0, 0.0],
                    class: 0,
                },
            ],
            start: [0.0, 0.0, 0.0],
            track: Track::Fixed {
                moves: vec![[0.2, 0.0, 0.05]; 4],
            },
            camera: CameraConfig {
                range: 6.0,
                field_of_view_deg: 90.0,
            },
            object_prior_variances: [0.05, 0.05, 5e-4],
            robot_prior_variances: [100.0, 100.0, 0.04],
            motion_variances: [7.5e-4, 7.5e-4, 2.5e-4],
            range_bearing_variances: [0.1, 0.05],
            classifier_k: 15.0,
        }
    }

    /// The detections are the objects in view of the true pose, and the
    /// measurement noise has the configured law: over 500 seeds the
    /// residuals' sample covariances match Σ_v and Σ_c = (RᵀR)⁻¹ within 10 %.
    #[test]
    fn detections_and_their_noise_follow_the_configuration() -> TestResult {
        let config = world();
        config.validate("world")?;
        let model = ProbabilityGaussian::new(0.25, 15.0, "m")?;
        let (mut geo, mut sem) = (Vec::new(), Vec::new());
        for seed in 0..500 {
            let scenario = config.generate(seed, 0.25)?;
            for step in &scenario.steps {
                let seen: Vec<u32> = config
                    .objects
                    .iter()
                    .filter(|o| config.camera.sees(&step.true_robot, &Pose2::from(o.pose)))
                    .map(|o| o.id)
                    .collect();
                assert_eq!(
                    step.truth, seen,
                    "seed {seed}: the objects in view, in order"
                );
                for (d, id) in step.detections.iter().zip(&step.truth) {
                    let o = &scenario.objects[*id as usize - 1];
                    let ([r, b], _, _) = range_bearing_with_jacobians(&step.true_robot, &o.pose);
                    if let Geometric::RangeBearing { measured, .. } = d.geometric {
                        geo.push([
                            measured[0] - r,
                            crate::math::geometry::wrap_angle(measured[1] - b),
                        ]);
                    }
                    let vp = Viewpoint::from_relative_pose(
                        &relative_pose(&o.pose, &step.true_robot),
                        0.0,
                    );
                    let h = model.mean(o.class, vp.psi);
                    let z = d.semantic.as_ref().ok_or("a semantic measurement")?;
                    sem.push([z[0] - h[0], z[1] - h[1]]);
                }
            }
        }
        let cov = |v: &[[f64; 2]]| {
            let n = v.len() as f64;
            let m = [
                v.iter().map(|x| x[0]).sum::<f64>() / n,
                v.iter().map(|x| x[1]).sum::<f64>() / n,
            ];
            DMatrix::from_fn(2, 2, |i, j| {
                v.iter().map(|x| (x[i] - m[i]) * (x[j] - m[j])).sum::<f64>() / (n - 1.0)
            })
        };
        assert!(
            geo.len() > 1000 && sem.len() == geo.len(),
            "{} detections",
            geo.len()
        );
        let check = |got: DMatrix<f64>, want: DMatrix<f64>, what: &str| {
            let scale = want.abs().max();
            assert!(
                (got.clone() - &want).abs().max() < 0.1 * scale,
                "{what}: {got} vs {want}"
            );
        };
        check(
            cov(&geo),
            DMatrix::from_row_slice(2, 2, &[0.1, 0.0, 0.0, 0.05]),
            "Σ_v",
        );
        check(cov(&sem), model.covariance(), "Σ_c");
        Ok(())
    }
}
