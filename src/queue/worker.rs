//! One worker: claim, run the engine off the runtime, store and broadcast its points, keep
//! the lease alive, honour cancellation and shutdown, record the outcome.

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use tokio::sync::mpsc;
use tracing::{Instrument, error, info, info_span, warn};

use super::{Shared, raised};
use crate::engine::{self, Report, Sink};
use crate::job;
use crate::series::Point;
use crate::store::{Failure, FailureReason, JobRecord, JobStatus, RunOutcome};

/// Pauses between the tries of a batch of points the store refused (a full disk): about
/// 15 s in all, with the lease renewed between tries; then the job fails (`store_error`).
/// Contention (another writer holds the lock) is waited out without a limit.
const STORE_RETRIES: [Duration; 5] = [
    Duration::from_millis(250),
    Duration::from_millis(750),
    Duration::from_secs(2),
    Duration::from_secs(4),
    Duration::from_secs(8),
];

/// Longest pause between tries of recording a job's end while the store refuses writes.
const FINISH_RETRY_MAX: Duration = Duration::from_secs(5);

/// How often an idle worker looks for work even without a wake-up.
const POLL: Duration = Duration::from_millis(500);

enum Message {
    Points(Vec<Point>),
    Progress(f64),
    /// Progress with its detail (JSON text).
    Detail(f64, String),
    Checkpoint {
        track: String,
        strain: f64,
        data: Vec<u8>,
    },
    /// The finished preshear as a series (η12 against strain, η12_SS and its window).
    Preshear(Box<crate::dem::job::PreshearSeries>),
    /// A finished preshear state to keep for the lab's later jobs.
    PreshearState {
        replica: u32,
        state_hash: String,
        steps: u64,
        data: Vec<u8>,
    },
}

/// The engine's sink inside the blocking task: forwards batches over a bounded channel (so
/// the engine waits for the store, not for clients) and stops when asked.
struct ChannelSink {
    tx: mpsc::Sender<Message>,
    stop: Arc<AtomicBool>,
}

impl Sink for ChannelSink {
    fn points(&mut self, batch: &[Point]) -> ControlFlow<()> {
        if self.stop.load(Ordering::Relaxed) {
            return ControlFlow::Break(());
        }
        match self.tx.blocking_send(Message::Points(batch.to_vec())) {
            Ok(()) => ControlFlow::Continue(()),
            Err(_) => ControlFlow::Break(()),
        }
    }

    fn progress(&mut self, fraction: f64) -> ControlFlow<()> {
        if self.stop.load(Ordering::Relaxed) {
            return ControlFlow::Break(());
        }
        let _ = self.tx.try_send(Message::Progress(fraction));
        ControlFlow::Continue(())
    }

    fn progress_detail(&mut self, fraction: f64, detail: serde_json::Value) -> ControlFlow<()> {
        if self.stop.load(Ordering::Relaxed) {
            return ControlFlow::Break(());
        }
        let _ = self
            .tx
            .try_send(Message::Detail(fraction, detail.to_string()));
        ControlFlow::Continue(())
    }

    fn checkpoint(&mut self, track: &str, strain: f64, data: Vec<u8>) {
        // Waits for the store like points do: a checkpoint is not dropped under load.
        let _ = self.tx.blocking_send(Message::Checkpoint {
            track: track.to_string(),
            strain,
            data,
        });
    }

    fn preshear(&mut self, series: &crate::dem::job::PreshearSeries) {
        let _ = self
            .tx
            .blocking_send(Message::Preshear(Box::new(series.clone())));
    }

    fn preshear_state(&mut self, replica: u32, state_hash: &str, steps: u64, data: Vec<u8>) {
        let _ = self.tx.blocking_send(Message::PreshearState {
            replica,
            state_hash: state_hash.to_string(),
            steps,
            data,
        });
    }
}

pub(super) async fn reap(shared: Arc<Shared>) {
    let mut stopping = shared.stopping.clone();
    let period = shared.config.lease / 2;
    loop {
        match shared.store.requeue_expired().await {
            Ok(ids) if ids.is_empty() => {}
            Ok(ids) => {
                info!(jobs = ids.len(), "re-queued jobs whose lease expired");
                for id in &ids {
                    publish(&shared, id).await;
                }
                shared.wake.notify_waiters();
            }
            Err(e) => error!(error = %e, "lease reaper failed"),
        }
        // The disk reserve spent on a full disk is made again once the store has room.
        shared.store.keep_disk_reserve().await;
        tokio::select! {
            _ = tokio::time::sleep(period) => {}
            _ = raised(&mut stopping) => return,
        }
    }
}

pub(super) async fn work(shared: Arc<Shared>, name: String, max_priority: i64) {
    let mut stopping = shared.stopping.clone();
    let lease_ms = shared.config.lease.as_millis() as i64;
    loop {
        if *stopping.borrow() {
            return;
        }
        match shared
            .store
            .claim(&shared.owner, lease_ms, max_priority)
            .await
        {
            Ok(Some(claim)) => {
                let span =
                    info_span!("job", id = %claim.job.id, kind = %claim.job.kind, worker = %name);
                run(&shared, claim).instrument(span).await;
            }
            Ok(None) => {
                tokio::select! {
                    _ = shared.wake.notified() => {}
                    _ = tokio::time::sleep(POLL) => {}
                    _ = raised(&mut stopping) => return,
                }
            }
            Err(e) => {
                error!(error = %e, worker = %name, "claiming a job failed");
                tokio::time::sleep(POLL).await;
            }
        }
    }
}

enum Ending {
    /// The run ended by itself (or by cancellation).
    Finished,
    /// Shutdown: give the job back to the queue.
    Released,
    /// The lease was lost (another server re-queued the job): touch nothing.
    LeaseLost,
    /// Storing points failed, after retries.
    StoreFailed(String),
}

async fn run(shared: &Shared, claim: crate::store::Claim) {
    let job = claim.job;
    open_run(shared, &job).await;
    let planned = job::parse(&claim.spec)
        .map_err(|e| e.to_string())
        .and_then(|mut j| {
            // Checked at submission; again now (the directory or the file may have changed).
            crate::dem::initial::confine(&mut j, &shared.config.initial_states)
                .map(|()| j)
                .map_err(|e| format!("dem.initial: {e}"))
        });
    let planned = match planned {
        Ok(planned) => planned,
        Err(e) => {
            fail(shared, &job.id, Failure::new(FailureReason::Invalid, e)).await;
            return;
        }
    };
    let mut resume = checkpoints_to_resume(shared, &job.id).await;
    let made_by = stored_preshears(shared, &job, &planned, &mut resume).await;
    let stop = Arc::new(AtomicBool::new(false));
    shared.running_insert(&job.id, stop.clone());
    let dem_plan = planned.plan().dem().cloned();
    let (tx, rx) = mpsc::channel::<Message>(16);
    let sink_stop = stop.clone();
    let engine = tokio::task::spawn_blocking(move || {
        let halt = sink_stop.clone();
        let mut sink = ChannelSink {
            tx,
            stop: sink_stop,
        };
        // The engine looks at the flag inside its long phases too (a large packing, the
        // steps between two outputs): a cancel or a shutdown acts within about a step.
        engine::run_until(&planned, &mut sink, &resume, &halt)
    });
    let ending = Watch::new(shared, &job, &stop, dem_plan.as_ref())
        .follow(rx)
        .await;
    let mut result = engine.await;
    if let Ok(Ok(report)) = &mut result
        && let engine::Accuracy::Dem(a) = &mut report.accuracy
    {
        a.name_preshear_makers(|replica| made_by.get(&replica).cloned());
    }
    shared.running_remove(&job.id, &stop);
    let timing = match &result {
        Ok(Ok(report)) => Some((report.timing.wall_s, report.timing.cpu_s)),
        _ => None,
    };
    let early_outcome = match &ending {
        Ending::Finished => None,
        Ending::Released => Some(RunOutcome::Released),
        Ending::LeaseLost => Some(RunOutcome::LeaseLost),
        Ending::StoreFailed(_) => Some(RunOutcome::StoreFailed),
    };
    settle(shared, &job, ending, result).await;
    close_run(shared, &job, early_outcome, timing).await;
}

/// Record that a run started (its provenance) and tell the listeners.
pub(crate) async fn open_run(shared: &Shared, job: &JobRecord) {
    info!(attempt = job.attempts, "job started");
    if let Err(e) = shared
        .store
        .start_run(&job.id, job.attempts, &shared.owner)
        .await
    {
        warn!(error = %e, "recording the run's provenance failed");
    }
    shared.hub.publish_status(job);
}

/// The checkpoints a job that ran before (crash, shutdown, lost lease) resumes from.
async fn checkpoints_to_resume(shared: &Shared, id: &str) -> HashMap<String, Vec<u8>> {
    let resume = match shared.store.checkpoints(id).await {
        Ok(c) => c,
        Err(e) => {
            warn!(error = %e, "reading checkpoints failed; starting from the beginning");
            Default::default()
        }
    };
    if !resume.is_empty() {
        info!(tracks = resume.len(), "resuming from checkpoints");
    }
    resume
}

/// The lab's stored preshear states this simulation can start from, added to `resume`
/// under their replicas' preshear tracks where the job has no checkpoint of its own; returns
/// which job made each (replica → job id), for `accuracy.reused`.
async fn stored_preshears(
    shared: &Shared,
    job: &JobRecord,
    planned: &job::Job,
    resume: &mut HashMap<String, Vec<u8>>,
) -> HashMap<u32, String> {
    let mut made_by = HashMap::new();
    let Some(plan) = planned.plan().dem() else {
        return made_by;
    };
    // A tolerance may run up to its maximum of replicas.
    let replicas = if plan.replicas.tolerance.is_some() {
        plan.replicas.max.max(plan.replicas.pilot())
    } else {
        plan.replicas.asked
    };
    for replica in 0..replicas {
        let track = job::Track::Preshear { replica }.name();
        let Some(hash) = plan.preshear_state_hash(replica) else {
            return made_by;
        };
        if resume.contains_key(&track) {
            continue;
        }
        match shared.store.take_preshear_state(&job.lab, &hash).await {
            Ok(Some((data, maker))) => {
                resume.insert(track, data);
                made_by.insert(replica, maker);
            }
            Ok(None) => {}
            Err(e) => warn!(error = %e, "reading stored preshear states failed; computing"),
        }
    }
    if !made_by.is_empty() {
        info!(
            replicas = made_by.len(),
            "starting from stored preshear states"
        );
    }
    made_by
}

/// Keep replica `replica`'s finished preshear state (its last checkpoint, `data`) in the
/// job's lab for later jobs with the same preshear, within the lab's limits; the local
/// workers and the Slurm executor both keep theirs here. Losing one costs only a
/// recomputation later: a failure is logged, not raised.
pub(crate) async fn keep_preshear_state(
    shared: &Shared,
    job: &JobRecord,
    plan: &job::plan::DemPlan,
    replica: u32,
    state_hash: &str,
    steps: u64,
    data: &[u8],
) {
    let state = crate::store::NewPreshearState {
        lab: &job.lab,
        state_hash,
        made_by_job: &job.id,
        phi: plan.phi,
        preshear_strain: plan.preshear_strain,
        seed: match plan.packing {
            job::plan::Packing::Generated { seed, .. } => Some(seed),
            job::plan::Packing::File(_) => None,
        },
        replica,
        steps,
        particles: crate::dem::job::checkpoint_particles(data).unwrap_or(0),
        data,
    };
    if let Err(e) = shared.store.put_preshear_state(&state).await {
        warn!(error = %e, replica, "keeping the preshear state failed");
    }
}

/// A running job seen from the runtime: stores what the engine sends, keeps the lease,
/// and decides how the run ends.
struct Watch<'a> {
    shared: &'a Shared,
    job: &'a JobRecord,
    stop: &'a AtomicBool,
    progress: f64,
    /// The progress last announced on the events stream.
    announced: f64,
    /// The latest detail beside the fraction (JSON), and whether it is stored yet.
    detail: Option<(String, bool)>,
    /// Points stored so far.
    stored: i64,
    ending: Ending,
    /// A simulation's plan (what a kept preshear state is recorded with).
    plan: Option<&'a job::plan::DemPlan>,
}

impl<'a> Watch<'a> {
    fn new(
        shared: &'a Shared,
        job: &'a JobRecord,
        stop: &'a AtomicBool,
        plan: Option<&'a job::plan::DemPlan>,
    ) -> Self {
        Watch {
            plan,
            shared,
            job,
            stop,
            progress: 0.0,
            announced: -1.0,
            detail: None,
            stored: job.points,
            ending: Ending::Finished,
        }
    }

    /// Follow the engine until its channel closes, beating the lease meanwhile.
    async fn follow(mut self, mut rx: mpsc::Receiver<Message>) -> Ending {
        let mut heartbeat = tokio::time::interval(self.shared.config.lease / 3);
        let mut releasing = self.shared.releasing.clone();
        loop {
            tokio::select! {
                msg = rx.recv() => match msg {
                    Some(Message::Points(batch)) => self.store_points(batch).await,
                    Some(Message::Progress(p)) => self.progress = p,
                    Some(Message::Detail(p, detail)) => {
                        self.progress = p;
                        self.detail = Some((detail, false));
                    }
                    Some(Message::Checkpoint { track, strain, data }) => {
                        self.save_checkpoint(&track, strain, &data).await
                    }
                    Some(Message::Preshear(series)) => self.save_preshear(&series).await,
                    Some(Message::PreshearState { replica, state_hash, steps, data }) => {
                        self.keep_preshear(replica, &state_hash, steps, &data).await
                    }
                    None => break,
                },
                _ = heartbeat.tick() => self.beat().await,
                _ = raised(&mut releasing), if matches!(self.ending, Ending::Finished) => {
                    self.stop_with(Ending::Released);
                }
            }
        }
        // The last detail is kept even when the run ended between two heartbeats.
        if let Some((text, false)) = &self.detail
            && let Err(e) = self
                .shared
                .store
                .set_progress_detail(&self.job.id, &self.shared.owner, text)
                .await
        {
            warn!(error = %e, "recording the progress detail failed");
        }
        self.ending
    }

    /// Stop the engine; the run ends this way.
    fn stop_with(&mut self, ending: Ending) {
        self.stop.store(true, Ordering::Relaxed);
        self.ending = ending;
    }

    /// Whether what the engine sends is still stored (after a failure nothing more is: the
    /// series must have no hole).
    fn storing(&self) -> bool {
        matches!(self.ending, Ending::Finished | Ending::Released)
    }

    /// Store a batch of points and broadcast it.
    async fn store_points(&mut self, batch: Vec<Point>) {
        if !self.storing() {
            return;
        }
        let (shared, id) = (self.shared, &self.job.id);
        let mut pauses = STORE_RETRIES.iter();
        let mut tries = 0;
        loop {
            tries += 1;
            match shared.store.insert_points(id, &shared.owner, &batch).await {
                Ok(new) => {
                    shared.store.note_write_succeeded();
                    self.stored += new as i64;
                    shared
                        .hub
                        .publish_points(id, Arc::new(super::LiveBatch::new(batch)));
                    return;
                }
                Err(crate::store::StoreError::Conflict(_)) => {
                    warn!("lease lost; stopping");
                    self.stop_with(Ending::LeaseLost);
                    return;
                }
                Err(e) => {
                    shared
                        .store
                        .note_write_failed(&format!("storing points of job {id}"), &e);
                    let pause = if e.is_busy() {
                        Some(&STORE_RETRIES[0])
                    } else {
                        pauses.next()
                    };
                    let Some(pause) = pause else {
                        let first = batch.first().map_or(0, |p| p.seq);
                        self.stop_with(Ending::StoreFailed(format!(
                            "storing points from seq {first} failed {tries} times over {:.0} s:                              {e}; the {} points before them are stored",
                            STORE_RETRIES.iter().map(Duration::as_secs_f64).sum::<f64>(),
                            self.stored
                        )));
                        return;
                    };
                    warn!(error = %e, tries, "storing points failed; trying again");
                    tokio::time::sleep(*pause).await;
                    // Keep the lease (and see a cancel) while waiting for the store.
                    self.beat().await;
                    if !self.storing() {
                        return;
                    }
                }
            }
        }
    }

    /// Keep a finished preshear state for the lab's later jobs (losing one costs only a
    /// recomputation later).
    async fn keep_preshear(&self, replica: u32, state_hash: &str, steps: u64, data: &[u8]) {
        if let Some(plan) = self.plan {
            keep_preshear_state(
                self.shared,
                self.job,
                plan,
                replica,
                state_hash,
                steps,
                data,
            )
            .await;
        }
    }

    /// Keep the finished preshear's series (served at `…/preshear`) and tell the job's
    /// listeners, whose charts switch to η/η12_SS from here. Losing it loses a view, not
    /// data: a failure is only logged.
    async fn save_preshear(&mut self, series: &crate::dem::job::PreshearSeries) {
        if !self.storing() {
            return;
        }
        let (shared, id) = (self.shared, &self.job.id);
        match shared.store.save_preshear_series(id, series).await {
            Ok(()) => publish(shared, id).await,
            Err(e) => warn!(error = %e, "storing the preshear series failed"),
        }
    }

    /// Save a track's checkpoint.
    async fn save_checkpoint(&mut self, track: &str, strain: f64, data: &[u8]) {
        if !self.storing() {
            return;
        }
        let (shared, id) = (self.shared, &self.job.id);
        match shared
            .store
            .save_checkpoint(id, &shared.owner, track, strain, data)
            .await
        {
            Ok(()) => {}
            Err(crate::store::StoreError::Conflict(_)) => {
                warn!("lease lost; stopping");
                self.stop_with(Ending::LeaseLost);
            }
            // A missing checkpoint costs recomputation after a crash, not data.
            Err(e) => warn!(error = %e, track, "saving a checkpoint failed"),
        }
    }

    /// Renew the lease, see a cancellation, announce progress.
    async fn beat(&mut self) {
        let (shared, job) = (self.shared, self.job);
        let lease_ms = shared.config.lease.as_millis() as i64;
        match shared
            .store
            .heartbeat(&job.id, &shared.owner, lease_ms, self.progress)
            .await
        {
            Ok(Some(JobStatus::CancelRequested)) => self.stop.store(true, Ordering::Relaxed),
            Ok(Some(status)) if self.detail.as_ref().is_some_and(|d| !d.1) => {
                // A new detail: stored once per heartbeat, and announced with it.
                let Some((text, stored)) = &mut self.detail else {
                    return;
                };
                if let Err(e) = shared
                    .store
                    .set_progress_detail(&job.id, &shared.owner, text)
                    .await
                {
                    warn!(error = %e, "recording the progress detail failed");
                }
                *stored = true;
                self.announced = self.announced.max(self.progress);
                let mut event = super::JobEvent::from(job);
                event.status = status;
                event.progress = self.progress;
                event.points = self.stored;
                event.progress_detail = serde_json::from_str(text).ok();
                shared.hub.publish_progress(event);
            }
            // Listeners of the events stream (the dashboard's jobs list) see progress
            // move, once per heartbeat, when it moved.
            Ok(Some(status)) if self.progress > self.announced => {
                self.announced = self.progress;
                let mut event = super::JobEvent::from(job);
                event.status = status;
                event.progress = self.progress;
                event.points = self.stored;
                shared.hub.publish_progress(event);
            }
            Ok(Some(_)) => {}
            Ok(None) => {
                warn!("lease lost; stopping");
                self.stop_with(Ending::LeaseLost);
            }
            Err(e) => warn!(error = %e, "heartbeat failed"),
        }
    }
}

/// Give the job back, fail it, or record its report, as the run ended.
async fn settle(
    shared: &Shared,
    job: &JobRecord,
    ending: Ending,
    result: Result<Result<Report, engine::EngineError>, tokio::task::JoinError>,
) {
    match ending {
        Ending::LeaseLost => {}
        Ending::Released => {
            info!("released to the queue at shutdown");
            release(shared, &job.id).await;
        }
        Ending::StoreFailed(message) => {
            // The store refused the points through every retry: the job fails (recorded
            // once the store takes writes again, see `finish`), never left running.
            error!(error = %message, "storing points failed; the job fails");
            fail(
                shared,
                &job.id,
                Failure::new(FailureReason::StoreError, message),
            )
            .await;
        }
        Ending::Finished => match result {
            Ok(Ok(report)) => record_report(shared, &job.id, &report).await,
            Ok(Err(e)) => fail(shared, &job.id, engine_failure(&e)).await,
            Err(e) => {
                let message = format!("the engine task failed: {e}");
                fail(
                    shared,
                    &job.id,
                    Failure::new(FailureReason::Internal, message),
                )
                .await;
            }
        },
    }
}

/// Record how the run ended (the job's status when it ended by itself) and its timing.
pub(crate) async fn close_run(
    shared: &Shared,
    job: &JobRecord,
    early_outcome: Option<RunOutcome>,
    timing: Option<(f64, f64)>,
) {
    let outcome = match early_outcome {
        Some(o) => o,
        None => match shared.store.job(&job.id).await {
            Ok(j) => RunOutcome::Ended(j.status),
            Err(_) => RunOutcome::Unknown,
        },
    };
    if let Err(e) = shared
        .store
        .end_run(&job.id, job.attempts, outcome, timing)
        .await
    {
        warn!(error = %e, "recording the run's end failed");
    }
}

pub(crate) async fn record_report(shared: &Shared, id: &str, report: &Report) {
    let timing = Some((report.timing.wall_s, report.timing.cpu_s));
    if report.stopped {
        finish(shared, id, JobStatus::Cancelled, None, &[], timing).await;
        return;
    }
    let mut jammed: Vec<serde_json::Value> = report
        .jammed()
        .map(|(theta, jam)| {
            serde_json::json!({"theta_deg": theta, "strain": jam.strain, "phase": jam.phase})
        })
        .collect();
    // A program job's jams name the program and the segment (docs/programs.md).
    jammed.extend(report.programs.iter().filter_map(|p| {
        let jam = p.jam?;
        Some(
            serde_json::json!({"program": p.program, "segment": jam.segment,
            "segment_strain": jam.segment_strain, "strain": jam.strain, "phase": jam.phase}),
        )
    }));
    let to_json = |v: serde_json::Result<serde_json::Value>| v.unwrap_or(serde_json::Value::Null);
    let mut summary = match &report.program_summary {
        // A program job's features, per program and segment.
        Some(programs) => serde_json::json!({ "programs": programs }),
        None => to_json(serde_json::to_value(&report.summary)),
    };
    if let (Some(parts), Some(map)) = (report.eta12_ss_parts, summary.as_object_mut()) {
        map.insert(
            "eta12_ss_parts".into(),
            to_json(serde_json::to_value(parts)),
        );
    }
    let saved = shared
        .store
        .save_summary(
            id,
            &summary,
            &to_json(serde_json::to_value(&report.accuracy)),
            &to_json(serde_json::to_value(report.timing)),
        )
        .await;
    if let Err(e) = saved {
        shared
            .store
            .note_write_failed(&format!("storing the summary of job {id}"), &e);
        let failure = Failure::new(
            FailureReason::StoreError,
            format!("storing the summary failed: {e}"),
        );
        finish(
            shared,
            id,
            JobStatus::Failed,
            Some(&failure),
            &jammed,
            timing,
        )
        .await;
        return;
    }
    let all_jammed = !report.angles.is_empty() && report.angles.iter().all(|a| a.jam.is_some());
    let all_programs_jammed =
        !report.programs.is_empty() && report.programs.iter().all(|p| p.jam.is_some());
    if all_jammed || all_programs_jammed {
        let (count, what) = if all_jammed {
            (report.angles.len(), "angle")
        } else {
            (report.programs.len(), "program")
        };
        let failure = Failure::new(
            FailureReason::Jammed,
            format!("every {what} jammed ({count} {what}s); points before each jam are stored"),
        );
        finish(
            shared,
            id,
            JobStatus::Failed,
            Some(&failure),
            &jammed,
            timing,
        )
        .await;
    } else {
        finish(shared, id, JobStatus::Succeeded, None, &jammed, timing).await;
    }
}

/// Give a job back to the queue (its stored points stay) and announce it.
pub(crate) async fn release(shared: &Shared, id: &str) {
    if let Err(e) = shared.store.release(id, &shared.owner).await {
        error!(error = %e, "releasing the job failed");
    }
    publish(shared, id).await;
}

/// Record a failure without series-level details (no jammed angles, no timing).
pub(crate) async fn fail(shared: &Shared, id: &str, failure: Failure) {
    finish(shared, id, JobStatus::Failed, Some(&failure), &[], None).await;
}

/// How an engine error is recorded: its class, and its message (which says where).
fn engine_failure(e: &engine::EngineError) -> Failure {
    let reason = match e {
        // Never queued (an experiment awaits its data); if it were, the engine refuses it.
        engine::EngineError::NoEngine
        | engine::EngineError::Model(_)
        | engine::EngineError::Dem(_)
        | engine::EngineError::Fit(_) => FailureReason::EngineError,
    };
    Failure::new(reason, e.to_string())
}
pub(crate) async fn finish(
    shared: &Shared,
    id: &str,
    status: JobStatus,
    failure: Option<&Failure>,
    jammed: &[serde_json::Value],
    timing: Option<(f64, f64)>,
) {
    // A job's end is retried until the store takes it (a full disk freed, the cap raised):
    // a job is never left `running` by a failed write. The lease is renewed meanwhile.
    let mut pause = Duration::from_millis(250);
    loop {
        match shared
            .store
            .finish(id, &shared.owner, status, failure, jammed, timing)
            .await
        {
            Ok(true) => info!(status = status.as_str(), "job finished"),
            Ok(false) => warn!("job finished after its lease was lost; result not recorded"),
            Err(e) => {
                shared
                    .store
                    .note_write_failed(&format!("recording the end of job {id}"), &e);
                if *shared.stopping.borrow() {
                    // Shutting down: the lease expires and a later server runs it again.
                    error!(error = %e, "recording the job's end failed at shutdown");
                } else {
                    error!(error = %e, "recording the job's end failed; trying again");
                    tokio::time::sleep(pause).await;
                    pause = (pause * 2).min(FINISH_RETRY_MAX);
                    let lease_ms = shared.config.lease.as_millis() as i64;
                    let _ = shared
                        .store
                        .heartbeat(id, &shared.owner, lease_ms, 0.0)
                        .await;
                    continue;
                }
            }
        }
        break;
    }
    publish(shared, id).await;
}

pub(crate) async fn publish(shared: &Shared, id: &str) {
    if let Ok(job) = shared.store.job(id).await {
        shared.hub.publish_status(&job);
    }
}
