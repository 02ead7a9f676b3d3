//! Typed plans: what a validated job asks of its engine, resolved once.
//!
//! [`crate::job::parse`] (and [`crate::job::from_value`]) return a [`Job`]: the canonical
//! spec (every default filled in; what is stored, hashed and shown) together with its
//! content hash and its [`Plan`], one variant per kind. A plan holds the physics and numerics
//! the engine runs with, already resolved from the spec's optional blocks and defaults, so
//! that the engine, the CLI, the API and the provenance all read the same values and none
//! re-derives them:
//!
//! | variant | holds | read by |
//! |---|---|---|
//! | [`Plan::Gw`]([`GwPlan`]) | φ, model parameters (α0, χ0, β, φ_rcp, φ_J, method), tolerance, preshear, angles, output strains | `model::solve`, provenance |
//! | [`Plan::Dem`]([`DemPlan`]) | φ, the packing ([`Packing`]), preshear and branch output strains, [`Hydrodynamics`] (lubrication modes, contact damping), [`ContactLaw`] (starting kn, kt, μ), [`StiffnessTuning`], [`Numerics`] (step size, linear solver, stresslet and dashpot forms), [`Replicas`], checkpoint spacing | `dem::job::solve`, provenance |
//! | [`Plan::Experiment`]([`ExperimentPlan`]) | the conversion set-up: rate, preshear strain, strain, angles, [`Instrument`] geometry (plate area, gap, stroke, first usable strain), [`Sample`] (η0) | uploads (API), `shearlab convert`, the trajectory |
//! | [`Plan::Fit`]([`FitPlan`]) | φ, the fixed GW parameters, the freed ones with start and bounds, the quantities and normalisation, the target's data, the iteration cap | `fit::fit`, provenance |
//!
//! The predicates that turn a DEM spec into its configuration (LF_DEM compatibility mode,
//! contact damping, "auto" stiffnesses) live here only, in [`DemPlan::resolve`].
//!
//! A DEM job is made of *tracks* ([`Track`]): one replica's preshear, or one (angle,
//! replica) branch started from that replica's preshear state. A track is the unit an
//! executor runs and checkpoints; its [`Track::name`] is the checkpoint key.
//!
//! Adding a kind (a fit, say) means a variant here with its plan struct, its resolution in
//! [`Plan::resolve`], and an arm in the engine; the spec's JSON and hash stay as they are.

use std::fmt;
use std::ops::Deref;
use std::str::FromStr;

use super::experiment::{Instrument, Sample};
use super::{
    Compat, ContactDampingSpec, GwParams, JobSpec, Kind, LubricationSpec, ParticleCount, Preshear,
    Stiffness,
};
use crate::dem::contact::ContactLaw;
use crate::dem::lubrication::LubricationModel;
use crate::dem::resistance::{ContactDamping, Hydrodynamics};
use crate::dem::simulation::Numerics;

/// A validated job: the canonical spec, its content hash and its plan.
///
/// It reads as its spec (`job.phi`, `job.protocol`, through `Deref`), since the spec is what
/// a person wrote; what to compute is in [`Job::plan`].
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    spec: JobSpec,
    hash: String,
    plan: Plan,
}

impl Job {
    /// Resolve the plan of a spec that has its defaults filled in and passed validation;
    /// `None` if it did not (a missing block the rules should have refused).
    pub(super) fn new(spec: JobSpec) -> Option<Job> {
        let plan = Plan::resolve(&spec)?;
        let hash = super::content_hash(&spec);
        Some(Job { spec, hash, plan })
    }

    /// The canonical spec (stored, shown, serialised).
    pub fn spec(&self) -> &JobSpec {
        &self.spec
    }

    pub fn into_spec(self) -> JobSpec {
        self.spec
    }

    /// SHA-256 of the canonical physics ([`super::content_hash`]).
    pub fn hash(&self) -> &str {
        &self.hash
    }

    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    pub fn into_plan(self) -> Plan {
        self.plan
    }

    /// Point a simulation's state file at `path` (a server's resolved, checked file for the
    /// spec's `dem.initial`, see `dem::initial`); the spec and hash keep the name given.
    pub fn locate_initial(&mut self, path: String) {
        if let Plan::Dem(DemPlan {
            packing: Packing::File(file),
            ..
        }) = &mut self.plan
        {
            *file = path;
        }
    }
}

impl Deref for Job {
    type Target = JobSpec;

    fn deref(&self) -> &JobSpec {
        &self.spec
    }
}

/// What a job asks, per kind.
#[derive(Debug, Clone, PartialEq)]
pub enum Plan {
    Gw(GwPlan),
    Dem(DemPlan),
    Experiment(ExperimentPlan),
    Fit(FitPlan),
}

impl Plan {
    pub fn kind(&self) -> Kind {
        match self {
            Plan::Gw(_) => Kind::Gw,
            Plan::Dem(_) => Kind::Dem,
            Plan::Experiment(_) => Kind::Experiment,
            Plan::Fit(_) => Kind::Fit,
        }
    }

    pub fn gw(&self) -> Option<&GwPlan> {
        match self {
            Plan::Gw(p) => Some(p),
            _ => None,
        }
    }

    pub fn dem(&self) -> Option<&DemPlan> {
        match self {
            Plan::Dem(p) => Some(p),
            _ => None,
        }
    }

    pub fn fit(&self) -> Option<&FitPlan> {
        match self {
            Plan::Fit(p) => Some(p),
            _ => None,
        }
    }

    pub fn experiment(&self) -> Option<&ExperimentPlan> {
        match self {
            Plan::Experiment(p) => Some(p),
            _ => None,
        }
    }

    fn resolve(spec: &JobSpec) -> Option<Plan> {
        Some(match spec.kind {
            Kind::Gw => Plan::Gw(GwPlan::resolve(spec)?),
            Kind::Dem => Plan::Dem(DemPlan::resolve(spec)?),
            Kind::Experiment => Plan::Experiment(ExperimentPlan::resolve(spec)?),
            Kind::Fit => Plan::Fit(FitPlan::resolve(spec)?),
        })
    }
}

/// A GW model job.
#[derive(Debug, Clone, PartialEq)]
pub struct GwPlan {
    pub phi: f64,
    /// Model parameters and solution method.
    pub params: GwParams,
    /// Relative tolerance of the adaptive integrator (the exact method ignores it).
    pub tolerance: f64,
    pub preshear: Preshear,
    pub theta_deg: Vec<f64>,
    /// Strain after the rotation.
    pub strain: f64,
    /// Output strains after the rotation, increasing (a grid starts with 0 = γ 0⁺).
    pub output_strains: Vec<f64>,
    /// `protocol.mirror`, and per angle the angle it is derived from by the mirror rule
    /// (`None`: computed; [`super::reuse::mirror_sources`]).
    pub mirror: bool,
    pub mirror_of: Vec<Option<usize>>,
    /// `protocol.programs` with each segment's output strains; empty for a θ job, whose
    /// programs [`GwPlan::spelled_programs`] gives.
    pub programs: Vec<super::program::ProgramPlan>,
    /// Per program, the program it is derived from by the mirror rule (`None`: computed;
    /// [`super::reuse::program_mirror_sources`]).
    pub program_mirror_of: Vec<Option<usize>>,
}

impl GwPlan {
    /// The programs this plan runs: its own, or for a θ job the one-segment programs it
    /// spells (shear along each θ, reporting at `output_strains`).
    pub fn spelled_programs(&self) -> Vec<super::program::ProgramPlan> {
        if !self.programs.is_empty() {
            return self.programs.clone();
        }
        super::program::theta_programs(&self.theta_deg, self.strain)
            .into_iter()
            .map(|p| super::program::ProgramPlan {
                label: None,
                segments: p
                    .segments
                    .into_iter()
                    .map(|segment| super::program::SegmentPlan {
                        segment,
                        outputs: self.output_strains.clone(),
                    })
                    .collect(),
            })
            .collect()
    }

    fn resolve(spec: &JobSpec) -> Option<GwPlan> {
        Some(GwPlan {
            phi: spec.phi,
            params: spec.gw?,
            tolerance: spec.tolerance?,
            preshear: spec.protocol.preshear,
            theta_deg: spec.protocol.theta_deg.0.clone(),
            strain: spec.protocol.theta_strain(),
            // A program job's strains are its segments' (`programs`).
            output_strains: if spec.protocol.has_programs() {
                Vec::new()
            } else {
                spec.output.strains(spec.protocol.theta_strain())
            },
            mirror: spec.protocol.mirror != Some(false),
            mirror_of: super::reuse::mirror_sources(
                &spec.protocol.theta_deg.0,
                spec.protocol.mirror != Some(false),
            ),
            programs: spec
                .protocol
                .programs
                .iter()
                .flatten()
                .map(|p| super::program::ProgramPlan::resolve(p, &spec.output))
                .collect(),
            program_mirror_of: super::reuse::program_mirror_sources(
                spec.protocol.programs.as_deref().unwrap_or(&[]),
                spec.protocol.mirror != Some(false),
            ),
        })
    }
}

/// A freed parameter of a fit, resolved: start and bounds.
#[derive(Debug, Clone, PartialEq)]
pub struct Freed {
    /// One of [`super::fit::PARAMETERS`].
    pub name: &'static str,
    pub start: f64,
    pub min: f64,
    pub max: f64,
    /// A series fit's per-target parameter: the index of its target (`None`: shared).
    pub target: Option<usize>,
}

impl Freed {
    /// Its name in results: `beta`, or `beta[1]` for target 1's own β.
    pub fn label(&self) -> String {
        match self.target {
            None => self.name.to_string(),
            Some(k) => format!("{}[{k}]", self.name),
        }
    }
}

/// One target of a series fit.
#[derive(Debug, Clone, PartialEq)]
pub struct Member {
    pub target: String,
    pub phi: f64,
    /// Per-target parameters held at a value (a profile of one of them).
    pub held: Vec<(&'static str, f64)>,
}

/// A fit of the GW model to a target's data.
#[derive(Debug, Clone, PartialEq)]
pub struct FitPlan {
    pub phi: f64,
    /// The GW parameters: the fixed ones at their values, the freed ones at their start.
    pub params: GwParams,
    /// The freed parameters in the order of [`super::fit::PARAMETERS`], the shared ones
    /// first, then each per-target one for every target in turn.
    pub freed: Vec<Freed>,
    /// A series fit's targets (empty for one target): every angle is solved at its
    /// target's φ with its target's parameters.
    pub members: Vec<Member>,
    pub preshear: Preshear,
    /// η12 and/or η32, in that order.
    pub quantities: Vec<super::fit::FitQuantity>,
    pub normalised: bool,
    /// The data fitted (only the selected angles and strains).
    pub data: super::fit::FitData,
    pub max_iterations: u32,
    /// The target's id (or file), or a series' ids.
    pub target: super::fit::FitTarget,
    /// How the minimum is searched for.
    pub search: SearchPlan,
    /// The bootstrap's (samples, seed), if asked for.
    pub bootstrap: Option<(u32, u64)>,
    /// For a target that ran flow programs, per series of `data.angles` its program with
    /// the series' own segment strains as outputs (the model is run along it); empty for a
    /// θ target.
    pub programs: Vec<super::program::ProgramPlan>,
}

/// A fit's search: from the start alone (`starts` = 1, no seed) or from a seeded design.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchPlan {
    pub global: bool,
    pub starts: u32,
    pub seed: u64,
    pub max_evaluations: u64,
}

impl FitPlan {
    /// The target (index into `members`) of data series `i`: 0 for one target.
    pub fn member_of(&self, i: usize) -> usize {
        self.data.angles[i].target.map_or(0, |k| k as usize)
    }

    /// φ at which data series `i` is solved.
    pub fn phi_of(&self, i: usize) -> f64 {
        self.members
            .get(self.member_of(i))
            .map_or(self.phi, |m| m.phi)
    }

    /// The GW parameters of target `k` at freed values `p`: the fixed ones, the shared
    /// freed ones and its own.
    pub fn params_for(&self, k: usize, p: &[f64]) -> GwParams {
        let mut params = self.params;
        if let Some(m) = self.members.get(k) {
            for (name, v) in &m.held {
                super::fit::set(&mut params, name, *v);
            }
        }
        for (f, v) in self.freed.iter().zip(p) {
            if f.target.is_none_or(|t| t == k) {
                super::fit::set(&mut params, f.name, *v);
            }
        }
        params
    }

    /// Hold freed parameter `f` at `v` (a profile point): its target's alone when it is
    /// per target.
    pub fn hold(&mut self, f: &Freed, v: f64) {
        match f.target.and_then(|k| self.members.get_mut(k)) {
            Some(m) => {
                m.held.retain(|(n, _)| *n != f.name);
                m.held.push((f.name, v));
            }
            None => super::fit::set(&mut self.params, f.name, v),
        }
    }

    fn resolve(spec: &JobSpec) -> Option<FitPlan> {
        let fit = spec.fit.as_ref()?;
        let mut params = spec.gw?;
        let mut freed = Vec::new();
        let per_target = |name: &str| {
            fit.per_target
                .as_ref()
                .is_some_and(|list| list.iter().any(|n| n == name))
        };
        let members: Vec<Member> = fit
            .data
            .as_ref()?
            .targets
            .iter()
            .flatten()
            .map(|m| Member {
                target: m.target.clone(),
                phi: m.phi,
                held: Vec::new(),
            })
            .collect();
        for name in super::fit::PARAMETERS {
            if let Some(p) = fit.parameters.get(name) {
                let start = p.start?;
                super::fit::set(&mut params, name, start);
                let targets: Vec<Option<usize>> = if per_target(name) && !members.is_empty() {
                    (0..members.len()).map(Some).collect()
                } else {
                    vec![None]
                };
                for target in targets {
                    freed.push(Freed {
                        name,
                        start,
                        min: p.min?,
                        max: p.max?,
                        target,
                    });
                }
            }
        }
        // The shared parameters first (a stable sort keeps PARAMETERS' order).
        freed.sort_by_key(|f| f.target.is_some());
        let mut quantities = fit.fit_to.quantities.clone();
        quantities.sort_by_key(|q| *q as u8);
        let data = fit.data.clone()?;
        let programs = match &spec.protocol.programs {
            None => Vec::new(),
            Some(list) => data
                .angles
                .iter()
                .map(|a| fitted_program(list.get(a.program? as usize)?, a))
                .collect::<Option<Vec<_>>>()?,
        };
        Some(FitPlan {
            phi: spec.phi,
            params,
            freed,
            members,
            preshear: spec.protocol.preshear,
            quantities,
            normalised: fit.fit_to.normalised,
            data,
            programs,
            max_iterations: fit.max_iterations?,
            target: fit.target.clone(),
            bootstrap: match fit.bootstrap {
                Some(b) => Some((b.samples, b.seed?)),
                None => None,
            },
            search: {
                let global = fit.search? == super::fit::FitSearch::Global;
                SearchPlan {
                    global,
                    starts: if global { fit.starts? } else { 1 },
                    seed: fit.seed.unwrap_or(0),
                    max_evaluations: fit.max_evaluations?,
                }
            },
        })
    }
}

/// `program` reporting at the segment strains of a fitted series (every segment, those
/// with no data point too, is run: it carries the state on).
fn fitted_program(
    program: &super::program::Program,
    a: &super::fit::FitAngle,
) -> Option<super::program::ProgramPlan> {
    let (segment, within) = (a.segment.as_ref()?, a.segment_strain.as_ref()?);
    let mut segments: Vec<super::program::SegmentPlan> = program
        .segments
        .iter()
        .map(|s| super::program::SegmentPlan {
            segment: s.clone(),
            outputs: Vec::new(),
        })
        .collect();
    for (&j, &g) in segment.iter().zip(within) {
        segments.get_mut(j as usize)?.outputs.push(g);
    }
    Some(super::program::ProgramPlan {
        label: program.label.clone(),
        segments,
    })
}

/// Where a simulation's particles come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Packing {
    /// Generated bidisperse packings, replica r with seed `seed + r`.
    Generated {
        n: usize,
        size_ratio: f64,
        seed: u64,
    },
    /// An LF_DEM configuration file (one replica; `n` and the radii are the file's).
    File(String),
}

/// Which contact stiffnesses are tuned during the run (`"auto"`), from the starting values
/// of the plan's [`ContactLaw`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StiffnessTuning {
    pub kn: bool,
    pub kt: bool,
}

impl StiffnessTuning {
    pub fn any(self) -> bool {
        self.kn || self.kt
    }
}

/// How many replicas run: `asked`, or with a `tolerance` (standard error of η12/η12_SS)
/// as many as it needs, at most `max`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Replicas {
    pub asked: u32,
    pub max: u32,
    pub tolerance: Option<f64>,
}

impl Replicas {
    /// Replicas of the first round: a tolerance's pilot needs two to measure an error.
    pub fn pilot(self) -> u32 {
        match self.tolerance {
            Some(_) => self.asked.max(2).min(self.max.max(2)),
            None => self.asked,
        }
    }
}

/// Starting stiffnesses of `"auto"` (LF_DEM's tuning starts there).
pub const AUTO_KN: f64 = 1e4;
pub const AUTO_KT: f64 = 5e3;

/// LF_DEM's default contact relaxation time (its compatibility mode's dashpot).
pub const LFDEM_CONTACT_RELAXATION_TIME: f64 = 1e-3;

/// A particle-simulation job.
#[derive(Debug, Clone, PartialEq)]
pub struct DemPlan {
    pub phi: f64,
    pub packing: Packing,
    /// The SHA-256 the `dem.initial` file's contents must have (`dem.initial_sha256`).
    pub initial_sha256: Option<String>,
    pub preshear_strain: f64,
    /// One entry per branch: the angles of a θ job; for a program job each program's
    /// first direction (0 where it starts with force control), shown as the branch's angle.
    pub theta_deg: Vec<f64>,
    /// Strain after the rotation (a θ job; the longest program's for a program job).
    pub strain: f64,
    /// Strain between outputs (before and after the rotation).
    pub output_every_strain: f64,
    /// Output strains of the preshear (outputs 1..=len; the last is `preshear_strain`).
    pub preshear_outputs: Vec<f64>,
    /// Output strains of a θ branch after the rotation (0⁺ first; the last is `strain`).
    pub branch_outputs: Vec<f64>,
    /// `protocol.programs`: each branch is a program (its outputs its own; docs/programs.md).
    pub programs: Option<Vec<DemProgram>>,
    /// Outputs between two checkpoints of a track.
    pub checkpoint_outputs: usize,
    pub hydrodynamics: Hydrodynamics,
    /// The contact law at the start (kn, kt tuned from there where `tuning` says so).
    pub contact: ContactLaw,
    pub tuning: StiffnessTuning,
    pub numerics: Numerics,
    pub replicas: Replicas,
    /// `compat: "lfdem"`: the reference code's numerical choices.
    pub lfdem: bool,
    /// `dem.n: "auto"`: the sizes the job may run (the packing's `n` is the first).
    pub auto_size: Option<AutoSize>,
    /// `protocol.mirror`, and per angle the angle whose branches it is derived from by the
    /// mirror rule (`None`: simulated; [`super::reuse::mirror_sources`]).
    pub mirror: bool,
    pub mirror_of: Vec<Option<usize>>,
    /// What determines a replica's preshear state, without the seed
    /// ([`super::reuse::preshear_key_base`]); `None`: its states are not kept.
    pub preshear_key: Option<String>,
}

/// CPU time per unit strain of a force-controlled DEM segment over a rate-controlled one:
/// the rate vector's extra assemblies, solves and tractions per step, at the steps per strain
/// of the rate it drives (2.5 measured at N = 500 by `shearlab bench dem --force-control`,
/// docs/benchmarks.md).
pub const FORCE_CONTROL_STRAIN_COST: f64 = 2.5;

/// A program run as a DEM branch: its outputs every `output_every_strain` of each
/// segment's own strain (0⁺ first, the segment's end last), as program strain and as
/// (segment, segment strain).
#[derive(Debug, Clone, PartialEq)]
pub struct DemProgram {
    pub program: super::program::Program,
    /// Output strains since the program's start, in order.
    pub strains: Vec<f64>,
    /// Per output: its segment and strain since the segment's start.
    pub at: Vec<(usize, f64)>,
    /// Per segment: the program strain where it starts (the sum of those before it).
    pub segment_starts: Vec<f64>,
}

impl DemProgram {
    fn resolve(program: &super::program::Program, every: f64) -> DemProgram {
        let (mut strains, mut at, mut segment_starts) = (Vec::new(), Vec::new(), Vec::new());
        let mut origin = 0.0;
        for (j, segment) in program.segments.iter().enumerate() {
            segment_starts.push(origin);
            let strain = segment.strain();
            let outputs = (strain / every).round().max(1.0) as usize;
            for k in 0..=outputs {
                // The last output lands exactly on the segment's end.
                let s = if k == outputs {
                    strain
                } else {
                    every * k as f64
                };
                strains.push(origin + s);
                at.push((j, s));
            }
            origin += strain;
        }
        DemProgram {
            program: program.clone(),
            strains,
            at,
            segment_starts,
        }
    }
}

/// `dem.n: "auto"`: sizes `start`, 2 × `start`, 4 × `start`, … up to `max`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AutoSize {
    pub start: usize,
    pub max: usize,
}

impl AutoSize {
    /// Every size the job may run, in order (at least two: validation asks max ≥ 2 start).
    pub fn sizes(self) -> Vec<usize> {
        let mut sizes = vec![self.start.max(1)];
        while let Some(&last) = sizes.last() {
            if 2 * last > self.max {
                break;
            }
            sizes.push(2 * last);
        }
        sizes
    }
}

impl DemPlan {
    /// The DEM configuration of a spec: every predicate on `compat`, `contact_damping` and
    /// the stiffnesses is here.
    fn resolve(spec: &JobSpec) -> Option<DemPlan> {
        let d = spec.dem.as_ref()?;
        let Preshear::Strain(preshear) = spec.protocol.preshear else {
            return None;
        };
        let lfdem = d.compat == Some(Compat::Lfdem);
        let kn = d.kn.initial(AUTO_KN);
        let kt = d.kt.initial(AUTO_KT);
        let damping = match d.contact_damping {
            ContactDampingSpec::FrozenLubrication if lfdem => ContactDamping::RelaxationTime {
                tau_n: LFDEM_CONTACT_RELAXATION_TIME,
                kn,
            },
            ContactDampingSpec::FrozenLubrication => ContactDamping::FrozenLubrication,
            ContactDampingSpec::RelaxationTime(tau_n) => {
                ContactDamping::RelaxationTime { tau_n, kn }
            }
        };
        let hydrodynamics = Hydrodynamics {
            model: match d.lubrication {
                LubricationSpec::Full => LubricationModel::Full,
                LubricationSpec::Normal => LubricationModel::Normal,
            },
            damping,
            ..Hydrodynamics::default()
        };
        // Compat: LF_DEM's stresslet, dashpot right-hand side, crossing velocities and pair
        // list (docs/dem-lfdem.md).
        let numerics = if lfdem {
            Numerics::lfdem(d.max_displacement)
        } else {
            Numerics {
                disp_max: d.max_displacement,
                ..Numerics::default()
            }
        };
        let every = d.output_every_strain;
        let programs: Option<Vec<DemProgram>> = spec
            .protocol
            .programs
            .as_ref()
            .map(|ps| ps.iter().map(|p| DemProgram::resolve(p, every)).collect());
        let strain = match &programs {
            Some(ps) => ps.iter().map(|p| p.program.strain()).fold(0.0, f64::max),
            None => spec.protocol.theta_strain(),
        };
        let intervals = (preshear / every).round().max(1.0) as usize;
        let outputs = (strain / every).round().max(1.0) as usize;
        // The last output lands exactly on the end strain.
        let preshear_outputs = (1..=intervals)
            .map(|k| {
                if k == intervals {
                    preshear
                } else {
                    every * k as f64
                }
            })
            .collect();
        let branch_outputs = (0..=outputs)
            .map(|k| {
                if k == outputs {
                    strain
                } else {
                    every * k as f64
                }
            })
            .collect();
        Some(DemPlan {
            phi: spec.phi,
            packing: match &d.initial {
                Some(path) => Packing::File(path.clone()),
                None => Packing::Generated {
                    n: d.n.first(d),
                    size_ratio: d.size_ratio,
                    seed: d.seed,
                },
            },
            initial_sha256: d.initial_sha256.clone(),
            preshear_strain: preshear,
            theta_deg: match &programs {
                Some(ps) => ps
                    .iter()
                    .map(|p| {
                        p.program
                            .segments
                            .first()
                            .and_then(|s| s.start_direction_deg())
                            .unwrap_or(0.0)
                    })
                    .collect(),
                None => spec.protocol.theta_deg.0.clone(),
            },
            strain,
            output_every_strain: every,
            preshear_outputs,
            branch_outputs,
            checkpoint_outputs: ((d.checkpoint_every_strain / every).round() as usize).max(1),
            hydrodynamics,
            contact: ContactLaw { kn, kt, mu: d.mu },
            tuning: StiffnessTuning {
                kn: d.kn == Stiffness::Auto,
                kt: d.kt == Stiffness::Auto,
            },
            numerics,
            replicas: Replicas {
                asked: d.replicas,
                max: d.max_replicas,
                tolerance: spec.tolerance,
            },
            lfdem,
            auto_size: (d.n == ParticleCount::Auto).then(|| AutoSize {
                start: d.n.first(d),
                max: d.max_n.unwrap_or(super::DEFAULT_MAX_N),
            }),
            mirror: spec.protocol.mirror != Some(false),
            mirror_of: match &spec.protocol.programs {
                Some(ps) => {
                    super::reuse::program_mirror_sources(ps, spec.protocol.mirror != Some(false))
                }
                None => super::reuse::mirror_sources(
                    &spec.protocol.theta_deg.0,
                    spec.protocol.mirror != Some(false),
                ),
            },
            programs,
            // A size study runs other sizes than the spec's: its states are not kept.
            preshear_key: if d.n == ParticleCount::Auto {
                None
            } else {
                super::reuse::preshear_key_base(spec)
            },
        })
    }

    /// Every track of replicas `0..replicas` that is simulated: the preshears, then the
    /// branches of the simulated angles angle-major (a mirrored angle has no track of its
    /// own: its series is derived from its source angle's).
    pub fn tracks(&self, replicas: u32) -> impl Iterator<Item = Track> + '_ {
        let preshears = (0..replicas).map(|replica| Track::Preshear { replica });
        let branches = self.simulated_angles().flat_map(move |angle| {
            (0..replicas).map(move |replica| Track::Branch { replica, angle })
        });
        preshears.chain(branches)
    }

    /// Output strains of branch `angle` (since the rotation, or the program's start).
    pub fn outputs_of(&self, angle: usize) -> &[f64] {
        match &self.programs {
            Some(ps) => &ps[angle].strains,
            None => &self.branch_outputs,
        }
    }

    /// Strain of branch `angle` after the rotation (a program's whole strain).
    pub fn branch_strain(&self, angle: usize) -> f64 {
        match &self.programs {
            Some(ps) => ps[angle].program.strain(),
            None => self.strain,
        }
    }

    /// The mean over simulated branches of their strain in rate-controlled equivalents: a
    /// force-controlled segment's strain costs [`FORCE_CONTROL_STRAIN_COST`] of a
    /// rate-controlled one (the cost estimate's unit).
    pub fn mean_branch_work_strain(&self) -> f64 {
        let angles: Vec<usize> = self.simulated_angles().collect();
        if angles.is_empty() {
            return 0.0;
        }
        let work = |a: usize| match &self.programs {
            Some(ps) => ps[a]
                .program
                .segments
                .iter()
                .map(|s| match s {
                    super::program::Segment::Force(_) => FORCE_CONTROL_STRAIN_COST * s.strain(),
                    _ => s.strain(),
                })
                .sum(),
            None => self.strain,
        };
        angles.iter().map(|&a| work(a)).sum::<f64>() / angles.len() as f64
    }

    /// Strain of every simulated branch of one replica.
    pub fn simulated_branch_strain(&self) -> f64 {
        self.simulated_angles().map(|a| self.branch_strain(a)).sum()
    }

    /// Indices of the angles whose branches are simulated.
    pub fn simulated_angles(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.theta_deg.len()).filter(|&a| self.mirror_of[a].is_none())
    }

    /// The content hash of replica `replica`'s preshear state, if its states are kept.
    pub fn preshear_state_hash(&self, replica: u32) -> Option<String> {
        // A file's contents are in the key (`dem.initial_sha256`); it has one replica.
        let seed = match self.packing {
            Packing::Generated { seed, .. } => seed,
            Packing::File(_) => 0,
        };
        let base = self.preshear_key.as_deref()?;
        Some(super::reuse::preshear_state_hash(base, seed, replica))
    }
}

/// One unit of a simulation an executor runs: a replica's preshear from its packing, or one
/// angle's branch from that replica's preshear state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Track {
    Preshear {
        replica: u32,
    },
    /// `angle` indexes `theta_deg`.
    Branch {
        replica: u32,
        angle: usize,
    },
}

impl Track {
    pub fn replica(self) -> u32 {
        match self {
            Track::Preshear { replica } | Track::Branch { replica, .. } => replica,
        }
    }

    /// The checkpoint key: `replica{r}/preshear` or `replica{r}/angle{a}`.
    pub fn name(self) -> String {
        self.to_string()
    }
}

impl fmt::Display for Track {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Track::Preshear { replica } => write!(f, "replica{replica}/preshear"),
            Track::Branch { replica, angle } => write!(f, "replica{replica}/angle{angle}"),
        }
    }
}

impl FromStr for Track {
    type Err = String;

    fn from_str(s: &str) -> Result<Track, String> {
        let bad = || format!("{s:?} is not replicaR/preshear or replicaR/angleA");
        let (replica, rest) = s
            .strip_prefix("replica")
            .and_then(|r| r.split_once('/'))
            .ok_or_else(bad)?;
        let replica: u32 = replica.parse().map_err(|_| bad())?;
        if rest == "preshear" {
            return Ok(Track::Preshear { replica });
        }
        let angle = rest
            .strip_prefix("angle")
            .and_then(|a| a.parse().ok())
            .ok_or_else(bad)?;
        Ok(Track::Branch { replica, angle })
    }
}

/// An experiment: how the uploaded forces become viscosities, and the stage programme.
#[derive(Debug, Clone, PartialEq)]
pub struct ExperimentPlan {
    pub phi: f64,
    /// Shear rate, 1/s.
    pub rate_per_s: f64,
    pub preshear_strain: f64,
    pub theta_deg: Vec<f64>,
    /// Strain after the rotation.
    pub strain: f64,
    /// The flow programs of a program job (`protocol.programs`; θ job: empty): one file
    /// per program.
    pub programs: Vec<super::program::Program>,
    pub instrument: Instrument,
    pub sample: Sample,
}

impl ExperimentPlan {
    fn resolve(spec: &JobSpec) -> Option<ExperimentPlan> {
        let Preshear::Strain(preshear) = spec.protocol.preshear else {
            return None;
        };
        Some(ExperimentPlan {
            phi: spec.phi,
            rate_per_s: spec.protocol.rate?,
            preshear_strain: preshear,
            theta_deg: spec.protocol.theta_deg.0.clone(),
            strain: spec.protocol.theta_strain(),
            programs: spec.protocol.programs.clone().unwrap_or_default(),
            instrument: spec.instrument?,
            sample: spec.sample.clone()?,
        })
    }

    /// η0 of the suspending fluid, Pa·s.
    pub fn eta0_pa_s(&self) -> f64 {
        self.sample.eta0_pa_s
    }

    /// The force-to-viscosity conversion of an uploaded file.
    pub fn conversion(&self) -> crate::experiment::convert::Setup {
        crate::experiment::convert::Setup {
            rate: self.rate_per_s,
            // Required for the cross rheometer (validated); a rotational one reads none.
            plate_area_m2: self.instrument.plate_area_m2.unwrap_or(0.0),
            gap_m: self.instrument.gap_m,
            eta0_pa_s: self.sample.eta0_pa_s,
            thetas: self.theta_deg.clone(),
            strain: self.strain,
            programs: self.programs.clone(),
            rheometer: self.instrument.rheometer(),
        }
    }

    /// What the job takes a file for: its angles, or its programs.
    pub fn parts(&self) -> usize {
        if self.programs.is_empty() {
            self.theta_deg.len()
        } else {
            self.programs.len()
        }
    }

    /// Duration of the protocol (preshear and rotation, or the longest program), s.
    pub fn duration_s(&self) -> f64 {
        let program = self
            .programs
            .iter()
            .map(super::program::Program::strain)
            .fold(0.0, f64::max);
        (self.preshear_strain + self.strain.max(program)) / self.rate_per_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::simulation::{CrossingVelocity, DashpotRhs, PairList};
    use crate::dem::stress::RotationalStresslet;

    #[test]
    fn track_names_read_back() {
        for t in [
            Track::Preshear { replica: 0 },
            Track::Preshear { replica: 12 },
            Track::Branch {
                replica: 3,
                angle: 7,
            },
        ] {
            assert_eq!(t.name().parse::<Track>(), Ok(t));
        }
        assert_eq!(Track::Preshear { replica: 2 }.name(), "replica2/preshear");
        assert_eq!(
            Track::Branch {
                replica: 1,
                angle: 0
            }
            .name(),
            "replica1/angle0"
        );
        for bad in [
            "replica/preshear",
            "replica1",
            "replica1/angle",
            "x1/preshear",
        ] {
            assert!(bad.parse::<Track>().is_err(), "{bad}");
        }
    }

    fn dem(extra: serde_json::Value) -> DemPlan {
        let mut s = serde_json::json!({"kind": "dem", "phi": 0.4,
            "protocol": {"preshear": {"strain": 0.04}, "theta_deg": [0, 90], "strain": 0.02},
            "dem": {"n": 60}});
        for (k, v) in extra.as_object().unwrap() {
            s["dem"][k] = v.clone();
        }
        super::super::from_value(s)
            .unwrap()
            .plan()
            .dem()
            .unwrap()
            .clone()
    }

    #[test]
    fn dem_plan_resolves_damping_and_compat_once() {
        let p = dem(serde_json::json!({}));
        assert_eq!(p.hydrodynamics.damping, ContactDamping::FrozenLubrication);
        assert_eq!(p.numerics.stresslet, RotationalStresslet::JeffreyOnishi);
        // LF_DEM mode: its dashpot unless a relaxation time is given, which then wins.
        let p = dem(serde_json::json!({"compat": "lfdem", "kn": 2e4}));
        assert_eq!(
            p.hydrodynamics.damping,
            ContactDamping::RelaxationTime {
                tau_n: 1e-3,
                kn: 2e4
            }
        );
        assert_eq!(p.numerics.dashpot_rhs, DashpotRhs::LfDem);
        assert_eq!(p.numerics.crossing, CrossingVelocity::LfDem);
        assert_eq!(p.numerics.pair_list, PairList::LfDem);
        let p = dem(
            serde_json::json!({"compat": "lfdem", "contact_damping": {"relaxation_time": 0.02}}),
        );
        assert_eq!(
            p.hydrodynamics.damping,
            ContactDamping::RelaxationTime {
                tau_n: 0.02,
                kn: 1e4
            }
        );
        let p = dem(serde_json::json!({"kn": "auto", "kt": 300}));
        assert_eq!((p.contact.kn, p.contact.kt), (AUTO_KN, 300.0));
        assert_eq!(
            p.tuning,
            StiffnessTuning {
                kn: true,
                kt: false
            }
        );
    }

    #[test]
    fn dem_output_strains_end_on_the_protocol() {
        let p = dem(serde_json::json!({}));
        // k · 0.01, the last exactly the preshear strain (3 · 0.01 is not 0.03 in f64).
        assert_eq!(p.preshear_outputs, vec![0.01, 0.02, 3.0 * 0.01, 0.04]);
        assert_eq!(p.branch_outputs, vec![0.0, 0.01, 0.02]);
        let names: Vec<String> = p.tracks(2).map(Track::name).collect();
        assert_eq!(
            names,
            [
                "replica0/preshear",
                "replica1/preshear",
                "replica0/angle0",
                "replica1/angle0",
                "replica0/angle1",
                "replica1/angle1"
            ]
        );
    }
}
