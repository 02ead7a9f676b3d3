//! Provenance of attempts: one row per (job, attempt) with the server, host, build, times,
//! outcome and cost.

use serde::Serialize;
use sqlx::Row;

use super::jobs::JobStatus;
use super::{Result, Store, StoreError, now_ms};

/// One attempt at a job.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct RunRecord {
    pub attempt: i64,
    pub owner: String,
    pub host: String,
    pub version: String,
    pub git_commit: String,
    /// Unix milliseconds.
    pub started_at: i64,
    pub ended_at: Option<i64>,
    /// succeeded | failed | cancelled | released | lease_lost | store_failed; none while running
    /// (or if the server died).
    #[schema(value_type = Option<String>)]
    pub outcome: Option<RunOutcome>,
    pub wall_s: Option<f64>,
    pub cpu_s: Option<f64>,
}

/// How an attempt ended (its name on the wire and in the database).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunOutcome {
    /// The run ended by itself or by cancellation: the job's status afterwards.
    Ended(JobStatus),
    /// Shutdown gave the job back to the queue.
    Released,
    /// Another server re-queued the job (this one's lease expired).
    LeaseLost,
    /// Storing points failed (the job was re-queued or failed).
    StoreFailed,
    /// The job's status could not be read afterwards.
    Unknown,
}

impl RunOutcome {
    pub fn as_str(self) -> &'static str {
        match self {
            RunOutcome::Ended(status) => status.as_str(),
            RunOutcome::Released => "released",
            RunOutcome::LeaseLost => "lease_lost",
            RunOutcome::StoreFailed => "store_failed",
            RunOutcome::Unknown => "unknown",
        }
    }
}

impl std::str::FromStr for RunOutcome {
    type Err = StoreError;

    fn from_str(s: &str) -> Result<RunOutcome> {
        Ok(match s {
            "released" => RunOutcome::Released,
            "lease_lost" => RunOutcome::LeaseLost,
            "store_failed" => RunOutcome::StoreFailed,
            "unknown" => RunOutcome::Unknown,
            status => RunOutcome::Ended(status.parse()?),
        })
    }
}

impl Serialize for RunOutcome {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl Store {
    /// Record the start of attempt `attempt` by `owner`.
    pub async fn start_run(&self, job_id: &str, attempt: i64, owner: &str) -> Result<()> {
        let software = crate::provenance::SOFTWARE;
        sqlx::query(
            "INSERT OR REPLACE INTO runs (job_id, attempt, owner, host, version, git_commit, started_at) \
             VALUES (?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(job_id)
        .bind(attempt)
        .bind(owner)
        .bind(crate::provenance::host())
        .bind(software.version)
        .bind(software.git_commit)
        .bind(now_ms())
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Record how an attempt ended.
    pub async fn end_run(
        &self,
        job_id: &str,
        attempt: i64,
        outcome: RunOutcome,
        timing: Option<(f64, f64)>,
    ) -> Result<()> {
        sqlx::query(
            "UPDATE runs SET ended_at = ?, outcome = ?, wall_s = ?, cpu_s = ? \
             WHERE job_id = ? AND attempt = ?",
        )
        .bind(now_ms())
        .bind(outcome.as_str())
        .bind(timing.map(|t| t.0))
        .bind(timing.map(|t| t.1))
        .bind(job_id)
        .bind(attempt)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Every attempt at a job, in order.
    pub async fn runs(&self, job_id: &str) -> Result<Vec<RunRecord>> {
        let rows = sqlx::query(
            "SELECT attempt, owner, host, version, git_commit, started_at, ended_at, outcome, \
             wall_s, cpu_s FROM runs WHERE job_id = ? ORDER BY attempt",
        )
        .bind(job_id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(RunRecord {
                    attempt: r.try_get("attempt")?,
                    owner: r.try_get("owner")?,
                    host: r.try_get("host")?,
                    version: r.try_get("version")?,
                    git_commit: r.try_get("git_commit")?,
                    started_at: r.try_get("started_at")?,
                    ended_at: r.try_get("ended_at")?,
                    outcome: r
                        .try_get::<Option<String>, _>("outcome")?
                        .map(|o| o.parse())
                        .transpose()?,
                    wall_s: r.try_get("wall_s")?,
                    cpu_s: r.try_get("cpu_s")?,
                })
            })
            .collect()
    }
}
