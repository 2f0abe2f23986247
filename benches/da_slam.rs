//! One step of the DA-aware belief (Ch. 3, Alg. 3.1) against the number of
//! components it starts from and of detections it brings: the aliased
//! six-object world of experiments/da-slam-aliased.toml, Laplace weights,
//! with semantics; parents made ambiguous on purpose (geometry of a first
//! step with uninformative range–bearing noise), nothing pruned, so the
//! step weighs parents × 6!/(6 − n)! × 2^new hypotheses.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use eusbsp::beliefs::da::{DaBelief, DaOptions, Detection, Geometric};
use eusbsp::math::camera::CameraConfig;
use eusbsp::math::geometry::{range_bearing_with_jacobians, relative_pose, Pose2, Viewpoint};
use eusbsp::models::ProbabilityGaussian;
use nalgebra::{DMatrix, DVector};
use std::hint::black_box;
use std::sync::Arc;

const OBJECTS: [(u32, [f64; 3]); 6] = [
    (1, [4.0, 2.0, 0.0]),
    (2, [5.5, -1.0, 2.1]),
    (3, [7.0, 1.2, -2.1]),
    (4, [14.0, 2.0, 1.2]),
    (5, [15.5, -1.0, -0.9]),
    (6, [17.0, 1.2, 2.8]),
];

fn detections(robot: &Pose2, ids: &[u32], sigmas: [f64; 2]) -> Vec<Detection> {
    let model = ProbabilityGaussian::default();
    ids.iter()
        .map(|id| {
            let o = Pose2::from(OBJECTS[*id as usize - 1].1);
            let ([r, b], _, _) = range_bearing_with_jacobians(robot, &o);
            let vp = Viewpoint::from_relative_pose(&relative_pose(&o, robot), 0.0);
            Detection {
                geometric: Geometric::RangeBearing {
                    measured: [r, b],
                    sigmas,
                },
                semantic: Some(DVector::from_column_slice(&model.mean(0, vp.psi))),
            }
        })
        .collect()
}

fn step(c: &mut Criterion) {
    let diag = |v: [f64; 3]| DMatrix::from_diagonal(&DVector::from_column_slice(&v));
    let options = DaOptions {
        prune_ratio: 0.0,
        ..DaOptions::default()
    };
    let camera = CameraConfig {
        range: 1e3,
        field_of_view_deg: 360.0,
    };
    let objects: Vec<(u32, Pose2, DMatrix<f64>)> = OBJECTS
        .iter()
        .map(|(id, p)| (*id, Pose2::from(*p), diag([0.05, 0.05, 5e-4])))
        .collect();
    let start = Pose2::new(0.0, 0.0, 0.0);
    let mut group = c.benchmark_group("da_step");
    group.sample_size(10);
    let motion = Pose2::new(0.6, 0.0, 0.0);
    for parents_from in [0usize, 1] {
        let mut belief = DaBelief::new(
            Arc::new(ProbabilityGaussian::default()),
            &[0.5, 0.5],
            camera,
            (start, diag([100.0, 100.0, 0.04])),
            &objects,
            options,
        )
        .expect("valid belief");
        // A first step with `parents_from` uninformative detections.
        let first: Vec<u32> = [1u32][..parents_from].to_vec();
        belief
            .step(
                motion,
                [0.03, 0.03, 0.016],
                &detections(&motion, &first, [1e3, 1e3]),
                1,
            )
            .expect("first step");
        let parents = belief.components().len();
        let robot = motion.compose(&motion);
        for n in 1..=3usize {
            let ids: Vec<u32> = (1..=n as u32).collect();
            let z = detections(&robot, &ids, [0.316, 0.224]);
            group.bench_with_input(
                BenchmarkId::new(format!("{parents}-components"), format!("{n}-detections")),
                &z,
                |b, z| {
                    b.iter(|| {
                        let mut next = belief.clone();
                        let report = next
                            .step(motion, [0.03, 0.03, 0.016], black_box(z), 2)
                            .expect("step");
                        black_box(report.hypotheses)
                    })
                },
            );
        }
    }
    group.finish();
}

criterion_group!(benches, step);
criterion_main!(benches);
