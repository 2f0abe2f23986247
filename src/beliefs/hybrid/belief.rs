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

use crate::beliefs::jlp::viewpoint_jacobians;
use crate::graph::belief::GaussianBelief;
use crate::graph::factors::RelativePose;
use crate::graph::{Factor, FactorGraph, Key, Linearized, Solver, Value, Values};
use crate::math::geometry::{relative_pose, Pose2, Viewpoint};
use crate::math::simplex::quadrature::gauss_hermite;
use crate::models::ClassifierUncertaintyModel;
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
        if self.max_components == 0 {
            return bad("max_components", "expected at least 1".into());
        }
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

/// The semantic factor (6.15) of one observation under class `class`:
/// r = L_c(ψ)⁻¹ (lγ − h_c(ψ)) with L_c L_cᵀ = Σ_c(ψ), over (x, x^o).
pub struct SemanticFactor {
    keys: [Key; 2],
    logit_gamma: DVector<f64>,
    class: usize,
    model: Arc<dyn ClassifierUncertaintyModel>,
}

impl SemanticFactor {
    /// `robot` and `object` keys; the observed logit vector lγ (m − 1).
    pub fn new(
        robot: Key,
        object: Key,
        logit_gamma: DVector<f64>,
        class: usize,
        model: Arc<dyn ClassifierUncertaintyModel>,
    ) -> Self {
        Self {
            keys: [robot, object],
            logit_gamma,
            class,
            model,
        }
    }

    fn residual_at(&self, viewpoint: &Viewpoint) -> Result<DVector<f64>> {
        let lik = self.model.likelihood(self.class, viewpoint)?;
        let l = lik
            .cov
            .cholesky()
            .ok_or_else(|| Error::numerical("semantic factor", "Σ_c is not positive definite"))?;
        l.l()
            .solve_lower_triangular(&(&self.logit_gamma - lik.mean))
            .ok_or_else(|| Error::numerical("semantic factor", "singular Σ_c"))
    }
}

impl Factor for SemanticFactor {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn linearize(&self, values: &Values) -> Result<Linearized> {
        let robot = values.pose(self.keys[0])?;
        let object = values.pose(self.keys[1])?;
        let vp = Viewpoint::from_relative_pose(&relative_pose(&object, &robot), 0.0);
        let residual = self.residual_at(&vp)?;
        let (j_robot, j_object) =
            viewpoint_jacobians(&robot, &object, &vp, |v| self.residual_at(v))?;
        Ok(Linearized {
            residual,
            jacobians: vec![j_robot, j_object],
        })
    }
    fn residual(&self, values: &Values) -> Result<DVector<f64>> {
        let robot = values.pose(self.keys[0])?;
        let object = values.pose(self.keys[1])?;
        self.residual_at(&Viewpoint::from_relative_pose(
            &relative_pose(&object, &robot),
            0.0,
        ))
    }
}

/// ln N(x; μ, Σ).
fn ln_normal(x: &DVector<f64>, mean: &DVector<f64>, cov: DMatrix<f64>) -> Result<f64> {
    let d = x.len() as f64;
    let chol = cov
        .cholesky()
        .ok_or_else(|| Error::numerical("classifier model", "Σ_c is not positive definite"))?;
    let l = chol.l();
    let z = l
        .solve_lower_triangular(&(x - mean))
        .ok_or_else(|| Error::numerical("classifier model", "singular Σ_c"))?;
    let ln_det: f64 = l.diagonal().iter().map(|v| v.ln()).sum::<f64>() * 2.0;
    Ok(-0.5 * (z.norm_squared() + ln_det + d * (2.0 * std::f64::consts::PI).ln()))
}

/// ln ∫ N(lγ; h_c(ψ), Σ_c(ψ)) N(ψ; ψ̂, s²) dψ by Gauss–Hermite on `nodes`
/// nodes (the weight integral of (6.23), with ψ's law linearised).
pub fn ln_semantic_evidence(
    model: &dyn ClassifierUncertaintyModel,
    class: usize,
    logit_gamma: &DVector<f64>,
    psi_mean: f64,
    psi_variance: f64,
    nodes: usize,
) -> Result<f64> {
    let s = psi_variance.max(0.0).sqrt();
    let rule = gauss_hermite(if s > 0.0 { nodes.max(1) } else { 1 });
    let mut terms = Vec::with_capacity(rule.nodes.len());
    for (&z, &w) in rule.nodes.iter().zip(&rule.weights) {
        let vp = Viewpoint {
            psi: crate::math::geometry::wrap_angle(psi_mean + s * z),
            theta: 0.0,
        };
        let lik = model.likelihood(class, &vp)?;
        terms.push(w.ln() + ln_normal(logit_gamma, &lik.mean, lik.cov)?);
    }
    Ok(log_sum_exp(&terms))
}

fn log_sum_exp(terms: &[f64]) -> f64 {
    let max = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !max.is_finite() {
        return max;
    }
    max + terms.iter().map(|t| (t - max).exp()).sum::<f64>().ln()
}

/// ψ̂ and the linearised variance J P Jᵀ of ψ(x^o⁻¹ ∘ x) under a joint
/// Gaussian of (x, x^o) with covariance `joint` (robot rows first).
pub fn psi_marginal(robot: &Pose2, object: &Pose2, joint: &DMatrix<f64>) -> (f64, f64) {
    let vp = Viewpoint::from_relative_pose(&relative_pose(object, robot), 0.0);
    let (g_object, g_robot) = Viewpoint::psi_jacobians(object, robot);
    let j = DVector::from_iterator(6, g_robot.iter().chain(g_object.iter()).copied());
    (vp.psi, (j.transpose() * joint * &j)[(0, 0)])
}

/// Normalises the weights, drops components lighter than `prune_ratio` ×
/// the heaviest, keeps at most `max_components` (the heaviest first, never
/// none); an all-zero update is an error naming the step.
fn normalise_and_prune(
    components: &mut Vec<Component>,
    options: &HybridOptions,
    step: u32,
) -> Result<usize> {
    let ln_weights: Vec<f64> = components.iter().map(|c| c.ln_weight).collect();
    let total = log_sum_exp(&ln_weights);
    if !total.is_finite() {
        return Err(Error::numerical(
            format!("step {step}"),
            "every component of the hybrid belief has zero (or undefined) weight: \
             the observations are impossible under every class realization",
        ));
    }
    for c in components.iter_mut() {
        c.ln_weight -= total;
    }
    components.sort_by(|a, b| b.ln_weight.total_cmp(&a.ln_weight));
    let floor = components[0].ln_weight + options.prune_ratio.max(0.0).ln();
    let keep = components
        .iter()
        .take_while(|c| c.ln_weight >= floor)
        .count()
        .clamp(1, options.max_components.max(1));
    let dropped = components.len() - keep;
    components.truncate(keep);
    let total = log_sum_exp(&components.iter().map(|c| c.ln_weight).collect::<Vec<_>>());
    for c in components.iter_mut() {
        c.ln_weight -= total;
    }
    Ok(dropped)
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

/// A hybrid belief: weighted class realizations, each with its pose belief.
#[derive(Clone)]
pub struct HybridBelief {
    model: Arc<dyn ClassifierUncertaintyModel>,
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
        let model = &self.model;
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
        let mut pruned = normalise_and_prune(&mut components, options, k)?;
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
            pruned += normalise_and_prune(&mut components, options, k)?;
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
    use crate::models::{ClassifierModelSpec, LogitLikelihood, SimEqualCov};
    use rand::{RngExt, SeedableRng};
    use rand_distr::{Distribution, StandardNormal};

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

    /// The weight integral against dense sampling of the 6-D pose marginal.
    #[test]
    fn weight_integral_matches_dense_sampling() -> TestResult {
        let model = SimEqualCov;
        let robot = Pose2::new(0.0, 0.0, 0.1);
        let object = Pose2::new(4.0, 1.5, 2.2);
        let sigmas = [0.15, 0.15, 0.05, 0.3, 0.3, 0.08];
        let mut joint =
            DMatrix::from_diagonal(&DVector::from_iterator(6, sigmas.iter().map(|s| s * s)));
        joint[(0, 3)] = 0.01;
        joint[(3, 0)] = 0.01;
        let (psi, variance) = psi_marginal(&robot, &object, &joint);
        assert!(
            variance > 1e-3,
            "the test needs real ψ uncertainty: {variance}"
        );
        let chol = joint.clone().cholesky().ok_or("cholesky() is None")?.l();
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for (class, lg) in [(0usize, 0.4), (1, -0.2), (0, 1.1)] {
            let lg = DVector::from_element(1, lg);
            let n = 200_000;
            let (mut sum, mut sum_sq) = (0.0, 0.0);
            for _ in 0..n {
                let z = DVector::from_fn(6, |_, _| StandardNormal.sample(&mut rng));
                let d = &chol * z;
                let r = robot.retract(&[d[0], d[1], d[2]]);
                let o = object.retract(&[d[3], d[4], d[5]]);
                let vp = Viewpoint::from_relative_pose(&relative_pose(&o, &r), 0.0);
                let lik = model.likelihood(class, &vp)?;
                let v = ln_normal(&lg, &lik.mean, lik.cov)?.exp();
                sum += v;
                sum_sq += v * v;
            }
            let mean = sum / n as f64;
            let se = ((sum_sq / n as f64 - mean * mean) / n as f64).sqrt();
            let quadrature = ln_semantic_evidence(&model, class, &lg, psi, variance, 16)?.exp();
            eprintln!(
                "class {class}: quadrature {quadrature:.6}, sampling {mean:.6} ± {se:.1e} (ψ σ = {:.3} rad)",
                variance.sqrt()
            );
            assert!(
                (quadrature - mean).abs() < 4.0 * se,
                "class {class}: {quadrature} vs {mean} ± {se}"
            );
        }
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

    proptest::proptest! {
        /// The semantic factor's pose Jacobians (through ψ) against finite
        /// differences, for a 2-class and a 3-class model.
        #[test]
        fn semantic_jacobians_match_finite_differences(
            rx in -5.0f64..5.0, ry in -5.0f64..5.0, rt in -3.0f64..3.0,
            ox in 6.0f64..9.0, oy in -3.0f64..3.0, ot in -3.0f64..3.0,
            g0 in -2.0f64..2.0, g1 in -2.0f64..2.0, class in 0usize..2,
        ) {
            use crate::graph::testing::assert_jacobians;
            use crate::graph::Value;
            let (robot, object) = (Key::Robot(1), Key::Object(1));
            let mut values = Values::new();
            values.insert(robot, Value::Pose(Pose2::new(rx, ry, rt)));
            values.insert(object, Value::Pose(Pose2::new(ox, oy, ot)));
            let two = SemanticFactor::new(robot, object, DVector::from_element(1, g0), class, Arc::new(SimEqualCov));
            assert_jacobians(&two, &values)?;
            let three = crate::models::SimMClass::new(3).map_err(|e| proptest::test_runner::TestCaseError::fail(e.to_string()))?;
            let three = SemanticFactor::new(robot, object, DVector::from_vec(vec![g0, g1]), class, Arc::new(three));
            assert_jacobians(&three, &values)?;
        }
    }
}
