//! BigBIRD objects (data preparation for training, Sec. 5.C): the viewpoint
//! (ψ, θ) of every image from the dataset's calibration and turntable poses.
//!
//! An object folder holds `NP{1..5}_{a}.jpg` (camera NP1 lowest … NP5
//! overhead, turntable angle a = 0, 3, …, 357), `calibration.h5` (per camera
//! C: `C_rgb_K`, `H_C_from_NP5`, …) and `poses/NP5_{a}_pose.h5`
//! (`H_table_from_reference_camera`: NP5 → table/object frame at angle a).

use crate::atomic_file::write_atomic;
use crate::{Error, Result};
use nalgebra::Matrix4;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// Nominal elevations of NP1 … NP5 (degrees) for objects without
/// calibration: an assumption (the rig's arc from near-horizontal to
/// overhead in equal steps), so rows that use it are flagged approximate.
pub const NOMINAL_ELEVATION_DEG: [f64; 5] = [0.0, 22.5, 45.0, 67.5, 90.0];

/// `data-prep/bigbird-classes.toml`: the candidate classes and
/// `[objects] object_name = "class"`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BigbirdClasses {
    pub classes: Vec<String>,
    pub objects: BTreeMap<String, String>,
}

impl BigbirdClasses {
    pub fn read(path: &Path) -> Result<Self> {
        let c: BigbirdClasses = crate::toml_file::read_toml(path)?;
        for (object, class) in &c.objects {
            if !c.classes.contains(class) {
                return Err(Error::File {
                    path: path.to_path_buf(),
                    message: format!(
                        "objects.{object}: class {class:?} is not one of {:?}",
                        c.classes
                    ),
                });
            }
        }
        Ok(c)
    }
}

/// The viewpoint of one image.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageViewpoint {
    pub object: String,
    pub class: String,
    pub image: String,
    pub psi: f64,
    pub theta: f64,
    /// From the turntable angle and [`NOMINAL_ELEVATION_DEG`], not calibration.
    pub approximate: bool,
}

fn read_matrix4(path: &Path, dataset: &str) -> Result<Matrix4<f64>> {
    let err = |m: String| Error::File {
        path: path.to_path_buf(),
        message: m,
    };
    let file = hdf5::File::open(path).map_err(|e| err(format!("cannot open as HDF5: {e}")))?;
    let values = file
        .dataset(dataset)
        .and_then(|d| d.read_raw::<f64>())
        .map_err(|e| err(format!("dataset {dataset}: {e}")))?;
    if values.len() != 16 {
        return Err(err(format!(
            "dataset {dataset}: expected a 4×4 matrix, got {} values",
            values.len()
        )));
    }
    // HDF5 (h5py) stores row-major.
    Ok(Matrix4::from_row_slice(&values))
}

/// (ψ, θ) of camera NP`camera` at turntable angle `angle` from the
/// transforms: H = H_NPi_from_NP5 · inv(H_table_from_reference_camera(a))
/// maps table coordinates to the camera's; its centre in the object frame is
/// c = −R_Hᵀ t_H; ψ = atan2(c_y, c_x), θ = atan2(c_z − z_obj, |c_xy|).
pub fn viewpoint_from_transforms(
    h_camera_from_np5: &Matrix4<f64>,
    h_table_from_np5: &Matrix4<f64>,
    object_height: f64,
) -> Result<(f64, f64)> {
    let inv = h_table_from_np5
        .try_inverse()
        .ok_or_else(|| Error::invalid("H_table_from_reference_camera", "not invertible"))?;
    let h = h_camera_from_np5 * inv;
    let r = h.fixed_view::<3, 3>(0, 0);
    let t = h.fixed_view::<3, 1>(0, 3);
    let c = -(r.transpose() * t);
    Ok((c.y.atan2(c.x), (c.z - object_height).atan2(c.x.hypot(c.y))))
}

/// Parses `NP{i}_{a}.jpg` into (camera, angle).
pub fn parse_image_name(name: &str) -> Option<(usize, u32)> {
    let rest = name.strip_prefix("NP")?.strip_suffix(".jpg")?;
    let (cam, angle) = rest.split_once('_')?;
    let cam: usize = cam.parse().ok()?;
    let angle: u32 = angle.parse().ok()?;
    ((1..=5).contains(&cam) && angle < 360).then_some((cam, angle))
}

fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w == -PI {
        PI
    } else {
        w
    }
}

/// What [`viewpoints`] found.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BigbirdViewpoints {
    pub rows: Vec<ImageViewpoint>,
    /// Objects whose calibration was missing (their rows are approximate).
    pub approximate_objects: Vec<String>,
    /// Object folders not in the class map.
    pub unmapped_objects: Vec<String>,
}

/// The viewpoints of every image of every mapped object under `root`
/// (one folder per object). `object_height` is z_obj in the table frame.
pub fn viewpoints(
    root: &Path,
    classes: &BigbirdClasses,
    object_height: f64,
) -> Result<BigbirdViewpoints> {
    let mut out = BigbirdViewpoints::default();
    let mut folders: Vec<PathBuf> = std::fs::read_dir(root)
        .map_err(|e| Error::io(root, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    folders.sort();
    for folder in folders {
        let object = folder
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let Some(class) = classes.objects.get(&object) else {
            out.unmapped_objects.push(object);
            continue;
        };
        let mut images: Vec<(usize, u32, String)> = std::fs::read_dir(&folder)
            .map_err(|e| Error::io(&folder, e))?
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                parse_image_name(&name).map(|(c, a)| (c, a, name))
            })
            .collect();
        images.sort();
        let calibration = folder.join("calibration.h5");
        let approximate = !calibration.exists();
        if approximate {
            out.approximate_objects.push(object.clone());
        }
        let mut cameras: BTreeMap<usize, Matrix4<f64>> = BTreeMap::new();
        for (camera, angle, image) in images {
            let (psi, theta) = if approximate {
                (
                    wrap(f64::from(angle).to_radians()),
                    NOMINAL_ELEVATION_DEG[camera - 1].to_radians(),
                )
            } else {
                let h_cam = match cameras.get(&camera) {
                    Some(h) => *h,
                    None => {
                        let h = read_matrix4(&calibration, &format!("H_NP{camera}_from_NP5"))?;
                        cameras.insert(camera, h);
                        h
                    }
                };
                let pose = folder.join("poses").join(format!("NP5_{angle}_pose.h5"));
                let h_table = read_matrix4(&pose, "H_table_from_reference_camera")?;
                viewpoint_from_transforms(&h_cam, &h_table, object_height)?
            };
            out.rows.push(ImageViewpoint {
                object: object.clone(),
                class: class.clone(),
                image,
                psi,
                theta,
                approximate,
            });
        }
    }
    Ok(out)
}

/// Writes `object,class,image,psi,theta` (the output of
/// `prep bigbird --classifier none`), atomically.
pub fn write_viewpoints(path: &Path, rows: &[ImageViewpoint]) -> Result<()> {
    write_atomic(path, |w| {
        let mut out = csv::Writer::from_writer(w);
        out.write_record(["object", "class", "image", "psi", "theta"])
            .map_err(std::io::Error::other)?;
        for r in rows {
            out.write_record([
                r.object.clone(),
                r.class.clone(),
                r.image.clone(),
                r.psi.to_string(),
                r.theta.to_string(),
            ])
            .map_err(std::io::Error::other)?;
        }
        out.flush()
    })
}
