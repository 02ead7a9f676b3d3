//! The Slurm executor: a simulation job becomes job arrays that follow its structure, and
//! their output flows back into the store and the live streams as if a local worker ran it.
//!
//! - **Submission.** The replicas' preshears are one array (task index = replica); each
//!   angle's branches are one array depending on it with `--dependency=aftercorr:`, so
//!   replica r's branches start as soon as replica r's preshear is done. Each task runs
//!   `shearlab track DIR/jobs/<id> --track preshear|angle<a> --replica $SLURM_ARRAY_TASK_ID`
//!   ([`crate::cluster::track`]). Every task is a row of `slurm_tasks`, written *before* its
//!   sbatch and given its Slurm id after; all tasks are named `shearlab-<job id>` and carry
//!   their submission as `--comment`, so a server that died between the two finds them in
//!   squeue instead of submitting twice.
//! - **State.** One `squeue --name` per poll (no accounting database needed). A task in the
//!   queue is `pending` or `running` (with its node); one that left it `completed` if its
//!   track wrote `done.json`, `failed` if it wrote `error.json` (a simulation error, the same
//!   on every attempt: the job fails), else `lost` (node failure, time limit, preemption,
//!   killed), and then resubmitted — it resumes from its own checkpoint — until
//!   `max_attempts` attempts of that track were lost. A branch left pending on a dependency
//!   that can never be satisfied (its preshear was lost) is cancelled and resubmitted after
//!   the preshear's new attempt (`superseded`, not counted).
//! - **Ingestion.** The points are made from the branches' samples with the engine's own
//!   [`ensemble_point`], in the engine's sequence order (angle-major, a point once every
//!   replica reached it), stored in batches keyed by sequence number (exactly once: the
//!   stored count is the cursor, also after a restart) and published on the hub.
//! - **Stored preshear states** (`job::reuse`, the lab's store). At the first submission a
//!   replica whose preshear state the lab keeps gets no preshear task: the state is written
//!   into the folder as that preshear's finished track (samples, checkpoint, `done.json`
//!   naming the job that made it) and its branches are submitted without a dependency. A
//!   preshear task that finishes has its state kept in the lab's store, as a local worker's.
//! - **End.** The summary, accuracy and η12_SS come from the engine itself run over the
//!   tracks' final checkpoints (nothing is recomputed: every track is restored at its end);
//!   its points are checked against those ingested, bit for bit.
//! - **Cancel** is `scancel` of every task of the job, then waiting until squeue lists none.
//!   **Restart**: the job's lease expires, it is re-queued in the cluster lane, claimed
//!   again, and its tasks are found in the store: ingestion goes on from the stored count.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use tokio::process::Command;
use tracing::{Instrument, error, info, info_span, warn};

use super::super::worker::{
    close_run, fail, finish, keep_preshear_state, open_run, publish, record_report, release,
};
use super::super::{LiveBatch, Shared, raised};
use super::{PRIORITY_CLUSTER, SlurmConfig};
use crate::cluster::layout::{
    INITIAL_STATE, SampleWriter, TrackDone, TrackFiles, job_dir, write_atomic,
};
use crate::dem::job::{Sample, TrackContext, ensemble_point};
use crate::engine::{self, Accuracy, Sink};
use crate::job::plan::{DemPlan, Track};
use crate::job::{self, Job};
use crate::series::Point;
use crate::store::{
    Claim, Failure, FailureReason, JobRecord, JobStatus, RunOutcome, SlurmTask, StoreError, now_ms,
};

/// How often the dispatcher looks for cluster jobs without a wake-up.
const DISPATCH_POLL: Duration = Duration::from_millis(500);

/// How long a cancel waits for Slurm to empty the queue of the job's tasks.
const CANCEL_WAIT: Duration = Duration::from_secs(120);

/// Claim cluster jobs as they come and drive each on a task of its own.
pub(crate) async fn dispatch(shared: Arc<Shared>, config: Arc<SlurmConfig>) {
    let mut stopping = shared.stopping.clone();
    let lease_ms = shared.config.lease.as_millis() as i64;
    let mut drives = tokio::task::JoinSet::new();
    loop {
        if *stopping.borrow() {
            break;
        }
        match shared
            .store
            .claim_between(&shared.owner, lease_ms, PRIORITY_CLUSTER, PRIORITY_CLUSTER)
            .await
        {
            Ok(Some(claim)) => {
                let span = info_span!("slurm", id = %claim.job.id);
                let (shared, config) = (shared.clone(), config.clone());
                drives.spawn(async move { drive(&shared, &config, claim).await }.instrument(span));
                continue;
            }
            Ok(None) => {}
            Err(e) => error!(error = %e, "claiming a cluster job failed"),
        }
        while drives.try_join_next().is_some() {}
        tokio::select! {
            _ = shared.wake.notified() => {}
            _ = tokio::time::sleep(DISPATCH_POLL) => {}
            _ = raised(&mut stopping) => break,
        }
    }
    while drives.join_next().await.is_some() {}
}

/// How a drive ended.
enum Ending {
    /// Finished, failed or cancelled: recorded.
    Settled,
    /// Shutdown: the job goes back to the queue; its tasks keep running in Slurm.
    Released,
    /// Another server holds the job now.
    LeaseLost,
}

/// One cluster job from claim to its end (or to this server's shutdown).
async fn drive(shared: &Shared, config: &SlurmConfig, claim: Claim) {
    let job = claim.job;
    open_run(shared, &job).await;
    let parsed = job::parse(&claim.spec)
        .map_err(|e| e.to_string())
        .and_then(|mut j| {
            crate::dem::initial::confine(&mut j, &shared.config.initial_states)
                .map(|()| j)
                .map_err(|e| format!("dem.initial: {e}"))
        });
    let parsed = match parsed {
        Ok(j) => j,
        Err(e) => {
            let failure = Failure::new(FailureReason::Invalid, e);
            fail(shared, &job.id, failure).await;
            close_run(shared, &job, None, None).await;
            return;
        }
    };
    let Some(plan) = parsed.plan().dem().cloned() else {
        let failure = Failure::new(FailureReason::Internal, "only simulations run on Slurm");
        fail(shared, &job.id, failure).await;
        close_run(shared, &job, None, None).await;
        return;
    };
    let mut d = Drive {
        shared,
        config,
        dir: job_dir(&config.dir, &job.id),
        job: &job,
        spec: parsed,
        plan,
        tasks: Vec::new(),
        stored: HashMap::new(),
        samples: HashMap::new(),
        cursor: job.points.max(0) as u64,
        progress: 0.0,
        announced: -1.0,
        timing: None,
    };
    let ending = match d.run(&claim.spec).await {
        Ok(ending) => ending,
        Err(failure) => {
            d.cancel_all().await;
            fail(shared, &job.id, failure).await;
            Ending::Settled
        }
    };
    let outcome = match ending {
        Ending::Settled => None,
        Ending::Released => Some(RunOutcome::Released),
        Ending::LeaseLost => Some(RunOutcome::LeaseLost),
    };
    close_run(shared, &job, outcome, d.timing).await;
}

struct Drive<'a> {
    shared: &'a Shared,
    config: &'a SlurmConfig,
    dir: PathBuf,
    job: &'a JobRecord,
    spec: Job,
    plan: DemPlan,
    /// Every task row of the job (this process's view of `slurm_tasks`).
    tasks: Vec<SlurmTask>,
    /// Replicas whose preshear is a stored state of the lab (no task): replica → the job
    /// that made it. Read back from their `done.json` after a restart.
    stored: HashMap<u32, String>,
    /// Samples read so far per branch track (angle, replica).
    samples: HashMap<(usize, u32), Vec<Sample>>,
    /// Next sequence number to ingest (= points stored).
    cursor: u64,
    progress: f64,
    announced: f64,
    /// Wall and CPU seconds of the tasks, once settled (the run's provenance).
    timing: Option<(f64, f64)>,
}

fn internal(message: impl Into<String>) -> Failure {
    Failure::new(FailureReason::Internal, message)
}

/// What squeue says of one task.
#[derive(Debug, Clone)]
struct Queued {
    state: String,
    node: String,
    reason: String,
}

impl Drive<'_> {
    fn replicas(&self) -> u32 {
        self.plan.replicas.asked
    }

    /// Outputs of branch `angle` (a program's are its own).
    fn outputs(&self, angle: usize) -> u64 {
        self.plan.outputs_of(angle).len() as u64
    }

    /// The (branch, output) of the point at sequence number `cursor` (branch-major).
    fn locate(&self, cursor: u64) -> (usize, usize) {
        let mut rest = cursor;
        for angle in 0..self.plan.theta_deg.len() {
            let n = self.outputs(angle);
            if rest < n {
                return (angle, rest as usize);
            }
            rest -= n;
        }
        (self.plan.theta_deg.len(), 0)
    }

    fn total_points(&self) -> u64 {
        (0..self.plan.theta_deg.len())
            .map(|a| self.outputs(a))
            .sum()
    }

    fn slurm_name(&self) -> String {
        format!("shearlab-{}", self.job.id)
    }

    fn tracks(&self) -> Vec<Track> {
        self.plan.tracks(self.replicas()).collect()
    }

    /// The latest attempt at a track.
    fn latest(&self, track: &str) -> Option<&SlurmTask> {
        self.tasks
            .iter()
            .filter(|t| t.track == track)
            .max_by_key(|t| t.attempt)
    }

    async fn run(&mut self, spec_text: &str) -> Result<Ending, Failure> {
        self.prepare(spec_text)?;
        self.stored = self.stored_in_folder();
        self.tasks = self
            .shared
            .store
            .slurm_tasks(&self.job.id)
            .await
            .map_err(|e| internal(format!("reading the Slurm tasks: {e}")))?;
        if self.tasks.is_empty() {
            self.submit_all().await?;
        } else {
            info!(
                tasks = self.tasks.len(),
                points = self.cursor,
                "reattaching to Slurm tasks"
            );
            self.adopt_submitting().await?;
        }
        let mut stopping = self.shared.stopping.clone();
        loop {
            match self.beat().await {
                Some(JobStatus::CancelRequested) => {
                    self.cancel_all().await;
                    self.ingest().await?;
                    finish(
                        self.shared,
                        &self.job.id,
                        JobStatus::Cancelled,
                        None,
                        &[],
                        None,
                    )
                    .await;
                    return Ok(Ending::Settled);
                }
                Some(_) => {}
                None => {
                    warn!("lease lost; leaving the job to its new owner");
                    return Ok(Ending::LeaseLost);
                }
            }
            if let Some(queue) = self.squeue().await {
                self.follow(&queue).await?;
            }
            self.ingest().await?;
            if self.cursor >= self.total_points() && self.all_completed() {
                self.settle().await?;
                return Ok(Ending::Settled);
            }
            tokio::select! {
                _ = tokio::time::sleep(self.config.poll) => {}
                _ = raised(&mut stopping) => {
                    info!("shutdown: releasing the job; its Slurm tasks go on");
                    release(self.shared, &self.job.id).await;
                    return Ok(Ending::Released);
                }
            }
        }
    }

    /// The job's folder and its spec (written once; the tasks read it).
    fn prepare(&self, spec_text: &str) -> Result<(), Failure> {
        let spec = self.dir.join("spec.json");
        for sub in ["slurm", "logs", "tracks"] {
            std::fs::create_dir_all(self.dir.join(sub)).map_err(|e| {
                internal(format!(
                    "cannot create {}: {e}",
                    self.dir.join(sub).display()
                ))
            })?;
        }
        if !spec.exists() {
            write_atomic(&spec, spec_text.as_bytes())
                .map_err(|e| internal(format!("cannot write {}: {e}", spec.display())))?;
        }
        // The tasks read the checked state file from the job's folder, never a path of
        // their own working directory.
        if let crate::job::plan::Packing::File(file) = &self.plan.packing {
            let copy = self.dir.join(INITIAL_STATE);
            let bytes = crate::dem::initial::InitialStates::working_directory()
                .read(file)
                .map_err(|e| internal(format!("dem.initial: {e}")))?;
            write_atomic(&copy, &bytes)
                .map_err(|e| internal(format!("cannot write {}: {e}", copy.display())))?;
        }
        for kind in self.script_kinds() {
            let path = self.script(&kind);
            let text = self.script_text(&kind);
            if std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
                write_atomic(&path, text.as_bytes())
                    .map_err(|e| internal(format!("cannot write {}: {e}", path.display())))?;
            }
        }
        Ok(())
    }

    fn script_kinds(&self) -> Vec<String> {
        let mut kinds = vec!["preshear".to_string()];
        kinds.extend(self.plan.simulated_angles().map(|a| format!("angle{a}")));
        kinds
    }

    fn script(&self, kind: &str) -> PathBuf {
        self.dir.join("slurm").join(format!("{kind}.sh"))
    }

    /// The batch script of one kind of track (the replica is the array index).
    fn script_text(&self, kind: &str) -> String {
        let q = |p: &Path| shell_quote(&p.display().to_string());
        let mut s = String::from("#!/bin/sh\n");
        s.push_str(&format!(
            "# shearlab job {}: track {kind} of replica $SLURM_ARRAY_TASK_ID (written by the server)\n",
            self.job.id
        ));
        if let Some(prologue) = &self.config.prologue {
            s.push_str(prologue);
            if !prologue.ends_with('\n') {
                s.push('\n');
            }
        }
        s.push_str(&format!(
            "exec {} track {} --track {kind} --replica \"$SLURM_ARRAY_TASK_ID\"\n",
            q(&self.config.binary),
            q(&self.dir)
        ));
        s
    }

    /// The first submission: the preshear array, then one branch array per simulated angle
    /// (an angle derived by the mirror rule has none: its points are its source's, mirrored).
    /// A replica whose preshear the lab has stored gets no preshear task: the state is
    /// written into the folder as that preshear's end, and its branches are an array of
    /// their own without a dependency.
    async fn submit_all(&mut self) -> Result<(), Failure> {
        self.use_stored_preshears().await;
        let (stored, computed): (Vec<u32>, Vec<u32>) =
            (0..self.replicas()).partition(|r| self.stored.contains_key(r));
        let pre = if computed.is_empty() {
            None
        } else {
            Some(
                self.submit("1-preshear", "preshear", &computed, None)
                    .await?,
            )
        };
        let simulated: Vec<usize> = self.plan.simulated_angles().collect();
        for a in simulated {
            let kind = format!("angle{a}");
            if let Some(pre) = &pre {
                let key = format!("{}-angle{a}", a + 2);
                self.submit(&key, &kind, &computed, Some(format!("aftercorr:{pre}")))
                    .await?;
            }
            if !stored.is_empty() {
                let key = format!("{}-angle{a}-stored", a + 2);
                self.submit(&key, &kind, &stored, None).await?;
            }
        }
        info!(
            preshear = pre.as_deref().unwrap_or("none"),
            stored = stored.len(),
            angles = self.plan.theta_deg.len(),
            "submitted to Slurm"
        );
        Ok(())
    }

    /// Replicas whose preshear in the folder is a stored state (their `done.json` names the
    /// job that made it).
    fn stored_in_folder(&self) -> HashMap<u32, String> {
        (0..self.replicas())
            .filter_map(|replica| {
                let files = TrackFiles::new(&self.dir, Track::Preshear { replica });
                let maker = files.read_done().ok().flatten()?.made_by_job?;
                Some((replica, maker))
            })
            .collect()
    }

    /// Take the lab's stored preshear states for this job's replicas (as the local workers
    /// do) and write each into the folder as its preshear's finished track: samples,
    /// checkpoint (the state) and `done.json` naming the job that made it. A state that is
    /// not this preshear's end, or a folder that cannot be written, leaves the replica to
    /// its own preshear task.
    async fn use_stored_preshears(&mut self) {
        let mut taken = Vec::new();
        for replica in 0..self.replicas() {
            if self.stored.contains_key(&replica) {
                continue;
            }
            let Some(hash) = self.plan.preshear_state_hash(replica) else {
                return;
            };
            match self
                .shared
                .store
                .take_preshear_state(&self.job.lab, &hash)
                .await
            {
                Ok(Some((data, maker))) => taken.push((replica, data, maker)),
                Ok(None) => {}
                Err(e) => warn!(error = %e, "reading stored preshear states failed; computing"),
            }
        }
        if taken.is_empty() {
            return;
        }
        let context = match TrackContext::new(&self.plan, self.spec.hash()) {
            Ok(c) => c,
            Err(e) => {
                warn!(error = %e, "cannot use stored preshear states; computing");
                return;
            }
        };
        let host = crate::provenance::host();
        for (replica, data, maker) in taken {
            let track = Track::Preshear { replica };
            let Some((samples, steps)) = context.finished_preshear(replica, &data) else {
                warn!(
                    replica,
                    "a stored preshear state is not this preshear's end; computing"
                );
                continue;
            };
            let files = TrackFiles::new(&self.dir, track);
            let done = TrackDone {
                track: track.name(),
                samples: samples.len(),
                steps,
                resumed: false,
                wall_s: 0.0,
                cpu_s: 0.0,
                host: host.clone(),
                slurm_array_job_id: None,
                slurm_array_task_id: None,
                slurm_job_id: None,
                made_by_job: Some(maker.clone()),
            };
            let written = (|| -> std::io::Result<()> {
                let mut writer = SampleWriter::open(files.clone())?;
                for (k, sample) in samples.iter().enumerate() {
                    writer.write(k, sample)?;
                }
                write_atomic(&files.checkpoint(), &data)?;
                let json = serde_json::to_vec_pretty(&done).map_err(std::io::Error::other)?;
                write_atomic(&files.done(), &json)
            })();
            match written {
                Ok(()) => {
                    self.stored.insert(replica, maker);
                }
                Err(e) => {
                    warn!(error = %e, replica, "writing a stored preshear state failed; computing")
                }
            }
        }
        if !self.stored.is_empty() {
            info!(
                replicas = self.stored.len(),
                "starting from stored preshear states"
            );
        }
    }

    fn track_of(kind: &str, replica: u32) -> Track {
        match kind.strip_prefix("angle").and_then(|a| a.parse().ok()) {
            Some(angle) => Track::Branch { replica, angle },
            None => Track::Preshear { replica },
        }
    }

    /// Record the tasks, sbatch them, record their Slurm id; returns the array job id.
    async fn submit(
        &mut self,
        key: &str,
        kind: &str,
        replicas: &[u32],
        dependency: Option<String>,
    ) -> Result<String, Failure> {
        let now = now_ms();
        let rows: Vec<SlurmTask> = replicas
            .iter()
            .map(|&r| {
                let track = Self::track_of(kind, r).name();
                let attempt = self.latest(&track).map_or(1, |t| t.attempt + 1);
                SlurmTask {
                    track,
                    attempt,
                    submission: key.to_string(),
                    array_job_id: None,
                    array_task_id: i64::from(r),
                    state: "submitting".into(),
                    reason: dependency.clone(),
                    node: None,
                    submitted_at: now,
                    started_at: None,
                    ended_at: None,
                }
            })
            .collect();
        self.shared
            .store
            .insert_slurm_tasks(&self.job.id, &rows)
            .await
            .map_err(|e| internal(format!("recording the Slurm submission {key}: {e}")))?;
        self.tasks.extend(rows);
        self.sbatch(key, kind, replicas, dependency.as_deref())
            .await
    }

    /// One sbatch call; its tasks' rows exist (state `submitting`).
    async fn sbatch(
        &mut self,
        key: &str,
        kind: &str,
        replicas: &[u32],
        dependency: Option<&str>,
    ) -> Result<String, Failure> {
        let list: Vec<String> = replicas.iter().map(u32::to_string).collect();
        let mut args: Vec<String> = vec![
            "--parsable".into(),
            format!("--job-name={}", self.slurm_name()),
            format!("--comment={key}"),
            format!("--array={}", list.join(",")),
            // Lost tasks are resubmitted by shearlab (from their checkpoint, counted).
            "--no-requeue".into(),
            format!("--cpus-per-task={}", self.config.cpus_per_task),
            format!(
                "--output={}",
                self.dir
                    .join("logs")
                    .join(format!("{key}_%A_%a.out"))
                    .display()
            ),
            format!("--chdir={}", self.dir.display()),
        ];
        if let Some(dep) = dependency {
            args.push(format!("--dependency={dep}"));
        }
        if let Some(p) = &self.config.partition {
            args.push(format!("--partition={p}"));
        }
        if let Some(a) = &self.config.account {
            args.push(format!("--account={a}"));
        }
        if let Some(t) = &self.config.time {
            args.push(format!("--time={t}"));
        }
        args.extend(self.config.sbatch_args.iter().cloned());
        args.push(self.script(kind).display().to_string());
        let out = command("sbatch", &args)
            .await
            .map_err(|e| internal(format!("sbatch of {key}: {e}")))?;
        let id = out
            .trim()
            .split(';')
            .next()
            .filter(|id| !id.is_empty() && id.chars().all(|c| c.is_ascii_digit()))
            .ok_or_else(|| internal(format!("sbatch of {key} printed {out:?}, not a job id")))?
            .to_string();
        self.shared
            .store
            .set_slurm_array_id(&self.job.id, key, &id)
            .await
            .map_err(|e| internal(format!("recording the Slurm id of {key}: {e}")))?;
        for t in self.tasks.iter_mut().filter(|t| t.submission == key) {
            t.array_job_id = Some(id.clone());
            t.state = "pending".into();
        }
        Ok(id)
    }

    /// Submissions recorded but without a Slurm id (the server died around its sbatch):
    /// adopt what squeue shows under their comment, else submit them now.
    async fn adopt_submitting(&mut self) -> Result<(), Failure> {
        let mut open: Vec<(String, String, Vec<u32>, Option<String>)> = Vec::new();
        for t in self.tasks.iter().filter(|t| t.state == "submitting") {
            let kind = t.track.split('/').nth(1).unwrap_or("preshear").to_string();
            match open.iter_mut().find(|o| o.0 == t.submission) {
                Some(o) => o.2.push(t.array_task_id as u32),
                None => open.push((
                    t.submission.clone(),
                    kind,
                    vec![t.array_task_id as u32],
                    t.reason.clone(),
                )),
            }
        }
        if open.is_empty() {
            return Ok(());
        }
        let args = vec![
            "-h".to_string(),
            "-r".into(),
            format!("--name={}", self.slurm_name()),
            "-o".into(),
            "%F|%k".into(),
        ];
        let listed = command("squeue", &args)
            .await
            .map_err(|e| internal(format!("squeue: {e}")))?;
        for (key, kind, replicas, dependency) in open {
            let found = listed.lines().find_map(|l| {
                let (id, comment) = l.trim().split_once('|')?;
                (comment == key).then(|| id.to_string())
            });
            match found {
                Some(id) => {
                    info!(submission = %key, array = %id, "adopted a submission found in squeue");
                    self.shared
                        .store
                        .set_slurm_array_id(&self.job.id, &key, &id)
                        .await
                        .map_err(|e| internal(format!("recording {key}: {e}")))?;
                    for t in self.tasks.iter_mut().filter(|t| t.submission == key) {
                        t.array_job_id = Some(id.clone());
                        t.state = "pending".into();
                    }
                }
                None => {
                    self.sbatch(&key, &kind, &replicas, dependency.as_deref())
                        .await?;
                }
            }
        }
        Ok(())
    }

    /// The job's tasks in the queue, by `<array id>_<index>`; `None` if squeue failed (the
    /// controller is unreachable: nothing is concluded from silence).
    async fn squeue(&self) -> Option<HashMap<String, Queued>> {
        let args = vec![
            "-h".to_string(),
            "-r".into(),
            format!("--name={}", self.slurm_name()),
            "-o".into(),
            "%F_%K|%T|%N|%r".into(),
        ];
        match command("squeue", &args).await {
            Ok(out) => Some(
                out.lines()
                    .filter_map(|l| {
                        let mut f = l.trim().split('|');
                        let id = f.next()?.to_string();
                        Some((
                            id,
                            Queued {
                                state: f.next()?.to_string(),
                                node: f.next().unwrap_or("").to_string(),
                                reason: f.next().unwrap_or("").to_string(),
                            },
                        ))
                    })
                    .collect(),
            ),
            Err(e) => {
                warn!(error = %e, "squeue failed; trying again at the next poll");
                None
            }
        }
    }

    /// Update every active task from the queue and the folder; resubmit the lost.
    async fn follow(&mut self, queue: &HashMap<String, Queued>) -> Result<(), Failure> {
        let mut changed: Vec<SlurmTask> = Vec::new();
        let mut lost: Vec<Track> = Vec::new();
        let mut stuck: Vec<Track> = Vec::new();
        let mut finished_preshears: Vec<u32> = Vec::new();
        let now = now_ms();
        let latest: HashSet<(String, i64)> = self
            .tracks()
            .iter()
            .filter_map(|t| self.latest(&t.name()).map(|l| (l.track.clone(), l.attempt)))
            .collect();
        for t in self.tasks.iter_mut().filter(|t| t.is_active()) {
            let Some(id) = t.slurm_id() else { continue };
            let before = t.clone();
            let track: Track = t
                .track
                .parse()
                .map_err(|e: String| internal(format!("slurm_tasks: {e}")))?;
            match queue.get(&id) {
                Some(q) => {
                    let running = matches!(
                        q.state.as_str(),
                        "RUNNING" | "COMPLETING" | "CONFIGURING" | "SUSPENDED" | "STAGE_OUT"
                    );
                    if running {
                        t.state = "running".into();
                        t.started_at.get_or_insert(now);
                        if !q.node.is_empty() && q.node != "(null)" {
                            t.node = Some(q.node.clone());
                        }
                        t.reason = None;
                    } else {
                        t.state = "pending".into();
                        t.reason = Some(q.reason.clone());
                        if q.reason.contains("DependencyNeverSatisfied") {
                            stuck.push(track);
                        }
                    }
                }
                None => {
                    let files = TrackFiles::new(&self.dir, track);
                    t.ended_at = Some(now);
                    if let Ok(Some(done)) = files.read_done() {
                        t.state = "completed".into();
                        t.node = Some(done.host);
                        t.reason = None;
                        if let Track::Preshear { replica } = track {
                            finished_preshears.push(replica);
                        }
                    } else if let Ok(Some(failure)) = files.read_error() {
                        t.state = "failed".into();
                        t.node = Some(failure.host.clone());
                        t.reason = Some(failure.message.clone());
                        let _ = self.shared.store.update_slurm_task(&self.job.id, t).await;
                        return Err(Failure::new(
                            FailureReason::EngineError,
                            format!("simulation: track {}: {}", t.track, failure.message),
                        ));
                    } else {
                        t.state = "lost".into();
                        t.reason = Some(
                            "left the Slurm queue without finishing (node failure, time \
                             limit, preemption or killed)"
                                .into(),
                        );
                        if latest.contains(&(t.track.clone(), t.attempt)) {
                            lost.push(track);
                        }
                    }
                }
            }
            if *t != before {
                changed.push(t.clone());
            }
        }
        for t in &changed {
            if let Err(e) = self.shared.store.update_slurm_task(&self.job.id, t).await {
                warn!(error = %e, track = %t.track, "recording a Slurm task's state failed");
            }
            if t.state == "lost" {
                warn!(track = %t.track, attempt = t.attempt, "a Slurm task was lost");
            }
        }
        for replica in finished_preshears {
            self.keep_preshear(replica).await;
        }
        // The lost first: a branch superseded in the same poll as its preshear's loss must
        // wait on the preshear's new attempt, not on the lost one (it would be stuck again,
        // and superseded twice).
        for track in lost {
            self.resubmit(track).await?;
        }
        for track in stuck {
            self.supersede(track).await?;
        }
        Ok(())
    }

    /// Keep a finished preshear task's state in the lab's store, as a local worker keeps
    /// its own (same key, same limits): its last checkpoint is the state.
    async fn keep_preshear(&self, replica: u32) {
        let Some(hash) = self.plan.preshear_state_hash(replica) else {
            return;
        };
        let files = TrackFiles::new(&self.dir, Track::Preshear { replica });
        let (Ok(Some(done)), Ok(Some(data))) = (files.read_done(), files.read_checkpoint()) else {
            warn!(
                replica,
                "a finished preshear has no readable state; not kept"
            );
            return;
        };
        keep_preshear_state(
            self.shared,
            self.job,
            &self.plan,
            replica,
            &hash,
            done.steps,
            &data,
        )
        .await;
    }

    /// A branch whose dependency can never be satisfied: cancel it, submit it again.
    async fn supersede(&mut self, track: Track) -> Result<(), Failure> {
        let name = track.name();
        let Some(t) = self.latest(&name).cloned() else {
            return Ok(());
        };
        if let Some(id) = t.slurm_id() {
            let _ = command("scancel", &[id]).await;
        }
        let mut t = t;
        t.state = "superseded".into();
        t.ended_at = Some(now_ms());
        let _ = self.shared.store.update_slurm_task(&self.job.id, &t).await;
        if let Some(row) = self
            .tasks
            .iter_mut()
            .find(|x| x.track == t.track && x.attempt == t.attempt)
        {
            *row = t;
        }
        self.submit_track(track).await
    }

    /// A lost task: again from its checkpoint, unless the track has used its attempts.
    async fn resubmit(&mut self, track: Track) -> Result<(), Failure> {
        let name = track.name();
        let losses = self
            .tasks
            .iter()
            .filter(|t| t.track == name && t.state == "lost")
            .count() as u32;
        if losses >= self.config.max_attempts {
            let log = self.log_tail(&name);
            return Err(internal(format!(
                "track {name} was lost {losses} times (--slurm-max-attempts {}); its last \
                 log: {log}",
                self.config.max_attempts
            )));
        }
        info!(track = %name, losses, "resubmitting a lost Slurm task from its checkpoint");
        self.submit_track(track).await
    }

    /// Submit one track alone, after its preshear's latest attempt when that is not done.
    async fn submit_track(&mut self, track: Track) -> Result<(), Failure> {
        let replica = track.replica();
        let (kind, dependency) = match track {
            Track::Preshear { .. } => ("preshear".to_string(), None),
            Track::Branch { angle, .. } => {
                let pre = self.latest(&Track::Preshear { replica }.name()).cloned();
                let dep = pre
                    .filter(|p| p.state != "completed")
                    .and_then(|p| p.slurm_id())
                    .map(|id| format!("afterok:{id}"));
                (format!("angle{angle}"), dep)
            }
        };
        let n = self
            .tasks
            .iter()
            .map(|t| t.submission.as_str())
            .collect::<HashSet<_>>()
            .len();
        let key = format!("{}-replica{replica}-{kind}", n + 1);
        self.submit(&key, &kind, &[replica], dependency).await?;
        Ok(())
    }

    /// The last lines of a track's latest log file.
    fn log_tail(&self, track: &str) -> String {
        let Some(t) = self.latest(track) else {
            return "none".into();
        };
        let path = self.dir.join("logs").join(format!(
            "{}_{}_{}.out",
            t.submission,
            t.array_job_id.as_deref().unwrap_or("?"),
            t.array_task_id
        ));
        match std::fs::read_to_string(&path) {
            Ok(text) => {
                let lines: Vec<&str> = text.lines().collect();
                let tail = lines[lines.len().saturating_sub(5)..].join(" | ");
                format!("{}: {tail}", path.display())
            }
            Err(_) => format!("{} (none)", path.display()),
        }
    }

    fn all_completed(&self) -> bool {
        self.tracks().iter().all(|t| {
            let stored =
                matches!(t, Track::Preshear { replica } if self.stored.contains_key(replica));
            stored
                || self
                    .latest(&t.name())
                    .is_some_and(|l| l.state == "completed")
        })
    }

    /// Store and publish every point all replicas have reached, in sequence order.
    async fn ingest(&mut self) -> Result<(), Failure> {
        let mut batch: Vec<Point> = Vec::new();
        while self.cursor < self.total_points() {
            let (angle, k) = self.locate(self.cursor);
            // A mirrored angle's samples are its source angle's, mirrored (job::reuse).
            let source = self.plan.mirror_of[angle];
            let track_angle = source.unwrap_or(angle);
            let mut at_k = Vec::with_capacity(self.replicas() as usize);
            for r in 0..self.replicas() {
                let cached = self.samples.entry((track_angle, r)).or_default();
                if cached.len() <= k {
                    let track = Track::Branch {
                        replica: r,
                        angle: track_angle,
                    };
                    match TrackFiles::new(&self.dir, track).read_samples(cached.len()) {
                        Ok(more) => cached.extend(more),
                        Err(e) => warn!(error = %e, "reading samples failed; next poll"),
                    }
                }
                match cached.get(k) {
                    Some(s) if source.is_some() => at_k.push(s.mirrored()),
                    Some(s) => at_k.push(*s),
                    None => break,
                }
            }
            if at_k.len() < self.replicas() as usize {
                break;
            }
            let mut p = ensemble_point(&self.plan, angle, k, &at_k).map_err(|e| {
                Failure::new(FailureReason::EngineError, format!("simulation: {e}"))
            })?;
            p.seq = self.cursor;
            batch.push(p);
            self.cursor += 1;
        }
        for chunk in batch.chunks(engine::BATCH) {
            match self
                .shared
                .store
                .insert_points(&self.job.id, &self.shared.owner, chunk)
                .await
            {
                Ok(_) => self
                    .shared
                    .hub
                    .publish_points(&self.job.id, Arc::new(LiveBatch::new(chunk.to_vec()))),
                Err(StoreError::Conflict(_)) => return Ok(()),
                Err(e) => return Err(internal(format!("storing points failed: {e}"))),
            }
        }
        self.progress = self.measure_progress();
        Ok(())
    }

    /// Strain done over strain to do, from the tracks' committed samples.
    fn measure_progress(&self) -> f64 {
        let pre_n = self.plan.preshear_outputs.len().max(1) as f64;
        let mut done = 0.0;
        for t in self.tracks() {
            let n = TrackFiles::new(&self.dir, t).committed_count().unwrap_or(0) as f64;
            done += match t {
                Track::Preshear { .. } => self.plan.preshear_strain * (n / pre_n).min(1.0),
                Track::Branch { angle, .. } => {
                    self.plan.branch_strain(angle) * (n / self.outputs(angle) as f64).min(1.0)
                }
            };
        }
        let total = f64::from(self.replicas())
            * (self.plan.preshear_strain + self.plan.simulated_branch_strain());
        if total > 0.0 {
            (done / total).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }

    /// Renew the lease, report progress; the job's status (`None`: the lease is lost).
    async fn beat(&mut self) -> Option<JobStatus> {
        let lease_ms = self.shared.config.lease.as_millis() as i64;
        match self
            .shared
            .store
            .heartbeat(&self.job.id, &self.shared.owner, lease_ms, self.progress)
            .await
        {
            Ok(Some(status)) => {
                if self.progress > self.announced {
                    self.announced = self.progress;
                    let mut event = super::super::JobEvent::from(self.job);
                    event.status = status;
                    event.progress = self.progress;
                    event.points = self.cursor as i64;
                    self.shared.hub.publish_progress(event);
                }
                Some(status)
            }
            Ok(None) => None,
            Err(e) => {
                warn!(error = %e, "heartbeat failed");
                Some(JobStatus::Running)
            }
        }
    }

    /// scancel every task of the job and wait until squeue lists none.
    async fn cancel_all(&mut self) {
        let mut ids: Vec<String> = self
            .tasks
            .iter()
            .filter_map(|t| t.array_job_id.clone())
            .collect::<HashSet<_>>()
            .into_iter()
            .collect();
        ids.sort();
        let mut args = vec![format!("--name={}", self.slurm_name())];
        if let Err(e) = command("scancel", &args).await {
            warn!(error = %e, "scancel by name failed");
        }
        if !ids.is_empty() {
            args = ids;
            if let Err(e) = command("scancel", &args).await {
                warn!(error = %e, "scancel failed");
            }
        }
        let deadline = tokio::time::Instant::now() + CANCEL_WAIT;
        loop {
            match self.squeue().await {
                Some(q) if q.is_empty() => break,
                _ if tokio::time::Instant::now() > deadline => {
                    warn!("Slurm still lists tasks of the cancelled job");
                    break;
                }
                _ => tokio::time::sleep(Duration::from_millis(300)).await,
            }
        }
        let now = now_ms();
        for t in self.tasks.iter_mut().filter(|t| t.is_active()) {
            t.state = "cancelled".into();
            t.ended_at = Some(now);
            let _ = self.shared.store.update_slurm_task(&self.job.id, t).await;
        }
        info!("cancelled every Slurm task of the job");
    }

    /// Every track is done and every point stored: the report, from the engine run over the
    /// final checkpoints, checked against the ingested points.
    async fn settle(&mut self) -> Result<(), Failure> {
        let mut resume = HashMap::new();
        let mut cpu = 0.0;
        let mut resumed = 0;
        for t in self.tracks() {
            let files = TrackFiles::new(&self.dir, t);
            let bytes =
                files.read_checkpoint().ok().flatten().ok_or_else(|| {
                    internal(format!("track {t} finished without its checkpoint"))
                })?;
            resume.insert(t.name(), bytes);
            if let Ok(Some(done)) = files.read_done() {
                cpu += done.cpu_s;
                resumed += usize::from(done.resumed);
            }
        }
        let spec = self.spec.clone();
        let assembled = tokio::task::spawn_blocking(move || {
            let mut sink = Collect(Vec::new());
            engine::run_resuming(&spec, &mut sink, &resume).map(|r| (r, sink.0))
        })
        .await
        .map_err(|e| internal(format!("the report task failed: {e}")))?;
        let (mut report, points) =
            assembled.map_err(|e| Failure::new(FailureReason::EngineError, e.to_string()))?;
        let stored = self
            .shared
            .store
            .points_page(&self.job.id, -1, &Default::default(), i64::MAX)
            .await
            .map_err(|e| internal(format!("reading the stored points: {e}")))?;
        if let Some(seq) = first_difference(&stored, &points) {
            return Err(internal(format!(
                "the points ingested from the Slurm tasks differ from the tracks' checkpoints at \
                 seq {seq}"
            )));
        }
        let started = self.tasks.iter().filter_map(|t| t.started_at).min();
        let ended = self.tasks.iter().filter_map(|t| t.ended_at).max();
        report.timing.wall_s = match (started, ended) {
            (Some(s), Some(e)) => (e - s).max(0) as f64 / 1e3,
            _ => 0.0,
        };
        report.timing.cpu_s = cpu;
        self.timing = Some((report.timing.wall_s, report.timing.cpu_s));
        if let Accuracy::Dem(a) = &mut report.accuracy {
            // Every track was restored at its end to assemble the report: the preshears
            // that came from another job are those written from the lab's stored states.
            a.name_preshear_makers(|replica| self.stored.get(&replica).cloned());
            a.resumed_tracks = resumed;
        }
        record_report(self.shared, &self.job.id, &report).await;
        publish(self.shared, &self.job.id).await;
        Ok(())
    }
}

/// The sequence number of the first point that differs (bit for bit), if any.
fn first_difference(stored: &[Point], assembled: &[Point]) -> Option<u64> {
    let bits = |p: &Point| {
        let mut v = vec![
            p.seq,
            p.theta_deg.to_bits(),
            p.strain.to_bits(),
            p.eta12.to_bits(),
            p.eta32.to_bits(),
            p.eta12_h.to_bits(),
            p.eta12_c.to_bits(),
            p.eta32_h.to_bits(),
            p.eta32_c.to_bits(),
            p.xi.to_bits(),
        ];
        v.extend(p.fabric.iter().map(|f| f.to_bits()));
        v.extend(
            [p.eta12_err, p.eta32_err]
                .iter()
                .map(|e| e.map_or(1, f64::to_bits)),
        );
        v
    };
    if stored.len() != assembled.len() {
        return Some(stored.len().min(assembled.len()) as u64);
    }
    stored
        .iter()
        .zip(assembled)
        .find(|(a, b)| bits(a) != bits(b))
        .map(|(a, _)| a.seq)
}

/// Keeps the engine's points (the reassembly's).
struct Collect(Vec<Point>);

impl Sink for Collect {
    fn points(&mut self, batch: &[Point]) -> std::ops::ControlFlow<()> {
        self.0.extend_from_slice(batch);
        std::ops::ControlFlow::Continue(())
    }
}

/// Run a Slurm command; its stdout, or what went wrong (with its stderr).
async fn command(program: &str, args: &[String]) -> Result<String, String> {
    let out = Command::new(program)
        .args(args)
        .kill_on_drop(true)
        .output()
        .await
        .map_err(|e| format!("cannot run {program}: {e}"))?;
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(format!(
            "{program} {} failed ({}): {}",
            args.join(" "),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// A word for sh, in single quotes.
fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// Whether Slurm's client commands answer on this host (for `serve`'s start-up check).
pub async fn reachable() -> Result<(), String> {
    command("squeue", &["-h".to_string(), "-o".into(), "%i".into()])
        .await
        .map(|_| ())
}
