//! `eusbsp evaluate-model`: a model folder against held-out data, with
//! its figure over ψ. The figure is checked against the inputs before any
//! work.

use crate::fs::check_outputs_spare_inputs;
use crate::models::learned::evaluate::{evaluate, Evaluation};
use crate::models::learned::store::{MANIFEST, WEIGHTS};
use crate::models::learned::LearnedModel;
use crate::models::training_set::TrainingSet;
use crate::models::{ClassifierModelSpec, ClassifierUncertaintyModel};
use crate::{Error, Result};
use std::path::PathBuf;

/// What `eusbsp evaluate-model` is asked.
#[derive(Debug, Clone)]
pub struct EvaluateModelRequest {
    pub model: PathBuf,
    /// A training-set CSV (held-out rows).
    pub data: PathBuf,
    /// An analytic model to compare with, by name.
    pub reference: Option<String>,
    /// Default `<model>/model-over-psi.png`.
    pub plot: Option<PathBuf>,
}

/// What `eusbsp evaluate-model` found and wrote.
#[derive(Debug, Clone)]
pub struct EvaluatedModel {
    pub report: Evaluation,
    pub plot: PathBuf,
}

/// Runs the request.
pub fn evaluate_model(request: &EvaluateModelRequest) -> Result<EvaluatedModel> {
    let EvaluateModelRequest {
        model,
        data,
        reference,
        plot,
    } = request;
    let png = plot
        .clone()
        .unwrap_or_else(|| model.join("model-over-psi.png"));
    check_outputs_spare_inputs(
        &[data, &model.join(MANIFEST), &model.join(WEIGHTS)],
        &[("--plot", &png)],
    )?;
    let learned = LearnedModel::load(model)?;
    let bytes = std::fs::read(data).map_err(|e| Error::io(data, e))?;
    crate::fs::note_read(data);
    let set = TrainingSet::read_csv(data)?;
    let reference = match reference {
        Some(name) => Some(
            ClassifierModelSpec::Analytic {
                name: name.clone(),
                m: Some(learned.num_classes()),
            }
            .build()?,
        ),
        None => None,
    };
    let reference = reference.as_deref();
    let report = evaluate(&learned, &set, &bytes, reference).map_err(|e| {
        e.context(format!(
            "evaluating {} on --data {}",
            model.display(),
            data.display()
        ))
    })?;
    let panels = crate::viz::model_plots::model_plots(&learned, &set, reference)?;
    crate::viz::plot::write_png(&png, &panels)?;
    Ok(EvaluatedModel { report, plot: png })
}
