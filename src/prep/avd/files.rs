//! The files of an AVD scene folder: image names, `image_structs.mat`,
//! `annotations.json`, classifier summaries, `cameras.txt`, depth images.

use super::MOVES;
use crate::prep::mat::{self, MatFile};
use crate::{Error, Result};
use matrw::MatVariable;
use nalgebra::{Matrix3, Vector3};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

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
    let text = crate::fs::read_text(path)?;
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
                .and_then(|a| a.iter().map(|v| v.as_i64()).collect::<Option<Vec<_>>>());
            let bad = || {
                item(format!(
                    "bounding_boxes[{k}] = {b}: expected 6 integers [xmin, ymin, xmax, ymax, instance_id, difficulty]"
                ))
            };
            let nums = nums.filter(|n| n.len() == 6).ok_or_else(bad)?;
            let instance = u32::try_from(nums[4]).ok();
            if !(1..=5).contains(&nums[5])
                || instance.is_none()
                || nums[0] > nums[2]
                || nums[1] > nums[3]
            {
                return Err(item(format!(
                    "bounding_boxes[{k}] = {b}: needs xmin ≤ xmax, ymin ≤ ymax, an instance id in 0..=2^32 − 1 and difficulty 1–5"
                )));
            }
            boxes.push(BoundingBox {
                xmin: nums[0],
                ymin: nums[1],
                xmax: nums[2],
                ymax: nums[3],
                instance: instance.unwrap_or_default(),
                // 1..=5, checked above.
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
    let text = crate::fs::read_text(path)?;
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
