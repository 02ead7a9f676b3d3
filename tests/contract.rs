//! The API's contract (issue 32 §1), through real servers on port 0: every error is
//! problem+json naming the field that is wrong, whichever layer refuses the request, and an
//! unknown query parameter is refused on every route of the one list (`api::routes`).

mod common;

use common::Server;
use serde_json::{Value, json};
use shearlab::api::auth::AuthMode;
use shearlab::auth::{Scope, TokenLimits};
use shearlab::store::{NewToken, Store};

/// Status, `Content-Type`, the problem's first offending field, and the whole body.
async fn problem(r: reqwest::RequestBuilder) -> (u16, String, String, Value) {
    let r = r.send().await.unwrap();
    let status = r.status().as_u16();
    let kind = r
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_string())
        .unwrap_or_default();
    let body: Value = r.json().await.unwrap_or(Value::Null);
    let field = body["errors"][0]["field"]
        .as_str()
        .unwrap_or("")
        .to_string();
    (status, kind, field, body)
}

#[tokio::test]
async fn errors_of_every_layer_are_problems_naming_a_field() {
    let s = Server::start(1).await;
    let cases: Vec<(&str, reqwest::RequestBuilder, u16, &str)> = vec![
        (
            "malformed JSON",
            s.http
                .post(s.url("/api/v1/jobs"))
                .header("content-type", "application/json")
                .body("{\"kind\": "),
            400,
            "body",
        ),
        (
            "unknown job",
            s.http.get(s.url("/api/v1/jobs/no-such-job")),
            404,
            "path",
        ),
        (
            "unknown route",
            s.http.get(s.url("/api/v1/no-such-route")),
            404,
            "path",
        ),
        (
            "method not served",
            s.http.put(s.url("/api/v1/jobs")),
            405,
            "method",
        ),
        (
            // Test servers take 64 KiB bodies (common::Server::limits).
            "body too large",
            s.http
                .post(s.url("/api/v1/jobs"))
                .header("content-type", "application/json")
                .body(format!("{{\"label\": \"{}\"}}", "a".repeat(100 << 10))),
            413,
            "body",
        ),
        (
            "URI too long",
            s.http
                .get(s.url(&format!("/api/v1/jobs?tag={}", "a".repeat(20 << 10)))),
            414,
            "path",
        ),
    ];
    for (what, request, status, field) in cases {
        let (got, kind, named, body) = problem(request).await;
        assert_eq!(got, status, "{what}: {body}");
        assert_eq!(kind, "application/problem+json", "{what}: {body}");
        assert_eq!(named, field, "{what}: {body}");
        assert_eq!(body["status"], status, "{what}: {body}");
        assert!(
            !body["errors"][0]["message"].as_str().unwrap().is_empty(),
            "{what}: {body}"
        );
    }
    // The 405 keeps axum's Allow header.
    let r = s.http.put(s.url("/api/v1/jobs")).send().await.unwrap();
    let allow = r.headers()["allow"].to_str().unwrap().to_string();
    assert!(allow.contains("GET") && allow.contains("POST"), "{allow}");
    // The health probe's 503 stays as monitors read it: nothing else is touched, and a
    // success is not rewritten.
    assert_eq!(s.get("/healthz").await.status(), 200);
    s.stop().await;
}

#[tokio::test]
async fn a_token_limit_below_one_names_its_field() {
    let s = Server::start_with(1, AuthMode::Token).await;
    let store = Store::open(&s.db()).await.unwrap();
    store.create_lab("alpha").await.unwrap();
    let (_, root) = store
        .create_token(&NewToken {
            lab: "alpha".into(),
            scope: Scope::Admin,
            label: None,
            expires_at: None,
            limits: TokenLimits::default(),
        })
        .await
        .unwrap();
    for field in ["rate_per_minute", "max_active_jobs", "upload_bytes_per_day"] {
        let (status, _, named, body) = problem(
            s.http
                .post(s.url("/api/v1/tokens"))
                .bearer_auth(&root)
                .json(&json!({"scope": "read", field: 0})),
        )
        .await;
        assert_eq!(status, 400, "{field}: {body}");
        assert_eq!(named, field, "{body}");
    }
    s.stop().await;
}

#[tokio::test]
async fn an_unknown_query_parameter_is_refused_on_every_route() {
    let s = Server::start(1).await;
    // A real job (access to `{id}` routes is checked before anything else).
    let job = s.submit(&common::sweep(2, 5)).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    let mut checked = 0;
    for route in shearlab::api::routes::all() {
        // Any other path parameter: the query is checked before the handler runs.
        let path: String = (route.path)()
            .split('/')
            .map(|part| match part {
                "{id}" => job.as_str(),
                p if p.starts_with('{') => "x",
                p => p,
            })
            .collect::<Vec<_>>()
            .join("/");
        for method in (route.methods)() {
            use utoipa::openapi::path::HttpMethod;
            let method = match method {
                HttpMethod::Get => reqwest::Method::GET,
                HttpMethod::Post => reqwest::Method::POST,
                HttpMethod::Delete => reqwest::Method::DELETE,
                _ => panic!("{path}: a method the list does not use"),
            };
            let (status, kind, field, body) = problem(s.http.request(
                method.clone(),
                s.url(&format!("{path}?no_such_parameter=1")),
            ))
            .await;
            assert_eq!(status, 400, "{method} {path}: {body}");
            assert_eq!(kind, "application/problem+json", "{method} {path}");
            assert_eq!(field, "no_such_parameter", "{method} {path}: {body}");
            checked += 1;
        }
    }
    assert!(checked >= 30, "{checked} operations");
    // A documented parameter is still taken.
    assert_eq!(s.get("/api/v1/jobs?limit=5").await.status(), 200);
    s.stop().await;
}
