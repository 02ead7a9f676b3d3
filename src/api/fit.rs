//! A fit job's target, read from the store when the fit is submitted: the rules that need
//! the store (the target exists in the caller's lab, is an experiment or a DEM job, has
//! data), then the target's points written into the spec ([`crate::fit::target::complete`]),
//! so that the fit runs from its spec alone. Also the polar residual map of a finished fit.

use std::collections::HashMap;

use serde_json::Value;

use super::AppState;
use super::auth::Caller;
use super::error::ApiError;
use crate::engine::DEM_FIRST_USABLE_STRAIN;
use crate::figures::Quantity;
use crate::fit::target::{Target, TargetAngle, complete, complete_series, targets_of};
use crate::job::{FieldError, JobError};
use crate::series::Point;
use crate::store::{JobStatus, SeriesFilter, StoreError};

/// Points read per database page.
const PAGE: i64 = 5000;

fn invalid(path: &str, message: String) -> ApiError {
    ApiError::InvalidJob(JobError::Invalid(vec![FieldError {
        path: path.into(),
        message,
    }]))
}

/// The submitted text with the target (or a series' targets) written in, when it is a fit;
/// `None` for other kinds (and for text that is not JSON: parsing reports that).
pub async fn resolve(
    state: &AppState,
    caller: &Caller,
    text: &str,
) -> Result<Option<String>, ApiError> {
    let Ok(mut value) = serde_json::from_str::<Value>(text) else {
        return Ok(None);
    };
    let Some((ids, series)) = targets_of(&value) else {
        return Ok(None);
    };
    if ids.is_empty() {
        // The rules name the empty list.
        return Ok(None);
    }
    let mut loaded = Vec::with_capacity(ids.len());
    for (i, id) in ids.iter().enumerate() {
        let field = if series {
            format!("fit.target[{i}]")
        } else {
            "fit.target".to_string()
        };
        loaded.push(load(state, caller, id, &field).await?);
    }
    let targets: Vec<Target> = loaded.iter().map(Loaded::target).collect();
    let completed = if series {
        complete_series(&mut value, &ids, &targets)
    } else {
        complete(&mut value, &targets[0])
    };
    completed.map_err(|errors| ApiError::InvalidJob(JobError::Invalid(errors)))?;
    serde_json::to_string(&value)
        .map(Some)
        .map_err(|e| ApiError::Internal(e.to_string()))
}

/// A target read from the store, owning its points.
struct Loaded {
    source: &'static str,
    name: String,
    phi: f64,
    first_usable_strain: f64,
    /// Per angle (or program): its key, η12_SS and points in strain order.
    angles: Vec<(f64, Option<f64>, Vec<Point>)>,
    programs: Vec<crate::job::program::Program>,
}

impl Loaded {
    fn target(&self) -> Target<'_> {
        Target {
            source: self.source,
            name: self.name.clone(),
            phi: self.phi,
            first_usable_strain: self.first_usable_strain,
            angles: self
                .angles
                .iter()
                .map(|(t, ss, pts)| TargetAngle {
                    theta_deg: *t,
                    eta12_ss: *ss,
                    points: pts,
                })
                .collect(),
            programs: self.programs.clone(),
        }
    }
}

/// Job `id` as a fit's target, its problems on `field`: it exists in the caller's lab, is
/// an experiment or a DEM job, and has data.
async fn load(
    state: &AppState,
    caller: &Caller,
    id: &str,
    field: &str,
) -> Result<Loaded, ApiError> {
    // Another lab's job is "not found", exactly like one that does not exist.
    let job = match state.store.job(id).await {
        Ok(job) if job.lab == caller.lab => job,
        Ok(_) | Err(StoreError::NotFound) => {
            return Err(invalid(
                field,
                format!("no job {id:?} in lab {:?}", caller.lab),
            ));
        }
        Err(e) => return Err(e.into()),
    };
    let name = format!("job {id}");
    let first_usable = match job.kind.as_str() {
        "experiment" => None,
        "dem" => Some(DEM_FIRST_USABLE_STRAIN),
        kind => {
            return Err(invalid(
                field,
                format!("{name} is a {kind} job: a fit's target is an experiment or a DEM job"),
            ));
        }
    };
    let summary = state.store.summary(id).await?;
    let usable = match job.kind.as_str() {
        "dem" => job.status == JobStatus::Succeeded,
        _ => job.points > 0,
    };
    let Some((summary, accuracy, _)) = summary.filter(|_| usable) else {
        return Err(invalid(
            field,
            format!(
                "{name} has no data to fit yet (status {}, {} points): {}",
                job.status.as_str(),
                job.points,
                if job.kind == "experiment" {
                    "upload its data first"
                } else {
                    "wait until it has succeeded"
                }
            ),
        ));
    };
    let points = all_points(state, id).await?;
    // η12_SS: each angle's own for an experiment, the preshear's for a simulation.
    let mut per_angle: HashMap<u64, f64> = HashMap::new();
    if let Some(list) = accuracy["angles"].as_array() {
        for a in list {
            if let (Some(t), Some(ss)) = (a["theta_deg"].as_f64(), a["eta12_ss"].as_f64()) {
                per_angle.insert(t.to_bits(), ss);
            }
        }
    }
    let common = summary["eta12_ss"].as_f64();
    // A program job's points are grouped by program (their θ is the plate's direction ψ,
    // which changes along a program), its series' η12_SS keyed by the program's index.
    let programs: Vec<crate::job::program::Program> =
        serde_json::from_value(job.spec["protocol"]["programs"].clone()).unwrap_or_default();
    let mut angles: Vec<(f64, Option<f64>, Vec<Point>)> = Vec::new();
    for p in points {
        let key = p.program.map_or(p.theta_deg, |at| f64::from(at.program));
        match angles.iter_mut().find(|(t, _, _)| *t == key) {
            Some((_, _, list)) => list.push(p),
            None => angles.push((
                key,
                per_angle.get(&key.to_bits()).copied().or(common),
                vec![p],
            )),
        }
    }
    for (_, _, list) in &mut angles {
        list.sort_by(|a, b| a.strain.total_cmp(&b.strain));
    }
    Ok(Loaded {
        source: if job.kind == "dem" {
            "dem"
        } else {
            "experiment"
        },
        name,
        phi: job.phi,
        first_usable_strain: first_usable
            .or_else(|| accuracy["first_usable_strain"].as_f64())
            .unwrap_or(0.0),
        angles,
        programs,
    })
}

async fn all_points(state: &AppState, id: &str) -> Result<Vec<Point>, ApiError> {
    let mut out = Vec::new();
    let mut after = -1;
    loop {
        let page = state
            .store
            .points_page(id, after, &SeriesFilter::default(), PAGE)
            .await?;
        let Some(last) = page.last() else { break };
        after = last.seq as i64;
        out.extend(page);
    }
    Ok(out)
}

/// The residuals of a finished fit as curves for a polar map: (data − model)/σ of `quantity`
/// (by default η12 when η12 was fitted, else η32) in that quantity's slot, with the quantity
/// and whether every angle is ≥ 0 (the map's upper half then). A quantity the fit did not fit
/// is a 400 naming `quantity`.
pub async fn residual_curves(
    state: &AppState,
    id: &str,
    quantity: Option<Quantity>,
) -> Result<(Vec<crate::figures::Curve>, Quantity, bool), ApiError> {
    let job = state.store.job(id).await?;
    let not_fit = || {
        ApiError::Conflict(format!(
            "the residual map is of a fit; job {id} is a {} job",
            job.kind
        ))
    };
    if job.kind != "fit" {
        return Err(not_fit());
    }
    let Some((_, accuracy, _)) = state.store.summary(id).await? else {
        return Err(ApiError::Conflict(format!(
            "the fit has no result yet (status {})",
            job.status.as_str()
        )));
    };
    let residuals = accuracy["fit"]["residuals"]
        .as_array()
        .ok_or_else(not_fit)?;
    let fitted = |q: Quantity| residuals.iter().any(|a| a[q.as_str()].is_array());
    let quantity = match quantity {
        Some(q) if fitted(q) => q,
        Some(q) => {
            let other = [Quantity::Eta12, Quantity::Eta32]
                .into_iter()
                .filter(|o| fitted(*o))
                .map(Quantity::as_str)
                .collect::<Vec<_>>();
            return Err(ApiError::parameter(
                "quantity",
                format!(
                    "this fit did not fit {}; it fitted {}",
                    q.as_str(),
                    other.join(" and ")
                ),
            ));
        }
        None if fitted(Quantity::Eta12) => Quantity::Eta12,
        None => Quantity::Eta32,
    };
    let mut curves = Vec::new();
    for a in residuals {
        let theta = a["theta_deg"].as_f64().unwrap_or(f64::NAN);
        let mut c = crate::figures::Curve::new(theta);
        let strain = a["strain"].as_array().cloned().unwrap_or_default();
        let r = a[quantity.as_str()].as_array().cloned().unwrap_or_default();
        for (s, r) in strain.iter().zip(&r) {
            if let (Some(s), Some(r)) = (s.as_f64(), r.as_f64()) {
                match quantity {
                    Quantity::Eta12 => c.push(s, r, 0.0),
                    Quantity::Eta32 => c.push(s, 0.0, r),
                }
            }
        }
        curves.push(c);
    }
    let upper = curves.iter().all(|c| c.theta_deg >= 0.0);
    Ok((curves, quantity, upper))
}
