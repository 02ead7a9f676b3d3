//! A fit's target turned into its spec: the points of the target (from the store, an
//! exported series or an upload file) selected by `fit.fit_to`, written into the submitted
//! JSON as `fit.data`, with `phi` and `protocol` set from the target. Pure: the service and
//! `shearlab fit` read the target their own way and both call [`complete`].

use serde_json::{Value, json};

use crate::job::FieldError;
use crate::job::fit::{FitAngle, FitData, FitMember};
use crate::job::program::Program;
use crate::series::Point;

/// One angle of a target as read (or one program: its points carry their places): its
/// η12_SS and points in strain order.
pub struct TargetAngle<'a> {
    /// The angle; for a program, the program's index.
    pub theta_deg: f64,
    pub eta12_ss: Option<f64>,
    pub points: &'a [Point],
}

/// A target as read.
pub struct Target<'a> {
    /// `"experiment"`, `"dem"` or `"file"`.
    pub source: &'a str,
    /// Its name in messages (`job 3f2…`, `series.csv`).
    pub name: String,
    pub phi: f64,
    pub angles: Vec<TargetAngle<'a>>,
    /// Strain after the rotation before which the target's data are not used by default
    /// (an experiment's instrument, a simulation's contact memory).
    pub first_usable_strain: f64,
    /// The target's `protocol.programs` when it ran flow programs (its angles are then its
    /// programs, `theta_deg` the program's index); empty for a θ target.
    pub programs: Vec<Program>,
}

fn err(path: &str, message: impl Into<String>) -> FieldError {
    FieldError {
        path: path.into(),
        message: message.into(),
    }
}

fn number(v: &Value) -> Option<f64> {
    v.as_f64()
}

/// Write the target into a submitted fit spec (`value`, kind "fit"): `fit.data`, `phi`,
/// `protocol` and `fit.fit_to.strain_min`. Every problem names its field.
pub fn complete(value: &mut Value, target: &Target) -> Result<(), Vec<FieldError>> {
    let mut errors = Vec::new();
    let along_programs = target
        .angles
        .iter()
        .any(|a| a.points.iter().any(|p| p.program.is_some()));
    if along_programs && target.programs.is_empty() {
        // Its points are keyed by (program, segment): the model must run along the same
        // programs, which only the target's spec gives.
        return Err(vec![err(
            "fit.target",
            format!(
                "{} ran flow programs but its protocol.programs are not known here: fit it \
                 through the service, or give the experiment's spec",
                target.name
            ),
        )]);
    }
    let fit = &value["fit"];
    if !fit["data"].is_null() {
        errors.push(err(
            "fit.data",
            "is written from fit.target; do not send it (give the target's id)",
        ));
    }
    let to = &fit["fit_to"];
    let strain_min = match &to["strain_min"] {
        Value::Null => target.first_usable_strain,
        v => number(v).unwrap_or(f64::NAN),
    };
    let strain_max = match &to["strain_max"] {
        Value::Null => f64::INFINITY,
        v => number(v).unwrap_or(f64::NAN),
    };
    // A window that is no window names its own field (not "no points to fit" on the target).
    for (field, v) in [("strain_min", strain_min), ("strain_max", strain_max)] {
        if v.is_nan() {
            errors.push(err(
                &format!("fit.fit_to.{field}"),
                format!("{} is not a number", to[field]),
            ));
        }
    }
    if strain_min >= strain_max {
        errors.push(err(
            "fit.fit_to.strain_max",
            format!("{strain_max} is not above strain_min = {strain_min}"),
        ));
    }
    if along_programs && !to["theta_deg"].is_null() {
        errors.push(err(
            "fit.fit_to.theta_deg",
            format!(
                "{} ran flow programs: every program is fitted (theta_deg chooses the angles \
                 of a θ target)",
                target.name
            ),
        ));
    }
    // After every change of direction the instrument settles again: by default each
    // segment's first `first_usable_strain` is left out, as the first one's is.
    let settle = if to["strain_min"].is_null() {
        target.first_usable_strain
    } else {
        0.0
    };
    let angles_there: Vec<f64> = target.angles.iter().map(|a| a.theta_deg).collect();
    let list = |v: &[f64]| {
        v.iter()
            .map(|t| t.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let chosen: Vec<f64> = match to["theta_deg"].as_array() {
        None => angles_there.clone(),
        Some(list_given) => {
            let mut out = Vec::new();
            for (i, t) in list_given.iter().enumerate() {
                match number(t) {
                    Some(t) if angles_there.contains(&t) => out.push(t),
                    Some(t) => errors.push(err(
                        &format!("fit.fit_to.theta_deg[{i}]"),
                        format!(
                            "{t} is not an angle of {} ({})",
                            target.name,
                            list(&angles_there)
                        ),
                    )),
                    None => {}
                }
            }
            out
        }
    };
    if !(target.phi.is_finite() && target.phi > 0.0) {
        errors.push(err(
            "phi",
            format!("{} has no volume fraction to fit at", target.name),
        ));
    }
    match &value["phi"] {
        Value::Null => {}
        v if number(v) == Some(target.phi) => {}
        v => errors.push(err(
            "phi",
            format!(
                "{v} differs from the target's phi = {}: a fit takes φ from its target (omit it)",
                target.phi
            ),
        )),
    }
    if let Some(p) = value["protocol"].as_object()
        && p.keys().any(|k| k != "preshear")
    {
        errors.push(err(
            "protocol",
            "is set from the target for kind \"fit\": only protocol.preshear may be given",
        ));
    }
    let mut angles = Vec::new();
    for a in target
        .angles
        .iter()
        .filter(|a| chosen.contains(&a.theta_deg))
    {
        let mut used: Vec<&Point> = a
            .points
            .iter()
            .filter(|p| p.strain >= strain_min && p.strain <= strain_max)
            .filter(|p| p.program.is_none_or(|at| at.segment_strain >= settle))
            .collect();
        // A program's points in the order of their places (a segment's end and the next
        // one's 0⁺ share a program strain).
        used.sort_by(|x, y| match (x.program, y.program) {
            (Some(u), Some(v)) => (u.segment, u.segment_strain)
                .partial_cmp(&(v.segment, v.segment_strain))
                .unwrap_or(std::cmp::Ordering::Equal),
            _ => x.strain.total_cmp(&y.strain),
        });
        if used.is_empty() {
            continue;
        }
        let Some(ss) = a.eta12_ss.filter(|s| s.is_finite() && *s > 0.0) else {
            errors.push(err(
                "fit.target",
                format!(
                    "{}: θ = {}° has no η12_SS to normalise by",
                    target.name, a.theta_deg
                ),
            ));
            continue;
        };
        let col = |f: fn(&Point) -> f64| used.iter().map(|p| f(p)).collect::<Vec<f64>>();
        let errs = |f: fn(&Point) -> Option<f64>| -> Option<Vec<f64>> {
            used.iter()
                .map(|p| f(p).filter(|e| e.is_finite() && *e > 0.0))
                .collect()
        };
        let program = along_programs.then_some(a.theta_deg as u32);
        if let Some(k) = program
            && (a.theta_deg.fract() != 0.0 || k as usize >= target.programs.len())
        {
            errors.push(err(
                "fit.target",
                format!(
                    "{}: its points name program {}, which it does not have",
                    target.name, a.theta_deg
                ),
            ));
            continue;
        }
        let places = |f: fn(&crate::series::ProgramAt) -> f64| -> Option<Vec<f64>> {
            program.map(|_| {
                used.iter()
                    .map(|p| p.program.map_or(f64::NAN, |at| f(&at)))
                    .collect()
            })
        };
        angles.push(FitAngle {
            theta_deg: a.theta_deg,
            target: None,
            program,
            segment: places(|at| f64::from(at.segment))
                .map(|v| v.into_iter().map(|x| x as u32).collect()),
            segment_strain: places(|at| at.segment_strain),
            eta12_ss: ss,
            strain: col(|p| p.strain),
            eta12: col(|p| p.eta12),
            eta32: col(|p| p.eta32),
            eta12_err: errs(|p| p.eta12_err),
            eta32_err: errs(|p| p.eta32_err),
        });
    }
    if angles.is_empty() && errors.is_empty() {
        // A window that misses the data names the edge that put it there; only a target
        // without points at the angles chosen is the target's fault.
        let (lo, hi) = target
            .angles
            .iter()
            .filter(|a| chosen.contains(&a.theta_deg))
            .flat_map(|a| a.points.iter().map(|p| p.strain))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
                (lo.min(s), hi.max(s))
            });
        let field = if lo > hi {
            "fit.target"
        } else if strain_min > hi && !to["strain_min"].is_null() {
            "fit.fit_to.strain_min"
        } else if strain_max < lo || !to["strain_max"].is_null() {
            "fit.fit_to.strain_max"
        } else if !to["strain_min"].is_null() {
            "fit.fit_to.strain_min"
        } else {
            "fit.target"
        };
        let range = if lo > hi {
            "no data".to_string()
        } else {
            format!("data from strain {lo} to {hi}")
        };
        errors.push(err(
            field,
            format!(
                "{} has no points to fit with strain in [{strain_min}, {strain_max}] at the \
                 angles chosen ({range})",
                target.name
            ),
        ));
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    let strain = angles
        .iter()
        .filter_map(|a| a.strain.last().copied())
        .fold(0.0f64, f64::max);
    let preshear = match value["protocol"]["preshear"].clone() {
        Value::Null => json!("steady"),
        v => v,
    };
    let data = FitData {
        source: target.source.to_string(),
        angles,
        targets: None,
    };
    value["phi"] = json!(target.phi);
    value["protocol"] = if along_programs {
        // The model runs along the target's programs, each from the same preshear.
        json!({"preshear": preshear, "programs": target.programs})
    } else {
        json!({
            "preshear": preshear,
            "theta_deg": data.angles.iter().map(|a| a.theta_deg).collect::<Vec<_>>(),
            // Strain 0 (only the 0⁺ point fitted) is no protocol: a GW job needs a strain.
            "strain": if strain > 0.0 { strain } else { 1e-9 },
        })
    };
    let fit = &mut value["fit"];
    if fit["fit_to"].is_null() {
        fit["fit_to"] = json!({});
    }
    if fit["fit_to"].is_object() {
        fit["fit_to"]["strain_min"] = json!(strain_min);
    }
    fit["data"] = serde_json::to_value(&data).unwrap_or(Value::Null);
    Ok(())
}

/// Write a series of targets (`ids[i]` read as `targets[i]`) into a submitted fit spec:
/// each completed as if alone ([`complete`], its problems on `fit.target[i]`), their
/// series merged into one `fit.data` whose angles name their target, `fit.data.targets`
/// with each one's φ, `phi` the largest (the bounds' rules hold for every target) and a
/// protocol of every angle to the largest strain fitted.
pub fn complete_series(
    value: &mut Value,
    ids: &[String],
    targets: &[Target],
) -> Result<(), Vec<FieldError>> {
    let mut errors = Vec::new();
    if !value["phi"].is_null() {
        errors.push(err(
            "phi",
            "a series fit takes each target's φ from the target (omit it)",
        ));
    }
    let mut angles = Vec::new();
    let mut members = Vec::new();
    let mut strain_min = f64::INFINITY;
    let mut protocol = json!({});
    for (i, (id, t)) in ids.iter().zip(targets).enumerate() {
        let field = format!("fit.target[{i}]");
        if !t.programs.is_empty() {
            errors.push(err(
                &field,
                format!(
                    "{} ran flow programs: a series fit is of θ targets (fit it alone)",
                    t.name
                ),
            ));
            continue;
        }
        let mut one = value.clone();
        one["phi"] = Value::Null;
        if let Err(list) = complete(&mut one, t) {
            for mut e in list {
                if e.path == "fit.target" {
                    e.path.clone_from(&field);
                }
                if !errors.contains(&e) {
                    errors.push(e);
                }
            }
            continue;
        }
        let data: FitData = match serde_json::from_value(one["fit"]["data"].take()) {
            Ok(d) => d,
            Err(e) => {
                errors.push(err(&field, e.to_string()));
                continue;
            }
        };
        strain_min = strain_min.min(one["fit"]["fit_to"]["strain_min"].as_f64().unwrap_or(0.0));
        protocol = one["protocol"].take();
        angles.extend(data.angles.into_iter().map(|mut a| {
            a.target = Some(i as u32);
            a
        }));
        members.push(FitMember {
            target: id.clone(),
            phi: t.phi,
            source: t.source.to_string(),
        });
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    let mut thetas: Vec<f64> = angles.iter().map(|a| a.theta_deg).collect();
    thetas.sort_by(f64::total_cmp);
    thetas.dedup();
    let strain = angles
        .iter()
        .filter_map(|a| a.strain.last().copied())
        .fold(0.0f64, f64::max);
    let phi = members.iter().map(|m| m.phi).fold(0.0f64, f64::max);
    let source = match members.first() {
        Some(m) if members.iter().all(|n| n.source == m.source) => m.source.clone(),
        _ => "series".to_string(),
    };
    let data = FitData {
        source,
        angles,
        targets: Some(members),
    };
    value["phi"] = json!(phi);
    value["protocol"] = json!({
        "preshear": protocol["preshear"].clone(),
        "theta_deg": thetas,
        "strain": if strain > 0.0 { strain } else { 1e-9 },
    });
    let fit = &mut value["fit"];
    if fit["fit_to"].is_null() {
        fit["fit_to"] = json!({});
    }
    if fit["fit_to"].is_object() {
        fit["fit_to"]["strain_min"] = json!(strain_min);
    }
    fit["data"] = serde_json::to_value(&data).unwrap_or(Value::Null);
    Ok(())
}

/// The ids a submitted fit names as its targets (one, or a series' list), if the JSON is a
/// fit; `None` for other kinds and for a target that is neither a string nor a list of
/// strings (parsing then names it).
pub fn targets_of(value: &Value) -> Option<(Vec<String>, bool)> {
    if value["kind"].as_str() != Some("fit") {
        return None;
    }
    match &value["fit"]["target"] {
        Value::String(id) => Some((vec![id.clone()], false)),
        Value::Array(list) => list
            .iter()
            .map(|v| v.as_str().map(str::to_string))
            .collect::<Option<Vec<_>>>()
            .map(|ids| (ids, true)),
        _ => None,
    }
}
