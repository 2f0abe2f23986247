//! The hybrid beliefs of WEU and MH for planning (Alg. 6.1): predicted
//! vectors or clouds per belief.

use super::{sample_categorical, sample_normal, PlanningBelief, PredictionContext};
use crate::graph::Key;
use crate::math::geometry::perturb;
use crate::math::geometry::{relative_pose, Pose2, Viewpoint};
use crate::math::simplex::lg::Accuracy;
use crate::planning::reward::{Categorical, ClassPosterior, WithError};
use crate::Result;
use rand::{Rng, RngExt};
use std::sync::Arc;

/// What hybrid-belief prediction needs besides the beliefs.
/// Its l-λ prior scores objects not seen yet: MH's particles of an unseen
/// object all sit at the class prior, whose fit would have no spread at all.
pub struct HybridContext {
    pub shared: PredictionContext,
    /// |W|: WEU is fed the logit mean of a cloud of |W| draws, whose law
    /// under the model is N(h_c, Σ_c/|W|); MH's beliefs each get one draw.
    pub cloud_size: usize,
}

impl std::ops::Deref for HybridContext {
    type Target = PredictionContext;
    fn deref(&self) -> &PredictionContext {
        &self.shared
    }
}

/// WEU's (one belief) or MH's (|W| beliefs) belief for planning (Alg. 6.1):
/// a sampled belief w, component C, poses and classes give each visible
/// object a predicted vector per belief — for MH a predicted cloud of |W|
/// draws lγ ~ N(h_c(x_rel), Σ_c(x_rel)), belief w fed member w; for WEU
/// the law of the cloud's logit mean it is fed, N(h_c, Σ_c/|W|).
#[derive(Clone)]
pub struct HybridPrediction {
    pub beliefs: Vec<crate::beliefs::hybrid::HybridBelief>,
    pub objects: Vec<u32>,
    pub context: Arc<HybridContext>,
}

/// MH's class posterior: the particles λ_w; H(λ) from a logistic-Gaussian
/// fit of them.
pub struct Particles(pub Vec<Vec<f64>>);

impl ClassPosterior for Particles {
    fn expected_lambda(&self, _: Accuracy) -> WithError<Vec<f64>> {
        let m = self.0.first().map_or(0, Vec::len);
        let n = self.0.len().max(1) as f64;
        WithError::exact(
            (0..m)
                .map(|c| self.0.iter().map(|p| p[c]).sum::<f64>() / n)
                .collect(),
        )
    }
    /// H of the fit, to `accuracy`; NaN (with an infinite error) where the
    /// fit fails.
    fn entropy(&self, accuracy: Accuracy) -> WithError<f64> {
        crate::math::simplex::cloud::particle_lg_fit(&self.0)
            .map(|lg| ClassPosterior::entropy(&lg, accuracy))
            .unwrap_or(WithError {
                value: f64::NAN,
                error: f64::INFINITY,
                evaluations: 0,
            })
    }
}

impl PlanningBelief for HybridPrediction {
    fn predict(&self, motion: &Pose2, rng: &mut dyn Rng) -> Result<Self> {
        use crate::beliefs::hybrid::SemanticObservation;
        let ctx = &self.context;
        let w = rng.random_range(0..self.beliefs.len());
        let hybrid = &self.beliefs[w];
        let (classes, belief) = hybrid.sample_component(rng);
        let robot = Key::Robot(hybrid.step_index());
        let mut keys = vec![robot];
        keys.extend(self.objects.iter().map(|&o| Key::Object(o)));
        let (means, joint) = hybrid.joint_with_unseen(belief, &keys)?;
        let d = sample_normal(&joint, rng)?;
        let x = means[0].retract(&[d[0], d[1], d[2]]);
        let moved = x.compose(&perturb(motion, &ctx.motion_sigmas, rng));
        let prior = hybrid.class_prior();
        let mut fed: Vec<Vec<SemanticObservation>> = vec![Vec::new(); self.beliefs.len()];
        for (i, &o) in self.objects.iter().enumerate() {
            let s = 3 + 3 * i;
            let pose = means[1 + i].retract(&[d[s], d[s + 1], d[s + 2]]);
            if !ctx.camera.sees(&moved, &pose) {
                continue;
            }
            let class = match classes.get(&o) {
                Some(&c) => c,
                None => sample_categorical(&prior, rng),
            };
            let z = perturb(&moved.between(&pose), &ctx.geometric_sigmas, rng);
            let vp = Viewpoint::from_relative_pose(&relative_pose(&pose, &moved), 0.0);
            let lik = ctx.model.likelihood(class, &vp)?;
            let spread = if fed.len() == 1 {
                lik.cov / ctx.cloud_size.max(1) as f64
            } else {
                lik.cov
            };
            for observations in fed.iter_mut() {
                observations.push(SemanticObservation {
                    object: o,
                    relative_pose: z,
                    logit_gamma: &lik.mean + sample_normal(&spread, rng)?,
                });
            }
        }
        let mut next = self.clone();
        for (belief, observations) in next.beliefs.iter_mut().zip(&fed) {
            belief.step(
                *motion,
                ctx.motion_sigmas,
                ctx.geometric_sigmas,
                observations,
            )?;
        }
        Ok(next)
    }

    fn class_posteriors(&self) -> Result<Vec<Box<dyn ClassPosterior>>> {
        self.objects
            .iter()
            .map(|&o| {
                let particles: Vec<Vec<f64>> = self
                    .beliefs
                    .iter()
                    .filter_map(|b| b.class_marginal(o))
                    .collect();
                Ok(match particles.len() {
                    0 if self.beliefs.len() == 1 => {
                        Box::new(Categorical(self.beliefs[0].class_prior()))
                            as Box<dyn ClassPosterior>
                    }
                    0 => self.context.shared.prior_posterior()?,
                    1 => Box::new(Categorical(particles[0].clone())),
                    _ => Box::new(Particles(particles)),
                })
            })
            .collect()
    }
}
