//! Plots of a learned classifier uncertainty model against its training set.

use super::plot::{LinePlot, Series};
use crate::math::geometry::Viewpoint;
use crate::models::learned::evaluate::{median_theta, psi_grid};
use crate::models::learned::LearnedModel;
use crate::models::training_set::{TrainingSample, TrainingSet};
use crate::models::ClassifierUncertaintyModel;
use crate::Result;

/// Panels of h_c and Σ_c (diagonal) over ψ at θ = the data's median, one
/// pair per class, with the clouds' statistics as markers and the
/// reference model, when given, as lines.
pub fn model_plots(
    model: &LearnedModel,
    set: &TrainingSet,
    reference: Option<&dyn ClassifierUncertaintyModel>,
) -> Result<Vec<LinePlot>> {
    let theta = median_theta(set);
    let d = set.logit_dim();
    let grid = psi_grid();
    let deg = |psi: f64| psi.to_degrees();
    let mut panels = Vec::new();
    for (c, name) in model.manifest().classes.iter().enumerate() {
        let curve = |m: &dyn ClassifierUncertaintyModel,
                     pick: &dyn Fn(&crate::models::LogitLikelihood) -> f64| {
            grid.iter()
                .map(|&psi| Ok((deg(psi), pick(&m.likelihood(c, &Viewpoint { psi, theta })?))))
                .collect::<Result<Vec<_>>>()
        };
        let rows: Vec<&TrainingSample> = set.samples.iter().filter(|s| s.class == c).collect();
        let mut mean_series = Vec::new();
        let mut cov_series = Vec::new();
        for i in 0..d {
            mean_series.push(Series::markers(
                format!("cloud E(lγ)[{i}]"),
                rows.iter()
                    .map(|s| (deg(s.viewpoint.psi), s.logit_gamma_mean[i]))
                    .collect(),
            ));
            cov_series.push(Series::markers(
                format!("cloud Σ(lγ)[{i},{i}]"),
                rows.iter()
                    .map(|s| (deg(s.viewpoint.psi), s.logit_gamma_cov[(i, i)]))
                    .collect(),
            ));
            mean_series.push(Series::line(
                format!("h[{i}]"),
                curve(model, &|l| l.mean[i])?,
            ));
            cov_series.push(Series::line(
                format!("Σ[{i},{i}]"),
                curve(model, &|l| l.cov[(i, i)])?,
            ));
            if let Some(r) = reference {
                mean_series.push(Series::line(
                    format!("true h[{i}]"),
                    curve(r, &|l| l.mean[i])?,
                ));
                cov_series.push(Series::line(
                    format!("true Σ[{i},{i}]"),
                    curve(r, &|l| l.cov[(i, i)])?,
                ));
            }
        }
        let title = |what: &str| {
            format!(
                "{what} of class {c} ({name}) over ψ, θ = {:.1}°",
                theta.to_degrees()
            )
        };
        panels.push(LinePlot {
            title: title("h_c"),
            x_label: "ψ [°]".into(),
            y_label: "logit".into(),
            series: mean_series,
            y_range: None,
            x_axis: super::plot::XAxis::Real,
        });
        panels.push(LinePlot {
            title: title("Σ_c"),
            x_label: "ψ [°]".into(),
            y_label: "variance".into(),
            series: cov_series,
            y_range: None,
            x_axis: super::plot::XAxis::Real,
        });
    }
    Ok(panels)
}
