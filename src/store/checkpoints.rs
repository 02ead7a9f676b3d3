//! Checkpoints of running simulations: one row per (job, track), replaced at every save,
//! written only while the saving worker holds the job's lease, dropped when the job ends.

use std::collections::HashMap;

use sqlx::Row;

use super::{Result, Store, StoreError, now_ms};

impl Store {
    /// Save the latest checkpoint of `track`, if `owner` still holds the job's lease.
    pub async fn save_checkpoint(
        &self,
        job_id: &str,
        owner: &str,
        track: &str,
        strain: f64,
        data: &[u8],
    ) -> Result<()> {
        let saved = sqlx::query(
            "INSERT INTO checkpoints (job_id, track, strain, data, saved_at) \
             SELECT ?1, ?2, ?3, ?4, ?5 WHERE EXISTS \
               (SELECT 1 FROM jobs WHERE id = ?1 AND lease_owner = ?6) \
             ON CONFLICT (job_id, track) DO UPDATE SET \
               strain = excluded.strain, data = excluded.data, saved_at = excluded.saved_at",
        )
        .bind(job_id)
        .bind(track)
        .bind(strain)
        .bind(data)
        .bind(now_ms())
        .bind(owner)
        .execute(&self.pool)
        .await?;
        if saved.rows_affected() == 0 {
            return Err(StoreError::Conflict(
                "the job's lease is held by another worker".into(),
            ));
        }
        Ok(())
    }

    /// Every checkpoint of a job: track → data.
    pub async fn checkpoints(&self, job_id: &str) -> Result<HashMap<String, Vec<u8>>> {
        let rows = sqlx::query("SELECT track, data FROM checkpoints WHERE job_id = ?")
            .bind(job_id)
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| Ok((r.try_get("track")?, r.try_get("data")?)))
            .collect()
    }

    /// Number and total size of a job's checkpoints.
    pub async fn checkpoint_usage(&self, job_id: &str) -> Result<(i64, i64)> {
        let row = sqlx::query(
            "SELECT COUNT(*) AS n, COALESCE(SUM(LENGTH(data)), 0) AS bytes \
             FROM checkpoints WHERE job_id = ?",
        )
        .bind(job_id)
        .fetch_one(&self.pool)
        .await?;
        Ok((row.try_get("n")?, row.try_get("bytes")?))
    }
}
