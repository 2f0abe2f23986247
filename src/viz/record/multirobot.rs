//! The recording of a multi-robot study's first run (docs/design.md#recordings):
//! the objects; per step the true robot positions and the communication
//! links between robots in range; per method and robot its belief (the
//! heaviest realization's robot pose with its 2σ ellipse and its object
//! estimates) and its number of realizations and MSDE as curves, all on
//! the `step` timeline.

use super::recorder::{
    finish_stream, logging_error, method_color, open_map_stream, rgb, study_builder, PartialFile,
};
use super::RecordingTarget;
use crate::io::posterior_log::PosePosterior;
use crate::io::rrd::TIMELINE;
use crate::math::geometry::Pose2;
use crate::viz::shapes::covariance_ellipse;
use crate::viz::style::{Layer, Palette};
use crate::Result;
use std::path::PathBuf;

/// One belief of one robot after one step, as recorded (and as a robot
/// process hands it to its parent).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MultiRobotFrame {
    pub robot: u32,
    pub method: String,
    pub step: usize,
    pub realizations: usize,
    /// MSDE over every object.
    pub msde_all: f64,
    /// The heaviest realization's robot pose and its 3×3 covariance (row-major).
    pub robot_pose: [f64; 3],
    pub robot_cov: Vec<f64>,
    /// The heaviest realization's object estimates: (id, pose).
    pub objects: Vec<(u32, [f64; 3])>,
}

/// An open recording of a multi-robot study.
pub struct MultiRobotRecorder {
    stream: rerun::RecordingStream,
    /// Declared after `stream` (see [`super::Recorder`]).
    file: Option<PartialFile>,
    palette: Palette,
}

impl MultiRobotRecorder {
    /// Opens the recording of run `seed` of `study`, comparing `methods`
    /// (in the study's order: their colours); `None` for
    /// [`RecordingTarget::Off`].
    pub fn open(
        target: &RecordingTarget,
        study: &str,
        seed: u64,
        methods: &[&str],
    ) -> Result<Option<Self>> {
        let Some((stream, file)) = open_map_stream(target, study_builder(study, seed), seed)?
        else {
            return Ok(None);
        };
        Ok(Some(Self {
            stream,
            file,
            palette: Palette::new(methods),
        }))
    }

    /// The objects (true poses, labelled by id and class), once.
    pub fn log_objects(&self, objects: &[(u32, Pose2, usize)]) -> Result<()> {
        let grey = rgb(Layer::Truth.colour());
        self.stream
            .log_static(
                "world/objects",
                &rerun::Points2D::new(objects.iter().map(|(_, p, _)| [p.x as f32, p.y as f32]))
                    .with_labels(
                        objects
                            .iter()
                            .map(|(id, _, c)| format!("O{id} (c={})", c + 1)),
                    )
                    .with_colors([grey])
                    .with_radii([0.15]),
            )
            .map_err(logging_error)
    }

    /// The true robot positions after step `k` and the links between the
    /// robots in range.
    pub fn log_truth(
        &self,
        k: usize,
        robots: &[(u32, [f64; 2])],
        links: &[(u32, u32)],
    ) -> Result<()> {
        self.stream
            .set_time_sequence(TIMELINE, i64::try_from(k).unwrap_or(i64::MAX));
        let black = rgb(Layer::Truth.colour());
        let at = |id: u32| {
            robots
                .iter()
                .find(|(r, _)| *r == id)
                .map(|(_, p)| [p[0] as f32, p[1] as f32])
        };
        self.stream
            .log(
                "world/truth/robots",
                &rerun::Points2D::new(robots.iter().map(|(_, p)| [p[0] as f32, p[1] as f32]))
                    .with_labels(robots.iter().map(|(id, _)| format!("r{id}")))
                    .with_colors([black])
                    .with_radii([0.12]),
            )
            .map_err(logging_error)?;
        let strips: Vec<Vec<[f32; 2]>> = links
            .iter()
            .filter_map(|(a, b)| Some(vec![at(*a)?, at(*b)?]))
            .collect();
        self.stream
            .log(
                "world/truth/links",
                &rerun::LineStrips2D::new(strips)
                    .with_colors([rgb(Layer::Front.colour())])
                    .with_radii([0.03]),
            )
            .map_err(logging_error)
    }

    /// One robot's belief after one step.
    pub fn log_frame(&mut self, frame: &MultiRobotFrame) -> Result<()> {
        let color = method_color(&mut self.palette, &frame.method);
        self.stream
            .set_time_sequence(TIMELINE, i64::try_from(frame.step).unwrap_or(i64::MAX));
        let base = format!("world/{}/r{}", frame.method, frame.robot);
        let log = |path: String, what: &dyn rerun::AsComponents| {
            self.stream.log(path, what).map_err(logging_error)
        };
        let [x, y, _] = frame.robot_pose;
        log(
            format!("{base}/pose"),
            &rerun::Points2D::new([[x as f32, y as f32]])
                .with_colors([color])
                .with_radii([0.1])
                .with_labels([format!("r{} ({})", frame.robot, frame.method)]),
        )?;
        if frame.robot_cov.len() == 9 {
            let posterior = PosePosterior {
                mean: frame.robot_pose,
                cov: frame.robot_cov.chunks(3).map(<[f64]>::to_vec).collect(),
            };
            if let Some(e) = covariance_ellipse(&posterior, 2.0, 48) {
                log(
                    format!("{base}/ellipse"),
                    &rerun::LineStrips2D::new([e]).with_colors([color]),
                )?;
            }
        }
        log(
            format!("{base}/objects"),
            &rerun::Points2D::new(
                frame
                    .objects
                    .iter()
                    .map(|(_, p)| [p[0] as f32, p[1] as f32]),
            )
            .with_labels(frame.objects.iter().map(|(id, _)| format!("O{id}")))
            .with_colors([color])
            .with_radii([0.08]),
        )?;
        let metrics = format!("metrics/r{}/{}", frame.robot, frame.method);
        log(
            format!("{metrics}/realizations"),
            &rerun::Scalars::single(frame.realizations as f64),
        )?;
        log(
            format!("{metrics}/msde_all"),
            &rerun::Scalars::single(frame.msde_all),
        )
    }

    /// Writes what is buffered and, for a file, renames it into place.
    pub fn finish(self) -> Result<Option<PathBuf>> {
        let Self { stream, file, .. } = self;
        finish_stream(stream, file)
    }
}
