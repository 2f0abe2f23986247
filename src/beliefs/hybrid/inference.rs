//! WEU and MH inference over a measurement log: one hybrid belief fed the
//! cloud's mean logit or one member, or |W| beliefs fed one member each.

use crate::beliefs::hybrid::{HybridBelief, HybridOptions, SemanticObservation};
use crate::beliefs::report::{msde_of, pose_cov, rows};
use crate::io::measurement_log::{MeasurementHeader, MeasurementLog, Step};
use crate::io::posterior_log::{ComponentCount, ObjectPosterior, PosePosterior, PosteriorStep};
use crate::math::geometry::Pose2;
use crate::math::simplex::cloud::{cloud_statistics, particle_entropies};
use crate::math::simplex::lg::{Accuracy, LogisticGaussian};
use crate::math::simplex::logit_into;
use crate::models::ClassifierUncertaintyModel;
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;
use std::sync::Arc;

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

/// WEU or MH inference one step at a time.
pub struct HybridInference {
    method: HybridMethod,
    truth: BTreeMap<u32, usize>,
    noise: crate::io::measurement_log::Noise,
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
                .expected_lambda(Accuracy::REPORTING)
                .value;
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
                        let logit_gamma = match method {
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
                            logit_gamma,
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
            .map_err(|e| e.context(format!("step {}", step.step)))?;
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
                _ => (crate::math::simplex::shannon_entropy(&expected), None, None),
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
                entropy_error: None,
                entropy_met: None,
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
            solver_unconverged: self
                .beliefs
                .iter()
                .any(|h| h.unconverged_last_step())
                .then_some(true),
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
