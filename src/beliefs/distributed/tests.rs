//! The distributed belief against the centralised one: a single estimator
//! given every measurement once, built here from the factors directly.

use super::*;
use crate::graph::factors::{world_offset, WorldOffset};
use crate::graph::{Factor, Key};
use crate::math::geometry::{relative_pose, Pose2, Viewpoint};
use crate::models::{ProbabilityGaussian, Profile};
use crate::TestResult;
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use std::collections::BTreeMap;
use std::sync::Arc;

const OBJECTS: [(u32, [f64; 3]); 5] = [
    (1, [2.0, 3.0, 0.4]),
    (2, [5.0, -1.0, -2.0]),
    (3, [8.0, 2.0, 2.9]),
    (4, [11.0, -2.0, 1.0]),
    (5, [6.0, 5.0, -0.7]),
];

fn diag(v: [f64; 3]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&DVector::from_column_slice(&v))
}

/// The data of one robot: true start, per step the odometry and the
/// observations of `sees(step)` (noisy, seeded).
#[derive(Clone)]
struct RobotData {
    start: Pose2,
    steps: Vec<RobotStep>,
    /// The true pose after each step.
    truth: Vec<Pose2>,
}

fn simulate(
    start: Pose2,
    motion: Pose2,
    sees: &dyn Fn(u32) -> Vec<u32>,
    steps: u32,
    models: &RobotModels,
    classes: &BTreeMap<u32, usize>,
    seed: u64,
) -> Result<RobotData, Box<dyn std::error::Error>> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let noisy = |p: Pose2, s: [f64; 3], rng: &mut rand::rngs::StdRng| -> Pose2 {
        let n = |sd: f64, rng: &mut rand::rngs::StdRng| {
            Normal::new(0.0, sd).map(|d| d.sample(rng)).unwrap_or(0.0)
        };
        Pose2::new(p.x + n(s[0], rng), p.y + n(s[1], rng), p.yaw + n(s[2], rng))
    };
    let frame_of = |a: &Pose2, b: &Pose2| match models.frame {
        MeasurementFrame::Body => a.between(b),
        MeasurementFrame::World => world_offset(a, b),
    };
    let mut truth = start;
    let mut out = Vec::new();
    let mut poses = Vec::new();
    for k in 1..=steps {
        let next = match models.frame {
            MeasurementFrame::Body => truth.compose(&motion),
            MeasurementFrame::World => Pose2::new(
                truth.x + motion.x,
                truth.y + motion.y,
                truth.yaw + motion.yaw,
            ),
        };
        let odometry = noisy(frame_of(&truth, &next), models.motion_sigmas, &mut rng);
        truth = next;
        poses.push(truth);
        let mut observations = Vec::new();
        for o in sees(k) {
            let (_, p) = OBJECTS.iter().find(|(id, _)| *id == o).ok_or("object")?;
            let object = Pose2::new(p[0], p[1], p[2]);
            let geometric = noisy(frame_of(&truth, &object), models.geometric_sigmas, &mut rng);
            let vp = Viewpoint::from_relative_pose(&relative_pose(&object, &truth), 0.0);
            let lik = models.semantic.likelihood(classes[&o], &vp)?;
            let chol = lik.cov.cholesky().ok_or("Σ")?;
            let z = DVector::from_fn(lik.mean.len(), |_, _| {
                Normal::new(0.0, 1.0)
                    .map(|d| d.sample(&mut rng))
                    .unwrap_or(0.0)
            });
            observations.push(Observation {
                object: o,
                geometric,
                semantic: &lik.mean + chol.l() * z,
            });
        }
        out.push(RobotStep {
            odometry,
            observations,
        });
    }
    Ok(RobotData {
        start,
        steps: out,
        truth: poses,
    })
}

/// Runs the robots in lock step; after each step k, robot a receives b's
/// stack for every pair of `contacts(k)` (both ways).
fn run(
    robots: &mut [RobotBeliefs],
    data: &[RobotData],
    contacts: &dyn Fn(u32) -> Vec<(usize, usize)>,
    steps: u32,
) -> TestResult {
    for k in 1..=steps {
        for (r, d) in robots.iter_mut().zip(data) {
            r.step(&d.steps[(k - 1) as usize])?;
        }
        let sent: Vec<Stack> = robots.iter().map(|r| r.stack().clone()).collect();
        for (a, b) in contacts(k) {
            robots[a].receive(&sent[b]);
            robots[b].receive(&sent[a]);
        }
    }
    Ok(())
}

/// The centralised belief: robot i's data up to step `upto[i]` (robot 0
/// is the one compared; its latest pose kept), every factor once, every
/// other robot pose integrated out.
fn centralised(
    models: &RobotModels,
    prior_cov: &DMatrix<f64>,
    data: &[RobotData],
    upto: &[u32],
) -> Result<PoseInformation, Box<dyn std::error::Error>> {
    let mut info = PoseInformation::new();
    let key = |r: usize, k: u32| Key::Robot(1000 * r as u32 + k);
    let (om, oc) = &models.object_prior;
    for (r, d) in data.iter().enumerate() {
        info.add_block(key(r, 0), d.start)?;
        info.add_prior(key(r, 0), &d.start, prior_cov)?;
        let mut at = d.start;
        for k in 1..=upto[r] {
            let step = &d.steps[(k - 1) as usize];
            at = Pose2::new(
                at.x + step.odometry.x,
                at.y + step.odometry.y,
                at.yaw + step.odometry.yaw,
            );
            info.add_block(key(r, k), at)?;
            let f = WorldOffset::new(
                key(r, k - 1),
                key(r, k),
                step.odometry,
                models.motion_sigmas,
            );
            info.add_linearized(f.keys(), &f.linearize(&info.values())?)?;
            for o in &step.observations {
                let ok = Key::Object(o.object);
                if !info.contains(ok) {
                    // Linearised where the measurement puts it (as the
                    // beliefs do), so no wrapped yaw residual jumps.
                    let near = Pose2::new(
                        at.x + o.geometric.x,
                        at.y + o.geometric.y,
                        at.yaw + o.geometric.yaw,
                    );
                    info.add_block(ok, near)?;
                    info.add_prior(ok, om, oc)?;
                }
                let f = WorldOffset::new(key(r, k), ok, o.geometric, models.geometric_sigmas);
                info.add_linearized(f.keys(), &f.linearize(&info.values())?)?;
            }
        }
    }
    let keep: Vec<Key> = info
        .keys()
        .iter()
        .copied()
        .filter(|k| matches!(k, Key::Object(_)) || *k == key(0, upto[0]))
        .collect();
    Ok(info.marginal(&keep)?)
}

/// |Λ_a − Λ_b| and |mean_a − mean_b| (max entries, relative to the
/// largest), matched block by block; robot keys compared as one.
fn compare(
    a: &(Vec<Key>, DMatrix<f64>, Vec<Pose2>),
    b: &PoseInformation,
) -> Result<(f64, f64), Box<dyn std::error::Error>> {
    let mean_b = b.mean()?;
    let map = |k: &Key| -> Option<usize> {
        match k {
            Key::Robot(_) => b.keys().iter().position(|x| matches!(x, Key::Robot(_))),
            _ => b.index(*k),
        }
    };
    if a.0.len() != b.keys().len() {
        return Err(format!("{} blocks against {}", a.0.len(), b.keys().len()).into());
    }
    let (mut d_info, mut d_mean) = (0.0f64, 0.0f64);
    let scale = b.info().amax().max(1.0);
    for (i, ki) in a.0.iter().enumerate() {
        let bi = map(ki).ok_or("key missing")?;
        let local = a.2[i].local(&mean_b[bi]);
        d_mean = d_mean.max(local.iter().fold(0.0, |m: f64, v| m.max(v.abs())));
        for (j, kj) in a.0.iter().enumerate() {
            let bj = map(kj).ok_or("key missing")?;
            for r in 0..3 {
                for c in 0..3 {
                    let d =
                        (a.1[(3 * i + r, 3 * j + c)] - b.info()[(3 * bi + r, 3 * bj + c)]).abs();
                    d_info = d_info.max(d / scale);
                }
            }
        }
    }
    Ok((d_info, d_mean))
}

fn linear_models() -> Result<RobotModels, Box<dyn std::error::Error>> {
    // α = 0: the semantic factors do not touch the poses.
    Ok(RobotModels {
        semantic: Arc::new(ProbabilityGaussian::new(0.0, 1.5, "model")?),
        class_prior: vec![0.5, 0.5],
        object_prior: (Pose2::new(0.0, 0.0, 0.0), diag([100.0, 100.0, 4.0])),
        motion_sigmas: [0.1, 0.1, 0.05],
        geometric_sigmas: [0.3, 0.3, 0.1],
        frame: MeasurementFrame::World,
    })
}

fn classes() -> BTreeMap<u32, usize> {
    OBJECTS
        .iter()
        .map(|(id, _)| (*id, (*id as usize) % 2))
        .collect()
}

fn robots(
    n: usize,
    models: &Arc<RobotModels>,
    data: &[RobotData],
    prior_cov: &DMatrix<f64>,
    options: DistributedOptions,
) -> Result<Vec<RobotBeliefs>, Box<dyn std::error::Error>> {
    (0..n)
        .map(|r| {
            RobotBeliefs::new(
                r as u32 + 1,
                &Fusion::ALL,
                models.clone(),
                (data[r].start, prior_cov.clone()),
                options,
            )
            .map_err(Into::into)
        })
        .collect()
}

fn exact_options() -> DistributedOptions {
    DistributedOptions {
        prune_ratio: 0.0,
        max_components: 10_000,
        ..DistributedOptions::default()
    }
}

/// Two robots in contact at every step: robot 1's distributed belief is the
/// centralised one over its own data and robot 2's up to the step before
/// (the one-step lag), to 1e-9; double counting is not.
#[test]
fn two_robots_exchanging_repeatedly_equal_the_centralised_belief() -> TestResult {
    let models = linear_models()?;
    let prior_cov = diag([0.01, 0.01, 0.001]);
    let steps = 6;
    let d1 = simulate(
        Pose2::new(0.0, 0.0, 0.0),
        Pose2::new(1.0, 0.1, 0.02),
        &|k| if k % 2 == 0 { vec![1, 2] } else { vec![2] },
        steps,
        &models,
        &classes(),
        1,
    )?;
    let d2 = simulate(
        Pose2::new(10.0, 0.0, 3.0),
        Pose2::new(-1.0, 0.2, -0.01),
        &|k| if k < 4 { vec![3, 4] } else { vec![2, 3] },
        steps,
        &models,
        &classes(),
        2,
    )?;
    let data = [d1, d2];
    let models = Arc::new(models);
    let mut rs = robots(2, &models, &data, &prior_cov, exact_options())?;
    run(&mut rs, &data, &|_| vec![(0, 1)], steps)?;
    let reference = centralised(&models, &prior_cov, &data, &[steps, steps - 1])?;
    let distributed = rs[0]
        .belief(Fusion::Distributed)
        .ok_or("belief")?
        .heaviest()?;
    let (d_info, d_mean) = compare(&distributed, &reference)?;
    eprintln!("distributed vs centralised: Λ {d_info:.1e}, mean {d_mean:.1e}");
    assert!(d_info < 1e-9 && d_mean < 1e-9, "Λ {d_info}, mean {d_mean}");
    let doubled = rs[0]
        .belief(Fusion::DoubleCounting)
        .ok_or("belief")?
        .heaviest()?;
    let (dc_info, _) = compare(&doubled, &reference)?;
    eprintln!("double counting vs centralised: Λ {dc_info:.1e}");
    assert!(dc_info > 1e-3, "double counting should differ: {dc_info}");
    let local = rs[0].belief(Fusion::Local).ok_or("belief")?;
    assert!(local.objects().len() < distributed.0.len() - 1);
    Ok(())
}

/// r1 ↔ r2 and r2 ↔ r3 in contact, r1 and r3 never: r3 counts r1's data
/// once, through r2's stack (stamps k − 1 from r2, k − 2 from r1).
#[test]
fn relaying_through_a_third_robot_counts_data_once() -> TestResult {
    let models = linear_models()?;
    let prior_cov = diag([0.01, 0.01, 0.001]);
    let steps = 5;
    let start = |x: f64| Pose2::new(x, 0.0, 0.0);
    let motion = Pose2::new(0.5, 0.0, 0.0);
    let classes = classes();
    let data = [
        simulate(
            start(0.0),
            motion,
            &|_| vec![1],
            steps,
            &models,
            &classes,
            3,
        )?,
        simulate(
            start(4.0),
            motion,
            &|_| vec![2, 3],
            steps,
            &models,
            &classes,
            4,
        )?,
        simulate(
            start(8.0),
            motion,
            &|_| vec![3, 4],
            steps,
            &models,
            &classes,
            5,
        )?,
    ];
    // Robot 3 (index 2) is compared: put its data first for the reference.
    let models = Arc::new(models);
    let mut rs = robots(3, &models, &data, &prior_cov, exact_options())?;
    run(&mut rs, &data, &|_| vec![(0, 1), (1, 2)], steps)?;
    assert_eq!(
        rs[2].stack().stamps(),
        BTreeMap::from([(1, steps - 1), (2, steps), (3, steps)])
    );
    let ordered = [data[2].clone(), data[1].clone(), data[0].clone()];
    let reference = centralised(
        &models,
        &prior_cov,
        &ordered,
        &[steps, steps - 1, steps - 2],
    )?;
    let distributed = rs[2]
        .belief(Fusion::Distributed)
        .ok_or("belief")?
        .heaviest()?;
    let (d_info, d_mean) = compare(&distributed, &reference)?;
    eprintln!("relayed vs centralised: Λ {d_info:.1e}, mean {d_mean:.1e}");
    assert!(d_info < 1e-9 && d_mean < 1e-9, "Λ {d_info}, mean {d_mean}");
    let doubled = rs[2]
        .belief(Fusion::DoubleCounting)
        .ok_or("belief")?
        .heaviest()?;
    assert!(compare(&doubled, &reference)?.0 > 1e-3);
    Ok(())
}

/// Known poses (tiny noise): robot 1's distributed class weights equal the
/// brute-force posterior P(C) Π N(z; h_c(ψ), Σ) over every measurement of
/// both robots counted once, to 3e-4 in ln w (what the ψ error of poses
/// known to ~1e-5 gives over 14 measurements); double counting does not.
#[test]
fn class_weights_equal_the_centralised_posterior_with_known_poses() -> TestResult {
    let semantic = ProbabilityGaussian::new(0.25, 1.5, "model")?.with_profile(Profile::Sine);
    let models = RobotModels {
        semantic: Arc::new(semantic),
        class_prior: vec![0.6, 0.4],
        object_prior: (Pose2::new(0.0, 0.0, 0.0), diag([100.0, 100.0, 4.0])),
        motion_sigmas: [1e-5, 1e-5, 1e-5],
        geometric_sigmas: [1e-5, 1e-5, 1e-5],
        frame: MeasurementFrame::Body,
    };
    let prior_cov = diag([1e-10, 1e-10, 1e-10]);
    let steps = 4;
    let classes = classes();
    let data = [
        simulate(
            Pose2::new(0.0, 0.0, 0.3),
            Pose2::new(0.8, 0.0, 0.1),
            &|_| vec![1, 2],
            steps,
            &models,
            &classes,
            6,
        )?,
        simulate(
            Pose2::new(9.0, 1.0, 2.5),
            Pose2::new(0.6, 0.0, -0.1),
            &|_| vec![2, 3],
            steps,
            &models,
            &classes,
            7,
        )?,
    ];
    let models = Arc::new(models);
    let mut rs = robots(2, &models, &data, &prior_cov, exact_options())?;
    run(&mut rs, &data, &|_| vec![(0, 1)], steps)?;
    // Brute force over the 8 realizations of objects 1, 2, 3.
    let true_poses: Vec<Vec<(Pose2, &RobotStep)>> = data
        .iter()
        .zip([steps, steps - 1])
        .map(|(d, upto)| {
            (0..upto as usize)
                .map(|k| (d.truth[k], &d.steps[k]))
                .collect()
        })
        .collect();
    let mut ln_post = BTreeMap::new();
    for code in 0..8usize {
        let c: BTreeMap<u32, usize> = (1..=3).map(|o| (o, (code >> (o - 1)) & 1)).collect();
        let mut ln = c.values().map(|k| models.class_prior[*k].ln()).sum::<f64>();
        for poses in &true_poses {
            for (x, step) in poses {
                for o in &step.observations {
                    let (_, p) = OBJECTS
                        .iter()
                        .find(|(id, _)| *id == o.object)
                        .ok_or("object")?;
                    let object = Pose2::new(p[0], p[1], p[2]);
                    let vp = Viewpoint::from_relative_pose(&relative_pose(&object, x), 0.0);
                    let lik = models.semantic.likelihood(c[&o.object], &vp)?;
                    ln += crate::beliefs::semantic::ln_normal(&o.semantic, &lik.mean, lik.cov)?;
                }
            }
        }
        ln_post.insert(c.into_iter().collect::<Vec<_>>(), ln);
    }
    let total =
        crate::beliefs::pruning::log_sum_exp(&ln_post.values().copied().collect::<Vec<_>>());
    let expected: BTreeMap<_, f64> = ln_post
        .into_iter()
        .map(|(k, v)| (k, (v - total).exp()))
        .collect();
    type Weights = BTreeMap<Vec<(u32, usize)>, f64>;
    let weights = |f: Fusion| -> Result<Weights, Box<dyn std::error::Error>> {
        Ok(rs[0]
            .belief(f)
            .ok_or("belief")?
            .realizations()
            .into_iter()
            .map(|(w, c)| (c.into_iter().collect(), w))
            .collect())
    };
    // Largest |ln w − ln w_expected| over the realizations.
    let ln_error = |w: &BTreeMap<Vec<(u32, usize)>, f64>| {
        expected
            .iter()
            .map(|(k, p)| (w.get(k).copied().unwrap_or(0.0).ln() - p.ln()).abs())
            .fold(0.0, f64::max)
    };
    let distributed = weights(Fusion::Distributed)?;
    assert_eq!(distributed.len(), 8);
    let (err, err_dc) = (
        ln_error(&distributed),
        ln_error(&weights(Fusion::DoubleCounting)?),
    );
    eprintln!(
        "class weights, largest ln error: distributed {err:.1e}, double counting {err_dc:.1e}"
    );
    assert!(err < 3e-4, "distributed weights off by {err} in ln");
    assert!(err_dc > 0.1, "double counting should differ: {err_dc}");
    Ok(())
}

/// Multiplying a factor in and dividing it out restores the belief; moving
/// the point keeps mean and covariance; marginals match covariance blocks;
/// the wire form round-trips bit for bit and a corrupt one is refused.
#[test]
fn information_algebra_is_exact() -> TestResult {
    let mut a = PoseInformation::new();
    let keys = [Key::Robot(0), Key::Object(1), Key::Object(2)];
    for (i, k) in keys.iter().enumerate() {
        a.add_block(*k, Pose2::new(i as f64, 1.0, 3.0))?;
        a.add_prior(
            *k,
            &Pose2::new(0.5 * i as f64, 0.0, -3.0),
            &diag([1.0, 2.0, 0.5]),
        )?;
    }
    let f = WorldOffset::new(keys[0], keys[1], Pose2::new(1.0, 1.0, 0.2), [0.3, 0.3, 0.1]);
    a.add_linearized(f.keys(), &f.linearize(&a.values())?)?;
    let mut b = PoseInformation::new();
    b.add_block(keys[1], Pose2::new(1.2, 0.9, -3.1))?;
    b.add_prior(keys[1], &Pose2::new(1.0, 1.0, 3.1), &diag([0.5, 0.5, 0.2]))?;
    let mut c = a.clone();
    c.absorb(&b, 1.0)?;
    c.absorb(&b, -1.0)?;
    assert!((c.info() - a.info()).amax() < 1e-12 && (c.gradient() - a.gradient()).amax() < 1e-12);
    let cov = a.covariance(&keys)?;
    let mean = a.mean()?;
    let mut moved = a.clone();
    moved.move_to(&[
        Pose2::new(3.0, 0.0, 1.0),
        Pose2::new(-1.0, 2.0, 0.0),
        Pose2::new(0.0, 0.0, -2.0),
    ])?;
    let moved_mean = moved.mean()?;
    for (p, q) in mean.iter().zip(&moved_mean) {
        assert!(p.local(q).iter().all(|v| v.abs() < 1e-12));
    }
    assert!((moved.covariance(&keys)? - &cov).amax() < 1e-12);
    let marginal = a.marginal(&[keys[2], keys[0]])?;
    let sub = a.covariance(&[keys[0], keys[2]])?;
    assert!((marginal.covariance(&[keys[0], keys[2]])? - sub).amax() < 1e-12);
    let json = serde_json::to_string(&a)?;
    let back: PoseInformation = serde_json::from_str(&json)?;
    assert_eq!(back, a);
    let truncated = json.replacen("\"info_upper\":[", "\"info_upper\":[1.0,", 1);
    assert!(serde_json::from_str::<PoseInformation>(&truncated).is_err());
    Ok(())
}

/// Stacks keep the newest slot per robot and never take one for their own robot.
#[test]
fn stacks_keep_the_newest_slot() {
    let slot = |robot, stamp| Slot {
        robot,
        stamp,
        objects: vec![],
        realizations: vec![],
    };
    let mut a = Stack::new();
    a.set(slot(1, 5));
    a.set(slot(2, 3));
    let mut b = Stack::new();
    b.set(slot(1, 9));
    b.set(slot(2, 2));
    b.set(slot(3, 1));
    assert_eq!(a.merge_except(&b, 1), 1);
    assert_eq!(a.stamps(), BTreeMap::from([(1, 5), (2, 3), (3, 1)]));
}
