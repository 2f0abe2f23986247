//! Helpers shared by the integration tests (the modules of `tests/it/`;
//! not every module uses every helper).
#![allow(dead_code)]

pub mod mutate;

use std::path::{Path, PathBuf};

/// The result of a test that returns errors with `?`.
pub type TestResult = Result<(), Box<dyn std::error::Error>>;

/// A path inside the repository.
pub fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// `$EUSBSP_SHARED_DATA/<sub>` (the shared real data). The tests that read
/// it are `#[ignore = "needs the shared data…"]` and named `real_*`:
/// `scripts/test` runs them where the data is and says it skips them where it
/// is not, so a test that runs without its data fails here, loudly.
pub fn shared_data(sub: &str) -> PathBuf {
    match std::env::var_os("EUSBSP_SHARED_DATA") {
        Some(p) => PathBuf::from(p).join(sub),
        None => panic!(
            "this test needs the shared data: set EUSBSP_SHARED_DATA to the shared/data folder \
             (scripts/test does where ../shared/data exists)"
        ),
    }
}

/// Fails unless ONNX Runtime is named (`ORT_DYLIB_PATH`); the tests that
/// need it are `#[ignore = "needs ONNX Runtime…"]`, and `scripts/test`,
/// which installs it, runs them.
pub fn require_onnxruntime() {
    assert!(
        std::env::var_os("ORT_DYLIB_PATH").is_some(),
        "this test needs ONNX Runtime: set ORT_DYLIB_PATH to libonnxruntime.so (scripts/test installs it)"
    );
}

/// A TOML file read as data, with `edit` applied to it, written to `to`: a
/// test's variant of a fixture config, built by setting fields (a key that
/// is not in the fixture fails the test rather than doing nothing).
pub fn edited_toml(
    from: &Path,
    to: &Path,
    edit: impl FnOnce(&mut toml::Table),
) -> Result<(), Box<dyn std::error::Error>> {
    let mut table: toml::Table = toml::from_str(&std::fs::read_to_string(from)?)?;
    edit(&mut table);
    std::fs::write(to, toml::to_string(&table)?)?;
    Ok(())
}

/// Sets `key` of `table`, which must already hold it.
pub fn set(table: &mut toml::Table, key: &str, value: impl Into<toml::Value>) {
    let slot = table
        .get_mut(key)
        .unwrap_or_else(|| panic!("the fixture has no key {key:?}"));
    *slot = value.into();
}

/// Prepares Home_005_1 (the shared data) into `dir`.
pub fn prepared_scene(dir: &Path) -> Result<PathBuf, Box<dyn std::error::Error>> {
    use eusbsp::prep::avd::{prepare, AvdOptions, ClassifierSource, PositionSource, SceneConfig};
    let scene_dir = shared_data("avd-home005");
    let options = AvdOptions {
        scene_dir: scene_dir.clone(),
        config: SceneConfig::read(&repo("data-prep/avd-home005.toml"))?,
        classifier: ClassifierSource::Summaries(scene_dir.join("classification_data_vgg.json")),
        positions: PositionSource::Bearings,
        cameras: None,
        fusion_floor: 0.25,
    };
    let path = dir.join("Home_005_1.scene.json");
    prepare(&options)?.write(&path)?;
    Ok(path)
}

/// Points a study's `[scene]` table at a prepared scene file, the repository's
/// ground truth and the scene model (a study file's paths are relative to it).
pub fn use_prepared_scene(scene_table: &mut toml::Table, scene: &Path) {
    set(scene_table, "scene", scene.display().to_string());
    set(
        scene_table,
        "ground_truth",
        repo("data-prep/avd-home005.toml").display().to_string(),
    );
    let mut model = toml::Table::new();
    model.insert("kind".into(), "file".into());
    model.insert(
        "path".into(),
        repo("models/home005-scene").display().to_string().into(),
    );
    set(scene_table, "classifier_model", model);
}

/// A CSV file as its header and rows.
pub type CsvTable = (Vec<String>, Vec<Vec<String>>);

/// A CSV file without its timing columns (any whose name holds "seconds"),
/// which differ between otherwise identical runs.
pub fn csv_without_timing(path: &Path) -> Result<CsvTable, Box<dyn std::error::Error>> {
    let mut reader = csv::Reader::from_path(path)?;
    let header = reader.headers()?.clone();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !header[i].contains("seconds"))
        .collect();
    let mut rows = Vec::new();
    for record in reader.records() {
        let record = record?;
        rows.push(keep.iter().map(|&i| record[i].to_string()).collect());
    }
    Ok((keep.iter().map(|&i| header[i].to_string()).collect(), rows))
}

/// Overrides that write a study into `out`, with `runs` runs (`None`: the
/// file's own).
pub fn overrides(out: &Path, runs: impl Into<Option<usize>>) -> eusbsp::experiment::StudyOverrides {
    eusbsp::experiment::StudyOverrides {
        runs: runs.into(),
        out: Some(out.to_path_buf()),
        ..Default::default()
    }
}

/// Runs a closed-loop study (Ch. 6) through the driver.
pub fn run_closed_loop<S: eusbsp::experiment::StudySource>(
    source: S,
    overrides: &eusbsp::experiment::StudyOverrides,
) -> eusbsp::Result<
    eusbsp::experiment::study::Finished<eusbsp::experiment::closed_loop::ClosedLoopReport>,
> {
    eusbsp::experiment::study::run(&eusbsp::experiment::ClosedLoopStudy(source), overrides)
}

/// The processes whose parent is `parent` (Linux: from /proc).
pub fn child_processes(parent: u32) -> Vec<u32> {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            // /proc/PID/stat: "pid (comm) state ppid …"; comm may hold spaces.
            std::fs::read_to_string(format!("/proc/{pid}/stat"))
                .ok()
                .and_then(|s| {
                    let after = s.rsplit_once(')')?.1;
                    after.split_whitespace().nth(1)?.parse::<u32>().ok()
                })
                == Some(parent)
        })
        .collect()
}

/// Whether process `pid` is alive (a zombie, ended but not yet reaped by
/// its parent, is not).
pub fn process_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| Some(s.rsplit_once(')')?.1.split_whitespace().next()? != "Z"))
        .unwrap_or(false)
}

/// A Zenoh port base no other test of this process uses (each test its
/// own offset) and unlikely to be taken by another process.
pub fn test_port_base(offset: u16) -> i64 {
    20000 + i64::from((std::process::id() % 400) as u16) * 100 + i64::from(offset)
}

/// The simulated multi-robot study with `steps` steps and its Zenoh table
/// set, written to `dir`.
pub fn multirobot_sim_study(
    dir: &Path,
    steps: i64,
    port: i64,
    timeout_s: f64,
) -> Result<PathBuf, Box<dyn std::error::Error>> {
    let path = dir.join("multirobot-sim.toml");
    edited_toml(&repo("experiments/multirobot-sim.toml"), &path, |t| {
        set(t["world"].as_table_mut().unwrap(), "steps", steps);
        let m = t["multirobot"].as_table_mut().unwrap();
        let mut zenoh = toml::Table::new();
        zenoh.insert("port_base".into(), port.into());
        zenoh.insert("timeout_s".into(), timeout_s.into());
        m.insert("zenoh".into(), zenoh.into());
    })?;
    Ok(path)
}

/// Starts `eusbsp robot` for robot `id` of `study`, its rows to
/// `dir/robot-<id>.csv`, with the run's `key` (as a parent hands it) and
/// `--strict` when asked; stdout and stderr piped.
pub fn spawn_robot(
    study: &Path,
    id: u32,
    dir: &Path,
    key: &eusbsp::transport::MessageKey,
    strict: bool,
) -> std::io::Result<std::process::Child> {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_eusbsp"));
    cmd.arg("robot").arg("--config").arg(study);
    if strict {
        cmd.arg("--strict");
    }
    cmd.args(["--id", &id.to_string(), "--out"])
        .arg(dir.join(format!("robot-{id}.csv")))
        .env(eusbsp::transport::KEY_VARIABLE, key.to_hex())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
}
