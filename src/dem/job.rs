//! A `"kind": "dem"` job: an ensemble of replicas (independent packings, seeds seed, seed+1,
//! …), each presheared once; every angle branches from its replica's saved preshear state
//! (never re-running the preshear). Preshears, then branches, run in parallel on the
//! available cores. Every output point is the mean over replicas with its standard error.
//!
//! Streaming: with a fixed number of replicas, a point is emitted as soon as every replica
//! has reached it, in angle-major order (the order a sequential run gives, so sequence
//! numbers are reproducible). With a `tolerance`, a pilot of max(replicas, 2) replicas runs
//! first without emitting; its worst standard error fixes how many replicas the tolerance
//! needs (SE ∝ 1/√R, capped by `dem.max_replicas`); the added replicas then run and points
//! are emitted as they complete (all at once if the pilot already meets the tolerance).
//!
//! Checkpoints: each track (a replica's preshear, or one angle of one replica) saves its
//! state every `checkpoint_every_strain` and when it ends; a run given those checkpoints
//! restores each track from its latest one and produces the same points bit for bit (the
//! simulation is deterministic and a checkpoint holds its whole dynamic state and the
//! samples so far).

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

use serde::{Deserialize, Serialize};

use super::lees_edwards::LeesEdwardsBox;
use super::lfdem::RestartContact;
use super::packing::{PackingError, generate};
use super::simulation::{Observation, RestartError, Simulation, SimulationError, SimulationState};
use crate::analysis::statistics::{block_standard_error, mean_and_standard_error};
use crate::job::plan::{DemPlan, Packing, Track};
use crate::model::tensor::{shear_frame_deg, sym_to_vec6};
use crate::series::Point;

/// Pairs closer than this reduced gap enter the fabric (the paper's ε_c = 0.05).
pub const FABRIC_GAP: f64 = 0.05;

/// Version of the checkpoint encoding; a checkpoint of another version is not used.
const CHECKPOINT_FORMAT: u32 = 2;

/// How the simulation was done and how far to trust it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DemAccuracy {
    pub method: &'static str,
    pub particles: usize,
    /// Replicas asked for and replicas run (more when a tolerance needed them).
    pub replicas_asked: u32,
    pub replicas: u32,
    /// The standard error of η12/η12_SS asked for, and whether every point reached it.
    pub tolerance: Option<f64>,
    pub tolerance_met: Option<bool>,
    /// Largest standard error of η12/η12_SS over the output points (needs ≥ 2 replicas).
    pub max_relative_error: Option<f64>,
    /// Time steps over the whole job (every replica's preshear and angles).
    pub steps: u64,
    pub max_displacement: f64,
    /// Stiffnesses at the start, whether they were tuned ("auto"), and the largest value a
    /// branch ended with.
    pub kn: f64,
    pub kt: f64,
    pub kn_auto: bool,
    pub kt_auto: bool,
    pub kn_final: f64,
    pub kt_final: f64,
    /// Largest overlap seen at an output (−min reduced gap, 0 if none).
    pub max_overlap: f64,
    /// Preshear outputs averaged into η12_SS per replica (the last quarter).
    pub eta12_ss_samples: usize,
    /// Standard error of η12_SS by block averaging of the preshear tails (combined over
    /// replicas), and from the spread of the replicas' own values (≥ 2 replicas).
    pub eta12_ss_err_blocks: Option<f64>,
    pub eta12_ss_err_replicas: Option<f64>,
    /// Tracks (preshears, branches) restored from a checkpoint rather than recomputed.
    pub resumed_tracks: usize,
}

#[derive(Debug, Clone)]
pub struct DemOutcome {
    pub eta12_ss: Option<f64>,
    /// Hydrodynamic and contact parts of η12_SS.
    pub eta12_ss_parts: Option<(f64, f64)>,
    pub accuracy: DemAccuracy,
    pub stopped: bool,
    /// Every replica's own trajectories, for the features' errors (empty without a
    /// finished preshear).
    pub ensemble: crate::analysis::simulated::Ensemble,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DemError {
    #[error("packing: {0}")]
    Packing(#[from] PackingError),
    /// The initial configuration file could not be used.
    #[error("{0}")]
    Initial(String),
    #[error("replica {replica}: {source}")]
    Simulation {
        replica: u32,
        source: SimulationError,
    },
    #[error("non-finite {what} at strain {strain} after the rotation by {theta_deg}°")]
    NonFinite {
        what: &'static str,
        theta_deg: f64,
        strain: f64,
    },
}

/// Who listens to a run: points (angle index, point) in emission order, progress, and
/// checkpoints to keep. `Break` from either of the first two stops the run within one
/// output interval.
pub trait Observer {
    fn point(&mut self, angle: usize, p: Point) -> ControlFlow<()>;
    fn progress(&mut self, fraction: f64) -> ControlFlow<()>;
    /// A track's latest checkpoint (replaces its previous one).
    fn checkpoint(&mut self, _track: &str, _strain: f64, _data: Vec<u8>) {}
}

/// What one replica gives at one output: η12, η32, their hydrodynamic and contact parts, ξ
/// and the fabric (shear frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct Sample([f64; 13]);

impl Sample {
    fn of(sim: &Simulation, o: &Observation, theta_deg: f64) -> Sample {
        let (fabric, _) = sim.fabric(FABRIC_GAP);
        let q = shear_frame_deg(theta_deg);
        let a = q * fabric * q.transpose();
        // ξ as in the GW model: the fabric along the compressional axis (e1 − e2)/√2.
        let xi = 0.5 * (a[(0, 0)] + a[(1, 1)] - 2.0 * a[(0, 1)]);
        let f = sym_to_vec6(&a);
        Sample([
            o.eta12, o.eta32, o.eta12_h, o.eta12_c, o.eta32_h, o.eta32_c, xi, f[0], f[1], f[2],
            f[3], f[4], f[5],
        ])
    }
}

/// A track's checkpoint: its simulation state and every sample so far.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct TrackCheckpoint {
    format: u32,
    spec_hash: String,
    track: String,
    samples: Vec<Sample>,
    max_overlap: f64,
    state: SimulationState,
}

/// A state to start from (`dem.initial`).
struct Initial {
    radii: Vec<f64>,
    positions: Vec<nalgebra::Vector3<f64>>,
    cell: LeesEdwardsBox,
    /// Contact springs of a restart state (none for a configuration file).
    contacts: Vec<RestartContact>,
    phi: f64,
}

/// Read `dem.initial`: an LF_DEM configuration (text, its first line starts with `#`) or
/// an LF_DEM binary restart state (positions, box, Lees–Edwards offset, contact springs;
/// docs/dem-lfdem.md).
fn read_initial(path: &str) -> Result<Initial, DemError> {
    let bytes = std::fs::read(path)
        .map_err(|e| DemError::Initial(format!("dem.initial: cannot read {path}: {e}")))?;
    let failed = |e: &dyn std::fmt::Display| DemError::Initial(format!("dem.initial: {path}: {e}"));
    if bytes.first() == Some(&b'#') {
        let text = std::str::from_utf8(&bytes).map_err(|e| failed(&e))?;
        let c = super::lfdem::parse(text).map_err(|e| failed(&e))?;
        Ok(Initial {
            radii: c.radii,
            positions: c.positions,
            cell: c.cell,
            contacts: Vec::new(),
            phi: c.phi,
        })
    } else {
        let state = super::lfdem::parse_binary(&bytes).map_err(|e| failed(&e))?;
        let r = state.restart();
        let c = r.configuration;
        Ok(Initial {
            radii: c.radii,
            positions: c.positions,
            cell: c.cell,
            contacts: r.contacts,
            phi: c.phi,
        })
    }
}

/// Everything the tracks share, fixed by the plan.
struct Setup<'a> {
    plan: &'a DemPlan,
    spec_hash: &'a str,
    initial: Option<Initial>,
    /// Outputs of the preshear (k = 1..=intervals) and of a branch (k = 0..=outputs).
    intervals: usize,
    outputs: usize,
    resume: &'a HashMap<String, Vec<u8>>,
}

impl Setup<'_> {
    fn simulation(&self, replica: u32) -> Result<Simulation, DemError> {
        let plan = self.plan;
        let mut sim = match &self.initial {
            Some(c) => Simulation::with_contacts(
                c.radii.clone(),
                c.positions.clone(),
                c.cell.clone(),
                &c.contacts,
                plan.hydrodynamics,
                plan.contact,
                plan.numerics,
            )
            .map_err(|e| match e {
                RestartError::Simulation(source) => DemError::Simulation { replica, source },
                e => DemError::Initial(format!("dem.initial: {e}")),
            })?,
            None => {
                let (n, size_ratio, seed) = match plan.packing {
                    Packing::Generated {
                        n,
                        size_ratio,
                        seed,
                    } => (n, size_ratio, seed),
                    Packing::File(ref path) => {
                        return Err(DemError::Initial(format!("dem.initial: {path} not loaded")));
                    }
                };
                let p = generate(
                    n,
                    size_ratio,
                    plan.phi,
                    seed.wrapping_add(u64::from(replica)),
                )?;
                Simulation::new(
                    p.radii,
                    p.positions,
                    p.cell,
                    plan.hydrodynamics,
                    plan.contact,
                    plan.numerics,
                )
                .map_err(|source| DemError::Simulation { replica, source })?
            }
        };
        sim.tune_stiffness(plan.tuning.kn, plan.tuning.kt);
        Ok(sim)
    }

    /// The checkpoint of `track`, if one was given and it belongs to this job.
    fn restored(&self, track: &str) -> Option<TrackCheckpoint> {
        let bytes = self.resume.get(track)?;
        let c: TrackCheckpoint = postcard::from_bytes(bytes).ok()?;
        (c.format == CHECKPOINT_FORMAT && c.spec_hash == self.spec_hash && c.track == track)
            .then_some(c)
    }

    fn encode(
        &self,
        track: &str,
        samples: &[Sample],
        max_overlap: f64,
        sim: &Simulation,
    ) -> Option<Msg> {
        let c = TrackCheckpoint {
            format: CHECKPOINT_FORMAT,
            spec_hash: self.spec_hash.to_string(),
            track: track.to_string(),
            samples: samples.to_vec(),
            max_overlap,
            state: sim.state(),
        };
        // A state that cannot be encoded is simply not checkpointed (the run goes on).
        let data = postcard::to_allocvec(&c).ok()?;
        Some(Msg::Checkpoint {
            track: track.to_string(),
            strain: sim.strain,
            data,
        })
    }

    fn checkpoint_due(&self, outputs_done: usize, last: bool) -> bool {
        last || outputs_done.is_multiple_of(self.plan.checkpoint_outputs)
    }

    /// Strain of a branch's output k after the rotation.
    fn branch_strain(&self, k: usize) -> f64 {
        self.plan.branch_outputs[k]
    }

    /// Strain of the preshear's output k (1-based).
    fn preshear_strain(&self, k: usize) -> f64 {
        self.plan.preshear_outputs[k - 1]
    }
}

/// Messages from the track threads to the collecting thread.
enum Msg {
    /// Preshear output `k` (1-based) of a replica.
    Preshear {
        replica: u32,
        k: usize,
        sample: Sample,
    },
    PreshearDone {
        replica: u32,
        sim: Box<Simulation>,
        resumed: bool,
    },
    /// Branch output `k` (0-based) of (angle, replica).
    Branch {
        angle: usize,
        replica: u32,
        k: usize,
        sample: Sample,
    },
    BranchDone {
        steps: u64,
        stiffness: (f64, f64),
        resumed: bool,
    },
    Overlap(f64),
    Checkpoint {
        track: String,
        strain: f64,
        data: Vec<u8>,
    },
    Failed(DemError),
}

/// What the collecting thread knows.
struct Ensemble {
    /// Preshear η12 samples per replica, and their end states.
    preshear_eta: Vec<Vec<Sample>>,
    preshear_sims: Vec<Option<Box<Simulation>>>,
    /// Samples per angle, per replica.
    branches: Vec<Vec<Vec<Sample>>>,
    /// Next point to emit: (angle, output).
    cursor: (usize, usize),
    steps: u64,
    max_overlap: f64,
    kn_final: f64,
    kt_final: f64,
    resumed_tracks: usize,
    max_relative_error: Option<f64>,
    stopped: bool,
    failure: Option<DemError>,
    /// Emit points as they complete (not in a tolerance's pilot).
    live: bool,
}

impl Ensemble {
    fn new(angles: usize) -> Ensemble {
        Ensemble {
            preshear_eta: Vec::new(),
            preshear_sims: Vec::new(),
            branches: vec![Vec::new(); angles],
            cursor: (0, 0),
            steps: 0,
            max_overlap: 0.0,
            kn_final: 0.0,
            kt_final: 0.0,
            resumed_tracks: 0,
            max_relative_error: None,
            stopped: false,
            failure: None,
            live: false,
        }
    }

    fn grow(&mut self, replicas: usize) {
        self.preshear_eta.resize(replicas, Vec::new());
        self.preshear_sims.resize_with(replicas, || None);
        for b in &mut self.branches {
            b.resize(replicas, Vec::new());
        }
    }

    /// η12_SS of each replica (mean of the last quarter of its preshear) and the block
    /// standard error of that mean.
    fn steady(&self, replicas: usize) -> Vec<(f64, Option<f64>, usize)> {
        self.preshear_eta[..replicas]
            .iter()
            .map(|samples| {
                let tail = &samples[samples.len() - samples.len().div_ceil(4)..];
                let eta: Vec<f64> = tail.iter().map(|s| s.0[0]).collect();
                let (mean, _) = mean_and_standard_error(&eta);
                (mean, block_standard_error(&eta), tail.len())
            })
            .collect()
    }

    /// Each replica's η12_SS, preshear tail (η12, η32) and branch series (η12, η32 per angle),
    /// as the features' errors need them.
    fn replica_series(
        &self,
        replicas: usize,
        output_every_strain: f64,
    ) -> crate::analysis::simulated::Ensemble {
        use crate::analysis::simulated::{Ensemble as Replicas, ReplicaSeries};
        let steady = self.steady(replicas);
        let column = |samples: &[Sample], c: usize| samples.iter().map(|s| s.0[c]).collect();
        Replicas {
            replicas: (0..replicas)
                .map(|r| {
                    let pre = &self.preshear_eta[r];
                    let tail = &pre[pre.len() - pre.len().div_ceil(4)..];
                    ReplicaSeries {
                        eta12_ss: steady[r].0,
                        tail_eta12: column(tail, 0),
                        tail_eta32: column(tail, 1),
                        eta12: self.branches.iter().map(|b| column(&b[r], 0)).collect(),
                        eta32: self.branches.iter().map(|b| column(&b[r], 1)).collect(),
                    }
                })
                .collect(),
            output_every_strain,
        }
    }

    /// Hydrodynamic and contact parts of η12_SS (same tails, mean over replicas).
    fn steady_parts(&self, replicas: usize) -> (f64, f64) {
        let mut parts = (0.0, 0.0);
        for samples in &self.preshear_eta[..replicas] {
            let tail = &samples[samples.len() - samples.len().div_ceil(4)..];
            let n = (tail.len() * replicas) as f64;
            for s in tail {
                parts.0 += s.0[2] / n;
                parts.1 += s.0[3] / n;
            }
        }
        parts
    }

    fn eta12_ss(&self, replicas: usize) -> f64 {
        let means: Vec<f64> = self.steady(replicas).iter().map(|s| s.0).collect();
        mean_and_standard_error(&means).0
    }

    /// The point (angle, k) over the first `replicas` replicas.
    fn point(
        &self,
        setup: &Setup,
        angle: usize,
        k: usize,
        replicas: usize,
    ) -> Result<Point, DemError> {
        let samples = &self.branches[angle][..replicas];
        let mut mean = [0.0; 13];
        let mut err = [None; 2];
        for (c, m) in mean.iter_mut().enumerate() {
            let values: Vec<f64> = samples.iter().map(|s| s[k].0[c]).collect();
            let (mu, se) = mean_and_standard_error(&values);
            *m = mu;
            if c < 2 {
                err[c] = se;
            }
        }
        let theta_deg = setup.plan.theta_deg[angle];
        let p = Point {
            theta_deg,
            seq: 0,
            strain: setup.branch_strain(k),
            eta12: mean[0],
            eta32: mean[1],
            eta12_h: mean[2],
            eta12_c: mean[3],
            eta32_h: mean[4],
            eta32_c: mean[5],
            xi: mean[6],
            eta12_err: err[0],
            eta32_err: err[1],
            fabric: [mean[7], mean[8], mean[9], mean[10], mean[11], mean[12]],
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

    /// Largest standard error of η12/η12_SS over every point, with `replicas` replicas.
    fn worst_relative_error(&self, setup: &Setup, replicas: usize) -> Option<f64> {
        let ss = self.eta12_ss(replicas).abs();
        let mut worst: Option<f64> = None;
        for angle in 0..self.branches.len() {
            for k in 0..=setup.outputs {
                let p = self.point(setup, angle, k, replicas).ok()?;
                let e = p.eta12_err? / ss;
                worst = Some(worst.map_or(e, |w: f64| w.max(e)));
            }
        }
        worst
    }

    /// Emit every point all `replicas` have reached, in angle-major order.
    fn emit_ready(
        &mut self,
        setup: &Setup,
        replicas: usize,
        observer: &mut dyn Observer,
    ) -> Result<(), DemError> {
        let ss = self.eta12_ss(replicas).abs();
        while !self.stopped {
            let (angle, k) = self.cursor;
            if angle >= self.branches.len() {
                break;
            }
            if self.branches[angle][..replicas]
                .iter()
                .any(|s| s.len() <= k)
            {
                break;
            }
            let p = self.point(setup, angle, k, replicas)?;
            if let Some(e) = p.eta12_err {
                let rel = e / ss;
                self.max_relative_error = Some(self.max_relative_error.map_or(rel, |w| w.max(rel)));
            }
            if observer.point(angle, p).is_break() {
                self.stopped = true;
            }
            self.cursor = if k == setup.outputs {
                (angle + 1, 0)
            } else {
                (angle, k + 1)
            };
        }
        Ok(())
    }
}

/// Progress bookkeeping: strain done over strain to do.
struct Progress {
    preshear: Vec<f64>,
    branch: HashMap<(usize, u32), f64>,
    total: f64,
}

impl Progress {
    fn fraction(&self) -> f64 {
        let done: f64 = self.preshear.iter().sum::<f64>() + self.branch.values().sum::<f64>();
        (done / self.total).clamp(0.0, 1.0)
    }
}

/// Run a DEM plan, restoring tracks from `resume` (track → checkpoint bytes, as given to
/// [`Observer::checkpoint`] by an earlier run of the same job, whose content hash is
/// `spec_hash`).
pub fn solve(
    plan: &DemPlan,
    spec_hash: &str,
    observer: &mut dyn Observer,
    resume: &HashMap<String, Vec<u8>>,
) -> Result<DemOutcome, DemError> {
    let preshear = plan.preshear_strain;
    let initial = match &plan.packing {
        Packing::File(path) => {
            let initial = read_initial(path)?;
            if (initial.phi - plan.phi).abs() > 1e-3 {
                return Err(DemError::Initial(format!(
                    "phi: {} differs from the volume fraction {} of dem.initial {path}",
                    plan.phi, initial.phi
                )));
            }
            Some(initial)
        }
        Packing::Generated { .. } => None,
    };
    let (kn, kt) = (plan.contact.kn, plan.contact.kt);
    let setup = Setup {
        plan,
        spec_hash,
        initial,
        intervals: plan.preshear_outputs.len(),
        outputs: plan.branch_outputs.len() - 1,
        resume,
    };
    let angles = plan.theta_deg.len();
    let asked = plan.replicas.asked;
    let pilot = plan.replicas.pilot();
    let per_replica = preshear + plan.strain * angles as f64;
    let mut ensemble = Ensemble::new(angles);
    let mut progress = Progress {
        preshear: Vec::new(),
        branch: HashMap::new(),
        total: per_replica * f64::from(pilot),
    };
    // With a tolerance the pilot emits nothing: its error decides how many replicas follow.
    let live = plan.replicas.tolerance.is_none();
    round(
        &setup,
        0..pilot,
        live,
        &mut ensemble,
        &mut progress,
        observer,
    )?;
    let mut replicas = pilot;
    if let Some(tol) = plan.replicas.tolerance
        && !ensemble.stopped
    {
        let worst = ensemble.worst_relative_error(&setup, pilot as usize);
        if let Some(worst) = worst.filter(|w| *w > tol) {
            let needed = (f64::from(pilot) * (worst / tol).powi(2)).ceil();
            replicas = (needed.min(f64::from(plan.replicas.max)) as u32).max(pilot);
        }
        if replicas > pilot {
            progress.total = per_replica * f64::from(replicas);
            round(
                &setup,
                pilot..replicas,
                true,
                &mut ensemble,
                &mut progress,
                observer,
            )?;
        } else {
            ensemble.emit_ready(&setup, pilot as usize, observer)?;
        }
    }
    let presheared = ensemble.preshear_eta.len() >= replicas as usize
        && ensemble.preshear_eta[..replicas as usize]
            .iter()
            .all(|e| e.len() == setup.intervals);
    let steady = if presheared {
        ensemble.steady(replicas as usize)
    } else {
        Vec::new()
    };
    let means: Vec<f64> = steady.iter().map(|s| s.0).collect();
    let (eta12_ss, err_replicas) = mean_and_standard_error(&means);
    let err_blocks = steady
        .iter()
        .map(|s| s.1.map(|e| e * e))
        .sum::<Option<f64>>()
        .map(|v| v.sqrt() / steady.len() as f64);
    let stopped = ensemble.stopped;
    let tolerance_met = plan
        .replicas
        .tolerance
        .map(|tol| !stopped && ensemble.max_relative_error.is_some_and(|e| e <= tol));
    Ok(DemOutcome {
        eta12_ss: presheared.then_some(eta12_ss),
        eta12_ss_parts: presheared.then(|| ensemble.steady_parts(replicas as usize)),
        accuracy: DemAccuracy {
            method: "dem",
            particles: match (&setup.initial, &plan.packing) {
                (Some(c), _) => c.radii.len(),
                (None, Packing::Generated { n, .. }) => *n,
                (None, Packing::File(_)) => 0,
            },
            replicas_asked: asked,
            replicas,
            tolerance: plan.replicas.tolerance,
            tolerance_met,
            max_relative_error: ensemble.max_relative_error,
            steps: ensemble.steps,
            max_displacement: plan.numerics.disp_max,
            kn,
            kt,
            kn_auto: plan.tuning.kn,
            kt_auto: plan.tuning.kt,
            kn_final: if ensemble.kn_final > 0.0 {
                ensemble.kn_final
            } else {
                kn
            },
            kt_final: if ensemble.kt_final > 0.0 {
                ensemble.kt_final
            } else {
                kt
            },
            max_overlap: ensemble.max_overlap,
            eta12_ss_samples: steady.first().map_or(0, |s| s.2),
            eta12_ss_err_blocks: err_blocks,
            eta12_ss_err_replicas: err_replicas,
            resumed_tracks: ensemble.resumed_tracks,
        },
        stopped,
        ensemble: if presheared {
            ensemble.replica_series(replicas as usize, plan.output_every_strain)
        } else {
            crate::analysis::simulated::Ensemble::default()
        },
    })
}

/// Run replicas `range`: their preshears in parallel, then every (angle, replica) branch in
/// parallel, angle-major; emit points as they complete when `live`.
fn round(
    setup: &Setup,
    range: std::ops::Range<u32>,
    live: bool,
    ensemble: &mut Ensemble,
    progress: &mut Progress,
    observer: &mut dyn Observer,
) -> Result<(), DemError> {
    let replicas = range.end as usize;
    ensemble.grow(replicas);
    ensemble.live = live;
    progress.preshear.resize(replicas, 0.0);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());

    // Preshears.
    let todo: Vec<u32> = range.clone().collect();
    run_parallel(
        setup,
        cores,
        &todo,
        ensemble,
        progress,
        observer,
        |r, tx, stop| preshear_track_run(setup, r, tx, stop),
    )?;
    if ensemble.stopped {
        return Ok(());
    }
    // Branches, angle-major so that the first angles complete first.
    let todo: Vec<(usize, u32)> = (0..ensemble.branches.len())
        .flat_map(|a| range.clone().map(move |r| (a, r)))
        .collect();
    let sims: Vec<Option<Box<Simulation>>> = std::mem::take(&mut ensemble.preshear_sims);
    let result = run_parallel(
        setup,
        cores,
        &todo,
        ensemble,
        progress,
        observer,
        |(a, r): (usize, u32), tx, stop| {
            let pre = sims[r as usize]
                .as_deref()
                .expect("every replica of the round was presheared");
            branch_track_run(setup, pre, a, r, tx, stop)
        },
    );
    ensemble.preshear_sims = sims;
    result?;
    if live {
        ensemble.emit_ready(setup, replicas, observer)?;
    }
    Ok(())
}

/// Run `task` for every item on up to `cores` threads, handling their messages on this
/// thread (progress, checkpoints, samples, emission) until all are done.
fn run_parallel<T: Copy + Send + Sync>(
    setup: &Setup,
    cores: usize,
    items: &[T],
    ensemble: &mut Ensemble,
    progress: &mut Progress,
    observer: &mut dyn Observer,
    task: impl Fn(T, &mpsc::Sender<Msg>, &AtomicBool) + Sync,
) -> Result<(), DemError> {
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let (tx, rx) = mpsc::channel::<Msg>();
    let replicas = ensemble.preshear_eta.len();
    std::thread::scope(|scope| {
        for _ in 0..cores.min(items.len()).max(1) {
            let tx = tx.clone();
            let (next, stop, task) = (&next, &stop, &task);
            scope.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= items.len() || stop.load(Ordering::Relaxed) {
                        return;
                    }
                    task(items[i], &tx, stop);
                }
            });
        }
        drop(tx);
        for msg in rx {
            match msg {
                Msg::Preshear { replica, k, sample } => {
                    let r = replica as usize;
                    ensemble.preshear_eta[r].push(sample);
                    progress.preshear[r] = setup.preshear_strain(k);
                }
                Msg::PreshearDone {
                    replica,
                    sim,
                    resumed,
                } => {
                    ensemble.steps += sim.steps;
                    ensemble.resumed_tracks += usize::from(resumed);
                    ensemble.preshear_sims[replica as usize] = Some(sim);
                }
                Msg::Branch {
                    angle,
                    replica,
                    k,
                    sample,
                } => {
                    ensemble.branches[angle][replica as usize].push(sample);
                    progress
                        .branch
                        .insert((angle, replica), setup.branch_strain(k));
                    if ensemble.live
                        && ensemble.failure.is_none()
                        && let Err(e) = ensemble.emit_ready(setup, replicas, observer)
                    {
                        ensemble.failure = Some(e);
                    }
                }
                Msg::BranchDone {
                    steps,
                    stiffness,
                    resumed,
                } => {
                    ensemble.steps += steps;
                    ensemble.kn_final = ensemble.kn_final.max(stiffness.0);
                    ensemble.kt_final = ensemble.kt_final.max(stiffness.1);
                    ensemble.resumed_tracks += usize::from(resumed);
                }
                Msg::Overlap(o) => ensemble.max_overlap = ensemble.max_overlap.max(o),
                Msg::Checkpoint {
                    track,
                    strain,
                    data,
                } => observer.checkpoint(&track, strain, data),
                Msg::Failed(e) => {
                    ensemble.failure.get_or_insert(e);
                }
            }
            if !ensemble.stopped && observer.progress(progress.fraction()).is_break() {
                ensemble.stopped = true;
            }
            if ensemble.stopped || ensemble.failure.is_some() {
                stop.store(true, Ordering::Relaxed);
            }
        }
    });
    match ensemble.failure.take() {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// One replica's preshear (restored from its checkpoint where there is one).
fn preshear_track_run(setup: &Setup, replica: u32, tx: &mpsc::Sender<Msg>, stop: &AtomicBool) {
    let fail = |e: DemError| {
        let _ = tx.send(Msg::Failed(e));
    };
    let mut sim = match setup.simulation(replica) {
        Ok(sim) => sim,
        Err(e) => return fail(e),
    };
    let track = Track::Preshear { replica }.name();
    let mut samples: Vec<Sample> = Vec::new();
    let mut max_overlap: f64 = 0.0;
    let mut resumed = false;
    if let Some(c) = setup.restored(&track)
        && sim.restore(&c.state).is_ok()
    {
        samples = c.samples;
        max_overlap = c.max_overlap;
        resumed = true;
        for (k, s) in samples.iter().enumerate() {
            let _ = tx.send(Msg::Preshear {
                replica,
                k: k + 1,
                sample: *s,
            });
        }
        let _ = tx.send(Msg::Overlap(max_overlap));
    }
    for k in samples.len() + 1..=setup.intervals {
        if stop.load(Ordering::Relaxed) {
            return;
        }
        // No preshear (the initial state is the steady one): its stress along e1 is
        // evaluated on a copy, so that every branch starts from the state as given.
        let mut probe = (setup.plan.preshear_strain == 0.0).then(|| sim.clone());
        let target = probe.as_mut().unwrap_or(&mut sim);
        let o = match target.advance_to(setup.preshear_strain(k)) {
            Ok(o) => o,
            Err(source) => return fail(DemError::Simulation { replica, source }),
        };
        max_overlap = max_overlap.max(-o.min_gap);
        let sample = Sample::of(probe.as_ref().unwrap_or(&sim), &o, 0.0);
        samples.push(sample);
        let _ = tx.send(Msg::Overlap(-o.min_gap));
        let _ = tx.send(Msg::Preshear { replica, k, sample });
        if setup.checkpoint_due(k, k == setup.intervals)
            && let Some(m) = setup.encode(&track, &samples, max_overlap, &sim)
        {
            let _ = tx.send(m);
        }
    }
    let _ = tx.send(Msg::PreshearDone {
        replica,
        sim: Box::new(sim),
        resumed,
    });
}

/// One angle of one replica, branched from that replica's preshear state.
fn branch_track_run(
    setup: &Setup,
    pre: &Simulation,
    angle: usize,
    replica: u32,
    tx: &mpsc::Sender<Msg>,
    stop: &AtomicBool,
) {
    let theta = setup.plan.theta_deg[angle];
    let track = Track::Branch { replica, angle }.name();
    let mut branch = pre.clone();
    let start = branch.strain;
    branch.steps = 0;
    branch.set_flow_angle(theta);
    let mut samples: Vec<Sample> = Vec::new();
    let mut max_overlap: f64 = 0.0;
    let mut resumed = false;
    if let Some(c) = setup.restored(&track)
        && branch.restore(&c.state).is_ok()
    {
        samples = c.samples;
        max_overlap = c.max_overlap;
        resumed = true;
        let _ = tx.send(Msg::Overlap(max_overlap));
        for (k, sample) in samples.iter().enumerate() {
            let _ = tx.send(Msg::Branch {
                angle,
                replica,
                k,
                sample: *sample,
            });
        }
    }
    for k in samples.len()..=setup.outputs {
        if stop.load(Ordering::Relaxed) {
            return;
        }
        let o = match branch.advance_to(start + setup.branch_strain(k)) {
            Ok(o) => o,
            Err(source) => {
                let _ = tx.send(Msg::Failed(DemError::Simulation { replica, source }));
                return;
            }
        };
        max_overlap = max_overlap.max(-o.min_gap);
        let sample = Sample::of(&branch, &o, theta);
        samples.push(sample);
        let _ = tx.send(Msg::Overlap(-o.min_gap));
        let _ = tx.send(Msg::Branch {
            angle,
            replica,
            k,
            sample,
        });
        if setup.checkpoint_due(k + 1, k == setup.outputs)
            && let Some(m) = setup.encode(&track, &samples, max_overlap, &branch)
        {
            let _ = tx.send(m);
        }
    }
    let _ = tx.send(Msg::BranchDone {
        steps: branch.steps,
        stiffness: branch.stiffness(),
        resumed,
    });
}
