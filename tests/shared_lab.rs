//! A shared store: labs and scoped tokens against a real server in token mode — isolation on
//! every route of the API document (another lab's ids answer exactly like ids that do not
//! exist), scopes, expiry, revocation, per-token limits with Retry-After, lab-scoped
//! deduplication, idempotency and events; the loopback rule of the no-token mode; the admin
//! CLI; export → import → export byte for byte, and backup → restore with every row back.

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use futures_util::StreamExt;
use serde_json::{Value, json};

use common::{Server, sweep};
use shearlab::api::auth::AuthMode;
use shearlab::auth::{Scope, TokenLimits};
use shearlab::store::{NewToken, Store, now_ms};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_shearlab"))
}

async fn token(store: &Store, lab: &str, scope: Scope, limits: TokenLimits) -> String {
    store
        .create_token(&NewToken {
            lab: lab.into(),
            scope,
            label: Some(format!("{lab} {}", scope.as_str())),
            expires_at: None,
            limits,
        })
        .await
        .unwrap()
        .1
}

struct Lab {
    store: Store,
    alpha_read: String,
    alpha_write: String,
    alpha_admin: String,
    beta_write: String,
    beta_admin: String,
}

async fn labs(s: &Server) -> Lab {
    let store = Store::open(&s.db()).await.unwrap();
    store.create_lab("alpha").await.unwrap();
    store.create_lab("beta").await.unwrap();
    let d = TokenLimits::default();
    Lab {
        alpha_read: token(&store, "alpha", Scope::Read, d).await,
        alpha_write: token(&store, "alpha", Scope::Write, d).await,
        alpha_admin: token(&store, "alpha", Scope::Admin, d).await,
        beta_write: token(&store, "beta", Scope::Write, d).await,
        beta_admin: token(&store, "beta", Scope::Admin, d).await,
        store,
    }
}

async fn send(
    s: &Server,
    method: reqwest::Method,
    path: &str,
    token: Option<&str>,
    body: Option<&Value>,
) -> (u16, reqwest::header::HeaderMap, String) {
    let mut r = s.http.request(method, s.url(path));
    if let Some(t) = token {
        r = r.bearer_auth(t);
    }
    if let Some(b) = body {
        r = r.json(b);
    }
    let r = r.send().await.unwrap();
    let status = r.status().as_u16();
    let headers = r.headers().clone();
    (status, headers, r.text().await.unwrap())
}

async fn get(
    s: &Server,
    path: &str,
    token: Option<&str>,
) -> (u16, reqwest::header::HeaderMap, String) {
    send(s, reqwest::Method::GET, path, token, None).await
}

async fn submit(s: &Server, token: &str, spec: &Value, query: &str) -> (u16, Value) {
    let (status, _, body) = send(
        s,
        reqwest::Method::POST,
        &format!("/api/v1/jobs{query}"),
        Some(token),
        Some(spec),
    )
    .await;
    (status, serde_json::from_str(&body).unwrap_or(Value::Null))
}

async fn wait(s: &Server, token: &str, id: &str) -> Value {
    for _ in 0..1200 {
        let (_, _, body) = send(
            s,
            reqwest::Method::GET,
            &format!("/api/v1/jobs/{id}"),
            Some(token),
            None,
        )
        .await;
        let job: Value = serde_json::from_str(&body).unwrap();
        if ["succeeded", "failed", "cancelled"].contains(&job["status"].as_str().unwrap_or("")) {
            return job;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("job {id} did not finish");
}

const ETA0: f64 = 38.4;
const AREA: f64 = 1.2e-3;
const RATE: f64 = 0.4;

fn experiment(thetas: &[f64]) -> Value {
    json!({"kind": "experiment", "phi": 0.45,
        "protocol": {"preshear": {"strain": 2.0}, "theta_deg": thetas, "strain": 1.0, "rate": RATE},
        "instrument": {"plate_area_m2": AREA},
        "sample": {"eta0_pa_s": ETA0}, "operator": "test", "date": "2026-12-14"})
}

/// A small rheometer file (time in s, forces in N): preshear rows at η12 = 3, then a dip.
fn rheometer_file() -> Vec<u8> {
    let f = |eta: f64| eta * ETA0 * AREA * RATE;
    let mut out = String::from("time,F_parallel,F_perp\ns,N,N\n");
    for k in 0..20 {
        out.push_str(&format!("{},{},0\n", -5.0 + 0.25 * k as f64, f(3.0)));
    }
    for k in 1..=40 {
        let g = k as f64 / 40.0;
        let eta12 = 3.0 - 1.0 * (-g / 0.2).exp() * g / 0.2;
        out.push_str(&format!(
            "{},{},{}\n",
            g / RATE,
            f(eta12),
            f(0.3 * (-g).exp())
        ));
    }
    out.into_bytes()
}

async fn upload(s: &Server, token: &str, id: &str, theta: f64, file: Vec<u8>) -> (u16, Value) {
    let r = s
        .http
        .post(s.url(&format!("/api/v1/jobs/{id}/data?theta_deg={theta}")))
        .bearer_auth(token)
        .header("content-type", "text/csv")
        .body(file)
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    let retry = r.headers().get("retry-after").cloned();
    let mut body: Value = r.json().await.unwrap_or(Value::Null);
    if let Some(v) = retry {
        body["retry_after"] = json!(v.to_str().unwrap().parse::<u64>().unwrap());
    }
    (status, body)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn another_labs_ids_answer_like_ids_that_do_not_exist_on_every_route() {
    let s = Server::start_with(1, AuthMode::Token).await;
    let lab = labs(&s).await;
    // Lab alpha: a finished model job and an experiment with one uploaded file.
    let (status, job) = submit(&s, &lab.alpha_write, &sweep(3, 20), "").await;
    assert_eq!(status, 201, "{job}");
    let gw = job["id"].as_str().unwrap().to_string();
    assert_eq!(wait(&s, &lab.alpha_write, &gw).await["status"], "succeeded");
    let (_, exp) = submit(&s, &lab.alpha_write, &experiment(&[90.0, 180.0]), "").await;
    let exp = exp["id"].as_str().unwrap().to_string();
    let (status, up) = upload(&s, &lab.alpha_write, &exp, 90.0, rheometer_file()).await;
    assert_eq!(status, 201, "{up}");
    let upload_id = up["upload"]["id"].as_str().unwrap().to_string();
    let missing = uuid::Uuid::new_v4().to_string();

    // Every operation of the API document with a job id in its path.
    let doc: Value = serde_json::from_str(&shearlab::api::openapi::json()).unwrap();
    let mut checked = 0;
    for (path, item) in doc["paths"].as_object().unwrap() {
        if !path.contains("{id}") {
            continue;
        }
        for method in ["get", "post", "delete", "put", "patch"] {
            if item.get(method).is_none() {
                continue;
            }
            let m = reqwest::Method::from_bytes(method.to_uppercase().as_bytes()).unwrap();
            let concrete = |id: &str| {
                let job = if path.contains("/data") || path.contains("/trajectory") {
                    &exp
                } else {
                    &gw
                };
                let id = if id == "mine" { job.as_str() } else { id };
                path.replace("{id}", id)
                    .replace("{upload_id}", &upload_id)
                    .replace("{name}", "eta12.svg")
            };
            let body = json!({});
            // Beta's admin (the strongest token of the other lab) on alpha's job …
            let foreign = send(
                &s,
                m.clone(),
                &concrete("mine"),
                Some(&lab.beta_admin),
                Some(&body),
            )
            .await;
            // … and on a job that does not exist: the same answer, byte for byte.
            let absent = send(
                &s,
                m.clone(),
                &concrete(&missing),
                Some(&lab.beta_admin),
                Some(&body),
            )
            .await;
            assert_eq!(foreign.0, 404, "{method} {path}: {}", foreign.2);
            assert_eq!(foreign.2, absent.2, "{method} {path}");
            // The owner reaches it (the route is real): anything but 404.
            if method == "get" {
                let own = send(&s, m, &concrete("mine"), Some(&lab.alpha_read), None).await;
                assert_ne!(own.0, 404, "{method} {path}: {}", own.2);
            }
            checked += 1;
        }
    }
    assert!(checked >= 15, "only {checked} operations with a job id");
    // Nothing of alpha shows in beta's list, compare or metrics.
    let (_, _, list) = get(&s, "/api/v1/jobs", Some(&lab.beta_write)).await;
    let list: Value = serde_json::from_str(&list).unwrap();
    assert_eq!(list["jobs"].as_array().unwrap().len(), 0, "{list}");
    let compare = |id: &str| format!("/api/v1/compare?phi=0.5&theta_deg=-180&gw={id}");
    let foreign = get(&s, &compare(&gw), Some(&lab.beta_write)).await;
    let absent = get(&s, &compare(&missing), Some(&lab.beta_write)).await;
    assert_eq!(foreign.0, 400);
    assert_eq!(
        foreign.2.replace(&gw, "ID"),
        absent.2.replace(&missing, "ID")
    );
    let (_, _, metrics) = get(&s, "/metrics", Some(&lab.beta_admin)).await;
    assert!(
        metrics.contains("shearlab_jobs{status=\"succeeded\"} 0"),
        "{metrics}"
    );
    let (_, _, metrics) = get(&s, "/metrics", Some(&lab.alpha_admin)).await;
    assert!(
        metrics.contains("shearlab_jobs{status=\"succeeded\"} 1"),
        "{metrics}"
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dedup_idempotency_and_events_stay_inside_the_lab() {
    let s = Server::start_with(1, AuthMode::Token).await;
    let lab = labs(&s).await;
    let spec = sweep(2, 10);
    let (status, first) = submit(&s, &lab.alpha_write, &spec, "").await;
    assert_eq!(status, 201);
    wait(&s, &lab.alpha_write, first["id"].as_str().unwrap()).await;
    // Same lab, same physics (another label): the existing job, by default.
    let mut relabelled = spec.clone();
    relabelled["label"] = json!("again");
    let (status, again) = submit(&s, &lab.alpha_write, &relabelled, "").await;
    assert_eq!((status, &again["id"]), (200, &first["id"]));
    // Opted out: a new job.
    let (status, fresh) = submit(&s, &lab.alpha_write, &spec, "?dedup=false").await;
    assert_eq!(status, 201);
    assert_ne!(fresh["id"], first["id"]);
    // Another lab never gets alpha's job.
    let (status, theirs) = submit(&s, &lab.beta_write, &spec, "").await;
    assert_eq!(status, 201);
    assert_ne!(theirs["id"], first["id"]);
    assert_eq!(theirs["lab"], "beta");
    // One idempotency key in two labs: two jobs.
    let keyed = |token: &str| {
        s.http
            .post(s.url("/api/v1/jobs?dedup=false"))
            .bearer_auth(token.to_string())
            .header("Idempotency-Key", "same-key")
            .json(&sweep(4, 5))
            .send()
    };
    let a: Value = keyed(&lab.alpha_write).await.unwrap().json().await.unwrap();
    let b: Value = keyed(&lab.beta_write).await.unwrap().json().await.unwrap();
    let a2: Value = keyed(&lab.alpha_write).await.unwrap().json().await.unwrap();
    assert_ne!(a["id"], b["id"]);
    assert_eq!(a["id"], a2["id"]);
    // Events: beta's listener hears beta's job and never alpha's.
    let events = s
        .http
        .get(s.url("/api/v1/events"))
        .bearer_auth(&lab.beta_write)
        .send()
        .await
        .unwrap();
    assert_eq!(events.status(), 200);
    let mut stream = events.bytes_stream();
    let (_, alpha_job) = submit(&s, &lab.alpha_write, &sweep(5, 5), "?dedup=false").await;
    let (_, beta_job) = submit(&s, &lab.beta_write, &sweep(5, 5), "?dedup=false").await;
    let mut seen = String::new();
    let beta_id = beta_job["id"].as_str().unwrap();
    while !seen.contains(beta_id) {
        let chunk = tokio::time::timeout(Duration::from_secs(20), stream.next())
            .await
            .expect("an event")
            .unwrap()
            .unwrap();
        seen.push_str(&String::from_utf8_lossy(&chunk));
    }
    // Alpha's job was submitted first: had it been sent, it would be in `seen` already.
    assert!(!seen.contains(alpha_job["id"].as_str().unwrap()), "{seen}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scopes_expiry_and_revocation() {
    let s = Server::start_with(1, AuthMode::Token).await;
    let lab = labs(&s).await;
    use reqwest::Method as M;
    // No token, a malformed one, an unknown one: 401 with the Bearer challenge.
    let fake = format!("shl_{}_{}", "0".repeat(16), "0".repeat(64));
    for t in [None, Some("nonsense"), Some(fake.as_str())] {
        let (status, headers, body) = send(&s, M::GET, "/api/v1/jobs", t, None).await;
        assert_eq!(status, 401, "{t:?}: {body}");
        assert!(
            headers["www-authenticate"]
                .to_str()
                .unwrap()
                .starts_with("Bearer")
        );
    }
    // The public part needs nothing.
    assert_eq!(get(&s, "/healthz", None).await.0, 200);
    assert_eq!(get(&s, "/api/v1/openapi.json", None).await.0, 200);

    let (_, job) = submit(&s, &lab.alpha_write, &sweep(2, 5), "").await;
    let id = job["id"].as_str().unwrap().to_string();
    wait(&s, &lab.alpha_write, &id).await;
    let (_, exp) = submit(&s, &lab.alpha_write, &experiment(&[90.0]), "").await;
    let exp = exp["id"].as_str().unwrap().to_string();
    // Read: list, read, stream (SSE) — not submit, cancel, upload, delete or tokens.
    let read = Some(lab.alpha_read.as_str());
    assert_eq!(get(&s, "/api/v1/jobs", read).await.0, 200);
    assert_eq!(
        get(&s, &format!("/api/v1/jobs/{id}/series"), read).await.0,
        200
    );
    for (m, path) in [
        (M::POST, "/api/v1/jobs".to_string()),
        (M::POST, format!("/api/v1/jobs/{exp}/cancel")),
        (M::POST, format!("/api/v1/jobs/{exp}/data?theta_deg=90")),
        (M::DELETE, format!("/api/v1/jobs/{id}")),
        (M::GET, "/api/v1/tokens".to_string()),
    ] {
        let (status, _, body) = send(&s, m.clone(), &path, read, Some(&sweep(1, 2))).await;
        assert_eq!(status, 403, "{m} {path}: {body}");
        assert!(body.contains("scope is read"), "{body}");
    }
    // The job is still there, the experiment still waits: nothing was done.
    assert_eq!(get(&s, &format!("/api/v1/jobs/{id}"), read).await.0, 200);
    let (_, _, e) = get(&s, &format!("/api/v1/jobs/{exp}"), read).await;
    assert!(e.contains("awaiting_data"));
    // Write may delete but not manage tokens.
    let write = Some(lab.alpha_write.as_str());
    assert_eq!(get(&s, "/api/v1/tokens", write).await.0, 403);
    // The dashboard's cookie: reads only (a cross-site form cannot write with it).
    let cookie = |m: M, path: &str| {
        s.http
            .request(m, s.url(path))
            .header(
                "cookie",
                format!("theme=dark; shearlab_token={}", lab.alpha_write),
            )
            .send()
    };
    assert_eq!(cookie(M::GET, "/api/v1/jobs").await.unwrap().status(), 200);
    assert_eq!(
        cookie(M::DELETE, &format!("/api/v1/jobs/{id}"))
            .await
            .unwrap()
            .status(),
        401
    );
    assert_eq!(
        send(&s, M::DELETE, &format!("/api/v1/jobs/{id}"), write, None)
            .await
            .0,
        204
    );

    // Admin: whoami, create a token (not above its own scope), revoke it.
    let admin = Some(lab.alpha_admin.as_str());
    let (_, _, me) = get(&s, "/api/v1/whoami", admin).await;
    let me: Value = serde_json::from_str(&me).unwrap();
    assert_eq!(
        (me["lab"].as_str(), me["scope"].as_str()),
        (Some("alpha"), Some("admin"))
    );
    let (status, _, created) = send(
        &s,
        M::POST,
        "/api/v1/tokens",
        admin,
        Some(&json!({"scope": "read", "label": "student"})),
    )
    .await;
    assert_eq!(status, 201, "{created}");
    let created: Value = serde_json::from_str(&created).unwrap();
    let student = created["token"].as_str().unwrap().to_string();
    assert_eq!(get(&s, "/api/v1/jobs", Some(&student)).await.0, 200);
    // The listing never shows a secret.
    let (_, _, listing) = get(&s, "/api/v1/tokens", admin).await;
    assert!(!listing.contains(&student[21..]), "a secret leaked");
    assert!(listing.contains(created["id"].as_str().unwrap()));
    // A field it does not know is named.
    let (status, _, bad) = send(
        &s,
        M::POST,
        "/api/v1/tokens",
        admin,
        Some(&json!({"scope": "read", "scopes": 1})),
    )
    .await;
    assert_eq!(status, 400);
    assert!(bad.contains("scopes"), "{bad}");
    // A write token cannot mint tokens; beta's admin cannot revoke alpha's token.
    let token_id = created["id"].as_str().unwrap();
    // Tokens made through the API stay within the maker's limits.
    let (status, _, body) = send(
        &s,
        M::POST,
        "/api/v1/tokens",
        admin,
        Some(&json!({"scope": "read", "rate_per_minute": 1_000_000})),
    )
    .await;
    assert_eq!(status, 400, "{body}");
    assert!(body.contains("rate_per_minute"), "{body}");
    // The student's open events stream ends when the token is revoked.
    let events = s
        .http
        .get(s.url("/api/v1/events"))
        .bearer_auth(&student)
        .send()
        .await
        .unwrap();
    assert_eq!(events.status(), 200);
    let mut events = events.bytes_stream();
    assert_eq!(
        send(
            &s,
            M::POST,
            "/api/v1/tokens",
            write,
            Some(&json!({"scope": "read"}))
        )
        .await
        .0,
        403
    );
    let path = format!("/api/v1/tokens/{token_id}");
    assert_eq!(
        send(&s, M::DELETE, &path, Some(&lab.beta_admin), None)
            .await
            .0,
        404
    );
    assert_eq!(get(&s, "/api/v1/jobs", Some(&student)).await.0, 200);
    assert_eq!(send(&s, M::DELETE, &path, admin, None).await.0, 200);
    let (status, _, body) = get(&s, "/api/v1/jobs", Some(&student)).await;
    assert_eq!(status, 401);
    assert!(body.contains("revoked"), "{body}");
    let ended = tokio::time::timeout(Duration::from_secs(10), async {
        while let Some(chunk) = events.next().await {
            if chunk.is_err() {
                break;
            }
        }
    })
    .await;
    assert!(ended.is_ok(), "the revoked token's stream still runs");

    // Another site's page is refused (no CORS is offered); the dashboard's own origin is not.
    let origin = |o: &str| {
        s.http
            .get(s.url("/api/v1/jobs"))
            .bearer_auth(&lab.alpha_read)
            .header("origin", o.to_string())
            .send()
    };
    assert_eq!(origin("http://evil.example").await.unwrap().status(), 403);
    assert_eq!(origin(&s.base).await.unwrap().status(), 200);

    // Expiry, on both sides of the time without waiting for it: a token whose time is still
    // ahead passes, one whose time has come (the store compares `expires_at <= now`) is 401.
    let expiring = |expires_at: i64| {
        let store = &lab.store;
        async move {
            store
                .create_token(&NewToken {
                    lab: "alpha".into(),
                    scope: Scope::Read,
                    label: None,
                    expires_at: Some(expires_at),
                    limits: TokenLimits::default(),
                })
                .await
                .unwrap()
                .1
        }
    };
    let ahead = expiring(now_ms() + 60_000).await;
    assert_eq!(get(&s, "/api/v1/jobs", Some(&ahead)).await.0, 200);
    let come = expiring(now_ms()).await;
    let (status, _, body) = get(&s, "/api/v1/jobs", Some(&come)).await;
    assert_eq!(status, 401);
    assert!(body.contains("expired"), "{body}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn limits_answer_429_with_retry_after() {
    let s = Server::start_with(1, AuthMode::Token).await;
    let lab = labs(&s).await;
    use reqwest::Method as M;
    let limited = |limits: TokenLimits| token(&lab.store, "alpha", Scope::Write, limits);
    let d = TokenLimits::default();
    // Request rate: 6 per minute → 6 pass, the 7th waits about 10 s.
    let slow = limited(TokenLimits {
        rate_per_minute: 6,
        ..d
    })
    .await;
    for _ in 0..6 {
        assert_eq!(get(&s, "/api/v1/jobs", Some(&slow)).await.0, 200);
    }
    let (status, headers, body) = get(&s, "/api/v1/jobs", Some(&slow)).await;
    assert_eq!(status, 429, "{body}");
    let retry: u64 = headers["retry-after"].to_str().unwrap().parse().unwrap();
    assert!((9..=10).contains(&retry), "Retry-After {retry}");
    // Other tokens are not slowed.
    assert_eq!(get(&s, "/api/v1/jobs", Some(&lab.alpha_read)).await.0, 200);

    // Active jobs: one at a time; a long simulation holds the slot.
    let one = limited(TokenLimits {
        max_active_jobs: 1,
        ..d
    })
    .await;
    let long = json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 0.02}, "theta_deg": [0], "strain": 50.0},
        "dem": {"n": 60, "seed": 5}});
    let (status, running) = submit(&s, &one, &long, "?dedup=false").await;
    assert_eq!(status, 201, "{running}");
    let (status, headers, body) = send(
        &s,
        M::POST,
        "/api/v1/jobs?dedup=false",
        Some(&one),
        Some(&sweep(1, 3)),
    )
    .await;
    assert_eq!(status, 429, "{body}");
    assert!(body.contains("limit is 1"), "{body}");
    assert!(headers.contains_key("retry-after"));
    // Once it is cancelled the slot is free again.
    let id = running["id"].as_str().unwrap();
    send(
        &s,
        M::POST,
        &format!("/api/v1/jobs/{id}/cancel"),
        Some(&one),
        None,
    )
    .await;
    wait(&s, &one, id).await;
    let (status, _) = submit(&s, &one, &sweep(1, 3), "?dedup=false").await;
    assert_eq!(status, 201);

    // Upload bytes per 24 h: room for one file, not two; a file over the whole allowance too.
    let file = rheometer_file();
    let uploader = limited(TokenLimits {
        upload_bytes_per_day: file.len() as i64 + 100,
        ..d
    })
    .await;
    let (_, exp) = submit(&s, &uploader, &experiment(&[90.0, 180.0]), "").await;
    let exp = exp["id"].as_str().unwrap().to_string();
    let (status, body) = upload(&s, &uploader, &exp, 90.0, file.clone()).await;
    assert_eq!(status, 201, "{body}");
    let (status, body) = upload(&s, &uploader, &exp, 180.0, file.clone()).await;
    assert_eq!(status, 429, "{body}");
    // The first upload leaves the window in 24 h.
    let retry = body["retry_after"].as_u64().unwrap();
    assert!((86_000..=86_400).contains(&retry), "{retry}");
    // Nothing of the refused file was stored.
    let (_, _, data) = get(&s, &format!("/api/v1/jobs/{exp}/data"), Some(&uploader)).await;
    let data: Value = serde_json::from_str(&data).unwrap();
    assert_eq!(data["uploads"].as_array().unwrap().len(), 1);
    // A file name with control characters is refused (it would go out in a header).
    let r = s
        .http
        .post(s.url(&format!(
            "/api/v1/jobs/{exp}/data?theta_deg=180&file_name=a%01b"
        )))
        .bearer_auth(&lab.alpha_write)
        .body(file.clone())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    assert!(r.text().await.unwrap().contains("file_name"));
    let (_, _, p) = get(
        &s,
        &format!("/api/v1/jobs/{exp}/provenance"),
        Some(&uploader),
    )
    .await;
    let p: Value = serde_json::from_str(&p).unwrap();
    let (token_id, _) = shearlab::auth::parse_token(&uploader).unwrap();
    assert_eq!(
        (p["lab"].as_str(), p["submitted_by"].as_str()),
        (Some("alpha"), Some(token_id))
    );
    use sha2::Digest;
    assert_eq!(
        p["uploads"][0]["sha256"].as_str().unwrap(),
        hex::encode(sha2::Sha256::digest(&file))
    );
    assert_eq!(
        p["uploads"][0]["provenance"]["sha256"],
        p["uploads"][0]["sha256"]
    );
    s.stop().await;
}

#[test]
fn without_tokens_the_server_stays_on_loopback() {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/s.db", dir.path().display());
    let out = bin()
        .args(["serve", "--addr", "0.0.0.0:0", "--db", &db])
        .env_remove("SHEARLAB_AUTH")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("refusing to serve on 0.0.0.0:0 without authentication"),
        "{err}"
    );
    assert!(err.contains("--auth token"), "{err}");
}

#[test]
fn the_admin_cli_creates_lists_and_revokes() {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/s.db", dir.path().display());
    let run = |args: &[&str]| {
        let out = bin()
            .args(["admin", "--db", &db])
            .args(args)
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).to_string(),
            String::from_utf8_lossy(&out.stderr).to_string(),
        )
    };
    assert_eq!(run(&["create-lab", "rheo"]).0, Some(0));
    let (code, _, err) = run(&["create-lab", "rheo"]);
    assert_eq!(code, Some(1));
    assert!(err.contains("exists already"), "{err}");
    let (code, _, err) = run(&["create-lab", "Bad Name"]);
    assert_eq!(code, Some(1));
    assert!(err.contains("\"Bad Name\""), "{err}");
    let (code, _, err) = run(&["create-token", "--lab", "nolab", "--scope", "read"]);
    assert_eq!(code, Some(1));
    assert!(err.contains("no lab named \"nolab\""), "{err}");
    let (code, out, _) = run(&[
        "create-token",
        "--lab",
        "rheo",
        "--scope",
        "write",
        "--expires",
        "30",
        "--label",
        "ci",
    ]);
    assert_eq!(code, Some(0));
    let token = out.lines().last().unwrap().to_string();
    let (id, _) = shearlab::auth::parse_token(&token).expect("the last line is the token");
    let (_, listing, _) = run(&["list-tokens", "--lab", "rheo"]);
    assert!(
        listing.contains(id) && listing.contains("valid") && listing.contains("ci"),
        "{listing}"
    );
    assert!(!listing.contains(&token[21..]), "a secret leaked");
    let (_, labs, _) = run(&["list-labs"]);
    assert!(labs.lines().any(|l| l.starts_with("rheo\t0\t1")), "{labs}");
    assert_eq!(run(&["revoke-token", id]).0, Some(0));
    let (_, listing, _) = run(&["list-tokens"]);
    assert!(listing.contains("revoked"), "{listing}");
    let (code, _, err) = run(&["revoke-token", "0000000000000000"]);
    assert_eq!(code, Some(1));
    assert!(err.contains("no token"), "{err}");
}

fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    fn walk(base: &Path, dir: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                let rel = p.strip_prefix(base).unwrap().to_string_lossy().to_string();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn export_import_round_trip_and_backup_restore() {
    // A single-user server (lab `local`): a model job, a simulation, an experiment with a file.
    let s = Server::start(1).await;
    let gw = s.submit(&sweep(3, 40)).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    let dem = json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 0.02}, "theta_deg": [0, 90], "strain": 0.02},
        "dem": {"n": 60, "seed": 5, "replicas": 2}});
    let dem = s.submit(&dem).await["id"].as_str().unwrap().to_string();
    let exp = s.submit(&experiment(&[90.0])).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    let r = s
        .http
        .post(s.url(&format!(
            "/api/v1/jobs/{exp}/data?theta_deg=90&file_name=run%201.csv"
        )))
        .body(rheometer_file())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    for id in [&gw, &dem, &exp] {
        assert_eq!(s.wait(id).await["status"], "succeeded");
    }
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let db2 = format!("sqlite://{}/other.db", tmp.path().display());
    let cli = |args: &[&str]| {
        let out = bin().args(args).output().unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    // Exported while the server runs.
    let report = cli(&[
        "export",
        "--db",
        &s.db(),
        "--lab",
        "local",
        "--to",
        a.to_str().unwrap(),
    ]);
    assert!(report.contains("3 jobs"), "{report}");
    cli(&["import", "--db", &db2, a.to_str().unwrap()]);
    cli(&[
        "export",
        "--db",
        &db2,
        "--lab",
        "local",
        "--to",
        b.to_str().unwrap(),
    ]);
    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (k, v) in &fa {
        assert!(v == &fb[k], "{k} differs after export → import → export");
    }
    // Every row is back, exactly (points with their raw channels, uploads with their bytes).
    let one = Store::open_existing(&s.db()).await.unwrap();
    let two = Store::open_existing(&db2).await.unwrap();
    for id in [&gw, &dem, &exp] {
        let (x, y) = (
            one.job_rows(id).await.unwrap(),
            two.job_rows(id).await.unwrap(),
        );
        assert!(!x.points.is_empty());
        assert_eq!(x, y, "job {id}");
    }
    // The series file is the API's series with a units row, every point.
    let csv = String::from_utf8(fa[&format!("jobs/{gw}/series.csv")].clone()).unwrap();
    assert_eq!(csv.lines().count() - 2, 3 * 41);
    assert!(csv.lines().nth(1).unwrap().starts_with(",deg,1,eta0,eta0"));
    // The manifest's hashes are the files'.
    let manifest: Value = serde_json::from_slice(&fa["manifest.json"]).unwrap();
    for f in manifest["files"].as_array().unwrap() {
        let bytes = &fa[f["path"].as_str().unwrap()];
        use sha2::Digest;
        assert_eq!(
            f["sha256"].as_str().unwrap(),
            hex::encode(sha2::Sha256::digest(bytes))
        );
    }
    // Importing again changes nothing; into another lab, the same jobs would collide by id.
    let again = cli(&["import", "--db", &db2, a.to_str().unwrap()]);
    assert!(
        again.contains("0 jobs (3 already there identically)"),
        "{again}"
    );
    // A changed file is refused, naming it, and nothing is written.
    let c = tmp.path().join("c");
    let db3 = format!("sqlite://{}/third.db", tmp.path().display());
    copy_dir(&a, &c);
    let series = c.join(format!("jobs/{gw}/series.csv"));
    let text = std::fs::read_to_string(&series)
        .unwrap()
        .replacen(",0.", ",1.", 1);
    std::fs::write(&series, text).unwrap();
    let out = bin()
        .args(["import", "--db", &db3, c.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("series.csv") && err.contains("SHA-256"),
        "{err}"
    );
    let three = Store::open(&db3).await.unwrap();
    assert!(three.lab_jobs("local").await.unwrap().is_empty());
    // A job that claims to be running is refused (nothing would ever resume it), even with
    // the manifest's hash updated to match.
    let d = tmp.path().join("d");
    copy_dir(&a, &d);
    let job_file = format!("jobs/{gw}/job.json");
    let text = std::fs::read_to_string(d.join(&job_file))
        .unwrap()
        .replace("\"succeeded\"", "\"running\"");
    std::fs::write(d.join(&job_file), &text).unwrap();
    let mut m: Value =
        serde_json::from_slice(&std::fs::read(d.join("manifest.json")).unwrap()).unwrap();
    for f in m["files"].as_array_mut().unwrap() {
        if f["path"] == job_file.as_str() {
            use sha2::Digest;
            f["sha256"] = json!(hex::encode(sha2::Sha256::digest(text.as_bytes())));
        }
    }
    std::fs::write(d.join("manifest.json"), serde_json::to_vec(&m).unwrap()).unwrap();
    let out = bin()
        .args(["import", "--db", &db3, d.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("job.json") && err.contains("running"), "{err}");
    assert!(three.lab_jobs("local").await.unwrap().is_empty());
    // Into a non-empty folder: refused.
    let out = bin()
        .args([
            "export",
            "--db",
            &s.db(),
            "--lab",
            "local",
            "--to",
            a.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));

    // Backup while serving, then "restore" (serve from the copy): every row is there.
    let backup = tmp.path().join("backup.db");
    cli(&["backup", "--db", &s.db(), "--to", backup.to_str().unwrap()]);
    let restored = Store::open_existing(&format!("sqlite://{}", backup.display()))
        .await
        .unwrap();
    for id in [&gw, &dem, &exp] {
        assert_eq!(
            one.job_rows(id).await.unwrap(),
            restored.job_rows(id).await.unwrap()
        );
    }
    s.stop().await;
}

fn copy_dir(from: &Path, to: &Path) {
    for (rel, bytes) in files(from) {
        let p = to.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_single_user_mode_answers_loopback_names_only() {
    let s = Server::start(1).await;
    let with_host = |host: &str| {
        s.http
            .get(s.url("/api/v1/jobs"))
            .header("host", host.to_string())
            .send()
    };
    // A page on a rebinding domain names itself in Host.
    let r = with_host("rebind.example:8080").await.unwrap();
    assert_eq!(r.status(), 403);
    assert!(r.text().await.unwrap().contains("loopback"));
    for ok in ["localhost:8080", "127.0.0.1", "[::1]:9000", "app.localhost"] {
        assert_eq!(with_host(ok).await.unwrap().status(), 200, "{ok}");
    }
    // A cross-site form post (no CORS preflight for text/plain) is refused by its Origin.
    let r = s
        .http
        .post(s.url("/api/v1/jobs"))
        .header("origin", "http://evil.example")
        .header("content-type", "text/plain")
        .body(sweep(1, 2).to_string())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 403);
    let list: Value = s.get("/api/v1/jobs").await.json().await.unwrap();
    assert_eq!(list["jobs"].as_array().unwrap().len(), 0);
    s.stop().await;
}
