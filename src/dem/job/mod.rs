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
//!
//! # Layout
//! [`track`]: one track run on its own ([`run_track`]), its samples and checkpoints;
//! [`ensemble`]: the statistics over replicas and the order points are emitted in; this
//! module: the rounds of replicas, the thread pool that runs their tracks, and the outcome.

mod ensemble;
mod size;
mod track;

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

use serde::Serialize;

use super::packing::PackingError;
use super::simulation::SimulationError;
use crate::analysis::statistics::mean_and_standard_error;
use crate::job::plan::{DemPlan, Track};
use crate::series::Point;
use ensemble::{Ensemble, SteadyState};
pub use ensemble::{PreshearSeries, ViscosityParts, ensemble_point};
pub use size::{SizeComparison, SizeRun, SizeStudy};
pub use track::{
    Sample, Start, TrackContext, TrackEnd, TrackSink, checkpoint_particles, initial_summary,
    run_track,
};

/// Pairs closer than this reduced gap enter the fabric (the paper's ε_c = 0.05).
pub const FABRIC_GAP: f64 = 0.05;

/// How often the collecting thread looks at the caller's stop flag when no track speaks.
const HALT_POLL: std::time::Duration = std::time::Duration::from_millis(50);

/// How the simulation was done and how far to trust it.
#[derive(Debug, Clone, PartialEq, Serialize)]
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
    /// `dem.n: "auto"`: the sizes run, their comparisons, and which of statistical error
    /// and finite size limited the result ([`size`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub size: Option<Box<SizeStudy>>,
    /// What was not computed: angles derived by the mirror rule, preshears whose finished
    /// state was restored (the service says which came from another job).
    pub reused: crate::job::reuse::Reused,
}

impl DemAccuracy {
    /// Name the jobs that made the preshear states the service gave from its store
    /// (`made_by(replica)`); the others were the job's own checkpoints, counted in
    /// `resumed_tracks` only ([`crate::job::reuse::Reused::name_preshear_makers`]).
    pub fn name_preshear_makers(&mut self, made_by: impl Fn(u32) -> Option<String>) {
        self.reused.name_preshear_makers(made_by);
        let reused = self
            .reused
            .preshear
            .as_ref()
            .map_or(0, |p| p.replicas_reused);
        self.resumed_tracks = self.resumed_tracks.saturating_sub(reused);
    }
}

#[derive(Debug, Clone)]
pub struct DemOutcome {
    pub eta12_ss: Option<f64>,
    /// Hydrodynamic and contact parts of η12_SS.
    pub eta12_ss_parts: Option<ViscosityParts>,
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
    /// A track cannot start as asked (a checkpoint of another job, a start state of the
    /// wrong kind, an angle the job does not have).
    #[error("track {track}: {reason}")]
    Track { track: Track, reason: String },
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
    /// A replica's preshear finished here (not restored): its end state, in the checkpoint
    /// format, under the content hash of what determines it; later jobs with the same
    /// preshear may start from it (`job::reuse`). Only for states that are kept.
    fn preshear_state(&mut self, _replica: u32, _state_hash: &str, _steps: u64, _data: Vec<u8>) {}
    /// Every replica's preshear finished (again when a tolerance adds replicas): the
    /// preshear series and the η12_SS the points are normalised by.
    fn preshear(&mut self, _series: &PreshearSeries) {}
}

/// A whole job's tracks: their shared set-up, the checkpoints to resume them from, and the
/// caller's stop flag (a cancel, a shutdown).
struct Tracks<'a> {
    context: TrackContext<'a>,
    resume: &'a HashMap<String, Vec<u8>>,
    halt: &'a AtomicBool,
}

impl Tracks<'_> {
    fn plan(&self) -> &DemPlan {
        self.context.plan()
    }

    /// Run `track` from `start`, resuming from its checkpoint if one was given, sending
    /// what it gives to the collecting thread.
    fn run(&self, track: Track, start: Start, tx: &mpsc::Sender<Msg>, stop: &AtomicBool) {
        let mut sink = ChannelSink { track, tx };
        let checkpoint = self.resume.get(&track.name()).map(Vec::as_slice);
        let msg = match run_track(&self.context, track, start, checkpoint, &mut sink, stop) {
            Ok(Some(end)) => Msg::Done {
                track,
                end: Box::new(end),
            },
            Ok(None) => return,
            Err(e) => Msg::Failed(e),
        };
        let _ = tx.send(msg);
    }
}

/// Messages from the track threads to the collecting thread.
enum Msg {
    /// Output `index` of a track.
    Sample {
        track: Track,
        index: usize,
        sample: Sample,
    },
    Done {
        track: Track,
        end: Box<TrackEnd>,
    },
    Overlap(f64),
    Checkpoint {
        track: Track,
        strain: f64,
        data: Vec<u8>,
    },
    Failed(DemError),
}

/// A track's sink on a worker thread: everything goes to the collecting thread.
struct ChannelSink<'a> {
    track: Track,
    tx: &'a mpsc::Sender<Msg>,
}

impl TrackSink for ChannelSink<'_> {
    fn sample(&mut self, index: usize, sample: Sample) {
        let _ = self.tx.send(Msg::Sample {
            track: self.track,
            index,
            sample,
        });
    }

    fn overlap(&mut self, overlap: f64) {
        let _ = self.tx.send(Msg::Overlap(overlap));
    }

    fn checkpoint(&mut self, strain: f64, data: Vec<u8>) {
        let _ = self.tx.send(Msg::Checkpoint {
            track: self.track,
            strain,
            data,
        });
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
/// `spec_hash`), until `halt` is raised: then the run ends within one time step (or one
/// packing relaxation step) of every running track, as stopped.
pub fn solve(
    plan: &DemPlan,
    spec_hash: &str,
    observer: &mut dyn Observer,
    resume: &HashMap<String, Vec<u8>>,
    halt: &AtomicBool,
) -> Result<DemOutcome, DemError> {
    match plan.auto_size {
        // `dem.n: "auto"`: size after size, each one a whole run ([`size`]).
        Some(auto) => size::solve_sized(plan, auto, spec_hash, observer, resume, halt),
        None => solve_fixed(plan, spec_hash, observer, resume, halt),
    }
}

/// [`solve`] at the plan's one size.
fn solve_fixed(
    plan: &DemPlan,
    spec_hash: &str,
    observer: &mut dyn Observer,
    resume: &HashMap<String, Vec<u8>>,
    halt: &AtomicBool,
) -> Result<DemOutcome, DemError> {
    solve_in(TrackContext::new(plan, spec_hash)?, observer, resume, halt)
}

/// [`solve`] with its tracks' set-up made.
fn solve_in(
    context: TrackContext,
    observer: &mut dyn Observer,
    resume: &HashMap<String, Vec<u8>>,
    halt: &AtomicBool,
) -> Result<DemOutcome, DemError> {
    let plan = context.plan();
    let tracks = Tracks {
        context,
        resume,
        halt,
    };
    let mut ensemble = Ensemble::new(plan.theta_deg.len());
    let replicas = run_replicas(&tracks, &mut ensemble, observer)?;
    Ok(outcome(&tracks.context, &ensemble, replicas))
}

/// Strain one replica goes through: its preshear and every simulated branch.
fn strain_per_replica(plan: &DemPlan) -> f64 {
    plan.preshear_strain + plan.simulated_branch_strain()
}

/// Run the replicas the plan needs: the asked ones, or with a tolerance a silent pilot,
/// then as many more as its worst error says (emitting every point once they are in).
/// Returns how many replicas the points are over.
fn run_replicas(
    tracks: &Tracks,
    ensemble: &mut Ensemble,
    observer: &mut dyn Observer,
) -> Result<u32, DemError> {
    let plan = tracks.plan();
    let pilot = plan.replicas.pilot();
    let mut progress = Progress {
        preshear: Vec::new(),
        branch: HashMap::new(),
        total: strain_per_replica(plan) * f64::from(pilot),
    };
    // With a tolerance the pilot emits nothing: its error decides how many replicas follow.
    let live = plan.replicas.tolerance.is_none();
    round(tracks, 0..pilot, live, ensemble, &mut progress, observer)?;
    let Some(tol) = plan.replicas.tolerance else {
        return Ok(pilot);
    };
    if ensemble.stopped {
        return Ok(pilot);
    }
    let replicas = replicas_for_tolerance(plan, ensemble, tol);
    if replicas > pilot {
        progress.total = strain_per_replica(plan) * f64::from(replicas);
        round(
            tracks,
            pilot..replicas,
            true,
            ensemble,
            &mut progress,
            observer,
        )?;
    } else {
        ensemble.emit_ready(plan, pilot as usize, observer)?;
    }
    Ok(replicas)
}

/// Replicas the tolerance needs after the pilot (SE ∝ 1/√R), capped by `max_replicas`.
fn replicas_for_tolerance(plan: &DemPlan, ensemble: &Ensemble, tol: f64) -> u32 {
    let pilot = plan.replicas.pilot();
    let worst = ensemble.worst_relative_error(plan, pilot as usize);
    match worst.filter(|w| *w > tol) {
        Some(worst) => {
            let needed = (f64::from(pilot) * (worst / tol).powi(2)).ceil();
            (needed.min(f64::from(plan.replicas.max)) as u32).max(pilot)
        }
        None => pilot,
    }
}

/// η12_SS over the replicas, its errors, and how the run went.
fn outcome(context: &TrackContext, ensemble: &Ensemble, replicas: u32) -> DemOutcome {
    let plan = context.plan();
    let presheared = ensemble.presheared(plan, replicas as usize);
    let steady = if presheared {
        ensemble.steady(replicas as usize)
    } else {
        Vec::new()
    };
    let means: Vec<f64> = steady.iter().map(|s| s.mean).collect();
    let (eta12_ss, err_replicas) = mean_and_standard_error(&means);
    let stopped = ensemble.stopped;
    let tolerance_met = plan
        .replicas
        .tolerance
        .map(|tol| !stopped && ensemble.max_relative_error.is_some_and(|e| e <= tol));
    let (kn, kt) = (plan.contact.kn, plan.contact.kt);
    DemOutcome {
        eta12_ss: presheared.then_some(eta12_ss),
        eta12_ss_parts: presheared.then(|| ensemble.steady_parts(replicas as usize)),
        accuracy: DemAccuracy {
            method: "dem",
            particles: context.particles(),
            replicas_asked: plan.replicas.asked,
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
            eta12_ss_samples: steady.first().map_or(0, |s| s.samples),
            eta12_ss_err_blocks: combined_block_error(&steady),
            eta12_ss_err_replicas: err_replicas,
            resumed_tracks: ensemble.resumed_tracks,
            size: None,
            reused: reused(context, ensemble, replicas),
        },
        stopped,
        ensemble: if presheared {
            ensemble.replica_series(replicas as usize, plan.output_every_strain)
        } else {
            crate::analysis::simulated::Ensemble::default()
        },
    }
}

/// What the run did not compute: the mirror rule's angles, the preshears restored at their
/// end (from the job's own checkpoints or from a stored state: the service, which gave them,
/// tells which), and the particle·steps that saved.
fn reused(context: &TrackContext, ensemble: &Ensemble, replicas: u32) -> crate::job::reuse::Reused {
    use crate::job::reuse::{PreshearReuse, PreshearsReused, Reused};
    let plan = context.plan();
    let mut r = Reused::of_mirror(
        &plan.theta_deg,
        &plan.mirror_of,
        plan.mirror,
        replicas as usize,
    );
    // A program job's branches are programs: its derived ones are named as programs.
    if plan.programs.is_some() {
        r.mirrored_angles.clear();
        r.mirrored_programs = plan
            .mirror_of
            .iter()
            .enumerate()
            .filter_map(|(program, s)| {
                s.map(|from_program| crate::job::reuse::MirroredProgram {
                    program,
                    from_program,
                })
            })
            .collect();
    }
    let particles = context.particles() as u64;
    let states: Vec<PreshearReuse> = (0..replicas)
        .map(|replica| {
            let restored = ensemble.preshear_restored.get(replica as usize).copied();
            let steps = restored.flatten().unwrap_or(0);
            PreshearReuse {
                replica,
                state_hash: plan.preshear_state_hash(replica),
                reused: restored.flatten().is_some(),
                made_by_job: None,
                particle_steps: particles * steps,
            }
        })
        .collect();
    let replicas_reused = states.iter().filter(|s| s.reused).count();
    r.preshear = Some(PreshearsReused {
        reused: !states.is_empty() && replicas_reused == states.len(),
        replicas_reused,
        states,
    });
    r.particle_steps_saved_by_mirror = particles * ensemble.derived_steps;
    r.particle_steps_saved_by_preshear = r
        .preshear
        .as_ref()
        .map_or(0, |p| p.states.iter().map(|s| s.particle_steps).sum());
    r.particle_steps_saved = r.particle_steps_saved_by_mirror + r.particle_steps_saved_by_preshear;
    r
}

/// Standard error of the mean η12_SS from the replicas' block errors.
fn combined_block_error(steady: &[SteadyState]) -> Option<f64> {
    steady
        .iter()
        .map(|s| s.block_error.map(|e| e * e))
        .sum::<Option<f64>>()
        .map(|v| v.sqrt() / steady.len() as f64)
}

/// Run replicas `range`: their preshears in parallel, then every (angle, replica) branch in
/// parallel, angle-major; emit points as they complete when `live`.
fn round(
    tracks: &Tracks,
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

    let preshears: Vec<Track> = range
        .clone()
        .map(|replica| Track::Preshear { replica })
        .collect();
    run_parallel(
        tracks,
        cores,
        &preshears,
        ensemble,
        progress,
        observer,
        |track, tx, stop| tracks.run(track, Start::Packing, tx, stop),
    )?;
    if ensemble.stopped {
        return Ok(());
    }
    // Branches of the simulated angles (a mirrored angle's samples are its source's,
    // mirrored, as they come), angle-major so that the first angles complete first.
    let branches: Vec<Track> = tracks
        .plan()
        .simulated_angles()
        .flat_map(|angle| {
            range
                .clone()
                .map(move |replica| Track::Branch { replica, angle })
        })
        .collect();
    let states = std::mem::take(&mut ensemble.preshear_states);
    let result = run_parallel(
        tracks,
        cores,
        &branches,
        ensemble,
        progress,
        observer,
        |track, tx, stop| {
            let pre = states[track.replica() as usize]
                .as_deref()
                .expect("every replica of the round was presheared");
            tracks.run(track, Start::Presheared(pre), tx, stop)
        },
    );
    ensemble.preshear_states = states;
    result?;
    if live {
        ensemble.emit_ready(tracks.plan(), replicas, observer)?;
    }
    Ok(())
}

/// Run `task` for every track on up to `cores` threads, handling their messages on this
/// thread (progress, checkpoints, samples, emission) until all are done.
fn run_parallel(
    tracks: &Tracks,
    cores: usize,
    items: &[Track],
    ensemble: &mut Ensemble,
    progress: &mut Progress,
    observer: &mut dyn Observer,
    task: impl Fn(Track, &mpsc::Sender<Msg>, &AtomicBool) + Sync,
) -> Result<(), DemError> {
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let (tx, rx) = mpsc::channel::<Msg>();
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
        loop {
            // Tracks send nothing while a packing relaxes or between outputs: the caller's
            // flag is looked at every HALT_POLL too.
            match rx.recv_timeout(HALT_POLL) {
                Ok(msg) => {
                    collect(tracks, msg, ensemble, progress, observer);
                    if !ensemble.stopped && observer.progress(progress.fraction()).is_break() {
                        ensemble.stopped = true;
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            }
            if tracks.halt.load(Ordering::Relaxed) {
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

/// Take one message of a track thread into the ensemble (emitting points that are ready).
fn collect(
    tracks: &Tracks,
    msg: Msg,
    ensemble: &mut Ensemble,
    progress: &mut Progress,
    observer: &mut dyn Observer,
) {
    let plan = tracks.plan();
    match msg {
        Msg::Sample {
            track: Track::Preshear { replica },
            index,
            sample,
        } => {
            let r = replica as usize;
            ensemble.preshear_samples[r].push(sample);
            progress.preshear[r] = plan.preshear_outputs[index];
            // Every replica's preshear done: η12_SS is known from here on.
            let replicas = ensemble.preshear_samples.len();
            if ensemble.announced_preshear != replicas && ensemble.presheared(plan, replicas) {
                ensemble.announced_preshear = replicas;
                observer.preshear(&ensemble.preshear_series(plan, replicas));
            }
        }
        Msg::Sample {
            track: Track::Branch { replica, angle },
            index,
            sample,
        } => {
            ensemble.branches[angle][replica as usize].push(sample);
            for (derived, source) in plan.mirror_of.iter().enumerate() {
                if *source == Some(angle) {
                    ensemble.branches[derived][replica as usize].push(sample.mirrored());
                }
            }
            progress
                .branch
                .insert((angle, replica), plan.outputs_of(angle)[index]);
            let replicas = ensemble.preshear_samples.len();
            if ensemble.live
                && ensemble.failure.is_none()
                && let Err(e) = ensemble.emit_ready(plan, replicas, observer)
            {
                ensemble.failure = Some(e);
            }
        }
        Msg::Done { track, end } => {
            ensemble.steps += end.state.steps;
            ensemble.resumed_tracks += usize::from(end.resumed);
            match track {
                Track::Preshear { replica } => {
                    let r = replica as usize;
                    if ensemble.preshear_restored.len() <= r {
                        ensemble.preshear_restored.resize(r + 1, None);
                    }
                    ensemble.preshear_restored[r] = end.restored_at_end.then_some(end.state.steps);
                    if let (Some(data), Some(hash)) =
                        (end.checkpoint, plan.preshear_state_hash(replica))
                    {
                        observer.preshear_state(replica, &hash, end.state.steps, data);
                    }
                    ensemble.preshear_states[r] = Some(Box::new(end.state));
                }
                Track::Branch { angle, .. } => {
                    let mirrors = plan.mirror_of.iter().filter(|s| **s == Some(angle)).count();
                    ensemble.derived_steps += end.state.steps * mirrors as u64;
                    let k = end.state.stiffness();
                    ensemble.kn_final = ensemble.kn_final.max(k.kn);
                    ensemble.kt_final = ensemble.kt_final.max(k.kt);
                }
            }
        }
        Msg::Overlap(o) => ensemble.max_overlap = ensemble.max_overlap.max(o),
        Msg::Checkpoint {
            track,
            strain,
            data,
        } => observer.checkpoint(&track.name(), strain, data),
        Msg::Failed(e) => {
            ensemble.failure.get_or_insert(e);
        }
    }
}

#[cfg(test)]
mod mirror {
    //! The mirror rule on a simulation: a derived −θ is the mirrored packing's −θ run.
    use super::*;

    /// Keeps every point, by angle.
    struct Keep(Vec<Vec<Point>>);

    impl Observer for Keep {
        fn point(&mut self, angle: usize, p: Point) -> ControlFlow<()> {
            self.0[angle].push(p);
            ControlFlow::Continue(())
        }
        fn progress(&mut self, _fraction: f64) -> ControlFlow<()> {
            ControlFlow::Continue(())
        }
    }

    fn plan(theta: &[f64], mirror: bool) -> DemPlan {
        let spec = serde_json::json!({"kind": "dem", "phi": 0.4,
            "protocol": {"preshear": {"strain": 0.03}, "theta_deg": theta, "strain": 0.03,
                         "mirror": mirror},
            "dem": {"n": 80, "seed": 3, "replicas": 2}});
        let mut plan = crate::job::from_value(spec)
            .unwrap()
            .plan()
            .dem()
            .unwrap()
            .clone();
        // The particles in their given order: a mirrored packing sorts into another order,
        // and the two runs would then agree to the solver's tolerance (6e-8 here) rather
        // than to rounding, which is what these tests check the rule against.
        plan.numerics.particle_order = crate::dem::simulation::ParticleOrder::Given;
        plan
    }

    fn run(plan: &DemPlan, mirrored_packing: bool) -> (Vec<Vec<Point>>, DemOutcome) {
        let mut context = TrackContext::new(plan, "test").unwrap();
        context.mirrored_packing = mirrored_packing;
        let mut keep = Keep(vec![Vec::new(); plan.theta_deg.len()]);
        let outcome =
            solve_in(context, &mut keep, &HashMap::new(), &AtomicBool::new(false)).unwrap();
        (keep.0, outcome)
    }

    #[test]
    fn a_derived_minus_90_is_the_mirrored_replicas_run() {
        // ±90 with the mirror rule: one branch per replica simulated, −90 derived.
        let (derived, outcome) = run(&plan(&[90.0, -90.0], true), false);
        let reused = &outcome.accuracy.reused;
        assert_eq!((reused.tracks_simulated, reused.tracks_derived), (2, 2));
        assert!(reused.particle_steps_saved_by_mirror > 0);
        // The same job without the rule: +90 is the same simulation bit for bit.
        let (full, _) = run(&plan(&[90.0, -90.0], false), false);
        assert_eq!(derived[0], full[0]);
        // The mirrored packings run at −90 (a full computation of the derived sample): its
        // series is the derived one. The engine's mirror symmetry holds to rounding only
        // (cell lists and sums visit pairs in another order; 3e-15 here), so compare to 1e-12 of the
        // scale; η32 is large after a 90° turn, so its sign flip is tested too.
        let (mirrored, _) = run(&plan(&[-90.0], false), true);
        assert_eq!(derived[1].len(), mirrored[0].len());
        let scale = derived[1].iter().map(|p| p.eta12.abs()).fold(0.0, f64::max);
        for (d, m) in derived[1].iter().zip(&mirrored[0]) {
            assert_eq!(
                (d.theta_deg, d.strain, d.seq),
                (m.theta_deg, m.strain, m.seq)
            );
            let pairs = [
                (d.eta12, m.eta12),
                (d.eta32, m.eta32),
                (d.eta12_h, m.eta12_h),
                (d.eta32_c, m.eta32_c),
                (d.eta12_err.unwrap(), m.eta12_err.unwrap()),
                (d.eta32_err.unwrap(), m.eta32_err.unwrap()),
            ];
            for (a, b) in pairs {
                assert!((a - b).abs() <= 1e-12 * scale, "{a} vs {b} at {}", d.strain);
            }
            for c in 0..6 {
                assert!(
                    (d.fabric[c] - m.fabric[c]).abs() <= 1e-12,
                    "a[{c}] at {}",
                    d.strain
                );
            }
        }
        let p = derived[1].last().unwrap();
        assert!(
            p.eta32.abs() > 1e-3 * scale,
            "a 90° turn makes an orthogonal stress"
        );
        // And it is another sample than the original packings' own −90 run.
        assert_ne!(derived[1], full[1]);
    }

    fn program_plan(programs: serde_json::Value) -> DemPlan {
        let spec = serde_json::json!({"kind": "dem", "phi": 0.4,
            "protocol": {"preshear": {"strain": 0.03}, "programs": programs},
            "dem": {"n": 80, "seed": 3, "replicas": 2}});
        let mut plan = crate::job::from_value(spec)
            .unwrap()
            .plan()
            .dem()
            .unwrap()
            .clone();
        // As in `plan`: the given particle order, for a comparison to rounding.
        plan.numerics.particle_order = crate::dem::simulation::ParticleOrder::Given;
        plan
    }

    #[test]
    fn a_derived_mirrored_program_is_the_mirrored_replicas_run_under_force_control() {
        // A turn, then force control: the mirror image negates every direction, the solved
        // ψ included. The derived program is what the mirrored packings give when they run
        // the mirrored program (force control's three solves and its 2 × 2 solve included).
        let program = |s: f64| {
            serde_json::json!({"segments": [
                {"turn": {"from_deg": s * 20.0, "to_deg": s * 80.0, "strain": 0.02}},
                {"force": {"direction_deg": s * 140.0, "strain": 0.02}}]})
        };
        let (derived, outcome) = run(
            &program_plan(serde_json::json!([program(1.0), program(-1.0)])),
            false,
        );
        assert_eq!(outcome.accuracy.reused.mirrored_programs.len(), 1);
        let (mirrored, _) = run(&program_plan(serde_json::json!([program(-1.0)])), true);
        assert_eq!(derived[1].len(), mirrored[0].len());
        let scale = derived[1].iter().map(|p| p.eta12.abs()).fold(0.0, f64::max);
        for (d, m) in derived[1].iter().zip(&mirrored[0]) {
            let (da, ma) = (d.program.unwrap(), m.program.unwrap());
            assert_eq!(
                (da.segment, da.segment_strain),
                (ma.segment, ma.segment_strain)
            );
            let (dpsi, mpsi) = (da.direction_deg.unwrap(), ma.direction_deg.unwrap());
            assert!(
                (dpsi - mpsi).abs() < 1e-9,
                "ψ {dpsi} vs {mpsi} at {}",
                d.strain
            );
            for (a, b) in [
                (d.eta12, m.eta12),
                (d.eta32, m.eta32),
                (d.eta12_c, m.eta12_c),
            ] {
                assert!((a - b).abs() <= 1e-9 * scale, "{a} vs {b} at {}", d.strain);
            }
        }
        // Under force control along 140° after a turn to 80°, the plate does not move
        // along the force: ψ ≠ d.
        let last = derived[0].last().unwrap().program.unwrap();
        assert!((last.direction_deg.unwrap() - 140.0).abs() > 1e-6);
    }
}
