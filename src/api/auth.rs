//! Who is asking, and may they: one middleware in front of every API route resolves the
//! caller (bearer token, or the single-user mode), checks the scope the method and route
//! need, takes one request from the token's rate bucket, and answers 404 for a job of another
//! lab before any handler runs — so a new route under `/api/v1/jobs/{id}` is covered by
//! construction. Handlers get the [`Caller`] as an extractor.
//!
//! Scopes: reads (GET, HEAD, including WebSocket and SSE streams) need `read`; everything
//! else needs `write`; `/api/v1/tokens` and `/metrics` need `admin`.
//!
//! The dashboard cannot put a header on a WebSocket or an EventSource, so a token may also
//! come in the `shearlab_token` cookie — for reads only: a cookie is sent by the browser on
//! its own, and accepting it for writes would let another site's page submit or delete
//! (cross-site request forgery). Writes need the `Authorization` header.

use std::net::SocketAddr;

use axum::extract::{ConnectInfo, FromRequestParts, RawPathParams, Request, State};
use axum::http::request::Parts;
use axum::http::{HeaderValue, Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::AppState;
use super::error::ApiError;
use crate::auth::{LOCAL_LAB, Scope};
use crate::store::{Rejected, TokenRecord};

/// How the server authenticates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AuthMode {
    /// Single user, no tokens: every request acts as the admin of the lab `local`. Allowed
    /// on loopback addresses only (the server refuses to start otherwise).
    None,
    /// Every API request carries a token of some lab.
    Token,
}

/// The caller of a request, as resolved by [`access`].
#[derive(Debug, Clone)]
pub struct Caller {
    pub lab: String,
    pub scope: Scope,
    /// None in the single-user mode (no limits then).
    pub token: Option<TokenRecord>,
}

impl Caller {
    pub fn local() -> Caller {
        Caller {
            lab: LOCAL_LAB.to_string(),
            scope: Scope::Admin,
            token: None,
        }
    }

    pub fn token_id(&self) -> Option<&str> {
        self.token.as_ref().map(|t| t.id.as_str())
    }
}

impl<S: Send + Sync> FromRequestParts<S> for Caller {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Caller, ApiError> {
        parts
            .extensions
            .get::<Caller>()
            .cloned()
            .ok_or_else(|| ApiError::Internal("route without the access middleware".into()))
    }
}

/// The cookie the dashboard keeps its token in.
pub const TOKEN_COOKIE: &str = "shearlab_token";

fn presented_token(parts: &Parts) -> Option<String> {
    if let Some(value) = parts.headers.get(header::AUTHORIZATION) {
        let text = value.to_str().ok()?.trim();
        let (scheme, token) = text.split_once(' ')?;
        return scheme
            .eq_ignore_ascii_case("bearer")
            .then(|| token.trim().to_string());
    }
    if parts.method != Method::GET && parts.method != Method::HEAD {
        return None;
    }
    parts
        .headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .find_map(|pair| {
            let (name, value) = pair.trim().split_once('=')?;
            (name == TOKEN_COOKIE).then(|| value.to_string())
        })
}

fn needed_scope(method: &Method, path: &str) -> Scope {
    if path.starts_with("/api/v1/tokens") || path == "/metrics" {
        Scope::Admin
    } else if method == Method::GET || method == Method::HEAD {
        Scope::Read
    } else {
        Scope::Write
    }
}

/// The authority (`host[:port]`) a request was sent to.
fn host(parts: &Parts) -> Option<&str> {
    parts
        .headers
        .get(header::HOST)
        .and_then(|v| v.to_str().ok())
        .or_else(|| parts.uri.authority().map(|a| a.as_str()))
}

/// The host name of an authority, without port or IPv6 brackets.
fn host_name(authority: &str) -> &str {
    if let Some(rest) = authority.strip_prefix('[') {
        return rest.split(']').next().unwrap_or(rest);
    }
    authority.split(':').next().unwrap_or(authority)
}

/// Requests a browser makes on behalf of another site are refused: no CORS is offered, so a
/// page of another origin has no business here (cross-site request forgery, and a WebSocket
/// opened by a page on another port of the same host). Browsers send `Origin` on such
/// requests; curl and scripts send none and are not affected.
fn cross_origin(parts: &Parts) -> Option<String> {
    let origin = parts.headers.get(header::ORIGIN)?.to_str().ok()?;
    if origin == "null" {
        return Some(origin.to_string());
    }
    let authority = origin.split_once("://").map_or(origin, |(_, a)| a);
    (Some(authority) != host(parts)).then(|| origin.to_string())
}

/// In the single-user mode, only loopback host names: a page on a domain that re-resolves
/// to 127.0.0.1 (DNS rebinding) sends its own name as `Host` and is refused.
fn loopback_host(parts: &Parts) -> bool {
    match host(parts).map(host_name) {
        Some(name) => {
            name == "localhost"
                || name.ends_with(".localhost")
                || name
                    .parse::<std::net::IpAddr>()
                    .is_ok_and(|ip| ip.is_loopback())
        }
        None => true,
    }
}

/// The access middleware (see the module documentation).
pub async fn access(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let (mut parts, body) = request.into_parts();
    if let Some(origin) = cross_origin(&parts) {
        return ApiError::Forbidden(format!(
            "a request from the page {origin} to this server is refused (another origin)"
        ))
        .into_response();
    }
    if state.auth == AuthMode::None && !loopback_host(&parts) {
        return ApiError::Forbidden(
            "this single-user server answers requests addressed to localhost or a loopback address only"
                .into(),
        )
        .into_response();
    }
    let caller = match resolve(&state, &parts).await {
        Ok(c) => c,
        Err(e @ ApiError::Unauthorized(_)) => return refused_token(&state, &parts, e),
        Err(e) => return e.into_response(),
    };
    let needed = needed_scope(&parts.method, parts.uri.path());
    if caller.scope < needed {
        return ApiError::Forbidden(format!(
            "this token's scope is {}; {} {} needs {}",
            caller.scope.as_str(),
            parts.method,
            parts.uri.path(),
            needed.as_str()
        ))
        .into_response();
    }
    if let Some(token) = &caller.token
        && let Err(e) = take_request(&state, token)
    {
        return e.into_response();
    }
    // A job id in the path must be one of the caller's lab: another lab's job is "not
    // found", exactly like a job that does not exist.
    // Fails closed: path parameters that cannot be read (not UTF-8) are refused here.
    let params = match RawPathParams::from_request_parts(&mut parts, &state).await {
        Ok(p) => p,
        Err(e) => return ApiError::parameter("path", e.body_text()).into_response(),
    };
    let id = params
        .iter()
        .find(|(name, _)| *name == "id")
        .map(|(_, v)| v.to_string());
    if let Some(id) = id {
        match state.store.job_lab(&id).await {
            Ok(Some(lab)) if lab == caller.lab => {}
            Ok(_) => return ApiError::NotFound.into_response(),
            Err(e) => return ApiError::from(e).into_response(),
        }
    }
    let lab = super::ServedLab(caller.lab.clone());
    parts.extensions.insert(caller);
    let mut response = next.run(Request::from_parts(parts, body)).await;
    // For the request counters of /metrics, which are per lab.
    response.extensions_mut().insert(lab);
    response
}

/// One request from the token's own bucket and, for a token made through the API, from its
/// root's: a family of tokens shares its root's budget (three children of a 5-per-minute
/// token serve 5 requests a minute between them, not 15).
fn take_request(state: &AppState, token: &TokenRecord) -> Result<(), ApiError> {
    let over = |wait: std::time::Duration, message: String| ApiError::TooManyRequests {
        message,
        retry_after_s: wait.as_secs_f64().ceil().max(1.0) as u64,
    };
    state
        .limiter
        .check(&token.id, token.limits.rate_per_minute)
        .map_err(|wait| {
            over(
                wait,
                format!(
                    "this token's limit of {} requests per minute is reached",
                    token.limits.rate_per_minute
                ),
            )
        })?;
    if token.root_id != token.id {
        // The root's bucket is keyed by its id, so the root's own requests count too.
        state
            .limiter
            .check(&token.root_id, token.root_limits.rate_per_minute)
            .map_err(|wait| {
                over(
                    wait,
                    format!(
                        "the limit of {} requests per minute of token {}, which this token \
                         was made from, is reached (its family shares it)",
                        token.root_limits.rate_per_minute, token.root_id
                    ),
                )
            })?;
    }
    Ok(())
}

/// A request without a valid token: 401, or 429 once its client address has made more
/// such requests than `Limits::bad_token_rate_per_minute` (guessing at tokens, or a script
/// with a revoked one in a loop, costs the store a lookup each). Good tokens from the same
/// address are not slowed: only refusals take from this bucket.
fn refused_token(state: &AppState, parts: &Parts, refusal: ApiError) -> Response {
    let client = parts
        .extensions
        .get::<ConnectInfo<SocketAddr>>()
        .map_or_else(|| "unknown".to_string(), |c| c.0.ip().to_string());
    let per_minute = state.limits.bad_token_rate_per_minute;
    match state
        .limiter
        .check(&format!("refused {client}"), per_minute)
    {
        Ok(()) => refusal.into_response(),
        Err(wait) => ApiError::TooManyRequests {
            message: format!(
                "{client} sent more than {per_minute} requests a minute without a valid token"
            ),
            retry_after_s: wait.as_secs_f64().ceil().max(1.0) as u64,
        }
        .into_response(),
    }
}

async fn resolve(state: &AppState, parts: &Parts) -> Result<Caller, ApiError> {
    if state.auth == AuthMode::None {
        return Ok(Caller::local());
    }
    let Some(token) = presented_token(parts) else {
        return Err(ApiError::Unauthorized(
            "this server needs a token: send `Authorization: Bearer shl_…` (ask your lab's admin for one)"
                .into(),
        ));
    };
    match state.store.authenticate(&token).await? {
        Ok(record) => Ok(Caller {
            lab: record.lab.clone(),
            scope: record.scope,
            token: Some(record),
        }),
        Err(Rejected::Unknown) => Err(ApiError::Unauthorized("the token is not valid".into())),
        Err(Rejected::Expired) => Err(ApiError::Unauthorized("the token has expired".into())),
        Err(Rejected::Revoked) => Err(ApiError::Unauthorized("the token was revoked".into())),
    }
}

/// The `WWW-Authenticate` challenge of a 401.
pub fn challenge() -> HeaderValue {
    HeaderValue::from_static("Bearer realm=\"shearlab\"")
}
