//! Handlers of the JSON API: each translates its wire types into a use case of
//! `crate::service` and the result (or the `ServiceError`) back into JSON or problem+json.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::IntoResponse;

use super::AppState;
use super::caller::{Caller, Reader};
use super::wire::*;
use crate::http::extract::{ValidJson, ValidQuery};
use crate::http::problem::{AppError, Problem};
use crate::service::{self, Answered};

type Result<T> = std::result::Result<T, AppError>;

fn created<T: serde::Serialize>(location: String, body: T) -> impl IntoResponse {
    let mut headers = HeaderMap::new();
    if let Ok(v) = HeaderValue::from_str(&location) {
        headers.insert(header::LOCATION, v);
    }
    (StatusCode::CREATED, headers, Json(body))
}

/// Liveness and what is loaded.
#[utoipa::path(get, path = "/health", tag = "ops", responses((status = 200, body = Health)))]
pub async fn health(State(state): State<AppState>) -> Json<Health> {
    Json(Health {
        status: "ok".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        policies: state.services.controllers.available().len(),
        clock: state.services.settings.clock.now(),
        clock_speed: state.services.settings.clock.speed(),
    })
}

/// Operators' metrics in the Prometheus text format: requests per route, FlexRequests by
/// outcome, twin runs, cache hits, UFTP messages and outbox depth, evaluation jobs. Needs a token
/// with the `metrics` scope (or `admin`).
#[utoipa::path(get, path = "/metrics", tag = "ops",
    responses((status = 200, description = "Prometheus text exposition format 0.0.4", body = String, content_type = "text/plain")))]
pub async fn metrics(
    State(state): State<AppState>,
    _scraper: super::caller::Scraper,
) -> Result<impl IntoResponse> {
    let text = state.services.metrics_text().await?;
    Ok((
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
        )],
        text,
    ))
}

/// Register a building (a house with its congestion point and parameter overrides).
#[utoipa::path(post, path = "/v1/buildings", tag = "buildings", request_body = NewBuilding,
    responses((status = 201, body = Building), (status = 422, body = Problem, content_type = "application/problem+json"),
              (status = 409, description = "The congestion point is another account's, or not assigned to this account (the installation operator assigns it)", body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(name = %body.name))]
pub async fn create_building(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Reader(principal): Reader,
    ValidJson(body): ValidJson<NewBuilding>,
) -> Result<impl IntoResponse> {
    // The installation operator's own registration assigns a free congestion point to its
    // account; any other account's points are assigned by the operator first.
    let claim = principal
        .scope
        .allows(crate::domain::access::Scope::Operator);
    let building = state
        .services
        .register_building(
            &owner,
            claim,
            service::NewBuilding {
                name: body.name,
                congestion_point: body.congestion_point,
                time_zone: body.time_zone,
                bidding_zone: body.bidding_zone,
                parameters: body.parameters,
                settings: service::BuildingSettings {
                    policy: body.policy,
                    weather_location: body.weather_location,
                    comfort_min_c: body.comfort_min_c,
                    comfort_max_c: body.comfort_max_c,
                    ean: body.ean,
                },
            },
        )
        .await?;
    Ok(created(
        format!("/v1/buildings/{}", building.id),
        Building::from(building),
    ))
}

/// Change a building's policy, comfort band, weather location or metering point id. Later
/// D-prognoses and offers use them; D-prognoses already made stay as they are.
#[utoipa::path(patch, path = "/v1/buildings/{id}", tag = "buildings", params(("id" = String, Path)),
    request_body = BuildingSettings,
    responses((status = 200, body = Building), (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The metering point id is another building's of the account", body = Problem, content_type = "application/problem+json"),
        (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %id))]
pub async fn change_building(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
    ValidJson(body): ValidJson<BuildingSettings>,
) -> Result<Json<Building>> {
    let settings = service::BuildingSettings {
        policy: body.policy,
        weather_location: body.weather_location,
        comfort_min_c: body.comfort_min_c,
        comfort_max_c: body.comfort_max_c,
        ean: body.ean,
    };
    Ok(Json(
        state
            .services
            .change_building_settings(&owner, &id, settings)
            .await?
            .into(),
    ))
}

#[utoipa::path(get, path = "/v1/buildings/{id}", tag = "buildings", params(("id" = String, Path)),
    responses((status = 200, body = Building), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_building(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
) -> Result<Json<Building>> {
    Ok(Json(
        state.services.building(&owner, &id, None).await?.into(),
    ))
}

#[utoipa::path(get, path = "/v1/buildings", tag = "buildings", params(Pagination),
    responses((status = 200, body = BuildingPage), (status = 422, body = Problem, content_type = "application/problem+json")))]
pub async fn list_buildings(
    State(state): State<AppState>,
    Caller(owner): Caller,
    ValidQuery(page): ValidQuery<Pagination>,
) -> Result<Json<BuildingPage>> {
    let (items, total, limit, offset) = state
        .services
        .buildings(&owner, page.limit, page.offset)
        .await?;
    Ok(Json(BuildingPage {
        items: items.into_iter().map(Building::from).collect(),
        total,
        limit,
        offset,
    }))
}

/// The controllers: the rule-based benchmark and the shipped ONNX policies.
#[utoipa::path(get, path = "/v1/policies", tag = "policies", responses((status = 200, body = [PolicyInfo])))]
pub async fn list_policies(
    State(state): State<AppState>,
    _caller: Caller,
) -> Json<Vec<PolicyInfo>> {
    let mut out = vec![PolicyInfo {
        name: "rbc".into(),
        kind: "rule-based".into(),
        mode: "comfort".into(),
        stage: 0,
        flexibility: false,
    }];
    if let Some(m) = state.services.controllers.manifest() {
        out.extend(m.policies.iter().map(|p| PolicyInfo {
            name: p.name.clone(),
            kind: "onnx".into(),
            mode: p.mode.clone(),
            stage: p.stage,
            flexibility: p.flexibility,
        }));
    }
    Json(out)
}

/// Generate a D-prognosis for a day (`policy`) or submit the aggregator's own (`isps`).
#[utoipa::path(post, path = "/v1/buildings/{id}/d-prognoses", tag = "d-prognoses", params(("id" = String, Path)), request_body = NewDPrognosis,
    responses((status = 201, body = DPrognosis), (status = 404, body = Problem, content_type = "application/problem+json"), (status = 422, body = Problem, content_type = "application/problem+json"),
              (status = 503, description = "The account's simulation queue is full; `Retry-After` says when to try again", body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %id))]
pub async fn create_prognosis(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
    ValidJson(body): ValidJson<NewDPrognosis>,
) -> Result<impl IntoResponse> {
    let _slot = state.services.admission.admit(&owner).await?;
    let prognosis = state
        .services
        .make_prognosis(
            &owner,
            &id,
            service::NewPrognosis {
                period: body.period,
                isp_duration: body.isp_duration,
                policy: body.policy,
                isps: body
                    .isps
                    .map(|isps| isps.into_iter().map(Into::into).collect()),
            },
        )
        .await?;
    Ok(created(
        format!("/v1/d-prognoses/{}", prognosis.id),
        DPrognosis::from(prognosis),
    ))
}

/// Make a day's D-prognoses for every building of the account on a congestion point (each with
/// its policy, a new revision) and their sum, stored together: what the DSO gets day-ahead, and
/// what later FlexRequests for the point refer to.
#[utoipa::path(post, path = "/v1/congestion-points/{entity_address}/d-prognoses", tag = "d-prognoses",
    params(("entity_address" = String, Path)), request_body = NewPointPrognoses,
    responses((status = 201, body = PointPrognoses),
              (status = 404, description = "The account has no building on the point", body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json"),
              (status = 503, description = "The account's simulation queue is full; `Retry-After` says when to try again", body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(congestion_point = %entity_address))]
pub async fn create_point_prognoses(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(entity_address): Path<String>,
    ValidJson(body): ValidJson<NewPointPrognoses>,
) -> Result<impl IntoResponse> {
    let _slot = state.services.admission.admit(&owner).await?;
    let (sum, parts) = state
        .services
        .point_prognoses(
            &owner,
            &entity_address,
            body.period,
            &body.isp_duration,
            None,
        )
        .await?;
    Ok(created(
        format!("/v1/d-prognoses/{}", sum.id),
        PointPrognoses {
            congestion_point: sum.congestion_point.clone(),
            sum: sum.into(),
            parts: parts.into_iter().map(Into::into).collect(),
        },
    ))
}

#[utoipa::path(get, path = "/v1/d-prognoses/{id}", tag = "d-prognoses", params(("id" = String, Path)),
    responses((status = 200, body = DPrognosis), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_prognosis(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
) -> Result<Json<DPrognosis>> {
    Ok(Json(
        state.services.prognosis(&owner, &id, None).await?.into(),
    ))
}

/// Answer a UFTP FlexRequest with a FlexOffer: one option per flexibility policy, each with its
/// trade-offs against the baseline.
#[utoipa::path(post, path = "/v1/flex-requests", tag = "flexibility", request_body = NewFlexRequest,
    responses((status = 201, description = "Accepted (with an offer) or Rejected with the UFTP reason", body = FlexRequestAnswer),
              (status = 200, description = "A replay of a request already answered", body = FlexRequestAnswer),
              (status = 422, body = Problem, content_type = "application/problem+json"),
              (status = 503, description = "The account's simulation queue is full; `Retry-After` says when to try again", body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(message_id = %body.message_id))]
pub async fn create_flex_request(
    State(state): State<AppState>,
    Caller(owner): Caller,
    ValidJson(body): ValidJson<NewFlexRequest>,
) -> Result<axum::response::Response> {
    let _slot = state.services.admission.admit(&owner).await?;
    Ok(
        match state
            .services
            .answer_flex_request(&owner, body.into())
            .await?
        {
            Answered::New(answer) => created(
                format!("/v1/flex-requests/{}", answer.id),
                FlexRequestAnswer::from(answer),
            )
            .into_response(),
            Answered::Replay(answer) => {
                (StatusCode::OK, Json(FlexRequestAnswer::from(answer))).into_response()
            }
        },
    )
}

#[utoipa::path(get, path = "/v1/flex-requests/{id}", tag = "flexibility", params(("id" = String, Path)),
    responses((status = 200, body = StoredFlexRequest), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_flex_request(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
) -> Result<Json<StoredFlexRequest>> {
    Ok(Json(state.services.flex_request(&owner, &id).await?.into()))
}

/// Order one option of an offer.
#[utoipa::path(post, path = "/v1/flex-orders", tag = "flexibility", request_body = NewFlexOrder,
    responses((status = 201, body = FlexOrder),
              (status = 200, description = "The same order (offer, option, order_reference, activation_factor) sent again: the stored order", body = FlexOrder),
              (status = 409, description = "The offer already has a different order", body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(offer = %body.flex_offer_id))]
pub async fn create_order(
    State(state): State<AppState>,
    Caller(owner): Caller,
    ValidJson(body): ValidJson<NewFlexOrder>,
) -> Result<axum::response::Response> {
    let ordered = state
        .services
        .place_order(
            &owner,
            service::NewOrder {
                flex_offer_id: body.flex_offer_id,
                option_reference: body.option_reference,
                order_reference: body.order_reference,
                activation_factor: body.activation_factor,
            },
        )
        .await?;
    Ok(match ordered {
        service::Ordered::New(order) => created(
            format!("/v1/flex-orders/{}", order.id),
            FlexOrder::from(order),
        )
        .into_response(),
        service::Ordered::Replay(order) => {
            (StatusCode::OK, Json(FlexOrder::from(order))).into_response()
        }
    })
}

#[utoipa::path(get, path = "/v1/flex-orders/{id}", tag = "flexibility", params(("id" = String, Path)),
    responses((status = 200, body = FlexOrder), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_order(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
) -> Result<Json<FlexOrder>> {
    Ok(Json(state.services.order(&owner, &id).await?.into()))
}
