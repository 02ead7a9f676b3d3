//! `GET /metrics` in Prometheus text format: queue depth, jobs by status, points stored,
//! request latencies per route.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::Mutex;
use std::time::Instant;

use axum::extract::{MatchedPath, Request, State};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::AppState;

/// Upper bounds (seconds) of the latency histogram buckets.
const BUCKETS: [f64; 9] = [0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.5, 2.5];

#[derive(Default)]
struct Histogram {
    counts: [u64; BUCKETS.len()],
    count: u64,
    sum: f64,
}

/// Request latencies by (lab, method, route, status): each lab's admin sees its own lab's
/// requests only (counts of another lab's requests would tell its activity). Requests
/// without a valid caller (refused, public routes) belong to no lab and are shown to none.
#[derive(Default)]
pub struct Metrics {
    requests: Mutex<BTreeMap<(String, String, String, u16), Histogram>>,
}

/// The lab a response was made for (set by the access middleware, read by [`record`]).
#[derive(Debug, Clone)]
pub struct ServedLab(pub String);

impl Metrics {
    fn observe(&self, lab: &str, method: &str, route: &str, status: u16, seconds: f64) {
        let mut map = self.requests.lock().unwrap_or_else(|p| p.into_inner());
        let h = map
            .entry((
                lab.to_string(),
                method.to_string(),
                route.to_string(),
                status,
            ))
            .or_default();
        for (k, bound) in BUCKETS.iter().enumerate() {
            if seconds <= *bound {
                h.counts[k] += 1;
            }
        }
        h.count += 1;
        h.sum += seconds;
    }
}

pub(super) async fn record(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_string(), |p| p.as_str().to_string());
    let method = req.method().to_string();
    let start = Instant::now();
    let response = next.run(req).await;
    let Some(ServedLab(lab)) = response.extensions().get::<ServedLab>().cloned() else {
        return response;
    };
    state.metrics.observe(
        &lab,
        &method,
        &route,
        response.status().as_u16(),
        start.elapsed().as_secs_f64(),
    );
    response
}

/// Prometheus text exposition.
#[utoipa::path(get, path = "/metrics", tag = "service",
    responses((status = 200, description = "Prometheus text format", content_type = "text/plain")))]
pub async fn metrics(State(state): State<AppState>, caller: super::auth::Caller) -> Response {
    let mut out = String::new();
    // Job and point gauges and request counters are the caller's lab's only.
    let lab = Some(caller.lab.as_str());
    let counts = state.store.status_counts(lab).await.unwrap_or_default();
    let _ = writeln!(
        out,
        "# HELP shearlab_jobs Jobs by status.\n# TYPE shearlab_jobs gauge"
    );
    for status in crate::store::JobStatus::ALL {
        let n = counts.iter().find(|c| c.0 == status).map_or(0, |c| c.1);
        let _ = writeln!(out, "shearlab_jobs{{status=\"{}\"}} {n}", status.as_str());
    }
    let queued = counts
        .iter()
        .find(|c| c.0 == crate::store::JobStatus::Queued)
        .map_or(0, |c| c.1);
    let _ = writeln!(
        out,
        "# HELP shearlab_queue_depth Jobs waiting for a worker.\n# TYPE shearlab_queue_depth gauge\nshearlab_queue_depth {queued}"
    );
    let points = state.store.total_points(lab).await.unwrap_or(0);
    let _ = writeln!(
        out,
        "# HELP shearlab_points_stored Points stored over the lab's jobs.\n# TYPE shearlab_points_stored gauge\nshearlab_points_stored {points}"
    );
    let _ = writeln!(
        out,
        "# HELP shearlab_workers Worker threads (general plus fast lane).\n# TYPE shearlab_workers gauge\nshearlab_workers {}",
        state.queue.workers()
    );
    let _ = writeln!(
        out,
        "# HELP shearlab_http_request_duration_seconds Request latency.\n# TYPE shearlab_http_request_duration_seconds histogram"
    );
    let map = state
        .metrics
        .requests
        .lock()
        .unwrap_or_else(|p| p.into_inner());
    for ((_, method, route, status), h) in map.iter().filter(|((l, ..), _)| *l == caller.lab) {
        let labels = format!("method=\"{method}\",route=\"{route}\",status=\"{status}\"");
        for (k, bound) in BUCKETS.iter().enumerate() {
            let _ = writeln!(
                out,
                "shearlab_http_request_duration_seconds_bucket{{{labels},le=\"{bound}\"}} {}",
                h.counts[k]
            );
        }
        let _ = writeln!(
            out,
            "shearlab_http_request_duration_seconds_bucket{{{labels},le=\"+Inf\"}} {}",
            h.count
        );
        let _ = writeln!(
            out,
            "shearlab_http_request_duration_seconds_sum{{{labels}}} {}",
            h.sum
        );
        let _ = writeln!(
            out,
            "shearlab_http_request_duration_seconds_count{{{labels}}} {}",
            h.count
        );
    }
    drop(map);
    ([("content-type", "text/plain; version=0.0.4")], out).into_response()
}
