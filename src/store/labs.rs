//! Labs and their tokens: creation, listing, revocation, the lookup behind every
//! authenticated request, and the usage counts the per-token limits need.

use serde::Serialize;
use sqlx::Row;
use sqlx::sqlite::SqliteRow;
use utoipa::ToSchema;

use super::{Result, Store, StoreError, now_ms};
use crate::auth::{self, Scope, TokenLimits};

/// A lab as listed.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct LabRecord {
    pub name: String,
    /// Unix milliseconds.
    pub created_at: i64,
    pub jobs: i64,
    pub tokens: i64,
}

/// A token as stored (never its secret).
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct TokenRecord {
    /// The public part (`shl_<id>_…`).
    pub id: String,
    pub lab: String,
    pub scope: Scope,
    pub label: Option<String>,
    /// Unix milliseconds.
    pub created_at: i64,
    pub expires_at: Option<i64>,
    pub revoked_at: Option<i64>,
    pub limits: TokenLimits,
}

/// What a new token gets.
#[derive(Debug, Clone)]
pub struct NewToken {
    pub lab: String,
    pub scope: Scope,
    pub label: Option<String>,
    pub expires_at: Option<i64>,
    pub limits: TokenLimits,
}

fn token_record(row: &SqliteRow) -> Result<TokenRecord> {
    let scope: String = row.try_get("scope")?;
    Ok(TokenRecord {
        id: row.try_get("id")?,
        lab: row.try_get("lab")?,
        scope: Scope::parse(&scope)
            .ok_or_else(|| StoreError::Corrupt(format!("token scope {scope:?}")))?,
        label: row.try_get("label")?,
        created_at: row.try_get("created_at")?,
        expires_at: row.try_get("expires_at")?,
        revoked_at: row.try_get("revoked_at")?,
        limits: TokenLimits {
            rate_per_minute: row.try_get("rate_per_minute")?,
            max_active_jobs: row.try_get("max_active_jobs")?,
            upload_bytes_per_day: row.try_get("upload_bytes_per_day")?,
        },
    })
}

/// A statement with the token columns spliced in at compile time (static SQL).
macro_rules! with_columns {
    ($head:literal, $tail:literal) => {
        concat!(
            $head,
            "id, lab, scope, label, created_at, expires_at, revoked_at, ",
            "rate_per_minute, max_active_jobs, upload_bytes_per_day",
            $tail
        )
    };
}

/// Why a presented token does not authenticate (told to the client as 401, never which
/// tokens exist).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejected {
    Unknown,
    Expired,
    Revoked,
}

impl Store {
    /// Create a lab; 409 if the name is taken.
    pub async fn create_lab(&self, name: &str) -> Result<()> {
        auth::check_lab_name(name).map_err(StoreError::Invalid)?;
        let done = sqlx::query("INSERT INTO labs (name, created_at) VALUES (?, ?)")
            .bind(name)
            .bind(now_ms())
            .execute(&self.pool)
            .await;
        match done {
            Ok(_) => Ok(()),
            Err(sqlx::Error::Database(e)) if e.is_unique_violation() => Err(StoreError::Conflict(
                format!("the lab {name:?} exists already"),
            )),
            Err(e) => Err(e.into()),
        }
    }

    pub async fn labs(&self) -> Result<Vec<LabRecord>> {
        let rows = sqlx::query(
            "SELECT name, created_at, \
             (SELECT COUNT(*) FROM jobs WHERE jobs.lab = labs.name) AS jobs, \
             (SELECT COUNT(*) FROM tokens WHERE tokens.lab = labs.name) AS tokens \
             FROM labs ORDER BY name",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(LabRecord {
                    name: r.try_get("name")?,
                    created_at: r.try_get("created_at")?,
                    jobs: r.try_get("jobs")?,
                    tokens: r.try_get("tokens")?,
                })
            })
            .collect()
    }

    pub async fn lab_exists(&self, name: &str) -> Result<bool> {
        Ok(sqlx::query("SELECT 1 FROM labs WHERE name = ?")
            .bind(name)
            .fetch_optional(&self.pool)
            .await?
            .is_some())
    }

    /// Create a token; returns its record and its full text (shown once, never stored).
    pub async fn create_token(&self, new: &NewToken) -> Result<(TokenRecord, String)> {
        if !self.lab_exists(&new.lab).await? {
            return Err(StoreError::Missing(format!("no lab named {:?}", new.lab)));
        }
        let limits = new.limits;
        for (name, value) in [
            ("rate_per_minute", limits.rate_per_minute),
            ("max_active_jobs", limits.max_active_jobs),
            ("upload_bytes_per_day", limits.upload_bytes_per_day),
        ] {
            if value < 1 {
                return Err(StoreError::Invalid(format!(
                    "{name} must be at least 1, not {value}"
                )));
            }
        }
        let secret = auth::generate_token()
            .map_err(|e| StoreError::Invalid(format!("no random source: {e}")))?;
        let row = sqlx::query(with_columns!(
            "INSERT INTO tokens (id, lab, scope, secret_sha256, label, created_at, expires_at, \
             rate_per_minute, max_active_jobs, upload_bytes_per_day) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING ",
            ""
        ))
        .bind(&secret.id)
        .bind(&new.lab)
        .bind(new.scope.as_str())
        .bind(&secret.secret_sha256)
        .bind(&new.label)
        .bind(now_ms())
        .bind(new.expires_at)
        .bind(limits.rate_per_minute)
        .bind(limits.max_active_jobs)
        .bind(limits.upload_bytes_per_day)
        .fetch_one(&self.pool)
        .await?;
        Ok((token_record(&row)?, secret.token))
    }

    /// Tokens of one lab (or of all), newest first.
    pub async fn tokens(&self, lab: Option<&str>) -> Result<Vec<TokenRecord>> {
        let rows = sqlx::query(with_columns!(
            "SELECT ",
            " FROM tokens WHERE (?1 IS NULL OR lab = ?1) ORDER BY created_at DESC, id"
        ))
        .bind(lab)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(token_record).collect()
    }

    /// Revoke a token (of `lab`, if given: another lab's token is "not found"). Revoking
    /// twice keeps the first time.
    pub async fn revoke_token(&self, id: &str, lab: Option<&str>) -> Result<TokenRecord> {
        let row = sqlx::query(with_columns!(
            "UPDATE tokens SET revoked_at = COALESCE(revoked_at, ?1) \
             WHERE id = ?2 AND (?3 IS NULL OR lab = ?3) RETURNING ",
            ""
        ))
        .bind(now_ms())
        .bind(id)
        .bind(lab)
        .fetch_optional(&self.pool)
        .await?
        .ok_or_else(|| StoreError::Missing(format!("no token {id:?}")))?;
        token_record(&row)
    }

    /// The token a request presents, if it is valid now.
    pub async fn authenticate(
        &self,
        token: &str,
    ) -> Result<std::result::Result<TokenRecord, Rejected>> {
        let Some((id, secret)) = auth::parse_token(token) else {
            return Ok(Err(Rejected::Unknown));
        };
        let row = sqlx::query(with_columns!(
            "SELECT ",
            ", secret_sha256 FROM tokens WHERE id = ?"
        ))
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        let Some(row) = row else {
            return Ok(Err(Rejected::Unknown));
        };
        let stored: String = row.try_get("secret_sha256")?;
        if !auth::constant_time_eq(&auth::secret_hash(secret), &stored) {
            return Ok(Err(Rejected::Unknown));
        }
        let record = token_record(&row)?;
        if record.revoked_at.is_some() {
            return Ok(Err(Rejected::Revoked));
        }
        if record.expires_at.is_some_and(|t| t <= now_ms()) {
            return Ok(Err(Rejected::Expired));
        }
        Ok(Ok(record))
    }

    /// Whether a token (by id) is neither revoked nor expired now (open streams re-check).
    pub async fn token_valid(&self, id: &str) -> Result<bool> {
        Ok(sqlx::query(
            "SELECT 1 FROM tokens WHERE id = ? AND revoked_at IS NULL \
             AND (expires_at IS NULL OR expires_at > ?)",
        )
        .bind(id)
        .bind(now_ms())
        .fetch_optional(&self.pool)
        .await?
        .is_some())
    }

    /// The lab owning a job, if the job exists.
    pub async fn job_lab(&self, id: &str) -> Result<Option<String>> {
        Ok(sqlx::query("SELECT lab FROM jobs WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .map(|r| r.try_get("lab"))
            .transpose()?)
    }

    /// Bytes the token uploaded since `since` (Unix ms), and for the answer to an
    /// over-limit upload: the uploads in that window, oldest first, as (created_at, bytes).
    pub async fn uploads_since(&self, token_id: &str, since: i64) -> Result<Vec<(i64, i64)>> {
        let rows = sqlx::query(
            "SELECT at AS created_at, bytes FROM upload_usage WHERE token_id = ? AND at > ? \
             ORDER BY at",
        )
        .bind(token_id)
        .bind(since)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| Ok((r.try_get("created_at")?, r.try_get("bytes")?)))
            .collect()
    }
}
