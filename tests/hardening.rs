//! Hostile and careless use (issue 17), through real servers on port 0: each test is an
//! adversarial case that the service used to get wrong.

mod common;

use serde_json::{Value, json};

use std::time::Duration;

use common::Server;
use shearlab::api::auth::AuthMode;
use shearlab::auth::{Scope, TokenLimits};
use shearlab::store::{NewToken, Store};
use tokio_tungstenite::connect_async;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

/// A token of `lab` made by the admin CLI's store call (a root token).
async fn root_token(store: &Store, lab: &str, scope: Scope, limits: TokenLimits) -> String {
    store
        .create_token(&NewToken {
            lab: lab.into(),
            scope,
            label: Some(format!("{lab} root")),
            expires_at: None,
            limits,
        })
        .await
        .unwrap()
        .1
}

/// A token server with a lab `alpha` and a root token of `scope` for it (the admin CLI's
/// way): the server, its store and the token.
async fn alpha_server(scope: Scope) -> (Server, Store, String) {
    let s = Server::start_with(1, AuthMode::Token).await;
    let store = Store::open(&s.db()).await.unwrap();
    store.create_lab("alpha").await.unwrap();
    let token = root_token(&store, "alpha", scope, TokenLimits::default()).await;
    (s, store, token)
}

/// A token server with `limits` and the labs `labs`: the server and its store.
async fn token_server(limits: shearlab::api::Limits, labs: &[&str]) -> (Server, Store) {
    let s = Server::start_limited(1, AuthMode::Token, limits).await;
    let store = Store::open(&s.db()).await.unwrap();
    for lab in labs {
        store.create_lab(lab).await.unwrap();
    }
    (s, store)
}

/// A request with a bearer token: status and body.
async fn call(
    s: &Server,
    method: reqwest::Method,
    path: &str,
    token: &str,
    body: Option<&Value>,
) -> (u16, Value) {
    let mut r = s.http.request(method, s.url(path)).bearer_auth(token);
    if let Some(b) = body {
        r = r.json(b);
    }
    let r = r.send().await.unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

/// A child token made through the API by `parent`: (its text, its record).
async fn child_token(s: &Server, parent: &str, scope: &str) -> (String, Value) {
    let (status, body) = call(
        s,
        reqwest::Method::POST,
        "/api/v1/tokens",
        parent,
        Some(&json!({"scope": scope, "label": "child"})),
    )
    .await;
    assert_eq!(status, 201, "{body}");
    (body["token"].as_str().unwrap().to_string(), body)
}

/// A simulation that runs for minutes unless cancelled.
fn long_dem() -> Value {
    json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 0.02}, "theta_deg": [0], "strain": 50.0},
        "dem": {"n": 60, "seed": 5}})
}

/// The experiment of tests/experiment.rs, in short.
fn experiment(thetas: &[f64]) -> Value {
    json!({"kind": "experiment", "phi": 0.45, "label": "hardening",
        "protocol": {"preshear": {"strain": 10.0}, "theta_deg": thetas, "strain": 5.0, "rate": 0.4},
        "instrument": {"plate_area_m2": 1.2e-3},
        "sample": {"eta0_pa_s": 38.4, "particle_diameter_m": 40e-6, "fluid": "PEG-PPG", "temperature_c": 25.0},
        "operator": "test", "date": "2026-12-16"})
}

/// Percent-decoding of RFC 3986 (written here, independently of the server's encoder).
fn percent_decode(s: &str) -> Vec<u8> {
    let b = s.as_bytes();
    let mut out = Vec::new();
    let mut k = 0;
    while k < b.len() {
        if b[k] == b'%' {
            out.push(
                u8::from_str_radix(std::str::from_utf8(&b[k + 1..k + 3]).unwrap(), 16).unwrap(),
            );
            k += 3;
        } else {
            out.push(b[k]);
            k += 1;
        }
    }
    out
}

#[tokio::test]
async fn a_spec_with_characters_after_its_json_is_refused_and_nothing_is_stored() {
    let s = Server::start(1).await;
    let spec = common::sweep(2, 4).to_string();
    for tail in ["x", "}", " {}", "\n[]", "0"] {
        let r = s
            .http
            .post(s.url("/api/v1/jobs"))
            .header("content-type", "application/json")
            .body(format!("{spec}{tail}"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 400, "{tail:?}");
        let p: Value = r.json().await.unwrap();
        assert!(
            p["detail"]
                .as_str()
                .unwrap()
                .contains("after the job's JSON"),
            "{p}"
        );
    }
    // Trailing white space is still JSON's.
    let r = s
        .http
        .post(s.url("/api/v1/jobs"))
        .header("content-type", "application/json")
        .body(format!("{spec} \n\t"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let list: Value = s.get("/api/v1/jobs").await.json().await.unwrap();
    assert_eq!(list["jobs"].as_array().unwrap().len(), 1, "{list}");
    s.stop().await;
}

#[tokio::test]
async fn a_non_ascii_file_name_downloads_under_its_own_name() {
    let s = Server::start(1).await;
    let job = s.submit(&experiment(&[90.0])).await;
    let id = job["id"].as_str().unwrap();
    // Preshear rows for 10 s before the rotation at t = 0, then 50 rows after it.
    let mut file = String::from("time,F_parallel,F_perp\nms,mN,mN\n");
    for k in 0..100 {
        file.push_str(&format!("{},{},0\n", -10_000.0 + 100.0 * k as f64, 2.0));
    }
    for k in 0..50 {
        file.push_str(&format!(
            "{},{},0.1\n",
            50.0 * k as f64,
            2.0 + 0.01 * k as f64
        ));
    }
    let name = "é rhéo \"90°\" ;.csv";
    let query: String = name.bytes().map(|b| format!("%{b:02X}")).collect();
    let r = s
        .http
        .post(s.url(&format!(
            "/api/v1/jobs/{id}/data?theta_deg=90&file_name={query}"
        )))
        .header("content-type", "text/plain")
        .body(file.clone())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201, "{:?}", r.text().await);
    let up: Value = r.json().await.unwrap();
    let uid = up["upload"]["id"].as_str().unwrap();
    let r = s.get(&format!("/api/v1/jobs/{id}/data/{uid}/file")).await;
    assert_eq!(r.status(), 200);
    let cd = r.headers()["content-disposition"]
        .to_str()
        .unwrap()
        .to_string();
    assert!(cd.is_ascii(), "{cd}");
    let star = cd.split("filename*=UTF-8''").nth(1).expect("filename*");
    let star = star.split(';').next().unwrap();
    assert_eq!(String::from_utf8(percent_decode(star)).unwrap(), name);
    assert!(cd.contains("filename=\"_ rh_o _90__ ;.csv\""), "{cd}");
    assert_eq!(r.text().await.unwrap(), file);
    s.stop().await;
}

#[tokio::test]
async fn tokens_record_their_lineage_and_end_with_their_parent() {
    let (s, store, root) = alpha_server(Scope::Admin).await;
    let root_id = root[4..20].to_string();
    let (child, child_rec) = child_token(&s, &root, "admin").await;
    let child_id = child_rec["id"].as_str().unwrap().to_string();
    assert_eq!(child_rec["parent_id"], root_id.as_str());
    assert_eq!(child_rec["root_id"], root_id.as_str());
    let (grandchild, grand_rec) = child_token(&s, &child, "read").await;
    assert_eq!(grand_rec["parent_id"], child_id.as_str());
    assert_eq!(grand_rec["root_id"], root_id.as_str());
    let (sibling, _) = child_token(&s, &root, "read").await;
    for t in [&child, &grandchild, &sibling] {
        assert_eq!(
            call(&s, reqwest::Method::GET, "/api/v1/jobs", t, None)
                .await
                .0,
            200
        );
    }
    // Revoking the child through the API ends the grandchild too, not the sibling.
    let (status, _) = call(
        &s,
        reqwest::Method::DELETE,
        &format!("/api/v1/tokens/{child_id}"),
        &root,
        None,
    )
    .await;
    assert_eq!(status, 200);
    let (status, body) = call(&s, reqwest::Method::GET, "/api/v1/jobs", &grandchild, None).await;
    assert_eq!(status, 401, "{body}");
    assert!(
        body["detail"].as_str().unwrap().contains("revoked"),
        "{body}"
    );
    assert_eq!(
        call(&s, reqwest::Method::GET, "/api/v1/jobs", &sibling, None)
            .await
            .0,
        200
    );
    let (_, list) = call(&s, reqwest::Method::GET, "/api/v1/tokens", &root, None).await;
    let grand = list["tokens"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["id"] == grand_rec["id"])
        .unwrap()
        .clone();
    assert!(grand["revoked_at"].is_i64(), "{grand}");
    // Revoking the root (the admin CLI's way) ends the whole family.
    store.revoke_token(&root_id, None).await.unwrap();
    let (status, _) = call(&s, reqwest::Method::GET, "/api/v1/jobs", &sibling, None).await;
    assert_eq!(status, 401);

    // A parent that expires takes its children with it, even one whose own record says
    // otherwise (the chain is checked, not only the copy of the expiry).
    let mortal = store
        .create_token(&NewToken {
            lab: "alpha".into(),
            scope: Scope::Admin,
            label: None,
            expires_at: Some(shearlab::store::now_ms() + 60_000),
            limits: TokenLimits::default(),
        })
        .await
        .unwrap()
        .1;
    let (kid, kid_rec) = child_token(&s, &mortal, "read").await;
    assert!(kid_rec["expires_at"].is_i64(), "{kid_rec}");
    sqlx::query("UPDATE tokens SET expires_at = NULL WHERE id = ?")
        .bind(kid_rec["id"].as_str().unwrap())
        .execute(store.pool())
        .await
        .unwrap();
    sqlx::query("UPDATE tokens SET expires_at = 1 WHERE id = ?")
        .bind(&mortal[4..20])
        .execute(store.pool())
        .await
        .unwrap();
    let (status, body) = call(&s, reqwest::Method::GET, "/api/v1/jobs", &kid, None).await;
    assert_eq!(status, 401, "{body}");
    assert!(
        body["detail"].as_str().unwrap().contains("expired"),
        "{body}"
    );
    s.stop().await;
}

#[tokio::test]
async fn children_share_their_roots_rate_and_active_job_budget() {
    let s = Server::start_with(1, AuthMode::Token).await;
    let store = Store::open(&s.db()).await.unwrap();
    store.create_lab("alpha").await.unwrap();
    let root = root_token(
        &store,
        "alpha",
        Scope::Admin,
        TokenLimits {
            rate_per_minute: 10,
            ..TokenLimits::default()
        },
    )
    .await;
    // Three requests of the root's ten make three children (each capped at 10 a minute).
    let mut children = Vec::new();
    for _ in 0..3 {
        children.push(child_token(&s, &root, "read").await.0);
    }
    let mut served = 0;
    let mut refused = Vec::new();
    for _ in 0..10 {
        for c in &children {
            let (status, body) = call(&s, reqwest::Method::GET, "/api/v1/jobs", c, None).await;
            match status {
                200 => served += 1,
                429 => refused.push(body),
                other => panic!("{other}: {body}"),
            }
        }
    }
    // Seven left in the root's bucket (plus at most one refilled while this ran), not 30.
    assert!((7..=8).contains(&served), "served {served}");
    assert!(
        refused[0]["detail"]
            .as_str()
            .unwrap()
            .contains(&format!("of token {}", &root[4..20])),
        "{}",
        refused[0]
    );
    // The root itself has spent its budget through its children.
    assert_eq!(
        call(&s, reqwest::Method::GET, "/api/v1/jobs", &root, None)
            .await
            .0,
        429
    );

    // Active jobs: a root allowing 1 job; its two children (each allowed 1) share it.
    let busy = root_token(
        &store,
        "alpha",
        Scope::Admin,
        TokenLimits {
            max_active_jobs: 1,
            ..TokenLimits::default()
        },
    )
    .await;
    let (a, _) = child_token(&s, &busy, "write").await;
    let (b, _) = child_token(&s, &busy, "write").await;
    let (status, job) = call(
        &s,
        reqwest::Method::POST,
        "/api/v1/jobs?dedup=false",
        &a,
        Some(&long_dem()),
    )
    .await;
    assert_eq!(status, 201, "{job}");
    let (status, body) = call(
        &s,
        reqwest::Method::POST,
        "/api/v1/jobs?dedup=false",
        &b,
        Some(&common::sweep(1, 3)),
    )
    .await;
    assert_eq!(status, 429, "{body}");
    assert!(
        body["detail"].as_str().unwrap().contains("limit is 1"),
        "{body}"
    );
    let id = job["id"].as_str().unwrap();
    call(
        &s,
        reqwest::Method::POST,
        &format!("/api/v1/jobs/{id}/cancel"),
        &a,
        None,
    )
    .await;
    for _ in 0..200 {
        let (_, j) = call(
            &s,
            reqwest::Method::GET,
            &format!("/api/v1/jobs/{id}"),
            &a,
            None,
        )
        .await;
        if j["status"] == "cancelled" {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    let (status, body) = call(
        &s,
        reqwest::Method::POST,
        "/api/v1/jobs?dedup=false",
        &b,
        Some(&common::sweep(1, 3)),
    )
    .await;
    assert_eq!(status, 201, "{body}");
    s.stop().await;
}

/// Open the events stream with `token`: its status (the response is kept open while held).
async fn open_events(s: &Server, token: &str) -> (u16, reqwest::Response) {
    let r = s
        .http
        .get(s.url("/api/v1/events"))
        .bearer_auth(token)
        .send()
        .await
        .unwrap();
    (r.status().as_u16(), r)
}

#[tokio::test]
async fn open_streams_are_capped_per_token_and_per_lab() {
    let limits = shearlab::api::Limits {
        streams_per_token: 2,
        streams_per_lab: 3,
        ..Server::limits()
    };
    let (s, store) = token_server(limits, &["alpha", "beta"]).await;
    let d = TokenLimits::default();
    let a1 = root_token(&store, "alpha", Scope::Write, d).await;
    let a2 = root_token(&store, "alpha", Scope::Read, d).await;
    let b = root_token(&store, "beta", Scope::Read, d).await;
    // A running job to hold WebSockets open on.
    let (_, job) = call(
        &s,
        reqwest::Method::POST,
        "/api/v1/jobs?dedup=false",
        &a1,
        Some(&long_dem()),
    )
    .await;
    let id = job["id"].as_str().unwrap().to_string();
    let ws_url = format!("ws://{}/api/v1/jobs/{id}/stream", s.addr);
    let mut request = ws_url.clone().into_client_request().unwrap();
    request
        .headers_mut()
        .insert("authorization", format!("Bearer {a1}").parse().unwrap());
    let (ws, _) = connect_async(request).await.expect("first stream");
    let (st, _events1) = open_events(&s, &a1).await;
    assert_eq!(st, 200);
    // The token's third stream is refused, naming the cap; the WebSocket the same way.
    let (st, r) = open_events(&s, &a1).await;
    assert_eq!(st, 429);
    let p: Value = r.json().await.unwrap();
    assert!(p["detail"].as_str().unwrap().contains("limit is 2"), "{p}");
    let mut request = ws_url.clone().into_client_request().unwrap();
    request
        .headers_mut()
        .insert("authorization", format!("Bearer {a1}").parse().unwrap());
    assert!(connect_async(request).await.is_err());
    // Another token of the lab has one left of the lab's three, then the lab is full.
    let (st, _events2) = open_events(&s, &a2).await;
    assert_eq!(st, 200);
    let (st, r) = open_events(&s, &a2).await;
    assert_eq!(st, 429);
    let p: Value = r.json().await.unwrap();
    assert!(p["detail"].as_str().unwrap().contains("lab alpha"), "{p}");
    // Another lab is not starved.
    let (st, _events3) = open_events(&s, &b).await;
    assert_eq!(st, 200);
    // A stream that ends gives its slot back.
    drop(ws);
    let mut reopened = false;
    for _ in 0..100 {
        tokio::time::sleep(Duration::from_millis(50)).await;
        let (st, r) = open_events(&s, &a1).await;
        if st == 200 {
            reopened = true;
            drop(r);
            break;
        }
    }
    assert!(reopened, "the closed WebSocket's slot did not come back");
    call(
        &s,
        reqwest::Method::POST,
        &format!("/api/v1/jobs/{id}/cancel"),
        &a1,
        None,
    )
    .await;
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn heavy_reads_are_capped_per_token_until_their_bodies_are_sent() {
    // Issue 32 §4: three concurrent /polar?rings=400 saturated both cores for 30 s. A
    // token has at most `heavy_reads_per_token` heavy reads answered at once; the slot is
    // held until the body is sent, so a client that does not read keeps it.
    let limits = shearlab::api::Limits {
        heavy_reads_per_token: 2,
        ..Server::limits()
    };
    let (s, store) = token_server(limits, &["alpha"]).await;
    let d = TokenLimits::default();
    let a1 = root_token(&store, "alpha", Scope::Write, d).await;
    let a2 = root_token(&store, "alpha", Scope::Read, d).await;
    // A series far larger than the socket's and the writer's buffers (tens of MB).
    let (status, job) = call(
        &s,
        reqwest::Method::POST,
        "/api/v1/jobs",
        &a1,
        Some(&common::sweep(10, 20_000)),
    )
    .await;
    assert_eq!(status, 201, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    loop {
        let (_, j) = call(
            &s,
            reqwest::Method::GET,
            &format!("/api/v1/jobs/{id}"),
            &a1,
            None,
        )
        .await;
        if j["status"] == "succeeded" {
            break;
        }
        // (Queued and running go on; a failed or cancelled job is the end of the test.)
        assert!(
            !matches!(j["status"].as_str(), Some("failed" | "cancelled")),
            "{j}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let series = s.url(&format!("/api/v1/jobs/{id}/series"));
    let open = |token: &str| s.http.get(&series).bearer_auth(token).send();
    // Two series being answered, their bodies not read.
    let first = open(&a1).await.unwrap();
    let second = open(&a1).await.unwrap();
    assert_eq!(
        (first.status().as_u16(), second.status().as_u16()),
        (200, 200)
    );
    // A third heavy read of the token (a polar grid this time) is refused, naming the cap.
    let r = s
        .http
        .get(s.url(&format!("/api/v1/jobs/{id}/polar")))
        .bearer_auth(&a1)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 429);
    assert_eq!(r.headers()["retry-after"], "2");
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let p: Value = r.json().await.unwrap();
    let detail = p["detail"].as_str().unwrap();
    assert!(
        detail.contains("limit is 2") && detail.contains("--max-heavy-reads-per-token"),
        "{p}"
    );
    assert_eq!(p["errors"][0]["field"], "token", "{p}");
    // Light requests of the token and heavy reads of another token are served.
    let (status, _) = call(
        &s,
        reqwest::Method::GET,
        &format!("/api/v1/jobs/{id}"),
        &a1,
        None,
    )
    .await;
    assert_eq!(status, 200);
    let other = open(&a2).await.unwrap();
    assert_eq!(other.status().as_u16(), 200);
    drop(other);
    // A body read to its end gives its slot back; so does a client that leaves.
    let body = first.bytes().await.unwrap();
    assert!(body.len() > 10 << 20, "{} bytes", body.len());
    // (The slot comes back as the server drops the body, within moments of its end.)
    let served_soon = || async {
        for _ in 0..100 {
            let r = open(&a1).await.unwrap();
            if r.status().as_u16() == 200 {
                return Some(r);
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        None
    };
    let third = served_soon().await;
    assert!(
        third.is_some(),
        "the slot of a body read to its end did not come back"
    );
    // Two held again (`second`, `third`): full.
    assert_eq!(open(&a1).await.unwrap().status().as_u16(), 429);
    drop(second);
    let freed = served_soon().await.is_some();
    drop(third);
    assert!(freed, "the slot of a client that left did not come back");
    s.stop().await;
}

#[tokio::test]
async fn requests_with_bad_tokens_are_rate_limited_per_client() {
    let limits = shearlab::api::Limits {
        bad_token_rate_per_minute: 5,
        ..Server::limits()
    };
    let (s, store) = token_server(limits, &["alpha"]).await;
    let good = root_token(&store, "alpha", Scope::Read, TokenLimits::default()).await;
    let guess = format!("shl_{}_{}", "0".repeat(16), "1".repeat(64));
    let mut statuses = Vec::new();
    for _ in 0..8 {
        statuses.push(
            call(&s, reqwest::Method::GET, "/api/v1/jobs", &guess, None)
                .await
                .0,
        );
    }
    assert_eq!(statuses, [401, 401, 401, 401, 401, 429, 429, 429]);
    let r = s
        .http
        .get(s.url("/api/v1/jobs"))
        .bearer_auth(&guess)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 429);
    let retry: u64 = r.headers()["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!((1..=12).contains(&retry), "{retry}");
    // No token at all counts the same; a good token from the same address is served.
    assert_eq!(s.get("/api/v1/jobs").await.status(), 429);
    assert_eq!(
        call(&s, reqwest::Method::GET, "/api/v1/jobs", &good, None)
            .await
            .0,
        200
    );
    s.stop().await;
}

#[tokio::test]
async fn a_simulation_above_the_cost_limit_is_refused_with_its_estimate() {
    let limits = shearlab::api::Limits {
        max_job_particle_strain: 1e6,
        max_job_memory_bytes: 1e9,
        ..Server::limits()
    };
    let s = Server::start_limited(1, AuthMode::None, limits).await;
    // The case: 100000 particles, 8 replicas (memory first refused: 12.2 GiB).
    let big = json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 1.0}, "theta_deg": [0, 90], "strain": 1.0},
        "dem": {"n": 100000, "replicas": 8}});
    let r = s
        .http
        .post(s.url("/api/v1/jobs"))
        .json(&big)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 422);
    let p: Value = r.json().await.unwrap();
    // 100000 × 8 × (1 + 2 × 1) = 2.4e6 particle·strain, above 1e6.
    let m = p["errors"][0]["message"].as_str().unwrap();
    assert_eq!(p["errors"][0]["field"], "dem");
    assert!(m.contains("2.400e6 particle·strain"), "{m}");
    assert!(m.contains("1.000e6"), "{m}");
    // Within the work limit but not the memory one: 30000 × 8 × 16 KiB = 3.66 GiB.
    let wide = json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 0.01}, "theta_deg": [0], "strain": 0.01},
        "dem": {"n": 30000, "replicas": 8}});
    let r = s
        .http
        .post(s.url("/api/v1/jobs"))
        .json(&wide)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 422);
    let p: Value = r.json().await.unwrap();
    let m = p["errors"][0]["message"].as_str().unwrap();
    assert!(m.contains("3.66 GiB"), "{m}");
    // Nothing was stored; a small one is accepted.
    let list: Value = s.get("/api/v1/jobs").await.json().await.unwrap();
    assert!(list["jobs"].as_array().unwrap().is_empty());
    s.submit(&json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 0.02}, "theta_deg": [0], "strain": 0.01},
        "dem": {"n": 60, "seed": 5}}))
        .await;
    s.stop().await;
}

#[tokio::test]
async fn a_labs_points_quota_refuses_a_job_with_507_naming_it() {
    let limits = shearlab::api::Limits {
        lab_max_points: 100,
        ..Server::limits()
    };
    let (s, store) = token_server(limits, &["alpha", "beta"]).await;
    let a = root_token(&store, "alpha", Scope::Write, TokenLimits::default()).await;
    let b = root_token(&store, "beta", Scope::Write, TokenLimits::default()).await;
    // 2 angles × (0⁺ + 29) = 60 points: fits; a second such job would make 120 > 100.
    let (st, job) = call(
        &s,
        reqwest::Method::POST,
        "/api/v1/jobs?dedup=false",
        &a,
        Some(&common::sweep(2, 29)),
    )
    .await;
    assert_eq!(st, 201, "{job}");
    let id = job["id"].as_str().unwrap();
    for _ in 0..200 {
        let (_, j) = call(
            &s,
            reqwest::Method::GET,
            &format!("/api/v1/jobs/{id}"),
            &a,
            None,
        )
        .await;
        if j["status"] == "succeeded" {
            assert_eq!(j["points"], 60);
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let (st, p) = call(
        &s,
        reqwest::Method::POST,
        "/api/v1/jobs?dedup=false",
        &a,
        Some(&common::sweep(2, 29)),
    )
    .await;
    assert_eq!(st, 507, "{p}");
    assert_eq!(p["errors"][0]["field"], "max_points");
    assert!(
        p["detail"].as_str().unwrap().contains("holds 60 points"),
        "{p}"
    );
    // The other lab has its own quota; a lab setting overrides the server's default.
    let (st, _) = call(
        &s,
        reqwest::Method::POST,
        "/api/v1/jobs?dedup=false",
        &b,
        Some(&common::sweep(2, 29)),
    )
    .await;
    assert_eq!(st, 201);
    store
        .set_lab_quota(
            "alpha",
            shearlab::store::LabQuota {
                max_points: Some(1000),
                max_upload_bytes: None,
            },
        )
        .await
        .unwrap();
    let (st, _) = call(
        &s,
        reqwest::Method::POST,
        "/api/v1/jobs?dedup=false",
        &a,
        Some(&common::sweep(2, 29)),
    )
    .await;
    assert_eq!(st, 201);
    s.stop().await;
}

/// A model whose cost is its adaptive preshear: `preshear` strain at tolerance 1e-12
/// (about `preshear` × 8e-6 s of estimate, issue 32 §5's slow GW job).
fn slow_model(preshear: f64, label: &str) -> Value {
    json!({"kind": "gw", "phi": 0.5, "tolerance": 1e-12, "label": label,
        "gw": {"method": "adaptive"},
        "protocol": {"preshear": {"strain": preshear}, "theta_deg": [90], "strain": 1.0},
        "output": {"points": 10}})
}

/// The job `id` once its status is none of `waiting` (polled every 25 ms, at most 60 s).
async fn until_not(s: &Server, token: &str, id: &str, waiting: &[&str]) -> Value {
    for _ in 0..2400 {
        let (_, j) = call(
            s,
            reqwest::Method::GET,
            &format!("/api/v1/jobs/{id}"),
            token,
            None,
        )
        .await;
        if !waiting.iter().any(|w| j["status"] == *w) {
            return j;
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    panic!("job {id} stayed {waiting:?}");
}

#[tokio::test]
async fn the_queue_takes_labs_in_turn_and_a_labs_cheapest_job_first_whatever_the_kind() {
    // Issue 32 §5: alpha's slow models queued before beta's simulation made beta wait for
    // all of them, as models went first whatever their cost and every model was "cheap".
    let s = Server::start_with(1, AuthMode::Token).await;
    let store = Store::open(&s.db()).await.unwrap();
    store.create_lab("alpha").await.unwrap();
    store.create_lab("beta").await.unwrap();
    let a = root_token(&store, "alpha", Scope::Write, TokenLimits::default()).await;
    let b = root_token(&store, "beta", Scope::Write, TokenLimits::default()).await;
    let submit = |token: String, spec: Value| {
        let s = &s;
        async move {
            let (st, job) = call(
                s,
                reqwest::Method::POST,
                "/api/v1/jobs?dedup=false",
                &token,
                Some(&spec),
            )
            .await;
            assert_eq!(st, 201, "{job}");
            job
        }
    };
    // Alpha: a slow model (it starts at once), a slower one, then a less slow one.
    let a1 = submit(a.clone(), slow_model(4e5, "a1")).await;
    until_not(&s, &a, a1["id"].as_str().unwrap(), &["queued"]).await;
    let a2 = submit(a.clone(), slow_model(8e5, "a2")).await;
    let a3 = submit(a.clone(), slow_model(4e5, "a3")).await;
    // Beta: a simulation of a few seconds.
    let b1 = submit(
        b.clone(),
        json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 6.0}, "theta_deg": [0, 90], "strain": 2.0},
        "dem": {"n": 60, "seed": 5}}),
    )
    .await;
    // Every one is estimated past the fast lane: the one general worker takes them in turn.
    for j in [&a1, &a2, &a3, &b1] {
        let wall = j["estimate"]["expected"]["wall_s"].as_f64().unwrap();
        assert!(wall > 2.0, "{j}");
        assert_eq!(j["priority"], 1, "{j}");
    }
    let id = |j: &Value| j["id"].as_str().unwrap().to_string();
    let (a1, a2, a3, b1) = (id(&a1), id(&a2), id(&a3), id(&b1));
    // Beta's job is claimed next after alpha's first: no other alpha job starts before it.
    let beta = until_not(&s, &b, &b1, &["queued"]).await;
    let beta_started = beta["started_at"].as_i64().unwrap();
    let started = |j: &Value| j["started_at"].as_i64();
    for (k, other) in [(2, &a2), (3, &a3)] {
        let (_, j) = call(
            &s,
            reqwest::Method::GET,
            &format!("/api/v1/jobs/{other}"),
            &a,
            None,
        )
        .await;
        assert!(
            started(&j).is_none_or(|t| t > beta_started),
            "alpha's job {k} started before beta's: {j} / {beta}"
        );
    }
    let first = until_not(&s, &a, &a1, &["queued", "running"]).await;
    assert_eq!(first["status"], "succeeded", "{first}");
    assert!(started(&first).unwrap() <= beta_started);
    // Then alpha's cheaper queued job before its dearer one, though submitted after it.
    let third = until_not(&s, &a, &a3, &["queued"]).await;
    let (_, second) = call(
        &s,
        reqwest::Method::GET,
        &format!("/api/v1/jobs/{a2}"),
        &a,
        None,
    )
    .await;
    assert!(
        started(&second).is_none_or(|t| t > started(&third).unwrap()),
        "alpha's dearer job went first: {second} / {third}"
    );
    for (token, job) in [(&a, &a2), (&a, &a3), (&b, &b1)] {
        call(
            &s,
            reqwest::Method::POST,
            &format!("/api/v1/jobs/{job}/cancel"),
            token,
            None,
        )
        .await;
    }
    s.stop().await;
}

#[tokio::test]
async fn metrics_and_cursors_tell_nothing_of_other_labs() {
    let s = Server::start_with(1, AuthMode::Token).await;
    let store = Store::open(&s.db()).await.unwrap();
    store.create_lab("alpha").await.unwrap();
    store.create_lab("beta").await.unwrap();
    let a = root_token(&store, "alpha", Scope::Admin, TokenLimits::default()).await;
    let b = root_token(&store, "beta", Scope::Admin, TokenLimits::default()).await;
    // Beta is busy: 7 submissions and 20 reads; alpha makes 3 jobs.
    for _ in 0..7 {
        call(
            &s,
            reqwest::Method::POST,
            "/api/v1/jobs?dedup=false",
            &b,
            Some(&common::sweep(1, 2)),
        )
        .await;
    }
    for _ in 0..20 {
        call(&s, reqwest::Method::GET, "/api/v1/whoami", &b, None).await;
    }
    let mut mine = Vec::new();
    for _ in 0..3 {
        let (_, j) = call(
            &s,
            reqwest::Method::POST,
            "/api/v1/jobs?dedup=false",
            &a,
            Some(&common::sweep(1, 2)),
        )
        .await;
        mine.push(j["id"].as_str().unwrap().to_string());
    }
    let m = s
        .http
        .get(s.url("/metrics"))
        .bearer_auth(&a)
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        m.contains("shearlab_http_request_duration_seconds_count{method=\"POST\",route=\"/api/v1/jobs\",status=\"201\"} 3"),
        "{m}"
    );
    assert!(!m.contains("/api/v1/whoami"), "{m}");
    // Pages of one job: the cursor is the last job's id, not a number counting every lab's.
    let (_, page) = call(&s, reqwest::Method::GET, "/api/v1/jobs?limit=1", &a, None).await;
    let cursor = page["next_cursor"].as_str().unwrap().to_string();
    assert_eq!(cursor, mine[2]);
    let (_, page2) = call(
        &s,
        reqwest::Method::GET,
        &format!("/api/v1/jobs?limit=1&cursor={cursor}"),
        &a,
        None,
    )
    .await;
    assert_eq!(page2["jobs"][0]["id"], mine[1].as_str());
    // Another lab's id (or anything else) is not a cursor here.
    let (_, theirs) = call(&s, reqwest::Method::GET, "/api/v1/jobs?limit=1", &b, None).await;
    let their_cursor = theirs["next_cursor"].as_str().unwrap();
    for bad in [their_cursor, "12", "x"] {
        let (st, p) = call(
            &s,
            reqwest::Method::GET,
            &format!("/api/v1/jobs?cursor={bad}"),
            &a,
            None,
        )
        .await;
        assert_eq!(st, 400, "{p}");
        assert_eq!(p["errors"][0]["field"], "cursor");
    }
    s.stop().await;
}

// ---- Issue 32: connections, one server per file, streams and tokens ----

/// The real binary serving `db` in token mode under `ulimit` settings given to `sh`
/// (e.g. `-n 300`), with extra environment: the child and its base URL.
fn serve_under_ulimit(db: &str, ulimit: &str, env: &[(&str, &str)]) -> common::ServeProcess {
    use std::io::BufRead;
    let script = format!(
        "ulimit {ulimit} && exec \"$0\" serve --addr 127.0.0.1:0 --db \"$1\" --workers 1 --auth token"
    );
    let mut child = std::process::Command::new("sh")
        .args(["-c", &script, env!("CARGO_BIN_EXE_shearlab"), db])
        .env("RUST_LOG", "warn")
        .envs(env.iter().copied())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let base = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
        .to_string();
    common::ServeProcess { child, base }
}

/// A TCP connection to `server` from the loopback address `from` (all of 127/8 is loopback
/// on Linux: each address is another peer to the server).
async fn connect_from(from: [u8; 4], server: std::net::SocketAddr) -> tokio::net::TcpStream {
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.bind(std::net::SocketAddr::from((from, 0))).unwrap();
    socket.connect(server).await.unwrap()
}

/// Whether the server closes `stream` within `within` (end of file or a reset).
async fn closed_within(stream: &mut tokio::net::TcpStream, within: Duration) -> bool {
    use tokio::io::AsyncReadExt;
    let mut buf = [0u8; 4096];
    tokio::time::timeout(within, async {
        loop {
            match stream.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(_) => {}
            }
        }
    })
    .await
    .is_ok()
}

/// The soft and hard limits on open files of a process (Linux's /proc).
fn open_file_limits(pid: u32) -> (u64, u64) {
    let limits = std::fs::read_to_string(format!("/proc/{pid}/limits")).unwrap();
    let line = limits
        .lines()
        .find(|l| l.starts_with("Max open files"))
        .unwrap();
    let f: Vec<&str> = line.split_whitespace().collect();
    (f[3].parse().unwrap(), f[4].parse().unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_and_slowloris_connections_beyond_the_bound_leave_healthz_and_requests_served() {
    use tokio::io::AsyncWriteExt;
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/lab.db", dir.path().display());
    let token = {
        let store = Store::open(&db).await.unwrap();
        store.create_lab("alpha").await.unwrap();
        let t = root_token(&store, "alpha", Scope::Read, TokenLimits::default()).await;
        store.pool().close().await;
        t
    };
    // 300 files (soft 200 raised by the server to the hard 300): the server keeps 128 for
    // the store and takes at most 172 connections; 5 peers × 64 idle connections is more
    // than every descriptor it has.
    let mut server = serve_under_ulimit(
        &db,
        "-S -n 200 && ulimit -H -n 300",
        &[("SHEARLAB_HEADER_TIMEOUT_SECS", "2")],
    );
    assert_eq!(open_file_limits(server.child.id()), (300, 300), "raised");
    let addr: std::net::SocketAddr = server
        .base
        .strip_prefix("http://")
        .unwrap()
        .parse()
        .unwrap();

    // One peer: 64 connections, and the 65th is told why and closed.
    let mut idle = Vec::new();
    for _ in 0..64 {
        idle.push(connect_from([127, 0, 0, 1], addr).await);
    }
    let mut extra = connect_from([127, 0, 0, 1], addr).await;
    let mut said = Vec::new();
    tokio::time::timeout(Duration::from_secs(3), async {
        use tokio::io::AsyncReadExt;
        extra.read_to_end(&mut said).await
    })
    .await
    .expect("the refused connection is closed")
    .ok();
    let said = String::from_utf8_lossy(&said);
    assert!(said.starts_with("HTTP/1.1 503"), "{said}");
    assert!(said.contains("max-connections-per-peer"), "{said}");

    // Four more peers of idle connections, and slowloris ones trickling a header byte.
    for peer in 2..=5u8 {
        for _ in 0..64 {
            idle.push(connect_from([127, 0, 0, peer], addr).await);
        }
    }
    let mut slow = Vec::new();
    for _ in 0..20 {
        let mut s = connect_from([127, 0, 0, 6], addr).await;
        s.write_all(b"GET /healthz HTTP/1.1\r\nX-A: ")
            .await
            .unwrap();
        slow.push(s);
    }
    let trickle = tokio::spawn(async move {
        let mut slow = slow;
        let mut closed = vec![false; slow.len()];
        let started = tokio::time::Instant::now();
        while started.elapsed() < Duration::from_secs(8) && closed.iter().any(|c| !c) {
            for (s, c) in slow.iter_mut().zip(closed.iter_mut()) {
                if !*c && s.write_all(b"a").await.is_err() {
                    *c = true;
                }
            }
            tokio::time::sleep(Duration::from_millis(300)).await;
        }
        // A closed socket is seen by a write failing (after the reset) or by reading EOF.
        let mut all = true;
        for s in &mut slow {
            all &= closed_within(s, Duration::from_millis(200)).await;
        }
        (all, started.elapsed())
    });

    // While they are all open, another peer is served: the probe and an authenticated request.
    let http = reqwest::Client::builder()
        .local_address(std::net::IpAddr::from([127, 0, 0, 9]))
        .timeout(Duration::from_secs(5))
        .build()
        .unwrap();
    let r = http
        .get(format!("{}/healthz", server.base))
        .send()
        .await
        .expect("/healthz answers");
    assert_eq!(r.status(), 200);
    let r = http
        .get(format!("{}/api/v1/whoami", server.base))
        .bearer_auth(&token)
        .send()
        .await
        .expect("an authenticated request is served");
    assert_eq!(r.status(), 200);
    assert_eq!(r.json::<Value>().await.unwrap()["lab"], "alpha");

    // The idle connections are closed (made room for, or timed out after 2 s), and so are
    // the slow ones although they keep sending.
    for (k, s) in idle.iter_mut().enumerate() {
        assert!(
            closed_within(s, Duration::from_secs(5)).await,
            "idle connection {k} still open"
        );
    }
    let (all, took) = trickle.await.unwrap();
    assert!(all, "a slowloris connection still open after {took:?}");
    assert!(took < Duration::from_secs(6), "{took:?}");
    // And the server still serves.
    let r = http
        .get(format!("{}/healthz", server.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    server.child.kill().unwrap();
    let _ = server.child.wait();
}

#[tokio::test]
async fn a_websocket_whose_peer_does_not_answer_pings_is_dropped_and_one_that_does_stays() {
    let limits = shearlab::api::Limits {
        connections: shearlab::api::listener::ConnectionLimits {
            ws_ping: Duration::from_millis(500),
            ..Default::default()
        },
        ..Server::limits()
    };
    let s = Server::start_limited(1, AuthMode::None, limits).await;
    let job = s.submit(&long_dem()).await;
    let id = job["id"].as_str().unwrap();
    let url = format!("ws://{}/api/v1/jobs/{id}/stream", s.addr);
    let (mut silent, _) = connect_async(url.as_str()).await.unwrap();
    let (mut answering, _) = connect_async(url.as_str()).await.unwrap();
    use futures_util::StreamExt;
    // The answering client reads (tungstenite answers each ping with a pong as it reads).
    let reader = tokio::spawn(async move {
        let started = tokio::time::Instant::now();
        let mut pings = 0;
        while started.elapsed() < Duration::from_secs(3) {
            match tokio::time::timeout(Duration::from_millis(200), answering.next()).await {
                Err(_) => {}
                Ok(Some(Ok(tokio_tungstenite::tungstenite::Message::Ping(_)))) => pings += 1,
                Ok(Some(Ok(_))) => {}
                Ok(other) => panic!("the answering stream ended: {other:?}"),
            }
        }
        (pings, answering)
    });
    // The silent one does not read for two seconds (four intervals): no pong goes back.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let ended = tokio::time::timeout(Duration::from_secs(3), async {
        loop {
            match silent.next().await {
                None | Some(Err(_)) => return,
                Some(Ok(tokio_tungstenite::tungstenite::Message::Close(_))) => return,
                Some(Ok(_)) => {}
            }
        }
    })
    .await;
    assert!(ended.is_ok(), "the silent peer's stream stayed open");
    let (pings, _answering) = reader.await.unwrap();
    assert!(pings >= 3, "{pings} pings in 3 s at one per 0.5 s");
    s.post(&format!("/api/v1/jobs/{id}/cancel")).await;
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_token_revoked_during_a_long_replay_ends_the_stream_within_two_seconds() {
    use futures_util::StreamExt;
    use tokio_tungstenite::tungstenite::Message;
    let (s, store, token) = alpha_server(Scope::Write).await;
    let (status, job) = call(
        &s,
        reqwest::Method::POST,
        "/api/v1/jobs?dedup=false",
        &token,
        Some(&common::sweep(30, 10_000)),
    )
    .await;
    assert_eq!(status, 201, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let total = loop {
        let (_, j) = call(
            &s,
            reqwest::Method::GET,
            &format!("/api/v1/jobs/{id}"),
            &token,
            None,
        )
        .await;
        if j["status"] == "succeeded" {
            break j["points"].as_u64().unwrap();
        }
        assert!(j["status"] == "queued" || j["status"] == "running", "{j}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let mut request = format!("ws://{}/api/v1/jobs/{id}/stream", s.addr)
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("authorization", format!("Bearer {token}").parse().unwrap());
    let (mut ws, _) = connect_async(request).await.unwrap();
    let first = ws.next().await.unwrap().unwrap();
    let mut received = serde_json::from_str::<Value>(first.to_text().unwrap()).unwrap()["points"]
        .as_array()
        .unwrap()
        .len() as u64;
    store.revoke_token(&token[4..20], None).await.unwrap();
    let revoked = tokio::time::Instant::now();
    // A slow reader: the replay would take seconds more.
    let mut end = None;
    while let Some(msg) = ws.next().await {
        let Ok(Message::Text(text)) = msg else { break };
        let v: Value = serde_json::from_str(&text).unwrap();
        match v["type"].as_str().unwrap() {
            "points" => received += v["points"].as_array().unwrap().len() as u64,
            other => {
                end = Some((other.to_string(), v.clone(), revoked.elapsed()));
                break;
            }
        }
        tokio::time::sleep(Duration::from_millis(15)).await;
    }
    let (kind, message, after) = end.expect("the stream ended with a message");
    assert_eq!(kind, "unauthorized", "{message}");
    assert!(
        after < Duration::from_millis(2500),
        "ended {after:?} after the revocation"
    );
    assert!(
        received < total,
        "the whole replay ({received} points) was sent"
    );
    s.stop().await;
}

#[tokio::test]
async fn a_token_made_through_the_api_revokes_only_itself_and_its_descendants() {
    let (s, store, root) = alpha_server(Scope::Admin).await;
    let other_root = root_token(&store, "alpha", Scope::Admin, TokenLimits::default()).await;
    let (child, child_rec) = child_token(&s, &root, "admin").await;
    let (grandchild, grand) = child_token(&s, &child, "read").await;
    let (_, sibling) = child_token(&s, &root, "admin").await;
    let revoke = |by: &str, id: &str| {
        let (by, id) = (by.to_string(), id.to_string());
        let s = &s;
        async move {
            call(
                s,
                reqwest::Method::DELETE,
                &format!("/api/v1/tokens/{id}"),
                &by,
                None,
            )
            .await
        }
    };
    // Not the operator's roots, not its parent, not a sibling.
    for target in [
        &root[4..20],
        &other_root[4..20],
        sibling["id"].as_str().unwrap(),
    ] {
        let (status, body) = revoke(&child, target).await;
        assert_eq!(status, 403, "{target}: {body}");
        assert!(
            body["detail"].as_str().unwrap().contains("only itself"),
            "{body}"
        );
    }
    for t in [&root, &other_root] {
        assert_eq!(
            call(&s, reqwest::Method::GET, "/api/v1/jobs", t, None)
                .await
                .0,
            200
        );
    }
    // An unknown token is still a 404.
    assert_eq!(revoke(&child, "0123456789abcdef").await.0, 404);
    // Its own descendant, then itself.
    assert_eq!(revoke(&child, grand["id"].as_str().unwrap()).await.0, 200);
    assert_eq!(
        call(&s, reqwest::Method::GET, "/api/v1/jobs", &grandchild, None)
            .await
            .0,
        401
    );
    assert_eq!(
        revoke(&child, child_rec["id"].as_str().unwrap()).await.0,
        200
    );
    // A root made with the admin CLI revokes any token of its lab.
    assert_eq!(
        revoke(&other_root, sibling["id"].as_str().unwrap()).await.0,
        200
    );
    s.stop().await;
}

#[tokio::test]
async fn the_events_stream_refuses_unknown_query_parameters() {
    let s = Server::start(1).await;
    let r = s.get("/api/v1/events?after=3").await;
    assert_eq!(r.status(), 400);
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["errors"][0]["field"], "after", "{p}");
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("no query parameters"),
        "{p}"
    );
    s.stop().await;
}

#[tokio::test]
async fn the_dashboard_forbids_framing_and_inline_scripts() {
    let s = Server::start(1).await;
    for path in ["/", "/index.html"] {
        let r = s.get(path).await;
        assert_eq!(r.status(), 200);
        let csp = r.headers()["content-security-policy"]
            .to_str()
            .unwrap()
            .to_string();
        assert!(csp.contains("frame-ancestors 'none'"), "{csp}");
        let script = csp
            .split(';')
            .map(str::trim)
            .find(|d| d.starts_with("script-src"))
            .unwrap();
        assert_eq!(script, "script-src 'self'", "{csp}");
        assert_eq!(r.headers()["x-frame-options"], "DENY");
        // The page it governs has no inline script for the policy to block.
        let html = r.text().await.unwrap();
        for tag in html.split("<script").skip(1) {
            let open = &tag[..tag.find('>').unwrap()];
            assert!(open.contains("src="), "an inline script: <script{open}>");
        }
        assert!(
            !html.contains(" onclick=") && !html.contains(" onload="),
            "{html}"
        );
    }
    s.stop().await;
}

#[test]
fn a_second_server_through_a_symlink_or_a_hard_link_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/lab.db", dir.path().display());
    let first = common::spawn_serve(&db, 3);
    let pid = first.child.id();
    std::os::unix::fs::symlink(dir.path().join("lab.db"), dir.path().join("sym.db")).unwrap();
    std::fs::hard_link(dir.path().join("lab.db"), dir.path().join("hard.db")).unwrap();
    for name in ["sym.db", "hard.db"] {
        let other = format!("sqlite://{}/{name}", dir.path().display());
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_shearlab"))
            .args([
                "serve",
                "--addr",
                "127.0.0.1:0",
                "--db",
                &other,
                "--workers",
                "1",
            ])
            .env("RUST_LOG", "warn")
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{name}: {stderr}");
        assert!(
            !String::from_utf8_lossy(&out.stdout).contains("listening on"),
            "{name}: a second server started"
        );
        assert!(
            stderr.contains("already served by another server"),
            "{stderr}"
        );
        assert!(stderr.contains(&format!("pid {pid}")), "{stderr}");
        assert!(stderr.contains(name), "{stderr}");
    }
    let mut first = first;
    first.child.kill().unwrap();
    let _ = first.child.wait();
}

#[tokio::test]
async fn an_error_quotes_at_most_a_few_hundred_characters_of_a_value() {
    let s = Server::start(1).await;
    let job = s.submit(&experiment(&[90.0])).await;
    let id = job["id"].as_str().unwrap();
    let huge = "y".repeat(2 << 20);
    let form = reqwest::multipart::Form::new()
        .text("theta_deg", "90")
        .text("columns", huge.clone())
        .part(
            "file",
            reqwest::multipart::Part::bytes(b"time,F_parallel,F_perp\n0,1,0\n".to_vec())
                .file_name("f.csv"),
        );
    let r = s
        .http
        .post(s.url(&format!("/api/v1/jobs/{id}/data")))
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    let body = r.bytes().await.unwrap();
    assert!(body.len() < 2000, "{} bytes of error", body.len());
    let p: Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(p["errors"][0]["field"], "columns", "{p}");
    let m = p["errors"][0]["message"].as_str().unwrap();
    assert!(
        m.contains(&format!("({} more characters)", (2 << 20) - 200)),
        "{m}"
    );
    // A number parameter the same way.
    let r = s
        .http
        .post(s.url(&format!(
            "/api/v1/jobs/{id}/data?eta12_ss_pa_s={}",
            "9".repeat(5000) + "x"
        )))
        .header("content-type", "text/csv")
        .body("time,F_parallel,F_perp\n0,1,0\n")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    assert!(r.bytes().await.unwrap().len() < 2000);
    s.stop().await;
}

#[tokio::test]
async fn token_labels_and_file_names_follow_one_rule_for_free_text() {
    let (s, _store, root) = alpha_server(Scope::Admin).await;
    let make = |label: String| {
        let root = root.clone();
        let s = &s;
        async move {
            call(
                s,
                reqwest::Method::POST,
                "/api/v1/tokens",
                &root,
                Some(&json!({"scope": "read", "label": label})),
            )
            .await
        }
    };
    let (status, body) = make("é".repeat(501)).await;
    assert_eq!(status, 400, "{body}");
    assert_eq!(body["errors"][0]["field"], "label", "{body}");
    assert!(
        body["errors"][0]["message"]
            .as_str()
            .unwrap()
            .contains("longer than 500"),
        "{body}"
    );
    for bad in ["two\nlines", "bell\u{7}", "esc\u{1b}[2J"] {
        let (status, body) = make(bad.into()).await;
        assert_eq!(status, 400, "{bad:?}: {body}");
        assert_eq!(body["errors"][0]["field"], "label");
        assert!(
            body["errors"][0]["message"]
                .as_str()
                .unwrap()
                .contains("control character")
        );
    }
    assert_eq!(make("é".repeat(500)).await.0, 201);
    assert_eq!(make("φ = 0.55 · lab B".into()).await.0, 201);
    // A file name with a control character, the same rule and field.
    let (_, job) = call(
        &s,
        reqwest::Method::POST,
        "/api/v1/jobs?dedup=false",
        &root,
        Some(&experiment(&[90.0])),
    )
    .await;
    let id = job["id"].as_str().unwrap();
    let r = s
        .http
        .post(s.url(&format!(
            "/api/v1/jobs/{id}/data?theta_deg=90&file_name=a%0Ab.csv"
        )))
        .bearer_auth(&root)
        .header("content-type", "text/csv")
        .body("time,F_parallel,F_perp\n0,1,0\n")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["errors"][0]["field"], "file_name", "{p}");
    assert!(
        p["errors"][0]["message"]
            .as_str()
            .unwrap()
            .contains("control character"),
        "{p}"
    );
    s.stop().await;
}

#[tokio::test]
async fn a_header_with_too_many_columns_or_a_too_long_name_is_422_naming_the_column() {
    let s = Server::start_limited(
        1,
        AuthMode::None,
        shearlab::api::Limits {
            upload_bytes: 32 << 20,
            ..Server::limits()
        },
    )
    .await;
    let job = s.submit(&experiment(&[90.0])).await;
    let id = job["id"].as_str().unwrap();
    let post = |file: String| {
        let s = &s;
        let url = s.url(&format!(
            "/api/v1/jobs/{id}/data?theta_deg=90&rotation_at_s=0"
        ));
        async move {
            let r = s
                .http
                .post(url)
                .header("content-type", "text/csv")
                .body(file)
                .send()
                .await
                .unwrap();
            (r.status().as_u16(), r.json::<Value>().await.unwrap())
        }
    };
    let rows = |extra: usize| {
        let mut f = String::new();
        for k in 0..20 {
            f.push_str(&format!("{},{},0.1", 100 * k, 2.0 + 0.01 * k as f64));
            for _ in 0..extra {
                f.push_str(",1");
            }
            f.push('\n');
        }
        f
    };
    // A name of 5000 characters in the fourth column.
    let long = "n".repeat(5000);
    let (status, p) = post(format!(
        "time,F_parallel,F_perp,{long}\nms,mN,mN,V\n{}",
        rows(1)
    ))
    .await;
    assert_eq!(status, 422, "{p}");
    let e = &p["errors"][0];
    assert_eq!(e["field"], "column 4", "{p}");
    assert_eq!(e["line"], 1);
    assert_eq!(e["column"], 4);
    assert!(e["message"].as_str().unwrap().contains("5000 bytes"), "{p}");
    // 65 536 columns: one more than a file may have.
    let mut header = String::from("time,F_parallel,F_perp");
    for k in 3..65_536 {
        header.push_str(&format!(",c{k}"));
    }
    let (status, p) = post(format!("{header}\n{}", rows(65_533))).await;
    assert_eq!(status, 422, "{p}");
    assert_eq!(p["errors"][0]["field"], "columns", "{p}");
    assert!(
        p["errors"][0]["message"]
            .as_str()
            .unwrap()
            .contains("65536 columns"),
        "{p}"
    );
    // Nothing was stored.
    let uploads: Value = s
        .get(&format!("/api/v1/jobs/{id}/data"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        uploads["uploads"].as_array().map_or(0, Vec::len),
        0,
        "{uploads}"
    );
    s.stop().await;
}

/// Fill the store at `store` until not one more page fits (blobs of decreasing size into a
/// table of the test's own).
async fn fill_to_the_cap(store: &Store) {
    sqlx::query("CREATE TABLE IF NOT EXISTS ballast (b BLOB)")
        .execute(store.pool())
        .await
        .unwrap();
    for size in [65_536, 8192, 4096, 1024, 256, 64, 16] {
        while sqlx::query("INSERT INTO ballast (b) VALUES (zeroblob(?))")
            .bind(size)
            .execute(store.pool())
            .await
            .is_ok()
        {}
    }
}

#[tokio::test]
async fn a_jobs_end_is_recorded_on_a_full_store_in_the_space_kept_for_it() {
    use shearlab::store::{Failure, FailureReason, JobStatus, NewJob, StoreOptions};
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}/full.db", dir.path().display());
    let store = Store::open_with(
        &url,
        StoreOptions {
            max_pages: Some(300),
            ..StoreOptions::default()
        },
    )
    .await
    .unwrap();
    // What a server does at start: probe a write, and keep the reserve.
    assert!(store.verify_writes().await.is_none());
    let new = || NewJob {
        kind: "gw".into(),
        spec_submitted: "{}".into(),
        spec_canonical: json!({}),
        spec_hash: uuid::Uuid::new_v4().to_string(),
        phi: 0.5,
        label: None,
        tags: vec![],
        priority: 0,
        status: JobStatus::Queued,
        lab: "local".into(),
        estimate: None,
        token: None,
        estimated_points: 0,
        max_points: None,
    };
    let a = store.insert_job(&new(), None).await.unwrap().0.id;
    let b = store.insert_job(&new(), None).await.unwrap().0.id;
    for _ in 0..2 {
        store.claim("w", 60_000, 10).await.unwrap().expect("a job");
    }
    fill_to_the_cap(&store).await;
    // A failure message long enough to need a fresh page.
    let failure = Failure::new(FailureReason::StoreError, "m".repeat(6000));
    let recorded = store
        .finish(&a, "w", JobStatus::Failed, Some(&failure), &[], None)
        .await;
    assert!(matches!(recorded, Ok(true)), "{recorded:?}");
    let job = store.job(&a).await.unwrap();
    assert_eq!(job.status, JobStatus::Failed);
    assert_eq!(job.error.unwrap().message.len(), 6000);
    // Without a reserve the same record finds no room: the reserve is what made it fit.
    sqlx::query("DELETE FROM store_probe WHERE id < 0")
        .execute(store.pool())
        .await
        .unwrap();
    fill_to_the_cap(&store).await;
    let e = store
        .finish(&b, "w", JobStatus::Failed, Some(&failure), &[], None)
        .await
        .unwrap_err();
    assert!(e.is_full(), "{e}");
    assert_eq!(store.job(&b).await.unwrap().status, JobStatus::Running);
    // That job is stuck (its worker retries its end until the store takes it): it is
    // cancelled, and deleted on the full store once its cancel was asked.
    let cancelling = store.request_cancel(&b).await.unwrap();
    assert_eq!(cancelling.status, JobStatus::CancelRequested);
    store.delete_job(&b).await.unwrap();
    assert!(store.job(&b).await.is_err(), "the job is gone");
    // Its worker's next try finds no job to record, and stops trying.
    let again = store
        .finish(&b, "w", JobStatus::Failed, Some(&failure), &[], None)
        .await;
    assert!(matches!(again, Ok(false)), "{again:?}");
}
