//! Inference from a measurement log. JLP (thesis Sec. 3.C): robot poses,
//! object poses and a chain of l-λ nodes per object, linked by JLP factors
//! (6.49), in one of two forms: the smoothing form (6.50), where every node
//! is kept and the whole graph is re-solved each step from the last
//! estimate, or the latest form (6.51), a Gaussian over the current robot
//! pose, the object poses and each object's latest l-λ, each step
//! re-solving only what it observes ([`GaussianBelief`]).

use crate::classifier_model::ClassifierUncertaintyModel;
use crate::geometry::{relative_pose, Pose2, Viewpoint};
use crate::graph::belief::GaussianBelief;
use crate::graph::factors::{GaussianPrior, RelativePose};
use crate::graph::{FactorGraph, Key, Solver, Value, Values};
use crate::hybrid::{HybridBelief, HybridOptions, SemanticObservation};
use crate::jlp::{covariance_gap, JlpFactor};
use crate::measurement_log::{MeasurementHeader, MeasurementLog, Step};
use crate::posterior_log::{ComponentCount, ObjectPosterior, PosePosterior, PosteriorStep};
use crate::simplex::lg::LogisticGaussian;
use crate::simplex::{logit_into, msde};
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;
use std::sync::Arc;

/// Which variables the belief keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BeliefForm {
    /// (6.50): every robot pose and every l-λ node stays in the graph.
    #[default]
    Smoothing,
    /// (6.51): only the latest l-λ of each object (and the current robot
    /// pose, with all object poses) stays; after every step the older
    /// nodes are marginalised out. The step's solve is bounded by what it
    /// observes; the linearisation of what was marginalised is frozen.
    Latest,
}

/// Options of JLP inference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JlpOptions {
    /// ε of the JLP factor's covariance Φ Σ(lγ) Φᵀ + εI.
    pub epsilon: f64,
    pub form: BeliefForm,
    /// Quadrature budget of the reported E(λ) and H(λ) for m ≥ 3 (see
    /// [`LogisticGaussian::with_node_budget`]). Reporting dominates the step
    /// time for m = 5 at large l-λ variance, where the default LG budget
    /// (2^18) is no more accurate than this one (both are budget-limited).
    pub quadrature_budget: usize,
}

impl Default for JlpOptions {
    fn default() -> Self {
        Self {
            epsilon: 1e-9,
            form: BeliefForm::Smoothing,
            quadrature_budget: 1 << 14,
        }
    }
}

/// E(lγ) and the unbiased Σ(lγ) of a cloud's logits (DESIGN.md).
pub fn cloud_statistics(cloud: &[Vec<f64>]) -> (DVector<f64>, DMatrix<f64>) {
    let d = cloud.first().map_or(0, |p| p.len().saturating_sub(1));
    let n = cloud.len() as f64;
    let mut logits = Vec::with_capacity(cloud.len());
    let mut buf = Vec::new();
    for p in cloud {
        logit_into(p, &mut buf);
        logits.push(DVector::from_column_slice(&buf));
    }
    let mean = logits.iter().fold(DVector::zeros(d), |a, l| a + l) / n;
    let mut cov = DMatrix::zeros(d, d);
    for l in &logits {
        let e = l - &mean;
        cov += &e * e.transpose();
    }
    (mean, cov / (n - 1.0).max(1.0))
}

/// Where JLP keeps its belief: the two forms behind one interface, so the
/// step loop below is written once.
trait JlpBelief {
    fn values(&self) -> &Values;
    /// A variable with an independent Gaussian prior.
    fn add_prior(&mut self, key: Key, value: Value, cov: &DMatrix<f64>) -> Result<()>;
    /// One step: new factors and variables; `old` names what the latest
    /// form marginalises (the previous robot pose and replaced l-λ nodes).
    fn update(&mut self, factors: FactorGraph, new: Values, old: &[Key]) -> Result<()>;
    /// Marginal covariances of `keys`.
    fn marginals(&mut self, keys: &[Key]) -> Result<Vec<DMatrix<f64>>>;
    /// The covariance-form belief of the latest form.
    fn gaussian(&self) -> Option<&GaussianBelief> {
        None
    }
}

/// (6.50): the whole graph, re-solved every step from the last estimate.
#[derive(Default)]
struct Smoothing {
    graph: FactorGraph,
    values: Values,
    solver: Solver,
}

impl JlpBelief for Smoothing {
    fn values(&self) -> &Values {
        &self.values
    }
    fn add_prior(&mut self, key: Key, value: Value, cov: &DMatrix<f64>) -> Result<()> {
        self.graph.add(GaussianPrior::from_covariance(
            vec![key],
            vec![value.clone()],
            cov.clone(),
        )?);
        self.values.insert(key, value);
        Ok(())
    }
    fn update(&mut self, factors: FactorGraph, new: Values, _old: &[Key]) -> Result<()> {
        self.graph.extend(factors);
        self.values.extend(new);
        self.solver.optimize(&self.graph, &mut self.values)?;
        Ok(())
    }
    fn marginals(&mut self, keys: &[Key]) -> Result<Vec<DMatrix<f64>>> {
        self.solver.marginals(&self.graph, &self.values, keys)
    }
}

/// (6.51): a Gaussian over the current robot pose, the object poses and
/// the latest l-λ of each object, each step re-solving only what it
/// observes ([`GaussianBelief`]).
#[derive(Default)]
struct Latest {
    belief: GaussianBelief,
    solver: Solver,
}

impl JlpBelief for Latest {
    fn values(&self) -> &Values {
        self.belief.values()
    }
    fn add_prior(&mut self, key: Key, value: Value, cov: &DMatrix<f64>) -> Result<()> {
        self.belief.add_independent(key, value, cov)
    }
    fn update(&mut self, factors: FactorGraph, new: Values, old: &[Key]) -> Result<()> {
        self.belief.update(factors, new, old, &mut self.solver)?;
        Ok(())
    }
    fn marginals(&mut self, keys: &[Key]) -> Result<Vec<DMatrix<f64>>> {
        keys.iter().map(|k| self.belief.marginal(*k)).collect()
    }
    fn gaussian(&self) -> Option<&GaussianBelief> {
        Some(&self.belief)
    }
}

fn pose_cov(sigmas: [f64; 3]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        3,
        sigmas.iter().map(|s| s * s),
    ))
}

/// MSDE (6.102) of an object whose true class is known.
fn msde_of(truth: &BTreeMap<u32, usize>, id: u32, expected: &[f64]) -> Result<Option<f64>> {
    truth.get(&id).map(|&c| msde(c, expected)).transpose()
}

/// JLP inference one step at a time (the closed loop of planning feeds it
/// as it goes; [`infer_jlp`] runs a whole log).
pub struct JlpInference {
    model: Arc<dyn ClassifierUncertaintyModel>,
    truth: BTreeMap<u32, usize>,
    options: JlpOptions,
    noise: crate::measurement_log::Noise,
    belief: Box<dyn JlpBelief>,
    /// Version of each seen object's latest l-λ node.
    latest: BTreeMap<u32, u32>,
    llambda0: DVector<f64>,
    llambda0_cov: DMatrix<f64>,
}

impl JlpInference {
    /// The belief before the first step: the header's priors.
    pub fn new(header: &MeasurementHeader, options: &JlpOptions) -> Result<Self> {
        let m = header.classes.len();
        let model: Arc<dyn ClassifierUncertaintyModel> =
            Arc::from(header.classifier_model.build_for(m, "classifier_model")?);
        let mut belief: Box<dyn JlpBelief> = match options.form {
            BeliefForm::Smoothing => Box::<Smoothing>::default(),
            BeliefForm::Latest => Box::<Latest>::default(),
        };
        let prior = &header.prior;
        belief.add_prior(
            Key::Robot(0),
            Value::Pose(Pose2::from(prior.robot.mean)),
            &pose_cov(prior.robot.sigmas),
        )?;
        for o in &prior.objects {
            belief.add_prior(
                Key::Object(o.id),
                Value::Pose(Pose2::from(o.mean)),
                &pose_cov(o.sigmas),
            )?;
        }
        Ok(Self {
            model,
            truth: header.true_classes(),
            options: *options,
            noise: header.noise.clone(),
            belief,
            latest: BTreeMap::new(),
            llambda0: DVector::from_vec(prior.llambda.mean.clone()),
            llambda0_cov: DMatrix::from_fn(m - 1, m - 1, |i, j| prior.llambda.cov[i][j]),
        })
    }

    /// The latest-form belief and each seen object's latest l-λ key, for
    /// planning; `None` in the smoothing form.
    pub fn latest_belief(&self) -> Option<(&GaussianBelief, BTreeMap<u32, Key>)> {
        let keys = self
            .latest
            .iter()
            .map(|(&object, &version)| (object, Key::Llambda { object, version }))
            .collect();
        self.belief.gaussian().map(|g| (g, keys))
    }

    /// The classifier uncertainty model of the log.
    pub fn model(&self) -> &Arc<dyn ClassifierUncertaintyModel> {
        &self.model
    }

    /// The prior N(l-λ₀) of an object not yet seen.
    pub fn llambda_prior(&self) -> (&DVector<f64>, &DMatrix<f64>) {
        (&self.llambda0, &self.llambda0_cov)
    }

    /// Consumes one step; returns its posterior line.
    pub fn step(&mut self, step: &Step) -> Result<PosteriorStep> {
        let started = std::time::Instant::now();
        let k = step.step as u32;
        let robot_guess = self
            .belief
            .values()
            .pose(Key::Robot(k - 1))?
            .compose(&Pose2::from(step.odometry));
        let mut factors = FactorGraph::new();
        let mut new = Values::new();
        let mut old = vec![Key::Robot(k - 1)];
        new.insert(Key::Robot(k), Value::Pose(robot_guess));
        factors.add(RelativePose::new(
            Key::Robot(k - 1),
            Key::Robot(k),
            Pose2::from(step.odometry),
            self.noise.motion_sigmas,
        ));
        for obs in &step.observations {
            let object = Key::Object(obs.object);
            factors.add(RelativePose::new(
                Key::Robot(k),
                object,
                Pose2::from(obs.relative_pose),
                self.noise.geometric_sigmas,
            ));
            let version = match self.latest.get(&obs.object) {
                Some(v) => *v,
                None => {
                    self.belief.add_prior(
                        Key::Llambda {
                            object: obs.object,
                            version: 0,
                        },
                        Value::Vector(self.llambda0.clone()),
                        &self.llambda0_cov,
                    )?;
                    0
                }
            };
            let (mean, cov) = cloud_statistics(&obs.gamma);
            let keys = [
                Key::Llambda {
                    object: obs.object,
                    version: version + 1,
                },
                Key::Llambda {
                    object: obs.object,
                    version,
                },
                Key::Robot(k),
                object,
            ];
            let factor = JlpFactor::new(keys, mean, cov, self.model.clone(), self.options.epsilon)
                .map_err(|e| {
                    Error::invalid(
                        format!("step {}: object {}", step.step, obs.object),
                        e.to_string(),
                    )
                })?;
            // Initial guess: the previous l-λ plus the predicted increment.
            let vp = Viewpoint::from_relative_pose(
                &relative_pose(&self.belief.values().pose(object)?, &robot_guess),
                0.0,
            );
            let (increment, _) = factor.increment(&vp)?;
            new.insert(
                keys[0],
                Value::Vector(self.belief.values().vector(keys[1])? + increment),
            );
            factors.add(factor);
            old.push(keys[1]);
            self.latest.insert(obs.object, version + 1);
        }
        self.belief.update(factors, new, &old)?;
        let values = self.belief.values();
        // The monitor, at the viewpoints of the estimate.
        let robot = values.pose(Key::Robot(k))?;
        let mut gap: f64 = 0.0;
        for obs in &step.observations {
            let vp = Viewpoint::from_relative_pose(
                &relative_pose(&values.pose(Key::Object(obs.object))?, &robot),
                0.0,
            );
            gap = gap.max(covariance_gap(self.model.as_ref(), &vp)?);
        }
        let mut keys = vec![Key::Robot(k)];
        keys.extend(
            self.latest
                .iter()
                .map(|(&object, &version)| Key::Llambda { object, version }),
        );
        let means: Vec<DVector<f64>> = keys[1..]
            .iter()
            .map(|k| self.belief.values().vector(*k).cloned())
            .collect::<Result<_>>()?;
        let n = self.latest.len();
        keys.extend(self.latest.keys().map(|&id| Key::Object(id)));
        let poses: Vec<[f64; 3]> = keys[n + 1..]
            .iter()
            .map(|k| values.pose(*k).map(|p| p.to_array()))
            .collect::<Result<_>>()?;
        let marginals = self.belief.marginals(&keys)?;
        let mut objects = Vec::with_capacity(n);
        for ((((&id, mean), cov), pose), pose_cov) in self
            .latest
            .keys()
            .zip(means)
            .zip(&marginals[1..=n])
            .zip(poses)
            .zip(&marginals[n + 1..])
        {
            let lg = LogisticGaussian::new(mean.iter().copied().collect(), cov.clone())
                .map_err(|e| {
                    Error::invalid(format!("step {}: object {id}", step.step), e.to_string())
                })?
                .with_node_budget(self.options.quadrature_budget);
            let expected = lg.expected_lambda();
            objects.push(ObjectPosterior {
                id,
                msde: msde_of(&self.truth, id, &expected)?,
                entropy: lg.entropy(),
                expected_lambda: expected,
                mean_llambda: Some(mean.iter().copied().collect()),
                cov_llambda: Some(rows(cov)),
                lambda_samples: None,
                entropy_dirichlet: None,
                pose: Some(PosePosterior {
                    mean: pose,
                    cov: rows(pose_cov),
                }),
            });
        }
        Ok(PosteriorStep {
            step: step.step,
            method: "jlp".into(),
            step_seconds: started.elapsed().as_secs_f64(),
            robot: PosePosterior {
                mean: self.belief.values().pose(Key::Robot(k))?.to_array(),
                cov: rows(&marginals[0]),
            },
            objects,
            jlp_gap: Some(gap),
            components: None,
        })
    }
}

/// Runs JLP over the whole log and returns one posterior line per step.
pub fn infer_jlp(log: &MeasurementLog, options: &JlpOptions) -> Result<Vec<PosteriorStep>> {
    log.validate()?;
    let mut inference = JlpInference::new(&log.header, options)?;
    log.steps.iter().map(|s| inference.step(s)).collect()
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| m.row(i).iter().copied().collect())
        .collect()
}

/// A per-object table of the last step: true class, E(λ) of the true class,
/// its σ (from Cov(λ) when available), H(λ) and MSDE.
pub fn summary_table(log: &MeasurementLog, posterior: &[PosteriorStep]) -> String {
    use std::fmt::Write;
    let truth = log.header.true_classes();
    let mut s = String::new();
    let Some(last) = posterior.last() else {
        return "no steps\n".into();
    };
    let _ = writeln!(s, "step {} ({}):", last.step, last.method);
    let _ = writeln!(
        s,
        "{:>6}  {:<16} {:>10} {:>8} {:>10} {:>8}",
        "object", "true class", "E(λ_true)", "σ", "H(λ)", "MSDE"
    );
    for o in &last.objects {
        let (class, e, sigma) = match truth.get(&o.id) {
            Some(&c) => {
                let sigma = match (&o.mean_llambda, &o.cov_llambda) {
                    (Some(mean), Some(cov)) => LogisticGaussian::from_rows(mean.clone(), cov)
                        .map(|lg| lg.moments().1[(c, c)].max(0.0).sqrt())
                        .unwrap_or(f64::NAN),
                    _ => f64::NAN,
                };
                (
                    log.header.classes.get(c).cloned().unwrap_or_default(),
                    o.expected_lambda[c],
                    sigma,
                )
            }
            None => ("?".into(), f64::NAN, f64::NAN),
        };
        let msde = o.msde.map_or("-".to_string(), |v| format!("{v:.4}"));
        let _ = writeln!(
            s,
            "{:>6}  {:<16} {:>10.4} {:>8.4} {:>10.4} {:>8}",
            o.id, class, e, sigma, o.entropy, msde
        );
    }
    s
}

/// The hybrid-belief methods (Sec. 3.A–B).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HybridMethod {
    /// WEU fed the logit-space mean of each cloud (what a deterministic
    /// forward pass approximates).
    Weu,
    /// WEU fed one member of each cloud, the same index `member` at every
    /// step (one stochastic forward pass).
    WeuSingle { member: usize },
    /// Multi-Hybrid: `beliefs` hybrid beliefs, belief w fed member w of
    /// every cloud; b[λ] is the set of their class marginals (6.28).
    Mh { beliefs: usize },
}

impl HybridMethod {
    /// The method's name in posterior logs and results.
    pub fn name(&self) -> String {
        match self {
            HybridMethod::Weu => "weu".into(),
            HybridMethod::WeuSingle { member: 0 } => "weu-single".into(),
            HybridMethod::WeuSingle { member } => format!("weu-single-{member}"),
            HybridMethod::Mh { beliefs } => format!("mh-{beliefs}"),
        }
    }
}

/// Floor on a class probability before a logit or a Dirichlet fit: pruning
/// makes class marginals exactly 0 or 1.
const FIT_FLOOR: f64 = 1e-12;

/// MH's particles floored at [`FIT_FLOOR`] and renormalised.
fn floored(particles: &[Vec<f64>]) -> Vec<Vec<f64>> {
    particles
        .iter()
        .map(|p| {
            let q: Vec<f64> = p.iter().map(|v| v.max(FIT_FLOOR)).collect();
            let total: f64 = q.iter().sum();
            q.into_iter().map(|v| v / total).collect()
        })
        .collect()
}

/// The logistic-Gaussian fitted to MH's particles (logit mean and
/// covariance). When the particles agree (pruning makes that common) the
/// fit is degenerate: its entropy then reflects [`FIT_FLOOR`] and the small
/// ridge, not data — very negative values mean "no spread" rather than a
/// precise number.
pub(crate) fn particle_lg_fit(particles: &[Vec<f64>]) -> Result<LogisticGaussian> {
    let (mean, mut cov) = cloud_statistics(&floored(particles));
    // Identical particles have no spread: a small ridge keeps the LG proper.
    for i in 0..cov.nrows() {
        cov[(i, i)] += 1e-9;
    }
    LogisticGaussian::new(mean.iter().copied().collect(), cov)
}

/// H(λ) of a logistic-Gaussian and of a Dirichlet fitted to MH's particles
/// (both degenerate when the particles agree, see [`particle_lg_fit`]).
fn particle_entropies(particles: &[Vec<f64>]) -> Result<(f64, f64)> {
    let lg = particle_lg_fit(particles)?;
    let dirichlet = crate::simplex::dirichlet::Dirichlet::fit_mle(
        &floored(particles),
        &crate::simplex::dirichlet::FitOptions::default(),
    )?;
    Ok((lg.entropy(), dirichlet.dirichlet.entropy()))
}

/// WEU or MH inference one step at a time.
pub struct HybridInference {
    method: HybridMethod,
    truth: BTreeMap<u32, usize>,
    noise: crate::measurement_log::Noise,
    m: usize,
    /// One hybrid belief (WEU) or one per weight realization (MH).
    beliefs: Vec<HybridBelief>,
}

impl HybridInference {
    /// The beliefs before the first step: the header's priors, with the
    /// class prior P(c) = E(λ) under l-λ₀ (as JLP starts from).
    pub fn new(
        header: &MeasurementHeader,
        method: HybridMethod,
        options: &HybridOptions,
    ) -> Result<Self> {
        let m = header.classes.len();
        let model: Arc<dyn ClassifierUncertaintyModel> =
            Arc::from(header.classifier_model.build_for(m, "classifier_model")?);
        let beliefs = match method {
            HybridMethod::Mh { beliefs } => beliefs,
            _ => 1,
        };
        if beliefs == 0 {
            return Err(Error::invalid("method", "MH needs at least one belief"));
        }
        let prior = &header.prior;
        let class_prior =
            LogisticGaussian::from_rows(prior.llambda.mean.clone(), &prior.llambda.cov)?
                .expected_lambda();
        let objects: Vec<(u32, Pose2, DMatrix<f64>)> = prior
            .objects
            .iter()
            .map(|o| (o.id, Pose2::from(o.mean), pose_cov(o.sigmas)))
            .collect();
        let initial = HybridBelief::new(
            model,
            &class_prior,
            (Pose2::from(prior.robot.mean), pose_cov(prior.robot.sigmas)),
            &objects,
            *options,
        )?;
        Ok(Self {
            method,
            truth: header.true_classes(),
            noise: header.noise.clone(),
            m,
            beliefs: vec![initial; beliefs],
        })
    }

    /// The hybrid beliefs (one for WEU, |W| for MH).
    pub fn beliefs(&self) -> &[HybridBelief] {
        &self.beliefs
    }

    /// Cloud members the method reads: none for WEU (the mean), member + 1
    /// for WEU-single, |W| for MH.
    pub fn members_needed(&self) -> usize {
        match self.method {
            HybridMethod::Weu => 0,
            HybridMethod::WeuSingle { member } => member + 1,
            HybridMethod::Mh { beliefs } => beliefs,
        }
    }

    /// Consumes one step; returns its posterior line.
    pub fn step(&mut self, step: &Step) -> Result<PosteriorStep> {
        use rayon::prelude::*;
        let started = std::time::Instant::now();
        let method = self.method;
        let needed = self.members_needed();
        if let Some(obs) = step.observations.iter().find(|o| o.gamma.len() < needed) {
            return Err(Error::invalid(
                format!("step {}: object {}", step.step, obs.object),
                format!(
                    "{} needs {needed} cloud members, the cloud has {}",
                    method.name(),
                    obs.gamma.len()
                ),
            ));
        }
        let mut buf = Vec::new();
        // The logit vector each belief is fed, per observation.
        let fed: Vec<Vec<SemanticObservation>> = (0..self.beliefs.len())
            .map(|w| {
                step.observations
                    .iter()
                    .map(|obs| {
                        let llambda_gamma = match method {
                            HybridMethod::Weu => cloud_statistics(&obs.gamma).0,
                            HybridMethod::WeuSingle { member } => {
                                logit_into(&obs.gamma[member], &mut buf);
                                DVector::from_column_slice(&buf)
                            }
                            HybridMethod::Mh { .. } => {
                                logit_into(&obs.gamma[w], &mut buf);
                                DVector::from_column_slice(&buf)
                            }
                        };
                        SemanticObservation {
                            object: obs.object,
                            relative_pose: Pose2::from(obs.relative_pose),
                            llambda_gamma,
                        }
                    })
                    .collect()
            })
            .collect();
        let odometry = Pose2::from(step.odometry);
        let noise = &self.noise;
        self.beliefs
            .par_iter_mut()
            .zip(&fed)
            .map(|(hybrid, observations)| {
                hybrid.step(
                    odometry,
                    noise.motion_sigmas,
                    noise.geometric_sigmas,
                    observations,
                )
            })
            .collect::<Result<Vec<()>>>()
            .map_err(|e| Error::invalid(format!("step {}", step.step), e.to_string()))?;
        let mut objects = Vec::new();
        for id in self.beliefs[0].observed() {
            let particles: Vec<Vec<f64>> = self
                .beliefs
                .iter()
                .map(|h| h.class_marginal(id).unwrap_or_default())
                .collect();
            let expected: Vec<f64> = (0..self.m)
                .map(|c| particles.iter().map(|p| p[c]).sum::<f64>() / particles.len() as f64)
                .collect();
            let (entropy, entropy_dirichlet, samples) = match method {
                HybridMethod::Mh { .. } => {
                    let (lg, dir) = particle_entropies(&particles)?;
                    (lg, Some(dir), Some(particles))
                }
                _ => (crate::simplex::shannon_entropy(&expected), None, None),
            };
            objects.push(ObjectPosterior {
                id,
                msde: msde_of(&self.truth, id, &expected)?,
                entropy,
                expected_lambda: expected,
                mean_llambda: None,
                cov_llambda: None,
                lambda_samples: samples,
                entropy_dirichlet,
                pose: self.beliefs[0]
                    .object(id)
                    .ok()
                    .map(|(pose, cov)| PosePosterior {
                        mean: pose.to_array(),
                        cov: rows(&cov),
                    }),
            });
        }
        let (robot, robot_cov) = self.beliefs[0].robot()?;
        Ok(PosteriorStep {
            step: step.step,
            method: method.name(),
            step_seconds: started.elapsed().as_secs_f64(),
            robot: PosePosterior {
                mean: robot.to_array(),
                cov: rows(&robot_cov),
            },
            objects,
            jlp_gap: None,
            components: Some(ComponentCount {
                kept: self.beliefs.iter().map(|h| h.num_components()).sum(),
                pruned: self.beliefs.iter().map(|h| h.pruned_last_step()).sum(),
            }),
        })
    }
}

/// Runs WEU or MH over the whole log; one posterior line per step.
pub fn infer_hybrid(
    log: &MeasurementLog,
    method: HybridMethod,
    options: &HybridOptions,
) -> Result<Vec<PosteriorStep>> {
    log.validate()?;
    let mut inference = HybridInference::new(&log.header, method, options)?;
    let cloud_size = log.cloud_size().unwrap_or(0);
    if cloud_size > 0 && inference.members_needed() > cloud_size {
        return Err(Error::invalid(
            "method",
            format!(
                "{} needs {} cloud members, the log's clouds have {cloud_size}",
                method.name(),
                inference.members_needed()
            ),
        ));
    }
    log.steps.iter().map(|s| inference.step(s)).collect()
}
