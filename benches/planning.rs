//! Time per planning decision from a belief 6 steps into the five-object
//! study (5 objects, motion primitives of 5 actions): JLP-BSP with MCTS of
//! horizon L = 10 at 1 000 and 10 000 simulations (each simulation rolls
//! out to depth 10), m = 2 and m = 5, over R1; WEU (R2) and MH-BSP (10
//! beliefs, R1) at 1 000. One decision per iteration.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use eusbsp::beliefs::infer::{BeliefForm, HybridInference, HybridMethod, JlpInference, JlpOptions};
use eusbsp::experiment::ExperimentConfig;
use eusbsp::models::ClassifierModelSpec;
use eusbsp::planning::search::DEFAULT_TIE;
use eusbsp::planning::{
    decide, HybridContext, HybridPrediction, JlpContext, JlpPrediction, Planner, PredictionContext,
    RewardSpec,
};
use eusbsp::worlds::sim::{simulate, ActionSet, MotionPrimitives};
use rand::SeedableRng;
use std::sync::Arc;

fn study(m: usize) -> ExperimentConfig {
    let mut config = ExperimentConfig::embedded_default().expect("the embedded study");
    config.world.cloud_size = 10;
    if m != 2 {
        config.world.classes = (0..m).map(|c| format!("class-{c}")).collect();
        config.world.classifier_model = ClassifierModelSpec::Analytic {
            name: "sim-mclass".into(),
            m: Some(m),
        };
    }
    config.world.validate().expect("valid bench config");
    config
}

fn mcts(simulations: usize) -> Planner {
    Planner::Mcts {
        horizon: 10,
        samples: 3,
        simulations,
        exploration: std::f64::consts::SQRT_2,
        tie: DEFAULT_TIE,
    }
}

fn planning(c: &mut Criterion) {
    let mut group = c.benchmark_group("decision");
    group.sample_size(10);
    let actions = MotionPrimitives::default();
    let motions: Vec<_> = actions
        .names()
        .iter()
        .map(|n| actions.motion(n).expect("primitive"))
        .collect();
    for m in [2usize, 5] {
        let config = study(m);
        let log = simulate(&config.world, 3).expect("simulate");
        let objects: Vec<u32> = log.header.prior.objects.iter().map(|o| o.id).collect();
        let options = JlpOptions {
            form: BeliefForm::Latest,
            ..JlpOptions::default()
        };
        let mut jlp = JlpInference::new(&log.header, &options).expect("jlp");
        for step in &log.steps[..6] {
            jlp.step(step).expect("step");
        }
        let context = JlpContext::of(
            &jlp,
            &log.header.noise,
            config.world.camera,
            options.epsilon,
            2,
        );
        let (llambda0, llambda0_cov) = (context.llambda0.clone(), context.llambda0_cov.clone());
        let root = JlpPrediction::current(&jlp, 6, objects.clone(), Arc::new(context))
            .expect("latest form");
        let r1 = RewardSpec::R1.build(500.0);
        let budgets: &[usize] = if m == 2 { &[1000, 10_000] } else { &[1000] };
        for &simulations in budgets {
            group.bench_with_input(
                BenchmarkId::new(format!("jlp-bsp-r1-m{m}"), simulations),
                &simulations,
                |b, &n| {
                    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
                    b.iter(|| {
                        decide(&root, &motions, r1.as_ref(), &mcts(n), &mut rng).expect("decide")
                    })
                },
            );
        }
        if m != 2 {
            continue;
        }
        for (method, reward, name) in [
            (HybridMethod::Weu, RewardSpec::R2, "weu-r2"),
            (
                HybridMethod::Mh { beliefs: 10 },
                RewardSpec::R1,
                "mh-bsp-r1",
            ),
        ] {
            let mut hybrid =
                HybridInference::new(&log.header, method, &Default::default()).expect("hybrid");
            for step in &log.steps[..6] {
                hybrid.step(step).expect("step");
            }
            let root = HybridPrediction {
                beliefs: hybrid.beliefs().to_vec(),
                objects: objects.clone(),
                context: Arc::new(HybridContext {
                    shared: PredictionContext::new(
                        jlp.model().clone(),
                        config.world.camera,
                        &log.header.noise,
                        llambda0.clone(),
                        llambda0_cov.clone(),
                    ),
                    cloud_size: config.world.cloud_size,
                }),
            };
            let reward = reward.build(500.0);
            group.bench_with_input(
                BenchmarkId::new(format!("{name}-m{m}"), 1000),
                &1000,
                |b, &n| {
                    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
                    b.iter(|| {
                        decide(&root, &motions, reward.as_ref(), &mcts(n), &mut rng)
                            .expect("decide")
                    })
                },
            );
        }
    }
    group.finish();
}

criterion_group!(benches, planning);
criterion_main!(benches);
