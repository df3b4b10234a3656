//! The HTTP API: axum router, OpenAPI document (utoipa, generated from the wire types and
//! handlers), the Swagger UI at `/docs/`, and the server with graceful shutdown.

pub mod accuracy;
pub mod calibrations;
pub mod caller;
pub mod document;
pub mod evaluations;
pub mod gateway;
pub mod handlers;
pub mod history;
pub mod links;
pub mod measurements;
pub mod offer_page;
pub mod offers;
pub mod participants;
pub mod settlements;
pub mod signals;
pub mod weather;
pub mod wire;

use axum::extract::FromRef;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::service::Services;

/// What the JSON API's handlers share: the use cases.
#[derive(Clone)]
pub struct AppState {
    pub services: Services,
    /// Requests per account (the authentication middleware charges them).
    pub account_requests: std::sync::Arc<crate::http::rate_limit::KeyedBuckets>,
    /// Requests per gateway token, which are not charged to the account's.
    pub gateway_requests: std::sync::Arc<crate::http::rate_limit::KeyedBuckets>,
}

/// 201 for a record a `PUT` created, 200 for one it replaced.
fn upserted(created: bool) -> axum::http::StatusCode {
    if created {
        axum::http::StatusCode::CREATED
    } else {
        axum::http::StatusCode::OK
    }
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "heatflex API",
        description = "Flexibility of heat-pump-heated homes for aggregators: D-prognoses, UFTP FlexRequests answered with FlexOffers whose options carry simulated comfort, cost, CO2 and energy trade-offs, and FlexOrders.",
        license(name = "MIT OR Apache-2.0")
    ),
    tags(
        (name = "buildings", description = "The houses heatflex keeps a twin of"),
        (name = "policies", description = "Controllers: the rule-based benchmark and the trained PPO policies"),
        (name = "d-prognoses", description = "Baseline demand per ISP"),
        (name = "flexibility", description = "FlexRequest → FlexOffer → FlexOrder"),
        (name = "signals", description = "Day-ahead prices and CO2 intensities the aggregator submits per day of a bidding zone"),
        (name = "gateways", description = "Houses' gateways: what a heat pump accepts, telemetry in and instructions out, the instructions' statuses"),
        (name = "settlement", description = "Orders settled from the buildings' history against their frozen D-prognoses: per ISP, per month, under each DSO's contract"),
        (name = "weather", description = "Weather locations, and the forecasts and observations the aggregator submits per local day of one"),
        (name = "evaluations", description = "Season evaluations: KPI tables, trade-off regressions, plots"),
        (name = "uftp", description = "Native UFTP 3.1.0 as an aggregator: the signed-message endpoint, the participant registry, the message log"),
        (name = "ops", description = "Health, operators' metrics and signed links")
    )
)]
struct ApiDoc;

/// The JSON API's routes, for an application state `S` the API's state can be taken from.
pub fn router<S>() -> OpenApiRouter<S>
where
    S: Clone + Send + Sync + 'static,
    AppState: FromRef<S>,
{
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(handlers::health))
        .routes(routes!(handlers::metrics))
        .routes(routes!(handlers::create_building, handlers::list_buildings))
        .routes(routes!(handlers::get_building, handlers::change_building))
        .routes(routes!(measurements::create_measurement))
        .routes(routes!(gateway::put_gateway, gateway::get_gateway))
        .routes(routes!(gateway::post_telemetry))
        .routes(routes!(gateway::get_dispatch))
        .routes(routes!(gateway::post_instruction_status))
        .routes(routes!(gateway::get_delivery))
        .routes(routes!(settlements::get_settlement))
        .routes(routes!(settlements::get_statement))
        .routes(routes!(settlements::get_metering))
        .routes(routes!(accuracy::get_building_accuracy))
        .routes(routes!(accuracy::get_accuracy_report))
        .routes(routes!(
            settlements::put_contract,
            settlements::get_contract
        ))
        .routes(routes!(history::upload_history, history::get_history))
        .routes(routes!(calibrations::create_calibration))
        .routes(routes!(calibrations::parameter_versions))
        .routes(routes!(calibrations::get_calibration))
        .routes(routes!(calibrations::calibration_file))
        .routes(routes!(calibrations::apply_calibration))
        .routes(routes!(handlers::list_policies))
        .routes(routes!(links::create_link))
        .routes(routes!(handlers::create_prognosis))
        .routes(routes!(handlers::create_point_prognoses))
        .routes(routes!(handlers::get_prognosis))
        .routes(routes!(handlers::create_flex_request))
        .routes(routes!(handlers::get_flex_request))
        .routes(routes!(offers::get_offer))
        .routes(routes!(offers::offer_file))
        .routes(routes!(handlers::create_order))
        .routes(routes!(handlers::get_order))
        .routes(routes!(signals::put_signals, signals::get_signals))
        .routes(routes!(weather::list_locations))
        .routes(routes!(weather::put_location, weather::get_location))
        .routes(routes!(weather::put_weather, weather::get_weather))
        .routes(routes!(evaluations::create_evaluation))
        .routes(routes!(
            evaluations::get_evaluation,
            evaluations::cancel_evaluation
        ))
        .routes(routes!(evaluations::evaluation_file))
        .routes(routes!(evaluations::evaluation_plot))
        .routes(routes!(participants::list_participants))
        .routes(routes!(
            participants::put_participant,
            participants::get_participant,
            participants::delete_participant
        ))
        .routes(routes!(participants::list_messages))
        .routes(routes!(participants::list_congestion_points))
        .routes(routes!(participants::assign_congestion_point))
        .routes(routes!(participants::list_day_ahead))
}
