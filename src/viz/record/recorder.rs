//! The Rerun recorder: method steps into archetypes.

use super::blueprint::blueprint;
use super::observer::{MethodStep, PlanRecord, StepObserver};
use super::{JLP_GAP_WARNING, SIMPLEX_SAMPLES};
use crate::io::measurement_log::MeasurementHeader;
use crate::io::rrd::{APPLICATION_ID, TIMELINE};
use crate::math::geometry::Pose2;
use crate::viz::shapes::{
    cone_strips, covariance_ellipse, heading, low_uncertainty_psi, point, simplex_point,
};
use crate::viz::style::{Layer, Palette, Rgb};
use crate::{Error, Result};
use rand::SeedableRng;
use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::path::PathBuf;

/// Where a run's recording goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RecordingTarget {
    /// No recording.
    Off,
    /// An `.rrd` file; `{seed}` in the path is replaced by the run's seed.
    File(PathBuf),
    /// A running viewer, e.g. `rerun+http://127.0.0.1:9876/proxy`.
    Connect(String),
}

/// The viewer's default gRPC address (`rerun` listens there).
pub const DEFAULT_VIEWER: &str = "rerun+http://127.0.0.1:9876/proxy";

impl RecordingTarget {
    /// The target for `--connect [ADDR]`: an address given as `host:port`
    /// becomes the viewer's proxy URL.
    pub fn connect(addr: Option<&str>) -> Self {
        match addr {
            None | Some("") => Self::Connect(DEFAULT_VIEWER.into()),
            Some(a) if a.contains("://") => Self::Connect(a.into()),
            Some(a) => Self::Connect(format!("rerun+http://{a}/proxy")),
        }
    }

    /// The file a run's recording goes to, if any.
    pub fn file_for(&self, seed: u64) -> Option<PathBuf> {
        match self {
            Self::File(p) => Some(PathBuf::from(
                p.to_string_lossy().replace("{seed}", &seed.to_string()),
            )),
            _ => None,
        }
    }
}

/// An open recording of one experiment run.
pub struct Recorder {
    stream: rerun::RecordingStream,
    /// The temporary file written, renamed into place by `finish`. Declared
    /// after `stream`, so a recorder dropped unfinished (a failed run) first
    /// closes the file, then removes it.
    file: Option<PartialFile>,
    classes: Vec<String>,
    rng: rand::rngs::StdRng,
    methods: BTreeMap<String, MethodTrack>,
    palette: Palette,
    /// Steps whose shared true robot pose is logged (once, whichever
    /// inference method reports the step first).
    shared_truth: BTreeSet<i64>,
}

/// What the recorder keeps of a method between steps.
#[derive(Default)]
struct MethodTrack {
    trajectory: Vec<[f32; 2]>,
    true_trajectory: Vec<[f32; 2]>,
    seen: HashSet<u32>,
}

/// Ground truth's grey (docs/design.md#figures).
fn truth_grey() -> rerun::Color {
    rgb(Layer::Truth.colour())
}

pub(super) fn rgb(c: Rgb) -> rerun::Color {
    rerun::Color::from_rgb(c.0, c.1, c.2)
}

/// A data layer's grey, see-through (cones, candidate actions).
fn translucent(c: Rgb) -> rerun::Color {
    rerun::Color::from_unmultiplied_rgba(c.0, c.1, c.2, 150)
}

/// [`open_stream`] for a recording whose map is drawn in a 2-D view: that
/// view's y axis points down, so `world` is flipped to read as the world
/// does (x right, y up).
pub(super) fn open_map_stream(
    target: &RecordingTarget,
    builder: rerun::RecordingStreamBuilder,
    seed: u64,
) -> Result<Option<(rerun::RecordingStream, Option<PartialFile>)>> {
    let Some((stream, file)) = open_stream(target, builder, seed)? else {
        return Ok(None);
    };
    stream
        .log_static("world", &rerun::Transform3D::from_scale([1.0, -1.0, 1.0]))
        .map_err(logging_error)?;
    Ok(Some((stream, file)))
}

/// An error of logging to a recording stream.
pub(super) fn logging_error(e: impl std::fmt::Display) -> Error {
    Error::invalid("recording", format!("logging: {e}"))
}

fn rerun_error(what: &str, e: impl std::fmt::Display) -> Error {
    Error::invalid("recording", format!("{what}: {e}"))
}

impl Recorder {
    /// Opens the recording of run `seed` of `study`: the blueprint and the
    /// static ground truth (object poses with their front direction, true
    /// classes, the model's low-uncertainty viewpoint cones). `None` for
    /// [`RecordingTarget::Off`].
    pub fn open(
        target: &RecordingTarget,
        study: &str,
        seed: u64,
        header: &MeasurementHeader,
        methods: &[String],
    ) -> Result<Option<Recorder>> {
        if *target == RecordingTarget::Off {
            return Ok(None);
        }
        let builder = study_builder(study, seed).with_blueprint(blueprint(header, methods));
        let Some((stream, file)) = open_stream(target, builder, seed)? else {
            return Ok(None);
        };
        let palette = Palette::new(methods);
        let recorder = Recorder {
            stream,
            file,
            classes: header.classes.clone(),
            rng: rand::rngs::StdRng::seed_from_u64(seed ^ 0x5eed_0f77),
            methods: BTreeMap::new(),
            palette,
            shared_truth: BTreeSet::new(),
        };
        recorder.ground_truth(header)?;
        // Each method's curves in its own colour, named after it.
        for m in methods {
            for metric in ["msde", "entropy_sum", "reward", "step_seconds"] {
                recorder.log_static(
                    format!("metrics/{m}/{metric}"),
                    &rerun::SeriesLines::new()
                        .with_colors([recorder.color(m)])
                        .with_names([m.as_str()]),
                )?;
            }
        }
        Ok(Some(recorder))
    }

    fn log(
        &self,
        path: impl Into<rerun::EntityPath>,
        what: &impl rerun::AsComponents,
    ) -> Result<()> {
        self.stream
            .log(path, what)
            .map_err(|e| rerun_error("logging", e))
    }

    fn log_static(
        &self,
        path: impl Into<rerun::EntityPath>,
        what: &impl rerun::AsComponents,
    ) -> Result<()> {
        self.stream
            .log_static(path, what)
            .map_err(|e| rerun_error("logging", e))
    }

    fn ground_truth(&self, header: &MeasurementHeader) -> Result<()> {
        // The map is drawn in a 2-D view, whose y axis points down: flip it
        // so that the map reads as the world does (x right, y up).
        self.log_static("world", &rerun::Transform3D::from_scale([1.0, -1.0, 1.0]))?;
        let model = header
            .classifier_model
            .build_for(header.classes.len(), "classifier_model")?;
        let start = Pose2::from(header.prior.robot.mean);
        self.log_static(
            "world/ground_truth/start",
            &rerun::Points2D::new([point(&start)])
                .with_radii([0.12])
                .with_colors([truth_grey()])
                .with_labels(["start"]),
        )?;
        let Some(truth) = &header.ground_truth else {
            return Ok(());
        };
        // Arrows and cones to the map's scale: full size (1 m, 1.5 m) on
        // maps of 10 m and more (the simulations), smaller in a room (AVD).
        let points: Vec<(f64, f64)> = truth
            .objects
            .iter()
            .map(|o| (o.pose[0], o.pose[1]))
            .collect();
        let scale = crate::viz::shapes::map_scale(&points);
        for o in &truth.objects {
            let pose = Pose2::from(o.pose);
            let class = self.class_name(o.class);
            self.log_static(
                format!("world/ground_truth/objects/{}", o.id),
                &rerun::Arrows2D::from_vectors([heading(&pose, scale)])
                    .with_origins([point(&pose)])
                    .with_colors([truth_grey()])
                    .with_labels([format!("{}: {class}", o.id)]),
            )?;
            let psi = low_uncertainty_psi(model.as_ref(), o.class, 72)?;
            let cones = cone_strips(&pose, &psi, 72, 1.5 * scale);
            if !cones.is_empty() {
                self.log_static(
                    format!("world/ground_truth/objects/{}/viewpoint_cone", o.id),
                    &rerun::LineStrips2D::new(cones)
                        .with_colors([translucent(Layer::Front.colour())]),
                )?;
            }
        }
        Ok(())
    }

    /// Static points under the map: a scene's capture points.
    pub fn floor_plan(&self, points: &[(f64, f64)]) -> Result<()> {
        if points.is_empty() {
            return Ok(());
        }
        self.log_static(
            "world/floor_plan",
            &rerun::Points2D::new(points.iter().map(|&(x, y)| [x as f32, y as f32]))
                .with_radii([0.04])
                .with_colors([rgb(Layer::CapturePoints.colour())]),
        )
    }

    fn class_name(&self, class: usize) -> String {
        self.classes
            .get(class)
            .cloned()
            .unwrap_or_else(|| format!("class {class}"))
    }

    fn color(&self, method: &str) -> rerun::Color {
        rgb(self.palette.listed(method).unwrap_or(Layer::Truth.colour()))
    }

    fn event(&self, level: &str, text: String) -> Result<()> {
        self.log("events", &rerun::TextLog::new(text).with_level(level))
    }

    /// Writes what is buffered and, for a file, renames it into place;
    /// returns the file written.
    pub fn finish(self) -> Result<Option<PathBuf>> {
        let Recorder { stream, file, .. } = self;
        finish_stream(stream, file)
    }
}

/// The colour of `method` in the study's palette, as in its figures.
pub(super) fn method_color(palette: &mut Palette, method: &str) -> rerun::Color {
    rgb(palette.colour(method))
}

/// The builder of run `seed` of `study`'s recording (its id and name).
pub(super) fn study_builder(study: &str, seed: u64) -> rerun::RecordingStreamBuilder {
    rerun::RecordingStreamBuilder::new(APPLICATION_ID)
        .recording_id(format!("{study}-run-{seed}"))
        .recording_name(format!("{study}, run seed {seed}"))
}

/// Flushes `stream`, closes it (its footer is written) and, for a file,
/// renames it into place.
pub(super) fn finish_stream(
    stream: rerun::RecordingStream,
    file: Option<PartialFile>,
) -> Result<Option<PathBuf>> {
    if file.is_none() {
        // A viewer that accepted the connection but never reads would block
        // the flush (and the stream's drop) for ever: bounded, and on a
        // timeout the stream is left to the process's exit.
        if let Err(e) = stream.flush_with_timeout(VIEWER_FLUSH_TIMEOUT) {
            std::mem::forget(stream);
            return Err(rerun_error(
                &format!(
                    "the viewer did not take the whole recording within {} s (is it answering?)",
                    VIEWER_FLUSH_TIMEOUT.as_secs()
                ),
                e,
            ));
        }
        return Ok(None);
    }
    stream
        .flush_blocking()
        .map_err(|e| rerun_error("flushing the recording", e))?;
    drop(stream);
    file.map(PartialFile::commit).transpose()
}

/// How long a viewer may take to receive a finished recording.
const VIEWER_FLUSH_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(20);

/// The stream of `builder` to `target`: a file written under a temporary
/// name (renamed by [`PartialFile::commit`]) or a running viewer; `None`
/// for [`RecordingTarget::Off`].
pub(super) fn open_stream(
    target: &RecordingTarget,
    builder: rerun::RecordingStreamBuilder,
    seed: u64,
) -> Result<Option<(rerun::RecordingStream, Option<PartialFile>)>> {
    Ok(Some(match target {
        RecordingTarget::Off => return Ok(None),
        RecordingTarget::File(_) => {
            let path = target.file_for(seed).unwrap_or_default();
            let dir = match path.parent() {
                Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
                _ => PathBuf::from("."),
            };
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            let name = path.file_name().ok_or_else(|| {
                Error::invalid("recording", format!("{} names no file", path.display()))
            })?;
            let tmp = dir.join(format!(
                ".{}.{}.tmp",
                name.to_string_lossy(),
                std::process::id()
            ));
            // A file is read once it is complete: batch rows for longer than
            // the live default (200 ms), so each entity's steps share a few
            // chunks: the default study's file shrinks from 11.3 to 3.6 MB.
            let stream = builder
                .batcher_config(rerun::log::ChunkBatcherConfig {
                    flush_tick: std::time::Duration::from_secs(10),
                    ..rerun::log::ChunkBatcherConfig::DEFAULT
                })
                .save(&tmp)
                .map_err(|e| rerun_error(&format!("creating {}", tmp.display()), e))?;
            (stream, Some(PartialFile { tmp, path }))
        }
        RecordingTarget::Connect(url) => (
            {
                check_listening(url)?;
                builder.connect_grpc_opts(url.clone())
            }
            .map_err(|e| {
                rerun_error(
                    &format!("connecting to the viewer at {url} (is `rerun` running?)"),
                    e,
                )
            })?,
            None,
        ),
    }))
}

/// How long a viewer may take to accept the connection.
const CONNECT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(3);

/// Refuses a viewer address where nothing accepts a TCP connection within
/// [`CONNECT_TIMEOUT`]: Rerun's client would otherwise buffer and retry
/// silently, and the run would hang when it flushes.
fn check_listening(url: &str) -> Result<()> {
    use std::net::{TcpStream, ToSocketAddrs};
    let refuse = |why: String| {
        Error::invalid(
            "--connect",
            format!(
                "{why}: start a viewer first (`rerun`, or `rerun --port PORT`) or record to a file with --rrd"
            ),
        )
    };
    let rest = url.split_once("://").map_or(url, |(_, rest)| rest);
    let host = rest.split('/').next().unwrap_or(rest);
    let addrs: Vec<_> = host
        .to_socket_addrs()
        .map_err(|e| refuse(format!("{url}: {host} is not a host:port ({e})")))?
        .collect();
    if addrs
        .iter()
        .any(|a| TcpStream::connect_timeout(a, CONNECT_TIMEOUT).is_ok())
    {
        Ok(())
    } else {
        Err(refuse(format!("nothing listens at {host} ({url})")))
    }
}

/// A recording being written to a temporary file beside its target.
pub(super) struct PartialFile {
    tmp: PathBuf,
    path: PathBuf,
}

impl PartialFile {
    /// Renames the temporary file into place once it is whole and on
    /// disk. Rerun's file sink reports no write error (a full disk left a
    /// truncated file behind "wrote p.rrd"): the file is read back and its
    /// framing checked to its end message.
    pub(super) fn commit(self) -> Result<PathBuf> {
        crate::io::rrd::check_complete(&self.tmp).map_err(|e| Error::File {
            path: self.path.clone(),
            message: format!(
                "the recording was not written whole ({}): is the disk full? the file was \
                 left as it was",
                e.root()
            ),
        })?;
        std::fs::File::open(&self.tmp)
            .and_then(|f| f.sync_all())
            .map_err(|e| Error::io(&self.tmp, e))?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| Error::io(&self.path, e))?;
        Ok(self.path.clone())
    }
}

impl Drop for PartialFile {
    /// Best effort: a temporary file left behind is of no use (after a
    /// commit it no longer exists).
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.tmp);
    }
}

impl StepObserver for Recorder {
    fn observe(&mut self, s: &MethodStep<'_>) -> Result<()> {
        let k = s.posterior.step as i64;
        self.stream.set_time_sequence(TIMELINE, k);
        let method = s.method;
        let robot = Pose2::from(s.posterior.robot.mean);
        let mut track = self.methods.remove(method).unwrap_or_default();
        track.trajectory.push(point(&robot));
        self.log_estimate(s, &robot, &track)?;
        self.log_truth(s, &mut track)?;
        if let Some(plan) = &s.plan {
            self.log_plan(s, &robot, plan)?;
        }
        for o in &s.posterior.objects {
            self.log_object(s, o, &mut track)?;
        }
        self.log_metrics(s)?;
        self.methods.insert(method.to_string(), track);
        Ok(())
    }
}

impl Recorder {
    /// The method's estimated pose, path and 2σ ellipse.
    fn log_estimate(
        &mut self,
        s: &MethodStep<'_>,
        robot: &Pose2,
        track: &MethodTrack,
    ) -> Result<()> {
        let (method, color) = (s.method, self.color(s.method));
        let world = format!("world/{method}");
        self.log(
            format!("{world}/trajectory"),
            &rerun::LineStrips2D::new([track.trajectory.clone()]).with_colors([color]),
        )?;
        self.log(
            format!("{world}/robot"),
            &rerun::Arrows2D::from_vectors([heading(robot, 0.6)])
                .with_origins([point(robot)])
                .with_colors([color])
                .with_labels([method]),
        )?;
        if let Some(ellipse) = covariance_ellipse(&s.posterior.robot, 2.0, 32) {
            self.log(
                format!("{world}/robot/covariance"),
                &rerun::LineStrips2D::new([ellipse]).with_colors([color]),
            )?;
        }
        Ok(())
    }

    /// The true path: a planning method's own, or the run's shared one (once).
    fn log_truth(&mut self, s: &MethodStep<'_>, track: &mut MethodTrack) -> Result<()> {
        let (k, method, color) = (s.posterior.step as i64, s.method, self.color(s.method));
        let world = format!("world/{method}");
        let shared_logged = !s.own_path && !self.shared_truth.insert(k);
        if let Some(gt) = s.measured.gt_robot.filter(|_| !shared_logged) {
            let truth = Pose2::from(gt);
            // A closed loop drives its own robot; the inference methods
            // share the run's simulated path.
            let (path, tint) = if s.own_path {
                (format!("{world}/true_robot"), color)
            } else {
                ("world/ground_truth/robot".to_string(), truth_grey())
            };
            track.true_trajectory.push(point(&truth));
            self.log(
                path.clone(),
                &rerun::Arrows2D::from_vectors([heading(&truth, 0.6)])
                    .with_origins([point(&truth)])
                    .with_colors([tint]),
            )?;
            self.log(
                format!("{path}/trajectory"),
                &rerun::LineStrips2D::new([track.true_trajectory.clone()])
                    .with_colors([tint])
                    .with_radii([0.02]),
            )?;
        }
        Ok(())
    }

    /// The planner's root actions from the current estimate: the
    /// candidates as grey arrows without labels (labels of a dozen arrows
    /// from one point overlap into a blot), the chosen one in the method's
    /// colour with its name and value; every candidate's value goes to the
    /// step's event.
    fn log_plan(&mut self, s: &MethodStep<'_>, robot: &Pose2, plan: &PlanRecord<'_>) -> Result<()> {
        let (k, method, color) = (s.posterior.step as i64, s.method, self.color(s.method));
        let world = format!("world/{method}");
        let origin = point(robot);
        let vector = |t: &Pose2| {
            let p = point(t);
            [p[0] - origin[0], p[1] - origin[1]]
        };
        let others: Vec<[f32; 2]> = plan
            .targets
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != plan.chosen)
            .map(|(_, t)| vector(t))
            .collect();
        self.log(
            format!("{world}/plan/candidates"),
            &rerun::Arrows2D::from_vectors(others.iter().copied())
                .with_origins(std::iter::repeat_n(origin, others.len()))
                .with_colors([translucent(Layer::Front.colour())]),
        )?;
        if let (Some(target), Some(name)) =
            (plan.targets.get(plan.chosen), plan.names.get(plan.chosen))
        {
            let value = plan.values.get(plan.chosen).copied().unwrap_or(f64::NAN);
            self.log(
                format!("{world}/plan/chosen"),
                &rerun::Arrows2D::from_vectors([vector(target)])
                    .with_origins([origin])
                    .with_colors([color])
                    .with_labels([format!("{name}: {value:.3}")]),
            )?;
            let values: Vec<String> = plan
                .names
                .iter()
                .zip(plan.values.iter().zip(plan.errors))
                .map(|(n, (v, e))| format!("{n} {v:.3} ± {e:.1e}"))
                .collect();
            self.event(
                "DEBUG",
                format!(
                    "step {k}: {method} chose {name}, {} (values: {})",
                    plan.settlement,
                    values.join(", ")
                ),
            )?;
        }
        Ok(())
    }

    /// One object's class belief (bars, entropy, MSDE, simplex points) and
    /// pose estimate.
    fn log_object(
        &mut self,
        s: &MethodStep<'_>,
        o: &crate::io::posterior_log::ObjectPosterior,
        track: &mut MethodTrack,
    ) -> Result<()> {
        let (k, method, color) = (s.posterior.step as i64, s.method, self.color(s.method));
        let world = format!("world/{method}");
        let entity = format!("classification/{method}/objects/{}", o.id);
        if track.seen.insert(o.id) {
            self.event(
                "INFO",
                format!("step {k}: {method} first sees object {}", o.id),
            )?;
        }
        self.log(
            format!("{entity}/expected_lambda"),
            &rerun::BarChart::new(o.expected_lambda.clone()).with_color(color),
        )?;
        let sigma = o.lambda_sigmas();
        self.log(
            format!("{entity}/sigma"),
            &rerun::BarChart::new(sigma).with_color(color),
        )?;
        self.log(
            format!("{entity}/entropy"),
            &rerun::Scalars::single(o.entropy),
        )?;
        if let Some(error) = o.entropy_error {
            // The quadrature's estimated error of H(λ) (JLP).
            self.log(
                format!("{entity}/entropy_error"),
                &rerun::Scalars::single(error),
            )?;
        }
        if let Some(msde) = o.msde {
            self.log(format!("{entity}/msde"), &rerun::Scalars::single(msde))?;
        }
        let samples: Vec<Vec<f64>> = match (&o.lambda_samples, &o.mean_llambda, &o.cov_llambda) {
            (Some(p), _, _) => p.clone(),
            (None, Some(mean), Some(cov)) => {
                match crate::math::simplex::lg::LogisticGaussian::from_rows(mean.clone(), cov) {
                    Ok(lg) => (0..SIMPLEX_SAMPLES)
                        .map(|_| lg.sample(&mut self.rng))
                        .collect(),
                    Err(_) => Vec::new(),
                }
            }
            _ => vec![o.expected_lambda.clone()],
        };
        let points: Vec<[f32; 2]> = samples.iter().filter_map(|l| simplex_point(l)).collect();
        if !points.is_empty() {
            self.log(
                format!("{entity}/simplex"),
                &rerun::Points2D::new(points)
                    .with_radii([0.01])
                    .with_colors([color]),
            )?;
        }
        if let Some(pose) = &o.pose {
            let p = Pose2::from(pose.mean);
            let best = (0..o.expected_lambda.len())
                .max_by(|&a, &b| o.expected_lambda[a].total_cmp(&o.expected_lambda[b]))
                .unwrap_or(0);
            self.log(
                format!("{world}/objects/{}/pose", o.id),
                &rerun::Arrows2D::from_vectors([heading(&p, 0.8)])
                    .with_origins([point(&p)])
                    .with_colors([color])
                    .with_labels([format!(
                        "{}: {} {:.2}",
                        o.id,
                        self.class_name(best),
                        o.expected_lambda[best]
                    )]),
            )?;
            if let Some(ellipse) = covariance_ellipse(pose, 2.0, 32) {
                self.log(
                    format!("{world}/objects/{}/covariance", o.id),
                    &rerun::LineStrips2D::new([ellipse]).with_colors([color]),
                )?;
            }
        }
        Ok(())
    }

    /// The step's metrics of `<method>.csv` and the warning events.
    fn log_metrics(&mut self, s: &MethodStep<'_>) -> Result<()> {
        let (k, method) = (s.posterior.step as i64, s.method);
        let metrics = format!("metrics/{method}");
        let msde = s.posterior.msde_mean();
        if msde.is_finite() {
            self.log(format!("{metrics}/msde"), &rerun::Scalars::single(msde))?;
        }
        self.log(
            format!("{metrics}/entropy_sum"),
            &rerun::Scalars::single(s.posterior.entropy_sum()),
        )?;
        if let Some(r) = s.reward {
            self.log(format!("{metrics}/reward"), &rerun::Scalars::single(r))?;
        }
        self.log(
            format!("{metrics}/step_seconds"),
            &rerun::Scalars::single(s.posterior.step_seconds),
        )?;
        if let Some(gap) = s.posterior.jlp_gap.filter(|g| *g > JLP_GAP_WARNING) {
            self.event(
                "WARN",
                format!(
                    "step {k}: {method}: covariance gap {gap:.3} > {JLP_GAP_WARNING}: \
                     the classes' Σ⁻¹ differ, JLP's Lemma 6.3.1 is far from holding"
                ),
            )?;
        }
        if s.posterior.solver_unconverged == Some(true) {
            self.event(
                "WARN",
                format!(
                    "step {k}: {method}: the least-squares solve stopped before its minimum; \
                     the estimate is the best found"
                ),
            )?;
        }
        if let Some(c) = s.posterior.components.filter(|c| c.pruned > 0) {
            self.event(
                "DEBUG",
                format!(
                    "step {k}: {method} pruned {} component(s), {} kept",
                    c.pruned, c.kept
                ),
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::posterior_log::PosePosterior;
    use crate::models::SimEqualCov;
    use crate::viz::shapes::CONE_FRACTION;
    use proptest::prelude::*;

    /// `--connect` where nothing listens is refused (the probe gives up after
    /// `CONNECT_TIMEOUT`), not a hang.
    #[test]
    fn connecting_where_nothing_listens_is_refused() -> crate::TestResult {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map(|a| a.port())?;
        let target = RecordingTarget::connect(Some(&format!("127.0.0.1:{port}")));
        let builder = rerun::RecordingStreamBuilder::new(APPLICATION_ID);
        let err = open_stream(&target, builder, 1)
            .err()
            .ok_or("a connection where nothing listens was accepted")?;
        let message = err.to_string();
        assert!(
            message.starts_with("--connect: nothing listens at 127.0.0.1:"),
            "{message}"
        );
        Ok(())
    }

    /// A recording cut short (as by a full disk, where Rerun's file sink
    /// reports nothing) is refused at commit and the file already at the
    /// target keeps its bytes; a whole one is renamed into place.
    #[test]
    fn a_truncated_recording_is_never_committed() -> crate::TestResult {
        let dir = tempfile::tempdir()?;
        let path = dir.path().join("p.rrd");
        let target = RecordingTarget::File(path.clone());
        let (stream, file) = open_stream(&target, study_builder("s", 1), 1)?.ok_or("no stream")?;
        stream.log("x", &rerun::Points2D::new([[1.0, 2.0]]))?;
        finish_stream(stream, file)?;
        let whole = std::fs::read(&path)?;
        std::fs::write(&path, b"the user's old recording")?;
        for cut in [whole.len() / 2, whole.len() - 40, 12] {
            let tmp = dir.path().join(format!(".p.rrd.cut-{cut}.tmp"));
            std::fs::write(&tmp, &whole[..cut])?;
            let err = PartialFile {
                tmp: tmp.clone(),
                path: path.clone(),
            }
            .commit()
            .err()
            .ok_or("a truncated recording was committed")?
            .to_string();
            assert!(err.contains("not written whole"), "{err}");
            assert_eq!(std::fs::read(&path)?, b"the user's old recording");
            assert!(!tmp.exists(), "the partial file was left behind");
        }
        let tmp = dir.path().join(".p.rrd.whole.tmp");
        std::fs::write(&tmp, &whole)?;
        PartialFile {
            tmp,
            path: path.clone(),
        }
        .commit()?;
        assert_eq!(std::fs::read(&path)?, whole);
        Ok(())
    }

    proptest! {
        /// Every point of the 2σ ellipse is at Mahalanobis distance 2.
        #[test]
        fn ellipse_points_are_two_sigma_away(
            sx in 0.05f64..3.0, sy in 0.05f64..3.0, rho in -0.95f64..0.95,
            x in -10.0f64..10.0, y in -10.0f64..10.0,
        ) {
            let sxy = rho * sx * sy;
            let pose = PosePosterior {
                mean: [x, y, 0.3],
                cov: vec![vec![sx * sx, sxy, 0.0], vec![sxy, sy * sy, 0.0], vec![0.0, 0.0, 0.1]],
            };
            let points = covariance_ellipse(&pose, 2.0, 24).ok_or_else(|| TestCaseError::fail("PD"))?;
            prop_assert_eq!(points.len(), 25);
            let det = sx * sx * sy * sy - sxy * sxy;
            for p in points {
                let (dx, dy) = (p[0] as f64 - x, p[1] as f64 - y);
                let d2 = (sy * sy * dx * dx - 2.0 * sxy * dx * dy + sx * sx * dy * dy) / det;
                prop_assert!((d2 - 4.0).abs() < 1e-3 * 4.0, "d² = {}", d2);
            }
        }
    }

    #[test]
    fn a_singular_covariance_has_no_ellipse() {
        let pose = PosePosterior {
            mean: [0.0; 3],
            cov: vec![
                vec![1.0, 1.0, 0.0],
                vec![1.0, 1.0, 0.0],
                vec![0.0, 0.0, 1.0],
            ],
        };
        assert!(covariance_ellipse(&pose, 2.0, 8).is_none());
    }

    #[test]
    fn simplex_points_put_vertices_on_the_triangle() {
        let h = 0.5 * 3f64.sqrt();
        for (lambda, want) in [
            (vec![1.0, 0.0, 0.0], [0.0, 0.0]),
            (vec![0.0, 1.0, 0.0], [1.0, 0.0]),
            (vec![0.0, 0.0, 1.0], [0.5, h]),
            (vec![1.0 / 3.0; 3], [0.5, h / 3.0]),
            (vec![0.25, 0.75], [0.75, 0.0]),
        ] {
            let p = simplex_point(&lambda).unwrap_or([f32::NAN; 2]);
            assert!((p[0] as f64 - want[0]).abs() < 1e-6 && (p[1] as f64 - want[1]).abs() < 1e-6);
        }
        assert!(simplex_point(&[0.25; 4]).is_none());
    }

    /// sim-equal-cov: Tr Σ = 1/(1.4 + 0.6 cos ψ)², from 1/4 at ψ = 0 to
    /// 1/0.64 at ψ = π; the cone is where Σ ≤ ¼ + 0.1·(1/0.64 − ¼).
    #[test]
    fn the_cone_of_the_equal_covariance_model_is_its_front() -> crate::Result<()> {
        let psi = low_uncertainty_psi(&SimEqualCov, 0, 360)?;
        let cut = 0.25 + CONE_FRACTION * (1.0 / 0.64 - 0.25);
        let edge = ((1.0 / cut.sqrt() - 1.4) / 0.6).acos();
        assert!(!psi.is_empty());
        for p in &psi {
            assert!(p.abs() <= edge + 1e-9, "ψ = {p} outside ±{edge}");
        }
        // Every grid angle well inside the edge is in.
        for p in (0..360)
            .map(|i| -std::f64::consts::PI + std::f64::consts::TAU * (i as f64 + 0.5) / 360.0)
            .filter(|p| p.abs() < edge - 0.02)
        {
            assert!(psi.iter().any(|q| (q - p).abs() < 1e-12), "ψ = {p} missing");
        }
        let strips = cone_strips(&Pose2::new(1.0, 2.0, 0.5), &psi, 360, 1.5);
        assert_eq!(strips.len(), 1, "one cone around ψ = 0");
        Ok(())
    }

    /// A cone through ψ = ±π is one polygon, not two.
    #[test]
    fn a_cone_through_the_back_is_one_polygon() {
        let n = 36;
        let grid: Vec<f64> = (0..n)
            .map(|i| -std::f64::consts::PI + std::f64::consts::TAU * (i as f64 + 0.5) / n as f64)
            .collect();
        let back: Vec<f64> = grid.iter().copied().filter(|p| p.abs() > 2.5).collect();
        let strips = cone_strips(&Pose2::new(0.0, 0.0, 0.0), &back, n, 1.0);
        assert_eq!(strips.len(), 1);
        // Its arc stays behind the object (x < 0).
        assert!(strips[0][1..strips[0].len() - 1].iter().all(|p| p[0] < 0.0));
    }
}
