//! Which column of a file is which channel, and in what unit.
//!
//! Three sources, strongest first: the upload's explicit mapping (`columns=F_parallel:Force
//! parallel,...`), the job's instrument profile (the same mapping, stored with the job so
//! that every file of that instrument goes through unchanged), then the built-in aliases
//! (names compared case-insensitively, with `_`, `-`, `.` and spaces ignored). A mapping
//! always wins: a column it names is that channel whatever its name says, and a column it
//! does not name but whose alias is a mapped channel is left unused. The provenance records
//! for each column where its channel came from.
//!
//! Forces given as `Fx`/`Fz` are on the sensor's axes, which only the instrument's owner
//! knows: they are accepted only with `force_axes` stated (`flow`: the sensor turns with the
//! flow, Fx = F∥ and Fz = F⊥; `stage`: fixed to the stages, x along the preshear direction e1
//! and z along its vorticity e3, projected onto the rotated flow frame with θ).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// Standard gravity, m/s² (exact by definition): gram-force and kilogram-force to N.
pub const STANDARD_GRAVITY: f64 = 9.806_65;

/// One pound-force in N (exact: 0.45359237 kg × standard gravity).
pub const POUND_FORCE_N: f64 = 4.448_221_615_260_5;

/// A channel the conversion uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Channel {
    Time,
    FParallel,
    FPerp,
    /// Force along the sensor's x axis (see [`ForceAxes`]).
    Fx,
    /// Force along the sensor's z axis.
    Fz,
    X,
    Z,
    Theta,
    /// A point number: recognised so that it is not mistaken for data, never converted.
    Index,
    /// A rotational rheometer's channels (`docs/experiments-files.md`, "Conventional
    /// rotational rheometers"): shear stress, Pa.
    ShearStress,
    /// Shear rate, 1/s (signed: a reversal is a block of the opposite sign).
    ShearRate,
    /// Shear viscosity, Pa·s.
    Viscosity,
    /// Shear strain (a fraction).
    Strain,
    /// Torque, N·m (to a stress through the geometry).
    Torque,
    /// The measuring system's angular displacement (deflection angle), rad: a strain
    /// through the geometry (φR/h, φ/α) when the file has no strain column.
    Deflection,
}

/// How the sensor's Fx/Fz axes sit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum ForceAxes {
    /// Turned with the flow direction: Fx is F∥, Fz is F⊥.
    Flow,
    /// Fixed to the stages: x along the preshear direction e1, z along e3.
    Stage,
}

impl ForceAxes {
    pub fn parse(s: &str) -> Option<ForceAxes> {
        match s.trim() {
            "flow" => Some(ForceAxes::Flow),
            "stage" => Some(ForceAxes::Stage),
            _ => None,
        }
    }
}

/// Every channel, in the order of the provenance.
pub const CHANNELS: [Channel; 15] = [
    Channel::Time,
    Channel::FParallel,
    Channel::FPerp,
    Channel::Fx,
    Channel::Fz,
    Channel::X,
    Channel::Z,
    Channel::Theta,
    Channel::Index,
    Channel::ShearStress,
    Channel::ShearRate,
    Channel::Viscosity,
    Channel::Strain,
    Channel::Torque,
    Channel::Deflection,
];

/// A name reduced for comparison: lower case, without `_`, `-`, `.` and spaces.
pub fn key(name: &str) -> String {
    name.chars()
        .filter(|c| !matches!(c, '_' | '-' | ' ' | '.' | '\u{a0}'))
        .flat_map(char::to_lowercase)
        .collect()
}

impl Channel {
    /// The built-in aliases.
    pub fn of(name: &str) -> Option<Channel> {
        Some(match key(name).as_str() {
            // rSpace's `Time (sequence)` runs on over the actions (`Time (action)` restarts).
            "time" | "t" | "zeit" | "temps" | "time(sequence)" => Channel::Time,
            "fparallel" | "fpar" | "f∥" | "forceparallel" | "parallelforce" | "fpara" => {
                Channel::FParallel
            }
            "fperp" | "fperpendicular" | "f⊥" | "forceperpendicular" | "perpendicularforce"
            | "forceperp" => Channel::FPerp,
            "fx" | "forcex" | "xforce" => Channel::Fx,
            "fz" | "forcez" | "zforce" => Channel::Fz,
            "x" | "stagex" | "xstage" | "positionx" | "displacementx" => Channel::X,
            "z" | "stagez" | "zstage" | "positionz" | "displacementz" => Channel::Z,
            "thetadeg" | "theta" | "θ" | "angle" | "rotationangle" => Channel::Theta,
            "pointno" | "point" | "pointnumber" | "nr" | "index" | "#" => Channel::Index,
            // Vendor names in English, French and German (RheoCompass, TRIOS, rSpace,
            // RheoWin).
            "shearstress"
            | "stress"
            | "τ"
            | "contraintedecisaillement"
            | "contrainte"
            | "schubspannung" => Channel::ShearStress,
            "shearrate"
            | "rate"
            | "γ̇"
            | "gradientdecisaillement"
            | "vitessedecisaillement"
            | "scherrate"
            | "schergeschwindigkeit" => Channel::ShearRate,
            "viscosity" | "shearviscosity" | "η" | "viscosité" | "viskosität" | "viskositat" => {
                Channel::Viscosity
            }
            "strain"
            | "shearstrain"
            | "γ"
            | "déformationdecisaillement"
            | "déformation"
            | "deformation"
            | "scherdeformation"
            | "deformationdecisaillement" => Channel::Strain,
            "torque" | "couple" | "drehmoment" => Channel::Torque,
            "deflectionangle"
            | "deflection"
            | "angulardisplacement"
            | "displacement"
            | "angledeflexion"
            | "angledéflexion"
            | "anglededéviation"
            | "anglededeviation"
            | "auslenkwinkel"
            | "auslenkung" => Channel::Deflection,
            _ => return None,
        })
    }

    /// The name a mapping uses for it.
    pub fn from_label(label: &str) -> Option<Channel> {
        CHANNELS
            .iter()
            .copied()
            .find(|c| c.label().eq_ignore_ascii_case(label.trim()))
    }

    pub fn label(self) -> &'static str {
        match self {
            Channel::Time => "time",
            Channel::FParallel => "F_parallel",
            Channel::FPerp => "F_perp",
            Channel::Fx => "Fx",
            Channel::Fz => "Fz",
            Channel::X => "x",
            Channel::Z => "z",
            Channel::Theta => "theta_deg",
            Channel::Index => "index",
            Channel::ShearStress => "shear_stress",
            Channel::ShearRate => "shear_rate",
            Channel::Viscosity => "viscosity",
            Channel::Strain => "strain",
            Channel::Torque => "torque",
            Channel::Deflection => "deflection_angle",
        }
    }

    /// A rotational rheometer's channel (not the cross rheometer's).
    pub fn is_rotational(self) -> bool {
        matches!(
            self,
            Channel::ShearStress
                | Channel::ShearRate
                | Channel::Viscosity
                | Channel::Strain
                | Channel::Torque
                | Channel::Deflection
        )
    }

    /// Factor to SI (s, N, m, degrees; radians for a deflection angle) of a unit, if it is
    /// one of this channel's.
    pub fn factor(self, unit: &str) -> Option<f64> {
        let u = unit.trim();
        let micro = |rest: &str| {
            ["µ", "μ", "u"]
                .iter()
                .any(|p| u.strip_prefix(p) == Some(rest))
        };
        match self {
            Channel::Time => match u {
                "s" | "sec" => Some(1.0),
                "ms" => Some(1e-3),
                "min" => Some(60.0),
                "h" => Some(3600.0),
                _ => None,
            },
            // A force in grams is gram-force (CETR writes `g`): standard gravity, exactly.
            Channel::FParallel | Channel::FPerp | Channel::Fx | Channel::Fz => match u {
                "N" => Some(1.0),
                "mN" => Some(1e-3),
                "kN" => Some(1e3),
                "g" | "gf" => Some(STANDARD_GRAVITY * 1e-3),
                "kgf" | "kp" => Some(STANDARD_GRAVITY),
                "lbf" => Some(POUND_FORCE_N),
                _ if micro("N") => Some(1e-6),
                _ => None,
            },
            Channel::X | Channel::Z => match u {
                "m" => Some(1.0),
                "mm" => Some(1e-3),
                _ if micro("m") => Some(1e-6),
                _ => None,
            },
            Channel::Theta => match u {
                "deg" | "°" | "degree" | "degrees" => Some(1.0),
                "rad" => Some(180.0 / std::f64::consts::PI),
                _ => None,
            },
            Channel::Index => Some(1.0),
            Channel::ShearStress => match u {
                "Pa" => Some(1.0),
                "mPa" => Some(1e-3),
                "hPa" => Some(1e2),
                "kPa" => Some(1e3),
                "MPa" => Some(1e6),
                _ => None,
            },
            Channel::ShearRate => match u.replace(' ', "").as_str() {
                "1/s" | "s-¹" | "s⁻¹" | "s-1" | "s^-1" | "1/sec" | "/s" => Some(1.0),
                "1/min" => Some(1.0 / 60.0),
                _ => None,
            },
            // `Pa·s`, `Pa.s`, `Pas`, `Pa s` are one unit: the separators go.
            Channel::Viscosity => match compact(u).as_str() {
                "Pas" => Some(1.0),
                "mPas" | "cP" => Some(1e-3),
                "kPas" => Some(1e3),
                "P" => Some(0.1),
                _ => None,
            },
            // A strain without a unit is a fraction.
            Channel::Strain => match u {
                "%" => Some(1e-2),
                "1" | "-" | "" => Some(1.0),
                _ => None,
            },
            Channel::Torque => match compact(u).as_str() {
                "Nm" => Some(1.0),
                "mNm" => Some(1e-3),
                "µNm" | "μNm" | "uNm" => Some(1e-6),
                "nNm" => Some(1e-9),
                // ARES writes g·cm: gram-force centimetres.
                "gcm" | "gfcm" => Some(STANDARD_GRAVITY * 1e-5),
                "dyncm" => Some(1e-7),
                _ => None,
            },
            Channel::Deflection => match u {
                "rad" => Some(1.0),
                "mrad" => Some(1e-3),
                "deg" | "°" => Some(std::f64::consts::PI / 180.0),
                _ if micro("rad") => Some(1e-6),
                _ => None,
            },
        }
    }

    pub fn units(self) -> &'static str {
        match self {
            Channel::Time => "s, ms, min",
            Channel::FParallel | Channel::FPerp | Channel::Fx | Channel::Fz => {
                "N, mN, µN, kN, gf (or g), kgf, lbf"
            }
            Channel::X | Channel::Z => "m, mm, µm",
            Channel::Theta => "deg, rad",
            Channel::Index => "any",
            Channel::ShearStress => "Pa, mPa, kPa, MPa",
            Channel::ShearRate => "1/s, s-¹, 1/min",
            Channel::Viscosity => "Pa·s, Pa.s, mPa·s, cP, P",
            Channel::Strain => "%, 1 (a fraction), none (a fraction)",
            Channel::Torque => "N·m, mN·m, µN·m, g·cm, dyn·cm",
            Channel::Deflection => "rad, mrad, µrad, deg",
        }
    }
}

/// A step's own clock, restarting at each step or interval (TRIOS `Step time`,
/// RheoCompass `Interval Time` / `Intervalle Temps` / `Intervallzeit`, rSpace `Time
/// (action)`).
pub fn is_step_clock(name: &str) -> bool {
    matches!(
        key(name).as_str(),
        "steptime" | "intervaltime" | "intervalletemps" | "intervallzeit" | "time(action)"
    )
}

/// A unit without its separators (`mPa·s` → `mPas`, `µN.m` → `µNm`, `g.cm` → `gcm`).
fn compact(u: &str) -> String {
    u.chars()
        .filter(|c| !matches!(c, '·' | '.' | ' ' | '*' | '\u{a0}' | '⋅'))
        .collect()
}

/// One entry of a mapping: the file's column name, and optionally its unit (for files that
/// give none).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mapped {
    pub column: String,
    pub unit: Option<String>,
}

/// An explicit mapping, channel → the file's column.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ColumnMap(pub BTreeMap<Channel, Mapped>);

/// `Force parallel [mN]` → (`Force parallel`, `mN`); also `(mN)` when what the parentheses
/// hold looks like a unit ([`looks_like_unit`]: `Raw phase (torque)` and `Tan(delta)` are
/// names), and RheoWin's `t in s` / `t en s`.
pub fn split_unit(cell: &str) -> (&str, Option<&str>) {
    let c = cell.trim();
    for (open, close) in [('[', ']'), ('(', ')')] {
        if let Some(body) = c.strip_suffix(close)
            && let Some(at) = body.rfind(open)
        {
            let name = body[..at].trim();
            let unit = body[at + 1..].trim();
            if !name.is_empty() && (open == '[' || looks_like_unit(unit)) {
                return (name, Some(unit));
            }
        }
    }
    for word in [" in ", " en "] {
        if let Some((name, unit)) = c.rsplit_once(word)
            && !name.trim().is_empty()
            && looks_like_unit(unit.trim())
        {
            return (name.trim(), Some(unit.trim()));
        }
    }
    (c, None)
}

/// Unit symbols, each may take an SI prefix.
const UNIT_SYMBOLS: [&str; 41] = [
    "s", "sec", "min", "h", "hr", "Pa", "Pas", "N", "Nm", "m", "g", "gf", "lbf", "lb", "dyn",
    "rad", "Hz", "°C", "°F", "°", "K", "%", "deg", "V", "A", "W", "J", "mol", "l", "L", "bar",
    "psi", "P", "rpm", "in", "ft", "mV", "Ω", "cm", "mm", "µm",
];

/// Could this be a unit (`mN·m`, `s-¹`, `1/s`, `N m`, `°C`, `%`, `Pa.s`, `g.cm`)? Each
/// letter run is a unit symbol with an optional SI prefix; a plain number is no unit, but
/// `1` (dimensionless) is.
pub fn looks_like_unit(u: &str) -> bool {
    if u == "1" || u == "-" {
        return true;
    }
    if u.is_empty() || u.chars().count() > 16 {
        return false;
    }
    let known = |t: &str| {
        UNIT_SYMBOLS.contains(&t)
            || ["p", "n", "µ", "μ", "u", "m", "c", "d", "k", "M", "G"]
                .iter()
                .any(|p| t.strip_prefix(p).is_some_and(|b| UNIT_SYMBOLS.contains(&b)))
    };
    let mut tokens = 0;
    for t in u.split(|c: char| c.is_ascii_digit() || "/·.*^-+() ⁻¹²³⁰⁴⁵⁶⁷⁸⁹\u{a0}".contains(c))
    {
        if t.is_empty() {
            continue;
        }
        if !known(t) {
            return false;
        }
        tokens += 1;
    }
    tokens > 0
}

impl ColumnMap {
    /// `channel:column name[ [unit]],...`, e.g. `F_parallel:Force parallel,F_perp:Kraft 2 [mN]`.
    pub fn parse(text: &str) -> Result<ColumnMap, String> {
        let mut map = BTreeMap::new();
        for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (ch, col) = part.split_once(':').ok_or_else(|| {
                format!(
                    "{}: write channel:column, e.g. F_parallel:Fx1",
                    crate::text::quote(part)
                )
            })?;
            let entry = (ch.trim(), col.trim());
            let (ch, m) = Self::entry(entry.0, entry.1)?;
            if map.insert(ch, m).is_some() {
                return Err(format!("{} is mapped twice", ch.label()));
            }
        }
        Ok(ColumnMap(map))
    }

    /// From a profile's JSON map.
    pub fn from_pairs<'a>(
        pairs: impl IntoIterator<Item = (&'a String, &'a String)>,
    ) -> Result<ColumnMap, String> {
        let mut map = BTreeMap::new();
        for (ch, col) in pairs {
            let (ch, m) = Self::entry(ch, col)?;
            map.insert(ch, m);
        }
        Ok(ColumnMap(map))
    }

    fn entry(ch: &str, col: &str) -> Result<(Channel, Mapped), String> {
        let channel = Channel::from_label(ch).ok_or_else(|| {
            format!(
                "{} is not a channel; expected one of {}",
                crate::text::quote(ch),
                CHANNELS.map(Channel::label).join(", ")
            )
        })?;
        let (name, unit) = split_unit(col);
        if name.is_empty() {
            return Err(format!("{ch}: no column name"));
        }
        if name.chars().count() > 200 {
            return Err(format!("{ch}: column name longer than 200 characters"));
        }
        if let Some(u) = unit
            && channel.factor(u).is_none()
        {
            return Err(format!(
                "{ch}: unknown unit {}; expected one of {}",
                crate::text::quote(u),
                channel.units()
            ));
        }
        Ok((
            channel,
            Mapped {
                column: name.to_string(),
                unit: unit.map(str::to_string),
            },
        ))
    }

    /// This mapping, with `stronger`'s entries replacing its own channel by channel.
    pub fn overridden_by(&self, stronger: &ColumnMap) -> ColumnMap {
        let mut out = self.0.clone();
        for (ch, m) in &stronger.0 {
            out.insert(*ch, m.clone());
        }
        ColumnMap(out)
    }

    /// The channel a column name is mapped to.
    pub fn channel_of(&self, name: &str) -> Option<(Channel, &Mapped)> {
        let k = key(name);
        self.0
            .iter()
            .find(|(_, m)| key(&m.column) == k)
            .map(|(c, m)| (*c, m))
    }
}

/// The mapping an upload goes through: the job's profile overridden by the upload's own
/// `columns`, and the sensor's axes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mapping {
    pub columns: ColumnMap,
    /// Channels whose entry is the upload's (the others are the profile's).
    pub from_upload: Vec<Channel>,
    pub force_axes: Option<ForceAxes>,
    pub force_axes_from: Option<ChannelSource>,
}

impl Mapping {
    /// The upload's mapping over the profile's (a profile is validated with its job).
    pub fn new(
        profile: Option<&InstrumentProfile>,
        upload: &ColumnMap,
        force_axes: Option<ForceAxes>,
    ) -> Result<Mapping, String> {
        let base = match profile {
            Some(p) => p.mapping()?,
            None => ColumnMap::default(),
        };
        // A profile's sensor gives forces on the stage axes.
        let profile_axes =
            profile.and_then(|p| p.force_axes.or(p.sensor.as_ref().map(|_| ForceAxes::Stage)));
        let (force_axes, force_axes_from) = match (force_axes, profile_axes) {
            (Some(a), _) => (Some(a), Some(ChannelSource::Upload)),
            (None, Some(a)) => (Some(a), Some(ChannelSource::Profile)),
            (None, None) => (None, None),
        };
        Ok(Mapping {
            columns: base.overridden_by(upload),
            from_upload: upload.0.keys().copied().collect(),
            force_axes,
            force_axes_from,
        })
    }

    /// The channel of a header name: its mapping entry, else its alias unless the mapping
    /// takes that channel from another column.
    pub fn channel_of(&self, name: &str) -> Option<Channel> {
        if let Some((ch, _)) = self.columns.channel_of(name) {
            return Some(ch);
        }
        Channel::of(name).filter(|ch| !self.columns.0.contains_key(ch))
    }

    pub fn source(&self, ch: Channel) -> ChannelSource {
        if self.from_upload.contains(&ch) {
            ChannelSource::Upload
        } else {
            ChannelSource::Profile
        }
    }
}

/// Where a column's channel came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ChannelSource {
    /// The upload's `columns` parameter.
    Upload,
    /// The job's `instrument_profile.columns`.
    Profile,
    /// A built-in alias of the column's name.
    Alias,
}

/// The instrument profile of an experiment job: how its software names and orients things.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct InstrumentProfile {
    /// Instrument and software, for the record (e.g. "cross rheometer, RheoCompass 1.30").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Channel → the column's name in this instrument's exports, optionally with its unit:
    /// `{"F_parallel": "Force parallel", "F_perp": "Kraft 2 [mN]"}`. Channels: time,
    /// F_parallel, F_perp, Fx, Fz, x, z, theta_deg, index; a rotational rheometer's
    /// shear_stress, shear_rate, viscosity, strain, torque, deflection_angle.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub columns: BTreeMap<String, String>,
    /// The sensor's axes, needed for Fx/Fz columns.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub force_axes: Option<ForceAxes>,
    /// A six-axis sensor recorded as raw voltages: its calibration, zero and stage axes
    /// (the forces are then on the stage axes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor: Option<super::daq::Sensor>,
}

impl InstrumentProfile {
    /// Its mapping (validated with the job, so an error here is a rule of the job).
    pub fn mapping(&self) -> Result<ColumnMap, String> {
        ColumnMap::from_pairs(&self.columns)
    }

    /// Problems of the profile, as (field path, message).
    pub fn problems(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        for (ch, col) in &self.columns {
            if let Err(m) = ColumnMap::entry(ch, col) {
                out.push((format!("instrument_profile.columns.{ch}"), m));
            }
        }
        if let Some(sensor) = &self.sensor {
            out.extend(sensor.problems("instrument_profile.sensor"));
            if self.force_axes == Some(ForceAxes::Flow) {
                out.push((
                    "instrument_profile.force_axes".into(),
                    "a sensor's forces are on the stage axes: force_axes is stage (or left out)"
                        .into(),
                ));
            }
        }
        if let Some(n) = &self.name
            && n.chars().count() > 500
        {
            out.push((
                "instrument_profile.name".into(),
                "longer than 500 characters".into(),
            ));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mapping_reads_its_units_and_refuses_what_it_cannot_use() {
        let m =
            ColumnMap::parse("F_parallel:Force parallel, F_perp:Kraft (2) [mN],time:Zeit").unwrap();
        assert_eq!(m.0[&Channel::FPerp].column, "Kraft (2)");
        assert_eq!(m.0[&Channel::FPerp].unit.as_deref(), Some("mN"));
        assert_eq!(
            m.channel_of("force_parallel").map(|c| c.0),
            Some(Channel::FParallel)
        );
        assert!(
            ColumnMap::parse("F:x")
                .unwrap_err()
                .contains("not a channel")
        );
        assert!(
            ColumnMap::parse("F_perp:a [Pa]")
                .unwrap_err()
                .contains("\"Pa\"")
        );
        assert!(
            ColumnMap::parse("time:a,time:b")
                .unwrap_err()
                .contains("twice")
        );
        assert_eq!(split_unit("Time [s]"), ("Time", Some("s")));
        assert_eq!(split_unit("F_parallel (mN)"), ("F_parallel", Some("mN")));
        assert_eq!(split_unit("(mN)"), ("(mN)", None));
    }
}
