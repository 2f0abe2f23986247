//! One step of a robot of Ch. 4 (its local, distributed and double-counting
//! beliefs) on the simulated scenario of experiments/multirobot-sim.toml,
//! taken at step 30, against the number of robots (the slots it fuses) and
//! the number of realizations (the cap, with nothing pruned by ratio); and
//! the messages: the size of robot 1's stack (JSON) at each step of a run,
//! printed, and the time to encode and decode it.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use eusbsp::experiment::multirobot::{
    team, team_step, MultiRobotExperiment, MultiRobotWorld, RobotOutput,
};
use eusbsp::transport::{decode, encode, Envelope, MessageKey, MESSAGE_VERSION};
use std::hint::black_box;
use std::path::Path;

const AT_STEP: usize = 30;

fn experiment(robots: usize, cap: usize, prune_ratio: f64) -> MultiRobotExperiment {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/multirobot-sim.toml");
    let mut e = MultiRobotExperiment::load(&path).expect("the study file loads");
    if let MultiRobotWorld::Simulated(w) = &mut e.world {
        w.robots.truncate(robots);
    }
    e.study.belief.max_components = cap;
    e.study.belief.prune_ratio = prune_ratio;
    e
}

fn step(c: &mut Criterion) {
    let mut group = c.benchmark_group("multirobot_step");
    group.sample_size(10);
    for (robots, cap, ratio) in [
        (1, 256, 1e-3),
        (2, 256, 1e-3),
        (3, 256, 1e-3),
        (3, 16, 0.0),
        (3, 64, 0.0),
        (3, 256, 0.0),
    ] {
        let e = experiment(robots, cap, ratio);
        let scenario = e.scenario(1).expect("scenario");
        let mut team_now = team(&e, &scenario).expect("team");
        let mut outputs = vec![RobotOutput::default(); team_now.len()];
        for k in 1..AT_STEP {
            team_step(&e, &scenario, &mut team_now, k, 1, false, &mut outputs).expect("step");
        }
        let r = &team_now[0];
        let realizations: Vec<usize> = r.beliefs().iter().map(|b| b.num_components()).collect();
        eprintln!(
            "robots {robots}, cap {cap}, ratio {ratio}: realizations (local, distributed, double counting) {realizations:?}"
        );
        let next = &scenario.robots[0].steps[AT_STEP - 1];
        group.bench_with_input(
            BenchmarkId::new(format!("robots-{robots}-ratio-{ratio}"), cap),
            &(),
            |b, _| b.iter(|| black_box(r.clone().step(next).expect("step"))),
        );
    }
    group.finish();
}

fn messages(c: &mut Criterion) {
    let e = experiment(3, 256, 1e-3);
    let scenario = e.scenario(1).expect("scenario");
    let mut robots = team(&e, &scenario).expect("team");
    let mut outputs = vec![RobotOutput::default(); robots.len()];
    let mut sizes = Vec::new();
    // Signed as every message is (the tag's cost is in the timings).
    let key = MessageKey::derived(b"bench", 1);
    for k in 1..=scenario.num_steps() {
        team_step(&e, &scenario, &mut robots, k, 1, false, &mut outputs).expect("step");
        let envelope = Envelope {
            version: MESSAGE_VERSION,
            run: "bench".into(),
            sender: 1,
            step: k as u32,
            stack: robots[0].stack().clone(),
        };
        sizes.push((
            k,
            encode(&envelope, &key).expect("encode").len(),
            envelope.stack.num_realizations(),
        ));
    }
    for (k, bytes, realizations) in sizes.iter().filter(|(k, _, _)| k % 10 == 0 || *k == 1) {
        eprintln!(
            "message of robot 1 after step {k}: {bytes} bytes, {realizations} slot realizations"
        );
    }
    let max = sizes.iter().map(|s| s.1).max().unwrap_or(0);
    eprintln!("largest message: {max} bytes");
    let envelope = Envelope {
        version: MESSAGE_VERSION,
        run: "bench".into(),
        sender: 1,
        step: 60,
        stack: robots[0].stack().clone(),
    };
    let bytes = encode(&envelope, &key).expect("encode");
    let mut group = c.benchmark_group("multirobot_message");
    group.sample_size(20);
    group.bench_function("encode", |b| {
        b.iter(|| black_box(encode(&envelope, &key).expect("encode")))
    });
    group.bench_function("decode", |b| {
        b.iter(|| black_box(decode(&bytes, 1 << 30, "bench", &key).expect("decode")))
    });
    group.finish();
}

criterion_group!(benches, step, messages);
criterion_main!(benches);
