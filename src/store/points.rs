//! Series storage: one row per point, keyed by (job, seq). Inserting the same sequence
//! number twice is a no-op, so a job re-run after a crash (deterministic engines produce the
//! same points) neither loses nor duplicates points.

use sqlx::Row;
use sqlx::sqlite::SqliteRow;

use super::{Result, Store, StoreError};
use crate::series::Point;

/// Which points of a job to read.
#[derive(Debug, Clone, Default)]
pub struct SeriesFilter {
    pub theta_deg: Option<f64>,
    pub from_strain: Option<f64>,
    pub to_strain: Option<f64>,
}

pub(super) fn point(row: &SqliteRow) -> Result<Point> {
    let seq: i64 = row.try_get("seq")?;
    let f = |c: &str| -> Result<f64> { Ok(row.try_get::<f64, _>(c)?) };
    // NULL parts: a measured point (experiment) has only the totals.
    let part = |c: &str| -> Result<Option<f64>> { Ok(row.try_get::<Option<f64>, _>(c)?) };
    let only_totals = part("eta12_h")?.is_none();
    let g = |c: &str| -> Result<f64> { Ok(part(c)?.unwrap_or(f64::NAN)) };
    Ok(Point {
        theta_deg: f("theta_deg")?,
        seq: u64::try_from(seq).map_err(|_| StoreError::Corrupt(format!("negative seq {seq}")))?,
        strain: f("strain")?,
        eta12: f("eta12")?,
        eta32: f("eta32")?,
        eta12_h: g("eta12_h")?,
        eta12_c: g("eta12_c")?,
        eta32_h: g("eta32_h")?,
        eta32_c: g("eta32_c")?,
        xi: g("xi")?,
        eta12_err: row.try_get("eta12_err")?,
        eta32_err: row.try_get("eta32_err")?,
        fabric: [
            g("a11")?,
            g("a22")?,
            g("a33")?,
            g("a12")?,
            g("a13")?,
            g("a23")?,
        ],
        only_totals,
    })
}

/// Rows per INSERT statement (19 parameters each, far below SQLite's limit).
pub const ROWS_PER_INSERT: usize = 64;

/// `INSERT OR IGNORE … VALUES (…), (…)` for `rows` rows; the full-size one is built once.
fn insert_sql(rows: usize) -> String {
    static FULL: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    let build = |rows: usize| {
        let row = format!("({})", vec!["?"; 19].join(", "));
        format!(
            "INSERT OR IGNORE INTO points (job_id, seq, theta_deg, strain, eta12, eta32, eta12_h, \
             eta12_c, eta32_h, eta32_c, xi, eta12_err, eta32_err, a11, a22, a33, a12, a13, a23) VALUES {}",
            vec![row; rows].join(", ")
        )
    };
    if rows == ROWS_PER_INSERT {
        FULL.get_or_init(|| build(ROWS_PER_INSERT)).clone()
    } else {
        build(rows)
    }
}

type Query<'q> = sqlx::query::Query<'q, sqlx::Sqlite, sqlx::sqlite::SqliteArguments>;

/// Bind one point's 19 values in the order of [`insert_sql`]; a measured point's missing
/// parts are NULL.
pub(super) fn bind_point<'q>(q: Query<'q>, job_id: &str, p: &Point) -> Query<'q> {
    let part = |v: f64| (!p.only_totals).then_some(v);
    let mut q = q
        .bind(job_id)
        .bind(p.seq as i64)
        .bind(p.theta_deg)
        .bind(p.strain)
        .bind(p.eta12)
        .bind(p.eta32)
        .bind(part(p.eta12_h))
        .bind(part(p.eta12_c))
        .bind(part(p.eta32_h))
        .bind(part(p.eta32_c))
        .bind(part(p.xi))
        .bind(p.eta12_err)
        .bind(p.eta32_err);
    for a in p.fabric {
        q = q.bind(part(a));
    }
    q
}

pub(super) const COLUMNS: &str = "seq, theta_deg, strain, eta12, eta32, eta12_h, eta12_c, eta32_h, eta32_c, xi, eta12_err, eta32_err, a11, a22, a33, a12, a13, a23";

const SELECT: &str = "SELECT seq, theta_deg, strain, eta12, eta32, eta12_h, eta12_c, eta32_h, eta32_c, xi, \
    eta12_err, eta32_err, a11, a22, a33, a12, a13, a23 FROM points \
    WHERE job_id = ?1 AND seq > ?2 AND (?3 IS NULL OR theta_deg = ?3) \
    AND (?4 IS NULL OR strain >= ?4) AND (?5 IS NULL OR strain <= ?5) ORDER BY seq LIMIT ?6";

impl Store {
    /// Store a batch in one transaction, if `owner` still holds the job's lease (a worker
    /// whose job was re-queued writes nothing); returns how many points were new. Rows go
    /// in multi-row statements of [`ROWS_PER_INSERT`].
    pub async fn insert_points(&self, job_id: &str, owner: &str, batch: &[Point]) -> Result<u64> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let holds = sqlx::query("SELECT 1 FROM jobs WHERE id = ? AND lease_owner = ?")
            .bind(job_id)
            .bind(owner)
            .fetch_optional(&mut *tx)
            .await?;
        if holds.is_none() {
            return Err(StoreError::Conflict(
                "the job's lease is held by another worker".into(),
            ));
        }
        let mut new = 0;
        for chunk in batch.chunks(ROWS_PER_INSERT) {
            let sql = insert_sql(chunk.len());
            let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
            for p in chunk {
                q = bind_point(q, job_id, p);
            }
            new += q.execute(&mut *tx).await?.rows_affected();
        }
        sqlx::query("UPDATE jobs SET points = points + ? WHERE id = ?")
            .bind(new as i64)
            .bind(job_id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(new)
    }

    /// Up to `limit` points with seq > `after_seq` matching `filter`, in seq order.
    pub async fn points_page(
        &self,
        job_id: &str,
        after_seq: i64,
        filter: &SeriesFilter,
        limit: i64,
    ) -> Result<Vec<Point>> {
        let rows = sqlx::query(SELECT)
            .bind(job_id)
            .bind(after_seq)
            .bind(filter.theta_deg)
            .bind(filter.from_strain)
            .bind(filter.to_strain)
            .bind(limit)
            .fetch_all(&self.pool)
            .await?;
        rows.iter().map(point).collect()
    }

    /// How many points match, per angle: [(theta_deg, count)].
    pub async fn count_points(
        &self,
        job_id: &str,
        filter: &SeriesFilter,
    ) -> Result<Vec<(f64, i64)>> {
        let rows = sqlx::query(
            "SELECT theta_deg, COUNT(*) AS n FROM points WHERE job_id = ?1 \
             AND (?2 IS NULL OR theta_deg = ?2) AND (?3 IS NULL OR strain >= ?3) \
             AND (?4 IS NULL OR strain <= ?4) GROUP BY theta_deg",
        )
        .bind(job_id)
        .bind(filter.theta_deg)
        .bind(filter.from_strain)
        .bind(filter.to_strain)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| Ok((r.try_get("theta_deg")?, r.try_get("n")?)))
            .collect()
    }

    /// Store the analysis of a finished job (replacing an earlier attempt's).
    pub async fn save_summary(
        &self,
        job_id: &str,
        summary: &serde_json::Value,
        accuracy: &serde_json::Value,
        timing: &serde_json::Value,
    ) -> Result<()> {
        sqlx::query(
            "INSERT INTO summaries (job_id, summary, accuracy, timing) VALUES (?, ?, ?, ?) \
             ON CONFLICT (job_id) DO UPDATE SET summary = excluded.summary, \
             accuracy = excluded.accuracy, timing = excluded.timing",
        )
        .bind(job_id)
        .bind(summary.to_string())
        .bind(accuracy.to_string())
        .bind(timing.to_string())
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// (summary, accuracy, timing) of a job, if it has one.
    pub async fn summary(
        &self,
        job_id: &str,
    ) -> Result<Option<(serde_json::Value, serde_json::Value, serde_json::Value)>> {
        let row = sqlx::query("SELECT summary, accuracy, timing FROM summaries WHERE job_id = ?")
            .bind(job_id)
            .fetch_optional(&self.pool)
            .await?;
        let Some(row) = row else { return Ok(None) };
        let parse = |c: &str| -> Result<serde_json::Value> {
            let t: String = row.try_get(c)?;
            serde_json::from_str(&t).map_err(|e| StoreError::Corrupt(format!("{c}: {e}")))
        };
        Ok(Some((
            parse("summary")?,
            parse("accuracy")?,
            parse("timing")?,
        )))
    }
}
