//! `/api/v1/jobs`: submit, list, read, cancel, delete; series (streamed CSV or JSON) and
//! summaries.

use std::collections::HashMap;

use axum::Json;
use axum::body::{Body, Bytes};
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use futures_util::{StreamExt, stream};
use serde::Deserialize;
use serde::Serialize;
use utoipa::ToSchema;

use super::AppState;
use super::auth::Caller;
use super::error::{ApiError, Problem};
use super::query::{self, Choice, Finite, Flag, Int, OneOf};
use crate::job::{self, Kind};
use crate::output::{CsvBlock, CsvRows, ShortestF64, csv_columns, csv_header, json_row_with};
use crate::series::{Point, unit};
use crate::store::{
    ActiveBudget, JobFilter, JobRecord, JobStatus, NewJob, RenderResponse, SeriesFilter, now_ms,
};

/// `Format` as a query parameter (an alias: the document derives from it).
type FormatWord = OneOf<Format>;
/// `JobStatus` as a query parameter (an alias: the document derives from it).
type JobStatusWord = OneOf<JobStatus>;
/// `Kind` as a query parameter (an alias: the document derives from it).
type KindWord = OneOf<Kind>;

/// Links of a job's resources.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Links {
    #[serde(rename = "self")]
    pub this: String,
    pub series: String,
    pub summary: String,
    pub stream: String,
    pub cancel: String,
}

/// A job as the API shows it.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct JobView {
    #[serde(flatten)]
    pub job: JobRecord,
    /// Estimated seconds to completion: for a running job that has progressed, from its
    /// own measured rate (elapsed × (1 − progress) / progress); before that, from the
    /// estimate made at submission (`estimate.expected.wall_s`).
    pub eta_s: Option<f64>,
    /// Where `eta_s` comes from: `"measured rate"` or `"estimate"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eta_from: Option<&'static str>,
    pub links: Links,
}

impl JobView {
    pub fn new(job: JobRecord) -> JobView {
        let base = format!("/api/v1/jobs/{}", job.id);
        let estimated = job
            .estimate
            .as_ref()
            .and_then(|e| e.pointer("/expected/wall_s"))
            .and_then(serde_json::Value::as_f64)
            .filter(|w| *w > 0.0);
        let (eta_s, eta_from) = match (job.status, job.started_at) {
            (JobStatus::Running, Some(started)) if job.progress > 0.0 && job.progress < 1.0 => {
                let elapsed = (now_ms() - started).max(0) as f64 / 1e3;
                (
                    Some(elapsed * (1.0 - job.progress) / job.progress),
                    Some("measured rate"),
                )
            }
            (JobStatus::Queued | JobStatus::Running, _) if estimated.is_some() => (
                estimated.map(|w| w * (1.0 - job.progress.clamp(0.0, 1.0))),
                Some("estimate"),
            ),
            _ => (None, None),
        };
        JobView {
            links: Links {
                series: format!("{base}/series"),
                summary: format!("{base}/summary"),
                stream: format!("{base}/stream"),
                cancel: format!("{base}/cancel"),
                this: base,
            },
            eta_s,
            eta_from,
            job,
        }
    }
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct JobList {
    pub jobs: Vec<JobView>,
    /// Pass as `cursor` for the next (older) page; absent on the last page.
    pub next_cursor: Option<String>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct SummaryView {
    pub job_id: String,
    /// Features of the series (analysis::Summary).
    #[schema(value_type = Object)]
    pub summary: serde_json::Value,
    /// How accurate the result is.
    #[schema(value_type = Object)]
    pub accuracy: serde_json::Value,
    /// How fast it was obtained.
    #[schema(value_type = Object)]
    pub timing: serde_json::Value,
}

/// The untyped query of `api/experiments.rs` (until it reads a struct through
/// [`query::Query`], as the other routes do).
pub type Params = Query<HashMap<String, String>>;

/// Unknown parameters of an untyped query are errors naming them (`api/experiments.rs`).
pub(super) fn only(q: &HashMap<String, String>, allowed: &[&str]) -> Result<(), ApiError> {
    match q.keys().find(|k| !allowed.contains(&k.as_str())) {
        Some(k) => Err(ApiError::parameter(k, query::unknown(allowed))),
        None => Ok(()),
    }
}

/// The query of `POST /api/v1/jobs`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[derive(utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct CreateParams {
    /// Default true: a model or simulation job identical to one of the lab's (same content hash, not failed or cancelled) is not run again, the existing job is returned (200). false: always create. Experiments are never deduplicated (a repeat is a new measurement).
    #[param(inline)]
    dedup: Option<Flag>,
}

/// The query of `GET /api/v1/jobs`.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct ListParams {
    /// Only jobs of this kind.
    #[param(inline)]
    kind: Option<KindWord>,
    /// Only jobs in this status.
    #[param(inline)]
    status: Option<JobStatusWord>,
    /// Only jobs at this volume fraction.
    #[param(inline)]
    phi: Option<Finite>,
    /// Only jobs with this tag.
    #[param(inline)]
    tag: Option<String>,
    /// Jobs per page (default 50).
    #[param(inline)]
    limit: Option<Int<1, 500>>,
    /// `next_cursor` of the previous page (opaque: the last job of that page).
    #[param(inline)]
    cursor: Option<String>,
}

impl Choice for Kind {
    const NAMES: &'static [&'static str] = &["gw", "dem", "experiment", "fit"];
    fn choose(word: &str) -> Option<Self> {
        [Kind::Gw, Kind::Dem, Kind::Experiment, Kind::Fit]
            .into_iter()
            .find(|k| k.as_str() == word)
    }
}

impl Choice for JobStatus {
    const NAMES: &'static [&'static str] = &[
        "queued",
        "running",
        "cancel_requested",
        "succeeded",
        "failed",
        "cancelled",
        "awaiting_data",
    ];
    fn choose(word: &str) -> Option<Self> {
        JobStatus::parse(word)
    }
}

/// The query of `GET /api/v1/jobs/{id}/series`.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct SeriesParams {
    #[param(inline)]
    theta_deg: Option<Finite>,
    #[param(inline)]
    from_strain: Option<Finite>,
    #[param(inline)]
    to_strain: Option<Finite>,
    /// Downsample for display: each angle gets an equal share (at least its first and last point); omit for full resolution
    #[param(inline)]
    max_points: Option<Int<2, 10_000_000>>,
    /// csv (default) or json
    #[param(inline)]
    format: Option<FormatWord>,
}

impl Choice for Format {
    const NAMES: &'static [&'static str] = &["csv", "json"];
    fn choose(word: &str) -> Option<Self> {
        match word {
            "csv" => Some(Format::Csv),
            "json" => Some(Format::Json),
            _ => None,
        }
    }
}

const MAX_IDEMPOTENCY_KEY: usize = 200;

/// Submit a job.
#[utoipa::path(post, path = "/api/v1/jobs", tag = "jobs",
    params(CreateParams,
        ("Idempotency-Key" = Option<String>, Header, description = "A retry with the same key returns the first response and creates nothing"),
    ),
    request_body(content = crate::job::JobSpec, content_type = "application/json"),
    responses(
        (status = 201, description = "Created (stored before this answer)", body = JobView),
        (status = 200, description = "An identical job of the lab exists (dedup)", body = JobView),
        (status = 400, description = "Malformed JSON or parameter", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Idempotency key reused for another job", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body too large", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "The job breaks a rule; `errors` names the fields", body = Problem, content_type = "application/problem+json"),
        (status = 507, description = "The lab's storage quota would be passed; `errors` names it", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn create_job(
    State(state): State<AppState>,
    caller: Caller,
    query::Query(q): query::Query<CreateParams>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let body = body.map_err(|e| match e.status() {
        StatusCode::PAYLOAD_TOO_LARGE => ApiError::TooLarge(state.limits.body_bytes),
        _ => ApiError::Malformed(e.body_text()),
    })?;
    let text = std::str::from_utf8(&body)
        .map_err(|e| ApiError::Malformed(format!("the body is not UTF-8: {e}")))?;
    // A fit's target is read from the store and written into its spec first.
    let resolved = super::fit::resolve(&state, &caller, text).await?;
    let spec = job::parse(resolved.as_deref().unwrap_or(text))?;
    // A state file is read now: its contents are pinned into the spec (and its hash), and
    // its particles counted for the estimate.
    let (spec, file_particles) = crate::dem::initial::pin(spec, &state.limits.initial_states)?;
    let estimate = super::estimate::of(&state, &spec, file_particles);
    super::estimate::check(&state.limits, &estimate)?;
    let max_points = check_points_quota(&state, &caller.lab, estimate.points).await?;
    // Deduplication is on by default for computations; an experiment is a measurement, and a
    // second one with the same protocol is new data.
    let dedup = q.dedup.is_none_or(|Flag(d)| d) && spec.kind != Kind::Experiment;
    let key = match headers.get("idempotency-key") {
        None => None,
        Some(v) => {
            let k = v
                .to_str()
                .ok()
                .filter(|k| !k.is_empty() && k.len() <= MAX_IDEMPOTENCY_KEY)
                .ok_or_else(|| {
                    ApiError::parameter(
                        "Idempotency-Key",
                        format!("must be 1 to {MAX_IDEMPOTENCY_KEY} visible ASCII characters"),
                    )
                })?;
            Some(k.to_string())
        }
    };
    let hash = spec.hash().to_string();
    let canonical =
        serde_json::to_value(spec.spec()).map_err(|e| ApiError::Internal(e.to_string()))?;
    // A retry with a known key answers as the first request did, before anything else.
    if let Some(k) = &key
        && let Some((job, body)) = state.store.by_idempotency_key(&caller.lab, k).await?
    {
        return replay_idempotent(job, body, &canonical);
    }
    if dedup && let Some(existing) = state.store.find_reusable(&caller.lab, &hash).await? {
        return Ok((StatusCode::OK, Json(JobView::new(existing))).into_response());
    }
    let new = NewJob {
        kind: spec.kind.as_str().to_string(),
        spec_submitted: text.to_string(),
        spec_canonical: canonical.clone(),
        spec_hash: hash.clone(),
        phi: spec.phi,
        label: spec.label.clone(),
        tags: spec.tags.clone(),
        // The executor's policy: short estimates in the fast lane, long simulations local or
        // on the cluster.
        priority: state.queue.priority(&spec, &estimate),
        // An experiment waits for its data; no worker ever claims it.
        status: match spec.kind {
            Kind::Experiment => JobStatus::AwaitingData,
            Kind::Gw | Kind::Dem | Kind::Fit => JobStatus::Queued,
        },
        lab: caller.lab.clone(),
        token: caller.token.as_ref().map(|t| ActiveBudget {
            token_id: t.id.clone(),
            max_active: t.limits.max_active_jobs,
            root_id: t.root_id.clone(),
            root_max_active: t.root_limits.max_active_jobs,
        }),
        // Checked again in the inserting transaction: parallel submissions cannot pass it.
        estimated_points: estimate.points.ceil().min(i64::MAX as f64) as i64,
        max_points: Some(max_points),
        estimate: serde_json::to_value(&estimate).ok(),
    };
    let render =
        |job: &JobRecord| serde_json::to_string(&JobView::new(job.clone())).unwrap_or_default();
    let (job, stored, created) = state
        .store
        .insert_job(
            &new,
            key.as_deref().map(|k| (k, &render as RenderResponse<'_>)),
        )
        .await?;
    if !created {
        return replay_idempotent(job, stored.unwrap_or_default(), &canonical);
    }
    state.hub.publish_status(&job);
    state.queue.notify();
    let body = stored.unwrap_or_else(|| render(&job));
    Ok(created_response(&job.id, body))
}

/// A job whose points would take the lab past its storage quota is refused (507): the
/// points its jobs stored, plus those its queued and running jobs are estimated to store
/// still, plus this job's estimate. Returns the quota (the store checks it again, atomically,
/// when it inserts the job).
async fn check_points_quota(state: &AppState, lab: &str, points: f64) -> Result<i64, ApiError> {
    let quota = state
        .store
        .lab_quota(lab)
        .await?
        .max_points
        .unwrap_or(state.limits.lab_max_points);
    if points <= 0.0 {
        return Ok(quota);
    }
    let used = state.store.lab_points_committed(lab).await?;
    if used as f64 + points > quota as f64 {
        let asked = points.ceil().min(i64::MAX as f64) as i64;
        return Err(ApiError::InsufficientStorage {
            quota: "max_points".into(),
            message: format!(
                "the lab {lab} holds {used} points (stored, and still to come from its queued \
                 and running jobs); this job's estimated {asked} more would pass its quota of \
                 {quota} (max_points): wait for queued jobs, delete finished ones or ask for a \
                 larger quota"
            ),
            used,
            asked,
            limit: quota,
        });
    }
    Ok(quota)
}

/// The stored first response of an idempotency key, if the retry asks for the same job
/// (the whole canonical spec, label and tags included), else 409.
fn replay_idempotent(
    job: JobRecord,
    body: String,
    canonical: &serde_json::Value,
) -> Result<Response, ApiError> {
    if &job.spec != canonical {
        return Err(ApiError::Conflict(
            "this Idempotency-Key was used for a different job".into(),
        ));
    }
    let body = if body.is_empty() {
        serde_json::to_string(&JobView::new(job.clone())).unwrap_or_default()
    } else {
        body
    };
    Ok(created_response(&job.id, body))
}

/// `201 Created` with the job's JSON and its Location.
fn created_response(id: &str, body: String) -> Response {
    let mut response = (StatusCode::CREATED, body).into_response();
    let headers = response.headers_mut();
    headers.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    if let Ok(location) = HeaderValue::from_str(&format!("/api/v1/jobs/{id}")) {
        headers.insert(header::LOCATION, location);
    }
    response
}

/// List jobs, newest first, with cursor pagination.
#[utoipa::path(get, path = "/api/v1/jobs", tag = "jobs",
    params(ListParams),
    responses(
        (status = 200, body = JobList),
        (status = 400, body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn list_jobs(
    State(state): State<AppState>,
    caller: Caller,
    query::Query(q): query::Query<ListParams>,
) -> Result<Json<JobList>, ApiError> {
    // The cursor names the last job of the previous page, one of the caller's lab: it
    // tells nothing of other labs (a global sequence number would count their jobs).
    let before = match &q.cursor {
        None => None,
        Some(c) => Some(
            state
                .store
                .job_position(&caller.lab, c)
                .await?
                .ok_or_else(|| {
                    ApiError::parameter("cursor", "not a cursor of this listing (use next_cursor)")
                })?,
        ),
    };
    let filter = JobFilter {
        kind: q.kind.map(|OneOf(k)| k.as_str().to_string()),
        status: q.status.map(|OneOf(s)| s),
        phi: q.phi.map(|Finite(x)| x),
        tag: q.tag,
        before,
        limit: q.limit.map_or(50, |Int(n)| n),
        lab: Some(caller.lab),
    };
    let (jobs, next) = state.store.list_jobs(&filter).await?;
    let next_cursor = next.and(jobs.last()).map(|j| j.id.clone());
    Ok(Json(JobList {
        jobs: jobs.into_iter().map(JobView::new).collect(),
        next_cursor,
    }))
}

/// One job: status, progress, ETA, timings, errors.
#[utoipa::path(get, path = "/api/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path)),
    responses((status = 200, body = JobView), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_job(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<JobView>, ApiError> {
    Ok(Json(JobView::new(state.store.job(&id).await?)))
}

/// Cancel: a queued job at once, a running one within one output batch.
#[utoipa::path(post, path = "/api/v1/jobs/{id}/cancel", tag = "jobs",
    params(("id" = String, Path)),
    responses(
        (status = 202, body = JobView),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Already finished", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn cancel_job(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<(StatusCode, Json<JobView>), ApiError> {
    let job = state.store.request_cancel(&id).await?;
    state.queue.cancel_local(&id);
    state.hub.publish_status(&job);
    Ok((StatusCode::ACCEPTED, Json(JobView::new(job))))
}

/// Delete a finished job (or one whose cancel was asked: a job stuck on a full store) and
/// its series.
#[utoipa::path(delete, path = "/api/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path)),
    responses(
        (status = 204, description = "Deleted"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Queued or running and not cancelled", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn delete_job(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    state.store.delete_job(&id).await?;
    // A job deleted while its cancel was pending: its worker here stops at once.
    state.queue.cancel_local(&id);
    state.queue.remove_files(&id);
    Ok(StatusCode::NO_CONTENT)
}

/// The analysis summary, accuracy and timing of a finished job.
#[utoipa::path(get, path = "/api/v1/jobs/{id}/summary", tag = "jobs",
    params(("id" = String, Path)),
    responses(
        (status = 200, body = SummaryView),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "No summary yet", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get_summary(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<SummaryView>, ApiError> {
    let job = state.store.job(&id).await?;
    match state.store.summary(&id).await? {
        Some((summary, accuracy, timing)) => Ok(Json(SummaryView {
            job_id: id,
            summary,
            accuracy,
            timing,
        })),
        None => Err(ApiError::Conflict(format!(
            "the job has no summary yet (status {})",
            job.status.as_str()
        ))),
    }
}

/// A simulation's preshear: η12 against preshear strain (mean over replicas), with η12_SS
/// and the window of strain it is the mean of, from the moment every replica's preshear is
/// done (before the job ends: the branches are normalised by this η12_SS).
#[utoipa::path(get, path = "/api/v1/jobs/{id}/preshear", tag = "jobs",
    params(("id" = String, Path)),
    responses(
        (status = 200, body = crate::dem::job::PreshearSeries),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "No preshear series: not a simulation, or its preshear is not done yet", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get_preshear(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<crate::dem::job::PreshearSeries>, ApiError> {
    let job = state.store.job(&id).await?;
    match state.store.preshear_series(&id).await? {
        Some(series) => Ok(Json(series)),
        None if job.kind != "dem" => Err(ApiError::Conflict(format!(
            "only simulations keep a preshear series; this job is a {} job",
            job.kind
        ))),
        None => Err(ApiError::Conflict(format!(
            "the simulation's preshear is not done yet (status {})",
            job.status.as_str()
        ))),
    }
}

/// Rows per database page while streaming a series.
const PAGE: i64 = 2000;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Format {
    Csv,
    Json,
}

struct SeriesStream {
    state: AppState,
    job: String,
    filter: SeriesFilter,
    format: Format,
    after: i64,
    /// Per angle (by bit pattern): points seen, points in all, stride (empty: keep all).
    seen: HashMap<u64, (i64, i64, i64)>,
    stage: u8,
    first_row: bool,
    /// A program job: the program columns (docs/programs.md) instead of θ's.
    programs: bool,
}

impl SeriesStream {
    fn keep(&mut self, p: &Point) -> bool {
        let Some(entry) = self.seen.get_mut(&p.theta_deg.to_bits()) else {
            return true;
        };
        let (index, total, stride) = *entry;
        entry.0 += 1;
        index % stride == 0 || index + 1 == total
    }

    async fn next_chunk(&mut self) -> Option<Result<Bytes, std::io::Error>> {
        match self.stage {
            0 => {
                self.stage = 1;
                let head = match self.format {
                    Format::Csv if self.programs => {
                        format!("{}\n", crate::output::program_csv_header())
                    }
                    Format::Csv => format!("{}\n", csv_header()),
                    Format::Json => {
                        let names: Vec<&str> = if self.programs {
                            crate::series::program_columns().collect()
                        } else {
                            csv_columns().collect()
                        };
                        let columns: Vec<serde_json::Value> = names
                            .into_iter()
                            .map(|c| serde_json::json!({"name": c, "unit": unit(c)}))
                            .collect();
                        format!(
                            "{{\"job_id\":{},\"columns\":{},\"rows\":[",
                            serde_json::Value::String(self.job.clone()),
                            serde_json::Value::from(columns)
                        )
                    }
                };
                Some(Ok(Bytes::from(head)))
            }
            1 => {
                let page = match self
                    .state
                    .store
                    .points_page(&self.job, self.after, &self.filter, PAGE)
                    .await
                {
                    Ok(page) => page,
                    Err(e) => return Some(Err(std::io::Error::other(e.to_string()))),
                };
                if page.is_empty() {
                    self.stage = 2;
                    return Some(Ok(Bytes::new()));
                }
                self.after = page.last().map_or(self.after, |p| p.seq as i64);
                let kept: Vec<&Point> = page.iter().filter(|p| self.keep(p)).collect();
                let body = match self.format {
                    // The writers of `shearlab run`'s CSV, row for row.
                    Format::Csv if self.programs => {
                        let mut out = String::with_capacity(page.len() * 300);
                        let mut numbers = ShortestF64::new();
                        for p in kept {
                            crate::output::program_csv_row(&mut numbers, p, &mut out);
                            out.push('\n');
                        }
                        out.into_bytes()
                    }
                    Format::Json if self.programs => {
                        let mut out = String::with_capacity(page.len() * 300);
                        let mut numbers = ShortestF64::new();
                        for p in kept {
                            if !self.first_row {
                                out.push(',');
                            }
                            crate::output::program_json_row(&mut numbers, p, &mut out);
                            self.first_row = false;
                        }
                        out.into_bytes()
                    }
                    Format::Csv => {
                        let mut block = CsvBlock::with_rows(page.len());
                        CsvRows::new().push_all(kept.iter().copied(), &mut block);
                        block.into_vec()
                    }
                    Format::Json => {
                        let mut out = String::with_capacity(page.len() * 200);
                        let mut numbers = ShortestF64::new();
                        for p in kept {
                            if !self.first_row {
                                out.push(',');
                            }
                            json_row_with(&mut numbers, p, &mut out);
                            self.first_row = false;
                        }
                        out.into_bytes()
                    }
                };
                Some(Ok(Bytes::from(body)))
            }
            2 => {
                self.stage = 3;
                match self.format {
                    Format::Csv => None,
                    Format::Json => Some(Ok(Bytes::from_static(b"]}\n"))),
                }
            }
            _ => None,
        }
    }
}

/// A job's points, streamed row by row (never built whole in memory): CSV with the columns
/// of `shearlab run`, or JSON `{job_id, columns: [{name, unit}], rows: [[...]]}`.
#[utoipa::path(get, path = "/api/v1/jobs/{id}/series", tag = "jobs",
    params(SeriesParams,
        ("id" = String, Path),
    ),
    responses(
        (status = 200, description = "The series: CSV (`format=csv`, the default) or JSON (`format=json`)",
            content(("text/csv"), ("application/json"))),
        (status = 400, body = Problem, content_type = "application/problem+json"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get_series(
    State(state): State<AppState>,
    Path(id): Path<String>,
    query::Query(q): query::Query<SeriesParams>,
) -> Result<Response, ApiError> {
    let filter = SeriesFilter {
        theta_deg: q.theta_deg.map(|Finite(x)| x),
        from_strain: q.from_strain.map(|Finite(x)| x),
        to_strain: q.to_strain.map(|Finite(x)| x),
    };
    let format = q.format.map_or(Format::Csv, |OneOf(f)| f);
    let max_points = q.max_points.map(|Int(n)| n);
    let record = state.store.job(&id).await?;
    let programs = record.spec["protocol"].get("programs").is_some();
    // Downsampling: each angle gets an equal share of max_points (at least 2: its first
    // and last point) and keeps every k-th point of its own.
    let mut seen = HashMap::new();
    if let Some(max) = max_points {
        let counts = state.store.count_points(&id, &filter).await?;
        let share = (max / counts.len().max(1) as i64).max(2);
        for (theta, n) in counts {
            let stride = ((n + share - 1) / share).max(1);
            seen.insert(theta.to_bits(), (0, n, stride));
        }
    }
    let series = SeriesStream {
        state,
        job: id,
        filter,
        format,
        after: -1,
        seen,
        stage: 0,
        first_row: true,
        programs,
    };
    // A shutdown ends downloads too (the client sees a truncated body and can retry).
    let mut closing = series.state.closing.clone();
    let until_closing = async move { crate::queue::raised(&mut closing).await };
    let body = Body::from_stream(
        stream::unfold(series, |mut s| async move {
            s.next_chunk().await.map(|chunk| (chunk, s))
        })
        .take_until(until_closing),
    );
    let content_type = match format {
        Format::Csv => "text/csv; charset=utf-8",
        Format::Json => "application/json",
    };
    Ok(([(header::CONTENT_TYPE, content_type)], body).into_response())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_status_parameter_knows_every_status() {
        let names: Vec<&str> = JobStatus::ALL.iter().map(|s| s.as_str()).collect();
        assert_eq!(names, <JobStatus as Choice>::NAMES);
        for s in JobStatus::ALL {
            assert_eq!(JobStatus::choose(s.as_str()), Some(s));
        }
    }
}
