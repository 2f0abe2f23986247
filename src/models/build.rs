//! The one factory of classifier uncertainty models: the model a spec names.

use super::analytic::{SimEqualCov, SimMClass, SimUnequalCov};
use super::learned::LearnedModel;
use super::{ClassifierModelSpec, ClassifierUncertaintyModel, ANALYTIC_MODELS};
use crate::{Error, Result};

impl ClassifierModelSpec {
    /// Builds the model and checks that it has `m` classes (the length of
    /// the class list beside it); `field` names the spec in errors.
    pub fn build_for(&self, m: usize, field: &str) -> Result<Box<dyn ClassifierUncertaintyModel>> {
        let model = self.build()?;
        if model.num_classes() != m {
            return Err(Error::invalid(
                field,
                format!(
                    "the model has {} classes, expected {m} (the length of the class list)",
                    model.num_classes()
                ),
            ));
        }
        Ok(model)
    }

    /// Builds the model this spec names.
    pub fn build(&self) -> Result<Box<dyn ClassifierUncertaintyModel>> {
        match self {
            ClassifierModelSpec::Analytic { name, m } => match (name.as_str(), m) {
                ("sim-equal-cov", None | Some(2)) => Ok(Box::new(SimEqualCov)),
                ("sim-unequal-cov", None | Some(2)) => Ok(Box::new(SimUnequalCov)),
                ("sim-equal-cov" | "sim-unequal-cov", Some(m)) => Err(Error::invalid(
                    "classifier_model.m",
                    format!("model {name} has 2 classes, got m = {m}"),
                )),
                ("sim-mclass", Some(m)) => Ok(Box::new(SimMClass::new(*m)?)),
                ("sim-mclass", None) => Err(Error::invalid(
                    "classifier_model.m",
                    "sim-mclass needs the number of classes m (e.g. m = 3)",
                )),
                _ => Err(Error::invalid(
                    "classifier_model.name",
                    format!("unknown analytic model {name:?}; expected one of {ANALYTIC_MODELS:?}"),
                )),
            },
            ClassifierModelSpec::File { path } => Ok(Box::new(LearnedModel::load(path)?)),
        }
    }
}
