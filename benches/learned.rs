//! Query time of a learned classifier uncertainty model — what planning
//! pays per predicted observation: h_c and Σ_c for all m = 5 classes at one
//! viewpoint, from the (ψ, θ) grid (the path `likelihood` takes) and from
//! the networks themselves (hidden [32, 32], tanh, as `eusbsp train`'s
//! default), against the analytic m-class model. A short training run on a
//! simulated m = 5 set gives the weights; the query cost does not depend on
//! their values.

use criterion::{criterion_group, criterion_main, Criterion};
use eusbsp::math::geometry::Viewpoint;
use eusbsp::models::learned::TrainingConfig;
use eusbsp::models::training_set::{simulate, ViewpointLayout};
use eusbsp::models::{ClassifierUncertaintyModel, SimMClass};
use eusbsp_train::train_to_folder;
use rand::SeedableRng;
use std::hint::black_box;

fn query(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("temporary folder");
    let truth = SimMClass::new(5).expect("m = 5");
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let classes = (0..5).map(|c| format!("class-{c}")).collect();
    let layout = ViewpointLayout::Random {
        count: 100,
        theta_max: 0.5,
    };
    let set = simulate(&truth, classes, layout, 10, &mut rng).expect("simulate");
    let data = dir.path().join("d.csv");
    set.write_csv(&data).expect("write");
    let config = TrainingConfig {
        max_epochs: 2,
        ..Default::default()
    };
    let model = train_to_folder(
        &data,
        &config,
        &dir.path().join("m"),
        &indicatif::ProgressBar::hidden(),
    )
    .expect("train")
    .0;
    let viewpoints: Vec<Viewpoint> = (0..64)
        .map(|i| Viewpoint {
            psi: -3.1 + 0.097 * i as f64,
            theta: 0.004 * i as f64,
        })
        .collect();
    let mut group = c.benchmark_group("model-query-5-classes");
    let mut k = 0;
    let mut next = || {
        k = (k + 1) % viewpoints.len();
        viewpoints[k]
    };
    group.bench_function("learned-grid", |b| {
        b.iter(|| {
            let vp = next();
            for class in 0..5 {
                black_box(model.likelihood(class, &vp).expect("query"));
            }
        })
    });
    group.bench_function("learned-networks", |b| {
        b.iter(|| {
            let vp = next();
            for class in 0..5 {
                black_box(model.likelihood_exact(class, &vp).expect("query"));
            }
        })
    });
    group.bench_function("analytic-sim-mclass", |b| {
        b.iter(|| {
            let vp = next();
            for class in 0..5 {
                black_box(truth.likelihood(class, &vp).expect("query"));
            }
        })
    });
    group.finish();
}

criterion_group!(benches, query);
criterion_main!(benches);
