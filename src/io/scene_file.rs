//! The prepared-scene format (`*.scene.json`) that `eusbsp prep avd`
//! writes and experiments replay without re-running the classifier: the
//! image graph with SE(2) camera poses on the floor plane, every detection
//! with its viewpoint and classifier summary, and the estimated objects.
//! Metres and radians.

use crate::fs::write_atomic;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

/// The `format` field.
pub const SCENE_FORMAT: &str = "eusbsp-scene";
/// The scene-file version this build reads and writes.
pub const SCENE_VERSION: u32 = 1;
/// The keys of an image's `moves`: AVD's six moves.
pub const SCENE_MOVES: [&str; 6] = [
    "rotate_ccw",
    "rotate_cw",
    "forward",
    "backward",
    "left",
    "right",
];
/// AVD's difficulty of a box: 1 (easiest) to 5.
pub const DIFFICULTIES: std::ops::RangeInclusive<u8> = 1..=5;

/// A prepared scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    pub format: String,
    pub version: u32,
    /// E.g. `Home_005_1`.
    pub scene: String,
    /// Candidate classes in the classifier's (and the logits') order.
    pub classes: Vec<String>,
    /// How the floor frame was recovered (up vector, axes), for the record.
    pub floor_frame: FloorFrameRecord,
    pub images: Vec<SceneImage>,
    pub objects: Vec<SceneObject>,
}

/// The floor plane's frame in the reconstruction's world coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorFrameRecord {
    /// Unit up vector (mean of Rᵀ·[0, −1, 0] over registered cameras).
    pub up: [f64; 3],
    /// Unit x and y axes of the floor plane (x, y, up right-handed).
    pub x_axis: [f64; 3],
    pub y_axis: [f64; 3],
    /// Metres per world unit (the .mat's scale / 1000).
    pub metres_per_unit: f64,
    /// Spread of the registered camera heights, max − min, metres.
    pub camera_height_range: f64,
}

/// One image: a node of the scene's action graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneImage {
    pub name: String,
    /// [x, y, yaw] on the floor plane.
    pub pose: [f64; 3],
    pub camera_height: f64,
    /// False where the reconstruction did not register the image (its pose
    /// comes from the dataset's interpolated position and direction).
    pub registered: bool,
    /// The moves of `annotations.json`: target image or null.
    pub moves: BTreeMap<String, Option<String>>,
    pub detections: Vec<SceneDetection>,
}

/// One detection of an object in an image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneDetection {
    pub instance: u32,
    /// [xmin, ymin, xmax, ymax], pixels.
    #[serde(rename = "box")]
    pub bbox: [i64; 4],
    /// 1 (easy) … 5 (hard).
    pub difficulty: u8,
    /// [ψ, θ] of the camera relative to the estimated object (docs/design.md#viewpoints);
    /// absent when the object's position could not be estimated.
    pub viewpoint: Option<[f64; 2]>,
    /// The cloud of a classifier run on the crop (one probability vector per
    /// weight realization), when one ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gamma: Option<Vec<Vec<f64>>>,
    /// Precomputed summaries (`--classifications`): E(lγ), Σ(lγ), the mean
    /// probability vector, bearing and elevation of the box centre in the
    /// camera frame (radians) and range (metres; absent when depth was missing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(rename = "lgamma_mean")]
    pub logit_gamma_mean: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(rename = "lgamma_cov")]
    pub logit_gamma_cov: Option<Vec<Vec<f64>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpv: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bearing: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elevation: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range: Option<f64>,
}

/// An object of the scene with its estimated position.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneObject {
    pub instance: u32,
    pub name: Option<String>,
    /// [x, y, z]: floor-plane position and height, metres.
    pub position: [f64; 3],
    /// The yaw of the object's front (ψ = 0 there).
    pub yaw: f64,
    /// Ground-truth class (one of `classes`), when the scene config gives one.
    pub class: Option<String>,
    /// Point estimates fused (inliers) and rejected as outliers.
    pub views: usize,
    pub outliers: usize,
    /// RMS distance of the inlier estimates to the fused position (for
    /// bearings: their perpendicular residual), metres.
    pub spread: f64,
    /// Median over the detections with a range of range / distance from the
    /// camera to `position`: 1 when ranges and geometry agree.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_ratio: Option<f64>,
}

impl SceneFile {
    /// The action set at an image for planning: its available moves
    /// (`""` in annotations.json means unavailable, so it is absent), as
    /// (move, target image) in the file's move order; `None` for an unknown
    /// image.
    pub fn available_moves(&self, image: &str) -> Option<Vec<(&str, &str)>> {
        let img = self.images.iter().find(|i| i.name == image)?;
        Some(
            img.moves
                .iter()
                .filter_map(|(m, t)| t.as_deref().map(|t| (m.as_str(), t)))
                .collect(),
        )
    }

    pub fn write(&self, path: &Path) -> Result<()> {
        let json =
            serde_json::to_string(self).map_err(|e| Error::invalid("scene", e.to_string()))?;
        write_atomic(path, |w| {
            use std::io::Write;
            w.write_all(json.as_bytes())?;
            w.write_all(b"\n")
        })
    }

    pub fn read(path: &Path) -> Result<Self> {
        let text = crate::fs::read_text(path)?;
        let scene: SceneFile = serde_json::from_str(&text).map_err(|e| Error::File {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        if scene.format != SCENE_FORMAT || scene.version != SCENE_VERSION {
            return Err(Error::File {
                path: path.to_path_buf(),
                message: format!(
                    "format {:?} version {}, expected {SCENE_FORMAT:?} version {SCENE_VERSION} \
                     (prepare the scene again with this build: eusbsp prep avd)",
                    scene.format, scene.version
                ),
            });
        }
        scene
            .check_evidence()
            .and_then(|()| scene.check_values())
            .and_then(|()| scene.check_references())
            .map_err(|message| Error::File {
                path: path.to_path_buf(),
                message,
            })?;
        Ok(scene)
    }

    /// Names are unique and every reference resolves: image names and object
    /// instances appear once, moves lead to images of the scene, detections
    /// are of the scene's objects, object classes are among its classes.
    fn check_references(&self) -> std::result::Result<(), String> {
        let mut images = std::collections::BTreeSet::new();
        for img in &self.images {
            if !images.insert(img.name.as_str()) {
                return Err(format!("image {} is listed twice", img.name));
            }
        }
        let mut objects = std::collections::BTreeSet::new();
        for o in &self.objects {
            if !objects.insert(o.instance) {
                return Err(format!("object instance {} is listed twice", o.instance));
            }
            if let Some(c) = o.class.as_ref().filter(|c| !self.classes.contains(c)) {
                return Err(format!(
                    "object {}: class {c:?} is not one of {:?}",
                    o.instance, self.classes
                ));
            }
        }
        for img in &self.images {
            for (key, to) in &img.moves {
                if let Some(to) = to.as_ref().filter(|to| !images.contains(to.as_str())) {
                    return Err(format!(
                        "image {}: move {key} leads to {to}, which is not in the scene",
                        img.name
                    ));
                }
            }
            if let Some(det) = img
                .detections
                .iter()
                .find(|d| !objects.contains(&d.instance))
            {
                return Err(format!(
                    "image {}: a detection of instance {}, which is not among the objects",
                    img.name, det.instance
                ));
            }
        }
        Ok(())
    }

    /// Every number is what it stands for: finite and of magnitude at most
    /// 10⁶ (metres, radians, logits), boxes not inverted, difficulties
    /// AVD's, probability vectors on the simplex, Σ(lγ) a covariance,
    /// spreads and ranges ≥ 0, moves AVD's six.
    fn check_values(&self) -> std::result::Result<(), String> {
        use crate::error::readable;
        let bounded = |values: &[f64], what: &dyn Fn() -> String| match values
            .iter()
            .find(|v| !(v.is_finite() && v.abs() <= 1e6))
        {
            Some(v) => Err(format!(
                "{}: {} is not a finite number of magnitude at most 1e6",
                what(),
                readable(*v)
            )),
            None => Ok(()),
        };
        let f = &self.floor_frame;
        bounded(&[f.up, f.x_axis, f.y_axis].concat(), &|| {
            "floor_frame".into()
        })?;
        let frame_ok = f.metres_per_unit > 0.0
            && f.metres_per_unit.is_finite()
            && f.camera_height_range >= 0.0
            && f.camera_height_range.is_finite();
        if !frame_ok {
            return Err(
                "floor_frame: metres_per_unit must be > 0 and camera_height_range ≥ 0".into(),
            );
        }
        for img in &self.images {
            let image = || format!("image {}", img.name);
            bounded(&[&img.pose[..], &[img.camera_height]].concat(), &image)?;
            if let Some(key) = img
                .moves
                .keys()
                .find(|k| !SCENE_MOVES.contains(&k.as_str()))
            {
                return Err(format!(
                    "{}: unknown move {key:?}; expected one of {SCENE_MOVES:?}",
                    image()
                ));
            }
            for det in &img.detections {
                let at = || format!("image {}, instance {}", img.name, det.instance);
                let [x0, y0, x1, y1] = det.bbox;
                if x0 > x1 || y0 > y1 || x0 < 0 || y0 < 0 {
                    return Err(format!(
                        "{}: box {:?} is inverted or off the image (expected 0 ≤ xmin ≤ xmax, 0 ≤ ymin ≤ ymax)",
                        at(),
                        det.bbox
                    ));
                }
                if !DIFFICULTIES.contains(&det.difficulty) {
                    return Err(format!(
                        "{}: difficulty {}, expected {} to {}",
                        at(),
                        det.difficulty,
                        DIFFICULTIES.start(),
                        DIFFICULTIES.end()
                    ));
                }
                let optional: Vec<f64> = [det.bearing, det.elevation, det.range]
                    .into_iter()
                    .flatten()
                    .chain(det.viewpoint.into_iter().flatten())
                    .chain(det.logit_gamma_mean.iter().flatten().copied())
                    .collect();
                bounded(&optional, &at)?;
                if det.range.is_some_and(|r| r < 0.0) {
                    return Err(format!("{}: a negative range", at()));
                }
                for p in det.cpv.iter().chain(det.gamma.iter().flatten()) {
                    crate::math::simplex::validate_probability_vector(p, "cpv/gamma")
                        .map_err(|e| format!("{}: {e}", at()))?;
                }
                if let Some(cov) = &det.logit_gamma_cov {
                    crate::math::covariance::check_covariance(cov, cov.len())
                        .map_err(|e| format!("{}: lgamma_cov {e}", at()))?;
                }
            }
        }
        for o in &self.objects {
            let at = || format!("object {}", o.instance);
            bounded(&[&o.position[..], &[o.yaw, o.spread]].concat(), &at)?;
            if o.spread < 0.0 || o.range_ratio.is_some_and(|r| !(r.is_finite() && r >= 0.0)) {
                return Err(format!("{}: spread and range_ratio must be ≥ 0", at()));
            }
        }
        Ok(())
    }

    /// Every detection's class evidence has the scene's dimensions: m
    /// entries per cloud member, E(lγ) of m − 1, Σ(lγ) of (m − 1)².
    fn check_evidence(&self) -> std::result::Result<(), String> {
        let m = self.classes.len();
        if m < 2 {
            return Err(format!("{m} classes; at least 2 are needed"));
        }
        let d = m - 1;
        for img in &self.images {
            for det in &img.detections {
                let at = || format!("image {}, instance {}", img.name, det.instance);
                if det
                    .gamma
                    .as_ref()
                    .is_some_and(|g| g.iter().any(|v| v.len() != m))
                {
                    return Err(format!("{}: a gamma vector without {m} entries", at()));
                }
                if det.logit_gamma_mean.as_ref().is_some_and(|v| v.len() != d)
                    || det
                        .logit_gamma_cov
                        .as_ref()
                        .is_some_and(|c| c.len() != d || c.iter().any(|r| r.len() != d))
                {
                    return Err(format!(
                        "{}: lgamma_mean/lgamma_cov are not of {d} dimensions",
                        at()
                    ));
                }
            }
        }
        Ok(())
    }
}

impl fmt::Display for SceneFile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let registered = self.images.iter().filter(|i| i.registered).count();
        let moves = self
            .images
            .iter()
            .flat_map(|i| i.moves.values())
            .filter(|m| m.is_some())
            .count();
        let detections: usize = self.images.iter().map(|i| i.detections.len()).sum();
        writeln!(f, "scene {} ({SCENE_FORMAT} v{})", self.scene, self.version)?;
        writeln!(f, "classes: {}", self.classes.join(", "))?;
        writeln!(
            f,
            "images: {} ({registered} registered), moves: {moves}",
            self.images.len()
        )?;
        writeln!(
            f,
            "camera heights vary by {:.3} m on the floor plane",
            self.floor_frame.camera_height_range
        )?;
        writeln!(f, "detections: {detections}")?;
        let floored: usize = self
            .images
            .iter()
            .flat_map(|i| &i.detections)
            .flat_map(|d| d.gamma.iter().flatten())
            .map(|g| crate::math::simplex::floored_entries(g))
            .sum();
        if floored > 0 {
            writeln!(
                f,
                "γ entries below the logit floor {:.1e} (floored before their logit): {floored}",
                crate::math::simplex::LOGIT_FLOOR
            )?;
        }
        writeln!(f, "objects: {}", self.objects.len())?;
        for o in &self.objects {
            writeln!(
                f,
                "  {:>3} {:<16} at ({:.2}, {:.2}, {:.2}) m, yaw {:.0}°, {} views ({} outliers), spread {:.3} m{}",
                o.instance,
                o.class.as_deref().unwrap_or("(no class)"),
                o.position[0],
                o.position[1],
                o.position[2],
                o.yaw.to_degrees(),
                o.views,
                o.outliers,
                o.spread,
                o.range_ratio.map_or(String::new(), |r| format!(", range/distance {r:.2}"))
            )?;
        }
        Ok(())
    }
}
