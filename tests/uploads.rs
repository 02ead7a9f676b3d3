//! Uploads that cost what they weigh (issue 17, items 2 and 5), through real servers on
//! port 0: a large file's points read back bit for bit and take a small multiple of its
//! size on disk; another lab's submission during a large upload is answered, not failed;
//! a metadata bomb is refused naming the limit; the labs' quotas count queued jobs' points
//! and stored upload bytes.

mod common;

use futures_util::StreamExt;
use serde_json::{Value, json};

use common::Server;
use shearlab::api::auth::AuthMode;
use shearlab::auth::{Scope, TokenLimits};
use shearlab::store::{NewToken, Store};

const ETA0: f64 = 38.4;
const AREA: f64 = 1.2e-3;
const RATE: f64 = 0.4;

fn experiment(thetas: &[f64]) -> Value {
    json!({"kind": "experiment", "phi": 0.45, "label": "uploads",
        "protocol": {"preshear": {"strain": 10.0}, "theta_deg": thetas, "strain": 5.0, "rate": RATE},
        "instrument": {"plate_area_m2": AREA},
        "sample": {"eta0_pa_s": ETA0, "particle_diameter_m": 40e-6, "fluid": "PEG-PPG", "temperature_c": 25.0},
        "operator": "test", "date": "2026-12-16"})
}

/// A CSV of `n` rows after the rotation (time in s, forces in N, written with 6 significant
/// digits as an instrument would), after 100 preshear rows: the text and its cells
/// (t, F_parallel, F_perp) of the rows after the rotation, as `str::parse` reads them.
fn big_csv(n: usize) -> (String, Vec<[f64; 3]>) {
    let mut out = String::from("time,F_parallel,F_perp\ns,N,N\n");
    let f = |eta: f64| eta * ETA0 * AREA * RATE;
    for k in 0..100 {
        let t = -2.0 + 2.0 * k as f64 / 100.0;
        out.push_str(&format!("{t:.6},{:.6e},0\n", f(1.0)));
    }
    let end_s = 5.0 / RATE;
    let mut cells = Vec::with_capacity(n);
    for k in 0..n {
        let t = end_s * k as f64 / n as f64;
        let g = RATE * t;
        // A stress overshoot, a slow return, and a deterministic wiggle for noise.
        let e12 = 1.0 - 0.6 * (-g / 0.3).exp() + 0.01 * ((k * 7919 % 101) as f64 / 101.0);
        let e32 = -0.2 * (1.0 - (-g).exp());
        let line = format!("{t:.6},{:.6e},{:.6e}", f(e12), f(e32));
        let parsed: Vec<f64> = line.split(',').map(|c| c.parse().unwrap()).collect();
        cells.push([parsed[0], parsed[1], parsed[2]]);
        out.push_str(&line);
        out.push('\n');
    }
    (out, cells)
}

async fn root_token(store: &Store, lab: &str) -> String {
    store.create_lab(lab).await.unwrap();
    store
        .create_token(&NewToken {
            lab: lab.into(),
            scope: Scope::Write,
            label: None,
            expires_at: None,
            limits: TokenLimits {
                rate_per_minute: 100_000,
                max_active_jobs: 100_000,
                upload_bytes_per_day: 1 << 40,
            },
        })
        .await
        .unwrap()
        .1
}

async fn submit(s: &Server, token: Option<&str>, spec: &Value) -> (u16, Value) {
    let mut r = s.http.post(s.url("/api/v1/jobs?dedup=false")).json(spec);
    if let Some(t) = token {
        r = r.bearer_auth(t);
    }
    let r = r.send().await.unwrap();
    (r.status().as_u16(), r.json().await.unwrap_or(Value::Null))
}

async fn upload(
    http: &reqwest::Client,
    url: String,
    token: Option<&str>,
    body: Vec<u8>,
) -> (u16, Value) {
    let mut r = http.post(url).header("content-type", "text/csv").body(body);
    if let Some(t) = token {
        r = r.bearer_auth(t);
    }
    let r = r.send().await.unwrap();
    (r.status().as_u16(), r.json().await.unwrap_or(Value::Null))
}

/// Bytes the database uses (pages in use, after folding the write-ahead log in).
async fn db_bytes(store: &Store) -> i64 {
    sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)")
        .execute(store.pool())
        .await
        .unwrap();
    let get = |p: &'static str| async move {
        let row: (i64,) = sqlx::query_as(p).fetch_one(store.pool()).await.unwrap();
        row.0
    };
    (get("PRAGMA page_count").await - get("PRAGMA freelist_count").await)
        * get("PRAGMA page_size").await
}

#[tokio::test]
async fn a_large_uploads_points_read_back_bit_for_bit_and_take_a_small_multiple_of_its_size() {
    let s = Server::start(1).await;
    let store = Store::open(&s.db()).await.unwrap();
    let (st, job) = submit(&s, None, &experiment(&[0.0])).await;
    assert_eq!(st, 201, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let n = 200_000;
    let (text, cells) = big_csv(n);
    let before = db_bytes(&store).await;
    let (st, up) = upload(
        &s.http,
        s.url(&format!("/api/v1/jobs/{id}/data")),
        None,
        text.clone().into_bytes(),
    )
    .await;
    assert_eq!(st, 201, "{up}");
    let after = db_bytes(&store).await;
    // The file is stored as sent (1×); its points with their raw channels take what their
    // f64 values take. The row layout took ≈ 21× the CSV.
    let ratio = (after - before) as f64 / text.len() as f64;
    assert!(
        ratio < 3.0,
        "{} bytes of CSV took {} bytes in the database ({ratio:.2}×)",
        text.len(),
        after - before
    );
    assert_eq!(up["job"]["points"], n as i64);
    // Every point and raw channel as the file has it: the cells as parsed, bit for bit,
    // the derived values by the provenance's formulas.
    let uid = up["upload"]["id"].as_str().unwrap();
    let series: Value = s
        .get(&format!("/api/v1/jobs/{id}/data/{uid}/series?format=json"))
        .await
        .json()
        .await
        .unwrap();
    let names: Vec<&str> = series["columns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    let col = |name: &str| names.iter().position(|c| *c == name).unwrap();
    let (line, strain, eta12, eta32) = (col("line"), col("strain"), col("eta12"), col("eta32"));
    let (rt, rf12, rf32) = (col("raw:time"), col("raw:F_parallel"), col("raw:F_perp"));
    let rows = series["rows"].as_array().unwrap();
    assert_eq!(rows.len(), n);
    let to_pa_s = 1.0 / (AREA * RATE);
    for (k, (row, c)) in rows.iter().zip(&cells).enumerate() {
        let v = |i: usize| row[i].as_f64().unwrap();
        // Header, units row, 100 preshear rows, then the rows after the rotation.
        assert_eq!(v(line) as usize, 2 + 100 + k + 1, "row {k}");
        for (i, want) in [(rt, c[0]), (rf12, c[1]), (rf32, c[2])] {
            assert_eq!(
                v(i).to_bits(),
                want.to_bits(),
                "row {k}, column {}",
                names[i]
            );
        }
        assert_eq!(
            v(strain).to_bits(),
            (RATE * c[0]).to_bits(),
            "strain, row {k}"
        );
        assert_eq!(
            v(eta12).to_bits(),
            (c[1] * to_pa_s / ETA0).to_bits(),
            "eta12, row {k}"
        );
        assert_eq!(
            v(eta32).to_bits(),
            (c[2] * to_pa_s / ETA0).to_bits(),
            "eta32, row {k}"
        );
    }
    // The job's own series (the other reader of the points) says the same.
    let csv = s.series_csv(&id).await;
    let body: Vec<&str> = csv.lines().filter(|l| !l.starts_with('#')).collect();
    let header: Vec<&str> = body[0].split(',').collect();
    let si = header.iter().position(|h| *h == "strain").unwrap();
    let ei = header.iter().position(|h| *h == "eta12").unwrap();
    let data: Vec<&str> = body
        .iter()
        .skip(1)
        .filter(|l| {
            l.split(',')
                .next()
                .is_some_and(|c| c.parse::<f64>().is_ok())
        })
        .copied()
        .collect();
    assert_eq!(data.len(), n);
    for (k, (l, c)) in data.iter().zip(&cells).enumerate().step_by(997) {
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(
            f[si].parse::<f64>().unwrap().to_bits(),
            (RATE * c[0]).to_bits()
        );
        assert_eq!(
            f[ei].parse::<f64>().unwrap().to_bits(),
            (c[1] * to_pa_s / ETA0).to_bits(),
            "row {k}"
        );
    }
    s.stop().await;
}

#[tokio::test]
async fn another_labs_submission_during_a_large_upload_is_answered_not_failed() {
    let s = Server::start_with(1, AuthMode::Token).await;
    let store = Store::open(&s.db()).await.unwrap();
    let alpha = root_token(&store, "alpha").await;
    let beta = root_token(&store, "beta").await;
    let (st, job) = submit(&s, Some(&alpha), &experiment(&[0.0])).await;
    assert_eq!(st, 201, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let (text, _) = big_csv(700_000);
    let (http, url, token) = (
        s.http.clone(),
        s.url(&format!("/api/v1/jobs/{id}/data")),
        alpha.clone(),
    );
    let big =
        tokio::spawn(async move { upload(&http, url, Some(&token), text.into_bytes()).await });
    // Submit while the upload is in flight; every answer is a 201.
    let mut during = 0;
    while !big.is_finished() {
        let (st, body) = submit(&s, Some(&beta), &common::sweep(1, 9)).await;
        assert_eq!(st, 201, "a submission during the upload: {body}");
        during += 1;
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    let (st, up) = big.await.unwrap();
    assert_eq!(st, 201, "{up}");
    assert!(during > 0, "no submission overlapped the upload");
    s.stop().await;
}

#[tokio::test]
async fn a_metadata_bomb_is_refused_naming_the_limit_and_the_line() {
    let s = Server::start(1).await;
    let (_, job) = submit(&s, None, &experiment(&[0.0])).await;
    let id = job["id"].as_str().unwrap().to_string();
    let limit = shearlab::experiment::table::MAX_META_LINES;
    let mut text = String::new();
    for k in 0..limit + 5 {
        text.push_str(&format!("note {k}\tsomething the instrument said\n"));
    }
    text.push_str("time,F_parallel,F_perp\ns,N,N\n0,1,0\n1,1,0\n2,1,0\n3,1,0\n");
    let (st, p) = upload(
        &s.http,
        s.url(&format!("/api/v1/jobs/{id}/data?eta12_ss_pa_s=10")),
        None,
        text.into_bytes(),
    )
    .await;
    assert_eq!(st, 413, "{p}");
    let detail = p["detail"].as_str().unwrap();
    assert!(detail.contains(&format!("{limit} lines")), "{p}");
    assert_eq!(p["errors"][0]["field"], "metadata", "{p}");
    assert_eq!(p["errors"][0]["line"], limit + 1, "{p}");
    // Nothing stored; the job still takes a good file.
    let (st, _) = upload(
        &s.http,
        s.url(&format!("/api/v1/jobs/{id}/data?eta12_ss_pa_s=10")),
        None,
        b"note\tok\ntime,F_parallel,F_perp\ns,N,N\n0,1,0\n1,1,0\n2,1,0\n3,1,0\n".to_vec(),
    )
    .await;
    assert_eq!(st, 201);
    s.stop().await;
}

#[tokio::test]
async fn queued_jobs_points_count_against_the_labs_quota() {
    // No general worker: simulations wait in the queue (or run in the fast lane, slowly);
    // either way what they will store counts before they store it.
    let s = Server::start_limited(0, AuthMode::Token, Server::limits()).await;
    let store = Store::open(&s.db()).await.unwrap();
    let a = root_token(&store, "alpha").await;
    let b = root_token(&store, "beta").await;
    let dem = json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 0.02}, "theta_deg": [0, 90], "strain": 50.0},
        "dem": {"n": 60, "seed": 5}});
    let quota = |max_points: i64| shearlab::store::LabQuota {
        max_points: Some(max_points),
        max_upload_bytes: None,
    };
    let (st, first) = submit(&s, Some(&a), &dem).await;
    assert_eq!(st, 201, "{first}");
    let id = first["id"].as_str().unwrap().to_string();
    // The estimate of the job, from a refusal: the queued job holds it already.
    store.set_lab_quota("alpha", quota(1)).await.unwrap();
    let (st, p) = submit(&s, Some(&a), &dem).await;
    assert_eq!(st, 507, "{p}");
    assert_eq!(p["type"], "/problems/storage-quota");
    assert_eq!(p["quota"]["quota"], "max_points");
    let estimate = p["quota"]["asked"].as_i64().unwrap();
    assert!(estimate > 0, "{p}");
    // Stored so far plus the rest of the estimate: the estimate, whatever it stored yet.
    assert_eq!(
        p["quota"]["used"], estimate,
        "the queued job's estimate counts: {p}"
    );
    assert_eq!(p["quota"]["limit"], 1);
    let job = |id: String| {
        let (s, a) = (&s, &a);
        async move {
            s.http
                .get(s.url(&format!("/api/v1/jobs/{id}")))
                .bearer_auth(a)
                .send()
                .await
                .unwrap()
                .json::<Value>()
                .await
                .unwrap()
        }
    };
    let j = job(id.clone()).await;
    assert!(j["status"] == "queued" || j["status"] == "running", "{j}");
    assert!(j["points"].as_i64().unwrap() < estimate, "{j}");
    // Room for one more such job but not two: the second queued job is the one refused.
    store
        .set_lab_quota("alpha", quota(3 * estimate - 1))
        .await
        .unwrap();
    let (st, p) = submit(&s, Some(&a), &dem).await;
    assert_eq!(st, 201, "{p}");
    let (st, p) = submit(&s, Some(&a), &dem).await;
    assert_eq!(st, 507, "{p}");
    assert_eq!(p["quota"]["used"], 2 * estimate, "{p}");
    // Another lab is not charged for alpha's queue.
    let (st, _) = submit(&s, Some(&b), &dem).await;
    assert_eq!(st, 201);
    // Cancelling a queued job frees its share.
    let r = s
        .http
        .post(s.url(&format!("/api/v1/jobs/{id}/cancel")))
        .bearer_auth(&a)
        .send()
        .await
        .unwrap();
    assert!(r.status().is_success(), "{}", r.status());
    for _ in 0..600 {
        if job(id.clone()).await["status"] == "cancelled" {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    assert_eq!(job(id.clone()).await["status"], "cancelled");
    let (st, p) = submit(&s, Some(&a), &dem).await;
    assert_eq!(st, 201, "{p}");
    s.stop().await;
}

#[tokio::test]
async fn a_labs_upload_bytes_quota_refuses_a_file_with_507_saying_used_asked_and_limit() {
    let file = b"time,F_parallel,F_perp\ns,N,N\n0,1,0\n1,1,0\n2,1,0\n3,1,0\n".to_vec();
    let size = file.len() as i64;
    let limits = shearlab::api::Limits {
        lab_max_upload_bytes: size * 3 / 2,
        ..Server::limits()
    };
    let s = Server::start_limited(1, AuthMode::Token, limits).await;
    let store = Store::open(&s.db()).await.unwrap();
    let a = root_token(&store, "alpha").await;
    let b = root_token(&store, "beta").await;
    let (_, job) = submit(&s, Some(&a), &experiment(&[0.0, 90.0])).await;
    let id = job["id"].as_str().unwrap().to_string();
    let url = |theta: u32| {
        s.url(&format!(
            "/api/v1/jobs/{id}/data?theta_deg={theta}&eta12_ss_pa_s=10"
        ))
    };
    let (st, p) = upload(&s.http, url(0), Some(&a), file.clone()).await;
    assert_eq!(st, 201, "{p}");
    let (st, p) = upload(&s.http, url(90), Some(&a), file.clone()).await;
    assert_eq!(st, 507, "{p}");
    assert_eq!(p["quota"]["quota"], "max_upload_bytes", "{p}");
    assert_eq!(p["quota"]["used"], size, "{p}");
    assert_eq!(p["quota"]["asked"], size, "{p}");
    assert_eq!(p["quota"]["limit"], size * 3 / 2, "{p}");
    assert!(p["detail"].as_str().unwrap().contains("max_upload_bytes"));
    // Nothing of the refused file was stored.
    let j: Value = s
        .http
        .get(s.url(&format!("/api/v1/jobs/{id}")))
        .bearer_auth(&a)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(j["points"], 4);
    // Another lab's quota is its own; a lab setting overrides the server's default.
    let (_, other) = submit(&s, Some(&b), &experiment(&[0.0])).await;
    let oid = other["id"].as_str().unwrap();
    let (st, _) = upload(
        &s.http,
        s.url(&format!("/api/v1/jobs/{oid}/data?eta12_ss_pa_s=10")),
        Some(&b),
        file.clone(),
    )
    .await;
    assert_eq!(st, 201);
    store
        .set_lab_quota(
            "alpha",
            shearlab::store::LabQuota {
                max_points: None,
                max_upload_bytes: Some(size * 10),
            },
        )
        .await
        .unwrap();
    let (st, p) = upload(&s.http, url(90), Some(&a), file).await;
    assert_eq!(st, 201, "{p}");
    s.stop().await;
}

/// A CSV as short as an instrument writes it (time in ms, forces in mN with 4 digits; about
/// 18 bytes a row): 100 preshear rows, then `n` rows after the rotation over the protocol's
/// 5 strain units.
fn compact_csv(n: usize) -> Vec<u8> {
    let f = |eta: f64| eta * ETA0 * AREA * RATE * 1e3;
    let mut out = String::from("time,F_parallel,F_perp\nms,mN,mN\n");
    for k in 0..100 {
        out.push_str(&format!("{},{:.4},0\n", -2000 + 20 * k, f(1.0)));
    }
    let end_ms = 5.0 / RATE * 1e3;
    for k in 0..n {
        let t = end_ms * k as f64 / n as f64;
        let e12 =
            1.0 - 0.6 * (-RATE * t / 1e3 / 0.3).exp() + 0.01 * ((k * 7919 % 101) as f64 / 101.0);
        out.push_str(&format!("{t:.3},{:.4},0\n", f(e12)));
    }
    out.into_bytes()
}

/// The peak resident memory (VmHWM) of a process, bytes.
fn vm_hwm(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = status.lines().find(|l| l.starts_with("VmHWM:")).unwrap();
    let kb: u64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
    kb * 1024
}

#[tokio::test]
async fn a_large_uploads_server_memory_grows_by_a_small_multiple_of_the_file_not_of_its_rows() {
    // The real binary, so that its peak memory is the server's alone.
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/shearlab.db", dir.path().display());
    let mut server = common::spawn_serve(&db, 15);
    let http = reqwest::Client::new();
    let pid = server.child.id();
    // A small file first: the server's own working set (runtime, pool, caches) is then there.
    let small = compact_csv(100_000);
    let id = common::submit_to(&http, &server.base, &experiment(&[0.0])).await;
    let url = |id: &str| format!("{}/api/v1/jobs/{id}/data", server.base);
    let (st, up) = upload(&http, url(&id), None, small.clone()).await;
    assert_eq!(st, 201, "{up}");
    let after_small = vm_hwm(pid);
    // A file 16 times larger (1.6e6 rows, ≈ 30.5 MB: within the 32 MiB limit).
    let large = compact_csv(1_600_000);
    assert!(large.len() > 15 * small.len() && large.len() < 32 << 20);
    let id = common::submit_to(&http, &server.base, &experiment(&[0.0])).await;
    let (st, up) = upload(&http, url(&id), None, large.clone()).await;
    assert_eq!(st, 201, "{up}");
    assert_eq!(up["job"]["points"], 1_600_000);
    let after_large = vm_hwm(pid);
    let growth = after_large.saturating_sub(after_small);
    // The rows as numbers (8 bytes a value, 36 bytes a row), the raw channels and the
    // points as columns, then the encoded blocks and the file's bytes for the write: about
    // 9 bytes of memory per byte of this file (19 bytes a row) when measured. Reading the
    // whole body, its text and a 176-byte struct per point took 33 per byte (999 MiB for
    // the 30.6 MB of benches/upload_load.py); the bound is 12.
    println!(
        "file {} bytes; VmHWM {} MiB after the small file, {} MiB after the large one: \
         +{:.1} bytes per byte of file",
        large.len(),
        after_small >> 20,
        after_large >> 20,
        growth as f64 / large.len() as f64
    );
    assert!(
        growth < 12 * large.len() as u64,
        "peak memory grew by {growth} bytes for a file of {} bytes",
        large.len()
    );
    server.child.kill().unwrap();
    server.child.wait().unwrap();
}

/// A JSON export form of `n` rows `[t, F_parallel, 0]`, compact: a time in ms that rises
/// for small files, and cycles through one digit (8 bytes a row) for large ones, whose
/// rows are never converted.
fn compact_json(n: usize) -> Vec<u8> {
    let mut out = String::from(
        "{\"columns\": [{\"name\": \"time\", \"unit\": \"ms\"}, {\"name\": \"F_parallel\", \"unit\": \"mN\"}, {\"name\": \"F_perp\", \"unit\": \"mN\"}], \"rows\": [",
    );
    for k in 0..n {
        out.push_str(if k == 0 { "[" } else { ",[" });
        out.push_str(&(if n <= 1000 { k } else { k % 10 }).to_string());
        out.push_str(",2,0]");
    }
    out.push_str("]}");
    out.into_bytes()
}

#[tokio::test]
async fn a_json_upload_past_the_row_limit_is_refused_while_read_without_building_it() {
    // Issue 32 §4: the JSON export form was parsed into a whole document first: a 32 MiB
    // body peaked at 1.6 GB (its preview at 2.1 GB). Read as a stream, the rows past the
    // limit are never built: the real binary's peak memory, in /proc, stays a small
    // multiple of the body.
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/shearlab.db", dir.path().display());
    let mut server = common::spawn_serve(&db, 15);
    let http = reqwest::Client::new();
    let pid = server.child.id();
    let id = common::submit_to(&http, &server.base, &experiment(&[0.0])).await;
    // A small one first, within the limit: the server's own working set is then there.
    let (st, p) = upload(
        &http,
        format!("{}/api/v1/jobs/{id}/data/preview", server.base),
        None,
        compact_json(1000),
    )
    .await;
    assert_eq!(st, 200, "{p}");
    let before = vm_hwm(pid);
    // 3.5e6 rows, ≈ 31 MiB: within the size limit, past the 2e6 rows one.
    let body = compact_json(3_500_000);
    assert!(body.len() < 32 << 20, "{} bytes", body.len());
    // The preview says what it found (200, not accepted); the upload is a 413.
    for (path, status, problem) in [
        ("data/preview", 200, "/problems/0"),
        ("data", 413, "/errors/0"),
    ] {
        let (st, p) = upload(
            &http,
            format!("{}/api/v1/jobs/{id}/{path}", server.base),
            None,
            body.clone(),
        )
        .await;
        assert_eq!(st, status, "{path}: {p}");
        let problem = &p.pointer(problem).unwrap_or(&Value::Null);
        assert_eq!(problem["field"], "rows", "{path}: {p}");
        assert!(
            problem["message"]
                .as_str()
                .unwrap_or_default()
                .contains("more than 2000000 data rows"),
            "{path}: {p}"
        );
        if status == 200 {
            assert_eq!(p["accepted"], false, "{p}");
        }
    }
    let growth = vm_hwm(pid).saturating_sub(before);
    // The body, its text, and the 2e6 rows read as numbers (24 bytes each, plus their
    // lengths): about 5 bytes per byte of body when measured; the whole document was 50.
    println!(
        "JSON body {} bytes: VmHWM +{} MiB ({:.1} bytes per byte)",
        body.len(),
        growth >> 20,
        growth as f64 / body.len() as f64
    );
    assert!(
        growth < 10 * body.len() as u64,
        "peak memory grew by {growth} bytes for a JSON body of {} bytes",
        body.len()
    );
    server.child.kill().unwrap();
    server.child.wait().unwrap();
}

#[tokio::test]
async fn a_body_over_the_limit_is_refused_while_it_streams_and_leaves_nothing() {
    let limits = shearlab::api::Limits {
        upload_bytes: 1 << 20,
        ..Server::limits()
    };
    let s = Server::start_limited(1, AuthMode::None, limits).await;
    let (st, job) = submit(&s, None, &experiment(&[0.0])).await;
    assert_eq!(st, 201, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    // A body that never ends: only a server that refuses at the chunk passing the limit
    // (instead of reading the body first) answers at all.
    let head = compact_csv(10);
    let chunks = futures_util::stream::iter(
        std::iter::once(head).chain(std::iter::repeat_with(|| b"1,2,0\n".repeat(10_000))),
    )
    .map(Ok::<_, std::io::Error>);
    let r = tokio::time::timeout(
        std::time::Duration::from_secs(60),
        s.http
            .post(s.url(&format!("/api/v1/jobs/{id}/data")))
            .header("content-type", "text/csv")
            .body(reqwest::Body::wrap_stream(chunks))
            .send(),
    )
    .await
    .expect("the server answers before the body ends");
    let r = r.unwrap();
    assert_eq!(r.status(), 413);
    let p: Value = r.json().await.unwrap();
    assert!(
        p["detail"]
            .as_str()
            .unwrap_or_default()
            .contains(&(1 << 20).to_string()),
        "the limit is named: {p}"
    );
    // No trace: no points, no upload, still awaiting data.
    let job = s.job(&id).await;
    assert_eq!(
        (job["points"].as_i64(), job["status"].as_str()),
        (Some(0), Some("awaiting_data"))
    );
    let list: Value = s
        .get(&format!("/api/v1/jobs/{id}/data"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(list["uploads"], json!([]));
    // The same by multipart.
    let form = reqwest::multipart::Form::new().part(
        "file",
        reqwest::multipart::Part::stream(vec![b'1'; (1 << 20) + 1]).file_name("big.csv"),
    );
    let r = s
        .http
        .post(s.url(&format!("/api/v1/jobs/{id}/data")))
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 413);
    assert_eq!(s.job(&id).await["points"], 0);
    s.stop().await;
}

#[tokio::test]
async fn export_then_import_keeps_an_uploads_points_bit_for_bit_and_in_blocks() {
    let s = Server::start(1).await;
    let (st, job) = submit(&s, None, &experiment(&[0.0])).await;
    assert_eq!(st, 201, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let n = 10_000;
    let (text, _) = big_csv(n);
    let (st, up) = upload(
        &s.http,
        s.url(&format!("/api/v1/jobs/{id}/data")),
        None,
        text.into_bytes(),
    )
    .await;
    assert_eq!(st, 201, "{up}");
    let tmp = tempfile::tempdir().unwrap();
    let folder = tmp.path().join("export");
    let db2 = format!("sqlite://{}/other.db", tmp.path().display());
    let cli = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_shearlab"))
            .args(args)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let folder_s = folder.to_str().unwrap();
    cli(&[
        "export",
        "--db",
        &s.db(),
        "--lab",
        "local",
        "--to",
        folder_s,
    ]);
    cli(&["import", "--db", &db2, folder_s]);
    let one = Store::open_existing(&s.db()).await.unwrap();
    let two = Store::open_existing(&db2).await.unwrap();
    // The same rows (the points as the row layout would hold them), bit for bit.
    let (x, y) = (
        one.job_rows(&id).await.unwrap(),
        two.job_rows(&id).await.unwrap(),
    );
    assert_eq!(x.points.len(), n);
    let bits = |rows: &shearlab::store::archive::JobRows| -> Vec<Vec<(String, u64)>> {
        rows.points
            .iter()
            .map(|r| {
                r.iter()
                    .filter_map(|(k, v)| match v {
                        shearlab::store::archive::Value::Real(f) => Some((k.clone(), f.to_bits())),
                        _ => None,
                    })
                    .collect()
            })
            .collect()
    };
    assert_eq!(bits(&x), bits(&y));
    assert_eq!(x, y);
    // And in the compact layout: blocks of 4096, no row per point.
    let count = |q: &'static str| {
        let (store, id) = (&two, id.clone());
        async move {
            let r: (i64,) = sqlx::query_as(q)
                .bind(id)
                .fetch_one(store.pool())
                .await
                .unwrap();
            r.0
        }
    };
    assert_eq!(
        count("SELECT COUNT(*) FROM points WHERE job_id = ?").await,
        0
    );
    assert_eq!(
        count("SELECT COUNT(*) FROM point_blocks WHERE job_id = ?").await,
        n.div_ceil(4096) as i64
    );
    assert_eq!(
        count("SELECT COALESCE(SUM(n), 0) FROM point_blocks WHERE job_id = ?").await,
        n as i64
    );
    s.stop().await;
}

/// Rows of the staging tables and of the uploads and blocks, in this order.
async fn staged_and_stored(store: &Store) -> [i64; 4] {
    let mut out = [0; 4];
    for (k, table) in ["upload_staging", "upload_parts", "uploads", "point_blocks"]
        .iter()
        .enumerate()
    {
        let row: (i64,) =
            sqlx::query_as(sqlx::AssertSqlSafe(format!("SELECT COUNT(*) FROM {table}")))
                .fetch_one(store.pool())
                .await
                .unwrap();
        out[k] = row.0;
    }
    out
}

#[tokio::test]
async fn a_server_killed_while_an_upload_is_staged_shows_nothing_of_it_after_restart_and_a_retry_succeeds()
 {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/shearlab.db", dir.path().display());
    let mut server = common::spawn_serve(&db, 15);
    let http = reqwest::Client::new();
    let id = common::submit_to(&http, &server.base, &experiment(&[0.0])).await;
    // 30 MB: its bytes and blocks take several staged transactions.
    let file = compact_csv(1_600_000);
    let url = format!("{}/api/v1/jobs/{id}/data", server.base);
    let sending = tokio::spawn({
        let (http, url, file) = (http.clone(), url.clone(), file.clone());
        async move {
            let r = http
                .post(url)
                .header("content-type", "text/csv")
                .body(file)
                .send()
                .await;
            r.map(|r| r.status().as_u16())
        }
    });
    // Kill the server (SIGKILL) once the upload is reserved and part of it written.
    let store = Store::open_existing(&db).await.unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    let seen = loop {
        let [staging, parts, uploads, _] = staged_and_stored(&store).await;
        assert_eq!(
            uploads, 0,
            "the upload finished before the kill: premise failed"
        );
        if staging == 1 && parts > 0 {
            break parts;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the upload never staged"
        );
        tokio::time::sleep(std::time::Duration::from_millis(2)).await;
    };
    server.child.kill().unwrap();
    server.child.wait().unwrap();
    let answered = sending.await.unwrap();
    assert!(
        !matches!(answered, Ok(201)),
        "the upload was answered 201 although killed"
    );
    // Half written, invisible: the reservation and some parts are on disk.
    let [staging, parts, uploads, _] = staged_and_stored(&store).await;
    assert_eq!((staging, uploads), (1, 0));
    assert!(parts >= seen);
    // The restart removes it all; the job has no upload and no point.
    let mut server = common::spawn_serve(&db, 15);
    assert_eq!(staged_and_stored(&store).await, [0, 0, 0, 0]);
    let list: Value = http
        .get(format!("{}/api/v1/jobs/{id}/data", server.base))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list["uploads"], json!([]), "{list}");
    let job: Value = http
        .get(format!("{}/api/v1/jobs/{id}", server.base))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(
        (job["status"].as_str(), job["points"].as_i64()),
        (Some("awaiting_data"), Some(0))
    );
    // The same file again: stored whole, and its bytes read back as sent.
    let url = format!("{}/api/v1/jobs/{id}/data", server.base);
    let (st, up) = upload(&http, url, None, file.clone()).await;
    assert_eq!(st, 201, "{up}");
    assert_eq!(up["job"]["points"], 1_600_000);
    let uid = up["upload"]["id"].as_str().unwrap();
    let back = http
        .get(format!("{}/api/v1/jobs/{id}/data/{uid}/file", server.base))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    assert!(
        back[..] == file[..],
        "the file read back differs from the one sent"
    );
    let [staging, parts, uploads, blocks] = staged_and_stored(&store).await;
    assert_eq!((staging, uploads), (0, 1));
    assert_eq!(
        parts as usize,
        file.len()
            .div_ceil(shearlab::store::uploads::STAGE_TX_BYTES)
    );
    assert_eq!(
        blocks as usize,
        1_600_000usize.div_ceil(shearlab::store::blocks::BLOCK_POINTS)
    );
    server.child.kill().unwrap();
    server.child.wait().unwrap();
}

#[tokio::test]
async fn an_upload_whose_client_leaves_while_it_is_staged_leaves_no_staged_rows_and_no_upload() {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/shearlab.db", dir.path().display());
    let mut server = common::spawn_serve(&db, 15);
    let http = reqwest::Client::new();
    let r = http
        .post(format!("{}/api/v1/jobs?dedup=false", server.base))
        .json(&experiment(&[0.0]))
        .send()
        .await
        .unwrap();
    let id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let url = format!("{}/api/v1/jobs/{id}/data", server.base);
    let client = http.clone();
    let sending =
        tokio::spawn(async move { upload(&client, url, None, compact_csv(1_600_000)).await });
    let store = Store::open_existing(&db).await.unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    loop {
        let [staging, parts, uploads, _] = staged_and_stored(&store).await;
        assert_eq!(
            uploads, 0,
            "the upload finished before the client left: premise failed"
        );
        if staging == 1 && parts > 0 {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the upload never staged"
        );
        tokio::time::sleep(std::time::Duration::from_millis(2)).await;
    }
    // The client closes the connection half way through the staged writes.
    sending.abort();
    let _ = sending.await;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    loop {
        let now = staged_and_stored(&store).await;
        if now == [0, 0, 0, 0] {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "staged or stored rows remain after the client left: {now:?}"
        );
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    server.child.kill().unwrap();
    server.child.wait().unwrap();
}
