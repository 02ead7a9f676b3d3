//! The disk reserve: a file of zeros beside the database (`<db>-reserve`, 8 MiB by default)
//! that a server keeps so that the writes a full *filesystem* must still take have room.
//! On a full disk SQLite's write-ahead log cannot grow, and its checkpoint cannot grow the
//! database to take the log's pages, so neither a job's end record nor a deletion can be
//! written however many pages inside the database are free. When such a write is refused
//! for lack of space the reserve file is deleted, which gives its blocks back to the
//! filesystem, the log is checkpointed into the database (which grows into them) and
//! truncated, and the write tried again. The file is made again (as much of it as fits)
//! when the store has room: at start, whenever the health probe finds writes work again, and
//! by the lease reaper's rounds.
//!
//! Its size must cover the database's growth at one checkpoint: the log's pages since the
//! last one, about 4 MiB with SQLite's default of a checkpoint every 1000 pages, plus a
//! transaction of the largest rows (an upload part of ≤ 4 MiB is stored in pieces of it).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use super::{Result, Store};

/// The reserve's default size: one checkpoint's growth and a transaction, with room.
pub const DEFAULT_DISK_RESERVE_BYTES: u64 = 8 << 20;

/// The reserve is given back in steps of this size, as few as the checkpoint needs.
const SPEND_STEP: u64 = 1 << 20;

#[derive(Debug)]
pub(super) struct DiskReserve {
    path: PathBuf,
    bytes: u64,
    /// One filler or spender at a time.
    lock: Mutex<()>,
}

impl DiskReserve {
    /// The reserve of the database file `db`, `bytes` long.
    pub(super) fn new(db: &Path, bytes: u64) -> DiskReserve {
        let mut name = db.as_os_str().to_owned();
        name.push("-reserve");
        DiskReserve {
            path: PathBuf::from(name),
            bytes,
            lock: Mutex::new(()),
        }
    }

    /// Make the file whole (as much of it as fits; a full disk keeps what it has). Blocking
    /// I/O of up to `bytes`: call it off the runtime's threads where it matters. Returns the
    /// reserve's size now.
    pub(super) fn fill(&self) -> u64 {
        let _one = self.lock.lock().unwrap_or_else(|p| p.into_inner());
        let mut file = match std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.path)
        {
            Ok(f) => f,
            Err(e) => {
                tracing::warn!(error = %e, path = %self.path.display(), "making the disk reserve failed");
                return 0;
            }
        };
        let mut len = file.metadata().map_or(0, |m| m.len());
        if len >= self.bytes {
            return len;
        }
        // Never more than half of what the filesystem has left: the store's own writes
        // come first, the reserve is for when they no longer fit.
        let wanted = len + (self.bytes - len).min(free_bytes(&self.path) / 2);
        // Written, not sparse: the blocks must really be taken from the filesystem.
        let block = vec![0u8; 64 << 10];
        while len < wanted {
            let n = block.len().min((wanted - len) as usize);
            if file.write_all(&block[..n]).is_err() {
                break;
            }
            len += n as u64;
        }
        if file.sync_all().is_err() {
            // A block that could not be flushed is not held: keep what the filesystem says.
            len = file.metadata().map_or(0, |m| m.len());
        }
        if len < self.bytes {
            tracing::warn!(
                bytes = len,
                wanted = self.bytes,
                "the disk reserve is short: the disk is (nearly) full"
            );
        }
        len
    }

    /// Give [`SPEND_STEP`] bytes of the reserve (or what is left of it) back to the
    /// filesystem. The bytes given back.
    fn spend_step(&self) -> u64 {
        let _one = self.lock.lock().unwrap_or_else(|p| p.into_inner());
        let Ok(file) = std::fs::OpenOptions::new().write(true).open(&self.path) else {
            return 0;
        };
        let len = file.metadata().map_or(0, |m| m.len());
        let left = len.saturating_sub(SPEND_STEP);
        if len == 0 || file.set_len(left).is_err() {
            return 0;
        }
        tracing::warn!(
            left,
            path = %self.path.display(),
            "the store is full: spending the disk reserve"
        );
        len - left
    }

    /// Whether the reserve is whole.
    pub(super) fn is_whole(&self) -> bool {
        std::fs::metadata(&self.path).is_ok_and(|m| m.len() >= self.bytes)
    }
}

/// Bytes an unprivileged writer may still use on the filesystem holding `path` (0 when it
/// cannot be told).
fn free_bytes(path: &Path) -> u64 {
    use std::os::unix::ffi::OsStrExt;
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let Ok(c) = std::ffi::CString::new(dir.as_os_str().as_bytes()) else {
        return 0;
    };
    // SAFETY: `c` is a valid NUL-terminated path and `stat` a writable statvfs.
    let mut stat: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut stat) } != 0 {
        return 0;
    }
    stat.f_bavail.saturating_mul(stat.f_frsize)
}

impl Store {
    /// Make the disk reserve whole again (as much as fits) when the store takes writes:
    /// refilled while writes fail, it would take the room the failing writes need.
    pub async fn keep_disk_reserve(&self) {
        let Some(reserve) = self.disk_reserve.clone() else {
            return;
        };
        if reserve.is_whole() || self.write_failure().is_some() {
            return;
        }
        let _ = tokio::task::spawn_blocking(move || reserve.fill()).await;
    }

    /// `op`, and again with room made by the disk reserve while the store refuses it for
    /// lack of space (a full filesystem: see the module's doc).
    pub(super) async fn or_with_room<T, F, Fut>(&self, mut op: F) -> Result<T>
    where
        F: FnMut() -> Fut,
        Fut: std::future::Future<Output = Result<T>>,
    {
        match op().await {
            Err(e) if e.is_full() => {
                tracing::warn!(error = %e, "no room for a write the store must take: making room");
                self.with_room(op).await
            }
            other => other,
        }
    }

    /// `op` (already refused for lack of space) after a checkpoint of the log, then after
    /// each step of the reserve the checkpoint needed, until it goes through or the
    /// reserve is spent.
    pub(super) async fn with_room<T, F, Fut>(&self, mut op: F) -> Result<T>
    where
        F: FnMut() -> Fut,
        Fut: std::future::Future<Output = Result<T>>,
    {
        // A checkpoint alone may be enough: the log restarts from its beginning and is
        // written again in the space it holds.
        self.checkpoint_log().await;
        loop {
            match op().await {
                Err(e) if e.is_full() => {
                    if !self.spend_reserve().await {
                        return Err(e);
                    }
                }
                other => return other,
            }
        }
    }

    /// Give the reserve back step by step until a checkpoint of the log completes (the
    /// database grows into the freed blocks). Whether any of it was spent.
    async fn spend_reserve(&self) -> bool {
        let Some(reserve) = &self.disk_reserve else {
            return false;
        };
        let mut spent = false;
        loop {
            if reserve.spend_step() == 0 {
                return spent;
            }
            spent = true;
            if self.checkpoint_log().await {
                return true;
            }
        }
    }

    /// Copy the write-ahead log into the database, so that the next write restarts it from
    /// its beginning, in the file's space (no growth; `RESTART`, not `TRUNCATE`, which would
    /// give that space to whatever fills the disk next). Whether every frame was copied.
    async fn checkpoint_log(&self) -> bool {
        use sqlx::Row;
        match sqlx::query("PRAGMA wal_checkpoint(RESTART)")
            .fetch_one(&self.pool)
            .await
        {
            Ok(row) => {
                let busy: i64 = row.try_get(0).unwrap_or(1);
                let log: i64 = row.try_get(1).unwrap_or(-1);
                let copied: i64 = row.try_get(2).unwrap_or(-2);
                busy == 0 && log == copied
            }
            Err(e) => {
                tracing::warn!(error = %e, "checkpointing the store's log failed");
                false
            }
        }
    }
}
