//! Operations hardening through real server processes: a full store (the `--max-db-pages`
//! cap) fails the job and shows in /healthz until writes work again; one server per
//! database; `dem.initial` confined to the operator's directory of initial states.

mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::{Value, json};

use common::{ServeProcess, get_json, spawn_serve_env, sweep, wait_for};

/// `/healthz`: its status and body.
async fn health(http: &reqwest::Client, base: &str) -> (u16, String) {
    let r = http.get(format!("{base}/healthz")).send().await.unwrap();
    let status = r.status().as_u16();
    (status, r.text().await.unwrap())
}

fn kill(mut server: ServeProcess) {
    server.child.kill().unwrap();
    server.child.wait().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_store_fails_the_job_shows_in_healthz_and_recovers_when_space_is_freed() {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/lab.db", dir.path().display());
    let http = reqwest::Client::new();
    // 200 pages of 4 KiB: the schema takes about 45; a 120 000-point sweep needs far more.
    let server = spawn_serve_env(&db, 3, &[("SHEARLAB_MAX_DB_PAGES", "200")]);
    let base = server.base.clone();
    assert_eq!(health(&http, &base).await, (200, "ok\n".to_string()));
    let big = sweep(60, 2000);
    let id = common::submit_to(&http, &base, &big).await;
    let job = wait_for(&http, &base, &id).await;
    // Not left running: failed, with the reason and what happened.
    assert_eq!(job["status"], "failed", "{job}");
    assert_eq!(job["error"]["reason"], "store_error", "{job}");
    let message = job["error"]["message"].as_str().unwrap();
    assert!(
        message.contains("storing points from seq") && message.contains("full"),
        "{message}"
    );
    let stored = job["points"].as_i64().unwrap();
    assert!(
        stored < 60 * 2001,
        "{stored} points: the store was not full"
    );
    // The points stored before the failure are whole and readable.
    let csv = common::text(&http, format!("{base}/api/v1/jobs/{id}/series")).await;
    assert_eq!(csv.lines().count() as i64 - 1, stored);
    // /healthz says the store refuses writes, with when and why.
    let (status, body) = health(&http, &base).await;
    assert_eq!(status, 503, "{body}");
    let v: Value = serde_json::from_str(&body).unwrap();
    let store = v["store"].as_str().unwrap();
    assert!(
        store.starts_with("write failed at 20") && store.contains("full"),
        "{store}"
    );
    // Still refused a second later (the probe needs fresh pages too).
    tokio::time::sleep(Duration::from_millis(1100)).await;
    assert_eq!(health(&http, &base).await.0, 503);
    // The failed job can be deleted; that frees its pages and the store recovers.
    let r = http
        .delete(format!("{base}/api/v1/jobs/{id}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let mut recovered = false;
    for _ in 0..40 {
        if health(&http, &base).await == (200, "ok\n".to_string()) {
            recovered = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    assert!(recovered, "/healthz stayed 503 after space was freed");
    // And writes work: a small job runs to the end.
    let small = common::submit_to(&http, &base, &sweep(2, 50)).await;
    assert_eq!(wait_for(&http, &base, &small).await["status"], "succeeded");
    kill(server);
}

/// `serve` on `db` that is expected to refuse to start: its exit code and stderr.
fn serve_refused(db: &str) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_shearlab"))
        .args([
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--db",
            db,
            "--workers",
            "1",
        ])
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(
        !String::from_utf8_lossy(&out.stdout).contains("listening on"),
        "a second server started"
    );
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_server_on_one_database_is_refused_naming_the_first_and_a_killed_one_frees_it() {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/lab.db", dir.path().display());
    let http = reqwest::Client::new();
    let first = spawn_serve_env(&db, 3, &[]);
    let pid = first.child.id();
    let (code, stderr) = serve_refused(&db);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("already served by another server"),
        "{stderr}"
    );
    assert!(stderr.contains(&format!("pid {pid}")), "{stderr}");
    let addr = first.base.strip_prefix("http://").unwrap();
    assert!(
        stderr.contains(addr),
        "names the first one's address: {stderr}"
    );
    assert!(
        stderr.contains(&format!("{}/lab.db", dir.path().display())),
        "{stderr}"
    );
    // The first one serves on, undisturbed.
    let id = common::submit_to(&http, &first.base, &sweep(2, 20)).await;
    assert_eq!(
        wait_for(&http, &first.base, &id).await["status"],
        "succeeded"
    );
    // Killed without a chance to clean up: the next server starts at once (the lock is
    // the kernel's), and sees the job.
    kill(first);
    let second = spawn_serve_env(&db, 3, &[]);
    let job = get_json(&http, format!("{}/api/v1/jobs/{id}", second.base)).await;
    assert_eq!(job["status"], "succeeded");
    kill(second);
}

/// A server whose initial-states directory is `states` (and `max` bytes per file).
fn serve_with_states(db: &str, states: &std::path::Path, max: &str) -> ServeProcess {
    spawn_serve_env(
        db,
        3,
        &[
            ("SHEARLAB_INITIAL_STATES_DIR", states.to_str().unwrap()),
            ("SHEARLAB_MAX_INITIAL_STATE_BYTES", max),
        ],
    )
}

fn initial_job(path: &str) -> Value {
    // dem-method.md §6: LF_DEM's N = 200 configuration at φ = 0.45.
    json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 0.02}, "theta_deg": [0], "strain": 0.01},
        "dem": {"initial": path, "compat": "lfdem"}})
}

/// Submit `spec`; the 422's message for `dem.initial`.
async fn refused(http: &reqwest::Client, base: &str, spec: &Value) -> String {
    let r = http
        .post(format!("{base}/api/v1/jobs"))
        .json(spec)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 422, "{spec}");
    let v: Value = r.json().await.unwrap();
    let e = v["errors"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["field"] == "dem.initial")
        .unwrap_or_else(|| panic!("no dem.initial error in {v}"));
    e["message"].as_str().unwrap().to_string()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dem_initial_reads_only_regular_files_inside_the_initial_states_directory() {
    let dir = tempfile::tempdir().unwrap();
    let http = reqwest::Client::new();
    let reference = std::fs::read("tests/data/lfdem/D3N200VF0.45Bidi1.4_0.5Cubic_1.dat").unwrap();
    // Without a directory the API reads no files at all, even one the server's working
    // directory has.
    let plain = spawn_serve_env(&format!("sqlite://{}/a.db", dir.path().display()), 3, &[]);
    let m = refused(
        &http,
        &plain.base,
        &initial_job("tests/data/lfdem/D3N200VF0.45Bidi1.4_0.5Cubic_1.dat"),
    )
    .await;
    assert!(m.contains("--initial-states-dir"), "{m}");
    kill(plain);

    let states = dir.path().join("states");
    let outside = dir.path().join("outside");
    std::fs::create_dir_all(states.join("sub")).unwrap();
    std::fs::create_dir_all(&outside).unwrap();
    std::fs::write(states.join("n200.dat"), &reference).unwrap();
    std::fs::write(states.join("sub/n200.dat"), &reference).unwrap();
    std::fs::write(outside.join("n200.dat"), &reference).unwrap();
    std::fs::write(states.join("big.dat"), vec![b'#'; reference.len() + 1]).unwrap();
    std::os::unix::fs::symlink(outside.join("n200.dat"), states.join("out.dat")).unwrap();
    std::os::unix::fs::symlink("/dev/zero", states.join("zero")).unwrap();
    std::os::unix::fs::symlink(states.join("n200.dat"), states.join("same.dat")).unwrap();
    let fifo = states.join("fifo");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    let server = serve_with_states(
        &format!("sqlite://{}/b.db", dir.path().display()),
        &states,
        &reference.len().to_string(),
    );
    let base = server.base.clone();
    for (path, why) in [
        ("out.dat", "leads out of the initial-states directory"),
        ("zero", "leads out of the initial-states directory"),
        ("sub/../../outside/n200.dat", "relative path without `..`"),
        ("fifo", "is not a regular file"),
        ("sub", "is not a regular file"),
        (
            "big.dat",
            &format!("larger than the limit of {} bytes", reference.len()),
        ),
        (
            "missing.dat",
            "no such file in the initial-states directory",
        ),
    ] {
        let m = refused(&http, &base, &initial_job(path)).await;
        assert!(m.contains(why), "{path}: {m}");
    }
    // Files inside it (and links that stay inside) run, whatever the server's working
    // directory: the reference value of dem-method.md §6.
    for path in ["n200.dat", "sub/n200.dat", "same.dat"] {
        let id = common::submit_to(&http, &base, &initial_job(path)).await;
        let job = wait_for(&http, &base, &id).await;
        assert_eq!(job["status"], "succeeded", "{path}: {job}");
        let summary = get_json(&http, format!("{base}/api/v1/jobs/{id}/summary")).await;
        let ss = summary["summary"]["eta12_ss"].as_f64().unwrap();
        assert!((ss - 5.22886).abs() < 5e-6, "{path}: {summary}");
    }
    // A file replaced after the submission by a link out is refused when the job runs. A
    // small simulation may be claimed at once (the fast lane), before the swap: such a try
    // proves nothing and is made again; a job claimed after the swap must fail.
    let now_ms = || {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_millis() as i64
    };
    let mut conclusive = None;
    for attempt in 0..20u64 {
        // Keep the worker busy so the next job waits in the queue.
        let slow = common::submit_to(&http, &base, &sweep(200, 5000 + attempt)).await;
        let _ = std::fs::remove_file(states.join("later.dat"));
        std::fs::copy(states.join("n200.dat"), states.join("later.dat")).unwrap();
        let mut spec = initial_job("later.dat");
        spec["dem"]["seed"] = serde_json::json!(100 + attempt);
        // Estimated beyond the fast lane (which takes jobs by their cost estimate): it
        // waits behind the slow job, and fails at its start whatever its size.
        spec["protocol"]["strain"] = serde_json::json!(50.0);
        let id = common::submit_to(&http, &base, &spec).await;
        std::fs::remove_file(states.join("later.dat")).unwrap();
        std::os::unix::fs::symlink(outside.join("n200.dat"), states.join("later.dat")).unwrap();
        let swapped_at = now_ms();
        let _ = wait_for(&http, &base, &slow).await;
        let job = wait_for(&http, &base, &id).await;
        if job["started_at"].as_i64().unwrap_or(0) > swapped_at {
            conclusive = Some(job);
            break;
        }
    }
    let job = conclusive.expect("every try's job was claimed before the file was swapped");
    assert_eq!(job["status"], "failed", "{job}");
    assert_eq!(job["error"]["reason"], "invalid", "{job}");
    let m = job["error"]["message"].as_str().unwrap();
    assert!(m.contains("dem.initial") && m.contains("leads out"), "{m}");
    kill(server);
}

#[test]
fn the_cli_keeps_reading_the_paths_it_is_given_but_never_a_device() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        "tests/data/lfdem/D3N200VF0.45Bidi1.4_0.5Cubic_1.dat",
        dir.path().join("n200.dat"),
    )
    .unwrap();
    std::os::unix::fs::symlink("/dev/zero", dir.path().join("zero")).unwrap();
    // `shearlab run` reads paths relative to its working directory, as before.
    let run = |path: &str| {
        let job = dir.path().join("job.json");
        std::fs::write(&job, initial_job(path).to_string()).unwrap();
        Command::new(env!("CARGO_BIN_EXE_shearlab"))
            .arg("run")
            .arg(&job)
            .current_dir(dir.path())
            .output()
            .unwrap()
    };
    let ok = run("n200.dat");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    // A link to /dev/zero: refused at once, not read until memory runs out.
    let out = run("zero");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("dem.initial") && stderr.contains("not a regular file"),
        "{stderr}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_store_is_a_507_naming_the_store_and_a_restart_on_it_is_unhealthy_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/lab.db", dir.path().display());
    let http = reqwest::Client::new();
    let cap = [("SHEARLAB_MAX_DB_PAGES", "200")];
    let server = spawn_serve_env(&db, 3, &cap);
    let base = server.base.clone();
    // Fill the store to its cap with a sweep that cannot fit.
    let id = common::submit_to(&http, &base, &sweep(60, 2000)).await;
    assert_eq!(wait_for(&http, &base, &id).await["status"], "failed");
    // Submissions: accepted while a job row fits, then refused as the store's lack of
    // room, never a 500.
    let mut refused = None;
    for k in 0..2000 {
        let spec = json!({"kind": "gw", "phi": 0.5, "label": format!("filler {k} {}", "x".repeat(400)),
            "protocol": {"theta_deg": [0], "strain": 1.0}, "output": {"points": 2}});
        let r = http
            .post(format!("{base}/api/v1/jobs?dedup=false"))
            .json(&spec)
            .send()
            .await
            .unwrap();
        let status = r.status().as_u16();
        if status != 201 {
            refused = Some((status, r.json::<Value>().await.unwrap()));
            break;
        }
    }
    let (status, p) = refused.expect("the store never filled");
    assert_eq!(status, 507, "{p}");
    assert_eq!(p["errors"][0]["field"], "store", "{p}");
    assert!(
        p["detail"].as_str().unwrap().contains("store is full"),
        "{p}"
    );
    kill(server);
    // A server started on the full store says so from its first probe.
    let again = spawn_serve_env(&db, 3, &cap);
    let (status, body) = health(&http, &again.base).await;
    assert_eq!(status, 503, "{body}");
    assert!(body.contains("the probe write at start"), "{body}");
    kill(again);
}

/// A tmpfs of `bytes` mounted on a fresh folder for one test (root, or a user namespace
/// that allows it), unmounted when dropped; `None` where mounting is not allowed.
struct SmallDisk {
    dir: tempfile::TempDir,
}

impl SmallDisk {
    fn mount(bytes: u64) -> Option<SmallDisk> {
        let dir = tempfile::tempdir().ok()?;
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={bytes}"), "tmpfs"])
            .arg(dir.path())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then_some(SmallDisk { dir })
    }

    /// Fill what is left of the disk with a file of zeros.
    fn fill(&self) -> std::path::PathBuf {
        use std::io::Write;
        let path = self.dir.path().join("ballast");
        let mut f = std::fs::File::create(&path).unwrap();
        let block = vec![0u8; 4096];
        while f.write_all(&block).is_ok() {}
        let _ = f.sync_all();
        path
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount")
            .arg("-l")
            .arg(self.dir.path())
            .status();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_that_fills_the_disk_fails_and_is_deleted_on_the_full_disk() {
    // Issue 32 §3: on a full filesystem the write-ahead log cannot grow, so neither the
    // filling job's end nor a deletion could be written (the job stayed `running`). On a
    // 24 MiB tmpfs where this test may mount one (else the --max-db-pages cap, which has
    // room for the log), a sweep fills the disk; its end is recorded in the room the disk
    // reserve gives back (store::reserve); then a file fills what is left, and the failed
    // job is still deleted.
    let http = reqwest::Client::new();
    let disk = SmallDisk::mount(24 << 20);
    let fallback = tempfile::tempdir().unwrap();
    let folder = disk.as_ref().map_or(fallback.path(), |d| d.dir.path());
    let db = format!("sqlite://{}/lab.db", folder.display());
    let cap: &[(&str, &str)] = if disk.is_some() {
        &[]
    } else {
        eprintln!("no tmpfs could be mounted: the --max-db-pages cap stands in for the full disk");
        &[("SHEARLAB_MAX_DB_PAGES", "400")]
    };
    let server = spawn_serve_env(&db, 3, cap);
    let base = server.base.clone();
    if disk.is_some() {
        // The reserve is there, whole, beside the database.
        let reserve = std::fs::metadata(folder.join("lab.db-reserve")).unwrap();
        assert_eq!(reserve.len(), 8 << 20);
    }
    let id = common::submit_to(&http, &base, &sweep(60, 8000)).await;
    let job = wait_for(&http, &base, &id).await;
    assert_eq!(job["status"], "failed", "{job}");
    assert_eq!(job["error"]["reason"], "store_error", "{job}");
    let message = job["error"]["message"].as_str().unwrap();
    assert!(message.contains("full"), "{message}");
    assert!(job["points"].as_i64().unwrap() < 60 * 8001, "{job}");
    let reserve_len = || std::fs::metadata(folder.join("lab.db-reserve")).map_or(0, |m| m.len());
    // The end was written in room the reserve gave back (in steps of 1 MiB).
    let spent = reserve_len();
    if disk.is_some() {
        assert!(spent < 8 << 20, "the reserve was not spent: {spent} bytes");
    }
    let ballast = disk.as_ref().map(SmallDisk::fill);
    let r = http
        .delete(format!("{base}/api/v1/jobs/{id}"))
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    assert_eq!(status, 204, "{}", r.text().await.unwrap());
    let r = http
        .get(format!("{base}/api/v1/jobs/{id}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 404);
    // Its pages are free for the next writes: with the file gone too, the store takes
    // writes again, the reserve is made again and a small job runs to the end.
    if let Some(path) = ballast {
        std::fs::remove_file(path).unwrap();
    }
    let mut recovered = false;
    for _ in 0..40 {
        if health(&http, &base).await == (200, "ok\n".to_string()) {
            recovered = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    assert!(recovered, "/healthz stayed 503 after the deletion");
    // The reserve is made again once writes work, as much as half the free space allows
    // (the database keeps its size: its freed pages are inside it).
    if disk.is_some() {
        let again = reserve_len();
        println!("disk reserve: {spent} bytes after the fill, {again} after the recovery");
        assert!(
            again > spent,
            "the reserve was not made again: {again} bytes"
        );
    }
    let small = common::submit_to(&http, &base, &sweep(2, 50)).await;
    assert_eq!(wait_for(&http, &base, &small).await["status"], "succeeded");
    kill(server);
}
