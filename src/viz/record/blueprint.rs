//! The recording's layout (Rerun blueprint).

use crate::io::measurement_log::MeasurementHeader;
use rerun::blueprint::{
    BarChartView, Blueprint, ContainerLike, Grid, Horizontal, Spatial2DView, Tabs, TextLogView,
    TimeSeriesView, Vertical,
};

/// The contents of a time-series view: `metrics/<method>/<name>` of every method.
fn metric(methods: &[String], name: &str) -> Vec<String> {
    methods
        .iter()
        .map(|m| format!("+ /metrics/{m}/{name}"))
        .collect()
}

/// The layout both recordings share: the map beside `side` (3 : 2), above
/// the per-method `tabs` (3 : 1), the side panels collapsed.
fn map_layout(side: Vec<ContainerLike>, tabs: Vec<ContainerLike>) -> Blueprint {
    Blueprint::new(
        Vertical::new([
            Horizontal::new([
                // Origin at the root, so that the flip logged at `world`
                // applies.
                Spatial2DView::new("map")
                    .with_origin("/")
                    .with_contents(["+ /world/**"])
                    .into(),
                Vertical::new(side).into(),
            ])
            .with_column_shares([3.0, 2.0])
            .into(),
            Tabs::new(tabs).into(),
        ])
        .with_row_shares([3.0, 1.0]),
    )
    .with_blueprint_panel(rerun::blueprint::BlueprintPanel::from_state(
        rerun::blueprint::components::PanelState::Collapsed,
    ))
    .with_selection_panel(rerun::blueprint::SelectionPanel::from_state(
        rerun::blueprint::components::PanelState::Collapsed,
    ))
}

/// The viewer layout: the map beside the metrics and the events, and one
/// tab per method with every object's E(λ) bars.
pub(super) fn blueprint(header: &MeasurementHeader, methods: &[String]) -> Blueprint {
    let objects: Vec<u32> = header.prior.objects.iter().map(|o| o.id).collect();
    let bars: Vec<ContainerLike> = methods
        .iter()
        .map(|m| {
            Grid::new(
                objects
                    .iter()
                    .map(|id| {
                        BarChartView::new(format!("{m}: object {id}, E(λ)"))
                            .with_origin(format!("classification/{m}/objects/{id}/expected_lambda"))
                            .into()
                    })
                    .collect::<Vec<ContainerLike>>(),
            )
            .with_name(format!("{m}: E(λ)"))
            .into()
        })
        .collect();
    map_layout(
        vec![
            TimeSeriesView::new("MSDE")
                .with_contents(metric(methods, "msde"))
                .into(),
            TimeSeriesView::new("ΣH(λ)")
                .with_contents(metric(methods, "entropy_sum"))
                .into(),
            TextLogView::new("events").with_origin("events").into(),
        ],
        bars,
    )
}

/// The layout of a DA study's recording: the map (every method's
/// components, the objects, the true pose) beside H(w) and the number of
/// components, and one tab per method with its DA marginal.
pub(super) fn da_blueprint(methods: &[String]) -> Blueprint {
    let bars: Vec<ContainerLike> = methods
        .iter()
        .map(|m| {
            BarChartView::new(format!("{m}: P(β_1:k | H_k), heaviest first"))
                .with_origin(format!("da/{m}/marginal"))
                .into()
        })
        .collect();
    map_layout(
        vec![
            TimeSeriesView::new("H(w) of the DA marginal")
                .with_contents(metric(methods, "da_entropy"))
                .into(),
            TimeSeriesView::new("components")
                .with_contents(metric(methods, "components"))
                .into(),
        ],
        bars,
    )
}
