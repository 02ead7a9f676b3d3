//! Online backups: `VACUUM INTO` writes a consistent copy of the whole database (one read
//! transaction: a snapshot, while the server goes on writing) into a new file, which is then
//! checked and moved into place, so a failed backup never leaves a partial file at the target.

use std::path::Path;

use sqlx::Row;

use super::{Result, Store, StoreError};

/// What a finished backup holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BackupReport {
    pub jobs: i64,
    pub points: i64,
    pub bytes: u64,
}

impl Store {
    /// Copy the database to `target` (which must not exist).
    pub async fn backup_to(&self, target: &Path) -> Result<BackupReport> {
        if target.exists() {
            return Err(StoreError::Conflict(format!(
                "{} exists; a backup never overwrites",
                target.display()
            )));
        }
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "backup".into());
        let partial = target.with_file_name(format!(".{name}.partial"));
        let _ = std::fs::remove_file(&partial);
        let io = |e: std::io::Error| StoreError::Folder {
            path: target.display().to_string(),
            source: e,
        };
        if let Some(dir) = target.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        sqlx::query("VACUUM INTO ?")
            .bind(partial.to_string_lossy().into_owned())
            .execute(&self.pool)
            .await?;
        // Check the copy before it takes the target's name.
        let url = format!("sqlite://{}", partial.display());
        let copy = match Store::open_existing(&url).await {
            Ok(c) => c,
            Err(e) => {
                let _ = std::fs::remove_file(&partial);
                return Err(e);
            }
        };
        let check: String = sqlx::query("PRAGMA integrity_check")
            .fetch_one(&copy.pool)
            .await?
            .try_get(0)?;
        let counts = sqlx::query(
            "SELECT (SELECT COUNT(*) FROM jobs) AS jobs, (SELECT COUNT(*) FROM points) + \
             (SELECT COALESCE(SUM(n), 0) FROM point_blocks b WHERE NOT EXISTS (SELECT 1 FROM \
             upload_staging s WHERE s.job_id = b.job_id \
             AND b.seq_first BETWEEN s.seq_first AND s.seq_last)) AS points",
        )
        .fetch_one(&copy.pool)
        .await?;
        let (jobs, points): (i64, i64) = (counts.try_get("jobs")?, counts.try_get("points")?);
        copy.pool.close().await;
        if check != "ok" {
            let _ = std::fs::remove_file(&partial);
            return Err(StoreError::Corrupt(format!("backup copy: {check}")));
        }
        std::fs::rename(&partial, target).map_err(io)?;
        let bytes = std::fs::metadata(target).map_err(io)?.len();
        Ok(BackupReport {
            jobs,
            points,
            bytes,
        })
    }
}
