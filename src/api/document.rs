//! What the finished OpenAPI document says about every operation that needs credentials (`/v1/*`,
//! `/metrics`) at once, applied after
//! all routes are in so that none is left out: the bearer-token scheme with its 401, 403 and 429
//! answers, the answers of the body and query extractors (400, 413, 415, 422), and the links
//! between operations (which response field names which resource), for clients and for the
//! stateful contract tests.

use utoipa::openapi::link::LinkBuilder;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityRequirement, SecurityScheme};
use utoipa::openapi::{Content, OpenApi, Ref, RefOr, Response, ResponseBuilder};

/// Completes the generated document.
pub fn finish(openapi: &mut OpenApi) {
    declare_bearer_scheme(openapi);
    for (path, item) in openapi.paths.paths.iter_mut() {
        if !super::caller::needs_credentials(path) {
            continue;
        }
        for op in [
            &mut item.get,
            &mut item.put,
            &mut item.post,
            &mut item.delete,
            &mut item.patch,
        ]
        .into_iter()
        .flatten()
        {
            op.security = Some(vec![SecurityRequirement::new(
                "bearer",
                Vec::<String>::new(),
            )]);
            let mut answers = vec![
                (
                    "401",
                    "No valid credentials: a missing, malformed, unknown or revoked token, or a bad or expired signed link",
                ),
                ("403", "The token's scope does not allow this call"),
                (
                    "429",
                    "The account sent more requests than its rate limit allows; `Retry-After` says when to try again",
                ),
            ];
            if op.request_body.is_some() {
                answers.extend([
                    ("400", "The body is not well-formed JSON"),
                    ("413", "The body is larger than the server's limit"),
                    ("415", "The body is not `application/json`"),
                    ("422", "A field is missing, unknown, of the wrong type or out of range (`field` names it)"),
                ]);
            }
            let has_query = op
                .parameters
                .iter()
                .flatten()
                .any(|p| matches!(p.parameter_in, utoipa::openapi::path::ParameterIn::Query));
            if has_query {
                answers.push((
                    "422",
                    "A query parameter does not parse or is out of range (`field` names it)",
                ));
            }
            for (status, description) in answers {
                op.responses
                    .responses
                    .entry(status.to_owned())
                    .or_insert_with(|| problem(description));
            }
        }
    }
    add_links(openapi);
}

fn declare_bearer_scheme(openapi: &mut OpenApi) {
    let components = openapi.components.get_or_insert_with(Default::default);
    components.add_security_scheme(
        "bearer",
        SecurityScheme::Http(
            HttpBuilder::new()
                .scheme(HttpAuthScheme::Bearer)
                .description(Some(
                    "An API token (`heatflex tokens create`): scope read, write or admin.",
                ))
                .build(),
        ),
    );
}

fn problem(description: &str) -> RefOr<Response> {
    RefOr::T(
        ResponseBuilder::new()
            .description(description)
            .content(
                "application/problem+json",
                Content::new(Some(RefOr::Ref(Ref::from_schema_name("Problem")))),
            )
            .build(),
    )
}

/// (operation, status) → (link name, target operation id, parameter, runtime expression).
const LINKS: &[(&str, &str, &str, &str, &str, &str, &str)] = &[
    (
        "/v1/buildings",
        "post",
        "201",
        "GetBuilding",
        "get_building",
        "id",
        "$response.body#/id",
    ),
    (
        "/v1/buildings",
        "post",
        "201",
        "ChangeBuilding",
        "change_building",
        "id",
        "$response.body#/id",
    ),
    (
        "/v1/buildings",
        "post",
        "201",
        "MakeDPrognosis",
        "create_prognosis",
        "id",
        "$response.body#/id",
    ),
    (
        "/v1/buildings",
        "post",
        "201",
        "AddMeasurement",
        "create_measurement",
        "id",
        "$response.body#/id",
    ),
    (
        "/v1/buildings/{id}/d-prognoses",
        "post",
        "201",
        "GetDPrognosis",
        "get_prognosis",
        "id",
        "$response.body#/id",
    ),
    (
        "/v1/flex-requests",
        "post",
        "201",
        "GetFlexRequest",
        "get_flex_request",
        "id",
        "$response.body#/id",
    ),
    (
        "/v1/flex-requests",
        "post",
        "201",
        "GetFlexOffer",
        "get_offer",
        "id",
        "$response.body#/offer/id",
    ),
    (
        "/v1/flex-requests",
        "post",
        "201",
        "GetFlexOfferPlot",
        "offer_file",
        "id",
        "$response.body#/offer/id",
    ),
    (
        "/v1/flex-requests",
        "post",
        "201",
        "GetDPrognosis",
        "get_prognosis",
        "id",
        "$response.body#/d_prognosis_id",
    ),
    (
        "/v1/flex-orders",
        "post",
        "201",
        "GetFlexOrder",
        "get_order",
        "id",
        "$response.body#/id",
    ),
    (
        "/v1/evaluations",
        "post",
        "202",
        "GetEvaluation",
        "get_evaluation",
        "id",
        "$response.body#/id",
    ),
    (
        "/v1/evaluations",
        "post",
        "202",
        "CancelEvaluation",
        "cancel_evaluation",
        "id",
        "$response.body#/id",
    ),
    (
        "/v1/evaluations",
        "post",
        "202",
        "GetEvaluationFile",
        "evaluation_file",
        "id",
        "$response.body#/id",
    ),
    (
        "/v1/evaluations",
        "post",
        "202",
        "GetEvaluationPlot",
        "evaluation_plot",
        "id",
        "$response.body#/id",
    ),
    (
        "/v1/participants/{role}/{domain}",
        "put",
        "201",
        "GetParticipant",
        "get_participant",
        "domain",
        "$response.body#/domain",
    ),
    (
        "/v1/participants/{role}/{domain}",
        "put",
        "201",
        "DeleteParticipant",
        "delete_participant",
        "domain",
        "$response.body#/domain",
    ),
];

fn add_links(openapi: &mut OpenApi) {
    for &(path, method, status, name, target, parameter, expression) in LINKS {
        let Some(item) = openapi.paths.paths.get_mut(path) else {
            panic!("link from {method} {path}: no such path");
        };
        let op = match method {
            "post" => item.post.as_mut(),
            "put" => item.put.as_mut(),
            _ => None,
        }
        .unwrap_or_else(|| panic!("link from {method} {path}: no such operation"));
        let Some(RefOr::T(response)) = op.responses.responses.get_mut(status) else {
            panic!("link from {method} {path}: no {status} answer");
        };
        let mut link = LinkBuilder::new()
            .operation_id(target)
            .parameter(parameter, expression);
        if parameter == "domain" {
            link = link.parameter("role", "$response.body#/role");
        }
        response
            .links
            .insert(name.to_owned(), RefOr::T(link.build()));
    }
}

/// The document as JSON. utoipa 5.5 writes a Link object's fields in snake case
/// (`operation_id`), where OpenAPI names them in camel case (`operationId`); they are renamed
/// here, the one place the document is serialised.
pub fn to_json(openapi: &OpenApi) -> serde_json::Value {
    let mut value = serde_json::to_value(openapi).expect("the document serialises");
    camel_case_links(&mut value);
    value
}

fn camel_case_links(value: &mut serde_json::Value) {
    match value {
        serde_json::Value::Object(map) => {
            if let Some(serde_json::Value::Object(links)) = map.get_mut("links") {
                for link in links.values_mut() {
                    if let serde_json::Value::Object(fields) = link {
                        for (snake, camel) in [
                            ("operation_id", "operationId"),
                            ("operation_ref", "operationRef"),
                            ("request_body", "requestBody"),
                        ] {
                            if let Some(v) = fields.remove(snake) {
                                fields.insert(camel.to_owned(), v);
                            }
                        }
                    }
                }
            }
            map.values_mut().for_each(camel_case_links);
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(camel_case_links),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_link_names_an_operation_of_the_document() {
        let doc: serde_json::Value = serde_json::from_str(&crate::startup::openapi_json()).unwrap();
        let mut ids = Vec::new();
        let mut links = Vec::new();
        for item in doc["paths"].as_object().unwrap().values() {
            for op in item.as_object().unwrap().values() {
                if let Some(id) = op["operationId"].as_str() {
                    ids.push(id.to_owned());
                }
                for response in op["responses"]
                    .as_object()
                    .into_iter()
                    .flat_map(|r| r.values())
                {
                    for link in response["links"]
                        .as_object()
                        .into_iter()
                        .flat_map(|l| l.values())
                    {
                        links.push(link.clone());
                    }
                }
            }
        }
        assert!(links.len() >= 15, "{} links", links.len());
        for link in links {
            let target = link["operationId"]
                .as_str()
                .expect("operationId, camel case");
            assert!(ids.iter().any(|id| id == target), "no operation {target}");
            assert!(link.get("operation_id").is_none());
        }
    }
}
