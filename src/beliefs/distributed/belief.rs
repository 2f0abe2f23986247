//! One robot's hybrid belief of Ch. 4 with data association given: weighted
//! class realizations C of the objects known to the robot, each with an
//! information-form Gaussian over the robot's current pose and those
//! objects' poses. One type for the three beliefs compared, by [`Fusion`]:
//!
//! - `local` (4.4)–(4.6): the robot's own measurements only;
//! - `distributed` (4.7), (4.22), (4.27): its own measurements and the
//!   other robots' slots (4.30), each slot's factor *replaced* by its
//!   newest version, (4.31)/(4.38) for ξ and (4.32)/(4.44) for φ;
//! - `double-counting`: the thesis' baseline, ξ_{k−1} = φ_{k−1} = 1, every
//!   newly received slot multiplied in in full and kept.
//!
//! Each component keeps its *own* part apart — the object priors, the
//! robot's motion and measurements, its class prior and own evidence — and
//! the distributed belief is that part times Π_{r_i ≠ r} ξ^{r_i}, φ^{r_i}
//! of the slots it holds now. Replacing a slot is then dividing out its
//! previous version, exactly, and robust to rounding. Robot r's own slot is
//! excluded: the printed product over r_i ∈ R would count r's data twice
//! (docs/design.md#multi-robot). Marginalising the previous robot pose out
//! of the own part alone is exact, as no slot involves robot poses.
//!
//! Weights (4.27): w ∝ P(C) · Π φ · Π_k ∫ L_k b_k^{R−}, the integral taken
//! as in the hybrid belief (Ch. 3/6): the geometric measurements by the
//! Laplace evidence of their iterated update (exact when linear), each
//! semantic measurement by Gauss–Hermite over ψ's linearised law under the
//! geometrically updated marginal of (x_k, x^o) — instead of the thesis'
//! sampling. Class-independent constants (measurement densities'
//! normalisers) are dropped, as they cancel in the normalisation.

use super::information::PoseInformation;
use super::stack::{Slot, SlotRealization, Stack};
use crate::beliefs::pruning::{normalise_and_prune, Weighted};
use crate::beliefs::semantic::{ln_semantic_evidence, psi_marginal, SemanticFactor};
use crate::graph::factors::{RelativePose, WorldOffset};
use crate::graph::{Factor, Key};
use crate::math::geometry::Pose2;
use crate::models::SemanticModel;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::Arc;

/// Which belief of Ch. 4 (Sec. 4.3's three approaches).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fusion {
    /// Own measurements only (4.4).
    Local,
    /// Own measurements and the slots of others, each counted once (4.22), (4.27).
    Distributed,
    /// Slots multiplied in in full whenever a newer one arrives.
    DoubleCounting,
}

impl Fusion {
    pub const ALL: [Fusion; 3] = [Fusion::Local, Fusion::Distributed, Fusion::DoubleCounting];

    pub fn name(&self) -> &'static str {
        match self {
            Fusion::Local => "local",
            Fusion::Distributed => "distributed",
            Fusion::DoubleCounting => "double-counting",
        }
    }
}

/// How the geometric measurements are expressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MeasurementFrame {
    /// Relative poses in the robot frame (x⁻¹ ∘ x^o), odometry x_{k−1}⁻¹ ∘ x_k: the thesis' models.
    #[default]
    Body,
    /// Offsets in world axes (b − a): linear, the linear-Gaussian case.
    World,
}

/// Options of the beliefs (the `belief` table of a study).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DistributedOptions {
    /// Realizations lighter than this fraction of the heaviest are dropped
    /// (the thesis' ratio threshold; its value is not given).
    pub prune_ratio: f64,
    /// At most this many realizations are kept (the heaviest); a step that
    /// hits the cap says so in its report.
    pub max_components: usize,
    /// Gauss–Hermite nodes of the semantic weight integral over ψ.
    pub psi_nodes: usize,
    /// Gauss–Newton iterations of an update (stops earlier once it moves
    /// less than 1e-10).
    pub iterations: usize,
}

impl Default for DistributedOptions {
    fn default() -> Self {
        Self {
            prune_ratio: 1e-3,
            max_components: 256,
            psi_nodes: 16,
            iterations: 10,
        }
    }
}

impl DistributedOptions {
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
        if !(1..=crate::math::simplex::quadrature::MAX_ORDER).contains(&self.psi_nodes) {
            return bad("psi_nodes", "expected 1 to the largest Gauss–Hermite order");
        }
        if !(1..=100).contains(&self.iterations) {
            return bad("iterations", "expected 1 to 100");
        }
        Ok(())
    }
}

/// The models every robot shares (identical priors on every robot).
#[derive(Clone)]
pub struct RobotModels {
    pub semantic: Arc<dyn SemanticModel>,
    /// P(c) of every object.
    pub class_prior: Vec<f64>,
    /// The pose prior of every newly known object.
    pub object_prior: (Pose2, DMatrix<f64>),
    pub motion_sigmas: [f64; 3],
    pub geometric_sigmas: [f64; 3],
    pub frame: MeasurementFrame,
}

impl RobotModels {
    fn between(&self, from: Key, to: Key, measured: Pose2, sigmas: [f64; 3]) -> Box<dyn Factor> {
        match self.frame {
            MeasurementFrame::Body => Box::new(RelativePose::new(from, to, measured, sigmas)),
            MeasurementFrame::World => Box::new(WorldOffset::new(from, to, measured, sigmas)),
        }
    }

    /// Where `from` places a pose measured at `measured` from it.
    fn predict(&self, from: &Pose2, measured: &Pose2) -> Pose2 {
        match self.frame {
            MeasurementFrame::Body => from.compose(measured),
            MeasurementFrame::World => Pose2::new(
                from.x + measured.x,
                from.y + measured.y,
                from.yaw + measured.yaw,
            ),
        }
    }
}

/// One observation of an object whose identity is known (DA given).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub object: u32,
    /// z^geo: the object pose from the robot (in the [`MeasurementFrame`]).
    pub geometric: Pose2,
    /// z^sem of the [`RobotModels::semantic`] model.
    pub semantic: DVector<f64>,
}

/// One step of one robot: its motion and what it observed.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotStep {
    pub odometry: Pose2,
    pub observations: Vec<Observation>,
}

/// One realization's estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct RealizationEstimate {
    pub weight: f64,
    pub classes: BTreeMap<u32, usize>,
    /// Per block: mean and 3×3 marginal covariance.
    pub poses: BTreeMap<Key, (Pose2, DMatrix<f64>)>,
}

/// What a step did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepReport {
    /// Wall time of the step.
    pub seconds: f64,
    /// Slots newly fused (or, double counting, multiplied in).
    pub slots_fused: usize,
    /// Realizations dropped by pruning.
    pub pruned: usize,
    /// Whether the cap dropped realizations the ratio kept.
    pub capped: bool,
}

#[derive(Clone)]
struct Component {
    ln_weight: f64,
    /// ln of the own part's weight: class prior and own evidence (and, double
    /// counting, every φ multiplied in).
    ln_own: f64,
    classes: BTreeMap<u32, usize>,
    own: PoseInformation,
}

impl Weighted for Component {
    fn ln_weight(&self) -> f64 {
        self.ln_weight
    }
    fn ln_weight_mut(&mut self) -> &mut f64 {
        &mut self.ln_weight
    }
}

/// A slot held by a distributed belief, indexed by its realizations.
#[derive(Clone)]
struct HeldSlot {
    slot: Slot,
    index: HashMap<Vec<usize>, usize>,
    /// ln φ of a realization the slot lacks (pruned by its robot): below every
    /// realization it kept by the prune ratio, never zero.
    ln_floor: f64,
}

impl HeldSlot {
    fn new(slot: Slot, prune_ratio: f64) -> Self {
        let index = slot
            .realizations
            .iter()
            .enumerate()
            .map(|(i, r)| (r.classes.clone(), i))
            .collect();
        let min = slot
            .realizations
            .iter()
            .map(|r| r.ln_phi)
            .fold(f64::INFINITY, f64::min);
        let ratio = if prune_ratio > 0.0 {
            prune_ratio
        } else {
            1e-12
        };
        Self {
            slot,
            index,
            ln_floor: min + ratio.ln(),
        }
    }

    /// The realization matching `classes` on the slot's objects, or the
    /// slot's heaviest with the floor weight when it lacks that one.
    fn lookup(&self, classes: &BTreeMap<u32, usize>) -> (&SlotRealization, f64) {
        let key: Option<Vec<usize>> = self
            .slot
            .objects
            .iter()
            .map(|o| classes.get(o).copied())
            .collect();
        match key.and_then(|k| self.index.get(&k)) {
            Some(&i) => (&self.slot.realizations[i], self.slot.realizations[i].ln_phi),
            None => (&self.slot.realizations[0], self.ln_floor),
        }
    }
}

/// One robot's belief (local, distributed or double counting).
#[derive(Clone)]
pub struct MultiRobotBelief {
    robot: u32,
    fusion: Fusion,
    models: Arc<RobotModels>,
    options: DistributedOptions,
    ln_class_prior: Vec<f64>,
    components: Vec<Component>,
    /// Objects in every component's pose belief (all components share them).
    objects: BTreeSet<u32>,
    step: u32,
    /// Distributed: the slots the belief holds now; double counting: the
    /// last slot multiplied in per robot.
    held: BTreeMap<u32, HeldSlot>,
}

impl MultiRobotBelief {
    /// Before any step: one component, the robot's pose prior x_0.
    pub fn new(
        robot: u32,
        fusion: Fusion,
        models: Arc<RobotModels>,
        robot_prior: (Pose2, DMatrix<f64>),
        options: DistributedOptions,
    ) -> Result<Self> {
        options.validate("belief")?;
        let m = models.semantic.num_classes();
        if models.class_prior.len() != m
            || models
                .class_prior
                .iter()
                .any(|p| !(*p > 0.0 && p.is_finite()))
        {
            return Err(Error::invalid(
                "class prior",
                format!("expected {m} positive probabilities"),
            ));
        }
        let total: f64 = models.class_prior.iter().sum();
        let mut own = PoseInformation::new();
        own.add_block(Key::Robot(0), robot_prior.0)?;
        own.add_prior(Key::Robot(0), &robot_prior.0, &robot_prior.1)?;
        Ok(Self {
            robot,
            fusion,
            ln_class_prior: models
                .class_prior
                .iter()
                .map(|p| (p / total).ln())
                .collect(),
            models,
            options,
            components: vec![Component {
                ln_weight: 0.0,
                ln_own: 0.0,
                classes: BTreeMap::new(),
                own,
            }],
            objects: BTreeSet::new(),
            step: 0,
            held: BTreeMap::new(),
        })
    }

    pub fn robot(&self) -> u32 {
        self.robot
    }
    pub fn fusion(&self) -> Fusion {
        self.fusion
    }
    pub fn step_index(&self) -> u32 {
        self.step
    }
    pub fn num_components(&self) -> usize {
        self.components.len()
    }
    /// The objects the belief knows (observed, or from slots).
    pub fn objects(&self) -> &BTreeSet<u32> {
        &self.objects
    }

    /// One step, on a copy that replaces the belief only on success: (a)
    /// the slots of `stack` newer than those held (not for `local`), (b)
    /// motion, (c) geometric measurements, (d) per observation the class
    /// split of a newly known object and the semantic weight, (e) the
    /// semantic factors.
    pub fn step(&mut self, step: &RobotStep, stack: &Stack) -> Result<StepReport> {
        let started = std::time::Instant::now();
        let mut next = self.clone();
        let mut report = next.step_in_place(step, stack)?;
        *self = next;
        report.seconds = started.elapsed().as_secs_f64();
        Ok(report)
    }

    fn step_in_place(&mut self, step: &RobotStep, stack: &Stack) -> Result<StepReport> {
        let mut report = StepReport {
            slots_fused: self.fuse(stack)?,
            ..StepReport::default()
        };
        self.reweigh(&mut report)?;
        self.recenter()?;
        self.propagate(&step.odometry)?;
        let robot = Key::Robot(self.step + 1);
        let mut seen = BTreeSet::new();
        for obs in &step.observations {
            if !seen.insert(obs.object) {
                return Err(Error::invalid(
                    format!("step {}", self.step + 1),
                    format!("object {} observed twice in one step", obs.object),
                ));
            }
            if !self.objects.contains(&obs.object) {
                self.add_object(obs.object, None, Some(&obs.geometric))?;
            }
        }
        let models = self.models.clone();
        let geometric: Vec<Box<dyn Factor>> = step
            .observations
            .iter()
            .map(|o| {
                models.between(
                    robot,
                    Key::Object(o.object),
                    o.geometric,
                    models.geometric_sigmas,
                )
            })
            .collect();
        let refs: Vec<&dyn Factor> = geometric.iter().map(|f| f.as_ref()).collect();
        for c in self.components.iter_mut() {
            let (own, ln_evidence) =
                update(c, &self.held, self.fusion, &refs, self.options.iterations)?;
            c.own = own;
            c.ln_own += ln_evidence;
        }
        for obs in &step.observations {
            self.split_classes(obs.object);
            self.weigh_semantic(robot, obs)?;
            self.reweigh(&mut report)?;
        }
        let semantic = models.semantic.clone();
        let observations = step.observations.clone();
        let factors_of = move |classes: &BTreeMap<u32, usize>| -> Result<Vec<Box<dyn Factor>>> {
            observations
                .iter()
                .map(|o| {
                    let class = classes.get(&o.object).copied().ok_or_else(|| {
                        Error::invalid("belief", format!("object {} has no class", o.object))
                    })?;
                    Ok(Box::new(SemanticFactor::new(
                        robot,
                        Key::Object(o.object),
                        o.semantic.clone(),
                        class,
                        semantic.clone(),
                    )) as Box<dyn Factor>)
                })
                .collect()
        };
        for c in self.components.iter_mut() {
            let factors = factors_of(&c.classes)?;
            let refs: Vec<&dyn Factor> = factors.iter().map(|f| f.as_ref()).collect();
            let (own, _) = update(c, &self.held, self.fusion, &refs, self.options.iterations)?;
            c.own = own;
        }
        self.recenter()?;
        self.step += 1;
        Ok(report)
    }

    /// (a): takes the slots of others newer than those held, joins the
    /// class realizations of objects new to this belief over the slot's
    /// support, and (double counting) multiplies them in for good.
    fn fuse(&mut self, stack: &Stack) -> Result<usize> {
        if self.fusion == Fusion::Local {
            return Ok(0);
        }
        let fresh: Vec<Slot> = stack
            .slots()
            .filter(|s| s.robot != self.robot)
            .filter(|s| {
                self.held
                    .get(&s.robot)
                    .is_none_or(|h| h.slot.stamp < s.stamp)
            })
            .cloned()
            .collect();
        for slot in &fresh {
            if slot.realizations.is_empty() {
                return Err(Error::invalid(
                    format!("slot of robot {}", slot.robot),
                    "expected at least one class realization",
                ));
            }
            let held = HeldSlot::new(slot.clone(), self.options.prune_ratio);
            self.join(&held)?;
            if self.fusion == Fusion::DoubleCounting {
                for c in self.components.iter_mut() {
                    let (r, ln_phi) = held.lookup(&c.classes);
                    c.own.absorb(&r.xi, 1.0)?;
                    c.ln_own += ln_phi;
                }
            }
            self.held.insert(slot.robot, held);
        }
        Ok(fresh.len())
    }

    /// Adds the objects of `held` this belief does not know: their pose
    /// priors, and every component split over the distinct class
    /// assignments of those objects in the slot's realizations (outside
    /// that support a realization would carry the slot's floor weight and be
    /// pruned). Only the heaviest combinations are built.
    fn join(&mut self, held: &HeldSlot) -> Result<()> {
        let slot = &held.slot;
        let new: Vec<(usize, u32)> = slot
            .objects
            .iter()
            .enumerate()
            .filter(|(_, o)| !self.objects.contains(o))
            .map(|(i, o)| (i, *o))
            .collect();
        if new.is_empty() {
            return Ok(());
        }
        let mut candidates: Vec<Vec<usize>> = Vec::new();
        for r in &slot.realizations {
            let assignment: Vec<usize> = new.iter().map(|(i, _)| r.classes[*i]).collect();
            if assignment.iter().any(|c| *c >= self.ln_class_prior.len()) {
                return Err(Error::invalid(
                    format!("slot of robot {}", slot.robot),
                    format!("a class index is not below {}", self.ln_class_prior.len()),
                ));
            }
            if !candidates.contains(&assignment) {
                candidates.push(assignment);
            }
        }
        for (_, o) in &new {
            let point = slot.realizations[0].xi.pose(Key::Object(*o)).map_err(|_| {
                Error::invalid(
                    format!("slot of robot {}", slot.robot),
                    format!("ξ lacks object {o}"),
                )
            })?;
            self.add_object(*o, Some(point), None)?;
        }
        // Score every (component, assignment) by classes alone, keep the best.
        let mut scored: Vec<(f64, usize, usize)> = Vec::new();
        for (ci, c) in self.components.iter().enumerate() {
            for (ai, a) in candidates.iter().enumerate() {
                let mut classes = c.classes.clone();
                for ((_, o), class) in new.iter().zip(a) {
                    classes.insert(*o, *class);
                }
                let prior: f64 = a.iter().map(|k| self.ln_class_prior[*k]).sum();
                let mut w = c.ln_own + prior + held.lookup(&classes).1;
                if self.fusion == Fusion::Distributed {
                    w += self
                        .held
                        .values()
                        .filter(|h| h.slot.robot != slot.robot)
                        .map(|h| h.lookup(&classes).1)
                        .sum::<f64>();
                }
                scored.push((w, ci, ai));
            }
        }
        scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let best = scored[0].0;
        let floor = best + self.options.prune_ratio.max(1e-300).ln();
        let mut out = Vec::new();
        for (w, ci, ai) in scored
            .into_iter()
            .take_while(|(w, _, _)| *w >= floor)
            .take(self.options.max_components)
        {
            let mut c = self.components[ci].clone();
            for ((_, o), class) in new.iter().zip(&candidates[ai]) {
                c.classes.insert(*o, *class);
                c.ln_own += self.ln_class_prior[*class];
            }
            c.ln_weight = w;
            out.push(c);
        }
        self.components = out;
        Ok(())
    }

    /// A newly known object: its block and pose prior in every component, at
    /// `point` or where the measurement `z` from the current pose puts it.
    fn add_object(&mut self, object: u32, point: Option<Pose2>, z: Option<&Pose2>) -> Result<()> {
        let (mean, cov) = &self.models.object_prior;
        let robot = Key::Robot(self.step + 1);
        for c in self.components.iter_mut() {
            let at = match (point, z) {
                (Some(p), _) => p,
                (None, Some(z)) => self.models.predict(&c.own.pose(robot)?, z),
                (None, None) => *mean,
            };
            c.own.add_block(Key::Object(object), at)?;
            c.own.add_prior(Key::Object(object), mean, cov)?;
        }
        self.objects.insert(object);
        Ok(())
    }

    /// ln w = ln own + Σ ln φ of the held slots (distributed), normalised
    /// and pruned.
    fn reweigh(&mut self, report: &mut StepReport) -> Result<()> {
        for c in self.components.iter_mut() {
            c.ln_weight = c.ln_own + external_ln_phi(&self.held, self.fusion, &c.classes);
        }
        let pruned = normalise_and_prune(
            &mut self.components,
            self.options.prune_ratio,
            self.options.max_components,
            self.step + 1,
        )?;
        report.pruned += pruned.dropped;
        report.capped |= pruned.capped;
        for c in self.components.iter_mut() {
            c.ln_own = c.ln_weight - external_ln_phi(&self.held, self.fusion, &c.classes);
        }
        Ok(())
    }

    /// Moves every own part's point to the mean of the full belief.
    fn recenter(&mut self) -> Result<()> {
        for c in self.components.iter_mut() {
            let mean = total(c, &self.held, self.fusion)?.mean()?;
            c.own.move_to(&mean)?;
        }
        Ok(())
    }

    /// (b): x_{k+1} from the odometry, x_k integrated out of the own part.
    fn propagate(&mut self, odometry: &Pose2) -> Result<()> {
        let (prev, next) = (Key::Robot(self.step), Key::Robot(self.step + 1));
        for c in self.components.iter_mut() {
            let at = self.models.predict(&c.own.pose(prev)?, odometry);
            c.own.add_block(next, at)?;
            let factor = self
                .models
                .between(prev, next, *odometry, self.models.motion_sigmas);
            let lin = factor.linearize(&c.own.values())?;
            c.own.add_linearized(factor.keys(), &lin)?;
            c.own.marginalize(prev)?;
        }
        Ok(())
    }

    /// (d): an object the components hold no class for is split over the M
    /// classes, each with its prior.
    fn split_classes(&mut self, object: u32) {
        let mut out = Vec::with_capacity(self.components.len());
        for c in self.components.drain(..) {
            if c.classes.contains_key(&object) {
                out.push(c);
                continue;
            }
            for (class, ln_p) in self.ln_class_prior.iter().enumerate() {
                let mut s = c.clone();
                s.classes.insert(object, class);
                s.ln_own += ln_p;
                out.push(s);
            }
        }
        self.components = out;
    }

    /// ln ∫ P(z^sem | c, ψ) N(ψ) dψ under each component's current
    /// marginal of (x_k, x^o), added to its own weight (4.27).
    fn weigh_semantic(&mut self, robot: Key, obs: &Observation) -> Result<()> {
        let object = Key::Object(obs.object);
        for c in self.components.iter_mut() {
            let t = total(c, &self.held, self.fusion)?;
            let (mean, joint) = t.mean_and_covariance(&[robot, object])?;
            let pose = |k: Key| -> Result<Pose2> {
                t.index(k)
                    .map(|i| mean[i])
                    .ok_or_else(|| Error::invalid("belief", format!("no {k}")))
            };
            let (psi, variance) = psi_marginal(&pose(robot)?, &pose(object)?, &joint);
            let class = c.classes.get(&obs.object).copied().ok_or_else(|| {
                Error::invalid("belief", format!("object {} has no class", obs.object))
            })?;
            c.ln_own += ln_semantic_evidence(
                self.models.semantic.as_ref(),
                class,
                &obs.semantic,
                psi,
                variance,
                self.options.psi_nodes,
            )?;
        }
        Ok(())
    }

    /// The slot of this belief for its robot's stack (4.30): per
    /// realization, the marginal over the objects with the priors divided
    /// out (ξ) and ln φ = ln w − ln P(C).
    pub fn slot(&self) -> Result<Slot> {
        let objects: Vec<u32> = self.objects.iter().copied().collect();
        let keys: Vec<Key> = objects.iter().map(|o| Key::Object(*o)).collect();
        let (mean, cov) = &self.models.object_prior;
        let mut realizations = Vec::with_capacity(self.components.len());
        for c in &self.components {
            let mut xi = total(c, &self.held, self.fusion)?.marginal(&keys)?;
            for k in &keys {
                xi.remove_prior(*k, mean, cov)?;
            }
            let classes: Vec<usize> = objects
                .iter()
                .map(|o| c.classes.get(o).copied().unwrap_or(0))
                .collect();
            let ln_prior: f64 = classes.iter().map(|k| self.ln_class_prior[*k]).sum();
            realizations.push(SlotRealization {
                classes,
                ln_phi: c.ln_weight - ln_prior,
                xi,
            });
        }
        Ok(Slot {
            robot: self.robot,
            stamp: self.step,
            objects,
            realizations,
        })
    }

    /// P(c_o = i | H) per class i (uniform prior for an object not known).
    pub fn class_marginal(&self, object: u32) -> Vec<f64> {
        let m = self.ln_class_prior.len();
        if !self.objects.contains(&object) {
            return self.ln_class_prior.iter().map(|l| l.exp()).collect();
        }
        let mut p = vec![0.0; m];
        for c in &self.components {
            if let Some(&k) = c.classes.get(&object) {
                p[k] += c.ln_weight.exp();
            }
        }
        p
    }

    /// Per realization (heaviest first): its weight and every block's mean
    /// and marginal covariance (the robot's current pose is
    /// `Key::Robot(step)`).
    pub fn estimates(&self) -> Result<Vec<RealizationEstimate>> {
        self.components
            .iter()
            .map(|c| {
                Ok(RealizationEstimate {
                    weight: c.ln_weight.exp(),
                    classes: c.classes.clone(),
                    poses: total(c, &self.held, self.fusion)?
                        .block_marginals()?
                        .into_iter()
                        .map(|(k, p, cov)| (k, (p, cov)))
                        .collect(),
                })
            })
            .collect()
    }

    /// The information matrix and mean of the heaviest realization's full
    /// belief (for tests and recordings): keys, Λ, mean.
    pub fn heaviest(&self) -> Result<(Vec<Key>, DMatrix<f64>, Vec<Pose2>)> {
        let c = &self.components[0];
        let t = total(c, &self.held, self.fusion)?;
        Ok((t.keys().to_vec(), t.info().clone(), t.mean()?))
    }

    /// Every realization: its weight and classes (heaviest first).
    pub fn realizations(&self) -> Vec<(f64, BTreeMap<u32, usize>)> {
        self.components
            .iter()
            .map(|c| (c.ln_weight.exp(), c.classes.clone()))
            .collect()
    }
}

/// Σ ln φ of the held slots for `classes` (distributed only: double counting
/// keeps them in the own part).
fn external_ln_phi(
    held: &BTreeMap<u32, HeldSlot>,
    fusion: Fusion,
    classes: &BTreeMap<u32, usize>,
) -> f64 {
    if fusion != Fusion::Distributed {
        return 0.0;
    }
    held.values().map(|h| h.lookup(classes).1).sum()
}

/// The full belief of a component: its own part times the held slots' ξ
/// (distributed only), about the own part's point.
fn total(c: &Component, held: &BTreeMap<u32, HeldSlot>, fusion: Fusion) -> Result<PoseInformation> {
    let mut t = c.own.clone();
    if fusion == Fusion::Distributed {
        for h in held.values() {
            t.absorb(&h.lookup(&c.classes).0.xi, 1.0)?;
        }
    }
    Ok(t)
}

/// The iterated update of one component by `factors`: Gauss–Newton on the
/// full belief (prior) times the factors, the factors' final linearisation
/// added to the own part; returns it with the Laplace evidence
/// ln ∫ Π f · b ≈ −½‖r̂‖² − ½(δ̂ − m)ᵀΛ(δ̂ − m) + ½ ln|Λ| − ½ ln|Λ + JᵀJ|
/// (exact for linear factors; the factors' normalisers dropped).
fn update(
    c: &Component,
    held: &BTreeMap<u32, HeldSlot>,
    fusion: Fusion,
    factors: &[&dyn Factor],
    iterations: usize,
) -> Result<(PoseInformation, f64)> {
    let prior = total(c, held, fusion)?;
    if factors.is_empty() {
        return Ok((c.own.clone(), 0.0));
    }
    let mut point = prior.point().to_vec();
    for _ in 0..iterations {
        let mut t = prior.clone();
        t.move_to(&point)?;
        let values = t.values();
        for f in factors {
            t.add_linearized(f.keys(), &f.linearize(&values)?)?;
        }
        let delta = t.offset()?;
        point = t.retracted(&delta);
        if delta.amax() < 1e-10 {
            break;
        }
    }
    let mut at = prior.clone();
    at.move_to(&point)?;
    let values = at.values();
    let mut posterior = at.clone();
    let mut own = c.own.clone();
    own.move_to(&point)?;
    let mut squared = 0.0;
    for f in factors {
        let lin = f.linearize(&values)?;
        squared += lin.residual.norm_squared();
        posterior.add_linearized(f.keys(), &lin)?;
        own.add_linearized(f.keys(), &lin)?;
    }
    let zero = DVector::zeros(at.dim());
    let ln_evidence =
        -0.5 * squared - at.half_mahalanobis(&zero)? + 0.5 * (at.ln_det()? - posterior.ln_det()?);
    Ok((own, ln_evidence))
}
