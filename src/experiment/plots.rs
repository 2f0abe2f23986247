//! A study's PNG figures and its final table.

use crate::experiment::config::StudySource;
use crate::experiment::results::{median, StudyReport, SummaryRow};
use crate::io::measurement_log::MeasurementLog;
use crate::io::posterior_log::PosePosterior;
use crate::io::posterior_log::PosteriorStep;
use crate::math::geometry::Pose2;
use crate::viz::plot::{LinePlot, Series};
use crate::Result;
use std::collections::BTreeMap;

/// The planning methods' true paths (first run), each with its final object
/// estimates and their 3σ ellipses, over the objects and their fronts.
pub(super) fn trajectories_plot(
    source: &dyn StudySource,
    seed: u64,
    paths: Vec<Series>,
    finals: &[(String, PosteriorStep)],
) -> Result<LinePlot> {
    let world = source.world(seed)?;
    let poses: Vec<Pose2> = world
        .header()
        .ground_truth
        .iter()
        .flat_map(|g| g.objects.iter().map(|o| Pose2::from(o.pose)))
        .collect();
    let mut series = Vec::new();
    let floor_plan = source.floor_plan();
    if !floor_plan.is_empty() {
        series.push(Series::markers("capture points", floor_plan));
    }
    for trajectory in paths {
        let method = trajectory.label.clone();
        series.push(trajectory);
        // The method's final object estimates with 3σ ellipses, unlabelled
        // so that they take the colour of its trajectory.
        let Some((_, last)) = finals.iter().find(|(m, _)| *m == method) else {
            continue;
        };
        let estimates: Vec<&PosePosterior> = last
            .objects
            .iter()
            .filter_map(|o| o.pose.as_ref())
            .collect();
        series.push(Series::markers(
            "",
            estimates.iter().map(|p| (p.mean[0], p.mean[1])).collect(),
        ));
        for pose in estimates {
            if let Some(e) = crate::viz::shapes::covariance_ellipse(pose, 3.0, 48) {
                series.push(Series::outline(
                    e.iter()
                        .map(|p| (f64::from(p[0]), f64::from(p[1])))
                        .collect(),
                ));
            }
        }
    }
    series.push(Series::markers(
        "objects",
        poses.iter().map(|p| (p.x, p.y)).collect(),
    ));
    // Along each object's front, the direction ψ = 0 (where the simulation
    // models classify best): 2 m on maps of 10 m and more, less in a room.
    let points: Vec<(f64, f64)> = poses.iter().map(|p| (p.x, p.y)).collect();
    let front = 2.0 * crate::viz::shapes::map_scale(&points);
    series.push(Series::markers(
        format!("ψ = 0 (front, {front:.1} m)"),
        poses
            .iter()
            .map(|p| (p.x + front * p.yaw.cos(), p.y + front * p.yaw.sin()))
            .collect(),
    ));
    Ok(LinePlot {
        title: format!(
            "{}: true trajectories and final object estimates (3σ), run seed {seed}",
            source.name()
        ),
        x_label: "x (m)".into(),
        y_label: "y (m)".into(),
        series,
        y_range: None,
    })
}

/// Mean MSDE per step and median step time, one curve per method.
pub(super) fn summary_plots(
    study: &str,
    summary: &[SummaryRow],
    runs: usize,
) -> [crate::viz::plot::LinePlot; 3] {
    let mut msde: Vec<crate::viz::plot::Series> = Vec::new();
    let mut entropy: Vec<crate::viz::plot::Series> = Vec::new();
    let mut time: Vec<crate::viz::plot::Series> = Vec::new();
    for s in summary {
        if msde.last().is_none_or(|l| l.label != s.method) {
            for list in [&mut msde, &mut entropy, &mut time] {
                list.push(crate::viz::plot::Series::line(s.method.clone(), Vec::new()));
            }
        }
        if let Some(l) = entropy.last_mut() {
            l.points.push((s.step as f64, s.entropy_sum_mean));
        }
        if s.msde_mean.is_finite() {
            if let Some(l) = msde.last_mut() {
                l.points.push((s.step as f64, s.msde_mean));
            }
        }
        if let Some(l) = time.last_mut() {
            l.points.push((s.step as f64, s.step_seconds_median * 1e3));
        }
    }
    let ceiling = msde
        .iter()
        .flat_map(|s| s.points.iter())
        .fold(0.3f64, |a, p| a.max(p.1 * 1.05));
    [
        crate::viz::plot::LinePlot {
            title: format!("{study}: MSDE, mean over objects seen and {runs} run(s)"),
            x_label: "step".into(),
            y_label: "MSDE".into(),
            series: msde,
            y_range: Some((0.0, ceiling)),
        },
        crate::viz::plot::LinePlot {
            title: format!("{study}: ΣH(λ), mean over runs (WEU: Shannon entropy of E(λ))"),
            x_label: "step".into(),
            y_label: "ΣH(λ)".into(),
            series: entropy,
            y_range: None,
        },
        crate::viz::plot::LinePlot {
            title: format!("{study}: time per step (median over runs)"),
            x_label: "step".into(),
            y_label: "ms".into(),
            series: time,
            y_range: None,
        },
    ]
}

/// The objects a log observed at least once.
pub(super) fn observed_objects(log: &MeasurementLog) -> std::collections::BTreeSet<u32> {
    log.steps
        .iter()
        .flat_map(|s| s.observations.iter().map(|o| o.object))
        .collect()
}

/// E(λ) of the true class ± σ per object at the last step, one series per
/// method; an X at 0 marks an object the method never observed.
pub(super) fn final_probabilities(
    study: &str,
    finals: &[(String, PosteriorStep)],
    truth: &BTreeMap<u32, usize>,
    observed: &BTreeMap<String, std::collections::BTreeSet<u32>>,
) -> crate::viz::plot::LinePlot {
    let n = finals.len().max(1) as f64;
    let mut series = Vec::new();
    for (i, (name, last)) in finals.iter().enumerate() {
        let offset = (i as f64 - (n - 1.0) / 2.0) * 0.6 / n;
        let seen = observed.get(name);
        let mut points = Vec::new();
        let mut errors = Vec::new();
        let mut unseen = Vec::new();
        for (&id, &c) in truth {
            let estimate = last.objects.iter().find(|o| o.id == id);
            match estimate {
                Some(o) if seen.is_none_or(|s| s.contains(&id)) => {
                    points.push((id as f64 + offset, o.expected_lambda[c]));
                    errors.push(o.lambda_sigmas().get(c).copied().unwrap_or(f64::NAN));
                }
                _ => unseen.push((id as f64 + offset, 0.0)),
            }
        }
        series.push(crate::viz::plot::Series {
            errors: Some(errors),
            ..crate::viz::plot::Series::markers(name.clone(), points)
        });
        if !unseen.is_empty() {
            // Unlabelled: drawn in the method's colour (see plot::Series::outline).
            series.push(crate::viz::plot::Series {
                marker: crate::viz::plot::Marker::Cross,
                ..crate::viz::plot::Series::markers("", unseen)
            });
        }
    }
    crate::viz::plot::LinePlot {
        title: format!(
            "{study}: E(λ) of the true class ± σ at the last step (first run; X: never seen)"
        ),
        x_label: "object".into(),
        y_label: "E(λ_true)".into(),
        series,
        y_range: Some((0.0, 1.05)),
    }
}

/// The final step of every method: MSDE mean ± σ over runs, ΣH(λ), and the
/// median step time over all steps.
pub fn final_table(report: &StudyReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<14} {:>6} {:>20} {:>14} {:>14}",
        "method", "runs", "final MSDE (±σ)", "final ΣH(λ)", "step (ms)"
    );
    let mut methods: Vec<&str> = Vec::new();
    for r in &report.summary {
        if !methods.contains(&r.method.as_str()) {
            methods.push(&r.method);
        }
    }
    for m in methods {
        let rows: Vec<&SummaryRow> = report.summary.iter().filter(|r| r.method == m).collect();
        let Some(last) = rows.last() else { continue };
        let time = median(
            &mut rows
                .iter()
                .map(|r| r.step_seconds_median)
                .collect::<Vec<_>>(),
        );
        let _ = writeln!(
            s,
            "{:<14} {:>6} {:>11.4} ± {:<6.4} {:>14.3} {:>14.3}",
            m,
            last.runs,
            last.msde_mean,
            last.msde_std,
            last.entropy_sum_mean,
            time * 1e3
        );
    }
    s
}
