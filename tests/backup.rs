//! `shearlab backup`: a consistent copy of a live database while a server writes to it.

mod common;

use std::process::Command;
use std::time::Duration;

use shearlab::store::Store;
use sqlx::Row;

fn backup(db: &str, to: &std::path::Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_shearlab"))
        .args(["backup", "--db", db, "--to"])
        .arg(to)
        .output()
        .unwrap()
}

/// (status, points counter, points rows) of every job in a backup.
async fn contents(path: &std::path::Path) -> Vec<(String, i64, i64)> {
    let store = Store::open_existing(&format!("sqlite://{}", path.display()))
        .await
        .unwrap();
    sqlx::query(
        "SELECT status, points, (SELECT COUNT(*) FROM points p WHERE p.job_id = j.id) AS rows \
         FROM jobs j ORDER BY num",
    )
    .fetch_all(store.pool())
    .await
    .unwrap()
    .iter()
    .map(|r| (r.get("status"), r.get("points"), r.get("rows")))
    .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_backup_taken_while_serving_is_consistent_and_never_overwrites() {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/lab.db", dir.path().display());
    let http = reqwest::Client::new();
    let mut server = common::spawn_serve(&db, 15);
    let spec = common::sweep(60, 3000);
    let id = common::submit_to(&http, &server.base, &spec).await;
    loop {
        let j = common::get_json(&http, format!("{}/api/v1/jobs/{id}", server.base)).await;
        if j["points"].as_i64().unwrap() > 0 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    // Mid-run: the copy is a snapshot in which the job's counter matches its rows.
    let during = dir.path().join("backups/during.db");
    let out = backup(&db, &during);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("integrity ok"));
    let snap = contents(&during).await;
    assert_eq!(snap.len(), 1);
    assert_eq!(
        snap[0].1, snap[0].2,
        "points counter and rows agree: {snap:?}"
    );
    // After the run: every point is in the copy.
    let job = common::wait_for(&http, &server.base, &id).await;
    assert_eq!(job["status"], "succeeded");
    let after = dir.path().join("backups/after.db");
    assert!(backup(&db, &after).status.success());
    assert_eq!(
        contents(&after).await,
        vec![("succeeded".to_string(), 60 * 3001, 60 * 3001)]
    );
    // A backup never overwrites: the existing file is left as it was.
    let before = std::fs::read(&during).unwrap();
    let again = backup(&db, &during);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("exists; a backup never overwrites"));
    assert_eq!(std::fs::read(&during).unwrap(), before);
    // A database that does not exist is an error, not a new empty one.
    let missing = format!("sqlite://{}/nope.db", dir.path().display());
    assert!(!backup(&missing, &dir.path().join("x.db")).status.success());
    assert!(!dir.path().join("nope.db").exists());
    server.child.kill().unwrap();
    server.child.wait().unwrap();
}
