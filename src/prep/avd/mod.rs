//! Active Vision Dataset scenes (data preparation, Sec. 5.C): camera poses
//! from `image_structs.mat`, boxes and moves from `annotations.json`,
//! precomputed classifier summaries, the floor plane, the action graph, the
//! objects' positions fused across views, and each detection's viewpoint.
//!
//! A scene folder `<Scene>_<NNN>_<scan>/` holds `annotations.json` and
//! `image_structs.mat` (and `jpg_rgb/`, `high_res_depth/`, which this
//! stage reads only to classify crops or measure depth).

mod command;
mod files;
mod floor;
mod positions;
mod prepare;
mod training;

pub use crate::io::classifications::{read_classifications, ClassifiedDetection};
pub use crate::io::scene_config::{InstanceConfig, SceneConfig};
use crate::io::scene_file::SCENE_MOVES;
pub use command::{prepare_avd, PrepAvdRequest, PreparedAvd};
pub use files::{
    depth_path, read_annotations, read_cameras, Annotation, BoundingBox, CameraPose, ImageName,
    ImageStructs, Intrinsics,
};
pub use floor::FloorFrame;
pub use positions::{
    depth_point, fuse_points, median_depth, triangulate_bearings, BearingRay, FusedPoint,
};
pub use prepare::{
    check_moves, prepare, prepare_with_progress, AvdOptions, ClassifierSource, PositionSource,
};
pub use training::{held_out, training_set, SceneTrainingOptions, StandIn};

/// The six moves of the image graph, with their `image_structs.mat` fields.
pub const MOVES: [(&str, &str); 6] = [
    (SCENE_MOVES[0], "rotate_ccw"),
    (SCENE_MOVES[1], "rotate_cw"),
    (SCENE_MOVES[2], "translate_forward"),
    (SCENE_MOVES[3], "translate_backward"),
    (SCENE_MOVES[4], "translate_left"),
    (SCENE_MOVES[5], "translate_right"),
];
