//! The job schema: one serde type for everything shearlab is asked to compute.
//!
//! The CLI, the REST API and rheometer uploads all take a [`JobSpec`]. A spec is parsed with
//! [`parse`], which rejects unknown fields, fills in every default and validates every rule,
//! and returns a [`Job`]: the canonical spec with its typed [`Plan`] (see [`plan`]), so that
//! the engines only ever see a complete, physically admissible job, resolved once. Errors
//! name the field path (`protocol.theta_deg[3]`) and the rule that failed.
//!
//! Extension points: `kind` selects the physics; each kind has its own optional parameter blocks
//! (`gw`; `dem`; `instrument`, `sample` and the bookkeeping fields of an experiment). Blocks
//! that belong to another kind are rejected, so adding a kind never changes the meaning of an
//! existing job. The fields, defaults and rules are listed in `docs/job-schema.md`.

pub mod cost;
mod de;
mod experiment;
pub mod fit;
mod hash;
pub mod limits;
pub mod plan;
pub mod program;
pub mod reuse;
mod validate;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

pub use experiment::{Instrument, Sample};
pub use fit::{FitData, FitSpec};
pub use hash::content_hash;
pub use plan::{AutoSize, DemPlan, ExperimentPlan, FitPlan, GwPlan, Job, Plan, Track};
pub use validate::{FieldError, JobError};

/// Which physics answers the job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// The Gillissen–Wilson fabric model (`src/model/`).
    Gw,
    /// Particle simulation (`src/dem/`).
    Dem,
    /// Data uploaded from the cross rheometer (`src/experiment/`): no engine runs.
    Experiment,
    /// GW parameters fitted to an experiment or a simulation (`src/fit/`).
    Fit,
}

impl Kind {
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Gw => "gw",
            Kind::Dem => "dem",
            Kind::Experiment => "experiment",
            Kind::Fit => "fit",
        }
    }
}

/// A job as submitted, and (after [`parse`]) with every default filled in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    pub kind: Kind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tags: Vec<String>,
    /// Solid volume fraction.
    pub phi: f64,
    pub protocol: Protocol,
    /// GW model parameters; only for `kind = "gw"`. Missing fields take the paper's values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gw: Option<GwParams>,
    /// What a fit frees, fits to, and the target's data; only for `kind = "fit"` (required
    /// there). A fit's `gw` block holds the values of the parameters it keeps fixed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit: Option<FitSpec>,
    /// Particle-simulation parameters; only for `kind = "dem"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dem: Option<DemParams>,
    /// Output strains (GW); a DEM job outputs every `dem.output_every_strain` instead.
    #[serde(default, skip_serializing_if = "OutputSpec::is_empty")]
    pub output: OutputSpec,
    /// Accuracy asked for. GW: relative tolerance of the adaptive integrator (default 1e-9;
    /// the exact method is accurate to rounding whatever this says). DEM: the standard error
    /// of η12/η12_SS wanted at every output point; replicas are added (new seeds, same
    /// protocol) until it is reached or `dem.max_replicas` is hit. Without it a DEM job runs
    /// `dem.replicas` and reports the error achieved.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,

    // --- kind "experiment" (src/job/experiment.rs) ---
    /// The cross rheometer; only for `kind = "experiment"` (required there).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instrument: Option<Instrument>,
    /// How the instrument's software writes its exports (column names, units, the force
    /// sensor's axes): every upload of the job goes through it; an upload's own `columns`
    /// win over it. Only for `kind = "experiment"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instrument_profile: Option<crate::experiment::columns::InstrumentProfile>,
    /// The suspension; only for `kind = "experiment"` (required there).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample: Option<Sample>,
    /// Who ran the experiment.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub operator: Option<String>,
    /// When it was run (free form, e.g. ISO 8601).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub date: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub notes: Option<String>,
}

/// Default GW tolerance.
pub const DEFAULT_TOLERANCE: f64 = 1e-9;

/// The shear-rotation protocol: preshear along e1, then rotate the flow direction by θ about
/// the gradient axis e2 and keep shearing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Protocol {
    #[serde(default)]
    pub preshear: Preshear,
    /// Rotation angles in degrees, each applied to the same preshear state; or `programs`.
    #[serde(default, skip_serializing_if = "ThetaList::is_empty")]
    pub theta_deg: ThetaList,
    /// Strain accumulated after the rotation (with `theta_deg`; a program's segments carry
    /// their own strains).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strain: Option<f64>,
    /// Flow programs, each run from the same preshear state (instead of `theta_deg` and
    /// `strain`; [`program`], docs/programs.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub programs: Option<Vec<program::Program>>,
    /// Shear rate in 1/s; models are rate independent, experiments need it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate: Option<f64>,
    /// Derive −θ from θ by the mirror symmetry where a job asks for both (GW and DEM; on
    /// unless `false`, [`reuse`]). Stored only as `false`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mirror: Option<bool>,
}

/// Where the rotation starts from.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Preshear {
    /// The exact steady state of shear along e1.
    #[default]
    Steady,
    /// Shear this strain along e1 from the isotropic (rest) state. For a DEM job from
    /// `dem.initial`, 0 means no preshear: the given state is already steady.
    Strain(f64),
}

/// One angle or a list; always stored as a list.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ThetaList(pub Vec<f64>);

impl ThetaList {
    /// No angle (a program job).
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

impl Protocol {
    /// Strain after the rotation of a θ job; 0 for a program job (validated specs have it
    /// with `theta_deg`).
    pub fn theta_strain(&self) -> f64 {
        self.strain.unwrap_or(0.0)
    }

    /// Whether the job runs flow programs rather than θ rotations.
    pub fn has_programs(&self) -> bool {
        self.programs.is_some()
    }
}

/// GW model parameters (see `docs/gw-model.md`). The defaults are the values in the
/// text of the shear-rotation paper; the caption of its Fig. 3 swaps `alpha0` and `chi0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GwParams {
    #[serde(default = "GwParams::default_alpha0")]
    pub alpha0: f64,
    #[serde(default = "GwParams::default_chi0")]
    pub chi0: f64,
    #[serde(default = "GwParams::default_beta")]
    pub beta: f64,
    #[serde(default = "GwParams::default_phi_rcp")]
    pub phi_rcp: f64,
    #[serde(default = "GwParams::default_phi_j")]
    pub phi_j: f64,
    /// How the fabric ODE is solved.
    #[serde(default)]
    pub method: GwMethod,
}

impl GwParams {
    fn default_alpha0() -> f64 {
        2.4
    }
    fn default_chi0() -> f64 {
        2.3
    }
    fn default_beta() -> f64 {
        7.0
    }
    fn default_phi_rcp() -> f64 {
        0.65
    }
    fn default_phi_j() -> f64 {
        0.58
    }
}

impl Default for GwParams {
    fn default() -> Self {
        GwParams {
            alpha0: Self::default_alpha0(),
            chi0: Self::default_chi0(),
            beta: Self::default_beta(),
            phi_rcp: Self::default_phi_rcp(),
            phi_j: Self::default_phi_j(),
            method: GwMethod::default(),
        }
    }
}

/// Particle-simulation parameters (see `docs/dem-method.md`; defaults are the paper-like
/// values of its parameter table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DemParams {
    /// Number of particles, or `"auto"` with a `tolerance`: run `n_start`, then twice as
    /// many, and grow only while the finite-size shift between two sizes exceeds the
    /// tolerance, up to `max_n` (docs/job-schema.md, "The size a tolerance needs").
    #[serde(default = "DemParams::default_n")]
    pub n: ParticleCount,
    /// `n: "auto"`: the first size (default 250).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub n_start: Option<usize>,
    /// `n: "auto"`: the largest size it may grow to (default 2000).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_n: Option<usize>,
    /// Radius ratio of the two species (equal volume fractions).
    #[serde(default = "DemParams::default_size_ratio")]
    pub size_ratio: f64,
    /// Friction coefficient μ.
    #[serde(default = "DemParams::default_mu")]
    pub mu: f64,
    /// Seed of the packing.
    #[serde(default = "DemParams::default_seed")]
    pub seed: u64,
    /// Independent packings (seeds seed, seed+1, …), each with its own preshear; every
    /// output point is their mean, with the standard error over replicas.
    #[serde(default = "DemParams::default_replicas")]
    pub replicas: u32,
    /// Cap on the replicas a `tolerance` may add.
    #[serde(default = "DemParams::default_max_replicas")]
    pub max_replicas: u32,
    #[serde(default)]
    pub lubrication: LubricationSpec,
    /// Normal and tangential contact stiffness, units F0/a, or `"auto"`: LF_DEM's tuning
    /// towards a 5 % overlap / tangential stretch (docs/dem-method.md §3), starting from 1e4 / 5e3.
    #[serde(default = "DemParams::default_kn")]
    pub kn: Stiffness,
    #[serde(default = "DemParams::default_kt")]
    pub kt: Stiffness,
    /// Largest displacement per time step, units of the small radius.
    #[serde(default = "DemParams::default_max_displacement")]
    pub max_displacement: f64,
    /// Strain between output points (before and after the rotation).
    #[serde(default = "DemParams::default_output_every_strain")]
    pub output_every_strain: f64,
    #[serde(default)]
    pub contact_damping: ContactDampingSpec,
    /// Strain between checkpoints of each running branch (one is also taken at the end of
    /// the preshear); an interrupted job resumes from its last one. Does not change results,
    /// so it is not part of the content hash.
    #[serde(default = "DemParams::default_checkpoint_every_strain")]
    pub checkpoint_every_strain: f64,
    /// Start from this LF_DEM file (relative path, no `..`) instead of a generated packing:
    /// a configuration (text, first line `# np1 np2 vf lx ly lz …`) or a binary restart
    /// state (`LF_DEM -n conf.bin`: positions, radii, box, Lees–Edwards offset and contact
    /// springs, docs/dem-lfdem.md); `n` and `size_ratio` are then taken from the file. With
    /// `protocol.preshear: {"strain": 0}` the state is taken as steady: no preshear of our
    /// own, η12_SS is its stress along e1, and every angle rotates from it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial: Option<String>,
    /// SHA-256 (hex) of the `dem.initial` file's contents. A server fills it in at
    /// submission from the file it read (and `shearlab run` from its own read), so that the
    /// content hash and the preshear key name the contents, not just the file's name; given,
    /// it must match the file. A run whose file no longer has it fails.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_sha256: Option<String>,
    /// `"lfdem"`: the reference code's numerical choices (Y^M in the rotational stresslet,
    /// contact relaxation time 1e-3 unless `contact_damping` says otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compat: Option<Compat>,
}

/// A particle count: a number, or `"auto"` (grown until the finite-size shift meets the
/// tolerance).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParticleCount {
    Fixed(usize),
    Auto,
}

/// `dem.n: "auto"`'s first size and cap when the spec does not give them.
pub const DEFAULT_N_START: usize = 250;
pub const DEFAULT_MAX_N: usize = 2000;

impl ParticleCount {
    /// The count, or the first size of `"auto"`.
    pub fn first(self, d: &DemParams) -> usize {
        match self {
            ParticleCount::Fixed(n) => n,
            ParticleCount::Auto => d.n_start.unwrap_or(DEFAULT_N_START),
        }
    }
}

/// A contact stiffness: a number (units F0/a) or `"auto"` (tuned during the run).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stiffness {
    Value(f64),
    Auto,
}

impl Stiffness {
    /// The fixed value, or the starting value `auto` of the tuning.
    pub fn initial(self, auto: f64) -> f64 {
        match self {
            Stiffness::Value(v) => v,
            Stiffness::Auto => auto,
        }
    }
}

/// Compatibility modes of the simulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Compat {
    Lfdem,
}

impl DemParams {
    fn default_n() -> ParticleCount {
        ParticleCount::Fixed(2000)
    }
    fn default_size_ratio() -> f64 {
        1.4
    }
    fn default_mu() -> f64 {
        0.5
    }
    fn default_seed() -> u64 {
        1
    }
    fn default_replicas() -> u32 {
        1
    }
    fn default_max_replicas() -> u32 {
        16
    }
    fn default_kn() -> Stiffness {
        Stiffness::Value(1e4)
    }
    fn default_kt() -> Stiffness {
        Stiffness::Value(5e3)
    }
    pub(crate) fn default_checkpoint_every_strain() -> f64 {
        1.0
    }
    fn default_max_displacement() -> f64 {
        1e-3
    }
    fn default_output_every_strain() -> f64 {
        0.01
    }
}

impl Default for DemParams {
    fn default() -> Self {
        DemParams {
            n: Self::default_n(),
            n_start: None,
            max_n: None,
            size_ratio: Self::default_size_ratio(),
            mu: Self::default_mu(),
            seed: Self::default_seed(),
            replicas: Self::default_replicas(),
            max_replicas: Self::default_max_replicas(),
            lubrication: LubricationSpec::default(),
            kn: Self::default_kn(),
            kt: Self::default_kt(),
            max_displacement: Self::default_max_displacement(),
            output_every_strain: Self::default_output_every_strain(),
            contact_damping: ContactDampingSpec::default(),
            checkpoint_every_strain: Self::default_checkpoint_every_strain(),
            initial: None,
            initial_sha256: None,
            compat: None,
        }
    }
}

/// Which lubrication modes act.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum LubricationSpec {
    /// Squeeze, shear and pump modes.
    #[default]
    Full,
    /// Squeeze only.
    Normal,
}

/// How contacting pairs are damped: `"frozen_lubrication"` (Mari et al. 2014, default) or
/// `{"relaxation_time": τ_n}` (LF_DEM's dashpot, c_n = 4 kn τ_n).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ContactDampingSpec {
    #[default]
    FrozenLubrication,
    RelaxationTime(f64),
}

/// Solution method of the GW fabric equation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum GwMethod {
    /// Matrix-exponential propagator of the linear constant-coefficient system: exact to
    /// rounding, and the cheapest.
    #[default]
    Exact,
    /// Explicit adaptive Dormand–Prince 5(4) integrator with relative tolerance `tolerance`.
    Adaptive,
}

/// Which strains after the rotation are reported. Either a grid (`points`, `spacing`,
/// `first_strain` for log spacing) over (0, strain] plus γ = 0⁺, or an explicit list.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub points: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spacing: Option<Spacing>,
    /// First strain of a log grid (default 1e-3, must be below `protocol.strain`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_strain: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strains: Option<Vec<f64>>,
}

pub const DEFAULT_OUTPUT_POINTS: u64 = 200;
pub const DEFAULT_LOG_FIRST_STRAIN: f64 = 1e-3;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Spacing {
    #[default]
    Linear,
    Log,
}

impl OutputSpec {
    /// Nothing asked (a DEM job's output block).
    pub fn is_empty(&self) -> bool {
        self.points.is_none()
            && self.spacing.is_none()
            && self.first_strain.is_none()
            && self.strains.is_none()
    }

    /// The output strains (since the rotation), increasing; a grid starts with 0 (γ = 0⁺).
    /// Only meaningful on a validated spec.
    pub fn strains(&self, strain: f64) -> Vec<f64> {
        if let Some(list) = &self.strains {
            return list.clone();
        }
        let n = self.points.unwrap_or(DEFAULT_OUTPUT_POINTS) as usize;
        let mut out = Vec::with_capacity(n + 1);
        out.push(0.0);
        match self.spacing.unwrap_or_default() {
            Spacing::Linear => out.extend((1..=n).map(|k| strain * k as f64 / n as f64)),
            Spacing::Log => {
                let first = self.first_strain.unwrap_or(DEFAULT_LOG_FIRST_STRAIN);
                let ratio = (strain / first).ln();
                out.extend((0..n).map(|k| first * (ratio * k as f64 / (n - 1) as f64).exp()));
                // Land exactly on the end strain whatever the rounding of exp.
                if let Some(last) = out.last_mut() {
                    *last = strain;
                }
            }
        }
        out
    }
}

/// Parse a job from JSON text: syntax and shape first (unknown fields are errors), then
/// defaults, then every validation rule. The result is the canonical, complete spec with
/// its plan.
pub fn parse(text: &str) -> Result<Job, JobError> {
    let mut de = serde_json::Deserializer::from_str(text);
    let spec: JobSpec = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        match JobError::from_serde(e) {
            // serde_json reports some shape errors (a number where a struct's field should
            // be) as syntax errors; valid JSON of the wrong shape is a schema error.
            JobError::Malformed(f) if serde_json::from_str::<serde_json::Value>(text).is_ok() => {
                JobError::Syntax(f)
            }
            other => other,
        }
    })?;
    // Nothing but white space may follow the spec: `{…}x` is not a job (its stored text
    // would break every later reader of it, `shearlab import` among them).
    de.end().map_err(|e| {
        JobError::Malformed(FieldError {
            path: "(document)".into(),
            message: format!("unexpected characters after the job's JSON: {e}"),
        })
    })?;
    spec.into_valid()
}

/// Same as [`parse`] for an already-decoded JSON value (REST bodies).
pub fn from_value(value: serde_json::Value) -> Result<Job, JobError> {
    let spec: JobSpec = serde_path_to_error::deserialize(value).map_err(JobError::from_serde)?;
    spec.into_valid()
}

impl JobSpec {
    /// Fill in defaults, check every rule and resolve the plan.
    pub fn into_valid(mut self) -> Result<Job, JobError> {
        self.fill_defaults();
        let errors = validate::validate(&self);
        if !errors.is_empty() {
            return Err(JobError::Invalid(errors));
        }
        Job::new(self).ok_or_else(|| {
            // The rules require every block a plan reads; reaching this is a gap in them.
            JobError::Invalid(vec![FieldError {
                path: "(document)".into(),
                message: "valid by every rule but incomplete for its kind".into(),
            }])
        })
    }

    fn fill_defaults(&mut self) {
        // The mirror rule is the default: `true` is stored (and hashed) as absent.
        if self.protocol.mirror == Some(true) {
            self.protocol.mirror = None;
        }
        // -0 and 0 are the same angle; keep the canonical form (and hash) unique.
        for t in &mut self.protocol.theta_deg.0 {
            if *t == 0.0 {
                *t = 0.0;
            }
        }
        match self.kind {
            Kind::Gw => {
                if self.gw.is_none() {
                    self.gw = Some(GwParams::default());
                }
                self.tolerance.get_or_insert(DEFAULT_TOLERANCE);
            }
            Kind::Dem => {
                let d = self.dem.get_or_insert_with(DemParams::default);
                // "auto" states its sizes in the canonical spec (and hash).
                if d.n == ParticleCount::Auto {
                    d.n_start.get_or_insert(DEFAULT_N_START);
                    d.max_n.get_or_insert(DEFAULT_MAX_N);
                }
                // DEM outputs every dem.output_every_strain; validation rejects an output block.
                return;
            }
            // An experiment's strains are its data's; its blocks' defaults are serde's.
            Kind::Experiment => return,
            // A fit's strains are its target's.
            Kind::Fit => {
                fit::fill_defaults(self);
                return;
            }
        }
        let out = &mut self.output;
        if out.strains.is_none() {
            out.points.get_or_insert(DEFAULT_OUTPUT_POINTS);
            let spacing = *out.spacing.get_or_insert(Spacing::Linear);
            if spacing == Spacing::Log {
                out.first_strain.get_or_insert(DEFAULT_LOG_FIRST_STRAIN);
            }
        }
    }
}
