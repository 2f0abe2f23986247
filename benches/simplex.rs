//! Benchmarks of the simplex mathematics that planning evaluates millions of
//! times: the logistic-Gaussian entropy (6.78) by quadrature for m = 2, 3, 5
//! at Σ = I and Σ = 100·I, and the Dirichlet maximum-likelihood fit (6.100).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use eusbsp::math::simplex::dirichlet::{Dirichlet, FitOptions};
use eusbsp::math::simplex::lg::LogisticGaussian;
use nalgebra::DMatrix;
use rand::SeedableRng;
use std::hint::black_box;

fn lg(m: usize, variance: f64) -> LogisticGaussian {
    let d = m - 1;
    let mean: Vec<f64> = (0..d).map(|i| 0.5 - 0.3 * i as f64).collect();
    LogisticGaussian::new(mean, DMatrix::identity(d, d) * variance).expect("valid LG")
}

fn entropy(c: &mut Criterion) {
    let mut group = c.benchmark_group("lg_entropy");
    for m in [2usize, 3, 5] {
        for variance in [1.0, 100.0] {
            let dist = lg(m, variance);
            group.bench_with_input(
                BenchmarkId::new(format!("m{m}"), format!("var{variance}")),
                &dist,
                |b, d| b.iter(|| black_box(d).entropy()),
            );
        }
    }
    // The fast mode for planning.
    for m in [3usize, 5] {
        let dist = lg(m, 1.0).for_planning();
        group.bench_with_input(
            BenchmarkId::new(format!("m{m}-planning"), "var1"),
            &dist,
            |b, d| b.iter(|| black_box(d).entropy()),
        );
    }
    group.finish();
}

fn dirichlet_fit(c: &mut Criterion) {
    let truth = Dirichlet::new(vec![2.0, 5.0, 0.7, 1.5, 3.0]).expect("valid α");
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let cloud: Vec<Vec<f64>> = (0..1000).map(|_| truth.sample(&mut rng)).collect();
    let options = FitOptions::default();
    c.bench_function("dirichlet_fit_1000x5", |b| {
        b.iter(|| Dirichlet::fit_mle(black_box(&cloud), &options).expect("fit"))
    });
}

criterion_group!(benches, entropy, dirichlet_fit);
criterion_main!(benches);
