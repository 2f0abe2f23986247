//! The AVD experiment replayed on the real Home_005_1 files
//! (`$EUSBSP_SHARED_DATA/avd-home005/`): the scene is prepared from the real
//! image_structs.mat, annotations.json and classifier summaries, then
//! replayed with the committed model models/home005-scene.

use crate::common;
use common::{prepared_scene, repo, TestResult};

use eusbsp::experiment::ReplayExperiment;
use eusbsp::experiment::StudyOverrides;
use eusbsp::worlds::ClosedLoopWorld;
use std::error::Error;
use std::path::{Path, PathBuf};

/// An experiment file in `dir` replaying `scene` with `model` for `steps` steps.
fn experiment(
    dir: &Path,
    scene: &Path,
    model: &str,
    steps: usize,
    methods: &str,
) -> Result<PathBuf, Box<dyn Error>> {
    let text = format!(
        r#"name = "replay-test"
[scene]
scene = "{}"
ground_truth = "{}"
classifier_model = {model}
start_image = "000510000010101.jpg"
noise = {{ motion_sigmas = [0.05, 0.05, 0.02], geometric_sigmas = [0.1, 0.1, 0.05] }}
prior = {{ robot_sigmas = [0.01, 0.01, 0.001], object_sigmas = [0.3, 0.3, 0.1] }}
[study]
runs = 1
seed = 3
steps = {steps}
r_max = 500.0
planner = {{ kind = "myopic", samples = 2 }}
methods = [{methods}]
"#,
        scene.display(),
        repo("data-prep/avd-home005.toml").display(),
    );
    let path = dir.join("experiment.toml");
    std::fs::write(&path, text)?;
    Ok(path)
}

fn learned_model() -> String {
    format!(
        "{{ kind = \"file\", path = \"{}\" }}",
        repo("models/home005-scene").display()
    )
}

const METHODS: &str = r#"{ kind = "jlp-bsp", reward = "r1" }, { kind = "weu-bsp" }"#;

fn overrides(out: PathBuf) -> StudyOverrides {
    StudyOverrides {
        out: Some(out),
        ..Default::default()
    }
}

#[test]
#[ignore = "needs the shared data: EUSBSP_SHARED_DATA (scripts/test sets it where ../shared/data exists)"]
fn real_the_replay_is_deterministic_and_recorded() -> TestResult {
    let dir = tempfile::tempdir()?;
    let scene = prepared_scene(dir.path())?;
    let config = experiment(dir.path(), &scene, &learned_model(), 3, METHODS)?;
    let study = ReplayExperiment::load(&config)?;
    assert_eq!(study.scene.objects.len(), 11);
    assert_eq!(study.scene.unmapped, vec![10]);
    let a = crate::common::run_closed_loop(&study, &overrides(dir.path().join("a")))?;
    let b = crate::common::run_closed_loop(&study, &overrides(dir.path().join("b")))?;
    for file in [
        "run-3.jlp-bsp-r1.measurements.jsonl",
        "run-3.weu-r2.measurements.jsonl",
        "objects.csv",
    ] {
        let (x, y) = (
            std::fs::read_to_string(a.out.join(file))?,
            std::fs::read_to_string(b.out.join(file))?,
        );
        assert!(!x.is_empty());
        assert_eq!(x, y, "{file} differs between two runs of the same seed");
    }
    for file in [
        "summary.csv",
        "msde.png",
        "trajectories-run-3.png",
        "final-probabilities-run-3.png",
    ] {
        assert!(a.out.join(file).exists(), "{file} missing");
    }
    // The robot moved along the image graph and saw objects.
    let log = std::fs::read_to_string(a.out.join("run-3.jlp-bsp-r1.measurements.jsonl"))?;
    assert_eq!(log.lines().count(), 1 + 3);
    // The recording reads back with the study's steps and final metrics.
    let summary = eusbsp::io::rrd::inspect_rrd(&a.out.join("run-3.rrd"))?;
    let json = serde_json::to_value(&summary)?;
    assert!(json["entities"]
        .as_object()
        .is_some_and(|e| e.keys().any(|k| k == "world/floor_plan")));
    // Another seed draws other noise.
    let c = crate::common::run_closed_loop(
        &study,
        &StudyOverrides {
            seed: Some(4),
            ..overrides(dir.path().join("c"))
        },
    )?;
    assert_ne!(
        std::fs::read_to_string(c.out.join("run-4.weu-r2.measurements.jsonl"))?
            .lines()
            .nth(1),
        log.lines().nth(1)
    );
    Ok(())
}

#[test]
#[ignore = "needs the shared data: EUSBSP_SHARED_DATA (scripts/test sets it where ../shared/data exists)"]
fn real_moves_follow_the_image_graph() -> TestResult {
    let dir = tempfile::tempdir()?;
    let scene = prepared_scene(dir.path())?;
    let config = experiment(dir.path(), &scene, &learned_model(), 1, METHODS)?;
    let study = ReplayExperiment::load(&config)?;
    let mut world = study.scene.replay(1)?;
    let names: Vec<String> = world.actions()?.into_iter().map(|(n, _)| n).collect();
    let file = eusbsp::io::scene_file::SceneFile::read(&scene)?;
    let expected: Vec<String> = file
        .available_moves("000510000010101.jpg")
        .ok_or("no start image")?
        .into_iter()
        .map(|(m, _)| m.to_string())
        .collect();
    assert_eq!(names, expected);
    // Twelve rotations come back to the start; each is a pure turn of ≈30°.
    let motion = world
        .actions()?
        .into_iter()
        .find(|(n, _)| n == "rotate_ccw")
        .ok_or("no rotate_ccw")?
        .1;
    assert!(
        motion.x.hypot(motion.y) < 0.1 && (motion.yaw.to_degrees() - 30.0).abs() < 10.0,
        "{motion:?}"
    );
    for _ in 0..12 {
        world.step("rotate_ccw")?;
    }
    assert_eq!(world.image(), "000510000010101.jpg");
    let err = world
        .step("jump")
        .err()
        .ok_or("an unknown move was taken")?
        .to_string();
    assert!(
        err.contains("\"jump\"") && err.contains("rotate_ccw"),
        "{err}"
    );
    Ok(())
}

#[test]
fn a_missing_scene_file_is_rejected_up_front() -> TestResult {
    let dir = tempfile::tempdir()?;
    let config = experiment(
        dir.path(),
        &dir.path().join("none.scene.json"),
        &learned_model(),
        1,
        METHODS,
    )?;
    let err = eusbsp::experiment::load(&config)
        .err()
        .ok_or("loaded without a scene")?
        .to_string();
    assert!(
        err.contains("none.scene.json")
            && err.contains("does not exist")
            && err.contains("eusbsp prep avd"),
        "{err}"
    );
    Ok(())
}

#[test]
#[ignore = "needs the shared data: EUSBSP_SHARED_DATA (scripts/test sets it where ../shared/data exists)"]
fn real_a_model_with_other_classes_is_rejected_up_front() -> TestResult {
    let dir = tempfile::tempdir()?;
    let scene = prepared_scene(dir.path())?;
    let two = r#"{ kind = "analytic", name = "sim-equal-cov" }"#;
    let config = experiment(dir.path(), &scene, two, 1, METHODS)?;
    let err = ReplayExperiment::load(&config)
        .err()
        .ok_or("a 2-class model was accepted")?
        .to_string();
    assert!(err.contains("2 classes, expected 5"), "{err}");
    // The same model with its classes renamed.
    let renamed = dir.path().join("renamed");
    std::fs::create_dir_all(&renamed)?;
    for f in ["weights.bpk", "manifest.json"] {
        std::fs::copy(repo("models/home005-scene").join(f), renamed.join(f))?;
    }
    let manifest = std::fs::read_to_string(renamed.join("manifest.json"))?;
    std::fs::write(
        renamed.join("manifest.json"),
        manifest.replace("\"packet\"", "\"parcel\""),
    )?;
    let spec = format!("{{ kind = \"file\", path = \"{}\" }}", renamed.display());
    let config = experiment(dir.path(), &scene, &spec, 1, METHODS)?;
    let err = ReplayExperiment::load(&config)
        .err()
        .ok_or("a model with other classes was accepted")?
        .to_string();
    assert!(
        err.contains("parcel") && err.contains("differ from the experiment's"),
        "{err}"
    );
    // Inference-only methods need a fixed path, which a replay has not.
    let config = experiment(
        dir.path(),
        &scene,
        &learned_model(),
        1,
        r#"{ kind = "jlp" }"#,
    )?;
    let study = ReplayExperiment::load(&config)?;
    let err = crate::common::run_closed_loop(&study, &overrides(dir.path().join("x")))
        .err()
        .ok_or("ran jlp")?
        .to_string();
    assert!(err.contains("fixed path"), "{err}");
    Ok(())
}

#[test]
#[ignore = "needs the shared data: EUSBSP_SHARED_DATA (scripts/test sets it where ../shared/data exists)"]
fn real_the_committed_model_was_fit_on_this_scene() -> TestResult {
    let dir = tempfile::tempdir()?;
    let scene = prepared_scene(dir.path())?;
    // scripts/prepare-avd-home005 --train: odd capture points, θ = 0,
    // two classes borrowed.
    let options = eusbsp::prep::avd::SceneTrainingOptions {
        cloud_size: Some(10),
        planar: true,
        hold_out_every: Some(2),
        stand_ins: vec![
            "book jacket=packet".parse()?,
            "digital clock=pop bottle".parse()?,
        ],
    };
    let set = eusbsp::prep::avd::training_set(
        &eusbsp::io::scene_file::SceneFile::read(&scene)?,
        &options,
    )?;
    assert!(set.samples.iter().all(|s| s.viewpoint.theta == 0.0));
    let csv = dir.path().join("home005-train.csv");
    set.write_csv(&csv)?;
    let manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(repo(
        "models/home005-scene/manifest.json",
    ))?)?;
    let hash = eusbsp::models::learned::store::data_hash(&std::fs::read(&csv)?);
    assert_eq!(
        manifest["data"]["hash"].as_str(),
        Some(hash.as_str()),
        "models/home005-scene was not trained on this training set: rerun scripts/prepare-avd-home005 --train"
    );
    Ok(())
}
