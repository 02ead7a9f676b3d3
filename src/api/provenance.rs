//! `GET /api/v1/jobs/{id}/provenance`: everything needed to say where a result comes from —
//! the canonical spec and its hash, the engine constants beyond the spec, every attempt with
//! its server, host, build, times and cost, the accuracy the engine reported, who submitted it
//! (lab, token id) and, for experiments, every uploaded file's hash and conversion constants.

use axum::Json;
use axum::extract::{Path, State};
use serde::Serialize;
use utoipa::ToSchema;

use super::AppState;
use super::error::{ApiError, Problem};
use crate::provenance::{SOFTWARE, Software, engine_parameters};
use crate::store::{RunRecord, SlurmTask, UploadRecord};

#[derive(Debug, Serialize, ToSchema)]
pub struct ProvenanceView {
    pub job_id: String,
    pub kind: String,
    pub spec_hash: String,
    /// The validated spec, every default filled in.
    #[schema(value_type = Object)]
    pub spec: serde_json::Value,
    /// Engine constants not in the spec (solver tolerances, regularisations, …).
    #[schema(value_type = Object)]
    pub engine: serde_json::Value,
    /// Every attempt, in order (a job re-run after a crash has several).
    pub runs: Vec<RunRecord>,
    /// Unix milliseconds.
    pub created_at: i64,
    pub finished_at: Option<i64>,
    /// Wall and CPU seconds of the last attempt's computation.
    pub wall_s: Option<f64>,
    pub cpu_s: Option<f64>,
    /// How accurate the result is, as the engine reported it (once finished).
    #[schema(value_type = Option<Object>)]
    pub accuracy: Option<serde_json::Value>,
    /// The server answering this request.
    pub served_by: Software,
    /// The lab owning the job and the id of the token that submitted it (none: submitted
    /// without authentication).
    pub lab: String,
    pub submitted_by: Option<String>,
    /// Experiments: every uploaded file with its SHA-256, size and conversion provenance
    /// (formats, units, every constant); empty for models and simulations.
    pub uploads: Vec<UploadRecord>,
    /// Simulations run by the Slurm executor: every array task submitted, per track and
    /// attempt, with its Slurm array job id and index, node, state and times (a lost task's
    /// resubmission is a new attempt); empty for jobs run by the local workers.
    pub slurm: Vec<SlurmTask>,
}

#[utoipa::path(get, path = "/api/v1/jobs/{id}/provenance", tag = "jobs",
    params(("id" = String, Path)),
    responses(
        (status = 200, body = ProvenanceView),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get_provenance(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<ProvenanceView>, ApiError> {
    let job = state.store.job(&id).await?;
    let runs = state.store.runs(&id).await?;
    let accuracy = state.store.summary(&id).await?.map(|(_, a, _)| a);
    let uploads = state.store.uploads(&id).await?;
    let slurm = state.store.slurm_tasks(&id).await?;
    // The stored spec was validated when the job was created; a spec this build cannot read
    // (written by another version) still has its own record, only not the engine constants.
    let engine = crate::job::from_value(job.spec.clone())
        .map(|job| engine_parameters(&job))
        .unwrap_or(serde_json::Value::Null);
    Ok(Json(ProvenanceView {
        job_id: job.id,
        kind: job.kind,
        spec_hash: job.spec_hash,
        spec: job.spec,
        engine,
        runs,
        created_at: job.created_at,
        finished_at: job.finished_at,
        wall_s: job.wall_s,
        cpu_s: job.cpu_s,
        accuracy,
        served_by: SOFTWARE,
        lab: job.lab,
        submitted_by: job.submitted_by,
        uploads,
        slurm,
    }))
}
