//! JLP's belief for planning (Alg. 6.3): prediction on the latest-form
//! Gaussian with linearised updates.

use super::{sample_categorical, sample_normal, PlanningBelief, PredictionContext};
use crate::beliefs::jlp::JlpFactor;
use crate::graph::belief::GaussianBelief;
use crate::graph::factors::RelativePose;
use crate::graph::{FactorGraph, Key, Solver, SolverOptions, Value, Values};
use crate::math::camera::CameraConfig;
use crate::math::geometry::perturb;
use crate::math::geometry::{relative_pose, Pose2, Viewpoint};
use crate::math::simplex::inverse_logit;
use crate::math::simplex::lg::LogisticGaussian;
use crate::planning::reward::{ClassPosterior, Memoised};
use crate::{Error, Result};
use rand::Rng;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

/// What JLP prediction needs besides the belief.
pub struct JlpContext {
    pub shared: PredictionContext,
    /// ε of the JLP factor (6.49).
    pub epsilon: f64,
    /// Gauss–Newton iterations of a predicted update: 1 is the plain
    /// linearised update (l-λ within ~1.4 % of the converged re-solve in
    /// the tests), 2 relinearises once (within 6e-5).
    pub iterations: usize,
}

impl JlpContext {
    /// The model and l-λ prior of `inference`, with the log's noise and
    /// the world's camera.
    pub fn of(
        inference: &crate::beliefs::infer::JlpInference,
        noise: &crate::io::measurement_log::Noise,
        camera: CameraConfig,
        epsilon: f64,
        iterations: usize,
    ) -> Self {
        let (llambda0, llambda0_cov) = inference.llambda_prior();
        Self {
            shared: PredictionContext::new(
                inference.model().clone(),
                camera,
                noise,
                llambda0.clone(),
                llambda0_cov.clone(),
            ),
            epsilon,
            iterations,
        }
    }
}

impl std::ops::Deref for JlpContext {
    type Target = PredictionContext;
    fn deref(&self) -> &PredictionContext {
        &self.shared
    }
}

/// JLP's belief for planning (Alg. 6.3): the latest-form Gaussian over the
/// robot pose x_k, the object poses and each seen object's latest l-λ.
#[derive(Clone)]
pub struct JlpPrediction {
    pub belief: GaussianBelief,
    /// Each seen object's latest l-λ key.
    pub llambda: BTreeMap<u32, Key>,
    /// The index k of the current robot pose.
    pub step: u32,
    /// The object ids of the belief's object poses.
    pub objects: Vec<u32>,
    pub context: Arc<JlpContext>,
    /// The class posteriors `class_posteriors` built for this belief; a
    /// belief predicted from it starts from them.
    posteriors: Arc<Mutex<BTreeMap<u32, Memoised>>>,
    /// Those of the belief this one was predicted from: an object whose
    /// l-λ marginal the step left bit-identical (none of the step's
    /// measurements reaches it) shares its parent's, with what they
    /// computed.
    inherited: Arc<BTreeMap<u32, Memoised>>,
}

impl JlpPrediction {
    /// The current belief of a latest-form `inference` after `step` steps,
    /// over the map's `objects`.
    pub fn current(
        inference: &crate::beliefs::infer::JlpInference,
        step: u32,
        objects: Vec<u32>,
        context: Arc<JlpContext>,
    ) -> Result<Self> {
        let (belief, llambda) = inference
            .latest_belief()
            .ok_or_else(|| Error::invalid("planning", "JLP-BSP needs the latest form"))?;
        Ok(Self {
            belief: belief.clone(),
            llambda,
            step,
            objects,
            context,
            posteriors: Arc::default(),
            inherited: Arc::default(),
        })
    }

    /// One draw of the world from the belief: the robot pose, every object
    /// pose (jointly), and the class of each object from Cat(E(λ^o)) (6.74)
    /// — drawn as c ~ Cat(softmax(l-λ)) with l-λ sampled from its marginal,
    /// which has the same law.
    pub(in crate::planning) fn sample_world(
        &self,
        rng: &mut dyn Rng,
    ) -> Result<(Pose2, Vec<Pose2>, Vec<usize>)> {
        let robot = Key::Robot(self.step);
        let mut keys = vec![robot];
        keys.extend(self.objects.iter().map(|&o| Key::Object(o)));
        // Per independent block: never-seen objects cost linear time.
        let d = self.belief.sample_deviation(&keys, rng)?;
        let values = self.belief.values();
        let x = values.pose(robot)?.retract(&[d[0], d[1], d[2]]);
        let mut poses = Vec::with_capacity(self.objects.len());
        let mut classes = Vec::with_capacity(self.objects.len());
        for (i, &o) in self.objects.iter().enumerate() {
            let s = 3 + 3 * i;
            poses.push(
                values
                    .pose(Key::Object(o))?
                    .retract(&[d[s], d[s + 1], d[s + 2]]),
            );
            let (mean, cov) = match self.llambda.get(&o) {
                Some(&k) => (values.vector(k)?.clone(), self.belief.marginal(k)?),
                None => (
                    self.context.llambda0.clone(),
                    self.context.llambda0_cov.clone(),
                ),
            };
            let ll = mean + sample_normal(&cov, rng)?;
            let class = sample_categorical(&inverse_logit(ll.as_slice()), rng);
            classes.push(class);
        }
        Ok((x, poses, classes))
    }
}

impl PlanningBelief for JlpPrediction {
    fn predict(&self, motion: &Pose2, rng: &mut dyn Rng) -> Result<Self> {
        let ctx = &self.context;
        let (x, poses, classes) = self.sample_world(rng)?;
        let moved = x.compose(&perturb(motion, &ctx.motion_sigmas, rng));
        let (k0, k1) = (Key::Robot(self.step), Key::Robot(self.step + 1));
        let mut next = self.clone();
        next.inherited = Arc::new(
            self.posteriors
                .lock()
                .map(|p| p.clone())
                .unwrap_or_default(),
        );
        next.posteriors = Arc::default();
        let mut factors = FactorGraph::new();
        let mut new = Values::new();
        let mut old = vec![k0];
        let guess = self.belief.values().pose(k0)?.compose(motion);
        new.insert(k1, Value::Pose(guess));
        factors.add(RelativePose::new(k0, k1, *motion, ctx.motion_sigmas));
        for ((&o, pose), &class) in self.objects.iter().zip(&poses).zip(&classes) {
            if !ctx.camera.sees(&moved, pose) {
                continue;
            }
            let z = perturb(&moved.between(pose), &ctx.geometric_sigmas, rng);
            factors.add(RelativePose::new(
                k1,
                Key::Object(o),
                z,
                ctx.geometric_sigmas,
            ));
            // The predicted cloud statistics: h_c and Σ_c at the viewpoint.
            let vp = Viewpoint::from_relative_pose(&relative_pose(pose, &moved), 0.0);
            let lik = ctx.model.likelihood(class, &vp)?;
            let previous = match next.llambda.get(&o) {
                Some(&k) => k,
                None => {
                    let k = Key::Llambda {
                        object: o,
                        version: 0,
                    };
                    next.belief.add_independent(
                        k,
                        Value::Vector(ctx.llambda0.clone()),
                        &ctx.llambda0_cov,
                    )?;
                    k
                }
            };
            let Key::Llambda { version, .. } = previous else {
                return Err(Error::invalid("planning", "an l-λ key is expected"));
            };
            let current = Key::Llambda {
                object: o,
                version: version + 1,
            };
            let factor = JlpFactor::new(
                [current, previous, k1, Key::Object(o)],
                lik.mean,
                lik.cov,
                ctx.model.clone(),
                ctx.epsilon,
            )?;
            let vp_guess = Viewpoint::from_relative_pose(
                &relative_pose(&self.belief.values().pose(Key::Object(o))?, &guess),
                0.0,
            );
            let (increment, _) = factor.increment(&vp_guess)?;
            new.insert(
                current,
                Value::Vector(next.belief.values().vector(previous)? + increment),
            );
            factors.add(factor);
            old.push(previous);
            next.llambda.insert(o, current);
        }
        let mut solver = Solver::new(SolverOptions {
            max_iterations: ctx.iterations.max(1),
            ..SolverOptions::default()
        });
        next.belief.update(factors, new, &old, &mut solver)?;
        next.step += 1;
        Ok(next)
    }

    fn class_posteriors(&self) -> Result<Vec<Box<dyn ClassPosterior>>> {
        let values = self.belief.values();
        self.objects
            .iter()
            .map(|o| match self.llambda.get(o) {
                Some(&k) => {
                    let (mean, cov) = (values.vector(k)?, self.belief.marginal(k)?);
                    let posterior = match self.inherited.get(o) {
                        Some(p) if p.is(mean.as_slice(), &cov) => p.clone(),
                        _ => Memoised::new(LogisticGaussian::new(
                            mean.iter().copied().collect(),
                            cov,
                        )?),
                    };
                    if let Ok(mut built) = self.posteriors.lock() {
                        built.insert(*o, posterior.clone());
                    }
                    Ok(Box::new(posterior) as Box<dyn ClassPosterior>)
                }
                None => self.context.shared.prior_posterior(),
            })
            .collect()
    }
}
