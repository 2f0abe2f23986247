//! BigBIRD objects (data preparation for training, Sec. 5.C): the viewpoint
//! (ψ, θ) of every image from the dataset's calibration and turntable poses.
//!
//! An object folder holds `NP{1..5}_{a}.jpg` (camera NP1 lowest … NP5
//! overhead, turntable angle a = 0, 3, …, 357), `calibration.h5` (per camera
//! C: `C_rgb_K`, `H_C_from_NP5`, …) and `poses/NP5_{a}_pose.h5`
//! (`H_table_from_reference_camera`: NP5 → table/object frame at angle a).

use crate::fs::write_atomic;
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
        let c: BigbirdClasses = crate::fs::read_toml(path)?;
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
    let data = file
        .dataset(dataset)
        .map_err(|e| err(format!("dataset {dataset}: {e}")))?;
    // The size first: a corrupt file can claim terabytes, which reading
    // would allocate (the process aborts).
    if data.size() != 16 {
        return Err(err(format!(
            "dataset {dataset}: expected a 4×4 matrix, got shape {:?}",
            data.shape()
        )));
    }
    let values = data
        .read_raw::<f64>()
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
                viewpoint_from_transforms(&h_cam, &h_table, object_height)
                    .map_err(|e| e.in_file(&pose))?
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

/// A PBM mask (`masks/NP{i}_{a}_mask.pbm`, plain P1 or raw P4): `true`
/// where the pixel is black, which in BigBIRD's masks is the object.
#[derive(Debug, Clone, PartialEq)]
pub struct Mask {
    pub width: u32,
    pub height: u32,
    /// Row-major.
    pub object: Vec<bool>,
}

impl Mask {
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        crate::fs::note_read(path);
        Self::parse(&bytes).map_err(|message| Error::File {
            path: path.to_path_buf(),
            message,
        })
    }

    /// Parses P1/P4 (netpbm: 1 is black; `#` comments in the header).
    pub fn parse(bytes: &[u8]) -> std::result::Result<Self, String> {
        let mut pos = 0;
        // Header tokens: magic, width, height; then one whitespace byte (P4).
        let mut token = || -> std::result::Result<String, String> {
            loop {
                match bytes.get(pos) {
                    Some(b'#') => {
                        while bytes.get(pos).is_some_and(|b| *b != b'\n') {
                            pos += 1;
                        }
                    }
                    Some(b) if b.is_ascii_whitespace() => pos += 1,
                    Some(_) => break,
                    None => return Err("the PBM header ends early".into()),
                }
            }
            let start = pos;
            while bytes.get(pos).is_some_and(|b| !b.is_ascii_whitespace()) {
                pos += 1;
            }
            Ok(String::from_utf8_lossy(&bytes[start..pos]).into_owned())
        };
        let magic = token()?;
        let dim = |t: String| {
            t.parse::<u32>()
                .ok()
                .filter(|v| *v > 0)
                .ok_or_else(|| format!("expected a positive PBM width/height, got {t:?}"))
        };
        let width = dim(token()?)?;
        let height = dim(token()?)?;
        let n = width as usize * height as usize;
        let object = match magic.as_str() {
            "P4" => {
                let data = bytes.get(pos + 1..).unwrap_or_default();
                let row = (width as usize).div_ceil(8);
                if data.len() < row * height as usize {
                    return Err(format!(
                        "truncated P4 data: {} bytes for {width}×{height} (need {})",
                        data.len(),
                        row * height as usize
                    ));
                }
                (0..n)
                    .map(|k| {
                        let (y, x) = (k / width as usize, k % width as usize);
                        data[y * row + x / 8] & (0x80 >> (x % 8)) != 0
                    })
                    .collect()
            }
            "P1" => {
                let bits: Vec<bool> = bytes[pos..]
                    .iter()
                    .filter(|b| !b.is_ascii_whitespace())
                    .map(|b| match b {
                        b'0' => Ok(false),
                        b'1' => Ok(true),
                        _ => Err(format!("unexpected byte {:?} in P1 data", char::from(*b))),
                    })
                    .take(n)
                    .collect::<std::result::Result<_, _>>()?;
                if bits.len() < n {
                    return Err(format!("truncated P1 data: {} of {n} pixels", bits.len()));
                }
                bits
            }
            other => {
                return Err(format!(
                    "not a PBM file (magic {other:?}, expected P1 or P4)"
                ))
            }
        };
        Ok(Mask {
            width,
            height,
            object,
        })
    }

    /// The object's bounding box [xmin, ymin, xmax, ymax) in pixels; `None`
    /// when the mask is empty.
    pub fn bounding_box(&self) -> Option<[u32; 4]> {
        let w = self.width as usize;
        let mut b: Option<[u32; 4]> = None;
        for (k, _) in self.object.iter().enumerate().filter(|(_, o)| **o) {
            let (x, y) = ((k % w) as u32, (k / w) as u32);
            b = Some(match b {
                None => [x, y, x + 1, y + 1],
                Some([x0, y0, x1, y1]) => [x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1)],
            });
        }
        b
    }
}

/// The training set of the training stage from the viewpoint rows: each
/// image's object crop (the mask's bounding box with the spec's margin)
/// classified with |W| realizations, one row per image for its class.
/// Images with an empty mask are skipped and counted.
pub fn classify_views(
    root: &Path,
    rows: &[ImageViewpoint],
    classes: &BigbirdClasses,
    classifier: &mut crate::prep::classifier::MonteCarloClassifier,
    margin: f64,
    progress: &indicatif::ProgressBar,
) -> Result<(crate::models::training_set::TrainingSet, usize)> {
    use crate::models::training_set::{TrainingSample, TrainingSet};
    classifier.expect_classes(classes.classes.len(), "the class map")?;
    progress.set_length(rows.len() as u64);
    let mut samples = Vec::with_capacity(rows.len());
    let mut empty = 0;
    // Crops go to the classifier in batches (the trunk batches them).
    const BATCH: usize = 16;
    for chunk in rows.chunks(BATCH) {
        let mut crops = Vec::with_capacity(chunk.len());
        let mut kept = Vec::with_capacity(chunk.len());
        for row in chunk {
            let folder = root.join(&row.object);
            let stem = row.image.strip_suffix(".jpg").unwrap_or(&row.image);
            let mask_path = folder.join("masks").join(format!("{stem}_mask.pbm"));
            let mask = Mask::read(&mask_path)?;
            let Some(bbox) = mask.bounding_box() else {
                empty += 1;
                continue;
            };
            let path = folder.join(&row.image);
            let rgb = image::open(&path)
                .map_err(|e| Error::File {
                    path: path.clone(),
                    message: format!("cannot read the image: {e}"),
                })?
                .into_rgb8();
            if (mask.width, mask.height) != rgb.dimensions() {
                return Err(Error::File {
                    path: mask_path.clone(),
                    message: format!(
                        "the mask is {}×{} but {} is {}×{}",
                        mask.width,
                        mask.height,
                        path.display(),
                        rgb.width(),
                        rgb.height()
                    ),
                });
            }
            let crop =
                crate::prep::classifier::crop(&rgb, bbox, margin).ok_or_else(|| Error::File {
                    path: mask_path.clone(),
                    message: format!(
                        "the mask's box {bbox:?} lies outside the {}×{} image",
                        rgb.width(),
                        rgb.height()
                    ),
                })?;
            crops.push(crop);
            kept.push(row);
        }
        for (row, cloud) in kept.into_iter().zip(classifier.classify(&crops)?) {
            let class = classes
                .classes
                .iter()
                .position(|c| *c == row.class)
                .ok_or_else(|| {
                    Error::invalid(
                        format!("objects.{}", row.object),
                        format!("class {:?} is not a candidate class", row.class),
                    )
                })?;
            let (logit_gamma_mean, logit_gamma_cov) =
                crate::math::simplex::cloud::cloud_statistics(&cloud);
            samples.push(TrainingSample {
                object: row.object.clone(),
                image: row.image.clone(),
                class,
                viewpoint: crate::math::geometry::Viewpoint {
                    psi: row.psi,
                    theta: row.theta,
                },
                cloud_size: cloud.len(),
                logit_gamma_mean,
                logit_gamma_cov,
            });
        }
        progress.inc(chunk.len() as u64);
    }
    Ok((
        TrainingSet {
            classes: classes.classes.clone(),
            samples,
        },
        empty,
    ))
}

/// What `eusbsp prep bigbird` is asked.
#[derive(Debug, Clone)]
pub struct PrepBigbirdRequest {
    pub objects: PathBuf,
    pub classes: PathBuf,
    /// With a classifier spec: a training set of clouds; with none: the viewpoints.
    pub classifier: crate::prep::classifier::ClassifierChoice,
    pub object_height: f64,
    pub out: PathBuf,
}

/// What `eusbsp prep bigbird` wrote and noticed.
#[derive(Debug, Clone)]
pub struct PreparedBigbird {
    pub out: PathBuf,
    /// What was written, in words (rows, |W|, images skipped).
    pub description: String,
    /// What the user should know: approximate viewpoints (no calibration),
    /// folders skipped (not in the classes file).
    pub warnings: Vec<String>,
}

/// Runs the request: checks the output, finds every image's viewpoint and,
/// with a classifier, classifies the crops (progress on `bar`).
pub fn prepare_bigbird(
    request: &PrepBigbirdRequest,
    bar: &indicatif::ProgressBar,
) -> Result<PreparedBigbird> {
    use crate::prep::classifier::{ClassifierChoice, ClassifierConfig, MonteCarloClassifier};
    let PrepBigbirdRequest {
        objects,
        classes,
        classifier,
        object_height,
        out,
    } = request;
    let mut inputs = vec![classes.as_path()];
    if let ClassifierChoice::Spec(p) = classifier {
        inputs.push(p);
    }
    crate::fs::check_outputs_spare_inputs(&inputs, &[("--out", out)])?;
    let map = BigbirdClasses::read(classes)?;
    let found = viewpoints(objects, &map, *object_height)?;
    let description = if let ClassifierChoice::Spec(spec) = classifier {
        let config = ClassifierConfig::read(spec)?;
        let mut model = MonteCarloClassifier::load(&config)?;
        let (set, empty) = classify_views(
            objects,
            &found.rows,
            &map,
            &mut model,
            config.preprocess.margin,
            bar,
        )?;
        bar.finish_and_clear();
        set.write_csv(out)?;
        format!(
            "{} rows, |W| = {}; {empty} images with an empty mask skipped",
            set.samples.len(),
            model.realizations()
        )
    } else {
        write_viewpoints(out, &found.rows)?;
        format!("{} images", found.rows.len())
    };
    let mut warnings = Vec::new();
    if !found.approximate_objects.is_empty() {
        warnings.push(format!(
            "APPROXIMATE viewpoints (no calibration.h5: ψ from the turntable angle, θ from \
             nominal camera elevations) for {}",
            found.approximate_objects.join(", ")
        ));
    }
    if !found.unmapped_objects.is_empty() {
        warnings.push(format!(
            "skipped {} folders not in {}: {}",
            found.unmapped_objects.len(),
            classes.display(),
            found.unmapped_objects.join(", ")
        ));
    }
    Ok(PreparedBigbird {
        out: out.clone(),
        description,
        warnings,
    })
}
