//! One robot of Ch. 4: its local belief (whose marginal is its own slot),
//! its distributed belief and the double-counting baseline, and its stack.
//! A step follows Table A.1: the stack received at the end of step k − 1
//! (stamps k − 1 from direct contacts, older when relayed) is fused at step
//! k, and the robot then sends its stack with its own slot stamped k.

use super::belief::{
    DistributedOptions, Fusion, MultiRobotBelief, RobotModels, RobotStep, StepReport,
};
use super::stack::Stack;
use crate::math::geometry::Pose2;
use crate::Result;
use nalgebra::DMatrix;
use std::sync::Arc;

/// The three beliefs of one robot, side by side on the same data, and its stack.
#[derive(Clone)]
pub struct RobotBeliefs {
    id: u32,
    beliefs: Vec<MultiRobotBelief>,
    stack: Stack,
}

impl RobotBeliefs {
    /// One belief per fusion in `fusions` (the local one is always kept: it
    /// makes the robot's slot).
    pub fn new(
        id: u32,
        fusions: &[Fusion],
        models: Arc<RobotModels>,
        robot_prior: (Pose2, DMatrix<f64>),
        options: DistributedOptions,
    ) -> Result<Self> {
        let mut all = vec![Fusion::Local];
        all.extend(fusions.iter().filter(|f| **f != Fusion::Local));
        let beliefs = all
            .into_iter()
            .map(|f| MultiRobotBelief::new(id, f, models.clone(), robot_prior.clone(), options))
            .collect::<Result<_>>()?;
        Ok(Self {
            id,
            beliefs,
            stack: Stack::new(),
        })
    }

    pub fn id(&self) -> u32 {
        self.id
    }

    /// The beliefs, the local one first.
    pub fn beliefs(&self) -> &[MultiRobotBelief] {
        &self.beliefs
    }

    pub fn belief(&self, fusion: Fusion) -> Option<&MultiRobotBelief> {
        self.beliefs.iter().find(|b| b.fusion() == fusion)
    }

    /// The stack this robot sends.
    pub fn stack(&self) -> &Stack {
        &self.stack
    }

    /// Keeps the newer slots of a received stack, never one for this
    /// robot (its own slot is its local belief); returns how many were taken.
    pub fn receive(&mut self, stack: &Stack) -> usize {
        self.stack.merge_except(stack, self.id)
    }

    /// One step: the local belief, the robot's own slot, then the beliefs
    /// that fuse the stack. Reports in the order of [`RobotBeliefs::beliefs`].
    pub fn step(&mut self, step: &RobotStep) -> Result<Vec<StepReport>> {
        let mut reports = Vec::with_capacity(self.beliefs.len());
        let empty = Stack::new();
        reports.push(self.beliefs[0].step(step, &empty)?);
        self.stack.set(self.beliefs[0].slot()?);
        for b in self.beliefs.iter_mut().skip(1) {
            reports.push(b.step(step, &self.stack)?);
        }
        Ok(reports)
    }
}
