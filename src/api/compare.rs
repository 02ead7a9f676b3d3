//! `GET /api/v1/compare`: the experiment, DEM and GW series of the same φ and θ on one strain
//! axis, each normalised by its own η12_SS, with residuals against the experiment (or the
//! first source present) and each source's features side by side.
//!
//! Sources: the newest job of each kind with that φ, the angle in its protocol and points at
//! it (an experiment may still await other angles), unless `experiment=`, `dem=`, `gw=` name
//! the jobs. An experiment's η12_SS is that angle's own preshear value.

use axum::Json;
use axum::extract::State;
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::AppState;
use super::error::{ApiError, Problem};
use super::experiments::csv_response;
use super::query::{Choice, Finite, Int, OneOf, Query};
use crate::analysis::compare::{self, Source};
use crate::series::Point;
use crate::store::{JobFilter, JobRecord, SeriesFilter};

/// `Table` as a query parameter (an alias: the document derives from it).
type TableWord = OneOf<Table>;

const KINDS: [&str; 3] = ["experiment", "dem", "gw"];
/// The query of `GET /api/v1/compare`.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct CompareParams {
    #[param(inline)]
    phi: Finite,
    #[param(inline)]
    theta_deg: Finite,
    /// Experiment job id (default: the newest with data at phi, theta)
    #[param(inline)]
    experiment: Option<String>,
    /// DEM job id
    #[param(inline)]
    dem: Option<String>,
    /// GW job id (or a fit job's: the model at its fitted parameters)
    #[param(inline)]
    gw: Option<String>,
    /// json (default) or csv (header and units rows)
    #[param(inline)]
    format: Option<TableWord>,
    /// At most this many rows (for display)
    #[param(inline)]
    max_points: Option<Int<2, { i64::MAX }>>,
}

impl CompareParams {
    /// The job named for a kind of source, if any.
    fn named(&self, kind: &str) -> Option<&String> {
        match kind {
            "experiment" => self.experiment.as_ref(),
            "dem" => self.dem.as_ref(),
            _ => self.gw.as_ref(),
        }
    }
}

/// How the comparison is answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Table {
    Json,
    Csv,
}

impl Choice for Table {
    const NAMES: &'static [&'static str] = &["json", "csv"];
    fn choose(word: &str) -> Option<Self> {
        match word {
            "json" => Some(Table::Json),
            "csv" => Some(Table::Csv),
            _ => None,
        }
    }
}

/// A source found for the comparison: its job, its points at the angle, the η12_SS it is
/// normalised by, and its features and their errors at the angle.
struct Found {
    job: JobRecord,
    points: Vec<Point>,
    eta12_ss: f64,
    features: serde_json::Value,
    uncertainty: serde_json::Value,
}

/// One source of a comparison.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct CompareSource {
    pub kind: String,
    pub job_id: String,
    pub label: Option<String>,
    /// The η12_SS this source is normalised by, η0.
    pub eta12_ss: f64,
    pub points: usize,
    /// Its features at this angle (analysis summary), and for an experiment their errors.
    #[schema(value_type = Object)]
    pub features: serde_json::Value,
    /// The features' errors (an experiment's); `null` for a model.
    #[schema(value_type = Option<Object>)]
    pub uncertainty: serde_json::Value,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct CompareView {
    pub phi: f64,
    pub theta_deg: f64,
    /// The source the others are compared with (the axis is its strains).
    pub reference: String,
    pub sources: Vec<CompareSource>,
    /// `[{name, unit}]`; viscosities in units of each source's own η12_SS.
    #[schema(value_type = Vec<Object>)]
    pub columns: Vec<serde_json::Value>,
    #[schema(value_type = Vec<Vec<f64>>)]
    pub rows: Vec<Vec<Option<f64>>>,
    /// `[{column, rms, rows}]` of each residual column.
    #[schema(value_type = Vec<Object>)]
    pub rms_residuals: Vec<serde_json::Value>,
}

fn has_angle(job: &JobRecord, theta: f64) -> bool {
    let t = &job.spec["protocol"]["theta_deg"];
    match t.as_array() {
        Some(list) => list.iter().any(|v| v.as_f64() == Some(theta)),
        None => t.as_f64() == Some(theta),
    }
}

/// The source of one kind, if any.
async fn find(
    state: &AppState,
    lab: &str,
    kind: &str,
    id: Option<&String>,
    phi: f64,
    theta: f64,
) -> Result<Option<JobRecord>, ApiError> {
    let at = SeriesFilter {
        theta_deg: Some(theta),
        ..SeriesFilter::default()
    };
    if let Some(id) = id {
        // Another lab's job answers exactly as a job that does not exist.
        let job = state
            .store
            .job(id)
            .await
            .ok()
            .filter(|j| j.lab == lab)
            .ok_or_else(|| ApiError::parameter(kind, format!("no job {id}")))?;
        // A fit's series is a GW series (the model at the fitted parameters).
        let of_kind = job.kind == kind || (kind == "gw" && job.kind == "fit");
        if !of_kind || job.phi != phi || !has_angle(&job, theta) {
            return Err(ApiError::parameter(
                kind,
                format!("job {id} is not a {kind} job at phi = {phi} with theta_deg = {theta}"),
            ));
        }
        return Ok(Some(job));
    }
    let mut before = None;
    for _ in 0..20 {
        let (page, next) = state
            .store
            .list_jobs(&JobFilter {
                kind: Some(kind.into()),
                phi: Some(phi),
                before,
                limit: 50,
                lab: Some(lab.to_string()),
                ..JobFilter::default()
            })
            .await?;
        for job in page {
            if has_angle(&job, theta)
                && !state.store.count_points(&job.id, &at).await?.is_empty()
                && state.store.summary(&job.id).await?.is_some()
            {
                return Ok(Some(job));
            }
        }
        match next {
            Some(n) => before = Some(n),
            None => break,
        }
    }
    Ok(None)
}

async fn points_at(state: &AppState, id: &str, theta: f64) -> Result<Vec<Point>, ApiError> {
    let filter = SeriesFilter {
        theta_deg: Some(theta),
        ..SeriesFilter::default()
    };
    let mut out: Vec<Point> = Vec::new();
    let mut after = -1;
    loop {
        let page = state.store.points_page(id, after, &filter, 10_000).await?;
        let Some(last) = page.last() else { break };
        after = last.seq as i64;
        out.extend(page);
    }
    // Models and experiments store an angle in strain order already; make sure.
    out.sort_by(|a, b| a.strain.total_cmp(&b.strain));
    Ok(out)
}

/// Compare the sources of one protocol (φ, θ) on one strain axis.
#[utoipa::path(get, path = "/api/v1/compare", tag = "experiments",
    params(CompareParams,
    ),
    responses(
        (status = 200, description = "The sources on one strain axis (`format=csv`: the same rows as CSV with header and units rows)", content(
            (CompareView = "application/json"),
            (String = "text/csv"))),
        (status = 400, description = "A missing or bad parameter (phi, theta_deg, format, …)", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No source at this phi and theta", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "The sources together have more points at theta_deg than one response may read (--max-response-points); `errors[0].field` names the source with the most (experiment, dem or gw)", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn compare(
    State(state): State<AppState>,
    caller: super::auth::Caller,
    Query(q): Query<CompareParams>,
) -> Result<Response, ApiError> {
    let (Finite(phi), Finite(theta)) = (q.phi, q.theta_deg);
    let mut jobs = Vec::new();
    for kind in KINDS {
        if let Some(job) = find(&state, &caller.lab, kind, q.named(kind), phi, theta).await? {
            jobs.push((kind, job));
        }
    }
    within_budget(&state, &jobs, theta).await?;
    let mut found = Vec::new();
    for (_, job) in jobs {
        if let Some(source) = source_at(&state, job, theta).await? {
            found.push(source);
        }
    }
    if found.is_empty() {
        return Err(ApiError::NothingFound {
            field: "phi".into(),
            message: format!(
                "no experiment, DEM or GW job with data at phi = {phi}, theta_deg = {theta}"
            ),
        });
    }
    // Interpolating up to the budget's points is CPU work: off the async runtime.
    let max_points = q.max_points.map(Int::count);
    let csv = q.format == Some(OneOf(Table::Csv));
    let response = tokio::task::spawn_blocking(move || {
        let sources: Vec<Source<'_>> = found
            .iter()
            .map(|f| Source {
                name: f.job.kind.as_str(),
                eta12_ss: f.eta12_ss,
                points: &f.points,
            })
            .collect();
        let table = compare::compare(&sources, max_points);
        drop(sources);
        if csv {
            return csv_response(&table.columns, &table.rows);
        }
        Json(view_of(phi, theta, table, found)).into_response()
    })
    .await
    .map_err(|e| ApiError::Internal(format!("the comparison failed: {e}")))?;
    Ok(response)
}

/// Refuse a comparison that would read more points than one response may: the sources'
/// points at θ count together (the 422 names the source with the most).
async fn within_budget(
    state: &AppState,
    jobs: &[(&str, JobRecord)],
    theta: f64,
) -> Result<(), ApiError> {
    let at = SeriesFilter {
        theta_deg: Some(theta),
        ..SeriesFilter::default()
    };
    let mut counts = Vec::with_capacity(jobs.len());
    for (kind, job) in jobs {
        let n: i64 = state
            .store
            .count_points(&job.id, &at)
            .await?
            .iter()
            .map(|(_, n)| n)
            .sum();
        counts.push((*kind, u64::try_from(n).unwrap_or(0)));
    }
    let total = counts.iter().map(|(_, n)| n).sum();
    let largest = counts
        .iter()
        .max_by_key(|(_, n)| *n)
        .map_or("theta_deg", |(k, _)| k);
    let parts: Vec<String> = counts.iter().map(|(k, n)| format!("{k} {n}")).collect();
    super::budget::check(
        largest,
        total,
        state.limits.max_response_points,
        &format!(
            "the points at theta_deg = {theta} of every source are read: {}; \
             name a smaller job with {largest}=",
            parts.join(" + ")
        ),
    )
}

/// A job as a source at θ: its summary's features there and its η12_SS (none without them).
async fn source_at(
    state: &AppState,
    job: JobRecord,
    theta: f64,
) -> Result<Option<Found>, ApiError> {
    let Some((summary, accuracy, _)) = state.store.summary(&job.id).await? else {
        return Ok(None);
    };
    let at_angle = |v: &serde_json::Value| {
        v["angles"]
            .as_array()
            .and_then(|a| a.iter().find(|f| f["theta_deg"].as_f64() == Some(theta)))
            .cloned()
            .unwrap_or_default()
    };
    let (features, uncertainty) = (at_angle(&summary), at_angle(&accuracy));
    // An experiment's angle has its own preshear; models and simulations one for all.
    let ss = if job.kind == "experiment" {
        uncertainty["eta12_ss"].as_f64()
    } else {
        summary["eta12_ss"].as_f64()
    };
    let Some(eta12_ss) = ss.filter(|s| *s > 0.0) else {
        return Ok(None);
    };
    let points = points_at(state, &job.id, theta).await?;
    Ok(Some(Found {
        job,
        points,
        eta12_ss,
        features,
        uncertainty,
    }))
}

/// The JSON answer: the table, its residuals and the sources side by side.
fn view_of(phi: f64, theta: f64, table: compare::Comparison, found: Vec<Found>) -> CompareView {
    CompareView {
        phi,
        theta_deg: theta,
        reference: found[0].job.kind.clone(),
        columns: table
            .columns
            .iter()
            .map(|(n, u)| serde_json::json!({"name": n, "unit": u}))
            .collect(),
        rows: table.rows,
        rms_residuals: table
            .rms
            .iter()
            .map(|(c, r, n)| serde_json::json!({"column": c, "rms": r, "rows": n}))
            .collect(),
        sources: found
            .into_iter()
            .map(|f| CompareSource {
                kind: f.job.kind,
                job_id: f.job.id,
                label: f.job.label,
                eta12_ss: f.eta12_ss,
                points: f.points.len(),
                features: f.features,
                uncertainty: f.uncertainty,
            })
            .collect(),
    }
}
