//! The store's job lifecycle against its own rules: checkpoints exist only while a job can
//! still be resumed, whichever path ends it (worker finish, cancel while queued, the lease
//! reaper turning a pending cancel into `cancelled`, a release with a pending cancel).

use shearlab::store::{JobStatus, NewJob, Store};

async fn store() -> (tempfile::TempDir, Store) {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}/s.db", dir.path().display());
    let store = Store::open(&url).await.unwrap();
    (dir, store)
}

async fn job(store: &Store) -> String {
    let new = NewJob {
        kind: "dem".into(),
        spec_submitted: "{}".into(),
        spec_canonical: serde_json::json!({}),
        spec_hash: uuid::Uuid::new_v4().to_string(),
        phi: 0.4,
        label: None,
        tags: vec![],
        priority: 1,
        status: JobStatus::Queued,
        lab: "local".into(),
        estimate: None,
        token: None,
        estimated_points: 0,
        max_points: None,
    };
    store.insert_job(&new, None).await.unwrap().0.id
}

/// Claim the oldest job as `owner` with a lease of `lease_ms` and save a checkpoint for it.
async fn claim_and_checkpoint(store: &Store, owner: &str, lease_ms: i64) -> String {
    let claim = store
        .claim(owner, lease_ms, 1)
        .await
        .unwrap()
        .expect("a job");
    store
        .save_checkpoint(&claim.job.id, owner, "replica0/preshear", 0.5, b"state")
        .await
        .unwrap();
    assert_eq!(store.checkpoint_usage(&claim.job.id).await.unwrap().0, 1);
    claim.job.id
}

#[tokio::test]
async fn checkpoints_go_whichever_way_the_job_ends() {
    let (_dir, store) = store().await;

    // Released to the queue (a shutdown): kept, the next worker resumes from them …
    let a = job(&store).await;
    assert_eq!(claim_and_checkpoint(&store, "w1", 60_000).await, a);
    store.release(&a, "w1").await.unwrap();
    assert_eq!(store.job(&a).await.unwrap().status, JobStatus::Queued);
    assert_eq!(store.checkpoint_usage(&a).await.unwrap().0, 1);
    // … until it is cancelled while queued: nothing will resume it.
    store.request_cancel(&a).await.unwrap();
    assert_eq!(store.job(&a).await.unwrap().status, JobStatus::Cancelled);
    assert_eq!(store.checkpoint_usage(&a).await.unwrap().0, 0);

    // A cancel pending when the worker's lease runs out: the reaper cancels, checkpoints go.
    let b = job(&store).await;
    assert_eq!(claim_and_checkpoint(&store, "w2", 1).await, b);
    store.request_cancel(&b).await.unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    assert_eq!(store.requeue_expired().await.unwrap(), vec![b.clone()]);
    assert_eq!(store.job(&b).await.unwrap().status, JobStatus::Cancelled);
    assert_eq!(store.checkpoint_usage(&b).await.unwrap().0, 0);

    // A lease that runs out without a cancel: re-queued, checkpoints kept for the resume.
    let c = job(&store).await;
    assert_eq!(claim_and_checkpoint(&store, "w3", 1).await, c);
    tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    assert_eq!(store.requeue_expired().await.unwrap(), vec![c.clone()]);
    assert_eq!(store.job(&c).await.unwrap().status, JobStatus::Queued);
    assert_eq!(store.checkpoint_usage(&c).await.unwrap().0, 1);
    // Its next worker finishes it: gone.
    assert_eq!(
        store.claim("w4", 60_000, 1).await.unwrap().unwrap().job.id,
        c
    );
    assert!(
        store
            .finish(&c, "w4", JobStatus::Succeeded, None, &[], None)
            .await
            .unwrap()
    );
    assert_eq!(store.checkpoint_usage(&c).await.unwrap().0, 0);

    // Released while a cancel is pending: cancelled, gone.
    let d = job(&store).await;
    assert_eq!(claim_and_checkpoint(&store, "w5", 60_000).await, d);
    store.request_cancel(&d).await.unwrap();
    store.release(&d, "w5").await.unwrap();
    assert_eq!(store.job(&d).await.unwrap().status, JobStatus::Cancelled);
    assert_eq!(store.checkpoint_usage(&d).await.unwrap().0, 0);
}
