//! The cost of recording: a 20-step closed loop of the default planning
//! study (nine objects) with and without a Rerun recording to a file, for
//! JLP-BSP (R2) with the study's own planner (MCTS, 200 simulations) and
//! with a myopic planner (a cheap decision, so recording weighs the most).
//! One whole closed loop per iteration; the recording is opened, written and
//! renamed into place inside the timed part.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use eusbsp::experiment::closed_loop::config::MethodEntry;
use eusbsp::experiment::{closed_loop, ExperimentConfig, MethodSpec};
use eusbsp::planning::search::DEFAULT_TIE;
use eusbsp::planning::Planner;
use eusbsp::viz::record::{Recorder, RecordingTarget};
use eusbsp::worlds::sim::{simulate, Simulation};

fn recording(c: &mut Criterion) {
    let mut group = c.benchmark_group("recording");
    group.sample_size(10);
    let dir = tempfile::tempdir().expect("temporary folder");
    for (label, planner) in [
        ("mcts-200", None),
        (
            "myopic",
            Some(Planner::Myopic {
                samples: 3,
                tie: DEFAULT_TIE,
            }),
        ),
    ] {
        let mut config = ExperimentConfig::embedded_study().expect("the embedded study");
        if let Some(p) = planner {
            config.study.planner = p;
        }
        let method = MethodSpec::from(MethodEntry::JlpBsp {
            reward: eusbsp::planning::RewardSpec::R2,
            planner: None,
        });
        let header = simulate(&config.world, 1).expect("simulate").header;
        let names = [method.name()];
        group.bench_function(BenchmarkId::new("no-rrd", label), |b| {
            b.iter(|| {
                let mut world = Simulation::new(&config.world, 1).expect("world");
                closed_loop(&config.study, &mut world, &method, 1, &mut ()).expect("closed loop")
            })
        });
        let target = RecordingTarget::File(dir.path().join("bench-{seed}.rrd"));
        group.bench_function(BenchmarkId::new("rrd", label), |b| {
            b.iter(|| {
                let mut recorder = Recorder::open(&target, "bench", 1, &header, &names)
                    .expect("open")
                    .expect("a file target records");
                let mut world = Simulation::new(&config.world, 1).expect("world");
                let run = closed_loop(&config.study, &mut world, &method, 1, &mut recorder)
                    .expect("closed loop");
                recorder.finish().expect("finish");
                run
            })
        });
    }
    group.finish();
}

criterion_group!(benches, recording);
criterion_main!(benches);
