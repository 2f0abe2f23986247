//! The figures of a multi-robot study: the metrics of Figs. 4.2–4.3 over
//! the steps (mean over runs and robots), per robot, and the true tracks
//! with the objects (Fig. 4.2a).

use super::results::{Metric, StepRow};
use crate::viz::plot::{LinePlot, Marker, Series};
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
                .map(|m| Series::line(*m, mean_curve(rows, m, &|_| true, *f)))
                .collect();
            LinePlot::new(
                format!("{study}: {label}, mean over runs and robots"),
                "step k",
                label,
                series,
            )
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
    robots
        .iter()
        .map(|robot| {
            let series = methods
                .iter()
                .map(|m| Series::line(*m, mean_curve(rows, m, &|r| r.robot == *robot, f)))
                .collect();
            LinePlot::new(
                format!("robot r{robot}: {label}, mean over runs"),
                "step k",
                label,
                series,
            )
        })
        .collect()
}

/// Fig. 4.2a: the true tracks (start marked) and the objects by class.
pub fn tracks_plot(scenario: &MultiRobotScenario) -> Vec<LinePlot> {
    let mut series = Vec::new();
    for r in &scenario.robots {
        series.push(Series::line(
            format!("r{}", r.id),
            r.truth.iter().map(|p| (p.x, p.y)).collect(),
        ));
    }
    for (c, name) in scenario.classes.iter().enumerate() {
        let points: Vec<(f64, f64)> = scenario
            .objects
            .iter()
            .filter(|o| o.class == c)
            .map(|o| (o.pose.x, o.pose.y))
            .collect();
        series.push(Series {
            marker: if c == 0 { Marker::Dot } else { Marker::Cross },
            ..Series::markers(format!("objects: {name}"), points)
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
