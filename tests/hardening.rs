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
    let s = Server::start_with(1, AuthMode::Token).await;
    let store = Store::open(&s.db()).await.unwrap();
    store.create_lab("alpha").await.unwrap();
    let root = root_token(&store, "alpha", Scope::Admin, TokenLimits::default()).await;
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
    let s = Server::start_limited(1, AuthMode::Token, limits).await;
    let store = Store::open(&s.db()).await.unwrap();
    store.create_lab("alpha").await.unwrap();
    store.create_lab("beta").await.unwrap();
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

#[tokio::test]
async fn requests_with_bad_tokens_are_rate_limited_per_client() {
    let limits = shearlab::api::Limits {
        bad_token_rate_per_minute: 5,
        ..Server::limits()
    };
    let s = Server::start_limited(1, AuthMode::Token, limits).await;
    let store = Store::open(&s.db()).await.unwrap();
    store.create_lab("alpha").await.unwrap();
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
    let s = Server::start_limited(1, AuthMode::Token, limits).await;
    let store = Store::open(&s.db()).await.unwrap();
    store.create_lab("alpha").await.unwrap();
    store.create_lab("beta").await.unwrap();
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

#[tokio::test]
async fn the_queue_takes_labs_in_turn_not_first_come_first_served() {
    let s = Server::start_with(1, AuthMode::Token).await;
    let store = Store::open(&s.db()).await.unwrap();
    store.create_lab("alpha").await.unwrap();
    store.create_lab("beta").await.unwrap();
    let a = root_token(&store, "alpha", Scope::Write, TokenLimits::default()).await;
    let b = root_token(&store, "beta", Scope::Write, TokenLimits::default()).await;
    // One general worker; simulations never take the fast lane. Alpha queues three, then
    // beta one: beta's runs second, not fourth.
    let sim = json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 0.1}, "theta_deg": [0, 90], "strain": 0.05},
        "dem": {"n": 60, "seed": 5}});
    let mut ids = Vec::new();
    for (token, k) in [(&a, 1), (&a, 2), (&a, 3), (&b, 4)] {
        let mut spec = sim.clone();
        spec["dem"]["seed"] = json!(k);
        let (st, job) = call(
            &s,
            reqwest::Method::POST,
            "/api/v1/jobs",
            token,
            Some(&spec),
        )
        .await;
        assert_eq!(st, 201, "{job}");
        ids.push((token.clone(), job["id"].as_str().unwrap().to_string()));
    }
    let mut started = Vec::new();
    for (token, id) in &ids {
        let mut done = None;
        for _ in 0..1200 {
            let (_, j) = call(
                &s,
                reqwest::Method::GET,
                &format!("/api/v1/jobs/{id}"),
                token,
                None,
            )
            .await;
            if j["status"] == "succeeded" {
                done = Some(j);
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let j = done.expect("job finishes");
        started.push(j["started_at"].as_i64().unwrap());
    }
    // Alpha's first had started before beta's arrived; beta's went before alpha's second.
    assert!(started[3] < started[1], "started at {started:?}");
    assert!(started[1] < started[2], "started at {started:?}");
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
