//! Mutation fuzzing of every reader (issue 21): each valid seed file of
//! `tests/fuzz/` (and the project's own configs and logs) is mutated by a
//! seeded generator — bit flips, truncations, insertions, deletions,
//! duplicated and swapped lines, numbers replaced by huge, negative, NaN or
//! non-integer ones, deep nesting, a BOM — and read. Each case must finish
//! within [`CASE_LIMIT`] without a panic; a refusal must name the file.
//!
//! `EUSBSP_FUZZ_CASES` sets the cases per format (default 150, the CI
//! budget); `scripts/fuzz` runs a long campaign. A case that fails is saved
//! under `target/fuzz-failures/` with its mutation, to become a regression
//! case below.

use crate::common;

use common::mutate::mutate;
use common::repo;
use rand::rngs::StdRng;
use rand::SeedableRng;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

/// A case taking longer than this is a hang.
const CASE_LIMIT: Duration = Duration::from_secs(30);

type Reader = fn(&Path) -> eusbsp::Result<()>;

/// One input format: its seed, the file name a case is written to, its reader.
struct Format {
    name: &'static str,
    seed: PathBuf,
    file: &'static str,
    read: Reader,
}

fn formats() -> Vec<Format> {
    let f = |name, seed: &str, file, read| Format {
        name,
        seed: repo(seed),
        file,
        read,
    };
    vec![
        f(
            "measurement log",
            "tests/fixtures/five-objects-seed3-6steps.measurements.jsonl",
            "case.measurements.jsonl",
            |p| eusbsp::io::measurement_log::MeasurementLog::read(p).map(drop),
        ),
        f(
            "posterior log",
            "tests/fuzz/jlp.posterior.jsonl",
            "case.posterior.jsonl",
            |p| eusbsp::io::posterior_log::read(p).map(drop),
        ),
        f(
            "inspect (posterior log)",
            "tests/fuzz/jlp.posterior.jsonl",
            "case.posterior.jsonl",
            |p| eusbsp::io::inspect::inspect(p).map(drop),
        ),
        f(
            "scene file",
            "tests/fuzz/synthetic.scene.json",
            "case.scene.json",
            |p| eusbsp::io::scene_file::SceneFile::read(p).map(drop),
        ),
        f("training set", "tests/fuzz/training.csv", "case.csv", |p| {
            eusbsp::models::training_set::TrainingSet::read_csv(p).map(drop)
        }),
        f(
            "experiment (inference)",
            "experiments/sim-inference-five-objects.toml",
            "case.toml",
            |p| eusbsp::experiment::load(p).map(drop),
        ),
        f(
            "experiment (planning)",
            "tests/fixtures/recording-check.toml",
            "case.toml",
            |p| eusbsp::experiment::load(p).map(drop),
        ),
        f(
            "experiment (sequential)",
            "experiments/seqclass-sim.toml",
            "case.toml",
            |p| eusbsp::experiment::load(p).map(drop),
        ),
        f(
            "experiment (DA-aware SLAM)",
            "experiments/da-slam-aliased.toml",
            "case.toml",
            |p| eusbsp::experiment::load(p).map(drop),
        ),
        f(
            "experiment (multi-robot)",
            "experiments/multirobot-sim.toml",
            "case.toml",
            |p| eusbsp::experiment::load(p).map(drop),
        ),
        f(
            "message envelope (multi-robot)",
            "tests/fuzz/multirobot.message.json",
            "case.json",
            |p| {
                let bytes = std::fs::read(p).map_err(|e| eusbsp::Error::io(p, e))?;
                let bytes = bytes.strip_prefix(b"\xef\xbb\xbf").unwrap_or(&bytes);
                // Signed with the run's key, so that the mutations reach the
                // parser (what a robot holding the key could send); the tag
                // itself is tested in transport::auth. A message is no file:
                // the reader names the file it came from.
                let key = eusbsp::transport::MessageKey::derived(b"fuzz", 1);
                eusbsp::transport::decode(&key.sign(bytes), 1 << 20, "multirobot-sim-1", &key)
                    .map(drop)
                    .map_err(|e| e.in_file(p))
            },
        ),
        f(
            "scene manifest",
            "data-prep/avd-home005.toml",
            "case.toml",
            |p| eusbsp::io::scene_config::SceneConfig::read(p).map(drop),
        ),
        f("training config", "models/train.toml", "case.toml", |p| {
            eusbsp::models::learned::TrainingConfig::read_toml(p)?
                .validate()
                .map_err(|e| e.in_file(p))
        }),
        f(
            "classifier spec",
            "tests/fixtures/classifier/ensemble.toml",
            "case.toml",
            |p| eusbsp::prep::classifier::ClassifierConfig::read(p).map(drop),
        ),
        f(
            "classifier summaries",
            "tests/fuzz/synthetic.summaries.json",
            "case.json",
            |p| eusbsp::io::classifications::read_classifications(p, 3).map(drop),
        ),
        f(
            "AVD annotations",
            "tests/fuzz/synthetic.annotations.json",
            "case.json",
            |p| eusbsp::prep::avd::read_annotations(p).map(drop),
        ),
        #[cfg(feature = "bigbird")]
        f(
            "BigBIRD mask (PBM)",
            "target/fuzz-seeds/mask.pbm",
            "case.pbm",
            |p| eusbsp::prep::bigbird::Mask::read(p).map(drop),
        ),
        f(
            "recording (.rrd)",
            "target/fuzz-seeds/sequence.rrd",
            "case.rrd",
            |p| eusbsp::io::inspect::inspect(p).map(drop),
        ),
        f(
            "study report: summary.csv",
            "tests/fuzz/closed-loop.summary.csv",
            "summary.csv",
            report_of_case,
        ),
        f(
            "study report: paired.csv",
            "tests/fuzz/closed-loop.paired.csv",
            "paired.csv",
            report_of_case,
        ),
        f(
            "study report: provenance.json",
            "tests/fuzz/closed-loop.provenance.json",
            "provenance.json",
            report_of_case,
        ),
        f(
            "model manifest",
            "models/home005-scene/manifest.json",
            "manifest.json",
            |p| {
                let dir = p
                    .parent()
                    .ok_or_else(|| eusbsp::Error::invalid("case", "no folder"))?;
                eusbsp::models::learned::LearnedModel::load(dir).map(drop)
            },
        ),
    ]
}

/// `eusbsp report` on the case's folder (the case is one of a study
/// folder's files; the report is written beside it).
fn report_of_case(path: &Path) -> eusbsp::Result<()> {
    let dir = path
        .parent()
        .ok_or_else(|| eusbsp::Error::invalid("case", "no folder"))?;
    // An earlier case's report is ours: replaced.
    eusbsp::experiment::report::write_report(dir, "case").map(drop)
}

/// What happened to one case.
enum Outcome {
    Accepted,
    Refused,
    /// A failure of the check, with why.
    Defect(String),
}

/// Reads `path` on a thread, within [`CASE_LIMIT`], catching panics.
fn run_case(read: Reader, path: &Path) -> Outcome {
    let (tx, rx) = mpsc::channel();
    let owned = path.to_path_buf();
    std::thread::spawn(move || {
        let result = std::panic::catch_unwind(|| read(&owned).map_err(|e| e.to_string()));
        let _ = tx.send(result);
    });
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    match rx.recv_timeout(CASE_LIMIT) {
        Err(_) => Outcome::Defect(format!("no answer within {CASE_LIMIT:?} (a hang)")),
        Ok(Err(_)) => Outcome::Defect("panicked".into()),
        Ok(Ok(Ok(()))) => Outcome::Accepted,
        Ok(Ok(Err(message))) if message.contains(&name) && !message.contains('\n') => {
            Outcome::Refused
        }
        Ok(Ok(Err(message))) => Outcome::Defect(format!(
            "refused without naming {name} on one line: {message:?}"
        )),
    }
}

fn cases() -> usize {
    std::env::var("EUSBSP_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(150)
}

/// Copies what a model-manifest case needs beside it (the weights).
fn prepare_case_folder(format: &Format, dir: &Path) -> std::io::Result<()> {
    if format.file == "manifest.json" {
        let weights = format.seed.with_file_name("weights.bpk");
        std::fs::copy(weights, dir.join("weights.bpk"))?;
    }
    Ok(())
}

/// Writes the recording seed (a recording is tied to the Rerun release, so
/// it is made, not committed): a sequential study's recording of 3 steps.
fn write_recording_seed() -> common::TestResult {
    let path = repo("target/fuzz-seeds/sequence.rrd");
    std::fs::create_dir_all(path.parent().ok_or("no folder")?)?;
    let target = eusbsp::viz::record::RecordingTarget::File(path);
    let classes = ["a".to_string(), "b".into(), "c".into()];
    let mut recorder = eusbsp::viz::record::SequenceRecorder::open(
        &target,
        "fuzz-seed",
        1,
        &classes,
        &["seq-ss-100".to_string()],
    )?
    .ok_or("no recorder")?;
    for step in 1..=3 {
        let points = vec![vec![0.2, 0.3, 0.5], vec![0.6, 0.2, 0.2]];
        recorder.log_step(
            1,
            "seq-ss-100",
            step,
            &points,
            &[0.4, 0.25, 0.35],
            &[0.2, 0.05, 0.15],
        )?;
    }
    recorder.finish()?;
    Ok(())
}

/// Writes the BigBIRD mask seed (made, not committed): a 16×8 raw P4 mask,
/// object black in a 10×5 rectangle.
fn write_mask_seed() -> common::TestResult {
    let path = repo("target/fuzz-seeds/mask.pbm");
    std::fs::create_dir_all(path.parent().ok_or("no folder")?)?;
    let mut bytes = b"P4\n# a synthetic BigBIRD mask\n16 8\n".to_vec();
    for y in 0..8u32 {
        let row: u16 = (0..16u32)
            .filter(|x| (3..=12).contains(x) && (2..=6).contains(&y))
            .map(|x| 1 << (15 - x))
            .sum();
        bytes.extend(row.to_be_bytes());
    }
    std::fs::write(path, bytes)?;
    Ok(())
}

/// Writes every seed that is made at test time, once per process (the
/// tests run in parallel threads and read the same files).
fn write_seeds() -> common::TestResult {
    static WRITTEN: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    WRITTEN
        .get_or_init(|| {
            write_recording_seed()
                .and_then(|()| write_mask_seed())
                .map_err(|e| e.to_string())
        })
        .clone()
        .map_err(Into::into)
}

/// Fuzzes `formats` with `cases` each, returning the report lines and the defects.
fn fuzz(
    formats: &[Format],
    cases: usize,
) -> Result<(Vec<String>, Vec<String>), Box<dyn std::error::Error>> {
    let failures_dir = repo("target/fuzz-failures");
    let mut report = Vec::new();
    let mut defects = Vec::new();
    for (k, format) in formats.iter().enumerate() {
        let seed = std::fs::read(&format.seed)?;
        let dir = tempfile::tempdir()?;
        prepare_case_folder(format, dir.path())?;
        let path = dir.path().join(format.file);
        std::fs::write(&path, &seed)?;
        match run_case(format.read, &path) {
            Outcome::Accepted => {}
            Outcome::Refused => defects.push(format!(
                "{}: the seed {} is refused",
                format.name,
                format.seed.display()
            )),
            Outcome::Defect(why) => defects.push(format!(
                "{}: the seed {}: {why}",
                format.name,
                format.seed.display()
            )),
        }
        let mut rng = StdRng::seed_from_u64(0xf022 + k as u64);
        let (mut accepted, mut refused, mut found) = (0, 0, 0);
        for case in 0..cases {
            let (bytes, what) = mutate(&seed, &mut rng);
            std::fs::write(&path, &bytes)?;
            match run_case(format.read, &path) {
                Outcome::Accepted => accepted += 1,
                Outcome::Refused => refused += 1,
                Outcome::Defect(why) => {
                    found += 1;
                    std::fs::create_dir_all(&failures_dir)?;
                    let kept = failures_dir.join(format!(
                        "{}-{case}-{}",
                        format.name.replace([' ', '(', ')'], "_"),
                        format.file
                    ));
                    std::fs::write(&kept, &bytes)?;
                    defects.push(format!(
                        "{} case {case} ({what}): {why}; saved as {}",
                        format.name,
                        kept.display()
                    ));
                }
            }
        }
        report.push(format!(
            "{:<26} {:>6} {:>9} {:>8} {:>8}",
            format.name, cases, accepted, refused, found
        ));
    }
    Ok((report, defects))
}

/// Runs `body` with the panics of case threads (unnamed) kept quiet. The
/// filter is installed once for the process and kept (tests run in
/// parallel threads, and the hook is global): a test thread's own panic
/// (named after the test) still prints.
fn quietly<T>(body: impl FnOnce() -> T) -> T {
    static QUIET: std::sync::Once = std::sync::Once::new();
    QUIET.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if std::thread::current().name().is_some() {
                default(info);
            }
        }));
    });
    body()
}

const REPORT_HEADER: &str = "format                      cases  accepted  refused  defects";

#[test]
fn every_reader_survives_mutated_input() -> common::TestResult {
    write_seeds()?;
    fuzz_and_report(&formats())
}

/// Fuzzes `formats`, prints the counts, and fails listing every defect.
fn fuzz_and_report(formats: &[Format]) -> common::TestResult {
    let (report, defects) = quietly(|| fuzz(formats, cases()))?;
    eprintln!("{REPORT_HEADER}\n{}", report.join("\n"));
    assert!(
        defects.is_empty(),
        "{} defect(s):\n{}",
        defects.len(),
        defects.join("\n")
    );
    Ok(())
}

/// The MAT v5 reader on the real `image_structs.mat` of the shared data
/// (a real file cannot be committed as a seed).
#[test]
#[ignore = "needs the shared data (../shared/data/avd-home005); scripts/test runs it"]
fn real_mat_reader_survives_mutated_input() -> common::TestResult {
    let mat = Format {
        name: "AVD image_structs.mat",
        seed: common::shared_data("avd-home005/image_structs.mat"),
        file: "case.mat",
        read: |p| eusbsp::prep::avd::ImageStructs::read(p).map(drop),
    };
    fuzz_and_report(&[mat])
}

/// Mutated measurement logs through the binary: a refusal is a non-zero exit
/// with one `error:` line naming the file, and the output is never written.
#[test]
fn the_binary_refuses_mutated_logs_cleanly() -> common::TestResult {
    let seed = std::fs::read(repo(
        "tests/fixtures/five-objects-seed3-6steps.measurements.jsonl",
    ))?;
    let dir = tempfile::tempdir()?;
    let log = dir.path().join("case.measurements.jsonl");
    let out = dir.path().join("out.posterior.jsonl");
    let mut rng = StdRng::seed_from_u64(0xb1);
    let mut refused = 0;
    for case in 0..cases().min(40) {
        let (bytes, what) = mutate(&seed, &mut rng);
        std::fs::write(&log, &bytes)?;
        let _ = std::fs::remove_file(&out);
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_eusbsp"))
            .args(["infer", "--method", "weu", "--no-rrd", "--log"])
            .arg(&log)
            .arg("--out")
            .arg(&out)
            .output()?;
        if o.status.success() {
            assert!(out.is_file(), "case {case} ({what}): exit 0 without output");
            continue;
        }
        refused += 1;
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.lines().count() == 1
                && err.starts_with("error: ")
                && err.contains("case.measurements.jsonl"),
            "case {case} ({what}): {err}"
        );
        assert!(
            !out.exists(),
            "case {case} ({what}): output written on failure"
        );
    }
    eprintln!(
        "binary: {refused} of {} mutated logs refused",
        cases().min(40)
    );
    Ok(())
}

/// Defects found by the fuzzer and by hand (issue 21), each an edit of a
/// seed that must be refused with the message given.
#[test]
fn regression_cases_are_refused() -> common::TestResult {
    let posterior = std::fs::read_to_string(repo("tests/fuzz/jlp.posterior.jsonl"))?;
    let scene = std::fs::read_to_string(repo("tests/fuzz/synthetic.scene.json"))?;
    let log = std::fs::read_to_string(repo(
        "tests/fixtures/five-objects-seed3-6steps.measurements.jsonl",
    ))?;
    let lines: Vec<&str> = posterior.lines().collect();
    let swapped = [lines[1], lines[0]].join("\n") + "\n";
    let read_posterior: Reader = |p| eusbsp::io::posterior_log::read(p).map(drop);
    let read_scene: Reader = |p| eusbsp::io::scene_file::SceneFile::read(p).map(drop);
    // Values of the right type that stand for nothing (issue 32).
    let nonsense: Vec<(String, &str, Reader, &str)> = vec![
        (
            posterior.replacen("\"jlp_gap\":0.0", "\"jlp_gap\":-1.0", 1),
            "jlp_gap -1 is not",
            read_posterior,
            "case.posterior.jsonl",
        ),
        (
            posterior.replacen("\"cov\":[[0.0025933298866746123,", "\"cov\":[[-0.5,", 1),
            "robot: the covariance is not positive semi-definite",
            read_posterior,
            "case.posterior.jsonl",
        ),
        (
            posterior.replacen("-2.8380391574896285e-8,0.0025", "0.7,0.0025", 1),
            "robot: the covariance is not symmetric",
            read_posterior,
            "case.posterior.jsonl",
        ),
        (
            scene.replacen("\"box\":[100,120,300,340]", "\"box\":[300,120,100,340]", 1),
            "inverted",
            read_scene,
            "case.scene.json",
        ),
        (
            scene.replacen("\"cpv\":[0.7,0.3]", "\"cpv\":[5.0,-4.0]", 1),
            "non-negative probability",
            read_scene,
            "case.scene.json",
        ),
        (
            scene.replacen("\"spread\":0.05", "\"spread\":-0.05", 1),
            "spread",
            read_scene,
            "case.scene.json",
        ),
        (
            scene.replacen("\"difficulty\":2", "\"difficulty\":0", 1),
            "difficulty 0, expected 1 to 5",
            read_scene,
            "case.scene.json",
        ),
        (
            scene.replacen("\"lgamma_cov\":[[0.4]]", "\"lgamma_cov\":[[-0.4]]", 1),
            "lgamma_cov is not positive semi-definite",
            read_scene,
            "case.scene.json",
        ),
        (
            scene.replacen("\"pose\":[0.0,0.0,0.0]", "\"pose\":[1e300,0.0,0.0]", 1),
            "1e300 is not a finite",
            read_scene,
            "case.scene.json",
        ),
        (
            scene.replacen("\"backward\":null", "\"jump\":null", 1),
            "unknown move \"jump\"",
            read_scene,
            "case.scene.json",
        ),
    ];
    let dir = tempfile::tempdir()?;
    // A model manifest without weights_hash: flipped weights would load unchecked.
    let model = dir.path().join("model");
    std::fs::create_dir(&model)?;
    std::fs::copy(
        repo("models/home005-scene/weights.bpk"),
        model.join("weights.bpk"),
    )?;
    let manifest = std::fs::read_to_string(repo("models/home005-scene/manifest.json"))?;
    let mut json: serde_json::Value = serde_json::from_str(&manifest)?;
    json.as_object_mut()
        .ok_or("not an object")?
        .remove("weights_hash");
    std::fs::write(model.join("manifest.json"), json.to_string())?;
    let err = eusbsp::models::learned::LearnedModel::load(&model)
        .err()
        .ok_or("a manifest without weights_hash was loaded")?
        .to_string();
    assert!(err.contains("no weights_hash"), "{err}");
    let cases: [(&str, &str, String, &str, Reader); 9] = [
        (
            "posterior log",
            "case.posterior.jsonl",
            posterior.replacen("\"expected_lambda\":[", "\"expected_lambda\":[5.0,-4.0,", 1),
            "expected_lambda",
            |p| eusbsp::io::posterior_log::read(p).map(drop),
        ),
        (
            "posterior log",
            "case.posterior.jsonl",
            swapped,
            "steps must increase",
            |p| eusbsp::io::posterior_log::read(p).map(drop),
        ),
        (
            "posterior log",
            "case.posterior.jsonl",
            posterior.replacen("\"step\":", "\"stpe\":1,\"step\":", 1),
            "unknown field `stpe`",
            |p| eusbsp::io::posterior_log::read(p).map(drop),
        ),
        (
            "scene file",
            "case.scene.json",
            scene.replacen("\"version\":1", "\"version\":99", 1),
            "version 99",
            |p| eusbsp::io::scene_file::SceneFile::read(p).map(drop),
        ),
        (
            "scene file",
            "case.scene.json",
            scene.replacen(
                "000110000020101.jpg\",\"pose\"",
                "000110000010101.jpg\",\"pose\"",
                1,
            ),
            "listed twice",
            |p| eusbsp::io::scene_file::SceneFile::read(p).map(drop),
        ),
        (
            "scene file",
            "case.scene.json",
            scene.replacen("\"instance\":2,\"box\"", "\"instance\":7,\"box\"", 1),
            "instance 7, which is not among the objects",
            |p| eusbsp::io::scene_file::SceneFile::read(p).map(drop),
        ),
        (
            "measurement log",
            "case.measurements.jsonl",
            log.replacen("{\"step\":2,", "{\"extra\":1,\"step\":2,", 1),
            "unknown field `extra`",
            |p| eusbsp::io::measurement_log::MeasurementLog::read(p).map(drop),
        ),
        (
            "posterior log",
            "case.posterior.jsonl",
            posterior.replacen("\"entropy\":", "\"msde\":null,\"entropy\":", 1),
            "invalid type: null",
            |p| eusbsp::io::posterior_log::read(p).map(drop),
        ),
        (
            "experiment",
            "case.toml",
            "name = \"x\"\n[world\n".into(),
            "line 2, column",
            |p| eusbsp::experiment::load(p).map(drop),
        ),
    ];
    // A recording whose message claims exabytes (the fuzzer found one: the
    // decoder allocated it and the process aborted), made from a fresh one.
    write_seeds()?;
    let mut rrd = std::fs::read(repo("target/fuzz-seeds/sequence.rrd"))?;
    // After the 12-byte stream header: the first message's kind, then its length.
    rrd[20..28].copy_from_slice(&(u64::MAX - 7).to_le_bytes());
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("exabytes.rrd");
    std::fs::write(&path, &rrd)?;
    let err = eusbsp::io::inspect::inspect(&path)
        .err()
        .ok_or("a message length of exabytes was accepted")?
        .to_string();
    assert!(
        err.contains("exabytes.rrd") && err.contains("claims"),
        "{err}"
    );
    // The stream footer's last byte flipped (its entry count: the decoder
    // allocated 102 GB and aborted), a device that never ends, and a sparse
    // 3 GB file of zeros, as a recording and as a log: each one error line,
    // every read bounded by the file's size.
    let mut flipped = std::fs::read(repo("target/fuzz-seeds/sequence.rrd"))?;
    if let Some(last) = flipped.last_mut() {
        *last ^= 0xff;
    }
    let flipped_path = dir.path().join("flipped.rrd");
    std::fs::write(&flipped_path, &flipped)?;
    let zeros = |name: &str| -> Result<PathBuf, std::io::Error> {
        let path = dir.path().join(name);
        std::fs::File::create(&path)?.set_len(3 << 30)?;
        Ok(path)
    };
    for (path, want) in [
        (flipped_path, "stream footer"),
        (PathBuf::from("/dev/zero"), "not a regular file"),
        (zeros("zeros.rrd")?, "zeros.rrd"),
        (zeros("zeros.jsonl")?, "not an eusbsp file"),
    ] {
        let err = eusbsp::io::inspect::inspect(&path)
            .err()
            .ok_or_else(|| format!("{} was accepted", path.display()))?
            .to_string();
        assert!(
            err.contains(want) && !err.contains('\n'),
            "{}: {err}",
            path.display()
        );
    }
    // A BOM (as some editors write) is accepted alike by every text format.
    for format in formats()
        .into_iter()
        .filter(|f| !f.file.ends_with(".pbm") && !f.file.ends_with(".rrd"))
    {
        let seed = std::fs::read(&format.seed)?;
        prepare_case_folder(&format, dir.path())?;
        let path = dir.path().join(format.file);
        std::fs::write(&path, [&[0xef, 0xbb, 0xbf][..], &seed].concat())?;
        (format.read)(&path).map_err(|e| format!("{} with a BOM: {e}", format.name))?;
    }
    let dir = tempfile::tempdir()?;
    let values = nonsense
        .into_iter()
        .map(|(text, want, read, file)| ("a value", file, text, want, read));
    for (format, file, text, want, read) in cases.into_iter().chain(values) {
        let path = dir.path().join(file);
        std::fs::write(&path, &text)?;
        let err = read(&path)
            .err()
            .ok_or_else(|| format!("{format}: accepted a case that wants {want:?}"))?
            .to_string();
        // One readable line (no number printed as its 309 digits).
        assert!(
            err.contains(want) && err.contains(file) && !err.contains('\n') && err.len() < 300,
            "{format}: {want:?} not in {err:?}"
        );
    }
    Ok(())
}

/// The Zenoh message path end to end: robots 1 and 2 run as processes
/// (strict, as a run starts them); the test plays robot 3 with its true
/// stacks (from the in-process run) and, before each, mutations of that
/// signed message (what anyone on the machine could send). Every mutation
/// is refused, none crashes or stalls a robot, and the robots' rows equal
/// the in-process run's.
#[test]
fn mutated_messages_to_running_robots_are_refused_and_change_nothing() -> common::TestResult {
    use eusbsp::experiment::multirobot::{
        run_key, team, team_step, MultiRobotExperiment, RobotOutput,
    };
    use eusbsp::transport::{
        encode, Envelope, MessageKey, ZenohLink, ZenohOptions, MESSAGE_VERSION,
    };
    let dir = tempfile::tempdir()?;
    let (steps, port) = (16, common::test_port_base(70));
    let study = common::multirobot_sim_study(dir.path(), steps, port, 20.0)?;
    let experiment = MultiRobotExperiment::load(&study)?;
    let scenario = experiment.scenario(1)?;
    let mut robots = team(&experiment, &scenario)?;
    let mut outputs = vec![RobotOutput::default(); robots.len()];
    let mut sent = Vec::new();
    for k in 1..=steps as usize {
        sent.push(team_step(
            &experiment,
            &scenario,
            &mut robots,
            k,
            1,
            false,
            &mut outputs,
        )?);
    }
    let local = eusbsp::experiment::study::run(
        &experiment,
        &common::overrides(&dir.path().join("in-process"), 1),
    )?;
    let local = common::csv_without_timing(&local.out.join("steps.csv"))?;
    let key = MessageKey::random()?;
    let spawn = |id: u32| common::spawn_robot(&study, id, dir.path(), &key, true);
    let children = [spawn(1)?, spawn(2)?];
    let options = ZenohOptions {
        port_base: u16::try_from(port)?,
        ..ZenohOptions::default()
    };
    let run = run_key(&experiment, 1);
    let mut robot3 = ZenohLink::open(&run, 3, &[1, 2, 3], options, key.clone())?;
    let mut rng = StdRng::seed_from_u64(32);
    let per_step = cases().div_ceil(steps as usize - 1);
    let mut mutated = 0;
    for (k, stacks) in sent.iter().enumerate().filter(|(_, s)| !s.is_empty()) {
        let step = k as u32 + 1;
        let envelope = Envelope {
            version: MESSAGE_VERSION,
            run: run.clone(),
            sender: 3,
            step,
            stack: stacks[2].clone(),
        };
        let signed = encode(&envelope, &key)?;
        for _ in 0..per_step {
            let (bytes, _) = mutate(&signed, &mut rng);
            if bytes != signed {
                robot3.publish_raw(bytes)?;
                mutated += 1;
            }
        }
        robot3.publish(step, &stacks[2])?;
    }
    for (id, child) in [1, 2].into_iter().zip(children) {
        let out = child.wait_with_output()?;
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "robot {id} failed:\n{stderr}");
        // Robot 2 waits for robot 3 from step 6 on, so every message sent
        // before robot 3's last stack reached it; robot 1 may end first.
        if id == 2 {
            assert!(
                stdout.trim_end().ends_with(&format!("refused: {mutated}")),
                "robot 2 refused other than the {mutated} mutations: {stdout}"
            );
        }
        let (header, rows) =
            common::csv_without_timing(&dir.path().join(format!("robot-{id}.csv")))?;
        let robot = header
            .iter()
            .position(|h| h == "robot")
            .ok_or("no robot column")?;
        let expected: Vec<_> = local
            .1
            .iter()
            .filter(|r| r[robot] == id.to_string())
            .cloned()
            .collect();
        assert_eq!(
            (header, rows),
            (local.0.clone(), expected),
            "robot {id}'s rows differ"
        );
    }
    robot3.close()?;
    Ok(())
}
