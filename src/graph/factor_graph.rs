//! A set of factors and its objective.

use super::{Factor, Values};
use crate::Result;

/// A set of factors.
#[derive(Default)]
pub struct FactorGraph {
    pub(super) factors: Vec<Box<dyn Factor>>,
}

impl FactorGraph {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn add(&mut self, factor: impl Factor + 'static) {
        self.factors.push(Box::new(factor));
    }

    pub fn len(&self) -> usize {
        self.factors.len()
    }

    /// Moves every factor of `other` into this graph.
    pub fn extend(&mut self, other: FactorGraph) {
        self.factors.extend(other.factors);
    }

    pub fn is_empty(&self) -> bool {
        self.factors.is_empty()
    }

    /// ½ Σ ‖r‖², the objective.
    pub fn error(&self, values: &Values) -> Result<f64> {
        let mut e = 0.0;
        for f in &self.factors {
            e += 0.5 * f.residual(values)?.norm_squared();
        }
        Ok(e)
    }
}
