//! Benchmark of the Dirichlet maximum-likelihood fit (6.100) that MH runs per
//! object and step (the logistic-Gaussian expectations are in
//! `lg_expectations.rs`).

use criterion::{criterion_group, criterion_main, Criterion};
use eusbsp::math::simplex::dirichlet::{Dirichlet, FitOptions};
use rand::SeedableRng;
use std::hint::black_box;

fn dirichlet_fit(c: &mut Criterion) {
    let truth = Dirichlet::new(vec![2.0, 5.0, 0.7, 1.5, 3.0]).expect("valid α");
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let cloud: Vec<Vec<f64>> = (0..1000).map(|_| truth.sample(&mut rng)).collect();
    let options = FitOptions::default();
    c.bench_function("dirichlet_fit_1000x5", |b| {
        b.iter(|| Dirichlet::fit_mle(black_box(&cloud), &options).expect("fit"))
    });
}

criterion_group!(benches, dirichlet_fit);
criterion_main!(benches);
