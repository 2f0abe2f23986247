//! JLP inference per step on simulated logs: 5, 15 and 50 objects, m = 2
//! and m = 5, 40 steps, in both belief forms. Criterion times a whole run;
//! the time per step is that divided by 40.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use eusbsp::infer::{infer_jlp, BeliefForm, JlpOptions};
use eusbsp::world::{simulate, ExperimentConfig};
use std::path::Path;

fn study(objects: u32, m: usize) -> ExperimentConfig {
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
         start = [-5.0, 0.0, 0.0]\ntrajectory = [\"forward*40\"]\n\
         [world.random_objects]\ncount = {objects}\nx_range = [-3.0, 40.0]\ny_range = [-6.0, 6.0]\n",
        classes.join(", ")
    );
    ExperimentConfig::from_toml(&text, Path::new("bench.toml")).expect("valid bench config")
}

fn inference(c: &mut Criterion) {
    let mut group = c.benchmark_group("jlp_40_steps");
    group.sample_size(10);
    for m in [2usize, 5] {
        for objects in [5u32, 15, 50] {
            let log = simulate(&study(objects, m), 1).expect("simulate");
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

criterion_group!(benches, inference);
criterion_main!(benches);
