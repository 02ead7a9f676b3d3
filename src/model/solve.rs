//! Runs a GW shear-rotation job: preshear along e1, then for each θ rotate the fabric into
//! the frame of the new shear and evolve it, with the exact propagator or the adaptive
//! integrator. Results stream out one angle at a time through a callback.

use std::ops::ControlFlow;

use nalgebra::{Matrix3, Vector6};

use super::ModelError;
use super::adaptive::{self, ConstantFlow, Stats};
use super::exact::{JAM_STRAIN_RTOL, Propagator, StrainFactor};
use super::gw::GwModel;
use super::tensor::{StrainRate, shear_frame_deg, sym_to_vec6, vec6_to_sym};
use crate::job::{GwMethod, GwPlan, Preshear};
use crate::series::Point;

/// Where a jam happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JamPhase {
    /// During the preshear from rest: every angle is affected.
    Preshear,
    /// After the rotation.
    Rotation,
}

/// ξ reached ξ_J at `strain` (counted from the start of `phase`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Jam {
    pub strain: f64,
    pub phase: JamPhase,
}

/// The series of one angle: its points (all before the jam, if any).
#[derive(Debug, Clone)]
pub struct AngleRun {
    pub theta_deg: f64,
    pub points: Vec<Point>,
    pub jam: Option<Jam>,
}

/// How accurate a GW result is.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Accuracy {
    pub method: GwMethod,
    /// The tolerance asked for (used by the adaptive method).
    pub tolerance: f64,
    /// Estimated max error of the fabric relative to φ: rounding consistency of the
    /// propagator for the exact method, summed local error estimates for the adaptive one.
    pub error_estimate: f64,
    /// Relative precision of reported jamming strains.
    pub jam_strain_rtol: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adaptive_steps: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adaptive_rejected: Option<u64>,
    /// What the job did not compute (the mirror rule), filled in by the engine.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reused: Option<crate::job::reuse::Reused>,
}

/// Everything but the series.
#[derive(Debug, Clone)]
pub struct GwOutcome {
    /// η12 of the preshear state (steady, or after the preshear strain); `None` if the
    /// preshear jammed.
    pub eta12_ss: Option<f64>,
    /// Fabric at the end of the preshear, in the lab frame (e1, e2, e3).
    pub preshear_fabric: Matrix3<f64>,
    pub accuracy: Accuracy,
    /// The callback asked to stop before every angle was delivered.
    pub stopped: bool,
}

/// Run a GW job, handing each angle's series to `on_angle` as soon as it is done (in the
/// order of `protocol.theta_deg`); `on_angle` returns `Break` to stop early.
pub fn solve(
    plan: &GwPlan,
    on_angle: &mut dyn FnMut(AngleRun) -> ControlFlow<()>,
) -> Result<GwOutcome, ModelError> {
    let model = GwModel::new(plan.phi, plan.params)?;
    let shear = StrainRate::simple_shear();
    let propagator = Propagator::new(&model, &shear)?;
    let preshear = match preshear_fabric(plan, &model, &shear, &propagator)? {
        Ok(a) => a,
        Err(at) => return Ok(jammed_in_preshear(plan, &model, at, on_angle)),
    };
    let preshear_fabric = vec6_to_sym(&preshear);
    let eta12_ss = model
        .viscosities(&preshear_fabric, &shear)
        .ok_or_else(|| ModelError::Inadmissible("the preshear state is jammed".into()))?
        .eta12;
    let rotated = rotated_starts(&plan.theta_deg, &preshear_fabric);
    // Each start is solved in its canonical mirror image (see `canonical`): the mirror
    // symmetry then holds bit for bit, η32(−θ) = −η32(θ), whichever angles a job lists.
    let (starts, flipped): (Vec<Vector6<f64>>, Vec<bool>) = rotated.iter().map(canonical).unzip();
    let mut on_angle = |mut run: AngleRun| {
        if flipped[plan
            .theta_deg
            .iter()
            .position(|&t| t == run.theta_deg)
            .unwrap_or(0)]
        {
            for p in &mut run.points {
                *p = unmirror(p);
            }
        }
        on_angle(run)
    };
    let on_angle: &mut dyn FnMut(AngleRun) -> ControlFlow<()> = &mut on_angle;
    let mut accuracy = Accuracy {
        method: plan.params.method,
        tolerance: plan.tolerance,
        error_estimate: 0.0,
        jam_strain_rtol: JAM_STRAIN_RTOL,
        adaptive_steps: None,
        adaptive_rejected: None,
        reused: None,
    };
    let stopped = match plan.params.method {
        GwMethod::Exact => {
            let outputs = plan.output_strains.as_slice();
            accuracy.error_estimate = exact_error_estimate(&propagator, &starts, outputs, &model);
            let runs = exact_series(
                &model,
                &shear,
                &propagator,
                &plan.theta_deg,
                &starts,
                outputs,
            )?;
            runs.into_iter().any(|run| on_angle(run).is_break())
        }
        GwMethod::Adaptive => {
            adaptive_angles(plan, &model, &shear, &starts, &mut accuracy, on_angle)?
        }
    };
    Ok(GwOutcome {
        eta12_ss: Some(eta12_ss),
        preshear_fabric,
        accuracy,
        stopped,
    })
}

/// The fabric after the preshear from rest along e1 (the steady state for a steady
/// preshear), or the strain at which the preshear jammed.
fn preshear_fabric(
    plan: &GwPlan,
    model: &GwModel,
    shear: &StrainRate,
    propagator: &Propagator,
) -> Result<Result<Vector6<f64>, f64>, ModelError> {
    // Preshear: lab frame = frame of the unrotated shear, so the same operator applies.
    let steady = propagator
        .fixed_point()
        .ok_or(ModelError::SingularSteadyState)?;
    let strain = match plan.preshear {
        Preshear::Steady => return Ok(Ok(steady)),
        Preshear::Strain(strain) => strain,
    };
    let rest = sym_to_vec6(&model.isotropic_fabric());
    Ok(match plan.params.method {
        GwMethod::Exact => match propagator.first_jam(&rest, strain, model.xi_jam) {
            Some(at) => Err(at),
            None => Ok(propagator.propagate(&rest, strain)),
        },
        GwMethod::Adaptive => {
            let flow = ConstantFlow(shear.clone());
            let run =
                adaptive::integrate(model, &flow, vec6_to_sym(&rest), &[strain], plan.tolerance)?;
            match (run.jam, run.fabrics.last()) {
                (Some(at), _) => Err(at),
                (None, Some(a)) => Ok(sym_to_vec6(a)),
                (None, None) => Err(strain),
            }
        }
    })
}

/// A start state and whether it was replaced by its mirror image (a13, a23 → −a13, −a23):
/// the one of the two whose first non-zero odd component is positive. In the frame of the
/// current shear the fabric operator commutes with the mirror, so both give the same
/// physics; solving only the canonical one makes the computed series of a start and of its
/// mirror exact mirrors of each other (the modal evaluation alone mixes the even and odd
/// components at rounding level, differently for the two).
fn canonical(a: &Vector6<f64>) -> (Vector6<f64>, bool) {
    let lead = if a[4] != 0.0 { a[4] } else { a[5] };
    if lead < 0.0 {
        let mut m = *a;
        m[4] = crate::job::reuse::flip(a[4]);
        m[5] = crate::job::reuse::flip(a[5]);
        (m, true)
    } else {
        (*a, false)
    }
}

/// A point of the mirror-image run, seen from the run actually asked for: η32, its parts
/// and the fabric's odd components change sign (θ is the asked angle's already).
fn unmirror(p: &Point) -> Point {
    let mut m = crate::job::reuse::mirror_point(p);
    m.theta_deg = p.theta_deg;
    m
}

/// The preshear fabric seen from the frame of each rotated shear: the start of each angle.
fn rotated_starts(thetas: &[f64], preshear_fabric: &Matrix3<f64>) -> Vec<Vector6<f64>> {
    thetas
        .iter()
        .map(|&t| {
            let q = shear_frame_deg(t);
            sym_to_vec6(&(q * preshear_fabric * q.transpose()))
        })
        .collect()
}

/// Every angle with the adaptive integrator, handed over one by one; the step statistics go
/// into `accuracy`. True if `on_angle` asked to stop.
fn adaptive_angles(
    plan: &GwPlan,
    model: &GwModel,
    shear: &StrainRate,
    starts: &[Vector6<f64>],
    accuracy: &mut Accuracy,
    on_angle: &mut dyn FnMut(AngleRun) -> ControlFlow<()>,
) -> Result<bool, ModelError> {
    let outputs = plan.output_strains.as_slice();
    let flow = ConstantFlow(shear.clone());
    let mut totals = Stats::default();
    let mut stopped = false;
    for (&theta_deg, a0) in plan.theta_deg.iter().zip(starts) {
        let run = adaptive::integrate(model, &flow, vec6_to_sym(a0), outputs, plan.tolerance)?;
        totals.accepted_steps += run.stats.accepted_steps;
        totals.rejected_steps += run.stats.rejected_steps;
        totals.error_estimate = totals.error_estimate.max(run.stats.error_estimate);
        let mut angle = AngleRun {
            theta_deg,
            points: Vec::with_capacity(run.fabrics.len()),
            jam: run.jam.map(|strain| Jam {
                strain,
                phase: JamPhase::Rotation,
            }),
        };
        for (&strain, a) in outputs.iter().zip(&run.fabrics) {
            if !push_point(model, shear, &mut angle, strain, a)? {
                break;
            }
        }
        if on_angle(angle).is_break() {
            stopped = true;
            break;
        }
    }
    accuracy.error_estimate = totals.error_estimate;
    // A jam located by bisecting sub-steps is as accurate as the steps themselves.
    accuracy.jam_strain_rtol = plan.tolerance.max(JAM_STRAIN_RTOL);
    accuracy.adaptive_steps = Some(totals.accepted_steps);
    accuracy.adaptive_rejected = Some(totals.rejected_steps);
    Ok(stopped)
}

/// Add the point of fabric `a` at `strain` to `angle`; if the fabric is jammed there (only
/// possible when an output strain sits on the jam within rounding) mark the jam instead and
/// return false.
fn push_point(
    model: &GwModel,
    shear: &StrainRate,
    angle: &mut AngleRun,
    strain: f64,
    a: &Matrix3<f64>,
) -> Result<bool, ModelError> {
    let Some(v) = model.viscosities(a, shear) else {
        angle.jam = Some(Jam {
            strain,
            phase: JamPhase::Rotation,
        });
        return Ok(false);
    };
    let point = Point {
        theta_deg: angle.theta_deg,
        seq: 0,
        strain,
        eta12: v.eta12,
        eta32: v.eta32,
        eta12_h: v.eta12_h,
        eta12_c: v.eta12_c,
        eta32_h: v.eta32_h,
        eta32_c: v.eta32_c,
        xi: v.xi,
        eta12_err: None,
        eta32_err: None,
        fabric: sym_to_vec6(a).into(),
        only_totals: false,
    };
    if let Some(field) = point.non_finite_field() {
        return Err(ModelError::NonFinite {
            what: format!("{field} at theta_deg {}", angle.theta_deg),
            strain,
        });
    }
    angle.points.push(point);
    Ok(true)
}

/// All angles with the exact propagator: one strain factor per output strain (computed once,
/// shared by every angle), then each angle's series on its own, the angles in parallel
/// (rayon): an angle's points are the same operations whatever the thread, so the bits do not
/// depend on the pool. A non-finite value is reported as the serial strain-by-strain sweep
/// met it first: at the smallest strain, then the first angle.
fn exact_series(
    model: &GwModel,
    shear: &StrainRate,
    propagator: &Propagator,
    thetas: &[f64],
    starts: &[Vector6<f64>],
    outputs: &[f64],
) -> Result<Vec<AngleRun>, ModelError> {
    use rayon::prelude::*;
    let end = outputs.last().copied().unwrap_or(0.0);
    let factors: Vec<StrainFactor> = outputs.iter().map(|&s| propagator.factor(s)).collect();
    let angle = |(&theta_deg, a0): (&f64, &Vector6<f64>)| -> Result<AngleRun, (usize, ModelError)> {
        let mut run = AngleRun {
            theta_deg,
            points: Vec::with_capacity(outputs.len()),
            jam: propagator
                .first_jam(a0, end, model.xi_jam)
                .map(|strain| Jam {
                    strain,
                    phase: JamPhase::Rotation,
                }),
        };
        let start = propagator.prepare(a0);
        for (k, (&strain, factor)) in outputs.iter().zip(&factors).enumerate() {
            if run.jam.is_some_and(|jam| strain >= jam.strain) {
                break;
            }
            let a = vec6_to_sym(&propagator.evaluate(factor, &start));
            match push_point(model, shear, &mut run, strain, &a) {
                Ok(true) => {}
                Ok(false) => break,
                Err(e) => return Err((k, e)),
            }
        }
        Ok(run)
    };
    let results: Vec<Result<AngleRun, (usize, ModelError)>> = thetas
        .par_iter()
        .zip(starts)
        .with_max_len(1)
        .map(angle)
        .collect();
    let mut runs = Vec::with_capacity(results.len());
    let mut first_error: Option<(usize, ModelError)> = None;
    for result in results {
        match result {
            Ok(run) => runs.push(run),
            Err((k, e)) => {
                if first_error.as_ref().is_none_or(|(first, _)| k < *first) {
                    first_error = Some((k, e));
                }
            }
        }
    }
    match first_error {
        Some((_, e)) => Err(e),
        None => Ok(runs),
    }
}

/// Rounding consistency of the evaluation over the job, worst angle, relative to φ, at the
/// last strain: the evaluation used (modal or Padé) against exp(Gγ/2)² applied twice.
fn exact_error_estimate(
    propagator: &Propagator,
    starts: &[Vector6<f64>],
    outputs: &[f64],
    model: &GwModel,
) -> f64 {
    let end = outputs.last().copied().unwrap_or(0.0);
    let half = propagator.map(0.5 * end);
    let twice = half * half;
    let factor = propagator.factor(end);
    starts
        .iter()
        .map(|a0| {
            let used = propagator.evaluate(&factor, &propagator.prepare(a0));
            (Propagator::apply(&twice, a0) - used).amax() / model.phi
        })
        .fold(0.0, f64::max)
        .max(f64::EPSILON)
}

fn jammed_in_preshear(
    plan: &GwPlan,
    model: &GwModel,
    strain: f64,
    on_angle: &mut dyn FnMut(AngleRun) -> ControlFlow<()>,
) -> GwOutcome {
    let jam = Jam {
        strain,
        phase: JamPhase::Preshear,
    };
    let mut stopped = false;
    for &theta_deg in &plan.theta_deg {
        let run = AngleRun {
            theta_deg,
            points: Vec::new(),
            jam: Some(jam),
        };
        if on_angle(run).is_break() {
            stopped = true;
            break;
        }
    }
    let params = plan.params;
    GwOutcome {
        eta12_ss: None,
        preshear_fabric: model.isotropic_fabric(),
        accuracy: Accuracy {
            method: params.method,
            tolerance: plan.tolerance,
            error_estimate: 0.0,
            jam_strain_rtol: JAM_STRAIN_RTOL,
            adaptive_steps: None,
            adaptive_rejected: None,
            reused: None,
        },
        stopped,
    }
}
