//! Benchmarks of the logistic-Gaussian expectations (6.78)–(6.79) that
//! reporting and planning evaluate: H(λ), E(λ) and Cov(λ) at m = 3, 5, 10,
//! largest eigenvalue of Σ 1, 10 and 100, at the planning tolerance (1e-4)
//! and the reporting tolerance (1e-6). Σ = λ_max·(0.8 I + 0.2·11ᵀ)/(0.8 +
//! 0.2(m − 1)): one eigenvalue λ_max along 1, the others 0.8/(0.8 + 0.2(m − 1))
//! of it; μ = [0.5, −0.2, 1, −1.5, …].

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use eusbsp::math::simplex::lg::{Accuracy, LogisticGaussian};
use nalgebra::DMatrix;
use std::hint::black_box;
use std::time::Duration;

fn lg(m: usize, largest: f64) -> LogisticGaussian {
    let d = m - 1;
    let base = [0.5, -0.2, 1.0, -1.5];
    let mean: Vec<f64> = (0..d).map(|i| base[i % 4]).collect();
    let scale = largest / (0.8 + 0.2 * d as f64);
    let cov = DMatrix::from_fn(d, d, |i, j| scale * (0.2 + if i == j { 0.8 } else { 0.0 }));
    LogisticGaussian::new(mean, cov).expect("valid LG")
}

#[derive(Clone, Copy)]
enum Quantity {
    Entropy,
    Mean,
    Covariance,
}

/// Planning's work limit for the 1e-4 cases, reporting's for 1e-6.
fn evaluate(lg: &LogisticGaussian, quantity: Quantity, tolerance: f64) -> f64 {
    let lg = lg.clone();
    let limit = if tolerance >= 1e-4 {
        Accuracy::PLANNING
    } else {
        Accuracy::REPORTING
    };
    let accuracy = Accuracy { tolerance, ..limit };
    match quantity {
        Quantity::Entropy => lg.entropy(accuracy).value,
        Quantity::Mean => lg.expected_lambda(accuracy).value[0],
        Quantity::Covariance => lg.moments(accuracy).value.1[(0, 0)],
    }
}

fn expectations(c: &mut Criterion) {
    for (name, quantity) in [
        ("lg_entropy", Quantity::Entropy),
        ("lg_mean", Quantity::Mean),
        ("lg_covariance", Quantity::Covariance),
    ] {
        let mut group = c.benchmark_group(name);
        group
            .sample_size(10)
            .warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(2));
        for m in [3usize, 5, 10] {
            for largest in [1.0, 10.0, 100.0] {
                for tolerance in [1e-4, 1e-6] {
                    let dist = lg(m, largest);
                    group.bench_with_input(
                        BenchmarkId::new(format!("m{m}-tol{tolerance:e}"), format!("eig{largest}")),
                        &dist,
                        |b, d| b.iter(|| evaluate(black_box(d), quantity, tolerance)),
                    );
                }
            }
        }
        group.finish();
    }
}

criterion_group!(benches, expectations);
criterion_main!(benches);
