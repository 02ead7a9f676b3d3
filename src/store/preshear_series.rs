//! A simulation's preshear series (`dem::job::PreshearSeries`), one row per job, replaced
//! when a tolerance's added replicas finish theirs; deleted with the job.

use super::{Result, Store, StoreError, now_ms};
use crate::dem::job::PreshearSeries;

impl Store {
    /// Keep `series` as job `id`'s preshear (replacing an earlier one).
    pub async fn save_preshear_series(&self, id: &str, series: &PreshearSeries) -> Result<()> {
        let text = serde_json::to_string(series)
            .map_err(|e| StoreError::Invalid(format!("preshear series: {e}")))?;
        super::retry_busy(|| async {
            sqlx::query(
                "INSERT INTO preshear_series (job_id, series, stored_at) VALUES (?1, ?2, ?3) \
                 ON CONFLICT (job_id) DO UPDATE SET series = ?2, stored_at = ?3",
            )
            .bind(id)
            .bind(&text)
            .bind(now_ms())
            .execute(&self.pool)
            .await?;
            Ok(())
        })
        .await
    }

    /// Job `id`'s preshear series, if its preshear is done.
    pub async fn preshear_series(&self, id: &str) -> Result<Option<PreshearSeries>> {
        let text: Option<String> =
            sqlx::query_scalar("SELECT series FROM preshear_series WHERE job_id = ?")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?;
        text.map(|t| {
            serde_json::from_str(&t)
                .map_err(|e| StoreError::Corrupt(format!("preshear_series of {id}: {e}")))
        })
        .transpose()
    }
}
