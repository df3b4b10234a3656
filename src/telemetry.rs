//! Metrics for operators, in the Prometheus text format (`GET /metrics`). Every metric heatflex
//! exports is named and described here, and recorded through these functions, so the names and
//! their labels live in one place. The recorder is the process's (the `metrics` facade): servers
//! started in one process, as the tests do, share it.

use std::sync::OnceLock;
use std::time::Duration;

use metrics::{counter, describe_counter, describe_gauge, describe_histogram, gauge, histogram};
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};

/// Upper bounds of the latency histograms (s): from a cache hit to a cold multi-day warm-up.
const SECONDS_BUCKETS: &[f64] = &[
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0,
];

/// The process's recorder, installed on first use.
fn handle() -> &'static PrometheusHandle {
    static HANDLE: OnceLock<PrometheusHandle> = OnceLock::new();
    HANDLE.get_or_init(|| {
        let handle = PrometheusBuilder::new()
            .set_buckets_for_metric(Matcher::Suffix("_seconds".into()), SECONDS_BUCKETS)
            .expect("the buckets are not empty")
            .install_recorder()
            .expect("no other metrics recorder is installed");
        describe();
        handle
    })
}

/// Installs the recorder (idempotent): call before serving, so the first requests are counted.
pub fn install() {
    handle();
}

/// Everything recorded so far, in the Prometheus text exposition format.
pub fn render() -> String {
    let handle = handle();
    handle.run_upkeep();
    handle.render()
}

fn describe() {
    describe_counter!(
        "heatflex_http_requests_total",
        "HTTP requests answered, by method, route template and status"
    );
    describe_histogram!(
        "heatflex_http_request_duration_seconds",
        metrics::Unit::Seconds,
        "Time from a request's arrival to its response, by method and route template"
    );
    describe_counter!(
        "heatflex_flex_requests_total",
        "FlexRequests answered: outcome offered, no_offer, rejected (reason: the UFTP rejection reason) or replay"
    );
    describe_counter!(
        "heatflex_twin_runs_total",
        "Simulations of a house's twin, by kind (warm_up, baseline, option)"
    );
    describe_histogram!(
        "heatflex_twin_run_duration_seconds",
        metrics::Unit::Seconds,
        "Wall time of one twin simulation, by kind"
    );
    describe_counter!(
        "heatflex_cache_lookups_total",
        "Cache lookups by cache and result (hit, miss)"
    );
    describe_counter!(
        "heatflex_uftp_messages_total",
        "UFTP messages received (direction in) and queued for sending (direction out), by type"
    );
    describe_counter!(
        "heatflex_uftp_deliveries_total",
        "Delivery attempts of queued UFTP messages, by result (delivered, retry, failed)"
    );
    describe_counter!(
        "heatflex_day_ahead_points_total",
        "Congestion points whose day-ahead D-Prognosis this process finished, by outcome (sent, skipped, failed)"
    );
    describe_gauge!(
        "heatflex_uftp_outbox_pending",
        "UFTP messages queued and not yet delivered (read from the database at the scrape)"
    );
    describe_gauge!(
        "heatflex_evaluation_jobs",
        "Season-evaluation jobs in the database by state (read at the scrape)"
    );
    describe_gauge!(
        "heatflex_prognosis_accuracy_buildings",
        "Buildings whose first D-prognoses of the last 7 days the history covers at least in part"
    );
    describe_gauge!(
        "heatflex_prognosis_mae_watts",
        "Across buildings, the quantile of each building's D-prognosis mean absolute error per ISP over the last 7 days (W)"
    );
    describe_gauge!(
        "heatflex_prognosis_bias_watts",
        "Across buildings, the quantile of each building's D-prognosis bias (forecast minus actual) per ISP over the last 7 days (W)"
    );
    describe_gauge!(
        "heatflex_prognosis_wape_ratio",
        "Across buildings, the quantile of each building's D-prognosis weighted absolute percentage error over the last 7 days"
    );
    describe_counter!(
        "heatflex_evaluation_jobs_finished_total",
        "Season-evaluation jobs this process ran to an end: done, failed, or stopped (cancelled or taken over)"
    );
}

pub fn http_request(method: &str, route: &str, status: u16, elapsed: Duration) {
    let (method, route) = (method.to_owned(), route.to_owned());
    counter!("heatflex_http_requests_total", "method" => method.clone(), "route" => route.clone(), "status" => status.to_string())
        .increment(1);
    histogram!("heatflex_http_request_duration_seconds", "method" => method, "route" => route)
        .record(elapsed.as_secs_f64());
}

/// How a FlexRequest was answered.
pub fn flex_request(outcome: &'static str, reason: Option<&str>) {
    let reason = reason.map_or_else(String::new, rejection_reason_label);
    counter!("heatflex_flex_requests_total", "outcome" => outcome, "reason" => reason).increment(1);
}

/// A UFTP rejection reason without its detail (`Invalid Congestion Point: …` → the part before
/// the colon), so the label takes few values.
fn rejection_reason_label(reason: &str) -> String {
    reason.split(':').next().unwrap_or(reason).trim().to_owned()
}

pub fn twin_run(kind: &'static str, elapsed: Duration) {
    counter!("heatflex_twin_runs_total", "kind" => kind).increment(1);
    histogram!("heatflex_twin_run_duration_seconds", "kind" => kind).record(elapsed.as_secs_f64());
}

pub fn cache_lookup(cache: &'static str, hit: bool) {
    let result = if hit { "hit" } else { "miss" };
    counter!("heatflex_cache_lookups_total", "cache" => cache, "result" => result).increment(1);
}

pub fn uftp_message(direction: &'static str, message_type: &str) {
    counter!("heatflex_uftp_messages_total", "direction" => direction, "type" => message_type.to_owned())
        .increment(1);
}

/// A congestion point's day-ahead D-Prognosis ended: `sent`, `skipped` or `failed`.
pub fn day_ahead_point(outcome: &'static str) {
    counter!("heatflex_day_ahead_points_total", "outcome" => outcome).increment(1);
}

pub fn uftp_delivery(result: &'static str) {
    counter!("heatflex_uftp_deliveries_total", "result" => result).increment(1);
}

/// An order's projected delivery fell under 80 % of its requested ISPs (the AGR tells the DSO).
pub fn delivery_at_risk() {
    counter!("heatflex_deliveries_at_risk_total").increment(1);
}

pub fn evaluation_finished(state: &'static str) {
    counter!("heatflex_evaluation_jobs_finished_total", "state" => state).increment(1);
}

/// The gauges read from the database at a scrape.
pub fn database_gauges(outbox_pending: i64, jobs_by_state: &[(String, i64)]) {
    gauge!("heatflex_uftp_outbox_pending").set(outbox_pending as f64);
    for (state, n) in jobs_by_state {
        gauge!("heatflex_evaluation_jobs", "state" => state.clone()).set(*n as f64);
    }
}

/// The spread of D-prognosis accuracy across buildings: quantiles, never a label per building.
/// `quantiles`: (quantile, MAE W, bias W, WAPE).
pub fn prognosis_accuracy(buildings: usize, quantiles: &[(f64, f64, f64, Option<f64>)]) {
    gauge!("heatflex_prognosis_accuracy_buildings").set(buildings as f64);
    for (q, mae, bias, wape) in quantiles {
        let q = format!("{q}");
        gauge!("heatflex_prognosis_mae_watts", "quantile" => q.clone()).set(*mae);
        gauge!("heatflex_prognosis_bias_watts", "quantile" => q.clone()).set(*bias);
        if let Some(w) = wape {
            gauge!("heatflex_prognosis_wape_ratio", "quantile" => q).set(*w);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rejection_reason_label_drops_the_detail() {
        assert_eq!(
            rejection_reason_label("Invalid Congestion Point: ean.1 is not served"),
            "Invalid Congestion Point"
        );
        assert_eq!(
            rejection_reason_label("Duplicate Identifier"),
            "Duplicate Identifier"
        );
    }
}
