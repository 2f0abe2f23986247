//! JLP inference over a measurement log (thesis Sec. 3.C): robot poses,
//! object poses and a chain of l-λ nodes per object, linked by JLP factors
//! (6.49), in the smoothing form (6.50) or the latest form (6.51).

use crate::beliefs::jlp::{pairwise_information_gap, JlpFactor};
use crate::graph::belief::GaussianBelief;
use crate::graph::factors::{GaussianPrior, RelativePose};
use crate::graph::{FactorGraph, Key, Solver, Value, Values};
use crate::io::measurement_log::{MeasurementHeader, MeasurementLog, Step};
use crate::io::posterior_log::{ObjectPosterior, PosePosterior, PosteriorStep};
use crate::math::geometry::{relative_pose, Pose2, Viewpoint};
use crate::math::simplex::cloud::cloud_statistics;
use crate::math::simplex::lg::{Accuracy, LogisticGaussian};
use crate::models::ClassifierUncertaintyModel;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;
use std::sync::Arc;

use crate::beliefs::report::{msde_of, pose_cov, rows};

/// Which variables JLP's belief keeps: the one definition of the form, in
/// configs (`form = "latest"`) and on the command line (`--form latest`).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum BeliefForm {
    // (Plain comments below: clap would print doc comments as the values'
    // help.)
    // (6.50): every robot pose and every l-λ node stays in the graph.
    #[default]
    Smoothing,
    // (6.51): only the latest l-λ of each object (and the current robot
    // pose, with all object poses) stays; after every step the older nodes
    // are marginalised out. The step's solve is bounded by what it observes;
    // the linearisation of what was marginalised is frozen.
    Latest,
}

/// Options of JLP inference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JlpOptions {
    /// ε of the JLP factor's covariance Φ Σ(lγ) Φᵀ + εI.
    pub epsilon: f64,
    pub form: BeliefForm,
    /// Accuracy of the reported E(λ) and H(λ) (each carries its error
    /// estimate into the posterior log).
    pub accuracy: Accuracy,
}

impl Default for JlpOptions {
    fn default() -> Self {
        Self {
            epsilon: 1e-9,
            form: BeliefForm::Smoothing,
            accuracy: Accuracy::REPORTING,
        }
    }
}

/// Where JLP keeps its belief: the two forms behind one interface, so the
/// step loop below is written once.
trait JlpBelief {
    fn values(&self) -> &Values;
    /// A variable with an independent Gaussian prior.
    fn add_prior(&mut self, key: Key, value: Value, cov: &DMatrix<f64>) -> Result<()>;
    /// One step: new factors and variables; `old` names what the latest
    /// form marginalises (the previous robot pose and replaced l-λ nodes).
    /// Returns whether the solve converged ([`crate::graph::SolveReport::converged`]).
    fn update(&mut self, factors: FactorGraph, new: Values, old: &[Key]) -> Result<bool>;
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
    fn update(&mut self, factors: FactorGraph, new: Values, _old: &[Key]) -> Result<bool> {
        self.graph.extend(factors);
        self.values.extend(new);
        Ok(self
            .solver
            .optimize(&self.graph, &mut self.values)?
            .converged)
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
    fn update(&mut self, factors: FactorGraph, new: Values, old: &[Key]) -> Result<bool> {
        Ok(self
            .belief
            .update(factors, new, old, &mut self.solver)?
            .report
            .converged)
    }
    fn marginals(&mut self, keys: &[Key]) -> Result<Vec<DMatrix<f64>>> {
        keys.iter().map(|k| self.belief.marginal(*k)).collect()
    }
    fn gaussian(&self) -> Option<&GaussianBelief> {
        Some(&self.belief)
    }
}

/// JLP inference one step at a time (the closed loop of planning feeds it
/// as it goes; [`infer_jlp`] runs a whole log).
pub struct JlpInference {
    model: Arc<dyn ClassifierUncertaintyModel>,
    truth: BTreeMap<u32, usize>,
    options: JlpOptions,
    noise: crate::io::measurement_log::Noise,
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
        // Steps are 1, 2, … (checked by the log); a caller's other number
        // is an error, not a wrapped key.
        let k = u32::try_from(step.step)
            .ok()
            .filter(|k| *k >= 1)
            .ok_or_else(|| {
                Error::invalid(
                    "step",
                    format!(
                        "{}: expected a step number from 1 to {}",
                        step.step,
                        u32::MAX
                    ),
                )
            })?;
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
                .map_err(|e| e.context(format!("step {}: object {}", step.step, obs.object)))?;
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
        let converged = self.belief.update(factors, new, &old)?;
        let values = self.belief.values();
        // The monitor, at the viewpoints of the estimate.
        let robot = values.pose(Key::Robot(k))?;
        let mut gap: f64 = 0.0;
        for obs in &step.observations {
            let vp = Viewpoint::from_relative_pose(
                &relative_pose(&values.pose(Key::Object(obs.object))?, &robot),
                0.0,
            );
            gap = gap.max(pairwise_information_gap(self.model.as_ref(), &vp)?);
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
                .map_err(|e| e.context(format!("step {}: object {id}", step.step)))?;
            let expected = lg.expected_lambda(self.options.accuracy).value;
            let entropy = lg.entropy(self.options.accuracy);
            objects.push(ObjectPosterior {
                id,
                msde: msde_of(&self.truth, id, &expected)?,
                entropy: entropy.value,
                entropy_error: Some(entropy.error),
                entropy_met: Some(entropy.met),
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
            solver_unconverged: (!converged).then_some(true),
        })
    }
}

/// Runs JLP over the whole log and returns one posterior line per step.
pub fn infer_jlp(log: &MeasurementLog, options: &JlpOptions) -> Result<Vec<PosteriorStep>> {
    log.validate()?;
    let mut inference = JlpInference::new(&log.header, options)?;
    log.steps.iter().map(|s| inference.step(s)).collect()
}
