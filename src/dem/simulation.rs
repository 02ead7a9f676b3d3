//! Time stepping of the overdamped suspension (dem-method.md §4): predictor–corrector with
//! the adaptive step dt = disp_max / max(V_na, V_sl, γ̇), Lees–Edwards shift advanced in
//! the predictor, pairs deleted beyond their cutoff at every update and searched for after
//! the corrector, contacts created at ξ ≤ 0 and destroyed at ξ > 0 with their tangential
//! stretch advanced with the velocities and geometry of the start of each (sub)step, and
//! LF_DEM's output procedure (land exactly on the output strain, then one zero-length step
//! whose solve gives the stress).
//!
//! Output stress: solvent, lubrication stresslets and contact forces, split into hydrodynamic
//! and contact parts by separate solves per force group (docs/dem-method.md §6).

use nalgebra::{Matrix3, Vector3, Vector6};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::cells::VerletList;
use super::contact::{ContactForce, ContactLaw, ContactState, StretchIncrement};
use super::lees_edwards::LeesEdwardsBox;
use super::lfdem::RestartContact;
use super::linalg::{SolveError, TaskSizes};
use super::lubrication::{CoefficientTable, CompactPair, GapFactors, compact_pair_resistance};
use super::resistance::{
    ContactDamping, Hydrodynamics, LinearSolver, PairGeometry, ResistanceMatrix,
};
use super::solver::{Role, Solver, SolverCounters};
use super::stiffness::StiffnessTuning;
use super::stress::{RotationalStresslet, lubrication_stresslets_with, solvent};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Numerics {
    /// Largest displacement per step, in units of the small radius.
    pub disp_max: f64,
    /// How the resistance system is solved (docs/dem-engine.md, "Linear solver").
    pub solver: LinearSolver,
    pub stresslet: RotationalStresslet,
    pub dashpot_rhs: DashpotRhs,
    pub crossing: CrossingVelocity,
    pub pair_list: PairList,
    /// The particles' order in memory (as given by default; [`ParticleOrder::MORTON`]
    /// sorts them along a space-filling curve).
    pub particle_order: ParticleOrder,
}

/// How pairs leave the pair list (dem-method.md §5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PairList {
    /// Removed in place; the others keep their state (the default).
    #[default]
    Stable,
    /// LF_DEM's: the last pair moves into the gap, is re-initialised (a contact restarts
    /// from zero stretch and no spring force) and skipped for the rest of the update; new
    /// pairs are appended in (i, j) order, i < j (compatibility mode).
    LfDem,
}

/// Which velocity a particle that crossed the gradient boundary during a sub-step brings to
/// the contact-stretch increments that follow (dem-method.md §3, §5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CrossingVelocity {
    /// The velocity in the frame of the positions whose image indices the increment uses
    /// (the start of the sub-step): the relative velocity is exact (the default).
    #[default]
    Consistent,
    /// LF_DEM's: the velocity already shifted by ∓Δu for the crossing, with the image index
    /// of the start of the sub-step, so that a contact across the boundary gains a spurious
    /// Δu·dt of tangential stretch (compatibility mode).
    LfDem,
}

impl Numerics {
    /// LF_DEM's numerical choices (`compat: "lfdem"`, docs/dem-lfdem.md): Y^M in the
    /// rotational stresslet, its dashpot right-hand side, its velocities of particles
    /// crossing the gradient boundary and its pair list; the solver stays ours (PCG,
    /// agreeing with LF_DEM's Cholesky to ~1e-7 in η).
    pub fn lfdem(disp_max: f64) -> Numerics {
        Numerics {
            disp_max,
            stresslet: RotationalStresslet::LfDem,
            dashpot_rhs: DashpotRhs::LfDem,
            crossing: CrossingVelocity::LfDem,
            pair_list: PairList::LfDem,
            particle_order: ParticleOrder::Given,
            solver: LinearSolver::Pcg {
                rel_tol: Some(super::resistance::compat_tolerance(disp_max)),
                preconditioner: super::resistance::Preconditioner::DEFAULT,
            },
        }
    }
}

/// How the affine part of the contact dashpots enters the right-hand side (dem-method.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DashpotRhs {
    /// The full 12×12 block product with the affine velocities (exact; the default).
    #[default]
    BlockProduct,
    /// LF_DEM's form: F = −(block·affine) on i, −F on j, torques a_i n × F and a_j n × F
    /// (the same for equal spheres; compatibility mode).
    LfDem,
}

impl Default for Numerics {
    fn default() -> Self {
        Numerics {
            disp_max: 1e-3,
            solver: LinearSolver::PCG,
            stresslet: RotationalStresslet::JeffreyOnishi,
            dashpot_rhs: DashpotRhs::BlockProduct,
            crossing: CrossingVelocity::Consistent,
            pair_list: PairList::Stable,
            // Measured no faster (docs/benchmarks.md, "Particle order"): kept as given.
            particle_order: ParticleOrder::Given,
        }
    }
}

/// Processor time (of the whole process: every thread's work, unaffected by waiting for
/// a core on a loaded machine) spent per phase of the time steps since the last reset, and
/// the solver's counters (read by `shearlab bench dem`). The predictor and corrector solves are split
/// into assembly (matrix and right-hand sides), factorisation (Cholesky factor or
/// block-Jacobi inverses) and solve; `stress` is the whole stress evaluation of output
/// steps, its own assembly and solves included.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepTimings {
    pub steps: u64,
    pub total: std::time::Duration,
    pub neighbours: std::time::Duration,
    pub assembly: std::time::Duration,
    pub factorisation: std::time::Duration,
    pub solve: std::time::Duration,
    pub contacts: std::time::Duration,
    pub stress: std::time::Duration,
    pub solver: SolverCounters,
}

/// Contact law of the paper-like setup (kn = 1e4, kt = kn/2, μ = 0.5; dem-method.md §9).
pub const PAPER_CONTACTS: ContactLaw = ContactLaw {
    kn: 1e4,
    kt: 5e3,
    mu: 0.5,
};

/// Skin of the neighbour search's Verlet list, in units of the small radius: the list
/// holds pairs up to the search range plus this, and is rebuilt once particles (and the
/// Lees–Edwards shift) have moved enough that it could miss a pair. Measured at N = 2000
/// (docs/dem-engine.md, "Neighbour search"): with 0.4 a cell search every ≈ 50 steps.
pub const VERLET_SKIN: f64 = 0.4;

/// Reduced gap below which an overlap is unphysical and the run stops (§8.1).
pub const MIN_REDUCED_GAP: f64 = -1.0;

/// A restart state that does not fit the configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RestartError {
    #[error("contact {index} ({i}, {j}): {message}")]
    Contact {
        index: usize,
        i: usize,
        j: usize,
        message: String,
    },
    #[error(transparent)]
    Simulation(#[from] SimulationError),
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimulationError {
    #[error(
        "particles {i} and {j} overlap by reduced gap {gap} at strain {strain}: the contact stiffness is too low for this stress (overlap blow-up)"
    )]
    Overlap {
        i: usize,
        j: usize,
        gap: f64,
        strain: f64,
    },
    #[error("the linear solve failed at strain {strain}: {source}")]
    Solve { strain: f64, source: SolveError },
    /// The stop flag was raised (a cancel, a shutdown) at strain `strain`, after `steps`.
    #[error("stopped at strain {strain} after {steps} steps")]
    Stopped { strain: f64, steps: u64 },
    /// Force control found no finite rate that puts the traction where it is held
    /// ([`FlowControl::Force`]): the suspension's response there is singular.
    #[error("force control failed at strain {strain}: {reason}")]
    ForceControl { strain: f64, reason: String },
}

/// The contact springs' stiffness at some moment of a run (normal and tangential).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stiffness {
    pub kn: f64,
    pub kt: f64,
}

/// Output of one stress evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    pub strain: f64,
    /// Stress in units of η0 γ̇ (already × 6π).
    pub stress: Matrix3<f64>,
    /// η12 = f·Σ·g / γ̇ in the current shear frame.
    pub eta12: f64,
    /// η32 = w·Σ·g / γ̇ with w = f × g, the current vorticity direction.
    pub eta32: f64,
    /// Hydrodynamic parts (solvent included) and contact parts (springs and dashpots).
    pub eta12_h: f64,
    pub eta12_c: f64,
    pub eta32_h: f64,
    pub eta32_c: f64,
    /// The part of `eta12_c` from the lubrication stresslets of the dashpot-driven
    /// velocities (LF_DEM's "Viscosity(dashpot)"; its "Viscosity(contact)" is the rest).
    pub eta12_dashpot: f64,
    pub lubricated_pairs: usize,
    pub contacts: usize,
    pub max_speed: f64,
    pub max_spin: f64,
    /// Smallest reduced gap (negative: the largest overlap).
    pub min_gap: f64,
    /// Σ_i a_i u_i, the drag-weighted non-affine velocity (zero by momentum balance).
    pub drag_momentum: Vector3<f64>,
}

/// A neighbour pair and, while the two touch, its contact.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pair {
    i: usize,
    j: usize,
    contact: Option<ContactState>,
    /// Stretch saved at the start of the step (both sub-steps increment from it).
    saved: Option<Vector3<f64>>,
    /// Tangential sliding speed |v_t| at the last stretch increment of this pair, kept
    /// while the pair lives, across contact episodes: a contact that has just (re)formed
    /// enters the step-size rule with it (§4, "Adaptive dt").
    sliding_speed: f64,
    /// LF_DEM's re-initialised contact (compat mode): no spring force until its next update.
    unloaded: bool,
}

/// Geometry of a pair at some configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Geometry {
    separation: Vector3<f64>,
    image: i32,
    normal: Vector3<f64>,
    gap: f64,
}

/// A running simulation. Time is in units of 1/γ̇0, forces of 6πη0a²γ̇0: under rate
/// control the rate is γ̇0 and time = strain; under force control ([`FlowControl::Force`])
/// the rate is what the held traction drives, and strain advances by rate × dt.
#[derive(Debug, Clone)]
pub struct Simulation {
    pub radii: Vec<f64>,
    /// Positions inside the box.
    pub positions: Vec<Vector3<f64>>,
    pub cell: LeesEdwardsBox,
    /// Current flow direction f (unit, in the x–z plane); the gradient is ŷ.
    pub flow: Vector3<f64>,
    /// Current shear rate over γ̇0 (1 unless force control sets it).
    rate: f64,
    /// The direction of `flow` in degrees, as the program counts it (continuous through a
    /// turn: 360 is not 0).
    direction_deg: f64,
    /// How the flow is driven from step to step.
    control: FlowControl,
    /// Force control's three solutions of the last step (unit rate along x̂, along −ẑ, the
    /// springs alone): the next step's initial guesses. Dynamic state a resumed run needs
    /// for the same bits; not in [`SimulationState`] (the track checkpoint carries it,
    /// [`Self::force_warm_start`]).
    force_warm: Option<Box<[Velocities; 3]>>,
    pub strain: f64,
    pub steps: u64,
    pairs: Vec<Pair>,
    hydro: Hydrodynamics,
    contact_law: ContactLaw,
    numerics: Numerics,
    /// Largest sliding speed stored by the contacts at their last increment.
    max_sliding: f64,
    /// `kn`/`kt` = "auto": tuned at every output.
    tuning: Option<StiffnessTuning>,
    /// Strain of the last output (the tuning's Δγ).
    last_output: f64,
    solver: Solver,
    /// How the parallel loops split into rayon tasks (production's sizes unless a test
    /// sets others with [`Self::set_task_sizes`]; results do not depend on them).
    tasks: TaskSizes,
    /// Resistance coefficients by radius class (the radii never change).
    coefficients: CoefficientTable,
    /// The matrix of the last solve, reassembled in place by the next one (its memory is
    /// reused; its content is not state).
    spare_matrix: ResistanceMatrix,
    /// The right-hand side's force groups of the last solve (memory reused; read by the
    /// stress evaluation that follows a predictor solve; not state).
    groups: ForceGroups,
    /// The pairs' geometry at the end of the last step, for the next step's start (a
    /// cache: used only while positions and box are those it was computed at).
    end_geometry: Option<GeometryCache>,
    /// Memory of the predicted geometry and of the matrix's pair geometry, reused by
    /// every step (not state).
    spare_geometry: Vec<Geometry>,
    spare_pair_geometry: Vec<PairGeometry>,
    /// The candidate pairs of the neighbour search (a cache: rebuilt whenever it could miss
    /// a pair, so its content is not state).
    verlet: VerletList,
    /// The search's index of the known pairs (memory reused; not state).
    partner_index: PartnerIndex,
    /// The last corrector velocities, the conjugate gradient's initial guess for the next
    /// predictor solve (part of the state: a resumed run needs it to repeat the same bits).
    warm: Option<Velocities>,
    /// The last step's dt and corrector-minus-predictor velocities u⁺ − u⁻, from which the
    /// next corrector's initial guess is extrapolated ([`corrector_guess`]; state, like `warm`).
    warm_change: Option<(f64, Velocities)>,
    /// The original index of the particle in each slot (empty: the given order; see
    /// [`ParticleOrder`]). State: a checkpoint lists particles in this order.
    order: Vec<u32>,
    pub timings: StepTimings,
}

/// The known partners j > i of each particle i, `partners[start[i]..start[i + 1]]` (a
/// handful each: a linear scan beats hashing), and the counting sort's cursor.
#[derive(Debug, Clone, Default)]
struct PartnerIndex {
    start: Vec<usize>,
    fill: Vec<usize>,
    partners: Vec<usize>,
}

/// The three force groups of a right-hand side (§6), per particle.
#[derive(Debug, Clone, Default)]
struct ForceGroups {
    /// Strain forces R_FE:E∞.
    hydro: Velocities,
    /// Contact springs F_C.
    springs: Velocities,
    /// The dashpots' affine part −R_dash·𝒰∞.
    dashpots: Velocities,
}

/// The geometry of the first `geometry.len()` pairs at `positions` in the box `cell`.
#[derive(Debug, Clone)]
struct GeometryCache {
    positions: Vec<Vector3<f64>>,
    cell: LeesEdwardsBox,
    geometry: Vec<Geometry>,
}

impl GeometryCache {
    /// Whether positions and box are bit for bit those of the cache.
    fn holds(&self, positions: &[Vector3<f64>], cell: &LeesEdwardsBox) -> bool {
        let same = |a: &Vector3<f64>, b: &Vector3<f64>| {
            a.iter()
                .zip(b.iter())
                .all(|(x, y)| x.to_bits() == y.to_bits())
        };
        positions.len() == self.positions.len()
            && same(&cell.lengths, &self.cell.lengths)
            && same(&cell.shift, &self.cell.shift)
            && positions
                .iter()
                .zip(&self.positions)
                .all(|(a, b)| same(a, b))
    }
}

/// A pair in a checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairState {
    pub i: usize,
    pub j: usize,
    /// While the two touch: the contact's tangential stretch (j relative to i).
    pub contact: Option<ContactSnapshot>,
    /// The sliding speed stored at the pair's last stretch increment.
    pub sliding_speed: f64,
    /// A contact without spring force until its next update (compat mode's LF_DEM list).
    pub unloaded: bool,
}

/// A contact in a checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactSnapshot {
    pub stretch: [f64; 3],
    /// The last update truncated the spring (Coulomb).
    pub sliding: bool,
}

/// The dynamic state of a simulation: what a checkpoint holds so that a restored run goes
/// on bit for bit (radii, hydrodynamics and numerics come from the job spec again).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimulationState {
    pub particles: usize,
    pub positions: Vec<[f64; 3]>,
    pub shift: [f64; 3],
    pub flow: [f64; 3],
    pub strain: f64,
    pub steps: u64,
    pub pairs: Vec<PairState>,
    pub max_sliding: f64,
    pub kn: f64,
    pub kt: f64,
    pub damping: ContactDamping,
    pub tuning: Option<StiffnessTuning>,
    pub last_output: f64,
    /// The conjugate gradient's warm start (last corrector velocities, 6 per particle).
    pub warm: Option<Vec<[f64; 6]>>,
    /// The last step's dt and u⁺ − u⁻ (the corrector's extrapolated initial guess).
    #[serde(default)]
    pub warm_change: Option<(f64, Vec<[f64; 6]>)>,
    /// The original index of the particle in each slot (empty: the given order), in which
    /// `positions`, `pairs` and the warm starts are listed ([`ParticleOrder`]).
    #[serde(default)]
    pub order: Vec<u32>,
}

/// A [`SimulationState`] as checkpoints of format 4 and before hold it: without the
/// particle order (the given one).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SimulationStateV4 {
    pub particles: usize,
    pub positions: Vec<[f64; 3]>,
    pub shift: [f64; 3],
    pub flow: [f64; 3],
    pub strain: f64,
    pub steps: u64,
    pub pairs: Vec<PairState>,
    pub max_sliding: f64,
    pub kn: f64,
    pub kt: f64,
    pub damping: ContactDamping,
    pub tuning: Option<StiffnessTuning>,
    pub last_output: f64,
    pub warm: Option<Vec<[f64; 6]>>,
    pub warm_change: Option<(f64, Vec<[f64; 6]>)>,
}

impl From<SimulationStateV4> for SimulationState {
    fn from(s: SimulationStateV4) -> SimulationState {
        SimulationState {
            particles: s.particles,
            positions: s.positions,
            shift: s.shift,
            flow: s.flow,
            strain: s.strain,
            steps: s.steps,
            pairs: s.pairs,
            max_sliding: s.max_sliding,
            kn: s.kn,
            kt: s.kt,
            damping: s.damping,
            tuning: s.tuning,
            last_output: s.last_output,
            warm: s.warm,
            warm_change: s.warm_change,
            order: Vec::new(),
        }
    }
}

/// Non-affine (u, ω) per particle.
type Velocities = Vec<Vector6<f64>>;

/// What advances contact stretches in a pair update: total velocities, total spins, and the
/// pair geometry they act with (that of the start of the sub-step).
type Motion<'a> = (&'a [Vector3<f64>], &'a [Vector3<f64>], &'a [Geometry]);
/// One pair's share of a [`Motion`]: the velocities and spins, and that pair's geometry.
type PairMotion<'a> = (&'a [Vector3<f64>], &'a [Vector3<f64>], &'a Geometry);

/// What a pair update does with the stretch a contact saved at the start of the step (both
/// sub-steps increment from it). Done in the update's own pass over the pairs: three more
/// passes over the pair list per step cost ≈ 0.1 ms at N = 2000 (docs/benchmarks.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Saved {
    /// Leave it as the caller set it (set-up and restarts).
    Keep,
    /// The predictor: save the stretch before the update; after it, a contact that formed
    /// saves zero (the corrector increments it from zero).
    Predictor,
    /// The corrector: forget it after the update.
    Corrector,
}

mod control;
mod order;
pub use control::{FlowControl, Turning};
pub use order::{ParticleOrder, index_spread, morton_order};

fn part(v: &Vector6<f64>, k: usize) -> Vector3<f64> {
    v.fixed_rows::<3>(k).into_owned()
}

impl Simulation {
    pub fn new(
        radii: Vec<f64>,
        positions: Vec<Vector3<f64>>,
        cell: LeesEdwardsBox,
        hydro: Hydrodynamics,
        contact_law: ContactLaw,
        numerics: Numerics,
    ) -> Result<Simulation, SimulationError> {
        let coefficients = CoefficientTable::new(&radii);
        let mut sim = Simulation {
            radii,
            positions,
            cell,
            flow: Vector3::new(1.0, 0.0, 0.0),
            rate: 1.0,
            direction_deg: 0.0,
            control: FlowControl::Rate,
            force_warm: None,
            strain: 0.0,
            steps: 0,
            pairs: Vec::new(),
            hydro,
            contact_law,
            numerics,
            max_sliding: 0.0,
            tuning: None,
            last_output: 0.0,
            solver: Solver::new(numerics.solver, numerics.disp_max),
            tasks: TaskSizes::PRODUCTION,
            coefficients,
            spare_matrix: ResistanceMatrix::default(),
            groups: ForceGroups::default(),
            end_geometry: None,
            spare_geometry: Vec::new(),
            spare_pair_geometry: Vec::new(),
            verlet: VerletList::default(),
            partner_index: PartnerIndex::default(),
            warm: None,
            warm_change: None,
            order: Vec::new(),
            timings: StepTimings::default(),
        };
        // The first pair update, with dt = 0: creates contacts without stretching them.
        sim.search_pairs();
        let positions = sim.positions.clone();
        sim.update_pairs(&positions, None, 0.0)?;
        // A packing comes in random order: sorted from the first step on.
        if sim.numerics.particle_order != ParticleOrder::Given {
            sim.sort_particles();
        }
        Ok(sim)
    }

    /// A simulation continuing from a saved state with contact springs (an LF_DEM restart
    /// file): `contacts` give the tangential stretch of touching pairs (j relative to i);
    /// touching pairs not listed start from zero, as in LF_DEM. The first pair update
    /// (dt = 0) then projects each stretch on its contact plane and applies Coulomb.
    /// A listed pair that is not touching at these positions keeps no stretch (LF_DEM's
    /// behaviour too); one whose particles are beyond their interaction range is an error.
    pub fn with_contacts(
        radii: Vec<f64>,
        positions: Vec<Vector3<f64>>,
        cell: LeesEdwardsBox,
        contacts: &[RestartContact],
        hydro: Hydrodynamics,
        contact_law: ContactLaw,
        numerics: Numerics,
    ) -> Result<Simulation, RestartError> {
        let mut sim = Simulation::new(radii, positions, cell, hydro, contact_law, numerics)?;
        if contacts.is_empty() {
            return Ok(sim);
        }
        let n = sim.radii.len();
        // The file numbers particles in the given order; `new` may have sorted them.
        let slot = sim.slots();
        let mut index = std::collections::HashMap::with_capacity(sim.pairs.len());
        for (k, p) in sim.pairs.iter().enumerate() {
            index.insert((p.i.min(p.j), p.i.max(p.j)), k);
        }
        for (c, r) in contacts.iter().enumerate() {
            if r.i >= n || r.j >= n || r.i == r.j {
                return Err(RestartError::Contact {
                    index: c,
                    i: r.i,
                    j: r.j,
                    message: format!("not two of the {n} particles"),
                });
            }
            let (i, j) = (slot[r.i], slot[r.j]);
            let Some(&k) = index.get(&(i.min(j), i.max(j))) else {
                return Err(RestartError::Contact {
                    index: c,
                    i: r.i,
                    j: r.j,
                    message: "the particles are beyond their interaction range".to_string(),
                });
            };
            let p = &mut sim.pairs[k];
            if p.contact.is_some() {
                // The stretch is j's displacement relative to i: our pair may be the other way.
                let d = if (p.i, p.j) == (i, j) {
                    r.stretch
                } else {
                    -r.stretch
                };
                p.saved = Some(d);
            }
        }
        let positions = sim.positions.clone();
        sim.update_pairs(&positions, None, 0.0)?;
        for p in &mut sim.pairs {
            p.saved = None;
        }
        Ok(sim)
    }

    /// Change the numerical parameters of the steps to come (the bench switches solvers
    /// and step sizes on one sheared state). The solver starts afresh: no warm start and no
    /// cached analysis.
    pub fn set_numerics(&mut self, numerics: Numerics) {
        self.numerics = numerics;
        self.solver = Solver::new(numerics.solver, numerics.disp_max);
        self.solver.set_task_sizes(self.tasks);
        self.warm = None;
        self.warm_change = None;
    }

    /// Split the parallel loops of the steps to come (assembly, pair loops, solver) into
    /// tasks of these sizes instead of production's ([`TaskSizes::PRODUCTION`]). The
    /// results are the same bits whatever the sizes; this is for exercising the parallel
    /// split on systems too small to reach production's sizes
    /// ([`TaskSizes::ONE_CHUNK`]), not for tuning.
    pub fn set_task_sizes(&mut self, tasks: TaskSizes) {
        self.tasks = tasks;
        self.solver.set_task_sizes(tasks);
    }

    pub fn numerics(&self) -> Numerics {
        self.numerics
    }

    /// The conjugate gradient's initial guess for the next predictor solve (the last
    /// corrector velocities). A checkpoint must save it, or both the resumed and the
    /// uninterrupted run must drop it at the checkpoint ([`Self::set_warm_start`] with
    /// `None`), for the two to agree to the bit; Cholesky ignores it.
    pub fn warm_start(&self) -> Option<&[Vector6<f64>]> {
        self.warm.as_deref()
    }

    pub fn set_warm_start(&mut self, warm: Option<Vec<Vector6<f64>>>) {
        self.warm = warm;
        self.warm_change = None;
    }

    /// Start the timings (and solver counters) of [`StepTimings`] afresh.
    pub fn reset_timings(&mut self) {
        self.timings = StepTimings::default();
        self.solver.counters = SolverCounters::default();
    }

    /// Nonzeros of the last Cholesky factor (0 with the conjugate gradient).
    pub fn factor_nonzeros(&self) -> usize {
        self.solver.factor_nonzeros()
    }

    /// Turn the shear: flow along cos θ x̂ − sin θ ẑ (θ in degrees from the preshear
    /// direction x̂). Positions, contacts, stretches and the accumulated shift are kept; from
    /// now on the shift, the imposed flow and the image velocity follow the new direction.
    pub fn set_flow_angle(&mut self, theta_deg: f64) {
        self.set_control(FlowControl::Rate);
        self.point_flow(theta_deg);
    }

    /// Point the flow along `direction_deg` (the rate unchanged).
    fn point_flow(&mut self, direction_deg: f64) {
        let (s, c) = crate::angle::sin_cos_deg(direction_deg);
        self.flow = Vector3::new(c, 0.0, -s);
        self.direction_deg = direction_deg;
    }

    /// Drive the flow as `control` says from the next step on (a program's segment). Rate
    /// control and turning run at rate 1; a turn points the flow along its start now; force
    /// control solves the rate vector at every step (and at the next observation).
    pub fn set_control(&mut self, control: FlowControl) {
        // A new segment's force control starts its solves afresh (as a restored one does
        // unless its checkpoint gives them).
        self.force_warm = None;
        match control {
            FlowControl::Rate => self.rate = 1.0,
            FlowControl::Turning(turn) => {
                self.rate = 1.0;
                self.point_flow(turn.direction_at(self.strain));
            }
            FlowControl::Force { .. } => {}
        }
        self.control = control;
    }

    /// The current shear rate over γ̇0.
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// The direction ψ of the current flow, degrees (u = cos ψ e1 − sin ψ e3).
    pub fn direction_deg(&self) -> f64 {
        self.direction_deg
    }

    /// Tune kn and/or kt at every output from now on (`"auto"`, see [`StiffnessTuning`]).
    pub fn tune_stiffness(&mut self, kn: bool, kt: bool) {
        self.tuning = (kn || kt).then(|| StiffnessTuning::new(kn, kt));
    }

    /// The contact springs' current stiffness (tuned or fixed).
    pub fn stiffness(&self) -> Stiffness {
        Stiffness {
            kn: self.contact_law.kn,
            kt: self.contact_law.kt,
        }
    }

    /// The state to checkpoint.
    pub fn state(&self) -> SimulationState {
        let v = |x: &Vector3<f64>| [x.x, x.y, x.z];
        SimulationState {
            particles: self.radii.len(),
            positions: self.positions.iter().map(v).collect(),
            shift: v(&self.cell.shift),
            flow: v(&self.flow),
            strain: self.strain,
            steps: self.steps,
            pairs: self
                .pairs
                .iter()
                .map(|p| PairState {
                    i: p.i,
                    j: p.j,
                    contact: p.contact.map(|c| ContactSnapshot {
                        stretch: v(&c.stretch),
                        sliding: c.sliding,
                    }),
                    sliding_speed: p.sliding_speed,
                    unloaded: p.unloaded,
                })
                .collect(),
            max_sliding: self.max_sliding,
            kn: self.contact_law.kn,
            kt: self.contact_law.kt,
            damping: self.hydro.damping,
            tuning: self.tuning,
            last_output: self.last_output,
            warm: self.warm.as_ref().map(|w| {
                w.iter()
                    .map(|v| [v[0], v[1], v[2], v[3], v[4], v[5]])
                    .collect()
            }),
            warm_change: self.warm_change.as_ref().map(|(dt, w)| {
                (
                    *dt,
                    w.iter()
                        .map(|v| [v[0], v[1], v[2], v[3], v[4], v[5]])
                        .collect(),
                )
            }),
            order: self.order.clone(),
        }
    }

    /// Continue from a checkpointed state (of a simulation with the same particles).
    pub fn restore(&mut self, state: &SimulationState) -> Result<(), String> {
        let n = self.radii.len();
        if state.particles != n || state.positions.len() != n {
            return Err(format!(
                "checkpoint of {} particles for a simulation of {n}",
                state.particles
            ));
        }
        if let Some(w) = state.warm.as_ref().filter(|w| w.len() != n) {
            return Err(format!("checkpoint warm start of {} particles", w.len()));
        }
        if let Some((_, w)) = state.warm_change.as_ref().filter(|(_, w)| w.len() != n) {
            return Err(format!(
                "checkpoint corrector change of {} particles",
                w.len()
            ));
        }
        if let Some(p) = state.pairs.iter().find(|p| p.i >= n || p.j >= n) {
            return Err(format!("checkpoint pair ({}, {}) out of range", p.i, p.j));
        }
        self.adopt_order(&state.order)?;
        // The candidate list was built on another configuration (and maybe numbering).
        self.verlet.invalidate();
        let v = |x: &[f64; 3]| Vector3::new(x[0], x[1], x[2]);
        self.positions = state.positions.iter().map(v).collect();
        self.cell.shift = v(&state.shift);
        self.flow = v(&state.flow);
        // Whoever restores a state mid-program sets its control again (the track does).
        self.rate = 1.0;
        self.direction_deg = (-self.flow.z).atan2(self.flow.x).to_degrees();
        self.strain = state.strain;
        self.steps = state.steps;
        self.pairs = state
            .pairs
            .iter()
            .map(|p| Pair {
                i: p.i,
                j: p.j,
                contact: p.contact.map(|c| ContactState {
                    stretch: v(&c.stretch),
                    sliding: c.sliding,
                }),
                saved: None,
                sliding_speed: p.sliding_speed,
                unloaded: p.unloaded,
            })
            .collect();
        self.end_geometry = None;
        self.max_sliding = state.max_sliding;
        self.contact_law.kn = state.kn;
        self.contact_law.kt = state.kt;
        self.hydro.damping = state.damping;
        self.tuning = state.tuning;
        self.last_output = state.last_output;
        self.warm = state
            .warm
            .as_ref()
            .map(|w| w.iter().map(|v| Vector6::from_column_slice(v)).collect());
        self.warm_change = state.warm_change.as_ref().map(|(dt, w)| {
            (
                *dt,
                w.iter().map(|v| Vector6::from_column_slice(v)).collect(),
            )
        });
        self.force_warm = None;
        Ok(())
    }

    /// The tuning's step at an output (no-op without `"auto"`).
    fn tune_at_output(&mut self, o: &Observation) {
        let dgamma = self.strain - self.last_output;
        self.last_output = self.strain;
        let Some(tuning) = &mut self.tuning else {
            return;
        };
        let max_stretch = self
            .pairs
            .iter()
            .filter_map(|p| {
                p.contact
                    .map(|c| c.stretch.norm() / (0.5 * (self.radii[p.i] + self.radii[p.j])))
            })
            .fold(0.0, f64::max);
        let (kn, kt) = tuning.update(
            self.strain,
            dgamma,
            -o.min_gap,
            max_stretch,
            (self.contact_law.kn, self.contact_law.kt),
        );
        self.contact_law.kn = kn;
        self.contact_law.kt = kt;
        // LF_DEM's dashpot is c_n = 4 kn τ_n: it follows kn.
        if let ContactDamping::RelaxationTime { tau_n, .. } = self.hydro.damping {
            self.hydro.damping = ContactDamping::RelaxationTime { tau_n, kn };
        }
    }

    fn mean_radius(&self, i: usize, j: usize) -> f64 {
        0.5 * (self.radii[i] + self.radii[j])
    }

    /// Add the pairs that came within their cutoff (after the corrector, and at start).
    fn search_pairs(&mut self) {
        let a_max = self.radii.iter().copied().fold(0.0, f64::max);
        let range = (2.0 + self.hydro.max_gap) * a_max;
        // The known partners j > i of each i (a handful each: a linear scan beats hashing).
        let n = self.radii.len();
        let PartnerIndex {
            start,
            fill,
            partners,
        } = &mut self.partner_index;
        start.clear();
        start.resize(n + 1, 0);
        for p in &self.pairs {
            start[p.i.min(p.j) + 1] += 1;
        }
        for k in 0..n {
            start[k + 1] += start[k];
        }
        fill.clear();
        fill.extend_from_slice(start);
        partners.clear();
        partners.resize(self.pairs.len(), 0);
        for p in &self.pairs {
            let lo = p.i.min(p.j);
            partners[fill[lo]] = p.i.max(p.j);
            fill[lo] += 1;
        }
        let known_before = self.pairs.len();
        let mut verlet = std::mem::take(&mut self.verlet);
        let mut pairs = std::mem::take(&mut self.pairs);
        let (start, partners) = (&*start, &*partners);
        let (max_gap, radii) = (self.hydro.max_gap, &self.radii);
        // A pair's cutoff: (2 + ξ_max) ā.
        let cutoff = |i: usize, j: usize| (2.0 + max_gap) * (0.5 * (radii[i] + radii[j]));
        // Pairs known before the search are skipped before their separation is computed,
        // and the pairs added by this search are looked through only for a candidate within
        // its cutoff (a pair is added when it is closer than its cutoff and not known: the
        // order of the tests does not change which, and the new pairs are sorted below;
        // callgrind: 3 % of the search's instructions).
        let (cell, positions) = (&self.cell, &self.positions);
        verlet.for_each_candidate(cell, positions, range, VERLET_SKIN, cutoff, |i, j| {
            let (lo, hi) = (i.min(j), i.max(j));
            if partners[start[lo]..start[lo + 1]].contains(&hi) {
                return;
            }
            let (r, _) = cell.minimum_image(&(positions[j] - positions[i]));
            if r.norm() >= cutoff(i, j) {
                return;
            }
            if pairs[known_before..].iter().any(|p| (p.i, p.j) == (i, j)) {
                return;
            }
            pairs.push(Pair {
                i,
                j,
                contact: None,
                saved: None,
                sliding_speed: 0.0,
                unloaded: false,
            });
        });
        self.verlet = verlet;
        self.pairs = pairs;
        // New pairs are appended as (i, j), i < j, in increasing order (LF_DEM's order, and
        // one that does not depend on when the Verlet list was built: a resumed run appends
        // them as the uninterrupted one does).
        let new = &mut self.pairs[known_before..];
        for p in new.iter_mut() {
            (p.i, p.j) = (p.i.min(p.j), p.i.max(p.j));
        }
        new.sort_unstable_by_key(|p| (p.i, p.j));
    }

    /// Inlined: returned through memory, the geometry cost a store-forwarding stall in the
    /// pair updates.
    #[inline(always)]
    fn geometry_of(&self, positions: &[Vector3<f64>], i: usize, j: usize) -> Geometry {
        let (r, k) = self.cell.minimum_image(&(positions[j] - positions[i]));
        let d = r.norm();
        Geometry {
            separation: r,
            image: k,
            normal: r / d,
            gap: d / self.mean_radius(i, j) - 2.0,
        }
    }

    /// The velocity gradient's symmetric part and the fluid's rotation rate Ω∞ = −(γ̇/2) w.
    fn strain_rate(&self) -> Matrix3<f64> {
        let g = Vector3::new(0.0, 1.0, 0.0);
        (self.flow * g.transpose() + g * self.flow.transpose()) * (0.5 * self.rate)
    }

    fn fluid_rotation(&self) -> Vector3<f64> {
        -self.flow.cross(&Vector3::new(0.0, 1.0, 0.0)) * (0.5 * self.rate)
    }

    /// Affine velocity U∞(x) = γ̇ (g·x) f, origin on the bottom plane.
    fn affine(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.flow * (self.rate * x.y)
    }

    /// Velocity of the contact point of j relative to i, from total velocities (§3).
    #[inline(always)]
    fn relative_velocity(
        &self,
        p: &Pair,
        g: &Geometry,
        velocity: &[Vector3<f64>],
        spin: &[Vector3<f64>],
    ) -> Vector3<f64> {
        let jump = self.cell.velocity_jump(&self.flow, self.rate) * g.image as f64;
        velocity[p.j] + jump
            - velocity[p.i]
            - (spin[p.i] * self.radii[p.i] + spin[p.j] * self.radii[p.j]).cross(&g.normal)
    }

    /// Pair update at `positions`: advance each contact's stretch from its saved value with
    /// `motion` (total velocities and spins, and the geometry they act with) over `dt`, then
    /// take the new geometry: drop pairs beyond their cutoff, create and destroy contacts,
    /// project stretches and apply Coulomb. Returns the geometry of the pairs kept, at
    /// `positions`, in their new order.
    fn update_pairs(
        &mut self,
        positions: &[Vector3<f64>],
        motion: Option<Motion<'_>>,
        dt: f64,
    ) -> Result<Vec<Geometry>, SimulationError> {
        let mut geometry = Vec::new();
        self.update_pairs_into(positions, motion, dt, Saved::Keep, &mut geometry)?;
        Ok(geometry)
    }

    /// [`Self::update_pairs`] with the geometry written into `geometry` (its memory reused).
    fn update_pairs_into(
        &mut self,
        positions: &[Vector3<f64>],
        motion: Option<Motion<'_>>,
        dt: f64,
        saved: Saved,
        geometry: &mut Vec<Geometry>,
    ) -> Result<(), SimulationError> {
        let mut max_sliding: f64 = 0.0;
        let mut list = std::mem::take(&mut self.pairs);
        geometry.clear();
        geometry.reserve(list.len());
        if self.numerics.pair_list == PairList::LfDem {
            // LF_DEM's list: a deleted pair's slot takes the last pair, re-initialised at
            // these positions and skipped for the rest of the update.
            let mut k = 0;
            while k < list.len() {
                let m = motion.map(|(v, w, g)| (v, w, &g[k]));
                if let Some(g) =
                    self.update_pair(&mut list[k], positions, m, dt, saved, &mut max_sliding)?
                {
                    geometry.push(g);
                } else {
                    let last = list.pop().expect("slot k is in the list");
                    if k == list.len() {
                        break;
                    }
                    let (p, g) = self.reinitialised(last, positions, saved);
                    list[k] = p;
                    geometry.push(g);
                }
                k += 1;
            }
        } else {
            // Kept pairs move down in place (the list's memory is reused; no copy until
            // the first pair is dropped).
            let mut kept = 0;
            for k in 0..list.len() {
                let m = motion.map(|(v, w, g)| (v, w, &g[k]));
                if let Some(g) =
                    self.update_pair(&mut list[k], positions, m, dt, saved, &mut max_sliding)?
                {
                    if kept != k {
                        list[kept] = list[k];
                    }
                    geometry.push(g);
                    kept += 1;
                }
            }
            list.truncate(kept);
        }
        self.pairs = list;
        self.max_sliding = max_sliding;
        Ok(())
    }

    /// LF_DEM's re-initialisation of a pair moved in its list: a touching pair becomes a
    /// new contact (zero stretch) whose spring carries no force until its next update, and
    /// the stored sliding speed is lost. Also returns its geometry at `positions`.
    fn reinitialised(
        &self,
        mut p: Pair,
        positions: &[Vector3<f64>],
        saved: Saved,
    ) -> (Pair, Geometry) {
        let g = self.geometry_of(positions, p.i, p.j);
        p.contact = (g.gap <= 0.0).then(ContactState::default);
        p.saved = None;
        p.sliding_speed = 0.0;
        p.unloaded = p.contact.is_some();
        saved_after_update(&mut p, saved);
        (p, g)
    }

    /// One pair of [`Self::update_pairs`], updated in place (passing the pair in and out by
    /// value cost a `memcpy` per pair), and its geometry at `positions`; `None`, with the
    /// pair untouched, when it left its interaction range (but for its saved stretch, see
    /// [`Saved`]: a dropped pair's is never read). Inlined into the update's loop: returned
    /// through memory, the geometry cost a store-forwarding stall per pair.
    #[inline(always)]
    fn update_pair(
        &self,
        p: &mut Pair,
        positions: &[Vector3<f64>],
        motion: Option<PairMotion<'_>>,
        dt: f64,
        saved: Saved,
        max_sliding: &mut f64,
    ) -> Result<Option<Geometry>, SimulationError> {
        if saved == Saved::Predictor {
            p.saved = p.contact.map(|c| c.stretch);
        }
        let new = self.geometry_of(positions, p.i, p.j);
        if new.gap >= self.hydro.max_gap {
            return Ok(None);
        }
        if new.gap < MIN_REDUCED_GAP || !new.gap.is_finite() {
            return Err(SimulationError::Overlap {
                i: p.i,
                j: p.j,
                gap: new.gap,
                strain: self.strain,
            });
        }
        p.unloaded = false;
        let touching = p.contact.is_some();
        let (relative, old_normal) = match motion {
            Some((velocity, spin, old)) if touching || new.gap <= 0.0 => {
                (self.relative_velocity(p, old, velocity, spin), old.normal)
            }
            _ => (Vector3::zeros(), new.normal),
        };
        if touching {
            // Its stretch is incremented: the sliding speed is recomputed (also when
            // the contact breaks in this update, as LF_DEM does).
            let vt = relative - old_normal * relative.dot(&old_normal);
            p.sliding_speed = vt.norm();
        }
        if new.gap > 0.0 {
            // A contact that breaks starts again from zero if it forms again.
            p.contact = None;
            p.saved = None;
        } else {
            let mut state = p.contact.unwrap_or_default();
            state.stretch = p.saved.unwrap_or(Vector3::zeros());
            // Contacts active after the update: a new one brings the speed stored from
            // the pair's previous contact episode (zero if it never touched).
            *max_sliding = max_sliding.max(p.sliding_speed);
            let mean = self.mean_radius(p.i, p.j);
            let load = self.contact_law.kn * mean * mean * (-new.gap);
            let step = StretchIncrement {
                relative_velocity: relative,
                old_normal,
                new_normal: new.normal,
                dt: if touching || p.saved.is_some() {
                    dt
                } else {
                    0.0
                },
            };
            self.contact_law.update(&mut state, &step, mean, load);
            p.contact = Some(state);
        }
        saved_after_update(p, saved);
        Ok(Some(new))
    }

    fn geometries(&self, positions: &[Vector3<f64>]) -> Vec<Geometry> {
        self.pairs
            .par_iter()
            .with_min_len(self.tasks.pairs)
            .map(|p| self.geometry_of(positions, p.i, p.j))
            .collect()
    }

    /// The pairs' geometry at the start of a step: the last step's end geometry while the
    /// positions and the box are still those it was computed at (the pairs found since are
    /// appended to the list and computed here), else computed afresh. The same bits either
    /// way: a geometry is a function of the two positions and the box.
    fn start_geometry(&mut self, positions: &[Vector3<f64>]) -> Vec<Geometry> {
        match self.end_geometry.take() {
            Some(cache)
                if cache.geometry.len() <= self.pairs.len()
                    && cache.holds(positions, &self.cell) =>
            {
                let mut geometry = cache.geometry;
                let known = geometry.len();
                geometry.extend(
                    self.pairs[known..]
                        .iter()
                        .map(|p| self.geometry_of(positions, p.i, p.j)),
                );
                geometry
            }
            _ => self.geometries(positions),
        }
    }

    /// The pairs' geometry as the matrix sees it, in the memory of the last one.
    fn pair_geometry(&mut self, geometry: &[Geometry]) -> Vec<PairGeometry> {
        let mut out = std::mem::take(&mut self.spare_pair_geometry);
        out.clear();
        out.extend(self.pairs.iter().zip(geometry).map(|(p, g)| PairGeometry {
            i: p.i,
            j: p.j,
            normal: g.normal,
            reduced_gap: g.gap,
        }));
        out
    }

    /// Solve for the non-affine velocities at `positions` (with their pair geometry), from
    /// the warm start `warm`; also returns the matrix, prepared in the solver for more
    /// right-hand sides. The matrix and the three force groups of the right-hand side
    /// (kept in `self.groups` for [`Self::observe`]) are assembled in one pass over the
    /// pairs ([`ResistanceMatrix::assemble_pass`]).
    fn solve(
        &mut self,
        geometry: &[Geometry],
        warm: Option<Velocities>,
        role: Role,
    ) -> Result<(Velocities, Vec<PairGeometry>, ResistanceMatrix), SimulationError> {
        let t = cpu_time::ProcessTime::now();
        let pair_geometry = self.pair_geometry(geometry);
        let mut m = std::mem::take(&mut self.spare_matrix);
        let mut groups = std::mem::take(&mut self.groups);
        self.assemble(&mut m, &mut groups, geometry, &pair_geometry);
        let f: Velocities = (0..self.radii.len())
            .map(|k| groups.hydro[k] + groups.springs[k] + groups.dashpots[k])
            .collect();
        self.groups = groups;
        // The warm start is moved in (its copy cost a vector per solve).
        let mut u = warm.unwrap_or_else(|| vec![Vector6::zeros(); self.radii.len()]);
        let t = self.lap(t, |s| &mut s.assembly);
        let strain = self.strain;
        let failed = |source| SimulationError::Solve { strain, source };
        self.solver.prepare(&m).map_err(failed)?;
        let t = self.lap(t, |s| &mut s.factorisation);
        self.solver.solve(&m, &f, &mut u, role).map_err(failed)?;
        self.lap(t, |s| &mut s.solve);
        Ok((u, pair_geometry, m))
    }

    /// The matrix and the three force groups of the right-hand side (§6) at this geometry,
    /// in one pass over the pairs: strain forces R_FE:E∞, contact springs F_C, and the
    /// dashpots' affine part −R_dash·𝒰∞ (from the contact's block in the matrix). Each
    /// group is summed in pair order, as the separate passes did.
    fn assemble(
        &self,
        m: &mut ResistanceMatrix,
        groups: &mut ForceGroups,
        geometry: &[Geometry],
        pair_geometry: &[PairGeometry],
    ) {
        let n = self.radii.len();
        let ForceGroups {
            hydro,
            springs,
            dashpots,
        } = groups;
        springs.clear();
        springs.resize(n, Vector6::zeros());
        dashpots.clear();
        dashpots.resize(n, Vector6::zeros());
        let omega = self.fluid_rotation();
        let e_inf = self.strain_rate();
        m.set_domains(self.numerics.solver.domains());
        m.assemble_pass(
            &self.radii,
            pair_geometry,
            &self.hydro,
            &self.coefficients,
            self.tasks,
            Some((&e_inf, hydro)),
            |k, block| {
                let p = &self.pairs[k];
                let Some(state) = &p.contact else { return };
                let g = &geometry[k];
                let (ai, aj) = (self.radii[p.i], self.radii[p.j]);
                let spring = self.spring(p, state, g);
                let (f, ti, tj) = (spring.force, spring.torque_i, spring.torque_j);
                springs[p.i] += Vector6::new(f.x, f.y, f.z, ti.x, ti.y, ti.z);
                springs[p.j] += Vector6::new(-f.x, -f.y, -f.z, tj.x, tj.y, tj.z);
                // The dashpot acts on the total relative motion: its affine part goes to
                // the right-hand side (translations are in the block's null space, so i's
                // affine velocity can be taken as zero). A contact out of lubrication
                // range (a restored one) has a zero block.
                let affine_j = self.flow * (self.rate * g.separation.y);
                let own;
                let block = match block {
                    Some(b) => b,
                    None => {
                        own = self.dashpot_block(&pair_geometry[k]);
                        &own
                    }
                };
                // The block product with (0, ω) and (U∞_j, ω), its shared parts once.
                let (yi, yj) = block.apply_affine(
                    &[affine_j.x, affine_j.y, affine_j.z],
                    &[omega.x, omega.y, omega.z],
                );
                let (rhs_i, rhs_j) = (-Vector6::from(yi), -Vector6::from(yj));
                match self.numerics.dashpot_rhs {
                    DashpotRhs::BlockProduct => {
                        dashpots[p.i] += rhs_i;
                        dashpots[p.j] += rhs_j;
                    }
                    DashpotRhs::LfDem => {
                        let f: Vector3<f64> = rhs_i.fixed_rows::<3>(0).into_owned();
                        let (ti, tj) = (g.normal.cross(&f) * ai, g.normal.cross(&f) * aj);
                        dashpots[p.i] += Vector6::new(f.x, f.y, f.z, ti.x, ti.y, ti.z);
                        dashpots[p.j] += Vector6::new(-f.x, -f.y, -f.z, tj.x, tj.y, tj.z);
                    }
                }
            },
        );
    }

    /// Add the time since `t` to one phase of [`StepTimings`]; returns now.
    fn lap(
        &mut self,
        t: cpu_time::ProcessTime,
        phase: impl FnOnce(&mut StepTimings) -> &mut std::time::Duration,
    ) -> cpu_time::ProcessTime {
        let now = cpu_time::ProcessTime::now();
        *phase(&mut self.timings) += now.duration_since(t);
        now
    }

    /// The spring force and torques of a contact (none for an unloaded one). Inlined: its
    /// result went through memory in the assembly's contact callback.
    #[inline(always)]
    fn spring(&self, p: &Pair, state: &ContactState, g: &Geometry) -> ContactForce {
        if p.unloaded {
            let z = Vector3::zeros();
            return ContactForce {
                force: z,
                normal: z,
                torque_i: z,
                torque_j: z,
            };
        }
        self.contact_law
            .forces(state, self.radii[p.i], self.radii[p.j], g.gap, &g.normal)
    }

    /// Solve one more right-hand side with the matrix last prepared in the solver.
    fn solve_group(
        &mut self,
        m: &ResistanceMatrix,
        f: &[Vector6<f64>],
    ) -> Result<Velocities, SimulationError> {
        self.solve_group_from(m, f, None)
    }

    /// [`Self::solve_group`] from the initial guess `guess` (zero without one).
    fn solve_group_from(
        &mut self,
        m: &ResistanceMatrix,
        f: &[Vector6<f64>],
        guess: Option<Velocities>,
    ) -> Result<Velocities, SimulationError> {
        let mut u = guess.unwrap_or_else(|| vec![Vector6::zeros(); f.len()]);
        self.solver
            .solve(m, f, &mut u, Role::Group)
            .map_err(|source| SimulationError::Solve {
                strain: self.strain,
                source,
            })?;
        Ok(u)
    }

    fn dashpot_block(&self, pg: &PairGeometry) -> CompactPair {
        let c = self.coefficients.get(&self.radii, pg.i, pg.j);
        let factors = self.hydro.factors(pg.reduced_gap).unwrap_or(GapFactors {
            squeeze: 0.0,
            shear: 0.0,
        });
        compact_pair_resistance(&c, &pg.normal, factors, self.hydro.model)
    }

    /// The stress at `positions`, total and split (§6): each force group is solved on its
    /// own with the same matrix; the hydrodynamic part is the solvent, S^ME and S^GU of the
    /// strain-driven velocities; the contact part (the paper's: springs and dashpots) is
    /// S^GU of the contact- and dashpot-driven velocities plus sym(r ⊗ F_c).
    fn observe(
        &mut self,
        positions: &[Vector3<f64>],
        geometry: &[Geometry],
        pair_geometry: &[PairGeometry],
        m: &ResistanceMatrix,
        u: &Velocities,
    ) -> Result<Observation, SimulationError> {
        let e = self.strain_rate();
        let l = &self.cell.lengths;
        let volume = l.x * l.y * l.z;
        // The force groups of the solve just done at this geometry.
        let ForceGroups {
            hydro: f_hydro,
            springs: f_springs,
            dashpots: f_dashpots,
        } = std::mem::take(&mut self.groups);
        let u_hydro = self.solve_group(m, &f_hydro)?;
        let u_contact: Velocities = {
            let f: Velocities = f_springs
                .iter()
                .zip(&f_dashpots)
                .map(|(a, b)| a + b)
                .collect();
            self.solve_group(m, &f)?
        };
        let u_dashpot = self.solve_group(m, &f_dashpots)?;
        self.groups = ForceGroups {
            hydro: f_hydro,
            springs: f_springs,
            dashpots: f_dashpots,
        };
        let stresslets = |v: &Velocities, e: &Matrix3<f64>| {
            lubrication_stresslets_with(
                &self.coefficients,
                &self.radii,
                pair_geometry,
                &self.hydro,
                v,
                e,
                self.numerics.stresslet,
            )
        };
        let hydro_stress = solvent(&e) * volume + stresslets(&u_hydro, &e);
        let dashpot_stress = stresslets(&u_dashpot, &Matrix3::zeros());
        let mut pair_stress = stresslets(&u_contact, &Matrix3::zeros());
        let contacts =
            self.add_contact_stress(positions, geometry, pair_geometry, u, &mut pair_stress);
        let to_units = 6.0 * std::f64::consts::PI / volume;
        let sigma_h = hydro_stress * to_units;
        let sigma_c = pair_stress * to_units;
        let sigma = sigma_h + sigma_c;
        let g = Vector3::new(0.0, 1.0, 0.0);
        let w = self.flow.cross(&g);
        // Viscosities are stress over the current rate (exact division at rate 1).
        let rate = self.rate;
        Ok(Observation {
            strain: self.strain,
            stress: sigma,
            eta12: self.flow.dot(&(sigma * g)) / rate,
            eta32: w.dot(&(sigma * g)) / rate,
            eta12_h: self.flow.dot(&(sigma_h * g)) / rate,
            eta12_c: self.flow.dot(&(sigma_c * g)) / rate,
            eta32_h: w.dot(&(sigma_h * g)) / rate,
            eta32_c: w.dot(&(sigma_c * g)) / rate,
            eta12_dashpot: self.flow.dot(&(dashpot_stress * g)) * to_units / rate,
            lubricated_pairs: pair_geometry.iter().filter(|p| p.reduced_gap > 0.0).count(),
            contacts,
            max_speed: u.iter().map(|v| part(v, 0).norm()).fold(0.0, f64::max),
            max_spin: u.iter().map(|v| part(v, 3).norm()).fold(0.0, f64::max),
            min_gap: geometry.iter().map(|g| g.gap).fold(f64::INFINITY, f64::min),
            drag_momentum: u
                .iter()
                .zip(&self.radii)
                .map(|(v, a)| part(v, 0) * *a)
                .sum(),
        })
    }

    /// Add the contacts' stress Σ sym(r ⊗ F_c,i) to `stress` (spring plus dashpot with the
    /// total velocities, `u` the non-affine ones), in pair order; returns the contacts.
    fn add_contact_stress(
        &self,
        positions: &[Vector3<f64>],
        geometry: &[Geometry],
        pair_geometry: &[PairGeometry],
        u: &Velocities,
        stress: &mut Matrix3<f64>,
    ) -> usize {
        let omega = self.fluid_rotation();
        let mut contacts = 0;
        for ((p, g), pg) in self.pairs.iter().zip(geometry).zip(pair_geometry) {
            let Some(state) = &p.contact else { continue };
            contacts += 1;
            let spring = self.spring(p, state, g);
            let ui = part(&u[p.i], 0) + self.affine(&positions[p.i]);
            let uj = part(&u[p.j], 0) + self.affine(&(positions[p.i] + g.separation));
            let (wi, wj) = (part(&u[p.i], 3) + omega, part(&u[p.j], 3) + omega);
            let (yi, _) = self.dashpot_block(pg).apply(
                &[ui.x, ui.y, ui.z, wi.x, wi.y, wi.z],
                &[uj.x, uj.y, uj.z, wj.x, wj.y, wj.z],
            );
            let force = spring.force - Vector3::new(yi[0], yi[1], yi[2]);
            let r = g.separation;
            *stress += (r * force.transpose() + force * r.transpose()) * 0.5;
        }
        contacts
    }

    /// One predictor–corrector step of at most `dt_cap`; returns the dt taken and, if
    /// asked, the observation at the configuration at the step's start.
    fn step(
        &mut self,
        strain_cap: f64,
        observe: bool,
    ) -> Result<(f64, Option<Observation>), SimulationError> {
        let t_step = cpu_time::ProcessTime::now();
        let start = self.positions.clone();
        let geometry = self.start_geometry(&start);
        self.lap(t_step, |s| &mut s.neighbours);
        // The flow of this step: a turn's direction at the step's start (it lags the exact
        // path by ω dt / 2, ~10⁻⁴ rad at the usual dt); force control's solved rate vector,
        // whose solution is the predictor's initial guess.
        let force_guess = match self.control {
            FlowControl::Rate => None,
            FlowControl::Turning(turn) => {
                self.point_flow(turn.direction_at(self.strain));
                None
            }
            FlowControl::Force {
                direction_deg,
                magnitude,
            } => Some(self.impose_force(&start, &geometry, direction_deg, magnitude)?),
        };
        let (warm, change) = match self.numerics.solver {
            LinearSolver::Pcg { .. } => (self.warm.take(), self.warm_change.take()),
            LinearSolver::Cholesky => (None, None),
        };
        let warm = force_guess.or(warm);
        let (u_minus, pair_geometry, m) = self.solve(&geometry, warm, Role::Predictor)?;
        let observation = if observe {
            let t = cpu_time::ProcessTime::now();
            let o = self.observe(&start, &geometry, &pair_geometry, &m, &u_minus)?;
            self.lap(t, |s| &mut s.stress);
            Some(o)
        } else {
            None
        };
        self.spare_matrix = m;
        self.spare_pair_geometry = pair_geometry;
        let v_na = u_minus
            .iter()
            .map(|v| part(v, 0).norm())
            .fold(0.0, f64::max);
        // The affine motion's own scale is the rate (1 under rate control, where this is
        // LF_DEM's rule); time is strain over the rate.
        let speed = v_na.max(self.max_sliding).max(self.rate.max(1.0));
        let dt = (self.numerics.disp_max / speed).min(strain_cap.max(0.0) / self.rate);
        let omega = self.fluid_rotation();
        let velocity_minus: Vec<Vector3<f64>> = start
            .iter()
            .zip(&u_minus)
            .map(|(x, u)| part(u, 0) + self.affine(x))
            .collect();
        let spin_minus: Vec<Vector3<f64>> = u_minus.iter().map(|u| part(u, 3) + omega).collect();
        // Predictor: shift first (only here), then move with the total velocities.
        self.cell.advance(&self.flow, self.rate, dt);
        let raw: Vec<Vector3<f64>> = start
            .iter()
            .zip(&velocity_minus)
            .map(|(x, v)| x + v * dt)
            .collect();
        let (predicted, predicted_crossing): (Vec<Vector3<f64>>, Vec<i32>) =
            raw.iter().map(|x| self.cell.wrap_position(x)).unzip();
        let jump = self.cell.velocity_jump(&self.flow, self.rate);
        // The velocity of a particle in the frame of its wrapped position (it loses Δu when
        // it leaves through the top), the frame of the image indices at that position.
        let in_frame = |v: &[Vector3<f64>], crossing: &[i32]| -> Vec<Vector3<f64>> {
            v.iter()
                .zip(crossing)
                .map(|(v, &c)| v + jump * f64::from(c))
                .collect()
        };
        let lfdem_frames = self.numerics.crossing == CrossingVelocity::LfDem;
        let predictor_velocity = if lfdem_frames {
            in_frame(&velocity_minus, &predicted_crossing)
        } else {
            velocity_minus.clone()
        };
        let t = cpu_time::ProcessTime::now();
        // Corrector at the predicted configuration (the update gives its pair geometry);
        // the affine part is evaluated at the unwrapped predicted position, continuous
        // across the gradient boundary.
        let mut predicted_geometry = std::mem::take(&mut self.spare_geometry);
        self.update_pairs_into(
            &predicted,
            Some((&predictor_velocity, &spin_minus, &geometry)),
            dt,
            Saved::Predictor,
            &mut predicted_geometry,
        )?;
        self.lap(t, |s| &mut s.contacts);
        let guess = corrector_guess(&u_minus, dt, change.as_ref());
        let (u_plus, pair_geometry, m) =
            self.solve(&predicted_geometry, Some(guess), Role::Corrector)?;
        self.spare_matrix = m;
        self.spare_pair_geometry = pair_geometry;
        let velocity: Vec<Vector3<f64>> = (0..start.len())
            .map(|k| 0.5 * (velocity_minus[k] + part(&u_plus[k], 0) + self.affine(&raw[k])))
            .collect();
        let spin: Vec<Vector3<f64>> = (0..start.len())
            .map(|k| 0.5 * (spin_minus[k] + part(&u_plus[k], 3) + omega))
            .collect();
        let (next, next_crossing): (Vec<Vector3<f64>>, Vec<i32>) = start
            .iter()
            .zip(&velocity)
            .map(|(x, v)| self.cell.wrap_position(&(x + v * dt)))
            .unzip();
        // The corrector's stretch increment goes with the image indices of the predicted
        // configuration: velocities in the frame of the predicted positions (LF_DEM: of the
        // final positions).
        let corrector_velocity = if lfdem_frames {
            in_frame(&velocity, &next_crossing)
        } else {
            in_frame(&velocity, &predicted_crossing)
        };
        // Contacts that formed in the predictor start from a saved stretch of zero (set by
        // the predictor's update, `Saved::Predictor`).
        let t = cpu_time::ProcessTime::now();
        // The end geometry goes into the memory of the start's.
        let mut end_geometry = geometry;
        self.update_pairs_into(
            &next,
            Some((&corrector_velocity, &spin, &predicted_geometry)),
            dt,
            Saved::Corrector,
            &mut end_geometry,
        )?;
        self.spare_geometry = predicted_geometry;
        let t = self.lap(t, |s| &mut s.contacts);
        self.end_geometry = Some(GeometryCache {
            positions: next.clone(),
            cell: self.cell.clone(),
            geometry: end_geometry,
        });
        self.positions = next;
        let strain_before = self.strain;
        self.strain += self.rate * dt;
        self.steps += 1;
        if self
            .numerics
            .particle_order
            .sorts_between(strain_before, self.strain)
        {
            self.sort_particles();
        }
        self.search_pairs();
        self.lap(t, |s| &mut s.neighbours);
        if let LinearSolver::Pcg { .. } = self.numerics.solver {
            let change = u_plus.iter().zip(&u_minus).map(|(p, m)| p - m).collect();
            self.warm_change = Some((dt, change));
        }
        self.warm = Some(u_plus);
        self.timings.steps += 1;
        self.timings.total += t_step.elapsed();
        self.timings.solver = self.solver.counters;
        Ok((dt, observation))
    }

    /// Run to `strain_out` (LF_DEM's output rule) and return the stress there.
    pub fn advance_to(&mut self, strain_out: f64) -> Result<Observation, SimulationError> {
        self.advance_until(strain_out, &std::sync::atomic::AtomicBool::new(false))
    }

    /// [`Self::advance_to`], looking at `stop` before every step (an output interval of a
    /// large system takes minutes): once it is raised, [`SimulationError::Stopped`] with
    /// the state left at the last whole step.
    pub fn advance_until(
        &mut self,
        strain_out: f64,
        stop: &std::sync::atomic::AtomicBool,
    ) -> Result<Observation, SimulationError> {
        let stopped = |sim: &Simulation| SimulationError::Stopped {
            strain: sim.strain,
            steps: sim.steps,
        };
        while self.strain <= strain_out - 1e-8 {
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                return Err(stopped(self));
            }
            self.step(strain_out - self.strain, false)?;
        }
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(stopped(self));
        }
        // The zero-length step: its predictor solve gives the output stress.
        let (_, observation) = self.step(strain_out - self.strain, true)?;
        let o = observation.expect("an observing step returns its observation");
        self.tune_at_output(&o);
        Ok(o)
    }

    /// The fabric ⟨nn⟩ (lab frame) over pairs with reduced gap below `epsilon`, contacts
    /// included, normalised by their number (trace 1), and that number.
    pub fn fabric(&self, epsilon: f64) -> (Matrix3<f64>, usize) {
        let mut sum = Matrix3::zeros();
        let mut count = 0;
        for p in &self.pairs {
            let g = self.geometry_of(&self.positions, p.i, p.j);
            if g.gap < epsilon {
                sum += g.normal * g.normal.transpose();
                count += 1;
            }
        }
        if count > 0 {
            sum /= count as f64;
        }
        (sum, count)
    }

    /// Every contact within Coulomb's limit (for tests and monitoring).
    pub fn contacts_within_coulomb(&self) -> bool {
        self.pairs.iter().all(|p| match p.contact {
            None => true,
            Some(c) => {
                let g = self.geometry_of(&self.positions, p.i, p.j);
                let mean = self.mean_radius(p.i, p.j);
                let load = self.contact_law.kn * mean * mean * (-g.gap).max(0.0);
                self.contact_law.kt * mean * c.stretch.norm()
                    <= self.contact_law.mu * load * (1.0 + 1e-9) + 1e-12
            }
        })
    }
}

/// The saved stretch of a pair kept by an update, after it ([`Saved`]).
#[inline(always)]
fn saved_after_update(p: &mut Pair, saved: Saved) {
    match saved {
        Saved::Keep => {}
        Saved::Predictor => {
            if p.saved.is_none() && p.contact.is_some() {
                p.saved = Some(Vector3::zeros());
            }
        }
        Saved::Corrector => p.saved = None,
    }
}

/// The corrector's initial guess: the predictor's solution u⁻ plus the last step's
/// corrector-minus-predictor change scaled to this step, u⁻ + (u⁺ − u⁻)_last · dt/dt_last
/// (the change is O(dt) and varies smoothly from step to step); u⁻ alone when there is no
/// last change (the first step, after a solver change) or when dt grew by more than half
/// (the step after an output's short step). Measured: 22.9 → 19.0 iterations per solve at
/// N = 2000, rtol 1e-6 (docs/dem-engine.md, "Linear solver").
fn corrector_guess(
    u_minus: &Velocities,
    dt: f64,
    change: Option<&(f64, Velocities)>,
) -> Velocities {
    match change {
        Some((dt_last, c)) if *dt_last > 0.0 && dt <= 1.5 * dt_last && c.len() == u_minus.len() => {
            let rho = dt / dt_last;
            u_minus.iter().zip(c).map(|(u, c)| u + c * rho).collect()
        }
        _ => u_minus.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::lfdem;

    #[test]
    fn lfdem_dashpot_rhs_is_the_block_product_for_equal_spheres_only() {
        for (a2, equal) in [(1.0, true), (1.4, false)] {
            let radii = vec![1.0, a2];
            let cell = LeesEdwardsBox::new(Vector3::new(20.0, 20.0, 20.0));
            let dir = Vector3::new(0.6, 0.7, 0.3).normalize();
            let x0 = Vector3::new(10.0, 10.0, 10.0);
            let positions = vec![x0, x0 + dir * (1.0 + a2) * 0.995];
            let hydro = Hydrodynamics {
                damping: ContactDamping::RelaxationTime {
                    tau_n: 1e-3,
                    kn: 1e4,
                },
                ..Hydrodynamics::default()
            };
            let rhs = |form| {
                let numerics = Numerics {
                    dashpot_rhs: form,
                    ..Numerics::default()
                };
                let mut sim = Simulation::new(
                    radii.clone(),
                    positions.clone(),
                    cell.clone(),
                    hydro,
                    PAPER_CONTACTS,
                    numerics,
                )
                .unwrap();
                assert_eq!(sim.pairs.len(), 1);
                assert!(sim.pairs[0].contact.is_some());
                let g = sim.geometries(&sim.positions);
                let pg = sim.pair_geometry(&g);
                let (mut m, mut groups) = (ResistanceMatrix::default(), ForceGroups::default());
                sim.assemble(&mut m, &mut groups, &g, &pg);
                groups.dashpots
            };
            let (exact, lfdem) = (rhs(DashpotRhs::BlockProduct), rhs(DashpotRhs::LfDem));
            for f in [&exact, &lfdem] {
                // Momentum: the dashpot forces on the two spheres cancel.
                let total = part(&f[0], 0) + part(&f[1], 0);
                assert!(total.norm() < 1e-12 * part(&f[0], 0).norm());
                assert!(
                    part(&f[0], 0).norm() > 1e-3,
                    "the affine flow loads the dashpot"
                );
            }
            let diff: f64 = (0..2).map(|k| (exact[k] - lfdem[k]).norm()).sum();
            let scale = exact[0].norm();
            if equal {
                assert!(diff < 1e-12 * scale, "equal spheres: {diff}");
            } else {
                assert!(diff > 1e-6 * scale, "unequal spheres differ: {diff}");
            }
        }
    }

    #[test]
    fn the_reference_run_matches_lf_dem_over_the_first_strain_steps() {
        // dem-method.md §6: LF_DEM (compatibility stresslet) from this file gives η12 =
        // 5.2027 at strain 0, 5.2009 at 0.01 and 5.22886 at 0.02 (no contacts yet).
        let text = include_str!("../../tests/data/lfdem/D3N200VF0.45Bidi1.4_0.5Cubic_1.dat");
        let c = lfdem::parse(text).unwrap();
        let numerics = Numerics {
            stresslet: RotationalStresslet::LfDem,
            ..Numerics::default()
        };
        let mut sim = Simulation::new(
            c.radii,
            c.positions,
            c.cell,
            Hydrodynamics::default(),
            PAPER_CONTACTS,
            numerics,
        )
        .unwrap();
        let o0 = sim.advance_to(0.0).unwrap();
        assert!((o0.eta12 - 5.2027).abs() < 5e-5, "strain 0: {}", o0.eta12);
        let o1 = sim.advance_to(0.01).unwrap();
        assert!(
            (o1.eta12 - 5.2009).abs() < 5e-5,
            "strain 0.01: {}",
            o1.eta12
        );
        let o2 = sim.advance_to(0.02).unwrap();
        // To every digit LF_DEM prints (half a unit of the last one).
        assert!(
            (o2.eta12 - 5.22886).abs() < 5e-6,
            "strain 0.02: {}",
            o2.eta12
        );
        // One zero-length output step per output plus ten steps of disp_max per 0.01.
        assert_eq!(sim.steps, 23);
    }
}

#[cfg(test)]
mod sliding_speed {
    use super::*;

    /// Two equal spheres overlapping by reduced gap −0.01, no flow needed.
    fn touching_pair() -> Simulation {
        let cell = LeesEdwardsBox::new(Vector3::new(20.0, 20.0, 20.0));
        let x0 = Vector3::new(10.0, 10.0, 10.0);
        let positions = vec![x0, x0 + Vector3::new(1.99, 0.0, 0.0)];
        let sim = Simulation::new(
            vec![1.0, 1.0],
            positions,
            cell,
            Hydrodynamics::default(),
            PAPER_CONTACTS,
            Numerics::default(),
        )
        .unwrap();
        assert!(sim.pairs[0].contact.is_some());
        sim
    }

    #[test]
    fn a_contact_that_reforms_brings_the_sliding_speed_of_its_previous_episode() {
        // §4: V_sl is the largest stored sliding speed over the contacts active after the
        // update; a contact that has just formed was not incremented and contributes the
        // speed stored from the pair's previous contact episode.
        let mut sim = touching_pair();
        let positions = sim.positions.clone();
        sim.pairs[0].contact = None;
        sim.pairs[0].sliding_speed = 3.0;
        sim.update_pairs(&positions, None, 0.0).unwrap();
        assert!(sim.pairs[0].contact.is_some(), "formed again");
        assert_eq!(sim.max_sliding, 3.0);
        // It then sets the step: dt = disp_max / V_sl (here V_sl dominates V_na and γ̇).
        let (dt, _) = sim.step(1.0, false).unwrap();
        assert!((dt - 1e-3 / 3.0).abs() < 1e-15, "{dt}");
        // After that increment the speed is the contact's own, from the shear flow.
        assert!(sim.max_sliding < 1.0, "{}", sim.max_sliding);
        // A pair that leaves its interaction range forgets it: a new pair starts from zero.
        let mut sim = touching_pair();
        sim.pairs[0].sliding_speed = 3.0;
        let apart = vec![
            sim.positions[0],
            sim.positions[0] + Vector3::new(3.5, 0.0, 0.0),
        ];
        sim.update_pairs(&apart, None, 0.0).unwrap();
        assert!(sim.pairs.is_empty());
        sim.positions = vec![apart[0], apart[0] + Vector3::new(1.99, 0.0, 0.0)];
        sim.search_pairs();
        let positions = sim.positions.clone();
        sim.update_pairs(&positions, None, 0.0).unwrap();
        assert_eq!(sim.max_sliding, 0.0);
    }

    #[test]
    fn a_contact_that_breaks_stores_its_last_sliding_speed() {
        let mut sim = touching_pair();
        let g = sim.geometries(&sim.positions);
        // j slides tangentially at speed 2 relative to i while the pair separates.
        let velocity = vec![Vector3::zeros(), Vector3::new(0.0, 2.0, 0.0)];
        let spin = vec![Vector3::zeros(); 2];
        let apart = vec![
            sim.positions[0],
            sim.positions[0] + Vector3::new(2.01, 0.0, 0.0),
        ];
        sim.update_pairs(&apart, Some((&velocity, &spin, &g)), 1e-3)
            .unwrap();
        assert!(sim.pairs[0].contact.is_none(), "broke");
        assert_eq!(sim.max_sliding, 0.0, "not an active contact");
        assert!((sim.pairs[0].sliding_speed - 2.0).abs() < 1e-12);
    }
}

#[cfg(test)]
mod covariance {
    use super::*;
    use crate::dem::packing::generate;
    use crate::model::tensor::shear_frame_deg;

    fn simulation(
        radii: &[f64],
        positions: Vec<Vector3<f64>>,
        cell: &LeesEdwardsBox,
    ) -> Simulation {
        Simulation::new(
            radii.to_vec(),
            positions,
            cell.clone(),
            Hydrodynamics::default(),
            PAPER_CONTACTS,
            // Two runs with different summation orders agree only to the solver's
            // accuracy: solve far below the 1e-9 asked of the geometry.
            Numerics {
                solver: LinearSolver::Pcg {
                    rel_tol: Some(1e-13),
                    preconditioner: Default::default(),
                },
                ..Numerics::default()
            },
        )
        .unwrap()
    }

    #[test]
    fn shearing_a_rotated_configuration_along_minus_p2_is_the_rotated_run() {
        // §9.10: run A along p1 from C; run B along R p1 = −p2 from R(C), R = +90° about g.
        // The two-component shift, its wrapping and the oblique images all take part.
        let p = generate(220, 1.4, 0.25, 21).unwrap();
        let r = shear_frame_deg(90.0).transpose(); // maps x̂ to −ẑ, ẑ to x̂
        let rotated: Vec<Vector3<f64>> = p
            .positions
            .iter()
            .map(|x| p.cell.wrap_position(&(r * x)).0)
            .collect();
        let mut a = simulation(&p.radii, p.positions.clone(), &p.cell);
        let mut b = simulation(&p.radii, rotated, &p.cell);
        b.set_flow_angle(90.0);
        // Over 0.2 strain (more than 200 steps); no contacts form at φ = 0.25 this early.
        assert!((b.flow - r * a.flow).norm() < 1e-15);
        for k in 1..=20 {
            let strain = 0.01 * k as f64;
            let oa = a.advance_to(strain).unwrap();
            let ob = b.advance_to(strain).unwrap();
            let expected = r * oa.stress * r.transpose();
            let scale = oa.stress.amax();
            assert!(
                (ob.stress - expected).amax() < 1e-9 * scale,
                "strain {strain}"
            );
            assert!((ob.eta12 - oa.eta12).abs() < 1e-9 * oa.eta12);
        }
        assert_eq!(a.steps, b.steps);
        // The shift of B has moved along −z only, by the strain times the box height.
        assert!(b.cell.shift.x.abs() < 1e-12);
    }

    /// Every particle moved by `dy` along the gradient, across the boundary through the
    /// Lees–Edwards image (a translation of the sheared lattice of images).
    fn translated(p: &[Vector3<f64>], cell: &LeesEdwardsBox, dy: f64) -> Vec<Vector3<f64>> {
        p.iter()
            .map(|x| cell.wrap_position(&(x + Vector3::new(0.0, dy, 0.0))).0)
            .collect()
    }

    #[test]
    fn a_run_translated_along_the_gradient_is_the_same_run() {
        // Galilean invariance of simple shear in a Lees–Edwards box: moving every particle
        // along g changes only the affine velocities, by a constant. Contacts across the
        // boundary and particles crossing it during a step take part (φ = 0.55, contacts
        // from strain ≈ 0.05), so the image index and the frame of the crossing particle's
        // velocity must agree in every stretch increment. LF_DEM's frames (compat mode)
        // break the invariance: the test sees it.
        let p = generate(200, 1.4, 0.55, 2).unwrap();
        let run = |crossing, dy: f64| {
            let positions = translated(&p.positions, &p.cell, dy);
            let mut sim = Simulation::new(
                p.radii.clone(),
                positions,
                p.cell.clone(),
                Hydrodynamics::default(),
                PAPER_CONTACTS,
                Numerics {
                    solver: LinearSolver::Pcg {
                        rel_tol: Some(1e-13),
                        preconditioner: Default::default(),
                    },
                    crossing,
                    ..Numerics::default()
                },
            )
            .unwrap();
            (1..=12)
                .map(|k| sim.advance_to(0.01 * k as f64).unwrap().eta12)
                .collect::<Vec<f64>>()
        };
        let worst = |crossing| {
            let (a, b) = (run(crossing, 0.0), run(crossing, 0.37 * p.cell.lengths.y));
            a.iter()
                .zip(&b)
                .map(|(x, y)| ((x - y) / x).abs())
                .fold(0.0, f64::max)
        };
        let consistent = worst(CrossingVelocity::Consistent);
        assert!(consistent < 1e-8, "consistent frames: {consistent}");
        let lfdem = worst(CrossingVelocity::LfDem);
        assert!(lfdem > 1e-6, "LF_DEM's frames: {lfdem}");
    }

    #[test]
    fn mirrored_configuration_with_minus_theta_flips_eta32() {
        // §9.10 mirror test: mirror C through the flow–gradient plane, rotate by −θ.
        let p = generate(220, 1.4, 0.3, 8).unwrap();
        let side = p.cell.lengths.z;
        let mirrored: Vec<Vector3<f64>> = p
            .positions
            .iter()
            .map(|x| p.cell.wrap_position(&Vector3::new(x.x, x.y, side - x.z)).0)
            .collect();
        let mut a = simulation(&p.radii, p.positions.clone(), &p.cell);
        let mut b = simulation(&p.radii, mirrored, &p.cell);
        a.advance_to(0.05).unwrap();
        b.advance_to(0.05).unwrap();
        a.set_flow_angle(60.0);
        b.set_flow_angle(-60.0);
        for k in 1..=5 {
            let strain = 0.05 + 0.01 * k as f64;
            let oa = a.advance_to(strain).unwrap();
            let ob = b.advance_to(strain).unwrap();
            assert!(
                (oa.eta12 - ob.eta12).abs() < 1e-9 * oa.eta12,
                "eta12 at {strain}"
            );
            assert!(
                (oa.eta32 + ob.eta32).abs() < 1e-9 * oa.eta12,
                "eta32 at {strain}"
            );
            assert!(
                oa.eta32.abs() > 1e-6,
                "a rotation by 60° makes an orthogonal stress"
            );
        }
    }

    #[test]
    fn a_zero_rotation_changes_nothing() {
        let p = generate(220, 1.4, 0.3, 4).unwrap();
        let mut a = simulation(&p.radii, p.positions.clone(), &p.cell);
        let mut b = simulation(&p.radii, p.positions.clone(), &p.cell);
        a.advance_to(0.03).unwrap();
        b.advance_to(0.03).unwrap();
        b.set_flow_angle(0.0);
        let (oa, ob) = (a.advance_to(0.06).unwrap(), b.advance_to(0.06).unwrap());
        assert_eq!(oa, ob);
    }
}

#[cfg(test)]
mod contacts {
    use super::*;
    use crate::dem::packing::generate;

    /// A seeded packing with the paper's contacts, solved exactly (momentum balance is
    /// checked to round-off).
    fn exact_dense(n: usize, phi: f64) -> Simulation {
        let p = generate(n, 1.4, phi, 2).unwrap();
        Simulation::new(
            p.radii,
            p.positions,
            p.cell,
            Hydrodynamics::default(),
            PAPER_CONTACTS,
            Numerics {
                solver: LinearSolver::Cholesky,
                ..Numerics::default()
            },
        )
        .unwrap()
    }

    #[test]
    fn a_raised_stop_flag_stops_the_preshear_before_its_first_step() {
        let mut sim = exact_dense(200, 0.45);
        let before = sim.positions.clone();
        let stop = std::sync::atomic::AtomicBool::new(true);
        let e = sim.advance_until(0.5, &stop).unwrap_err();
        assert_eq!(
            e,
            SimulationError::Stopped {
                strain: 0.0,
                steps: 0
            }
        );
        assert_eq!((sim.steps, sim.strain), (0, 0.0));
        assert_eq!(sim.positions, before, "no step was taken");
        // The same simulation then runs on as if nothing had happened.
        let go = std::sync::atomic::AtomicBool::new(false);
        let mut fresh = exact_dense(200, 0.45);
        assert_eq!(
            sim.advance_until(0.01, &go).unwrap(),
            fresh.advance_to(0.01).unwrap()
        );
    }

    #[test]
    fn a_dense_run_with_contacts_balances_momentum_and_respects_coulomb() {
        // φ = 0.55: contacts form within a few hundredths of strain (§10). Every solve must
        // balance momentum (Σ a_i u_i = 0, §9.7), every contact stay within Coulomb's limit,
        // overlaps stay small with kn = 1e4, and nothing becomes non-finite. Momentum
        // balance holds to the solver's residual: the direct solver makes it round-off.
        let mut sim = exact_dense(200, 0.55);
        let mut saw_contacts = false;
        for k in 1..=8 {
            let o = sim.advance_to(0.01 * k as f64).unwrap();
            saw_contacts |= o.contacts > 0;
            let scale: f64 = o.max_speed * 200.0;
            assert!(
                o.drag_momentum.norm() < 1e-9 * scale.max(1.0),
                "momentum {}",
                o.drag_momentum
            );
            assert!(sim.contacts_within_coulomb());
            assert!(o.min_gap > -0.05, "overlap {}", o.min_gap);
            assert!(o.stress.iter().all(|x| x.is_finite()));
            assert!(
                o.eta12 > 1.0,
                "a dense suspension is more viscous than its solvent"
            );
            assert!(
                sim.positions
                    .iter()
                    .all(|x| (0..3).all(|d| x[d] >= 0.0 && x[d] < sim.cell.lengths[d]))
            );
        }
        assert!(saw_contacts, "contacts formed");
    }

    #[test]
    fn a_dense_run_at_phi_057_survives_one_strain_unit() {
        // §9: near jamming (φ = 0.57, kn = 1e4) stresses and overlaps grow, contact networks
        // percolate; the run must go one strain unit without blow-up, every particle in the box,
        // momentum balanced, overlaps below 10 % of the mean radius. Small N keeps it a test.
        let mut sim = exact_dense(60, 0.57);
        let mut most_contacts = 0;
        for k in 1..=20 {
            let o = sim.advance_to(0.05 * k as f64).unwrap();
            most_contacts = most_contacts.max(o.contacts);
            assert!(
                o.min_gap > -0.1,
                "overlap {} at strain {}",
                o.min_gap,
                o.strain
            );
            assert!(o.stress.iter().all(|x| x.is_finite()));
            assert!(o.drag_momentum.norm() < 1e-8 * (o.max_speed * 60.0).max(1.0));
            assert!(
                sim.positions
                    .iter()
                    .all(|x| (0..3).all(|d| x[d] >= 0.0 && x[d] < sim.cell.lengths[d]))
            );
        }
        assert!((sim.strain - 1.0).abs() < 1e-8);
        assert!(
            most_contacts > 60,
            "a percolating contact network: {most_contacts}"
        );
    }
}

#[cfg(test)]
mod threads {
    use super::*;
    use crate::dem::packing::generate;

    /// Positions, stress and velocities-derived outputs of a short dense run, as bits.
    /// A φ = 0.55 packing of `n` sheared `strain` with the default numerics.
    fn sheared_default(n: usize, strain: f64) -> Simulation {
        let p = generate(n, 1.4, 0.55, 3).unwrap();
        let mut sim = Simulation::new(
            p.radii,
            p.positions,
            p.cell,
            Hydrodynamics::default(),
            PAPER_CONTACTS,
            Numerics::default(),
        )
        .unwrap();
        sim.advance_to(strain).unwrap();
        sim
    }

    fn position_bits(sim: &Simulation) -> Vec<u64> {
        sim.positions
            .iter()
            .flat_map(|x| x.iter().map(|c| c.to_bits()))
            .collect()
    }

    #[test]
    fn a_restored_state_goes_on_bit_for_bit_with_the_correctors_extrapolation() {
        // The corrector's initial guess is extrapolated from the last step's u⁺ − u⁻: that
        // is state, and a simulation restored from `state()` repeats the uninterrupted steps
        // to the bit. (After an output's zero-length step the extrapolation is not used on
        // the next step, dt having grown by more than half, so a state taken at an output,
        // as checkpoints are, would repeat the bits even without it.)
        let mut sim = sheared_default(150, 0.03);
        let state = sim.state();
        assert!(state.warm_change.is_some(), "a PCG run keeps the change");
        let mut restored = sim.clone();
        restored.restore(&state).unwrap();
        for s in [&mut sim, &mut restored] {
            s.advance_to(0.035).unwrap();
        }
        assert_eq!(position_bits(&sim), position_bits(&restored));
    }

    /// A sheared N = 150 run whose particles are sorted every `every` strain (or never).
    fn ordered_run(order: ParticleOrder, strain: f64) -> Simulation {
        ordered_run_with(order, Default::default(), strain)
    }

    /// [`ordered_run`] with this preconditioner (at the tolerance 1e-12).
    fn ordered_run_with(
        order: ParticleOrder,
        preconditioner: crate::dem::resistance::Preconditioner,
        strain: f64,
    ) -> Simulation {
        let p = generate(150, 1.4, 0.55, 3).unwrap();
        let mut sim = Simulation::new(
            p.radii,
            p.positions,
            p.cell,
            Hydrodynamics::default(),
            PAPER_CONTACTS,
            Numerics {
                particle_order: order,
                solver: LinearSolver::Pcg {
                    rel_tol: Some(1e-12),
                    preconditioner,
                },
                ..Numerics::default()
            },
        )
        .unwrap();
        sim.advance_to(strain).unwrap();
        sim
    }

    #[test]
    fn ssor_in_domains_changes_rounding_not_physics() {
        // SSOR within three domains of the sorted particles against the sequential SSOR on
        // the same sorted run: another preconditioner, the same solution to the solver's
        // tolerance, hence the same particles' paths and stress.
        let every = ParticleOrder::SpaceFilling {
            every_strain: 0.005,
        };
        let domains = crate::dem::resistance::Preconditioner::DomainSsor {
            omega: 1.0,
            domains: 3,
        };
        let mut split = ordered_run_with(every, domains, 0.02);
        let mut whole = ordered_run(every, 0.02);
        assert_eq!(split.particle_order(), whole.particle_order());
        let worst = split
            .positions
            .iter()
            .zip(&whole.positions)
            .map(|(a, b)| whole.cell.minimum_image(&(a - b)).0.norm())
            .fold(0.0, f64::max);
        assert!(worst < 1e-7, "positions differ by {worst}");
        let (a, b) = (
            split.advance_to(0.025).unwrap(),
            whole.advance_to(0.025).unwrap(),
        );
        assert!(
            (a.eta12 - b.eta12).abs() < 1e-6 * b.eta12.abs(),
            "{} vs {}",
            a.eta12,
            b.eta12
        );
        assert!((a.eta32 - b.eta32).abs() < 1e-6 * b.eta12.abs());
        assert_eq!(a.contacts, b.contacts);
        // The matrix was cut: three domains, and blocks between them.
        let m = &split.spare_matrix;
        assert_eq!(m.block_rows().domains(), 3);
    }

    #[test]
    fn sorting_the_particles_changes_rounding_not_physics() {
        // The same run with its particles sorted four times on the way and never: the same
        // particles (by original index) at the same places and the same stress, to the
        // solver's tolerance; and the sorted run's pairs read nearby slots.
        let sorted = ordered_run(
            ParticleOrder::SpaceFilling {
                every_strain: 0.005,
            },
            0.02,
        );
        let given = ordered_run(ParticleOrder::Given, 0.02);
        let order = sorted.particle_order();
        assert_eq!(order.len(), 150);
        assert!(given.particle_order().is_empty());
        let mut worst: f64 = 0.0;
        for (slot, &k) in order.iter().enumerate() {
            assert_eq!(sorted.radii[slot], given.radii[k as usize]);
            let (d, _) = given
                .cell
                .minimum_image(&(sorted.positions[slot] - given.positions[k as usize]));
            worst = worst.max(d.norm());
        }
        assert!(worst < 1e-7, "positions differ by {worst}");
        // Unsorting puts every particle back in its original slot.
        let mut back = sorted.clone();
        back.unsort_particles();
        assert!(back.particle_order().is_empty());
        assert_eq!(back.radii, given.radii);
        for (slot, &k) in order.iter().enumerate() {
            assert_eq!(back.positions[k as usize], sorted.positions[slot]);
        }
        let (a, b) = (
            sorted.clone().advance_to(0.02).unwrap(),
            given.clone().advance_to(0.02).unwrap(),
        );
        assert!(
            (a.eta12 - b.eta12).abs() < 1e-6 * b.eta12.abs(),
            "{} vs {}",
            a.eta12,
            b.eta12
        );
        assert!((a.eta32 - b.eta32).abs() < 1e-6 * b.eta12.abs());
        assert_eq!(a.contacts, b.contacts);
        assert!(
            sorted.pair_index_spread() < given.pair_index_spread() / 2.0,
            "{} vs {}",
            sorted.pair_index_spread(),
            given.pair_index_spread()
        );
    }

    #[test]
    fn a_state_taken_after_a_sort_goes_on_bit_for_bit_in_a_fresh_simulation() {
        // The checkpoint carries the order; a simulation built afresh from the packing (its
        // particles in the given order) takes it on, and both sort again at 0.03.
        let every = ParticleOrder::SpaceFilling {
            every_strain: 0.015,
        };
        let mut sim = ordered_run(every, 0.02);
        let state = sim.state();
        assert!(!state.order.is_empty());
        let mut fresh = ordered_run(every, 0.0);
        fresh.restore(&state).unwrap();
        assert_eq!(fresh.radii, sim.radii);
        for s in [&mut sim, &mut fresh] {
            s.advance_to(0.035).unwrap();
        }
        assert_eq!(sim.particle_order(), fresh.particle_order());
        assert_eq!(position_bits(&sim), position_bits(&fresh));
        // A given-order state restored into a sorted simulation puts the radii back.
        let given = ordered_run(ParticleOrder::Given, 0.0);
        let mut back = sim.clone();
        back.restore(&given.state()).unwrap();
        assert_eq!(back.radii, given.radii);
        assert!(back.particle_order().is_empty());
        // A state whose order is not a permutation is refused.
        let mut bad = sim.state();
        bad.order[1] = bad.order[0];
        assert!(fresh.restore(&bad).unwrap_err().contains("order"));
    }

    #[test]
    fn the_extrapolated_guess_saves_corrector_iterations() {
        // Measured at N = 2000 (docs/dem-engine.md): 28.9 → 21.0 corrector iterations per
        // solve at rtol 1e-6. Here: the same steps with the extrapolation dropped before
        // every step need more corrector iterations.
        let mut with = sheared_default(150, 0.03);
        let mut without = with.clone();
        with.reset_timings();
        without.reset_timings();
        while with.strain < 0.04 - 1e-8 {
            with.step(0.04 - with.strain, false).unwrap();
        }
        while without.strain < 0.04 - 1e-8 {
            without.warm_change = None;
            without.step(0.04 - without.strain, false).unwrap();
        }
        let per_solve = |s: &Simulation| {
            let (solves, iterations) = s.timings.solver.corrector;
            iterations as f64 / solves as f64
        };
        assert!(
            per_solve(&with) < 0.9 * per_solve(&without),
            "corrector iterations per solve {} with, {} without the extrapolation",
            per_solve(&with),
            per_solve(&without)
        );
    }

    fn run_bits(threads: usize, solver: LinearSolver) -> Vec<u64> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let p = generate(300, 1.4, 0.55, 6).unwrap();
            let mut sim = Simulation::new(
                p.radii,
                p.positions,
                p.cell,
                Hydrodynamics::default(),
                PAPER_CONTACTS,
                Numerics {
                    solver,
                    ..Numerics::default()
                },
            )
            .unwrap();
            sim.set_task_sizes(TaskSizes::ONE_CHUNK);
            let mut bits = Vec::new();
            for k in 1..=3 {
                let o = sim.advance_to(0.01 * k as f64).unwrap();
                bits.extend(o.stress.iter().map(|x| x.to_bits()));
                bits.extend([
                    o.eta12_c.to_bits(),
                    o.max_speed.to_bits(),
                    o.contacts as u64,
                ]);
            }
            bits.extend(
                sim.positions
                    .iter()
                    .flat_map(|x| x.iter().map(|c| c.to_bits())),
            );
            bits.push(sim.steps);
            bits
        })
    }

    #[test]
    fn one_and_two_threads_give_the_same_bits() {
        // Tasks of one chunk (64 particles or pairs): several tasks per loop, so two threads
        // do split the work; the results must not depend on it (checkpoint/resume relies on
        // runs being reproducible to the bit).
        let jacobi = LinearSolver::Pcg {
            rel_tol: None,
            preconditioner: crate::dem::resistance::Preconditioner::BlockJacobi,
        };
        let domains = LinearSolver::Pcg {
            rel_tol: None,
            preconditioner: crate::dem::resistance::Preconditioner::DomainSsor {
                omega: 1.0,
                domains: 3,
            },
        };
        for solver in [LinearSolver::PCG, jacobi, LinearSolver::Cholesky, domains] {
            let one = run_bits(1, solver);
            let two = run_bits(2, solver);
            assert_eq!(one.len(), two.len());
            assert!(one == two, "{solver:?}: 1 and 2 threads differ");
            let again = run_bits(2, solver);
            assert!(two == again, "{solver:?}: two runs on 2 threads differ");
        }
    }
}

#[cfg(test)]
mod saved_stretch {
    use super::*;
    use crate::dem::packing::generate;

    /// The step before session 9 saved stretches in passes of their own over the pair
    /// list: before the predictor's update, every contact's stretch; after it, zero for
    /// the contacts it formed; after the corrector's, none. The updates now do it pair by
    /// pair ([`Saved`]); this is the old sequence, with `Saved::Keep` updates.
    fn old_update(
        sim: &mut Simulation,
        positions: &[Vector3<f64>],
        motion: Motion<'_>,
        dt: f64,
        phase: Saved,
    ) -> Vec<Geometry> {
        if phase == Saved::Predictor {
            for p in &mut sim.pairs {
                p.saved = p.contact.map(|c| c.stretch);
            }
        }
        let mut geometry = Vec::new();
        sim.update_pairs_into(positions, Some(motion), dt, Saved::Keep, &mut geometry)
            .unwrap();
        for p in &mut sim.pairs {
            match phase {
                Saved::Predictor if p.saved.is_none() && p.contact.is_some() => {
                    p.saved = Some(Vector3::zeros());
                }
                Saved::Corrector => p.saved = None,
                _ => {}
            }
        }
        geometry
    }

    #[test]
    fn the_updates_save_stretches_as_the_separate_passes_did() {
        // A sheared dense box, then a predictor and a corrector update with random
        // velocities large enough that pairs leave, contacts form and contacts break, in
        // both pair-list modes: pairs, geometry and the largest sliding speed bit for bit
        // (`{:?}` prints every f64 exactly) against the old sequence.
        for list in [PairList::Stable, PairList::LfDem] {
            let p = generate(200, 1.4, 0.55, 3).unwrap();
            let numerics = Numerics {
                pair_list: list,
                ..Numerics::default()
            };
            let mut sim = Simulation::new(
                p.radii,
                p.positions,
                p.cell,
                Hydrodynamics::default(),
                PAPER_CONTACTS,
                numerics,
            )
            .unwrap();
            sim.advance_to(0.2).unwrap();
            let n = sim.radii.len();
            let mut rng = crate::dem::rng::Rng::new(11);
            let mut random = |scale: f64| -> Vec<Vector3<f64>> {
                (0..n)
                    .map(|_| {
                        Vector3::new(rng.uniform(), rng.uniform(), rng.uniform())
                            .map(|c| scale * (2.0 * c - 1.0))
                    })
                    .collect()
            };
            let (velocity, spin) = (random(3.0), random(3.0));
            let dt = 0.01;
            let start = sim.positions.clone();
            let moved: Vec<Vector3<f64>> = start
                .iter()
                .zip(&velocity)
                .map(|(x, v)| sim.cell.wrap_position(&(x + v * dt)).0)
                .collect();
            let geometry = sim.geometries(&start);
            let contacts_before = sim.pairs.iter().filter(|p| p.contact.is_some()).count();
            let (mut old, mut new) = (sim.clone(), sim);
            let g_old = old_update(
                &mut old,
                &moved,
                (&velocity, &spin, &geometry),
                dt,
                Saved::Predictor,
            );
            let mut g_new = Vec::new();
            new.update_pairs_into(
                &moved,
                Some((&velocity, &spin, &geometry)),
                dt,
                Saved::Predictor,
                &mut g_new,
            )
            .unwrap();
            let same = |a: &Simulation, b: &Simulation, ga: &[Geometry], gb: &[Geometry]| {
                assert_eq!(
                    format!("{:?}", a.pairs),
                    format!("{:?}", b.pairs),
                    "{list:?}"
                );
                assert_eq!(format!("{ga:?}"), format!("{gb:?}"), "{list:?}");
                assert_eq!(a.max_sliding.to_bits(), b.max_sliding.to_bits());
            };
            same(&old, &new, &g_old, &g_new);
            // The update did what the test needs: pairs left, contacts formed.
            assert!(new.pairs.len() < geometry.len(), "{list:?}: no pair left");
            assert!(
                new.pairs
                    .iter()
                    .any(|p| p.contact.is_some() && p.saved == Some(Vector3::zeros())),
                "{list:?}: no contact formed"
            );
            assert!(contacts_before > 0, "{list:?}: no contact to save");
            // The corrector, back from the moved positions with the predicted geometry.
            let back: Vec<Vector3<f64>> = moved
                .iter()
                .zip(&spin)
                .map(|(x, v)| new.cell.wrap_position(&(x + v * dt)).0)
                .collect();
            let g_old = old_update(
                &mut old,
                &back,
                (&spin, &velocity, &g_old),
                dt,
                Saved::Corrector,
            );
            let predicted = g_new.clone();
            new.update_pairs_into(
                &back,
                Some((&spin, &velocity, &predicted)),
                dt,
                Saved::Corrector,
                &mut g_new,
            )
            .unwrap();
            same(&old, &new, &g_old, &g_new);
            assert!(new.pairs.iter().all(|p| p.saved.is_none()));
        }
    }
}
