//! A study's figures and its final table.

use crate::experiment::closed_loop::config::StudySource;
use crate::experiment::closed_loop::results::SummaryRow;
use crate::io::measurement_log::MeasurementLog;
use crate::io::posterior_log::PosePosterior;
use crate::io::posterior_log::PosteriorStep;
use crate::math::geometry::Pose2;
use crate::viz::plot::{LinePlot, Marker, Series, XAxis};
use crate::viz::style::{Layer, Palette};
use crate::Result;
use std::collections::{BTreeMap, BTreeSet};

/// Who observed what in the first run: per method, the objects it saw.
pub(super) type Observed = BTreeMap<String, BTreeSet<u32>>;

/// The planning methods' true paths (first run, in their colours), each
/// with its final object estimates and their 3σ ellipses, over the true
/// objects (grey squares labelled by id; crosses: seen by no method) and
/// their fronts (grey strokes).
pub(super) fn trajectories_plot(
    source: &dyn StudySource,
    seed: u64,
    paths: Vec<Series>,
    finals: &[(String, PosteriorStep)],
    observed: &Observed,
    palette: &Palette,
) -> Result<LinePlot> {
    let world = source.world(seed)?;
    let objects: Vec<(u32, Pose2)> = world
        .header()
        .ground_truth
        .iter()
        .flat_map(|g| g.objects.iter().map(|o| (o.id, Pose2::from(o.pose))))
        .collect();
    let mut series = Vec::new();
    let floor_plan = source.floor_plan();
    if !floor_plan.is_empty() {
        series.push(Series {
            marker: Marker::Point,
            ..Series::markers("capture points", floor_plan).coloured(Layer::CapturePoints.colour())
        });
    }
    // Along each object's front, the direction ψ = 0 (where the simulation
    // models classify best): 2 m on maps of 10 m and more, less in a room.
    let points: Vec<(f64, f64)> = objects.iter().map(|(_, p)| (p.x, p.y)).collect();
    let front = 2.0 * crate::viz::shapes::map_scale(&points);
    for (i, (_, p)) in objects.iter().enumerate() {
        let label = if i == 0 {
            format!("front ψ = 0 ({front:.1} m)")
        } else {
            String::new()
        };
        series.push(Series {
            marker: Marker::None,
            stroke: 2,
            ..Series::line(
                label,
                vec![
                    (p.x, p.y),
                    (p.x + front * p.yaw.cos(), p.y + front * p.yaw.sin()),
                ],
            )
            .coloured(Layer::Front.colour())
        });
    }
    for trajectory in paths {
        let method = trajectory.label.clone();
        let colour = palette.listed(&method).unwrap_or(Layer::Truth.colour());
        series.push(trajectory.coloured(colour));
        // The method's final object estimates with 3σ ellipses.
        let Some((_, last)) = finals.iter().find(|(m, _)| *m == method) else {
            continue;
        };
        let estimates: Vec<&PosePosterior> = last
            .objects
            .iter()
            .filter_map(|o| o.pose.as_ref())
            .collect();
        series.push(Series {
            marker: Marker::Triangle,
            ..Series::markers(
                "",
                estimates.iter().map(|p| (p.mean[0], p.mean[1])).collect(),
            )
            .coloured(colour)
        });
        for pose in estimates {
            if let Some(e) = crate::viz::shapes::covariance_ellipse(pose, 3.0, 48) {
                series.push(
                    Series::outline(
                        e.iter()
                            .map(|p| (f64::from(p[0]), f64::from(p[1])))
                            .collect(),
                    )
                    .coloured(colour),
                );
            }
        }
    }
    let seen_by_any = |id: u32| observed.values().any(|s| s.contains(&id));
    for (seen, label, marker, layer) in [
        (
            true,
            "objects (id), true pose",
            Marker::Square,
            Layer::Truth,
        ),
        (false, "objects no method saw", Marker::Cross, Layer::Unseen),
    ] {
        let chosen: Vec<&(u32, Pose2)> = objects
            .iter()
            .filter(|(id, _)| seen_by_any(*id) == seen || observed.is_empty() && seen)
            .collect();
        if chosen.is_empty() {
            continue;
        }
        series.push(Series {
            marker,
            point_labels: Some(chosen.iter().map(|(id, _)| id.to_string()).collect()),
            ..Series::markers(label, chosen.iter().map(|(_, p)| (p.x, p.y)).collect())
                .coloured(layer.colour())
        });
    }
    Ok(LinePlot::new(
        format!(
            "{}: true trajectories and final object estimates (▲, 3σ), run seed {seed}",
            source.name()
        ),
        "x (m)",
        "y (m)",
        series,
    ))
}

/// Mean MSDE, mean ΣH(λ) and median step time per step, one curve per
/// method in its colour.
pub(super) fn summary_plots(
    study: &str,
    summary: &[SummaryRow],
    runs: usize,
    palette: &Palette,
) -> [LinePlot; 3] {
    let mut msde: Vec<Series> = Vec::new();
    let mut entropy: Vec<Series> = Vec::new();
    let mut time: Vec<Series> = Vec::new();
    for s in summary {
        if msde.last().is_none_or(|l| l.label != s.method) {
            let colour = palette.listed(&s.method).unwrap_or(Layer::Truth.colour());
            for list in [&mut msde, &mut entropy, &mut time] {
                list.push(Series::line(s.method.clone(), Vec::new()).coloured(colour));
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
        LinePlot {
            y_range: Some((0.0, ceiling)),
            ..LinePlot::new(
                format!("{study}: MSDE, mean over objects seen and {runs} run(s)"),
                "step",
                "MSDE",
                msde,
            )
        },
        LinePlot::new(
            format!("{study}: ΣH(λ), mean over runs (WEU: Shannon entropy of E(λ))"),
            "step",
            "ΣH(λ)",
            entropy,
        ),
        LinePlot::new(
            format!("{study}: time per step (median over runs)"),
            "step",
            "ms",
            time,
        ),
    ]
    .map(|p| p.with_x_axis(XAxis::Steps))
}

/// The objects a log observed at least once.
pub(super) fn observed_objects(log: &MeasurementLog) -> BTreeSet<u32> {
    log.steps
        .iter()
        .flat_map(|s| s.observations.iter().map(|o| o.object))
        .collect()
}

/// E(λ) of the true class ± σ per object at the last step, one series per
/// method in its colour, dodged about each object; an X at 0 marks an
/// object the method never observed. Objects are categories named by id
/// and true class.
pub(super) fn final_probabilities(
    study: &str,
    finals: &[(String, PosteriorStep)],
    truth: &BTreeMap<u32, usize>,
    classes: &[String],
    observed: &Observed,
    palette: &Palette,
) -> LinePlot {
    let n = finals.len().max(1) as f64;
    let mut series = Vec::new();
    for (i, (name, last)) in finals.iter().enumerate() {
        let colour = palette.listed(name).unwrap_or(Layer::Truth.colour());
        let offset = (i as f64 - (n - 1.0) / 2.0) * 0.6 / n;
        let seen = observed.get(name);
        let mut points = Vec::new();
        let mut errors = Vec::new();
        let mut unseen = Vec::new();
        for (x, (&id, &c)) in truth.iter().enumerate() {
            let x = x as f64 + offset;
            let estimate = last.objects.iter().find(|o| o.id == id);
            match estimate {
                Some(o) if seen.is_none_or(|s| s.contains(&id)) => {
                    points.push((x, o.expected_lambda[c]));
                    errors.push(o.lambda_sigmas().get(c).copied().unwrap_or(f64::NAN));
                }
                _ => unseen.push((x, 0.0)),
            }
        }
        series.push(Series {
            errors: Some(errors),
            ..Series::markers(name.clone(), points).coloured(colour)
        });
        if !unseen.is_empty() {
            series.push(Series {
                marker: Marker::Cross,
                ..Series::markers("", unseen).coloured(colour)
            });
        }
    }
    let names = truth
        .iter()
        .map(|(id, &c)| match classes.get(c) {
            Some(class) => format!("{id} {class}"),
            None => format!("{id} class {c}"),
        })
        .collect();
    LinePlot {
        y_range: Some((0.0, 1.05)),
        ..LinePlot::new(
            format!(
                "{study}: E(λ) of the true class ± σ at the last step (first run; X: never seen)"
            ),
            "object (id, true class)",
            "E(λ_true)",
            series,
        )
    }
    .with_x_axis(XAxis::Categories(names))
}
