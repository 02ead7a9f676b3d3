//! Service throughput: points per second stored by a worker, and fanned out to 100
//! WebSocket clients on loopback. Run with `make bench` or `cargo bench --bench serve`.

use std::time::{Duration, Instant};

use futures_util::StreamExt;
use serde_json::{Value, json};
use tokio_tungstenite::connect_async;
use tokio_tungstenite::tungstenite::Message;

use shearlab::api::Limits;
use shearlab::queue::QueueConfig;
use shearlab::server::{self, ServerConfig};

const CLIENTS: usize = 100;

async fn watch(base: String, id: String) -> usize {
    let url = format!("{}/api/v1/jobs/{id}/stream", base.replacen("http", "ws", 1));
    let (mut ws, _) = connect_async(url).await.expect("websocket");
    let mut points = 0;
    while let Some(Ok(msg)) = ws.next().await {
        let Message::Text(text) = msg else { continue };
        let v: Value = serde_json::from_str(&text).unwrap();
        match v["type"].as_str() {
            Some("points") => points += v["points"].as_array().map_or(0, Vec::len),
            Some("status") => break,
            _ => {}
        }
    }
    points
}

#[tokio::main]
async fn main() {
    let dir = tempfile::tempdir().unwrap();
    let (ready_tx, ready_rx) = tokio::sync::oneshot::channel();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let config = ServerConfig {
        addr: "127.0.0.1:0".parse().unwrap(),
        db: format!("sqlite://{}/bench.db", dir.path().display()),
        queue: QueueConfig {
            workers: 1,
            lease: Duration::from_secs(15),
            grace: Duration::from_secs(5),
            executor: Default::default(),
            ..Default::default()
        },
        limits: Limits::default(),
        auth: shearlab::api::auth::AuthMode::None,
        store: Default::default(),
    };
    let server = tokio::spawn(server::run(
        config,
        move |a| {
            let _ = ready_tx.send(a);
        },
        async move {
            let _ = stop_rx.await;
        },
    ));
    let base = format!("http://{}", ready_rx.await.unwrap());
    let http = reqwest::Client::new();
    let thetas: Vec<f64> = (0..100).map(|k| -180.0 + 3.6 * k as f64).collect();
    let spec = json!({"kind": "gw", "phi": 0.5, "protocol": {"theta_deg": thetas, "strain": 10.0},
        "output": {"points": 2000}});
    let total = 100 * 2001;

    // 1. Storing alone.
    let t = Instant::now();
    let job: Value = http
        .post(format!("{base}/api/v1/jobs"))
        .json(&spec)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let id = job["id"].as_str().unwrap().to_string();
    let done = loop {
        let j: Value = http
            .get(format!("{base}/api/v1/jobs/{id}"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if j["status"] == "succeeded" {
            break j;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    };
    let stored_s = t.elapsed().as_secs_f64();
    let compute_s = done["wall_s"].as_f64().unwrap();
    println!(
        "store: {total} points in {stored_s:.2} s (engine {compute_s:.3} s): {:.0} points/s stored",
        total as f64 / stored_s
    );

    // 2. Storing with 100 live WebSocket clients watching a fresh job from the start.
    let mut fresh = spec.clone();
    fresh["phi"] = json!(0.51);
    let job: Value = http
        .post(format!("{base}/api/v1/jobs"))
        .json(&fresh)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let id = job["id"].as_str().unwrap().to_string();
    let t = Instant::now();
    let clients: Vec<_> = (0..CLIENTS)
        .map(|_| tokio::spawn(watch(base.clone(), id.clone())))
        .collect();
    let mut delivered = 0;
    for c in clients {
        let n = c.await.unwrap();
        assert_eq!(n, total, "every client gets every point");
        delivered += n;
    }
    let fan_s = t.elapsed().as_secs_f64();
    println!(
        "fan-out: {CLIENTS} WebSocket clients x {total} points in {fan_s:.2} s: {:.0} points/s delivered in all ({:.0} per client)",
        delivered as f64 / fan_s,
        total as f64 / fan_s
    );
    let _ = stop_tx.send(());
    let _ = server.await;
}
