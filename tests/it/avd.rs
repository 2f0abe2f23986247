//! AVD scene preparation on the real Home_005_1 files
//! (`$EUSBSP_SHARED_DATA/avd-home005/`: image_structs.mat, annotations.json,
//! classification_data_vgg.json) and on small files in the real formats.

use crate::common;
use common::TestResult;

use eusbsp::prep::avd::{
    check_moves, fuse_points, prepare, read_annotations, AvdOptions, ClassifierSource, FloorFrame,
    ImageName, ImageStructs, PositionSource, SceneConfig, MOVES,
};
use std::collections::{BTreeMap, BTreeSet};
use std::error::Error;
use std::path::{Path, PathBuf};

fn home005() -> PathBuf {
    common::shared_data("avd-home005")
}

fn config() -> Result<SceneConfig, Box<dyn Error>> {
    Ok(SceneConfig::read(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("data-prep/avd-home005.toml"),
    )?)
}

#[test]
#[ignore = "needs the shared data: EUSBSP_SHARED_DATA (scripts/test sets it where ../shared/data exists)"]
fn real_image_structs_and_annotations_agree() -> TestResult {
    let dir = home005();
    let structs = ImageStructs::read(&dir.join("image_structs.mat"))?;
    assert_eq!(structs.cameras.len(), 744);
    assert_eq!(structs.scale, 260.0);
    let unregistered = structs
        .cameras
        .iter()
        .filter(|c| c.rotation.is_none())
        .count();
    assert_eq!(unregistered, 31);
    // Camera centre = −Rᵀt and optical axis = Rᵀe_z on every registered image.
    for c in structs.cameras.iter() {
        if let (Some(r), Some(t)) = (c.rotation, c.translation) {
            let centre = -(r.transpose() * t);
            assert!((centre - c.world_pos).norm() < 1e-3, "{}: centre", c.name);
            let axis = r.transpose() * nalgebra::Vector3::z();
            assert!((axis - c.direction).norm() < 1e-3, "{}: direction", c.name);
            assert!((r.transpose() * r - nalgebra::Matrix3::identity()).norm() < 1e-4);
        }
        assert_eq!(ImageName::parse(&c.name)?.scene(), "Home_005_1");
    }
    let annotations = read_annotations(&dir.join("annotations.json"))?;
    assert_eq!(annotations.len(), 744);
    // Every move of annotations.json equals the .mat's field (−1 ↔ "").
    check_moves(&structs, &annotations)?;
    let moves: usize = annotations
        .values()
        .map(|a| a.moves.iter().flatten().count())
        .sum();
    assert!(moves > 744 * 2, "{moves} moves");
    Ok(())
}

#[test]
#[ignore = "needs the shared data: EUSBSP_SHARED_DATA (scripts/test sets it where ../shared/data exists)"]
fn real_floor_plane_and_rotation_cycles() -> TestResult {
    let dir = home005();
    let structs = ImageStructs::read(&dir.join("image_structs.mat"))?;
    let floor = FloorFrame::from_cameras(&structs)?;
    let heights: Vec<f64> = structs
        .cameras
        .iter()
        .filter(|c| c.rotation.is_some())
        .map(|c| floor.camera_pose(c).1)
        .collect();
    let (lo, hi) = heights
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), h| {
            (a.min(*h), b.max(*h))
        });
    eprintln!("registered camera heights span {:.4} m", hi - lo);
    assert!(
        hi - lo < 0.05,
        "camera heights vary by {} m on the recovered floor plane",
        hi - lo
    );
    // The optical axes lie in the floor plane (cameras are level).
    for c in structs.cameras.iter().filter(|c| c.rotation.is_some()) {
        assert!(c.direction.dot(&floor.up).abs() < 0.1, "{}", c.name);
    }
    // rotate_ccw, taken 12 times from any image, comes back to it through
    // 12 distinct images of one capture point, ≈30° apart in yaw.
    let by_name: BTreeMap<&str, usize> = structs
        .cameras
        .iter()
        .enumerate()
        .map(|(i, c)| (c.name.as_str(), i))
        .collect();
    let ccw = MOVES
        .iter()
        .position(|(k, _)| *k == "rotate_ccw")
        .ok_or("no rotate_ccw")?;
    for start in &structs.cameras {
        let mut seen = BTreeSet::new();
        let mut at = start;
        for _ in 0..12 {
            seen.insert(at.name.clone());
            let next = at.moves[ccw]
                .as_deref()
                .ok_or_else(|| format!("{}: no rotate_ccw", at.name))?;
            let cam = &structs.cameras[*by_name.get(next).ok_or("unknown target")?];
            assert!(
                (cam.world_pos - at.world_pos).norm() * floor.metres_per_unit < 0.15,
                "{} → {next}: rotation moves the camera",
                at.name
            );
            if at.rotation.is_some() && cam.rotation.is_some() {
                let turn = (floor.yaw(&cam.direction) - floor.yaw(&at.direction)
                    + 3.0 * std::f64::consts::PI)
                    .rem_euclid(2.0 * std::f64::consts::PI)
                    - std::f64::consts::PI;
                assert!(
                    (turn.to_degrees() - 30.0).abs() < 15.0,
                    "{} → {next}: turns {:.1}°",
                    at.name,
                    turn.to_degrees()
                );
            }
            at = cam;
        }
        assert_eq!(at.name, start.name, "12 ccw rotations return");
        assert_eq!(seen.len(), 12);
    }
    Ok(())
}

#[test]
#[ignore = "needs the shared data: EUSBSP_SHARED_DATA (scripts/test sets it where ../shared/data exists)"]
fn real_scene_prepares_with_object_positions() -> TestResult {
    let dir = home005();
    let options = AvdOptions {
        scene_dir: dir.clone(),
        config: config()?,
        classifier: ClassifierSource::Summaries(dir.join("classification_data_vgg.json")),
        positions: PositionSource::Bearings,
        cameras: None,
        fusion_floor: 0.25,
    };
    let scene = prepare(&options)?;
    eprintln!("{scene}");
    assert_eq!(scene.scene, "Home_005_1");
    assert_eq!(scene.images.len(), 744);
    assert_eq!(scene.images.iter().filter(|i| i.registered).count(), 713);
    let detections: usize = scene.images.iter().map(|i| i.detections.len()).sum();
    let summarised = scene
        .images
        .iter()
        .flat_map(|i| &i.detections)
        .filter(|d| d.logit_gamma_mean.is_some())
        .count();
    assert_eq!(summarised, 1861, "every summary matched to its box");
    assert!(detections >= summarised);
    assert_eq!(scene.objects.len(), 12, "the 12 detected instances placed");
    // Bearings from 55+ views meet within ~0.1 m of one point (measured
    // 0.08–0.12 m RMS perpendicular residual). The summaries' ranges are
    // ~1.7× the distance to that point: reported, not used.
    for o in &scene.objects {
        assert!(o.views >= 50, "instance {}: {} views", o.instance, o.views);
        assert!(
            o.spread < 0.2,
            "instance {}: spread {} m",
            o.instance,
            o.spread
        );
        let ratio = o.range_ratio.ok_or("no range ratio")?;
        assert!(
            ratio > 1.0 && ratio < 3.0,
            "instance {}: range ratio {ratio}",
            o.instance
        );
    }
    // Objects on the same table stand close together (3, 4, 17, 19, 23 by
    // the window; 2, 14, 20, 29 on the counter).
    let at = |id: u32| {
        scene
            .objects
            .iter()
            .find(|o| o.instance == id)
            .map(|o| o.position)
            .ok_or("missing")
    };
    for group in [[3, 4, 17, 19, 23].as_slice(), [2, 14, 20, 29].as_slice()] {
        for w in group.windows(2) {
            let (a, b) = (at(w[0])?, at(w[1])?);
            assert!(
                (a[0] - b[0]).hypot(a[1] - b[1]) < 1.0,
                "{} and {} are {:?} {:?}",
                w[0],
                w[1],
                a,
                b
            );
        }
    }
    assert_eq!(
        scene.objects.iter().filter(|o| o.class.is_some()).count(),
        11
    );
    // Every detection of a placed object has a viewpoint.
    for d in scene.images.iter().flat_map(|i| &i.detections) {
        let v = d.viewpoint.ok_or("a detection without viewpoint")?;
        assert!(v[0].abs() <= std::f64::consts::PI && v[1].abs() < 1.0);
    }
    // The scene's detections cover three of the five classes: no training
    // set can be made from it alone, and the error says which are missing.
    let err = eusbsp::prep::avd::training_set(&scene, &summaries(10))
        .err()
        .ok_or("a training set without two classes")?;
    assert!(
        err.to_string()
            .contains("no rows for [\"book jacket\", \"digital clock\"]"),
        "{err}"
    );
    // The action graph for planning: the first image's moves as in
    // annotations.json, the impossible ones absent, every target an image.
    let moves = scene
        .available_moves("000510000010101.jpg")
        .ok_or("unknown image")?;
    let mut expected = vec![
        ("forward", "000510000130101.jpg"),
        ("right", "000510001210101.jpg"),
        ("rotate_ccw", "000510000020101.jpg"),
        ("rotate_cw", "000510000120101.jpg"),
    ];
    let mut got = moves.clone();
    got.sort();
    expected.sort();
    assert_eq!(got, expected);
    for img in &scene.images {
        for (_, target) in scene.available_moves(&img.name).ok_or("unknown image")? {
            assert!(
                scene.images.iter().any(|i| i.name == target),
                "{} → {target}",
                img.name
            );
        }
    }
    assert!(scene.available_moves("nope.jpg").is_none());
    // Round trip through the file.
    let out = tempfile::tempdir()?;
    let path = out.path().join("Home_005_1.scene.json");
    scene.write(&path)?;
    assert_eq!(eusbsp::io::scene_file::SceneFile::read(&path)?, scene);
    let summary = eusbsp::io::inspect::inspect(&path)?;
    assert!(
        summary.contains("images: 744 (713 registered)"),
        "{summary}"
    );
    Ok(())
}

#[test]
fn bearings_triangulate_a_known_point() {
    use eusbsp::prep::avd::{triangulate_bearings, BearingRay};
    // Eight cameras on a circle of 2 m around (1, −0.5), 1.2 m up, looking
    // at the object 0.4 m below them; one ray 40° off.
    let target = [1.0, -0.5, 0.8];
    let mut rays: Vec<BearingRay> = (0..8)
        .map(|i| {
            let a = i as f64 * 0.7;
            let origin = [target[0] + 2.0 * a.cos(), target[1] + 2.0 * a.sin()];
            BearingRay {
                origin,
                height: 1.2,
                heading: (target[1] - origin[1]).atan2(target[0] - origin[0]),
                elevation: (-0.4f64).atan2(2.0),
            }
        })
        .collect();
    rays[3].heading += 40f64.to_radians();
    let f = triangulate_bearings(&rays, 0.05).expect("a point");
    assert_eq!((f.inliers, f.outliers), (7, 1));
    for k in 0..3 {
        assert!((f.position[k] - target[k]).abs() < 1e-9, "{:?}", f.position);
    }
    assert!(f.spread < 1e-9);
    // Parallel rays have no intersection.
    let parallel: Vec<BearingRay> = (0..3)
        .map(|i| BearingRay {
            origin: [0.0, i as f64],
            height: 1.0,
            heading: 0.0,
            elevation: 0.0,
        })
        .collect();
    assert!(triangulate_bearings(&parallel, 0.05).is_none());
}

#[test]
fn fusion_rejects_outliers_and_reports_the_spread() {
    let mut pts: Vec<[f64; 3]> = (0..9).map(|i| [1.0 + 0.01 * i as f64, 2.0, 0.5]).collect();
    pts.push([5.0, 5.0, 0.5]);
    let f = fuse_points(&pts, 0.1).expect("points");
    assert_eq!((f.inliers, f.outliers), (9, 1));
    assert!((f.position[0] - 1.04).abs() < 1e-12 && (f.position[1] - 2.0).abs() < 1e-12);
    let rms = ((0..9)
        .map(|i| (0.01 * i as f64 - 0.04).powi(2))
        .sum::<f64>()
        / 9.0)
        .sqrt();
    assert!((f.spread - rms).abs() < 1e-12);
    assert!(fuse_points(&[], 0.1).is_none());
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> Result<PathBuf, Box<dyn Error>> {
    let p = dir.join(name);
    std::fs::write(&p, bytes)?;
    Ok(p)
}

#[test]
fn bad_files_are_rejected_with_their_name_and_item() -> TestResult {
    let dir = tempfile::tempdir()?;
    // A box of 5 numbers, a difficulty outside 1–5, a missing move.
    let moves = r#""rotate_ccw": "", "rotate_cw": "", "forward": "", "backward": "", "left": "", "right": """#;
    let cases = [
        (
            format!(r#"{{"000510000010101.jpg": {{"bounding_boxes": [[1, 2, 3, 4, 5]], {moves}}}}}"#),
            "annotations.json: 000510000010101.jpg: bounding_boxes[0] = [1,2,3,4,5]: expected 6 integers",
        ),
        (
            format!(r#"{{"000510000010101.jpg": {{"bounding_boxes": [[1, 2, 3, 4, 5, 9]], {moves}}}}}"#),
            "difficulty 1–5",
        ),
        (
            r#"{"000510000010101.jpg": {"bounding_boxes": []}}"#.to_string(),
            "no `rotate_ccw` move",
        ),
    ];
    for (json, expected) in cases {
        let ann = write(dir.path(), "annotations.json", json.as_bytes())?;
        let msg = read_annotations(&ann)
            .err()
            .ok_or_else(|| format!("accepted {json}"))?
            .to_string();
        assert!(msg.contains(expected), "{msg} lacks {expected}");
    }
    // Not a MAT-file, and a truncated real one.
    let bad = write(dir.path(), "image_structs.mat", b"hello")?;
    let msg = ImageStructs::read(&bad)
        .err()
        .ok_or("accepted text")?
        .to_string();
    assert!(
        msg.contains("image_structs.mat: 5 bytes: not a MAT-file"),
        "{msg}"
    );
    Ok(())
}

#[test]
#[ignore = "needs the shared data: EUSBSP_SHARED_DATA (scripts/test sets it where ../shared/data exists)"]
fn real_truncated_image_structs_are_rejected() -> TestResult {
    let dir = tempfile::tempdir()?;
    let bytes = std::fs::read(home005().join("image_structs.mat"))?;
    let cut = write(dir.path(), "cut.mat", &bytes[..bytes.len() / 2])?;
    let msg = ImageStructs::read(&cut)
        .err()
        .ok_or("accepted a truncated file")?
        .to_string();
    assert!(msg.contains("cut.mat: truncated: element"), "{msg}");
    Ok(())
}

/// One flipped byte in the compressed data panics the MAT reader inside
/// (a corrupt deflate stream): `prep avd` prints one error line naming the
/// file, and no panic message or backtrace, even with RUST_BACKTRACE set.
#[test]
#[ignore = "needs the shared data: EUSBSP_SHARED_DATA (scripts/test sets it where ../shared/data exists)"]
fn real_corrupt_image_structs_give_one_error_line_and_no_backtrace() -> TestResult {
    let dir = tempfile::tempdir()?;
    let scene = dir.path().join("scene");
    std::fs::create_dir(&scene)?;
    std::fs::copy(
        home005().join("annotations.json"),
        scene.join("annotations.json"),
    )?;
    let mut bytes = std::fs::read(home005().join("image_structs.mat"))?;
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x40;
    write(&scene, "image_structs.mat", &bytes)?;
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .args(["prep", "avd"])
        .arg(&scene)
        .arg("--config")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("data-prep/avd-home005.toml"))
        .arg("--out")
        .arg(dir.path().join("s.scene.json"))
        .env("RUST_BACKTRACE", "1")
        .output()?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("image_structs.mat: the MAT-file reader failed on malformed data"),
        "{stderr}"
    );
    Ok(())
}

#[test]
fn edge_cases_of_the_mat_format() -> TestResult {
    // A MAT v5 file written in the real layout: one registered and one
    // unregistered image (empty R, t, quat, ids), char ids, −1 moves.
    use matrw::{matfile, matvar};
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("image_structs.mat");
    let mat = matfile!(
        image_structs: matvar!([
            {
                image_name: "000510000010101.jpg",
                t: matvar!([[0.0], [0.0], [0.0]]),
                R: matvar!([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
                world_pos: matvar!([[0.0], [0.0], [0.0]]),
                direction: matvar!([[0.0], [0.0], [1.0]]),
                quat: matvar!([[1.0], [0.0], [0.0], [0.0]]),
                scaled_world_pos: matvar!([[0.0], [0.0], [0.0]]),
                image_id: "1",
                camera_id: "1",
                cluster_id: 0.0,
                rotate_cw: -1.0,
                rotate_ccw: "000510000020101.jpg",
                translate_forward: -1.0,
                translate_backward: -1.0,
                translate_right: -1.0,
                translate_left: -1.0,
            },
            {
                image_name: "000510000020101.jpg",
                t: matvar!([]),
                R: matvar!([]),
                world_pos: matvar!([[1.0], [0.0], [0.0]]),
                direction: matvar!([[1.0], [0.0], [0.0]]),
                quat: matvar!([]),
                scaled_world_pos: matvar!([[1.0], [0.0], [0.0]]),
                image_id: "",
                camera_id: "",
                cluster_id: 0.0,
                rotate_cw: "000510000010101.jpg",
                rotate_ccw: -1.0,
                translate_forward: -1.0,
                translate_backward: -1.0,
                translate_right: -1.0,
                translate_left: -1.0,
            },
        ]),
        scale: matvar!(1000.0)
    );
    matrw::save_matfile_v7(&path.display().to_string(), mat, true).map_err(|e| format!("{e:?}"))?;
    let structs = ImageStructs::read(&path)?;
    assert_eq!(structs.scale, 1000.0);
    assert_eq!(structs.cameras.len(), 2);
    assert!(structs.cameras[0].rotation.is_some());
    assert!(structs.cameras[1].rotation.is_none() && structs.cameras[1].translation.is_none());
    assert_eq!(
        structs.cameras[0].moves[0].as_deref(),
        Some("000510000020101.jpg")
    );
    assert_eq!(structs.cameras[0].moves[1], None);
    assert_eq!(
        structs.cameras[1].moves[1].as_deref(),
        Some("000510000010101.jpg")
    );
    // Up from the one registered camera: −y; the unregistered one is placed
    // from its world_pos and direction.
    let floor = FloorFrame::from_cameras(&structs)?;
    assert!((floor.up - nalgebra::Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
    let (pose, _) = floor.camera_pose(&structs.cameras[1]);
    assert!((pose[0] - 1.0).abs() < 1e-12 && pose[2].abs() < 1e-12);
    // A detection straight ahead at 2 m, 10° up, from the registered camera
    // (looking along world z = floor −y, since y = up × x = −z... see FloorFrame).
    let p = floor.detection_point(&structs.cameras[0], 0.0, 10f64.to_radians(), 2.0);
    let (expected, h) = floor.to_floor(
        &(nalgebra::Vector3::new(0.0, -(10f64.to_radians().sin()), 10f64.to_radians().cos()) * 2.0),
    );
    assert!(
        (p[0] - expected[0]).abs() < 1e-12
            && (p[1] - expected[1]).abs() < 1e-12
            && (p[2] - h).abs() < 1e-12
    );
    assert!(
        (p[2] - 2.0 * 10f64.to_radians().sin()).abs() < 1e-12,
        "elevation raises the point"
    );
    Ok(())
}

/// A small scene in the real AVD formats: two capture points 1 m apart,
/// twelve images each 30° apart (rotate_ccw/cw cycles, forward/backward
/// between the points along +x), three objects; `image_structs.mat` with
/// world units of 0.5 m (scale 500) and the floor plane x–z (up = −y),
/// 16-bit depth PNGs (mm, 0 = missing) and a COLMAP `cameras.txt`.
struct Fixture {
    dir: tempfile::TempDir,
    /// Objects' true positions in the floor frame, metres: [x, y, height].
    objects: Vec<(u32, [f64; 3])>,
    moves: BTreeMap<String, [Option<String>; 6]>,
}

const W: u32 = 320;
const H: u32 = 180;
const F: f64 = 200.0;

fn image_name(index: usize) -> String {
    format!("0005100{index:04}0101.jpg")
}

fn fixture() -> Result<Fixture, Box<dyn Error>> {
    use matrw::{matfile, matvar, MatVariable};
    let dir = tempfile::tempdir()?;
    let root = dir.path();
    std::fs::create_dir_all(root.join("high_res_depth"))?;
    std::fs::create_dir_all(root.join("jpg_rgb"))?;
    let unit = 0.5; // metres per world unit
                    // Floor point (x, y) and height h, metres → world (x, −h, y) in units.
    let world = |p: [f64; 3]| nalgebra::Vector3::new(p[0], -p[2], p[1]) / unit;
    let camera_height = 1.0;
    let objects = vec![
        (1u32, [2.5, 0.4, 0.8]),
        (2, [0.5, 2.0, 0.3]),
        (3, [-1.5, -1.0, 1.2]),
    ];
    let points = [[0.0, 0.0], [1.0, 0.0]];
    let mut annotations = serde_json::Map::new();
    let mut structs = Vec::new();
    let mut moves = BTreeMap::new();
    for (p, at) in points.iter().enumerate() {
        for k in 0..12 {
            let index = p * 12 + k + 1;
            let name = image_name(index);
            let phi = (k as f64 * 30.0).to_radians();
            let forward = nalgebra::Vector3::new(phi.cos(), 0.0, phi.sin());
            let down = nalgebra::Vector3::new(0.0, 1.0, 0.0);
            let right = down.cross(&forward);
            let r = nalgebra::Matrix3::from_rows(&[
                right.transpose(),
                down.transpose(),
                forward.transpose(),
            ]);
            let centre = world([at[0], at[1], camera_height]);
            let t = -(r * centre);
            let ring = |j: usize| image_name(p * 12 + (j % 12) + 1);
            let mut m: [Option<String>; 6] = Default::default();
            m[0] = Some(ring(k + 1)); // rotate_ccw: yaw + 30°
            m[1] = Some(ring(k + 11)); // rotate_cw
            if k == 0 && p == 0 {
                m[2] = Some(image_name(13)); // forward to the second point
            }
            if k == 0 && p == 1 {
                m[3] = Some(image_name(1)); // backward to the first
            }
            // Boxes and depth: each visible object as a 9×9 box at its
            // projected centre, depth = its z in the camera.
            let mut depth = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(W, H);
            // RGB: grey, each object's box in its own colour.
            let mut rgb = image::RgbImage::from_pixel(W, H, image::Rgb([90, 90, 90]));
            let mut boxes = Vec::new();
            for (id, o) in &objects {
                let pc = r * (world(*o) - centre) * unit;
                if pc.z < 0.3 {
                    continue;
                }
                let (u, v) = (
                    F * pc.x / pc.z + W as f64 / 2.0,
                    F * pc.y / pc.z + H as f64 / 2.0,
                );
                let (u, v) = (u.round() as i64, v.round() as i64);
                if u < 5 || v < 5 || u >= W as i64 - 5 || v >= H as i64 - 5 {
                    continue;
                }
                let mm = (pc.z * 1000.0).round() as u16;
                for y in v - 4..=v + 4 {
                    for x in u - 4..=u + 4 {
                        // Two pixels in three missing (a median over zeros
                        // would be 0); object 3 wholly missing in image 4.
                        let missing = (x + y) % 3 != 0 || (*id == 3 && index == 4);
                        depth.put_pixel(
                            x as u32,
                            y as u32,
                            image::Luma([if missing { 0 } else { mm }]),
                        );
                        let c = (*id * 70) as u8;
                        rgb.put_pixel(x as u32, y as u32, image::Rgb([c, 255 - c, (k * 20) as u8]));
                    }
                }
                let difficulty = 1 + (index + *id as usize) % 5;
                boxes.push(serde_json::json!([
                    u - 4,
                    v - 4,
                    u + 4,
                    v + 4,
                    id,
                    difficulty
                ]));
            }
            rgb.save(root.join("jpg_rgb").join(&name))?;
            depth.save(
                root.join("high_res_depth")
                    .join(name.replace("01.jpg", "03.png")),
            )?;
            let mut entry = serde_json::Map::new();
            entry.insert("bounding_boxes".into(), boxes.into());
            for (j, (key, _)) in MOVES.iter().enumerate() {
                entry.insert((*key).into(), m[j].clone().unwrap_or_default().into());
            }
            annotations.insert(name.clone(), entry.into());
            let target = |j: usize| -> MatVariable {
                match &m[j] {
                    Some(s) => MatVariable::from(s.as_str()),
                    None => matvar!(-1.0),
                }
            };
            let column = |v: nalgebra::Vector3<f64>| matvar!([[(v.x)], [(v.y)], [(v.z)]]);
            structs.push(matvar!({
                image_name: (name.as_str()),
                t: (column(t)),
                R: (matvar!([
                    [(r[(0, 0)]), (r[(0, 1)]), (r[(0, 2)])],
                    [(r[(1, 0)]), (r[(1, 1)]), (r[(1, 2)])],
                    [(r[(2, 0)]), (r[(2, 1)]), (r[(2, 2)])]
                ])),
                world_pos: (column(centre)),
                direction: (column(forward)),
                quat: (matvar!([[1.0], [0.0], [0.0], [0.0]])),
                scaled_world_pos: (column(centre * 500.0)),
                image_id: (index.to_string().as_str()),
                camera_id: "1",
                cluster_id: (p as f64),
                rotate_cw: (target(1)),
                rotate_ccw: (target(0)),
                translate_forward: (target(2)),
                translate_backward: (target(3)),
                translate_right: (target(5)),
                translate_left: (target(4)),
            }));
            moves.insert(name, m);
        }
    }
    std::fs::write(
        root.join("annotations.json"),
        serde_json::to_string(&annotations)?,
    )?;
    let mat = matfile!(image_structs: MatVariable::from(structs), scale: matvar!(500.0));
    matrw::save_matfile_v7(
        &root.join("image_structs.mat").display().to_string(),
        mat,
        true,
    )
    .map_err(|e| format!("{e:?}"))?;
    std::fs::write(
        root.join("cameras.txt"),
        format!("# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n# Number of cameras: 1\n1 OPENCV {W} {H} {F} {F} {} {} 0 0 0 0\n", W / 2, H / 2),
    )?;
    Ok(Fixture {
        dir,
        objects,
        moves,
    })
}

/// Preparing the fixture `fx` from depth with `classifier`.
fn fixture_options(fx: &Fixture, classifier: ClassifierSource) -> AvdOptions {
    AvdOptions {
        scene_dir: fx.dir.path().to_path_buf(),
        config: fixture_config(),
        classifier,
        positions: PositionSource::Depth,
        cameras: None,
        fusion_floor: 0.1,
    }
}

fn fixture_config() -> SceneConfig {
    SceneConfig {
        scene: "Home_005_1".into(),
        classes: vec!["a".into(), "b".into()],
        instances: BTreeMap::new(),
    }
}

#[test]
fn fixture_round_trip_recovers_positions_from_depth() -> TestResult {
    let fx = fixture()?;
    let options = fixture_options(&fx, ClassifierSource::None);
    let scene = prepare(&options)?;
    assert_eq!(scene.images.len(), 24);
    assert!((scene.floor_frame.metres_per_unit - 0.5).abs() < 1e-15);
    assert!(scene.floor_frame.camera_height_range < 1e-9);
    for (id, truth) in &fx.objects {
        let o = scene
            .objects
            .iter()
            .find(|o| o.instance == *id)
            .ok_or("object not placed")?;
        let err = ((o.position[0] - truth[0]).powi(2)
            + (o.position[1] - truth[1]).powi(2)
            + (o.position[2] - truth[2]).powi(2))
        .sqrt();
        eprintln!(
            "object {id}: error {err:.4} m, {} views, spread {:.4} m",
            o.views, o.spread
        );
        assert!(err < 0.02, "object {id} off by {err} m");
    }
    // Camera poses on the floor plane: x, y, yaw = 30°·k.
    for img in &scene.images {
        let index = ImageName::parse(&img.name)?.index as usize;
        let k = (index - 1) % 12;
        let yaw = (k as f64 * 30.0).to_radians();
        let d = (img.pose[2] - yaw + 3.0 * std::f64::consts::PI)
            .rem_euclid(2.0 * std::f64::consts::PI)
            - std::f64::consts::PI;
        assert!(d.abs() < 1e-9, "{}: yaw {}", img.name, img.pose[2]);
        assert!((img.camera_height - 1.0).abs() < 1e-9);
    }
    // The action graph equals the fixture's annotations.
    for img in &scene.images {
        let expected = &fx.moves[&img.name];
        for (j, (key, _)) in MOVES.iter().enumerate() {
            assert_eq!(
                img.moves.get(*key),
                Some(&expected[j]),
                "{} {key}",
                img.name
            );
        }
    }
    // Boxes of every difficulty were read.
    let difficulties: BTreeSet<u8> = scene
        .images
        .iter()
        .flat_map(|i| i.detections.iter().map(|d| d.difficulty))
        .collect();
    assert_eq!(difficulties, (1..=5).collect());
    Ok(())
}

#[test]
fn a_scene_gives_a_training_set_of_its_classified_detections() -> TestResult {
    use eusbsp::io::scene_file::{
        FloorFrameRecord, SceneDetection, SceneFile, SceneImage, SceneObject,
    };
    let detection = |instance: u32, psi: f64, mean: f64| SceneDetection {
        instance,
        bbox: [0, 0, 1, 1],
        difficulty: 1,
        viewpoint: Some([psi, 0.1]),
        gamma: None,
        logit_gamma_mean: Some(vec![mean]),
        logit_gamma_cov: Some(vec![vec![0.2]]),
        cpv: None,
        bearing: None,
        elevation: None,
        range: None,
    };
    let object = |instance: u32, class: Option<&str>| SceneObject {
        instance,
        name: None,
        position: [0.0; 3],
        yaw: 0.0,
        class: class.map(String::from),
        views: 1,
        outliers: 0,
        spread: 0.0,
        range_ratio: None,
    };
    let scene = SceneFile {
        format: eusbsp::io::scene_file::SCENE_FORMAT.into(),
        version: 1,
        scene: "Home_005_1".into(),
        classes: vec!["a".into(), "b".into()],
        floor_frame: FloorFrameRecord {
            up: [0.0, 0.0, 1.0],
            x_axis: [1.0, 0.0, 0.0],
            y_axis: [0.0, 1.0, 0.0],
            metres_per_unit: 1.0,
            camera_height_range: 0.0,
        },
        images: vec![SceneImage {
            name: "000510000010101.jpg".into(),
            pose: [0.0; 3],
            camera_height: 1.0,
            registered: true,
            moves: BTreeMap::new(),
            // Instance 3 has no ground-truth class: left out.
            detections: vec![
                detection(1, 0.5, 1.5),
                detection(2, -0.5, -1.0),
                detection(3, 0.0, 0.0),
            ],
        }],
        objects: vec![object(1, Some("a")), object(2, Some("b")), object(3, None)],
    };
    let set = eusbsp::prep::avd::training_set(&scene, &summaries(12))?;
    assert_eq!(set.samples.len(), 2);
    assert_eq!((set.samples[0].class, set.samples[1].class), (0, 1));
    assert_eq!(set.samples[1].viewpoint.psi, -0.5);
    assert_eq!(set.samples[0].logit_gamma_mean[0], 1.5);
    assert_eq!(set.samples[0].cloud_size, 12);
    Ok(())
}

/// The fixture classifier (tests/fixtures/classifier/split.toml) with two
/// candidates (needs ONNX Runtime).
fn onnx_classifier() -> Result<ClassifierSource, Box<dyn Error>> {
    common::require_onnxruntime();
    let mut config = eusbsp::prep::classifier::ClassifierConfig::read(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/classifier/split.toml"),
    )?;
    config.candidates = vec![3, 7];
    Ok(ClassifierSource::Onnx(config))
}

#[test]
#[ignore = "needs ONNX Runtime: ORT_DYLIB_PATH (scripts/test installs it)"]
fn fixture_crops_are_classified_into_clouds() -> TestResult {
    let classifier = onnx_classifier()?;
    let fx = fixture()?;
    let options = fixture_options(&fx, classifier);
    let scene = prepare(&options)?;
    let detections: Vec<_> = scene.images.iter().flat_map(|i| &i.detections).collect();
    assert!(!detections.is_empty());
    for d in &detections {
        let cloud = d.gamma.as_ref().ok_or("a detection without a cloud")?;
        assert_eq!(cloud.len(), 10);
        for g in cloud {
            assert_eq!(g.len(), 2);
            assert!((g.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }
    // The same spec gives the same clouds (fixed realizations).
    assert_eq!(prepare(&options)?, scene);
    // The clouds make a training set with their own |W| (no --cloud-size).
    let with_class = SceneConfig {
        instances: [("1", "a"), ("2", "b"), ("3", "b")]
            .into_iter()
            .map(|(id, class)| {
                (
                    id.to_string(),
                    eusbsp::prep::avd::InstanceConfig {
                        class: class.into(),
                        name: None,
                        reference_image: None,
                    },
                )
            })
            .collect(),
        ..fixture_config()
    };
    let scene = prepare(&AvdOptions {
        config: with_class,
        ..options
    })?;
    let set = eusbsp::prep::avd::training_set(&scene, &Default::default())?;
    assert_eq!(set.samples.len(), detections.len());
    assert!(set.samples.iter().all(|s| s.cloud_size == 10));
    Ok(())
}

/// The error of preparing the fixture without `missing` (a path inside
/// it), and that path.
fn prepared_without(
    missing: &Path,
    classifier: ClassifierSource,
) -> Result<(String, String), Box<dyn Error>> {
    let fx = fixture()?;
    let victim = fx.dir.path().join(missing);
    std::fs::remove_file(&victim)?;
    let options = fixture_options(&fx, classifier);
    let msg = prepare(&options)
        .err()
        .ok_or(format!("prepared without {}", missing.display()))?
        .to_string();
    Ok((msg, victim.display().to_string()))
}

#[test]
fn a_missing_depth_image_names_the_file() -> TestResult {
    let depth = Path::new("high_res_depth").join(image_name(1).replace("01.jpg", "03.png"));
    let (msg, victim) = prepared_without(&depth, ClassifierSource::None)?;
    assert!(
        msg.contains(&victim) && msg.contains("cannot read the depth image"),
        "{msg}"
    );
    Ok(())
}

#[test]
#[ignore = "needs ONNX Runtime: ORT_DYLIB_PATH (scripts/test installs it)"]
fn an_image_missing_from_jpg_rgb_names_the_file() -> TestResult {
    let classifier = onnx_classifier()?;
    let rgb = Path::new("jpg_rgb").join(image_name(1));
    let (msg, victim) = prepared_without(&rgb, classifier)?;
    assert!(
        msg.contains(&victim) && msg.contains("jpg_rgb/ is needed"),
        "{msg}"
    );
    Ok(())
}

fn summaries(cloud_size: usize) -> eusbsp::prep::avd::SceneTrainingOptions {
    eusbsp::prep::avd::SceneTrainingOptions {
        cloud_size: Some(cloud_size),
        ..Default::default()
    }
}

/// `eusbsp prep avd --classifier SPEC` on the fixture: with every image it
/// writes the scene and the training set; without one it fails naming the
/// image and leaves neither file (nor a temporary one) behind.
#[test]
#[ignore = "needs ONNX Runtime: ORT_DYLIB_PATH (scripts/test installs it)"]
fn the_command_writes_all_or_nothing() -> TestResult {
    onnx_classifier()?;
    let fx = fixture()?;
    let work = tempfile::tempdir()?;
    let classifiers = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/classifier");
    let spec = work.path().join("classifier.toml");
    common::edited_toml(&classifiers.join("split.toml"), &spec, |t| {
        common::set(
            t,
            "trunk",
            classifiers.join("trunk.onnx").display().to_string(),
        );
        common::set(
            t,
            "head",
            classifiers.join("head.onnx").display().to_string(),
        );
        common::set(t, "candidates", vec![3, 7]);
    })?;
    let config = work.path().join("scene.toml");
    std::fs::write(
        &config,
        "scene = \"Home_005_1\"\nclasses = [\"a\", \"b\"]\n[instances]\n1 = { class = \"a\" }\n2 = { class = \"b\" }\n",
    )?;
    let out = work.path().join("out");
    std::fs::create_dir_all(&out)?;
    let run = || {
        std::process::Command::new(env!("CARGO_BIN_EXE_eusbsp"))
            .arg("prep")
            .arg("avd")
            .arg(fx.dir.path())
            .arg("--config")
            .arg(&config)
            .arg("--classifier")
            .arg(&spec)
            .arg("--out")
            .arg(out.join("s.scene.json"))
            .arg("--training-set")
            .arg(out.join("t.csv"))
            .output()
    };
    let ok = run()?;
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(out.join("s.scene.json").exists() && out.join("t.csv").exists());
    for f in ["s.scene.json", "t.csv"] {
        std::fs::remove_file(out.join(f))?;
    }
    let victim = fx.dir.path().join("jpg_rgb").join(image_name(13));
    std::fs::remove_file(&victim)?;
    let failed = run()?;
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert!(!failed.status.success());
    assert!(stderr.contains(&victim.display().to_string()), "{stderr}");
    let left: Vec<_> = std::fs::read_dir(&out)?.collect();
    assert!(left.is_empty(), "files left behind: {left:?}");
    Ok(())
}
