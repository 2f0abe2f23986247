//! The DA-aware hybrid belief of Ch. 3, (3.4)–(3.8): weighted components,
//! each a class realization C of the objects associated so far and a
//! data-association history β_{1:k}, with its Gaussian belief over the
//! current robot pose and every object pose (the latest form, as the
//! hybrid belief of `beliefs::hybrid`).
//!
//! A step (Alg. 3.1): every component is propagated by the motion model
//! (3.11); it branches into every injective assignment β_k of the step's
//! detections to the objects ([`injective_assignments`]), and an object
//! associated for the first time in a branch splits it over the classes
//! (Sec. 3.2.3, lazily); each branch is weighed by (3.16)–(3.18):
//!
//!   w_{β_{1:k}}^C ∝ w_{β_{1:k−1}}^C ∫ P(Z_k | x_k, X_β, C, β_k)
//!                    P(β_k | x_k, X_β) b⁻[x_k, X_β] dx_k dX_β,
//!
//! with the visibility model P(β_k | x_k, X_β) = 1 when every associated
//! object is inside the camera's field of view, else 0. The weights are
//! normalised over **all** components of the step: the printed
//! PROPWEIGHTS normalises inside each parent (line 10, Σ over β_k only),
//! which would cancel the parent weight w_{β_{1:k−1}}^C it has just
//! multiplied in, and is not copied (docs/design.md#da-aware-slam). Components
//! lighter than `prune_ratio` × the heaviest are dropped (the thesis:
//! w_max/150), at most `max_components` kept, never none; the survivors are
//! conditioned on their measurements, (3.9)–(3.10).
//!
//! The integral (3.17) is computed one of two ways ([`WeightIntegral`]):
//! - `monte-carlo`: the thesis' estimator, the mean of the integrand over
//!   `samples` draws of (x_k, X_β) from the propagated marginal (3.18)
//!   (seeded per step, parent and assignment, so parallel and
//!   reproducible). With a broad prior most draws weigh ~0.
//! - `laplace` (default): the geometric evidence of the branch's update
//!   (exact for linear-Gaussian factors) × the semantic likelihood
//!   integrated over the updated marginal of its viewpoint ψ (Gauss–Hermite,
//!   as the hybrid belief does) × the probability under that marginal that
//!   every associated object is visible (range and bearing linearised,
//!   taken independent). This is the chain rule p(z^geo) p(z^sem | z^geo)
//!   P(visible | z) of the same integral; objects of one step are
//!   integrated each over its own marginal.

use super::assignments::injective_assignments;
use super::measurement::Detection;
use crate::beliefs::pruning::{log_sum_exp, normalise_and_prune, Weighted};
use crate::beliefs::semantic::{
    ln_semantic_evidence, ln_semantic_likelihood, psi_marginal, SemanticFactor,
};
use crate::graph::belief::GaussianBelief;
use crate::graph::factors::RelativePose;
use crate::graph::{FactorGraph, Key, Solver, Value, Values};
use crate::math::camera::CameraConfig;
use crate::math::geometry::{range_bearing_with_jacobians, Pose2};
use crate::math::random::stream_seed;
use crate::models::SemanticModel;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use std::collections::BTreeMap;
use std::sync::Arc;

/// How the weight integral (3.17) is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum WeightIntegral {
    /// Geometric Laplace evidence × semantic evidence × visibility.
    Laplace,
    /// The thesis' Monte Carlo over the propagated marginal (n_s = 1000 there).
    MonteCarlo { samples: usize },
}

/// Options of a DA-aware belief (every field defaults).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaOptions {
    /// Components lighter than this fraction of the heaviest are dropped
    /// (the thesis: 1/150).
    pub prune_ratio: f64,
    /// At most this many components are kept; a step that needs more says
    /// so ([`DaStepReport::capped`]).
    pub max_components: usize,
    /// At most this many assignments per component and step (an error past it).
    pub max_assignments: usize,
    /// Mahalanobis gate: a detection may be associated only with objects
    /// within this many σ of its predicted measurement. `None`: every
    /// object (the thesis).
    pub gate_sigmas: Option<f64>,
    /// Gauss–Hermite nodes of the semantic evidence over ψ (Laplace).
    pub psi_nodes: usize,
    pub weights: WeightIntegral,
    /// Whether semantic measurements are used: `false` is the baseline, the
    /// same belief with geometry only (passive DA-BSP), classes untracked.
    /// Set per method by a study, not from its `belief` table.
    #[serde(skip)]
    pub semantics: bool,
}

impl Default for DaOptions {
    fn default() -> Self {
        Self {
            prune_ratio: 1.0 / 150.0,
            max_components: 2000,
            max_assignments: 100_000,
            gate_sigmas: None,
            psi_nodes: 16,
            weights: WeightIntegral::Laplace,
            semantics: true,
        }
    }
}

/// The largest Monte Carlo sample count accepted.
pub const MAX_SAMPLES: usize = 1_000_000;
/// The most assignments per component and step (100 times the default).
pub const MAX_ASSIGNMENTS: usize = 10_000_000;

impl DaOptions {
    /// Checks the options; `field` names them in errors.
    pub fn validate(&self, field: &str) -> Result<()> {
        let bad = |name: &str, what: &str| Err(Error::invalid(format!("{field}.{name}"), what));
        if !(0.0..=1.0).contains(&self.prune_ratio) {
            return bad("prune_ratio", "expected a number in [0, 1]");
        }
        crate::error::check_count(
            format!("{field}.max_components"),
            self.max_components,
            crate::beliefs::pruning::MAX_COMPONENTS,
        )?;
        crate::error::check_count(
            format!("{field}.max_assignments"),
            self.max_assignments,
            MAX_ASSIGNMENTS,
        )?;
        if let Some(g) = self.gate_sigmas {
            if !(g > 0.0 && g.is_finite()) {
                return bad("gate_sigmas", "expected a positive number of σ");
            }
        }
        if !(1..=crate::math::simplex::quadrature::MAX_ORDER).contains(&self.psi_nodes) {
            return bad("psi_nodes", "expected 1 to 64 nodes");
        }
        if let WeightIntegral::MonteCarlo { samples } = self.weights {
            if !(1..=MAX_SAMPLES).contains(&samples) {
                return bad("weights.samples", "expected 1 to 1000000 samples");
            }
        }
        Ok(())
    }
}

/// One component: a (C, β_{1:k}) hypothesis and its pose belief.
#[derive(Clone)]
pub struct DaComponent {
    ln_weight: f64,
    /// Classes of the objects associated so far (empty without semantics).
    pub classes: BTreeMap<u32, usize>,
    /// β_1, …, β_k: per step, the object of each detection.
    pub history: Vec<Vec<u32>>,
    pub belief: GaussianBelief,
}

impl Weighted for DaComponent {
    fn ln_weight(&self) -> f64 {
        self.ln_weight
    }
    fn ln_weight_mut(&mut self) -> &mut f64 {
        &mut self.ln_weight
    }
}

impl DaComponent {
    pub fn weight(&self) -> f64 {
        self.ln_weight.exp()
    }
}

/// What a step did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DaStepReport {
    /// (parent, β_k) branches weighed, before the class split.
    pub branches: usize,
    /// Branches whose update was numerically singular, given weight 0.
    pub failed: usize,
    /// Components weighed (after the class split).
    pub hypotheses: usize,
    pub pruned: usize,
    /// The component cap dropped components the ratio would have kept.
    pub capped: bool,
    /// A least-squares solve stopped before its minimum.
    pub unconverged: bool,
}

/// The DA-aware belief.
#[derive(Clone)]
pub struct DaBelief {
    model: Arc<dyn SemanticModel>,
    camera: CameraConfig,
    pub(super) options: DaOptions,
    ln_class_prior: Vec<f64>,
    objects: Vec<u32>,
    components: Vec<DaComponent>,
    step: u32,
}

/// A (parent, β_k) branch: its geometric update and the per-detection,
/// per-class log terms of its weight integral, one row per sample (one
/// row for Laplace).
struct Branch {
    parent: usize,
    assignment: Vec<u32>,
    /// ln P(Z^geo) + ln P(visible) per sample.
    base: Vec<f64>,
    /// [sample][detection][class] ln P(z^sem | c) (empty without semantics).
    semantic: Vec<Vec<Vec<f64>>>,
    converged: bool,
}

impl DaBelief {
    /// The belief before any step: one component, the pose prior of x_0
    /// and of every object (independent Gaussians, (3.3)), uniform or given
    /// class prior.
    pub fn new(
        model: Arc<dyn SemanticModel>,
        class_prior: &[f64],
        camera: CameraConfig,
        robot: (Pose2, DMatrix<f64>),
        objects: &[(u32, Pose2, DMatrix<f64>)],
        options: DaOptions,
    ) -> Result<Self> {
        options.validate("da belief")?;
        if class_prior.len() != model.num_classes()
            || class_prior.iter().any(|p| !(*p > 0.0 && p.is_finite()))
        {
            return Err(Error::invalid(
                "class prior",
                format!("expected {} positive probabilities", model.num_classes()),
            ));
        }
        if objects.is_empty() {
            return Err(Error::invalid(
                "objects",
                "a DA-aware belief needs at least one object",
            ));
        }
        let total: f64 = class_prior.iter().sum();
        let mut belief = GaussianBelief::new();
        belief.add_independent(Key::Robot(0), Value::Pose(robot.0), &robot.1)?;
        for (id, pose, cov) in objects {
            belief.add_independent(Key::Object(*id), Value::Pose(*pose), cov)?;
        }
        Ok(Self {
            model,
            camera,
            options,
            ln_class_prior: class_prior.iter().map(|p| (p / total).ln()).collect(),
            objects: objects.iter().map(|o| o.0).collect(),
            components: vec![DaComponent {
                ln_weight: 0.0,
                classes: BTreeMap::new(),
                history: Vec::new(),
                belief,
            }],
            step: 0,
        })
    }

    pub fn components(&self) -> &[DaComponent] {
        &self.components
    }

    /// The index k of the current robot pose.
    pub fn step_index(&self) -> u32 {
        self.step
    }

    pub fn options(&self) -> &DaOptions {
        &self.options
    }

    /// One step of Alg. 3.1 on a copy that replaces the belief only on
    /// success. `seed` seeds the Monte Carlo draws of this step.
    pub fn step(
        &mut self,
        odometry: Pose2,
        motion_sigmas: [f64; 3],
        detections: &[Detection],
        seed: u64,
    ) -> Result<DaStepReport> {
        use rayon::prelude::*;
        let k = self.step + 1;
        let (x_prev, x_now) = (Key::Robot(k - 1), Key::Robot(k));
        if self.options.semantics {
            for (i, d) in detections.iter().enumerate() {
                if d.semantic.is_none() {
                    return Err(Error::invalid(
                        format!("step {k}, detection {i}"),
                        "a semantic measurement is missing and the belief uses semantics",
                    ));
                }
            }
        }
        // Propagate every component by the motion model (3.11).
        let mut propagated = self.components.clone();
        let motion_converged = propagated
            .par_iter_mut()
            .map(|c| -> Result<bool> {
                let previous = c.belief.values().pose(x_prev)?;
                let mut factors = FactorGraph::new();
                factors.add(RelativePose::new(x_prev, x_now, odometry, motion_sigmas));
                let mut new = Values::new();
                new.insert(x_now, Value::Pose(previous.compose(&odometry)));
                let update = c
                    .belief
                    .update(factors, new, &[x_prev], &mut Solver::default())?;
                Ok(update.report.converged)
            })
            .collect::<Result<Vec<bool>>>()?;
        let mut report = DaStepReport {
            unconverged: !motion_converged.iter().all(|c| *c),
            ..DaStepReport::default()
        };
        if detections.is_empty() {
            for c in &mut propagated {
                c.history.push(Vec::new());
            }
            self.components = propagated;
            self.step = k;
            return Ok(report);
        }
        // Branch and weigh, in parallel over (parent, assignment).
        let mut jobs = Vec::new();
        for (p, c) in propagated.iter().enumerate() {
            for a in self.assignments(c, x_now, detections, k)? {
                jobs.push((p, a));
            }
        }
        if jobs.is_empty() {
            let why = match self.options.gate_sigmas {
                Some(g) => format!(
                    "a detection has no object within the gate of {g} σ: widen `gate_sigmas` or \
                     remove it"
                ),
                None => format!(
                    "{} detections and {} objects: each detection is of a different object",
                    detections.len(),
                    self.objects.len()
                ),
            };
            return Err(Error::invalid(
                format!("step {k}"),
                format!("no assignment of the detections is possible: {why}"),
            ));
        }
        report.branches = jobs.len();
        let evaluated: Vec<Option<Branch>> = jobs
            .into_par_iter()
            .enumerate()
            .map(|(j, (p, a))| {
                match self.branch(
                    &propagated[p],
                    p,
                    a,
                    x_now,
                    detections,
                    stream_seed(seed, &[j as u64]),
                ) {
                    Ok(b) => Ok(Some(b)),
                    // A hypothesis whose update is numerically singular (e.g.
                    // the robot put on top of an object) is counted, not fatal.
                    Err(e) if e.is_numerical() => Ok(None),
                    Err(e) => Err(e),
                }
            })
            .collect::<Result<_>>()?;
        report.failed = evaluated.iter().filter(|b| b.is_none()).count();
        let branches: Vec<Branch> = evaluated.into_iter().flatten().collect();
        if branches.is_empty() {
            return Err(Error::numerical(
                format!("step {k}"),
                "the update of every data-association hypothesis is numerically singular",
            ));
        }
        report.unconverged |= branches.iter().any(|b| !b.converged);
        let mut candidates = Vec::new();
        for (i, b) in branches.iter().enumerate() {
            self.split(&propagated[b.parent], b, i, &mut candidates);
        }
        report.hypotheses = candidates.len();
        let pruned = normalise_and_prune(
            &mut candidates,
            self.options.prune_ratio,
            self.options.max_components,
            k,
        )
        .map_err(|e| match self.options.weights {
            // Zero on every draw is the estimator failing, not the data
            // being impossible.
            WeightIntegral::MonteCarlo { samples } => Error::numerical(
                format!("step {k}"),
                format!(
                    "every one of the {samples} Monte Carlo draws of every hypothesis has an \
                     associated object outside the field of view: raise `samples` or use \
                     `weights = {{ kind = \"laplace\" }}`"
                ),
            ),
            WeightIntegral::Laplace => e,
        })?;
        report.pruned = pruned.dropped;
        report.capped = pruned.capped;
        // The survivors' pose beliefs: each surviving branch's geometric
        // update is made again (not kept for every branch: memory), then
        // conditioned on its classes' semantic measurements (3.10).
        let mut surviving: Vec<usize> = candidates.iter().map(|c| c.branch).collect();
        surviving.sort_unstable();
        surviving.dedup();
        let updated: BTreeMap<usize, GaussianBelief> = surviving
            .par_iter()
            .map(|&i| {
                let b = &branches[i];
                let (belief, _, _) = geometric_update(
                    &propagated[b.parent].belief,
                    &b.assignment,
                    x_now,
                    detections,
                )?;
                Ok((i, belief))
            })
            .collect::<Result<_>>()?;
        let semantics = self.options.semantics;
        let children = candidates
            .into_par_iter()
            .map(|c| -> Result<(DaComponent, bool)> {
                let b = &branches[c.branch];
                let mut history = propagated[b.parent].history.clone();
                history.push(b.assignment.clone());
                let mut belief = updated.get(&c.branch).cloned().ok_or_else(|| {
                    Error::numerical("DA step", "a surviving branch lost its update")
                })?;
                let mut converged = true;
                if semantics {
                    let mut graph = FactorGraph::new();
                    for (d, object) in detections.iter().zip(&b.assignment) {
                        if let Some(z) = &d.semantic {
                            graph.add(SemanticFactor::new(
                                x_now,
                                Key::Object(*object),
                                z.clone(),
                                c.classes[object],
                                self.model.clone(),
                            ));
                        }
                    }
                    converged = belief
                        .update(graph, Values::new(), &[], &mut Solver::default())?
                        .report
                        .converged;
                }
                Ok((
                    DaComponent {
                        ln_weight: c.ln_weight,
                        classes: c.classes,
                        history,
                        belief,
                    },
                    converged,
                ))
            })
            .collect::<Result<Vec<_>>>()?;
        report.unconverged |= !children.iter().all(|c| c.1);
        let children: Vec<DaComponent> = children.into_iter().map(|c| c.0).collect();
        self.components = children;
        self.step = k;
        Ok(report)
    }

    /// The assignments of the step's detections for one component: every
    /// injective one, or those within the gate.
    fn assignments(
        &self,
        component: &DaComponent,
        x_now: Key,
        detections: &[Detection],
        k: u32,
    ) -> Result<Vec<Vec<u32>>> {
        let candidates: Vec<Vec<u32>> = match self.options.gate_sigmas {
            None => vec![self.objects.clone(); detections.len()],
            Some(g) => {
                let robot = component.belief.values().pose(x_now)?;
                let mut out = vec![Vec::new(); detections.len()];
                // Each object's marginal once, for every detection.
                for &o in &self.objects {
                    let key = Key::Object(o);
                    let object = component.belief.values().pose(key)?;
                    let joint = component.belief.joint_marginal(&[x_now, key])?;
                    for (d, near) in detections.iter().zip(&mut out) {
                        if d.geometric
                            .mahalanobis_squared(&robot, &object, &joint)
                            .is_some_and(|d2| d2 <= g * g)
                        {
                            near.push(o);
                        }
                    }
                }
                out
            }
        };
        injective_assignments(&candidates, self.options.max_assignments)
            .map_err(|e| e.context(format!("step {k}")))
    }

    /// Weighs one (parent, β_k) branch: its geometric update, and the log
    /// terms of (3.17) per sample (Laplace: one "sample", the evidences).
    fn branch(
        &self,
        parent: &DaComponent,
        p: usize,
        assignment: Vec<u32>,
        x_now: Key,
        detections: &[Detection],
        seed: u64,
    ) -> Result<Branch> {
        let m = self.model.num_classes();
        let prior = &parent.belief;
        let (updated, update, ln_normaliser) =
            geometric_update(prior, &assignment, x_now, detections)?;
        let semantics = self.options.semantics;
        // An object the parent has classified needs its own class only.
        let needed = |o: u32, c: usize| parent.classes.get(&o).is_none_or(|&known| known == c);
        let (base, semantic) = match self.options.weights {
            WeightIntegral::Laplace => {
                let robot = updated.values().pose(x_now)?;
                let mut ln_visible = 0.0;
                let mut table = Vec::new();
                for (d, &o) in detections.iter().zip(&assignment) {
                    let key = Key::Object(o);
                    let object = updated.values().pose(key)?;
                    let joint = updated.joint_marginal(&[x_now, key])?;
                    ln_visible += ln_visible_probability(&self.camera, &robot, &object, &joint);
                    if semantics {
                        let (psi, variance) = psi_marginal(&robot, &object, &joint);
                        let z = d.semantic.as_ref().ok_or_else(missing_semantic)?;
                        table.push(
                            (0..m)
                                .map(|c| match needed(o, c) {
                                    true => ln_semantic_evidence(
                                        self.model.as_ref(),
                                        c,
                                        z,
                                        psi,
                                        variance,
                                        self.options.psi_nodes,
                                    ),
                                    false => Ok(f64::NEG_INFINITY),
                                })
                                .collect::<Result<Vec<f64>>>()?,
                        );
                    }
                }
                (
                    vec![update.ln_evidence + ln_normaliser + ln_visible],
                    if semantics { vec![table] } else { Vec::new() },
                )
            }
            WeightIntegral::MonteCarlo { samples } => {
                let mut keys = vec![x_now];
                keys.extend(assignment.iter().map(|o| Key::Object(*o)));
                let means: Vec<Pose2> = keys
                    .iter()
                    .map(|k| prior.values().pose(*k))
                    .collect::<Result<_>>()?;
                let joint = prior.joint_marginal(&keys)?;
                let l = cholesky_factor(&joint)?;
                let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
                let mut base = Vec::with_capacity(samples);
                let mut semantic = Vec::with_capacity(if semantics { samples } else { 0 });
                for _ in 0..samples {
                    let z = DVector::from_fn(joint.nrows(), |_, _| StandardNormal.sample(&mut rng));
                    let delta = &l * z;
                    let draw: Vec<Pose2> = means
                        .iter()
                        .enumerate()
                        .map(|(i, m)| {
                            m.retract(&[delta[3 * i], delta[3 * i + 1], delta[3 * i + 2]])
                        })
                        .collect();
                    let robot = draw[0];
                    let mut ln = 0.0;
                    let mut table = Vec::new();
                    for (i, d) in detections.iter().enumerate() {
                        let object = draw[i + 1];
                        if !self.camera.sees(&robot, &object) {
                            ln = f64::NEG_INFINITY;
                        }
                        ln += d.geometric.ln_likelihood(&robot, &object);
                        if semantics {
                            let z = d.semantic.as_ref().ok_or_else(missing_semantic)?;
                            table.push(
                                (0..m)
                                    .map(|c| match needed(assignment[i], c) {
                                        true => ln_semantic_likelihood(
                                            self.model.as_ref(),
                                            c,
                                            z,
                                            &robot,
                                            &object,
                                        ),
                                        false => Ok(f64::NEG_INFINITY),
                                    })
                                    .collect::<Result<Vec<f64>>>()?,
                            );
                        }
                    }
                    base.push(ln);
                    if semantics {
                        semantic.push(table);
                    }
                }
                (base, semantic)
            }
        };
        Ok(Branch {
            parent: p,
            assignment,
            base,
            semantic,
            converged: update.report.converged,
        })
    }

    /// The children of a branch: one per class realization of the objects
    /// it associates for the first time, weighted w_parent · P(C_new) · ψ.
    /// With Laplace weights the semantic terms factor over the objects, so
    /// a class whose own factor is below `prune_ratio` × its object's best
    /// is left out: every realization with it would be pruned anyway.
    fn split(&self, parent: &DaComponent, b: &Branch, index: usize, out: &mut Vec<Candidate>) {
        let m = self.model.num_classes();
        let floor = self.options.prune_ratio.ln();
        // (detection, object) of each newly associated object, with its classes.
        let mut new: Vec<(usize, u32, Vec<usize>)> = Vec::new();
        if self.options.semantics {
            for (i, o) in b.assignment.iter().enumerate() {
                if parent.classes.contains_key(o) {
                    continue;
                }
                let classes = match (b.base.len(), b.semantic.first()) {
                    (1, Some(rows)) => {
                        let f: Vec<f64> = (0..m)
                            .map(|c| self.ln_class_prior[c] + rows[i][c])
                            .collect();
                        let best = f.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                        (0..m).filter(|c| f[*c] - best >= floor).collect()
                    }
                    _ => (0..m).collect(),
                };
                new.push((i, *o, classes));
            }
        }
        let combos: usize = new.iter().map(|n| n.2.len()).product();
        let n = b.base.len() as f64;
        for code in 0..combos {
            let mut classes = parent.classes.clone();
            let mut ln_prior = 0.0;
            let mut c = code;
            for (_, o, allowed) in &new {
                let class = allowed[c % allowed.len()];
                classes.insert(*o, class);
                ln_prior += self.ln_class_prior[class];
                c /= allowed.len();
            }
            let terms: Vec<f64> = b
                .base
                .iter()
                .enumerate()
                .map(|(s, base)| {
                    let sem: f64 = match b.semantic.get(s) {
                        Some(rows) => rows
                            .iter()
                            .zip(&b.assignment)
                            .map(|(row, o)| row[classes[o]])
                            .sum(),
                        None => 0.0,
                    };
                    base + sem
                })
                .collect();
            out.push(Candidate {
                ln_weight: parent.ln_weight + ln_prior + log_sum_exp(&terms) - n.ln(),
                branch: index,
                classes,
            });
        }
    }

    /// P(β_{1:k} | H_k) (3.8): the DA histories with their weights, the
    /// heaviest first.
    pub fn da_marginal(&self) -> Vec<(Vec<Vec<u32>>, f64)> {
        let mut by: BTreeMap<&Vec<Vec<u32>>, f64> = BTreeMap::new();
        for c in &self.components {
            *by.entry(&c.history).or_default() += c.weight();
        }
        let mut out: Vec<(Vec<Vec<u32>>, f64)> =
            by.into_iter().map(|(h, w)| (h.clone(), w)).collect();
        out.sort_by(|a, b| b.1.total_cmp(&a.1));
        out
    }

    /// P(c_o | H_k) (3.7); the class prior for an object never associated
    /// or without semantics.
    pub fn class_marginal(&self, object: u32) -> Vec<f64> {
        let prior: Vec<f64> = self.ln_class_prior.iter().map(|v| v.exp()).collect();
        let mut p = vec![0.0; prior.len()];
        for c in &self.components {
            match c.classes.get(&object) {
                Some(&class) => p[class] += c.weight(),
                None => p
                    .iter_mut()
                    .zip(&prior)
                    .for_each(|(v, q)| *v += c.weight() * q),
            }
        }
        let total: f64 = p.iter().sum();
        p.into_iter().map(|v| v / total).collect()
    }

    /// Per detection i of the last step, P(β_{k,i} = o | H_k) over objects o.
    pub fn association_marginals(&self) -> Vec<BTreeMap<u32, f64>> {
        let n = self.components[0].history.last().map_or(0, Vec::len);
        let mut out = vec![BTreeMap::new(); n];
        for c in &self.components {
            if let Some(beta) = c.history.last() {
                for (i, o) in beta.iter().enumerate() {
                    *out[i].entry(*o).or_insert(0.0) += c.weight();
                }
            }
        }
        out
    }

    /// The mixture (3.6) of the current robot pose: weight, mean,
    /// covariance per component, the heaviest first.
    pub fn robot_mixture(&self) -> Result<Vec<(f64, Pose2, DMatrix<f64>)>> {
        let key = Key::Robot(self.step);
        self.components
            .iter()
            .map(|c| {
                Ok((
                    c.weight(),
                    c.belief.values().pose(key)?,
                    c.belief.marginal(key)?,
                ))
            })
            .collect()
    }
}

/// The branch's pose belief conditioned on its geometric measurements
/// (3.9)–(3.10), the update's Laplace evidence, and the densities'
/// constant it leaves out.
fn geometric_update(
    prior: &GaussianBelief,
    assignment: &[u32],
    x_now: Key,
    detections: &[Detection],
) -> Result<(GaussianBelief, crate::graph::belief::Update, f64)> {
    let mut updated = prior.clone();
    let mut graph = FactorGraph::new();
    let mut ln_normaliser = 0.0;
    for (d, &o) in detections.iter().zip(assignment) {
        d.geometric.add_factor(&mut graph, x_now, Key::Object(o));
        ln_normaliser += d.geometric.ln_normaliser();
    }
    let update = updated.update(graph, Values::new(), &[], &mut Solver::default())?;
    Ok((updated, update, ln_normaliser))
}

/// A weighed (branch, classes of its new objects) hypothesis, before its
/// pose belief is made (only survivors of the pruning get one).
struct Candidate {
    ln_weight: f64,
    branch: usize,
    classes: BTreeMap<u32, usize>,
}

impl Weighted for Candidate {
    fn ln_weight(&self) -> f64 {
        self.ln_weight
    }
    fn ln_weight_mut(&mut self) -> &mut f64 {
        &mut self.ln_weight
    }
}

fn missing_semantic() -> Error {
    Error::invalid("detection", "a semantic measurement is missing")
}

/// A lower-triangular L with L Lᵀ = P, jittered if P is only semi-definite.
fn cholesky_factor(p: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let sym = (p + p.transpose()) * 0.5;
    if let Some(c) = sym.clone().cholesky() {
        return Ok(c.l());
    }
    let jitter = 1e-12 * sym.diagonal().amax().max(1.0);
    (sym + DMatrix::identity(p.nrows(), p.ncols()) * jitter)
        .cholesky()
        .map(|c| c.l())
        .ok_or_else(|| {
            Error::numerical(
                "DA weights",
                "the pose marginal is not positive semi-definite",
            )
        })
}

/// ln P(the object is inside the camera's range and field of view) under a
/// joint Gaussian of (x, x^o) (robot rows first), with range and bearing
/// linearised and taken independent: the Laplace form's factor of the
/// visibility model P(β_k | x_k, X_β) of (3.16)–(3.17).
pub fn ln_visible_probability(
    camera: &CameraConfig,
    robot: &Pose2,
    object: &Pose2,
    joint: &DMatrix<f64>,
) -> f64 {
    use crate::math::simplex::std_normal_cdf;
    let (h, jr, jo) = range_bearing_with_jacobians(robot, object);
    let row = |i: usize| DVector::from_fn(6, |c, _| if c < 3 { jr[i][c] } else { jo[i][c - 3] });
    let sd = |i: usize| {
        let j = row(i);
        (j.transpose() * joint * &j)[(0, 0)].max(0.0).sqrt()
    };
    // P(a ≤ N(μ, s²) ≤ b), the indicator where s = 0.
    let interval = |mu: f64, s: f64, a: f64, b: f64| {
        if s == 0.0 {
            return if (a..=b).contains(&mu) { 1.0 } else { 0.0 };
        }
        (std_normal_cdf((b - mu) / s) - std_normal_cdf((a - mu) / s)).max(0.0)
    };
    let p_range = interval(h[0], sd(0), f64::NEG_INFINITY, camera.range);
    let half = 0.5 * camera.field_of_view_deg.to_radians();
    let p_bearing = if camera.field_of_view_deg >= 360.0 {
        1.0
    } else {
        interval(h[1], sd(1), -half, half)
    };
    (p_range * p_bearing).ln()
}
