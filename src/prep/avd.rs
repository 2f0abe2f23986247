//! Active Vision Dataset scenes (data preparation, Sec. 5.C): camera poses
//! from `image_structs.mat`, boxes and moves from `annotations.json`,
//! precomputed classifier summaries, the floor plane, the action graph, the
//! objects' positions fused across views, and each detection's viewpoint.
//!
//! A scene folder `<Scene>_<NNN>_<scan>/` holds `annotations.json` and
//! `image_structs.mat` (and `jpg_rgb/`, `high_res_depth/`, which this
//! stage reads only to classify crops or measure depth).

use super::mat::{self, MatFile};
use crate::scene_file::{
    FloorFrameRecord, SceneDetection, SceneFile, SceneImage, SceneObject, SCENE_FORMAT,
};
use crate::{Error, Result};
use matrw::MatVariable;
use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The six moves of the image graph, with their `image_structs.mat` fields.
pub const MOVES: [(&str, &str); 6] = [
    ("rotate_ccw", "rotate_ccw"),
    ("rotate_cw", "rotate_cw"),
    ("forward", "translate_forward"),
    ("backward", "translate_backward"),
    ("left", "translate_left"),
    ("right", "translate_right"),
];

/// The fields of an image name: 15 digits, then `.jpg`/`.png`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageName {
    /// 0 Home, 1 Office.
    pub scene_type: u8,
    pub scene_number: u16,
    pub scan: u8,
    /// 1-based; twelve consecutive indices per capture point.
    pub index: u32,
    pub camera: u8,
    /// 1 RGB, 3 high-resolution depth.
    pub kind: u8,
}

impl ImageName {
    pub fn parse(name: &str) -> Result<Self> {
        let stem = name.split('.').next().unwrap_or("");
        let bad = || {
            Error::invalid(
                "image name",
                format!("{name:?}: expected 15 digits (type, scene, scan, index, camera, kind) and an extension"),
            )
        };
        if stem.len() != 15 || !stem.bytes().all(|b| b.is_ascii_digit()) {
            return Err(bad());
        }
        let field = |a: usize, b: usize| stem[a..b].parse::<u32>().map_err(|_| bad());
        Ok(Self {
            scene_type: field(0, 1)? as u8,
            scene_number: field(1, 4)? as u16,
            scan: field(4, 5)? as u8,
            index: field(5, 11)?,
            camera: field(11, 13)? as u8,
            kind: field(13, 15)? as u8,
        })
    }

    /// `Home_005_1`.
    pub fn scene(&self) -> String {
        let kind = if self.scene_type == 0 {
            "Home"
        } else {
            "Office"
        };
        format!("{kind}_{:03}_{}", self.scene_number, self.scan)
    }
}

/// One camera of `image_structs.mat`.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraPose {
    pub name: String,
    /// World → camera rotation and translation; `None` when unregistered.
    pub rotation: Option<Matrix3<f64>>,
    pub translation: Option<Vector3<f64>>,
    /// Camera centre −Rᵀt (set even for unregistered images).
    pub world_pos: Vector3<f64>,
    /// Optical axis Rᵀe_z.
    pub direction: Vector3<f64>,
    /// The moves' targets, in [`MOVES`] order; `None` where the .mat has −1.
    pub moves: [Option<String>; 6],
}

/// `image_structs.mat`: the cameras and the scale (world units × scale = mm).
#[derive(Debug, Clone, PartialEq)]
pub struct ImageStructs {
    pub scale: f64,
    pub cameras: Vec<CameraPose>,
}

fn vector3(v: &MatVariable) -> Option<Vector3<f64>> {
    mat::numbers(v)
        .filter(|x| x.len() == 3)
        .map(|x| Vector3::new(x[0], x[1], x[2]))
}

/// A move field: an image name, or the number −1 (or empty) for none.
fn move_target(v: &MatVariable) -> std::result::Result<Option<String>, String> {
    if let Some(t) = mat::text(v) {
        return Ok((!t.is_empty()).then_some(t));
    }
    if mat::is_empty(v) {
        return Ok(None);
    }
    match mat::numbers(v).as_deref() {
        Some([x]) if *x == -1.0 => Ok(None),
        other => Err(format!("expected an image name or −1, got {other:?}")),
    }
}

impl ImageStructs {
    /// Reads the struct array `image_structs` and `scale`.
    pub fn read(path: &Path) -> Result<Self> {
        let file = MatFile::read(path)?;
        let err = |message: String| Error::File {
            path: path.to_path_buf(),
            message,
        };
        let scale = mat::numbers(file.variable("scale")?)
            .and_then(|v| v.first().copied())
            .ok_or_else(|| err("`scale` is not a number".into()))?;
        let structs = file.variable("image_structs")?;
        let MatVariable::StructureArray(array) = structs else {
            return Err(err("`image_structs` is not a struct array".into()));
        };
        let mut cameras = Vec::with_capacity(array.value.len());
        for (i, s) in array.value.iter().enumerate() {
            let field_err = |field: &str, what: String| {
                err(format!("image_structs({}).{field}: {what}", i + 1))
            };
            let name = mat::text(&s["image_name"])
                .filter(|n| !n.is_empty())
                .ok_or_else(|| field_err("image_name", "expected the image's name".into()))?;
            let world_pos = vector3(&s["world_pos"])
                .ok_or_else(|| field_err("world_pos", "expected 3 numbers".into()))?;
            let direction = vector3(&s["direction"])
                .ok_or_else(|| field_err("direction", "expected 3 numbers".into()))?;
            let (rotation, translation) = if mat::is_empty(&s["R"]) {
                (None, None)
            } else {
                let r = mat::numbers(&s["R"])
                    .filter(|r| r.len() == 9)
                    .ok_or_else(|| {
                        field_err("R", "expected a 3×3 matrix or an empty array".into())
                    })?;
                let t = vector3(&s["t"])
                    .ok_or_else(|| field_err("t", "expected 3 numbers with R".into()))?;
                // MATLAB stores column-major, as nalgebra does.
                (Some(Matrix3::from_column_slice(&r)), Some(t))
            };
            let mut moves: [Option<String>; 6] = Default::default();
            for (k, (_, field)) in MOVES.iter().enumerate() {
                moves[k] = move_target(&s[*field]).map_err(|m| field_err(field, m))?;
            }
            cameras.push(CameraPose {
                name,
                rotation,
                translation,
                world_pos,
                direction,
                moves,
            });
        }
        Ok(Self { scale, cameras })
    }
}

/// A box of `annotations.json`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoundingBox {
    pub xmin: i64,
    pub ymin: i64,
    pub xmax: i64,
    pub ymax: i64,
    pub instance: u32,
    pub difficulty: u8,
}

/// One image of `annotations.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct Annotation {
    pub boxes: Vec<BoundingBox>,
    /// In [`MOVES`] order; `None` for `""`.
    pub moves: [Option<String>; 6],
}

/// Reads `annotations.json`: image name → boxes and moves.
pub fn read_annotations(path: &Path) -> Result<BTreeMap<String, Annotation>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let err = |message: String| Error::File {
        path: path.to_path_buf(),
        message,
    };
    let raw: BTreeMap<String, serde_json::Value> = serde_json::from_str(&text)
        .map_err(|e| err(format!("expected an object keyed by image name: {e}")))?;
    let mut out = BTreeMap::new();
    for (name, value) in raw {
        let item = |what: String| err(format!("{name}: {what}"));
        let boxes_json = value
            .get("bounding_boxes")
            .and_then(|b| b.as_array())
            .ok_or_else(|| item("no `bounding_boxes` list".into()))?;
        let mut boxes = Vec::with_capacity(boxes_json.len());
        for (k, b) in boxes_json.iter().enumerate() {
            let nums: Option<Vec<i64>> = b
                .as_array()
                .map(|a| a.iter().map(|v| v.as_i64()).collect::<Option<Vec<_>>>())
                .flatten();
            let bad = || {
                item(format!(
                    "bounding_boxes[{k}] = {b}: expected 6 integers [xmin, ymin, xmax, ymax, instance_id, difficulty]"
                ))
            };
            let nums = nums.filter(|n| n.len() == 6).ok_or_else(bad)?;
            if !(1..=5).contains(&nums[5]) || nums[4] < 0 || nums[0] > nums[2] || nums[1] > nums[3]
            {
                return Err(item(format!(
                    "bounding_boxes[{k}] = {b}: needs xmin ≤ xmax, ymin ≤ ymax, an instance id ≥ 0 and difficulty 1–5"
                )));
            }
            boxes.push(BoundingBox {
                xmin: nums[0],
                ymin: nums[1],
                xmax: nums[2],
                ymax: nums[3],
                instance: nums[4] as u32,
                difficulty: nums[5] as u8,
            });
        }
        let mut moves: [Option<String>; 6] = Default::default();
        for (k, (key, _)) in MOVES.iter().enumerate() {
            let m = value
                .get(*key)
                .and_then(|m| m.as_str())
                .ok_or_else(|| item(format!("no `{key}` move (an image name or \"\")")))?;
            moves[k] = (!m.is_empty()).then(|| m.to_string());
        }
        out.insert(name, Annotation { boxes, moves });
    }
    Ok(out)
}

/// One detection's precomputed classifier summary
/// (`classification_data_vgg.json`).
#[derive(Debug, Clone, PartialEq)]
pub struct ClassifiedDetection {
    pub instance: u32,
    pub difficulty: u8,
    /// Radians, box centre in the camera frame (bearing positive to the left).
    pub bearing: f64,
    pub elevation: f64,
    /// Metres; `None` where depth was missing (stored as 0).
    pub range: Option<f64>,
    pub lgamma_mean: Vec<f64>,
    pub lgamma_cov: Vec<Vec<f64>>,
    pub cpv: Vec<f64>,
}

#[derive(Deserialize)]
struct RawClassified {
    #[serde(rename = "DA")]
    da: Vec<Vec<f64>>,
    #[serde(rename = "Angles")]
    angles: Vec<Vec<f64>>,
    #[serde(rename = "Range")]
    range: Vec<f64>,
    #[serde(rename = "LG expectation")]
    mean: Vec<Vec<f64>>,
    #[serde(rename = "LG covariance")]
    cov: Vec<Vec<f64>>,
    #[serde(rename = "CPV")]
    cpv: Vec<Vec<f64>>,
}

/// Reads per-image classifier summaries: parallel lists per image, `DA` =
/// [instance, difficulty], `Angles` = [bearing, elevation] in degrees,
/// `Range` (0 = no depth), `LG expectation` (m − 1), `LG covariance` (upper
/// triangle row by row), `CPV` (m).
pub fn read_classifications(
    path: &Path,
    m: usize,
) -> Result<BTreeMap<String, Vec<ClassifiedDetection>>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let err = |message: String| Error::File {
        path: path.to_path_buf(),
        message,
    };
    let raw: BTreeMap<String, RawClassified> =
        serde_json::from_str(&text).map_err(|e| err(e.to_string()))?;
    let d = m.saturating_sub(1);
    let mut out = BTreeMap::new();
    for (name, r) in raw {
        let n = r.da.len();
        if [
            r.angles.len(),
            r.range.len(),
            r.mean.len(),
            r.cov.len(),
            r.cpv.len(),
        ]
        .iter()
        .any(|&l| l != n)
        {
            return Err(err(format!("{name}: the lists DA, Angles, Range, LG expectation, LG covariance, CPV differ in length")));
        }
        let mut dets = Vec::with_capacity(n);
        for k in 0..n {
            let item = |what: String| err(format!("{name}: detection {k}: {what}"));
            let (da, angles) = (&r.da[k], &r.angles[k]);
            if da.len() != 2 || angles.len() != 2 {
                return Err(item("DA and Angles need 2 numbers each".into()));
            }
            if r.mean[k].len() != d || r.cov[k].len() != d * (d + 1) / 2 || r.cpv[k].len() != m {
                return Err(item(format!(
                    "expected {d} logit means, {} covariance entries and {m} probabilities for {m} classes",
                    d * (d + 1) / 2
                )));
            }
            let mut cov = vec![vec![0.0; d]; d];
            let mut idx = 0;
            for i in 0..d {
                for j in i..d {
                    cov[i][j] = r.cov[k][idx];
                    cov[j][i] = r.cov[k][idx];
                    idx += 1;
                }
            }
            dets.push(ClassifiedDetection {
                instance: da[0] as u32,
                difficulty: da[1] as u8,
                bearing: angles[0].to_radians(),
                elevation: angles[1].to_radians(),
                range: (r.range[k] > 0.0).then_some(r.range[k]),
                lgamma_mean: r.mean[k].clone(),
                lgamma_cov: cov,
                cpv: r.cpv[k].clone(),
            });
        }
        out.insert(name, dets);
    }
    Ok(out)
}

/// The floor plane of the reconstruction's (not gravity-aligned) world.
#[derive(Debug, Clone, PartialEq)]
pub struct FloorFrame {
    pub up: Vector3<f64>,
    pub x_axis: Vector3<f64>,
    pub y_axis: Vector3<f64>,
    pub metres_per_unit: f64,
}

impl FloorFrame {
    /// Up = the normalised mean of Rᵀ·[0, −1, 0] over registered cameras
    /// (the camera's −y axis); x = the world x axis projected on the plane
    /// (or z if x is nearly vertical), y = up × x.
    pub fn from_cameras(structs: &ImageStructs) -> Result<Self> {
        let sum = structs
            .cameras
            .iter()
            .filter_map(|c| {
                c.rotation
                    .map(|r| r.transpose() * Vector3::new(0.0, -1.0, 0.0))
            })
            .fold(Vector3::zeros(), |a, u| a + u);
        let up = sum.try_normalize(1e-9).ok_or_else(|| {
            Error::invalid(
                "image_structs",
                "no registered camera to recover the up vector from",
            )
        })?;
        let project = |v: Vector3<f64>| v - up * up.dot(&v);
        let x_axis = project(Vector3::x())
            .try_normalize(0.1)
            .or_else(|| project(Vector3::z()).try_normalize(0.1))
            .ok_or_else(|| Error::invalid("image_structs", "degenerate up vector"))?;
        Ok(Self {
            up,
            x_axis,
            y_axis: up.cross(&x_axis),
            metres_per_unit: structs.scale / 1000.0,
        })
    }

    /// A world point on the floor frame: [x, y] and height, metres.
    pub fn to_floor(&self, p: &Vector3<f64>) -> ([f64; 2], f64) {
        let s = self.metres_per_unit;
        (
            [p.dot(&self.x_axis) * s, p.dot(&self.y_axis) * s],
            p.dot(&self.up) * s,
        )
    }

    /// The yaw of a world direction on the floor plane.
    pub fn yaw(&self, direction: &Vector3<f64>) -> f64 {
        direction
            .dot(&self.y_axis)
            .atan2(direction.dot(&self.x_axis))
    }

    /// A camera's SE(2) pose [x, y, yaw] and height.
    pub fn camera_pose(&self, camera: &CameraPose) -> ([f64; 3], f64) {
        let ([x, y], h) = self.to_floor(&camera.world_pos);
        ([x, y, self.yaw(&camera.direction)], h)
    }

    /// The world point of a detection: the ray of (bearing, elevation) from
    /// the camera (x right, y down, z forward; bearing positive to the left,
    /// elevation positive up) through Rᵀ, `range` metres long. Unregistered
    /// cameras (no R) are taken level, facing their direction.
    pub fn detection_point(
        &self,
        camera: &CameraPose,
        bearing: f64,
        elevation: f64,
        range: f64,
    ) -> [f64; 3] {
        let ray_camera = Vector3::new(
            -bearing.sin() * elevation.cos(),
            -elevation.sin(),
            bearing.cos() * elevation.cos(),
        );
        let ([cx, cy], ch) = self.to_floor(&camera.world_pos);
        match camera.rotation {
            Some(r) => {
                let ray = r.transpose() * ray_camera;
                let ([dx, dy], dz) = self.to_floor(&(ray * (range / self.metres_per_unit)));
                [cx + dx, cy + dy, ch + dz]
            }
            None => {
                let heading = self.yaw(&camera.direction) + bearing;
                let flat = range * elevation.cos();
                [
                    cx + flat * heading.cos(),
                    cy + flat * heading.sin(),
                    ch + range * elevation.sin(),
                ]
            }
        }
    }
}

/// Pinhole intrinsics of one camera of `cameras.txt` (COLMAP text format:
/// comment lines, then `CAMERA_ID MODEL W H fx fy cx cy k1 k2 p1 p2`).
/// Distortion is ignored: AVD's k1, k2, p1, p2 are small at box centres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// Reads `cameras.txt`: camera id → intrinsics.
pub fn read_cameras(path: &Path) -> Result<BTreeMap<u32, Intrinsics>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut out = BTreeMap::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = |m: String| Error::Line {
            path: path.to_path_buf(),
            line: k + 1,
            message: m,
        };
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() < 8 {
            return Err(bad(format!(
                "expected `CAMERA_ID MODEL W H fx fy cx cy [distortion…]`, got {} fields",
                f.len()
            )));
        }
        let num = |i: usize| {
            f[i].parse::<f64>()
                .map_err(|_| bad(format!("field {}: {:?} is not a number", i + 1, f[i])))
        };
        let int = |i: usize| {
            f[i].parse::<u32>()
                .map_err(|_| bad(format!("field {}: {:?} is not an integer", i + 1, f[i])))
        };
        out.insert(
            int(0)?,
            Intrinsics {
                width: int(2)?,
                height: int(3)?,
                fx: num(4)?,
                fy: num(5)?,
                cx: num(6)?,
                cy: num(7)?,
            },
        );
    }
    if out.is_empty() {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: "no camera lines".into(),
        });
    }
    Ok(out)
}

/// The depth image of an RGB image: `high_res_depth/`, `…01.jpg` → `…03.png`.
pub fn depth_path(scene_dir: &Path, image: &str) -> Result<PathBuf> {
    let stem = image.strip_suffix("01.jpg").ok_or_else(|| {
        Error::invalid(
            "image name",
            format!("{image:?}: an RGB image name ends in 01.jpg"),
        )
    })?;
    Ok(scene_dir
        .join("high_res_depth")
        .join(format!("{stem}03.png")))
}

/// The median of the valid (non-zero) depths inside a box, millimetres;
/// `None` when every pixel is missing.
pub fn median_depth(
    depth: &image::ImageBuffer<image::Luma<u16>, Vec<u16>>,
    b: &BoundingBox,
) -> Option<f64> {
    let (w, h) = depth.dimensions();
    let clamp = |v: i64, hi: u32| v.clamp(0, i64::from(hi) - 1) as u32;
    let (x0, x1, y0, y1) = (
        clamp(b.xmin, w),
        clamp(b.xmax, w),
        clamp(b.ymin, h),
        clamp(b.ymax, h),
    );
    let mut values: Vec<f64> = Vec::new();
    for y in y0..=y1 {
        for x in x0..=x1 {
            let d = depth.get_pixel(x, y).0[0];
            if d > 0 {
                values.push(f64::from(d));
            }
        }
    }
    (!values.is_empty()).then(|| median(values))
}

/// The world point of a box from depth: the box centre (u, v) back-projected
/// with the intrinsics at the median depth z (metres),
/// p_cam = [(u − cx)z/fx, (v − cy)z/fy, z], then through the camera pose.
/// Unregistered cameras have no pose to do this with: `None`.
pub fn depth_point(
    floor: &FloorFrame,
    camera: &CameraPose,
    k: &Intrinsics,
    b: &BoundingBox,
    z: f64,
) -> Option<[f64; 3]> {
    let r = camera.rotation?;
    let u = 0.5 * (b.xmin + b.xmax) as f64;
    let v = 0.5 * (b.ymin + b.ymax) as f64;
    let p_cam = Vector3::new((u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z);
    let world = camera.world_pos + r.transpose() * p_cam / floor.metres_per_unit;
    let ([x, y], h) = floor.to_floor(&world);
    Some([x, y, h])
}

/// A bearing ray of a detection on the floor plane: from the camera at
/// `origin` (height `height`) along `heading` = camera yaw + bearing, with
/// the box centre's `elevation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BearingRay {
    pub origin: [f64; 2],
    pub height: f64,
    pub heading: f64,
    pub elevation: f64,
}

/// An object's position from bearings alone: the planar point p that
/// minimises Σ (n_iᵀ(p − c_i))² over the inlier rays (n_i the rays'
/// normals). Inliers: rays whose perpendicular residual is within
/// max(3·1.4826·MAD, `floor`) and that point toward p, starting from the
/// median of the pairwise intersections and refitted until the inlier set
/// is stable (at most 5 times). The height is the
/// median of c_h + D_i tan e_i over the inliers (D_i the planar distance).
/// `spread` is the inliers' RMS perpendicular residual. `None` when fewer
/// than two rays remain or they are (nearly) parallel.
pub fn triangulate_bearings(rays: &[BearingRay], floor: f64) -> Option<FusedPoint> {
    let fit = |use_ray: &[bool]| -> Option<[f64; 2]> {
        let (mut a, mut b) = (
            nalgebra::Matrix2::<f64>::zeros(),
            nalgebra::Vector2::<f64>::zeros(),
        );
        for (r, _) in rays.iter().zip(use_ray).filter(|(_, u)| **u) {
            let n = nalgebra::Vector2::new(-r.heading.sin(), r.heading.cos());
            let c = nalgebra::Vector2::new(r.origin[0], r.origin[1]);
            a += n * n.transpose();
            b += n * n.dot(&c);
        }
        // Nearly parallel rays leave the system ill-conditioned.
        let eig = a.symmetric_eigenvalues();
        if eig.min() < 1e-3 * eig.max().max(1e-12) {
            return None;
        }
        a.lu().solve(&b).map(|p| [p.x, p.y])
    };
    let residual = |r: &BearingRay, p: &[f64; 2]| {
        let (dx, dy) = (p[0] - r.origin[0], p[1] - r.origin[1]);
        let along = dx * r.heading.cos() + dy * r.heading.sin();
        let perp = -dx * r.heading.sin() + dy * r.heading.cos();
        (perp.abs(), along)
    };
    // A robust start: the coordinate-wise median of the pairwise
    // intersections (in front of both cameras, rays ≥ 6° apart).
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for (i, a) in rays.iter().enumerate() {
        for b in &rays[i + 1..] {
            let det = (b.heading - a.heading).sin();
            if det.abs() < 0.1 {
                continue;
            }
            let (dx, dy) = (b.origin[0] - a.origin[0], b.origin[1] - a.origin[1]);
            // a.origin + s·u_a = b.origin + t·u_b
            let s_a = (dx * b.heading.sin() - dy * b.heading.cos()) / det;
            let t_b = (dx * a.heading.sin() - dy * a.heading.cos()) / det;
            if s_a > 0.0 && t_b > 0.0 {
                xs.push(a.origin[0] + s_a * a.heading.cos());
                ys.push(a.origin[1] + s_a * a.heading.sin());
            }
        }
    }
    if xs.is_empty() {
        return None;
    }
    let mut p = [median(xs), median(ys)];
    let mut inlier = vec![false; rays.len()];
    for _ in 0..5 {
        let res: Vec<(f64, f64)> = rays.iter().map(|r| residual(r, &p)).collect();
        let mad = median(res.iter().map(|r| r.0).collect());
        let cut = (3.0 * 1.4826 * mad).max(floor);
        let next: Vec<bool> = res
            .iter()
            .map(|(perp, along)| *perp <= cut && *along > 0.0)
            .collect();
        if next.iter().filter(|u| **u).count() < 2 {
            return None;
        }
        let stable = next == inlier;
        inlier = next;
        p = fit(&inlier)?;
        if stable {
            break;
        }
    }
    let kept: Vec<&BearingRay> = rays
        .iter()
        .zip(&inlier)
        .filter(|(_, u)| **u)
        .map(|(r, _)| r)
        .collect();
    let heights = kept
        .iter()
        .map(|r| r.height + (p[0] - r.origin[0]).hypot(p[1] - r.origin[1]) * r.elevation.tan())
        .collect();
    let spread =
        (kept.iter().map(|r| residual(r, &p).0.powi(2)).sum::<f64>() / kept.len() as f64).sqrt();
    Some(FusedPoint {
        position: [p[0], p[1], median(heights)],
        inliers: kept.len(),
        outliers: rays.len() - kept.len(),
        spread,
    })
}

/// A robust fusion of point estimates: the coordinate-wise median, then the
/// mean of the points within max(3·1.4826·MAD, `floor`) of it.
#[derive(Debug, Clone, PartialEq)]
pub struct FusedPoint {
    pub position: [f64; 3],
    pub inliers: usize,
    pub outliers: usize,
    /// RMS distance of the inliers to `position`.
    pub spread: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Fuses point estimates of one object (see [`FusedPoint`]); `None` if empty.
pub fn fuse_points(points: &[[f64; 3]], floor: f64) -> Option<FusedPoint> {
    if points.is_empty() {
        return None;
    }
    let med = [0, 1, 2].map(|k| median(points.iter().map(|p| p[k]).collect()));
    let dist = |p: &[f64; 3], q: &[f64; 3]| {
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    let mad = median(points.iter().map(|p| dist(p, &med)).collect());
    let cut = (3.0 * 1.4826 * mad).max(floor);
    let inliers: Vec<&[f64; 3]> = points.iter().filter(|p| dist(p, &med) <= cut).collect();
    let n = inliers.len().max(1) as f64;
    let position = [0, 1, 2].map(|k| inliers.iter().map(|p| p[k]).sum::<f64>() / n);
    let spread = (inliers
        .iter()
        .map(|p| dist(p, &position).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    Some(FusedPoint {
        position,
        inliers: inliers.len(),
        outliers: points.len() - inliers.len(),
        spread,
    })
}

/// `data-prep/avd-<scene>.toml`: the candidate classes and the ground truth.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    pub scene: String,
    pub classes: Vec<String>,
    #[serde(default)]
    pub instances: BTreeMap<String, InstanceConfig>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InstanceConfig {
    pub class: String,
    pub name: Option<String>,
    /// The image whose camera the object's front faces.
    pub reference_image: Option<String>,
}

impl SceneConfig {
    pub fn read(path: &Path) -> Result<Self> {
        let config: SceneConfig = crate::toml_file::read_toml(path)?;
        for (id, inst) in &config.instances {
            let bad = |m: String| Error::File {
                path: path.to_path_buf(),
                message: format!("instances.{id}: {m}"),
            };
            id.parse::<u32>()
                .map_err(|_| bad("the key must be an instance id".into()))?;
            if !config.classes.contains(&inst.class) {
                return Err(bad(format!(
                    "class {:?} is not one of {:?}",
                    inst.class, config.classes
                )));
            }
        }
        Ok(config)
    }

    /// The configuration of instance `id`, if any.
    pub fn instance(&self, id: u32) -> Option<&InstanceConfig> {
        self.instances.get(&id.to_string())
    }
}

/// Where `prep avd` gets each detection's class evidence.
#[derive(Debug, Clone, PartialEq)]
pub enum ClassifierSource {
    /// No classification: geometry only (positions then need depth or ranges).
    None,
    /// Precomputed summaries in the format of `classification_data_vgg.json`.
    Summaries(PathBuf),
    /// An ONNX classifier run on every box's crop of `jpg_rgb/` (one cloud
    /// per detection, `gamma`).
    Onnx(crate::classifier::ClassifierConfig),
}

/// Where object positions come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PositionSource {
    /// Triangulation of the summaries' bearings across views, heights from
    /// their elevations ([`triangulate_bearings`]).
    Bearings,
    /// The summaries' `Range` along each detection's ray (detections
    /// without depth skipped).
    Ranges,
    /// The median depth inside each box (`high_res_depth/`, `cameras.txt`).
    Depth,
}

/// Options of `eusbsp prep avd`.
#[derive(Debug, Clone, PartialEq)]
pub struct AvdOptions {
    pub scene_dir: PathBuf,
    pub config: SceneConfig,
    pub classifier: ClassifierSource,
    pub positions: PositionSource,
    /// `cameras.txt` for depth (default: the scene folder's).
    pub cameras: Option<PathBuf>,
    /// Fusion: the inlier radius never drops below this (metres).
    pub fusion_floor: f64,
}

/// The action graph's consistency with the .mat: every move of
/// `annotations.json` must equal the .mat's `translate_*`/`rotate_*` field.
pub fn check_moves(
    structs: &ImageStructs,
    annotations: &BTreeMap<String, Annotation>,
) -> Result<()> {
    for cam in &structs.cameras {
        let ann = annotations.get(&cam.name).ok_or_else(|| {
            Error::invalid(
                "annotations.json",
                format!("no entry for {} of image_structs.mat", cam.name),
            )
        })?;
        for (k, (key, field)) in MOVES.iter().enumerate() {
            if ann.moves[k] != cam.moves[k] {
                return Err(Error::invalid(
                    "annotations.json",
                    format!(
                        "{}: move {key} is {:?} but image_structs.mat's {field} is {:?}",
                        cam.name, ann.moves[k], cam.moves[k]
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Prepares a scene: poses, moves, detections with viewpoints, objects.
pub fn prepare(options: &AvdOptions) -> Result<SceneFile> {
    prepare_with_progress(options, &indicatif::ProgressBar::hidden())
}

/// The crops of an image's boxes, classified: one cloud per box.
fn classify_boxes(
    classifier: &mut crate::classifier::MonteCarloClassifier,
    margin: f64,
    dir: &Path,
    image: &str,
    boxes: &[BoundingBox],
) -> Result<Vec<Vec<Vec<f64>>>> {
    let path = dir.join("jpg_rgb").join(image);
    let rgb = image::open(&path)
        .map_err(|e| Error::File {
            path: path.clone(),
            message: format!(
                "cannot read the RGB image of {} boxes (jpg_rgb/ is needed to classify): {e}",
                boxes.len()
            ),
        })?
        .into_rgb8();
    let clamp = |v: i64| u32::try_from(v.max(0)).unwrap_or(u32::MAX);
    let crops = boxes
        .iter()
        .map(|b| {
            crate::classifier::crop(
                &rgb,
                [clamp(b.xmin), clamp(b.ymin), clamp(b.xmax), clamp(b.ymax)],
                margin,
            )
            .ok_or_else(|| Error::File {
                path: path.clone(),
                message: format!(
                    "the box [{}, {}, {}, {}] of instance {} lies outside the {}×{} image",
                    b.xmin,
                    b.ymin,
                    b.xmax,
                    b.ymax,
                    b.instance,
                    rgb.width(),
                    rgb.height()
                ),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    classifier.classify(&crops)
}

/// [`prepare`], advancing `progress` by one per image.
pub fn prepare_with_progress(
    options: &AvdOptions,
    progress: &indicatif::ProgressBar,
) -> Result<SceneFile> {
    let dir = &options.scene_dir;
    let structs = ImageStructs::read(&dir.join("image_structs.mat"))?;
    let annotations = read_annotations(&dir.join("annotations.json"))?;
    check_moves(&structs, &annotations)?;
    let floor = FloorFrame::from_cameras(&structs)?;
    let m = options.config.classes.len();
    let classified = match &options.classifier {
        ClassifierSource::Summaries(path) => Some(read_classifications(path, m)?),
        ClassifierSource::None | ClassifierSource::Onnx(_) => None,
    };
    if options.positions != PositionSource::Depth && classified.is_none() {
        return Err(Error::invalid(
            "positions",
            "bearings and ranges come with classifier summaries (--classifications); without them place the objects from depth",
        ));
    }
    let mut onnx = match &options.classifier {
        ClassifierSource::Onnx(config) => {
            let classifier = crate::classifier::MonteCarloClassifier::load(config)?;
            classifier.expect_classes(m, "the scene config")?;
            Some((classifier, config.preprocess.margin))
        }
        ClassifierSource::None | ClassifierSource::Summaries(_) => None,
    };
    progress.set_length(structs.cameras.len() as u64);
    let intrinsics = match options.positions {
        PositionSource::Depth => {
            let path = options
                .cameras
                .clone()
                .unwrap_or_else(|| dir.join("cameras.txt"));
            Some(read_cameras(&path)?)
        }
        PositionSource::Ranges | PositionSource::Bearings => None,
    };
    let scene = structs
        .cameras
        .first()
        .map(|c| ImageName::parse(&c.name))
        .transpose()?
        .map_or_else(|| options.config.scene.clone(), |n| n.scene());
    if scene != options.config.scene {
        return Err(Error::invalid(
            "scene config",
            format!(
                "names scene {:?} but the images are of {scene:?}",
                options.config.scene
            ),
        ));
    }

    // Poses, and each detection's world point where a range is known.
    let mut points: BTreeMap<u32, Vec<[f64; 3]>> = BTreeMap::new();
    let mut rays: BTreeMap<u32, Vec<BearingRay>> = BTreeMap::new();
    // (camera position, height, range) of every ranged detection, to
    // compare the ranges with the fused positions.
    let mut ranged: BTreeMap<u32, Vec<([f64; 2], f64, f64)>> = BTreeMap::new();
    let mut seen_from: BTreeMap<u32, Vec<[f64; 2]>> = BTreeMap::new();
    let mut images = Vec::with_capacity(structs.cameras.len());
    let mut heights = Vec::new();
    for cam in &structs.cameras {
        let (pose, height) = floor.camera_pose(cam);
        if cam.rotation.is_some() {
            heights.push(height);
        }
        let ann = &annotations[&cam.name];
        let summaries = classified.as_ref().and_then(|c| c.get(&cam.name));
        // Depth is read only for registered images that have boxes.
        let depth = match &intrinsics {
            Some(k) if !ann.boxes.is_empty() && cam.rotation.is_some() => {
                let path = depth_path(dir, &cam.name)?;
                let img = image::open(&path).map_err(|e| Error::File {
                    path: path.clone(),
                    message: format!(
                        "cannot read the depth image of {} (a 16-bit PNG in millimetres): {e}",
                        cam.name
                    ),
                })?;
                let id = ImageName::parse(&cam.name)?.camera as u32;
                let k = k
                    .get(&id)
                    .or_else(|| (k.len() == 1).then(|| k.values().next()).flatten())
                    .ok_or_else(|| {
                        Error::invalid("cameras.txt", format!("no camera {id} for {}", cam.name))
                    })?;
                Some((img.into_luma16(), *k))
            }
            _ => None,
        };
        let mut clouds = match &mut onnx {
            Some((classifier, margin)) if !ann.boxes.is_empty() => {
                classify_boxes(classifier, *margin, dir, &cam.name, &ann.boxes)?
            }
            _ => Vec::new(),
        }
        .into_iter();
        progress.inc(1);
        let mut detections = Vec::with_capacity(ann.boxes.len());
        for b in &ann.boxes {
            let summary = summaries.and_then(|s| s.iter().find(|d| d.instance == b.instance));
            if let Some(s) = summary {
                rays.entry(b.instance).or_default().push(BearingRay {
                    origin: [pose[0], pose[1]],
                    height,
                    heading: pose[2] + s.bearing,
                    elevation: s.elevation,
                });
                if let Some(r) = s.range {
                    ranged
                        .entry(b.instance)
                        .or_default()
                        .push(([pose[0], pose[1]], height, r));
                }
            }
            let point = match (options.positions, summary, &depth) {
                (PositionSource::Ranges, Some(s), _) => s
                    .range
                    .map(|r| floor.detection_point(cam, s.bearing, s.elevation, r)),
                (PositionSource::Depth, _, Some((img, k))) => {
                    median_depth(img, b).and_then(|mm| depth_point(&floor, cam, k, b, mm / 1000.0))
                }
                _ => None,
            };
            if let Some(p) = point {
                points.entry(b.instance).or_default().push(p);
            }
            seen_from
                .entry(b.instance)
                .or_default()
                .push([pose[0], pose[1]]);
            detections.push(SceneDetection {
                instance: b.instance,
                bbox: [b.xmin, b.ymin, b.xmax, b.ymax],
                difficulty: b.difficulty,
                viewpoint: None,
                gamma: clouds.next(),
                lgamma_mean: summary.map(|s| s.lgamma_mean.clone()),
                lgamma_cov: summary.map(|s| s.lgamma_cov.clone()),
                cpv: summary.map(|s| s.cpv.clone()),
                bearing: summary.map(|s| s.bearing),
                elevation: summary.map(|s| s.elevation),
                range: summary.and_then(|s| s.range),
            });
        }
        let moves = MOVES
            .iter()
            .zip(&cam.moves)
            .map(|((key, _), target)| (key.to_string(), target.clone()))
            .collect();
        images.push(SceneImage {
            name: cam.name.clone(),
            pose,
            camera_height: height,
            registered: cam.rotation.is_some(),
            moves,
            detections,
        });
    }

    // Objects: fused positions; front toward the reference image's camera
    // or the mean camera position of the views that saw the object.
    let mut objects = Vec::new();
    let instances: std::collections::BTreeSet<u32> =
        points.keys().chain(rays.keys()).copied().collect();
    for instance in instances {
        let fused = match options.positions {
            PositionSource::Bearings => rays
                .get(&instance)
                .and_then(|r| triangulate_bearings(r, options.fusion_floor)),
            PositionSource::Ranges | PositionSource::Depth => points
                .get(&instance)
                .and_then(|p| fuse_points(p, options.fusion_floor)),
        };
        let Some(fused) = fused else { continue };
        let range_ratio = ranged.get(&instance).map(|r| {
            median(
                r.iter()
                    .map(|(c, h, range)| {
                        let p = fused.position;
                        range
                            / ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - h).powi(2))
                                .sqrt()
                    })
                    .collect(),
            )
        });
        let config = options.config.instance(instance);
        let target = match config.and_then(|c| c.reference_image.as_ref()) {
            Some(reference) => {
                let img = images
                    .iter()
                    .find(|i| &i.name == reference)
                    .ok_or_else(|| {
                        Error::invalid(
                            format!("instances.{instance}.reference_image"),
                            format!("{reference:?} is not an image of the scene"),
                        )
                    })?;
                [img.pose[0], img.pose[1]]
            }
            None => {
                let views = &seen_from[&instance];
                let n = views.len() as f64;
                [
                    views.iter().map(|v| v[0]).sum::<f64>() / n,
                    views.iter().map(|v| v[1]).sum::<f64>() / n,
                ]
            }
        };
        let yaw = (target[1] - fused.position[1]).atan2(target[0] - fused.position[0]);
        objects.push(SceneObject {
            instance,
            name: config.and_then(|c| c.name.clone()),
            position: fused.position,
            yaw,
            class: config.map(|c| c.class.clone()),
            views: fused.inliers,
            outliers: fused.outliers,
            spread: fused.spread,
            range_ratio,
        });
    }

    // Viewpoints (DESIGN.md): the camera in the object's frame.
    for img in &mut images {
        for det in &mut img.detections {
            if let Some(o) = objects.iter().find(|o| o.instance == det.instance) {
                let (dx, dy) = (img.pose[0] - o.position[0], img.pose[1] - o.position[1]);
                let (s, c) = o.yaw.sin_cos();
                let (x, y) = (c * dx + s * dy, -s * dx + c * dy);
                let planar = (x * x + y * y).sqrt();
                det.viewpoint = Some([
                    y.atan2(x),
                    (img.camera_height - o.position[2]).atan2(planar),
                ]);
            }
        }
    }

    let (lo, hi) = heights
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), h| {
            (a.min(*h), b.max(*h))
        });
    Ok(SceneFile {
        format: SCENE_FORMAT.into(),
        version: 1,
        scene,
        classes: options.config.classes.clone(),
        floor_frame: FloorFrameRecord {
            up: floor.up.into(),
            x_axis: floor.x_axis.into(),
            y_axis: floor.y_axis.into(),
            metres_per_unit: floor.metres_per_unit,
            camera_height_range: hi - lo,
        },
        images,
        objects,
    })
}

/// How [`training_set`] draws rows from a scene.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SceneTrainingOptions {
    /// |W| of summaries, which do not record it (a cloud knows its own).
    pub cloud_size: Option<usize>,
    /// θ = 0 in every row: a model over ψ alone, matching planar inference.
    pub planar: bool,
    /// Leave out the capture points p with p mod N = 0 (p = (index − 1) / 12).
    pub hold_out_every: Option<u32>,
    /// (absent, present): rows for a class the scene never shows, borrowed
    /// from a present one ([`crate::training_set::TrainingSet::stand_in`]).
    pub stand_ins: Vec<(String, String)>,
}

/// Whether `image` is at a capture point that `hold_out_every` leaves out.
pub fn held_out(image: &str, hold_out_every: Option<u32>) -> Result<bool> {
    Ok(match hold_out_every {
        Some(n) if n > 0 => ((ImageName::parse(image)?.index.saturating_sub(1)) / 12) % n == 0,
        _ => false,
    })
}

/// A training set (the training stage's CSV) from a prepared scene's own
/// detections: per detection with class evidence (a cloud `gamma`, or a
/// classifier summary), a viewpoint and a ground-truth class, one row for
/// the model of that class. Fitting on the scene that is replayed is
/// optimistic: hold out part of it.
pub fn training_set(
    scene: &SceneFile,
    options: &SceneTrainingOptions,
) -> Result<crate::training_set::TrainingSet> {
    use crate::training_set::{TrainingSample, TrainingSet};
    let d = scene.classes.len().saturating_sub(1);
    let cloud_size = options.cloud_size;
    let mut samples = Vec::new();
    for img in &scene.images {
        if held_out(&img.name, options.hold_out_every)? {
            continue;
        }
        for det in &img.detections {
            let object = scene.objects.iter().find(|o| o.instance == det.instance);
            let class = object
                .and_then(|o| o.class.as_ref())
                .and_then(|c| scene.classes.iter().position(|k| k == c));
            let (Some(class), Some(vp)) = (class, det.viewpoint) else {
                continue;
            };
            let (cloud_size, lgamma_mean, lgamma_cov) =
                match (&det.gamma, &det.lgamma_mean, &det.lgamma_cov) {
                    (Some(cloud), _, _) => {
                        let (mean, cov) = crate::infer::cloud_statistics(cloud);
                        (cloud.len(), mean, cov)
                    }
                    (None, Some(mean), Some(cov)) => (
                        cloud_size.ok_or_else(|| {
                            Error::invalid(
                                "cloud_size",
                                "the detections carry summaries, which do not record their cloud size |W|: state it",
                            )
                        })?,
                        nalgebra::DVector::from_column_slice(mean),
                        nalgebra::DMatrix::from_fn(d, d, |i, j| cov[i][j]),
                    ),
                    _ => continue,
                };
            samples.push(TrainingSample {
                object: det.instance.to_string(),
                image: img.name.clone(),
                class,
                viewpoint: crate::geometry::Viewpoint {
                    psi: vp[0],
                    theta: if options.planar { 0.0 } else { vp[1] },
                },
                cloud_size,
                lgamma_mean,
                lgamma_cov,
            });
        }
    }
    let mut set = TrainingSet {
        classes: scene.classes.clone(),
        samples,
    };
    let index = |name: &str| {
        scene.classes.iter().position(|c| c == name).ok_or_else(|| {
            Error::invalid(
                "stand-in",
                format!("{name:?} is not a class of the scene ({:?})", scene.classes),
            )
        })
    };
    for (absent, present) in &options.stand_ins {
        let (a, p) = (index(absent)?, index(present)?);
        if set.samples.iter().any(|s| s.class == a) {
            return Err(Error::invalid(
                "stand-in",
                format!("the scene has rows for {absent:?}: it needs no stand-in"),
            ));
        }
        set.stand_in(a, p)?;
    }
    set.validate()?;
    Ok(set)
}
