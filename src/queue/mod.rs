//! The job queue and its worker pool.
//!
//! Jobs are claimed from the store with a lease that a heartbeat extends; a reaper re-queues
//! jobs whose lease expired (their server died), at start and periodically, and the attempt
//! is counted. The engine runs on tokio's blocking pool, never on the async runtime; its
//! points reach the store (one transaction per batch) and the live hub through a bounded
//! channel. Cheap jobs (an expected wall time of at most `job::cost::FAST_LANE_MAX_S`,
//! whatever their kind) have a worker of their own, the fast lane, so they never wait
//! behind long ones; general workers take any job, by lab in turn and, within a lab,
//! cheapest estimate first (`Store::claim`). With the Slurm executor
//! ([`executor`]) simulations large enough go to a lane of their own, driven by
//! `executor::slurm`, which holds their lease the same way while Slurm runs them.

pub mod executor;
pub mod hub;
mod worker;

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::{Notify, watch};
use tokio::task::JoinSet;

use crate::store::Store;
pub use hub::{Hub, JobEvent, LiveBatch, LiveEvent, points_message};

/// Priority of cheap jobs (short estimates): the fast lane takes only these.
pub const PRIORITY_CHEAP: i64 = 0;
/// Priority of the other local jobs.
pub const PRIORITY_EXPENSIVE: i64 = 1;

#[derive(Debug, Clone)]
pub struct QueueConfig {
    /// General workers (the fast lane comes on top).
    pub workers: usize,
    /// Lease length; the heartbeat renews it every third of it.
    pub lease: Duration,
    /// How long a shutdown waits for running jobs before releasing them to the queue.
    pub grace: Duration,
    /// Where simulations run (this pool, or a Slurm cluster).
    pub executor: executor::Executor,
    /// Which `dem.initial` files a job may read (checked again when it runs).
    pub initial_states: crate::dem::initial::InitialStates,
}

impl Default for QueueConfig {
    fn default() -> Self {
        QueueConfig {
            workers: std::thread::available_parallelism().map_or(1, |n| n.get()),
            lease: Duration::from_secs(15),
            grace: Duration::from_secs(10),
            executor: executor::Executor::Local,
            initial_states: Default::default(),
        }
    }
}

/// Shared by the workers.
pub(crate) struct Shared {
    pub store: Store,
    pub hub: Arc<Hub>,
    pub config: QueueConfig,
    /// Lease owner of this server process.
    pub owner: String,
    pub wake: Notify,
    /// `true` once shutdown started: stop claiming.
    pub stopping: watch::Receiver<bool>,
    /// `true` once the grace period is over: release what still runs.
    pub releasing: watch::Receiver<bool>,
    /// Raised to stop claiming (shutdown).
    stop: watch::Sender<bool>,
    /// Stop flags of the jobs running in this process, so a cancel takes effect at the next
    /// batch instead of the next heartbeat.
    running: Mutex<HashMap<String, Arc<AtomicBool>>>,
}

impl Shared {
    pub(crate) fn running_insert(&self, id: &str, stop: Arc<AtomicBool>) {
        let mut running = self.running.lock().unwrap_or_else(|p| p.into_inner());
        running.insert(id.to_string(), stop);
    }

    /// Forget a run's stop flag, unless a newer run of the same job replaced it.
    pub(crate) fn running_remove(&self, id: &str, stop: &Arc<AtomicBool>) {
        let mut running = self.running.lock().unwrap_or_else(|p| p.into_inner());
        if running.get(id).is_some_and(|s| Arc::ptr_eq(s, stop)) {
            running.remove(id);
        }
    }
}

/// What request handlers need of the queue.
#[derive(Clone)]
pub struct QueueHandle {
    shared: Arc<Shared>,
}

impl QueueHandle {
    /// A job was queued: wake an idle worker now instead of at its next poll.
    pub fn notify(&self) {
        self.shared.wake.notify_waiters();
    }

    /// Stop a job running in this process at its next batch (the store already says
    /// `cancel_requested`; other processes notice at their heartbeat).
    pub fn cancel_local(&self, id: &str) {
        let running = self
            .shared
            .running
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        if let Some(stop) = running.get(id) {
            stop.store(true, Ordering::Relaxed);
        }
    }

    /// The lane (priority) a new job is stored with: which executor will take it, from its
    /// expected wall time where the kind does not decide ([`executor::Executor::priority`]).
    pub fn priority(&self, job: &crate::job::Job, estimate: &crate::job::cost::Estimate) -> i64 {
        self.shared
            .config
            .executor
            .priority(job, estimate.expected.wall_s)
    }

    /// A deleted job's files outside the store (its folder in the Slurm executor's `DIR`).
    pub fn remove_files(&self, id: &str) {
        if let Some(c) = self.shared.config.executor.slurm() {
            let dir = crate::cluster::layout::job_dir(&c.dir, id);
            match std::fs::remove_dir_all(&dir) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => {
                    tracing::warn!(error = %e, dir = %dir.display(), "removing a deleted job's files failed")
                }
            }
        }
    }

    pub fn workers(&self) -> usize {
        self.shared.config.workers + 1
    }

    /// Where a job would run, for its cost estimate (`job::cost`): this host's cores, the
    /// general workers, and the cluster's task shape if the executor is Slurm.
    pub fn machine(&self) -> crate::job::cost::Machine {
        crate::job::cost::Machine {
            cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
            workers: self.shared.config.workers.max(1),
            cluster: self
                .shared
                .config
                .executor
                .slurm()
                .map(|c| crate::job::cost::Cluster {
                    cpus_per_task: c.cpus_per_task,
                    array_parallelism: None,
                }),
        }
    }

    /// Stop claiming new jobs (the start of a shutdown; running jobs go on).
    pub fn stop_claiming(&self) {
        let _ = self.shared.stop.send(true);
        self.shared.wake.notify_waiters();
    }
}

/// A running pool.
pub struct Queue {
    shared: Arc<Shared>,
    tasks: JoinSet<()>,
    release: watch::Sender<bool>,
}

impl Queue {
    /// Start the fast lane, `config.workers` general workers and the lease reaper.
    pub fn start(store: Store, hub: Arc<Hub>, config: QueueConfig) -> Queue {
        let (stop, stopping) = watch::channel(false);
        let (release, releasing) = watch::channel(false);
        let shared = Arc::new(Shared {
            store,
            hub,
            owner: format!("{}-{}", crate::provenance::host(), uuid::Uuid::new_v4()),
            config,
            wake: Notify::new(),
            stopping,
            releasing,
            running: Mutex::new(HashMap::new()),
            stop,
        });
        let mut tasks = JoinSet::new();
        tasks.spawn(reroute(shared.clone()));
        if let Some(slurm) = shared.config.executor.slurm() {
            tasks.spawn(executor::slurm::dispatch(
                shared.clone(),
                Arc::new(slurm.clone()),
            ));
        }
        tasks.spawn(worker::reap(shared.clone()));
        tasks.spawn(worker::work(
            shared.clone(),
            "fast-lane".into(),
            PRIORITY_CHEAP,
        ));
        for k in 0..shared.config.workers.max(1) {
            tasks.spawn(worker::work(
                shared.clone(),
                format!("worker-{k}"),
                PRIORITY_EXPENSIVE,
            ));
        }
        Queue {
            shared,
            tasks,
            release,
        }
    }

    pub fn handle(&self) -> QueueHandle {
        QueueHandle {
            shared: self.shared.clone(),
        }
    }

    /// Stop claiming, let running jobs finish for the grace period, then release the rest
    /// back to the queue (their stored points stay); returns when every worker is done.
    pub async fn shutdown(mut self) {
        let _ = self.shared.stop.send(true);
        self.shared.wake.notify_waiters();
        let grace = self.shared.config.grace;
        let drained = tokio::time::timeout(grace, async {
            while self.tasks.join_next().await.is_some() {}
        })
        .await;
        if drained.is_err() {
            let _ = self.release.send(true);
            while self.tasks.join_next().await.is_some() {}
        }
    }
}

/// Put queued simulations in the lane this server's executor gives them (a restart may have
/// changed the executor or its threshold). A job that already has Slurm tasks stays in the
/// cluster lane: its results are in the shared folder.
async fn reroute(shared: Arc<Shared>) {
    let queued = match shared.store.queued_specs("dem").await {
        Ok(q) => q,
        Err(e) => {
            tracing::error!(error = %e, "reading the queued simulations failed");
            return;
        }
    };
    let mut moved = 0;
    for (id, spec, priority, expected_wall_s) in queued {
        let Ok(job) = crate::job::parse(&spec) else {
            continue;
        };
        let lane = shared.config.executor.priority(&job, expected_wall_s);
        if lane == priority {
            continue;
        }
        if priority == executor::PRIORITY_CLUSTER
            && shared
                .store
                .slurm_tasks(&id)
                .await
                .is_ok_and(|t| !t.is_empty())
        {
            tracing::warn!(job = %id, "a job with Slurm tasks waits for a server with --executor slurm");
            continue;
        }
        if shared.store.set_queued_priority(&id, lane).await.is_ok() {
            moved += 1;
        }
    }
    if moved > 0 {
        tracing::info!(
            jobs = moved,
            "re-routed queued simulations to this server's executor"
        );
        shared.wake.notify_waiters();
    }
}

/// Resolves once the flag is (or already was) raised. (The guard `wait_for` returns is not
/// `Send`; dropping it here keeps callers' futures `Send`.)
pub async fn raised(flag: &mut watch::Receiver<bool>) {
    let _ = flag.wait_for(|raised| *raised).await.map(|_| ());
}
