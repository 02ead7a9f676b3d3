//! The OpenAPI description, generated from the handlers and types (utoipa). The committed
//! `api/openapi.yaml` must equal [`yaml`]; a test enforces it (`shearlab openapi` rewrites it).

use axum::Json;
use utoipa::OpenApi;

#[derive(OpenApi)]
#[openapi(
    info(title = "shearlab", description = "Rheology of dense suspensions under shear rotation: jobs, series, live streams, experiment uploads and comparisons."),
    paths(
        super::jobs::create_job,
        super::jobs::list_jobs,
        super::jobs::get_job,
        super::jobs::cancel_job,
        super::jobs::delete_job,
        super::jobs::get_summary,
        super::jobs::get_series,
        super::provenance::get_provenance,
        super::experiments::upload_data,
        super::experiments::list_data,
        super::experiments::get_upload,
        super::experiments::get_upload_file,
        super::experiments::get_upload_series,
        super::experiments::get_trajectory,
        super::compare::compare,
        super::figures::get_polar,
        super::figures::get_figure,
        super::stream::stream_job,
        super::stream::events,
        super::healthz,
        super::metrics::metrics,
        openapi_json,
    ),
    components(schemas(crate::job::JobSpec, super::jobs::JobView, super::jobs::JobList,
        super::jobs::SummaryView, super::error::Problem, crate::queue::JobEvent,
        super::experiments::UploadView, super::experiments::UploadList, crate::store::UploadRecord,
        super::experiments::TrajectoryView, super::compare::CompareView, super::compare::CompareSource,
        crate::figures::PolarGrid)),
    tags((name = "jobs"), (name = "experiments"), (name = "streams"), (name = "figures"), (name = "service")),
)]
pub struct ApiDoc;

/// The document as JSON text.
pub fn json() -> String {
    ApiDoc::openapi().to_pretty_json().unwrap_or_default()
}

/// The document as YAML text (the committed `api/openapi.yaml`).
pub fn yaml() -> String {
    ApiDoc::openapi().to_yaml().unwrap_or_default()
}

/// This document.
#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "service",
    responses((status = 200, description = "OpenAPI 3.1 document", content_type = "application/json")))]
pub async fn openapi_json() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}
