//! The one list of the API's routes. Each entry names a handler and the scope it is served
//! in; its path, methods and documentation are the handler's own `#[utoipa::path]`, so
//! [`super::router`] and the OpenAPI document ([`super::openapi`]) are both built from this
//! list and a route cannot be served without being documented, or documented without being
//! served.

use axum::routing::{MethodFilter, MethodRouter};
use utoipa::openapi::path::{HttpMethod, Operation};
use utoipa::openapi::{RefOr, Schema};

use super::{__path_healthz, AppState, healthz};
use super::{
    compare, estimate, experiments, figures, jobs, metrics, openapi, preshears, provenance, stream,
    tokens,
};

/// How a route is served.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scope {
    /// Needs a caller; answered within the request timeout.
    Caller,
    /// Needs a caller; a heavy read (a series, a grid, a figure, an export): answered within
    /// the timeout, and capped in number at once per token (`Limits::heavy_reads_per_token`).
    Heavy,
    /// Needs a caller; may take a large body (`Limits::upload_bytes`), within the timeout.
    Upload,
    /// Needs a caller; long-lived (a WebSocket), no timeout.
    Stream,
    /// Needs no caller (liveness, this document).
    Public,
}

/// One operation: where and how it is served, and its documentation.
pub struct Route {
    pub scope: Scope,
    /// The path, as in its `#[utoipa::path]` (axum's `{param}` syntax is OpenAPI's).
    pub path: fn() -> String,
    pub methods: fn() -> Vec<HttpMethod>,
    /// Its OpenAPI operation.
    pub operation: fn() -> Operation,
    /// The schemas its operation refers to.
    pub schemas: fn(&mut Vec<(String, RefOr<Schema>)>),
    /// Its tags (the `tag = ` of its `#[utoipa::path]`).
    pub tags: fn() -> Vec<&'static str>,
    /// The handler, served at the given methods.
    pub handler: fn(MethodFilter) -> MethodRouter<AppState>,
}

/// A [`Route`] from a handler and the `__path_` type its `#[utoipa::path]` generated.
macro_rules! route {
    ($scope:ident, $module:ident :: $handler:ident) => {
        paste::paste! { route!(@ $scope, $module::$handler, $module::[<__path_ $handler>]) }
    };
    ($scope:ident, $handler:ident) => {
        paste::paste! { route!(@ $scope, $handler, [<__path_ $handler>]) }
    };
    (@ $scope:ident, $handler:path, $doc:path) => {
        Route {
            scope: Scope::$scope,
            path: <$doc as utoipa::Path>::path,
            methods: <$doc as utoipa::Path>::methods,
            operation: <$doc as utoipa::Path>::operation,
            schemas: <$doc as utoipa::__dev::SchemaReferences>::schemas,
            tags: <$doc as utoipa::__dev::Tags>::tags,
            handler: |methods| axum::routing::on(methods, $handler),
        }
    };
}

/// Every route of the API.
pub fn all() -> Vec<Route> {
    vec![
        route!(Caller, jobs::create_job),
        route!(Caller, estimate::estimate_job),
        route!(Caller, jobs::list_jobs),
        route!(Caller, jobs::get_job),
        route!(Caller, jobs::cancel_job),
        route!(Caller, jobs::delete_job),
        route!(Caller, jobs::get_summary),
        route!(Caller, jobs::get_preshear),
        route!(Heavy, jobs::get_series),
        route!(Caller, provenance::get_provenance),
        route!(Caller, preshears::list_preshear_states),
        route!(Caller, preshears::delete_preshear_state),
        route!(Upload, experiments::upload_data),
        route!(Upload, experiments::preview_data),
        route!(Caller, experiments::list_data),
        route!(Caller, experiments::get_upload),
        route!(Heavy, experiments::get_upload_file),
        route!(Heavy, experiments::get_upload_series),
        route!(Heavy, experiments::get_trajectory),
        route!(Heavy, compare::compare),
        route!(Heavy, figures::get_polar),
        route!(Heavy, figures::get_figure),
        route!(Stream, stream::stream_job),
        route!(Stream, stream::events),
        route!(Caller, tokens::whoami),
        route!(Caller, tokens::list_tokens),
        route!(Caller, tokens::create_token),
        route!(Caller, tokens::revoke_token),
        route!(Public, healthz),
        route!(Caller, metrics::metrics),
        route!(Public, openapi::openapi_json),
    ]
}

/// The method's name as HTTP writes it.
pub fn method_name(m: &HttpMethod) -> &'static str {
    match m {
        HttpMethod::Get => "GET",
        HttpMethod::Post => "POST",
        HttpMethod::Put => "PUT",
        HttpMethod::Delete => "DELETE",
        HttpMethod::Options => "OPTIONS",
        HttpMethod::Head => "HEAD",
        HttpMethod::Patch => "PATCH",
        HttpMethod::Trace => "TRACE",
    }
}

/// The methods of a route as axum's filter.
pub fn filter(methods: &[HttpMethod]) -> MethodFilter {
    methods
        .iter()
        .map(|m| match m {
            HttpMethod::Get => MethodFilter::GET,
            HttpMethod::Post => MethodFilter::POST,
            HttpMethod::Put => MethodFilter::PUT,
            HttpMethod::Delete => MethodFilter::DELETE,
            HttpMethod::Options => MethodFilter::OPTIONS,
            HttpMethod::Head => MethodFilter::HEAD,
            HttpMethod::Patch => MethodFilter::PATCH,
            HttpMethod::Trace => MethodFilter::TRACE,
        })
        .reduce(MethodFilter::or)
        .unwrap_or(MethodFilter::GET)
}

/// The paths that need no caller.
pub fn public() -> Vec<String> {
    all()
        .iter()
        .filter(|r| r.scope == Scope::Public)
        .map(|r| (r.path)())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_operation_is_listed_once() {
        let mut seen = std::collections::BTreeSet::new();
        for r in all() {
            assert!((r.path)().starts_with('/'), "{}", (r.path)());
            for m in (r.methods)() {
                assert!(seen.insert(((r.path)(), m)), "{} twice", (r.path)());
            }
        }
        assert_eq!(public(), ["/healthz", "/api/v1/openapi.json"]);
    }
}
