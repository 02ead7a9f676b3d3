//! The API's one error type, mapped to `application/problem+json` (RFC 9457) in one place.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use crate::experiment::DataErrorKind;
use crate::job::JobError;
use crate::store::StoreError;
use crate::text::bounded;

/// One offending field.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ProblemField {
    /// Field path, e.g. `protocol.theta_deg[3]`, or the query parameter's name.
    pub field: String,
    pub message: String,
    /// Line and column (field number) in an uploaded file, 1-based, when the error has a place.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub line: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub column: Option<usize>,
}

/// Problem details.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Problem {
    #[serde(rename = "type")]
    pub kind: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub errors: Vec<ProblemField>,
    /// A storage quota's figures (507): which quota, what the lab holds, what the request
    /// asked for, the limit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub quota: Option<QuotaFigures>,
    /// A job refused for its cost: the estimate (`job::cost::Estimate`, as in the 201
    /// response) and the limit it passed (`{name, value, estimated, unit}`).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub estimate: Option<serde_json::Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub limit: Option<serde_json::Value>,
}

/// The figures of a storage quota a request would pass.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct QuotaFigures {
    /// `max_points` or `max_upload_bytes`.
    pub quota: String,
    /// What the lab holds (points: stored, and still to come from its queued and running
    /// jobs; upload bytes: stored files).
    pub used: i64,
    /// What the request adds.
    pub asked: i64,
    pub limit: i64,
}

#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    #[error("the request body is not valid JSON: {0}")]
    Malformed(String),
    #[error("invalid job: {0}")]
    InvalidJob(JobError),
    #[error("invalid parameter {field}: {message}")]
    InvalidParameter { field: String, message: String },
    #[error("no such job")]
    NotFound,
    /// Nothing matches a query or a name (no source to compare, no such preshear state):
    /// `field` names the parameter.
    #[error("{message}")]
    NothingFound { field: String, message: String },
    #[error("{0}")]
    Conflict(String),
    #[error("the request body is larger than {0} bytes")]
    TooLarge(usize),
    #[error("internal error")]
    Internal(String),
    /// No token, or one that is unknown, expired or revoked.
    #[error("{0}")]
    Unauthorized(String),
    /// A valid token whose scope does not allow the request.
    #[error("{0}")]
    Forbidden(String),
    /// A per-token limit is reached; try again after `retry_after_s`.
    #[error("{message}")]
    TooManyRequests { message: String, retry_after_s: u64 },
    /// An uploaded file that cannot be used (its class, line and column inside).
    #[error("rejected file: {0}")]
    Data(crate::experiment::Rejected),
    /// The lab's storage quota would be exceeded (`quota` names it: `max_points`,
    /// `max_upload_bytes`).
    #[error("{message}")]
    InsufficientStorage {
        quota: String,
        message: String,
        used: i64,
        asked: i64,
        limit: i64,
    },
    /// A job whose estimated cost passes a limit (422, the estimate and the limit inside).
    #[error("{message}")]
    CostLimit {
        field: String,
        message: String,
        estimate: Box<serde_json::Value>,
        limit: Box<serde_json::Value>,
    },
    /// The response would do more work than one response may (`api::budget`): `field`
    /// names the parameter that sets its size.
    #[error("{message}")]
    OverBudget { field: String, message: String },
    /// The store cannot take the write (507: full; 503: an I/O error); `errors[0].field`
    /// is `store`.
    #[error("{message}")]
    StoreUnavailable { status: StatusCode, message: String },
}

impl ApiError {
    pub fn parameter(field: &str, message: impl Into<String>) -> ApiError {
        ApiError::InvalidParameter {
            field: field.to_string(),
            message: message.into(),
        }
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::NotFound => ApiError::NotFound,
            StoreError::Conflict(m) => ApiError::Conflict(m),
            StoreError::Missing(message) => ApiError::NothingFound {
                field: "lab".into(),
                message,
            },
            StoreError::Invalid(m) => ApiError::InvalidParameter {
                field: "body".into(),
                message: m,
            },
            // Jobs queued or running free up as they finish; a minute is a fair poll.
            StoreError::LimitReached(message) => ApiError::TooManyRequests {
                message,
                retry_after_s: 60,
            },
            // The server's disk, not the lab's quota: 507 naming the store, never a 500.
            e if e.is_full() => ApiError::StoreUnavailable {
                status: StatusCode::INSUFFICIENT_STORAGE,
                message: format!(
                    "the store is full (a full disk or the server's --max-db-pages cap); \
                     nothing was written: {e}"
                ),
            },
            e if e.is_io() => ApiError::StoreUnavailable {
                status: StatusCode::SERVICE_UNAVAILABLE,
                message: format!(
                    "the store could not be read or written; nothing was written: {e}"
                ),
            },
            StoreError::QuotaReached(q) => ApiError::InsufficientStorage {
                quota: q.quota.to_string(),
                message: q.message,
                used: q.used,
                asked: q.asked,
                limit: q.limit,
            },
            other => ApiError::Internal(other.to_string()),
        }
    }
}

impl From<JobError> for ApiError {
    fn from(e: JobError) -> Self {
        match e {
            JobError::Malformed(f) => ApiError::Malformed(f.to_string()),
            other => ApiError::InvalidJob(other),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        if let ApiError::Internal(detail) = &self {
            tracing::error!(%detail, "internal error");
        }
        let status = self.status();
        let (slug, title) = self.problem_type();
        let problem = Problem {
            kind: format!("/problems/{slug}"),
            title: title.to_string(),
            status: status.as_u16(),
            // A long value quoted anywhere comes back cut (crate::text).
            detail: bounded(self.to_string()),
            errors: self
                .fields()
                .into_iter()
                .map(|f| ProblemField {
                    field: bounded(f.field),
                    message: bounded(f.message),
                    ..f
                })
                .collect(),
            quota: match &self {
                ApiError::InsufficientStorage {
                    quota,
                    used,
                    asked,
                    limit,
                    ..
                } => Some(QuotaFigures {
                    quota: quota.clone(),
                    used: *used,
                    asked: *asked,
                    limit: *limit,
                }),
                _ => None,
            },
            estimate: match &self {
                ApiError::CostLimit { estimate, .. } => Some((**estimate).clone()),
                _ => None,
            },
            limit: match &self {
                ApiError::CostLimit { limit, .. } => Some((**limit).clone()),
                _ => None,
            },
        };
        let body = serde_json::to_vec(&problem).unwrap_or_default();
        let mut response = (status, body).into_response();
        let headers = response.headers_mut();
        headers.insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        match &self {
            ApiError::Unauthorized(_) => {
                headers.insert(header::WWW_AUTHENTICATE, super::auth::challenge());
            }
            ApiError::TooManyRequests { retry_after_s, .. } => {
                headers.insert(header::RETRY_AFTER, HeaderValue::from(*retry_after_s));
            }
            _ => {}
        }
        response
    }
}

impl ApiError {
    /// The HTTP status it is answered with.
    fn status(&self) -> StatusCode {
        match self {
            ApiError::Malformed(_) | ApiError::InvalidParameter { .. } => StatusCode::BAD_REQUEST,
            ApiError::InvalidJob(_) | ApiError::CostLimit { .. } | ApiError::OverBudget { .. } => {
                StatusCode::UNPROCESSABLE_ENTITY
            }
            ApiError::NotFound | ApiError::NothingFound { .. } => StatusCode::NOT_FOUND,
            ApiError::Conflict(_) => StatusCode::CONFLICT,
            ApiError::Unauthorized(_) => StatusCode::UNAUTHORIZED,
            ApiError::Forbidden(_) => StatusCode::FORBIDDEN,
            ApiError::TooManyRequests { .. } => StatusCode::TOO_MANY_REQUESTS,
            ApiError::TooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::Data(r) if r.kind() == DataErrorKind::TooLarge => {
                StatusCode::PAYLOAD_TOO_LARGE
            }
            ApiError::Data(_) => StatusCode::UNPROCESSABLE_ENTITY,
            ApiError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
            ApiError::InsufficientStorage { .. } => StatusCode::INSUFFICIENT_STORAGE,
            ApiError::StoreUnavailable { status, .. } => *status,
        }
    }

    /// The problem type's slug (`/problems/{slug}`) and title.
    fn problem_type(&self) -> (&'static str, &'static str) {
        match self {
            ApiError::Malformed(_) => ("malformed-json", "Malformed JSON"),
            ApiError::InvalidJob(_) | ApiError::CostLimit { .. } => ("invalid-job", "Invalid job"),
            ApiError::InvalidParameter { .. } => ("invalid-parameter", "Invalid parameter"),
            ApiError::NotFound | ApiError::NothingFound { .. } => ("not-found", "Not found"),
            ApiError::Conflict(_) => ("conflict", "Conflict"),
            ApiError::Unauthorized(_) => ("unauthorized", "Authentication required"),
            ApiError::Forbidden(_) => ("forbidden", "Forbidden"),
            ApiError::TooManyRequests { .. } => ("too-many-requests", "Limit reached"),
            ApiError::TooLarge(_) => ("too-large", "Request body too large"),
            ApiError::Data(r) => (data_slug(r.kind()), "Rejected file"),
            ApiError::Internal(_) => ("internal", "Internal error"),
            ApiError::InsufficientStorage { .. } => ("storage-quota", "Storage quota reached"),
            ApiError::OverBudget { .. } => ("response-budget", "Response over budget"),
            ApiError::StoreUnavailable { .. } => {
                ("store-unavailable", "The store cannot take writes")
            }
        }
    }

    /// The offending fields it names (a job's rules, a parameter, a file's place).
    fn fields(&self) -> Vec<ProblemField> {
        match self {
            ApiError::InvalidJob(e) => e
                .errors()
                .into_iter()
                .map(|f| ProblemField {
                    field: f.path,
                    message: f.message,
                    line: None,
                    column: None,
                })
                .collect(),
            ApiError::InsufficientStorage {
                quota: field,
                message,
                ..
            }
            | ApiError::CostLimit { field, message, .. }
            | ApiError::OverBudget { field, message }
            | ApiError::NothingFound { field, message }
            | ApiError::InvalidParameter { field, message } => vec![ProblemField {
                field: field.clone(),
                message: message.clone(),
                line: None,
                column: None,
            }],
            ApiError::StoreUnavailable { message, .. } => vec![ProblemField {
                field: "store".into(),
                message: message.clone(),
                line: None,
                column: None,
            }],
            ApiError::Data(r) => r
                .errors
                .iter()
                .map(|e| ProblemField {
                    field: e.field.clone().unwrap_or_else(|| "file".into()),
                    message: e.to_string(),
                    line: e.line,
                    column: e.column,
                })
                .collect(),
            // Every problem names what was wrong (docs/api.md): the body, the resource the
            // path names, the token.
            ApiError::Malformed(_) | ApiError::TooLarge(_) => vec![Self::whole("body", self)],
            ApiError::NotFound | ApiError::Conflict(_) => vec![Self::whole("path", self)],
            ApiError::Unauthorized(_) | ApiError::Forbidden(_) => {
                vec![Self::whole("authorization", self)]
            }
            ApiError::TooManyRequests { .. } => vec![Self::whole("token", self)],
            ApiError::Internal(_) => vec![Self::whole("server", self)],
        }
    }

    /// The one field of a problem that is about a whole part of the request.
    fn whole(field: &str, error: &ApiError) -> ProblemField {
        ProblemField {
            field: field.into(),
            message: error.to_string(),
            line: None,
            column: None,
        }
    }
}

/// The problem type of a rejected file's class.
fn data_slug(kind: DataErrorKind) -> &'static str {
    match kind {
        DataErrorKind::Encoding => "data-encoding",
        DataErrorKind::Empty => "data-empty",
        DataErrorKind::Syntax => "data-syntax",
        DataErrorKind::Column => "data-column",
        DataErrorKind::Unit => "data-unit",
        DataErrorKind::Value => "data-value",
        DataErrorKind::Order => "data-order",
        DataErrorKind::Ambiguous => "data-ambiguous",
        DataErrorKind::Protocol => "data-protocol",
        DataErrorKind::TooLarge => "too-large",
    }
}

/// Problem responses for rejections axum produces itself (bad query strings, bad paths,
/// unknown routes), so that every error has the same shape.
pub fn rejection(status: StatusCode, field: &str, message: String) -> Response {
    problem(
        status,
        ("invalid-parameter", "Invalid request"),
        field,
        message,
    )
}

/// A response sent as its handler wrote it even when it is an error (the health probe's
/// 503, which monitors read as text): [`every_error_a_problem`] leaves it alone.
#[derive(Debug, Clone, Copy)]
pub struct Verbatim;

/// The longest request target (path and query) answered; a longer one is a 414 problem.
/// Far above any real query (the longest, an upload's `columns`, is a few hundred
/// characters), far below the HTTP layer's own head limit, whose 414 has no body.
pub const MAX_URI_BYTES: usize = 16 << 10;

/// The one mapping of the errors that are not an [`ApiError`] (axum's 405 and path
/// rejections, the timeout's 408, a body limit's 413, a too long URI's 414) to problem+json
/// with `errors: [{field, message}]`, as every other error: the original text, if any,
/// becomes the message; headers such as `Allow` are kept. `timeout` is the request
/// timeout the 408 states.
pub async fn every_error_a_problem(
    axum::extract::State(timeout): axum::extract::State<std::time::Duration>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let target = request.uri().to_string().len();
    if target > MAX_URI_BYTES {
        return problem(
            StatusCode::URI_TOO_LONG,
            ("uri-too-long", "URI too long"),
            "path",
            format!("the request target is {target} bytes; at most {MAX_URI_BYTES} are read"),
        );
    }
    let response = next.run(request).await;
    let status = response.status();
    let is_problem = response
        .headers()
        .get(header::CONTENT_TYPE)
        .is_some_and(|t| t.as_bytes().starts_with(b"application/problem+json"));
    if !(status.is_client_error() || status.is_server_error())
        || is_problem
        || response.extensions().get::<Verbatim>().is_some()
    {
        return response;
    }
    let (mut parts, body) = response.into_parts();
    let text = axum::body::to_bytes(body, 64 << 10)
        .await
        .ok()
        .and_then(|b| String::from_utf8(b.to_vec()).ok())
        .map(|t| t.trim().to_string())
        .filter(|t| !t.is_empty());
    let (kind, field, fallback) = match status {
        StatusCode::METHOD_NOT_ALLOWED => (
            ("method-not-allowed", "Method not allowed"),
            "method",
            "this path is not served with this method; `Allow` lists the methods it is".into(),
        ),
        StatusCode::REQUEST_TIMEOUT => (
            ("timeout", "Request timeout"),
            "request",
            format!(
                "no answer within the server's request timeout of {} s; ask for less \
                 (fewer angles, points or rings) or try again",
                timeout.as_secs_f64()
            ),
        ),
        StatusCode::PAYLOAD_TOO_LARGE => (
            ("too-large", "Request body too large"),
            "body",
            "the request body is larger than the server accepts".into(),
        ),
        StatusCode::UNSUPPORTED_MEDIA_TYPE => (
            ("unsupported-media-type", "Unsupported media type"),
            "content-type",
            "the body's Content-Type is not one this route reads".into(),
        ),
        _ => (
            ("invalid-request", "Invalid request"),
            "request",
            "the request was refused".into(),
        ),
    };
    let mut answer = problem(status, kind, field, text.unwrap_or(fallback));
    parts.headers.remove(header::CONTENT_TYPE);
    parts.headers.remove(header::CONTENT_LENGTH);
    answer.headers_mut().extend(parts.headers);
    answer
}

/// A problem+json response with one offending field.
fn problem(
    status: StatusCode,
    (slug, title): (&str, &str),
    field: &str,
    message: String,
) -> Response {
    let problem = Problem {
        kind: format!("/problems/{slug}"),
        title: title.into(),
        status: status.as_u16(),
        detail: bounded(message.clone()),
        errors: vec![ProblemField {
            field: bounded(field.to_string()),
            message: bounded(message),
            line: None,
            column: None,
        }],
        quota: None,
        estimate: None,
        limit: None,
    };
    let mut response = (status, serde_json::to_vec(&problem).unwrap_or_default()).into_response();
    response.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/problem+json"),
    );
    response
}
