//! The `experiment` kind's blocks: the cross rheometer (`instrument`), the suspension
//! (`sample`) and the run's bookkeeping (`operator`, `date`, `notes`), with their rules —
//! among them the stroke check: the top plate's path must fit each stage's travel.
//!
//! Kept apart from the model/simulation blocks so that the kinds evolve independently.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::validate::FieldError;
use super::{JobSpec, Kind, Preshear};
use crate::experiment::rotational::{Geometry, Rheometer};
use crate::experiment::trajectory;

/// The instrument. `type` `"cross"` (the default): the cross rheometer, two plates on
/// perpendicular linear stages (x along the preshear direction e1, z along its vorticity
/// e3), a biaxial force sensor under the lower plate. `"rotational"`: a conventional
/// rotational rheometer (reversals θ = 180 and continued shear θ = 0 only; η32 is not
/// measured), whose files give stress, rate, viscosity or torque.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Instrument {
    /// `cross` (default) or `rotational`.
    #[serde(
        rename = "type",
        default,
        skip_serializing_if = "InstrumentType::is_cross"
    )]
    pub kind: InstrumentType,
    /// Area S of the upper plate, m² (the cross rheometer's; a rotational rheometer needs
    /// none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plate_area_m2: Option<f64>,
    /// A rotational rheometer's geometry, to convert a torque to a stress:
    /// `{"kind": "parallel_plate", "radius_m", "gap_m"}` or `{"kind": "cone_plate",
    /// "radius_m", "angle_deg"}`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geometry: Option<Geometry>,
    /// Gap between the plates, m.
    #[serde(default = "Instrument::default_gap_m")]
    pub gap_m: f64,
    /// Travel of each stage, m.
    #[serde(default = "Instrument::default_stroke_m")]
    pub stroke_m: f64,
    /// Lowest usable strain after the rotation (below it the stages are still settling on
    /// the new direction): the strain where η at 0⁺ is read. The paper's ≈ 1e-2.
    #[serde(default = "Instrument::default_first_usable_strain")]
    pub first_usable_strain: f64,
}

/// Which instrument measured an experiment.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum InstrumentType {
    #[default]
    Cross,
    Rotational,
}

impl InstrumentType {
    fn is_cross(&self) -> bool {
        *self == InstrumentType::Cross
    }
}

impl Instrument {
    /// The conversion's view of it.
    pub fn rheometer(&self) -> Rheometer {
        match self.kind {
            InstrumentType::Cross => Rheometer::Cross,
            InstrumentType::Rotational => Rheometer::Rotational {
                geometry: self.geometry,
            },
        }
    }

    fn default_gap_m() -> f64 {
        1e-3
    }
    fn default_stroke_m() -> f64 {
        0.025
    }
    fn default_first_usable_strain() -> f64 {
        1e-2
    }
}

/// The suspension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Sample {
    /// Viscosity of the suspending fluid η0, Pa·s: viscosities are reported relative to it.
    pub eta0_pa_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub particle_diameter_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fluid: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature_c: Option<f64>,
}

use super::limits::{self as L, Range};
pub use super::limits::{MAX_NOTES_CHARS, MAX_TEXT_CHARS};

/// Blocks of the experiment kind given to another kind.
pub(super) fn foreign_blocks(spec: &JobSpec) -> Vec<FieldError> {
    let present = [
        ("instrument", spec.instrument.is_some()),
        ("instrument_profile", spec.instrument_profile.is_some()),
        ("sample", spec.sample.is_some()),
        ("operator", spec.operator.is_some()),
        ("date", spec.date.is_some()),
        ("notes", spec.notes.is_some()),
    ];
    present
        .iter()
        .filter(|(_, p)| *p)
        .map(|(name, _)| FieldError {
            path: (*name).into(),
            message: "only for kind \"experiment\"".into(),
        })
        .collect()
}

fn fail(errors: &mut Vec<FieldError>, path: &str, message: String) {
    errors.push(FieldError {
        path: path.into(),
        message,
    });
}

/// `value` must lie in `limit` (the table `super::limits`, which the OpenAPI document states).
fn within(errors: &mut Vec<FieldError>, value: f64, limit: &Range) -> bool {
    if !limit.contains(value) {
        let l = if limit.min_open { "(" } else { "[" };
        let h = if limit.max_open { ")" } else { "]" };
        fail(
            errors,
            limit.field,
            format!("{value} is outside {l}{}, {}{h}", limit.min, limit.max),
        );
        return false;
    }
    true
}

fn text(errors: &mut Vec<FieldError>, path: &str, value: Option<&str>, max: usize) {
    if let Some(v) = value
        && v.chars().count() > max
    {
        fail(errors, path, format!("longer than {max} characters"));
    }
}

/// Rules of the experiment kind (the shared protocol rules run as for every kind).
pub(super) fn validate(spec: &JobSpec) -> Vec<FieldError> {
    let mut e = Vec::new();
    debug_assert_eq!(spec.kind, Kind::Experiment);
    for (field, present) in [("gw", spec.gw.is_some()), ("dem", spec.dem.is_some())] {
        if present {
            fail(&mut e, field, format!("only for kind \"{field}\""));
        }
    }
    if !spec.output.is_empty() {
        fail(
            &mut e,
            "output",
            "not used by kind \"experiment\": its strains are those of the uploaded data".into(),
        );
    }
    if spec.protocol.rate.is_none() {
        fail(
            &mut e,
            "protocol.rate",
            "required for kind \"experiment\": forces become viscosities through it".into(),
        );
    }
    let preshear = match spec.protocol.preshear {
        Preshear::Steady => {
            fail(
                &mut e,
                "protocol.preshear",
                "an experiment needs {\"strain\": ...}: the stages shear a finite strain".into(),
            );
            None
        }
        Preshear::Strain(s) => Some(s),
    };
    match &spec.instrument {
        None => fail(
            &mut e,
            "instrument",
            "required for kind \"experiment\" (plate_area_m2 at least)".into(),
        ),
        Some(i) if i.kind == InstrumentType::Rotational => {
            if let Some(a) = i.plate_area_m2 {
                within(&mut e, a, &L::PLATE_AREA);
            }
            if let Some(g) = &i.geometry {
                for (path, message) in g.problems("instrument.geometry") {
                    fail(&mut e, &path, message);
                }
            }
            within(&mut e, i.first_usable_strain, &L::FIRST_USABLE_STRAIN);
            for t in &spec.protocol.theta_deg.0 {
                if *t != 180.0 && *t != 0.0 {
                    fail(
                        &mut e,
                        "protocol.theta_deg",
                        format!(
                            "{t}: a rotational rheometer reverses its rate (180) or continues it \
                             (0), no other angle"
                        ),
                    );
                }
            }
        }
        Some(i) => {
            match i.plate_area_m2 {
                Some(a) => {
                    within(&mut e, a, &L::PLATE_AREA);
                }
                None => fail(
                    &mut e,
                    "instrument.plate_area_m2",
                    "required for the cross rheometer (instrument.type \"cross\", the default)"
                        .into(),
                ),
            }
            if i.geometry.is_some() {
                fail(
                    &mut e,
                    "instrument.geometry",
                    "only for instrument.type \"rotational\"".into(),
                );
            }
            let gap_ok = within(&mut e, i.gap_m, &L::GAP);
            let stroke_ok = within(&mut e, i.stroke_m, &L::STROKE);
            within(&mut e, i.first_usable_strain, &L::FIRST_USABLE_STRAIN);
            if gap_ok
                && stroke_ok
                && let Some(pre) = preshear.filter(|s| s.is_finite() && *s >= 0.0)
                && spec.protocol.theta_strain().is_finite()
                && spec.protocol.theta_strain() > 0.0
            {
                stroke(spec, i, pre, &mut e);
            }
            if gap_ok
                && stroke_ok
                && let Some(pre) = preshear.filter(|s| s.is_finite() && *s >= 0.0)
                && let Some(programs) = &spec.protocol.programs
            {
                program_stroke(programs, i, pre, &mut e);
            }
        }
    }
    match &spec.sample {
        None => fail(
            &mut e,
            "sample",
            "required for kind \"experiment\" (eta0_pa_s at least)".into(),
        ),
        Some(s) => {
            within(&mut e, s.eta0_pa_s, &L::ETA0);
            if let Some(d) = s.particle_diameter_m {
                within(&mut e, d, &L::PARTICLE_DIAMETER);
            }
            if let Some(t) = s.temperature_c {
                within(&mut e, t, &L::TEMPERATURE);
            }
            text(&mut e, "sample.fluid", s.fluid.as_deref(), MAX_TEXT_CHARS);
        }
    }
    if let Some(p) = &spec.instrument_profile {
        for (path, message) in p.problems() {
            fail(&mut e, &path, message);
        }
    }
    text(&mut e, "operator", spec.operator.as_deref(), MAX_TEXT_CHARS);
    text(
        &mut e,
        "date",
        spec.date.as_deref(),
        super::limits::MAX_DATE_CHARS,
    );
    text(&mut e, "notes", spec.notes.as_deref(), MAX_NOTES_CHARS);
    e
}

/// The stroke check of a program job: along each program's whole path (the preshear along
/// x, then its segments: straight legs, arcs, the half-disc of a force segment), both
/// stages' excursions must fit the stroke. The first segment where an axis's excursion
/// passes it is named, with the excursion and the stroke.
fn program_stroke(
    programs: &[super::program::Program],
    i: &Instrument,
    preshear: f64,
    e: &mut Vec<FieldError>,
) {
    let limit = i.stroke_m * (1.0 + 1e-12);
    let pre_mm = preshear * i.gap_m * 1e3;
    if preshear * i.gap_m > limit {
        fail(
            e,
            "protocol.preshear.strain",
            format!(
                "the preshear alone moves the top plate {pre_mm:.3} mm along stage x, beyond \
                 instrument.stroke_m = {} m",
                i.stroke_m
            ),
        );
        return;
    }
    let usable = |p: &super::program::Program| {
        p.segments
            .iter()
            .all(|s| s.strain().is_finite() && s.strain() > 0.0)
    };
    for (k, program) in programs.iter().enumerate().filter(|(_, p)| usable(p)) {
        let spans = trajectory::program_spans(i.gap_m, preshear, program);
        for (axis, name) in ["x", "z"].iter().enumerate() {
            let Some(j) = spans.iter().skip(1).position(|s| s[axis] > limit) else {
                continue;
            };
            let span = spans[j + 1][axis];
            let segment = &program.segments[j];
            let bound = if program.segments[..=j]
                .iter()
                .any(|s| matches!(s, super::program::Segment::Force(_)))
            {
                " (a force segment's direction is an output: its reach is the half-disc its \
                 velocity stays in, within 90° of the force)"
            } else {
                ""
            };
            fail(
                e,
                &format!("protocol.programs[{k}].segments[{j}].{}", segment.name()),
                format!(
                    "program {k}, segment {j} ({}): the top plate's excursion along stage \
                     {name} reaches {:.3} mm (preshear {pre_mm:.3} mm along x, then the \
                     program's path){bound}, {:.3} mm beyond instrument.stroke_m = {} m",
                    segment.name(),
                    span * 1e3,
                    (span - i.stroke_m) * 1e3,
                    i.stroke_m
                ),
            );
        }
    }
}

/// The stroke check: per stage axis, the span of the top plate's path (preshear along e1,
/// then along the rotated direction) over every angle must fit the stroke. The worst angle
/// of each axis is reported with the excess.
fn stroke(spec: &JobSpec, i: &Instrument, preshear: f64, e: &mut Vec<FieldError>) {
    let mut worst: [Option<(f64, f64)>; 2] = [None, None];
    for &theta in &spec.protocol.theta_deg.0 {
        let span = trajectory::span(i.gap_m, preshear, spec.protocol.theta_strain(), theta);
        for axis in 0..2 {
            if span[axis] > i.stroke_m * (1.0 + 1e-12)
                && worst[axis].is_none_or(|(_, s)| span[axis] > s)
            {
                worst[axis] = Some((theta, span[axis]));
            }
        }
    }
    for (axis, name) in ["x", "z"].iter().enumerate() {
        let Some((theta, span)) = worst[axis] else {
            continue;
        };
        let pre_mm = preshear * i.gap_m * 1e3;
        // The preshear alone is along x: blame it when it alone is too long.
        let field = if axis == 0 && preshear * i.gap_m > i.stroke_m {
            "protocol.preshear.strain"
        } else {
            "protocol.strain"
        };
        fail(
            e,
            field,
            format!(
                "theta_deg = {theta}: the top plate travels over {:.3} mm along stage {name} \
                 (preshear {pre_mm:.3} mm along x, then {:.3} mm along the rotated direction), \
                 {:.3} mm beyond instrument.stroke_m = {} m",
                span * 1e3,
                spec.protocol.theta_strain() * i.gap_m * 1e3,
                (span - i.stroke_m) * 1e3,
                i.stroke_m
            ),
        );
    }
}
