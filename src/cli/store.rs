//! `shearlab admin` (labs and tokens) and `shearlab backup`: commands on a store, run on the
//! server's machine (they work while it serves).

use std::path::Path;
use std::process::ExitCode;

use super::{AdminCommand, EXIT_FAILURE, in_runtime};

pub fn admin(db: &str, what: AdminCommand) -> ExitCode {
    use shearlab::admin;
    match what {
        AdminCommand::CreateLab { name } => in_runtime(admin::create_lab(db, &name)),
        AdminCommand::ListLabs => in_runtime(admin::list_labs(db)),
        AdminCommand::CreateToken {
            lab,
            scope,
            expires,
            label,
            rate_per_minute,
            max_active_jobs,
            upload_bytes_per_day,
        } => in_runtime(admin::create_token(
            db,
            admin::TokenOptions {
                lab,
                scope,
                expires_days: expires,
                label,
                limits: shearlab::auth::TokenLimits {
                    rate_per_minute,
                    max_active_jobs,
                    upload_bytes_per_day,
                },
            },
        )),
        AdminCommand::ListTokens { lab } => in_runtime(admin::list_tokens(db, lab.as_deref())),
        AdminCommand::RevokeToken { id } => in_runtime(admin::revoke_token(db, &id)),
        AdminCommand::SetQuota {
            lab,
            max_points,
            max_upload_bytes,
        } => in_runtime(admin::set_quota(
            db,
            &lab,
            shearlab::store::LabQuota {
                max_points,
                max_upload_bytes,
            },
        )),
        AdminCommand::PreshearStates {
            lab,
            max_bytes,
            max_age_days,
            defaults,
        } => {
            // Like set-quota: a limit left out goes back to its default.
            let set = (defaults || max_bytes.is_some() || max_age_days.is_some()).then(|| {
                shearlab::store::PreshearLimits {
                    max_bytes,
                    max_age_s: max_age_days.map(|d| (d * 86_400.0).round() as i64),
                }
            });
            in_runtime(admin::preshear_states(db, &lab, set))
        }
    }
}

pub fn backup(db: &str, to: &Path) -> ExitCode {
    let runtime = match super::runtime() {
        Ok(rt) => rt,
        Err(code) => return code,
    };
    let result = runtime.block_on(async {
        let store = shearlab::store::Store::open_existing(db).await?;
        store.backup_to(to).await
    });
    match result {
        Ok(r) => {
            println!(
                "backup {}: {} jobs, {} points, {} bytes, integrity ok",
                to.display(),
                r.jobs,
                r.points,
                r.bytes
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: backup of {db} to {}: {e}", to.display());
            ExitCode::from(EXIT_FAILURE)
        }
    }
}
