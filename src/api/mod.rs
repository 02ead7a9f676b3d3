//! The HTTP API (axum): the router is assembled here from the one list of routes
//! ([`routes`]), which the OpenAPI document is built from too; one module per resource;
//! query strings are read by [`query::Query`]; errors map to problem+json in [`error`].

pub mod auth;
pub mod budget;
pub mod compare;
pub mod error;
pub mod estimate;
pub mod examples;
pub mod experiments;
pub mod figures;
pub mod fit;
pub mod jobs;
pub mod links;
pub mod listener;
mod metrics;
pub mod openapi;
mod preshears;
mod provenance;
pub mod query;
pub mod routes;
pub mod schema_limits;
pub mod slots;
pub mod stream;
mod tokens;
mod upload_params;
mod web;

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::StatusCode;
use axum::middleware;
use axum::response::{IntoResponse, Response};
use axum::{Extension, Router};
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::TraceLayer;

use crate::queue::{Hub, QueueHandle};
use crate::store::Store;
pub use metrics::{Metrics, ServedLab};

/// Request limits.
#[derive(Debug, Clone)]
pub struct Limits {
    /// Largest accepted request body.
    pub body_bytes: usize,
    /// Largest accepted experiment data file (`POST /api/v1/jobs/{id}/data`).
    pub upload_bytes: usize,
    /// Longest time to produce a response's head (streams then run as long as they need).
    pub timeout: Duration,
    /// Streams (WebSocket, events) one token may hold open at once.
    pub streams_per_token: usize,
    /// Streams the tokens of one lab may hold open at once.
    pub streams_per_lab: usize,
    /// Heavy reads (series, polar, compare, trajectory, figures, exports) one token may
    /// have answered at once ([`slots`]); one more is a 429 with `Retry-After`.
    pub heavy_reads_per_token: usize,
    /// Requests with a bad token (unknown, revoked, expired) one client address may make per
    /// minute before it gets 429 instead of 401 (guessing tokens, a misconfigured script).
    pub bad_token_rate_per_minute: i64,
    /// Largest simulation accepted, in particle·strain units (particles × replicas × total
    /// strain, `job::cost`); refused with a 422 stating the estimate.
    pub max_job_particle_strain: f64,
    /// Largest estimated simulation memory accepted, bytes (`job::cost`).
    pub max_job_memory_bytes: f64,
    /// Points a lab may store (its `max_points` setting overrides it): a job whose
    /// estimated points would pass it is refused with 507 naming the quota.
    pub lab_max_points: i64,
    /// Bytes of upload files a lab may store (its `max_upload_bytes` setting overrides it).
    pub lab_max_upload_bytes: i64,
    /// The work one response may do, in points (samples, rows, points read to draw or
    /// compare), summed over everything the response holds (all angles, all sources): a
    /// request asking more is refused with a 422 naming the parameter ([`budget`]).
    pub max_response_points: u64,
    /// Which `dem.initial` files a submitted job may name (`--initial-states-dir`).
    pub initial_states: crate::dem::initial::InitialStates,
    /// Connections: the request head's timeout, how many per peer and in all, WebSocket
    /// pings ([`listener`]).
    pub connections: listener::ConnectionLimits,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            body_bytes: 1 << 20,
            upload_bytes: 32 << 20,
            timeout: Duration::from_secs(30),
            streams_per_token: 16,
            streams_per_lab: 64,
            heavy_reads_per_token: 4,
            bad_token_rate_per_minute: 30,
            max_job_particle_strain: 5e7,
            max_job_memory_bytes: 4.0 * (1u64 << 30) as f64,
            lab_max_points: 50_000_000,
            lab_max_upload_bytes: 10 << 30,
            max_response_points: budget::DEFAULT_POINTS,
            initial_states: Default::default(),
            connections: Default::default(),
        }
    }
}

/// What every handler can reach.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub hub: Arc<Hub>,
    pub queue: QueueHandle,
    pub metrics: Arc<Metrics>,
    pub limits: Limits,
    /// Tokens or the single-user mode (`api::auth`).
    pub auth: auth::AuthMode,
    /// Request-rate buckets of the tokens (and of client addresses presenting bad tokens).
    pub limiter: Arc<crate::auth::RateLimiter>,
    /// Open streams per token and per lab.
    pub streams: Arc<slots::StreamSlots>,
    /// Heavy reads being answered, per token.
    pub heavy_reads: Arc<slots::StreamSlots>,
    /// Raised when the server starts shutting down: long-lived streams end, so that the
    /// graceful shutdown does not wait for clients that never leave.
    pub closing: tokio::sync::watch::Receiver<bool>,
}

/// The whole API, from the list of routes ([`routes::all`]).
pub fn router(state: AppState) -> Router {
    let (mut timed, mut streams, mut public) = (Router::new(), Router::new(), Router::new());
    for route in routes::all() {
        let path = (route.path)();
        // Unknown query parameters are refused on every route, from its documented ones.
        // A method the route does not serve is answered 405 whatever its query (the check
        // would otherwise run first and answer 400).
        let known: Arc<[String]> = query::documented(&(route.operation)()).into();
        let methods: Arc<[String]> = (route.methods)()
            .iter()
            .map(|m| routes::method_name(m).to_string())
            .collect();
        let served = (route.handler)(routes::filter(&(route.methods)())).layer(
            middleware::from_fn(move |request: Request, next: middleware::Next| {
                let (known, methods) = (known.clone(), methods.clone());
                async move {
                    let served = methods.iter().any(|m| m == request.method().as_str());
                    match query::only_documented(request.uri().query().unwrap_or(""), &known) {
                        Err(e) if served => e.into_response(),
                        _ => next.run(request).await,
                    }
                }
            }),
        );
        match route.scope {
            routes::Scope::Caller => timed = timed.route(&path, served),
            routes::Scope::Heavy => {
                timed = timed.route(
                    &path,
                    served.layer(middleware::from_fn_with_state(state.clone(), heavy_read)),
                )
            }
            // Experiment uploads have their own size limit.
            routes::Scope::Upload => {
                timed = timed.route(
                    &path,
                    served.layer(DefaultBodyLimit::max(state.limits.upload_bytes)),
                )
            }
            routes::Scope::Stream => streams = streams.route(&path, served),
            routes::Scope::Public => public = public.route(&path, served),
        }
    }
    // Streams are long-lived by design: no timeout.
    let timed = timed.layer(TimeoutLayer::with_status_code(
        StatusCode::REQUEST_TIMEOUT,
        state.limits.timeout,
    ));
    // Every route but the public ones needs a caller (api::auth).
    timed
        .merge(streams)
        .route_layer(middleware::from_fn_with_state(state.clone(), auth::access))
        .merge(public)
        .fallback(not_found)
        .layer(middleware::from_fn_with_state(
            state.limits.timeout,
            error::every_error_a_problem,
        ))
        .layer(DefaultBodyLimit::max(state.limits.body_bytes))
        .layer(middleware::from_fn_with_state(
            state.clone(),
            metrics::record,
        ))
        .layer(TraceLayer::new_for_http())
        .with_state(state)
}

/// A heavy read, in a slot of its caller's token held until the body is sent (the
/// single-user mode has no one to starve: no cap).
async fn heavy_read(
    State(state): State<AppState>,
    request: Request,
    next: middleware::Next,
) -> Response {
    let token = request
        .extensions()
        .get::<auth::Caller>()
        .and_then(|c| Some((c.lab.clone(), c.token_id()?.to_string())));
    let Some((lab, token)) = token else {
        return next.run(request).await;
    };
    match state
        .heavy_reads
        .take(&lab, &token, state.limits.heavy_reads_per_token, usize::MAX)
    {
        Ok(slot) => slots::hold_until_sent(next.run(request).await, slot),
        Err(e) => e.into_response(),
    }
}

/// The dashboard's files for GETs outside the API, else a problem+json 404.
async fn not_found(req: Request) -> Response {
    let api = req.uri().path().starts_with("/api/");
    if req.method() == axum::http::Method::GET
        && !api
        && let Some(file) = web::asset(&req)
    {
        return file;
    }
    error::rejection(
        StatusCode::NOT_FOUND,
        "path",
        format!("no route for {} {}", req.method(), req.uri().path()),
    )
}

/// Liveness, database reachability, and whether the store takes writes.
#[utoipa::path(get, path = "/healthz", tag = "service",
    responses((status = 200, description = "ok"), (status = 503, description = "The database is unreachable, or its last write failed (a full disk) and a probe write still fails: `{\"store\": \"write failed at <UTC>, <what>: <error>\"}`")))]
pub async fn healthz(State(state): State<AppState>) -> Response {
    if let Err(e) = sqlx::query("SELECT 1").execute(state.store.pool()).await {
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            Extension(error::Verbatim),
            format!("database: {e}\n"),
        )
            .into_response();
    }
    // A failed write stands until a write (a job's points, or the probe) succeeds again.
    match state.store.check_writes().await {
        None => (StatusCode::OK, "ok\n").into_response(),
        Some(failure) => (
            StatusCode::SERVICE_UNAVAILABLE,
            Extension(error::Verbatim),
            axum::Json(serde_json::json!({ "store": failure.to_string() })),
        )
            .into_response(),
    }
}

/// Bind `addr` and serve until `shutdown` resolves. Returns the bound address through
/// `bound` (port 0 picks a free port) before serving. `close_streams` is raised when the
/// shutdown starts (it must be the sender of `state.closing`). Connections are admitted by
/// [`listener`], at most `max_connections` at once.
pub async fn serve(
    state: AppState,
    addr: SocketAddr,
    bound: impl FnOnce(SocketAddr),
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
    close_streams: tokio::sync::watch::Sender<bool>,
    max_connections: usize,
) -> std::io::Result<()> {
    let listener = tokio::net::TcpListener::bind(addr).await?;
    bound(listener.local_addr()?);
    let limits = state.limits.connections.clone();
    let app = router(state);
    listener::serve(listener, app, &limits, max_connections, async move {
        shutdown.await;
        let _ = close_streams.send(true);
    })
    .await
}
