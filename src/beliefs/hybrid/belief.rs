//! Hybrid beliefs (thesis Sec. 3.A–B): a weighted set of components, each a
//! class realization C of the objects observed so far with a Gaussian
//! belief over the poses conditioned on C. WEU runs one hybrid belief, MH
//! one per weight realization w (see `beliefs::infer`).
//!
//! Each component holds its own [`GaussianBelief`] (the latest form: the
//! current robot pose and the object poses); components share the topology
//! and differ only in their semantic factors (6.15),
//! P(lγ | c, x, x^o) = N(lγ; h_c(x_rel), Σ_c(x_rel)).
//!
//! Weights update by (6.23)/(6.32): w_C ← w_C · ∫ P(lγ | C(o), x, x^o)
//! b(x, x^o | C) dx dx^o, the likelihood integrated over the propagated
//! marginal of the poses (after this step's motion and geometric
//! measurements). The likelihood depends on the poses only through the
//! scalar ψ(x_rel), so the 6-D integral is E[f(ψ)] under the law of ψ;
//! linearising ψ (ψ ~ N(ψ̂, J P Jᵀ)) leaves a 1-D integral, computed by
//! Gauss–Hermite quadrature ([`HybridOptions::psi_nodes`] nodes) instead of
//! the thesis' sampling (checked against dense sampling in the tests). The
//! geometric measurements weigh the components too, by the Laplace
//! evidence of their update ([`crate::graph::belief::Update`]), since the
//! components' pose beliefs differ. Approximations besides linearising ψ:
//! objects seen at the same step are integrated each over its own marginal
//! (the correlation of their ψ's through the robot position is dropped),
//! and, as everywhere in the least-squares engine, the ½ ln|Σ_c(ψ)| term of
//! the semantic factor is left out of the pose estimate.
//!
//! Pruning: after every weight update, components whose weight is below
//! `prune_ratio` times the largest are dropped, and at most
//! `max_components` of the heaviest are kept; the best component always
//! survives, so the belief is never empty. Classes of objects not yet
//! observed are not expanded: a component is split over the m classes of an
//! object only when that object is first seen.

use crate::beliefs::pruning::{normalise_and_prune, Weighted};
use crate::beliefs::semantic::{ln_semantic_evidence, psi_marginal, SemanticFactor};
use crate::graph::belief::GaussianBelief;
use crate::graph::factors::RelativePose;
use crate::graph::{FactorGraph, Key, Solver, Value, Values};
use crate::math::geometry::Pose2;
use crate::models::{ClassifierUncertaintyModel, LogitSpace, SemanticModel};
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;
use std::sync::Arc;

/// Options of a hybrid belief (the `hybrid` table of a study; every field
/// defaults).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HybridOptions {
    /// Components lighter than this fraction of the heaviest are dropped.
    pub prune_ratio: f64,
    /// At most this many components are kept (the heaviest).
    pub max_components: usize,
    /// Gauss–Hermite nodes of the weight integral over ψ.
    pub psi_nodes: usize,
}

impl Default for HybridOptions {
    fn default() -> Self {
        Self {
            prune_ratio: 1e-3,
            max_components: 256,
            psi_nodes: 16,
        }
    }
}

impl HybridOptions {
    /// Checks the options; `field` names them in errors (`study.hybrid`).
    pub fn validate(&self, field: &str) -> Result<()> {
        let bad = |name: &str, what: String| Err(Error::invalid(format!("{field}.{name}"), what));
        if !(0.0..=1.0).contains(&self.prune_ratio) {
            return bad("prune_ratio", "expected a number in [0, 1]".into());
        }
        crate::error::check_count(
            format!("{field}.max_components"),
            self.max_components,
            crate::beliefs::pruning::MAX_COMPONENTS,
        )?;
        if !(1..=crate::math::simplex::quadrature::MAX_ORDER).contains(&self.psi_nodes) {
            return bad(
                "psi_nodes",
                format!(
                    "expected 1 to {}",
                    crate::math::simplex::quadrature::MAX_ORDER
                ),
            );
        }
        Ok(())
    }
}

/// One observation as a hybrid belief consumes it.
#[derive(Debug, Clone)]
pub struct SemanticObservation {
    pub object: u32,
    /// z^g, the object pose in the robot frame.
    pub relative_pose: Pose2,
    /// The single logit vector lγ this belief is fed.
    pub logit_gamma: DVector<f64>,
}

#[derive(Clone)]
struct Component {
    ln_weight: f64,
    classes: BTreeMap<u32, usize>,
    belief: GaussianBelief,
}

impl Weighted for Component {
    fn ln_weight(&self) -> f64 {
        self.ln_weight
    }
    fn ln_weight_mut(&mut self) -> &mut f64 {
        &mut self.ln_weight
    }
}

/// A hybrid belief: weighted class realizations, each with its pose belief.
#[derive(Clone)]
pub struct HybridBelief {
    model: Arc<dyn ClassifierUncertaintyModel>,
    /// The same model as the semantic factors and weights see it (lγ).
    semantic: Arc<dyn SemanticModel>,
    options: HybridOptions,
    /// ln P(c), the class prior of a newly seen object.
    ln_class_prior: Vec<f64>,
    components: Vec<Component>,
    step: u32,
    /// Components dropped by the last step's pruning.
    pruned: usize,
    /// Whether one of the last step's least-squares solves stopped before
    /// its minimum ([`crate::graph::SolveReport::converged`]).
    unconverged: bool,
    /// The pose priors of the objects not observed yet. An unobserved
    /// object stays independent of everything, so it joins the components'
    /// pose beliefs only when first observed: until then it costs nothing.
    unseen: BTreeMap<u32, (Pose2, DMatrix<f64>)>,
}

impl HybridBelief {
    /// The belief before any observation: one component, the pose prior
    /// (robot pose x_0 and every object pose, independent Gaussians).
    pub fn new(
        model: Arc<dyn ClassifierUncertaintyModel>,
        class_prior: &[f64],
        robot: (Pose2, DMatrix<f64>),
        objects: &[(u32, Pose2, DMatrix<f64>)],
        options: HybridOptions,
    ) -> Result<Self> {
        if class_prior.len() != model.num_classes()
            || class_prior.iter().any(|p| !(*p > 0.0 && p.is_finite()))
        {
            return Err(Error::invalid(
                "class prior",
                format!("expected {} positive probabilities", model.num_classes()),
            ));
        }
        let total: f64 = class_prior.iter().sum();
        let mut belief = GaussianBelief::new();
        belief.add_independent(Key::Robot(0), Value::Pose(robot.0), &robot.1)?;
        let mut unseen = BTreeMap::new();
        for (id, pose, cov) in objects {
            if cov.shape() != (3, 3) || unseen.insert(*id, (*pose, cov.clone())).is_some() {
                return Err(Error::invalid(
                    "object priors",
                    format!("object {id}: listed twice or its covariance is not 3×3"),
                ));
            }
        }
        Ok(Self {
            semantic: Arc::new(LogitSpace(model.clone())),
            model,
            options,
            ln_class_prior: class_prior.iter().map(|p| (p / total).ln()).collect(),
            components: vec![Component {
                ln_weight: 0.0,
                classes: BTreeMap::new(),
                belief,
            }],
            step: 0,
            pruned: 0,
            unconverged: false,
            unseen,
        })
    }

    pub fn num_components(&self) -> usize {
        self.components.len()
    }

    /// One time step, on a copy that replaces the belief only on success:
    /// (a) motion and geometric measurements, the class-independent
    /// factors, each component weighted by their Laplace evidence (the
    /// components' pose beliefs differ through their semantic factors);
    /// (b) per observation, the class split of a newly seen object, the
    /// weight update (6.23) and pruning — one object at a time, so a step
    /// that sees many new objects never holds more than m × the cap; (c) the
    /// semantic factors.
    pub fn step(
        &mut self,
        odometry: Pose2,
        motion_sigmas: [f64; 3],
        geometric_sigmas: [f64; 3],
        observations: &[SemanticObservation],
    ) -> Result<()> {
        use rayon::prelude::*;
        let k = self.step + 1;
        let (x_prev, x_now) = (Key::Robot(k - 1), Key::Robot(k));
        let m = self.model.num_classes();
        let model = &self.semantic;
        let options = &self.options;
        let mut components = self.components.clone();
        // Objects observed for the first time join every component's poses.
        let mut unseen = self.unseen.clone();
        for obs in observations {
            if let Some((pose, cov)) = unseen.remove(&obs.object) {
                for component in &mut components {
                    component.belief.add_independent(
                        Key::Object(obs.object),
                        Value::Pose(pose),
                        &cov,
                    )?;
                }
            }
        }
        // (a) Components are independent given the step's data: update them
        // in parallel, each with its own solver.
        let motion_converged = components
            .par_iter_mut()
            .map(|component| -> Result<bool> {
                let previous = component.belief.values().pose(x_prev)?;
                let mut factors = FactorGraph::new();
                factors.add(RelativePose::new(x_prev, x_now, odometry, motion_sigmas));
                for obs in observations {
                    factors.add(RelativePose::new(
                        x_now,
                        Key::Object(obs.object),
                        obs.relative_pose,
                        geometric_sigmas,
                    ));
                }
                let mut new = Values::new();
                new.insert(x_now, Value::Pose(previous.compose(&odometry)));
                let update =
                    component
                        .belief
                        .update(factors, new, &[x_prev], &mut Solver::default())?;
                component.ln_weight += update.ln_evidence;
                Ok(update.report.converged)
            })
            .collect::<Result<Vec<bool>>>()?;
        let mut pruned = normalise_and_prune(
            &mut components,
            options.prune_ratio,
            options.max_components,
            k,
        )?
        .dropped;
        // (b) Split, weigh by the semantic evidence on the propagated
        // marginal, prune.
        for obs in observations {
            if !components[0].classes.contains_key(&obs.object) {
                let mut split = Vec::with_capacity(components.len() * m);
                for component in &components {
                    for c in 0..m {
                        let mut child = component.clone();
                        child.ln_weight += self.ln_class_prior[c];
                        child.classes.insert(obs.object, c);
                        split.push(child);
                    }
                }
                components = split;
            }
            components
                .par_iter_mut()
                .try_for_each(|component| -> Result<()> {
                    let key = Key::Object(obs.object);
                    let values = component.belief.values();
                    let (robot, object) = (values.pose(x_now)?, values.pose(key)?);
                    let joint = component.belief.joint_marginal(&[x_now, key])?;
                    let (psi, variance) = psi_marginal(&robot, &object, &joint);
                    component.ln_weight += ln_semantic_evidence(
                        model.as_ref(),
                        component.classes[&obs.object],
                        &obs.logit_gamma,
                        psi,
                        variance,
                        options.psi_nodes,
                    )?;
                    Ok(())
                })?;
            pruned += normalise_and_prune(
                &mut components,
                options.prune_ratio,
                options.max_components,
                k,
            )?
            .dropped;
        }
        // (c) The semantic factors condition each component's poses on its
        // class realization.
        let mut semantic_converged = Vec::new();
        if !observations.is_empty() {
            semantic_converged = components
                .par_iter_mut()
                .map(|component| -> Result<bool> {
                    let mut semantic = FactorGraph::new();
                    for obs in observations {
                        semantic.add(SemanticFactor::new(
                            x_now,
                            Key::Object(obs.object),
                            obs.logit_gamma.clone(),
                            component.classes[&obs.object],
                            model.clone(),
                        ));
                    }
                    let update = component.belief.update(
                        semantic,
                        Values::new(),
                        &[],
                        &mut Solver::default(),
                    )?;
                    Ok(update.report.converged)
                })
                .collect::<Result<Vec<bool>>>()?;
        }
        self.components = components;
        self.unseen = unseen;
        self.step = k;
        self.pruned = pruned;
        self.unconverged = !motion_converged
            .iter()
            .chain(&semantic_converged)
            .all(|c| *c);
        Ok(())
    }

    /// P(c^o = c | history) for c = 0..m: the class marginal of the weights.
    /// `None` if the object has not been observed.
    pub fn class_marginal(&self, object: u32) -> Option<Vec<f64>> {
        let mut p = vec![0.0; self.model.num_classes()];
        for c in &self.components {
            p[*c.classes.get(&object)?] += c.ln_weight.exp();
        }
        // Renormalised so rounding never leaves the simplex.
        let total: f64 = p.iter().sum();
        Some(p.into_iter().map(|v| v / total).collect())
    }

    /// The index k of the current robot pose x_k.
    pub fn step_index(&self) -> u32 {
        self.step
    }

    /// P(c), the class prior of a newly seen object.
    pub fn class_prior(&self) -> Vec<f64> {
        self.ln_class_prior.iter().map(|v| v.exp()).collect()
    }

    /// A component drawn by weight: its class realization and pose belief.
    pub fn sample_component(
        &self,
        rng: &mut dyn rand::Rng,
    ) -> (&BTreeMap<u32, usize>, &GaussianBelief) {
        use rand::RngExt;
        let u: f64 = rng.random();
        let mut acc = 0.0;
        for c in &self.components {
            acc += c.ln_weight.exp();
            if u < acc {
                return (&c.classes, &c.belief);
            }
        }
        let last = &self.components[self.components.len() - 1];
        (&last.classes, &last.belief)
    }

    /// The objects observed so far.
    pub fn observed(&self) -> Vec<u32> {
        self.components[0].classes.keys().copied().collect()
    }

    /// The heaviest component's robot pose and its covariance.
    pub fn robot(&self) -> Result<(Pose2, DMatrix<f64>)> {
        self.heaviest_pose(Key::Robot(self.step))
    }

    /// The heaviest component's estimate of an object's pose and its
    /// covariance; an error for an object the belief does not hold.
    pub fn object(&self, id: u32) -> Result<(Pose2, DMatrix<f64>)> {
        match self.unseen.get(&id) {
            Some(prior) => Ok(prior.clone()),
            None => self.heaviest_pose(Key::Object(id)),
        }
    }

    /// The means and joint covariance of `keys` in `belief` (one of this
    /// belief's components), objects not observed yet at their independent
    /// priors: the joint a belief holding every object from the start has.
    pub fn joint_with_unseen(
        &self,
        belief: &GaussianBelief,
        keys: &[Key],
    ) -> Result<(Vec<Pose2>, DMatrix<f64>)> {
        let prior = |k: &Key| match k {
            Key::Object(id) => self.unseen.get(id),
            _ => None,
        };
        let held: Vec<Key> = keys
            .iter()
            .copied()
            .filter(|k| prior(k).is_none())
            .collect();
        let held_cov = belief.joint_marginal(&held)?;
        let mut means = Vec::with_capacity(keys.len());
        let mut cov = DMatrix::zeros(3 * keys.len(), 3 * keys.len());
        // Where each held key sits in `held_cov`.
        let mut at = Vec::with_capacity(keys.len());
        let mut h = 0;
        for k in keys {
            match prior(k) {
                Some((pose, c)) => {
                    means.push(*pose);
                    at.push(None);
                    let i = 3 * (means.len() - 1);
                    cov.view_mut((i, i), (3, 3)).copy_from(c);
                }
                None => {
                    means.push(belief.values().pose(*k)?);
                    at.push(Some(h));
                    h += 1;
                }
            }
        }
        for (i, a) in at.iter().enumerate() {
            for (j, b) in at.iter().enumerate() {
                if let (Some(a), Some(b)) = (a, b) {
                    cov.view_mut((3 * i, 3 * j), (3, 3))
                        .copy_from(&held_cov.view((3 * a, 3 * b), (3, 3)));
                }
            }
        }
        Ok((means, cov))
    }

    fn heaviest_pose(&self, key: Key) -> Result<(Pose2, DMatrix<f64>)> {
        let best = &self.components[0];
        Ok((best.belief.values().pose(key)?, best.belief.marginal(key)?))
    }

    /// How many components the last step's pruning dropped.
    pub fn pruned_last_step(&self) -> usize {
        self.pruned
    }

    /// Whether a least-squares solve of the last step stopped before its minimum.
    pub fn unconverged_last_step(&self) -> bool {
        self.unconverged
    }
}

#[cfg(test)]
mod tests {
    use crate::TestResult;

    use super::*;
    use crate::beliefs::pruning::log_sum_exp;
    use crate::beliefs::semantic::ln_normal;
    use crate::math::geometry::Viewpoint;
    use crate::models::{ClassifierModelSpec, LogitLikelihood};
    use rand::{RngExt, SeedableRng};

    /// A viewpoint-independent model with unequal class covariances.
    struct Constant;
    impl ClassifierUncertaintyModel for Constant {
        fn spec(&self) -> ClassifierModelSpec {
            ClassifierModelSpec::Analytic {
                name: "test-constant".into(),
                m: Some(3),
            }
        }
        fn num_classes(&self) -> usize {
            3
        }
        fn likelihood(&self, class: usize, _: &Viewpoint) -> Result<LogitLikelihood> {
            let means = [[1.0, -0.5], [-0.5, 1.0], [-0.8, -0.8]];
            let scale = [0.6, 1.0, 1.5][class];
            Ok(LogitLikelihood {
                mean: DVector::from_row_slice(&means[class]),
                cov: DMatrix::from_row_slice(2, 2, &[scale, 0.2, 0.2, scale]),
            })
        }
    }

    fn pose_cov(s: [f64; 3]) -> DMatrix<f64> {
        DMatrix::from_diagonal(&DVector::from_iterator(3, s.iter().map(|v| v * v)))
    }

    fn two_object_belief(
        model: Arc<dyn ClassifierUncertaintyModel>,
        prior: &[f64],
        options: HybridOptions,
    ) -> Result<HybridBelief> {
        let objects = [
            (1, Pose2::new(5.0, 2.0, 0.5), pose_cov([0.5, 0.5, 0.1])),
            (2, Pose2::new(6.0, -2.0, -0.5), pose_cov([0.5, 0.5, 0.1])),
        ];
        HybridBelief::new(
            model,
            prior,
            (Pose2::new(0.0, 0.0, 0.0), pose_cov([0.01, 0.01, 0.001])),
            &objects,
            options,
        )
    }

    fn observe(object: u32, logit_gamma: DVector<f64>) -> SemanticObservation {
        let rel = match object {
            1 => Pose2::new(5.0, 2.0, 0.5),
            _ => Pose2::new(6.0, -2.0, -0.5),
        };
        SemanticObservation {
            object,
            relative_pose: rel,
            logit_gamma,
        }
    }

    /// With a viewpoint-independent model the weights are exact: the class
    /// marginal is the naive-Bayes posterior P(c) Π_t N(lγ_t; h_c, Σ_c).
    #[test]
    fn class_marginal_is_naive_bayes_for_a_viewpoint_independent_model() -> TestResult {
        let model: Arc<dyn ClassifierUncertaintyModel> = Arc::new(Constant);
        let prior = [0.5, 0.3, 0.2];
        let options = HybridOptions {
            prune_ratio: 0.0,
            ..HybridOptions::default()
        };
        let mut belief = two_object_belief(model.clone(), &prior, options)?;
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut ln_posterior = [prior.map(f64::ln), prior.map(f64::ln)];
        for step in 0..6 {
            let mut observations = Vec::new();
            for object in [1u32, 2] {
                if object == 2 && step < 2 {
                    continue; // object 2 joins later: a split mid-run
                }
                let lg = DVector::from_fn(2, |_, _| rng.random_range(-2.0..2.0));
                for c in 0..3 {
                    let lik = model.likelihood(
                        c,
                        &Viewpoint {
                            psi: 0.0,
                            theta: 0.0,
                        },
                    )?;
                    ln_posterior[object as usize - 1][c] += ln_normal(&lg, &lik.mean, lik.cov)?;
                }
                observations.push(observe(object, lg));
            }
            belief.step(
                Pose2::new(0.0, 0.0, 0.0),
                [0.05, 0.05, 0.01],
                [0.1, 0.1, 0.02],
                &observations,
            )?;
            for object in [1u32, 2] {
                let Some(p) = belief.class_marginal(object) else {
                    assert!(object == 2 && step < 2);
                    continue;
                };
                let ln = &ln_posterior[object as usize - 1];
                let total = log_sum_exp(ln);
                for c in 0..3 {
                    let exact = (ln[c] - total).exp();
                    assert!(
                        (p[c] - exact).abs() < 1e-12,
                        "step {step} object {object}: {p:?} vs class {c} {exact}"
                    );
                }
                assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            }
        }
        assert_eq!(belief.num_components(), 9);
        Ok(())
    }

    #[test]
    fn pruning_keeps_the_best_and_impossible_observations_are_errors() -> TestResult {
        let model: Arc<dyn ClassifierUncertaintyModel> = Arc::new(Constant);
        let options = HybridOptions {
            prune_ratio: 1.0,
            max_components: 1,
            ..HybridOptions::default()
        };
        let mut belief = two_object_belief(model, &[1.0, 1.0, 1.0], options)?;
        let still = Pose2::new(0.0, 0.0, 0.0);
        let sig = [0.05, 0.05, 0.01];
        belief.step(
            still,
            sig,
            sig,
            &[
                observe(1, DVector::from_row_slice(&[1.0, -0.5])),
                observe(2, DVector::from_row_slice(&[-0.8, -0.8])),
            ],
        )?;
        assert_eq!(belief.num_components(), 1);
        assert_eq!(
            belief
                .class_marginal(1)
                .ok_or("class_marginal(1) is None")?,
            vec![1.0, 0.0, 0.0]
        );
        assert_eq!(
            belief
                .class_marginal(2)
                .ok_or("class_marginal(2) is None")?,
            vec![0.0, 0.0, 1.0]
        );
        let err = belief
            .step(
                still,
                sig,
                sig,
                &[observe(1, DVector::from_row_slice(&[1e300, 0.0]))],
            )
            .err()
            .ok_or("an impossible observation must fail")?;
        assert!(
            err.to_string().contains("step 2") && err.to_string().contains("zero"),
            "{err}"
        );
        Ok(())
    }
}
