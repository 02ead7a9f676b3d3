//! Whether a fit is to be believed: named checks beside the minimiser's `status`, each
//! `ok`, `warning` (with its reason) or `skipped` (why it cannot be judged). `docs/fit.md`
//! lists them; in short:
//!
//! - `chi2`: a weighted fit's χ² against χ²(dof): above the [`CHI2_LEVEL`] quantile the
//!   model misses the data; below the 1 − [`CHI2_LEVEL`] quantile the errors are too large
//!   (or the points are not independent). Skipped for an unweighted fit.
//! - `bounds`: a parameter settled on a bound (its error is that of a constrained optimum).
//! - `information`: the information matrix near singular: a parameter the data do not see,
//!   a correlation above [`super::report::CORRELATION_FLAG`], or a condition number above
//!   [`CONDITION_LIMIT`]: which parameters cannot be told apart.
//! - `residuals`: structure in the normalised residuals of each (angle, quantity): the
//!   Wald–Wolfowitz runs test of their signs, warning when there are fewer runs than chance
//!   allows at z < −[`RUNS_Z`] (one-sided p ≈ 5e-4), reported with the lag-1
//!   autocorrelation. Series of fewer than [`MIN_RUN_POINTS`] points are not tested.
//! - `targets` (a series fit only): each target's own χ² against χ²(its dof), as `chi2`
//!   judges the whole: a target above the [`CHI2_LEVEL`] quantile is one the shared
//!   parameters do not describe, named with its χ²/dof. Skipped for an unweighted fit.

use serde::Serialize;

use super::chi2;
use super::report::{AngleResiduals, Identifiability, ParameterResult, TargetFit};

/// χ² above this quantile of χ²(dof) is a miss (and below 1 − it, errors too large).
pub const CHI2_LEVEL: f64 = 0.999;
/// Condition number of the (relative) information matrix JᵀJ above which the standard
/// errors mean nothing: forward differences carry ~1e-8 relative error, so directions
/// fixed 1e-6 as well as the best are at the noise of the Jacobian itself.
pub const CONDITION_LIMIT: f64 = 1e12;
/// z of the runs test below −RUNS_Z is structure.
pub const RUNS_Z: f64 = 3.29;
pub const MIN_RUN_POINTS: usize = 10;

/// One check.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Check {
    /// `chi2`, `bounds`, `information` or `residuals`.
    pub name: &'static str,
    /// `ok`, `warning` or `skipped`.
    pub status: &'static str,
    pub reason: String,
    /// The parameters concerned (bounds, information), the series (residuals).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub concerns: Vec<String>,
}

/// Every check, warnings first.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Quality {
    /// `ok` when no check warns, else `warning`.
    pub status: &'static str,
    pub checks: Vec<Check>,
}

/// What the checks look at.
pub struct Inputs<'a> {
    pub weighted: bool,
    pub chi2: f64,
    pub dof: usize,
    pub parameters: &'a [ParameterResult],
    pub identifiability: &'a Identifiability,
    pub residuals: &'a [AngleResiduals],
    /// A series fit's targets (none for one target: no `targets` check).
    pub targets: Option<&'a [TargetFit]>,
}

fn check(name: &'static str, warn: bool, reason: String, concerns: Vec<String>) -> Check {
    Check {
        name,
        status: if warn { "warning" } else { "ok" },
        reason,
        concerns,
    }
}

/// The profile likelihood against the covariance errors: a warning naming every parameter
/// whose profile interval is open or whose sides differ from its standard error by more
/// than [`super::profile::TRUST_FACTOR`].
fn profile_check(parameters: &[ParameterResult]) -> Check {
    let profiled: Vec<(&ParameterResult, &super::profile::Profile)> = parameters
        .iter()
        .filter_map(|q| q.profile.as_ref().map(|p| (q, p)))
        .collect();
    if profiled.is_empty() {
        return Check {
            name: "profile",
            status: "skipped",
            reason: "no profile was computed (the fit was stopped)".into(),
            concerns: Vec::new(),
        };
    }
    let end = |v: Option<f64>, r: Option<f64>, sign: char| match (v, r) {
        (Some(v), Some(r)) => format!("{} ({sign}{r:.2} σ)", num(v)),
        (Some(v), None) => num(v),
        (None, _) => "open (the bound)".to_string(),
    };
    let bad: Vec<(String, String)> = profiled
        .iter()
        .filter(|(_, p)| !p.covariance_trusted)
        .map(|(q, p)| {
            let e = q.stderr.map_or("none".to_string(), num);
            (
                q.name.clone(),
                format!(
                    "{}: the profile interval is [{}, {}] where the covariance error is ± {e}",
                    q.name,
                    end(p.lower, p.lower_ratio, '−'),
                    end(p.upper, p.upper_ratio, '+')
                ),
            )
        })
        .collect();
    if bad.is_empty() {
        return check(
            "profile",
            false,
            format!(
                "the profile likelihood's Δχ² = s² intervals agree with the covariance errors \
                 within a factor of {} for every parameter",
                super::profile::TRUST_FACTOR
            ),
            Vec::new(),
        );
    }
    let (names, words): (Vec<String>, Vec<String>) = bad.into_iter().unzip();
    check(
        "profile",
        true,
        format!(
            "the covariance error is not to be trusted (it differs from the profile likelihood \
             by more than a factor of {}): {}",
            super::profile::TRUST_FACTOR,
            words.join("; ")
        ),
        names,
    )
}

/// χ²/dof to three significant figures in words.
fn num(x: f64) -> String {
    if x.abs() >= 100.0 {
        format!("{x:.0}")
    } else if x.abs() >= 10.0 {
        format!("{x:.1}")
    } else {
        format!("{x:.3}")
    }
}

pub fn assess(i: &Inputs) -> Quality {
    let mut checks = vec![
        chi2_check(i),
        bounds_check(i.parameters),
        information_check(i.identifiability),
        residuals_check(i.residuals),
        profile_check(i.parameters),
    ];
    if let Some(targets) = i.targets {
        checks.push(targets_check(i.weighted, targets));
    }
    // Warnings first, then the others in their documented order (a stable sort).
    checks.sort_by_key(|c| c.status != "warning");
    let warn = checks.iter().any(|c| c.status == "warning");
    Quality {
        status: if warn { "warning" } else { "ok" },
        checks,
    }
}

fn chi2_check(i: &Inputs) -> Check {
    if !i.weighted {
        return Check {
            name: "chi2",
            status: "skipped",
            reason: "unweighted fit: the target has no errors to judge χ² by".into(),
            concerns: Vec::new(),
        };
    }
    let k = i.dof as f64;
    let per = i.chi2 / k;
    let p = chi2::sf(i.chi2, k);
    let high = chi2::quantile(CHI2_LEVEL, k);
    let low = chi2::quantile(1.0 - CHI2_LEVEL, k);
    let (warn, reason) = if i.chi2 > high {
        (
            true,
            format!(
                "χ²/dof = {} for {} dof: the model does not describe these data within their \
                 errors (p {}; the {CHI2_LEVEL} quantile is χ²/dof = {})",
                num(per),
                i.dof,
                if p < 1e-300 {
                    "< 1e-300".to_string()
                } else {
                    format!("= {p:.1e}")
                },
                num(high / k)
            ),
        )
    } else if i.chi2 < low {
        (
            true,
            format!(
                "χ²/dof = {} for {} dof is below the {} quantile ({}): the errors are larger \
                 than the scatter (overestimated, or the points are not independent)",
                num(per),
                i.dof,
                1.0 - CHI2_LEVEL,
                num(low / k)
            ),
        )
    } else {
        (
            false,
            format!(
                "χ²/dof = {} for {} dof (p = {p:.3}): the model describes the data within \
                 their errors",
                num(per),
                i.dof
            ),
        )
    };
    check("chi2", warn, reason, Vec::new())
}

/// Each target of a series against its own χ² distribution (see the module doc).
fn targets_check(weighted: bool, targets: &[TargetFit]) -> Check {
    if !weighted {
        return Check {
            name: "targets",
            status: "skipped",
            reason: "unweighted fit: the targets have no errors to judge their χ² by".into(),
            concerns: Vec::new(),
        };
    }
    let missed: Vec<&TargetFit> = targets
        .iter()
        .filter(|t| t.chi2 > chi2::quantile(CHI2_LEVEL, t.dof))
        .collect();
    if missed.is_empty() {
        let list: Vec<String> = targets
            .iter()
            .map(|t| format!("{} {}", t.target, num(t.chi2_dof)))
            .collect();
        return check(
            "targets",
            false,
            format!(
                "every target is described within its errors (χ²/dof: {})",
                list.join(", ")
            ),
            Vec::new(),
        );
    }
    let words: Vec<String> = missed
        .iter()
        .map(|t| {
            format!(
                "{} (φ = {}): χ²/dof = {} for {:.0} dof (the {CHI2_LEVEL} quantile is {})",
                t.target,
                t.phi,
                num(t.chi2_dof),
                t.dof,
                num(chi2::quantile(CHI2_LEVEL, t.dof) / t.dof)
            )
        })
        .collect();
    let one = missed.len() == 1;
    check(
        "targets",
        true,
        format!(
            "the shared parameters do not describe {}: {}; fit {} or free {} parameters per \
             target (fit.per_target)",
            if one {
                "this target within its errors"
            } else {
                "these targets within their errors"
            },
            words.join("; "),
            if one { "it alone" } else { "them alone" },
            if one { "its" } else { "their" },
        ),
        missed.iter().map(|t| t.target.clone()).collect(),
    )
}

fn bounds_check(parameters: &[ParameterResult]) -> Check {
    let on: Vec<&ParameterResult> = parameters.iter().filter(|p| p.at_bound).collect();
    if on.is_empty() {
        return check(
            "bounds",
            false,
            "every parameter inside its bounds".into(),
            Vec::new(),
        );
    }
    let reason = on
        .iter()
        .map(|p| {
            let (which, at) = if (p.value - p.min).abs() <= (p.max - p.value).abs() {
                ("lower", p.min)
            } else {
                ("upper", p.max)
            };
            format!(
                "{} settled on its {which} bound {at}: widen the bound or fix it",
                p.name
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    check(
        "bounds",
        true,
        reason,
        on.iter().map(|p| p.name.clone()).collect(),
    )
}

fn information_check(id: &Identifiability) -> Check {
    let smallest = id.singular_values.last().copied().unwrap_or(1.0);
    let condition = if smallest > 0.0 {
        1.0 / (smallest * smallest)
    } else {
        f64::INFINITY
    };
    let mut concerns: Vec<String> = Vec::new();
    for f in &id.flags {
        for p in &f.parameters {
            if !concerns.contains(p) {
                concerns.push(p.clone());
            }
        }
    }
    if !id.flags.is_empty() {
        let words: Vec<&str> = id.flags.iter().map(|f| f.message.as_str()).collect();
        return check("information", true, words.join("; "), concerns);
    }
    if condition > CONDITION_LIMIT {
        return check(
            "information",
            true,
            format!(
                "the information matrix is near singular (condition number {condition:.1e}): \
                 the data barely fix {}; the standard errors are not to be trusted",
                id.worst_fixed
            ),
            id.worst_fixed
                .split(" · ")
                .map(|t| t.split('^').next().unwrap_or(t).to_string())
                .collect(),
        );
    }
    check(
        "information",
        false,
        format!(
            "every parameter determined, no correlation above {}, condition number \
             {condition:.1e}",
            super::report::CORRELATION_FLAG
        ),
        Vec::new(),
    )
}

/// (runs, expected runs, z) of the signs of `r`; None when too short or one-signed.
pub fn runs_test(r: &[f64]) -> Option<(usize, f64, f64)> {
    let signs: Vec<bool> = r.iter().filter(|x| **x != 0.0).map(|x| *x > 0.0).collect();
    let n = signs.len();
    let pos = signs.iter().filter(|s| **s).count() as f64;
    let neg = n as f64 - pos;
    if n < MIN_RUN_POINTS {
        return None;
    }
    let runs = 1 + signs.windows(2).filter(|w| w[0] != w[1]).count();
    let nf = n as f64;
    let mu = 2.0 * pos * neg / nf + 1.0;
    let var = (mu - 1.0) * (mu - 2.0) / (nf - 1.0);
    if pos == 0.0 || neg == 0.0 || var <= 0.0 {
        // Every residual of one sign: as structured as it gets.
        return Some((runs, mu, f64::NEG_INFINITY));
    }
    Some((runs, mu, (runs as f64 - mu) / var.sqrt()))
}

/// Σ r_i r_{i+1} / Σ r_i².
pub fn lag1(r: &[f64]) -> f64 {
    let ss: f64 = r.iter().map(|x| x * x).sum();
    if ss == 0.0 {
        return 0.0;
    }
    r.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / ss
}

fn residuals_check(residuals: &[AngleResiduals]) -> Check {
    let mut structured = Vec::new();
    let mut lowest = f64::INFINITY;
    let mut tested = 0;
    for a in residuals {
        for (q, r) in [("eta12", &a.eta12), ("eta32", &a.eta32)] {
            let Some(r) = r else { continue };
            let Some((runs, mu, z)) = runs_test(r) else {
                continue;
            };
            tested += 1;
            lowest = lowest.min(z);
            if z < -RUNS_Z {
                let runs_words = if z.is_finite() {
                    format!("{runs} runs of sign where chance gives {mu:.0} (z = {z:.1})")
                } else {
                    "every residual of one sign".to_string()
                };
                let mut name = match a.program {
                    Some(k) => format!("program {k}"),
                    None => format!("θ = {}°", a.theta_deg),
                };
                if let Some(t) = a.target {
                    name = format!("target {t} {name}");
                }
                structured.push((
                    format!("{name} {q}"),
                    format!(
                        "{name} {q}: {runs_words}, lag-1 autocorrelation {:.2}",
                        lag1(r)
                    ),
                ));
            }
        }
    }
    if tested == 0 {
        return Check {
            name: "residuals",
            status: "skipped",
            reason: format!("no series of {MIN_RUN_POINTS} points or more to test"),
            concerns: Vec::new(),
        };
    }
    if structured.is_empty() {
        return check(
            "residuals",
            false,
            format!(
                "no structure: the signs of the residuals alternate as noise does in every \
                 series ({tested} tested, lowest runs-test z = {lowest:.1})"
            ),
            Vec::new(),
        );
    }
    let words: Vec<String> = structured.iter().map(|s| s.1.clone()).collect();
    check(
        "residuals",
        true,
        format!("the misfit is systematic, not noise: {}", words.join("; ")),
        structured.into_iter().map(|s| s.0).collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_runs_test_counts_runs_and_knows_chance() {
        // + + − − + − + + − −: 6 runs.
        let (runs, mu, z) = runs_test(&[1., 2., -1., -1., 3., -2., 1., 1., -1., -1.]).unwrap();
        assert_eq!(runs, 6);
        // n+ = 5, n− = 5: μ = 6, var = 5·4/9.
        assert!((mu - 6.0).abs() < 1e-12 && z.abs() < 1e-12);
        // A smooth misfit (one sign change) is structure; alternation is not.
        let smooth: Vec<f64> = (0..40).map(|i| (i as f64 / 40.0 * 3.0).cos()).collect();
        assert!(runs_test(&smooth).unwrap().2 < -RUNS_Z);
        assert!(lag1(&smooth) > 0.9);
        let alt: Vec<f64> = (0..40)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        assert!(runs_test(&alt).unwrap().2 > 0.0);
        assert!((lag1(&alt) + 39.0 / 40.0).abs() < 1e-12);
        assert!(runs_test(&[1.0; 5]).is_none());
    }
}
