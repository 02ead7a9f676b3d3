//! Slurm tasks of cluster jobs (`slurm_tasks`): what was submitted, under which Slurm ids,
//! where it ran and how each attempt ended; and the routing helpers of the queue (queued
//! jobs' priorities, which say which executor takes them).

use serde::Serialize;
use sqlx::Row;

use super::{Result, Store};

/// One array task of a cluster job (one attempt at one track).
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct SlurmTask {
    pub track: String,
    pub attempt: i64,
    /// The sbatch call it came from (its `--comment`).
    pub submission: String,
    /// Slurm's array job id (none while being submitted), and the task's index in it.
    pub array_job_id: Option<String>,
    pub array_task_id: i64,
    /// submitting | pending | running | completed | failed | lost | cancelled | superseded
    pub state: String,
    /// Slurm's pending reason, or why the task ended.
    pub reason: Option<String>,
    pub node: Option<String>,
    /// Unix milliseconds.
    pub submitted_at: i64,
    pub started_at: Option<i64>,
    pub ended_at: Option<i64>,
}

impl SlurmTask {
    /// `<array job id>_<task>` as squeue and scancel name it.
    pub fn slurm_id(&self) -> Option<String> {
        self.array_job_id
            .as_ref()
            .map(|a| format!("{a}_{}", self.array_task_id))
    }

    /// Still in Slurm's hands (or about to be).
    pub fn is_active(&self) -> bool {
        matches!(self.state.as_str(), "submitting" | "pending" | "running")
    }
}

impl Store {
    /// Record tasks about to be submitted (state `submitting`).
    pub async fn insert_slurm_tasks(&self, job_id: &str, tasks: &[SlurmTask]) -> Result<()> {
        let mut tx = self.pool.begin().await?;
        for t in tasks {
            sqlx::query(
                "INSERT INTO slurm_tasks (job_id, track, attempt, submission, array_job_id, \
                 array_task_id, state, submitted_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(job_id)
            .bind(&t.track)
            .bind(t.attempt)
            .bind(&t.submission)
            .bind(&t.array_job_id)
            .bind(t.array_task_id)
            .bind(&t.state)
            .bind(t.submitted_at)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// The Slurm id a submission got: its tasks become `pending`.
    pub async fn set_slurm_array_id(
        &self,
        job_id: &str,
        submission: &str,
        array_job_id: &str,
    ) -> Result<()> {
        sqlx::query(
            "UPDATE slurm_tasks SET array_job_id = ?, state = 'pending' \
             WHERE job_id = ? AND submission = ? AND state = 'submitting'",
        )
        .bind(array_job_id)
        .bind(job_id)
        .bind(submission)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Record what Slurm (or the task's files) said of a task.
    pub async fn update_slurm_task(&self, job_id: &str, t: &SlurmTask) -> Result<()> {
        sqlx::query(
            "UPDATE slurm_tasks SET state = ?, reason = ?, node = ?, started_at = ?, ended_at = ? \
             WHERE job_id = ? AND track = ? AND attempt = ?",
        )
        .bind(&t.state)
        .bind(&t.reason)
        .bind(&t.node)
        .bind(t.started_at)
        .bind(t.ended_at)
        .bind(job_id)
        .bind(&t.track)
        .bind(t.attempt)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Every task of a job, by track and attempt.
    pub async fn slurm_tasks(&self, job_id: &str) -> Result<Vec<SlurmTask>> {
        let rows = sqlx::query(
            "SELECT track, attempt, submission, array_job_id, array_task_id, state, reason, node, \
             submitted_at, started_at, ended_at FROM slurm_tasks WHERE job_id = ? \
             ORDER BY submitted_at, track, attempt",
        )
        .bind(job_id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(SlurmTask {
                    track: r.try_get("track")?,
                    attempt: r.try_get("attempt")?,
                    submission: r.try_get("submission")?,
                    array_job_id: r.try_get("array_job_id")?,
                    array_task_id: r.try_get("array_task_id")?,
                    state: r.try_get("state")?,
                    reason: r.try_get("reason")?,
                    node: r.try_get("node")?,
                    submitted_at: r.try_get("submitted_at")?,
                    started_at: r.try_get("started_at")?,
                    ended_at: r.try_get("ended_at")?,
                })
            })
            .collect()
    }

    /// Queued jobs of a kind with their canonical spec, priority and expected wall time
    /// (routing at start).
    pub async fn queued_specs(&self, kind: &str) -> Result<Vec<(String, String, i64, f64)>> {
        let rows = sqlx::query(QUEUED_SPECS)
            .bind(kind)
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| {
                Ok((
                    r.try_get("id")?,
                    r.try_get("spec_canonical")?,
                    r.try_get("priority")?,
                    r.try_get("expected_wall_s")?,
                ))
            })
            .collect()
    }

    /// Route a queued job to another lane (no effect once claimed).
    pub async fn set_queued_priority(&self, id: &str, priority: i64) -> Result<()> {
        sqlx::query("UPDATE jobs SET priority = ? WHERE id = ? AND status = 'queued'")
            .bind(priority)
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }
}

/// Queued jobs of a kind, with the expected wall time of their estimate (a job stored
/// before estimates counts as long: it stays out of the fast lane).
const QUEUED_SPECS: &str = "SELECT id, spec_canonical, priority, \
    CAST(COALESCE(json_extract(estimate, '$.expected.wall_s'), 1e30) AS REAL) AS expected_wall_s \
    FROM jobs WHERE status = 'queued' AND kind = ?";
