//! The recording of a sequential study's first run (docs/design.md#recordings):
//! per object and method, the λ cloud on the simplex, E(λ) and σ as bars,
//! and σ of each class as a curve, on the `step` timeline (one step per image).

use super::recorder::{
    finish_stream, logging_error, method_color, open_stream, rgb, study_builder, PartialFile,
};
use super::RecordingTarget;
use crate::io::rrd::TIMELINE;
use crate::viz::shapes::simplex_point;
use crate::viz::style::{Layer, Palette};
use crate::Result;
use std::path::PathBuf;

/// An open recording of a sequential study.
pub struct SequenceRecorder {
    stream: rerun::RecordingStream,
    /// Declared after `stream` (see [`super::Recorder`]).
    file: Option<PartialFile>,
    classes: Vec<String>,
    /// The objects whose simplex outline is logged.
    outlined: std::collections::BTreeSet<(u32, String)>,
    palette: Palette,
}

impl SequenceRecorder {
    /// Opens the recording of run `seed` of `study`, comparing `methods`
    /// (in the study's order: their colours); `None` for
    /// [`RecordingTarget::Off`].
    pub fn open(
        target: &RecordingTarget,
        study: &str,
        seed: u64,
        classes: &[String],
        methods: &[String],
    ) -> Result<Option<Self>> {
        let Some((stream, file)) = open_stream(target, study_builder(study, seed), seed)? else {
            return Ok(None);
        };
        Ok(Some(Self {
            stream,
            file,
            classes: classes.to_vec(),
            outlined: Default::default(),
            palette: Palette::new(methods),
        }))
    }

    fn color(&mut self, method: &str) -> rerun::Color {
        method_color(&mut self.palette, method)
    }

    /// The simplex of object `id` under `method`: outline and corner names, once.
    fn log_simplex(&mut self, entity: &str, id: u32, method: &str) -> Result<()> {
        if !self.outlined.insert((id, method.to_string())) {
            return Ok(());
        }
        let m = self.classes.len();
        let corners: Vec<[f32; 2]> = (0..m)
            .filter_map(|i| {
                let mut e = vec![0.0; m];
                e[i] = 1.0;
                simplex_point(&e)
            })
            .collect();
        if corners.len() != m {
            return Ok(());
        }
        let mut outline = corners.clone();
        outline.push(corners[0]);
        self.stream
            .log_static(
                format!("{entity}/simplex/outline"),
                &rerun::LineStrips2D::new([outline]).with_colors([rgb(Layer::Front.colour())]),
            )
            .map_err(logging_error)?;
        self.stream
            .log_static(
                format!("{entity}/simplex/corners"),
                &rerun::Points2D::new(corners)
                    .with_labels(self.classes.clone())
                    .with_colors([rgb(Layer::Front.colour())]),
            )
            .map_err(logging_error)
    }

    /// Step `step` of `method` on object `id`: the shown points of the cloud,
    /// E(λ) and σ.
    pub fn log_step(
        &mut self,
        id: u32,
        method: &str,
        step: usize,
        points: &[Vec<f64>],
        expected: &[f64],
        sigma: &[f64],
    ) -> Result<()> {
        let entity = format!("objects/{id}/{method}");
        self.log_simplex(&entity, id, method)?;
        let color = self.color(method);
        self.stream
            .set_time_sequence(TIMELINE, i64::try_from(step).unwrap_or(i64::MAX));
        let log = |path: String, what: &dyn rerun::AsComponents| {
            self.stream.log(path, what).map_err(logging_error)
        };
        let cloud: Vec<[f32; 2]> = points.iter().filter_map(|p| simplex_point(p)).collect();
        if !cloud.is_empty() {
            log(
                format!("{entity}/simplex/cloud"),
                &rerun::Points2D::new(cloud)
                    .with_colors([color])
                    .with_radii([0.004]),
            )?;
        }
        if let Some(mean) = simplex_point(expected) {
            log(
                format!("{entity}/simplex/expected"),
                &rerun::Points2D::new([mean])
                    .with_colors([rgb(Layer::Truth.colour())])
                    .with_radii([0.012])
                    .with_labels(["E(λ)"]),
            )?;
        }
        log(
            format!("{entity}/expected_lambda"),
            &rerun::BarChart::new(expected.to_vec()).with_color(color),
        )?;
        log(
            format!("{entity}/sigma"),
            &rerun::BarChart::new(sigma.to_vec()).with_color(color),
        )?;
        for (class, s) in self.classes.iter().zip(sigma) {
            log(
                format!("metrics/{id}/{method}/sigma/{class}"),
                &rerun::Scalars::single(*s),
            )?;
        }
        Ok(())
    }

    /// Writes what is buffered and, for a file, renames it into place.
    pub fn finish(self) -> Result<Option<PathBuf>> {
        let Self { stream, file, .. } = self;
        finish_stream(stream, file)
    }
}
