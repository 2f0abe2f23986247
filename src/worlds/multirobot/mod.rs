//! Worlds of the multi-robot studies (Ch. 4): several robots, each with its
//! own track, odometry and observations of known identity (DA given), and
//! the truth beside them for scoring and for the contacts (who is within
//! communication range of whom at each step). [`sim`]: the scenario of
//! Sec. 4.3; [`avd`]: the prepared Home_005_1 scene, one replay per robot.

pub mod avd;
pub mod sim;

use crate::beliefs::distributed::{RobotModels, RobotStep};
use crate::math::geometry::Pose2;
use crate::worlds::da::TrueObject;
use nalgebra::DMatrix;

/// One robot of a scenario.
#[derive(Debug, Clone)]
pub struct RobotTrack {
    pub id: u32,
    /// N(x_0) the robot starts with.
    pub prior: (Pose2, DMatrix<f64>),
    /// The true pose at the start (index 0) and after each step.
    pub truth: Vec<Pose2>,
    pub steps: Vec<RobotStep>,
}

/// One run of a multi-robot study.
#[derive(Clone)]
pub struct MultiRobotScenario {
    pub label: String,
    pub classes: Vec<String>,
    pub objects: Vec<TrueObject>,
    pub robots: Vec<RobotTrack>,
    /// Robots within this distance (m, true positions) exchange stacks.
    pub communication_range: f64,
    pub models: RobotModels,
}

impl MultiRobotScenario {
    /// Steps every robot has.
    pub fn num_steps(&self) -> usize {
        self.robots.iter().map(|r| r.steps.len()).min().unwrap_or(0)
    }

    /// Whether robots `a` and `b` (indices) are in range after step `k`.
    pub fn in_contact(&self, a: usize, b: usize, k: usize) -> bool {
        let (Some(p), Some(q)) = (
            self.robots.get(a).and_then(|r| r.truth.get(k)),
            self.robots.get(b).and_then(|r| r.truth.get(k)),
        ) else {
            return false;
        };
        a != b && (p.x - q.x).hypot(p.y - q.y) <= self.communication_range
    }

    /// Every pair (a < b) in range after step `k`.
    pub fn contacts(&self, k: usize) -> Vec<(usize, usize)> {
        let n = self.robots.len();
        (0..n)
            .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
            .filter(|(a, b)| self.in_contact(*a, *b, k))
            .collect()
    }

    /// The robot index of id `id`.
    pub fn index_of(&self, id: u32) -> Option<usize> {
        self.robots.iter().position(|r| r.id == id)
    }
}
