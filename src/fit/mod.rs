//! Fitting the GW model to a target's data: weighted least squares over the freed
//! parameters, each evaluation an exact GW solution at the target's own angles and strains.
//!
//! Pure and synchronous. The pieces (`docs/fit.md` states the method):
//!
//! - [`lm`]: Levenberg–Marquardt on nalgebra (why not a crate: see there);
//! - [`bounds`]: the sine transform that keeps every parameter inside its bounds;
//! - [`residuals`]: the residual vector of a parameter set (weights, normalisation, the
//!   jamming penalty) and its finite-difference Jacobian;
//! - [`design`], [`search`]: the global search's starts (a seeded Latin hypercube) and
//!   its machinery (parallel local minimisations under one budget, distinct minima,
//!   ambiguity);
//! - [`report`]: standard errors, correlations, χ²/dof and the identifiability words;
//! - [`profile`]: each parameter's profile likelihood interval beside its covariance error;
//! - [`bootstrap`]: refits to resampled points, percentile intervals and spread;
//! - [`quality`] (with [`chi2`], the χ² distribution): the checks that say whether to
//!   believe the result.

pub mod bootstrap;
pub mod bounds;
pub mod chi2;
pub mod design;
pub mod lm;
pub mod profile;
pub mod quality;
pub mod report;
pub mod residuals;
pub mod search;
#[cfg(test)]
mod strd;
pub mod target;

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::DVector;
use serde::Serialize;

use crate::job::FitPlan;
use crate::model::AngleRun;

use lm::Termination;
pub use report::{FitResult, IterationLog};
use report::{Minimum, SearchReport};
use residuals::{Evaluation, Evaluator};

/// Why a fit could not give a result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// The best parameters found still jam inside the data (every step out of the jamming
    /// region failed): where, and at which parameters.
    #[error("the fit ended in a jamming region: {0}")]
    Jammed(String),
    /// The model refused a parameter set inside the bounds.
    #[error("the model failed at {at}: {message}")]
    Model { at: String, message: String },
}

/// A finished (or stopped) fit.
#[derive(Debug, Clone)]
pub struct FitOutcome {
    pub result: FitResult,
    /// The model at the best parameters, at the target's angles and strains.
    pub series: Vec<AngleRun>,
    /// η12_SS of the model at the best parameters.
    pub eta12_ss: Option<f64>,
    /// Stopped by the caller.
    pub stopped: bool,
}

/// What the caller hears: after every accepted iteration of a local search, after every
/// chunk of starts of a global one.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Progress {
    /// Iterations / cap (local), starts done / starts (global).
    pub fraction: f64,
    pub starts_done: usize,
    pub starts: usize,
    /// The best χ²/dof so far (of the runs that did not jam).
    pub best_chi2_dof: f64,
}

/// One local minimisation.
struct StartRun {
    /// Index into the design (0: the given start).
    index: usize,
    p: Vec<f64>,
    chi2: f64,
    termination: Termination,
    log: Vec<IterationLog>,
    evaluations: u64,
    solves: u64,
    jammed: bool,
    model_error: Option<String>,
}

/// Levenberg–Marquardt from `p0` with at most `cap` evaluations; `hook` hears every
/// accepted iteration and may stop, as may `stop`.
fn run_one(
    plan: &FitPlan,
    index: usize,
    p0: &[f64],
    cap: u64,
    stop: &AtomicBool,
    hook: &mut dyn FnMut(&IterationLog) -> ControlFlow<()>,
) -> StartRun {
    run_weighted(plan, index, p0, cap, None, stop, hook)
}

/// [`run_one`] on a resample (`weights`: √ multiplicity of every residual).
fn run_weighted(
    plan: &FitPlan,
    index: usize,
    p0: &[f64],
    cap: u64,
    weights: Option<Vec<f64>>,
    stop: &AtomicBool,
    hook: &mut dyn FnMut(&IterationLog) -> ControlFlow<()>,
) -> StartRun {
    let mut eval = Evaluator::new(plan);
    eval.weights = weights;
    let transform = bounds::Transform::new(&plan.freed);
    let settings = lm::Settings {
        max_iterations: plan.max_iterations,
        max_evaluations: cap,
        ..lm::Settings::default()
    };
    let mut log: Vec<IterationLog> = Vec::new();
    let out = {
        let mut problem = residuals::InU {
            eval: &mut eval,
            transform: &transform,
        };
        let u0 = DVector::from_vec(transform.to_u(p0));
        lm::minimize(&mut problem, u0, settings, &mut |it| {
            let p = transform.to_p(it.u.as_slice());
            log.push(IterationLog {
                iteration: it.iteration,
                chi2: it.chi2,
                lambda: (it.iteration > 0).then_some(it.lambda),
                parameters: names(plan, &p),
            });
            if stop.load(Ordering::Relaxed) {
                return ControlFlow::Break(());
            }
            hook(log.last().expect("just pushed"))
        })
    };
    let p = transform.to_p(out.u.as_slice());
    // The end point's jams and model errors (the minimiser sees residuals only).
    let end = eval.evaluate(&p);
    StartRun {
        index,
        chi2: end.r.norm_squared(),
        p,
        termination: out.termination,
        log,
        evaluations: eval.evaluations,
        solves: eval.solves,
        jammed: end.jammed_points > 0,
        model_error: end.model_error,
    }
}

fn names(plan: &FitPlan, p: &[f64]) -> BTreeMap<String, f64> {
    plan.freed
        .iter()
        .zip(p)
        .map(|(f, v)| (f.label(), *v))
        .collect()
}

/// Fit `plan`: a local search from the start or a global one from a design of starts
/// (`docs/fit.md`); `on_progress` hears how it goes and may stop it, as may `stop`.
pub fn fit(
    plan: &FitPlan,
    stop: &AtomicBool,
    on_progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
) -> Result<FitOutcome, FitError> {
    let sp = plan.search;
    let dof = {
        let m: usize = plan
            .data
            .angles
            .iter()
            .map(|a| a.strain.len())
            .sum::<usize>()
            * plan.quantities.len();
        m.saturating_sub(plan.freed.len()).max(1) as f64
    };
    let starts = if sp.global {
        design::starts(&plan.freed, sp.starts as usize, sp.seed)
    } else {
        vec![plan.freed.iter().map(|f| f.start).collect()]
    };
    let (runs, skipped, mut stopped) = if sp.global {
        let local = |i: usize, p0: &[f64], cap: u64| {
            run_one(plan, i, p0, cap, stop, &mut |_| ControlFlow::Continue(()))
        };
        let total = starts.len();
        let out = search::run_starts(
            &starts,
            sp.max_evaluations,
            &local,
            &|r: &StartRun| r.evaluations,
            &mut |done, rs| {
                let best = rs
                    .iter()
                    .filter(|r| !r.jammed && r.model_error.is_none())
                    .map(|r| r.chi2)
                    .fold(f64::INFINITY, f64::min);
                let flow = on_progress(Progress {
                    fraction: done as f64 / total as f64,
                    starts_done: done,
                    starts: total,
                    best_chi2_dof: best / dof,
                });
                if stop.load(Ordering::Relaxed) {
                    return ControlFlow::Break(());
                }
                flow
            },
        );
        (out.results, out.skipped, out.stopped)
    } else {
        let mut hook = |it: &IterationLog| {
            on_progress(Progress {
                fraction: (it.iteration as f64 / plan.max_iterations as f64).min(0.99),
                starts_done: 0,
                starts: 1,
                best_chi2_dof: it.chi2 / dof,
            })
        };
        let run = run_one(plan, 0, &starts[0], sp.max_evaluations, stop, &mut hook);
        (vec![run], 0, false)
    };
    stopped |= runs.iter().any(|r| r.termination == Termination::Stopped);
    // The minima are those of runs that converged out of the jamming region; without any,
    // the best of what there is (whose status then says why it stopped).
    let ok = |r: &StartRun| r.model_error.is_none() && !r.jammed;
    let mut pool: Vec<usize> = (0..runs.len())
        .filter(|&i| ok(&runs[i]) && runs[i].termination.converged())
        .collect();
    if pool.is_empty() {
        pool = (0..runs.len()).filter(|&i| ok(&runs[i])).collect();
    }
    if pool.is_empty() {
        pool = (0..runs.len())
            .filter(|&i| runs[i].model_error.is_none())
            .collect();
    }
    let mut eval = Evaluator::new(plan);
    if pool.is_empty() {
        let first = &runs[0];
        return Err(FitError::Model {
            at: eval.describe(&first.p),
            message: first.model_error.clone().unwrap_or_default(),
        });
    }
    let candidates: Vec<search::Candidate> = pool
        .iter()
        .map(|&i| search::Candidate {
            p: runs[i].p.clone(),
            chi2: runs[i].chi2,
        })
        .collect();
    let ranges: Vec<f64> = plan.freed.iter().map(|f| f.max - f.min).collect();
    let mut at_best: Option<(Evaluation, report::Errors)> = None;
    let clusters = search::distinct(&candidates, &ranges, &mut |c| {
        let p = &candidates[c].p;
        let e = eval.evaluate(p);
        let errors = report::errors(plan, &mut eval, p, &e);
        let stderr = errors.stderr.clone();
        // The first asked is the best.
        if at_best.is_none() {
            at_best = Some((e, errors));
        }
        stderr
    });
    let (final_eval, errors) = at_best.expect("at least one candidate");
    let best_run = &runs[pool[clusters[0].best]];
    let best = best_run.p.clone();
    let at = eval.describe(&best);
    if let Some(message) = &final_eval.model_error {
        return Err(FitError::Model {
            at,
            message: message.clone(),
        });
    }
    if let Some(jam) = final_eval.first_jam() {
        return Err(FitError::Jammed(format!(
            "at {at}, {jam}; every step out of it raised the cost. Start elsewhere or narrow \
             the bounds (a lower phi_j or chi0 jams sooner)"
        )));
    }
    let s2 = best_run.chi2 / dof;
    let chi2s: Vec<f64> = clusters.iter().map(|c| candidates[c.best].chi2).collect();
    let close = search::ambiguous(&chi2s, s2, plan.freed.len());
    let limit = chi2::quantile(search::AMBIGUITY_LEVEL, plan.freed.len() as f64);
    let minima: Vec<Minimum> = clusters
        .iter()
        .take(report::MAX_MINIMA)
        .map(|c| {
            let run = &runs[pool[c.best]];
            Minimum {
                parameters: names(plan, &run.p),
                stderr: plan
                    .freed
                    .iter()
                    .zip(&c.stderr)
                    .map(|(f, e)| (f.label(), *e))
                    .collect(),
                chi2: run.chi2,
                chi2_dof: run.chi2 / dof,
                starts: c.members,
                best_start: run.index,
            }
        })
        .collect();
    let converged = runs
        .iter()
        .filter(|r| ok(r) && r.termination.converged())
        .count();
    let jammed = runs.iter().filter(|r| r.jammed).count();
    let budget_exhausted =
        (skipped > 0 && !stopped) || runs.iter().any(|r| r.termination == Termination::Budget);
    let summary = search_summary(&SummaryFacts {
        global: sp.global,
        starts: starts.len(),
        seed: sp.seed,
        run: runs.len(),
        minima: clusters.len(),
        best_members: clusters[0].members,
        best_chi2_dof: s2,
        close: close
            .iter()
            .map(|&i| (i + 1, (chi2s[i] - chi2s[0]) / s2.max(f64::MIN_POSITIVE)))
            .collect(),
        limit,
        budget_exhausted,
    });
    let search = SearchReport {
        method: if sp.global { "global" } else { "local" },
        design: if sp.global {
            "latin_hypercube"
        } else {
            "start"
        },
        starts: starts.len() as u32,
        seed: sp.global.then_some(sp.seed),
        max_evaluations: sp.max_evaluations,
        starts_run: runs.len(),
        converged,
        unfinished: runs.len() - converged - jammed,
        jammed,
        budget_exhausted,
        minima,
        minima_found: clusters.len(),
        ambiguous: !close.is_empty(),
        delta_chi2_limit: limit,
        summary,
    };
    let (profiles, profile_evaluations, profile_solves) = if stopped {
        (Vec::new(), 0, 0)
    } else {
        profiles(plan, &best, best_run.chi2, s2, &errors.stderr, stop)
    };
    let (boot, boot_evaluations, boot_solves) = match plan.bootstrap {
        Some((samples, seed)) if !stopped => {
            let (b, e, s) = resample(plan, &best, samples, seed, stop);
            (Some(b), e, s)
        }
        _ => (None, 0, 0),
    };
    let evaluations = runs.iter().map(|r| r.evaluations).sum::<u64>()
        + eval.evaluations
        + profile_evaluations
        + boot_evaluations;
    let solves =
        runs.iter().map(|r| r.solves).sum::<u64>() + eval.solves + profile_solves + boot_solves;
    let mut result = report::build(
        plan,
        eval.weighting.clone(),
        report::Answer {
            best: &best,
            at_best: &final_eval,
            errors,
            termination: best_run.termination,
            iterations: best_run.log.clone(),
            search,
            evaluations,
            solves,
            profiles,
        },
    );
    result.bootstrap = boot;
    Ok(FitOutcome {
        result,
        eta12_ss: final_eval.eta12_ss,
        series: final_eval.runs,
        stopped,
    })
}

/// Every freed parameter's profile ([`profile`]), the parameters in parallel: each
/// profile point a local Levenberg–Marquardt of the others (warm-started from its
/// neighbour) with the parameter held, or the χ² itself for a one-parameter fit. Returns the
/// profiles and the evaluations and solves they took.
fn profiles(
    plan: &FitPlan,
    best: &[f64],
    chi2: f64,
    s2: f64,
    stderr: &[Option<f64>],
    stop: &AtomicBool,
) -> (Vec<profile::Profile>, u64, u64) {
    use rayon::prelude::*;
    let k = plan.freed.len();
    let cap = u64::from(plan.max_iterations + 1) * (k as u64 + 1);
    let out: Vec<(profile::Profile, u64, u64)> = (0..k)
        .into_par_iter()
        .map(|i| {
            let mut held = plan.clone();
            let f = held.freed.remove(i);
            let (mut evaluations, mut solves) = (0, 0);
            let start = profile::Start {
                k: i,
                best,
                chi2,
                s2,
                stderr: stderr[i],
                min: f.min,
                max: f.max,
            };
            let mut p = profile::profile(&start, &mut |i, v, warm| {
                if stop.load(Ordering::Relaxed) {
                    return None;
                }
                held.hold(&f, v);
                let others: Vec<f64> = (0..warm.len())
                    .filter(|&j| j != i)
                    .map(|j| warm[j])
                    .collect();
                let (chi2, at, failed) = if others.is_empty() {
                    let mut eval = Evaluator::new(&held);
                    let e = eval.evaluate(&[]);
                    evaluations += eval.evaluations;
                    solves += eval.solves;
                    (e.r.norm_squared(), Vec::new(), e.model_error.is_some())
                } else {
                    let run = run_one(&held, 0, &others, cap, stop, &mut |_| {
                        ControlFlow::Continue(())
                    });
                    evaluations += run.evaluations;
                    solves += run.solves;
                    (run.chi2, run.p, run.model_error.is_some())
                };
                if failed {
                    return None;
                }
                let mut full = at;
                full.insert(i, v);
                Some((chi2, full))
            });
            p.evaluations = evaluations;
            (p, evaluations, solves)
        })
        .collect();
    let evaluations = out.iter().map(|o| o.1).sum();
    let solves = out.iter().map(|o| o.2).sum();
    (out.into_iter().map(|o| o.0).collect(), evaluations, solves)
}

/// The bootstrap ([`bootstrap`]): `samples` refits to resampled points from `best`, in
/// parallel. Returns its report and the evaluations and solves it took.
fn resample(
    plan: &FitPlan,
    best: &[f64],
    samples: u32,
    seed: u64,
    stop: &AtomicBool,
) -> (bootstrap::Bootstrap, u64, u64) {
    use rayon::prelude::*;
    let series: Vec<usize> = plan.data.angles.iter().map(|a| a.strain.len()).collect();
    let q = plan.quantities.len();
    let cap = u64::from(plan.max_iterations + 1) * (best.len() as u64 + 2);
    let runs: Vec<StartRun> = (0..samples)
        .into_par_iter()
        .map(|i| {
            let w = bootstrap::weights(&series, q, &mut bootstrap::rng(seed, i));
            run_weighted(plan, i as usize, best, cap, Some(w), stop, &mut |_| {
                ControlFlow::Continue(())
            })
        })
        .collect();
    let draws: Vec<Vec<f64>> = runs
        .iter()
        .filter(|r| r.termination.converged() && !r.jammed && r.model_error.is_none())
        .map(|r| r.p.clone())
        .collect();
    let names: Vec<String> = plan.freed.iter().map(|f| f.label()).collect();
    let report = bootstrap::Bootstrap {
        samples,
        seed,
        resampled: "points",
        converged: draws.len(),
        failed: runs.len() - draws.len(),
        level: bootstrap::LEVEL,
        parameters: if draws.len() >= 2 {
            bootstrap::summarise(&names, &draws)
        } else {
            Vec::new()
        },
    };
    (
        report,
        runs.iter().map(|r| r.evaluations).sum(),
        runs.iter().map(|r| r.solves).sum(),
    )
}

struct SummaryFacts {
    global: bool,
    starts: usize,
    seed: u64,
    run: usize,
    minima: usize,
    best_members: usize,
    best_chi2_dof: f64,
    /// (minimum number, Δχ²/s²) of the minima the data do not tell from the best.
    close: Vec<(usize, f64)>,
    limit: f64,
    budget_exhausted: bool,
}

fn search_summary(f: &SummaryFacts) -> String {
    let mut s = if f.global {
        format!(
            "{} of {} starts run (Latin hypercube, seed {}): {} distinct minim{}; the best \
             (χ²/dof = {:.4}) reached from {} start{}",
            f.run,
            f.starts,
            f.seed,
            f.minima,
            if f.minima == 1 { "um" } else { "a" },
            f.best_chi2_dof,
            f.best_members,
            if f.best_members == 1 { "" } else { "s" }
        )
    } else {
        format!(
            "one local minimisation from the given start (χ²/dof = {:.4}): other minima \
             were not looked for",
            f.best_chi2_dof
        )
    };
    if !f.close.is_empty() {
        let list: Vec<String> = f
            .close
            .iter()
            .map(|(i, d)| format!("minimum {i} (Δχ² = {d:.2} s²)"))
            .collect();
        s += &format!(
            "; the data do not choose between it and {} (below {:.2}, the 95 % quantile of \
             Δχ² for the freed parameters)",
            list.join(", "),
            f.limit
        );
    }
    if f.budget_exhausted {
        s += "; the evaluation budget ran out (raise fit.max_evaluations to search further)";
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::job::fit::{FitAngle, FitData};
    use serde_json::json;

    /// Seeded normals (xorshift64* and Box–Muller).
    struct Noise(u64);
    impl Noise {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let (u, v) = (self.uniform(), self.uniform());
            (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
        }
    }

    /// A GW run at `gw` with noise σ = `rel` η12_SS on every value, as a fit's data.
    fn target(phi: f64, gw: serde_json::Value, thetas: &[f64], rel: f64, seed: u64) -> FitData {
        let strains: Vec<f64> = (1..=100).map(|k| 0.02 * k as f64).collect();
        let spec = json!({"kind": "gw", "phi": phi, "gw": gw,
            "protocol": {"theta_deg": thetas, "strain": 2.0}, "output": {"strains": strains}});
        let job = crate::job::from_value(spec).unwrap();
        let report = crate::engine::run(&job, &mut crate::engine::NullSink).unwrap();
        let ss = report.eta12_ss.unwrap();
        let mut rng = Noise(seed);
        let sigma = rel * ss;
        FitData {
            source: "experiment".into(),
            angles: report
                .angles
                .iter()
                .map(|a| FitAngle {
                    theta_deg: a.theta_deg,
                    target: None,
                    program: None,
                    segment: None,
                    segment_strain: None,
                    eta12_ss: ss,
                    strain: a.points.iter().map(|p| p.strain).collect(),
                    eta12: a
                        .points
                        .iter()
                        .map(|p| p.eta12 + sigma * rng.normal())
                        .collect(),
                    eta32: a
                        .points
                        .iter()
                        .map(|p| p.eta32 + sigma * rng.normal())
                        .collect(),
                    eta12_err: Some(vec![sigma; a.points.len()]),
                    eta32_err: Some(vec![sigma; a.points.len()]),
                })
                .collect(),
            targets: None,
        }
    }

    fn plan(
        phi: f64,
        data: FitData,
        parameters: serde_json::Value,
        gw: serde_json::Value,
    ) -> FitPlan {
        let thetas: Vec<f64> = data.angles.iter().map(|a| a.theta_deg).collect();
        let spec = json!({"kind": "fit", "phi": phi, "gw": gw,
            "protocol": {"theta_deg": thetas, "strain": 2.0},
            "fit": {"target": "test", "parameters": parameters, "data": data}});
        let job = crate::job::from_value(spec).unwrap();
        job.plan().fit().unwrap().clone()
    }

    /// `plan` with more fields of the fit block (`search`, `starts`, …).
    fn plan_with(
        phi: f64,
        data: FitData,
        parameters: serde_json::Value,
        more: serde_json::Value,
    ) -> FitPlan {
        let thetas: Vec<f64> = data.angles.iter().map(|a| a.theta_deg).collect();
        let mut fit = json!({"target": "test", "parameters": parameters, "data": data});
        for (k, v) in more.as_object().unwrap() {
            fit[k] = v.clone();
        }
        let spec = json!({"kind": "fit", "phi": phi,
            "protocol": {"theta_deg": thetas, "strain": 2.0}, "fit": fit});
        let job = crate::job::from_value(spec).unwrap();
        job.plan().fit().unwrap().clone()
    }

    fn check<'a>(r: &'a FitResult, name: &str) -> &'a quality::Check {
        r.quality.checks.iter().find(|c| c.name == name).unwrap()
    }

    #[test]
    fn the_reported_case_global_finds_the_truth_and_local_says_it_missed() {
        // Issue 31: φ = 0.45, θ = 90° and 180°, the truth the GW defaults (β = 7,
        // α0 = 2.4), errors known; started at β = 3, α0 = 2 Levenberg–Marquardt alone
        // settles on α0's lower bound far from the data.
        let data = target(0.45, json!({}), &[90.0, 180.0], 0.003, 31);
        let parameters = json!({"beta": {"start": 3.0, "min": 0.5, "max": 50},
                                "alpha0": {"start": 2.0, "min": 0.5, "max": 20}});
        let global = run(&plan_with(
            0.45,
            data.clone(),
            parameters.clone(),
            json!({}),
        ));
        assert_eq!(global.search.method, "global");
        assert_eq!(global.search.starts, 32);
        for (name, truth) in [("beta", 7.0), ("alpha0", 2.4)] {
            let q = global.parameters.iter().find(|q| q.name == name).unwrap();
            let e = q.stderr.unwrap();
            assert!(
                (q.value - truth).abs() < 3.0 * e,
                "{name} {} ± {e}",
                q.value
            );
        }
        // 400 values: χ²/dof is 1 ± 0.07 at 1σ.
        assert!((global.chi2_dof - 1.0).abs() < 0.25, "{}", global.chi2_dof);
        assert_eq!(global.quality.status, "ok", "{:?}", global.quality);
        assert!(!global.search.ambiguous, "{}", global.search.summary);
        let local = run(&plan_with(
            0.45,
            data,
            parameters,
            json!({"search": "local"}),
        ));
        assert_eq!(local.search.method, "local");
        assert!(local.chi2_dof > 100.0, "{}", local.chi2_dof);
        assert_eq!(local.quality.status, "warning");
        // The warnings come first, in the words.
        assert_eq!(local.quality.checks[0].status, "warning");
        let chi2 = check(&local, "chi2");
        assert_eq!(chi2.status, "warning");
        assert!(
            chi2.reason.contains(
                "for 398 dof: the model does not describe these data within \
                                  their errors"
            ),
            "{}",
            chi2.reason
        );
        let bounds = check(&local, "bounds");
        assert_eq!(
            bounds.status, "warning",
            "{:?} {:?}",
            local.parameters, local.quality
        );
        assert!(
            bounds
                .reason
                .contains("alpha0 settled on its lower bound 0.5: widen the bound or fix it"),
            "{}",
            bounds.reason
        );
        assert_eq!(check(&local, "residuals").status, "warning");
        // The global search ran the given start too (start 0) and lists where it ended:
        // a minimum on α0's bound whose β matches the local one's within its error, at a
        // χ² no higher (the best of the runs that ended there).
        let beta = local.parameters.iter().find(|q| q.name == "beta").unwrap();
        assert!(
            global.search.minima[1..].iter().any(|m| {
                (m.parameters["alpha0"] - 0.5).abs() < 1e-3
                    && (m.parameters["beta"] - beta.value).abs() <= m.stderr["beta"].unwrap()
                    && m.chi2 <= local.chi2 * (1.0 + 1e-9)
            }),
            "{:?}",
            global.search.minima
        );
        // The best minimum was reached from most starts.
        assert!(global.search.minima[0].starts * 2 > global.search.starts as usize);
        // Same seed, same answer; the evaluations counted cover every start.
        // (Less the profiles' evaluations, which the local fit on a bound spends freely.)
        let search = |r: &FitResult| {
            r.evaluations
                - r.parameters
                    .iter()
                    .filter_map(|q| q.profile.as_ref())
                    .map(|p| p.evaluations)
                    .sum::<u64>()
        };
        assert!(search(&global) > 20 * search(&local) / 2);
        assert!(global.criteria.aic < local.criteria.aic);
    }

    #[test]
    fn a_global_fit_is_reproducible_and_the_budget_holds() {
        let data = target(0.45, json!({}), &[90.0, 180.0], 0.003, 8);
        let parameters = json!({"beta": {"start": 3.0, "min": 0.5, "max": 50}});
        let p = plan_with(0.45, data.clone(), parameters.clone(), json!({"seed": 5}));
        assert_eq!(run(&p), run(&p));
        // In a one-thread pool the same numbers (the design and shares do not depend on it).
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        assert_eq!(one.install(|| run(&p)), run(&p));
        // A budget of 60 evaluations: the search stops early and says so.
        let tight = plan_with(0.45, data, parameters, json!({"max_evaluations": 60}));
        let r = run(&tight);
        assert!(r.search.budget_exhausted, "{}", r.search.summary);
        assert!(r.search.starts_run < 16, "{}", r.search.starts_run);
        // The search's own evaluations within the budget plus one iteration per start and
        // the final errors.
        assert!(r.evaluations < 60 + 16 * 4, "{}", r.evaluations);
    }

    fn run(plan: &FitPlan) -> FitResult {
        fit(plan, &AtomicBool::new(false), &mut |_| {
            ControlFlow::Continue(())
        })
        .unwrap()
        .result
    }

    const THETAS: [f64; 5] = [60.0, 90.0, 120.0, 150.0, 180.0];

    /// Two programs (a right angle then a quarter turn; force control along 30°) run by the
    /// GW model at `gw`, every segment reported every 0.02, with noise σ = `rel` η12_SS, as a
    /// fit's data, with the programs' JSON.
    fn program_target(gw: serde_json::Value, rel: f64, seed: u64) -> (FitData, serde_json::Value) {
        let programs = json!([
            {"segments": [
                {"shear": {"direction_deg": 0, "strain": 0.6}},
                {"shear": {"direction_deg": 90, "strain": 1.0}},
                {"turn": {"from_deg": 90, "to_deg": 180, "strain": 1.0}}]},
            {"segments": [{"force": {"direction_deg": 30, "strain": 1.0}}]}]);
        let strains: Vec<f64> = (1..=50).map(|k| 0.02 * k as f64).collect();
        let spec = json!({"kind": "gw", "phi": 0.45, "gw": gw,
            "protocol": {"programs": programs}, "output": {"strains": strains}});
        let job = crate::job::from_value(spec).unwrap();
        let report = crate::engine::run(&job, &mut crate::engine::NullSink).unwrap();
        let ss = report.eta12_ss.unwrap();
        let sigma = rel * ss;
        let mut rng = Noise(seed);
        let angles = report
            .programs
            .iter()
            .map(|p| {
                // A segment's end is the next one's 0⁺ in a file: keep the later, and leave
                // out each segment's 0⁺ (the instrument's settling).
                let pts: Vec<&crate::series::Point> = p
                    .points
                    .iter()
                    .filter(|q| q.program.unwrap().segment_strain > 0.0)
                    .collect();
                let at = |f: fn(&crate::series::ProgramAt) -> f64| -> Vec<f64> {
                    pts.iter().map(|q| f(&q.program.unwrap())).collect()
                };
                FitAngle {
                    theta_deg: p.program as f64,
                    target: None,
                    program: Some(p.program as u32),
                    segment: Some(
                        at(|a| f64::from(a.segment))
                            .iter()
                            .map(|&x| x as u32)
                            .collect(),
                    ),
                    segment_strain: Some(at(|a| a.segment_strain)),
                    eta12_ss: ss,
                    strain: pts.iter().map(|q| q.strain).collect(),
                    eta12: pts.iter().map(|q| q.eta12 + sigma * rng.normal()).collect(),
                    eta32: pts.iter().map(|q| q.eta32 + sigma * rng.normal()).collect(),
                    eta12_err: Some(vec![sigma; pts.len()]),
                    eta32_err: Some(vec![sigma; pts.len()]),
                }
            })
            .collect();
        (
            FitData {
                source: "experiment".into(),
                angles,
                targets: None,
            },
            programs,
        )
    }

    #[test]
    fn a_fit_along_flow_programs_recovers_the_program_runs_truth() {
        // The truth β = 5, χ0 = 3 (not the defaults), started at β = 12, χ0 = 1: the model
        // run along the same programs (shear, shear, turn; force control) at the data's own
        // segment strains.
        let (data, programs) = program_target(json!({"beta": 5.0, "chi0": 3.0}), 0.003, 29);
        let spec = json!({"kind": "fit", "phi": 0.45,
            "protocol": {"programs": programs},
            "fit": {"target": "test", "data": data,
                    "parameters": {"beta": {"start": 12.0, "min": 0.5, "max": 50},
                                   "chi0": {"start": 1.0, "min": 0.1, "max": 20}}}});
        let job = crate::job::from_value(spec).unwrap();
        let plan = job.plan().fit().unwrap().clone();
        assert_eq!(plan.programs.len(), 2);
        let outcome = fit(&plan, &AtomicBool::new(false), &mut |_| {
            ControlFlow::Continue(())
        })
        .unwrap();
        let r = outcome.result;
        for (name, truth) in [("beta", 5.0), ("chi0", 3.0)] {
            let q = r.parameters.iter().find(|q| q.name == name).unwrap();
            let e = q.stderr.unwrap();
            assert!(
                (q.value - truth).abs() < 3.0 * e,
                "{name} {} ± {e}",
                q.value
            );
            assert!(e < 0.05 * truth, "{name} error {e}");
        }
        // 2 × (125 + 50) values: χ²/dof is 1 ± 0.076 at 1σ.
        assert!((r.chi2_dof - 1.0).abs() < 0.25, "{}", r.chi2_dof);
        assert_eq!(r.quality.status, "ok", "{:?}", r.quality);
        // The residuals are per program; the fitted series are program series whose
        // points sit at the data's places (ψ of force control the model's own).
        assert_eq!(r.residuals.len(), 2);
        assert_eq!(r.residuals[1].program, Some(1));
        for (a, run) in plan.data.angles.iter().zip(&outcome.series) {
            assert_eq!(run.points.len(), a.strain.len());
            for (k, p) in run.points.iter().enumerate() {
                let at = p.program.unwrap();
                assert_eq!(at.program, a.program.unwrap());
                assert_eq!(at.segment, a.segment.as_ref().unwrap()[k]);
                assert!((p.strain - a.strain[k]).abs() < 1e-12);
            }
        }
        let psi = outcome.series[1].points[10]
            .program
            .unwrap()
            .direction_deg
            .unwrap();
        assert!(psi != 30.0 && (psi - 30.0).abs() < 90.0, "{psi}");
    }

    /// A series fit's plan: targets `a`, `b`, … with their φ and data, `more` fields of
    /// the fit block.
    fn series_plan(
        targets: Vec<(f64, FitData)>,
        parameters: serde_json::Value,
        more: serde_json::Value,
    ) -> FitPlan {
        let ids: Vec<String> = (0..targets.len())
            .map(|k| ((b'a' + k as u8) as char).to_string())
            .collect();
        let phi = targets.iter().map(|t| t.0).fold(0.0f64, f64::max);
        let mut thetas: Vec<f64> = Vec::new();
        let mut angles = Vec::new();
        let mut members = Vec::new();
        for (k, (phi_k, data)) in targets.into_iter().enumerate() {
            for mut a in data.angles {
                if !thetas.contains(&a.theta_deg) {
                    thetas.push(a.theta_deg);
                }
                a.target = Some(k as u32);
                angles.push(a);
            }
            members.push(crate::job::fit::FitMember {
                target: ids[k].clone(),
                phi: phi_k,
                source: "experiment".into(),
            });
        }
        let data = FitData {
            source: "experiment".into(),
            angles,
            targets: Some(members),
        };
        let mut fit = json!({"target": ids, "parameters": parameters, "data": data});
        for (k, v) in more.as_object().unwrap() {
            fit[k] = v.clone();
        }
        let spec = json!({"kind": "fit", "phi": phi,
            "protocol": {"theta_deg": thetas, "strain": 2.0}, "fit": fit});
        let job = crate::job::from_value(spec).unwrap();
        job.plan().fit().unwrap().clone()
    }

    #[test]
    fn a_phi_series_recovers_the_shared_parameters_and_names_a_target_made_otherwise() {
        // Three experiments at φ = 0.40, 0.45, 0.50 made by the GW model at β = 5, χ0 = 3
        // (each φ enters through α(φ), φ_J, φ_rcp), noise 0.3 % of each one's η12_SS.
        let truth = json!({"beta": 5.0, "chi0": 3.0});
        let phis = [0.40, 0.45, 0.50];
        let series = |gw: &[serde_json::Value]| -> Vec<(f64, FitData)> {
            phis.iter()
                .zip(gw)
                .enumerate()
                .map(|(k, (&phi, gw))| {
                    (
                        phi,
                        target(phi, gw.clone(), &[90.0, 180.0], 0.003, 40 + k as u64),
                    )
                })
                .collect()
        };
        let parameters = json!({"beta": {"start": 12.0, "min": 0.5, "max": 50},
                                "chi0": {"start": 1.0, "min": 0.1, "max": 20}});
        let plan = series_plan(
            series(&[truth.clone(), truth.clone(), truth.clone()]),
            parameters.clone(),
            json!({"starts": 8}),
        );
        assert_eq!(plan.members.len(), 3);
        assert_eq!(plan.freed.len(), 2);
        let r = run(&plan);
        for (name, value) in [("beta", 5.0), ("chi0", 3.0)] {
            let q = r.parameters.iter().find(|q| q.name == name).unwrap();
            let e = q.stderr.unwrap();
            assert!(
                (q.value - value).abs() < 3.0 * e,
                "{name} {} ± {e}",
                q.value
            );
        }
        // 3 × 400 values: χ²/dof is 1 ± 0.04 at 1σ; each target's 400 values ± 0.07.
        assert!((r.chi2_dof - 1.0).abs() < 0.15, "{}", r.chi2_dof);
        let targets = r.targets.as_ref().unwrap();
        assert_eq!(targets.len(), 3);
        for t in targets {
            assert_eq!(t.values, 400);
            assert!((t.chi2_dof - 1.0).abs() < 0.25, "{t:?}");
        }
        // The targets' χ² and dof add up to the fit's.
        let sum: f64 = targets.iter().map(|t| t.chi2).sum();
        assert!((sum / r.chi2 - 1.0).abs() < 1e-12);
        let dof: f64 = targets.iter().map(|t| t.dof).sum();
        assert!((dof - r.dof as f64).abs() < 1e-9, "{dof} {}", r.dof);
        assert_eq!(check(&r, "targets").status, "ok", "{:?}", r.quality);
        assert_eq!(r.quality.status, "ok", "{:?}", r.quality);
        // Residuals per angle name their target; six series.
        assert_eq!(r.residuals.len(), 6);
        assert_eq!(r.residuals[5].target, Some(2));

        // The third made with another β: 25 of its own standard errors (from a fit of it
        // alone) above the others', which have a third of its noise (so that they, not it,
        // hold the shared β: it pulls the shared β by about 1/19 of the difference).
        // The shared fit misses it by Δχ² ≳ 25², and its own χ² says so.
        let alone = run(&plan_with(
            0.5,
            target(0.5, truth.clone(), &[90.0, 180.0], 0.003, 42),
            parameters.clone(),
            json!({"search": "local"}),
        ));
        let beta_alone = alone.parameters.iter().find(|q| q.name == "beta").unwrap();
        let odd_beta = 5.0 + 25.0 * beta_alone.stderr.unwrap();
        let data = vec![
            (0.40, target(0.40, truth.clone(), &[90.0, 180.0], 0.001, 40)),
            (0.45, target(0.45, truth.clone(), &[90.0, 180.0], 0.001, 41)),
            (
                0.50,
                target(
                    0.50,
                    json!({"beta": odd_beta, "chi0": 3.0}),
                    &[90.0, 180.0],
                    0.003,
                    42,
                ),
            ),
        ];
        let r = run(&series_plan(
            data.clone(),
            parameters.clone(),
            json!({"starts": 8}),
        ));
        let c = check(&r, "targets");
        assert_eq!(c.status, "warning", "{:?}", r.quality);
        assert_eq!(c.concerns, vec!["c".to_string()], "{}", c.reason);
        assert!(
            c.reason
                .contains("this target within its errors: c (φ = 0.5): χ²/dof = "),
            "{}",
            c.reason
        );
        let targets = r.targets.as_ref().unwrap();
        assert!(targets[2].chi2_dof > 1.5, "{targets:?}");
        // β per target: each target its own β, χ0 shared; the odd one's β is found.
        let r = run(&series_plan(
            data,
            parameters,
            json!({"starts": 16, "per_target": ["beta"]}),
        ));
        let names: Vec<&str> = r.parameters.iter().map(|q| q.name.as_str()).collect();
        assert_eq!(names, ["chi0", "beta[0]", "beta[1]", "beta[2]"]);
        assert_eq!(r.parameters[3].target.as_deref(), Some("c"));
        for (k, value) in [(0, 5.0), (1, 5.0), (2, odd_beta)] {
            let q = &r.parameters[1 + k];
            let e = q.stderr.unwrap();
            assert!(
                (q.value - value).abs() < 3.0 * e,
                "{} {} ± {e}",
                q.name,
                q.value
            );
        }
        assert_eq!(check(&r, "targets").status, "ok", "{:?}", r.quality);
    }

    #[test]
    fn the_bootstrap_spread_is_the_covariance_error_for_known_noise() {
        // β and χ0 from 2 angles × 100 points with σ = 0.3 % of η12_SS: near linear over
        // its errors, so the spread of refits to resampled points is the covariance
        // error. 120 resamples: a standard deviation's sampling error is 1/√(2 · 119) =
        // 6.5 %; allowed 3 of them plus 5 % for the nonlinearity.
        let data = target(
            0.45,
            json!({"beta": 5.0, "chi0": 3.0}),
            &[90.0, 180.0],
            0.003,
            17,
        );
        let p = plan_with(
            0.45,
            data,
            json!({"beta": {"start": 5.0, "min": 0.5, "max": 50},
                   "chi0": {"start": 3.0, "min": 0.1, "max": 20}}),
            json!({"search": "local", "bootstrap": {"samples": 120}}),
        );
        // The seed is recorded (a local search's default, 1).
        assert_eq!(p.bootstrap, Some((120, 1)));
        let r = run(&p);
        let b = r.bootstrap.as_ref().unwrap();
        assert_eq!(b.samples, 120);
        assert!(b.converged >= 110, "{b:?}");
        for (q, bp) in r.parameters.iter().zip(&b.parameters) {
            assert_eq!(q.name, bp.name);
            let e = q.stderr.unwrap();
            assert!(
                (bp.std / e - 1.0).abs() < 0.25,
                "{}: {} vs {e}",
                q.name,
                bp.std
            );
            // The refits centre on the fit, and its 95 % interval holds it.
            assert!((bp.mean - q.value).abs() < 0.3 * e, "{bp:?} {}", q.value);
            assert!(bp.lower < q.value && q.value < bp.upper, "{bp:?}");
            let width = (bp.upper - bp.lower) / (2.0 * 1.96 * e);
            assert!((width - 1.0).abs() < 0.35, "{bp:?} {e}");
        }
    }

    #[test]
    fn one_target_reports_no_series_fields() {
        // A single target's result carries none of a series' fields: its JSON is today's.
        let data = target(0.45, json!({}), &[90.0], 0.003, 8);
        let p = plan_with(
            0.45,
            data,
            json!({"beta": {"start": 5.0, "min": 0.5, "max": 50}}),
            json!({"search": "local"}),
        );
        assert!(p.members.is_empty());
        let v = serde_json::to_value(run(&p)).unwrap();
        assert_eq!(v["target"], json!("test"));
        assert!(v.get("targets").is_none());
        assert!(v["parameters"][0].get("target").is_none());
        assert!(v["residuals"][0].get("target").is_none());
        assert!(
            v["quality"]["checks"]
                .as_array()
                .unwrap()
                .iter()
                .all(|c| c["name"] != "targets")
        );
    }

    #[test]
    fn recovers_known_parameters_within_three_errors_with_chi2_near_one() {
        let data = target(0.5, json!({"beta": 7.0, "chi0": 2.3}), &THETAS, 0.003, 7);
        let p = plan(
            0.5,
            data,
            json!({"beta": {"start": 3.5, "min": 0.5, "max": 40}, "chi0": {"start": 4.0, "min": 0.1, "max": 20}}),
            json!({}),
        );
        let r = run(&p);
        assert_eq!(r.status, "converged", "{r:?}");
        for (name, truth) in [("beta", 7.0), ("chi0", 2.3)] {
            let q = r.parameters.iter().find(|q| q.name == name).unwrap();
            let e = q.stderr.unwrap();
            assert!(
                (q.value - truth).abs() < 3.0 * e,
                "{name} {} ± {e}",
                q.value
            );
            assert!(e < 0.1 * truth, "{name} error {e}");
            // 1000 values and errors of a few per cent: the model is nearly linear over
            // the interval, so the profile's sides are the covariance error's.
            let profile = q.profile.as_ref().unwrap();
            for r in [profile.lower_ratio, profile.upper_ratio] {
                assert!((r.unwrap() - 1.0).abs() < 0.2, "{name} {profile:?}");
            }
            assert!(profile.covariance_trusted);
        }
        assert_eq!(check(&r, "profile").status, "ok", "{:?}", r.quality);
        // 1000 values: χ²/dof is 1 ± 0.045 at 1σ.
        assert!((r.chi2_dof - 1.0).abs() < 0.15, "{}", r.chi2_dof);
        assert_eq!(r.weighting.kind, "errors");
        // The iterations lower the cost and end at the reported χ².
        assert!(r.iterations.windows(2).all(|w| w[1].chi2 < w[0].chi2));
        assert!((r.iterations.last().unwrap().chi2 / r.chi2 - 1.0).abs() < 1e-9);
    }

    #[test]
    fn doubling_the_noise_doubles_the_errors() {
        let errors = |rel: f64| {
            let data = target(0.5, json!({}), &THETAS, rel, 11);
            let p = plan(
                0.5,
                data,
                json!({"beta": {"start": 5.0, "min": 0.5, "max": 40}, "chi0": {"start": 3.0, "min": 0.1, "max": 20}}),
                json!({}),
            );
            let r = run(&p);
            r.parameters
                .iter()
                .map(|q| q.stderr.unwrap())
                .collect::<Vec<_>>()
        };
        let (one, two) = (errors(0.002), errors(0.004));
        for (a, b) in one.iter().zip(&two) {
            assert!((b / a / 2.0 - 1.0).abs() < 0.3, "{a} -> {b}");
        }
    }

    #[test]
    fn alpha0_and_phi_rcp_are_flagged_and_the_combination_fixed_is_alpha() {
        // At one φ only α(φ) = α0 / (1 − φ/φ_rcp)² enters the model: the data fix that
        // combination and nothing else. In δ ln p: δ ln α = δ ln α0 − k δ ln φ_rcp with
        // k = 2 (φ/φ_rcp) / (1 − φ/φ_rcp), 4.5 at φ = 0.45, φ_rcp = 0.65.
        let data = target(0.45, json!({}), &THETAS, 0.003, 5);
        let p = plan(
            0.45,
            data,
            json!({"alpha0": {"start": 2.0, "min": 0.01, "max": 100}, "phi_rcp": {"start": 0.65, "min": 0.5, "max": 0.9}}),
            json!({}),
        );
        let r = run(&p);
        assert!(!r.identifiability.identified, "{:?}", r.identifiability);
        let flagged = &r.identifiability.flags;
        assert!(
            flagged.iter().any(|f| f.parameters.len() == 2)
                || r.parameters
                    .iter()
                    .any(|q| q.stderr.is_none_or(|e| e > q.max - q.min)),
            "{flagged:?}"
        );
        // The best-fixed direction: ∝ (1, −k) in (ln α0, ln φ_rcp) at the fitted values.
        let phi_rcp = r.parameters[1].value;
        let x = 0.45 / phi_rcp;
        let k = 2.0 * x / (1.0 - x);
        let want = format!("alpha0^-{:.2} · phi_rcp", 1.0 / k);
        assert_eq!(
            r.identifiability.best_fixed, want,
            "{:?}",
            r.identifiability
        );
        // And the fitted α(φ) is the true one, whatever the split.
        let alpha = r.parameters[0].value / (1.0 - x).powi(2);
        let truth = 2.4 / (1.0f64 - 0.45 / 0.65).powi(2);
        assert!((alpha / truth - 1.0).abs() < 0.02, "{alpha} vs {truth}");
    }

    #[test]
    fn bounds_are_honoured_by_every_iterate() {
        let data = target(0.5, json!({}), &THETAS, 0.003, 3);
        let p = plan(
            0.5,
            data,
            json!({"beta": {"start": 2.0, "min": 1.0, "max": 5.0}}),
            json!({}),
        );
        let r = run(&p);
        for it in &r.iterations {
            let b = it.parameters["beta"];
            assert!((1.0..=5.0).contains(&b), "{b}");
        }
        let beta = &r.parameters[0];
        assert!(beta.at_bound && (beta.value - 5.0).abs() < 1e-5, "{beta:?}");
    }
}
