//! One track of a DEM job, run on its own: a replica's preshear from its packing, or one
//! angle's branch from that replica's preshear state ([`Track`]).
//!
//! [`run_track`] is the one loop every track goes through, whoever runs it (the job's
//! thread pool in [`super::solve`], or an executor running a single track elsewhere): it
//! takes the job's shared set-up ([`TrackContext`], built once from the plan), the track,
//! where it starts ([`Start`]), the track's own latest checkpoint if there is one, a
//! [`TrackSink`] and a stop flag. It hands every output sample and every checkpoint to the
//! sink and returns the end state ([`TrackEnd`]), from which a preshear's branches start.
//!
//! A checkpoint holds the track's whole dynamic state and its samples so far, so a track
//! restored from one produces the same samples, bit for bit, as one that never stopped.

use std::sync::atomic::{AtomicBool, Ordering};

use serde::{Deserialize, Serialize};

use super::{DemError, FABRIC_GAP};
use crate::dem::lees_edwards::LeesEdwardsBox;
use crate::dem::lfdem::RestartContact;
use crate::dem::packing::{PackingError, generate_until};
use crate::dem::simulation::{
    FlowControl, Observation, RestartError, Simulation, SimulationError, SimulationState,
    SimulationStateV4, Turning,
};
use crate::job::plan::{DemPlan, DemProgram, Packing, Track};
use crate::job::program::Segment;
use crate::model::tensor::{shear_frame_deg, sym_to_vec6};

/// Version of the checkpoint encoding; a checkpoint of another version is not used, except
/// one of version 4 ([`TrackCheckpointV4`]) and a preshear's of version 3 (a stored
/// preshear state: [`TrackCheckpointV3`]).
/// 3: the simulation state holds the corrector's extrapolation (`warm_change`).
/// 4: every sample holds the flow's direction (flow programs, force control).
/// 5: the simulation state holds the particles' order in memory (`order`).
const CHECKPOINT_FORMAT: u32 = 5;

/// What one replica gives at one output: the viscosities, their hydrodynamic and contact
/// parts, ξ and the fabric, in the shear frame of the track's flow.
///
/// The field order is the checkpoint encoding's (14 f64 in a row); do not reorder.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub eta12: f64,
    pub eta32: f64,
    pub eta12_h: f64,
    pub eta12_c: f64,
    pub eta32_h: f64,
    pub eta32_c: f64,
    /// The fabric along the compressional axis (e1 − e2)/√2, as in the GW model.
    pub xi: f64,
    /// Fabric components (11, 22, 33, 12, 13, 23).
    pub fabric: [f64; 6],
    /// The direction ψ of the flow, degrees: the angle of a θ branch (0 in a preshear), the
    /// program's direction in a program, the solved one under force control.
    pub direction_deg: f64,
}

/// A sample of a version-3 checkpoint (no direction).
#[derive(Debug, Clone, Copy, Deserialize)]
struct SampleV3 {
    eta12: f64,
    eta32: f64,
    eta12_h: f64,
    eta12_c: f64,
    eta32_h: f64,
    eta32_c: f64,
    xi: f64,
    fabric: [f64; 6],
}

impl Sample {
    /// The sample of the mirrored packing's run at −θ at the same output, from this one of
    /// the run at θ (`job::reuse`): η32 and its parts and the fabric's 13 and 23 components
    /// change sign.
    pub fn mirrored(&self) -> Sample {
        use crate::job::reuse::flip;
        let mut m = *self;
        m.eta32 = flip(self.eta32);
        m.eta32_h = flip(self.eta32_h);
        m.eta32_c = flip(self.eta32_c);
        m.fabric[4] = flip(self.fabric[4]);
        m.fabric[5] = flip(self.fabric[5]);
        m.direction_deg = flip(self.direction_deg);
        m
    }

    fn of(sim: &Simulation, o: &Observation, theta_deg: f64) -> Sample {
        let (fabric, _) = sim.fabric(FABRIC_GAP);
        let q = shear_frame_deg(theta_deg);
        let a = q * fabric * q.transpose();
        let xi = 0.5 * (a[(0, 0)] + a[(1, 1)] - 2.0 * a[(0, 1)]);
        let f = sym_to_vec6(&a);
        Sample {
            eta12: o.eta12,
            eta32: o.eta32,
            eta12_h: o.eta12_h,
            eta12_c: o.eta12_c,
            eta32_h: o.eta32_h,
            eta32_c: o.eta32_c,
            xi,
            fabric: [f[0], f[1], f[2], f[3], f[4], f[5]],
            direction_deg: theta_deg,
        }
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
    /// Force control's last solutions ([`Simulation::force_warm_start`]).
    force_warm: Option<Vec<Vec<[f64; 6]>>>,
}

/// A version-4 checkpoint: its state lists the particles in their given order.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct TrackCheckpointV4 {
    format: u32,
    spec_hash: String,
    track: String,
    samples: Vec<Sample>,
    max_overlap: f64,
    state: SimulationStateV4,
    force_warm: Option<Vec<Vec<[f64; 6]>>>,
}

/// A version-3 checkpoint: what the preshear states stored before version 4 are. Its
/// samples are a preshear's, along 0°.
#[derive(Debug, Clone, Deserialize)]
struct TrackCheckpointV3 {
    format: u32,
    spec_hash: String,
    track: String,
    samples: Vec<SampleV3>,
    max_overlap: f64,
    state: SimulationStateV4,
}

impl TrackCheckpoint {
    /// Decode a checkpoint of the current format, of version 4, or a version-3 preshear's.
    fn decode(bytes: &[u8]) -> Option<TrackCheckpoint> {
        if let Ok(c) = postcard::from_bytes::<TrackCheckpoint>(bytes)
            && c.format == CHECKPOINT_FORMAT
        {
            return Some(c);
        }
        if let Ok(c) = postcard::from_bytes::<TrackCheckpointV4>(bytes)
            && c.format == 4
        {
            return Some(TrackCheckpoint {
                format: CHECKPOINT_FORMAT,
                spec_hash: c.spec_hash,
                track: c.track,
                samples: c.samples,
                max_overlap: c.max_overlap,
                state: c.state.into(),
                force_warm: c.force_warm,
            });
        }
        let c: TrackCheckpointV3 = postcard::from_bytes(bytes).ok()?;
        (c.format == 3 && c.track.ends_with("/preshear")).then(|| TrackCheckpoint {
            format: CHECKPOINT_FORMAT,
            spec_hash: c.spec_hash,
            track: c.track,
            samples: c
                .samples
                .iter()
                .map(|s| Sample {
                    eta12: s.eta12,
                    eta32: s.eta32,
                    eta12_h: s.eta12_h,
                    eta12_c: s.eta12_c,
                    eta32_h: s.eta32_h,
                    eta32_c: s.eta32_c,
                    xi: s.xi,
                    fabric: s.fabric,
                    direction_deg: 0.0,
                })
                .collect(),
            max_overlap: c.max_overlap,
            state: c.state.into(),
            force_warm: None,
        })
    }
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
/// With `sha256`, the contents must have that SHA-256 (`dem.initial_sha256`, pinned at
/// submission): a file changed since is refused, never simulated under the job's hash.
fn read_initial(path: &str, sha256: Option<&str>) -> Result<Initial, DemError> {
    // A server has checked the file against its initial-states directory and pointed the
    // plan at it; either way the read is bounded and of a regular file only.
    let bytes = crate::dem::initial::InitialStates::working_directory()
        .read(path)
        .map_err(|e| DemError::Initial(format!("dem.initial: {e}")))?;
    if let Some(expected) = sha256 {
        let found = crate::dem::initial::sha256(&bytes);
        if found != expected {
            return Err(DemError::Initial(format!(
                "dem.initial: {path} changed since the job was submitted: its contents have \
                 sha-256 {found}, the job's dem.initial_sha256 is {expected}"
            )));
        }
    }
    parse_initial(path, &bytes)
}

/// The particle count and volume fraction of a `dem.initial` file's contents (what a
/// server checks and estimates at submission).
pub fn initial_summary(path: &str, bytes: &[u8]) -> Result<(usize, f64), DemError> {
    let c = parse_initial(path, bytes)?;
    Ok((c.radii.len(), c.phi))
}

fn parse_initial(path: &str, bytes: &[u8]) -> Result<Initial, DemError> {
    let failed = |e: &dyn std::fmt::Display| DemError::Initial(format!("dem.initial: {path}: {e}"));
    if bytes.first() == Some(&b'#') {
        let text = std::str::from_utf8(bytes).map_err(|e| failed(&e))?;
        let c = crate::dem::lfdem::parse(text).map_err(|e| failed(&e))?;
        Ok(Initial {
            radii: c.radii,
            positions: c.positions,
            cell: c.cell,
            contacts: Vec::new(),
            phi: c.phi,
        })
    } else {
        let state = crate::dem::lfdem::parse_binary(bytes).map_err(|e| failed(&e))?;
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

/// What every track of one job shares: the plan, the job's content hash (a checkpoint of
/// another job is never used) and the initial state file, read once.
pub struct TrackContext<'a> {
    plan: &'a DemPlan,
    spec_hash: &'a str,
    initial: Option<Initial>,
    /// Generate every replica's packing mirrored through the flow–gradient plane (z → −z):
    /// the sample the mirror rule's derived angles belong to (tests compare against it).
    pub(super) mirrored_packing: bool,
}

impl<'a> TrackContext<'a> {
    /// Read the plan's initial state file, if it has one, and check its volume fraction.
    pub fn new(plan: &'a DemPlan, spec_hash: &'a str) -> Result<TrackContext<'a>, DemError> {
        let initial = match &plan.packing {
            Packing::File(path) => {
                let initial = read_initial(path, plan.initial_sha256.as_deref())?;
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
        Ok(TrackContext {
            plan,
            spec_hash,
            initial,
            mirrored_packing: false,
        })
    }

    pub fn plan(&self) -> &'a DemPlan {
        self.plan
    }

    /// Particles per replica.
    pub fn particles(&self) -> usize {
        match (&self.initial, &self.plan.packing) {
            (Some(c), _) => c.radii.len(),
            (None, Packing::Generated { n, .. }) => *n,
            (None, Packing::File(_)) => 0,
        }
    }

    /// Outputs of `track`: the preshear's (at strains 1..=intervals) or a branch's (at
    /// strains 0..=outputs after the rotation).
    pub fn outputs(&self, track: Track) -> usize {
        match track {
            Track::Preshear { .. } => self.plan.preshear_outputs.len(),
            Track::Branch { angle, .. } => self.plan.outputs_of(angle).len(),
        }
    }

    /// Strain of `track`'s output `index`: total strain for a preshear, strain after the
    /// rotation for a branch.
    pub fn output_strain(&self, track: Track, index: usize) -> f64 {
        match track {
            Track::Preshear { .. } => self.plan.preshear_outputs[index],
            Track::Branch { angle, .. } => self.plan.outputs_of(angle)[index],
        }
    }

    /// A replica's starting state: its packing (generated from seed + replica, or the
    /// initial file), stiffness tuning switched on as the plan says.
    fn packing(&self, replica: u32, stop: &AtomicBool) -> Result<Simulation, DemError> {
        let plan = self.plan;
        let simulation_failed = |source| DemError::Simulation { replica, source };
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
                RestartError::Simulation(source) => simulation_failed(source),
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
                let mut p = generate_until(
                    n,
                    size_ratio,
                    plan.phi,
                    seed.wrapping_add(u64::from(replica)),
                    stop,
                )?;
                if self.mirrored_packing {
                    let side = p.cell.lengths.z;
                    for x in &mut p.positions {
                        *x = p
                            .cell
                            .wrap_position(&nalgebra::Vector3::new(x.x, x.y, side - x.z))
                            .0;
                    }
                }
                Simulation::new(
                    p.radii,
                    p.positions,
                    p.cell,
                    plan.hydrodynamics,
                    plan.contact,
                    plan.numerics,
                )
                .map_err(simulation_failed)?
            }
        };
        sim.tune_stiffness(plan.tuning.kn, plan.tuning.kt);
        Ok(sim)
    }

    /// The end state of a replica's preshear, from that preshear's last checkpoint (what a
    /// branch run on its own starts from).
    pub fn presheared(&self, replica: u32, checkpoint: &[u8]) -> Result<Simulation, DemError> {
        let track = Track::Preshear { replica };
        let refused = |reason: String| DemError::Track { track, reason };
        let c = self
            .restored(track, checkpoint)
            .ok_or_else(|| refused("the checkpoint is not one of this job and track".into()))?;
        if c.samples.len() != self.outputs(track) {
            return Err(refused(format!(
                "the preshear is not finished ({} of {} outputs)",
                c.samples.len(),
                self.outputs(track)
            )));
        }
        let mut sim = self.packing(replica, &AtomicBool::new(false))?;
        sim.restore(&c.state).map_err(refused)?;
        Ok(sim)
    }

    /// A finished preshear's checkpoint (a stored state, `job::reuse`) read without running
    /// anything: its samples and time steps, if it is the end of replica `replica`'s
    /// preshear of this job (same key, every output there); `None` otherwise.
    pub fn finished_preshear(&self, replica: u32, checkpoint: &[u8]) -> Option<(Vec<Sample>, u64)> {
        let track = Track::Preshear { replica };
        let c = self.restored(track, checkpoint)?;
        (c.samples.len() == self.outputs(track)).then_some((c.samples, c.state.steps))
    }

    /// What a checkpoint of `track` is keyed by: a preshear's by the content hash of what
    /// determines its state (so that a later job with the same preshear may start from it,
    /// `job::reuse`), a branch's (and a preshear's whose state is not kept) by the job's.
    fn key(&self, track: Track) -> String {
        let key = match track {
            Track::Preshear { replica } => self
                .plan
                .preshear_state_hash(replica)
                .unwrap_or_else(|| self.spec_hash.to_string()),
            Track::Branch { .. } => self.spec_hash.to_string(),
        };
        if self.mirrored_packing {
            format!("{key}/mirrored")
        } else {
            key
        }
    }

    /// The checkpoint `bytes` of `track`, if it decodes and belongs to this job and track
    /// (a preshear's: to this preshear, whichever job and replica index made it).
    fn restored(&self, track: Track, bytes: &[u8]) -> Option<TrackCheckpoint> {
        let c = TrackCheckpoint::decode(bytes)?;
        let same_track = match track {
            Track::Preshear { .. } => c.track.ends_with("/preshear"),
            Track::Branch { .. } => c.track == track.name(),
        };
        (c.spec_hash == self.key(track) && same_track).then_some(c)
    }

    fn encode(
        &self,
        track: Track,
        samples: &[Sample],
        max_overlap: f64,
        sim: &Simulation,
    ) -> Option<Vec<u8>> {
        let c = TrackCheckpoint {
            format: CHECKPOINT_FORMAT,
            spec_hash: self.key(track),
            track: track.name(),
            samples: samples.to_vec(),
            max_overlap,
            state: sim.state(),
            force_warm: sim.force_warm_start(),
        };
        // A state that cannot be encoded is simply not checkpointed (the run goes on).
        postcard::to_allocvec(&c).ok()
    }

    /// Checkpoint after `outputs_done` outputs (every `checkpoint_outputs`, and at the end).
    fn checkpoint_due(&self, outputs_done: usize, last: bool) -> bool {
        last || outputs_done.is_multiple_of(self.plan.checkpoint_outputs)
    }
}

/// Particles per replica of a track checkpoint's state, if `bytes` is one.
pub fn checkpoint_particles(bytes: &[u8]) -> Option<usize> {
    TrackCheckpoint::decode(bytes).map(|c| c.state.particles)
}

/// Where a track starts (before its own checkpoint, if it has one, is restored).
pub enum Start<'s> {
    /// A preshear: from its replica's packing.
    Packing,
    /// A branch: from its replica's presheared state (the preshear's [`TrackEnd::state`],
    /// or [`TrackContext::presheared`] from that preshear's checkpoint).
    Presheared(&'s Simulation),
}

/// Who listens to one track.
pub trait TrackSink {
    /// The track's output `index` (0-based; see [`TrackContext::output_strain`]), in order.
    /// A restored track first gives again every sample its checkpoint holds.
    fn sample(&mut self, index: usize, sample: Sample);
    /// Overlap (−min reduced gap) at an output, or the largest one of a restored checkpoint.
    fn overlap(&mut self, overlap: f64);
    /// The track's latest checkpoint (replaces its previous one), at strain `strain` of
    /// the simulation.
    fn checkpoint(&mut self, strain: f64, data: Vec<u8>);
}

/// How a track ended.
#[derive(Debug, Clone)]
pub struct TrackEnd {
    /// The simulation at the track's last output: a preshear's branches start here. Its
    /// `steps` are the track's own time steps (a branch counts from its rotation).
    pub state: Simulation,
    /// The track went on from its checkpoint rather than from its start.
    pub resumed: bool,
    /// Its checkpoint was already at its end: no step of it was computed here.
    pub restored_at_end: bool,
    /// A preshear's last checkpoint (its end state), when it was computed here.
    pub checkpoint: Option<Vec<u8>>,
    /// Largest overlap over the track's outputs.
    pub max_overlap: f64,
}

/// Run one track to its end, or until `stop` is set (then `Ok(None)`; its checkpoints so
/// far have gone to the sink). The flag is looked at inside the long phases too (every
/// relaxation step of the packing, every time step), so a stop acts within one step
/// whatever the size of the system. `checkpoint` is the track's own latest one, if any: it is
/// used when it belongs to this job and track and restores onto the start state, and
/// ignored otherwise (the track then runs from its start).
pub fn run_track(
    context: &TrackContext,
    track: Track,
    start: Start,
    checkpoint: Option<&[u8]>,
    sink: &mut dyn TrackSink,
    stop: &AtomicBool,
) -> Result<Option<TrackEnd>, DemError> {
    let replica = track.replica();
    let (mut sim, theta_deg, origin) = match start_state(context, track, start, stop) {
        Err(e) if e.is_stop() => return Ok(None),
        started => started?,
    };
    // A program's branch: its segments' controls, set as its outputs enter each segment.
    let mut program = match track {
        Track::Branch { angle, .. } => context
            .plan
            .programs
            .as_ref()
            .map(|ps| ProgramDriver::new(&ps[angle], &sim, origin))
            .transpose()
            .map_err(|source| DemError::Simulation { replica, source })?,
        Track::Preshear { .. } => None,
    };
    let mut samples: Vec<Sample> = Vec::new();
    let mut max_overlap: f64 = 0.0;
    let mut resumed = false;
    // Force control's solutions at the checkpoint, given back once its segment's control is
    // set again (only inside the segment they belong to).
    let mut force_warm = None;
    if let Some(c) = checkpoint.and_then(|bytes| context.restored(track, bytes))
        && sim.restore(&c.state).is_ok()
    {
        force_warm = c.force_warm;
        samples = c.samples;
        max_overlap = c.max_overlap;
        resumed = true;
        sink.overlap(max_overlap);
        for (index, sample) in samples.iter().enumerate() {
            sink.sample(index, *sample);
        }
    }
    // No preshear (the initial state is the steady one): its stress along e1 is evaluated
    // on a copy, so that every branch starts from the state as given.
    let probe_only = matches!(track, Track::Preshear { .. }) && context.plan.preshear_strain == 0.0;
    let outputs = context.outputs(track);
    let restored_at_end = resumed && samples.len() == outputs;
    let mut last_checkpoint = None;
    for index in samples.len()..outputs {
        if stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        let target = origin + context.output_strain(track, index);
        if let Some(p) = &mut program {
            p.enter(index, &mut sim)
                .map_err(|reason| DemError::Track { track, reason })?;
            if let Some(w) = force_warm.take()
                && index > 0
                && p.program.at[index - 1].0 == p.program.at[index].0
            {
                sim.set_force_warm_start(Some(&w));
            }
        }
        let advanced = if probe_only {
            let mut probe = sim.clone();
            advance(&mut probe, target, replica, stop)
                .map(|o| (o, Sample::of(&probe, &o, theta_deg)))
        } else if program.is_some() {
            // Force control solves ψ at the output itself: the frame is the one it found.
            advance(&mut sim, target, replica, stop)
                .map(|o| (o, Sample::of(&sim, &o, sim.direction_deg())))
        } else {
            advance(&mut sim, target, replica, stop).map(|o| (o, Sample::of(&sim, &o, theta_deg)))
        };
        let (o, sample) = match advanced {
            Err(e) if e.is_stop() => return Ok(None),
            advanced => advanced?,
        };
        max_overlap = max_overlap.max(-o.min_gap);
        samples.push(sample);
        sink.overlap(-o.min_gap);
        sink.sample(index, sample);
        if context.checkpoint_due(index + 1, index + 1 == outputs)
            && let Some(data) = context.encode(track, &samples, max_overlap, &sim)
        {
            // A preshear's end state is what later jobs may start from (job::reuse).
            if index + 1 == outputs && matches!(track, Track::Preshear { .. }) {
                last_checkpoint = Some(data.clone());
            }
            sink.checkpoint(sim.strain, data);
        }
    }
    Ok(Some(TrackEnd {
        state: sim,
        resumed,
        restored_at_end,
        checkpoint: last_checkpoint,
        max_overlap,
    }))
}

/// The simulation a track starts with, the flow angle its samples are taken in, and the
/// strain its output strains count from (0 for a preshear, the rotation's for a branch).
fn start_state(
    context: &TrackContext,
    track: Track,
    start: Start,
    stop: &AtomicBool,
) -> Result<(Simulation, f64, f64), DemError> {
    match (track, start) {
        (Track::Preshear { replica }, Start::Packing) => {
            Ok((context.packing(replica, stop)?, 0.0, 0.0))
        }
        (Track::Branch { angle, .. }, Start::Presheared(pre)) => {
            let theta_deg = *context
                .plan
                .theta_deg
                .get(angle)
                .ok_or_else(|| DemError::Track {
                    track,
                    reason: format!("the job has {} angles", context.plan.theta_deg.len()),
                })?;
            let mut branch = pre.clone();
            let origin = branch.strain;
            branch.steps = 0;
            branch.set_flow_angle(theta_deg);
            Ok((branch, theta_deg, origin))
        }
        (Track::Preshear { .. }, Start::Presheared(_)) => Err(DemError::Track {
            track,
            reason: "a preshear starts from its packing, not from a presheared state".into(),
        }),
        (Track::Branch { .. }, Start::Packing) => Err(DemError::Track {
            track,
            reason: "a branch starts from its replica's presheared state".into(),
        }),
    }
}

/// A program branch's segments as simulation controls ([`FlowControl`]): each set when the
/// branch's outputs enter its segment (or, for a track restored from a checkpoint, the
/// segment its next output lies in: the control of a segment is a function of the segment
/// and the program's origin only, so a restored track goes on with the same bits).
struct ProgramDriver<'p> {
    program: &'p DemProgram,
    /// Simulation strain where the program starts.
    origin: f64,
    /// The traction a force segment holds: its size is the presheared state's (the plate is
    /// pushed as hard as the preshear needed).
    force_magnitude: f64,
    /// The segment whose control is set (`None` before the first output).
    segment: Option<usize>,
}

impl<'p> ProgramDriver<'p> {
    fn new(
        program: &'p DemProgram,
        presheared: &Simulation,
        origin: f64,
    ) -> Result<ProgramDriver<'p>, SimulationError> {
        let forced = program
            .program
            .segments
            .iter()
            .any(|s| matches!(s, Segment::Force(_)));
        // One observation of the presheared state, on a copy (the branch starts from the
        // state as it is), when a segment needs the traction's size.
        let force_magnitude = if forced {
            let mut probe = presheared.clone();
            probe.set_flow_angle(0.0);
            let o = probe.advance_to(probe.strain)?;
            (o.stress[(0, 1)].powi(2) + o.stress[(2, 1)].powi(2)).sqrt()
        } else {
            0.0
        };
        Ok(ProgramDriver {
            program,
            origin,
            force_magnitude,
            segment: None,
        })
    }

    /// Set the control of the segment output `index` lies in, if it is not set yet.
    fn enter(&mut self, index: usize, sim: &mut Simulation) -> Result<(), String> {
        let (segment, _) = self.program.at[index];
        if self.segment == Some(segment) {
            return Ok(());
        }
        self.segment = Some(segment);
        // From the segment alone (not from the output entered at), so that a track restored
        // inside the segment turns with the same bits.
        let start = self.origin + self.program.segment_starts[segment];
        match self.program.program.segments[segment] {
            Segment::Shear(d) => sim.set_flow_angle(d.direction_deg),
            Segment::Turn(t) => sim.set_control(FlowControl::Turning(Turning {
                start_strain: start,
                from_deg: t.from_deg,
                deg_per_strain: (t.to_deg - t.from_deg) / t.strain,
            })),
            Segment::Force(d) => sim.set_control(FlowControl::Force {
                direction_deg: d.direction_deg,
                magnitude: self.force_magnitude,
            }),
            // Refused at validation: a sheared gap cannot impose a general gradient.
            Segment::Flow(_) => {
                return Err(format!(
                    "segment {segment} is a general flow, which a simulated sheared gap cannot \
                     impose"
                ));
            }
        }
        Ok(())
    }
}

fn advance(
    sim: &mut Simulation,
    strain: f64,
    replica: u32,
    stop: &AtomicBool,
) -> Result<Observation, DemError> {
    sim.advance_until(strain, stop)
        .map_err(|source: SimulationError| DemError::Simulation { replica, source })
}

impl DemError {
    /// The run was stopped (a raised stop flag), not failed.
    pub fn is_stop(&self) -> bool {
        matches!(
            self,
            DemError::Packing(PackingError::Stopped { .. })
                | DemError::Simulation {
                    source: SimulationError::Stopped { .. },
                    ..
                }
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sheared() -> Simulation {
        let p = crate::dem::packing::generate(60, 1.4, 0.45, 3).unwrap();
        let mut sim = Simulation::new(
            p.radii,
            p.positions,
            p.cell,
            crate::dem::resistance::Hydrodynamics::default(),
            crate::dem::simulation::PAPER_CONTACTS,
            crate::dem::simulation::Numerics {
                particle_order: crate::dem::simulation::ParticleOrder::SpaceFilling {
                    every_strain: 0.01,
                },
                ..Default::default()
            },
        )
        .unwrap();
        sim.advance_to(0.02).unwrap();
        sim
    }

    fn checkpoint(state: SimulationState) -> TrackCheckpoint {
        TrackCheckpoint {
            format: CHECKPOINT_FORMAT,
            spec_hash: "h".into(),
            track: "r0/theta90".into(),
            samples: Vec::new(),
            max_overlap: 0.01,
            state,
            force_warm: None,
        }
    }

    #[test]
    fn a_checkpoint_keeps_the_particle_order_and_one_of_version_4_reads_as_given_order() {
        let sim = sheared();
        let state = sim.state();
        assert_eq!(state.order.len(), 60, "the run sorted its particles");
        let c = checkpoint(state.clone());
        let back = TrackCheckpoint::decode(&postcard::to_allocvec(&c).unwrap()).unwrap();
        assert_eq!(back.state, state);
        // Version 4: the same fields without the order.
        let v4 = TrackCheckpointV4 {
            format: 4,
            spec_hash: c.spec_hash.clone(),
            track: c.track.clone(),
            samples: Vec::new(),
            max_overlap: c.max_overlap,
            state: SimulationStateV4 {
                particles: state.particles,
                positions: state.positions.clone(),
                shift: state.shift,
                flow: state.flow,
                strain: state.strain,
                steps: state.steps,
                pairs: state.pairs.clone(),
                max_sliding: state.max_sliding,
                kn: state.kn,
                kt: state.kt,
                damping: state.damping,
                tuning: state.tuning,
                last_output: state.last_output,
                warm: state.warm.clone(),
                warm_change: state.warm_change.clone(),
            },
            force_warm: None,
        };
        let old = TrackCheckpoint::decode(&postcard::to_allocvec(&v4).unwrap()).unwrap();
        assert_eq!(
            old.state,
            SimulationState {
                order: Vec::new(),
                ..state
            }
        );
        // Another version is refused.
        let mut other = v4;
        other.format = 2;
        assert!(TrackCheckpoint::decode(&postcard::to_allocvec(&other).unwrap()).is_none());
    }
}
