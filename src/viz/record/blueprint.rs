//! The recording's layout (Rerun blueprint).

use crate::io::measurement_log::MeasurementHeader;

/// The viewer layout: the map beside the metrics and the events, and one
/// tab per method with every object's E(λ) bars.
pub(super) fn blueprint(
    header: &MeasurementHeader,
    methods: &[String],
) -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{
        BarChartView, Blueprint, ContainerLike, Grid, Horizontal, Spatial2DView, Tabs, TextLogView,
        TimeSeriesView, Vertical,
    };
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
    let metric = |name: &str| -> Vec<String> {
        methods
            .iter()
            .map(|m| format!("+ /metrics/{m}/{name}"))
            .collect()
    };
    Blueprint::new(
        Vertical::new([
            Horizontal::new([
                // Origin at the root, so that the flip logged at `world`
                // applies.
                Spatial2DView::new("map")
                    .with_origin("/")
                    .with_contents(["+ /world/**"])
                    .into(),
                Vertical::new([
                    TimeSeriesView::new("MSDE")
                        .with_contents(metric("msde"))
                        .into(),
                    TimeSeriesView::new("ΣH(λ)")
                        .with_contents(metric("entropy_sum"))
                        .into(),
                    TextLogView::new("events").with_origin("events").into(),
                ])
                .into(),
            ])
            .with_column_shares([3.0, 2.0])
            .into(),
            Tabs::new(bars).into(),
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

/// The layout of a DA study's recording: the map (every method's
/// components, the objects, the true pose) beside H(w) and the number of
/// components, and one tab per method with its DA marginal.
pub(super) fn da_blueprint(methods: &[String]) -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{
        BarChartView, Blueprint, ContainerLike, Horizontal, Spatial2DView, Tabs, TimeSeriesView,
        Vertical,
    };
    let metric = |name: &str| -> Vec<String> {
        methods
            .iter()
            .map(|m| format!("+ /metrics/{m}/{name}"))
            .collect()
    };
    let bars: Vec<ContainerLike> = methods
        .iter()
        .map(|m| {
            BarChartView::new(format!("{m}: P(β_1:k | H_k), heaviest first"))
                .with_origin(format!("da/{m}/marginal"))
                .into()
        })
        .collect();
    Blueprint::new(
        Vertical::new([
            Horizontal::new([
                // Origin at the root, so that the flip logged at `world` applies.
                Spatial2DView::new("map")
                    .with_origin("/")
                    .with_contents(["+ /world/**"])
                    .into(),
                Vertical::new([
                    TimeSeriesView::new("H(w) of the DA marginal")
                        .with_contents(metric("da_entropy"))
                        .into(),
                    TimeSeriesView::new("components")
                        .with_contents(metric("components"))
                        .into(),
                ])
                .into(),
            ])
            .with_column_shares([3.0, 2.0])
            .into(),
            Tabs::new(bars).into(),
        ])
        .with_row_shares([3.0, 1.0]),
    )
}
