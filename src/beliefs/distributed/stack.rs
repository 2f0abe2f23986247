//! The stack S^r_k of (4.30): one slot per robot r_i known to r, each robot
//! r_i's *local* hybrid belief marginalised over its own poses, with the
//! priors divided out: per class realization C^{r_i} of the objects r_i
//! observed, ξ = P(X^o | C, H^{r_i}) / P(X^o) (information form,
//! Λ_post − Λ_prior, η_post − η_prior) and φ = P(C | H^{r_i}) / P(C), and
//! the slot's time stamp k_i. Robot poses are never in a slot.
//!
//! Merging keeps the newest slot per robot (Sec. 2.C): a stamp orders the
//! data a slot is conditioned on, so no clock is shared between robots.

use super::information::PoseInformation;
use std::collections::BTreeMap;

/// One class realization of a slot.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlotRealization {
    /// The class of every object of the slot, in [`Slot::objects`] order.
    pub classes: Vec<usize>,
    /// ln φ = ln P(C | H^{r_i}) − ln P(C).
    pub ln_phi: f64,
    /// ξ over the slot's objects (keys `Object(o)`), prior divided out.
    pub xi: PoseInformation,
}

/// Robot r_i's slot (4.30).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Slot {
    pub robot: u32,
    /// k_i: the step of r_i's local belief the slot holds.
    pub stamp: u32,
    /// The objects r_i observed, ascending.
    pub objects: Vec<u32>,
    /// The realizations r_i kept, heaviest first (never empty).
    pub realizations: Vec<SlotRealization>,
}

/// A robot's stack: its own slot and the newest slot of every other robot
/// it heard of, directly or relayed.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stack {
    slots: BTreeMap<u32, Slot>,
}

impl Stack {
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets a slot, whatever the stamp of the one it replaces (a robot's
    /// own slot).
    pub fn set(&mut self, slot: Slot) {
        self.slots.insert(slot.robot, slot);
    }

    /// Takes every slot of `other` but robot `except`'s that is newer than
    /// this stack's slot of the same robot (or that this stack lacks);
    /// returns how many.
    pub fn merge_except(&mut self, other: &Stack, except: u32) -> usize {
        let mut taken = 0;
        for (robot, slot) in other.slots.iter().filter(|(r, _)| **r != except) {
            if self.slots.get(robot).is_none_or(|s| s.stamp < slot.stamp) {
                self.slots.insert(*robot, slot.clone());
                taken += 1;
            }
        }
        taken
    }

    pub fn get(&self, robot: u32) -> Option<&Slot> {
        self.slots.get(&robot)
    }

    /// The slots, by robot id.
    pub fn slots(&self) -> impl Iterator<Item = &Slot> {
        self.slots.values()
    }

    /// Robot id → stamp (Table A.1's entries).
    pub fn stamps(&self) -> BTreeMap<u32, u32> {
        self.slots.iter().map(|(r, s)| (*r, s.stamp)).collect()
    }

    /// Every slot's realizations and object count, for sizes and logs.
    pub fn num_realizations(&self) -> usize {
        self.slots.values().map(|s| s.realizations.len()).sum()
    }
}
