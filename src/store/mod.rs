//! The lab's store: jobs, their series and summaries in SQLite (sqlx), with the embedded
//! migrations of `migrations/` applied at open.
//!
//! Durability: WAL journal with `synchronous = FULL`, so a committed batch of points survives
//! a crash of the process *and* of the machine; points are written in batches, one
//! transaction each, so the fsync cost is per batch, not per point. The database belongs on
//! a local disk (WAL needs shared memory, which network file systems do not provide).

pub mod archive;
mod backup;
mod checkpoints;
mod jobs;
mod labs;
mod points;
mod preshears;
mod runs;
mod slurm;
mod uploads;

use std::path::Path;
use std::str::FromStr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};

pub use backup::BackupReport;
pub use jobs::{
    ActiveBudget, Claim, Failure, FailureReason, JobFilter, JobRecord, JobStatus, NewJob,
    RenderResponse,
};
pub use labs::{LabQuota, LabRecord, NewToken, Rejected, TokenRecord};
pub use points::SeriesFilter;
pub use preshears::{
    DEFAULT_PRESHEAR_MAX_AGE_S, DEFAULT_PRESHEAR_MAX_BYTES, NewPreshearState, PreshearLimits,
    PreshearState,
};
pub use runs::{RunOutcome, RunRecord};
pub use slurm::SlurmTask;
pub use uploads::{Analyse, Analysis, NewUpload, StoredAngle, UploadAngle, UploadRecord};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database error: {0}")]
    Database(#[from] sqlx::Error),
    #[error("migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("cannot create the database folder {path}: {source}")]
    Folder {
        path: String,
        source: std::io::Error,
    },
    #[error("no such job")]
    NotFound,
    #[error("{0}")]
    Conflict(String),
    /// A named thing (lab, token) that does not exist.
    #[error("{0}")]
    Missing(String),
    /// A value the store refuses (a lab name, a limit).
    #[error("{0}")]
    Invalid(String),
    /// A per-token limit would be exceeded.
    #[error("{0}")]
    LimitReached(String),
    #[error("stored data is corrupt: {0}")]
    Corrupt(String),
}

pub type Result<T> = std::result::Result<T, StoreError>;

/// Handle to the database (cheap to clone).
#[derive(Clone, Debug)]
pub struct Store {
    pool: SqlitePool,
}

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

impl Store {
    /// Open (creating file and folder if needed) and migrate the database at `url`
    /// (`sqlite://path/to/file.db`, or `sqlite::memory:`).
    pub async fn open(url: &str) -> Result<Store> {
        Self::connect(url, true).await
    }

    /// Open a database that must exist already (backups, checks), migrating it if needed.
    pub async fn open_existing(url: &str) -> Result<Store> {
        Self::connect(url, false).await
    }

    async fn connect(url: &str, create: bool) -> Result<Store> {
        let options = SqliteConnectOptions::from_str(url)?
            .create_if_missing(create)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        let file = options.get_filename();
        if let Some(dir) = Path::new(file).parent()
            && !dir.as_os_str().is_empty()
            && file != Path::new(":memory:")
        {
            std::fs::create_dir_all(dir).map_err(|source| StoreError::Folder {
                path: dir.display().to_string(),
                source,
            })?;
        }
        let in_memory = url.contains(":memory:");
        let pool = SqlitePoolOptions::new()
            // One connection for an in-memory database, else each would be its own database.
            .max_connections(if in_memory { 1 } else { 8 })
            .connect_with(options)
            .await?;
        sqlx::migrate!("./migrations").run(&pool).await?;
        Ok(Store { pool })
    }

    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }
}
