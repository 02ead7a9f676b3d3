//! `POST /api/v1/estimate`: what a job spec would cost here, before anything is created
//! (the dashboard's form asks while it is being typed), and the limit check that job
//! submission shares with it (`job::cost`).

use axum::Json;
use axum::body::Bytes;
use axum::extract::State;
use axum::extract::rejection::BytesRejection;
use axum::http::StatusCode;
use serde::Serialize;
use utoipa::ToSchema;

use super::AppState;
use super::auth::Caller;
use super::error::{ApiError, Problem};
use crate::job::cost::{self, Estimate, Reuse};
use crate::job::{self, Job};

/// A spec's estimate and whether this server would take it.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct EstimateView {
    pub estimate: Estimate,
    /// The limits the job passes, if any: submitting it would be refused (422) with the
    /// same message. Empty: within every limit.
    pub refused: Vec<LimitBreach>,
    /// This server's limits the estimate is checked against.
    pub limits: CostLimits,
}

/// The cost limits of this server (`serve --max-job-particle-strain`,
/// `--max-job-memory-bytes`).
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct CostLimits {
    pub max_job_particle_strain: f64,
    pub max_job_memory_bytes: f64,
}

/// One limit an estimate passes.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct LimitBreach {
    /// The limit's name (the `serve` option without `--`, with `_`).
    pub name: &'static str,
    pub value: f64,
    /// The estimate's figure (its worst case, `estimate.bound`).
    pub estimated: f64,
    pub unit: &'static str,
    pub message: String,
}

/// The estimate of a validated job on this server (`file_particles`: the particle count of
/// its `dem.initial` file, read by [`crate::dem::initial::pin`]).
pub(super) fn of(state: &AppState, spec: &Job, file_particles: Option<usize>) -> Estimate {
    // The mirror rule is known from the plan; a stored preshear only once the job runs
    // (the job's `accuracy.reused` reports it).
    cost::estimate(
        spec.plan(),
        file_particles,
        &state.queue.machine(),
        &Reuse::of_plan(spec.plan()),
    )
}

/// The limits `estimate` passes.
fn breaches(limits: &super::Limits, estimate: &Estimate) -> Vec<LimitBreach> {
    let mut out = Vec::new();
    let work = estimate.particle_strain();
    if work > limits.max_job_particle_strain {
        out.push(LimitBreach {
            name: "max_job_particle_strain",
            value: limits.max_job_particle_strain,
            estimated: work,
            unit: "particle·strain",
            message: format!(
                "the simulation is estimated at {work:.3e} particle·strain (particles × \
                 replicas × total strain over the preshear and every angle, at most: {} \
                 particle-steps, {:.2} CPU hours), above this server's limit of {:.3e} \
                 (serve --max-job-particle-strain): fewer particles, replicas, angles or strain",
                fmt_count(estimate.bound.particle_steps),
                estimate.bound.cpu_hours,
                limits.max_job_particle_strain
            ),
        });
    }
    let memory = estimate.memory_bytes();
    if memory > limits.max_job_memory_bytes {
        let gib = |b: f64| b / (1u64 << 30) as f64;
        out.push(LimitBreach {
            name: "max_job_memory_bytes",
            value: limits.max_job_memory_bytes,
            estimated: memory,
            unit: "bytes",
            message: format!(
                "the simulation is estimated to need {:.2} GiB of memory ({:.0} bytes per \
                 particle and replica), above this server's limit of {:.2} GiB \
                 (serve --max-job-memory-bytes): fewer particles or replicas",
                gib(memory),
                cost::BYTES_PER_PARTICLE,
                gib(limits.max_job_memory_bytes)
            ),
        });
    }
    out
}

fn fmt_count(x: f64) -> String {
    format!("{x:.3e}")
}

/// A simulation above the server's work or memory limit is refused at submission (422),
/// the problem naming the limit and carrying the estimate: it would hold a worker (and
/// memory) for longer than anyone meant.
pub(super) fn check(limits: &super::Limits, estimate: &Estimate) -> Result<(), ApiError> {
    match breaches(limits, estimate).into_iter().next() {
        None => Ok(()),
        Some(b) => Err(ApiError::CostLimit {
            field: "dem".into(),
            message: b.message.clone(),
            estimate: Box::new(serde_json::to_value(estimate).unwrap_or_default()),
            limit: Box::new(serde_json::to_value(&b).unwrap_or_default()),
        }),
    }
}

/// Estimate a job's cost without creating it.
#[utoipa::path(post, path = "/api/v1/estimate", tag = "jobs",
    request_body(content = crate::job::JobSpec, content_type = "application/json"),
    responses(
        (status = 200, description = "The estimate (`refused` lists the limits it passes: submitting it would answer 422)", body = EstimateView),
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body too large", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "The job breaks a rule; `errors` names the fields", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn estimate_job(
    State(state): State<AppState>,
    caller: Caller,
    body: Result<Bytes, BytesRejection>,
) -> Result<(StatusCode, Json<EstimateView>), ApiError> {
    let body = body.map_err(|e| match e.status() {
        StatusCode::PAYLOAD_TOO_LARGE => ApiError::TooLarge(state.limits.body_bytes),
        _ => ApiError::Malformed(e.body_text()),
    })?;
    let text = std::str::from_utf8(&body)
        .map_err(|e| ApiError::Malformed(format!("the body is not UTF-8: {e}")))?;
    // A fit's target is read from the store, as at submission.
    let resolved = super::fit::resolve(&state, &caller, text).await?;
    let spec = job::parse(resolved.as_deref().unwrap_or(text))?;
    let (spec, file_particles) = crate::dem::initial::pin(spec, &state.limits.initial_states)?;
    let estimate = of(&state, &spec, file_particles);
    let refused = breaches(&state.limits, &estimate);
    Ok((
        StatusCode::OK,
        Json(EstimateView {
            estimate,
            refused,
            limits: CostLimits {
                max_job_particle_strain: state.limits.max_job_particle_strain,
                max_job_memory_bytes: state.limits.max_job_memory_bytes,
            },
        }),
    ))
}
