//! Experiment uploads: each file stores its points in compact blocks ([`super::blocks`]),
//! the file itself with its provenance, the job's progress and the re-analysed summary, all
//! or nothing — a rejected or failed upload leaves no trace.
//!
//! The work is done before the write transaction and only the writes inside it, so the
//! database's write lock is held for the time the rows take to write, not for the parse or
//! the analysis: read what is stored ([`Prior`]), number and encode the new points
//! ([`Staged`]), analyse every angle, then write, checking in the transaction that nothing
//! changed meanwhile (else everything is done again).

use serde::Serialize;
use sqlx::Row;
use sqlx::sqlite::SqliteRow;
use utoipa::ToSchema;

use super::blocks::{self, BLOCK_POINTS, RawColumns};
use super::jobs::JobRecord;
use super::points::{COLUMNS, point};
use super::{QuotaExceeded, Result, SeriesFilter, Store, StoreError, now_ms};
use crate::experiment::convert::Measured;
use crate::series::Point;

/// One angle of a new upload.
#[derive(Debug, Clone)]
pub struct UploadAngle {
    pub theta_deg: f64,
    pub points: Measured,
    /// Raw channels of each point (its line, the file's values).
    pub raw: RawColumns,
}

/// A file to store.
#[derive(Debug, Clone)]
pub struct NewUpload<'a> {
    pub file_name: Option<String>,
    pub sha256: String,
    /// The file as received (read back from its spool, see the API's upload).
    pub content: &'a [u8],
    /// Must hold `angles`: the per-angle metadata the analysis needs, in the order of
    /// [`UploadAngle`]s.
    pub provenance: serde_json::Value,
    pub angles: Vec<UploadAngle>,
    /// The token that uploads it (none in the single-user mode) and its allowance in bytes
    /// per 24 h: checked and charged in the storing transaction, so that parallel uploads
    /// cannot overshoot it.
    pub token_id: Option<String>,
    pub daily_bytes: Option<i64>,
    /// The lab's quota of stored upload bytes (`max_upload_bytes`), checked in the storing
    /// transaction (none: not checked).
    pub lab_max_upload_bytes: Option<i64>,
}

/// An upload as stored (without its bytes).
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct UploadRecord {
    pub id: String,
    pub job_id: String,
    /// Unix milliseconds.
    pub created_at: i64,
    pub file_name: Option<String>,
    /// SHA-256 (hex) of the bytes as received.
    pub sha256: String,
    pub bytes: i64,
    pub thetas: Vec<f64>,
    /// Its points are seq_first..=seq_last of the job's series.
    pub seq_first: i64,
    pub seq_last: i64,
    /// Format, encoding, decimal separator, columns and units, every conversion constant,
    /// and what was derived per angle (η12_SS, noise).
    #[schema(value_type = Object)]
    pub provenance: serde_json::Value,
}

/// An angle with data, for the analysis: its points and the metadata of its upload.
#[derive(Debug, Clone)]
pub struct StoredAngle {
    pub theta_deg: f64,
    pub points: Measured,
    pub meta: serde_json::Value,
}

/// A job's analysis as the summaries table keeps it (JSON documents).
#[derive(Debug, Clone, PartialEq)]
pub struct Analysis {
    pub summary: serde_json::Value,
    /// Standard errors and their sources.
    pub accuracy: serde_json::Value,
    /// `{wall_s, cpu_s, points}`.
    pub timing: serde_json::Value,
}

/// The analysis run inside the upload's transaction: every angle with data (this upload's
/// included) → its [`Analysis`].
pub type Analyse<'a> = &'a (dyn Fn(&[StoredAngle]) -> Analysis + Sync);

fn upload(row: &SqliteRow) -> Result<UploadRecord> {
    let json = |c: &str| -> Result<serde_json::Value> {
        let t: String = row.try_get(c)?;
        serde_json::from_str(&t).map_err(|e| StoreError::Corrupt(format!("uploads.{c}: {e}")))
    };
    let thetas = serde_json::from_value(json("thetas")?)
        .map_err(|e| StoreError::Corrupt(format!("uploads.thetas: {e}")))?;
    Ok(UploadRecord {
        id: row.try_get("id")?,
        job_id: row.try_get("job_id")?,
        created_at: row.try_get("created_at")?,
        file_name: row.try_get("file_name")?,
        sha256: row.try_get("sha256")?,
        bytes: row.try_get("bytes")?,
        thetas,
        seq_first: row.try_get("seq_first")?,
        seq_last: row.try_get("seq_last")?,
        provenance: json("provenance")?,
    })
}

const UPLOAD_COLUMNS: &str =
    "id, job_id, created_at, file_name, sha256, bytes, thetas, seq_first, seq_last, provenance";

/// What is stored of a job before an upload: the metadata of its angles with data, their
/// points, the next sequence number and how many uploads it has (the last two tell the
/// writing transaction whether another upload came in between).
struct Prior {
    metas: Vec<serde_json::Value>,
    /// The stored points of each angle, as columns.
    angles: Vec<Measured>,
    next_seq: i64,
    uploads: i64,
}

/// One block row, ready to insert.
struct BlockRow {
    seq_first: i64,
    seq_last: i64,
    theta_deg: f64,
    strain_min: f64,
    strain_max: f64,
    n: i64,
    data: Vec<u8>,
}

/// A new upload's points numbered from the job's next sequence number, and encoded.
struct Staged {
    angles: Vec<Measured>,
    blocks: Vec<BlockRow>,
    points: i64,
}

/// The summary, progress and status of the job after the upload.
struct After {
    analysis: Analysis,
    angles_with_data: usize,
    /// Uploads of the job when [`Prior`] was read.
    prior_uploads: i64,
}

/// Why a writing transaction gave up.
enum Stale {
    /// Another upload of the job was stored since [`Prior`] was read: start again.
    Again,
    /// Another upload of the job is being staged: wait for it, then start again.
    Staging,
}

/// Bytes written per transaction of a staged upload (the file's bytes in parts of this
/// size, point blocks in batches of about this size): each holds the write lock for a few
/// tens of ms, so other writers interleave with a 30 MB upload.
pub const STAGE_TX_BYTES: usize = 4 << 20;

/// Removes a staged upload's rows if the upload ends without its final transaction (the
/// request's future dropped half way): `id` is taken out once the upload is settled.
struct StagingGuard {
    store: Store,
    id: Option<String>,
}

impl Drop for StagingGuard {
    fn drop(&mut self) {
        if let (Some(id), Ok(rt)) = (self.id.take(), tokio::runtime::Handle::try_current()) {
            let store = self.store.clone();
            rt.spawn(async move {
                if let Err(e) = super::retry_busy(|| store.discard_staging(&id)).await {
                    tracing::warn!(upload = %id, error = %e,
                        "a dropped upload's staged rows stay until the next start");
                }
            });
        }
    }
}

impl Store {
    /// Store an upload of an experiment awaiting data, all or nothing. `total_angles`: the
    /// protocol's; once each has data the job succeeds. Returns the upload, the job after it
    /// and the stored points (with their sequence numbers) for the live feed.
    ///
    /// The rows are written in short transactions (see [`STAGE_TX_BYTES`]) so that other
    /// writers interleave: a small one reserves the upload's sequence numbers
    /// (`upload_staging`), several write the file's bytes and the point blocks, invisible
    /// while the reservation stands, and a small final one checks the allowance and quota and
    /// makes the upload visible. Whatever fails after the reservation removes what was
    /// staged at once; what a crash leaves is removed when `serve` starts
    /// ([`Store::remove_staged_uploads`]).
    pub async fn insert_upload(
        &self,
        job_id: &str,
        total_angles: usize,
        mut new: NewUpload<'_>,
        analyse: Analyse<'_>,
    ) -> Result<(UploadRecord, JobRecord, Vec<(u64, Measured)>)> {
        let mut angles = std::mem::take(&mut new.angles);
        // Another upload of the same job racing this one: a few rounds, then give up.
        let mut rounds = 0;
        while rounds < 5 {
            // One upload of a job is staged at a time: wait for another one's end.
            self.wait_for_staging(job_id).await?;
            let prior = self.prior(job_id).await?;
            refuse_repeated_angles(&prior.metas, &angles)?;
            memory_phase(job_id, "prior read");
            let staged = stage(prior.next_seq, std::mem::take(&mut angles))?;
            memory_phase(job_id, "blocks encoded");
            let (after, staged) = analyse_all(prior, staged, &new.provenance, analyse);
            memory_phase(job_id, "analysed");
            let reserved =
                super::retry_busy(|| self.reserve_upload(job_id, &staged, &after)).await?;
            let id = match reserved {
                Ok(id) => id,
                Err(stale) => {
                    if matches!(stale, Stale::Again) {
                        rounds += 1;
                    }
                    angles = unstage(staged);
                    continue;
                }
            };
            // From here on, what is staged goes if this future ends without the final
            // transaction (an error, or the request dropped).
            let mut guard = StagingGuard {
                store: self.clone(),
                id: Some(id.clone()),
            };
            let written = self
                .write_staged(job_id, &id, total_angles, &new, &staged, &after)
                .await;
            memory_phase(job_id, "written");
            match written {
                Ok(Ok(())) => {
                    guard.id = None;
                    let record = self.upload(job_id, &id).await?;
                    let job = self.job(job_id).await?;
                    let mut seq = record.seq_first as u64;
                    let points = staged
                        .angles
                        .into_iter()
                        .map(|m| {
                            let first = seq;
                            seq += m.len() as u64;
                            (first, m)
                        })
                        .collect();
                    return Ok((record, job, points));
                }
                Ok(Err(_)) => {
                    guard.id = None;
                    super::retry_busy(|| self.discard_staging(&id)).await?;
                    rounds += 1;
                    // Back to the points as converted (their numbers are given again).
                    angles = unstage(staged);
                }
                Err(e) => {
                    guard.id = None;
                    if let Err(d) = super::retry_busy(|| self.discard_staging(&id)).await {
                        tracing::warn!(upload = %id, error = %d,
                            "a failed upload's staged rows stay until the next start");
                    }
                    // The job deleted while its upload was staged: its rows went with it.
                    if matches!(self.job(job_id).await, Err(StoreError::NotFound)) {
                        return Err(StoreError::NotFound);
                    }
                    return Err(e);
                }
            }
        }
        Err(StoreError::Conflict(
            "other uploads to this job kept arriving while this one was stored: send it again"
                .into(),
        ))
    }

    /// Wait (up to [`super::BUSY_RETRY_FOR`]) while another upload of the job is staged.
    async fn wait_for_staging(&self, job_id: &str) -> Result<()> {
        let start = std::time::Instant::now();
        loop {
            let n: i64 = sqlx::query("SELECT COUNT(*) AS n FROM upload_staging WHERE job_id = ?")
                .bind(job_id)
                .fetch_one(&self.pool)
                .await?
                .try_get("n")?;
            if n == 0 {
                return Ok(());
            }
            if start.elapsed() > super::BUSY_RETRY_FOR {
                return Err(StoreError::Conflict(
                    "another upload to this job is still being stored: send this one again later"
                        .into(),
                ));
            }
            tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        }
    }

    /// The first, small transaction: checks that nothing changed since [`Prior`] was read
    /// and no other upload of the job is staged, then reserves the upload's sequence numbers.
    /// Returns the upload's id.
    async fn reserve_upload(
        &self,
        job_id: &str,
        staged: &Staged,
        after: &After,
    ) -> Result<std::result::Result<String, Stale>> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let row = sqlx::query(
            "SELECT kind, status, (SELECT COUNT(*) FROM uploads WHERE job_id = ?1) AS uploads, \
             (SELECT COUNT(*) FROM upload_staging WHERE job_id = ?1) AS staging \
             FROM jobs WHERE id = ?1",
        )
        .bind(job_id)
        .fetch_optional(&mut *tx)
        .await?
        .ok_or(StoreError::NotFound)?;
        takes_data(
            &row.try_get::<String, _>("kind")?,
            &row.try_get::<String, _>("status")?,
        )?;
        if row.try_get::<i64, _>("staging")? > 0 {
            return Ok(Err(Stale::Staging));
        }
        let first = staged.blocks.first().map_or(0, |b| b.seq_first);
        if row.try_get::<i64, _>("uploads")? != after.prior_uploads
            || Self::next_seq(&mut *tx, job_id).await? != first
        {
            return Ok(Err(Stale::Again));
        }
        let id = uuid::Uuid::new_v4().to_string();
        sqlx::query(
            "INSERT INTO upload_staging (id, job_id, seq_first, seq_last, created_at) \
             VALUES (?, ?, ?, ?, ?)",
        )
        .bind(&id)
        .bind(job_id)
        .bind(first)
        .bind(first + staged.points - 1)
        .bind(now_ms())
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Ok(id))
    }

    /// The staged writes (the file's bytes, the point blocks; a transaction each
    /// [`STAGE_TX_BYTES`]), then the final transaction.
    async fn write_staged(
        &self,
        job_id: &str,
        id: &str,
        total_angles: usize,
        new: &NewUpload<'_>,
        staged: &Staged,
        after: &After,
    ) -> Result<std::result::Result<(), Stale>> {
        for (part, bytes) in new.content.chunks(STAGE_TX_BYTES).enumerate() {
            super::retry_busy(|| async {
                sqlx::query(
                    "INSERT INTO upload_parts (upload_id, job_id, part, data) VALUES (?, ?, ?, ?)",
                )
                .bind(id)
                .bind(job_id)
                .bind(part as i64)
                .bind(bytes)
                .execute(&self.pool)
                .await?;
                Ok(())
            })
            .await?;
        }
        memory_phase(job_id, "file staged");
        let mut rest = &staged.blocks[..];
        while !rest.is_empty() {
            let mut k = 0;
            let mut bytes = 0;
            while k < rest.len() && (k == 0 || bytes + rest[k].data.len() <= STAGE_TX_BYTES) {
                bytes += rest[k].data.len();
                k += 1;
            }
            let (batch, more) = rest.split_at(k);
            super::retry_busy(|| self.write_blocks(job_id, batch)).await?;
            rest = more;
        }
        memory_phase(job_id, "blocks staged");
        super::retry_busy(|| self.finish_upload(job_id, id, total_angles, new, staged, after)).await
    }

    /// One transaction of staged point blocks.
    async fn write_blocks(&self, job_id: &str, batch: &[BlockRow]) -> Result<()> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        for b in batch {
            sqlx::query(
                "INSERT INTO point_blocks (job_id, seq_first, seq_last, theta_deg, strain_min, \
                 strain_max, n, data) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(job_id)
            .bind(b.seq_first)
            .bind(b.seq_last)
            .bind(b.theta_deg)
            .bind(b.strain_min)
            .bind(b.strain_max)
            .bind(b.n)
            .bind(b.data.as_slice())
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Remove a staged upload: its reservation, its point blocks and its file's parts (one
    /// transaction; freeing pages writes little). Nothing staged under `id`: nothing done.
    pub(super) async fn discard_staging(&self, id: &str) -> Result<()> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let row =
            sqlx::query("SELECT job_id, seq_first, seq_last FROM upload_staging WHERE id = ?")
                .bind(id)
                .fetch_optional(&mut *tx)
                .await?;
        if let Some(row) = row {
            sqlx::query("DELETE FROM point_blocks WHERE job_id = ? AND seq_first BETWEEN ? AND ?")
                .bind(row.try_get::<String, _>("job_id")?)
                .bind(row.try_get::<i64, _>("seq_first")?)
                .bind(row.try_get::<i64, _>("seq_last")?)
                .execute(&mut *tx)
                .await?;
            sqlx::query("DELETE FROM upload_staging WHERE id = ?")
                .bind(id)
                .execute(&mut *tx)
                .await?;
        }
        sqlx::query(
            "DELETE FROM upload_parts WHERE upload_id = ? \
             AND upload_id NOT IN (SELECT id FROM uploads)",
        )
        .bind(id)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(())
    }

    /// Remove what uploads interrupted by a crash staged (their reservations, point blocks
    /// and file parts): run by `serve` at start, once it holds the database, before it takes
    /// requests (an upload of another process would otherwise lose its staged rows).
    /// Returns how many uploads were removed.
    pub async fn remove_staged_uploads(&self) -> Result<usize> {
        let ids: Vec<String> = sqlx::query("SELECT id FROM upload_staging")
            .fetch_all(&self.pool)
            .await?
            .iter()
            .map(|r| r.try_get("id"))
            .collect::<std::result::Result<_, _>>()?;
        for id in &ids {
            super::retry_busy(|| self.discard_staging(id)).await?;
        }
        // Parts without an upload or a reservation (none are made so; kept for safety).
        super::retry_busy(|| async {
            sqlx::query(
                "DELETE FROM upload_parts WHERE upload_id NOT IN (SELECT id FROM uploads) \
                 AND upload_id NOT IN (SELECT id FROM upload_staging)",
            )
            .execute(&self.pool)
            .await?;
            Ok(())
        })
        .await?;
        Ok(ids.len())
    }

    /// The job's stored angles and points; refuses a job that takes no data.
    async fn prior(&self, job_id: &str) -> Result<Prior> {
        let row = sqlx::query("SELECT kind, status FROM jobs WHERE id = ?")
            .bind(job_id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or(StoreError::NotFound)?;
        takes_data(
            &row.try_get::<String, _>("kind")?,
            &row.try_get::<String, _>("status")?,
        )?;
        let rows =
            sqlx::query("SELECT provenance FROM uploads WHERE job_id = ? ORDER BY seq_first")
                .bind(job_id)
                .fetch_all(&self.pool)
                .await?;
        let mut metas: Vec<serde_json::Value> = Vec::new();
        for r in &rows {
            let text: String = r.try_get("provenance")?;
            let p: serde_json::Value = serde_json::from_str(&text)
                .map_err(|e| StoreError::Corrupt(format!("uploads.provenance: {e}")))?;
            if let Some(list) = p["angles"].as_array() {
                metas.extend(list.iter().cloned());
            }
        }
        let next_seq = Self::next_seq(&self.pool, job_id).await?;
        // Page by page into columns: 24 bytes a stored point, not a Point each.
        let mut angles: Vec<Measured> = Vec::new();
        let mut after = -1;
        loop {
            let page = self
                .points_page(job_id, after, &SeriesFilter::default(), 100_000)
                .await?;
            let Some(last) = page.last() else { break };
            after = last.seq as i64;
            for p in &page {
                // An angle's points, or a program's (keyed by its index).
                let key = Measured::key_of(p);
                let k = match angles.iter().position(|m| m.theta_deg == key) {
                    Some(k) => k,
                    None => {
                        let mut m = Measured::with_capacity(key, 0);
                        (m.eta12_err, m.eta32_err) = (p.eta12_err, p.eta32_err);
                        angles.push(m);
                        angles.len() - 1
                    }
                };
                angles[k].push_point(p);
            }
        }
        Ok(Prior {
            metas,
            angles,
            next_seq,
            uploads: rows.len() as i64,
        })
    }

    /// The final, small transaction: checks (the job, the reservation, nothing stored
    /// meanwhile, the token's allowance, the lab's quota), then the upload's row, the
    /// summary and the job; deleting the reservation makes the staged blocks visible.
    async fn finish_upload(
        &self,
        job_id: &str,
        id: &str,
        total_angles: usize,
        new: &NewUpload<'_>,
        staged: &Staged,
        after: &After,
    ) -> Result<std::result::Result<(), Stale>> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let row = sqlx::query(
            "SELECT kind, status, lab, (SELECT COUNT(*) FROM uploads WHERE job_id = ?1) AS uploads, \
             (SELECT COUNT(*) FROM upload_staging WHERE id = ?2) AS reserved \
             FROM jobs WHERE id = ?1",
        )
        .bind(job_id)
        .bind(id)
        .fetch_optional(&mut *tx)
        .await?
        .ok_or(StoreError::NotFound)?;
        takes_data(
            &row.try_get::<String, _>("kind")?,
            &row.try_get::<String, _>("status")?,
        )?;
        let lab: String = row.try_get("lab")?;
        let first = staged.blocks.first().map_or(0, |b| b.seq_first);
        if row.try_get::<i64, _>("reserved")? != 1 {
            return Err(StoreError::Conflict(
                "the upload's staged rows were removed while it was stored: send it again".into(),
            ));
        }
        if row.try_get::<i64, _>("uploads")? != after.prior_uploads {
            return Ok(Err(Stale::Again));
        }
        let size = new.content.len() as i64;
        if let (Some(token), Some(limit)) = (&new.token_id, new.daily_bytes) {
            let used: i64 = sqlx::query(
                "SELECT COALESCE(SUM(bytes), 0) AS used FROM upload_usage WHERE token_id = ? AND at > ?",
            )
            .bind(token)
            .bind(now_ms() - 86_400_000)
            .fetch_one(&mut *tx)
            .await?
            .try_get("used")?;
            if used + size > limit {
                return Err(StoreError::LimitReached(format!(
                    "this file ({size} bytes) would take the token over its {limit} bytes per 24 h ({used} used)"
                )));
            }
            sqlx::query("INSERT INTO upload_usage (token_id, at, bytes) VALUES (?, ?, ?)")
                .bind(token)
                .bind(now_ms())
                .bind(size)
                .execute(&mut *tx)
                .await?;
        }
        if let Some(limit) = new.lab_max_upload_bytes {
            let used: i64 = sqlx::query(LAB_UPLOAD_BYTES)
                .bind(&lab)
                .fetch_one(&mut *tx)
                .await?
                .try_get("used")?;
            if used.saturating_add(size) > limit {
                return Err(StoreError::QuotaReached(upload_quota(
                    &lab, used, size, limit,
                )));
            }
        }
        let now = now_ms();
        let thetas: Vec<f64> = staged.angles.iter().map(|a| a.theta_deg).collect();
        sqlx::query(
            "INSERT INTO uploads (id, job_id, created_at, file_name, sha256, bytes, content, thetas, \
             seq_first, seq_last, provenance, token_id) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(id)
        .bind(job_id)
        .bind(now)
        .bind(&new.file_name)
        .bind(&new.sha256)
        .bind(size)
        // The bytes are in `upload_parts`.
        .bind(&[][..] as &[u8])
        .bind(serde_json::Value::from(thetas).to_string())
        .bind(first)
        .bind(first + staged.points - 1)
        .bind(new.provenance.to_string())
        .bind(&new.token_id)
        .execute(&mut *tx)
        .await?;
        let Analysis {
            summary,
            accuracy,
            timing,
        } = &after.analysis;
        sqlx::query(
            "INSERT INTO summaries (job_id, summary, accuracy, timing) VALUES (?, ?, ?, ?) \
             ON CONFLICT (job_id) DO UPDATE SET summary = excluded.summary, \
             accuracy = excluded.accuracy, timing = excluded.timing",
        )
        .bind(job_id)
        .bind(summary.to_string())
        .bind(accuracy.to_string())
        .bind(timing.to_string())
        .execute(&mut *tx)
        .await?;
        let complete = after.angles_with_data >= total_angles;
        sqlx::query(
            "UPDATE jobs SET points = points + ?1, progress = ?2, \
             status = CASE WHEN ?3 THEN 'succeeded' ELSE status END, \
             started_at = COALESCE(started_at, ?4), \
             finished_at = CASE WHEN ?3 THEN ?4 ELSE finished_at END WHERE id = ?5",
        )
        .bind(staged.points)
        .bind(after.angles_with_data as f64 / total_angles.max(1) as f64)
        .bind(complete)
        .bind(now)
        .bind(job_id)
        .execute(&mut *tx)
        .await?;
        sqlx::query("DELETE FROM upload_staging WHERE id = ?")
            .bind(id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(Ok(()))
    }

    /// Bytes of upload files a lab stores.
    pub async fn lab_upload_bytes(&self, lab: &str) -> Result<i64> {
        Ok(sqlx::query(LAB_UPLOAD_BYTES)
            .bind(lab)
            .fetch_one(&self.pool)
            .await?
            .try_get("used")?)
    }

    /// A job's uploads, oldest first.
    pub async fn uploads(&self, job_id: &str) -> Result<Vec<UploadRecord>> {
        let rows = sqlx::query(sqlx::AssertSqlSafe(format!(
            "SELECT {UPLOAD_COLUMNS} FROM uploads WHERE job_id = ? ORDER BY created_at, seq_first"
        )))
        .bind(job_id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(upload).collect()
    }

    pub async fn upload(&self, job_id: &str, id: &str) -> Result<UploadRecord> {
        let row = sqlx::query(sqlx::AssertSqlSafe(format!(
            "SELECT {UPLOAD_COLUMNS} FROM uploads WHERE job_id = ? AND id = ?"
        )))
        .bind(job_id)
        .bind(id)
        .fetch_optional(&self.pool)
        .await?
        .ok_or(StoreError::NotFound)?;
        upload(&row)
    }

    /// The bytes of an upload as received.
    pub async fn upload_content(&self, job_id: &str, id: &str) -> Result<Vec<u8>> {
        let row = sqlx::query("SELECT content FROM uploads WHERE job_id = ? AND id = ?")
            .bind(job_id)
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or(StoreError::NotFound)?;
        let content: Vec<u8> = row.try_get("content")?;
        if !content.is_empty() {
            return Ok(content);
        }
        self.upload_parts(&self.pool, id).await
    }

    /// The bytes of an upload stored in parts (empty if it has none).
    pub(super) async fn upload_parts<'e, E>(&self, executor: E, id: &str) -> Result<Vec<u8>>
    where
        E: sqlx::Executor<'e, Database = sqlx::Sqlite>,
    {
        let rows = sqlx::query("SELECT data FROM upload_parts WHERE upload_id = ? ORDER BY part")
            .bind(id)
            .fetch_all(executor)
            .await?;
        let mut out = Vec::new();
        for r in &rows {
            out.extend_from_slice(r.try_get::<&[u8], _>("data")?);
        }
        Ok(out)
    }

    /// Points of seq in (after, last] with their raw channels, at most `limit`.
    pub async fn points_with_raw(
        &self,
        job_id: &str,
        after: i64,
        last: i64,
        limit: i64,
    ) -> Result<Vec<(Point, Option<String>)>> {
        let rows = sqlx::query(sqlx::AssertSqlSafe(format!(
            "SELECT {COLUMNS}, raw FROM points WHERE job_id = ? AND seq > ? AND seq <= ? \
             ORDER BY seq LIMIT ?"
        )))
        .bind(job_id)
        .bind(after)
        .bind(last)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        let mut out = rows
            .iter()
            .map(|r| Ok((point(r)?, r.try_get("raw")?)))
            .collect::<Result<Vec<(Point, Option<String>)>>>()?;
        let mut from_blocks = Vec::new();
        self.block_points(
            job_id,
            after,
            last,
            &SeriesFilter::default(),
            limit,
            &mut |p, (raw, i)| from_blocks.push((*p, Some(raw.json(i)))),
        )
        .await?;
        if !from_blocks.is_empty() {
            out.extend(from_blocks);
            out.sort_by_key(|(p, _)| p.seq);
            out.truncate(usize::try_from(limit).unwrap_or(usize::MAX));
        }
        Ok(out)
    }
}

/// The process's peak resident memory so far (VmHWM), MiB, where Linux tells it.
pub fn peak_rss_mib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb >> 10)
}

/// A debug line with the peak memory after a phase of an upload
/// (`RUST_LOG=shearlab::upload_memory=debug`; `benches/upload_load.py --phases`).
pub fn memory_phase(job_id: &str, phase: &str) {
    tracing::debug!(target: "shearlab::upload_memory", job_id, phase, vm_hwm_mib = ?peak_rss_mib());
}

/// Bytes of upload files a lab stores.
const LAB_UPLOAD_BYTES: &str = "SELECT COALESCE(SUM(u.bytes), 0) AS used FROM uploads u \
    JOIN jobs j ON j.id = u.job_id WHERE j.lab = ?";

/// The lab's upload-bytes quota, passed.
pub fn upload_quota(lab: &str, used: i64, asked: i64, limit: i64) -> QuotaExceeded {
    QuotaExceeded {
        quota: "max_upload_bytes",
        used,
        asked,
        limit,
        message: format!(
            "the lab {lab} stores {used} bytes of upload files; this file's {asked} bytes \
             would pass its quota of {limit} (max_upload_bytes): delete experiments or ask \
             for a larger quota"
        ),
    }
}

/// Only an experiment awaiting data takes a file.
fn takes_data(kind: &str, status: &str) -> Result<()> {
    if kind != "experiment" {
        return Err(StoreError::Conflict(format!(
            "the job is of kind {kind:?}: data are uploaded to experiments only"
        )));
    }
    if status != "awaiting_data" {
        return Err(StoreError::Conflict(format!(
            "the job is {status}: it takes no more data"
        )));
    }
    Ok(())
}

/// An angle is uploaded once.
fn refuse_repeated_angles(metas: &[serde_json::Value], angles: &[UploadAngle]) -> Result<()> {
    for a in angles {
        if metas
            .iter()
            .any(|m| m["theta_deg"].as_f64() == Some(a.theta_deg))
        {
            // A program's points are keyed by its index.
            let what = match a.points.program {
                Some(_) => format!("program {}", a.theta_deg),
                None => format!("theta_deg = {}", a.theta_deg),
            };
            return Err(StoreError::Conflict(format!(
                "{what} already has data; delete the job to start over"
            )));
        }
    }
    Ok(())
}

/// Number the points from `next_seq` and encode them in blocks of [`BLOCK_POINTS`]; the
/// raw channels go into the blocks (and are dropped), the columns stay for the analysis.
fn stage(next_seq: i64, angles: Vec<UploadAngle>) -> Result<Staged> {
    let mut seq = next_seq;
    let mut blocks = Vec::new();
    let mut out = Vec::with_capacity(angles.len());
    for a in angles {
        let m = a.points;
        blocks::check_measured(&m, &a.raw).map_err(StoreError::Corrupt)?;
        let n = m.len();
        for start in (0..n).step_by(BLOCK_POINTS) {
            let range = start..(start + BLOCK_POINTS).min(n);
            let strains = &m.strain[range.clone()];
            blocks.push(BlockRow {
                seq_first: seq + start as i64,
                seq_last: seq + range.end as i64 - 1,
                theta_deg: a.theta_deg,
                strain_min: strains.iter().copied().fold(f64::INFINITY, f64::min),
                strain_max: strains.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                n: range.len() as i64,
                data: blocks::encode_measured(&m, range, &a.raw),
            });
        }
        seq += n as i64;
        out.push(m);
    }
    Ok(Staged {
        angles: out,
        blocks,
        points: seq - next_seq,
    })
}

/// The points back as converted, for another round after a race (their raw channels come
/// back from the blocks).
fn unstage(staged: Staged) -> Vec<UploadAngle> {
    let mut raws: Vec<RawColumns> = Vec::new();
    for m in &staged.angles {
        let mut raw = RawColumns::default();
        for b in staged.blocks.iter().filter(|b| b.theta_deg == m.theta_deg) {
            if let Ok(block) = blocks::decode(&b.data, b.seq_first as u64) {
                raw.lines.extend(block.raw.lines);
                if raw.columns.is_empty() {
                    raw.columns = block.raw.columns;
                } else {
                    for (to, (_, from)) in raw.columns.iter_mut().zip(block.raw.columns) {
                        to.1.extend(from);
                    }
                }
            }
        }
        raws.push(raw);
    }
    staged
        .angles
        .into_iter()
        .zip(raws)
        .map(|(points, raw)| UploadAngle {
            theta_deg: points.theta_deg,
            points,
            raw,
        })
        .collect()
}

/// Analyse every angle with data, this upload's included; the new points come back out.
fn analyse_all(
    prior: Prior,
    staged: Staged,
    provenance: &serde_json::Value,
    analyse: Analyse<'_>,
) -> (After, Staged) {
    let Prior {
        mut metas,
        angles: stored,
        uploads,
        ..
    } = prior;
    let new_count = staged.angles.len();
    if let Some(list) = provenance["angles"].as_array() {
        metas.extend(list.iter().cloned());
    }
    let mut angles: Vec<StoredAngle> = metas
        .iter()
        .map(|m| {
            let theta_deg = m["theta_deg"].as_f64().unwrap_or(f64::NAN);
            StoredAngle {
                theta_deg,
                points: Measured::with_capacity(theta_deg, 0),
                meta: m.clone(),
            }
        })
        .collect();
    for m in stored {
        if let Some(a) = angles.iter_mut().find(|a| a.theta_deg == m.theta_deg) {
            a.points = m;
        }
    }
    let Staged {
        angles: new_angles,
        blocks,
        points: count,
    } = staged;
    let mut order = Vec::with_capacity(new_count);
    for pts in new_angles {
        let theta = pts.theta_deg;
        if let Some(a) = angles.iter_mut().find(|a| a.theta_deg == theta) {
            a.points = pts;
        } else {
            angles.push(StoredAngle {
                theta_deg: theta,
                points: pts,
                meta: serde_json::Value::Null,
            });
        }
        order.push(theta);
    }
    let analysis = analyse(&angles);
    let angles_with_data = angles.len();
    let back = order
        .into_iter()
        .map(|theta| {
            angles
                .iter_mut()
                .find(|a| a.theta_deg == theta)
                .map(|a| std::mem::take(&mut a.points))
                .unwrap_or_else(|| Measured::with_capacity(theta, 0))
        })
        .collect();
    (
        After {
            analysis,
            angles_with_data,
            prior_uploads: uploads,
        },
        Staged {
            angles: back,
            blocks,
            points: count,
        },
    )
}
