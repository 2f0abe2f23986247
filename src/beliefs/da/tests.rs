//! The DA-aware belief against independent values: exact marginal
//! likelihoods of a linear-Gaussian case, Monte Carlo against Laplace, the
//! visibility model, the cap.

use super::*;
use crate::beliefs::semantic::ln_normal;
use crate::math::camera::CameraConfig;
use crate::math::geometry::Pose2;
use crate::models::{ProbabilityGaussian, SemanticModel};
use crate::{Result, TestResult};
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;
use std::sync::Arc;

/// A step fed to the exact filter: odometry, its variances, (z, object) pairs.
type FedStep = (Pose2, [f64; 3], Vec<(Pose2, u32)>);
/// A component told apart by its history and classes.
type ComponentKey = (Vec<Vec<u32>>, Vec<(u32, usize)>);

fn diag(v: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&DVector::from_column_slice(v))
}

fn open_camera() -> CameraConfig {
    CameraConfig {
        range: 1e6,
        field_of_view_deg: 360.0,
    }
}

/// A Kalman filter over [robot, objects] with the robot's yaw fixed at 0,
/// where odometry (dx, dy, 0) and z = x^o − x are linear: the exact
/// ln p(z_1, z_2 | β_1, β_2) of a history.
fn exact_ln_likelihood(
    robot: &Pose2,
    robot_var: &[f64; 3],
    objects: &[(u32, Pose2, [f64; 3])],
    steps: &[FedStep],
    geo_var: &[f64; 3],
) -> f64 {
    let n = 3 + 3 * objects.len();
    let mut mean = DVector::zeros(n);
    let mut cov = DMatrix::zeros(n, n);
    mean.rows_mut(0, 3).copy_from_slice(&robot.to_array());
    for i in 0..3 {
        cov[(i, i)] = robot_var[i];
    }
    for (j, (_, p, v)) in objects.iter().enumerate() {
        mean.rows_mut(3 + 3 * j, 3).copy_from_slice(&p.to_array());
        for i in 0..3 {
            cov[(3 + 3 * j + i, 3 + 3 * j + i)] = v[i];
        }
    }
    let mut total = 0.0;
    for (odo, motion_var, zs) in steps {
        for i in 0..3 {
            mean[i] += odo.to_array()[i];
            cov[(i, i)] += motion_var[i];
        }
        let d = 3 * zs.len();
        let mut h = DMatrix::zeros(d, n);
        let mut z = DVector::zeros(d);
        for (r, (meas, object)) in zs.iter().enumerate() {
            let j = objects.iter().position(|o| o.0 == *object).unwrap_or(0);
            for i in 0..3 {
                h[(3 * r + i, i)] = -1.0;
                h[(3 * r + i, 3 + 3 * j + i)] = 1.0;
                z[3 * r + i] = meas.to_array()[i];
            }
        }
        let r = DMatrix::from_fn(d, d, |a, b| if a == b { geo_var[a % 3] } else { 0.0 });
        let s = &h * &cov * h.transpose() + r;
        let predicted = &h * &mean;
        total += ln_normal(&z, &predicted, s.clone()).unwrap_or(f64::NAN);
        let gain = &cov * h.transpose() * s.try_inverse().unwrap_or_else(|| DMatrix::zeros(d, d));
        mean += &gain * (z - predicted);
        cov = (DMatrix::identity(n, n) - &gain * &h) * cov;
    }
    total
}

/// In a linear-Gaussian case (yaw known, relative-position measurements),
/// with a viewpoint-independent semantic model (α = 0), the DA marginal of
/// every two-step history equals the exact posterior ∝ p(z | β) Σ_C P(C) Π
/// N(z^sem; h_c, Σ_c). Per-parent normalisation (the printed PROPWEIGHTS)
/// fails this at step 2, where the parents' weights differ.
#[test]
fn weights_of_a_linear_gaussian_case_are_the_exact_marginal_likelihoods() -> TestResult {
    let yaw_var = 1e-14;
    let robot = Pose2::new(0.0, 0.0, 0.0);
    let robot_var = [0.5, 0.5, yaw_var];
    let objects = [
        (1, Pose2::new(3.0, 1.0, 0.4), [0.2, 0.3, 0.01]),
        (2, Pose2::new(3.5, -0.5, -0.3), [0.25, 0.2, 0.02]),
        (3, Pose2::new(5.0, 0.5, 1.0), [0.3, 0.3, 0.01]),
    ];
    let geo_sigmas = [0.4, 0.35, 0.2];
    let geo_var = geo_sigmas.map(|s| s * s);
    let motion_sigmas = [0.1, 0.15, 1e-7];
    let motion_var = motion_sigmas.map(|s| s * s);
    let model = ProbabilityGaussian::new(0.0, 3.0, "model")?;
    let options = DaOptions {
        prune_ratio: 0.0,
        ..DaOptions::default()
    };
    let mut belief = DaBelief::new(
        Arc::new(model),
        &[0.6, 0.4],
        open_camera(),
        (robot, diag(&robot_var)),
        &objects
            .iter()
            .map(|(id, p, v)| (*id, *p, diag(v)))
            .collect::<Vec<_>>(),
        options,
    )?;
    let sem = |a: f64| DVector::from_vec(vec![a, 1.0 - a]);
    let steps = [
        (
            Pose2::new(0.5, 0.0, 0.0),
            vec![
                (Pose2::new(2.3, 1.2, 0.5), sem(0.9)),
                (Pose2::new(3.1, -0.4, -0.2), sem(0.2)),
            ],
        ),
        (
            Pose2::new(0.4, 0.1, 0.0),
            vec![(Pose2::new(4.1, 0.2, 0.9), sem(0.7))],
        ),
    ];
    let mut fed = Vec::new();
    for (k, (odo, zs)) in steps.iter().enumerate() {
        let detections: Vec<Detection> = zs
            .iter()
            .map(|(z, s)| Detection {
                geometric: Geometric::RelativePose {
                    measured: *z,
                    sigmas: geo_sigmas,
                },
                semantic: Some(s.clone()),
            })
            .collect();
        belief.step(*odo, motion_sigmas, &detections, 7)?;
        fed.push((*odo, zs.clone()));
        // Every history of the steps so far, brute force.
        let histories = all_histories(
            &fed.iter().map(|(_, zs)| zs.len()).collect::<Vec<_>>(),
            &[1, 2, 3],
        );
        let mut exact: Vec<(Vec<Vec<u32>>, f64)> = Vec::new();
        for h in &histories {
            let with_objects: Vec<FedStep> = fed
                .iter()
                .zip(h)
                .map(|((o, zs), beta)| {
                    (
                        *o,
                        motion_var,
                        zs.iter().zip(beta).map(|((z, _), b)| (*z, *b)).collect(),
                    )
                })
                .collect();
            let ln_geo = exact_ln_likelihood(&robot, &robot_var, &objects, &with_objects, &geo_var);
            // Σ over the classes of the associated objects.
            let mut associated: BTreeMap<u32, Vec<DVector<f64>>> = BTreeMap::new();
            for ((_, zs), beta) in fed.iter().zip(h) {
                for ((_, s), b) in zs.iter().zip(beta) {
                    associated.entry(*b).or_default().push(s.clone());
                }
            }
            let mut ln_sem = 0.0;
            for zs in associated.values() {
                let mut per_class = Vec::new();
                for (c, prior) in [0.6f64, 0.4].iter().enumerate() {
                    let lik = model.likelihood(
                        c,
                        &crate::math::geometry::Viewpoint {
                            psi: 0.0,
                            theta: 0.0,
                        },
                    )?;
                    let mut v = prior.ln();
                    for z in zs {
                        v += ln_normal(z, &lik.mean, lik.cov.clone())?;
                    }
                    per_class.push(v);
                }
                ln_sem += crate::beliefs::pruning::log_sum_exp(&per_class);
            }
            exact.push((h.clone(), ln_geo + ln_sem));
        }
        let total =
            crate::beliefs::pruning::log_sum_exp(&exact.iter().map(|e| e.1).collect::<Vec<_>>());
        let got: BTreeMap<Vec<Vec<u32>>, f64> = belief.da_marginal().into_iter().collect();
        assert_eq!(
            got.len(),
            histories.len(),
            "step {}: every history kept",
            k + 1
        );
        for (h, ln) in &exact {
            let want = (ln - total).exp();
            let have = got.get(h).copied().unwrap_or(f64::NAN);
            assert!(
                (have - want).abs() < 1e-6,
                "step {}: history {h:?}: belief {have}, exact {want}",
                k + 1
            );
        }
    }
    Ok(())
}

/// Every sequence of injective assignments with `sizes[k]` detections at step k.
fn all_histories(sizes: &[usize], objects: &[u32]) -> Vec<Vec<Vec<u32>>> {
    let mut out = vec![Vec::new()];
    for &n in sizes {
        let step =
            injective_assignments(&vec![objects.to_vec(); n], usize::MAX).unwrap_or_default();
        out = out
            .into_iter()
            .flat_map(|h: Vec<Vec<u32>>| {
                step.iter().map(move |b| {
                    let mut h = h.clone();
                    h.push(b.clone());
                    h
                })
            })
            .collect();
    }
    out
}

fn scene_belief(
    weights: WeightIntegral,
    camera: CameraConfig,
    geo: [f64; 2],
    alpha: f64,
) -> Result<(DaBelief, Vec<Detection>)> {
    let model = ProbabilityGaussian::new(alpha, 6.0, "model")?;
    let objects = [
        (1, Pose2::new(3.0, 1.0, 0.4)),
        (2, Pose2::new(3.2, -1.0, 2.0)),
        (3, Pose2::new(-3.0, 0.3, -1.0)),
    ];
    let options = DaOptions {
        prune_ratio: 0.0,
        weights,
        ..DaOptions::default()
    };
    let belief = DaBelief::new(
        Arc::new(model),
        &[0.5, 0.5],
        camera,
        (Pose2::new(0.0, 0.0, 0.0), diag(&[0.04, 0.04, 0.0025])),
        &objects
            .iter()
            .map(|(id, p)| (*id, *p, diag(&[0.04, 0.04, 0.01])))
            .collect::<Vec<_>>(),
        options,
    )?;
    let robot = Pose2::new(0.3, 0.0, 0.0);
    let detections = [1u32, 2]
        .iter()
        .map(|id| {
            let o = objects[*id as usize - 1].1;
            let ([r, b], _, _) = crate::math::geometry::range_bearing_with_jacobians(&robot, &o);
            let vp = crate::math::geometry::Viewpoint::from_relative_pose(
                &crate::math::geometry::relative_pose(&o, &robot),
                0.0,
            );
            Ok(Detection {
                geometric: Geometric::RangeBearing {
                    measured: [r + 0.1, b - 0.05],
                    sigmas: geo,
                },
                semantic: Some(DVector::from_column_slice(&model.mean(0, vp.psi))),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((belief, detections))
}

/// Where the Monte Carlo is well conditioned (prior and likelihood of
/// similar spread), it agrees with the Laplace form on every component's
/// weight.
#[test]
fn laplace_weights_agree_with_monte_carlo() -> TestResult {
    let mut weights = Vec::new();
    for integral in [
        WeightIntegral::Laplace,
        WeightIntegral::MonteCarlo { samples: 40_000 },
    ] {
        let (mut belief, detections) = scene_belief(integral, open_camera(), [0.3, 0.15], 0.5)?;
        belief.step(
            Pose2::new(0.3, 0.0, 0.0),
            [0.05, 0.05, 0.02],
            &detections,
            11,
        )?;
        let mut w: BTreeMap<ComponentKey, f64> = BTreeMap::new();
        for c in belief.components() {
            w.insert(
                (
                    c.history.clone(),
                    c.classes.iter().map(|(a, b)| (*a, *b)).collect(),
                ),
                c.weight(),
            );
        }
        weights.push(w);
    }
    assert_eq!(weights[0].len(), 6 * 4, "6 assignments × 4 class pairs");
    let mut heaviest = 0.0f64;
    for (key, laplace) in &weights[0] {
        let mc = weights[1].get(key).copied().unwrap_or(f64::NAN);
        heaviest = heaviest.max(*laplace);
        assert!(
            (laplace - mc).abs() < 0.02,
            "{key:?}: Laplace {laplace}, Monte Carlo {mc}"
        );
    }
    assert!(
        heaviest > 0.3,
        "the test needs a dominant hypothesis: {heaviest}"
    );
    Ok(())
}

/// A hypothesis whose object is predicted outside the field of view gets
/// weight 0: object 3 is behind the robot, and with geometry made
/// uninformative only the visibility model tells it from objects 1 and 2.
#[test]
fn a_hypothesis_outside_the_field_of_view_gets_weight_zero() -> TestResult {
    let narrow = CameraConfig {
        range: 20.0,
        field_of_view_deg: 90.0,
    };
    for integral in [
        WeightIntegral::Laplace,
        WeightIntegral::MonteCarlo { samples: 2000 },
    ] {
        for (camera, expect_three) in [(narrow, false), (open_camera(), true)] {
            let (mut belief, mut detections) = scene_belief(integral, camera, [1e3, 1e3], 0.0)?;
            detections.truncate(1);
            belief.step(
                Pose2::new(0.3, 0.0, 0.0),
                [0.05, 0.05, 0.02],
                &detections,
                3,
            )?;
            let marginal = &belief.association_marginals()[0];
            let p3 = marginal.get(&3).copied().unwrap_or(0.0);
            if expect_three {
                assert!(p3 > 0.2, "{integral:?}: open camera, P(β = 3) = {p3}");
            } else if matches!(integral, WeightIntegral::MonteCarlo { .. }) {
                assert_eq!(p3, 0.0, "Monte Carlo: the indicator is 0 on every draw");
            } else {
                assert!(p3 < 1e-12, "Laplace: P(visible) ≈ 0, got {p3}");
            }
        }
    }
    Ok(())
}

/// The cap is reported, and the belief is never emptied.
#[test]
fn the_component_cap_is_reported_and_never_empties() -> TestResult {
    let (belief, detections) =
        scene_belief(WeightIntegral::Laplace, open_camera(), [0.3, 0.15], 0.5)?;
    let mut capped = belief.clone();
    capped.options.max_components = 3;
    let report = capped.step(
        Pose2::new(0.3, 0.0, 0.0),
        [0.05, 0.05, 0.02],
        &detections,
        1,
    )?;
    assert!(
        report.capped && capped.components().len() == 3,
        "{report:?}"
    );
    assert_eq!(report.branches, 6);
    assert_eq!(report.hypotheses, 24);
    let total: f64 = capped.components().iter().map(|c| c.weight()).sum();
    assert!((total - 1.0).abs() < 1e-12);
    let mut one = belief;
    one.options.prune_ratio = 1.0;
    one.step(
        Pose2::new(0.3, 0.0, 0.0),
        [0.05, 0.05, 0.02],
        &detections,
        1,
    )?;
    assert_eq!(one.components().len(), 1);
    Ok(())
}

/// Without semantics the classes are not split and stay at the prior.
#[test]
fn the_baseline_tracks_no_classes() -> TestResult {
    let (mut belief, mut detections) =
        scene_belief(WeightIntegral::Laplace, open_camera(), [0.3, 0.15], 0.5)?;
    belief.options.semantics = false;
    for d in &mut detections {
        d.semantic = None;
    }
    belief.step(
        Pose2::new(0.3, 0.0, 0.0),
        [0.05, 0.05, 0.02],
        &detections,
        1,
    )?;
    assert_eq!(belief.components().len(), 6);
    assert_eq!(belief.class_marginal(1), vec![0.5, 0.5]);
    Ok(())
}

/// A gate that leaves a detection no object is one clear error, not a
/// numerical failure, and the belief is unchanged.
#[test]
fn a_gate_that_admits_no_object_is_a_clear_error() -> TestResult {
    let (mut belief, detections) =
        scene_belief(WeightIntegral::Laplace, open_camera(), [0.3, 0.15], 0.5)?;
    belief.options.gate_sigmas = Some(1e-6);
    let err = belief
        .step(
            Pose2::new(0.3, 0.0, 0.0),
            [0.05, 0.05, 0.02],
            &detections,
            1,
        )
        .err()
        .ok_or("a gate admitting nothing must fail")?;
    assert!(
        err.to_string().contains("gate_sigmas") && !err.is_numerical(),
        "{err}"
    );
    assert_eq!((belief.step_index(), belief.components().len()), (0, 1));
    Ok(())
}
