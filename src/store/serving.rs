//! One server per database. `serve` holds an exclusive lock on `<database file>.serving`
//! for as long as it runs and writes who it is into that file (pid, host, address, start);
//! a second `serve` on the same database is refused with that text. Why: a server's live
//! streams (`/events`, a job's WebSocket) and its Slurm ingestion follow the jobs of their
//! own process, so two servers would each show only half of the lab's activity. The lock is
//! the kernel's (`flock`), so a killed server (`kill -9`, a crash) leaves no stale lock: the
//! next one starts at once. Store commands that are not servers (`admin`, `backup`,
//! `export`, `import`) do not take it and work while a server runs. The lock, like SQLite's
//! WAL, needs a local file system.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::str::FromStr;

use sqlx::sqlite::SqliteConnectOptions;

use super::{Result, StoreError, now_ms};

/// Held while a server serves the database (dropping it releases the lock).
#[derive(Debug)]
pub struct ServingLock {
    file: File,
    pub path: PathBuf,
}

/// Take the serving lock of the database at `url` for a server listening on `addr`
/// (`None` for an in-memory database: nothing else can reach it).
pub fn claim(url: &str, addr: &str) -> Result<Option<ServingLock>> {
    let options = SqliteConnectOptions::from_str(url)?;
    let db = options.get_filename();
    if url.contains(":memory:") || db == Path::new(":memory:") {
        return Ok(None);
    }
    let path = lock_path(db);
    let failed =
        |source: std::io::Error| StoreError::Serving(format!("{}: {source}", path.display()));
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(|source| StoreError::Folder {
            path: dir.display().to_string(),
            source,
        })?;
    }
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(failed)?;
    match file.try_lock() {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = holder.trim();
            return Err(StoreError::Serving(format!(
                "the database {} is already served by another server ({}); one server per \
                 database: stop that one, or give this one its own --db",
                db.display(),
                if holder.is_empty() {
                    "it has not said who it is yet"
                } else {
                    holder
                }
            )));
        }
        Err(TryLockError::Error(e)) => return Err(failed(e)),
    }
    let lock = ServingLock {
        file,
        path: path.clone(),
    };
    lock.write_who(addr).map_err(failed)?;
    Ok(Some(lock))
}

impl ServingLock {
    /// Say the address actually bound (port 0 picks one), for the next server's error.
    pub fn announce(&self, addr: &str) {
        if let Err(e) = self.write_who(addr) {
            tracing::warn!(error = %e, path = %self.path.display(), "updating the serving lock's text failed");
        }
    }

    fn write_who(&self, addr: &str) -> std::io::Result<()> {
        let who = format!(
            "pid {} on host {}, listening on {addr}, since {}",
            std::process::id(),
            hostname(),
            super::utc(now_ms())
        );
        let mut file = &self.file;
        file.set_len(0)?;
        file.seek(SeekFrom::Start(0))?;
        file.write_all(who.as_bytes())?;
        file.flush()
    }
}

/// `<db file>.serving`, beside the database.
pub fn lock_path(db: &Path) -> PathBuf {
    let mut name = db.as_os_str().to_owned();
    name.push(".serving");
    PathBuf::from(name)
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .ok()
        .filter(|h| !h.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_claim_is_refused_naming_the_first_and_a_released_lock_is_free() {
        let dir = tempfile::tempdir().unwrap();
        let url = format!("sqlite://{}/lab.db", dir.path().display());
        let first = claim(&url, "127.0.0.1:1")
            .unwrap()
            .expect("a file database");
        let e = claim(&url, "127.0.0.1:2").unwrap_err().to_string();
        assert!(e.contains("already served"), "{e}");
        assert!(e.contains(&format!("pid {}", std::process::id())), "{e}");
        assert!(e.contains("127.0.0.1:1"), "{e}");
        assert!(e.contains("lab.db"), "{e}");
        drop(first);
        let again = claim(&url, "127.0.0.1:3").unwrap().expect("free again");
        let text = std::fs::read_to_string(&again.path).unwrap();
        assert!(
            text.contains("127.0.0.1:3") && !text.contains("127.0.0.1:1"),
            "{text}"
        );
        assert!(claim("sqlite::memory:", "x").unwrap().is_none());
    }
}
