//! `eusbsp prep avd`: a scene folder into a prepared scene file.

use super::files::{
    depth_path, read_annotations, read_cameras, Annotation, BoundingBox, CameraPose, ImageName,
    ImageStructs, Intrinsics,
};
use super::floor::FloorFrame;
use super::positions::median;
use super::positions::{depth_point, fuse_points, median_depth, triangulate_bearings, BearingRay};
use super::MOVES;
use crate::io::classifications::{read_classifications, ClassifiedDetection};
use crate::io::scene_config::SceneConfig;
use crate::io::scene_file::{
    FloorFrameRecord, SceneDetection, SceneFile, SceneImage, SceneObject, SCENE_FORMAT,
    SCENE_VERSION,
};
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where `prep avd` gets each detection's class evidence.
#[derive(Debug, Clone, PartialEq)]
pub enum ClassifierSource {
    /// No classification: geometry only (positions then need depth or ranges).
    None,
    /// Precomputed summaries in the format of `classification_data_vgg.json`.
    Summaries(PathBuf),
    /// An ONNX classifier run on every box's crop of `jpg_rgb/` (one cloud
    /// per detection, `gamma`).
    Onnx(crate::prep::classifier::ClassifierConfig),
}

/// Where object positions come from (`--positions`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PositionSource {
    // (Plain comments: clap would print doc comments as the values' help.)
    // Triangulation of the summaries' bearings across views, heights from
    // their elevations.
    Bearings,
    // The summaries' `Range` along each detection's ray (detections
    // without depth skipped).
    Ranges,
    // The median depth inside each box (`high_res_depth/`, `cameras.txt`).
    Depth,
}

impl PositionSource {
    /// `chosen`, else the default: the summaries' bearings when there are
    /// summaries, the depth images when there are none.
    pub fn or_default(chosen: Option<Self>, has_summaries: bool) -> Self {
        match (chosen, has_summaries) {
            (Some(source), _) => source,
            (None, true) => PositionSource::Bearings,
            (None, false) => PositionSource::Depth,
        }
    }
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
    classifier: &mut crate::prep::classifier::MonteCarloClassifier,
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
            crate::prep::classifier::crop(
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
            let classifier = crate::prep::classifier::MonteCarloClassifier::load(config)?;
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
    let scene = scene_name(&structs, &options.config)?;

    // Poses, and each detection's evidence of where its object is.
    let mut evidence = Evidence::default();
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
                Some(read_depth(dir, &cam.name, k)?)
            }
            _ => None,
        };
        let clouds = match &mut onnx {
            Some((classifier, margin)) if !ann.boxes.is_empty() => {
                classify_boxes(classifier, *margin, dir, &cam.name, &ann.boxes)?
            }
            _ => Vec::new(),
        };
        progress.inc(1);
        let view = View {
            cam,
            pose,
            height,
            floor: &floor,
            depth: depth.as_ref(),
        };
        let detections = evidence.detections(options.positions, &view, ann, summaries, clouds);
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
    let objects = fuse_objects(options, &evidence, &images)?;
    set_viewpoints(&mut images, &objects);

    let (lo, hi) = heights
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), h| {
            (a.min(*h), b.max(*h))
        });
    Ok(SceneFile {
        format: SCENE_FORMAT.into(),
        version: SCENE_VERSION,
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

/// The scene the images are of, which the scene config must name.
fn scene_name(structs: &ImageStructs, config: &SceneConfig) -> Result<String> {
    let scene = structs
        .cameras
        .first()
        .map(|c| ImageName::parse(&c.name))
        .transpose()?
        .map_or_else(|| config.scene.clone(), |n| n.scene());
    if scene != config.scene {
        return Err(Error::invalid(
            "scene config",
            format!(
                "names scene {:?} but the images are of {scene:?}",
                config.scene
            ),
        ));
    }
    Ok(scene)
}

/// A depth image (millimetres) and the intrinsics of its camera.
type Depth = (image::ImageBuffer<image::Luma<u16>, Vec<u16>>, Intrinsics);

/// The depth image of `image` (a 16-bit PNG in millimetres) and the
/// intrinsics of its camera.
fn read_depth(dir: &Path, image: &str, intrinsics: &BTreeMap<u32, Intrinsics>) -> Result<Depth> {
    let path = depth_path(dir, image)?;
    let img = image::open(&path).map_err(|e| Error::File {
        path: path.clone(),
        message: format!(
            "cannot read the depth image of {image} (a 16-bit PNG in millimetres): {e}"
        ),
    })?;
    let id = ImageName::parse(image)?.camera as u32;
    let k = intrinsics
        .get(&id)
        .or_else(|| {
            (intrinsics.len() == 1)
                .then(|| intrinsics.values().next())
                .flatten()
        })
        .ok_or_else(|| Error::invalid("cameras.txt", format!("no camera {id} for {image}")))?;
    Ok((img.into_luma16(), *k))
}

/// One image as the detections see it: its camera, floor pose and height,
/// and its depth image where positions come from depth.
struct View<'a> {
    cam: &'a CameraPose,
    pose: [f64; 3],
    height: f64,
    floor: &'a FloorFrame,
    depth: Option<&'a Depth>,
}

/// Per object instance, the evidence of where it is, gathered over images.
#[derive(Default)]
struct Evidence {
    /// World points of detections with a range (from summaries or depth).
    points: BTreeMap<u32, Vec<[f64; 3]>>,
    /// Bearing rays of detections with a summary.
    rays: BTreeMap<u32, Vec<BearingRay>>,
    /// (camera position, height, range) of every ranged detection, to
    /// compare the ranges with the fused positions.
    ranged: BTreeMap<u32, Vec<([f64; 2], f64, f64)>>,
    /// Camera positions of the views that saw the object.
    seen_from: BTreeMap<u32, Vec<[f64; 2]>>,
}

impl Evidence {
    /// The image's detections, each adding its evidence.
    fn detections(
        &mut self,
        positions: PositionSource,
        view: &View<'_>,
        ann: &Annotation,
        summaries: Option<&Vec<ClassifiedDetection>>,
        clouds: Vec<Vec<Vec<f64>>>,
    ) -> Vec<SceneDetection> {
        let View {
            cam,
            pose,
            height,
            floor,
            depth,
        } = *view;
        let (points, rays, ranged, seen_from) = (
            &mut self.points,
            &mut self.rays,
            &mut self.ranged,
            &mut self.seen_from,
        );
        let mut clouds = clouds.into_iter();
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
            let point = match (positions, summary, depth) {
                (PositionSource::Ranges, Some(s), _) => s
                    .range
                    .map(|r| floor.detection_point(cam, s.bearing, s.elevation, r)),
                (PositionSource::Depth, _, Some((img, k))) => {
                    median_depth(img, b).and_then(|mm| depth_point(floor, cam, k, b, mm / 1000.0))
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
                logit_gamma_mean: summary.map(|s| s.logit_gamma_mean.clone()),
                logit_gamma_cov: summary.map(|s| s.logit_gamma_cov.clone()),
                cpv: summary.map(|s| s.cpv.clone()),
                bearing: summary.map(|s| s.bearing),
                elevation: summary.map(|s| s.elevation),
                range: summary.and_then(|s| s.range),
            });
        }
        detections
    }
}

/// Objects: fused positions; front toward the reference image's camera or
/// the mean camera position of the views that saw the object.
fn fuse_objects(
    options: &AvdOptions,
    evidence: &Evidence,
    images: &[SceneImage],
) -> Result<Vec<SceneObject>> {
    let Evidence {
        points,
        rays,
        ranged,
        seen_from,
    } = evidence;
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

    Ok(objects)
}

/// Viewpoints (docs/design.md#viewpoints): the camera in the object's frame.
fn set_viewpoints(images: &mut [SceneImage], objects: &[SceneObject]) {
    for img in images.iter_mut() {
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
}
