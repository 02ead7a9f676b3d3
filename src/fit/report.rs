//! What a fit reports: the parameters with standard errors, their correlations, χ²/dof, the
//! residuals per (θ, γ), the iterations, and whether the data determine the parameters.
//!
//! - Covariance C = s² (J_pᵀ J_p)⁺ with J_p = ∂r/∂p at the optimum (forward differences in
//!   the parameters themselves, not in the transformed coordinates) and s² = χ²/dof, the
//!   residual variance: for a correctly weighted fit s² ≈ 1 and C is the usual inverse
//!   Fisher matrix; for an unweighted fit (or a model that misses the data) the errors grow
//!   with the misfit. Standard errors √C_kk, correlations C_kl/√(C_kk C_ll).
//! - Identifiability: a standard error larger than the parameter's range, or a correlation
//!   above [`CORRELATION_FLAG`] in magnitude, is flagged. The words come from the SVD of the
//!   Jacobian in relative parameters (J_p · diag(p)): its largest right singular vector is
//!   the combination the data fix best, its smallest the one they fix worst; each is written
//!   as a product of powers (δ ln p). A direction with singular value at or below
//!   [`RCOND`] of the largest is not seen at all: the parameters in it get no error.

use std::collections::BTreeMap;

use nalgebra::DMatrix;
use serde::Serialize;

use super::lm::{self, Termination};
use super::quality::{self, Quality};
use super::residuals::{Evaluation, Evaluator, Weighting};
use crate::job::FitPlan;
use crate::job::fit::{FitQuantity, PARAMETERS, get};

/// |correlation| above this is flagged.
pub const CORRELATION_FLAG: f64 = 0.99;
/// Singular values of J at or below this fraction of the largest are directions the data
/// do not see.
pub const RCOND: f64 = 1e-10;

/// One accepted iteration of the minimiser (0: the start).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IterationLog {
    pub iteration: u32,
    /// χ² = Σ r² at this iterate.
    pub chi2: f64,
    /// Damping after the step (none at the start).
    pub lambda: Option<f64>,
    pub parameters: BTreeMap<String, f64>,
}

/// One fitted parameter.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParameterResult {
    /// The parameter (`beta`), or in a series a per-target one with its target's index
    /// in `fit.target` (`beta[1]`).
    pub name: String,
    /// A per-target parameter's target id.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target: Option<String>,
    pub value: f64,
    /// None: the data do not see this parameter (a singular direction).
    pub stderr: Option<f64>,
    pub start: f64,
    pub min: f64,
    pub max: f64,
    /// On a bound: the error is that of a constrained optimum.
    pub at_bound: bool,
    /// The profile likelihood's Δχ² = s² interval beside the covariance error
    /// ([`super::profile`]); absent when the fit was stopped before it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub profile: Option<super::profile::Profile>,
}

/// A problem of identifiability.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Flag {
    pub parameters: Vec<String>,
    pub message: String,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Identifiability {
    /// Every parameter determined, no correlation above the threshold.
    pub identified: bool,
    pub flags: Vec<Flag>,
    /// Singular values of the relative Jacobian, largest first, divided by the largest.
    pub singular_values: Vec<f64>,
    /// The combination the data fix best (largest singular vector), as a product of powers.
    pub best_fixed: String,
    /// The combination the data fix worst (smallest singular vector).
    pub worst_fixed: String,
    /// In words.
    pub summary: String,
}

/// The residuals of one angle, (data − model)/σ, at the target's strains.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AngleResiduals {
    /// The angle; for a program, its index (as `program`).
    pub theta_deg: f64,
    /// The program's index in `protocol.programs` for a fit along flow programs; `strain`
    /// is then since the program's start.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub program: Option<u32>,
    /// A series fit: the index in `fit.target` of this angle's target.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target: Option<u32>,
    /// Σ r² of this angle (both quantities).
    pub chi2: f64,
    pub strain: Vec<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eta12: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eta32: Option<Vec<f64>>,
}

/// A distinct minimum found by the search.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Minimum {
    pub parameters: BTreeMap<String, f64>,
    /// Standard errors at this minimum (null: not determined).
    pub stderr: BTreeMap<String, Option<f64>>,
    pub chi2: f64,
    pub chi2_dof: f64,
    /// Starts whose local minimisation ended here.
    pub starts: usize,
    /// The start of its best run (index into the design, 0 the given `start`).
    pub best_start: usize,
}

/// How the minimum was searched for, and what else was found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SearchReport {
    /// `global` or `local`.
    pub method: &'static str,
    /// `latin_hypercube` (the given start first) or `start`.
    pub design: &'static str,
    pub starts: u32,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    pub max_evaluations: u64,
    /// Starts run (the others were left when the budget was spent or the fit was stopped).
    pub starts_run: usize,
    /// Runs that converged (the minima are theirs).
    pub converged: usize,
    /// Runs stopped by their iteration cap, budget or lack of descent.
    pub unfinished: usize,
    /// Runs that ended in a jamming region (not minima of the data).
    pub jammed: usize,
    /// The budget ran out before every start had run or finished.
    pub budget_exhausted: bool,
    /// Distinct minima, best first (at most [`MAX_MINIMA`]); the first is the answer.
    pub minima: Vec<Minimum>,
    /// Distinct minima found in all.
    pub minima_found: usize,
    /// A minimum after the best within the 95 % quantile of Δχ²: the data do not choose.
    pub ambiguous: bool,
    /// The Δχ²/s² limit (χ²(k) 95 % quantile, k freed parameters).
    pub delta_chi2_limit: f64,
    /// In words.
    pub summary: String,
}

/// One target of a series fit: its own share of the fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetFit {
    pub target: String,
    pub phi: f64,
    /// Its data values fitted.
    pub values: usize,
    /// Σ r² over its values.
    pub chi2: f64,
    /// Its values less its own parameters and its share of the shared ones
    /// (shared × values / all values): the targets' dof add up to the fit's.
    pub dof: f64,
    pub chi2_dof: f64,
    /// P(χ²_dof > χ²) of its own χ² (weighted fits; null unweighted).
    pub p_value: Option<f64>,
}

/// Minima listed in a report.
pub const MAX_MINIMA: usize = 10;

/// Model-comparison numbers (lower is better, on the same data only).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Criteria {
    /// Weighted: χ² + 2k; unweighted: n ln(χ²/n) + 2k.
    pub aic: f64,
    /// Weighted: χ² + k ln n; unweighted: n ln(χ²/n) + k ln n.
    pub bic: f64,
}

/// Everything a fit reports (stored as the job's `accuracy.fit`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitResult {
    /// What stopped the minimiser at the answer: `converged`, `max_iterations`,
    /// `max_evaluations`, `no_descent` or `stopped`.
    pub status: &'static str,
    /// Whether to believe it: the checks (see [`super::quality`]).
    pub quality: Quality,
    pub termination: Termination,
    pub target: crate::job::fit::FitTarget,
    pub parameters: Vec<ParameterResult>,
    /// The parameters held fixed, at their values.
    pub fixed: BTreeMap<String, f64>,
    /// Correlations in the order of `parameters` (null where a parameter has no error).
    pub correlation: Vec<Vec<Option<f64>>>,
    pub chi2: f64,
    /// Data values fitted minus parameters freed.
    pub dof: usize,
    pub chi2_dof: f64,
    /// Data values fitted (points × quantities).
    pub values: usize,
    pub quantities: Vec<FitQuantity>,
    pub normalised: bool,
    pub weighting: Weighting,
    /// Parameter sets evaluated (each one exact GW solution per angle).
    pub evaluations: u64,
    /// GW solutions (evaluations × angles).
    pub solves: u64,
    pub iterations: Vec<IterationLog>,
    pub identifiability: Identifiability,
    pub residuals: Vec<AngleResiduals>,
    /// A series fit: each target's χ² and dof (absent for one target).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub targets: Option<Vec<TargetFit>>,
    pub criteria: Criteria,
    pub search: SearchReport,
    /// Refits to resampled data, when `fit.bootstrap` asked for them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bootstrap: Option<super::bootstrap::Bootstrap>,
}

fn status(t: Termination) -> &'static str {
    match t {
        Termination::Gradient | Termination::Cost | Termination::Step => "converged",
        Termination::MaxIterations => "max_iterations",
        Termination::Budget => "max_evaluations",
        Termination::NoDescent => "no_descent",
        Termination::Stopped => "stopped",
    }
}

/// The covariance at a parameter set and what it says about identifiability.
#[derive(Debug, Clone)]
pub struct Errors {
    pub c: DMatrix<f64>,
    pub stderr: Vec<Option<f64>>,
    /// Singular values and right singular vectors of the relative Jacobian.
    pub sv: nalgebra::DVector<f64>,
    pub v_t: DMatrix<f64>,
    /// Directions the data do not see.
    pub unseen: Vec<usize>,
}

/// Standard errors at `p` (with its evaluation `at`): see the module doc.
pub fn errors(plan: &FitPlan, eval: &mut Evaluator, p: &[f64], at: &Evaluation) -> Errors {
    let n = p.len();
    let m = at.r.len();
    let dof = m.saturating_sub(n).max(1);
    let s2 = at.r.norm_squared() / dof as f64;
    let j = eval.jacobian_p(p, at);
    let (c, _, _) = lm::covariance(&j, RCOND);
    // Relative Jacobian: columns times the parameter's scale (its value, or its range when
    // the value is 0).
    let mut jr = j;
    for (k, (f, &v)) in plan.freed.iter().zip(p).enumerate() {
        let scale = if v.abs() > 1e-3 * (f.max - f.min) {
            v.abs()
        } else {
            f.max - f.min
        };
        jr.column_mut(k).scale_mut(scale);
    }
    let (_, sv, v_t) = lm::covariance(&jr, RCOND);
    let smax = sv.max().max(f64::MIN_POSITIVE);
    let unseen: Vec<usize> = (0..n).filter(|&k| sv[k] <= RCOND * smax).collect();
    // A parameter with weight in an unseen direction has no error.
    let undetermined = |k: usize| unseen.iter().any(|&d| v_t[(d, k)].abs() > 1e-6);
    let stderr = (0..n)
        .map(|k| (!undetermined(k)).then(|| (c[(k, k)] * s2).sqrt()))
        .collect();
    Errors {
        c,
        stderr,
        sv,
        v_t,
        unseen,
    }
}

/// The report at the best parameters `best` (with their evaluation `at_best` and errors),
/// ended by `termination`, with the iterations of its start and the search.
pub struct Answer<'a> {
    pub best: &'a [f64],
    pub at_best: &'a Evaluation,
    pub errors: Errors,
    pub termination: Termination,
    pub iterations: Vec<IterationLog>,
    pub search: SearchReport,
    /// Evaluations and solves of the whole search.
    pub evaluations: u64,
    pub solves: u64,
    /// Per freed parameter, its profile (empty: not computed).
    pub profiles: Vec<super::profile::Profile>,
}

pub fn build(plan: &FitPlan, weighting: Weighting, a: Answer) -> FitResult {
    let best = a.best;
    let n = best.len();
    let m = a.at_best.r.len();
    let chi2 = a.at_best.r.norm_squared();
    let dof = m.saturating_sub(n).max(1);
    let chi2_dof = chi2 / dof as f64;
    let Errors {
        c,
        stderr,
        sv,
        v_t,
        unseen,
    } = a.errors;
    let correlation = correlations(&c, &stderr);
    let transform = super::bounds::Transform::new(&plan.freed);
    let parameters: Vec<ParameterResult> = plan
        .freed
        .iter()
        .zip(best)
        .enumerate()
        .map(|(k, (f, &v))| ParameterResult {
            name: f.label(),
            target: f.target.map(|k| plan.members[k].target.clone()),
            value: v,
            stderr: stderr[k],
            start: f.start,
            min: f.min,
            max: f.max,
            at_bound: transform.at_bound(k, v),
            profile: a.profiles.get(k).cloned(),
        })
        .collect();
    let identifiability = identifiability(&parameters, &correlation, &sv, &v_t, &unseen);
    let fixed = PARAMETERS
        .iter()
        .filter(|name| !plan.freed.iter().any(|f| f.name == **name))
        .map(|name| (name.to_string(), get(&plan.params, name)))
        .collect();
    let residuals = residuals(plan, a.at_best);
    let weighted = weighting.kind == "errors";
    let targets = (!plan.members.is_empty()).then(|| per_target(plan, &residuals, weighted));
    let quality = quality::assess(&quality::Inputs {
        weighted,
        chi2,
        dof,
        parameters: &parameters,
        identifiability: &identifiability,
        residuals: &residuals,
        targets: targets.as_deref(),
    });
    let (k, nf) = (n as f64, m as f64);
    let fit_term = if weighted {
        chi2
    } else {
        nf * (chi2.max(f64::MIN_POSITIVE) / nf).ln()
    };
    FitResult {
        status: status(a.termination),
        quality,
        termination: a.termination,
        target: plan.target.clone(),
        parameters,
        fixed,
        correlation,
        chi2,
        dof,
        chi2_dof,
        values: m,
        quantities: plan.quantities.clone(),
        normalised: plan.normalised,
        weighting,
        evaluations: a.evaluations,
        solves: a.solves,
        iterations: a.iterations,
        identifiability,
        residuals,
        targets,
        criteria: Criteria {
            aic: fit_term + 2.0 * k,
            bic: fit_term + k * nf.ln(),
        },
        search: a.search,
        bootstrap: None,
    }
}

fn correlations(c: &DMatrix<f64>, stderr: &[Option<f64>]) -> Vec<Vec<Option<f64>>> {
    let n = stderr.len();
    (0..n)
        .map(|k| {
            (0..n)
                .map(|l| match (stderr[k], stderr[l]) {
                    (Some(_), Some(_)) if k == l => Some(1.0),
                    (Some(_), Some(_)) => {
                        let d = (c[(k, k)] * c[(l, l)]).sqrt();
                        (d > 0.0).then(|| (c[(k, l)] / d).clamp(-1.0, 1.0))
                    }
                    _ => None,
                })
                .collect()
        })
        .collect()
}

/// `alpha0^1 · chi0^-0.98` from a direction in δ ln p.
fn monomial(names: &[String], v: &[f64]) -> String {
    let big = v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    if big == 0.0 {
        return String::new();
    }
    // The sign that makes the largest component positive.
    let sign = v
        .iter()
        .find(|x| x.abs() == big)
        .map_or(1.0, |x| x.signum());
    let terms: Vec<String> = names
        .iter()
        .zip(v)
        .filter(|(_, x)| x.abs() >= 0.05 * big)
        .map(|(name, x)| {
            let e = sign * x / big;
            if (e - 1.0).abs() < 0.005 {
                name.clone()
            } else {
                format!("{name}^{e:.2}")
            }
        })
        .collect();
    terms.join(" · ")
}

fn identifiability(
    parameters: &[ParameterResult],
    correlation: &[Vec<Option<f64>>],
    sv: &nalgebra::DVector<f64>,
    v_t: &DMatrix<f64>,
    unseen: &[usize],
) -> Identifiability {
    let n = parameters.len();
    let names: Vec<String> = parameters.iter().map(|p| p.name.clone()).collect();
    let mut flags = Vec::new();
    for p in parameters {
        match p.stderr {
            None => flags.push(Flag {
                parameters: vec![p.name.clone()],
                message: format!(
                    "{}: the data do not see it (a direction of the Jacobian with singular \
                     value below {RCOND} of the largest): no standard error",
                    p.name
                ),
            }),
            Some(e) if e > p.max - p.min => flags.push(Flag {
                parameters: vec![p.name.clone()],
                message: format!(
                    "{}: standard error {:.3} is larger than its range [{}, {}]: the data do \
                     not determine it",
                    p.name, e, p.min, p.max
                ),
            }),
            _ => {}
        }
    }
    for k in 0..n {
        for l in k + 1..n {
            if let Some(c) = correlation[k][l]
                && c.abs() > CORRELATION_FLAG
            {
                flags.push(Flag {
                    parameters: vec![names[k].clone(), names[l].clone()],
                    message: format!(
                        "{} and {} are correlated ({c:.4}): the data fix a combination of \
                         them, not each",
                        names[k], names[l]
                    ),
                });
            }
        }
    }
    let smax = sv.max().max(f64::MIN_POSITIVE);
    let row = |k: usize| -> Vec<f64> { (0..n).map(|c| v_t[(k, c)]).collect() };
    let best_fixed = if n > 0 {
        monomial(&names, &row(0))
    } else {
        String::new()
    };
    let worst_fixed = if n > 0 {
        monomial(&names, &row(n - 1))
    } else {
        String::new()
    };
    let ratio = if n > 0 { sv[n - 1] / smax } else { 1.0 };
    let identified = flags.is_empty();
    let summary = if n == 1 {
        if identified {
            format!("{} is determined by the data", names[0])
        } else {
            format!("{} is not determined by the data", names[0])
        }
    } else if identified {
        format!(
            "every parameter is determined; the data fix {best_fixed} best and {worst_fixed} \
             worst ({ratio:.2e} of the best, in relative terms)"
        )
    } else {
        let unseen_words = if unseen.is_empty() {
            String::new()
        } else {
            " (not at all)".to_string()
        };
        format!(
            "not every parameter is determined: the data fix {best_fixed} (the best-determined \
             combination), while {worst_fixed} is fixed {ratio:.2e} as well{unseen_words}; \
             hold one of the flagged parameters fixed, or add data that separate them"
        )
    };
    Identifiability {
        identified,
        flags,
        singular_values: sv.iter().map(|s| s / smax).collect(),
        best_fixed,
        worst_fixed,
        summary,
    }
}

fn residuals(plan: &FitPlan, at_best: &Evaluation) -> Vec<AngleResiduals> {
    let mut at = 0;
    let mut out = Vec::new();
    for a in &plan.data.angles {
        let n = a.strain.len();
        let mut res = AngleResiduals {
            theta_deg: a.theta_deg,
            program: a.program,
            target: a.target,
            chi2: 0.0,
            strain: a.strain.clone(),
            eta12: None,
            eta32: None,
        };
        for q in &plan.quantities {
            // Stored as data − model: positive where the data lie above the fit.
            let r: Vec<f64> = at_best.r.as_slice()[at..at + n]
                .iter()
                .map(|x| -x)
                .collect();
            res.chi2 += r.iter().map(|x| x * x).sum::<f64>();
            match q {
                FitQuantity::Eta12 => res.eta12 = Some(r),
                FitQuantity::Eta32 => res.eta32 = Some(r),
            }
            at += n;
        }
        out.push(res);
    }
    out
}

/// Each target's χ², values and dof from the residuals ([`TargetFit`]).
fn per_target(plan: &FitPlan, residuals: &[AngleResiduals], weighted: bool) -> Vec<TargetFit> {
    let q = plan.quantities.len();
    let all: usize = residuals.iter().map(|a| a.strain.len() * q).sum();
    let shared = plan.freed.iter().filter(|f| f.target.is_none()).count() as f64;
    plan.members
        .iter()
        .enumerate()
        .map(|(k, m)| {
            let mine = residuals
                .iter()
                .filter(|a| a.target.map_or(0, |t| t as usize) == k);
            let (values, chi2) =
                mine.fold((0, 0.0), |(n, c), a| (n + a.strain.len() * q, c + a.chi2));
            let own = plan.freed.iter().filter(|f| f.target == Some(k)).count() as f64;
            let dof = (values as f64 - own - shared * values as f64 / all.max(1) as f64).max(1.0);
            TargetFit {
                target: m.target.clone(),
                phi: m.phi,
                values,
                chi2,
                dof,
                chi2_dof: chi2 / dof,
                p_value: weighted.then(|| super::chi2::sf(chi2, dof)),
            }
        })
        .collect()
}
