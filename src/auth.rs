//! Access to a shared store: lab names, token scopes, the bearer token format and its hash,
//! and the per-token request rate limiter. No I/O here: the store keeps labs and token
//! hashes (`store::labs`), the API checks requests (`api::auth`).
//!
//! A token reads `shl_<id>_<secret>`: `id` (16 hex digits) is public — it names the token in
//! listings and revocations —, `secret` (64 hex digits, 256 random bits) is shown once at
//! creation and only its SHA-256 is stored. A fast hash is right for a secret of 256 random
//! bits (nothing to guess from a dictionary); the comparison is constant-time.

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use utoipa::ToSchema;

/// What a token may do. Each scope includes the ones before it.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Scope {
    /// List, read, download and stream.
    Read,
    /// Also submit, cancel, upload and delete.
    Write,
    /// Also manage the lab's tokens (`/api/v1/tokens`) and read `/metrics`.
    Admin,
}

impl Scope {
    pub fn as_str(self) -> &'static str {
        match self {
            Scope::Read => "read",
            Scope::Write => "write",
            Scope::Admin => "admin",
        }
    }

    pub fn parse(s: &str) -> Option<Scope> {
        match s {
            "read" => Some(Scope::Read),
            "write" => Some(Scope::Write),
            "admin" => Some(Scope::Admin),
            _ => None,
        }
    }
}

/// The lab of a single-user store and of every job from before labs existed; the
/// no-authentication mode works in it.
pub const LOCAL_LAB: &str = "local";

/// A lab name: 1 to 64 of `a-z 0-9 _ -`, starting with a letter or digit (it appears in file
/// names of exports and in URLs, so nothing that needs escaping).
pub fn check_lab_name(name: &str) -> Result<(), String> {
    let ok_start = name
        .chars()
        .next()
        .is_some_and(|c| c.is_ascii_lowercase() || c.is_ascii_digit());
    let ok_chars = name
        .chars()
        .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-');
    if name.is_empty() || name.len() > 64 || !ok_start || !ok_chars {
        return Err(format!(
            "lab name {name:?} must be 1 to 64 characters of a-z, 0-9, '_' and '-', starting with a letter or digit"
        ));
    }
    Ok(())
}

/// The expiry time (Unix ms) of a token valid for `days` from `now_ms`, checked.
pub fn expiry(days: f64, now_ms: i64) -> Result<i64, String> {
    if !days.is_finite() || days <= 0.0 || days > 36_500.0 {
        return Err(format!(
            "expires_days must be a number of days in (0, 36500], not {days}"
        ));
    }
    Ok(now_ms + (days * 86_400_000.0).round() as i64)
}

/// A newly generated token: the full text (shown once) and what is stored.
#[derive(Debug, Clone)]
pub struct NewSecret {
    pub id: String,
    pub token: String,
    pub secret_sha256: String,
}

/// Generate a token from the operating system's random source.
pub fn generate_token() -> std::io::Result<NewSecret> {
    let mut id = [0u8; 8];
    let mut secret = [0u8; 32];
    getrandom::fill(&mut id).map_err(std::io::Error::other)?;
    getrandom::fill(&mut secret).map_err(std::io::Error::other)?;
    let id = hex::encode(id);
    let secret = hex::encode(secret);
    Ok(NewSecret {
        token: format!("shl_{id}_{secret}"),
        secret_sha256: secret_hash(&secret),
        id,
    })
}

/// The parts of a presented token, if it has the token's shape.
pub fn parse_token(token: &str) -> Option<(&str, &str)> {
    let rest = token.strip_prefix("shl_")?;
    let (id, secret) = rest.split_once('_')?;
    let hex16 = id.len() == 16 && id.bytes().all(|b| b.is_ascii_hexdigit());
    let hex64 = secret.len() == 64 && secret.bytes().all(|b| b.is_ascii_hexdigit());
    (hex16 && hex64).then_some((id, secret))
}

/// Hex SHA-256 of a token's secret part.
pub fn secret_hash(secret: &str) -> String {
    hex::encode(Sha256::digest(secret.as_bytes()))
}

/// Equal without an early exit, so that timing tells nothing about the stored hash.
pub fn constant_time_eq(a: &str, b: &str) -> bool {
    a.len() == b.len()
        && a.bytes()
            .zip(b.bytes())
            .fold(0u8, |acc, (x, y)| acc | (x ^ y))
            == 0
}

/// Per-token limits (stored with the token).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct TokenLimits {
    /// Requests per minute (a bucket of this size refilled continuously).
    pub rate_per_minute: i64,
    /// Jobs submitted by the token that may be queued or running at once.
    pub max_active_jobs: i64,
    /// Bytes of experiment files the token may upload in any 24 hours.
    pub upload_bytes_per_day: i64,
}

impl Default for TokenLimits {
    /// Generous for a person at a terminal or a dashboard, a brake on a runaway script.
    fn default() -> Self {
        TokenLimits {
            rate_per_minute: 600,
            max_active_jobs: 100,
            upload_bytes_per_day: 1 << 30,
        }
    }
}

/// Request-rate buckets, one per token, in memory (a restart refills them: the limit is a
/// brake, not an accounting).
#[derive(Debug, Default)]
pub struct RateLimiter {
    buckets: Mutex<HashMap<String, Bucket>>,
}

#[derive(Debug)]
struct Bucket {
    tokens: f64,
    at: Instant,
}

impl RateLimiter {
    /// Take one request from `key`'s bucket of `per_minute`; `Err(wait)` when it is empty,
    /// with the time until the next request is allowed.
    pub fn check(&self, key: &str, per_minute: i64) -> Result<(), Duration> {
        self.check_at(key, per_minute, Instant::now())
    }

    fn check_at(&self, key: &str, per_minute: i64, now: Instant) -> Result<(), Duration> {
        let capacity = per_minute.max(1) as f64;
        let per_second = capacity / 60.0;
        let mut buckets = self.buckets.lock().unwrap_or_else(|p| p.into_inner());
        let bucket = buckets.entry(key.to_string()).or_insert(Bucket {
            tokens: capacity,
            at: now,
        });
        let elapsed = now.saturating_duration_since(bucket.at).as_secs_f64();
        bucket.tokens = (bucket.tokens + elapsed * per_second).min(capacity);
        bucket.at = now;
        if bucket.tokens >= 1.0 {
            bucket.tokens -= 1.0;
            Ok(())
        } else {
            Err(Duration::from_secs_f64((1.0 - bucket.tokens) / per_second))
        }
    }

    /// Forget a token's bucket (after revocation).
    pub fn forget(&self, key: &str) {
        self.buckets
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(key);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_tokens_parse_and_hash_to_what_is_stored() {
        let a = generate_token().unwrap();
        let b = generate_token().unwrap();
        assert_ne!(a.token, b.token);
        let (id, secret) = parse_token(&a.token).unwrap();
        assert_eq!(id, a.id);
        assert!(constant_time_eq(&secret_hash(secret), &a.secret_sha256));
        assert!(!constant_time_eq(&secret_hash(secret), &b.secret_sha256));
        // The stored hash is not the secret.
        assert!(!a.token.contains(&a.secret_sha256));
    }

    #[test]
    fn malformed_tokens_are_not_parsed() {
        let t = generate_token().unwrap().token;
        for bad in [
            "",
            "shl_",
            &t[..t.len() - 1],
            &t.replace("shl_", "shx_"),
            &format!("{t}0"),
            &t.replacen('_', "-", 2),
            "shl_zzzzzzzzzzzzzzzz_0000000000000000000000000000000000000000000000000000000000000000",
        ] {
            assert!(parse_token(bad).is_none(), "{bad:?}");
        }
    }

    #[test]
    fn lab_names() {
        for ok in ["local", "rheology-lab", "a", "lab_2"] {
            assert!(check_lab_name(ok).is_ok(), "{ok}");
        }
        for bad in ["", "Lab", "-x", "a b", "a/b", "é", &"x".repeat(65)] {
            assert!(check_lab_name(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn the_rate_bucket_allows_its_size_then_refills_at_its_rate() {
        let limiter = RateLimiter::default();
        let t0 = Instant::now();
        for _ in 0..60 {
            assert!(limiter.check_at("k", 60, t0).is_ok());
        }
        // Empty: the next request waits one second (60 per minute).
        let wait = limiter.check_at("k", 60, t0).unwrap_err();
        assert!((wait.as_secs_f64() - 1.0).abs() < 1e-9, "{wait:?}");
        // Half a second later, half a request is back: still half a second to wait.
        let wait = limiter
            .check_at("k", 60, t0 + Duration::from_millis(500))
            .unwrap_err();
        assert!((wait.as_secs_f64() - 0.5).abs() < 1e-9, "{wait:?}");
        assert!(
            limiter
                .check_at("k", 60, t0 + Duration::from_millis(1000))
                .is_ok()
        );
        // Other keys have their own bucket.
        assert!(limiter.check_at("other", 60, t0).is_ok());
    }
}
