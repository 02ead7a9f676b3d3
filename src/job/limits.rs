//! The limits of a job spec's fields as data: the ranges, lengths and counts the validation
//! (`validate`, `experiment`) checks, in one table that the OpenAPI document is also
//! generated from (`api::schema_limits`), so that a form or a client built from the document
//! sends what the server accepts. A rule that relates two fields (φ below `gw.phi_j`, a log
//! grid's first strain below the strain) stays in the validation only; the document states
//! the range each field has on its own.

use super::Kind;
use super::program::{MAX_DIRECTION_DEG, MAX_PROGRAMS, MAX_SEGMENTS, MAX_TURN_DEG};
use super::validate::{
    MAX_ANGLES, MAX_DEM_PARTICLES, MAX_LABEL_CHARS, MAX_POINTS, MAX_REPLICAS, MAX_STRAIN,
    MAX_TAG_CHARS, MAX_TAGS, MIN_DEM_PARTICLES,
};

/// Every kind: a limit that holds whatever the job computes.
pub const ALL: &[Kind] = &[Kind::Gw, Kind::Dem, Kind::Experiment, Kind::Fit];

/// A closed or open interval a number must lie in. `field` is the schema path: the spec's
/// keys joined by dots, array items and one-of alternatives passed through (a segment's
/// strain is `protocol.programs.segments.shear.strain`); `kinds` the job kinds it holds for
/// (a top-level field only may differ by kind).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub field: &'static str,
    pub kinds: &'static [Kind],
    pub min: f64,
    pub min_open: bool,
    pub max: f64,
    pub max_open: bool,
    /// The field is an integer (its bounds are whole numbers).
    pub integer: bool,
}

impl Range {
    /// `[min, max]` for every kind.
    pub const fn closed(field: &'static str, min: f64, max: f64) -> Range {
        Range {
            field,
            kinds: ALL,
            min,
            min_open: false,
            max,
            max_open: false,
            integer: false,
        }
    }

    /// `(min, max]` for every kind.
    pub const fn above(field: &'static str, min: f64, max: f64) -> Range {
        Range {
            min_open: true,
            ..Range::closed(field, min, max)
        }
    }

    /// `(min, max)` for every kind.
    pub const fn open(field: &'static str, min: f64, max: f64) -> Range {
        Range {
            min_open: true,
            max_open: true,
            ..Range::closed(field, min, max)
        }
    }

    /// Whole numbers in `[min, max]` for every kind.
    pub const fn count(field: &'static str, min: usize, max: usize) -> Range {
        Range {
            integer: true,
            ..Range::closed(field, min as f64, max as f64)
        }
    }

    /// The same range for these kinds only.
    pub const fn for_kinds(self, kinds: &'static [Kind]) -> Range {
        Range { kinds, ..self }
    }

    /// Whether `value` lies in the range (a NaN or an infinity never does).
    pub fn contains(&self, value: f64) -> bool {
        value.is_finite()
            && if self.min_open {
                value > self.min
            } else {
                value >= self.min
            }
            && if self.max_open {
                value < self.max
            } else {
                value <= self.max
            }
    }
}

/// What a [`Size`] bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Measure {
    /// Characters of a string.
    Chars,
    /// Items of an array.
    Items,
}

/// The most (and, for arrays, the fewest) characters or items a field may have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Size {
    pub field: &'static str,
    pub measure: Measure,
    pub min: usize,
    pub max: usize,
    /// Free text: no control characters (`crate::text::check_free_text`).
    pub free_text: bool,
}

const fn chars(field: &'static str, max: usize, free_text: bool) -> Size {
    Size {
        field,
        measure: Measure::Chars,
        min: 0,
        max,
        free_text,
    }
}

const fn items(field: &'static str, min: usize, max: usize) -> Size {
    Size {
        field,
        measure: Measure::Items,
        min,
        max,
        free_text: false,
    }
}

// The ranges the validation checks, each named once.
pub const PHI: Range = Range::open("phi", 0.0, 1.0);
/// A random packing cannot be relaxed above this φ.
pub const DEM_PHI: Range = Range::above("phi", 0.0, 0.64).for_kinds(&[Kind::Dem]);
/// Tighter than 1e-14 is below what f64 can deliver.
pub const GW_TOLERANCE: Range = Range::closed("tolerance", 1e-14, 0.1).for_kinds(&[Kind::Gw]);
/// A DEM tolerance is a standard error of η12/η12_SS: from 0.1 % to 100 %.
pub const DEM_TOLERANCE: Range = Range::closed("tolerance", 1e-3, 1.0).for_kinds(&[Kind::Dem]);
pub const ALPHA0: Range = Range::closed("gw.alpha0", 0.0, 1e6);
pub const CHI0: Range = Range::closed("gw.chi0", 0.0, 1e6);
/// At β = 0 the trace of the fabric is conserved and its steady state is not unique.
pub const BETA: Range = Range::above("gw.beta", 0.0, 1e4);
pub const PHI_RCP: Range = Range::open("gw.phi_rcp", 0.0, 1.0);
pub const PHI_J: Range = Range::open("gw.phi_j", 0.0, 1.0);
pub const DEM_N: Range = Range::count("dem.n", MIN_DEM_PARTICLES, MAX_DEM_PARTICLES);
pub const DEM_N_START: Range = Range::count("dem.n_start", MIN_DEM_PARTICLES, MAX_DEM_PARTICLES);
pub const DEM_MAX_N: Range = Range::count("dem.max_n", MIN_DEM_PARTICLES, MAX_DEM_PARTICLES);
pub const SIZE_RATIO: Range = Range::closed("dem.size_ratio", 1.0, 2.0);
pub const MU: Range = Range::closed("dem.mu", 0.0, 10.0);
pub const REPLICAS: Range = Range::count("dem.replicas", 1, MAX_REPLICAS as usize);
pub const MAX_REPLICAS_RANGE: Range = Range::count("dem.max_replicas", 1, MAX_REPLICAS as usize);
pub const KN: Range = Range::above("dem.kn", 0.0, 1e8);
pub const KT: Range = Range::closed("dem.kt", 0.0, 1e8);
pub const CHECKPOINT_EVERY: Range = Range::closed("dem.checkpoint_every_strain", 1e-2, 1e3);
pub const MAX_DISPLACEMENT: Range = Range::above("dem.max_displacement", 0.0, 0.1);
pub const OUTPUT_EVERY: Range = Range::closed("dem.output_every_strain", 1e-4, 1.0);
pub const RELAXATION_TIME: Range = Range::above("dem.contact_damping.relaxation_time", 0.0, 1.0);
pub const PRESHEAR_STRAIN: Range = Range::closed("protocol.preshear.strain", 0.0, MAX_STRAIN);
pub const THETA: Range = Range::closed("protocol.theta_deg", -180.0, 180.0);
pub const STRAIN: Range = Range::above("protocol.strain", 0.0, MAX_STRAIN);
pub const RATE: Range = Range::above("protocol.rate", 0.0, 1e9);
pub const DIRECTION: Range = Range::closed(
    "protocol.programs.segments.shear.direction_deg",
    -MAX_DIRECTION_DEG,
    MAX_DIRECTION_DEG,
);
pub const FORCE_DIRECTION: Range = Range::closed(
    "protocol.programs.segments.force.direction_deg",
    -MAX_DIRECTION_DEG,
    MAX_DIRECTION_DEG,
);
pub const TURN_FROM: Range = Range::closed(
    "protocol.programs.segments.turn.from_deg",
    -MAX_TURN_DEG,
    MAX_TURN_DEG,
);
pub const TURN_TO: Range = Range::closed(
    "protocol.programs.segments.turn.to_deg",
    -MAX_TURN_DEG,
    MAX_TURN_DEG,
);
/// Every segment's strain (shear, force, turn, flow): the same range.
pub const SEGMENT_STRAINS: [Range; 4] = [
    Range::above("protocol.programs.segments.shear.strain", 0.0, MAX_STRAIN),
    Range::above("protocol.programs.segments.force.strain", 0.0, MAX_STRAIN),
    Range::above("protocol.programs.segments.turn.strain", 0.0, MAX_STRAIN),
    Range::above("protocol.programs.segments.flow.strain", 0.0, MAX_STRAIN),
];
pub const OUTPUT_POINTS: Range = Range::count("output.points", 1, MAX_POINTS as usize);
pub const FIRST_STRAIN: Range = Range::above("output.first_strain", 0.0, MAX_STRAIN);
pub const PLATE_AREA: Range = Range::above("instrument.plate_area_m2", 0.0, 1.0);
pub const GAP: Range = Range::above("instrument.gap_m", 0.0, 0.1);
pub const STROKE: Range = Range::above("instrument.stroke_m", 0.0, 10.0);
pub const FIRST_USABLE_STRAIN: Range = Range::above("instrument.first_usable_strain", 0.0, 1.0);
pub const ETA0: Range = Range::above("sample.eta0_pa_s", 0.0, 1e9);
pub const PARTICLE_DIAMETER: Range = Range::above("sample.particle_diameter_m", 0.0, 0.1);
pub const TEMPERATURE: Range = Range::closed("sample.temperature_c", -273.15, 1000.0);

/// Every range of the table (what the document states).
pub fn ranges() -> Vec<Range> {
    let mut all = vec![
        PHI,
        DEM_PHI,
        GW_TOLERANCE,
        DEM_TOLERANCE,
        ALPHA0,
        CHI0,
        BETA,
        PHI_RCP,
        PHI_J,
        DEM_N,
        DEM_N_START,
        DEM_MAX_N,
        SIZE_RATIO,
        MU,
        REPLICAS,
        MAX_REPLICAS_RANGE,
        KN,
        KT,
        CHECKPOINT_EVERY,
        MAX_DISPLACEMENT,
        OUTPUT_EVERY,
        RELAXATION_TIME,
        PRESHEAR_STRAIN,
        THETA,
        STRAIN,
        RATE,
        DIRECTION,
        FORCE_DIRECTION,
        TURN_FROM,
        TURN_TO,
        OUTPUT_POINTS,
        FIRST_STRAIN,
        PLATE_AREA,
        GAP,
        STROKE,
        FIRST_USABLE_STRAIN,
        ETA0,
        PARTICLE_DIAMETER,
        TEMPERATURE,
    ];
    all.extend(SEGMENT_STRAINS);
    all
}

/// Characters of an experiment's operator and sample fluid, at most.
pub const MAX_TEXT_CHARS: usize = 500;
/// Characters of an experiment's notes, at most.
pub const MAX_NOTES_CHARS: usize = 10_000;
/// Characters of an experiment's date, at most.
pub const MAX_DATE_CHARS: usize = 64;

/// Every length and count of the table.
pub fn sizes() -> Vec<Size> {
    vec![
        chars("label", MAX_LABEL_CHARS, true),
        items("tags", 0, MAX_TAGS),
        Size {
            min: 1,
            ..chars("tags", MAX_TAG_CHARS, true)
        },
        items("protocol.theta_deg", 1, MAX_ANGLES),
        items("protocol.programs", 1, MAX_PROGRAMS),
        items("protocol.programs.segments", 1, MAX_SEGMENTS),
        chars("protocol.programs.label", MAX_LABEL_CHARS, true),
        items("output.strains", 1, MAX_POINTS as usize),
        // A velocity gradient is a 3 × 3 matrix (serde refuses another shape).
        items("protocol.programs.segments.flow.velocity_gradient", 3, 3),
        items("protocol.programs.segments.flow.velocity_gradient.[]", 3, 3),
        chars("operator", MAX_TEXT_CHARS, false),
        chars("date", MAX_DATE_CHARS, false),
        chars("notes", MAX_NOTES_CHARS, false),
        chars("sample.fluid", MAX_TEXT_CHARS, false),
    ]
}

/// The top-level blocks that belong to some kinds only (any other kind refuses them, naming
/// the block), and the fields each kind requires besides `kind`.
pub const BLOCKS: &[(&str, &[Kind])] = &[
    ("gw", &[Kind::Gw, Kind::Fit]),
    ("dem", &[Kind::Dem]),
    ("fit", &[Kind::Fit]),
    ("output", &[Kind::Gw]),
    ("tolerance", &[Kind::Gw, Kind::Dem, Kind::Experiment]),
    ("instrument", &[Kind::Experiment]),
    ("instrument_profile", &[Kind::Experiment]),
    ("sample", &[Kind::Experiment]),
    ("operator", &[Kind::Experiment]),
    ("date", &[Kind::Experiment]),
    ("notes", &[Kind::Experiment]),
];

/// The fields a kind requires (besides `kind`).
pub fn required(kind: Kind) -> &'static [&'static str] {
    match kind {
        Kind::Gw | Kind::Dem => &["phi", "protocol"],
        Kind::Experiment => &["phi", "protocol", "instrument", "sample"],
        // The service writes a fit's φ and protocol from its target (`api::fit`).
        Kind::Fit => &["fit"],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A spec of `kind` carrying the block `name` (a value of its shape).
    fn with_block(kind: Kind, name: &str) -> serde_json::Value {
        let mut spec = serde_json::json!({
            "kind": kind.as_str(), "phi": 0.4,
            "protocol": {"preshear": {"strain": 1}, "theta_deg": [0], "strain": 1, "rate": 1}
        });
        let value = match name {
            "gw" | "dem" | "instrument_profile" => serde_json::json!({}),
            "fit" => serde_json::json!({"target": "x", "parameters": {"beta": {}}}),
            "output" => serde_json::json!({"points": 3}),
            "tolerance" => serde_json::json!(0.01),
            "instrument" => serde_json::json!({"plate_area_m2": 1e-4}),
            "sample" => serde_json::json!({"eta0_pa_s": 1}),
            _ => serde_json::json!("text"),
        };
        // A fit without its block stops at "fit: required" before any other rule.
        if kind == Kind::Fit {
            spec["fit"] = serde_json::json!({"target": "x", "parameters": {"beta": {}}});
        }
        spec[name] = value;
        spec
    }

    #[test]
    fn the_validation_refuses_exactly_the_blocks_the_table_makes_foreign() {
        for kind in ALL {
            for (name, kinds) in BLOCKS {
                let refused = match super::super::from_value(with_block(*kind, name)) {
                    Ok(_) => false,
                    Err(e) => e.errors().iter().any(|f| f.path == *name),
                };
                assert_eq!(
                    refused,
                    !kinds.contains(kind),
                    "{name} on a {} job",
                    kind.as_str()
                );
            }
        }
    }

    #[test]
    fn the_ranges_are_intervals() {
        for r in ranges() {
            assert!(r.min < r.max, "{}", r.field);
            assert!(!r.contains(f64::NAN) && !r.contains(f64::INFINITY));
            assert_eq!(r.contains(r.min), !r.min_open, "{}", r.field);
            assert_eq!(r.contains(r.max), !r.max_open, "{}", r.field);
        }
    }
}
