//! `/api/v1/whoami` (the caller) and `/api/v1/tokens` (an admin manages the tokens of their
//! own lab: list, create, revoke). Labs themselves are created with `shearlab admin`.

use axum::Json;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::AppState;
use super::auth::{AuthMode, Caller};
use super::error::{ApiError, Problem};
use crate::auth::{Scope, TokenLimits};
use crate::store::{NewToken, TokenRecord, now_ms};

/// The caller of a request.
#[derive(Debug, Serialize, ToSchema)]
pub struct WhoAmI {
    /// `none` (single user, loopback only) or `token`.
    pub auth: String,
    pub lab: String,
    pub scope: Scope,
    /// The token used (none in the single-user mode).
    pub token: Option<TokenRecord>,
}

/// Who is asking: lab, scope, the token and its limits.
#[utoipa::path(get, path = "/api/v1/whoami", tag = "access",
    responses((status = 200, body = WhoAmI)))]
pub async fn whoami(State(state): State<AppState>, caller: Caller) -> Json<WhoAmI> {
    Json(WhoAmI {
        auth: match state.auth {
            AuthMode::None => "none".into(),
            AuthMode::Token => "token".into(),
        },
        lab: caller.lab,
        scope: caller.scope,
        token: caller.token,
    })
}

#[derive(Debug, Serialize, ToSchema)]
pub struct TokenList {
    pub tokens: Vec<TokenRecord>,
}

/// The tokens of the caller's lab, newest first (never their secrets).
#[utoipa::path(get, path = "/api/v1/tokens", tag = "access",
    responses((status = 200, body = TokenList)))]
pub async fn list_tokens(
    State(state): State<AppState>,
    caller: Caller,
) -> Result<Json<TokenList>, ApiError> {
    Ok(Json(TokenList {
        tokens: state.store.tokens(Some(&caller.lab)).await?,
    }))
}

/// A token to create in the caller's lab.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TokenRequest {
    /// At most the caller's own scope.
    pub scope: Scope,
    pub label: Option<String>,
    /// Days until it expires (fractions allowed); never if absent.
    pub expires_days: Option<f64>,
    /// Limits, at most the creating token's; the creating token's if absent (in the
    /// single-user mode: 600 requests per minute, 100 active jobs, 1 GiB of uploads per 24 h).
    /// The new token expires no later than the creating one.
    pub rate_per_minute: Option<i64>,
    pub max_active_jobs: Option<i64>,
    pub upload_bytes_per_day: Option<i64>,
}

/// A created token: its text is shown here once and never again.
#[derive(Debug, Serialize, ToSchema)]
pub struct CreatedToken {
    /// `Authorization: Bearer <token>`.
    pub token: String,
    #[serde(flatten)]
    pub record: TokenRecord,
}

/// Create a token for the caller's lab (admin scope).
#[utoipa::path(post, path = "/api/v1/tokens", tag = "access",
    request_body = TokenRequest,
    responses(
        (status = 201, body = CreatedToken),
        (status = 400, body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "A scope above the caller's", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn create_token(
    State(state): State<AppState>,
    caller: Caller,
    body: Bytes,
) -> Result<Response, ApiError> {
    let request: TokenRequest = {
        let mut de = serde_json::Deserializer::from_slice(&body);
        let request = serde_path_to_error::deserialize(&mut de).map_err(|e| {
            let field = e.path().to_string();
            ApiError::parameter(
                if field == "." { "body" } else { &field },
                e.inner().to_string(),
            )
        })?;
        // The whole body, not a prefix: `{…}x` is refused.
        de.end()
            .map_err(|e| ApiError::parameter("body", format!("after the JSON: {e}")))?;
        request
    };
    if let Some(label) = &request.label {
        crate::text::check_free_text(label, crate::text::MAX_LABEL_CHARS)
            .map_err(|m| ApiError::parameter("label", m))?;
    }
    if request.scope > caller.scope {
        return Err(ApiError::Forbidden(format!(
            "a {} token cannot create a {} token",
            caller.scope.as_str(),
            request.scope.as_str()
        )));
    }
    let expires_at = request
        .expires_days
        .map(|d| crate::auth::expiry(d, now_ms()))
        .transpose()
        .map_err(|m| ApiError::parameter("expires_days", m))?;
    // A token made through the API never outlives or outranks the one that made it: the
    // parent's expiry and limits cap the child's (the admin CLI, run on the server, is not
    // capped).
    let parent = caller.token.as_ref();
    let expires_at = match (expires_at, parent.and_then(|p| p.expires_at)) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    };
    let defaults = parent.map_or(TokenLimits::default(), |p| p.limits);
    let limit = |field: &str, asked: Option<i64>, cap: i64| match asked {
        // Named here, where the field is known (the store's own check says only `body`).
        Some(v) if v < 1 => Err(ApiError::parameter(
            field,
            format!("{field} must be at least 1, not {v}"),
        )),
        Some(v) if v > cap => Err(ApiError::parameter(
            field,
            format!("{v} is above the creating token's own limit of {cap}"),
        )),
        Some(v) => Ok(v),
        None => Ok(cap),
    };
    let new = NewToken {
        lab: caller.lab.clone(),
        scope: request.scope,
        label: request.label,
        expires_at,
        limits: TokenLimits {
            rate_per_minute: limit(
                "rate_per_minute",
                request.rate_per_minute,
                defaults.rate_per_minute,
            )?,
            max_active_jobs: limit(
                "max_active_jobs",
                request.max_active_jobs,
                defaults.max_active_jobs,
            )?,
            upload_bytes_per_day: limit(
                "upload_bytes_per_day",
                request.upload_bytes_per_day,
                defaults.upload_bytes_per_day,
            )?,
        },
    };
    let (record, token) = match parent {
        Some(p) => state.store.create_child_token(&new, p).await?,
        None => state.store.create_token(&new).await?,
    };
    Ok((StatusCode::CREATED, Json(CreatedToken { token, record })).into_response())
}

/// Revoke one of the lab's tokens: it, and every token made from it (its children and
/// theirs), stop working at once. A token made through the API may revoke only itself and
/// the tokens made from it; a token made with `shearlab admin create-token` (the lab's
/// root), any token of its lab.
#[utoipa::path(delete, path = "/api/v1/tokens/{token_id}", tag = "access",
    params(("token_id" = String, Path)),
    responses(
        (status = 200, body = TokenRecord),
        (status = 403, description = "A token made through the API revoking a token it did not make", body = Problem, content_type = "application/problem+json"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn revoke_token(
    State(state): State<AppState>,
    caller: Caller,
    Path(token_id): Path<String>,
) -> Result<Json<TokenRecord>, ApiError> {
    if let Some(own) = caller.token.as_ref().filter(|t| t.parent_id.is_some())
        && !state.store.descends_from(&token_id, &own.id).await?
    {
        // Of the lab or not: an unknown token is a 404 as before, without saying which.
        if state
            .store
            .tokens(Some(&caller.lab))
            .await?
            .iter()
            .any(|t| t.id == token_id)
        {
            return Err(ApiError::Forbidden(format!(
                "this token was made through the API: it may revoke only itself and the \
                 tokens made from it, not {token_id}"
            )));
        }
    }
    let (record, family) = state
        .store
        .revoke_family(&token_id, Some(&caller.lab))
        .await?;
    for id in family {
        state.limiter.forget(&id);
    }
    Ok(Json(record))
}
