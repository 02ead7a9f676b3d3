//! Live streams through a real server: every point exactly once and in order, across a
//! disconnect and resume, with 20 concurrent clients; status events; crash safety and
//! graceful shutdown of the real binary.

mod common;

use std::time::Duration;

use futures_util::StreamExt;
use serde_json::Value;
use tokio_tungstenite::connect_async;
use tokio_tungstenite::tungstenite::Message;

use common::{Server, cli_csv, spawn_serve, sweep, wait_for};

/// Read a job's stream until its final status; returns the sequence numbers received and
/// the final status. `stop_after` closes the socket after that many points.
async fn read_stream(
    base: &str,
    id: &str,
    after: i64,
    stop_after: Option<usize>,
) -> (Vec<i64>, Option<String>, usize) {
    let url = format!(
        "{}/api/v1/jobs/{id}/stream?after_seq={after}",
        base.replacen("http", "ws", 1)
    );
    let (mut ws, _) = connect_async(url).await.expect("websocket connects");
    let mut seqs = Vec::new();
    let mut lagged = 0;
    while let Some(msg) = ws.next().await {
        let msg = msg.expect("frame");
        let Message::Text(text) = msg else { continue };
        let v: Value = serde_json::from_str(&text).unwrap();
        match v["type"].as_str().unwrap() {
            "points" => {
                for p in v["points"].as_array().unwrap() {
                    seqs.push(p["seq"].as_i64().unwrap());
                }
                if stop_after.is_some_and(|n| seqs.len() >= n) {
                    let _ = ws.close(None).await;
                    return (seqs, None, lagged);
                }
            }
            "lagged" => lagged += 1,
            "status" => {
                return (
                    seqs,
                    Some(v["job"]["status"].as_str().unwrap().to_string()),
                    lagged,
                );
            }
            other => panic!("unknown message type {other}"),
        }
    }
    (seqs, None, lagged)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_point_arrives_once_in_order_for_twenty_clients_and_across_a_resume() {
    let s = Server::start(1).await;
    let total = 60 * 2001;
    let job = s.submit(&sweep(60, 2000)).await;
    let id = job["id"].as_str().unwrap().to_string();
    let mut clients = Vec::new();
    for _ in 0..20 {
        let (base, id) = (s.base.clone(), id.clone());
        clients.push(tokio::spawn(async move {
            read_stream(&base, &id, -1, None).await
        }));
    }
    // One client disconnects midway and resumes from its last sequence number.
    let (first, status, _) = read_stream(&s.base, &id, -1, Some(5000)).await;
    assert!(status.is_none());
    let last = *first.last().unwrap();
    let (rest, status, _) = read_stream(&s.base, &id, last, None).await;
    assert_eq!(status.as_deref(), Some("succeeded"));
    let resumed: Vec<i64> = first.into_iter().chain(rest).collect();
    assert_eq!(
        resumed,
        (0..total).collect::<Vec<i64>>(),
        "resume: no gap, no duplicate"
    );
    for c in clients {
        let (seqs, status, _) = c.await.unwrap();
        assert_eq!(status.as_deref(), Some("succeeded"));
        assert_eq!(seqs.len() as i64, total);
        assert!(
            seqs.iter().enumerate().all(|(k, s)| *s == k as i64),
            "in order, once"
        );
    }
    // A client arriving after the end gets the stored points, then the status.
    let (late, status, _) = read_stream(&s.base, &id, total - 10, None).await;
    assert_eq!(late, ((total - 9)..total).collect::<Vec<i64>>());
    assert_eq!(status.as_deref(), Some("succeeded"));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn status_events_reach_dashboards() {
    let s = Server::start(1).await;
    let response = s.http.get(s.url("/api/v1/events")).send().await.unwrap();
    assert_eq!(response.headers()["content-type"], "text/event-stream");
    let mut body = response.bytes_stream();
    let job = s.submit(&sweep(3, 10)).await;
    let id = job["id"].as_str().unwrap();
    let mut text = String::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    while !text.contains("\"status\":\"succeeded\"") {
        let chunk = tokio::time::timeout_at(deadline, body.next())
            .await
            .expect("events arrive")
            .unwrap()
            .unwrap();
        text.push_str(&String::from_utf8_lossy(&chunk));
    }
    assert!(text.contains("event: job"));
    for status in ["queued", "running", "succeeded"] {
        assert!(
            text.contains(&format!("\"id\":\"{id}\""))
                && text.contains(&format!("\"status\":\"{status}\"")),
            "{status}: {text}"
        );
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn running_jobs_announce_their_progress_on_the_events_stream() {
    let s = Server::start(1).await;
    let response = s.http.get(s.url("/api/v1/events")).send().await.unwrap();
    let mut body = response.bytes_stream();
    // A simulation long enough for several heartbeats (a third of the 3 s test lease each).
    let job = s
        .submit(&serde_json::json!({"kind": "dem", "phi": 0.4,
            "protocol": {"preshear": {"strain": 0.02}, "theta_deg": [0], "strain": 50.0},
            "dem": {"n": 60, "seed": 5}}))
        .await;
    let id = job["id"].as_str().unwrap().to_string();
    let mut text = String::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    let mut progress = Vec::new();
    while progress.len() < 2 {
        let chunk = tokio::time::timeout_at(deadline, body.next())
            .await
            .expect("progress events arrive")
            .unwrap()
            .unwrap();
        text.push_str(&String::from_utf8_lossy(&chunk));
        progress = text
            .lines()
            .filter_map(|l| l.strip_prefix("data: "))
            .filter_map(|d| serde_json::from_str::<Value>(d).ok())
            .filter(|e| e["id"] == id.as_str() && e["status"] == "running")
            .filter_map(|e| e["progress"].as_f64())
            .filter(|p| *p > 0.0)
            .collect();
    }
    // Increasing, below 1, and each the stored progress at most (heartbeats store it first).
    assert!(progress.windows(2).all(|w| w[1] > w[0]), "{progress:?}");
    assert!(progress.iter().all(|p| *p < 1.0));
    let stored = s.job(&id).await["progress"].as_f64().unwrap();
    assert!(stored >= progress[1], "{stored} < {}", progress[1]);
    s.post(&format!("/api/v1/jobs/{id}/cancel")).await;
    s.wait(&id).await;
    s.stop().await;
}

fn count_csv(csv: &str) -> usize {
    csv.lines().count() - 1
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_server_loses_and_duplicates_nothing_after_restart() {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/lab.db", dir.path().display());
    let http = reqwest::Client::new();
    let mut server = spawn_serve(&db, 1);
    let specs: Vec<Value> = (0..4)
        .map(|k| {
            let mut s = sweep(60, 2000);
            s["phi"] = serde_json::json!(0.3 + 0.05 * k as f64);
            s
        })
        .collect();
    let mut ids = Vec::new();
    for spec in &specs {
        let r = http
            .post(format!("{}/api/v1/jobs", server.base))
            .json(spec)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201);
        let v: Value = r.json().await.unwrap();
        ids.push(v["id"].as_str().unwrap().to_string());
    }
    // Kill it while the first jobs are storing points.
    loop {
        let j: Value = http
            .get(format!("{}/api/v1/jobs/{}", server.base, ids[0]))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if j["points"].as_i64().unwrap() > 0 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    server.child.kill().unwrap();
    server.child.wait().unwrap();
    let restarted = spawn_serve(&db, 1);
    for (id, spec) in ids.iter().zip(&specs) {
        let job = wait_for(&http, &restarted.base, id).await;
        assert_eq!(job["status"], "succeeded", "{job}");
        let csv = common::text(&http, format!("{}/api/v1/jobs/{id}/series", restarted.base)).await;
        assert_eq!(count_csv(&csv), 60 * 2001);
        assert_eq!(job["points"], 60 * 2001);
        assert_eq!(csv, cli_csv(spec), "every point back, none twice");
    }
    let first: Value = http
        .get(format!("{}/api/v1/jobs/{}", restarted.base, ids[0]))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(
        first["attempts"].as_i64().unwrap() >= 2,
        "the interrupted job ran again: {first}"
    );
    let mut restarted = restarted;
    restarted.child.kill().unwrap();
    restarted.child.wait().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_releases_running_work_and_a_restart_finishes_it() {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/lab.db", dir.path().display());
    let http = reqwest::Client::new();
    // No grace period: the running job is handed back at once instead of finishing.
    let mut server = common::spawn_serve_env(&db, 15, &[("SHEARLAB_GRACE_SECS", "0")]);
    let spec = sweep(100, 2000);
    let total = 100 * 2001;
    let id = common::submit_to(&http, &server.base, &spec).await;
    // The premise: the signal comes while the job runs, with part of its points stored.
    let mut running = None;
    for _ in 0..2000 {
        let job: Value = http
            .get(format!("{}/api/v1/jobs/{id}", server.base))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let points = job["points"].as_i64().unwrap();
        if job["status"] == "running" && points > 0 {
            running = Some(points);
            break;
        }
        assert_ne!(
            job["status"], "succeeded",
            "the job ended before it could be interrupted"
        );
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let stored_before = running.expect("the job never ran with points stored");
    assert!(
        stored_before < total,
        "{stored_before} points: nothing left to interrupt"
    );
    let pid = server.child.id().to_string();
    std::process::Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap();
    let status = server.child.wait().unwrap();
    assert!(status.success(), "graceful exit: {status}");
    let restarted = spawn_serve(&db, 15);
    let job = wait_for(&http, &restarted.base, &id).await;
    assert_eq!(job["status"], "succeeded");
    assert!(
        job["attempts"].as_i64().unwrap() >= 2,
        "the released job ran again after the restart: {job}"
    );
    let csv = common::text(&http, format!("{}/api/v1/jobs/{id}/series", restarted.base)).await;
    assert_eq!(csv, cli_csv(&spec));
    let mut restarted = restarted;
    restarted.child.kill().unwrap();
    restarted.child.wait().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_falls_behind_is_told_and_still_gets_every_point_once() {
    let s = Server::start(1).await;
    let total = 150 * 2001;
    let job = s.submit(&sweep(150, 2000)).await;
    let id = job["id"].as_str().unwrap().to_string();
    let url = format!(
        "{}/api/v1/jobs/{id}/stream",
        s.base.replacen("http", "ws", 1)
    );
    let (mut ws, _) = connect_async(url).await.unwrap();
    // Read nothing while the job streams: the socket fills and the live feed overflows.
    tokio::time::sleep(Duration::from_secs(4)).await;
    let (mut seqs, mut lagged, mut status) = (Vec::new(), 0, None);
    while let Some(Ok(msg)) = ws.next().await {
        let Message::Text(text) = msg else { continue };
        let v: Value = serde_json::from_str(&text).unwrap();
        match v["type"].as_str().unwrap() {
            "points" => seqs.extend(
                v["points"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|p| p["seq"].as_i64().unwrap()),
            ),
            "lagged" => {
                lagged += 1;
                assert_eq!(
                    v["resume_after_seq"].as_i64(),
                    seqs.last().copied().or(Some(-1))
                );
            }
            "status" => {
                status = Some(v["job"]["status"].as_str().unwrap().to_string());
                break;
            }
            _ => unreachable!(),
        }
    }
    assert_eq!(status.as_deref(), Some("succeeded"));
    assert!(lagged >= 1, "the slow client was told it fell behind");
    assert_eq!(seqs, (0..total).collect::<Vec<i64>>());
    s.stop().await;
}
