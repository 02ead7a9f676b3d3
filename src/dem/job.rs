//! A `"kind": "dem"` job: generate the packing, preshear once, then branch every angle from
//! the saved preshear state (never re-running the preshear), angles in parallel on the
//! available cores, emitting each output point as soon as it is computed.

use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc;

use serde::Serialize;

use super::contact::ContactLaw;
use super::lubrication::LubricationModel;
use super::packing::{PackingError, generate};
use super::resistance::{ContactDamping, Hydrodynamics};
use super::simulation::{Numerics, Observation, Simulation, SimulationError};
use super::stress::RotationalStresslet;
use crate::job::{Compat, ContactDampingSpec, JobSpec, LubricationSpec, Preshear};
use crate::model::tensor::{shear_frame_deg, sym_to_vec6};
use crate::series::Point;

/// Pairs closer than this reduced gap enter the fabric (the paper's ε_c = 0.05).
pub const FABRIC_GAP: f64 = 0.05;

/// How the simulation was done and how far to trust it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DemAccuracy {
    pub method: &'static str,
    pub particles: usize,
    pub replicas: u32,
    /// Time steps over the whole job (preshear plus every angle).
    pub steps: u64,
    pub max_displacement: f64,
    pub kn: f64,
    pub kt: f64,
    /// Largest overlap seen at an output (−min reduced gap, 0 if none).
    pub max_overlap: f64,
    /// Standard deviation of η12 over the averaged end of the preshear (fluctuations of a
    /// finite system; a single replica has no error bar per point yet).
    pub eta12_ss_spread: Option<f64>,
    /// Preshear outputs averaged into η12_SS.
    pub eta12_ss_samples: usize,
}

#[derive(Debug, Clone)]
pub struct DemOutcome {
    pub eta12_ss: Option<f64>,
    pub accuracy: DemAccuracy,
    pub stopped: bool,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DemError {
    #[error("packing: {0}")]
    Packing(#[from] PackingError),
    /// The initial configuration file could not be used.
    #[error("{0}")]
    Initial(String),
    #[error(transparent)]
    Simulation(#[from] SimulationError),
    #[error("non-finite {what} at strain {strain} after the rotation by {theta_deg}°")]
    NonFinite {
        what: &'static str,
        theta_deg: f64,
        strain: f64,
    },
}

/// The point of observation `o`, at `strain` after the rotation (the nominal output strain:
/// the simulation lands on it exactly, up to rounding of the accumulated time).
fn point(
    sim: &Simulation,
    o: &Observation,
    theta_deg: f64,
    strain: f64,
) -> Result<Point, DemError> {
    let (fabric, _) = sim.fabric(FABRIC_GAP);
    let q = shear_frame_deg(theta_deg);
    let a = q * fabric * q.transpose();
    // ξ as in the GW model: the fabric along the compressional axis (e1 − e2)/√2.
    let xi = 0.5 * (a[(0, 0)] + a[(1, 1)] - 2.0 * a[(0, 1)]);
    let p = Point {
        theta_deg,
        seq: 0,
        strain,
        eta12: o.eta12,
        eta32: o.eta32,
        eta12_h: o.eta12_h,
        eta12_c: o.eta12_c,
        eta32_h: o.eta32_h,
        eta32_c: o.eta32_c,
        xi,
        eta12_err: None,
        eta32_err: None,
        fabric: sym_to_vec6(&a).into(),
        only_totals: false,
    };
    match p.non_finite_field() {
        Some(what) => Err(DemError::NonFinite {
            what,
            theta_deg,
            strain: p.strain,
        }),
        None => Ok(p),
    }
}

/// Run a validated DEM spec. `emit(angle_index, point)` receives every point as it is
/// computed; `progress` gets the fraction of strain done at every output interval (also
/// during the preshear). Either returning `Break` stops the run within one interval.
pub fn solve(
    spec: &JobSpec,
    emit: &mut dyn FnMut(usize, Point) -> ControlFlow<()>,
    progress: &mut dyn FnMut(f64) -> ControlFlow<()>,
) -> Result<DemOutcome, DemError> {
    let d = spec.dem_params();
    let preshear = match spec.protocol.preshear {
        Preshear::Strain(s) => s,
        // Validation requires a preshear strain; treat "steady" as none.
        Preshear::Steady => 0.0,
    };
    let (radii, positions, cell) = match &d.initial {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| DemError::Initial(format!("dem.initial: cannot read {path}: {e}")))?;
            let c = super::lfdem::parse(&text)
                .map_err(|e| DemError::Initial(format!("dem.initial: {path}: {e}")))?;
            if (c.phi - spec.phi).abs() > 1e-3 {
                return Err(DemError::Initial(format!(
                    "phi: {} differs from the volume fraction {} of dem.initial {path}",
                    spec.phi, c.phi
                )));
            }
            (c.radii, c.positions, c.cell)
        }
        None => {
            let p = generate(d.n, d.size_ratio, spec.phi, d.seed)?;
            (p.radii, p.positions, p.cell)
        }
    };
    let lfdem = d.compat == Some(Compat::Lfdem);
    let hydro = Hydrodynamics {
        model: match d.lubrication {
            LubricationSpec::Full => LubricationModel::Full,
            LubricationSpec::Normal => LubricationModel::Normal,
        },
        damping: match d.contact_damping {
            // LF_DEM's default dashpot: contact relaxation time 1e-3.
            ContactDampingSpec::FrozenLubrication if lfdem => ContactDamping::RelaxationTime {
                tau_n: 1e-3,
                kn: d.kn,
            },
            ContactDampingSpec::FrozenLubrication => ContactDamping::FrozenLubrication,
            ContactDampingSpec::RelaxationTime(tau_n) => {
                ContactDamping::RelaxationTime { tau_n, kn: d.kn }
            }
        },
        ..Hydrodynamics::default()
    };
    let law = ContactLaw {
        kn: d.kn,
        kt: d.kt,
        mu: d.mu,
    };
    let numerics = Numerics {
        disp_max: d.max_displacement,
        stresslet: if lfdem {
            RotationalStresslet::LfDem
        } else {
            RotationalStresslet::JeffreyOnishi
        },
        ..Numerics::default()
    };
    let particles = radii.len();
    let mut sim = Simulation::new(radii, positions, cell, hydro, law, numerics)?;
    let every = d.output_every_strain;
    let thetas = &spec.protocol.theta_deg.0;
    let total = preshear + spec.protocol.strain * thetas.len() as f64;
    let mut max_overlap: f64 = 0.0;
    let mut track = |o: &Observation| max_overlap = max_overlap.max(-o.min_gap);

    // Preshear, sampled every output interval for η12_SS.
    let mut preshear_eta = Vec::new();
    let intervals = (preshear / every).round().max(1.0) as usize;
    for k in 1..=intervals {
        let target = if k == intervals {
            preshear
        } else {
            every * k as f64
        };
        let o = sim.advance_to(target)?;
        track(&o);
        preshear_eta.push(o.eta12);
        if progress(target / total).is_break() {
            return Ok(DemOutcome {
                eta12_ss: None,
                accuracy: accuracy(&d, particles, sim.steps, max_overlap, None, 0),
                stopped: true,
            });
        }
    }
    // η12_SS: mean over the last quarter of the preshear outputs.
    let tail = &preshear_eta[preshear_eta.len() - preshear_eta.len().div_ceil(4)..];
    let mean = tail.iter().sum::<f64>() / tail.len() as f64;
    let spread = (tail.len() > 1).then(|| {
        (tail.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (tail.len() - 1) as f64).sqrt()
    });
    // Every angle branches from the preshear state; branches run in parallel, one per core,
    // and hand their points to this thread, which emits them in arrival order.
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(thetas.len())
        .max(1);
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let (tx, rx) = mpsc::channel::<Result<(usize, Point, Observation), DemError>>();
    let outputs = (spec.protocol.strain / every).round().max(1.0) as usize;
    let pre = &sim;
    let branch_steps = AtomicU64::new(0);
    let mut stopped = false;
    let mut failure = None;
    let mut done_strain = vec![0.0; thetas.len()];
    std::thread::scope(|scope| {
        for _ in 0..workers {
            let tx = tx.clone();
            let (next, stop, branch_steps) = (&next, &stop, &branch_steps);
            scope.spawn(move || {
                loop {
                    let a = next.fetch_add(1, Ordering::Relaxed);
                    if a >= thetas.len() || stop.load(Ordering::Relaxed) {
                        return;
                    }
                    let theta = thetas[a];
                    let mut branch = pre.clone();
                    branch.steps = 0;
                    branch.set_flow_angle(theta);
                    let start = branch.strain;
                    for k in 0..=outputs {
                        if stop.load(Ordering::Relaxed) {
                            break;
                        }
                        let since = if k == outputs {
                            spec.protocol.strain
                        } else {
                            every * k as f64
                        };
                        let result = branch
                            .advance_to(start + since)
                            .map_err(DemError::from)
                            .and_then(|o| point(&branch, &o, theta, since).map(|p| (a, p, o)));
                        let failed = result.is_err();
                        if tx.send(result).is_err() || failed {
                            break;
                        }
                    }
                    branch_steps.fetch_add(branch.steps, Ordering::Relaxed);
                }
            });
        }
        drop(tx);
        // Points are emitted angle after angle, in the order a sequential run would give
        // (so sequence numbers are reproducible: a re-run after a crash stores the same
        // series); later angles wait in `pending` while earlier ones finish.
        let mut pending: Vec<std::collections::VecDeque<Point>> =
            vec![Default::default(); thetas.len()];
        let mut received = vec![0usize; thetas.len()];
        let mut current = 0;
        for message in rx {
            let (a, p, o) = match message {
                Ok(m) => m,
                Err(e) => {
                    failure.get_or_insert(e);
                    stop.store(true, Ordering::Relaxed);
                    continue;
                }
            };
            track(&o);
            done_strain[a] = p.strain;
            received[a] += 1;
            pending[a].push_back(p);
            if stopped {
                continue;
            }
            let fraction = (preshear + done_strain.iter().sum::<f64>()) / total;
            if progress(fraction).is_break() {
                stopped = true;
            }
            while current < thetas.len() && !stopped {
                match pending[current].pop_front() {
                    Some(p) => {
                        if emit(current, p).is_break() {
                            stopped = true;
                        }
                    }
                    None if received[current] == outputs + 1 => current += 1,
                    None => break,
                }
            }
            if stopped {
                stop.store(true, Ordering::Relaxed);
            }
        }
    });
    if let Some(e) = failure {
        return Err(e);
    }
    let steps = sim.steps + branch_steps.load(Ordering::Relaxed);
    Ok(DemOutcome {
        eta12_ss: Some(mean),
        accuracy: accuracy(&d, particles, steps, max_overlap, spread, tail.len()),
        stopped,
    })
}

fn accuracy(
    d: &crate::job::DemParams,
    particles: usize,
    steps: u64,
    max_overlap: f64,
    spread: Option<f64>,
    samples: usize,
) -> DemAccuracy {
    DemAccuracy {
        method: "dem",
        particles,
        replicas: d.replicas,
        steps,
        max_displacement: d.max_displacement,
        kn: d.kn,
        kt: d.kt,
        max_overlap,
        eta12_ss_spread: spread,
        eta12_ss_samples: samples,
    }
}
