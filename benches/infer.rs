//! JLP inference per step on simulated logs.
//!
//! `jlp_40_steps`: 5, 15 and 50 objects, m = 2 and m = 5, 40 steps, in both
//! belief forms. The objects share one 43 m stretch, so the number seen per
//! step grows with their count (about 1, 2.5 and 8). Criterion times a
//! whole run; the time per step is that divided by 40.
//!
//! `methods`: JLP (latest form) beside WEU and MH(10) on the same logs (5
//! and 15 objects, m = 2 and m = 5, 40 steps), for the ratios of their
//! per-step costs; JLP also with its reports to 1e-4 within 2¹⁴ evaluations
//! (`study.report_accuracy`) instead of the default 1e-6 within 2¹⁸.
//!
//! `jlp_growth`: the latest form along a corridor whose length grows with
//! the number of objects at the density of the 5-object run (one object per
//! 8.6 m, one step per metre), so each step sees a bounded number of them
//! while the belief holds all of them. Throughput is in steps.
//!
//! `jlp_classes`: cost against the number of classes, m = 2, 3, 5, 10, 20
//! (`sim-mclass` beyond 2), 5 objects, the first 10 steps of the 40-step
//! corridor: JLP (latest form) with its reports at the default accuracy
//! and at 1e-4 within 2¹⁴ (at m = 20 only that), beside WEU.
//!
//! `jlp_never_seen`: the 5-object log (m = 2, 40 steps) whose prior also
//! lists 0 to 2 000 objects that are never seen (issue 32: the latest form
//! was cubic in them, 3.8 s at 500 and over 60 s at 2 000).

use criterion::measurement::WallTime;
use criterion::{criterion_group, criterion_main, BenchmarkGroup, BenchmarkId, Criterion};
use eusbsp::beliefs::hybrid::HybridOptions;
use eusbsp::beliefs::infer::{infer_hybrid, infer_jlp, BeliefForm, HybridMethod, JlpOptions};
use eusbsp::experiment::ExperimentConfig;
use eusbsp::io::measurement_log::{MeasurementLog, ObjectPrior};
use eusbsp::math::simplex::lg::Accuracy;
use eusbsp::worlds::sim::simulate;
use std::path::Path;

fn study(objects: u32, m: usize) -> ExperimentConfig {
    corridor(objects, m, 43.0, 40)
}

fn corridor(objects: u32, m: usize, length: f64, steps: usize) -> ExperimentConfig {
    let classes: Vec<String> = (0..m).map(|c| format!("\"class-{c}\"")).collect();
    let model = if m == 2 {
        "{ kind = \"analytic\", name = \"sim-equal-cov\" }".to_string()
    } else {
        format!("{{ kind = \"analytic\", name = \"sim-mclass\", m = {m} }}")
    };
    let text = format!(
        "name = \"bench\"\n[world]\nclasses = [{}]\nclassifier_model = {model}\ncloud_size = 10\n\
         noise = {{ motion_sigmas = [0.05, 0.05, 0.01], geometric_sigmas = [0.1, 0.1, 0.02] }}\n\
         prior = {{ robot_sigmas = [0.01, 0.01, 0.001], object_sigmas = [1.0, 1.0, 0.1] }}\n\
         start = [-5.0, 0.0, 0.0]\ntrajectory = [\"forward*{steps}\"]\n\
         [world.random_objects]\ncount = {objects}\nx_range = [-3.0, {end}]\ny_range = [-6.0, 6.0]\n",
        classes.join(", "),
        end = length - 3.0
    );
    ExperimentConfig::from_toml(&text, Path::new("bench.toml")).expect("valid bench config")
}

fn inference(c: &mut Criterion) {
    let mut group = c.benchmark_group("jlp_40_steps");
    group.sample_size(10);
    for m in [2usize, 5] {
        for objects in [5u32, 15, 50] {
            let log = simulate(&study(objects, m).world, 1).expect("simulate");
            for (form, name) in [
                (BeliefForm::Latest, "latest"),
                (BeliefForm::Smoothing, "smoothing"),
            ] {
                if form == BeliefForm::Smoothing && objects == 50 {
                    continue;
                }
                let options = JlpOptions {
                    form,
                    ..JlpOptions::default()
                };
                group.bench_with_input(
                    BenchmarkId::new(format!("{name}-m{m}"), objects),
                    &log,
                    |b, log| b.iter(|| infer_jlp(log, &options).expect("inference")),
                );
            }
        }
    }
    group.finish();
}

/// JLP in the latest form, its reports to `accuracy`.
fn latest(accuracy: Accuracy) -> JlpOptions {
    JlpOptions {
        form: BeliefForm::Latest,
        accuracy,
        ..JlpOptions::default()
    }
}

/// Times JLP over `log` with `options`.
fn bench_jlp(
    group: &mut BenchmarkGroup<'_, WallTime>,
    id: BenchmarkId,
    log: &MeasurementLog,
    options: JlpOptions,
) {
    group.bench_with_input(id, log, |b, log| {
        b.iter(|| infer_jlp(log, &options).expect("inference"))
    });
}

fn growth(c: &mut Criterion) {
    let mut group = c.benchmark_group("jlp_growth");
    group.sample_size(10);
    for objects in [5u32, 15, 50, 100] {
        let length = 8.6 * objects as f64;
        let steps = length.round() as usize;
        let log = simulate(&corridor(objects, 2, length, steps).world, 1).expect("simulate");
        group.throughput(criterion::Throughput::Elements(steps as u64));
        bench_jlp(
            &mut group,
            BenchmarkId::new("latest-m2", objects),
            &log,
            latest(Accuracy::REPORTING),
        );
    }
    group.finish();
}

fn classes(c: &mut Criterion) {
    let mut group = c.benchmark_group("jlp_classes");
    group.sample_size(10);
    for m in [2usize, 3, 5, 10, 20] {
        let log = simulate(&corridor(5, m, 43.0, 10).world, 1).expect("simulate");
        for (accuracy, name) in [
            (Accuracy::REPORTING, "jlp-latest"),
            (Accuracy::PLANNING, "jlp-latest-report-1e-4"),
        ] {
            // At m = 20 the default reports take about a minute a run
            // (criterion's warm-up): left out.
            if m == 20 && accuracy == Accuracy::REPORTING {
                continue;
            }
            bench_jlp(
                &mut group,
                BenchmarkId::new(name, m),
                &log,
                latest(accuracy),
            );
        }
        group.bench_with_input(BenchmarkId::new("weu", m), &log, |b, log| {
            b.iter(|| {
                infer_hybrid(log, HybridMethod::Weu, &HybridOptions::default()).expect("inference")
            })
        });
    }
    group.finish();
}

fn never_seen(c: &mut Criterion) {
    let mut group = c.benchmark_group("jlp_never_seen");
    group.sample_size(10);
    for unseen in [0u32, 100, 500, 2000] {
        let mut log = simulate(&study(5, 2).world, 1).expect("simulate");
        // Far from the corridor, so never in view.
        log.header
            .prior
            .objects
            .extend((0..unseen).map(|i| ObjectPrior {
                id: 10_000 + i,
                mean: [f64::from(i), 500.0, 0.0],
                sigmas: [1.0, 1.0, 0.1],
            }));
        bench_jlp(
            &mut group,
            BenchmarkId::new("latest-m2", unseen),
            &log,
            latest(Accuracy::REPORTING),
        );
    }
    group.finish();
}

fn methods(c: &mut Criterion) {
    let mut group = c.benchmark_group("methods_40_steps");
    group.sample_size(10);
    let hybrid = HybridOptions::default();
    for m in [2usize, 5] {
        for objects in [5u32, 15] {
            let log = simulate(&study(objects, m).world, 1).expect("simulate");
            let id = |name: &str| BenchmarkId::new(format!("{name}-m{m}"), objects);
            bench_jlp(
                &mut group,
                id("jlp-latest"),
                &log,
                latest(Accuracy::REPORTING),
            );
            // The same with reports to 1e-4 (`study.report_accuracy`).
            let coarse = latest(Accuracy::PLANNING);
            bench_jlp(&mut group, id("jlp-latest-report-1e-4"), &log, coarse);
            for method in [HybridMethod::Weu, HybridMethod::Mh { beliefs: 10 }] {
                group.bench_with_input(id(&method.name()), &log, |b, log| {
                    b.iter(|| infer_hybrid(log, method, &hybrid).expect("inference"))
                });
            }
        }
    }
    group.finish();
}

criterion_group!(benches, inference, growth, classes, never_seen, methods);
criterion_main!(benches);
