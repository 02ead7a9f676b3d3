//! `shearlab admin`: labs and tokens of a store, from the server's machine (whoever can
//! open the database file administers it). Each command returns its report as text.

use std::fmt::Write as _;

use crate::auth::{Scope, TokenLimits};
use crate::store::{NewToken, Store, StoreError, TokenRecord};

/// What `create-token` was told.
#[derive(Debug, Clone)]
pub struct TokenOptions {
    pub lab: String,
    pub scope: String,
    pub expires_days: Option<f64>,
    pub label: Option<String>,
    pub limits: TokenLimits,
}

pub async fn create_lab(db: &str, name: &str) -> Result<String, StoreError> {
    let store = Store::open(db).await?;
    store.create_lab(name).await?;
    Ok(format!("lab {name} created\n"))
}

pub async fn list_labs(db: &str) -> Result<String, StoreError> {
    let store = Store::open_existing(db).await?;
    let mut out = String::from("lab\tjobs\ttokens\n");
    for lab in store.labs().await? {
        let _ = writeln!(out, "{}\t{}\t{}", lab.name, lab.jobs, lab.tokens);
    }
    Ok(out)
}

/// Create a token; the report's last line is the token itself (so that scripts can take it
/// with `tail -n 1`).
pub async fn create_token(db: &str, options: TokenOptions) -> Result<String, StoreError> {
    let scope = Scope::parse(&options.scope)
        .ok_or_else(|| StoreError::Invalid(format!("scope {:?}", options.scope)))?;
    let expires_at = options
        .expires_days
        .map(|d| crate::auth::expiry(d, crate::store::now_ms()))
        .transpose()
        .map_err(StoreError::Invalid)?;
    let store = Store::open(db).await?;
    let (record, token) = store
        .create_token(&NewToken {
            lab: options.lab,
            scope,
            label: options.label,
            expires_at,
            limits: options.limits,
        })
        .await?;
    Ok(format!(
        "token {} for lab {} ({} scope{}); shown once, keep it:\n{token}\n",
        record.id,
        record.lab,
        record.scope.as_str(),
        match record.expires_at {
            Some(t) => format!(", expires at {t} (Unix ms)"),
            None => String::new(),
        }
    ))
}

fn state(t: &TokenRecord) -> &'static str {
    if t.revoked_at.is_some() {
        "revoked"
    } else if t.expires_at.is_some_and(|e| e <= crate::store::now_ms()) {
        "expired"
    } else {
        "valid"
    }
}

pub async fn list_tokens(db: &str, lab: Option<&str>) -> Result<String, StoreError> {
    let store = Store::open_existing(db).await?;
    let mut out = String::from(
        "id\tlab\tscope\tstate\tlabel\trate_per_minute\tmax_active_jobs\tupload_bytes_per_day\n",
    );
    for t in store.tokens(lab).await? {
        let _ = writeln!(
            out,
            "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}",
            t.id,
            t.lab,
            t.scope.as_str(),
            state(&t),
            t.label.as_deref().unwrap_or(""),
            t.limits.rate_per_minute,
            t.limits.max_active_jobs,
            t.limits.upload_bytes_per_day
        );
    }
    Ok(out)
}

pub async fn revoke_token(db: &str, id: &str) -> Result<String, StoreError> {
    let store = Store::open_existing(db).await?;
    let t = store.revoke_token(id, None).await?;
    Ok(format!("token {} of lab {} revoked\n", t.id, t.lab))
}

/// Set a lab's storage quotas (`None`: the server's default).
pub async fn set_quota(
    db: &str,
    lab: &str,
    quota: crate::store::LabQuota,
) -> Result<String, StoreError> {
    let store = Store::open_existing(db).await?;
    store.set_lab_quota(lab, quota).await?;
    let show = |v: Option<i64>| v.map_or_else(|| "server default".to_string(), |v| v.to_string());
    Ok(format!(
        "lab {lab}: max_points {}, max_upload_bytes {}\n",
        show(quota.max_points),
        show(quota.max_upload_bytes)
    ))
}

/// A lab's stored preshear states and their limits, after setting the limits when asked
/// (`set`: the new limits, `None` fields meaning the defaults).
pub async fn preshear_states(
    db: &str,
    lab: &str,
    set: Option<crate::store::PreshearLimits>,
) -> Result<String, StoreError> {
    let store = Store::open_existing(db).await?;
    if !store.lab_exists(lab).await? {
        return Err(StoreError::Missing(format!("no lab named {lab:?}")));
    }
    if let Some(limits) = set {
        store.set_preshear_limits(lab, limits).await?;
    }
    let limits = store.preshear_limits(lab).await?;
    let states = store.preshear_states(lab).await?;
    let used: i64 = states.iter().map(|s| s.bytes).sum();
    let origin = |v: Option<i64>| if v.is_some() { "lab" } else { "default" };
    let mut out = format!(
        "lab {lab}: {} preshear states, {used} bytes; max_bytes {} ({}), max_age_s {} ({})\n",
        states.len(),
        limits.bytes(),
        origin(limits.max_bytes),
        limits.age_s(),
        origin(limits.max_age_s)
    );
    out.push_str(
        "state_hash\tengine_version\tphi\tpreshear_strain\tseed\treplica\tparticles\tbytes\tuses\tmade_by_job\tlast_used_at\n",
    );
    // φ, the strain and the seed are what a lab's scientist looks a state up by; "-" for a
    // state kept before they were recorded, or (seed) one made from a `dem.initial` file.
    let or_dash = |v: Option<String>| v.unwrap_or_else(|| "-".into());
    for s in &states {
        out.push_str(&format!(
            "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\n",
            s.state_hash,
            s.engine_version,
            or_dash(s.phi.map(|v| v.to_string())),
            or_dash(s.preshear_strain.map(|v| v.to_string())),
            or_dash(s.seed.map(|v| v.to_string())),
            s.replica,
            s.particles,
            s.bytes,
            s.uses,
            s.made_by_job,
            crate::store::utc(s.last_used_at)
        ));
    }
    Ok(out)
}
