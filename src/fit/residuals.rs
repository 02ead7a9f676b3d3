//! The residuals of a parameter set: one exact GW solution per angle of the target at its
//! own strains, compared with the data point by point, weighted by the data's errors.
//!
//! - r = (model − data)/σ for every (angle, quantity, point), angle-major, η12 before η32.
//! - Normalised fits divide the data (and σ) by the angle's own η12_SS and the model by its
//!   own η12_SS.
//! - σ: the target's per-point errors when every fitted point has them (an experiment's
//!   noise of one sample, a simulation's standard errors); otherwise every σ is 1 in the
//!   fitted unit (η12_SS when normalised, η0 when not) and the fit is unweighted.
//! - Jamming: a parameter set whose fabric reaches ξ_J before an angle's last data strain
//!   gives each point past the jam the residual [`JAM_PENALTY`]·(1 + γ − γ_jam) (in units
//!   of σ): large, and growing as the jam comes earlier, so that the minimiser is steered out
//!   of the jamming region instead of being stopped by it.

use std::ops::ControlFlow;

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use super::bounds::Transform;
use super::lm::Problem;
use crate::job::fit::FitQuantity;
use crate::job::{FitPlan, GwParams, GwPlan, Preshear};
use crate::model::{self, AngleRun, Jam, JamPhase};

/// Residual of a data point the model cannot reach because it jammed first (units of σ).
pub const JAM_PENALTY: f64 = 1e3;

/// Relative finite-difference step of the Jacobian (the exact solution is accurate to
/// rounding, so a forward difference carries ~1e-8 relative error).
pub const FD_STEP: f64 = 1e-6;

/// How the residuals are weighted.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Weighting {
    /// `"errors"` (the target's per-point errors) or `"unweighted"`.
    pub kind: &'static str,
    /// In words, with the scale of an unweighted fit.
    pub detail: String,
}

/// The model at one parameter set.
#[derive(Debug, Clone)]
pub struct Evaluation {
    pub r: DVector<f64>,
    pub runs: Vec<AngleRun>,
    pub eta12_ss: Option<f64>,
    /// The model refused the parameters (inadmissible, non-finite).
    pub model_error: Option<String>,
    /// Points lost to jamming.
    pub jammed_points: usize,
}

impl Evaluation {
    /// The first jam that cuts an angle's data short, in words.
    pub fn first_jam(&self) -> Option<String> {
        if self.jammed_points == 0 {
            return None;
        }
        self.runs.iter().find_map(|run| {
            run.jam.map(|j| match j.phase {
                JamPhase::Preshear => format!(
                    "the preshear from rest jams at strain {:.4} (every angle)",
                    j.strain
                ),
                JamPhase::Rotation => match run.points.first().and_then(|p| p.program) {
                    Some(at) => format!(
                        "program {} jams at strain {:.4} from its start",
                        at.program, j.strain
                    ),
                    None => format!(
                        "θ = {}° jams at strain {:.4} after the rotation",
                        run.theta_deg, j.strain
                    ),
                },
            })
        })
    }
}

/// Evaluates residuals for a plan and counts the evaluations.
pub struct Evaluator<'a> {
    pub plan: &'a FitPlan,
    /// σ of every residual (in the fitted unit).
    sigma: Vec<f64>,
    /// Data of every residual (in the fitted unit).
    y: Vec<f64>,
    pub weighting: Weighting,
    /// GW solutions so far (one per angle per parameter set).
    pub solves: u64,
    /// Parameter sets evaluated so far.
    pub evaluations: u64,
    /// A bootstrap resample: √(multiplicity) of every residual (none: every point once).
    pub weights: Option<Vec<f64>>,
}

impl<'a> Evaluator<'a> {
    pub fn new(plan: &'a FitPlan) -> Evaluator<'a> {
        let weighted = plan.data.angles.iter().all(|a| {
            plan.quantities.iter().all(|q| match q {
                FitQuantity::Eta12 => a.eta12_err.is_some(),
                FitQuantity::Eta32 => a.eta32_err.is_some(),
            })
        });
        let (mut y, mut sigma) = (Vec::new(), Vec::new());
        for a in &plan.data.angles {
            let scale = if plan.normalised { a.eta12_ss } else { 1.0 };
            for q in &plan.quantities {
                let (values, errors) = match q {
                    FitQuantity::Eta12 => (&a.eta12, &a.eta12_err),
                    FitQuantity::Eta32 => (&a.eta32, &a.eta32_err),
                };
                for (k, v) in values.iter().enumerate() {
                    y.push(v / scale);
                    sigma.push(match (weighted, errors) {
                        (true, Some(e)) => e[k] / scale,
                        _ => 1.0,
                    });
                }
            }
        }
        let unit = if plan.normalised { "η12_SS" } else { "η0" };
        let weighting = if weighted {
            Weighting {
                kind: "errors",
                detail: format!(
                    "each point weighted by 1/σ², σ its {} error ({})",
                    plan.data.source,
                    match plan.data.source.as_str() {
                        "experiment" => "noise of one sample, from second differences",
                        "dem" => "standard error over replicas",
                        "series" =>
                            "an experiment's noise of one sample, a simulation's \
                                     standard error over replicas",
                        _ => "eta12_err / eta32_err of the file",
                    }
                ),
            }
        } else {
            Weighting {
                kind: "unweighted",
                detail: format!(
                    "the target has no errors for every point fitted: σ = 1 {unit} for every \
                     point, so χ² is the sum of squared residuals in {unit} and the standard \
                     errors are scaled by the residual variance"
                ),
            }
        };
        Evaluator {
            plan,
            sigma,
            y,
            weighting,
            solves: 0,
            evaluations: 0,
            weights: None,
        }
    }

    pub fn len(&self) -> usize {
        self.y.len()
    }

    pub fn is_empty(&self) -> bool {
        self.y.is_empty()
    }

    /// σ of every residual, in the fitted unit.
    pub fn sigma(&self) -> &[f64] {
        &self.sigma
    }

    /// `beta = 7.1, chi0 = 2.2`.
    pub fn describe(&self, p: &[f64]) -> String {
        self.plan
            .freed
            .iter()
            .zip(p)
            .map(|(f, v)| format!("{} = {}", f.label(), round6(*v)))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Residuals and model series at freed values `p`.
    pub fn evaluate(&mut self, p: &[f64]) -> Evaluation {
        self.evaluations += 1;
        self.solves += self.plan.data.angles.len() as u64;
        let mut e = evaluate(self.plan, p, &self.y, &self.sigma);
        self.reweigh(&mut e);
        e
    }

    /// A resample's multiplicities applied to an evaluation's residuals.
    fn reweigh(&self, e: &mut Evaluation) {
        if let Some(w) = &self.weights {
            e.r.component_mul_assign(&DVector::from_column_slice(w));
        }
    }

    /// Residuals at several parameter sets at once (the columns of a Jacobian), in parallel.
    pub fn evaluate_many(&mut self, ps: &[Vec<f64>]) -> Vec<Evaluation> {
        self.evaluations += ps.len() as u64;
        self.solves += (ps.len() * self.plan.data.angles.len()) as u64;
        let (plan, y, sigma) = (self.plan, &self.y, &self.sigma);
        let mut out: Vec<Evaluation> = ps.par_iter().map(|p| evaluate(plan, p, y, sigma)).collect();
        for e in &mut out {
            self.reweigh(e);
        }
        out
    }

    /// ∂r/∂p by forward differences (backward where the forward step would leave the bounds
    /// or jam where the base point does not), at p with residuals `r`.
    pub fn jacobian_p(&mut self, p: &[f64], base: &Evaluation) -> DMatrix<f64> {
        let n = p.len();
        let steps: Vec<f64> = self
            .plan
            .freed
            .iter()
            .zip(p)
            .map(|(f, &v)| {
                let h = FD_STEP * v.abs().max(1e-3 * (f.max - f.min));
                if v + h > f.max { -h } else { h }
            })
            .collect();
        let shifted = |sign: f64| -> Vec<Vec<f64>> {
            (0..n)
                .map(|k| {
                    let mut q = p.to_vec();
                    q[k] += sign * steps[k];
                    q
                })
                .collect()
        };
        let forward = self.evaluate_many(&shifted(1.0));
        let mut j = DMatrix::zeros(base.r.len(), n);
        for k in 0..n {
            let mut e = &forward[k];
            let mut h = steps[k];
            let backward;
            if e.jammed_points > base.jammed_points || e.model_error.is_some() {
                let mut q = p.to_vec();
                q[k] -= steps[k];
                backward = self.evaluate(&q);
                e = &backward;
                h = -h;
            }
            j.set_column(k, &((&e.r - &base.r) / h));
        }
        j
    }
}

fn round6(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let d = 6 - x.abs().log10().ceil() as i32;
    let f = 10f64.powi(d);
    (x * f).round() / f
}

/// The model along series `i` of the data: its angle's shear (one θ job of one angle), or its
/// program run at the series' own segment strains (program points, `strain` since the
/// program's start, a jam at its program strain).
fn solve_series(
    plan: &FitPlan,
    params: &GwParams,
    i: usize,
) -> (
    Option<AngleRun>,
    Result<crate::model::GwOutcome, crate::model::ModelError>,
) {
    let a = &plan.data.angles[i];
    let mut gw = GwPlan {
        phi: plan.phi_of(i),
        params: *params,
        tolerance: crate::job::DEFAULT_TOLERANCE,
        preshear: plan.preshear,
        theta_deg: vec![a.theta_deg],
        strain: a.strain.last().copied().unwrap_or(0.0),
        output_strains: a.strain.clone(),
        // One angle: nothing to mirror.
        mirror: false,
        mirror_of: vec![None],
        programs: Vec::new(),
        program_mirror_of: Vec::new(),
    };
    let mut run = None;
    let Some(program) = plan.programs.get(i) else {
        let solved = model::solve(&gw, &mut |angle| {
            run = Some(angle);
            ControlFlow::Continue(())
        });
        return (run, solved);
    };
    gw.theta_deg.clear();
    gw.output_strains.clear();
    gw.mirror_of.clear();
    gw.programs = vec![program.clone()];
    gw.program_mirror_of = vec![None];
    let index = a.program.unwrap_or(0);
    let solved = model::program::solve_programs(&gw, &mut |_, p| {
        run = Some(AngleRun {
            theta_deg: a.theta_deg,
            points: p
                .points
                .into_iter()
                .map(|mut q| {
                    if let Some(at) = &mut q.program {
                        at.program = index;
                    }
                    q
                })
                .collect(),
            jam: p.jam.map(|j| Jam {
                strain: j.strain,
                phase: j.phase,
            }),
        });
        ControlFlow::Continue(())
    });
    (run, solved)
}

/// The residual vector at freed values `p` (see the module doc); each series solved with
/// its target's parameters.
fn evaluate(plan: &FitPlan, p: &[f64], y: &[f64], sigma: &[f64]) -> Evaluation {
    let per_member: Vec<GwParams> = (0..plan.members.len().max(1))
        .map(|k| plan.params_for(k, p))
        .collect();
    let mut r = Vec::with_capacity(y.len());
    let mut runs = Vec::with_capacity(plan.data.angles.len());
    let mut eta12_ss = None;
    let mut model_error = None;
    let mut jammed_points = 0;
    for (i, a) in plan.data.angles.iter().enumerate() {
        let (run, solved) = solve_series(plan, &per_member[plan.member_of(i)], i);
        let (run, ss) = match (solved, run) {
            (Ok(outcome), Some(run)) => (run, outcome.eta12_ss),
            (Ok(outcome), None) => (
                AngleRun {
                    theta_deg: a.theta_deg,
                    points: Vec::new(),
                    jam: None,
                },
                outcome.eta12_ss,
            ),
            (Err(e), _) => {
                model_error.get_or_insert_with(|| e.to_string());
                (
                    AngleRun {
                        theta_deg: a.theta_deg,
                        points: Vec::new(),
                        jam: None,
                    },
                    None,
                )
            }
        };
        if eta12_ss.is_none() {
            eta12_ss = ss;
        }
        let scale = match (plan.normalised, ss) {
            (false, _) => Some(1.0),
            (true, s) => s.filter(|s| s.is_finite() && *s > 0.0),
        };
        // Where the series stops (jam or failure): the strain the penalty counts from.
        let jam_at = match run.jam {
            Some(j) if j.phase == JamPhase::Rotation => j.strain,
            // A preshear jam: earlier in the preshear is further in.
            Some(j) => match plan.preshear {
                Preshear::Strain(total) => -(total - j.strain).max(0.0),
                Preshear::Steady => 0.0,
            },
            None => run.points.last().map_or(0.0, |p| p.strain),
        };
        for q in &plan.quantities {
            for (k, &strain) in a.strain.iter().enumerate() {
                let at = r.len();
                let value = match (run.points.get(k), scale) {
                    (Some(p), Some(s)) => Some(match q {
                        FitQuantity::Eta12 => p.eta12 / s,
                        FitQuantity::Eta32 => p.eta32 / s,
                    }),
                    _ => None,
                };
                r.push(match value {
                    Some(v) => (v - y[at]) / sigma[at],
                    None => {
                        jammed_points += 1;
                        JAM_PENALTY * (1.0 + (strain - jam_at).max(0.0))
                    }
                });
            }
        }
        runs.push(run);
    }
    Evaluation {
        r: DVector::from_vec(r),
        runs,
        eta12_ss,
        model_error,
        jammed_points,
    }
}

/// The problem the minimiser sees: residuals in the unbounded coordinates u.
pub struct InU<'e, 'a> {
    pub eval: &'e mut Evaluator<'a>,
    pub transform: &'e Transform,
}

impl Problem for InU<'_, '_> {
    fn residuals(&mut self, u: &DVector<f64>) -> DVector<f64> {
        let p = self.transform.to_p(u.as_slice());
        self.eval.evaluate(&p).r
    }

    fn jacobian(&mut self, u: &DVector<f64>, r: &DVector<f64>) -> DMatrix<f64> {
        let n = u.len();
        let steps: Vec<f64> = u.iter().map(|u| FD_STEP * u.abs().max(1.0)).collect();
        let ps: Vec<Vec<f64>> = (0..n)
            .map(|k| {
                let mut v = u.clone();
                v[k] += steps[k];
                self.transform.to_p(v.as_slice())
            })
            .collect();
        let cols = self.eval.evaluate_many(&ps);
        let mut j = DMatrix::zeros(r.len(), n);
        for (k, e) in cols.iter().enumerate() {
            j.set_column(k, &((&e.r - r) / steps[k]));
        }
        j
    }

    fn evaluations(&self) -> u64 {
        self.eval.evaluations
    }
}
