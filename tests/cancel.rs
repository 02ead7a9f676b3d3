//! Large simulations can be cancelled and shut down whatever their size (issue 17, item 3):
//! the engine looks at the stop flag inside its long phases (every relaxation step of a
//! packing, every time step), not only when it hands over a point. The deadlines are
//! generous (the machine running the tests is shared): these test behaviour, not speed.

mod common;

use std::time::{Duration, Instant};

use serde_json::{Value, json};

use common::Server;
use shearlab::api::Limits;
use shearlab::api::auth::AuthMode;

/// Cost limits lifted, as an admin may (`--max-job-particle-strain`, `--max-job-memory-bytes`).
fn lifted() -> Limits {
    Limits {
        max_job_particle_strain: 1e12,
        max_job_memory_bytes: 1e15,
        ..Server::limits()
    }
}

/// The job: 100 000 particles and 8 replicas (its packings relax for minutes).
fn huge() -> Value {
    json!({"kind": "dem", "phi": 0.55,
        "protocol": {"preshear": {"strain": 10.0}, "theta_deg": [0, 90], "strain": 10.0},
        "dem": {"n": 100000, "seed": 3, "output_every_strain": 0.01, "replicas": 8}})
}

/// 500 particles (packed in well under a second) whose first preshear output is one strain
/// unit away: about half a minute of time steps with nothing handed over.
fn long_preshear() -> Value {
    json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 5.0}, "theta_deg": [0], "strain": 1.0},
        "dem": {"n": 500, "seed": 3, "output_every_strain": 1.0}})
}

async fn wait_running(s: &Server, id: &str) -> Instant {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let job = s.job(id).await;
        if job["status"] == "running" {
            return Instant::now();
        }
        assert!(Instant::now() < deadline, "never ran: {job}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Cancel `id` and return the job once it is `cancelled` (panics after 10 s).
async fn cancel_within_10s(s: &Server, id: &str) -> (Value, Duration) {
    let before = s.job(id).await;
    assert_eq!(before["status"], "running", "{before}");
    assert_eq!(
        before["progress"].as_f64(),
        Some(0.0),
        "still before the first output: {before}"
    );
    let asked = Instant::now();
    let r = s.post(&format!("/api/v1/jobs/{id}/cancel")).await;
    assert!(r.status().is_success(), "{:?}", r.text().await);
    loop {
        let job = s.job(id).await;
        if job["status"] == "cancelled" {
            return (job, asked.elapsed());
        }
        assert!(
            asked.elapsed() < Duration::from_secs(10),
            "not cancelled 10 s after the request: {job}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_huge_simulation_is_cancelled_during_its_packing() {
    let s = Server::start_limited(1, AuthMode::None, lifted()).await;
    let id = s.submit(&huge()).await["id"].as_str().unwrap().to_string();
    wait_running(&s, &id).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (job, took) = cancel_within_10s(&s, &id).await;
    assert_eq!(job["points"], 0, "nothing was produced: {job}");
    eprintln!("cancelled during the packing of 8 × 100 000 particles in {took:?}");
    // The server is free again: a small job runs to the end.
    let small = s.submit(&common::sweep(2, 10)).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    assert_eq!(s.wait(&small).await["status"], "succeeded");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_simulation_is_cancelled_between_two_preshear_outputs() {
    // Its packing takes a fraction of what the test waits before cancelling.
    let t = Instant::now();
    shearlab::dem::packing::generate(500, 1.4, 0.45, 3).unwrap();
    let packing = t.elapsed();
    let s = Server::start_limited(1, AuthMode::None, lifted()).await;
    let id = s.submit(&long_preshear()).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    let running = wait_running(&s, &id).await;
    let wait = (packing * 10).max(Duration::from_secs(3));
    tokio::time::sleep(wait.saturating_sub(running.elapsed())).await;
    let (job, took) = cancel_within_10s(&s, &id).await;
    eprintln!("packing {packing:?}; cancelled during the preshear in {took:?}: {job}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_with_a_huge_simulation_running_exits_within_the_grace_period() {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/lab.db", dir.path().display());
    let grace = 2;
    let mut server = common::spawn_serve_env(
        &db,
        15,
        &[
            ("SHEARLAB_GRACE_SECS", &grace.to_string()),
            ("SHEARLAB_MAX_JOB_PARTICLE_STRAIN", "1e12"),
            ("SHEARLAB_MAX_JOB_MEMORY_BYTES", "1e15"),
        ],
    );
    let http = reqwest::Client::new();
    let id = common::submit_to(&http, &server.base, &huge()).await;
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let job = common::get_json(&http, format!("{}/api/v1/jobs/{id}", server.base)).await;
        if job["status"] == "running" {
            break;
        }
        assert!(Instant::now() < deadline, "never ran: {job}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let pid = server.child.id().to_string();
    let sent = Instant::now();
    std::process::Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap();
    // The grace period, then the release must take effect within about a step.
    let limit = Duration::from_secs(grace + 10);
    let status = loop {
        if let Some(status) = server.child.try_wait().unwrap() {
            break status;
        }
        if sent.elapsed() > limit {
            server.child.kill().unwrap();
            server.child.wait().unwrap();
            panic!("still running {limit:?} after SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "graceful exit: {status}");
    eprintln!(
        "exited {:?} after SIGTERM (grace {grace} s)",
        sent.elapsed()
    );
    // The job went back to the queue (the shutdown semantics: released, to run again).
    let store = shearlab::store::Store::open(&db).await.unwrap();
    let job = store.job(&id).await.unwrap();
    assert_eq!(job.status.as_str(), "queued", "{job:?}");
}
