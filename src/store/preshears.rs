//! Finished preshear states of simulations, kept per lab (issue 19, `job::reuse`): a later
//! job of the same lab with the same preshear starts its branches from them. Keyed by the
//! content hash of what determines the state, which includes the engine version, so a state
//! of another version or another lab is never found. Least recently used states go first
//! when the lab's byte limit is exceeded; states unused for longer than its age limit go.
//! A state outlives the job that made it (it is named, not referenced).

use serde::Serialize;
use sqlx::Row;
use utoipa::ToSchema;

use super::{Result, Store, StoreError, now_ms};

/// Default byte limit of a lab's stored preshear states.
pub const DEFAULT_PRESHEAR_MAX_BYTES: i64 = 1 << 30;
/// Default age limit (since last use), seconds: 30 days.
pub const DEFAULT_PRESHEAR_MAX_AGE_S: i64 = 30 * 24 * 3600;

/// A lab's limits on stored preshear states (none: the defaults).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, ToSchema)]
pub struct PreshearLimits {
    pub max_bytes: Option<i64>,
    pub max_age_s: Option<i64>,
}

impl PreshearLimits {
    pub fn bytes(self) -> i64 {
        self.max_bytes.unwrap_or(DEFAULT_PRESHEAR_MAX_BYTES)
    }
    pub fn age_s(self) -> i64 {
        self.max_age_s.unwrap_or(DEFAULT_PRESHEAR_MAX_AGE_S)
    }
}

/// A stored state, as listed (without its data).
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct PreshearState {
    /// Its key: the content hash of what determines it (`job::reuse`).
    pub state_hash: String,
    pub engine_version: i64,
    pub made_by_job: String,
    /// φ, the preshear strain and the making job's `dem.seed` (the packing's seed is seed +
    /// replica; none for a `dem.initial` file). None for states kept before they were
    /// recorded (migration 0013).
    pub phi: Option<f64>,
    pub preshear_strain: Option<f64>,
    pub seed: Option<i64>,
    /// The replica index in the making job.
    pub replica: i64,
    pub steps: i64,
    /// N, particles per replica.
    pub particles: i64,
    pub bytes: i64,
    /// Unix milliseconds.
    pub created_at: i64,
    pub last_used_at: i64,
    pub uses: i64,
}

/// A state to keep.
#[derive(Debug, Clone)]
pub struct NewPreshearState<'a> {
    pub lab: &'a str,
    pub state_hash: &'a str,
    pub made_by_job: &'a str,
    pub phi: f64,
    pub preshear_strain: f64,
    /// The making job's `dem.seed` (none: a `dem.initial` file).
    pub seed: Option<u64>,
    pub replica: u32,
    pub steps: u64,
    pub particles: usize,
    pub data: &'a [u8],
}

impl Store {
    pub async fn preshear_limits(&self, lab: &str) -> Result<PreshearLimits> {
        let row =
            sqlx::query("SELECT preshear_max_bytes, preshear_max_age_s FROM labs WHERE name = ?")
                .bind(lab)
                .fetch_optional(&self.pool)
                .await?;
        Ok(match row {
            None => PreshearLimits::default(),
            Some(r) => PreshearLimits {
                max_bytes: r.try_get("preshear_max_bytes")?,
                max_age_s: r.try_get("preshear_max_age_s")?,
            },
        })
    }

    /// Set (`None`: back to the defaults) a lab's limits, and evict what they exclude now.
    pub async fn set_preshear_limits(&self, lab: &str, limits: PreshearLimits) -> Result<()> {
        for (field, v) in [
            ("preshear max_bytes", limits.max_bytes),
            ("preshear max_age_s", limits.max_age_s),
        ] {
            if v.is_some_and(|v| v < 0) {
                return Err(StoreError::Invalid(format!("{field} must be at least 0")));
            }
        }
        let done = sqlx::query(
            "UPDATE labs SET preshear_max_bytes = ?, preshear_max_age_s = ? WHERE name = ?",
        )
        .bind(limits.max_bytes)
        .bind(limits.max_age_s)
        .bind(lab)
        .execute(&self.pool)
        .await?;
        if done.rows_affected() == 0 {
            return Err(StoreError::Missing(format!("no lab named {lab:?}")));
        }
        self.evict_preshear_states(lab, limits).await?;
        Ok(())
    }

    /// Keep a finished preshear state (replacing one of the same key), then evict down to
    /// the lab's limits. A state larger than the byte limit is not kept.
    pub async fn put_preshear_state(&self, s: &NewPreshearState<'_>) -> Result<()> {
        let limits = self.preshear_limits(s.lab).await?;
        if s.data.len() as i64 > limits.bytes() {
            return Ok(());
        }
        let now = now_ms();
        sqlx::query(
            "INSERT INTO preshear_states (lab, state_hash, engine_version, made_by_job, replica, \
             steps, particles, data, bytes, created_at, last_used_at, phi, preshear_strain, \
             seed) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) \
             ON CONFLICT (lab, state_hash) DO UPDATE SET data = excluded.data, \
             bytes = excluded.bytes, last_used_at = excluded.last_used_at",
        )
        .bind(s.lab)
        .bind(s.state_hash)
        .bind(i64::from(crate::dem::ENGINE_VERSION))
        .bind(s.made_by_job)
        .bind(i64::from(s.replica))
        .bind(s.steps as i64)
        .bind(s.particles as i64)
        .bind(s.data)
        .bind(s.data.len() as i64)
        .bind(now)
        .bind(now)
        .bind(s.phi)
        .bind(s.preshear_strain)
        .bind(s.seed.map(|v| v as i64))
        .execute(&self.pool)
        .await?;
        self.evict_preshear_states(s.lab, limits).await
    }

    /// The stored state `state_hash` of `lab` made by this engine version, if any: its data
    /// and the job that made it. Marks it used (the LRU order) and counts the use.
    pub async fn take_preshear_state(
        &self,
        lab: &str,
        state_hash: &str,
    ) -> Result<Option<(Vec<u8>, String)>> {
        let limits = self.preshear_limits(lab).await?;
        self.evict_preshear_states(lab, limits).await?;
        let row = sqlx::query(
            "UPDATE preshear_states SET last_used_at = ?, uses = uses + 1 \
             WHERE lab = ? AND state_hash = ? AND engine_version = ? \
             RETURNING data, made_by_job",
        )
        .bind(now_ms())
        .bind(lab)
        .bind(state_hash)
        .bind(i64::from(crate::dem::ENGINE_VERSION))
        .fetch_optional(&self.pool)
        .await?;
        Ok(match row {
            Some(r) => Some((r.try_get("data")?, r.try_get("made_by_job")?)),
            None => None,
        })
    }

    /// A lab's stored states, most recently used first.
    pub async fn preshear_states(&self, lab: &str) -> Result<Vec<PreshearState>> {
        let rows = sqlx::query(
            "SELECT state_hash, engine_version, made_by_job, replica, steps, particles, bytes, \
             created_at, last_used_at, uses, phi, preshear_strain, seed FROM preshear_states \
             WHERE lab = ? \
             ORDER BY last_used_at DESC, state_hash",
        )
        .bind(lab)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(PreshearState {
                    state_hash: r.try_get("state_hash")?,
                    engine_version: r.try_get("engine_version")?,
                    made_by_job: r.try_get("made_by_job")?,
                    phi: r.try_get("phi")?,
                    preshear_strain: r.try_get("preshear_strain")?,
                    seed: r.try_get("seed")?,
                    replica: r.try_get("replica")?,
                    steps: r.try_get("steps")?,
                    particles: r.try_get("particles")?,
                    bytes: r.try_get("bytes")?,
                    created_at: r.try_get("created_at")?,
                    last_used_at: r.try_get("last_used_at")?,
                    uses: r.try_get("uses")?,
                })
            })
            .collect()
    }

    /// Delete one of a lab's stored states; whether it was there (a state of another lab
    /// is not).
    pub async fn delete_preshear_state(&self, lab: &str, state_hash: &str) -> Result<bool> {
        let done = sqlx::query("DELETE FROM preshear_states WHERE lab = ? AND state_hash = ?")
            .bind(lab)
            .bind(state_hash)
            .execute(&self.pool)
            .await?;
        Ok(done.rows_affected() > 0)
    }

    /// Drop a lab's states of other engine versions and those unused for longer than the age
    /// limit, then the least recently used until the rest fits the byte limit.
    async fn evict_preshear_states(&self, lab: &str, limits: PreshearLimits) -> Result<()> {
        let oldest = now_ms() - limits.age_s().saturating_mul(1000);
        sqlx::query(
            "DELETE FROM preshear_states WHERE lab = ? AND (engine_version != ? OR last_used_at < ?)",
        )
        .bind(lab)
        .bind(i64::from(crate::dem::ENGINE_VERSION))
        .bind(oldest)
        .execute(&self.pool)
        .await?;
        // Keep the most recently used states whose running total fits.
        sqlx::query(
            "DELETE FROM preshear_states WHERE lab = ?1 AND state_hash IN ( \
               SELECT state_hash FROM ( \
                 SELECT state_hash, SUM(bytes) OVER (ORDER BY last_used_at DESC, state_hash \
                   ROWS UNBOUNDED PRECEDING) AS total \
                 FROM preshear_states WHERE lab = ?1) WHERE total > ?2)",
        )
        .bind(lab)
        .bind(limits.bytes())
        .execute(&self.pool)
        .await?;
        Ok(())
    }
}
