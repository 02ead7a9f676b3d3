//! Live fan-out: points of running jobs and job status changes, from the workers to any
//! number of WebSocket/SSE clients. Channels are bounded; a client that falls behind misses
//! messages (it is told, and catches up from the store by sequence number), so no client can
//! slow a worker.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use serde::Serialize;
use tokio::sync::broadcast;
use utoipa::ToSchema;

use crate::series::Point;
use crate::store::{JobRecord, JobStatus};

/// Batches buffered per job before slow subscribers lag.
const JOB_CAPACITY: usize = 256;
/// Status events buffered before slow subscribers lag.
const EVENT_CAPACITY: usize = 1024;

/// A batch of newly stored points, with its WebSocket message serialised once for all
/// subscribers (the first one to need it renders it).
#[derive(Debug)]
pub struct LiveBatch {
    pub points: Vec<Point>,
    message: std::sync::OnceLock<Arc<str>>,
}

impl LiveBatch {
    pub fn new(points: Vec<Point>) -> LiveBatch {
        LiveBatch {
            points,
            message: std::sync::OnceLock::new(),
        }
    }

    /// `{"type": "points", "points": [...]}` for the whole batch.
    pub fn message(&self) -> Arc<str> {
        self.message
            .get_or_init(|| points_message(&self.points).into())
            .clone()
    }
}

/// The WebSocket message carrying `points`.
pub fn points_message(points: &[Point]) -> String {
    serde_json::json!({"type": "points", "points": points}).to_string()
}

/// What a job's live channel carries.
#[derive(Debug, Clone)]
pub enum LiveEvent {
    /// Newly stored points (already committed to the store).
    Points(Arc<LiveBatch>),
    /// The job reached a terminal status (or was re-queued); the channel ends after it.
    Status(Arc<JobRecord>),
}

/// A status change, as sent on `GET /api/v1/events`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct JobEvent {
    pub id: String,
    pub kind: String,
    pub status: JobStatus,
    pub progress: f64,
    pub points: i64,
    pub phi: f64,
    /// What the job reports beside its fraction (a fit's starts and best χ²/dof).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub progress_detail: Option<serde_json::Value>,
    /// The owning lab: events go to that lab's listeners only.
    #[serde(skip)]
    pub lab: String,
}

impl From<&JobRecord> for JobEvent {
    fn from(j: &JobRecord) -> Self {
        JobEvent {
            id: j.id.clone(),
            kind: j.kind.clone(),
            status: j.status,
            progress: j.progress,
            points: j.points,
            phi: j.phi,
            progress_detail: j.progress_detail.clone(),
            lab: j.lab.clone(),
        }
    }
}

/// One events channel per lab: a lab's listeners hear only its jobs, and a busy lab cannot
/// make another lab's listeners lag.
#[derive(Debug, Default)]
pub struct Hub {
    jobs: Mutex<HashMap<String, broadcast::Sender<LiveEvent>>>,
    events: Mutex<HashMap<String, broadcast::Sender<JobEvent>>>,
}

impl Hub {
    fn sender(&self, job_id: &str) -> broadcast::Sender<LiveEvent> {
        let mut jobs = self.jobs.lock().unwrap_or_else(|p| p.into_inner());
        jobs.entry(job_id.to_string())
            .or_insert_with(|| broadcast::channel(JOB_CAPACITY).0)
            .clone()
    }

    /// Subscribe to a job's live points (subscribe before replaying stored points, so that
    /// nothing falls between the two).
    pub fn subscribe(&self, job_id: &str) -> broadcast::Receiver<LiveEvent> {
        self.sender(job_id).subscribe()
    }

    /// Whether anyone listens to a job's live points now.
    pub fn watching(&self, job_id: &str) -> bool {
        let jobs = self.jobs.lock().unwrap_or_else(|p| p.into_inner());
        jobs.get(job_id).is_some_and(|tx| tx.receiver_count() > 0)
    }

    pub fn publish_points(&self, job_id: &str, batch: Arc<LiveBatch>) {
        let jobs = self.jobs.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(tx) = jobs.get(job_id) {
            // No receiver is fine: nobody is watching.
            let _ = tx.send(LiveEvent::Points(batch));
        }
    }

    /// Announce a status change; a terminal (or re-queued) status also closes the job's
    /// live channel.
    pub fn publish_status(&self, job: &JobRecord) {
        self.publish_progress(JobEvent::from(job));
        if job.status.is_terminal() || job.status == JobStatus::Queued {
            let mut jobs = self.jobs.lock().unwrap_or_else(|p| p.into_inner());
            if let Some(tx) = jobs.remove(&job.id) {
                let _ = tx.send(LiveEvent::Status(Arc::new(job.clone())));
            }
        }
    }

    /// Announce a running job's progress (no channel closes).
    pub fn publish_progress(&self, event: JobEvent) {
        let events = self.events.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(tx) = events.get(&event.lab) {
            // No receiver is fine: nobody of that lab is listening.
            let _ = tx.send(event);
        }
    }

    /// Drop a job's channel once nobody listens (a stream ended), so that streams of
    /// finished jobs leave nothing behind. A running job's next batch recreates nothing:
    /// points are only published to channels that exist.
    pub fn prune(&self, job_id: &str) {
        let mut jobs = self.jobs.lock().unwrap_or_else(|p| p.into_inner());
        if jobs.get(job_id).is_some_and(|tx| tx.receiver_count() == 0) {
            jobs.remove(job_id);
        }
    }

    /// Subscribe to the status changes of one lab's jobs.
    pub fn subscribe_events(&self, lab: &str) -> broadcast::Receiver<JobEvent> {
        let mut events = self.events.lock().unwrap_or_else(|p| p.into_inner());
        // Channels of labs whose listeners all left are dropped on the way.
        events.retain(|_, tx| tx.receiver_count() > 0);
        events
            .entry(lab.to_string())
            .or_insert_with(|| broadcast::channel(EVENT_CAPACITY).0)
            .subscribe()
    }
}
