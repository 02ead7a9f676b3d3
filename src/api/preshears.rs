//! `/api/v1/preshear-states`: the finished preshear states the caller's lab keeps for its
//! later simulations (`job::reuse`, `store::preshears`), with the lab's limits on them, and
//! the deletion of one. Lab-scoped: a state of another lab answers exactly as one that does
//! not exist (404). Listing needs `read`; deleting needs `write`, the scope that submits the
//! jobs that make states (docs/shared-lab.md).

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::Serialize;
use utoipa::ToSchema;

use super::AppState;
use super::auth::Caller;
use super::error::{ApiError, Problem};
use crate::store::PreshearState;

/// Where a limit comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum LimitOrigin {
    /// Set for the lab (`shearlab admin preshear-states LAB --max-bytes …`).
    Lab,
    /// The server's default.
    Default,
}

/// One limit of the lab's stored preshear states.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PreshearLimit {
    pub value: i64,
    pub origin: LimitOrigin,
}

/// The lab's limits: states beyond `max_bytes` (least recently used first) or unused for
/// longer than `max_age_s` are evicted.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PreshearLimitsView {
    pub max_bytes: PreshearLimit,
    pub max_age_s: PreshearLimit,
}

/// A lab's stored preshear states, most recently used first.
#[derive(Debug, Serialize, ToSchema)]
pub struct PreshearStateList {
    pub lab: String,
    pub limits: PreshearLimitsView,
    /// Bytes the states take.
    pub bytes: i64,
    pub states: Vec<PreshearState>,
}

/// The caller's lab's stored preshear states and their limits.
#[utoipa::path(get, path = "/api/v1/preshear-states", tag = "jobs",
    responses((status = 200, body = PreshearStateList)))]
pub async fn list_preshear_states(
    State(state): State<AppState>,
    caller: Caller,
) -> Result<Json<PreshearStateList>, ApiError> {
    let limits = state.store.preshear_limits(&caller.lab).await?;
    let states = state.store.preshear_states(&caller.lab).await?;
    let origin = |v: Option<i64>| match v {
        Some(_) => LimitOrigin::Lab,
        None => LimitOrigin::Default,
    };
    Ok(Json(PreshearStateList {
        lab: caller.lab,
        limits: PreshearLimitsView {
            max_bytes: PreshearLimit {
                value: limits.bytes(),
                origin: origin(limits.max_bytes),
            },
            max_age_s: PreshearLimit {
                value: limits.age_s(),
                origin: origin(limits.max_age_s),
            },
        },
        bytes: states.iter().map(|s| s.bytes).sum(),
        states,
    }))
}

/// Delete one of the lab's stored preshear states (`write` scope): a later job with that
/// preshear computes it again (and keeps it again). The jobs that used it are unchanged.
#[utoipa::path(delete, path = "/api/v1/preshear-states/{state_hash}", tag = "jobs",
    params(("state_hash" = String, Path, description = "The state's key (`state_hash` of the list)")),
    responses(
        (status = 204, description = "Deleted"),
        (status = 404, description = "No such state in the caller's lab", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn delete_preshear_state(
    State(state): State<AppState>,
    caller: Caller,
    Path(state_hash): Path<String>,
) -> Result<StatusCode, ApiError> {
    if state
        .store
        .delete_preshear_state(&caller.lab, &state_hash)
        .await?
    {
        Ok(StatusCode::NO_CONTENT)
    } else {
        Err(ApiError::NothingFound {
            field: "state_hash".into(),
            message: format!("no preshear state {state_hash:?} in this lab"),
        })
    }
}
