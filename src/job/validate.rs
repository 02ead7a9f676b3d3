//! Validation rules of a job spec. Every rule reports the field path and what it requires.

use std::fmt;

use super::limits as L;
use super::{DemParams, JobSpec, Kind, ParticleCount, Preshear, Spacing, Stiffness};

/// Largest strain a job may ask for (before or after the rotation).
pub const MAX_STRAIN: f64 = 1e6;
/// Largest number of output strains per angle.
pub const MAX_POINTS: u64 = 1_000_000;
/// Largest number of angles in one sweep.
pub const MAX_ANGLES: usize = 3601;
/// Largest number of points (angles × strains) in one job.
pub const MAX_TOTAL_POINTS: u64 = 2_000_000;
pub const MAX_LABEL_CHARS: usize = 500;
pub const MAX_TAGS: usize = 32;
pub const MAX_TAG_CHARS: usize = 64;

/// One violated rule: where, and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldError {
    /// Field path such as `protocol.theta_deg[3]`.
    pub path: String,
    /// The rule, phrased with the offending value, e.g. `400 is outside [-180, 180]`.
    pub message: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path, self.message)
    }
}

/// Why a job was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum JobError {
    /// The text is not JSON (syntax error or truncated), with line and column.
    #[error("{0}")]
    Malformed(FieldError),
    /// The JSON does not have the schema's shape (unknown field, wrong type, missing field).
    #[error("{0}")]
    Syntax(FieldError),
    /// The shape is right but values break rules (all of them are listed).
    #[error("{}", join(.0))]
    Invalid(Vec<FieldError>),
}

fn join(errors: &[FieldError]) -> String {
    errors
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}

impl JobError {
    pub(super) fn from_serde(err: serde_path_to_error::Error<serde_json::Error>) -> JobError {
        let path = err.path().to_string();
        let inner = err.into_inner();
        let malformed = matches!(
            inner.classify(),
            serde_json::error::Category::Syntax | serde_json::error::Category::Eof
        );
        let path = if path == "." || path.is_empty() {
            "(document)".to_string()
        } else {
            path
        };
        let error = FieldError {
            path,
            message: inner.to_string(),
        };
        if malformed {
            JobError::Malformed(error)
        } else {
            JobError::Syntax(error)
        }
    }

    /// Every violated rule.
    pub fn errors(&self) -> Vec<FieldError> {
        match self {
            JobError::Malformed(e) | JobError::Syntax(e) => vec![e.clone()],
            JobError::Invalid(list) => list.clone(),
        }
    }
}

/// A number as a person would write it: `400`, `0.45`, `1e-14`, `2e6`.
fn num(x: f64) -> String {
    let a = x.abs();
    if a != 0.0 && a.is_finite() && !(1e-4..1e6).contains(&a) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

struct Rules(Vec<FieldError>);

impl Rules {
    fn fail(&mut self, path: impl Into<String>, message: impl Into<String>) {
        self.0.push(FieldError {
            path: path.into(),
            message: message.into(),
        });
    }

    /// `value` must be a finite number in the interval; `lo_open`/`hi_open` choose strictness.
    fn range(&mut self, path: &str, value: f64, lo: (f64, bool), hi: (f64, bool)) -> bool {
        if !value.is_finite() {
            self.fail(path, format!("{value} is not a finite number"));
            return false;
        }
        let below = if lo.1 { value <= lo.0 } else { value < lo.0 };
        let above = if hi.1 { value >= hi.0 } else { value > hi.0 };
        if below || above {
            let l = if lo.1 { "(" } else { "[" };
            let h = if hi.1 { ")" } else { "]" };
            self.fail(
                path,
                format!(
                    "{} is outside {l}{}, {}{h}",
                    num(value),
                    num(lo.0),
                    num(hi.0)
                ),
            );
            return false;
        }
        true
    }

    /// `value` must lie in `limit` (one of the table `super::limits`, which the OpenAPI
    /// document states); `path` is where it is in this spec.
    fn limit(&mut self, path: &str, value: f64, limit: &super::limits::Range) -> bool {
        self.range(
            path,
            value,
            (limit.min, limit.min_open),
            (limit.max, limit.max_open),
        )
    }

    /// [`Rules::limit`] at the limit's own field.
    fn field(&mut self, value: f64, limit: &super::limits::Range) -> bool {
        self.limit(limit.field, value, limit)
    }
}

const CLOSED: bool = false;

pub(super) fn validate(spec: &JobSpec) -> Vec<FieldError> {
    let mut r = Rules(Vec::new());
    validate_meta(spec, &mut r);
    let phi_ok = r.field(spec.phi, &L::PHI);
    if spec.kind != Kind::Experiment {
        r.0.extend(super::experiment::foreign_blocks(spec));
    }
    if spec.kind != Kind::Fit && spec.fit.is_some() {
        r.fail("fit", "only for kind \"fit\"");
    }
    match spec.kind {
        Kind::Experiment => r.0.extend(super::experiment::validate(spec)),
        Kind::Gw => {
            if spec.dem.is_some() {
                r.fail("dem", "only for kind \"dem\"");
            }
            validate_gw(spec, phi_ok, true, &mut r);
            validate_output(spec, &mut r);
        }
        Kind::Fit => {
            validate_gw(spec, phi_ok, false, &mut r);
            r.0.extend(super::fit::validate(spec));
        }
        Kind::Dem => {
            if spec.gw.is_some() {
                r.fail("gw", "only for kind \"gw\"");
            }
            if !spec.output.is_empty() {
                r.fail(
                    "output",
                    "not used by kind \"dem\": it outputs every dem.output_every_strain",
                );
            }
            validate_dem(spec, phi_ok, &mut r);
        }
    }
    validate_protocol(spec, &mut r);
    if spec.kind == Kind::Gw {
        r.field(
            spec.tolerance.unwrap_or(super::DEFAULT_TOLERANCE),
            &L::GW_TOLERANCE,
        );
    }
    r.0
}

fn validate_meta(spec: &JobSpec, r: &mut Rules) {
    // One rule for free text (`crate::text`): bounded, no control characters.
    if let Some(label) = &spec.label {
        free_text("label", label, r);
    }
    if spec.tags.len() > MAX_TAGS {
        r.fail("tags", format!("more than {MAX_TAGS} tags"));
    }
    for (i, tag) in spec.tags.iter().enumerate() {
        let path = format!("tags[{i}]");
        if tag.trim().is_empty() {
            r.fail(&path, "is empty");
        } else if tag.chars().count() > MAX_TAG_CHARS {
            r.fail(&path, format!("longer than {MAX_TAG_CHARS} characters"));
        } else if tag.chars().any(char::is_control) {
            r.fail(&path, "contains a control character");
        } else if let Some(j) = spec.tags[..i].iter().position(|t| t == tag) {
            r.fail(&path, format!("{tag:?} repeats tags[{j}]"));
        }
    }
}

/// `check_phi`: φ against the block's φ_J and φ_rcp (a fit checks them against its bounds).
fn validate_gw(spec: &JobSpec, phi_ok: bool, check_phi: bool, r: &mut Rules) {
    let gw = spec.gw.unwrap_or_default();
    r.field(gw.alpha0, &L::ALPHA0);
    r.field(gw.chi0, &L::CHI0);
    // At β = 0 the trace of the fabric is conserved and its steady state is not unique.
    r.field(gw.beta, &L::BETA);
    let rcp_ok = r.field(gw.phi_rcp, &L::PHI_RCP);
    let j_ok = r.field(gw.phi_j, &L::PHI_J);
    if !check_phi {
        return;
    }
    if phi_ok && j_ok && spec.phi >= gw.phi_j {
        r.fail(
            "phi",
            format!(
                "{} is not below phi_j = {}: the steady preshear is jammed",
                spec.phi, gw.phi_j
            ),
        );
    } else if phi_ok && rcp_ok && spec.phi >= gw.phi_rcp {
        r.fail(
            "phi",
            format!(
                "{} is not below phi_rcp = {}: the hydrodynamic viscosity diverges",
                spec.phi, gw.phi_rcp
            ),
        );
    }
}

/// Most replicas of one DEM job (explicit or added for a tolerance).
pub const MAX_REPLICAS: u32 = 64;

/// Smallest DEM system: the box must hold the Lees–Edwards minimum image of every pair.
pub const MIN_DEM_PARTICLES: usize = 50;
pub const MAX_DEM_PARTICLES: usize = 100_000;

/// The rules of a simulation job (its errors listed in this order).
fn validate_dem(spec: &JobSpec, phi_ok: bool, r: &mut Rules) {
    let d = spec.dem.clone().unwrap_or_default();
    dem_packing(spec, &d, phi_ok, r);
    dem_replicas(spec, &d, r);
    dem_contacts_and_steps(&d, r);
    dem_protocol(spec, &d, r);
}

/// The packing: number of particles, volume fraction, size ratio, friction.
fn dem_packing(spec: &JobSpec, d: &DemParams, phi_ok: bool, r: &mut Rules) {
    let count = |r: &mut Rules, path: &str, n: usize| {
        // dem.n, dem.n_start and dem.max_n share one range.
        if !L::DEM_N.contains(n as f64) {
            r.fail(
                path,
                format!("{n} is outside [{MIN_DEM_PARTICLES}, {MAX_DEM_PARTICLES}]"),
            );
        }
    };
    match d.n {
        ParticleCount::Fixed(n) => {
            count(r, "dem.n", n);
            for (path, v) in [("dem.n_start", d.n_start), ("dem.max_n", d.max_n)] {
                if v.is_some() {
                    r.fail(
                        path,
                        "only with dem.n: \"auto\" (a fixed dem.n is the size)",
                    );
                }
            }
        }
        ParticleCount::Auto => {
            if spec.tolerance.is_none() {
                r.fail(
                    "dem.n",
                    "\"auto\" needs a tolerance: the size grows until the finite-size shift \
                     of η12_SS and of η12/η12_SS between two sizes is below it (give \
                     \"tolerance\", or a number of particles)",
                );
            }
            if d.initial.is_some() {
                r.fail(
                    "dem.n",
                    "\"auto\" needs generated packings; dem.initial fixes the particles",
                );
            }
            let start = d.n_start.unwrap_or(super::DEFAULT_N_START);
            let max = d.max_n.unwrap_or(super::DEFAULT_MAX_N);
            count(r, "dem.n_start", start);
            count(r, "dem.max_n", max);
            if max < 2 * start {
                r.fail(
                    "dem.max_n",
                    format!(
                        "{max} is below twice dem.n_start ({start}): \"auto\" compares at \
                         least two sizes, n_start and 2 × n_start"
                    ),
                );
            }
        }
    }
    if phi_ok && !L::DEM_PHI.contains(spec.phi) {
        r.fail(
            "phi",
            format!(
                "{} is above {}: a random packing cannot be relaxed there",
                spec.phi,
                L::DEM_PHI.max
            ),
        );
    }
    r.field(d.size_ratio, &L::SIZE_RATIO);
    r.field(d.mu, &L::MU);
}

/// Replicas and the tolerance they measure the error against.
fn dem_replicas(spec: &JobSpec, d: &DemParams, r: &mut Rules) {
    if !L::REPLICAS.contains(d.replicas.into()) {
        r.fail(
            "dem.replicas",
            format!("{} is outside [1, {MAX_REPLICAS}]", d.replicas),
        );
    }
    if !L::MAX_REPLICAS_RANGE.contains(d.max_replicas.into()) {
        r.fail(
            "dem.max_replicas",
            format!("{} is outside [1, {MAX_REPLICAS}]", d.max_replicas),
        );
    }
    if d.initial.is_some() && (d.replicas > 1 || spec.tolerance.is_some()) {
        r.fail(
            "dem.replicas",
            "replicas need generated packings (new seeds); dem.initial gives one configuration",
        );
    }
    if let Some(tol) = spec.tolerance {
        r.field(tol, &L::DEM_TOLERANCE);
        if d.max_replicas < 2 {
            r.fail(
                "dem.max_replicas",
                format!(
                    "{}: a tolerance needs at least 2 replicas to measure an error",
                    d.max_replicas
                ),
            );
        }
    }
}

/// The contact law (stiffnesses, damping), the numerics, the initial configuration.
fn dem_contacts_and_steps(d: &DemParams, r: &mut Rules) {
    if let Stiffness::Value(kn) = d.kn {
        r.field(kn, &L::KN);
    }
    if let Stiffness::Value(kt) = d.kt {
        r.field(kt, &L::KT);
    }
    r.field(d.checkpoint_every_strain, &L::CHECKPOINT_EVERY);
    r.field(d.max_displacement, &L::MAX_DISPLACEMENT);
    r.field(d.output_every_strain, &L::OUTPUT_EVERY);
    if let Some(path) = &d.initial {
        let p = std::path::Path::new(path);
        if path.is_empty()
            || p.is_absolute()
            || p.components()
                .any(|c| matches!(c, std::path::Component::ParentDir))
        {
            r.fail(
                "dem.initial",
                format!("{path:?} must be a relative path without `..`"),
            );
        }
    }
    if let Some(sha) = &d.initial_sha256 {
        if d.initial.is_none() {
            r.fail(
                "dem.initial_sha256",
                "names the contents of dem.initial, which is absent",
            );
        } else if sha.len() != 64 || !sha.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f')) {
            r.fail(
                "dem.initial_sha256",
                format!("{sha:?} is not a SHA-256 (64 lowercase hexadecimal digits)"),
            );
        }
    }
    if let crate::job::ContactDampingSpec::RelaxationTime(tau) = d.contact_damping {
        r.field(tau, &L::RELAXATION_TIME);
    }
}

/// The protocol as a simulation sees it: a preshear from rest, a bounded number of points.
fn dem_protocol(spec: &JobSpec, d: &DemParams, r: &mut Rules) {
    match spec.protocol.preshear {
        Preshear::Steady => r.fail(
            "protocol.preshear",
            "a simulation needs {\"strain\": ...}: it shears from a packing at rest",
        ),
        Preshear::Strain(0.0) => {
            if d.initial.is_none() {
                r.fail(
                    "protocol.preshear.strain",
                    "0 (no preshear) needs dem.initial: the state to rotate from; \
                     a generated packing is at rest",
                );
            }
        }
        Preshear::Strain(s) => {
            if s.is_finite() && s < d.output_every_strain {
                r.fail(
                    "protocol.preshear.strain",
                    format!(
                        "{s} is below dem.output_every_strain = {}",
                        d.output_every_strain
                    ),
                );
            }
        }
    }
    // Points per angle: one per output interval after the rotation, plus 0⁺.
    let per_angle = spec.protocol.theta_strain() / d.output_every_strain;
    let angles = spec.protocol.theta_deg.0.len() as f64;
    if per_angle.is_finite() && (per_angle + 1.0) * angles > MAX_TOTAL_POINTS as f64 {
        r.fail(
            "dem.output_every_strain",
            format!(
                "{} points is more than {MAX_TOTAL_POINTS}",
                ((per_angle + 1.0) * angles) as u64
            ),
        );
    }
}

fn validate_protocol(spec: &JobSpec, r: &mut Rules) {
    let p = &spec.protocol;
    if let Preshear::Strain(s) = p.preshear {
        r.field(s, &L::PRESHEAR_STRAIN);
    }
    if p.mirror.is_some() && !matches!(spec.kind, Kind::Gw | Kind::Dem) {
        r.fail(
            "protocol.mirror",
            format!(
                "applies to gw and dem jobs only (a {} job computes nothing to mirror)",
                spec.kind.as_str()
            ),
        );
    }
    match &p.programs {
        None => validate_thetas(p, r),
        Some(programs) => {
            if !p.theta_deg.is_empty() {
                r.fail(
                    "protocol.theta_deg",
                    "not together with protocol.programs: a θ job is the set of one-segment \
                     programs it spells; give one or the other",
                );
            }
            if p.strain.is_some() {
                r.fail(
                    "protocol.strain",
                    "not with protocol.programs: each segment gives its own strain",
                );
            }
            validate_programs(spec.kind, programs, r);
        }
    }
    if let Some(rate) = p.rate {
        r.field(rate, &L::RATE);
    }
}

/// The θ list and the strain after the rotation of a θ job.
fn validate_thetas(p: &super::Protocol, r: &mut Rules) {
    let thetas = &p.theta_deg.0;
    if thetas.is_empty() {
        r.fail(
            "protocol.theta_deg",
            "needs at least one angle (or give protocol.programs)",
        );
    } else if thetas.len() > MAX_ANGLES {
        r.fail(
            "protocol.theta_deg",
            format!("{} angles is more than {MAX_ANGLES}", thetas.len()),
        );
    }
    for (i, &t) in thetas.iter().enumerate().take(MAX_ANGLES) {
        let path = format!("protocol.theta_deg[{i}]");
        if r.limit(&path, t, &L::THETA)
            && let Some(j) = thetas[..i].iter().position(|&u| u == t)
        {
            r.fail(&path, format!("{t} repeats protocol.theta_deg[{j}]"));
        }
    }
    match p.strain {
        Some(strain) => {
            r.field(strain, &L::STRAIN);
        }
        None => r.fail(
            "protocol.strain",
            "required with protocol.theta_deg: the strain after the rotation",
        ),
    }
}

/// Free text shown with results (a job's or a program's label): bounded, no control
/// characters ([`crate::text::check_free_text`], the rule of every free text).
fn free_text(path: &str, text: &str, r: &mut Rules) {
    if let Err(message) = crate::text::check_free_text(text, MAX_LABEL_CHARS) {
        r.fail(path, message);
    }
}

/// The rules of `protocol.programs` (docs/programs.md), every error with its segment's path.
fn validate_programs(kind: Kind, programs: &[super::program::Program], r: &mut Rules) {
    use super::program::{MAX_PROGRAMS, MAX_SEGMENTS, Segment};
    // Every kind takes programs: the GW model, the DEM and experiments run along them, a
    // fit's are its target's (written in by the service) and the GW model runs along them.
    if programs.is_empty() {
        r.fail("protocol.programs", "needs at least one program");
    } else if programs.len() > MAX_PROGRAMS {
        r.fail(
            "protocol.programs",
            format!("{} programs is more than {MAX_PROGRAMS}", programs.len()),
        );
    }
    for (i, program) in programs.iter().enumerate().take(MAX_PROGRAMS) {
        let base = format!("protocol.programs[{i}]");
        if let Some(label) = &program.label {
            free_text(&format!("{base}.label"), label, r);
        }
        let segments = &program.segments;
        if segments.is_empty() {
            r.fail(format!("{base}.segments"), "needs at least one segment");
        } else if segments.len() > MAX_SEGMENTS {
            r.fail(
                format!("{base}.segments"),
                format!("{} segments is more than {MAX_SEGMENTS}", segments.len()),
            );
        }
        let mut total = 0.0;
        for (j, segment) in segments.iter().enumerate().take(MAX_SEGMENTS) {
            let at = format!("{base}.segments[{j}].{}", segment.name());
            let direction = |r: &mut Rules, field: &str, value: f64, limit: &L::Range| {
                r.limit(&format!("{at}.{field}"), value, limit);
            };
            match segment {
                Segment::Shear(d) => direction(r, "direction_deg", d.direction_deg, &L::DIRECTION),
                Segment::Force(d) => {
                    direction(r, "direction_deg", d.direction_deg, &L::FORCE_DIRECTION);
                }
                Segment::Turn(t) => {
                    direction(r, "from_deg", t.from_deg, &L::TURN_FROM);
                    direction(r, "to_deg", t.to_deg, &L::TURN_TO);
                }
                Segment::Flow(f) => {
                    if kind != Kind::Gw {
                        r.fail(
                            &at,
                            "a general velocity gradient needs other boundary conditions than \
                             a sheared gap: the GW model only (use shear, turn or force)",
                        );
                    }
                    flow_gradient(&at, &f.velocity_gradient, r);
                }
            }
            let strain_limit = L::SEGMENT_STRAINS
                .iter()
                .find(|l| l.field.ends_with(&format!(".{}.strain", segment.name())))
                .unwrap_or(&L::SEGMENT_STRAINS[0]);
            if r.limit(&format!("{at}.strain"), segment.strain(), strain_limit) {
                total += segment.strain();
            }
        }
        if total > MAX_STRAIN {
            r.fail(
                format!("{base}.segments"),
                format!(
                    "the program's strain {} is more than {}",
                    num(total),
                    num(MAX_STRAIN)
                ),
            );
        }
    }
}

/// A `flow` segment's velocity gradient: finite, traceless, with a strain rate.
fn flow_gradient(at: &str, l: &[[f64; 3]; 3], r: &mut Rules) {
    let path = format!("{at}.velocity_gradient");
    let mut finite = true;
    for (a, row) in l.iter().enumerate() {
        for (b, &x) in row.iter().enumerate() {
            if !x.is_finite() {
                r.fail(
                    format!("{path}[{a}][{b}]"),
                    format!("{x} is not a finite number"),
                );
                finite = false;
            }
        }
    }
    if !finite {
        return;
    }
    let norm = l.iter().flatten().map(|x| x * x).sum::<f64>().sqrt();
    let trace = l[0][0] + l[1][1] + l[2][2];
    // Rate of strain: √(2 E:E), E the symmetric part.
    let rate = (0..3)
        .flat_map(|a| (0..3).map(move |b| (a, b)))
        .map(|(a, b)| 0.5 * (l[a][b] + l[b][a]))
        .map(|e| 2.0 * e * e)
        .sum::<f64>()
        .sqrt();
    if trace.abs() > super::program::TRACE_RTOL * norm {
        r.fail(
            &path,
            format!(
                "its trace {} is not 0: a suspension of rigid particles in a liquid is \
                 incompressible",
                num(trace)
            ),
        );
    } else if rate <= 1e-12 * norm || norm == 0.0 {
        r.fail(
            &path,
            "has no rate of strain (a pure rotation or zero): nothing shears the suspension",
        );
    }
}

/// The output's grid or list against the strains it applies to: a θ job's strain after the
/// rotation, or each segment's own strain.
fn validate_output(spec: &JobSpec, r: &mut Rules) {
    let out = &spec.output;
    // The longest stretch a listed strain may reach, the shortest a log grid must start
    // below (with its path), and how many series the grid or list repeats over.
    let (strain, shortest, angles) = match &spec.protocol.programs {
        None => {
            let s = spec.protocol.theta_strain();
            (
                s,
                (s, "protocol.strain".to_string()),
                spec.protocol.theta_deg.0.len().max(1) as u64,
            )
        }
        Some(programs) => {
            let mut longest = 0.0f64;
            let mut shortest = (f64::INFINITY, String::new());
            let mut segments = 0u64;
            for (i, p) in programs.iter().enumerate() {
                for (j, s) in p.segments.iter().enumerate() {
                    segments += 1;
                    let x = s.strain();
                    longest = longest.max(x);
                    if x < shortest.0 {
                        shortest = (
                            x,
                            format!("protocol.programs[{i}].segments[{j}].{}.strain", s.name()),
                        );
                    }
                }
            }
            (longest, shortest, segments.max(1))
        }
    };
    let series = if spec.protocol.has_programs() {
        "segments"
    } else {
        "angles"
    };
    if let Some(list) = &out.strains {
        for (field, present) in [
            ("points", out.points.is_some()),
            ("spacing", out.spacing.is_some()),
            ("first_strain", out.first_strain.is_some()),
        ] {
            if present {
                r.fail(
                    format!("output.{field}"),
                    "not allowed together with output.strains",
                );
            }
        }
        if list.is_empty() {
            r.fail("output.strains", "needs at least one strain");
        } else if list.len() as u64 > MAX_POINTS {
            r.fail(
                "output.strains",
                format!("{} strains is more than {MAX_POINTS}", list.len()),
            );
        } else if list.len() as u64 * angles > MAX_TOTAL_POINTS {
            r.fail(
                "output.strains",
                format!(
                    "{angles} {series} × {} strains is more than {MAX_TOTAL_POINTS} points",
                    list.len()
                ),
            );
        }
        let mut prev: Option<f64> = None;
        for (i, &s) in list.iter().enumerate().take(MAX_POINTS as usize) {
            let path = format!("output.strains[{i}]");
            if !r.range(&path, s, (0.0, CLOSED), (strain.max(0.0), CLOSED)) {
                continue;
            }
            if let Some(p) = prev
                && s <= p
            {
                r.fail(&path, format!("{s} is not above the previous strain {p}"));
            }
            prev = Some(s);
        }
        return;
    }
    let points = out.points.unwrap_or(super::DEFAULT_OUTPUT_POINTS);
    let spacing = out.spacing.unwrap_or_default();
    if !L::OUTPUT_POINTS.contains(points as f64) {
        r.fail(
            "output.points",
            format!("{points} is outside [1, {}]", num(MAX_POINTS as f64)),
        );
    } else if (points + 1) * angles > MAX_TOTAL_POINTS {
        r.fail(
            "output.points",
            format!(
                "{angles} {series} × {} strains is more than {MAX_TOTAL_POINTS} points",
                points + 1
            ),
        );
    }
    match spacing {
        Spacing::Linear => {
            if out.first_strain.is_some() {
                r.fail("output.first_strain", "only allowed with spacing \"log\"");
            }
        }
        Spacing::Log => {
            if points < 2 {
                r.fail(
                    "output.points",
                    format!("{points} is below 2, the minimum for spacing \"log\""),
                );
            }
            if let Some(first) = out.first_strain
                && r.field(first, &L::FIRST_STRAIN)
                && shortest.0.is_finite()
                && first >= shortest.0
            {
                r.fail(
                    "output.first_strain",
                    format!("{first} is not below {} = {}", shortest.1, shortest.0),
                );
            }
        }
    }
}
