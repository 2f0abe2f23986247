//! Shapes shared by the PNG plots and the recordings: covariance ellipses,
//! low-uncertainty viewpoint cones, points on the simplex, the map scale.

use crate::io::posterior_log::PosePosterior;
use crate::math::geometry::{Pose2, Viewpoint};
use crate::models::ClassifierUncertaintyModel;
use crate::Result;

/// The 2-σ ellipse of a pose's (x, y) marginal as a closed polyline, or
/// `None` when that block is not positive definite.
pub fn covariance_ellipse(
    pose: &PosePosterior,
    sigmas: f64,
    points: usize,
) -> Option<Vec<[f32; 2]>> {
    let (sxx, sxy, syy) = (
        *pose.cov.first()?.first()?,
        *pose.cov.first()?.get(1)?,
        *pose.cov.get(1)?.get(1)?,
    );
    // Any square root L of the block maps the unit circle onto the ellipse;
    // the Cholesky factor is the cheapest.
    if !(sxx > 0.0) {
        return None;
    }
    let a = sxx.sqrt();
    let b = sxy / a;
    let c2 = syy - b * b;
    if !(c2 > 0.0) {
        return None;
    }
    let c = c2.sqrt();
    let [x, y, _] = pose.mean;
    Some(
        (0..=points)
            .map(|i| {
                let t = std::f64::consts::TAU * i as f64 / points as f64;
                let (u, v) = (sigmas * t.cos(), sigmas * t.sin());
                [(x + a * u) as f32, (y + b * u + c * v) as f32]
            })
            .collect(),
    )
}
/// The lowest fraction of the range of Tr Σ_c(ψ) drawn as an object's
/// low-uncertainty cone.
pub const CONE_FRACTION: f64 = 0.1;
/// The viewpoints ψ (on a grid of `n`) where the trace of the model's logit
/// covariance for `class` is in the lowest [`CONE_FRACTION`] of its range:
/// the directions to look from. Empty for a model whose uncertainty does
/// not depend on ψ.
pub fn low_uncertainty_psi(
    model: &dyn ClassifierUncertaintyModel,
    class: usize,
    n: usize,
) -> Result<Vec<f64>> {
    let grid: Vec<f64> = (0..n)
        .map(|i| -std::f64::consts::PI + std::f64::consts::TAU * (i as f64 + 0.5) / n as f64)
        .collect();
    let traces: Vec<f64> = grid
        .iter()
        .map(|&psi| {
            model
                .likelihood(class, &Viewpoint { psi, theta: 0.0 })
                .map(|l| l.cov.trace())
        })
        .collect::<Result<_>>()?;
    let lo = traces.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = traces.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !(hi - lo > 1e-9 * hi.abs().max(1.0)) {
        return Ok(Vec::new());
    }
    let cut = lo + CONE_FRACTION * (hi - lo);
    Ok(grid
        .into_iter()
        .zip(traces)
        .filter(|(_, t)| *t <= cut)
        .map(|(psi, _)| psi)
        .collect())
}
/// λ on the simplex as 2-D points: m = 2 on the segment [0, 1] (λ₂ along
/// x), m = 3 in the triangle with vertices (0,0), (1,0), (½, √3/2); `None`
/// for m > 3.
pub fn simplex_point(lambda: &[f64]) -> Option<[f32; 2]> {
    match lambda.len() {
        2 => Some([lambda[1] as f32, 0.0]),
        3 => Some([
            (lambda[1] + 0.5 * lambda[2]) as f32,
            (0.5 * 3f64.sqrt() * lambda[2]) as f32,
        ]),
        _ => None,
    }
}
/// Closed polygons (object, arc, object) over the runs of consecutive grid
/// angles in `psi` (a grid of `n` over (−π, π]), `radius` metres long.
pub(crate) fn cone_strips(
    object: &Pose2,
    psi: &[f64],
    n: usize,
    radius: f64,
) -> Vec<Vec<[f32; 2]>> {
    let step = std::f64::consts::TAU / n as f64;
    let mut runs: Vec<Vec<f64>> = Vec::new();
    for &p in psi {
        match runs.last_mut() {
            Some(run) if run.last().is_some_and(|&q| (p - q - step).abs() < 1e-9) => run.push(p),
            _ => runs.push(vec![p]),
        }
    }
    // A run through ±π is one cone.
    if runs.len() > 1 {
        let wraps = runs[0].first().copied().unwrap_or(0.0) - step < -std::f64::consts::PI + 1e-9
            && runs
                .last()
                .and_then(|r| r.last())
                .is_some_and(|&q| q + step > std::f64::consts::PI - 1e-9);
        if wraps {
            let first = runs.remove(0);
            if let Some(last) = runs.last_mut() {
                last.extend(first.into_iter().map(|p| p + std::f64::consts::TAU));
            }
        }
    }
    let centre = point(object);
    runs.into_iter()
        .map(|run| {
            let (a, b) = (run[0] - step / 2.0, run[run.len() - 1] + step / 2.0);
            let mut strip = vec![centre];
            let arcs = ((b - a) / (step / 2.0)).ceil().max(1.0) as usize;
            strip.extend((0..=arcs).map(|i| {
                let angle = object.yaw + a + (b - a) * i as f64 / arcs as f64;
                [
                    (object.x + radius * angle.cos()) as f32,
                    (object.y + radius * angle.sin()) as f32,
                ]
            }));
            strip.push(centre);
            strip
        })
        .collect()
}

/// The size of map decorations (object arrows, fronts, viewpoint cones)
/// relative to the simulations' maps: 1 when the points span 10 m or more,
/// down to 0.2 in a small room (AVD).
pub fn map_scale(points: &[(f64, f64)]) -> f64 {
    let span = |f: fn(&(f64, f64)) -> f64| {
        let (lo, hi) = points
            .iter()
            .map(f)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
        (hi - lo).max(0.0)
    };
    (span(|p| p.0).max(span(|p| p.1)) / 10.0).clamp(0.2, 1.0)
}

pub(crate) fn point(p: &Pose2) -> [f32; 2] {
    [p.x as f32, p.y as f32]
}

pub(crate) fn heading(p: &Pose2, length: f64) -> [f32; 2] {
    [(length * p.yaw.cos()) as f32, (length * p.yaw.sin()) as f32]
}

#[cfg(test)]
mod tests {
    #[test]
    fn map_scale_follows_the_span() {
        assert_eq!(super::map_scale(&[(0.0, 0.0), (20.0, 3.0)]), 1.0);
        assert!((super::map_scale(&[(0.0, 0.0), (1.0, 3.0)]) - 0.3).abs() < 1e-12);
        assert_eq!(super::map_scale(&[(5.0, 5.0)]), 0.2);
        assert_eq!(super::map_scale(&[]), 0.2);
    }
}
