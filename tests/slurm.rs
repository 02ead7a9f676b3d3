//! The Slurm executor against a real single-node Slurm cluster (munged, slurmctld, slurmd,
//! no accounting: `.ci/slurm-up.sh`, run by `make test`), through the real binary: the
//! series is byte for byte that of `shearlab run`, the WebSocket sees every point once and in
//! order, a killed array task is resubmitted and resumes from its checkpoint, cancel empties
//! the queue, a server killed and started again reattaches, and a model job meanwhile runs
//! locally at once.
//!
//! `SHEARLAB_SLURM_TESTS=0` skips these tests (with a message); otherwise they fail when
//! Slurm is not up, so that CI cannot skip them silently.

mod common;

use std::process::Command;
use std::time::{Duration, Instant};

use futures_util::StreamExt;
use serde_json::{Value, json};
use tokio_tungstenite::connect_async;
use tokio_tungstenite::tungstenite::Message;

use common::{ServeProcess, cli_csv, get_json, spawn_serve_env, submit_to, text};

/// One test at a time: they share the cluster's two CPUs, and the kill test times a task.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Whether to run: false (with a loud message) only when `SHEARLAB_SLURM_TESTS=0`; a
/// cluster that is not up is a failure.
fn slurm_up() -> bool {
    if std::env::var("SHEARLAB_SLURM_TESTS").as_deref() == Ok("0") {
        eprintln!("\n*** SKIPPED: SHEARLAB_SLURM_TESTS=0, the Slurm executor is NOT tested ***\n");
        return false;
    }
    let out = Command::new("sinfo").args(["-h", "-o", "%T"]).output();
    let state = match out {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).trim().to_string(),
        Ok(o) => panic!(
            "Slurm is not up (sinfo: {}): run `bash .ci/slurm-up.sh` as root, or set \
             SHEARLAB_SLURM_TESTS=0 to skip these tests",
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => panic!(
            "Slurm is not installed ({e}): run `bash .ci/slurm-up.sh` as root, or set \
             SHEARLAB_SLURM_TESTS=0 to skip these tests"
        ),
    };
    assert!(
        ["idle", "mixed", "allocated", "completing"]
            .iter()
            .any(|s| state.starts_with(s)),
        "the Slurm node is {state:?}, not usable: run `bash .ci/slurm-up.sh`"
    );
    true
}

/// A server with the Slurm executor on `dir`, every simulation to the cluster.
fn serve(db: &str, dir: &std::path::Path, max_attempts: u32) -> ServeProcess {
    let dir = dir.display().to_string();
    let attempts = max_attempts.to_string();
    spawn_serve_env(
        db,
        2,
        &[
            ("SHEARLAB_EXECUTOR", "slurm"),
            ("SHEARLAB_SLURM_DIR", &dir),
            ("SHEARLAB_SLURM_LOCAL_BELOW", "0"),
            ("SHEARLAB_SLURM_POLL_MS", "200"),
            ("SHEARLAB_SLURM_MAX_ATTEMPTS", &attempts),
        ],
    )
}

/// n = 60, two replicas, two angles, checkpoints on.
fn dem(strain: f64, output_every: f64, checkpoint_every: f64) -> Value {
    json!({"kind": "dem", "phi": 0.4, "label": "slurm test",
        "protocol": {"preshear": {"strain": 0.1}, "theta_deg": [0, 90], "strain": strain},
        "dem": {"n": 60, "replicas": 2, "output_every_strain": output_every,
                "checkpoint_every_strain": checkpoint_every}})
}

fn squeue(name: &str) -> Vec<String> {
    let out = Command::new("squeue")
        .args(["-h", "-r", &format!("--name={name}"), "-o", "%F_%K|%T"])
        .output()
        .expect("squeue runs");
    assert!(out.status.success(), "squeue failed");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| l.trim().to_string())
        .filter(|l| !l.is_empty())
        .collect()
}

async fn series_csv(http: &reqwest::Client, base: &str, id: &str) -> String {
    text(http, format!("{base}/api/v1/jobs/{id}/series?format=csv")).await
}

async fn provenance_tasks(http: &reqwest::Client, base: &str, id: &str) -> Vec<Value> {
    let p = get_json(http, format!("{base}/api/v1/jobs/{id}/provenance")).await;
    p["slurm"].as_array().unwrap().clone()
}

/// The job once it ended (five minutes at most: a loaded 2-core machine).
async fn wait_for(http: &reqwest::Client, base: &str, id: &str) -> Value {
    let t = Instant::now();
    loop {
        let job = get_json(http, format!("{base}/api/v1/jobs/{id}")).await;
        if ["succeeded", "failed", "cancelled"].contains(&job["status"].as_str().unwrap()) {
            return job;
        }
        assert!(
            t.elapsed() < Duration::from_secs(300),
            "job {id} did not finish: {job}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Poll until `f` holds (or panic after `secs`).
async fn until<F: FnMut() -> bool>(secs: u64, what: &str, mut f: F) {
    let t = Instant::now();
    while !f() {
        assert!(
            t.elapsed() < Duration::from_secs(secs),
            "timed out waiting: {what}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The committed samples of a track in the shared folder.
fn committed(dir: &std::path::Path, id: &str, track: &str) -> usize {
    std::fs::read_to_string(
        dir.join("jobs")
            .join(id)
            .join("tracks")
            .join(track)
            .join("committed"),
    )
    .ok()
    .and_then(|t| t.trim().parse().ok())
    .unwrap_or(0)
}

/// Read the job's WebSocket until a terminal status: the sequence numbers seen.
async fn stream_seqs(base: &str, id: &str) -> (Vec<i64>, String) {
    let url = format!(
        "{}/api/v1/jobs/{id}/stream?after_seq=-1",
        base.replacen("http", "ws", 1)
    );
    let (mut ws, _) = connect_async(url).await.expect("websocket connects");
    let mut seqs = Vec::new();
    while let Some(msg) = ws.next().await {
        let Message::Text(text) = msg.expect("frame") else {
            continue;
        };
        let v: Value = serde_json::from_str(&text).unwrap();
        match v["type"].as_str().unwrap() {
            "points" => seqs.extend(
                v["points"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|p| p["seq"].as_i64().unwrap()),
            ),
            "status" => {
                let s = v["job"]["status"].as_str().unwrap().to_string();
                if ["succeeded", "failed", "cancelled"].contains(&s.as_str()) {
                    return (seqs, s);
                }
            }
            "lagged" => panic!("the stream lagged"),
            _ => {}
        }
    }
    (seqs, "closed".into())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sweep_through_slurm_is_byte_for_byte_the_cli_run_streamed_once_in_order() {
    if !slurm_up() {
        return;
    }
    let _serial = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("shared");
    let db = format!("sqlite://{}/lab/s.db", tmp.path().display());
    let mut server = serve(&db, &dir, 3);
    let http = reqwest::Client::new();
    let spec = dem(0.3, 0.01, 0.05);
    let id = submit_to(&http, &server.base, &spec).await;
    let stream = tokio::spawn({
        let (base, id) = (server.base.clone(), id.clone());
        async move { stream_seqs(&base, &id).await }
    });
    // The tasks are Slurm's: the job's name is in squeue while it runs.
    let name = format!("shearlab-{id}");
    until(60, "the job's tasks in squeue", || {
        !squeue(&name).is_empty()
    })
    .await;
    // A model submitted meanwhile runs here, at once, while the simulation is on Slurm.
    let gw = submit_to(
        &http,
        &server.base,
        &json!({"kind": "gw", "phi": 0.5, "protocol": {"theta_deg": [0, 90, 180], "strain": 2}}),
    )
    .await;
    let gw_job = wait_for(&http, &server.base, &gw).await;
    assert_eq!(gw_job["status"], "succeeded");
    let dem_now = get_json(&http, format!("{}/api/v1/jobs/{id}", server.base)).await;
    assert_eq!(
        dem_now["status"], "running",
        "the model finished while the simulation ran"
    );
    assert!(
        get_json(
            &http,
            format!("{}/api/v1/jobs/{gw}/provenance", server.base)
        )
        .await["slurm"]
            .as_array()
            .unwrap()
            .is_empty()
    );

    let done = wait_for(&http, &server.base, &id).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let (seqs, status) = stream.await.unwrap();
    assert_eq!(status, "succeeded");
    let total = 2 * 31;
    assert_eq!(
        seqs,
        (0..total).collect::<Vec<i64>>(),
        "every point once, in order"
    );
    assert_eq!(done["points"], total);
    assert_eq!(series_csv(&http, &server.base, &id).await, cli_csv(&spec));

    // Provenance: one array task per track, with Slurm ids and the node.
    let tasks = provenance_tasks(&http, &server.base, &id).await;
    assert_eq!(tasks.len(), 6, "{tasks:?}");
    for t in &tasks {
        assert_eq!(t["state"], "completed", "{t}");
        assert_eq!(t["attempt"], 1);
        assert!(t["array_job_id"].as_str().is_some_and(|a| !a.is_empty()));
        assert!(t["node"].as_str().is_some_and(|n| !n.is_empty()));
    }
    // The branches of one angle are one array, and not the preshears'.
    let array = |track: &str| {
        tasks.iter().find(|t| t["track"] == track).unwrap()["array_job_id"]
            .as_str()
            .unwrap()
            .to_string()
    };
    assert_eq!(array("replica0/angle1"), array("replica1/angle1"));
    assert_ne!(array("replica0/angle1"), array("replica0/preshear"));
    assert!(squeue(&name).is_empty());

    // Delete removes the job's files from the shared folder.
    let job_dir = dir.join("jobs").join(&id);
    assert!(job_dir.join("spec.json").exists());
    let r = http
        .delete(format!("{}/api/v1/jobs/{id}", server.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    assert!(!job_dir.exists());
    server.child.kill().unwrap();
    let _ = server.child.wait();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_program_job_through_slurm_runs_a_branch_per_program_and_is_the_cli_run() {
    if !slurm_up() {
        return;
    }
    let _serial = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("shared");
    let db = format!("sqlite://{}/lab/s.db", tmp.path().display());
    let mut server = serve(&db, &dir, 3);
    let http = reqwest::Client::new();
    // Two programs of different lengths (their outputs differ), force control in one.
    let spec = json!({"kind": "dem", "phi": 0.4, "label": "slurm programs",
        "protocol": {"preshear": {"strain": 0.1}, "programs": [
            {"segments": [{"shear": {"direction_deg": 45, "strain": 0.03}},
                          {"force": {"direction_deg": 135, "strain": 0.02}}]},
            {"segments": [{"turn": {"from_deg": 0, "to_deg": 90, "strain": 0.04}}]}]},
        "dem": {"n": 60, "replicas": 2, "output_every_strain": 0.01,
                "checkpoint_every_strain": 0.02}});
    let id = submit_to(&http, &server.base, &spec).await;
    let done = wait_for(&http, &server.base, &id).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    // Outputs every 0.01 of each segment with its 0⁺: (4 + 3) + 5, means over the replicas.
    assert_eq!(done["points"], 12);
    let csv = series_csv(&http, &server.base, &id).await;
    assert!(
        csv.starts_with("program,segment,strain,segment_strain,direction_deg,"),
        "{csv}"
    );
    assert_eq!(csv, cli_csv(&spec));
    // One array task per (program, replica), the preshears' apart.
    let tasks = provenance_tasks(&http, &server.base, &id).await;
    assert_eq!(tasks.len(), 6, "{tasks:?}");
    let array = |track: &str| {
        tasks.iter().find(|t| t["track"] == track).unwrap()["array_job_id"]
            .as_str()
            .unwrap()
            .to_string()
    };
    assert_eq!(array("replica0/angle1"), array("replica1/angle1"));
    assert_ne!(array("replica0/angle0"), array("replica0/angle1"));
    server.child.kill().unwrap();
    let _ = server.child.wait();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_branch_task_is_resubmitted_and_resumes_to_the_same_bytes() {
    if !slurm_up() {
        return;
    }
    let _serial = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("shared");
    let db = format!("sqlite://{}/lab/s.db", tmp.path().display());
    let mut server = serve(&db, &dir, 3);
    let http = reqwest::Client::new();
    let spec = dem(3.0, 0.05, 0.2);
    let id = submit_to(&http, &server.base, &spec).await;
    // Wait until replica 1's branch at 90° is past a checkpoint (0.2 strain = output 4),
    // then kill its array task.
    until(180, "replica1/angle1 past its first checkpoint", || {
        committed(&dir, &id, "replica1/angle1") >= 7
    })
    .await;
    let tasks = provenance_tasks(&http, &server.base, &id).await;
    let victim = tasks
        .iter()
        .find(|t| t["track"] == "replica1/angle1")
        .unwrap();
    let slurm_id = format!(
        "{}_{}",
        victim["array_job_id"].as_str().unwrap(),
        victim["array_task_id"]
    );
    assert!(
        committed(&dir, &id, "replica1/angle1") < 61,
        "the branch ended before it could be killed"
    );
    let killed = Command::new("scancel")
        .args(["--signal=KILL", &slurm_id])
        .status()
        .unwrap();
    assert!(killed.success());

    let done = wait_for(&http, &server.base, &id).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(series_csv(&http, &server.base, &id).await, cli_csv(&spec));
    let tasks = provenance_tasks(&http, &server.base, &id).await;
    let attempts: Vec<&Value> = tasks
        .iter()
        .filter(|t| t["track"] == "replica1/angle1")
        .collect();
    assert_eq!(attempts.len(), 2, "{attempts:?}");
    assert_eq!(attempts[0]["state"], "lost");
    assert_eq!(attempts[1]["state"], "completed");
    assert_eq!(attempts[1]["attempt"], 2);
    assert_ne!(attempts[0]["array_job_id"], attempts[1]["array_job_id"]);
    // It resumed from its checkpoint rather than from the preshear.
    let done_file: Value = serde_json::from_slice(
        &std::fs::read(
            dir.join("jobs")
                .join(&id)
                .join("tracks/replica1/angle1/done.json"),
        )
        .unwrap(),
    )
    .unwrap();
    assert_eq!(done_file["resumed"], true);
    let summary = get_json(&http, format!("{}/api/v1/jobs/{id}/summary", server.base)).await;
    assert_eq!(summary["accuracy"]["resumed_tracks"], 1, "{summary}");
    // Every other track ran once.
    assert_eq!(tasks.len(), 7);
    server.child.kill().unwrap();
    let _ = server.child.wait();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_removes_every_task_from_the_queue() {
    if !slurm_up() {
        return;
    }
    let _serial = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("shared");
    let db = format!("sqlite://{}/lab/s.db", tmp.path().display());
    let mut server = serve(&db, &dir, 3);
    let http = reqwest::Client::new();
    let id = submit_to(&http, &server.base, &dem(3.0, 0.05, 0.2)).await;
    let name = format!("shearlab-{id}");
    // Cancel while the preshears run and the branches wait on them.
    until(60, "tasks running", || {
        squeue(&name).iter().any(|l| l.ends_with("RUNNING"))
    })
    .await;
    assert!(squeue(&name).len() >= 4);
    let r = http
        .post(format!("{}/api/v1/jobs/{id}/cancel", server.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let done = wait_for(&http, &server.base, &id).await;
    assert_eq!(done["status"], "cancelled");
    assert!(squeue(&name).is_empty(), "{:?}", squeue(&name));
    let tasks = provenance_tasks(&http, &server.base, &id).await;
    assert!(
        tasks
            .iter()
            .all(|t| t["state"] == "cancelled" || t["state"] == "completed"),
        "{tasks:?}"
    );
    server.child.kill().unwrap();
    let _ = server.child.wait();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_killed_while_tasks_run_reattaches_without_loss_or_double_submission() {
    if !slurm_up() {
        return;
    }
    let _serial = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("shared");
    let db = format!("sqlite://{}/lab/s.db", tmp.path().display());
    let mut server = serve(&db, &dir, 3);
    let http = reqwest::Client::new();
    let spec = dem(2.0, 0.05, 0.2);
    let id = submit_to(&http, &server.base, &spec).await;
    // Some points stored, not all.
    let mut stored = 0;
    let t = Instant::now();
    while stored == 0 {
        assert!(t.elapsed() < Duration::from_secs(180), "no point ingested");
        tokio::time::sleep(Duration::from_millis(100)).await;
        stored = get_json(&http, format!("{}/api/v1/jobs/{id}", server.base)).await["points"]
            .as_i64()
            .unwrap();
    }
    assert!(stored < 82, "the job ended before the kill");
    server.child.kill().unwrap();
    let _ = server.child.wait();
    let name = format!("shearlab-{id}");
    assert!(
        !squeue(&name).is_empty(),
        "the tasks go on without the server"
    );

    let mut server = serve(&db, &dir, 3);
    let done = wait_for(&http, &server.base, &id).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["points"], 82);
    assert_eq!(series_csv(&http, &server.base, &id).await, cli_csv(&spec));
    let tasks = provenance_tasks(&http, &server.base, &id).await;
    assert_eq!(tasks.len(), 6, "nothing submitted twice: {tasks:?}");
    assert!(
        tasks
            .iter()
            .all(|t| t["state"] == "completed" && t["attempt"] == 1)
    );
    let runs = get_json(
        &http,
        format!("{}/api/v1/jobs/{id}/provenance", server.base),
    )
    .await["runs"]
        .as_array()
        .unwrap()
        .len();
    assert_eq!(runs, 2, "one attempt per server");
    server.child.kill().unwrap();
    let _ = server.child.wait();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_preshear_task_is_resubmitted_and_its_waiting_branches_follow_it() {
    if !slurm_up() {
        return;
    }
    let _serial = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("shared");
    let db = format!("sqlite://{}/lab/s.db", tmp.path().display());
    let mut server = serve(&db, &dir, 3);
    let http = reqwest::Client::new();
    let spec = json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 1.5}, "theta_deg": [0, 90], "strain": 0.2},
        "dem": {"n": 60, "replicas": 2, "output_every_strain": 0.05,
                "checkpoint_every_strain": 0.2}});
    let id = submit_to(&http, &server.base, &spec).await;
    until(180, "replica0/preshear past its first checkpoint", || {
        committed(&dir, &id, "replica0/preshear") >= 6
    })
    .await;
    assert!(
        committed(&dir, &id, "replica0/preshear") < 30,
        "the preshear ended first"
    );
    let tasks = provenance_tasks(&http, &server.base, &id).await;
    let pre = tasks
        .iter()
        .find(|t| t["track"] == "replica0/preshear")
        .unwrap();
    let slurm_id = format!("{}_0", pre["array_job_id"].as_str().unwrap());
    assert!(
        Command::new("scancel")
            .args(["--signal=KILL", &slurm_id])
            .status()
            .unwrap()
            .success()
    );
    let done = wait_for(&http, &server.base, &id).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(series_csv(&http, &server.base, &id).await, cli_csv(&spec));
    let tasks = provenance_tasks(&http, &server.base, &id).await;
    let states = |track: &str| -> Vec<String> {
        tasks
            .iter()
            .filter(|t| t["track"] == track)
            .map(|t| t["state"].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(states("replica0/preshear"), ["lost", "completed"]);
    // Replica 0's branches waited on the lost preshear: cancelled and submitted again after
    // its new attempt; replica 1's ran once.
    assert_eq!(states("replica0/angle0"), ["superseded", "completed"]);
    assert_eq!(states("replica0/angle1"), ["superseded", "completed"]);
    assert_eq!(states("replica1/preshear"), ["completed"]);
    assert_eq!(states("replica1/angle1"), ["completed"]);
    server.child.kill().unwrap();
    let _ = server.child.wait();
}

/// Same preshear, the angles of the day (n = 60, seed 5, `replicas` replicas).
fn cached(theta: Value, replicas: u32) -> Value {
    json!({"kind": "dem", "phi": 0.4, "label": "slurm cache",
        "protocol": {"preshear": {"strain": 0.3}, "theta_deg": theta, "strain": 0.1},
        "dem": {"n": 60, "seed": 5, "replicas": replicas, "output_every_strain": 0.02}})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_slurm_job_with_the_same_preshear_submits_no_preshear_task() {
    if !slurm_up() {
        return;
    }
    let _serial = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("shared");
    let db = format!("sqlite://{}/lab/s.db", tmp.path().display());
    let mut server = serve(&db, &dir, 3);
    let http = reqwest::Client::new();
    let base = server.base.clone();
    let preshears = |tasks: &[Value]| -> Vec<String> {
        tasks
            .iter()
            .filter(|t| t["track"].as_str().unwrap().ends_with("/preshear"))
            .map(|t| t["track"].as_str().unwrap().to_string())
            .collect()
    };
    // Today θ = 90: its preshear tasks' states are kept in the lab's store.
    let first = submit_to(&http, &base, &cached(json!([90]), 2)).await;
    let done = wait_for(&http, &base, &first).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let tasks = provenance_tasks(&http, &base, &first).await;
    assert_eq!(preshears(&tasks).len(), 2, "{tasks:?}");
    let kept = get_json(&http, format!("{base}/api/v1/preshear-states")).await;
    let kept = kept["states"].as_array().unwrap().clone();
    assert_eq!(kept.len(), 2, "{kept:?}");
    assert!(
        kept.iter()
            .all(|s| s["made_by_job"] == first.as_str() && s["particles"] == 60)
    );

    // Tomorrow θ = 45, 135: no preshear task, the branches start from the stored states,
    // and the series is byte for byte that of the same spec run locally.
    let spec = cached(json!([45, 135]), 2);
    let second = submit_to(&http, &base, &spec).await;
    let done = wait_for(&http, &base, &second).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let tasks = provenance_tasks(&http, &base, &second).await;
    assert!(preshears(&tasks).is_empty(), "{tasks:?}");
    assert_eq!(tasks.len(), 4, "two angles × two replicas: {tasks:?}");
    assert!(
        tasks
            .iter()
            .all(|t| t["state"] == "completed" && t["array_job_id"].as_str().is_some())
    );
    assert_eq!(series_csv(&http, &base, &second).await, cli_csv(&spec));
    let summary = get_json(&http, format!("{base}/api/v1/jobs/{second}/summary")).await;
    let r = &summary["accuracy"]["reused"]["preshear"];
    assert_eq!(
        (&r["reused"], &r["replicas_reused"]),
        (&json!(true), &json!(2)),
        "{summary}"
    );
    for st in r["states"].as_array().unwrap() {
        assert_eq!(st["made_by_job"], first.as_str(), "{st}");
        let made = kept
            .iter()
            .find(|k| k["state_hash"] == st["state_hash"])
            .unwrap();
        assert_eq!(
            st["particle_steps"],
            json!(60 * made["steps"].as_i64().unwrap())
        );
    }
    // The folder says where each preshear came from.
    let done_file: Value = serde_json::from_slice(
        &std::fs::read(
            dir.join("jobs")
                .join(&second)
                .join("tracks/replica1/preshear/done.json"),
        )
        .unwrap(),
    )
    .unwrap();
    assert_eq!(done_file["made_by_job"], first.as_str());

    // Three replicas: two stored, the third's preshear is a task of its own, and its
    // branches wait on it while the others' do not.
    let spec = cached(json!([45]), 3);
    let third = submit_to(&http, &base, &spec).await;
    let done = wait_for(&http, &base, &third).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let tasks = provenance_tasks(&http, &base, &third).await;
    assert_eq!(preshears(&tasks), ["replica2/preshear"], "{tasks:?}");
    assert_eq!(series_csv(&http, &base, &third).await, cli_csv(&spec));
    let summary = get_json(&http, format!("{base}/api/v1/jobs/{third}/summary")).await;
    assert_eq!(
        summary["accuracy"]["reused"]["preshear"]["replicas_reused"], 2,
        "{summary}"
    );
    // …and its preshear state is kept in turn.
    let kept = get_json(&http, format!("{base}/api/v1/preshear-states")).await;
    let kept = kept["states"].as_array().unwrap();
    assert_eq!(kept.len(), 3, "{kept:?}");
    assert!(
        kept.iter()
            .any(|s| s["made_by_job"] == third.as_str() && s["replica"] == 2)
    );
    server.child.kill().unwrap();
    let _ = server.child.wait();
}
