//! The estimate: variables ([`Key`]) and their values — SE(2) poses,
//! perturbed additively on (x, y, yaw) as [`Pose2::retract`] does, and
//! vectors of R^d (the l-λ nodes).

use crate::math::geometry::Pose2;
use crate::{Error, Result};
use nalgebra::DVector;
use std::collections::BTreeMap;

/// A typed variable key.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
pub enum Key {
    /// The robot pose x_k at step k (0 = the prior).
    Robot(u32),
    /// The pose x^o of an object.
    Object(u32),
    /// The `version`-th l-λ node of an object (0 = its prior l-λ₀).
    Llambda { object: u32, version: u32 },
}

impl std::fmt::Display for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Key::Robot(k) => write!(f, "robot pose x_{k}"),
            Key::Object(o) => write!(f, "pose of object {o}"),
            Key::Llambda { object, version } => write!(f, "l-λ_{version} of object {object}"),
        }
    }
}

/// The value of one variable.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Pose(Pose2),
    Vector(DVector<f64>),
}

impl Value {
    /// Tangent dimension.
    pub fn dim(&self) -> usize {
        match self {
            Value::Pose(_) => 3,
            Value::Vector(v) => v.len(),
        }
    }

    /// Moves the value by `delta` in its tangent space (additive; yaw wrapped).
    pub fn retract(&mut self, delta: &[f64]) {
        match self {
            Value::Pose(p) => *p = p.retract(&[delta[0], delta[1], delta[2]]),
            Value::Vector(v) => v.iter_mut().zip(delta).for_each(|(a, d)| *a += d),
        }
    }
}

/// The estimate: one value per key, iterated in key order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Values {
    pub(super) entries: BTreeMap<Key, Value>,
}

impl Values {
    pub fn new() -> Self {
        Self::default()
    }

    /// Inserts or replaces a value.
    pub fn insert(&mut self, key: Key, value: Value) {
        self.entries.insert(key, value);
    }

    pub fn contains(&self, key: Key) -> bool {
        self.entries.contains_key(&key)
    }

    pub fn get(&self, key: Key) -> Result<&Value> {
        self.entries
            .get(&key)
            .ok_or_else(|| Error::invalid("values", format!("no value for {key}")))
    }

    /// The pose stored at `key`.
    pub fn pose(&self, key: Key) -> Result<Pose2> {
        match self.get(key)? {
            Value::Pose(p) => Ok(*p),
            Value::Vector(_) => Err(Error::invalid("values", format!("{key} is not a pose"))),
        }
    }

    /// The vector stored at `key`.
    pub fn vector(&self, key: Key) -> Result<&DVector<f64>> {
        match self.get(key)? {
            Value::Vector(v) => Ok(v),
            Value::Pose(_) => Err(Error::invalid("values", format!("{key} is not a vector"))),
        }
    }

    pub fn keys(&self) -> impl Iterator<Item = Key> + '_ {
        self.entries.keys().copied()
    }

    /// Inserts every value of `other` (replacing existing ones).
    pub fn extend(&mut self, other: Values) {
        self.entries.extend(other.entries);
    }
}
