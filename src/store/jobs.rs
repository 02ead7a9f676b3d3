//! Jobs: creation (with idempotency keys and content hashes), listing with cursor
//! pagination, claiming with leases, heartbeats, cancellation, completion, deletion.

use serde::{Deserialize, Serialize};
use sqlx::Row;
use sqlx::sqlite::SqliteRow;
use utoipa::ToSchema;

use super::{Result, Store, StoreError, now_ms};

/// Lifecycle: `queued → running → succeeded | failed | cancelled`; a running job asked to
/// stop is `cancel_requested` until its worker stops it. An experiment has no engine: it is
/// created `awaiting_data` and becomes `succeeded` once every angle's file is uploaded and
/// analysed (or `cancelled` if abandoned); it is never queued.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum JobStatus {
    Queued,
    Running,
    CancelRequested,
    Succeeded,
    Failed,
    Cancelled,
    AwaitingData,
}

impl JobStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::CancelRequested => "cancel_requested",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
            JobStatus::AwaitingData => "awaiting_data",
        }
    }

    /// The status of its wire and database name.
    pub fn parse(s: &str) -> Option<JobStatus> {
        Some(match s {
            "queued" => JobStatus::Queued,
            "running" => JobStatus::Running,
            "cancel_requested" => JobStatus::CancelRequested,
            "succeeded" => JobStatus::Succeeded,
            "failed" => JobStatus::Failed,
            "cancelled" => JobStatus::Cancelled,
            "awaiting_data" => JobStatus::AwaitingData,
            _ => return None,
        })
    }

    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobStatus::Succeeded | JobStatus::Failed | JobStatus::Cancelled
        )
    }

    pub const ALL: [JobStatus; 7] = [
        JobStatus::Queued,
        JobStatus::Running,
        JobStatus::CancelRequested,
        JobStatus::Succeeded,
        JobStatus::Failed,
        JobStatus::Cancelled,
        JobStatus::AwaitingData,
    ];
}

impl std::str::FromStr for JobStatus {
    type Err = StoreError;

    fn from_str(s: &str) -> Result<JobStatus> {
        JobStatus::parse(s).ok_or_else(|| StoreError::Corrupt(format!("unknown job status {s:?}")))
    }
}

impl std::fmt::Display for JobStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Machine-readable class of a failure (the same names on the wire and in the database).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FailureReason {
    /// The stored spec no longer validates (written by another version).
    Invalid,
    /// Every angle jammed before producing anything beyond 0⁺.
    Jammed,
    /// The engine stopped with an error (a singular state, an unreadable initial file).
    EngineError,
    /// The service failed around the computation (a crashed task).
    Internal,
    /// The store refused the job's writes (a full disk, the `--max-db-pages` cap, an I/O
    /// error) after retries; the message says what and where. Points stored before stay.
    StoreError,
}

impl FailureReason {
    pub fn as_str(self) -> &'static str {
        match self {
            FailureReason::Invalid => "invalid",
            FailureReason::Jammed => "jammed",
            FailureReason::EngineError => "engine_error",
            FailureReason::Internal => "internal",
            FailureReason::StoreError => "store_error",
        }
    }
}

impl std::str::FromStr for FailureReason {
    type Err = StoreError;

    fn from_str(s: &str) -> Result<FailureReason> {
        Ok(match s {
            "invalid" => FailureReason::Invalid,
            "jammed" => FailureReason::Jammed,
            "engine_error" => FailureReason::EngineError,
            "internal" => FailureReason::Internal,
            "store_error" => FailureReason::StoreError,
            _ => return Err(StoreError::Corrupt(format!("unknown failure reason {s:?}"))),
        })
    }
}

/// Why a job failed, machine readable (`reason`) and for people (`message`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Failure {
    pub reason: FailureReason,
    pub message: String,
}

impl Failure {
    pub fn new(reason: FailureReason, message: impl Into<String>) -> Failure {
        Failure {
            reason,
            message: message.into(),
        }
    }
}

/// A job as stored.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct JobRecord {
    pub id: String,
    pub kind: String,
    pub status: JobStatus,
    /// Fraction done, 0..1.
    pub progress: f64,
    pub phi: f64,
    pub label: Option<String>,
    pub tags: Vec<String>,
    /// The validated spec with every default filled in.
    #[schema(value_type = Object)]
    pub spec: serde_json::Value,
    pub spec_hash: String,
    pub priority: i64,
    pub attempts: i64,
    /// Unix milliseconds.
    pub created_at: i64,
    pub started_at: Option<i64>,
    pub finished_at: Option<i64>,
    /// Wall and CPU seconds of the computation (last attempt).
    pub wall_s: Option<f64>,
    pub cpu_s: Option<f64>,
    /// Points stored.
    pub points: i64,
    pub error: Option<Failure>,
    /// Angles whose fabric jammed: `[{theta_deg, strain, phase}]`.
    #[schema(value_type = Vec<Object>)]
    pub jammed: Vec<serde_json::Value>,
    /// The lab that owns the job.
    pub lab: String,
    /// Id of the token that submitted it (none: submitted without authentication).
    pub submitted_by: Option<String>,
    /// The cost estimated at submission (`job::cost::Estimate`; none for jobs stored
    /// before estimates existed).
    #[schema(value_type = Option<Object>)]
    pub estimate: Option<serde_json::Value>,
    /// What the job reports beside its fraction done, as of its last heartbeat: a fit's
    /// `{"fit": {"starts_done", "starts", "best_chi2_dof", …}}` (docs/fit.md); absent for
    /// jobs that report a fraction only.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub progress_detail: Option<serde_json::Value>,
}

/// What is needed to create a job.
#[derive(Debug, Clone)]
pub struct NewJob {
    pub kind: String,
    pub spec_submitted: String,
    pub spec_canonical: serde_json::Value,
    pub spec_hash: String,
    pub phi: f64,
    pub label: Option<String>,
    pub tags: Vec<String>,
    pub priority: i64,
    /// `Queued` (models, simulations) or `AwaitingData` (experiments).
    pub status: JobStatus,
    /// The lab that owns it (must exist).
    pub lab: String,
    /// The token that submitted it (none in the no-authentication mode), and how many of
    /// its jobs may be queued or running at once: checked in the inserting transaction, so
    /// that concurrent submissions cannot overshoot.
    pub token: Option<ActiveBudget>,
    /// Points it is estimated to store; while queued or running, the part not stored yet
    /// counts against its lab's `max_points` quota.
    pub estimated_points: i64,
    /// The lab's `max_points` quota to check in the inserting transaction (none: not
    /// checked), so that concurrent submissions cannot overshoot it.
    pub max_points: Option<i64>,
    /// The cost estimated at submission (JSON of `job::cost::Estimate`).
    pub estimate: Option<serde_json::Value>,
}

/// The active-job limits a submission is checked against: its token's own, and its token
/// family's (every token descending from the same root counts against the root's limit).
#[derive(Debug, Clone)]
pub struct ActiveBudget {
    pub token_id: String,
    pub max_active: i64,
    pub root_id: String,
    pub root_max_active: i64,
}

/// Filters of `GET /api/v1/jobs`.
#[derive(Debug, Clone, Default)]
pub struct JobFilter {
    pub kind: Option<String>,
    pub status: Option<JobStatus>,
    pub phi: Option<f64>,
    pub tag: Option<String>,
    /// Only this lab's jobs (none: every lab's, for the service itself).
    pub lab: Option<String>,
    /// Only jobs created before this cursor (a job's `num`).
    pub before: Option<i64>,
    pub limit: i64,
}

fn record(row: &SqliteRow) -> Result<(i64, JobRecord)> {
    let status: JobStatus = row.try_get::<String, _>("status")?.parse()?;
    let json = |col: &str| -> Result<serde_json::Value> {
        let text: String = row.try_get(col)?;
        serde_json::from_str(&text).map_err(|e| StoreError::Corrupt(format!("{col}: {e}")))
    };
    let tags: Vec<String> = serde_json::from_value(json("tags")?)
        .map_err(|e| StoreError::Corrupt(format!("tags: {e}")))?;
    let jammed: Option<String> = row.try_get("jammed")?;
    let jammed = match jammed {
        Some(text) => {
            serde_json::from_str(&text).map_err(|e| StoreError::Corrupt(format!("jammed: {e}")))?
        }
        None => Vec::new(),
    };
    let reason: Option<FailureReason> = row
        .try_get::<Option<String>, _>("error_reason")?
        .map(|r| r.parse())
        .transpose()?;
    let message: Option<String> = row.try_get("error_message")?;
    Ok((
        row.try_get("num")?,
        JobRecord {
            id: row.try_get("id")?,
            kind: row.try_get("kind")?,
            status,
            progress: row.try_get("progress")?,
            phi: row.try_get("phi")?,
            label: row.try_get("label")?,
            tags,
            spec: json("spec_canonical")?,
            spec_hash: row.try_get("spec_hash")?,
            priority: row.try_get("priority")?,
            attempts: row.try_get("attempts")?,
            created_at: row.try_get("created_at")?,
            started_at: row.try_get("started_at")?,
            finished_at: row.try_get("finished_at")?,
            wall_s: row.try_get("wall_s")?,
            cpu_s: row.try_get("cpu_s")?,
            points: row.try_get("points")?,
            error: reason.map(|reason| Failure {
                reason,
                message: message.unwrap_or_default(),
            }),
            jammed,
            lab: row.try_get("lab")?,
            submitted_by: row.try_get("token_id")?,
            estimate: match row.try_get::<Option<String>, _>("estimate")? {
                Some(text) => Some(
                    serde_json::from_str(&text)
                        .map_err(|e| StoreError::Corrupt(format!("estimate: {e}")))?,
                ),
                None => None,
            },
            // (Queries that do not select it read none.)
            progress_detail: row
                .try_get::<Option<String>, _>("progress_detail")
                .ok()
                .flatten()
                .and_then(|text| serde_json::from_str(&text).ok()),
        },
    ))
}

/// Idempotency keys are the client's, per lab: two labs using the same key get their own
/// jobs. Lab names hold no `/`, so the stored form is unambiguous.
fn lab_key(lab: &str, key: &str) -> String {
    format!("{lab}/{key}")
}

/// Renders the response body stored with an idempotency key, inside the creating
/// transaction (so a retry always finds it).
pub type RenderResponse<'a> = &'a (dyn Fn(&JobRecord) -> String + Sync);

/// A claimed job: its record, the canonical spec text and the attempt number.
#[derive(Debug, Clone)]
pub struct Claim {
    pub job: JobRecord,
    pub spec: String,
}

impl Store {
    /// Store a new queued job; with `idempotency` = (key, response body), a second call with
    /// the same key creates nothing and returns the first job and its stored response.
    pub async fn insert_job(
        &self,
        job: &NewJob,
        idempotency: Option<(&str, RenderResponse<'_>)>,
    ) -> Result<(JobRecord, Option<String>, bool)> {
        super::retry_busy(|| self.insert_job_once(job, idempotency)).await
    }

    /// Points a lab holds: stored, and still to come from its queued and running jobs
    /// (their estimate less what they stored so far).
    pub async fn lab_points_committed(&self, lab: &str) -> Result<i64> {
        let row = sqlx::query(LAB_POINTS_COMMITTED)
            .bind(lab)
            .fetch_one(&self.pool)
            .await?;
        Ok(row.try_get("used")?)
    }

    async fn insert_job_once(
        &self,
        job: &NewJob,
        idempotency: Option<(&str, RenderResponse<'_>)>,
    ) -> Result<(JobRecord, Option<String>, bool)> {
        if let Some((key, _)) = idempotency
            && let Some(found) = self.by_idempotency_key(&job.lab, key).await?
        {
            return Ok((found.0, Some(found.1), false));
        }
        let id = uuid::Uuid::new_v4().to_string();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        // Again inside the transaction: a retry racing its first request replays it rather
        // than count against the token's limit.
        if let Some((key, _)) = idempotency
            && let Some(row) = sqlx::query(SELECT_BY_KEY)
                .bind(lab_key(&job.lab, key))
                .fetch_optional(&mut *tx)
                .await?
        {
            let body: Option<String> = row.try_get("idempotency_response")?;
            return Ok((record(&row)?.1, Some(body.unwrap_or_default()), false));
        }
        if let Some(budget) = &job.token {
            let row = sqlx::query(
                "SELECT COUNT(*) FILTER (WHERE token_id = ?1) AS own, COUNT(*) AS family \
                 FROM jobs WHERE status IN ('queued', 'running', 'cancel_requested') \
                 AND token_id IN (SELECT id FROM tokens WHERE COALESCE(root_id, id) = ?2)",
            )
            .bind(&budget.token_id)
            .bind(&budget.root_id)
            .fetch_one(&mut *tx)
            .await?;
            let (own, family): (i64, i64) = (row.try_get("own")?, row.try_get("family")?);
            if own >= budget.max_active {
                return Err(StoreError::LimitReached(format!(
                    "this token has {own} jobs queued or running, its limit is {}",
                    budget.max_active
                )));
            }
            if budget.root_id != budget.token_id && family >= budget.root_max_active {
                return Err(StoreError::LimitReached(format!(
                    "the tokens made from token {} have {family} jobs queued or running, \
                     its limit is {}",
                    budget.root_id, budget.root_max_active
                )));
            }
        }
        if let Some(limit) = job.max_points {
            let used: i64 = sqlx::query(LAB_POINTS_COMMITTED)
                .bind(&job.lab)
                .fetch_one(&mut *tx)
                .await?
                .try_get("used")?;
            let asked = job.estimated_points;
            if asked > 0 && used.saturating_add(asked) > limit {
                return Err(StoreError::QuotaReached(super::QuotaExceeded {
                    quota: "max_points",
                    used,
                    asked,
                    limit,
                    message: format!(
                        "the lab {} holds {used} points (stored, and still to come from its \
                         queued and running jobs); this job's estimated {asked} more would pass \
                         its quota of {limit} (max_points): wait for queued jobs, delete \
                         finished ones or ask for a larger quota",
                        job.lab
                    ),
                }));
            }
        }
        let inserted = sqlx::query(
            "INSERT INTO jobs (id, kind, spec, spec_canonical, spec_hash, phi, label, tags, priority, \
             status, created_at, idempotency_key, lab, token_id, estimated_points, estimate) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(&id)
        .bind(&job.kind)
        .bind(&job.spec_submitted)
        .bind(job.spec_canonical.to_string())
        .bind(&job.spec_hash)
        .bind(job.phi)
        .bind(&job.label)
        .bind(serde_json::to_string(&job.tags).unwrap_or_else(|_| "[]".into()))
        .bind(job.priority)
        .bind(job.status.as_str())
        .bind(now_ms())
        .bind(idempotency.map(|(k, _)| lab_key(&job.lab, k)))
        .bind(&job.lab)
        .bind(job.token.as_ref().map(|b| &b.token_id))
        .bind(job.estimated_points)
        .bind(job.estimate.as_ref().map(|e| e.to_string()))
        .execute(&mut *tx)
        .await;
        match inserted {
            Ok(_) => {}
            // Two requests with one key raced: the other one won; answer as it did.
            Err(sqlx::Error::Database(e)) if e.is_unique_violation() => {
                drop(tx);
                if let Some((key, _)) = idempotency
                    && let Some(found) = self.by_idempotency_key(&job.lab, key).await?
                {
                    return Ok((found.0, Some(found.1), false));
                }
                return Err(StoreError::Conflict("duplicate job".into()));
            }
            Err(e) => return Err(e.into()),
        }
        let row = sqlx::query(SELECT_BY_ID)
            .bind(&id)
            .fetch_one(&mut *tx)
            .await?;
        let (_, record) = record(&row)?;
        let response = idempotency.map(|(_, render)| render(&record));
        if let Some(body) = &response {
            sqlx::query("UPDATE jobs SET idempotency_response = ? WHERE id = ?")
                .bind(body)
                .bind(&id)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok((record, response, true))
    }

    /// The job `lab` created with this idempotency key and the response stored with it.
    pub async fn by_idempotency_key(
        &self,
        lab: &str,
        key: &str,
    ) -> Result<Option<(JobRecord, String)>> {
        let row = sqlx::query(SELECT_BY_KEY)
            .bind(lab_key(lab, key))
            .fetch_optional(&self.pool)
            .await?;
        match row {
            None => Ok(None),
            Some(row) => {
                let body: Option<String> = row.try_get("idempotency_response")?;
                let (_, job) = record(&row)?;
                Ok(Some((job, body.unwrap_or_default())))
            }
        }
    }

    /// The lab's most recent job with this content hash that did not fail and is not (being)
    /// cancelled.
    pub async fn find_reusable(&self, lab: &str, spec_hash: &str) -> Result<Option<JobRecord>> {
        let row = sqlx::query(SELECT_REUSABLE)
            .bind(spec_hash)
            .bind(lab)
            .fetch_optional(&self.pool)
            .await?;
        row.map(|r| record(&r).map(|(_, j)| j)).transpose()
    }

    pub async fn job(&self, id: &str) -> Result<JobRecord> {
        let row = sqlx::query(SELECT_BY_ID)
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or(StoreError::NotFound)?;
        Ok(record(&row)?.1)
    }

    /// The position in the listing order of one of `lab`'s jobs (for the cursor of the
    /// next page), if it is the lab's.
    pub async fn job_position(&self, lab: &str, id: &str) -> Result<Option<i64>> {
        Ok(sqlx::query("SELECT num FROM jobs WHERE id = ? AND lab = ?")
            .bind(id)
            .bind(lab)
            .fetch_optional(&self.pool)
            .await?
            .map(|r| r.try_get("num"))
            .transpose()?)
    }

    /// Newest first; returns the page and the cursor of the next page.
    pub async fn list_jobs(&self, f: &JobFilter) -> Result<(Vec<JobRecord>, Option<i64>)> {
        let rows = sqlx::query(SELECT_LIST)
            .bind(&f.kind)
            .bind(f.status.map(JobStatus::as_str))
            .bind(f.phi)
            .bind(
                f.tag
                    .as_ref()
                    .map(|t| serde_json::Value::String(t.clone()).to_string()),
            )
            .bind(f.before)
            .bind(f.limit + 1)
            .bind(&f.lab)
            .fetch_all(&self.pool)
            .await?;
        let mut page = Vec::with_capacity(rows.len());
        for row in &rows {
            page.push(record(row)?);
        }
        let next = if page.len() as i64 > f.limit {
            page.truncate(f.limit as usize);
            page.last().map(|(num, _)| *num)
        } else {
            None
        };
        Ok((page.into_iter().map(|(_, j)| j).collect(), next))
    }

    /// Claim a queued job of priority ≤ `max_priority` for `owner`, with a lease of
    /// `lease_ms`: round-robin by lab (the lab with the fewest jobs running, then the one
    /// whose last job started longest ago), within the lab the cheapest estimate, then the
    /// oldest.
    pub async fn claim(
        &self,
        owner: &str,
        lease_ms: i64,
        max_priority: i64,
    ) -> Result<Option<Claim>> {
        self.claim_between(owner, lease_ms, 0, max_priority).await
    }

    /// [`Store::claim`] of a job with `min_priority ≤ priority ≤ max_priority` (a lane of
    /// its own: the cluster executor's jobs).
    pub async fn claim_between(
        &self,
        owner: &str,
        lease_ms: i64,
        min_priority: i64,
        max_priority: i64,
    ) -> Result<Option<Claim>> {
        let now = now_ms();
        let row = sqlx::query(CLAIM)
            .bind(owner)
            .bind(now + lease_ms)
            .bind(now)
            .bind(max_priority)
            .bind(min_priority)
            .fetch_optional(&self.pool)
            .await?;
        match row {
            None => Ok(None),
            Some(row) => {
                let spec: String = row.try_get("spec_canonical")?;
                Ok(Some(Claim {
                    job: record(&row)?.1,
                    spec,
                }))
            }
        }
    }

    /// Extend the lease and record progress. Returns the job's status, or `None` if the lease
    /// is no longer this owner's (it expired and the job was re-queued).
    pub async fn heartbeat(
        &self,
        id: &str,
        owner: &str,
        lease_ms: i64,
        progress: f64,
    ) -> Result<Option<JobStatus>> {
        let row = sqlx::query(
            "UPDATE jobs SET lease_expires_at = ?, progress = MAX(progress, ?) \
             WHERE id = ? AND lease_owner = ? AND status IN ('running', 'cancel_requested') \
             RETURNING status",
        )
        .bind(now_ms() + lease_ms)
        .bind(progress)
        .bind(id)
        .bind(owner)
        .fetch_optional(&self.pool)
        .await?;
        row.map(|r| {
            let s: String = r.try_get("status")?;
            JobStatus::parse(&s).ok_or_else(|| StoreError::Corrupt(s))
        })
        .transpose()
    }

    /// Record what a running job reports beside its fraction (JSON), while `owner` holds
    /// its lease.
    pub async fn set_progress_detail(&self, id: &str, owner: &str, detail: &str) -> Result<()> {
        sqlx::query(
            "UPDATE jobs SET progress_detail = ? WHERE id = ? AND lease_owner = ? \
             AND status IN ('running', 'cancel_requested')",
        )
        .bind(detail)
        .bind(id)
        .bind(owner)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Re-queue running jobs whose lease expired (their worker died); a job whose cancel
    /// was pending is cancelled instead. Returns the ids changed.
    pub async fn requeue_expired(&self) -> Result<Vec<String>> {
        let rows = sqlx::query(
            "UPDATE jobs SET status = CASE status WHEN 'cancel_requested' THEN 'cancelled' ELSE 'queued' END, \
             finished_at = CASE status WHEN 'cancel_requested' THEN ?1 ELSE NULL END, \
             lease_owner = NULL, lease_expires_at = NULL \
             WHERE status IN ('running', 'cancel_requested') AND lease_expires_at < ?1 RETURNING id",
        )
        .bind(now_ms())
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(|r| Ok(r.try_get("id")?)).collect()
    }

    /// [`Store::release`], and the attempt its claim counted is given back (the run was
    /// stopped by store contention, not by anything of the job's).
    pub async fn release_uncounted(&self, id: &str, owner: &str) -> Result<()> {
        super::retry_busy(|| async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
            sqlx::query(
                "UPDATE jobs SET attempts = MAX(attempts - 1, 0) WHERE id = ? AND lease_owner = ?",
            )
            .bind(id)
            .bind(owner)
            .execute(&mut *tx)
            .await?;
            Self::release_in(&mut *tx, id, owner).await?;
            tx.commit().await?;
            Ok(())
        })
        .await
    }

    /// Give a running job back to the queue (graceful shutdown); its stored points stay.
    pub async fn release(&self, id: &str, owner: &str) -> Result<()> {
        super::retry_busy(|| Self::release_in(&self.pool, id, owner)).await
    }

    async fn release_in<'e, E>(executor: E, id: &str, owner: &str) -> Result<()>
    where
        E: sqlx::Executor<'e, Database = sqlx::Sqlite>,
    {
        sqlx::query(
            "UPDATE jobs SET status = CASE status WHEN 'cancel_requested' THEN 'cancelled' ELSE 'queued' END, \
             finished_at = CASE status WHEN 'cancel_requested' THEN ?1 ELSE NULL END, \
             lease_owner = NULL, lease_expires_at = NULL WHERE id = ?2 AND lease_owner = ?3",
        )
        .bind(now_ms())
        .bind(id)
        .bind(owner)
        .execute(executor)
        .await?;
        Ok(())
    }

    /// Record the end of a job run by `owner`.
    pub async fn finish(
        &self,
        id: &str,
        owner: &str,
        status: JobStatus,
        failure: Option<&Failure>,
        jammed: &[serde_json::Value],
        timing: Option<(f64, f64)>,
    ) -> Result<bool> {
        let end = |reserve| {
            super::retry_busy(move || {
                self.finish_once(id, owner, status, failure, jammed, timing, reserve)
            })
        };
        match end(false).await {
            // No room for the record (a full disk, the page cap): again, in the pages of a
            // reserve row deleted in the same transaction (store::health).
            Err(e) if e.is_full() => {
                tracing::warn!(error = %e, "recording the job's end in the store's reserve");
                match end(true).await {
                    // A full filesystem: the reserve's pages are free but the log cannot
                    // grow to write them: the disk reserve makes room (store::reserve).
                    Err(e) if e.is_full() => self.with_room(|| end(true)).await,
                    other => other,
                }
            }
            other => other,
        }
    }

    // The record's fields as `finish` takes them, and whether to spend a reserve row.
    #[allow(clippy::too_many_arguments)]
    async fn finish_once(
        &self,
        id: &str,
        owner: &str,
        status: JobStatus,
        failure: Option<&Failure>,
        jammed: &[serde_json::Value],
        timing: Option<(f64, f64)>,
        reserve: bool,
    ) -> Result<bool> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        if reserve {
            sqlx::query(super::health::SPEND_RESERVE)
                .execute(&mut *tx)
                .await?;
        }
        let done = sqlx::query(
            "UPDATE jobs SET status = ?, progress = CASE WHEN ? = 'succeeded' THEN 1.0 ELSE progress END, \
             finished_at = ?, lease_owner = NULL, lease_expires_at = NULL, \
             error_reason = ?, error_message = ?, jammed = ?, wall_s = ?, cpu_s = ? \
             WHERE id = ? AND lease_owner = ?",
        )
        .bind(status.as_str())
        .bind(status.as_str())
        .bind(now_ms())
        .bind(failure.map(|f| f.reason.as_str()))
        .bind(failure.map(|f| f.message.as_str()))
        .bind((!jammed.is_empty()).then(|| serde_json::Value::from(jammed.to_vec()).to_string()))
        .bind(timing.map(|t| t.0))
        .bind(timing.map(|t| t.1))
        .bind(id)
        .bind(owner)
        .execute(&mut *tx)
        .await?;
        let finished = done.rows_affected() == 1;
        if finished {
            // A finished job is never resumed: its checkpoints go with its lease.
            sqlx::query("DELETE FROM checkpoints WHERE job_id = ?")
                .bind(id)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(finished)
    }

    /// Cancel: a queued job (or an experiment awaiting data) at once, a running one by
    /// request (its worker stops it). One statement, so a worker claiming the job at the same
    /// moment cannot lose the cancel.
    pub async fn request_cancel(&self, id: &str) -> Result<JobRecord> {
        // On a full disk even an update in place needs the log to grow: the disk reserve
        // makes room (store::reserve), so a job stuck on a full store can be cancelled.
        let changed = self
            .or_with_room(|| async {
                Ok(sqlx::query(
                    "UPDATE jobs SET status = CASE WHEN status IN ('queued', 'awaiting_data') THEN 'cancelled' \
                     ELSE 'cancel_requested' END, \
                     finished_at = CASE WHEN status IN ('queued', 'awaiting_data') THEN ?1 ELSE finished_at END \
                     WHERE id = ?2 AND status IN ('queued', 'running', 'cancel_requested', 'awaiting_data')",
                )
                .bind(now_ms())
                .bind(id)
                .execute(&self.pool)
                .await?)
            })
            .await?;
        let job = self.job(id).await?;
        if changed.rows_affected() == 0 {
            return Err(StoreError::Conflict(format!(
                "the job is already {}",
                job.status.as_str()
            )));
        }
        Ok(job)
    }

    /// Delete a finished job (or an experiment awaiting data: no worker touches it, or a job
    /// whose cancel was asked: one stuck on a full store whose end cannot be recorded) with
    /// its series, summary and uploads. The large tables go first in bounded transactions
    /// from the end of the series ([`DELETE_BATCHES`]), so the write-ahead log a deletion
    /// needs stays a few MB whatever the job's size; on a full disk the log is
    /// checkpointed and truncated (which gives its space back) before a batch is tried
    /// again. An interrupted deletion (a crash) leaves the job with the points before the
    /// deleted ones, counted in its record: deleting it again finishes it.
    pub async fn delete_job(&self, id: &str) -> Result<()> {
        let job = self.job(id).await?;
        if !job.status.is_terminal()
            && !matches!(
                job.status,
                JobStatus::AwaitingData | JobStatus::CancelRequested
            )
        {
            return Err(StoreError::Conflict(format!(
                "the job is {}; cancel it first",
                job.status.as_str()
            )));
        }
        for batch in DELETE_BATCHES {
            while self.delete_batch(id, batch).await? > 0 {}
        }
        self.delete_batch(id, "DELETE FROM jobs WHERE id = ?1 RETURNING 0")
            .await?;
        Ok(())
    }

    /// One deletion transaction: `sql` deletes some of the job's rows, returning for each
    /// the points it held, which the job's count loses. Returns the rows deleted.
    async fn delete_batch(&self, id: &str, sql: &'static str) -> Result<usize> {
        let once = || {
            super::retry_busy(|| async {
                let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
                let rows = sqlx::query(sql).bind(id).fetch_all(&mut *tx).await?;
                let mut points = 0i64;
                for row in &rows {
                    points += row.try_get::<i64, _>(0)?;
                }
                if points > 0 {
                    sqlx::query("UPDATE jobs SET points = MAX(points - ?, 0) WHERE id = ?")
                        .bind(points)
                        .bind(id)
                        .execute(&mut *tx)
                        .await?;
                }
                tx.commit().await?;
                Ok(rows.len())
            })
        };
        // A full disk: the log cannot grow; the disk reserve makes room (store::reserve).
        self.or_with_room(once).await
    }

    /// Jobs per status (of one lab, or of all), for metrics.
    pub async fn status_counts(&self, lab: Option<&str>) -> Result<Vec<(JobStatus, i64)>> {
        let rows = sqlx::query(
            "SELECT status, COUNT(*) AS n FROM jobs WHERE (?1 IS NULL OR lab = ?1) GROUP BY status",
        )
        .bind(lab)
        .fetch_all(&self.pool)
        .await?;
        let mut out = Vec::new();
        for row in rows {
            let s: String = row.try_get("status")?;
            if let Some(status) = JobStatus::parse(&s) {
                out.push((status, row.try_get("n")?));
            }
        }
        Ok(out)
    }

    /// Points stored over all jobs (of one lab, or of all).
    pub async fn total_points(&self, lab: Option<&str>) -> Result<i64> {
        let row = sqlx::query(
            "SELECT COALESCE(SUM(points), 0) AS n FROM jobs WHERE (?1 IS NULL OR lab = ?1)",
        )
        .bind(lab)
        .fetch_one(&self.pool)
        .await?;
        Ok(row.try_get("n")?)
    }
}

/// A deleted job's large rows, a bounded batch a transaction, last first: 4096 point rows
/// (≈ 0.5 MB), 8 point blocks or upload parts (≤ 4 MiB each). Each statement returns, per
/// row, the points it held.
const DELETE_BATCHES: [&str; 3] = [
    "DELETE FROM points WHERE job_id = ?1 AND seq IN \
     (SELECT seq FROM points WHERE job_id = ?1 ORDER BY seq DESC LIMIT 4096) RETURNING 1",
    "DELETE FROM point_blocks WHERE rowid IN \
     (SELECT rowid FROM point_blocks WHERE job_id = ?1 ORDER BY seq_first DESC LIMIT 8) RETURNING n",
    "DELETE FROM upload_parts WHERE rowid IN \
     (SELECT rowid FROM upload_parts WHERE job_id = ?1 ORDER BY rowid DESC LIMIT 8) RETURNING 0",
];

/// Points a lab holds: every job's stored points, plus what its queued and running jobs
/// are estimated to store still.
const LAB_POINTS_COMMITTED: &str = "SELECT COALESCE(SUM(points), 0) + COALESCE(SUM(CASE WHEN \
    status IN ('queued', 'running', 'cancel_requested') THEN MAX(estimated_points - points, 0) \
    ELSE 0 END), 0) AS used FROM jobs WHERE lab = ?";

macro_rules! select {
    ($tail:literal) => {
        concat!(
            "SELECT num, id, kind, status, progress, phi, label, tags, spec_canonical, spec_hash, ",
            "priority, attempts, created_at, started_at, finished_at, wall_s, cpu_s, points, ",
            "error_reason, error_message, jammed, idempotency_response, lab, token_id, estimate, ",
            "progress_detail ",
            "FROM jobs ",
            $tail
        )
    };
}

const SELECT_BY_ID: &str = select!("WHERE id = ?");
const SELECT_BY_KEY: &str = select!("WHERE idempotency_key = ?");
const SELECT_REUSABLE: &str = select!(
    "WHERE spec_hash = ? AND lab = ? AND status NOT IN ('failed', 'cancelled', 'cancel_requested') ORDER BY num DESC LIMIT 1"
);
const SELECT_LIST: &str = select!(
    "WHERE (?1 IS NULL OR kind = ?1) AND (?2 IS NULL OR status = ?2) AND (?3 IS NULL OR phi = ?3) \
     AND (?4 IS NULL OR EXISTS (SELECT 1 FROM json_each(jobs.tags) WHERE json_quote(value) = ?4)) \
     AND (?5 IS NULL OR num < ?5) AND (?7 IS NULL OR lab = ?7) ORDER BY num DESC LIMIT ?6"
);
const CLAIM: &str = concat!(
    "UPDATE jobs SET status = 'running', lease_owner = ?1, lease_expires_at = ?2, ",
    "attempts = attempts + 1, started_at = COALESCE(started_at, ?3) ",
    // Labs in turn among the claimable jobs, whatever their kind: the lab with the fewest
    // jobs running now, then the lab whose last job started longest ago (never: first);
    // within the lab its cheapest job by the estimate's expected wall time (a job stored
    // before estimates last), then its oldest — so one lab's long queue, cheap or not,
    // cannot hold back another lab's job, and a lab's short jobs pass its long ones.
    "WHERE id = (SELECT q.id FROM jobs q WHERE q.status = 'queued' AND q.priority <= ?4 ",
    "AND q.priority >= ?5 ",
    "ORDER BY (SELECT COUNT(*) FROM jobs r WHERE r.lab = q.lab ",
    "AND r.status IN ('running', 'cancel_requested')), ",
    "(SELECT COALESCE(MAX(r.started_at), 0) FROM jobs r WHERE r.lab = q.lab), ",
    "COALESCE(json_extract(q.estimate, '$.expected.wall_s'), 1e30), ",
    "q.num LIMIT 1) AND status = 'queued' ",
    "RETURNING num, id, kind, status, progress, phi, label, tags, spec_canonical, spec_hash, ",
    "priority, attempts, created_at, started_at, finished_at, wall_s, cpu_s, points, ",
    "error_reason, error_message, jammed, lab, token_id, estimate, progress_detail"
);
