//! An offer through the JSON API: the record (JSON), its page (HTML, by content negotiation) and
//! its picture.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, header};
use axum::response::{Html, IntoResponse, Response};

use super::AppState;
use super::caller::Reader;
use super::offer_page::{self, PageLinks};
use super::wire::FlexOffer;
use crate::http::problem::{AppError, Problem};

/// Seconds the signed picture links of an offer's page live.
const PAGE_LINK_SECONDS: i64 = 600;

/// Whether the client prefers HTML to JSON: `text/html` (or XHTML) listed with a higher quality
/// than `application/json` (a browser's navigation); `*/*` or no `Accept` header mean JSON.
pub fn prefers_html(headers: &HeaderMap) -> bool {
    let Some(accept) = headers.get(header::ACCEPT).and_then(|v| v.to_str().ok()) else {
        return false;
    };
    let (mut html, mut json) = (0.0f64, 0.0f64);
    for range in accept.split(',') {
        let mut parts = range.split(';').map(str::trim);
        let media = parts.next().unwrap_or("").to_ascii_lowercase();
        let q = parts
            .find_map(|p| p.strip_prefix("q=").and_then(|q| q.parse::<f64>().ok()))
            .unwrap_or(1.0);
        match media.as_str() {
            "text/html" | "application/xhtml+xml" => html = html.max(q),
            "application/json" => json = json.max(q),
            _ => {}
        }
    }
    html > 0.0 && html > json
}

/// A stored offer: JSON, or its page with `Accept: text/html` (what a browser sends). The page
/// shows the options side by side and the offer's picture; a browser opens it with a signed
/// link from `POST /v1/links` (the page signs its picture's links itself).
#[utoipa::path(get, path = "/v1/flex-offers/{id}", tag = "flexibility", params(("id" = String, Path), ("account" = Option<String>, Query, description = "signed link (POST /v1/links): its account"), ("expires" = Option<i64>, Query, description = "signed link: expiry, Unix seconds"), ("signature" = Option<String>, Query, description = "signed link: HMAC-SHA256, base64url")),
    responses((status = 200, content((FlexOffer = "application/json"), (String = "text/html"))),
              (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_offer(
    State(state): State<AppState>,
    Reader(caller): Reader,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, AppError> {
    let services = &state.services;
    let mut response = if prefers_html(&headers) {
        let view = services.offer_view(&caller.account, &id).await?;
        let link = |file: &str| {
            services
                .sign_link(
                    &caller,
                    &format!("/v1/flex-offers/{id}/{file}"),
                    PAGE_LINK_SECONDS,
                )
                .map(|l| l.url)
        };
        let links = PageLinks {
            png: link("plot.png")?,
            svg: link("plot.svg")?,
        };
        Html(offer_page::render(&view, &links)).into_response()
    } else {
        let offer = services.offer(&caller.account, &id, None).await?;
        Json(FlexOffer::from(offer)).into_response()
    };
    // The same URL answers in two formats: caches must keep them apart.
    response
        .headers_mut()
        .insert(header::VARY, HeaderValue::from_static("Accept"));
    Ok(response)
}

/// The picture of an offer, `plot.svg` or `plot.png`: the D-prognosis, each option's demand and the
/// requested range per ISP above, indoor temperature with the comfort band below, over the
/// options' horizon. A browser's `<img src>` reaches it with a signed link.
#[utoipa::path(get, path = "/v1/flex-offers/{id}/{file}", tag = "flexibility", params(("id" = String, Path), ("file" = String, Path, description = "plot.svg or plot.png"), ("account" = Option<String>, Query, description = "signed link (POST /v1/links): its account"), ("expires" = Option<i64>, Query, description = "signed link: expiry, Unix seconds"), ("signature" = Option<String>, Query, description = "signed link: HMAC-SHA256, base64url")),
    responses((status = 200, content(("image/svg+xml"), ("image/png"))),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 503, description = "The account's simulation queue is full; `Retry-After` says when to try again", body = Problem, content_type = "application/problem+json")))]
pub async fn offer_file(
    State(state): State<AppState>,
    Reader(caller): Reader,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response, AppError> {
    let _slot = state.services.admission.admit(&caller.account).await?;
    let (format, bytes) = state
        .services
        .offer_plot(&caller.account, &id, &file)
        .await?;
    Ok((
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static(format.content_type()),
        )],
        bytes,
    )
        .into_response())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn accept(value: &str) -> HeaderMap {
        let mut h = HeaderMap::new();
        h.insert(header::ACCEPT, HeaderValue::from_str(value).unwrap());
        h
    }

    #[test]
    fn a_browser_gets_html_and_an_api_client_json() {
        let browser = "text/html,application/xhtml+xml,application/xml;q=0.9,image/avif,*/*;q=0.8";
        assert!(prefers_html(&accept(browser)));
        assert!(!prefers_html(&accept("*/*")));
        assert!(!prefers_html(&accept("application/json")));
        assert!(!prefers_html(&accept("application/json, text/html;q=0.5")));
        assert!(!prefers_html(&accept("text/html;q=0")));
        assert!(!prefers_html(&HeaderMap::new()));
    }
}
