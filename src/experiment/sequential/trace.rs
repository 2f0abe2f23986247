//! One method run over one object's images, step by step.

use crate::beliefs::sequential::{CloudSummary, SequentialBelief, SequentialMethod};
use crate::models::DirichletClassifierModel;
use crate::worlds::sequences::ObjectSequence;
use crate::Result;
use rand::SeedableRng;
use std::time::Instant;

/// Points of a cloud kept per step for plots, `clouds.csv` and the
/// recording (evenly strided from larger clouds).
pub const SHOWN_POINTS: usize = 200;

/// One step of one method on one object.
#[derive(Debug, Clone)]
pub(super) struct TraceStep {
    pub summary: CloudSummary,
    pub points: usize,
    pub dirichlet: Option<(f64, bool)>,
    pub seconds: f64,
    /// Up to [`SHOWN_POINTS`] of the cloud (when asked for).
    pub shown: Vec<Vec<f64>>,
}

/// Runs `method` over the first `images` (all when `None`) of `object`.
pub(super) fn trace(
    method: SequentialMethod,
    images: Option<usize>,
    model: &DirichletClassifierModel,
    object: &ObjectSequence,
    seed: u64,
    keep_points: bool,
) -> Result<Vec<TraceStep>> {
    let m = model.num_classes();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut belief = SequentialBelief::new(method, model, &vec![1.0 / m as f64; m])?;
    let n = images.unwrap_or(usize::MAX).min(object.images.len());
    let mut steps = Vec::with_capacity(n);
    for (t, image) in object.images[..n].iter().enumerate() {
        let start = Instant::now();
        belief.update(image, &mut rng).map_err(|e| {
            e.context(format!(
                "object {}, image {} ({})",
                object.id,
                t + 1,
                object.image_names[t]
            ))
        })?;
        let seconds = start.elapsed().as_secs_f64();
        let cloud = belief.cloud();
        let dirichlet = match cloud.dirichlet_fit() {
            Some(fit) => {
                let fit = fit?;
                Some((fit.dirichlet.entropy(), fit.converged))
            }
            None => None,
        };
        let shown = if keep_points {
            let stride = cloud.len().div_ceil(SHOWN_POINTS).max(1);
            (0..cloud.len())
                .step_by(stride)
                .map(|k| cloud.ln_point(k).iter().map(|l| l.exp()).collect())
                .collect()
        } else {
            Vec::new()
        };
        steps.push(TraceStep {
            summary: cloud.summary(),
            points: cloud.len(),
            dirichlet,
            seconds,
            shown,
        });
    }
    Ok(steps)
}
