//! The sequential study's figures: E(λ) ± σ per class over the images
//! (Fig. 5.4), the λ cloud on the simplex per step (Fig. 5.5), and SS
//! against AP (Fig. 5.9).

use super::results::SubsamplingRow;
use super::trace::TraceStep;
use crate::viz::plot::{LinePlot, Marker, Series, XAxis};
use crate::viz::shapes::simplex_point;
use crate::viz::style::{Layer, Palette};
use crate::worlds::sequences::ObjectSequence;

/// Most simplex panels drawn per method and object (steps evenly spaced).
const SIMPLEX_PANELS: usize = 6;

/// One panel per method: E(λ^i) with ± σ_i bars, one curve per class.
pub(super) fn expected_plot(
    study: &str,
    classes: &[String],
    object: &ObjectSequence,
    methods: &[String],
    traces: &[Vec<TraceStep>],
) -> Vec<LinePlot> {
    methods
        .iter()
        .zip(traces)
        .map(|(method, steps)| LinePlot {
            title: format!(
                "{study}: {method}, object {} (true class {})",
                object.id, classes[object.true_class]
            ),
            x_label: "image k".into(),
            y_label: "E(λ) ± σ".into(),
            series: classes
                .iter()
                .enumerate()
                .map(|(i, class)| Series {
                    errors: Some(steps.iter().map(|s| s.summary.sigma[i]).collect()),
                    ..Series::line(
                        class.clone(),
                        steps
                            .iter()
                            .enumerate()
                            .map(|(t, s)| ((t + 1) as f64, s.summary.expected[i]))
                            .collect(),
                    )
                })
                .collect(),
            y_range: Some((0.0, 1.0)),
            x_axis: XAxis::Steps,
        })
        .collect()
}

/// The cloud {λ_k} on the simplex at up to [`SIMPLEX_PANELS`] steps; `None`
/// for more than three classes (no planar simplex).
pub(super) fn simplex_plot(
    classes: &[String],
    object: &ObjectSequence,
    method: &str,
    steps: &[TraceStep],
    palette: &Palette,
) -> Option<Vec<LinePlot>> {
    let colour = palette.listed(method).unwrap_or(Layer::Truth.colour());
    let corners: Vec<[f64; 2]> = (0..classes.len())
        .map(|i| {
            let mut e = vec![0.0; classes.len()];
            e[i] = 1.0;
            simplex_point(&e).map(|p| [f64::from(p[0]), f64::from(p[1])])
        })
        .collect::<Option<_>>()?;
    let mut outline: Vec<(f64, f64)> = corners.iter().map(|c| (c[0], c[1])).collect();
    outline.push(outline[0]);
    let corner_names = if classes.len() == 3 {
        format!(
            "corners: {} (left), {} (right), {} (top)",
            classes[0], classes[1], classes[2]
        )
    } else {
        format!("{} at 0, {} at 1", classes[0], classes[1])
    };
    let n = steps.len();
    let mut chosen: Vec<usize> = (0..SIMPLEX_PANELS.min(n))
        .map(|j| {
            if SIMPLEX_PANELS >= n {
                j
            } else {
                j * (n - 1) / (SIMPLEX_PANELS - 1)
            }
        })
        .collect();
    chosen.dedup();
    Some(
        chosen
            .into_iter()
            .map(|t| {
                let s = &steps[t];
                let points = s
                    .shown
                    .iter()
                    .filter_map(|l| simplex_point(l))
                    .map(|p| (f64::from(p[0]), f64::from(p[1])))
                    .collect();
                let mean = simplex_point(&s.summary.expected)
                    .map(|p| vec![(f64::from(p[0]), f64::from(p[1]))])
                    .unwrap_or_default();
                LinePlot {
                    title: format!(
                        "{method}, object {}, image {} ({} points); {corner_names}",
                        object.id,
                        t + 1,
                        s.points
                    ),
                    x_label: String::new(),
                    y_label: String::new(),
                    series: vec![
                        Series {
                            marker: Marker::None,
                            ..Series::line("simplex", outline.clone())
                                .coloured(Layer::Front.colour())
                        },
                        Series {
                            marker: Marker::Point,
                            ..Series::markers(format!("λ_{}", t + 1), points).coloured(colour)
                        },
                        Series {
                            marker: Marker::Cross,
                            ..Series::markers("E(λ)", mean).coloured(Layer::Truth.colour())
                        },
                    ],
                    y_range: Some((-0.05, 0.92)),
                    x_axis: XAxis::Real,
                }
            })
            .collect(),
    )
}

/// Fig. 5.9: median time per step of AP and of SS at each N_ss, and SS's
/// mean squared error of E(λ) against AP's, per N_ss.
pub(super) fn subsampling_plot(
    study: &str,
    rows: &[SubsamplingRow],
    palette: &Palette,
) -> Vec<LinePlot> {
    let mut timing: Vec<Series> = Vec::new();
    for r in rows {
        match timing.iter_mut().find(|s| s.label == r.method) {
            Some(s) => s.points.push((r.step as f64, r.step_seconds_median * 1e3)),
            None => timing.push(
                Series::line(
                    r.method.clone(),
                    vec![(r.step as f64, r.step_seconds_median * 1e3)],
                )
                .coloured(palette.listed(&r.method).unwrap_or(Layer::Truth.colour())),
            ),
        }
    }
    let mut by_samples: Vec<(usize, Vec<f64>)> = Vec::new();
    for r in rows {
        if let Some(n) = r.samples {
            match by_samples.iter_mut().find(|(m, _)| *m == n) {
                Some((_, v)) => v.push(r.mse_mean),
                None => by_samples.push((n, vec![r.mse_mean])),
            }
        }
    }
    let mse = by_samples
        .iter()
        .map(|(n, v)| (*n as f64, v.iter().sum::<f64>() / v.len().max(1) as f64))
        .collect();
    vec![
        LinePlot {
            title: format!("{study}: time per step, AP against SS"),
            x_label: "image k".into(),
            y_label: "median ms per step".into(),
            series: timing,
            y_range: None,
            x_axis: XAxis::Steps,
        },
        LinePlot {
            title: format!(
                "{study}: MSE of SS's E(λ) against AP's (mean over steps, runs, objects)"
            ),
            x_label: "N_ss".into(),
            y_label: "MSE".into(),
            series: vec![Series::line("seq-ss", mse)
                .coloured(palette.listed("seq-ss").unwrap_or(Layer::Truth.colour()))],
            y_range: None,
            x_axis: XAxis::Steps,
        },
    ]
}
