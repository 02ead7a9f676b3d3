//! Whether the store accepts writes: the last failed write (a full disk, a file-size cap,
//! an I/O error) stands until a write succeeds again, and `/healthz` reports it. A probe
//! writes and deletes a row that needs fresh pages (256 KiB, more than a batch of points),
//! so a store that is full still fails
//! it even if small in-place updates (a heartbeat) go through.
//!
//! The same table keeps a **reserve** for the records that must be written on a full store:
//! [`RESERVE_ROWS`] rows of [`RESERVE_BYTES`] (negative ids; the probe's rows have positive
//! ones). A job's end record that fails for lack of room is written again in a transaction
//! that first deletes one reserve row, whose freed pages the record then uses
//! (`Store::finish`), so a job never stays `running` on a full store while the reserve
//! lasts. The reserve is refilled at start and whenever the probe finds room again.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use super::{Result, Store, StoreError, now_ms};

/// Bytes the probe writes: more than a batch of points needs (512 points), so a store
/// with a little room left but not enough for the writes that failed still fails it.
const PROBE_BYTES: i64 = 256 * 1024;

/// Rows of the reserve: each one a job's end record on a full store.
pub const RESERVE_ROWS: i64 = 16;

/// Bytes of a reserve row: two whole overflow pages of 4 KiB, freed when it is deleted.
pub const RESERVE_BYTES: i64 = 8192;

/// Deletes one reserve row (in the transaction that needs its pages).
pub(super) const SPEND_RESERVE: &str =
    "DELETE FROM store_probe WHERE id = (SELECT MIN(id) FROM store_probe WHERE id < 0)";

/// Probes are at most this frequent (`/healthz` is public; a probe is a write).
const PROBE_EVERY: Duration = Duration::from_secs(1);

/// A write that failed, for people.
#[derive(Debug, Clone, PartialEq)]
pub struct WriteFailure {
    pub at_ms: i64,
    /// What was being written ("points of job …").
    pub what: String,
    pub error: String,
}

impl std::fmt::Display for WriteFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "write failed at {}, {}: {}",
            utc(self.at_ms),
            self.what,
            self.error
        )
    }
}

#[derive(Debug, Default)]
pub(super) struct Health {
    failed: Mutex<Option<WriteFailure>>,
    last_probe: Mutex<Option<(Instant, bool)>>,
}

impl Store {
    /// Record that writing `what` failed with `e` (errors of the database only: a lost lease
    /// or a refused value says nothing about the store).
    pub fn note_write_failed(&self, what: &str, e: &StoreError) {
        if let StoreError::Database(_) = e {
            let failure = WriteFailure {
                at_ms: now_ms(),
                what: what.to_string(),
                error: e.to_string(),
            };
            *self.health.failed.lock().unwrap_or_else(|p| p.into_inner()) = Some(failure);
        }
    }

    /// Record that a write that needed fresh space (a batch of points) succeeded.
    pub fn note_write_succeeded(&self) {
        self.health
            .failed
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take();
    }

    /// The write failure that stands, if any (no probe).
    pub fn write_failure(&self) -> Option<WriteFailure> {
        self.health
            .failed
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// The write failure that stands after a probe (at most one per second): `None` when
    /// no write failed, or when the probe's write went through.
    pub async fn check_writes(&self) -> Option<WriteFailure> {
        self.write_failure()?;
        let recent = *self
            .health
            .last_probe
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        let ok = match recent {
            Some((at, ok)) if at.elapsed() < PROBE_EVERY => ok,
            _ => {
                let ok = match self.probe_write().await {
                    Ok(()) => true,
                    Err(e) => {
                        self.note_write_failed("the health probe", &e);
                        false
                    }
                };
                *self
                    .health
                    .last_probe
                    .lock()
                    .unwrap_or_else(|p| p.into_inner()) = Some((Instant::now(), ok));
                ok
            }
        };
        if ok {
            self.note_write_succeeded();
            self.keep_reserve().await;
            self.keep_disk_reserve().await;
        }
        self.write_failure()
    }

    /// Refill the reserve (as much as fits; a full store keeps what it has).
    async fn keep_reserve(&self) {
        let filled = sqlx::query(
            "WITH RECURSIVE r(k) AS (SELECT 1 UNION ALL SELECT k + 1 FROM r WHERE k < ?1) \
             INSERT OR IGNORE INTO store_probe (id, filler) SELECT -k, zeroblob(?2) FROM r",
        )
        .bind(RESERVE_ROWS)
        .bind(RESERVE_BYTES)
        .execute(&self.pool)
        .await;
        if let Err(e) = filled {
            tracing::warn!(error = %e, "refilling the store's reserve failed");
        }
    }

    /// Probe a write once, at start: a server started on a full disk (or at its
    /// `--max-db-pages` cap) reports it on `/healthz` from its first request, instead of
    /// `ok` until the first job fails. The failure then stands like any other.
    pub async fn verify_writes(&self) -> Option<WriteFailure> {
        if let Err(e) = self.probe_write().await {
            self.note_write_failed("the probe write at start", &e);
            *self
                .health
                .last_probe
                .lock()
                .unwrap_or_else(|p| p.into_inner()) = Some((Instant::now(), false));
        } else {
            self.keep_reserve().await;
        }
        self.write_failure()
    }

    /// Write and delete a row of fresh pages.
    async fn probe_write(&self) -> Result<()> {
        sqlx::query("INSERT INTO store_probe (filler) VALUES (zeroblob(?))")
            .bind(PROBE_BYTES)
            .execute(&self.pool)
            .await?;
        sqlx::query("DELETE FROM store_probe WHERE id > 0")
            .execute(&self.pool)
            .await?;
        Ok(())
    }
}

/// `2026-12-16T20:31:05Z` from milliseconds since the epoch (civil calendar, proleptic
/// Gregorian; H. Hinnant's days-to-civil algorithm).
pub fn utc(ms: i64) -> String {
    let secs = ms.div_euclid(1000);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::utc;

    #[test]
    fn utc_matches_known_instants() {
        assert_eq!(utc(0), "1970-01-01T00:00:00Z");
        // date -u -d @951782400 → 2000-02-29 00:00:00 (a leap day of a century year).
        assert_eq!(utc(951_782_400_000), "2000-02-29T00:00:00Z");
        // date -u -d @1797451865 → 2026-12-16 20:11:05.
        assert_eq!(utc(1_797_451_865_123), "2026-12-16T20:11:05Z");
        assert_eq!(utc(-1000), "1969-12-31T23:59:59Z");
    }
}
