#![cfg(feature = "bigbird")]
//! BigBIRD viewpoints from fixture objects written in the real formats:
//! calibration.h5 with `H_NP{i}_from_NP5` (4×4, row-major as h5py writes
//! them), poses/NP5_{a}_pose.h5 with `H_table_from_reference_camera`,
//! NP{i}_{a}.jpg images and their masks/NP{i}_{a}_mask.pbm (raw P4, object
//! black).

use crate::common;
use common::TestResult;

use eusbsp::prep::bigbird::{
    parse_image_name, viewpoints, write_viewpoints, BigbirdClasses, NOMINAL_ELEVATION_DEG,
};
use nalgebra::{Matrix4, Rotation3, Translation3, Vector3};
use std::collections::BTreeMap;
use std::path::Path;

fn write_matrix(path: &Path, name: &str, m: &Matrix4<f64>) -> TestResult {
    let file = if path.exists() {
        hdf5::File::append(path)?
    } else {
        hdf5::File::create(path)?
    };
    let rows: Vec<f64> = (0..4)
        .flat_map(|i| (0..4).map(move |j| m[(i, j)]))
        .collect();
    file.new_dataset::<f64>()
        .shape([4, 4])
        .create(name)?
        .write_raw(&rows[..])?;
    Ok(())
}

/// Camera i at turntable angle 0: at `p` in the table frame, looking at the origin.
fn camera_pose(p: Vector3<f64>) -> Matrix4<f64> {
    let r = Rotation3::face_towards(&(-p), &Vector3::z());
    Translation3::from(p).to_homogeneous() * r.to_homogeneous()
}

fn positions() -> Vec<Vector3<f64>> {
    (0..5)
        .map(|i| {
            let e = (10.0 + 18.0 * i as f64).to_radians();
            Vector3::new(0.7 * e.cos(), 0.1 * i as f64, 0.7 * e.sin())
        })
        .collect()
}

const ANGLES: [u32; 3] = [0, 3, 177];
const WIDTH: u32 = 80;
const HEIGHT: u32 = 60;

/// A raw PBM (P4) of WIDTH × HEIGHT: bit 1 (black) where `object`.
fn pbm_p4(object: impl Fn(u32, u32) -> bool) -> Vec<u8> {
    let mut out = format!("P4\n# eusbsp fixture\n{WIDTH} {HEIGHT}\n").into_bytes();
    let row = WIDTH.div_ceil(8) as usize;
    for y in 0..HEIGHT {
        let mut bytes = vec![0u8; row];
        for x in 0..WIDTH {
            if object(x, y) {
                bytes[x as usize / 8] |= 0x80 >> (x % 8);
            }
        }
        out.extend(bytes);
    }
    out
}

fn classes() -> BigbirdClasses {
    BigbirdClasses {
        classes: vec!["packet".into(), "pop bottle".into()],
        objects: BTreeMap::from([
            ("calibrated".into(), "packet".into()),
            ("uncalibrated".into(), "pop bottle".into()),
        ]),
    }
}

/// The HDF5 C library keeps process-wide state (its open-file table, which
/// knows files by device and inode, and its error stack); the crate serialises
/// each call, not a test's sequence of them. The tests that write and read
/// HDF5 files hold this lock from their fixture to their end, so that one
/// test's files and errors never meet another's. (A full run once failed
/// here, not reproduced in 18 runs since.)
static HDF5_FILES: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Writes the fixture objects under `root`; the guard returned holds
/// [`HDF5_FILES`] for the rest of the test.
fn fixture(root: &Path) -> Result<std::sync::MutexGuard<'static, ()>, Box<dyn std::error::Error>> {
    let guard = HDF5_FILES.lock().unwrap_or_else(|e| e.into_inner());
    let cams: Vec<Matrix4<f64>> = positions().into_iter().map(camera_pose).collect();
    for (object, calibrated) in [
        ("calibrated", true),
        ("uncalibrated", false),
        ("not-mapped", true),
    ] {
        let dir = root.join(object);
        std::fs::create_dir_all(dir.join("poses"))?;
        std::fs::create_dir_all(dir.join("masks"))?;
        for i in 1..=5 {
            for a in ANGLES {
                // The object: a coloured rectangle that moves with the view.
                let (x0, y0) = (10 + 4 * i as u32, 8 + a % 10);
                let inside =
                    |x: u32, y: u32| (x0..x0 + 30).contains(&x) && (y0..y0 + 20).contains(&y);
                let img = image::RgbImage::from_fn(WIDTH, HEIGHT, |x, y| {
                    if inside(x, y) {
                        image::Rgb([200, (a % 250) as u8, 40 * i as u8])
                    } else {
                        image::Rgb([255, 255, 255])
                    }
                });
                img.save(dir.join(format!("NP{i}_{a}.jpg")))?;
                // NP1_177 of "calibrated" has an empty mask.
                let empty = object == "calibrated" && i == 1 && a == 177;
                let mask = pbm_p4(|x, y| !empty && inside(x, y));
                std::fs::write(dir.join("masks").join(format!("NP{i}_{a}_mask.pbm")), mask)?;
            }
        }
        if calibrated {
            let calib = dir.join("calibration.h5");
            for (i, t) in cams.iter().enumerate() {
                let h = t.try_inverse().ok_or("singular")? * cams[4];
                write_matrix(&calib, &format!("H_NP{}_from_NP5", i + 1), &h)?;
            }
            for a in ANGLES {
                // The table turns by a: NP5 seen from the table turns by −a.
                let turn =
                    Rotation3::from_axis_angle(&Vector3::z_axis(), -f64::from(a).to_radians())
                        .to_homogeneous();
                write_matrix(
                    &dir.join("poses").join(format!("NP5_{a}_pose.h5")),
                    "H_table_from_reference_camera",
                    &(turn * cams[4]),
                )?;
            }
        }
    }
    Ok(guard)
}

#[test]
fn calibrated_viewpoints_are_recovered_exactly() -> TestResult {
    let dir = tempfile::tempdir()?;
    let _hdf5 = fixture(dir.path())?;
    let found = viewpoints(dir.path(), &classes(), 0.05)?;
    assert_eq!(found.unmapped_objects, vec!["not-mapped".to_string()]);
    assert_eq!(found.approximate_objects, vec!["uncalibrated".to_string()]);
    assert_eq!(found.rows.len(), 2 * 5 * ANGLES.len());
    let p = positions();
    for r in found.rows.iter().filter(|r| r.object == "calibrated") {
        let (cam, angle) = parse_image_name(&r.image).ok_or("bad name")?;
        let c = Rotation3::from_axis_angle(&Vector3::z_axis(), -f64::from(angle).to_radians())
            * p[cam - 1];
        let psi = c.y.atan2(c.x);
        let theta = (c.z - 0.05).atan2(c.x.hypot(c.y));
        assert!(
            (r.psi - psi).abs() < 1e-12,
            "{}: ψ {} vs {psi}",
            r.image,
            r.psi
        );
        assert!(
            (r.theta - theta).abs() < 1e-12,
            "{}: θ {} vs {theta}",
            r.image,
            r.theta
        );
        assert!(!r.approximate && r.class == "packet");
    }
    for r in found.rows.iter().filter(|r| r.object == "uncalibrated") {
        let (cam, angle) = parse_image_name(&r.image).ok_or("bad name")?;
        assert!(r.approximate);
        let expected = (f64::from(angle) + 180.0).rem_euclid(360.0) - 180.0;
        assert!((r.psi.to_degrees() - expected).abs() < 1e-9);
        assert_eq!(r.theta, NOMINAL_ELEVATION_DEG[cam - 1].to_radians());
    }
    let out = dir.path().join("viewpoints.csv");
    write_viewpoints(&out, &found.rows)?;
    let text = std::fs::read_to_string(&out)?;
    assert!(text.starts_with("object,class,image,psi,theta\n"));
    assert_eq!(text.lines().count(), 1 + found.rows.len());
    Ok(())
}

#[test]
fn a_broken_pose_file_is_named() -> TestResult {
    let dir = tempfile::tempdir()?;
    let _hdf5 = fixture(dir.path())?;
    let bad = dir.path().join("calibrated/poses/NP5_3_pose.h5");
    std::fs::write(&bad, b"not hdf5")?;
    let msg = viewpoints(dir.path(), &classes(), 0.0)
        .err()
        .ok_or("accepted a broken pose file")?
        .to_string();
    assert!(
        msg.contains(&bad.display().to_string()) && msg.contains("cannot open as HDF5"),
        "{msg}"
    );
    // A dataset of another size is refused before it is read (the fuzzer
    // found one claiming a terabyte, which reading allocated: an abort).
    std::fs::remove_file(&bad)?;
    hdf5::File::create(&bad)?
        .new_dataset::<f64>()
        .shape([5, 5])
        .create("H_table_from_reference_camera")?
        .write_raw(&[0.0; 25][..])?;
    let msg = viewpoints(dir.path(), &classes(), 0.0)
        .err()
        .ok_or("accepted a 5×5 pose")?
        .to_string();
    assert!(
        msg.contains("NP5_3_pose.h5") && msg.contains("got shape [5, 5]"),
        "{msg}"
    );
    std::fs::remove_file(&bad)?;
    let msg = viewpoints(dir.path(), &classes(), 0.0)
        .err()
        .ok_or("accepted a missing pose file")?
        .to_string();
    assert!(msg.contains("NP5_3_pose.h5"), "{msg}");
    Ok(())
}

#[test]
fn image_names() {
    assert_eq!(parse_image_name("NP3_357.jpg"), Some((3, 357)));
    assert_eq!(parse_image_name("NP6_0.jpg"), None);
    assert_eq!(parse_image_name("NP1_360.jpg"), None);
    assert_eq!(parse_image_name("NP1_0.h5"), None);
}

#[test]
fn the_shipped_class_map_reads() -> TestResult {
    let map = BigbirdClasses::read(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("data-prep/bigbird-classes.toml"),
    )?;
    assert_eq!(map.classes.len(), 5);
    assert!(map.objects.values().all(|c| map.classes.contains(c)));
    Ok(())
}

#[test]
fn pbm_masks_give_the_object_box() -> TestResult {
    use eusbsp::prep::bigbird::Mask;
    let plain = Mask::parse(b"P1\n# c\n4 3\n0 0 0 0\n0 1 1 0\n0 0 1 0\n")?;
    assert_eq!(plain.bounding_box(), Some([1, 1, 3, 3]));
    let raw = Mask::parse(&pbm_p4(|x, y| (20..31).contains(&x) && y == 7))?;
    assert_eq!(raw.bounding_box(), Some([20, 7, 31, 8]));
    assert_eq!(Mask::parse(b"P1 2 2 0 0 0 0")?.bounding_box(), None);
    let truncated = pbm_p4(|_, _| true);
    let err = Mask::parse(&truncated[..truncated.len() - 1])
        .err()
        .ok_or("accepted")?;
    assert!(err.contains("truncated"), "{err}");
    assert!(Mask::parse(b"P5 2 2 255")
        .err()
        .ok_or("accepted")?
        .contains("not a PBM"));
    Ok(())
}

#[test]
#[ignore = "needs ONNX Runtime: ORT_DYLIB_PATH (scripts/test installs it)"]
fn classified_views_make_a_training_set() -> TestResult {
    use eusbsp::prep::classifier::{ClassifierConfig, MonteCarloClassifier};
    common::require_onnxruntime();
    let dir = tempfile::tempdir()?;
    let _hdf5 = fixture(dir.path())?;
    let found = viewpoints(dir.path(), &classes(), 0.05)?;
    let mut config = ClassifierConfig::read(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/classifier/split.toml"),
    )?;
    config.candidates = vec![3, 7];
    let mut classifier = MonteCarloClassifier::load(&config)?;
    let (set, empty) = eusbsp::prep::bigbird::classify_views(
        dir.path(),
        &found.rows,
        &classes(),
        &mut classifier,
        0.1,
        &indicatif::ProgressBar::hidden(),
    )?;
    assert_eq!(empty, 1);
    assert_eq!(set.samples.len(), found.rows.len() - 1);
    for (sample, row) in set.samples.iter().zip(
        found
            .rows
            .iter()
            .filter(|r| r.image != "NP1_177.jpg" || r.object != "calibrated"),
    ) {
        assert_eq!((&sample.object, &sample.image), (&row.object, &row.image));
        assert_eq!(
            (sample.viewpoint.psi, sample.viewpoint.theta),
            (row.psi, row.theta)
        );
        assert_eq!(sample.cloud_size, 10);
        assert_eq!(set.classes[sample.class], row.class);
        assert!(sample.logit_gamma_cov[(0, 0)] > 0.0);
    }
    // Different views give different clouds.
    assert_ne!(
        set.samples[0].logit_gamma_mean,
        set.samples[1].logit_gamma_mean
    );
    let out = dir.path().join("d.csv");
    set.write_csv(&out)?;
    assert_eq!(
        eusbsp::models::training_set::TrainingSet::read_csv(&out)?,
        set
    );
    Ok(())
}

/// The HDF5 pose reader under mutation (issue 21's fuzzer, here because it
/// needs the `bigbird` feature and a fixture tree): every mutated
/// `NP5_3_pose.h5` is read without a panic, and a refusal names the file.
/// `EUSBSP_FUZZ_CASES` cases (default 60, well under a second). Found: a
/// singular pose matrix was refused without naming its file, and a dataset
/// claiming a terabyte aborted the process.
#[test]
fn mutated_pose_files_are_refused_cleanly() -> TestResult {
    use rand::SeedableRng;
    let dir = tempfile::tempdir()?;
    let _hdf5 = fixture(dir.path())?;
    let pose = dir.path().join("calibrated/poses/NP5_3_pose.h5");
    let seed = std::fs::read(&pose)?;
    let cases = std::env::var("EUSBSP_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(60);
    let mut rng = rand::rngs::StdRng::seed_from_u64(0x5df5);
    let (mut accepted, mut refused) = (0, 0);
    for case in 0..cases {
        let (bytes, what) = common::mutate::mutate(&seed, &mut rng);
        std::fs::write(&pose, &bytes)?;
        let result =
            std::panic::catch_unwind(|| viewpoints(dir.path(), &classes(), 0.0)).map_err(|p| {
                let why = p
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| p.downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                format!("case {case} ({what}): panicked: {why}")
            })?;
        match result {
            Ok(_) => accepted += 1,
            Err(e) => {
                let msg = e.to_string();
                assert!(
                    msg.contains("NP5_3_pose.h5") && !msg.contains('\n'),
                    "case {case} ({what}): {msg}"
                );
                refused += 1;
            }
        }
    }
    eprintln!("HDF5 pose file: {cases} cases, {accepted} accepted, {refused} refused");
    Ok(())
}
