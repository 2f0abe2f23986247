//! PNG plots for people (the posterior logs and CSV files are for
//! machines): line charts drawn with plotters into a bitmap and written
//! atomically.
//!
//! Text needs a TrueType font, read at run time so no system font library
//! is linked: `EUSBSP_FONT` names one, otherwise the usual places of DejaVu
//! Sans / Liberation Sans / Arial are searched (Debian: `fonts-dejavu-core`).

use crate::fs::write_atomic;
use crate::io::posterior_log::PosteriorStep;
use crate::{Error, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// One curve.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// Markers only, no line (e.g. object positions on a map).
    pub markers_only: bool,
    /// Vertical error bars: ± this at each point.
    pub errors: Option<Vec<f64>>,
    /// How each point is drawn.
    pub marker: Marker,
    /// Line width in pixels (2 unless set; e.g. ∝ a component's weight).
    pub stroke: u32,
}

/// The mark at each point of a series.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Marker {
    #[default]
    Dot,
    /// An X (e.g. "never observed").
    Cross,
    /// Nothing: the line alone (outlines such as covariance ellipses).
    None,
    /// A small dot, for clouds of many points.
    Point,
}

impl Series {
    /// A curve through `points`.
    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
            markers_only: false,
            errors: None,
            marker: Marker::Dot,
            stroke: 2,
        }
    }

    /// An outline without markers or legend entry. Like every series with
    /// an empty label, it is drawn in the colour of the last labelled
    /// series before it.
    pub fn outline(points: Vec<(f64, f64)>) -> Self {
        Self {
            marker: Marker::None,
            ..Self::line("", points)
        }
    }

    /// Markers at `points`.
    pub fn markers(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            markers_only: true,
            ..Self::line(label, points)
        }
    }
}

/// A line chart.
#[derive(Debug, Clone, PartialEq)]
pub struct LinePlot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Fixed y range; `None` fits the data.
    pub y_range: Option<(f64, f64)>,
}

impl LinePlot {
    /// A chart whose y range fits the data.
    pub fn new(title: String, x_label: &str, y_label: &str, series: Vec<Series>) -> Self {
        Self {
            title,
            x_label: x_label.into(),
            y_label: y_label.into(),
            series,
            y_range: None,
        }
    }
}

const FONT_PLACES: [&str; 6] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
    "C:\\Windows\\Fonts\\arial.ttf",
];

/// Distinct colours that read on white (Tableau 10).
const COLOURS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Fails, naming what to install, when no font for plot labels is found:
/// a caller checks before its first write.
pub fn check_font() -> Result<()> {
    ensure_font()
}

/// Registers the font once per process (plotters keeps `&'static` bytes,
/// hence the one leaked buffer).
fn ensure_font() -> Result<()> {
    static FONT: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let candidates: Vec<String> = match std::env::var("EUSBSP_FONT") {
            Ok(p) => vec![p],
            Err(_) => FONT_PLACES.iter().map(|s| s.to_string()).collect(),
        };
        for path in &candidates {
            if let Ok(bytes) = std::fs::read(path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                return plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                    .map_err(|_| format!("{path} is not a TrueType font"));
            }
        }
        Err(format!(
            "no font for the plot labels in {}; install one (Debian: apt-get install \
             fonts-dejavu-core) or set EUSBSP_FONT to a .ttf file",
            candidates.join(", ")
        ))
    })
    .clone()
    .map_err(|e| Error::invalid("plot", e))
}

fn plot_error(e: impl std::fmt::Display) -> Error {
    Error::invalid("plot", e.to_string())
}

/// Draws `panels` one above the other into a PNG at `path`.
pub fn write_png(path: &Path, panels: &[LinePlot]) -> Result<()> {
    ensure_font()?;
    let (width, height) = (1000u32, 420 * panels.len().max(1) as u32);
    let mut buffer = vec![0u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let areas = root.split_evenly((panels.len().max(1), 1));
        for (panel, area) in panels.iter().zip(&areas) {
            draw(panel, area)?;
        }
        root.present().map_err(plot_error)?;
    }
    write_atomic(path, |w| {
        use image::ImageEncoder;
        image::codecs::png::PngEncoder::new(w)
            .write_image(&buffer, width, height, image::ExtendedColorType::Rgb8)
            .map_err(std::io::Error::other)
    })
}

fn draw(
    plot: &LinePlot,
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
) -> Result<()> {
    let points = plot.series.iter().flat_map(|s| s.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in points.filter(|(x, y)| x.is_finite() && y.is_finite()) {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if let Some((a, b)) = plot.y_range {
        (y0, y1) = (a, b);
    }
    // Room on the right for the legend.
    x1 += 0.22 * (x1 - x0).max(1.0);
    // Degenerate ranges still need a visible span.
    if x1 - x0 < 1e-12 {
        x1 = x0 + 1.0;
    }
    if y1 - y0 < 1e-12 {
        (y0, y1) = (y0 - 0.5, y1 + 0.5);
    }
    let mut chart = ChartBuilder::on(area)
        .caption(&plot.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(plot_error)?;
    chart
        .configure_mesh()
        .x_desc(&plot.x_label)
        .y_desc(&plot.y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(plot_error)?;
    // Outlines take the colour of the labelled series before them.
    let mut colour_index = 0;
    for (i, series) in plot.series.iter().enumerate() {
        if !series.label.is_empty() || i == 0 {
            colour_index = i;
        }
        let colour = COLOURS[colour_index % COLOURS.len()].stroke_width(series.stroke.max(1));
        let radius = match (series.marker, series.markers_only) {
            (Marker::Point, _) => 2,
            (_, true) => 6,
            _ => 3,
        };
        if let Some(errors) = &series.errors {
            chart
                .draw_series(
                    series.points.iter().zip(errors).map(|(&(x, y), &e)| {
                        PathElement::new(vec![(x, y - e), (x, y + e)], colour)
                    }),
                )
                .map_err(plot_error)?;
        }
        let labelled = !series.label.is_empty();
        match series.marker {
            Marker::Dot | Marker::Point => {
                let markers = chart
                    .draw_series(
                        series
                            .points
                            .iter()
                            .map(|&p| Circle::new(p, radius, colour.filled())),
                    )
                    .map_err(plot_error)?;
                if series.markers_only && labelled {
                    markers
                        .label(&series.label)
                        .legend(move |(x, y)| Circle::new((x + 9, y), 5, colour.filled()));
                }
            }
            Marker::Cross => {
                let markers = chart
                    .draw_series(
                        series
                            .points
                            .iter()
                            .map(|&p| Cross::new(p, radius + 1, colour)),
                    )
                    .map_err(plot_error)?;
                if series.markers_only && labelled {
                    markers
                        .label(&series.label)
                        .legend(move |(x, y)| Cross::new((x + 9, y), 5, colour));
                }
            }
            Marker::None => {}
        }
        if !series.markers_only {
            let line = chart
                .draw_series(LineSeries::new(series.points.iter().copied(), colour))
                .map_err(plot_error)?;
            if labelled {
                line.label(&series.label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour));
            }
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(plot_error)?;
    Ok(())
}

/// Per-object MSDE (6.102) and H(λ) over the steps of a posterior log, one
/// curve per object from its first observation on.
pub fn classification_curves(posterior: &[PosteriorStep]) -> Result<[LinePlot; 2]> {
    let method = posterior.first().map_or("", |s| s.method.as_str());
    let mut msde: std::collections::BTreeMap<u32, Vec<(f64, f64)>> = Default::default();
    let mut entropy: std::collections::BTreeMap<u32, Vec<(f64, f64)>> = Default::default();
    for step in posterior {
        for o in &step.objects {
            let Some(value) = o.msde else {
                return Err(Error::invalid(
                    "plot",
                    format!(
                        "object {} has no MSDE at step {}: the log has no ground truth",
                        o.id, step.step
                    ),
                ));
            };
            msde.entry(o.id)
                .or_default()
                .push((step.step as f64, value));
            entropy
                .entry(o.id)
                .or_default()
                .push((step.step as f64, o.entropy));
        }
    }
    let series = |curves: std::collections::BTreeMap<u32, Vec<(f64, f64)>>| {
        curves
            .into_iter()
            .map(|(id, points)| Series::line(format!("object {id}"), points))
            .collect()
    };
    Ok([
        LinePlot {
            title: format!("{method}: MSDE per object"),
            x_label: "step".into(),
            y_label: "MSDE".into(),
            // From 0, and past 0.25 (the uniform λ of m = 2) for scale.
            y_range: Some((
                0.0,
                msde.values()
                    .flatten()
                    .fold(0.3f64, |a, p| a.max(p.1 * 1.05)),
            )),
            series: series(msde),
        },
        LinePlot {
            title: format!("{method}: H(λ) per object"),
            x_label: "step".into(),
            y_label: "H(λ)".into(),
            series: series(entropy),
            y_range: None,
        },
    ])
}
