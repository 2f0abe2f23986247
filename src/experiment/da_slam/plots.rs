//! The figures of a DA study: the α sweep (Fig. 3.5), the metrics along
//! the first run, the DA marginal as bars and the components' robot-pose
//! ellipses at the snapshot steps (Fig. 3.4).

use super::results::{Snapshot, StepRow, SummaryRow};
use crate::io::posterior_log::PosePosterior;
use crate::viz::plot::{LinePlot, Marker, Series, XAxis};
use crate::viz::shapes::covariance_ellipse;
use crate::viz::style::{Layer, Palette};
use crate::worlds::da::DaScenario;

/// Components drawn per panel, the heaviest first, and the lightest drawn.
const DRAWN_COMPONENTS: usize = 40;
const DRAWN_WEIGHT: f64 = 1e-3;
/// DA histories shown per bar panel.
const SHOWN_HISTORIES: usize = 12;

/// A plotted metric: its label and how to read it from a row.
type Metric<R> = (&'static str, fn(&R) -> f64);

/// Fig. 3.5: each metric (mean over k, over the runs) against α, per method.
pub fn alpha_sweep_plot(study: &str, summary: &[SummaryRow]) -> Vec<LinePlot> {
    let metrics: [Metric<SummaryRow>; 4] = [
        ("H(w) of the DA marginal", |r| r.da_entropy_mean_over_k),
        ("det Σ of x_k (heaviest)", |r| r.det_sigma_mean_over_k),
        ("x̃ w_max (m)", |r| r.error_wmax_mean_over_k),
        ("x̃ w_avg (m)", |r| r.error_wavg_mean_over_k),
    ];
    let mut methods: Vec<&str> = Vec::new();
    for r in summary {
        if !methods.contains(&r.method.as_str()) {
            methods.push(&r.method);
        }
    }
    let mut palette = Palette::new(&methods);
    metrics
        .iter()
        .map(|(label, f)| {
            let series = methods
                .iter()
                .map(|m| {
                    Series::line(
                        *m,
                        summary
                            .iter()
                            .filter(|r| r.method == *m)
                            .filter_map(|r| Some((r.alpha?, f(r))))
                            .collect(),
                    )
                    .coloured(palette.colour(m))
                })
                .collect();
            LinePlot::new(format!("{study}: {label}, mean over k"), "α", label, series)
        })
        .collect()
}

/// The first run's metrics along the steps, per method.
pub fn metrics_plot(label: &str, names: &[String], rows: &[&[StepRow]]) -> Vec<LinePlot> {
    let metrics: [Metric<StepRow>; 5] = [
        ("H(w) of the DA marginal", |r| r.da_entropy),
        ("components", |r| r.components as f64),
        ("det Σ of x_k (heaviest)", |r| r.det_sigma),
        ("x̃ w_max (m)", |r| r.error_wmax),
        ("detections associated right (share)", |r| {
            r.da_correct_share
        }),
    ];
    let palette = Palette::new(names);
    metrics
        .iter()
        .map(|(metric, f)| {
            let series = names
                .iter()
                .zip(rows)
                .map(|(n, rows)| {
                    Series::line(
                        n.clone(),
                        rows.iter()
                            .map(|r| (r.step as f64, f(r)))
                            .filter(|p| p.1.is_finite())
                            .collect(),
                    )
                    .coloured(palette.listed(n).unwrap_or(Layer::Truth.colour()))
                })
                .collect();
            let mut plot = LinePlot::new(format!("{label}: {metric}"), "step k", metric, series)
                .with_x_axis(XAxis::Steps);
            if metric.ends_with("(share)") {
                plot.y_range = Some((0.0, 1.05));
            }
            plot
        })
        .collect()
}

/// Fig. 3.4 (i)–(l): P(β_{1:k} | H_k) of the heaviest histories at each
/// snapshot step, one bar per history and method; the true history marked.
pub fn bars_plot(names: &[String], snapshots: &[&[Snapshot]], steps: &[usize]) -> Vec<LinePlot> {
    let palette = Palette::new(names);
    steps
        .iter()
        .map(|&k| {
            // The union of the methods' heaviest histories, in first-seen order.
            let mut shown: Vec<&Vec<Vec<u32>>> = Vec::new();
            let mut truth = None;
            for snaps in snapshots {
                if let Some(s) = snaps.iter().find(|s| s.step == k) {
                    truth = Some(&s.true_history);
                    for (h, _) in s.histories.iter().take(SHOWN_HISTORIES) {
                        if !shown.contains(&h) {
                            shown.push(h);
                        }
                    }
                }
            }
            if let Some(t) = truth {
                if !shown.contains(&t) {
                    shown.push(t);
                }
            }
            let mut series = Vec::new();
            let width = 0.8 / names.len().max(1) as f64;
            for (j, (name, snaps)) in names.iter().zip(snapshots).enumerate() {
                let Some(s) = snaps.iter().find(|s| s.step == k) else {
                    continue;
                };
                let offset = (j as f64 - 0.5 * (names.len() as f64 - 1.0)) * width;
                let tops: Vec<(f64, f64)> = shown
                    .iter()
                    .enumerate()
                    .map(|(x, h)| {
                        let w = s
                            .histories
                            .iter()
                            .find(|(g, _)| g == *h)
                            .map_or(0.0, |g| g.1);
                        (x as f64 + 1.0 + offset, w)
                    })
                    .collect();
                // One polyline per method (bars joined along y = 0), so each
                // method is one series and keeps its colour in every panel.
                let mut bars = Vec::with_capacity(3 * tops.len());
                for (x, w) in tops {
                    bars.extend([(x, 0.0), (x, w), (x, 0.0)]);
                }
                series.push(Series {
                    marker: Marker::None,
                    ..Series::line(name.clone(), bars)
                        .coloured(palette.listed(name).unwrap_or(Layer::Truth.colour()))
                });
            }
            if let Some(x) = truth.and_then(|t| shown.iter().position(|h| *h == t)) {
                series.push(Series {
                    marker: Marker::Cross,
                    ..Series::markers("true DA", vec![(x as f64 + 1.0, 0.0)])
                        .coloured(Layer::Truth.colour())
                });
            }
            LinePlot {
                y_range: Some((0.0, 1.05)),
                ..LinePlot::new(
                    format!("P(β_1:k | H_k) at k = {k}"),
                    "DA history (heaviest first)",
                    "probability",
                    series,
                )
                .with_x_axis(XAxis::Steps)
            }
        })
        .collect()
}

/// Fig. 3.4 (a)–(h): per snapshot step and method, the 2σ ellipse of the
/// robot pose of every component, line width ∝ weight (the heaviest labelled), the true path
/// so far and the objects.
pub fn components_plot(
    scenario: &DaScenario,
    names: &[String],
    snapshots: &[&[Snapshot]],
    steps: &[usize],
) -> Vec<LinePlot> {
    let palette = Palette::new(names);
    let mut panels = Vec::new();
    for &k in steps {
        for (name, snaps) in names.iter().zip(snapshots) {
            let colour = palette.listed(name).unwrap_or(Layer::Truth.colour());
            let Some(s) = snaps.iter().find(|s| s.step == k) else {
                continue;
            };
            let mut path = vec![(scenario.true_start.x, scenario.true_start.y)];
            path.extend(
                scenario
                    .steps
                    .iter()
                    .take(k)
                    .map(|st| (st.true_robot.x, st.true_robot.y)),
            );
            let mut series = vec![
                Series {
                    marker: Marker::None,
                    ..Series::line("true path", path).coloured(Layer::Truth.colour())
                },
                Series {
                    marker: Marker::Square,
                    point_labels: Some(scenario.objects.iter().map(|o| o.id.to_string()).collect()),
                    ..Series::markers(
                        "objects (id)",
                        scenario
                            .objects
                            .iter()
                            .map(|o| (o.pose.x, o.pose.y))
                            .collect(),
                    )
                    .coloured(Layer::Truth.colour())
                },
            ];
            for (i, (w, pose, cov)) in s
                .components
                .iter()
                .filter(|c| c.0 >= DRAWN_WEIGHT)
                .take(DRAWN_COMPONENTS)
                .enumerate()
            {
                let posterior = PosePosterior {
                    mean: pose.to_array(),
                    cov: (0..3)
                        .map(|r| (0..3).map(|c| cov[(r, c)]).collect())
                        .collect(),
                };
                let Some(ellipse) = covariance_ellipse(&posterior, 2.0, 48) else {
                    continue;
                };
                let points = ellipse
                    .iter()
                    .map(|p| (f64::from(p[0]), f64::from(p[1])))
                    .collect();
                // Line width ∝ weight (1 to 6 px), as the thesis' Fig. 3.4.
                let stroke = 1 + (5.0 * w.clamp(0.0, 1.0)).round() as u32;
                series.push(if i == 0 {
                    Series {
                        marker: Marker::None,
                        stroke,
                        ..Series::line(format!("components (heaviest w = {w:.2})"), points)
                            .coloured(colour)
                    }
                } else {
                    Series {
                        stroke,
                        ..Series::outline(points).coloured(colour)
                    }
                });
            }
            panels.push(LinePlot::new(
                format!("{name}, k = {k}: {} components", s.components.len()),
                "x (m)",
                "y (m)",
                series,
            ));
        }
    }
    panels
}
