//! The lab's store: jobs, their series and summaries in SQLite (sqlx), with the embedded
//! migrations of `migrations/` applied at open.
//!
//! Durability: WAL journal with `synchronous = FULL`, so a committed batch of points survives
//! a crash of the process *and* of the machine; points are written in batches, one
//! transaction each, so the fsync cost is per batch, not per point. The database belongs on
//! a local disk (WAL needs shared memory, which network file systems do not provide).

pub mod archive;
mod backup;
pub mod blocks;
mod checkpoints;
mod health;
mod jobs;
mod labs;
mod points;
mod preshear_series;
mod preshears;
mod reserve;
mod runs;
pub mod serving;
mod slurm;
pub mod uploads;

use std::path::Path;
use std::str::FromStr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};

pub use backup::BackupReport;
pub use health::{WriteFailure, utc};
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
pub use reserve::DEFAULT_DISK_RESERVE_BYTES;
pub use runs::{RunOutcome, RunRecord};
pub use slurm::SlurmTask;
pub use uploads::{
    Analyse, Analysis, NewUpload, StoredAngle, UploadAngle, UploadRecord, upload_quota,
};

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
    /// A lab's storage quota would be exceeded.
    #[error("{}", .0.message)]
    QuotaReached(QuotaExceeded),
    /// Another server serves this database, or its serving lock cannot be taken.
    #[error("{0}")]
    Serving(String),
}

/// Which storage quota of a lab a request would pass, and by how much.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct QuotaExceeded {
    /// `max_points` or `max_upload_bytes`.
    pub quota: &'static str,
    /// What the lab holds already (for `max_points`: stored and still to come from queued
    /// and running jobs).
    pub used: i64,
    /// What the request adds.
    pub asked: i64,
    pub limit: i64,
    pub message: String,
}

pub type Result<T> = std::result::Result<T, StoreError>;

impl StoreError {
    /// SQLite's primary result code of a database error (the extended code's low byte).
    fn sqlite_code(&self) -> Option<i32> {
        match self {
            StoreError::Database(sqlx::Error::Database(e)) => e
                .code()
                .and_then(|c| c.parse::<i32>().ok())
                .map(|c| c & 0xff),
            _ => None,
        }
    }

    /// The store has no room for the write (a full disk, the `--max-db-pages` cap): SQLite's
    /// SQLITE_FULL (13).
    pub fn is_full(&self) -> bool {
        self.sqlite_code() == Some(13)
            || matches!(self, StoreError::Database(sqlx::Error::Database(e))
                if e.message().contains("database or disk is full"))
    }

    /// The store's file could not be read or written (SQLITE_IOERR (10) and its extended
    /// codes, SQLITE_CANTOPEN (14)): the server's disk, not the request.
    pub fn is_io(&self) -> bool {
        matches!(self.sqlite_code(), Some(10 | 14))
            || matches!(self, StoreError::Database(sqlx::Error::Io(_)))
    }

    /// The database was busy (another connection held its write lock longer than
    /// `busy_timeout`, or a read snapshot went stale): transient, worth another try, never
    /// the caller's fault.
    pub fn is_busy(&self) -> bool {
        match self {
            StoreError::Database(sqlx::Error::Database(e)) => {
                // SQLITE_BUSY (5) and SQLITE_LOCKED (6), with their extended codes.
                matches!(self.sqlite_code(), Some(5 | 6))
                    || e.message().contains("database is locked")
            }
            StoreError::Database(sqlx::Error::PoolTimedOut) => true,
            _ => false,
        }
    }
}

/// How long a write is retried while the database is busy, in all.
pub const BUSY_RETRY_FOR: Duration = Duration::from_secs(120);

/// Run a write, and again after a growing pause (10 ms doubling to 1 s) while the database
/// is busy, for up to [`BUSY_RETRY_FOR`]: store contention delays a request or a job, it
/// does not fail it. Any other error is returned at once.
pub async fn retry_busy<T, F, Fut>(mut op: F) -> Result<T>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<T>>,
{
    let start = std::time::Instant::now();
    let mut pause = Duration::from_millis(10);
    loop {
        match op().await {
            Err(e) if e.is_busy() && start.elapsed() < BUSY_RETRY_FOR => {
                tracing::debug!(error = %e, ?pause, "database busy; trying again");
                tokio::time::sleep(pause).await;
                pause = (pause * 2).min(Duration::from_secs(1));
            }
            other => return other,
        }
    }
}

/// Handle to the database (cheap to clone).
#[derive(Clone, Debug)]
pub struct Store {
    pool: SqlitePool,
    /// The last failed write, until one succeeds again (`/healthz`).
    health: std::sync::Arc<health::Health>,
    /// The file of zeros a full filesystem gives back for the writes it must still take
    /// (`store::reserve`); none in memory or where not asked for.
    disk_reserve: Option<std::sync::Arc<reserve::DiskReserve>>,
}

/// How a store is opened beyond its URL (operator settings of `serve`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StoreOptions {
    /// SQLite's `max_page_count`: the database file never grows past this many pages
    /// (4096 bytes each), a quota on the store's disk use. A write that would pass it fails
    /// as a full disk does ("database or disk is full"). `None`: SQLite's default (no cap).
    pub max_pages: Option<u64>,
    /// Bytes of the disk reserve kept beside the database file (`store::reserve`); `None`
    /// or 0: no reserve (the CLI's short-lived commands, tests of the store).
    pub disk_reserve_bytes: Option<u64>,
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
        Self::connect(url, true, StoreOptions::default()).await
    }

    /// [`open`](Self::open) with operator settings.
    pub async fn open_with(url: &str, options: StoreOptions) -> Result<Store> {
        Self::connect(url, true, options).await
    }

    /// Open a database that must exist already (backups, checks), migrating it if needed.
    pub async fn open_existing(url: &str) -> Result<Store> {
        Self::connect(url, false, StoreOptions::default()).await
    }

    async fn connect(url: &str, create: bool, settings: StoreOptions) -> Result<Store> {
        let mut options = SqliteConnectOptions::from_str(url)?
            .create_if_missing(create)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        if let Some(pages) = settings.max_pages {
            // Per connection, so every connection of the pool gets it.
            options = options.pragma("max_page_count", pages.to_string());
        }
        let file = options.get_filename().to_path_buf();
        let file = file.as_path();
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
        let disk_reserve = match settings.disk_reserve_bytes {
            Some(bytes) if bytes > 0 && !in_memory => {
                let reserve = reserve::DiskReserve::new(file, bytes);
                reserve.fill();
                Some(std::sync::Arc::new(reserve))
            }
            _ => None,
        };
        Ok(Store {
            pool,
            health: Default::default(),
            disk_reserve,
        })
    }

    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }
}
