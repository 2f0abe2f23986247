//! The recording of a DA study's first run (docs/design.md#recordings): the
//! objects and the true robot path; per method and step every component's
//! robot-pose ellipse (line width ∝ weight), the DA marginal as bars and
//! the number of components and H(w) as curves, on the `step` timeline.

use super::blueprint::da_blueprint;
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
use nalgebra::DMatrix;
use std::path::PathBuf;

/// An open recording of a DA study.
pub struct DaRecorder {
    stream: rerun::RecordingStream,
    /// Declared after `stream` (see [`super::Recorder`]).
    file: Option<PartialFile>,
    methods: Vec<String>,
    palette: Palette,
}

/// What one method's belief is after one step, as recorded.
pub struct DaFrame<'a> {
    pub step: usize,
    /// (weight, robot pose, 3×3 covariance) per component.
    pub components: &'a [(f64, Pose2, DMatrix<f64>)],
    /// The DA marginal, heaviest first.
    pub histories: &'a [(Vec<Vec<u32>>, f64)],
    /// H(w) of the DA marginal.
    pub da_entropy: f64,
    pub true_robot: Pose2,
}

impl DaRecorder {
    /// Opens the recording of run `seed` of `study`, comparing `methods`;
    /// `None` for [`RecordingTarget::Off`].
    pub fn open(
        target: &RecordingTarget,
        study: &str,
        seed: u64,
        methods: &[String],
    ) -> Result<Option<Self>> {
        let builder = study_builder(study, seed).with_blueprint(da_blueprint(methods));
        let Some((stream, file)) = open_map_stream(target, builder, seed)? else {
            return Ok(None);
        };
        Ok(Some(Self {
            stream,
            file,
            methods: methods.to_vec(),
            palette: Palette::new(methods),
        }))
    }

    /// The objects (true poses, labelled by id, an arrow along each one's
    /// front: the viewpoint ψ the classifier model depends on), once.
    pub fn log_objects(&self, objects: &[(u32, Pose2)]) -> Result<()> {
        let grey = rgb(Layer::Truth.colour());
        self.stream
            .log_static(
                "world/objects",
                &rerun::Points2D::new(objects.iter().map(|(_, p)| [p.x as f32, p.y as f32]))
                    .with_labels(objects.iter().map(|(id, _)| format!("O{id}")))
                    .with_colors([grey])
                    .with_radii([0.1]),
            )
            .map_err(logging_error)?;
        self.stream
            .log_static(
                "world/objects/fronts",
                &rerun::Arrows2D::from_vectors(
                    objects
                        .iter()
                        .map(|(_, p)| [0.6 * p.yaw.cos() as f32, 0.6 * p.yaw.sin() as f32]),
                )
                .with_origins(objects.iter().map(|(_, p)| [p.x as f32, p.y as f32]))
                .with_colors([grey]),
            )
            .map_err(logging_error)
    }

    /// One method's belief after one step.
    pub fn log_step(&mut self, method: &str, frame: &DaFrame) -> Result<()> {
        let color = method_color(&mut self.palette, method);
        self.stream
            .set_time_sequence(TIMELINE, i64::try_from(frame.step).unwrap_or(i64::MAX));
        let log = |path: String, what: &dyn rerun::AsComponents| {
            self.stream.log(path, what).map_err(logging_error)
        };
        // The truth once per step: with the first method.
        if self.methods.first().map(String::as_str) == Some(method) {
            log(
                "world/truth/robot".into(),
                &rerun::Points2D::new([[frame.true_robot.x as f32, frame.true_robot.y as f32]])
                    .with_colors([rgb(Layer::Truth.colour())])
                    .with_radii([0.08])
                    .with_labels(["true x_k"]),
            )?;
        }
        let mut strips = Vec::new();
        let mut radii = Vec::new();
        for (w, pose, cov) in frame.components {
            let posterior = PosePosterior {
                mean: pose.to_array(),
                cov: (0..3)
                    .map(|r| (0..3).map(|c| cov[(r, c)]).collect())
                    .collect(),
            };
            if let Some(e) = covariance_ellipse(&posterior, 2.0, 48) {
                strips.push(e);
                radii.push((0.005 + 0.06 * w) as f32);
            }
        }
        log(
            format!("world/{method}/components"),
            &rerun::LineStrips2D::new(strips)
                .with_radii(radii)
                .with_colors([color]),
        )?;
        log(
            format!("da/{method}/marginal"),
            &rerun::BarChart::new(
                frame
                    .histories
                    .iter()
                    .take(20)
                    .map(|h| h.1)
                    .collect::<Vec<f64>>(),
            )
            .with_color(color),
        )?;
        log(
            format!("metrics/{method}/da_entropy"),
            &rerun::Scalars::single(frame.da_entropy),
        )?;
        log(
            format!("metrics/{method}/components"),
            &rerun::Scalars::single(frame.components.len() as f64),
        )
    }

    /// Writes what is buffered and, for a file, renames it into place.
    pub fn finish(self) -> Result<Option<PathBuf>> {
        let Self { stream, file, .. } = self;
        finish_stream(stream, file)
    }
}
