//! The MC-dropout classifier on the committed ONNX fixture
//! (tests/fixtures/classifier/, written by scripts/make-classifier-fixture.py
//! with numpy's forward pass in reference.json). ONNX Runtime is loaded from
//! ORT_DYLIB_PATH, which scripts/test sets up.

use crate::common;
use common::TestResult;

use eusbsp::prep::classifier::{
    candidate_probabilities, ClassifierConfig, MonteCarloClassifier, Output,
};
use std::error::Error;
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/classifier")
        .join(name)
}

/// The fixture input x[c, i, j] = sin(0.1 (c + 1) i) cos(0.07 j).
fn formula_input() -> Vec<f32> {
    let mut x = Vec::with_capacity(3 * 64 * 64);
    for c in 0..3 {
        for i in 0..64 {
            for j in 0..64 {
                x.push(((0.1 * (c + 1) as f64 * i as f64).sin() * (0.07 * j as f64).cos()) as f32);
            }
        }
    }
    x
}

struct Reference {
    masks: Vec<Vec<Vec<f32>>>,
    logits: Vec<Vec<f32>>,
}

fn reference() -> Result<Reference, Box<dyn Error>> {
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture("reference.json"))?)?;
    let floats = |v: &serde_json::Value| -> Vec<f32> {
        v.as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|x| x.as_f64())
                    .map(|x| x as f32)
                    .collect()
            })
            .unwrap_or_default()
    };
    let members = json["members"].as_array().ok_or("no members")?;
    Ok(Reference {
        masks: members
            .iter()
            .map(|m| vec![floats(&m["mask_fc1"]), floats(&m["mask_fc2"])])
            .collect(),
        logits: members.iter().map(|m| floats(&m["logits"])).collect(),
    })
}

fn load(name: &str) -> Result<MonteCarloClassifier, Box<dyn Error>> {
    Ok(MonteCarloClassifier::load(&ClassifierConfig::read(
        &fixture(name),
    )?)?)
}

fn max_diff(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
        .fold(0.0, f64::max)
}

#[test]
#[ignore = "needs ONNX Runtime: ORT_DYLIB_PATH (scripts/test installs it)"]
fn split_model_matches_numpy_with_the_same_masks() -> TestResult {
    common::require_onnxruntime();
    let r = reference()?;
    let mut classifier = load("split.toml")?;
    assert_eq!(classifier.realizations(), 10);
    classifier.set_masks(r.masks.clone())?;
    let cloud = classifier.classify_tensors(&formula_input(), 1)?.remove(0);
    let candidates = [3, 7, 1, 10, 5];
    let want: Vec<Vec<f64>> = r
        .logits
        .iter()
        .map(|l| candidate_probabilities(l, &candidates, Output::Logits))
        .collect();
    assert!(max_diff(&cloud, &want) < 1e-5, "{cloud:?} vs {want:?}");
    for g in &cloud {
        assert!((g.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
    // The realizations differ (the masks matter).
    assert!(max_diff(&cloud[..1], &cloud[1..2]) > 1e-3);
    Ok(())
}

#[test]
#[ignore = "needs ONNX Runtime: ORT_DYLIB_PATH (scripts/test installs it)"]
fn ensemble_equals_split_model_with_the_members_masks() -> TestResult {
    common::require_onnxruntime();
    let r = reference()?;
    let mut ensemble = load("ensemble.toml")?;
    let mut split = load("split.toml")?;
    split.set_masks(r.masks)?;
    let x = formula_input();
    let a = ensemble.classify_tensors(&x, 1)?.remove(0);
    let b = split.classify_tensors(&x, 1)?.remove(0);
    assert_eq!(a.len(), 3);
    assert!(max_diff(&a, &b) < 1e-5);
    Ok(())
}

#[test]
#[ignore = "needs ONNX Runtime: ORT_DYLIB_PATH (scripts/test installs it)"]
fn trunk_once_equals_full_passes_and_batches_are_per_crop() -> TestResult {
    common::require_onnxruntime();
    let mut classifier = load("split.toml")?;
    let x = formula_input();
    let y: Vec<f32> = x.iter().map(|v| 0.5 - v).collect();
    let both: Vec<f32> = x.iter().chain(&y).copied().collect();
    let batched = classifier.classify_tensors(&both, 2)?;
    let full_x = classifier.classify_full_passes(&x)?;
    let full_y = classifier.classify_full_passes(&y)?;
    assert_eq!(batched[0].len(), 10);
    assert!(max_diff(&batched[0], &full_x) < 1e-5);
    assert!(max_diff(&batched[1], &full_y) < 1e-5);
    assert!(max_diff(&batched[0], &batched[1]) > 1e-3);
    Ok(())
}

#[test]
#[ignore = "needs ONNX Runtime: ORT_DYLIB_PATH (scripts/test installs it)"]
fn the_same_seed_gives_the_same_realizations_across_loads() -> TestResult {
    common::require_onnxruntime();
    let a = load("split.toml")?;
    let b = load("split.toml")?;
    assert_eq!(a.masks(), b.masks());
    let mut config = ClassifierConfig::read(&fixture("split.toml"))?;
    if let eusbsp::prep::classifier::Networks::Split { seed, .. } = &mut config.networks {
        *seed = 1;
    }
    let c = MonteCarloClassifier::load(&config)?;
    assert_ne!(a.masks(), c.masks());
    Ok(())
}

#[test]
#[ignore = "needs ONNX Runtime: ORT_DYLIB_PATH (scripts/test installs it)"]
fn crops_are_classified_through_preprocessing() -> TestResult {
    common::require_onnxruntime();
    let mut classifier = load("split.toml")?;
    let img = image::RgbImage::from_fn(200, 120, |x, y| {
        image::Rgb([(x % 256) as u8, (y * 2) as u8, 90])
    });
    let crop = eusbsp::prep::classifier::crop(&img, [20, 10, 120, 90], 0.1).ok_or("no crop")?;
    let clouds = classifier.classify(&[crop.clone(), crop])?;
    assert_eq!(clouds.len(), 2);
    assert_eq!(clouds[0], clouds[1]);
    assert!(clouds[0]
        .iter()
        .all(|g| g.len() == 5 && g.iter().all(|p| *p > 0.0)));
    Ok(())
}

#[test]
#[ignore = "needs ONNX Runtime: ORT_DYLIB_PATH (scripts/test installs it)"]
fn a_candidate_beyond_the_outputs_is_rejected_naming_the_model() -> TestResult {
    common::require_onnxruntime();
    for name in ["split.toml", "ensemble.toml"] {
        let mut config = ClassifierConfig::read(&fixture(name))?;
        config.candidates = vec![3, 12];
        let err = MonteCarloClassifier::load(&config)
            .err()
            .ok_or("a candidate index of 12 with 12 outputs was accepted")?
            .to_string();
        assert!(
            err.contains(".onnx")
                && err.contains("12 entries")
                && err.contains("candidate class 1"),
            "{err}"
        );
    }
    Ok(())
}

#[test]
#[ignore = "needs ONNX Runtime: ORT_DYLIB_PATH (scripts/test installs it)"]
fn bad_specs_and_missing_models_name_the_file() -> TestResult {
    let dir = tempfile::tempdir()?;
    let spec = dir.path().join("c.toml");
    std::fs::write(&spec, "kind = \"split\"\ntrunk = \"t.onnx\"\n")?;
    let err = ClassifierConfig::read(&spec)
        .err()
        .ok_or("accepted")?
        .to_string();
    assert!(err.contains("c.toml"), "{err}");
    // Dropout 0 would make every realization the same network.
    common::edited_toml(&fixture("split.toml"), &spec, |t| {
        common::set(t, "dropout", 0.0)
    })?;
    let err = ClassifierConfig::read(&spec)
        .err()
        .ok_or("dropout 0 accepted")?
        .to_string();
    assert!(
        err.contains("c.toml") && err.contains("0 < dropout < 1"),
        "{err}"
    );
    common::require_onnxruntime();
    let mut config = ClassifierConfig::read(&fixture("split.toml"))?;
    if let eusbsp::prep::classifier::Networks::Split { trunk, .. } = &mut config.networks {
        *trunk = dir.path().join("missing.onnx");
    }
    let err = MonteCarloClassifier::load(&config)
        .err()
        .ok_or("accepted")?
        .to_string();
    assert!(err.contains("missing.onnx"), "{err}");
    Ok(())
}

#[test]
fn the_shipped_vgg16_spec_reads() -> TestResult {
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("data-prep/classifier-vgg16.toml");
    let config = ClassifierConfig::read(&spec)?;
    assert_eq!(config.candidates, vec![921, 692, 737, 530, 804]);
    let eusbsp::prep::classifier::Networks::Split {
        trunk,
        realizations,
        ..
    } = &config.networks
    else {
        return Err("the VGG16 spec is not a split model".into());
    };
    assert!(
        trunk.ends_with("data-prep/vgg16/trunk.onnx"),
        "{}",
        trunk.display()
    );
    assert_eq!(*realizations, 10);
    Ok(())
}
