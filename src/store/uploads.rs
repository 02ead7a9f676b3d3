//! Experiment uploads: one transaction per file stores its points (with their raw channels),
//! the file itself with its provenance, the job's progress and the re-analysed summary — a
//! rejected or failed upload leaves no trace.

use serde::Serialize;
use sqlx::Row;
use sqlx::sqlite::SqliteRow;
use utoipa::ToSchema;

use super::jobs::JobRecord;
use super::points::{COLUMNS, bind_point, point};
use super::{Result, Store, StoreError, now_ms};
use crate::series::Point;

/// One angle of a new upload.
#[derive(Debug, Clone)]
pub struct UploadAngle {
    pub theta_deg: f64,
    pub points: Vec<Point>,
    /// Raw channels of each point (JSON text).
    pub raw: Vec<String>,
}

/// A file to store.
#[derive(Debug, Clone)]
pub struct NewUpload<'a> {
    pub file_name: Option<String>,
    pub sha256: String,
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
    pub points: Vec<Point>,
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

/// Rows per INSERT of points with raw channels (20 parameters each).
const ROWS_PER_INSERT: usize = 48;

impl Store {
    /// Store an upload of an experiment awaiting data, all or nothing. `total_angles`: the
    /// protocol's; once each has data the job succeeds. Returns the upload, the job after it
    /// and the stored points (with their sequence numbers) for the live feed.
    pub async fn insert_upload(
        &self,
        job_id: &str,
        total_angles: usize,
        new: NewUpload<'_>,
        analyse: Analyse<'_>,
    ) -> Result<(UploadRecord, JobRecord, Vec<Point>)> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        if let (Some(token), Some(limit)) = (&new.token_id, new.daily_bytes) {
            let since = now_ms() - 86_400_000;
            let row = sqlx::query(
                "SELECT COALESCE(SUM(bytes), 0) AS used FROM upload_usage WHERE token_id = ? AND at > ?",
            )
            .bind(token)
            .bind(since)
            .fetch_one(&mut *tx)
            .await?;
            let used: i64 = row.try_get("used")?;
            let size = new.content.len() as i64;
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
        let row = sqlx::query("SELECT kind, status FROM jobs WHERE id = ?")
            .bind(job_id)
            .fetch_optional(&mut *tx)
            .await?
            .ok_or(StoreError::NotFound)?;
        let (kind, status): (String, String) = (row.try_get("kind")?, row.try_get("status")?);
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
        // Metadata of the angles already stored, from their uploads.
        let mut metas: Vec<serde_json::Value> = Vec::new();
        let rows =
            sqlx::query("SELECT provenance FROM uploads WHERE job_id = ? ORDER BY seq_first")
                .bind(job_id)
                .fetch_all(&mut *tx)
                .await?;
        for r in rows {
            let text: String = r.try_get("provenance")?;
            let p: serde_json::Value = serde_json::from_str(&text)
                .map_err(|e| StoreError::Corrupt(format!("uploads.provenance: {e}")))?;
            if let Some(list) = p["angles"].as_array() {
                metas.extend(list.iter().cloned());
            }
        }
        for a in &new.angles {
            if metas
                .iter()
                .any(|m| m["theta_deg"].as_f64() == Some(a.theta_deg))
            {
                return Err(StoreError::Conflict(format!(
                    "theta_deg = {} already has data; delete the job to start over",
                    a.theta_deg
                )));
            }
        }
        let next: i64 =
            sqlx::query("SELECT COALESCE(MAX(seq) + 1, 0) AS n FROM points WHERE job_id = ?")
                .bind(job_id)
                .fetch_one(&mut *tx)
                .await?
                .try_get("n")?;
        let mut seq = next;
        let mut stored = Vec::new();
        for a in &new.angles {
            for mut p in a.points.iter().copied() {
                p.seq = seq as u64;
                seq += 1;
                stored.push(p);
            }
        }
        let raws: Vec<&String> = new.angles.iter().flat_map(|a| a.raw.iter()).collect();
        if raws.len() != stored.len() {
            return Err(StoreError::Corrupt(
                "raw channels and points differ in number".into(),
            ));
        }
        for (chunk, raw) in stored
            .chunks(ROWS_PER_INSERT)
            .zip(raws.chunks(ROWS_PER_INSERT))
        {
            let row = format!("({})", vec!["?"; 20].join(", "));
            let sql = format!(
                "INSERT INTO points ({COLUMNS_INSERT}, raw) VALUES {}",
                vec![row; chunk.len()].join(", ")
            );
            let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
            for (p, r) in chunk.iter().zip(raw) {
                q = bind_point(q, job_id, p).bind(r.as_str());
            }
            q.execute(&mut *tx).await?;
        }
        let id = uuid::Uuid::new_v4().to_string();
        let now = now_ms();
        let thetas: Vec<f64> = new.angles.iter().map(|a| a.theta_deg).collect();
        sqlx::query(
            "INSERT INTO uploads (id, job_id, created_at, file_name, sha256, bytes, content, thetas, \
             seq_first, seq_last, provenance, token_id) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(&id)
        .bind(job_id)
        .bind(now)
        .bind(&new.file_name)
        .bind(&new.sha256)
        .bind(new.content.len() as i64)
        .bind(new.content)
        .bind(serde_json::Value::from(thetas.clone()).to_string())
        .bind(next)
        .bind(seq - 1)
        .bind(new.provenance.to_string())
        .bind(&new.token_id)
        .execute(&mut *tx)
        .await?;
        if let Some(list) = new.provenance["angles"].as_array() {
            metas.extend(list.iter().cloned());
        }
        // Re-analyse every angle with data.
        let all = sqlx::query(sqlx::AssertSqlSafe(format!(
            "SELECT {COLUMNS} FROM points WHERE job_id = ? ORDER BY seq"
        )))
        .bind(job_id)
        .fetch_all(&mut *tx)
        .await?;
        let mut angles: Vec<StoredAngle> = metas
            .iter()
            .map(|m| StoredAngle {
                theta_deg: m["theta_deg"].as_f64().unwrap_or(f64::NAN),
                points: Vec::new(),
                meta: m.clone(),
            })
            .collect();
        for r in &all {
            let p = point(r)?;
            match angles.iter_mut().find(|a| a.theta_deg == p.theta_deg) {
                Some(a) => a.points.push(p),
                None => {
                    return Err(StoreError::Corrupt(format!(
                        "points at theta_deg = {} without an upload",
                        p.theta_deg
                    )));
                }
            }
        }
        let Analysis {
            summary,
            accuracy,
            timing,
        } = analyse(&angles);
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
        let complete = angles.len() >= total_angles;
        sqlx::query(
            "UPDATE jobs SET points = points + ?1, progress = ?2, \
             status = CASE WHEN ?3 THEN 'succeeded' ELSE status END, \
             started_at = COALESCE(started_at, ?4), \
             finished_at = CASE WHEN ?3 THEN ?4 ELSE finished_at END WHERE id = ?5",
        )
        .bind(stored.len() as i64)
        .bind(angles.len() as f64 / total_angles.max(1) as f64)
        .bind(complete)
        .bind(now)
        .bind(job_id)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        let record = self.upload(job_id, &id).await?;
        let job = self.job(job_id).await?;
        Ok((record, job, stored))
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
        Ok(row.try_get("content")?)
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
        rows.iter()
            .map(|r| Ok((point(r)?, r.try_get("raw")?)))
            .collect()
    }
}

/// Column list of an INSERT into points, in the order of `bind_point`.
const COLUMNS_INSERT: &str = "job_id, seq, theta_deg, strain, eta12, eta32, eta12_h, eta12_c, \
    eta32_h, eta32_c, xi, eta12_err, eta32_err, a11, a22, a33, a12, a13, a23";
