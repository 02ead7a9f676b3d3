//! The `fit` kind's block: which GW parameters to free (start and bounds), what to fit to,
//! and the target's data, with every rule that can be checked without the store.
//!
//! A fit names its target by job id (`fit.target`). The service (`api::fit`), or
//! `shearlab fit` from a file, reads the target and writes what the fit needs into the spec
//! before it is parsed: `phi` and `protocol` (the target's φ, the angles fitted and the largest
//! strain fitted) and `fit.data` (the target's points with their errors and each angle's
//! η12_SS). The fit is then a pure function of its spec: reproducible, hashed with the data it
//! was fitted to, and runnable anywhere (`docs/fit.md`). The rules that need the store (the
//! target exists, is in the caller's lab, has data) are checked there, and name `fit.target`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::validate::FieldError;
use super::{GwParams, JobSpec};

/// The GW parameters a fit may free, in the order results list them.
pub const PARAMETERS: [&str; 5] = ["alpha0", "chi0", "beta", "phi_j", "phi_rcp"];

/// Most points a fit's data may hold (every one is a residual of every evaluation).
pub const MAX_FIT_POINTS: usize = 200_000;

/// Largest number of Levenberg–Marquardt iterations a fit may ask for.
pub const MAX_ITERATIONS: u32 = 1000;
pub const DEFAULT_ITERATIONS: u32 = 100;

/// Most starts of a global search a fit may ask for, and the most its default chooses.
pub const MAX_STARTS: u32 = 1024;
pub const MAX_DEFAULT_STARTS: u32 = 256;
/// Most model evaluations a fit may ask for.
pub const MAX_EVALUATIONS: u64 = 10_000_000;
/// Largest seed: every JSON reader holds it exactly (2^53 − 1).
pub const MAX_SEED: u64 = (1 << 53) - 1;
/// The seed of a global search when none is given (so that the same fit is the same job).
pub const DEFAULT_SEED: u64 = 1;

/// Default starts of a global search with k freed parameters: 8 · 2^k, at most 256.
pub fn default_starts(k: usize) -> u32 {
    (8u64 << k.min(16)).min(MAX_DEFAULT_STARTS as u64) as u32
}

/// Default evaluation budget: enough for every start to run its iteration cap with every
/// step accepted (each iteration one Jacobian of k columns and a trial).
pub fn default_evaluations(starts: u32, iterations: u32, k: usize) -> u64 {
    (starts as u64 * (iterations as u64 + 1) * (k as u64 + 2)).min(MAX_EVALUATIONS)
}

/// The `fit` block.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FitSpec {
    /// Id of the job fitted to: an experiment with data or a finished DEM job (the CLI: the
    /// file's name); or a list of them, a series fitted with one parameter set.
    pub target: FitTarget,
    /// The model fitted; only `"gw"`.
    #[serde(default)]
    pub model: FitModel,
    /// The parameters freed, by name (`alpha0`, `chi0`, `beta`, `phi_j`, `phi_rcp`); the others
    /// keep the values of the `gw` block (or its defaults).
    #[schema(value_type = Object)]
    pub parameters: BTreeMap<String, FreeParameter>,
    #[serde(default)]
    pub fit_to: FitTo,
    /// A series only: the freed parameters fitted per target (each target its own value,
    /// with the start and bounds of `parameters`); the others are shared by every target.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub per_target: Option<Vec<String>>,
    /// Most Levenberg–Marquardt iterations (each one Jacobian and at least one trial step)
    /// of each start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_iterations: Option<u32>,
    /// `global` (default): Levenberg–Marquardt from `starts` points spread over the bounds
    /// (the parameters' `start` one of them), the best minimum the answer; `local`: from
    /// `start` alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub search: Option<FitSearch>,
    /// Starts of a global search (default 8 · 2^k for k freed parameters, at most 256).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub starts: Option<u32>,
    /// Seed of a global search's design (default 1): the same seed, the same starts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Most model evaluations of the whole search (default: every start's iteration cap).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_evaluations: Option<u64>,
    /// Refits to resampled data (`{"samples": N}`): percentile intervals and the
    /// parameters' spread. Its seed defaults to the search's (or 1) and is recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bootstrap: Option<BootstrapSpec>,
    /// The target's data, written by the service from `target` (never sent by a client).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data: Option<FitData>,
}

/// What a fit is fitted to: one job, or a series of jobs fitted at once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(untagged)]
pub enum FitTarget {
    One(String),
    Series(Vec<String>),
}

impl FitTarget {
    /// The ids, in order.
    pub fn ids(&self) -> Vec<&str> {
        match self {
            FitTarget::One(id) => vec![id.as_str()],
            FitTarget::Series(ids) => ids.iter().map(String::as_str).collect(),
        }
    }

    pub fn is_series(&self) -> bool {
        matches!(self, FitTarget::Series(_))
    }
}

impl From<&str> for FitTarget {
    fn from(id: &str) -> FitTarget {
        FitTarget::One(id.to_string())
    }
}

/// Most targets of a series fit.
pub const MAX_TARGETS: usize = 32;

/// `fit.bootstrap`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct BootstrapSpec {
    /// Resamples, in [10, 10 000].
    pub samples: u32,
    /// Seed of the resampling (default: `fit.seed`, or 1 for a local search).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

/// How a fit searches for its minimum.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum FitSearch {
    /// From a design of starts over the bounds.
    #[default]
    Global,
    /// From `start` alone.
    Local,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum FitModel {
    #[default]
    Gw,
}

/// A freed parameter: where the search starts and the interval it stays in.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FreeParameter {
    /// Default: the `gw` block's value (or its default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<f64>,
    /// Defaults: α0, χ0 in [0, 100]; β in [0.1, 100]; φ_J, φ_rcp in [φ + 0.001, 0.7] / [φ + 0.001, 0.75].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
}

/// Which data are fitted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FitTo {
    /// `eta12`, `eta32` or both (default both).
    #[serde(default = "FitTo::default_quantities")]
    pub quantities: Vec<FitQuantity>,
    /// Each quantity divided by η12_SS (the data by each angle's own, the model by its own);
    /// default true. False: in units of η0, as stored.
    #[serde(default = "FitTo::default_normalised")]
    pub normalised: bool,
    /// Fit strains in [strain_min, strain_max] after the rotation. Default strain_min: the
    /// target's first usable strain (an experiment's instrument, 0.02 for a simulation);
    /// strain_max: all.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strain_min: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strain_max: Option<f64>,
    /// Angles fitted (each must be one of the target's); default all of them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub theta_deg: Option<Vec<f64>>,
}

impl FitTo {
    fn default_quantities() -> Vec<FitQuantity> {
        vec![FitQuantity::Eta12, FitQuantity::Eta32]
    }
    fn default_normalised() -> bool {
        true
    }
}

impl Default for FitTo {
    fn default() -> Self {
        FitTo {
            quantities: Self::default_quantities(),
            normalised: true,
            strain_min: None,
            strain_max: None,
            theta_deg: None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum FitQuantity {
    Eta12,
    Eta32,
}

impl FitQuantity {
    pub fn as_str(self) -> &'static str {
        match self {
            FitQuantity::Eta12 => "eta12",
            FitQuantity::Eta32 => "eta32",
        }
    }
}

/// The target's data as fitted (η in units of η0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FitData {
    /// `"experiment"`, `"dem"` or `"file"` (a series of several kinds: `"series"`).
    pub source: String,
    pub angles: Vec<FitAngle>,
    /// A series fit: its targets in the order of `fit.target`, each with its own φ (the
    /// angles say whose they are by `target`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub targets: Option<Vec<FitMember>>,
}

/// One target of a series fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FitMember {
    /// Its id.
    pub target: String,
    /// Its volume fraction (each target is solved at its own).
    pub phi: f64,
    /// `"experiment"` or `"dem"`.
    pub source: String,
}

/// One angle of the target (or one of its flow programs): its points in strain order, each
/// column a list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FitAngle {
    /// The angle; for a program, the program's index (the key its points are grouped by).
    pub theta_deg: f64,
    /// A series fit: the index in `fit.target` of the target this angle is of.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<u32>,
    /// The program's index in `protocol.programs` when the target ran flow programs; the
    /// points then carry their `segment` and `segment_strain`, and `strain` counts from the
    /// program's start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub program: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segment: Option<Vec<u32>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segment_strain: Option<Vec<f64>>,
    /// η12 of this angle's preshear state (an experiment's angles each have their own).
    pub eta12_ss: f64,
    pub strain: Vec<f64>,
    pub eta12: Vec<f64>,
    pub eta32: Vec<f64>,
    /// Standard errors (noise of one sample, replica errors); absent where the target has none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eta12_err: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eta32_err: Option<Vec<f64>>,
}

/// Default bounds of a freed parameter at volume fraction φ.
pub fn default_bounds(name: &str, phi: f64) -> (f64, f64) {
    match name {
        "alpha0" | "chi0" => (0.0, 100.0),
        "beta" => (0.1, 100.0),
        "phi_j" => (phi + 1e-3, 0.7),
        _ => (phi + 1e-3, 0.75),
    }
}

/// The value of a named parameter in a GW block.
pub fn get(params: &GwParams, name: &str) -> f64 {
    match name {
        "alpha0" => params.alpha0,
        "chi0" => params.chi0,
        "beta" => params.beta,
        "phi_j" => params.phi_j,
        _ => params.phi_rcp,
    }
}

/// Set a named parameter of a GW block (names outside [`PARAMETERS`] are ignored).
pub fn set(params: &mut GwParams, name: &str, value: f64) {
    match name {
        "alpha0" => params.alpha0 = value,
        "chi0" => params.chi0 = value,
        "beta" => params.beta = value,
        "phi_j" => params.phi_j = value,
        "phi_rcp" => params.phi_rcp = value,
        _ => {}
    }
}

/// Parameters the minimiser sees: the shared ones once, the per-target ones once per target.
pub fn freed_count(fit: &FitSpec) -> usize {
    let per = fit.per_target.as_ref().map_or(0, |names| {
        names
            .iter()
            .filter(|n| fit.parameters.contains_key(*n))
            .count()
    });
    fit.parameters.len() + per * (fit.target.ids().len().saturating_sub(1))
}

/// Fill in starts and bounds (after the gw block's defaults).
pub(super) fn fill_defaults(spec: &mut JobSpec) {
    let gw = *spec.gw.get_or_insert_with(GwParams::default);
    let phi = spec.phi;
    let Some(fit) = spec.fit.as_mut() else { return };
    for (name, p) in fit.parameters.iter_mut() {
        if !PARAMETERS.contains(&name.as_str()) {
            continue;
        }
        let (lo, hi) = default_bounds(name, phi);
        p.min.get_or_insert(lo);
        p.max.get_or_insert(hi);
        p.start.get_or_insert(get(&gw, name));
    }
    let iterations = *fit.max_iterations.get_or_insert(DEFAULT_ITERATIONS);
    let k = freed_count(fit);
    let starts = match *fit.search.get_or_insert(FitSearch::Global) {
        FitSearch::Global => {
            fit.seed.get_or_insert(DEFAULT_SEED);
            *fit.starts.get_or_insert(default_starts(k))
        }
        FitSearch::Local => 1,
    };
    fit.max_evaluations
        .get_or_insert(default_evaluations(starts, iterations, k));
    let seed = fit.seed.unwrap_or(DEFAULT_SEED);
    if let Some(b) = fit.bootstrap.as_mut() {
        b.seed.get_or_insert(seed);
    }
}

fn fail(errors: &mut Vec<FieldError>, path: impl Into<String>, message: impl Into<String>) {
    errors.push(FieldError {
        path: path.into(),
        message: message.into(),
    });
}

/// The model's domain of each parameter: (lo, lo open, hi, hi open), φ the target's.
fn domain(name: &str, phi: f64) -> (f64, bool, f64, bool, &'static str) {
    match name {
        "alpha0" | "chi0" => (0.0, false, 1e6, false, ""),
        // At β = 0 the fabric's trace is conserved and the steady state is not unique.
        "beta" => (
            0.0,
            true,
            1e4,
            false,
            ": at beta = 0 the steady state is not unique",
        ),
        "phi_j" => (
            phi,
            true,
            1.0,
            true,
            ": at or below the target's phi the steady preshear is jammed",
        ),
        _ => (
            phi,
            true,
            1.0,
            true,
            ": at or below the target's phi the hydrodynamic viscosity diverges",
        ),
    }
}

fn in_domain(name: &str, phi: f64, v: f64) -> Result<(), String> {
    let (lo, lo_open, hi, hi_open, why) = domain(name, phi);
    let below = if lo_open { v <= lo } else { v < lo };
    let above = if hi_open { v >= hi } else { v > hi };
    if !v.is_finite() {
        return Err(format!("{v} is not a finite number"));
    }
    if below || above {
        let l = if lo_open { "(" } else { "[" };
        let h = if hi_open { ")" } else { "]" };
        return Err(format!(
            "{v} is outside the model's domain {l}{lo}, {hi}{h}{why}"
        ));
    }
    Ok(())
}

/// The rules of a fit (its `gw` block's ranges are checked by the GW rules).
pub(super) fn validate(spec: &JobSpec) -> Vec<FieldError> {
    let mut e = Vec::new();
    let Some(fit) = &spec.fit else {
        fail(&mut e, "fit", "required for kind \"fit\"");
        return e;
    };
    if spec.dem.is_some() {
        fail(&mut e, "dem", "only for kind \"dem\"");
    }
    if !spec.output.is_empty() {
        fail(
            &mut e,
            "output",
            "not used by kind \"fit\": the model is evaluated at the target's strains",
        );
    }
    if spec.tolerance.is_some() {
        fail(
            &mut e,
            "tolerance",
            "not used by kind \"fit\": every evaluation is the exact GW solution",
        );
    }
    validate_targets(spec, fit, &mut e);
    let gw = spec.gw.unwrap_or_default();
    if gw.method != super::GwMethod::Exact {
        fail(
            &mut e,
            "gw.method",
            "a fit evaluates the exact propagator (the adaptive method is for checks)",
        );
    }
    validate_parameters(spec, fit, &gw, &mut e);
    validate_fit_to(fit, &mut e);
    if let Some(n) = fit.max_iterations
        && !(1..=MAX_ITERATIONS).contains(&n)
    {
        fail(
            &mut e,
            "fit.max_iterations",
            format!("{n} is outside [1, {MAX_ITERATIONS}]"),
        );
    }
    validate_search(fit, &mut e);
    match &fit.data {
        None => fail(
            &mut e,
            "fit.data",
            "missing: the target's data are written in from fit.target by the service \
             (or by `shearlab fit` from a file)",
        ),
        Some(data) => validate_data(spec, fit, data, &mut e),
    }
    e
}

/// `fit.target` (one id or a list), `fit.per_target` and a series' members.
fn validate_targets(spec: &JobSpec, fit: &FitSpec, e: &mut Vec<FieldError>) {
    let ids = fit.target.ids();
    match &fit.target {
        FitTarget::One(id) if id.trim().is_empty() => fail(
            e,
            "fit.target",
            "is empty: give the id of the job fitted to",
        ),
        FitTarget::Series(list) if list.is_empty() => fail(
            e,
            "fit.target",
            "is an empty list: give the ids of the jobs fitted to",
        ),
        FitTarget::Series(list) if list.len() > MAX_TARGETS => fail(
            e,
            "fit.target",
            format!("{} targets is more than {MAX_TARGETS}", list.len()),
        ),
        FitTarget::Series(list) => {
            for (i, id) in list.iter().enumerate() {
                if id.trim().is_empty() {
                    fail(e, format!("fit.target[{i}]"), "is empty: give a job id");
                } else if list[..i].contains(id) {
                    fail(
                        e,
                        format!("fit.target[{i}]"),
                        format!("{id:?} repeats: each target once"),
                    );
                }
            }
        }
        FitTarget::One(_) => {}
    }
    if let Some(names) = &fit.per_target {
        if !fit.target.is_series() {
            fail(
                e,
                "fit.per_target",
                "only for a series (fit.target a list of jobs): one target has one value of \
                 every parameter",
            );
        }
        for (i, name) in names.iter().enumerate() {
            if !fit.parameters.contains_key(name) {
                fail(
                    e,
                    format!("fit.per_target[{i}]"),
                    format!("{name:?} is not a freed parameter (fit.parameters)"),
                );
            } else if names[..i].contains(name) {
                fail(e, format!("fit.per_target[{i}]"), format!("{name} repeats"));
            }
        }
    }
    let Some(data) = &fit.data else { return };
    match (&data.targets, fit.target.is_series()) {
        (None, false) => {
            if let Some(i) = data.angles.iter().position(|a| a.target.is_some()) {
                fail(
                    e,
                    format!("fit.data.angles[{i}].target"),
                    "only for a series fit",
                );
            }
        }
        (Some(_), false) => fail(e, "fit.data.targets", "only for a series fit"),
        (None, true) => fail(
            e,
            "fit.data.targets",
            "missing: a series fit's data name their targets",
        ),
        (Some(members), true) => {
            if members.len() != ids.len() || members.iter().zip(&ids).any(|(m, id)| m.target != *id)
            {
                fail(
                    e,
                    "fit.data.targets",
                    "are not the targets of fit.target, in its order",
                );
            }
            for (i, m) in members.iter().enumerate() {
                if !(m.phi.is_finite() && m.phi > 0.0 && m.phi <= spec.phi) {
                    fail(
                        e,
                        format!("fit.data.targets[{i}].phi"),
                        format!(
                            "{} is not in (0, phi = {}] (phi is the series' largest)",
                            m.phi, spec.phi
                        ),
                    );
                }
                if !data.angles.iter().any(|a| a.target == Some(i as u32)) {
                    fail(
                        e,
                        format!("fit.data.targets[{i}]"),
                        format!("{} has no series in fit.data.angles", m.target),
                    );
                }
            }
            for (i, a) in data.angles.iter().enumerate() {
                if a.target.is_none_or(|k| k as usize >= members.len()) {
                    fail(
                        e,
                        format!("fit.data.angles[{i}].target"),
                        format!("missing or not an index of fit.target ({})", members.len()),
                    );
                }
            }
            if spec.protocol.has_programs() {
                fail(
                    e,
                    "protocol.programs",
                    "a series fit is of θ targets only (fit a program target alone)",
                );
            }
        }
    }
}

fn validate_search(fit: &FitSpec, e: &mut Vec<FieldError>) {
    if fit.search == Some(FitSearch::Local) {
        for (field, given) in [
            ("starts", fit.starts.is_some()),
            ("seed", fit.seed.is_some()),
        ] {
            if given {
                fail(
                    e,
                    format!("fit.{field}"),
                    "only for search \"global\" (a local search starts from start alone)",
                );
            }
        }
    }
    if let Some(n) = fit.starts
        && !(1..=MAX_STARTS).contains(&n)
    {
        fail(e, "fit.starts", format!("{n} is outside [1, {MAX_STARTS}]"));
    }
    if let Some(s) = fit.seed
        && s > MAX_SEED
    {
        fail(
            e,
            "fit.seed",
            format!("{s} is above 2^53 − 1 (JSON readers would round it)"),
        );
    }
    if let Some(b) = &fit.bootstrap {
        use crate::fit::bootstrap::{MAX_SAMPLES, MIN_SAMPLES};
        if !(MIN_SAMPLES..=MAX_SAMPLES).contains(&b.samples) {
            fail(
                e,
                "fit.bootstrap.samples",
                format!("{} is outside [{MIN_SAMPLES}, {MAX_SAMPLES}]", b.samples),
            );
        }
        if let Some(s) = b.seed
            && s > MAX_SEED
        {
            fail(
                e,
                "fit.bootstrap.seed",
                format!("{s} is above 2^53 − 1 (JSON readers would round it)"),
            );
        }
    }
    if let Some(n) = fit.max_evaluations
        && !(1..=MAX_EVALUATIONS).contains(&n)
    {
        fail(
            e,
            "fit.max_evaluations",
            format!("{n} is outside [1, {MAX_EVALUATIONS}]"),
        );
    }
}

fn validate_parameters(spec: &JobSpec, fit: &FitSpec, gw: &GwParams, e: &mut Vec<FieldError>) {
    let phi = spec.phi;
    if fit.parameters.is_empty() {
        fail(
            e,
            "fit.parameters",
            format!("is empty: free at least one of {}", PARAMETERS.join(", ")),
        );
    }
    for (name, p) in &fit.parameters {
        let path = format!("fit.parameters.{name}");
        if !PARAMETERS.contains(&name.as_str()) {
            fail(
                e,
                &path,
                format!(
                    "unknown parameter {name:?}; the GW parameters are {}",
                    PARAMETERS.join(", ")
                ),
            );
            continue;
        }
        let (lo, hi) = default_bounds(name, phi);
        let (min, max) = (p.min.unwrap_or(lo), p.max.unwrap_or(hi));
        let mut ok = true;
        for (field, v) in [("min", min), ("max", max)] {
            if let Err(m) = in_domain(name, phi, v) {
                fail(e, format!("{path}.{field}"), m);
                ok = false;
            }
        }
        if ok && min >= max {
            fail(
                e,
                format!("{path}.max"),
                format!("{max} is not above min = {min}"),
            );
            ok = false;
        }
        let start = p.start.unwrap_or(get(gw, name));
        if !start.is_finite() {
            fail(
                e,
                format!("{path}.start"),
                format!("{start} is not a finite number"),
            );
        } else if ok && !(min..=max).contains(&start) {
            fail(
                e,
                format!("{path}.start"),
                format!("{start} is outside the bounds [{min}, {max}]"),
            );
        }
    }
    // Fixed parameters must be in the domain at the target's φ too.
    for name in ["phi_j", "phi_rcp"] {
        if fit.parameters.contains_key(name) || !phi.is_finite() {
            continue;
        }
        let v = get(gw, name);
        if v.is_finite() && v <= phi {
            let why = if name == "phi_j" {
                "the steady preshear is jammed"
            } else {
                "the hydrodynamic viscosity diverges"
            };
            fail(
                e,
                format!("gw.{name}"),
                format!(
                    "{v} (held fixed) is not above the target's phi = {phi}: {why}; free it \
                     or set it above phi"
                ),
            );
        }
    }
}

fn validate_fit_to(fit: &FitSpec, e: &mut Vec<FieldError>) {
    let to = &fit.fit_to;
    if to.quantities.is_empty() {
        fail(
            e,
            "fit.fit_to.quantities",
            "is empty: fit eta12, eta32 or both",
        );
    }
    for (i, q) in to.quantities.iter().enumerate() {
        if to.quantities[..i].contains(q) {
            fail(
                e,
                format!("fit.fit_to.quantities[{i}]"),
                format!("{} repeats", q.as_str()),
            );
        }
    }
    for (field, v) in [("strain_min", to.strain_min), ("strain_max", to.strain_max)] {
        if let Some(v) = v
            && !(v.is_finite() && (0.0..=super::validate::MAX_STRAIN).contains(&v))
        {
            fail(
                e,
                format!("fit.fit_to.{field}"),
                format!("{v} is outside [0, 1e6]"),
            );
        }
    }
    if let (Some(lo), Some(hi)) = (to.strain_min, to.strain_max)
        && lo >= hi
    {
        fail(
            e,
            "fit.fit_to.strain_max",
            format!("{hi} is not above strain_min = {lo}"),
        );
    }
    if let Some(list) = &to.theta_deg
        && list.is_empty()
    {
        fail(
            e,
            "fit.fit_to.theta_deg",
            "is empty: omit it to fit every angle",
        );
    }
}

/// The program of a program series (`program`, `segment`, `segment_strain`), checked
/// against `protocol.programs`: every place inside its program, in order. `None` for a θ
/// series (which must carry none of them).
fn validate_place<'s>(
    spec: &'s JobSpec,
    a: &FitAngle,
    path: &str,
    e: &mut Vec<FieldError>,
) -> Option<&'s super::program::Program> {
    let programs = spec.protocol.programs.as_deref().unwrap_or(&[]);
    let Some(k) = a.program else {
        for (field, given) in [
            ("segment", a.segment.is_some()),
            ("segment_strain", a.segment_strain.is_some()),
        ] {
            if given {
                fail(
                    e,
                    format!("{path}.{field}"),
                    "only for a program (give program)",
                );
            }
        }
        if spec.protocol.has_programs() {
            fail(
                e,
                format!("{path}.program"),
                "missing: protocol.programs is given, so every series is a program's",
            );
        }
        return None;
    };
    let Some(program) = programs.get(k as usize) else {
        fail(
            e,
            format!("{path}.program"),
            format!(
                "{k} is not an index of protocol.programs ({} programs)",
                programs.len()
            ),
        );
        return None;
    };
    let n = a.strain.len();
    let (Some(segment), Some(within)) = (&a.segment, &a.segment_strain) else {
        fail(
            e,
            format!("{path}.segment"),
            "a program's series needs segment and segment_strain for every point",
        );
        return Some(program);
    };
    for (field, len) in [("segment", segment.len()), ("segment_strain", within.len())] {
        if len != n {
            fail(
                e,
                format!("{path}.{field}"),
                format!("{len} values for {n} strains"),
            );
            return Some(program);
        }
    }
    let mut prev = (0u32, f64::NEG_INFINITY);
    let mut offset = 0.0;
    let mut at_segment = 0u32;
    for (i, (&j, &g)) in segment.iter().zip(within).enumerate() {
        let Some(seg) = program.segments.get(j as usize) else {
            fail(
                e,
                format!("{path}.segment[{i}]"),
                format!(
                    "{j} is not a segment of program {k} ({} segments)",
                    program.segments.len()
                ),
            );
            return Some(program);
        };
        if !(g.is_finite() && (0.0..=seg.strain() * (1.0 + 1e-12)).contains(&g)) {
            fail(
                e,
                format!("{path}.segment_strain[{i}]"),
                format!(
                    "{g} is outside [0, the segment's strain = {}]",
                    seg.strain()
                ),
            );
            return Some(program);
        }
        if (j, g) <= prev {
            fail(
                e,
                format!("{path}.segment_strain[{i}]"),
                format!(
                    "segment {j} at {g} does not come after segment {} at {}",
                    prev.0, prev.1
                ),
            );
            return Some(program);
        }
        while at_segment < j {
            offset += program.segments[at_segment as usize].strain();
            at_segment += 1;
        }
        if (offset + g - a.strain[i]).abs() > 1e-9 * (1.0 + a.strain[i].abs()) {
            fail(
                e,
                format!("{path}.strain[{i}]"),
                format!(
                    "{} is not the program's strain at segment {j}, segment strain {g} ({})",
                    a.strain[i],
                    offset + g
                ),
            );
            return Some(program);
        }
        prev = (j, g);
    }
    Some(program)
}

fn validate_data(spec: &JobSpec, fit: &FitSpec, data: &FitData, e: &mut Vec<FieldError>) {
    if data.angles.is_empty() {
        fail(e, "fit.data.angles", "the target has no data to fit");
        return;
    }
    let mut total = 0usize;
    let mut params = 0usize;
    for (i, a) in data.angles.iter().enumerate() {
        let path = format!("fit.data.angles[{i}]");
        let n = a.strain.len();
        total += n;
        let program = validate_place(spec, a, &path, e);
        if program.is_none() && !spec.protocol.theta_deg.0.contains(&a.theta_deg) {
            fail(
                e,
                format!("{path}.theta_deg"),
                format!("{} is not in protocol.theta_deg", a.theta_deg),
            );
        }
        if !(a.eta12_ss.is_finite() && a.eta12_ss > 0.0) {
            fail(
                e,
                format!("{path}.eta12_ss"),
                format!("{} is not a positive number", a.eta12_ss),
            );
        }
        let columns: [(&str, Option<&Vec<f64>>); 4] = [
            ("eta12", Some(&a.eta12)),
            ("eta32", Some(&a.eta32)),
            ("eta12_err", a.eta12_err.as_ref()),
            ("eta32_err", a.eta32_err.as_ref()),
        ];
        for (name, col) in columns {
            let Some(col) = col else { continue };
            if col.len() != n {
                fail(
                    e,
                    format!("{path}.{name}"),
                    format!("{} values for {n} strains", col.len()),
                );
            } else if let Some(k) = col.iter().position(|v| !v.is_finite()) {
                fail(e, format!("{path}.{name}[{k}]"), "is not a finite number");
            } else if name.ends_with("_err")
                && let Some(k) = col.iter().position(|v| *v <= 0.0)
            {
                fail(
                    e,
                    format!("{path}.{name}[{k}]"),
                    format!("{} is not a positive standard error", col[k]),
                );
            }
        }
        // A program's end of one segment and 0⁺ of the next share a strain: there the
        // order is the places' (validate_place).
        let (end, what, strictly) = match program {
            Some(p) => (p.strain(), "the program's strain", false),
            None => (spec.protocol.theta_strain(), "protocol.strain", true),
        };
        let mut prev = f64::NEG_INFINITY;
        for (k, &s) in a.strain.iter().enumerate() {
            if !(s.is_finite() && (0.0..=end * (1.0 + 1e-12)).contains(&s)) {
                fail(
                    e,
                    format!("{path}.strain[{k}]"),
                    format!("{s} is outside [0, {what} = {end}]"),
                );
                break;
            }
            if s < prev || (strictly && s == prev) {
                fail(
                    e,
                    format!("{path}.strain[{k}]"),
                    format!("{s} is not above the previous strain {prev}"),
                );
                break;
            }
            prev = s;
        }
        params = freed_count(fit);
    }
    if total > MAX_FIT_POINTS {
        fail(
            e,
            "fit.data",
            format!("{total} points is more than {MAX_FIT_POINTS}"),
        );
    }
    let residuals = total * fit.fit_to.quantities.len().max(1);
    if residuals <= params {
        fail(
            e,
            "fit.data",
            format!(
                "{residuals} data values for {params} free parameters: a fit needs more data \
                 than parameters"
            ),
        );
    }
}
