//! Experiments: data uploads (`/api/v1/jobs/{id}/data`), their provenance, raw channels and
//! files, and the stage trajectory that realises a protocol (`/api/v1/jobs/{id}/trajectory`).
//!
//! Lifecycle of an experiment job: created `awaiting_data` (never queued: no engine runs);
//! each accepted file stores its angles' points, raw channels and provenance and re-analyses
//! the job in one transaction (the summary is there from the first file on); once every
//! angle of the protocol has data the job is `succeeded`. An angle is uploaded once (409
//! after); cancel abandons an experiment, delete removes it with its files.

use std::collections::HashMap;
use std::sync::Arc;

use axum::Json;
use axum::body::Bytes;
use axum::extract::{FromRequest, Multipart, Path, Query, Request, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use futures_util::StreamExt;
use serde::Serialize;
use sha2::{Digest, Sha256};
use utoipa::ToSchema;

use super::AppState;
use super::error::{ApiError, Problem};
use super::jobs::{JobView, Params};
use crate::experiment::columns::{ColumnMap, ForceAxes, InstrumentProfile};
use crate::experiment::convert::{AngleMeta, Converted, Measured, Options, Setup};
use crate::experiment::decode::Encoding;
use crate::experiment::ingest::{self, Preview};
use crate::experiment::table::Decimal;
use crate::experiment::{summary, trajectory};
use crate::job::{self, ExperimentPlan, Plan};
use crate::output::fmt_f64;
use crate::queue::LiveBatch;
use crate::store::uploads::memory_phase;
use crate::store::{Analysis, JobRecord, NewUpload, StoredAngle, UploadAngle, UploadRecord};

/// The upload parameters (query string or multipart text fields).
const UPLOAD_PARAMS: [&str; 11] = [
    "theta_deg",
    "program",
    "preshear_block",
    "rotation_block",
    "rotation_at_s",
    "eta12_ss_pa_s",
    "decimal",
    "columns",
    "force_axes",
    "encoding",
    "file_name",
];

/// An accepted upload.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct UploadView {
    pub upload: UploadRecord,
    /// The job after the upload (progress, status).
    pub job: JobView,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct UploadList {
    pub uploads: Vec<UploadRecord>,
}

fn number(params: &HashMap<String, String>, name: &str) -> Result<Option<f64>, ApiError> {
    params
        .get(name)
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    ApiError::parameter(
                        name,
                        format!("{} is not a finite number", crate::text::quote(v)),
                    )
                })
        })
        .transpose()
}

/// A block number parameter (1-based).
fn block_number(params: &HashMap<String, String>, name: &str) -> Result<Option<usize>, ApiError> {
    params
        .get(name)
        .map(|v| {
            v.trim()
                .parse::<usize>()
                .ok()
                .filter(|n| *n >= 1)
                .ok_or_else(|| {
                    ApiError::parameter(
                        name,
                        format!(
                            "{} is not a block number (1, 2, ... as the preview numbers them)",
                            crate::text::quote(v)
                        ),
                    )
                })
        })
        .transpose()
}

/// Refuse a file that would take the token over its upload bytes in the last 24 hours, with
/// the time until enough of the window's uploads age out — before the file is parsed. (The
/// storing transaction checks again, atomically, for uploads running in parallel.)
async fn upload_allowance(
    state: &AppState,
    token: &crate::store::TokenRecord,
    size: i64,
) -> Result<(), ApiError> {
    const DAY_MS: i64 = 86_400_000;
    let limit = token.limits.upload_bytes_per_day;
    let now = crate::store::now_ms();
    let window = state.store.uploads_since(&token.id, now - DAY_MS).await?;
    let used: i64 = window.iter().map(|(_, b)| b).sum();
    if used + size <= limit {
        return Ok(());
    }
    let message = format!(
        "this file ({size} bytes) would take the token over its {limit} bytes per 24 h ({used} used)"
    );
    if size > limit {
        // No wait helps; still 429, with a day, since the limit is the token's, not the file's.
        return Err(ApiError::TooManyRequests {
            message,
            retry_after_s: 86_400,
        });
    }
    // The oldest uploads leave the window first: wait until enough bytes have left it.
    let mut freed = 0;
    let mut until = now + DAY_MS;
    for (at, bytes) in &window {
        freed += bytes;
        if used - freed + size <= limit {
            until = at + DAY_MS;
            break;
        }
    }
    Err(ApiError::TooManyRequests {
        message,
        retry_after_s: ((until - now).max(1000) as u64).div_ceil(1000),
    })
}

/// An experiment job's conversion set-up: what the job says about the run, its instrument
/// profile, and what the analysis needs.
struct Experiment {
    setup: Setup,
    profile: Option<InstrumentProfile>,
    eta0_pa_s: f64,
    first_usable_strain: f64,
    angles: usize,
    /// A program job's programs (θ job: empty).
    programs: Vec<crate::job::program::Program>,
}

/// The plan of an experiment job.
async fn experiment(state: &AppState, id: &str) -> Result<ExperimentPlan, ApiError> {
    let record = state.store.job(id).await?;
    let job = job::from_value(record.spec.clone())
        .map_err(|e| ApiError::Internal(format!("stored spec: {e}")))?;
    match job.plan() {
        Plan::Experiment(plan) => Ok(plan.clone()),
        other => Err(ApiError::Conflict(format!(
            "the job is of kind {:?}: this resource exists for experiments only",
            other.kind().as_str()
        ))),
    }
}

async fn experiment_setup(state: &AppState, id: &str) -> Result<Experiment, ApiError> {
    let plan = experiment(state, id).await?;
    // The profile is part of the job's spec (not of the plan's physics): read it there.
    let record = state.store.job(id).await?;
    let profile = match record.spec.get("instrument_profile") {
        None | Some(serde_json::Value::Null) => None,
        Some(v) => Some(
            serde_json::from_value::<InstrumentProfile>(v.clone())
                .map_err(|e| ApiError::Internal(format!("stored instrument_profile: {e}")))?,
        ),
    };
    Ok(Experiment {
        setup: plan.conversion(),
        profile,
        eta0_pa_s: plan.eta0_pa_s(),
        first_usable_strain: plan.instrument.first_usable_strain,
        angles: plan.parts(),
        programs: plan.programs.clone(),
    })
}

/// A file and its parameters, as the request gave them.
struct UploadRequest {
    file: Spool,
    file_name: Option<String>,
    opts: Options,
}

/// A file as it arrived: written chunk by chunk into an anonymous temporary file (deleted
/// when dropped), hashed on the way, its size checked at every chunk — a file over the limit
/// is refused (413) at the chunk that passes it, never held in memory. The parse then reads
/// the spool once, line by line; the store takes its bytes from it.
struct Spool {
    file: tokio::fs::File,
    size: usize,
    sha256: String,
}

impl Spool {
    /// Take `chunks` (the raw body, or a multipart field) up to `limit` bytes.
    async fn take<E: std::fmt::Display>(
        mut chunks: impl futures_util::Stream<Item = Result<Bytes, E>> + Unpin,
        limit: usize,
        too_large: impl Fn(&E) -> bool,
        field: &str,
    ) -> Result<Spool, ApiError> {
        use tokio::io::AsyncWriteExt;
        let spool = tokio::task::spawn_blocking(tempfile::tempfile)
            .await
            .map_err(|e| ApiError::Internal(format!("spool task: {e}")))?
            .map_err(|e| ApiError::Internal(format!("a temporary file for the upload: {e}")))?;
        let mut file = tokio::fs::File::from_std(spool);
        let mut hash = Sha256::new();
        let mut size = 0usize;
        while let Some(chunk) = chunks.next().await {
            let chunk = chunk.map_err(|e| {
                if too_large(&e) {
                    ApiError::TooLarge(limit)
                } else {
                    ApiError::parameter(field, e.to_string())
                }
            })?;
            size += chunk.len();
            if size > limit {
                return Err(ApiError::TooLarge(limit));
            }
            hash.update(&chunk);
            file.write_all(&chunk)
                .await
                .map_err(|e| ApiError::Internal(format!("spooling the upload: {e}")))?;
        }
        file.flush()
            .await
            .map_err(|e| ApiError::Internal(format!("spooling the upload: {e}")))?;
        Ok(Spool {
            file,
            size,
            sha256: hex::encode(hash.finalize()),
        })
    }

    /// A reader from the start, for the blocking parse (the spool stays open).
    async fn reader(&self) -> Result<std::io::BufReader<std::fs::File>, ApiError> {
        use std::io::Seek;
        let io = |e: std::io::Error| ApiError::Internal(format!("reading the spooled upload: {e}"));
        let mut f = self.file.try_clone().await.map_err(io)?.into_std().await;
        tokio::task::spawn_blocking(move || {
            f.rewind()?;
            Ok(std::io::BufReader::with_capacity(1 << 16, f))
        })
        .await
        .map_err(|e| ApiError::Internal(format!("spool task: {e}")))?
        .map_err(io)
    }

    /// The bytes, for the store (the file is kept as received).
    async fn bytes(&self) -> Result<Vec<u8>, ApiError> {
        use std::io::Read;
        let mut r = self.reader().await?;
        let size = self.size;
        tokio::task::spawn_blocking(move || {
            let mut out = Vec::with_capacity(size);
            r.read_to_end(&mut out).map(|_| out)
        })
        .await
        .map_err(|e| ApiError::Internal(format!("spool task: {e}")))?
        .map_err(|e| ApiError::Internal(format!("reading the spooled upload: {e}")))
    }
}

fn too_large(status: StatusCode) -> bool {
    status == StatusCode::PAYLOAD_TOO_LARGE
}

/// The file and the text fields of a multipart form.
async fn multipart_fields(
    state: &AppState,
    request: Request,
    params: &mut HashMap<String, String>,
) -> Result<(Spool, Option<String>), ApiError> {
    let limit = state.limits.upload_bytes;
    let mut form = Multipart::from_request(request, state)
        .await
        .map_err(|e| ApiError::parameter("Content-Type", e.body_text()))?;
    let mut file: Option<(Spool, Option<String>)> = None;
    loop {
        let field = form.next_field().await.map_err(|e| {
            if too_large(e.status()) {
                ApiError::TooLarge(limit)
            } else {
                ApiError::parameter("body", e.body_text())
            }
        })?;
        let Some(field) = field else { break };
        let name = field.name().unwrap_or_default().to_string();
        let fname = field.file_name().map(str::to_string);
        if name == "file" {
            if file.is_some() {
                return Err(ApiError::parameter(
                    "file",
                    "one file per upload: several `file` fields",
                ));
            }
            let chunks = futures_util::stream::unfold(field, |mut f| async move {
                match f.chunk().await {
                    Ok(Some(c)) => Some((Ok(c), f)),
                    Ok(None) => None,
                    Err(e) => Some((Err(e), f)),
                }
            });
            let spool = Spool::take(
                Box::pin(chunks),
                limit,
                |e: &axum::extract::multipart::MultipartError| too_large(e.status()),
                "file",
            )
            .await?;
            file = Some((spool, fname));
            continue;
        }
        let data = field.bytes().await.map_err(|e| {
            if too_large(e.status()) {
                ApiError::TooLarge(limit)
            } else {
                ApiError::parameter(&name, e.body_text())
            }
        })?;
        if UPLOAD_PARAMS.contains(&name.as_str()) {
            if params.contains_key(&name) {
                return Err(ApiError::parameter(
                    &name,
                    "given both in the query string and in the form",
                ));
            }
            let text = String::from_utf8(data.to_vec())
                .map_err(|_| ApiError::parameter(&name, "not UTF-8 text"))?;
            // An empty form field is a field left blank: not given.
            if !text.trim().is_empty() {
                params.insert(name, text);
            }
        } else {
            return Err(ApiError::parameter(
                &name,
                format!(
                    "unknown form field; expected file, {}",
                    UPLOAD_PARAMS.join(", ")
                ),
            ));
        }
    }
    file.ok_or_else(|| ApiError::parameter("file", "the form has no `file` field"))
}

fn check_file_name(name: Option<&str>) -> Result<(), ApiError> {
    // The name goes back out in a Content-Disposition header: free text's rule (crate::text).
    match name {
        Some(n) => crate::text::check_free_text(n, crate::text::MAX_FILE_NAME_CHARS)
            .map_err(|m| ApiError::parameter("file_name", m)),
        None => Ok(()),
    }
}

/// The conversion options of the upload parameters.
fn options(params: &HashMap<String, String>) -> Result<Options, ApiError> {
    let decimal = match params.get("decimal") {
        None => None,
        Some(d) => Decimal::parse(d.trim()).ok_or_else(|| {
            ApiError::parameter(
                "decimal",
                format!("{} is not auto, point or comma", crate::text::quote(d)),
            )
        })?,
    };
    let theta_deg = match params.get("theta_deg") {
        None => Vec::new(),
        Some(v) => v
            .split(',')
            .map(|t| {
                t.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| {
                        ApiError::parameter(
                            "theta_deg",
                            format!(
                                "{} is not a finite number (theta_deg=90, or 90,180 one per block)",
                                crate::text::quote(t)
                            ),
                        )
                    })
            })
            .collect::<Result<_, _>>()?,
    };
    let columns = match params.get("columns") {
        None => ColumnMap::default(),
        Some(c) => ColumnMap::parse(c).map_err(|m| ApiError::parameter("columns", m))?,
    };
    let force_axes = match params.get("force_axes") {
        None => None,
        Some(a) => Some(ForceAxes::parse(a).ok_or_else(|| {
            ApiError::parameter(
                "force_axes",
                format!("{} is not flow or stage", crate::text::quote(a)),
            )
        })?),
    };
    let encoding = match params.get("encoding") {
        None => None,
        Some(e) => Some(Encoding::parse(e).ok_or_else(|| {
            ApiError::parameter(
                "encoding",
                format!("{e:?} is not utf-8, utf-16le, utf-16be, windows-1252 or latin-1"),
            )
        })?),
    };
    Ok(Options {
        encoding,
        theta_deg,
        rotation_at_s: number(params, "rotation_at_s")?,
        eta12_ss_pa_s: number(params, "eta12_ss_pa_s")?,
        decimal,
        columns,
        force_axes,
        program: match params.get("program") {
            None => None,
            Some(v) => Some(v.trim().parse::<usize>().map_err(|_| {
                ApiError::parameter(
                    "program",
                    format!("{v:?} is not a program's index (0, 1, ...)"),
                )
            })?),
        },
        preshear_block: block_number(params, "preshear_block")?,
        rotation_block: block_number(params, "rotation_block")?,
    })
}

/// The request of an upload or a preview: multipart (`file` field, the parameters as text
/// fields) or the raw file as the body, with the parameters in the query string.
async fn upload_request(
    state: &AppState,
    q: HashMap<String, String>,
    request: Request,
) -> Result<UploadRequest, ApiError> {
    super::jobs::only(&q, &UPLOAD_PARAMS)?;
    let is_multipart = request
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("multipart/form-data"));
    let mut params = q;
    let (file, mut file_name) = if is_multipart {
        multipart_fields(state, request, &mut params).await?
    } else {
        // Streamed: the body's chunks go to the spool as they come.
        let body = request.into_body().into_data_stream();
        let spool = Spool::take(
            body,
            state.limits.upload_bytes,
            |_: &axum::Error| false,
            "body",
        )
        .await?;
        (spool, None)
    };
    if let Some(n) = params.get("file_name") {
        file_name = Some(n.clone());
    }
    check_file_name(file_name.as_deref())?;
    Ok(UploadRequest {
        file,
        file_name,
        opts: options(&params)?,
    })
}

/// Upload one rheometer file (one angle, or several with a `theta_deg` column, per-block
/// metadata or a list of angles): multipart (`file` field, the parameters as text fields) or
/// the raw file as the body. All or nothing: a rejected file leaves no trace.
#[utoipa::path(post, path = "/api/v1/jobs/{id}/data", tag = "experiments",
    params(super::upload_params::UploadParams,
        ("id" = String, Path),
    ),
    request_body(content = String, description = "CSV with a units row or units in the header cells, a tab-separated instrument export (label column, intervals, `[step]` sections; UTF-8 or UTF-16 with BOM), or the JSON export form", content_type = "text/csv"),
    responses(
        (status = 201, description = "Stored and analysed", body = UploadView),
        (status = 400, description = "Bad parameter", body = Problem, content_type = "application/problem+json"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not an experiment, no longer awaiting data, or an angle already uploaded", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "File over the size or row limit", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Rejected file: `errors` lists every problem found (up to 50), each with its line, column and field", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn upload_data(
    State(state): State<AppState>,
    caller: super::auth::Caller,
    Path(id): Path<String>,
    // The documented parameters, checked as the document states them.
    super::query::Query(_): super::query::Query<super::upload_params::UploadParams>,
    Query(q): Params,
    request: Request,
) -> Result<Response, ApiError> {
    let req = upload_request(&state, q, request).await?;
    memory_phase(&id, "body spooled");
    let exp = experiment_setup(&state, &id).await?;
    let lab_quota = upload_quotas(&state, &caller, req.file.size as i64).await?;
    let converted = convert(&exp, &req).await?;
    memory_phase(&id, "converted");
    let content = req.file.bytes().await?;
    let new = new_upload(&caller, &req, &content, converted, lab_quota);
    let (eta0, first_usable) = (exp.eta0_pa_s, exp.first_usable_strain);
    let programs = exp.programs.clone();
    let analyse = move |angles: &[StoredAngle]| {
        if programs.is_empty() {
            analyse(angles, eta0, first_usable)
        } else {
            analyse_programs(angles, &programs, eta0, first_usable)
        }
    };
    let (upload, job, points) = state
        .store
        .insert_upload(&id, exp.angles, new, &analyse)
        .await?;
    publish(&state, &id, points, &job);
    let view = UploadView {
        upload,
        job: JobView::new(job),
    };
    Ok((StatusCode::CREATED, Json(view)).into_response())
}

/// Refuse a file the token's daily allowance or the lab's upload-bytes quota cannot take,
/// before it is parsed (the storing transaction checks both again, atomically). Returns the
/// lab's quota.
async fn upload_quotas(
    state: &AppState,
    caller: &super::auth::Caller,
    size: i64,
) -> Result<i64, ApiError> {
    if let Some(token) = &caller.token {
        upload_allowance(state, token, size).await?;
    }
    let limit = state
        .store
        .lab_quota(&caller.lab)
        .await?
        .max_upload_bytes
        .unwrap_or(state.limits.lab_max_upload_bytes);
    let used = state.store.lab_upload_bytes(&caller.lab).await?;
    if used.saturating_add(size) > limit {
        let q = crate::store::upload_quota(&caller.lab, used, size, limit);
        return Err(crate::store::StoreError::QuotaReached(q).into());
    }
    Ok(limit)
}

/// Decode, read and convert the file as it is read from its spool, off the async runtime
/// (CPU work).
async fn convert(exp: &Experiment, req: &UploadRequest) -> Result<Converted, ApiError> {
    let (input, setup, profile, opts) = (
        req.file.reader().await?,
        exp.setup.clone(),
        exp.profile.clone(),
        req.opts.clone(),
    );
    tokio::task::spawn_blocking(move || ingest::ingest_from(&setup, profile.as_ref(), input, &opts))
        .await
        .map_err(|e| ApiError::Internal(format!("conversion task: {e}")))?
        .map_err(ApiError::Data)
}

/// The converted file as the store takes it: the provenance completed with the file's
/// name, hash, size and the server's version; the caller's allowance and quota.
fn new_upload<'a>(
    caller: &super::auth::Caller,
    req: &UploadRequest,
    content: &'a [u8],
    converted: Converted,
    lab_max_upload_bytes: i64,
) -> NewUpload<'a> {
    let sha256 = req.file.sha256.clone();
    let mut provenance = converted.provenance;
    provenance["file_name"] = serde_json::json!(req.file_name);
    provenance["sha256"] = serde_json::json!(sha256);
    provenance["bytes"] = serde_json::json!(req.file.size);
    provenance["shearlab_version"] = serde_json::json!(env!("CARGO_PKG_VERSION"));
    NewUpload {
        token_id: caller.token_id().map(str::to_string),
        daily_bytes: caller.token.as_ref().map(|t| t.limits.upload_bytes_per_day),
        lab_max_upload_bytes: Some(lab_max_upload_bytes),
        file_name: req.file_name.clone(),
        sha256,
        content,
        provenance,
        angles: converted
            .angles
            .into_iter()
            .map(|a| UploadAngle {
                theta_deg: a.theta_deg,
                points: a.points,
                raw: a.raw,
            })
            .collect(),
    }
}

/// The new points to the job's live listeners (if any: a copy for nobody is not made),
/// then its new status.
fn publish(state: &AppState, id: &str, points: Vec<(u64, Measured)>, job: &JobRecord) {
    if state.hub.watching(id) {
        for (seq_first, m) in &points {
            for start in (0..m.len()).step_by(crate::engine::BATCH) {
                let end = (start + crate::engine::BATCH).min(m.len());
                let batch = (start..end)
                    .map(|i| m.point(i, seq_first + i as u64))
                    .collect();
                state
                    .hub
                    .publish_points(id, Arc::new(LiveBatch::new(batch)));
            }
        }
    }
    drop(points);
    state.hub.publish_status(job);
}

/// Read a file as an upload would, and store nothing: how it was read (encoding, format,
/// decimal separator, blocks, each column with its unit and the channel it was taken for),
/// its first rows as written and as numbers, what the conversion derives per angle, every
/// choice made, and every problem (the same the upload would answer with). The same body
/// and parameters as the upload; 200 whether or not the file would be accepted.
#[utoipa::path(post, path = "/api/v1/jobs/{id}/data/preview", tag = "experiments",
    params(super::upload_params::UploadParams,
        ("id" = String, Path),
    ),
    // Not required: an empty body is previewed too (its problem is that it is empty).
    request_body(content = Option<String>, description = "The file, as for the upload", content_type = "text/csv"),
    responses(
        (status = 200, description = "How the file reads, and its problems if any", body = Preview),
        (status = 400, description = "Bad parameter", body = Problem, content_type = "application/problem+json"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not an experiment", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "File over the size limit", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn preview_data(
    State(state): State<AppState>,
    Path(id): Path<String>,
    // The documented parameters, checked as the document states them.
    super::query::Query(_): super::query::Query<super::upload_params::UploadParams>,
    Query(q): Params,
    request: Request,
) -> Result<Json<Preview>, ApiError> {
    let req = upload_request(&state, q, request).await?;
    let exp = experiment_setup(&state, &id).await?;
    let input = req.file.reader().await?;
    let preview = tokio::task::spawn_blocking(move || {
        ingest::preview_from(&exp.setup, exp.profile.as_ref(), input, &req.opts)
    })
    .await
    .map_err(|e| ApiError::Internal(format!("preview task: {e}")))?;
    Ok(Json(preview))
}

/// The experiment's analysis as the store saves it: summary, accuracy (standard errors and
/// their sources), timing.
fn analyse(angles: &[StoredAngle], eta0: f64, first_usable: f64) -> Analysis {
    let start = std::time::Instant::now();
    let metas: Vec<Option<AngleMeta>> = angles
        .iter()
        .map(|a| serde_json::from_value(a.meta.clone()).ok())
        .collect();
    let inputs: Vec<(&Measured, &AngleMeta)> = angles
        .iter()
        .zip(&metas)
        .filter_map(|(a, m)| m.as_ref().map(|m| (&a.points, m)))
        .collect();
    let (summary, accuracy) = summary::summarize(&inputs, eta0, first_usable);
    let points: usize = angles.iter().map(|a| a.points.len()).sum();
    let to = |v: serde_json::Result<serde_json::Value>| v.unwrap_or(serde_json::Value::Null);
    Analysis {
        summary: to(serde_json::to_value(&summary)),
        accuracy: to(serde_json::to_value(&accuracy)),
        timing: serde_json::json!({"wall_s": start.elapsed().as_secs_f64(), "cpu_s": null, "points": points}),
    }
}

/// A program experiment's analysis: per program with data, the features of its segments
/// with their standard errors (`summary.programs`, the shape of a GW program job's, errors
/// added).
fn analyse_programs(
    angles: &[StoredAngle],
    programs: &[crate::job::program::Program],
    eta0: f64,
    first_usable: f64,
) -> Analysis {
    let start = std::time::Instant::now();
    let mut features = Vec::new();
    let mut points_count = 0;
    for a in angles {
        let Ok(meta) = serde_json::from_value::<AngleMeta>(a.meta.clone()) else {
            continue;
        };
        let Some(program) = meta.program.as_ref().and_then(|m| programs.get(m.program)) else {
            continue;
        };
        let points = a.points.to_points(0);
        points_count += points.len();
        features.push(crate::experiment::program::features(
            program,
            &points,
            &meta,
            eta0,
            first_usable,
        ));
    }
    features.sort_by_key(|f| f.program);
    let to = |v: serde_json::Result<serde_json::Value>| v.unwrap_or(serde_json::Value::Null);
    Analysis {
        summary: serde_json::json!({ "programs": to(serde_json::to_value(&features)) }),
        accuracy: serde_json::json!({
            "errors": "standard errors of one sample's noise (second differences within each \
                       segment) through local parabolas, with η12_SS's"
        }),
        timing: serde_json::json!({"wall_s": start.elapsed().as_secs_f64(), "cpu_s": null, "points": points_count}),
    }
}

/// The uploads of an experiment, with their provenance.
#[utoipa::path(get, path = "/api/v1/jobs/{id}/data", tag = "experiments",
    params(("id" = String, Path)),
    responses(
        (status = 200, body = UploadList),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not an experiment", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn list_data(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<UploadList>, ApiError> {
    experiment(&state, &id).await?;
    Ok(Json(UploadList {
        uploads: state.store.uploads(&id).await?,
    }))
}

/// One upload's provenance.
#[utoipa::path(get, path = "/api/v1/jobs/{id}/data/{upload_id}", tag = "experiments",
    params(("id" = String, Path), ("upload_id" = String, Path)),
    responses(
        (status = 200, body = UploadRecord),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get_upload(
    State(state): State<AppState>,
    Path((id, upload_id)): Path<(String, String)>,
) -> Result<Json<UploadRecord>, ApiError> {
    Ok(Json(state.store.upload(&id, &upload_id).await?))
}

/// The file as it was received (its SHA-256 is the upload's `sha256`).
#[utoipa::path(get, path = "/api/v1/jobs/{id}/data/{upload_id}/file", tag = "experiments",
    params(("id" = String, Path), ("upload_id" = String, Path)),
    responses(
        (status = 200, description = "The bytes", content_type = "application/octet-stream"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get_upload_file(
    State(state): State<AppState>,
    Path((id, upload_id)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    let record = state.store.upload(&id, &upload_id).await?;
    let bytes = state.store.upload_content(&id, &upload_id).await?;
    let name = record
        .file_name
        .unwrap_or_else(|| format!("{upload_id}.dat"));
    Ok((
        [
            (header::CONTENT_TYPE, "application/octet-stream".to_string()),
            (header::CONTENT_DISPOSITION, content_disposition(&name)),
        ],
        bytes,
    )
        .into_response())
}

/// `attachment` with the file's name as RFC 6266 has it: an ASCII `filename` for old
/// clients (other characters become `_`) and the exact name, UTF-8 percent-encoded, in
/// `filename*` (RFC 8187), so that any name makes a valid header.
pub fn content_disposition(name: &str) -> String {
    let ascii: String = name
        .chars()
        .map(|c| {
            if c.is_ascii() && !c.is_ascii_control() && c != '"' && c != '\\' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let mut encoded = String::with_capacity(name.len() * 3);
    for b in name.bytes() {
        // RFC 8187 attr-char: letters, digits and !#$&+-.^_`|~ go as they are.
        if b.is_ascii_alphanumeric() || b"!#$&+-.^_`|~".contains(&b) {
            encoded.push(b as char);
        } else {
            encoded.push_str(&format!("%{b:02X}"));
        }
    }
    format!("attachment; filename=\"{ascii}\"; filename*=UTF-8''{encoded}")
}

/// Points per page when reading an upload's series.
const PAGE: i64 = 5000;

/// The JSON form of an upload's series (`format=json`), as [`get_upload_series`] streams
/// it: the document's schema of it.
#[derive(Debug, Serialize, ToSchema)]
pub struct UploadSeriesJson {
    pub job_id: String,
    pub upload_id: String,
    /// Each column's name and unit (`raw:<name>` for a raw channel, in its file's unit).
    pub columns: Vec<SeriesColumn>,
    /// One row per point, the columns' values in order (`null` where a channel has none).
    pub rows: Vec<Vec<Option<f64>>>,
}

/// A column of [`UploadSeriesJson`].
#[derive(Debug, Serialize, ToSchema)]
pub struct SeriesColumn {
    pub name: String,
    pub unit: String,
}

/// One upload's derived series in Pa·s and in η0, beside its raw channels (file units), as
/// CSV with a units row, or JSON `{columns: [{name, unit}], rows}`.
#[utoipa::path(get, path = "/api/v1/jobs/{id}/data/{upload_id}/series", tag = "experiments",
    params(super::upload_params::UploadSeriesParams, ("id" = String, Path), ("upload_id" = String, Path)),
    responses(
        (status = 200, description = "The series: CSV with a units row (default), or with `format=json` `{job_id, upload_id, columns: [{name, unit}], rows}` (each row the columns' values, `null` where a channel has none)", content(
            (String = "text/csv"),
            (UploadSeriesJson = "application/json"))),
        (status = 400, description = "Bad parameter", body = Problem, content_type = "application/problem+json"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get_upload_series(
    State(state): State<AppState>,
    Path((id, upload_id)): Path<(String, String)>,
    // The documented parameters, checked as the document states them.
    super::query::Query(_): super::query::Query<super::upload_params::UploadSeriesParams>,
    Query(q): Params,
) -> Result<Response, ApiError> {
    if let Some(k) = q.keys().find(|k| k.as_str() != "format") {
        return Err(ApiError::parameter(k, "unknown parameter; expected format"));
    }
    let json = match q.get("format").map(String::as_str) {
        None | Some("csv") => false,
        Some("json") => true,
        Some(other) => {
            return Err(ApiError::parameter(
                "format",
                format!("{other:?} is not csv or json"),
            ));
        }
    };
    let record = state.store.upload(&id, &upload_id).await?;
    let eta0 = record.provenance["constants"]["eta0_pa_s"]
        .as_f64()
        .ok_or_else(|| ApiError::Internal("upload without eta0".into()))?;
    let raw_columns: Vec<(String, String)> = record.provenance["columns"]
        .as_array()
        .map(|cols| {
            cols.iter()
                .map(|c| {
                    (
                        c["name"].as_str().unwrap_or_default().to_string(),
                        c["unit"].as_str().unwrap_or_default().to_string(),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    let mut columns: Vec<(String, String)> = [
        ("line", "1"),
        ("theta_deg", "deg"),
        ("strain", "1"),
        ("eta12_pa_s", "Pa s"),
        ("eta32_pa_s", "Pa s"),
        ("eta12", "eta0"),
        ("eta32", "eta0"),
        ("eta12_err", "eta0"),
        ("eta32_err", "eta0"),
    ]
    .iter()
    .map(|(n, u)| (n.to_string(), u.to_string()))
    .collect();
    columns.extend(
        raw_columns
            .iter()
            .map(|(n, u)| (format!("raw:{n}"), u.clone())),
    );
    // Streamed page by page (an upload may hold millions of rows): memory stays at a page.
    let head = if json {
        let cols: Vec<serde_json::Value> = columns
            .iter()
            .map(|(n, u)| serde_json::json!({"name": n, "unit": u}))
            .collect();
        format!(
            "{{\"job_id\":{},\"upload_id\":{},\"columns\":{},\"rows\":[",
            serde_json::Value::String(id.clone()),
            serde_json::Value::String(upload_id.clone()),
            serde_json::Value::from(cols)
        )
    } else {
        csv_head(&columns)
    };
    let rows = UploadRows {
        state: state.clone(),
        id,
        after: record.seq_first - 1,
        last: record.seq_last,
        eta0,
        raw_columns,
        json,
        first: true,
        done: false,
    };
    let pages = futures_util::stream::unfold(rows, |mut rows| async move {
        rows.next_page().await.map(|chunk| (chunk, rows))
    });
    let tail = if json { "]}\n" } else { "" };
    let mut closing = state.closing.clone();
    let body = axum::body::Body::from_stream(
        futures_util::stream::iter([Ok::<_, std::io::Error>(Bytes::from(head))])
            .chain(pages)
            .chain(futures_util::stream::iter([Ok(Bytes::from_static(
                tail.as_bytes(),
            ))]))
            .take_until(async move { crate::queue::raised(&mut closing).await }),
    );
    let content_type = if json {
        "application/json"
    } else {
        "text/csv; charset=utf-8"
    };
    Ok(([(header::CONTENT_TYPE, content_type)], body).into_response())
}

/// The rows of an upload's series, read a page at a time.
struct UploadRows {
    state: AppState,
    id: String,
    after: i64,
    last: i64,
    eta0: f64,
    raw_columns: Vec<(String, String)>,
    json: bool,
    first: bool,
    done: bool,
}

impl UploadRows {
    /// The next page as text, `None` after the last.
    async fn next_page(&mut self) -> Option<Result<Bytes, std::io::Error>> {
        if self.done {
            return None;
        }
        let page = match self
            .state
            .store
            .points_with_raw(&self.id, self.after, self.last, PAGE)
            .await
        {
            Ok(page) => page,
            Err(e) => {
                self.done = true;
                return Some(Err(std::io::Error::other(e.to_string())));
            }
        };
        let Some(last) = page.last() else {
            self.done = true;
            return None;
        };
        self.after = last.0.seq as i64;
        let mut out = String::new();
        let mut buf = crate::output::ShortestF64::new();
        for (p, raw) in &page {
            let raw: serde_json::Value = raw
                .as_deref()
                .and_then(|r| serde_json::from_str(r).ok())
                .unwrap_or_default();
            let eta0 = self.eta0;
            let mut row = vec![
                raw["line"].as_f64(),
                Some(p.theta_deg),
                Some(p.strain),
                Some(p.eta12 * eta0),
                Some(p.eta32 * eta0),
                Some(p.eta12),
                Some(p.eta32),
                p.eta12_err,
                p.eta32_err,
            ];
            row.extend(self.raw_columns.iter().map(|(n, _)| raw[n].as_f64()));
            if self.json {
                if !self.first {
                    out.push(',');
                }
                out.push_str(&serde_json::to_string(&row).unwrap_or_default());
            } else {
                csv_row(&mut out, &mut buf, &row);
            }
            self.first = false;
        }
        Some(Ok(Bytes::from(out)))
    }
}

/// CSV with a header row and a units row; a missing value is an empty field.
pub fn csv_response(columns: &[(String, String)], rows: &[Vec<Option<f64>>]) -> Response {
    let mut out = csv_head(columns);
    let mut buf = crate::output::ShortestF64::new();
    for row in rows {
        csv_row(&mut out, &mut buf, row);
    }
    ([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], out).into_response()
}

/// The header row and the units row of [`csv_response`].
pub fn csv_head(columns: &[(String, String)]) -> String {
    let mut out = String::new();
    let names: Vec<&str> = columns.iter().map(|c| c.0.as_str()).collect();
    let units: Vec<&str> = columns.iter().map(|c| c.1.as_str()).collect();
    out.push_str(&names.join(","));
    out.push('\n');
    out.push_str(&units.join(","));
    out.push('\n');
    out
}

/// One row of [`csv_response`], appended to `out`.
pub fn csv_row(out: &mut String, buf: &mut crate::output::ShortestF64, row: &[Option<f64>]) {
    for (i, v) in row.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        match v {
            // Whole numbers (line numbers, angles) without a trailing ".0".
            Some(v) if v.fract() == 0.0 && v.abs() < 1e15 => {
                out.push_str(&format!("{}", *v as i64));
            }
            Some(v) => out.push_str(fmt_f64(buf, *v)),
            None => {}
        }
    }
    out.push('\n');
}

/// The stage programme of every angle of an experiment (or the one asked).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct TrajectoryView {
    pub job_id: String,
    pub gap_m: f64,
    pub stroke_m: f64,
    pub rate_per_s: f64,
    /// Units of the sampled columns.
    #[schema(value_type = Object)]
    pub units: serde_json::Value,
    /// A θ experiment's angles (empty for a program experiment).
    #[schema(value_type = Vec<Object>)]
    pub angles: Vec<trajectory::AnglePath>,
    /// A program experiment's programs (absent for a θ experiment): each one's samples with
    /// its segment, ψ, the force's direction under force control and the positions, `null`
    /// where the force, not the path, is held (docs/programs.md).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Vec<Object>>)]
    pub programs: Option<Vec<trajectory::ProgramPath>>,
}

/// The stage programme of a program experiment: per program its samples
/// ([`trajectory::program_path`]), as JSON or CSV.
fn program_trajectory(
    state: &AppState,
    id: String,
    q: &HashMap<String, String>,
    plan: &crate::job::ExperimentPlan,
    dt: f64,
    csv: bool,
) -> Result<Response, ApiError> {
    if q.contains_key("theta_deg") {
        return Err(ApiError::parameter(
            "theta_deg",
            "the job runs flow programs: choose one with program (its index)",
        ));
    }
    let n = plan.programs.len();
    let chosen: Vec<usize> = match q.get("program") {
        None => (0..n).collect(),
        Some(v) => match v.parse::<usize>() {
            Ok(k) if k < n => vec![k],
            _ => {
                return Err(ApiError::parameter(
                    "program",
                    format!(
                        "{v:?} is not the index of a program of the protocol (0 to {})",
                        n - 1
                    ),
                ));
            }
        },
    };
    let rate = plan.rate_per_s;
    let per_program = |k: usize| {
        let end = (plan.preshear_strain + plan.programs[k].strain()) / rate;
        ((end / dt).floor() as u64).saturating_add(2 + plan.programs[k].segments.len() as u64)
    };
    let asked = chosen
        .iter()
        .map(|&k| per_program(k))
        .fold(0u64, u64::saturating_add);
    super::budget::check(
        "dt_s",
        asked,
        state.limits.max_response_points,
        &format!(
            "{} program(s), {asked} samples of dt_s = {dt} s; a larger dt_s or one program \
             asks for less",
            chosen.len()
        ),
    )?;
    let (gap, stroke) = (plan.instrument.gap_m, plan.instrument.stroke_m);
    let preshear = plan.preshear_strain;
    let programs = plan.programs.clone();
    let path_of =
        move |k: usize| trajectory::program_path(gap, stroke, rate, preshear, k, &programs[k], dt);
    if csv {
        let columns: Vec<(String, String)> = [
            ("program", ""),
            ("segment", ""),
            ("t_s", "s"),
            ("strain", ""),
            ("direction_deg", "deg"),
            ("force_direction_deg", "deg"),
            ("x_m", "m"),
            ("z_m", "m"),
        ]
        .iter()
        .map(|(n, u)| (n.to_string(), u.to_string()))
        .collect();
        let body = super::budget::blocking_body(move |out| {
            out.write_all(csv_head(&columns).as_bytes())?;
            let mut buf = crate::output::ShortestF64::new();
            let mut text = String::new();
            for &k in &chosen {
                let p = path_of(k);
                for i in 0..p.t_s.len() {
                    let row = [
                        Some(k as f64),
                        p.segment[i].map(f64::from),
                        Some(p.t_s[i]),
                        Some(p.strain[i]),
                        p.direction_deg[i],
                        p.force_direction_deg[i],
                        p.x_m[i],
                        p.z_m[i],
                    ];
                    csv_row(&mut text, &mut buf, &row);
                    if text.len() >= 1 << 16 {
                        out.write_all(text.as_bytes())?;
                        text.clear();
                    }
                }
            }
            out.write_all(text.as_bytes())
        });
        return Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], body).into_response());
    }
    let head = serde_json::json!({
        "job_id": id,
        "gap_m": gap,
        "stroke_m": stroke,
        "rate_per_s": rate,
        "units": {"t_s": "s", "x_m": "m", "z_m": "m", "direction_deg": "deg"},
        "angles": [],
    });
    let body = super::budget::blocking_body(move |out| {
        let head = serde_json::to_string(&head)?;
        out.write_all(head.strip_suffix('}').unwrap_or(&head).as_bytes())?;
        out.write_all(b",\"programs\":[")?;
        for (i, &k) in chosen.iter().enumerate() {
            if i > 0 {
                out.write_all(b",")?;
            }
            serde_json::to_writer(&mut *out, &path_of(k))?;
        }
        out.write_all(b"]}")
    });
    Ok(([(header::CONTENT_TYPE, "application/json")], body).into_response())
}

/// Stage displacements (x along the preshear direction e1, z along e3) versus time that
/// realise the protocol, with start positions that centre each path in the stroke.
#[utoipa::path(get, path = "/api/v1/jobs/{id}/trajectory", tag = "experiments",
    params(super::upload_params::TrajectoryParams, ("id" = String, Path)),
    responses(
        (status = 200, description = "The stage paths: JSON (the default) or CSV (`format=csv`)",
            content((TrajectoryView = "application/json"), ("text/csv"))),
        (status = 400, body = Problem, content_type = "application/problem+json"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "More samples (angles × samples per angle) than one response may hold (--max-response-points); `errors[0].field` is dt_s", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not an experiment", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get_trajectory(
    State(state): State<AppState>,
    Path(id): Path<String>,
    // The documented parameters, checked as the document states them.
    super::query::Query(_): super::query::Query<super::upload_params::TrajectoryParams>,
    Query(q): Params,
) -> Result<Response, ApiError> {
    if let Some(k) = q
        .keys()
        .find(|k| !["theta_deg", "program", "dt_s", "format"].contains(&k.as_str()))
    {
        return Err(ApiError::parameter(
            k,
            "unknown parameter; expected theta_deg, program, dt_s, format",
        ));
    }
    let csv = match q.get("format").map(String::as_str) {
        None | Some("json") => false,
        Some("csv") => true,
        Some(other) => {
            return Err(ApiError::parameter(
                "format",
                format!("{other:?} is not json or csv"),
            ));
        }
    };
    let plan = experiment(&state, &id).await?;
    let (instrument, rate) = (plan.instrument, plan.rate_per_s);
    let end_s = plan.duration_s();
    let dt = number(&q, "dt_s")?.unwrap_or(0.01 / rate);
    if !(dt > 0.0 && (end_s / dt).is_finite()) {
        return Err(ApiError::parameter(
            "dt_s",
            format!("{dt} must be > 0 and give a finite number of samples over {end_s} s"),
        ));
    }
    if !plan.programs.is_empty() {
        return program_trajectory(&state, id, &q, &plan, dt, csv);
    }
    if q.contains_key("program") {
        return Err(ApiError::parameter(
            "program",
            "the job is a θ experiment: choose an angle with theta_deg",
        ));
    }
    let thetas: Vec<f64> = match number(&q, "theta_deg")? {
        None => plan.theta_deg.clone(),
        Some(t) if plan.theta_deg.contains(&t) => vec![t],
        Some(t) => {
            return Err(ApiError::parameter(
                "theta_deg",
                format!("{t} is not an angle of the protocol"),
            ));
        }
    };
    // The budget is over every angle the answer holds: every dt_s over the run, plus the
    // rotation and the end (saturating: a tiny dt_s is a huge count, not an overflow).
    let per_angle = ((end_s / dt).floor() as u64).saturating_add(3);
    let asked = per_angle.saturating_mul(thetas.len() as u64);
    super::budget::check(
        "dt_s",
        asked,
        state.limits.max_response_points,
        &format!(
            "{} angle(s) × {per_angle} samples of dt_s = {dt} s over {end_s} s; \
             a larger dt_s or one theta_deg asks for less",
            thetas.len()
        ),
    )?;
    // Each angle's path is made and written in turn, off the runtime, and streamed.
    let (gap, stroke) = (instrument.gap_m, instrument.stroke_m);
    let (preshear, strain) = (plan.preshear_strain, plan.strain);
    let path_of = move |t: f64| trajectory::path(gap, stroke, rate, preshear, strain, t, dt);
    if csv {
        let columns: Vec<(String, String)> = [
            ("theta_deg", "deg"),
            ("t_s", "s"),
            ("x_m", "m"),
            ("z_m", "m"),
        ]
        .iter()
        .map(|(n, u)| (n.to_string(), u.to_string()))
        .collect();
        let body = super::budget::blocking_body(move |out| {
            out.write_all(csv_head(&columns).as_bytes())?;
            let mut buf = crate::output::ShortestF64::new();
            let mut text = String::new();
            for &t in &thetas {
                let a = path_of(t);
                for k in 0..a.t_s.len() {
                    let row = [
                        Some(a.theta_deg),
                        Some(a.t_s[k]),
                        Some(a.x_m[k]),
                        Some(a.z_m[k]),
                    ];
                    csv_row(&mut text, &mut buf, &row);
                    if text.len() >= 1 << 16 {
                        out.write_all(text.as_bytes())?;
                        text.clear();
                    }
                }
            }
            out.write_all(text.as_bytes())
        });
        return Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], body).into_response());
    }
    // The JSON of a TrajectoryView, written one angle at a time.
    let head = serde_json::json!({
        "job_id": id,
        "gap_m": gap,
        "stroke_m": stroke,
        "rate_per_s": rate,
        "units": {"t_s": "s", "x_m": "m", "z_m": "m", "velocity": "m/s"},
    });
    let body = super::budget::blocking_body(move |out| {
        let head = serde_json::to_string(&head)?;
        out.write_all(head.strip_suffix('}').unwrap_or(&head).as_bytes())?;
        out.write_all(b",\"angles\":[")?;
        for (k, &t) in thetas.iter().enumerate() {
            if k > 0 {
                out.write_all(b",")?;
            }
            serde_json::to_writer(&mut *out, &path_of(t))?;
        }
        out.write_all(b"]}")
    });
    Ok(([(header::CONTENT_TYPE, "application/json")], body).into_response())
}
