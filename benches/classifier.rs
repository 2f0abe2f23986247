//! Classification throughput of the MC-dropout classifier on the committed
//! ONNX fixture (tests/fixtures/classifier/split.toml, |W| = 10, 64×64
//! input): crops per second, and the split design (trunk once per crop,
//! head for all |W| masks in one batch) against |W| full passes per crop.
//! Needs ORT_DYLIB_PATH (`export ORT_DYLIB_PATH=$(scripts/onnxruntime)`).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use eusbsp::prep::classifier::{ClassifierConfig, MonteCarloClassifier};
use std::hint::black_box;
use std::path::Path;

fn throughput(c: &mut Criterion) {
    if std::env::var_os("ORT_DYLIB_PATH").is_none() {
        eprintln!("skipped: set ORT_DYLIB_PATH=$(scripts/onnxruntime) to benchmark the classifier");
        return;
    }
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/classifier/split.toml");
    let config = ClassifierConfig::read(&spec).expect("fixture spec");
    let mut classifier = MonteCarloClassifier::load(&config).expect("fixture classifier");
    // Crops of a detection-sized box (120×90 with the margin), resized to 64×64.
    let crops: Vec<image::RgbImage> = (0..16u32)
        .map(|k| {
            image::RgbImage::from_fn(120, 90, |x, y| {
                image::Rgb([(x * 2 + k) as u8, (y * 3) as u8, (x ^ y) as u8])
            })
        })
        .collect();
    let input = classifier.input_tensor(&crops[0]);

    let mut group = c.benchmark_group("classify |W|=10");
    group.throughput(Throughput::Elements(1));
    group.bench_function("split: trunk once, head batched (1 crop)", |b| {
        b.iter(|| {
            classifier
                .classify_tensors(black_box(&input), 1)
                .expect("classify")
        })
    });
    group.bench_function("10 full passes (1 crop)", |b| {
        b.iter(|| {
            classifier
                .classify_full_passes(black_box(&input))
                .expect("classify")
        })
    });
    group.bench_function("preprocessing alone (1 crop)", |b| {
        b.iter(|| classifier.input_tensor(black_box(&crops[0])))
    });
    let inputs: Vec<f32> = crops
        .iter()
        .flat_map(|c| classifier.input_tensor(c))
        .collect();
    group.throughput(Throughput::Elements(crops.len() as u64));
    group.bench_function("split, 16 preprocessed crops", |b| {
        b.iter(|| {
            classifier
                .classify_tensors(black_box(&inputs), crops.len())
                .expect("classify")
        })
    });
    group.bench_function("split, 16 crops with preprocessing", |b| {
        b.iter(|| classifier.classify(black_box(&crops)).expect("classify"))
    });
    group.finish();
}

criterion_group!(benches, throughput);
criterion_main!(benches);
