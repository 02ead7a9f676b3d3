//! The OpenAPI description, generated from the handlers (the list in [`super::routes`]) and
//! types (utoipa). The committed
//! `api/openapi.yaml` must equal [`yaml`]; a test enforces it (`shearlab openapi` rewrites it).

use axum::Json;
use utoipa::openapi::security::{
    ApiKey, ApiKeyValue, Http, HttpAuthScheme, SecurityRequirement, SecurityScheme,
};
use utoipa::openapi::{ContentBuilder, HeaderBuilder, Ref, RefOr, Response, ResponseBuilder, Type};
use utoipa::{Modify, OpenApi};

#[derive(OpenApi)]
#[openapi(
    info(title = "shearlab", description = "Rheology of dense suspensions under shear rotation: jobs, series, live streams, experiment uploads and comparisons. A shared server (`serve --auth token`) needs a lab's bearer token on every route but /healthz and this document; a single-user server (`--auth none`, loopback only) needs none."),
    components(schemas(crate::job::JobSpec, super::jobs::JobView, super::jobs::JobList,
        super::jobs::SummaryView, super::error::Problem, crate::queue::JobEvent,
        super::experiments::UploadView, super::experiments::UploadList,
        crate::experiment::ingest::Preview, crate::experiment::columns::InstrumentProfile, crate::store::UploadRecord,
        super::experiments::TrajectoryView, super::compare::CompareView, super::compare::CompareSource,
        crate::figures::PolarGrid, super::tokens::WhoAmI, super::tokens::TokenList,
        super::tokens::TokenRequest, super::tokens::CreatedToken, crate::store::TokenRecord)),
    tags((name = "jobs"), (name = "experiments"), (name = "streams"), (name = "figures"), (name = "access"), (name = "service")),
)]
pub struct ApiDoc;

/// The whole document: [`ApiDoc`]'s head and schemas, every route of [`super::routes::all`]
/// (its operation and the schemas it refers to), then the access rules ([`Access`]).
pub fn document() -> utoipa::openapi::OpenApi {
    let mut doc = ApiDoc::openapi();
    let mut schemas = Vec::new();
    for route in super::routes::all() {
        let mut operation = (route.operation)();
        let tags = (route.tags)();
        if !tags.is_empty() {
            operation.tags = Some(tags.into_iter().map(String::from).collect());
        }
        doc.paths
            .add_path_operation((route.path)(), (route.methods)(), operation);
        (route.schemas)(&mut schemas);
    }
    doc.components
        .get_or_insert_with(utoipa::openapi::Components::new)
        .schemas
        .extend(schemas);
    Access.modify(&mut doc);
    Errors.modify(&mut doc);
    // The job spec's limits are the validation's table, written in as JSON
    // (`schema_limits`); the round trip through utoipa's types is lossless (tested).
    let Ok(mut value) = serde_json::to_value(&doc) else {
        return doc;
    };
    super::schema_limits::apply(&mut value);
    super::examples::apply(&mut value);
    super::links::apply(&mut value);
    // Not a silent fallback: a schema utoipa cannot read back (e.g. a field typed
    // `serde_json::Value` without a `value_type`) would drop every limit from the document.
    serde_json::from_value(value).expect("the OpenAPI document reads back into utoipa's types")
}

/// The problems every operation can answer besides its own (`api::error`'s one mapping):
/// a bad or unknown query parameter (400, all routes), 405 and 414 (all), a timeout (408,
/// the routes answered within `--timeout`), a body too large (413, those with a body), an
/// unknown id (404, those with a path parameter), a full store or quota (507, uploads);
/// and a description on every response (the status's reason when its handler gives none).
struct Errors;

impl Modify for Errors {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        let scopes: std::collections::HashMap<String, super::routes::Scope> = super::routes::all()
            .iter()
            .map(|r| ((r.path)(), r.scope))
            .collect();
        let answer = |description: &str| -> RefOr<Response> {
            ResponseBuilder::new()
                .description(description)
                .content(
                    "application/problem+json",
                    ContentBuilder::new()
                        .schema(Some(Ref::from_schema_name("Problem")))
                        .build(),
                )
                .build()
                .into()
        };
        for (path, item) in doc.paths.paths.iter_mut() {
            let scope = scopes.get(path).copied();
            for op in [
                item.get.as_mut(),
                item.post.as_mut(),
                item.put.as_mut(),
                item.delete.as_mut(),
                item.patch.as_mut(),
            ]
            .into_iter()
            .flatten()
            {
                let has_body = op.request_body.is_some();
                let responses = &mut op.responses.responses;
                let mut add = |status: &str, description: &str| {
                    responses
                        .entry(status.into())
                        .or_insert_with(|| answer(description));
                };
                add(
                    "400",
                    "A bad or unknown query parameter (or body): `errors[0].field` names it",
                );
                add(
                    "405",
                    "The path is not served with this method; `Allow` lists those it is",
                );
                add(
                    "414",
                    "The request target is longer than the server reads (16 KiB); a target \
                     past the HTTP layer's head limit is refused there, with an empty body",
                );
                if matches!(
                    scope,
                    Some(
                        super::routes::Scope::Caller
                            | super::routes::Scope::Heavy
                            | super::routes::Scope::Upload
                    )
                ) {
                    add(
                        "408",
                        "No answer within the server's request timeout (`--timeout`)",
                    );
                }
                if has_body {
                    add(
                        "413",
                        "The body is larger than the server accepts (`errors[0].field` is body)",
                    );
                }
                if path.contains('{') {
                    add(
                        "404",
                        "Nothing at this path in the caller's lab (`errors[0].field` names it)",
                    );
                }
                if scope == Some(super::routes::Scope::Upload) {
                    add(
                        "507",
                        "The lab's upload quota (`quota` says which), or the store, is full",
                    );
                }
                for (status, response) in responses.iter_mut() {
                    if let RefOr::T(response) = response
                        && response.description.is_empty()
                    {
                        response.description = status
                            .parse::<u16>()
                            .ok()
                            .and_then(|s| axum::http::StatusCode::from_u16(s).ok())
                            .and_then(|s| s.canonical_reason())
                            .unwrap_or("Response")
                            .to_string();
                    }
                }
            }
        }
    }
}

/// The access rules of `api::auth`, in the document: the bearer scheme (and the dashboard's
/// cookie, for reads), and the 401 / 403 / 429 every protected operation can answer.
struct Access;

impl Modify for Access {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        if let Some(components) = doc.components.as_mut() {
            components.add_security_scheme(
                "bearer",
                SecurityScheme::Http(Http::new(HttpAuthScheme::Bearer)),
            );
            components.add_security_scheme(
                "cookie",
                SecurityScheme::ApiKey(ApiKey::Cookie(ApiKeyValue::with_description(
                    super::auth::TOKEN_COOKIE,
                    "The dashboard's token; accepted for GET and HEAD only",
                ))),
            );
        }
        let problem = || {
            ContentBuilder::new()
                .schema(Some(Ref::from_schema_name("Problem")))
                .build()
        };
        let answer = |description: &str| {
            ResponseBuilder::new()
                .description(description)
                .content("application/problem+json", problem())
        };
        let public = super::routes::public();
        for (path, item) in doc.paths.paths.iter_mut() {
            if public.contains(path) {
                continue;
            }
            for (is_read, op) in [
                (true, item.get.as_mut()),
                (false, item.post.as_mut()),
                (false, item.put.as_mut()),
                (false, item.delete.as_mut()),
                (false, item.patch.as_mut()),
            ] {
                let Some(op) = op else { continue };
                let mut security = vec![SecurityRequirement::new("bearer", Vec::<String>::new())];
                if is_read {
                    security.push(SecurityRequirement::new("cookie", Vec::<String>::new()));
                }
                op.security = Some(security);
                let responses = &mut op.responses.responses;
                responses.entry("401".into()).or_insert_with(|| {
                    answer("No token, or an unknown, expired or revoked one")
                        .header(
                            "WWW-Authenticate",
                            HeaderBuilder::new()
                                .schema(Some(utoipa::openapi::schema::Object::with_type(
                                    Type::String,
                                )))
                                .build(),
                        )
                        .build()
                        .into()
                });
                responses.entry("403".into()).or_insert_with(|| {
                    answer("The token's scope does not allow this")
                        .build()
                        .into()
                });
                responses.entry("429".into()).or_insert_with(|| {
                    answer(
                        "A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)",
                    )
                    .header(
                        "Retry-After",
                        HeaderBuilder::new()
                            .schema(Some(utoipa::openapi::schema::Object::with_type(
                                Type::Integer,
                            )))
                            .description(Some("Seconds to wait"))
                            .build(),
                    )
                    .build()
                    .into()
                });
                // Another lab's job answers exactly like a missing one.
                if path.contains("{id}") {
                    responses.entry("404".into()).or_insert_with(|| {
                        answer("No such job in the caller's lab").build().into()
                    });
                }
            }
        }
    }
}

/// The document as JSON text.
pub fn json() -> String {
    document().to_pretty_json().unwrap_or_default()
}

/// The document as YAML text (the committed `api/openapi.yaml`).
pub fn yaml() -> String {
    document().to_yaml().unwrap_or_default()
}

/// This document.
#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "service",
    responses((status = 200, description = "OpenAPI 3.1 document", content_type = "application/json")))]
pub async fn openapi_json() -> Json<utoipa::openapi::OpenApi> {
    Json(document())
}
