//! The figures of a multi-robot study: the metrics of Figs. 4.2–4.3 over
//! the steps (mean over runs and robots), per robot, and the true tracks
//! with the objects (Fig. 4.2a).

use super::results::{Metric, StepRow};
use crate::viz::plot::{LinePlot, Marker, Series, XAxis};
use crate::viz::style::{Layer, Palette};
use crate::worlds::multirobot::MultiRobotScenario;
use std::collections::BTreeMap;

/// The mean of `f` per step over the rows of `method` that `keep` admits.
fn mean_curve(
    rows: &[StepRow],
    method: &str,
    keep: &dyn Fn(&StepRow) -> bool,
    f: fn(&StepRow) -> f64,
) -> Vec<(f64, f64)> {
    let mut by_step: BTreeMap<usize, (f64, usize)> = BTreeMap::new();
    for r in rows.iter().filter(|r| r.method == method && keep(r)) {
        let v = f(r);
        if v.is_finite() {
            let e = by_step.entry(r.step).or_insert((0.0, 0));
            e.0 += v;
            e.1 += 1;
        }
    }
    by_step
        .into_iter()
        .map(|(k, (s, n))| (k as f64, s / n as f64))
        .collect()
}

/// Figs. 4.2b–e and 4.3a: each metric over the steps, per method.
pub fn metrics_plot(study: &str, methods: &[&str], rows: &[StepRow]) -> Vec<LinePlot> {
    let mut palette = Palette::new(methods);
    let metrics: [Metric; 6] = [
        ("x̃ w_avg robot position (m)", |r| r.robot_error),
        ("x̃ w_avg object positions (m)", |r| r.object_error),
        ("√tr Σ robot position (m)", |r| r.robot_sigma),
        ("√tr Σ object positions (m)", |r| r.object_sigma),
        ("MSDE (4.48), known objects", |r| r.msde_known),
        ("realizations", |r| r.realizations as f64),
    ];
    metrics
        .iter()
        .map(|(label, f)| {
            let series = methods
                .iter()
                .map(|m| {
                    Series::line(*m, mean_curve(rows, m, &|_| true, *f)).coloured(palette.colour(m))
                })
                .collect();
            LinePlot::new(
                format!("{study}: {label}, mean over runs and robots"),
                "step k",
                label,
                series,
            )
            .with_x_axis(XAxis::Steps)
        })
        .collect()
}

/// One panel per robot: `f` over the steps, per method (mean over runs).
pub fn per_robot_plot(
    methods: &[&str],
    rows: &[StepRow],
    label: &str,
    f: fn(&StepRow) -> f64,
) -> Vec<LinePlot> {
    let mut robots: Vec<u32> = rows.iter().map(|r| r.robot).collect();
    robots.sort_unstable();
    robots.dedup();
    let mut palette = Palette::new(methods);
    robots
        .iter()
        .map(|robot| {
            let series = methods
                .iter()
                .map(|m| {
                    Series::line(*m, mean_curve(rows, m, &|r| r.robot == *robot, f))
                        .coloured(palette.colour(m))
                })
                .collect();
            LinePlot::new(
                format!("robot r{robot}: {label}, mean over runs"),
                "step k",
                label,
                series,
            )
            .with_x_axis(XAxis::Steps)
        })
        .collect()
}

/// Fig. 4.2a: the true tracks (start marked), one sequential colour per
/// robot, and the objects in grey, one shape per class, labelled by id.
pub fn tracks_plot(scenario: &MultiRobotScenario) -> Vec<LinePlot> {
    let mut series = Vec::new();
    for r in &scenario.robots {
        series.push(Series::line(
            format!("r{}", r.id),
            r.truth.iter().map(|p| (p.x, p.y)).collect(),
        ));
    }
    for (c, name) in scenario.classes.iter().enumerate() {
        let objects: Vec<_> = scenario.objects.iter().filter(|o| o.class == c).collect();
        let shapes = [Marker::Square, Marker::Triangle, Marker::Dot, Marker::Cross];
        series.push(Series {
            marker: shapes[c % shapes.len()],
            point_labels: Some(objects.iter().map(|o| o.id.to_string()).collect()),
            ..Series::markers(
                format!("objects: {name}"),
                objects.iter().map(|o| (o.pose.x, o.pose.y)).collect(),
            )
            .coloured(Layer::Truth.colour())
        });
    }
    series.push(Series {
        marker: Marker::Cross,
        ..Series::markers(
            "starts",
            scenario
                .robots
                .iter()
                .filter_map(|r| r.truth.first().map(|p| (p.x, p.y)))
                .collect(),
        )
        .coloured(Layer::Unseen.colour())
    });
    vec![LinePlot::new(
        format!(
            "{}: true tracks, {} m communication range",
            scenario.label, scenario.communication_range
        ),
        "x (m)",
        "y (m)",
        series,
    )]
}
