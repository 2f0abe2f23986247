//! Figures for people (the posterior logs and CSV files are for machines):
//! line and marker charts drawn with plotters, as PNG for screens and SVG
//! for papers, written atomically, in the one style of [`super::style`]:
//! explicit colours, integer step axes, categorical object axes, point
//! labels (object ids on maps) and the legend beside the data, never on it.
//!
//! Text needs a TrueType font, read at run time so no system font library
//! is linked: `EUSBSP_FONT` names one, otherwise the usual places of DejaVu
//! Sans / Liberation Sans / Arial are searched (Debian: `fonts-dejavu-core`).

use crate::fs::write_atomic;
use crate::io::posterior_log::PosteriorStep;
use crate::viz::style::{sequential, FigureFormats, Rgb};
use crate::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// One curve or set of markers.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// The legend entry; empty: none.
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
    /// The colour (a method's from its study's palette, a layer's grey).
    /// `None`: an unlabelled series takes the colour of the series before
    /// it; labelled ones take the sequential scale in their order.
    pub colour: Option<Rgb>,
    /// Text beside each point (e.g. object ids on a map).
    pub point_labels: Option<Vec<String>>,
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
    /// A filled square (true objects).
    Square,
    /// A filled triangle.
    Triangle,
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
            colour: None,
            point_labels: None,
        }
    }

    /// An outline without markers or legend entry.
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

    /// The same series in `colour`.
    pub fn coloured(self, colour: Rgb) -> Self {
        Self {
            colour: Some(colour),
            ..self
        }
    }
}

/// What the x axis is.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum XAxis {
    /// Real values, ticks where plotters puts them.
    #[default]
    Real,
    /// Integers (steps, images): integer ticks, the axis ends at the last.
    Steps,
    /// Categories at x = 0, 1, …, labelled by these names (rotated when
    /// many); series may be dodged about each integer.
    Categories(Vec<String>),
}

/// A chart.
#[derive(Debug, Clone, PartialEq)]
pub struct LinePlot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Fixed y range; `None` fits the data.
    pub y_range: Option<(f64, f64)>,
    pub x_axis: XAxis,
}

impl LinePlot {
    /// A chart whose y range fits the data, on a real x axis.
    pub fn new(title: String, x_label: &str, y_label: &str, series: Vec<Series>) -> Self {
        Self {
            title,
            x_label: x_label.into(),
            y_label: y_label.into(),
            series,
            y_range: None,
            x_axis: XAxis::Real,
        }
    }

    /// The same chart on `axis`.
    pub fn with_x_axis(self, axis: XAxis) -> Self {
        Self {
            x_axis: axis,
            ..self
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

/// The figure's pixel size: panels one above the other.
fn figure_size(panels: &[LinePlot]) -> (u32, u32) {
    (1100, 440 * panels.len().max(1) as u32)
}

/// Writes `panels` as the figure `png` and, as `formats` asks, its SVG
/// beside it (same stem); returns the files written.
pub fn write_figure(
    png: &Path,
    panels: &[LinePlot],
    formats: FigureFormats,
) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    if formats.png() {
        write_png(png, panels)?;
        written.push(png.to_path_buf());
    }
    if formats.svg() {
        let svg = png.with_extension("svg");
        write_svg(&svg, panels)?;
        written.push(svg);
    }
    Ok(written)
}

/// Draws `panels` one above the other into a PNG at `path`.
pub fn write_png(path: &Path, panels: &[LinePlot]) -> Result<()> {
    ensure_font()?;
    let (width, height) = figure_size(panels);
    let mut buffer = vec![0u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (width, height)).into_drawing_area();
        draw_panels(&root, panels)?;
    }
    write_atomic(path, |w| {
        use image::ImageEncoder;
        image::codecs::png::PngEncoder::new(w)
            .write_image(&buffer, width, height, image::ExtendedColorType::Rgb8)
            .map_err(std::io::Error::other)
    })
}

/// Draws `panels` one above the other into an SVG at `path`.
pub fn write_svg(path: &Path, panels: &[LinePlot]) -> Result<()> {
    ensure_font()?;
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, figure_size(panels)).into_drawing_area();
        draw_panels(&root, panels)?;
    }
    write_atomic(path, |w| std::io::Write::write_all(w, text.as_bytes()))
}

fn draw_panels<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, panels: &[LinePlot]) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(plot_error)?;
    let areas = root.split_evenly((panels.len().max(1), 1));
    for (panel, area) in panels.iter().zip(&areas) {
        draw(panel, area)?;
    }
    root.present().map_err(plot_error)
}

fn colour_of(rgb: Rgb) -> RGBColor {
    RGBColor(rgb.0, rgb.1, rgb.2)
}

/// Each series' colour: its own, the one before it for an unlabelled
/// series without one, else the sequential scale over the labelled ones.
fn resolve_colours(series: &[Series]) -> Vec<Rgb> {
    let labelled = series
        .iter()
        .filter(|s| !s.label.is_empty() && s.colour.is_none())
        .count();
    let mut next = 0;
    let mut previous = sequential(0, 1);
    series
        .iter()
        .map(|s| {
            let c = match s.colour {
                Some(c) => c,
                None if s.label.is_empty() => previous,
                None => {
                    next += 1;
                    sequential(next - 1, labelled)
                }
            };
            previous = c;
            c
        })
        .collect()
}

const LEGEND_FONT: u32 = 14;
const LEGEND_ROW: i32 = 19;

/// The legend's width in pixels: columns of its entries beside the chart.
fn legend_layout(entries: &[&str], height: u32) -> (u32, usize) {
    if entries.is_empty() {
        return (0, 0);
    }
    let rows_fit = ((height.saturating_sub(60)) / LEGEND_ROW as u32).max(1) as usize;
    let columns = entries.len().div_ceil(rows_fit).max(1);
    let longest = entries.iter().map(|e| e.chars().count()).max().unwrap_or(0);
    let column = (36 + 8 * longest as u32).min(300);
    (column * columns as u32 + 16, rows_fit)
}

/// The data range of `plot`, padded, and its axis.
fn ranges(plot: &LinePlot) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for s in &plot.series {
        for (i, &(x, y)) in s.points.iter().enumerate() {
            if !(x.is_finite() && y.is_finite()) {
                continue;
            }
            let e = s
                .errors
                .as_ref()
                .and_then(|e| e.get(i))
                .copied()
                .filter(|e| e.is_finite())
                .unwrap_or(0.0);
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y - e), y1.max(y + e));
        }
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if let Some((a, b)) = plot.y_range {
        (y0, y1) = (a, b);
    } else {
        let pad = 0.04 * (y1 - y0);
        (y0, y1) = (y0 - pad, y1 + pad);
    }
    match &plot.x_axis {
        XAxis::Categories(names) => (x0, x1) = (-0.5, names.len().max(1) as f64 - 0.5),
        XAxis::Steps => {
            (x0, x1) = (x0.round(), x1.round());
            let pad = if x1 > x0 { 0.015 * (x1 - x0) } else { 0.5 };
            (x0, x1) = (x0 - pad, x1 + pad);
        }
        XAxis::Real => {
            let pad = 0.03 * (x1 - x0);
            (x0, x1) = (x0 - pad, x1 + pad);
        }
    }
    // Degenerate ranges still need a visible span.
    if x1 - x0 < 1e-12 {
        (x0, x1) = (x0 - 0.5, x1 + 0.5);
    }
    if y1 - y0 < 1e-12 {
        (y0, y1) = (y0 - 0.5, y1 + 0.5);
    }
    ((x0, x1), (y0, y1))
}

/// A tick of a real axis without trailing zeros ("0.25", "8", not "8.0");
/// tiny and huge values in scientific notation ("1.5e-9").
fn real_tick(v: f64) -> String {
    let trim = |s: &str| s.trim_end_matches('0').trim_end_matches('.').to_string();
    if v != 0.0 && (v.abs() < 1e-3 || v.abs() >= 1e7) {
        let s = format!("{v:.4e}");
        return match s.split_once('e') {
            Some((mantissa, exponent)) => format!("{}e{exponent}", trim(mantissa)),
            None => s,
        };
    }
    let s = trim(&format!("{v:.6}"));
    if s == "-0" {
        "0".into()
    } else {
        s
    }
}

/// The label of an integer tick `v`, empty off the integers.
fn integer_tick(v: f64) -> Option<i64> {
    ((v - v.round()).abs() < 1e-6).then_some(v.round() as i64)
}

fn draw<DB: DrawingBackend>(plot: &LinePlot, area: &DrawingArea<DB, Shift>) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let colours = resolve_colours(&plot.series);
    let entries: Vec<(usize, &Series)> = plot
        .series
        .iter()
        .enumerate()
        .filter(|(_, s)| !s.label.is_empty())
        .collect();
    let (width, height) = area.dim_in_pixel();
    let names: Vec<&str> = entries.iter().map(|(_, s)| s.label.as_str()).collect();
    let (legend_width, rows) = legend_layout(&names, height);
    let legend_width = legend_width.min(width / 2);
    let (chart_area, legend_area) = area.split_horizontally(width - legend_width);
    let ((x0, x1), (y0, y1)) = ranges(plot);
    let categories = match &plot.x_axis {
        XAxis::Categories(names) => Some(names),
        _ => None,
    };
    let longest = categories
        .map(|c| c.iter().map(|n| n.chars().count()).max().unwrap_or(0))
        .unwrap_or(0);
    // Categories whose names would not fit side by side stand upright
    // (about 8 px per character at the tick font, 90 px of y axis).
    let upright = categories.is_some_and(|c| {
        let room = f64::from(width.saturating_sub(legend_width + 90)) / c.len().max(1) as f64;
        8.0 * longest as f64 > 0.9 * room
    });
    let x_label_area = if upright {
        (36 + 7 * longest as u32).min(200)
    } else {
        44
    };
    let mut chart = ChartBuilder::on(&chart_area)
        .caption(&plot.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(x_label_area)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(plot_error)?;
    let x_ticks = match &plot.x_axis {
        XAxis::Real => 10,
        XAxis::Steps => ((x1 - x0).round() as usize + 1).clamp(2, 11),
        XAxis::Categories(names) => names.len() + 1,
    };
    let format_x = |v: &f64| -> String {
        match &plot.x_axis {
            XAxis::Real => real_tick(*v),
            XAxis::Steps => integer_tick(*v).map(|i| i.to_string()).unwrap_or_default(),
            // Upright names are drawn below, by hand.
            XAxis::Categories(_) if upright => String::new(),
            XAxis::Categories(names) => integer_tick(*v)
                .and_then(|i| usize::try_from(i).ok())
                .and_then(|i| names.get(i).cloned())
                .unwrap_or_default(),
        }
    };
    chart
        .configure_mesh()
        .x_desc(&plot.x_label)
        .y_desc(&plot.y_label)
        .x_labels(x_ticks)
        .x_label_formatter(&format_x)
        .x_label_style(("sans-serif", 14))
        .y_label_formatter(&|v| real_tick(*v))
        .y_label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .light_line_style(RGBColor(246, 246, 246))
        .bold_line_style(RGBColor(222, 222, 222))
        .draw()
        .map_err(plot_error)?;
    if let (true, Some(names)) = (upright, categories) {
        // Each name read top to bottom, starting just under its tick
        // (plotters centres rotated tick labels on the axis).
        let font = ("sans-serif", 13)
            .into_font()
            .transform(FontTransform::Rotate90)
            .color(&BLACK);
        let (base_x, base_y) = chart_area.get_base_pixel();
        for (i, name) in names.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(i as f64, y0));
            chart_area
                .draw(&Text::new(
                    name.clone(),
                    (px - base_x + 7, py - base_y + 8),
                    font.clone(),
                ))
                .map_err(plot_error)?;
        }
    }
    for (series, &rgb) in plot.series.iter().zip(&colours) {
        let colour = colour_of(rgb).stroke_width(series.stroke.max(1));
        let radius = match (series.marker, series.markers_only) {
            (Marker::Point, _) => 2,
            (_, true) => 6,
            _ => 3,
        };
        if let Some(errors) = &series.errors {
            chart
                .draw_series(
                    series
                        .points
                        .iter()
                        .zip(errors)
                        .filter(|(_, e)| e.is_finite())
                        .map(|(&(x, y), &e)| {
                            PathElement::new(vec![(x, y - e), (x, y + e)], colour)
                        }),
                )
                .map_err(plot_error)?;
        }
        if !series.markers_only && series.points.len() > 1 {
            chart
                .draw_series(LineSeries::new(series.points.iter().copied(), colour))
                .map_err(plot_error)?;
        }
        // One draw call per series: every point's marker.
        let points = series.points.iter().copied();
        match series.marker {
            Marker::Dot | Marker::Point => chart
                .draw_series(points.map(|p| Circle::new(p, radius, colour.filled())))
                .map(|_| ()),
            Marker::Cross => chart
                .draw_series(points.map(|p| Cross::new(p, radius + 1, colour)))
                .map(|_| ()),
            Marker::Square => chart
                .draw_series(points.map(|p| {
                    EmptyElement::at(p)
                        + Rectangle::new([(-radius, -radius), (radius, radius)], colour.filled())
                }))
                .map(|_| ()),
            Marker::Triangle => chart
                .draw_series(points.map(|p| TriangleMarker::new(p, radius + 1, colour.filled())))
                .map(|_| ()),
            Marker::None => Ok(()),
        }
        .map_err(plot_error)?;
        if let Some(labels) = &series.point_labels {
            let font = ("sans-serif", 13).into_font().color(&colour_of(rgb));
            chart
                .draw_series(series.points.iter().zip(labels).map(|(&p, text)| {
                    EmptyElement::at(p)
                        + Text::new(text.clone(), (radius + 3, -radius - 12), font.clone())
                }))
                .map_err(plot_error)?;
        }
    }
    draw_legend(&legend_area, &entries, &colours, rows)
}

/// The legend in its own strip right of the chart: it never covers data.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(usize, &Series)],
    colours: &[Rgb],
    rows: usize,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    if entries.is_empty() {
        return Ok(());
    }
    let (width, _) = area.dim_in_pixel();
    let columns = entries.len().div_ceil(rows.max(1)).max(1) as i32;
    let column = (width as i32 - 16) / columns;
    let font = ("sans-serif", LEGEND_FONT)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    for (n, (i, series)) in entries.iter().enumerate() {
        let (col, row) = ((n / rows.max(1)) as i32, (n % rows.max(1)) as i32);
        let (x, y) = (8 + col * column, 48 + row * LEGEND_ROW);
        let colour = colour_of(colours[*i]).stroke_width(series.stroke.clamp(1, 4));
        if !series.markers_only {
            area.draw(&PathElement::new(vec![(x, y), (x + 22, y)], colour))
                .map_err(plot_error)?;
        }
        let centre = (x + 11, y);
        match series.marker {
            Marker::Dot | Marker::Point => area.draw(&Circle::new(centre, 4, colour.filled())),
            Marker::Cross => area.draw(&Cross::new(centre, 5, colour)),
            Marker::Square => area.draw(&Rectangle::new(
                [(centre.0 - 4, y - 4), (centre.0 + 4, y + 4)],
                colour.filled(),
            )),
            Marker::Triangle => area.draw(&TriangleMarker::new(centre, 5, colour.filled())),
            Marker::None => Ok(()),
        }
        .map_err(plot_error)?;
        area.draw(&Text::new(series.label.clone(), (x + 30, y), font.clone()))
            .map_err(plot_error)?;
    }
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
            x_axis: XAxis::Steps,
        },
        LinePlot {
            title: format!("{method}: H(λ) per object"),
            x_label: "step".into(),
            y_label: "H(λ)".into(),
            series: series(entropy),
            y_range: None,
            x_axis: XAxis::Steps,
        },
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_read_as_written_by_hand() {
        assert_eq!(real_tick(8.0), "8");
        assert_eq!(real_tick(0.25), "0.25");
        assert_eq!(real_tick(-0.0), "0");
        assert_eq!(real_tick(-1e-12 * 0.0), "0");
        assert_eq!(real_tick(1.5e-9), "1.5e-9");
        assert_eq!(real_tick(2e7), "2e7");
        assert_eq!(integer_tick(5.0000001), Some(5));
        assert_eq!(integer_tick(4.5), None);
    }

    #[test]
    fn a_figure_is_written_as_png_and_svg_in_its_colours(
    ) -> std::result::Result<(), Box<dyn std::error::Error>> {
        let dir = tempfile::tempdir()?;
        let png = dir.path().join("f.png");
        let colour = crate::viz::style::METHOD_COLOURS[1];
        let plot = LinePlot::new(
            "t".into(),
            "step",
            "y",
            vec![Series::line("m", vec![(1.0, 0.0), (2.0, 1.0), (3.0, 0.5)]).coloured(colour)],
        )
        .with_x_axis(XAxis::Steps);
        let written = write_figure(&png, &[plot], FigureFormats::PngAndSvg)?;
        assert_eq!(written, [png.clone(), dir.path().join("f.svg")]);
        let svg = std::fs::read_to_string(&written[1])?.to_ascii_lowercase();
        assert!(
            svg.matches(&colour.hex()).count() >= 3,
            "line, markers, legend"
        );
        // Integer ticks only, ending at the last step (plotters writes a
        // text's content on its own line).
        let tick = |t: &str| svg.contains(&format!(">\n{t}\n</text>"));
        assert!(tick("1") && tick("2") && tick("3"));
        assert!(!tick("2.5") && !tick("4") && !tick("1.5"));
        let image = image::open(&png)?.to_rgb8();
        assert!(image.pixels().filter(|p| p.0 == colour.rgb()).count() > 100);
        Ok(())
    }
}
