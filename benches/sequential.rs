//! Fig. 5.9a as a benchmark: one step of the sequential classifier (Ch. 5)
//! on the simulated scenario's fourth image, AP (10³ old points × 10 new
//! vectors, then 10⁴ × 10) against SS at N_ss ∈ {50, 100, 200, 400}.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use eusbsp::beliefs::sequential::{ImageEvidence, SequentialBelief, SequentialMethod};
use eusbsp::math::simplex::dirichlet::Dirichlet;
use eusbsp::models::DirichletClassifierModel;
use rand::SeedableRng;
use std::hint::black_box;

fn images(rng: &mut rand::rngs::StdRng) -> Vec<ImageEvidence> {
    let law = Dirichlet::new(vec![6.0, 8.0, 6.0]).expect("valid α");
    [100, 10, 10, 10, 10]
        .iter()
        .map(|&n| {
            let cloud: Vec<Vec<f64>> = (0..n).map(|_| law.sample(rng)).collect();
            ImageEvidence {
                single: cloud[0].clone(),
                cloud,
            }
        })
        .collect()
}

fn step(c: &mut Criterion) {
    let model = DirichletClassifierModel::new(&[
        vec![6.0, 1.0, 1.0],
        vec![2.0, 7.0, 2.0],
        vec![1.0, 1.5, 2.0],
    ])
    .expect("valid θ");
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let images = images(&mut rng);
    let prior = [1.0 / 3.0; 3];
    let mut group = c.benchmark_group("sequential_step");
    let mut methods = vec![SequentialMethod::AllPairs {
        max_points: 10_000_000,
    }];
    methods.extend([50, 100, 200, 400].map(|samples| SequentialMethod::SubSampled { samples }));
    for method in methods {
        for before in [2usize, 3] {
            // The belief after `before` images, then one more image timed.
            let mut belief = SequentialBelief::new(method, &model, &prior).expect("belief");
            for image in &images[..before] {
                belief.update(image, &mut rng).expect("update");
            }
            group.bench_with_input(
                BenchmarkId::new(method.name(), format!("image{}", before + 1)),
                &belief,
                |b, belief| {
                    b.iter_batched(
                        || belief.clone(),
                        |mut next| {
                            next.update(black_box(&images[before]), &mut rng)
                                .expect("update");
                            next
                        },
                        criterion::BatchSize::LargeInput,
                    )
                },
            );
        }
    }
    group.finish();
}

criterion_group!(benches, step);
criterion_main!(benches);
