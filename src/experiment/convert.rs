//! From a table of numbers to points, in named steps: [`assign_channels`] (which column is
//! which channel, its unit's factor), [`row_angles`] (θ of every row), [`segments`] (each
//! angle's preshear and post-rotation rows, and the rotation time), then per angle η12_SS,
//! the points and the noise, and the provenance of every constant and every choice made.
//!
//! - Channels: see [`columns`](super::columns) (mapping, profile, aliases). Required: time,
//!   and the forces as F_parallel/F_perp (along the current flow direction e1' and vorticity
//!   e3') or as Fx/Fz with the sensor's axes stated. Optional: stage displacements x and z
//!   (both or neither), theta_deg. Other columns are kept as raw channels, unconverted.
//! - Units: time s, ms, min; force N, mN, µN (also `uN`, `μN`); length m, mm, µm; angle
//!   deg, rad. Anything else is an error naming the cell.
//! - One interval per angle: the rotation happens at `rotation_at_s` on the file's clock
//!   (default 0): rows before it are the preshear, rows from it on the series. Two intervals
//!   for one angle: the first is the preshear, the second the rotation, whose time is
//!   `rotation_at_s` on the second interval's clock if given, else 0 when that clock
//!   restarts and the end of the preshear when it continues (the provenance's `choices` say
//!   which). Rows are compared with the rotation time to a thousandth of the sampling step.
//! - Strain after the rotation is rate · (t − t_rot), or, with displacements, the nominal
//!   strain of the first row plus the displacement along e1' since it over the gap.
//! - η = F / (S · rate) in Pa·s; the points hold η / η0.
//! - η12_SS: the mean η12 over the last quarter (in time) of the preshear rows when the file
//!   has them, else the value the caller gives; both at once is ambiguous and refused.
//! - Noise: the standard deviation of one sample, from second differences
//!   (Σ (y₊ − 2y + y₋)² / (6 (n − 2)): a smooth signal contributes O(h⁴), white noise 6σ²);
//!   it is each point's `eta12_err` / `eta32_err`.

use serde::Serialize;
use serde_json::json;

use super::columns::{Channel, ChannelSource, ColumnMap, ForceAxes, Mapping};
use super::decode::Encoding;
use super::rotational::{self, Geometry, Rheometer};
use super::table::{Decimal, Row, RowSlice, Table, UnitSource};
use super::{DataError, DataErrorKind, Problems, Rejected};
use crate::angle::sin_cos_deg;
use crate::series::Point;

/// What the job says about the run.
#[derive(Debug, Clone, PartialEq)]
pub struct Setup {
    pub rate: f64,
    pub plate_area_m2: f64,
    pub gap_m: f64,
    pub eta0_pa_s: f64,
    /// The protocol's angles, degrees.
    pub thetas: Vec<f64>,
    /// The protocol's strain after the rotation: data reaching far beyond it mean the
    /// rotation time is wrong (a file that starts with the preshear at t = 0).
    pub strain: f64,
    /// The job's flow programs (`protocol.programs`); empty for a θ job. A program job's
    /// files are read by [`super::program`].
    pub programs: Vec<crate::job::program::Program>,
    /// The cross rheometer (forces) or a rotational rheometer (stress, rate, viscosity,
    /// torque; `plate_area_m2` unused).
    pub rheometer: Rheometer,
}

/// What the uploader says about the file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Options {
    /// One angle for the file, or one per block in file order; empty: not given.
    pub theta_deg: Vec<f64>,
    pub rotation_at_s: Option<f64>,
    pub eta12_ss_pa_s: Option<f64>,
    pub decimal: Option<Decimal>,
    /// The upload's explicit mapping (wins over the job's profile and the aliases).
    pub columns: ColumnMap,
    pub force_axes: Option<ForceAxes>,
    /// The file's encoding, when the upload gives it (else told by its bytes).
    pub encoding: Option<Encoding>,
    /// A program job's file: the index of its program in `protocol.programs` (else the
    /// job's only program).
    pub program: Option<usize>,
    /// A rotational rheometer's preshear and rotation blocks (the file's numbers, 1-based),
    /// when the upload names them.
    pub preshear_block: Option<usize>,
    pub rotation_block: Option<usize>,
}

/// Largest number of data rows in one file.
pub const MAX_ROWS: usize = 2_000_000;

/// One angle of an upload.
#[derive(Debug, Clone, PartialEq)]
pub struct AngleData {
    pub theta_deg: f64,
    /// Points (seq not yet assigned), only totals, in η0.
    pub points: Measured,
    /// Raw channels of each point: the file's values in the file's units, and its line.
    pub raw: RawColumns,
    pub meta: AngleMeta,
}

/// The raw channels of consecutive points: their lines and, per column of the file (the
/// label column left out), one value per point (NaN: the cell was not a number, `null` in
/// the raw JSON). Kept as columns, not as a JSON text per point: 8 bytes a value.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawColumns {
    pub lines: Vec<u64>,
    /// (key in the raw JSON, one value per point). A name the file repeats gets a `'`
    /// per earlier use.
    pub columns: Vec<(String, Vec<f64>)>,
}

impl RawColumns {
    /// The raw channels of point `i` as JSON text: `{"line": …, "<column>": value, …}`.
    pub fn json(&self, i: usize) -> String {
        let mut m = serde_json::Map::new();
        m.insert("line".into(), json!(self.lines[i]));
        for (name, values) in &self.columns {
            m.insert(name.clone(), json!(values[i]));
        }
        serde_json::Value::Object(m).to_string()
    }

    pub fn len(&self) -> usize {
        self.lines.len()
    }

    pub fn is_empty(&self) -> bool {
        self.lines.is_empty()
    }

    /// Empty columns named as `table`'s raw channels (the label column left out), room for
    /// `n` points.
    pub(super) fn for_table(table: &Table, n: usize) -> RawColumns {
        let skip = usize::from(table.label_column);
        let mut names: Vec<String> = Vec::new();
        for col in table.columns.iter().skip(skip) {
            let mut key = col.name.clone();
            while key == "line" || names.contains(&key) {
                key.push('\'');
            }
            names.push(key);
        }
        RawColumns {
            lines: Vec::with_capacity(n),
            columns: names
                .into_iter()
                .map(|k| (k, Vec::with_capacity(n)))
                .collect(),
        }
    }

    /// Append a row's cells.
    pub(super) fn push(&mut self, table: &Table, r: &Row<'_>) {
        self.lines.push(r.line as u64);
        let skip = usize::from(table.label_column);
        for ((_, values), v) in self.columns.iter_mut().zip(r.values.iter().skip(skip)) {
            values.push(*v);
        }
    }
}

/// Measured points of one angle as columns, in strain order: 24 bytes a point instead of a
/// [`Point`] each (176 bytes, most of them NaN for a measurement). Only totals; one noise
/// level per angle is each point's error.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Measured {
    pub theta_deg: f64,
    pub strain: Vec<f64>,
    pub eta12: Vec<f64>,
    pub eta32: Vec<f64>,
    pub eta12_err: Option<f64>,
    pub eta32_err: Option<f64>,
    /// A program job's points: their place in the program. `theta_deg` is then the
    /// program's index (the key an upload's points are grouped by), and each point's θ is
    /// its velocity direction ψ, as for the GW model's program points.
    pub program: Option<ProgramColumns>,
}

/// The place of a program's measured points in their program, as columns.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ProgramColumns {
    /// Index of the program in `protocol.programs`.
    pub program: u32,
    pub segment: Vec<u32>,
    pub segment_strain: Vec<f64>,
    /// ψ, the direction of the plate's velocity at the sample, degrees.
    pub direction_deg: Vec<f64>,
}

impl Measured {
    pub fn with_capacity(theta_deg: f64, n: usize) -> Measured {
        Measured {
            theta_deg,
            strain: Vec::with_capacity(n),
            eta12: Vec::with_capacity(n),
            eta32: Vec::with_capacity(n),
            eta12_err: None,
            eta32_err: None,
            program: None,
        }
    }

    /// The key of a stored point's group: its angle, or its program's index.
    pub fn key_of(p: &Point) -> f64 {
        p.program.map_or(p.theta_deg, |a| f64::from(a.program))
    }

    /// Append a stored point (of this group).
    pub fn push_point(&mut self, p: &Point) {
        self.strain.push(p.strain);
        self.eta12.push(p.eta12);
        self.eta32.push(p.eta32);
        if let Some(at) = p.program {
            let cols = self.program.get_or_insert_with(|| ProgramColumns {
                program: at.program,
                ..ProgramColumns::default()
            });
            cols.segment.push(at.segment);
            cols.segment_strain.push(at.segment_strain);
            cols.direction_deg
                .push(at.direction_deg.unwrap_or(f64::NAN));
        }
    }

    pub fn len(&self) -> usize {
        self.strain.len()
    }

    pub fn is_empty(&self) -> bool {
        self.strain.is_empty()
    }

    /// Point `i`, numbered `seq`.
    pub fn point(&self, i: usize, seq: u64) -> Point {
        let program = self.program.as_ref().map(|c| crate::series::ProgramAt {
            program: c.program,
            segment: c.segment[i],
            segment_strain: c.segment_strain[i],
            direction_deg: Some(c.direction_deg[i]),
            stress: None,
        });
        Point {
            theta_deg: program
                .and_then(|a| a.direction_deg)
                .unwrap_or(self.theta_deg),
            seq,
            strain: self.strain[i],
            eta12: self.eta12[i],
            eta32: self.eta32[i],
            eta12_h: f64::NAN,
            eta12_c: f64::NAN,
            eta32_h: f64::NAN,
            eta32_c: f64::NAN,
            xi: f64::NAN,
            eta12_err: self.eta12_err,
            eta32_err: self.eta32_err,
            fabric: [f64::NAN; 6],
            only_totals: true,
            program,
        }
    }

    /// The points numbered from `seq_first`.
    pub fn to_points(&self, seq_first: u64) -> Vec<Point> {
        (0..self.len())
            .map(|i| self.point(i, seq_first + i as u64))
            .collect()
    }

    /// Stored points of one angle as columns (the errors of the first point).
    pub fn from_points(theta_deg: f64, points: &[Point]) -> Measured {
        let mut m = Measured::with_capacity(theta_deg, points.len());
        (m.eta12_err, m.eta32_err) = points
            .first()
            .map_or((None, None), |p| (p.eta12_err, p.eta32_err));
        for p in points {
            m.push_point(p);
        }
        m
    }
}

/// What was derived for one angle, kept with the upload.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct AngleMeta {
    pub theta_deg: f64,
    pub eta12_ss_pa_s: f64,
    /// η12_SS / η0.
    pub eta12_ss: f64,
    /// `preshear` (from the file) or `given`.
    pub eta12_ss_source: String,
    /// Standard error of η12_SS (preshear), Pa·s.
    pub eta12_ss_err_pa_s: Option<f64>,
    pub preshear_rows: usize,
    /// Strain sheared in the file's preshear rows (rate × duration up to the rotation).
    pub preshear_strain: Option<f64>,
    /// Time window averaged for η12_SS, s on the file's clock.
    pub eta12_ss_window_s: Option<[f64; 2]>,
    pub rows: usize,
    pub lines: [usize; 2],
    pub strain_range: [f64; 2],
    /// Noise of one sample, in η0 (second differences).
    pub noise_eta12: Option<f64>,
    pub noise_eta32: Option<f64>,
    /// Time of the rotation on the clock of the rows after it, s.
    #[serde(default)]
    pub rotation_at_s: f64,
    /// The file's blocks (1-based) this angle's rows come from.
    #[serde(default)]
    pub blocks: Vec<usize>,
    /// A program job's file: the index of its program (`theta_deg` then holds the same
    /// index, the key of the upload's points), and how its velocity directions were found.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub program: Option<super::program::ProgramMeta>,
}

/// A converted upload.
#[derive(Debug, Clone, PartialEq)]
pub struct Converted {
    pub angles: Vec<AngleData>,
    /// Format, encoding, separators, columns with units and factors, every constant, and
    /// every choice made (`choices`).
    pub provenance: serde_json::Value,
}

/// A channel's column and its factor to SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Assigned {
    pub channel: Channel,
    /// Index into the table's columns.
    pub column: usize,
    pub factor: f64,
    pub source: ChannelSource,
}

/// Which column holds each channel.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Channels {
    pub list: Vec<Assigned>,
    pub force_axes: Option<ForceAxes>,
    pub rheometer: Rheometer,
}

impl Channels {
    pub fn get(&self, ch: Channel) -> Option<Assigned> {
        self.list.iter().copied().find(|a| a.channel == ch)
    }

    pub fn of_column(&self, column: usize) -> Option<Assigned> {
        self.list.iter().copied().find(|a| a.column == column)
    }

    /// (F∥, F⊥) in N of a row, in the flow frame of angle `theta` (0 for the preshear).
    pub(super) fn forces(&self, r: &Row<'_>, theta: f64) -> (f64, f64) {
        let v = |a: Assigned| r.values[a.column] * a.factor;
        match (self.get(Channel::FParallel), self.get(Channel::FPerp)) {
            (Some(p), Some(q)) => (v(p), v(q)),
            _ => {
                let (Some(x), Some(z)) = (self.get(Channel::Fx), self.get(Channel::Fz)) else {
                    return (f64::NAN, f64::NAN);
                };
                let (fx, fz) = (v(x), v(z));
                match self.force_axes {
                    Some(ForceAxes::Stage) => {
                        // e1' = (cos θ, −sin θ), e3' = (sin θ, cos θ) in the stages' (x, z).
                        let (s, c) = sin_cos_deg(theta);
                        (fx * c - fz * s, fx * s + fz * c)
                    }
                    _ => (fx, fz),
                }
            }
        }
    }

    /// A channel's value in SI, if the file has it.
    fn value(&self, r: &Row<'_>, ch: Channel) -> Option<f64> {
        self.get(ch).map(|a| r.values[a.column] * a.factor)
    }

    /// (η12, η32) of a row in Pa·s, in the flow frame of angle `theta`: the forces over
    /// S · rate (cross rheometer); the viscosity, or stress / rate with the stress from the
    /// torque through the geometry, and no η32 (NaN), for a rotational rheometer.
    fn eta_pa_s(&self, r: &Row<'_>, theta: f64, setup: &Setup) -> (f64, f64) {
        match self.rheometer {
            Rheometer::Cross => {
                let k = 1.0 / (setup.plate_area_m2 * setup.rate);
                let (a, b) = self.forces(r, theta);
                (a * k, b * k)
            }
            Rheometer::Rotational { .. } => (self.rotational_eta(r), f64::NAN),
        }
    }

    /// The stress of a rotational row, Pa: its stress column, else its torque.
    fn stress(&self, r: &Row<'_>) -> Option<f64> {
        let Rheometer::Rotational { geometry } = self.rheometer else {
            return None;
        };
        self.value(r, Channel::ShearStress).or_else(|| {
            self.value(r, Channel::Torque)
                .zip(geometry)
                .map(|(m, g)| m * g.stress_per_torque())
        })
    }

    fn rotational_eta(&self, r: &Row<'_>) -> f64 {
        if let Some(eta) = self.value(r, Channel::Viscosity) {
            return eta;
        }
        match (self.stress(r), self.value(r, Channel::ShearRate)) {
            (Some(s), Some(g)) => s / g,
            _ => f64::NAN,
        }
    }

    /// The channel η12 is read from (for messages).
    fn eta_field(&self) -> &'static str {
        match self.rheometer {
            Rheometer::Cross => "F_parallel",
            Rheometer::Rotational { .. } => [Channel::Viscosity, Channel::ShearStress]
                .into_iter()
                .find(|c| self.get(*c).is_some())
                .unwrap_or(Channel::Torque)
                .label(),
        }
    }

    pub(super) fn time(&self, r: &Row<'_>) -> f64 {
        self.get(Channel::Time)
            .map_or(f64::NAN, |a| r.values[a.column] * a.factor)
    }
}

fn column_error(m: String) -> DataError {
    DataError::new(DataErrorKind::Column, m)
}

/// Step 1: the channel of every column and its unit's factor. Every problem is pushed; the
/// assignment is returned even when incomplete (the preview shows it).
pub fn assign_channels(
    table: &Table,
    mapping: &Mapping,
    rheometer: Rheometer,
    problems: &mut Problems,
) -> Channels {
    let hl = table.header_line();
    let skip = usize::from(table.label_column);
    let mut list: Vec<Assigned> = Vec::new();
    let mut mapped_units: Vec<(usize, Option<String>)> = Vec::new();
    // The mapping's entries first: each must name a column of the file.
    for (ch, m) in &mapping.columns.0 {
        let k = super::columns::key(&m.column);
        match table
            .columns
            .iter()
            .enumerate()
            .skip(skip)
            .find(|(_, c)| super::columns::key(&c.name) == k)
        {
            Some((i, _)) => {
                list.push(Assigned {
                    channel: *ch,
                    column: i,
                    factor: 1.0,
                    source: mapping.source(*ch),
                });
                mapped_units.push((i, m.unit.clone()));
            }
            None => problems.push(
                column_error(format!(
                    "the mapping takes {} from a column {:?}, but the header has {}",
                    ch.label(),
                    m.column,
                    names(table)
                ))
                .at(hl, None)
                .field(ch.label()),
            ),
        }
    }
    // A step clock (`Step time`, `Intervalle Temps`, `Time (action)`) is the time, for
    // either instrument: it starts at each step, and the total time is often written to
    // fewer digits than the steps resolve (TRIOS's 1286.07 on rows 2 ms apart).
    let step_clock = (!mapping.columns.0.contains_key(&Channel::Time))
        .then(|| {
            table
                .columns
                .iter()
                .enumerate()
                .skip(skip)
                .find(|(i, c)| {
                    super::columns::is_step_clock(&c.name) && !list.iter().any(|a| a.column == *i)
                })
                .map(|(i, _)| i)
        })
        .flatten();
    if let Some(i) = step_clock {
        list.push(Assigned {
            channel: Channel::Time,
            column: i,
            factor: 1.0,
            source: ChannelSource::Alias,
        });
    }
    // Then the aliases of the other columns.
    for (i, col) in table.columns.iter().enumerate().skip(skip) {
        if list.iter().any(|a| a.column == i) {
            continue;
        }
        let Some(ch) = Channel::of(&col.name).filter(|c| rheometer.reads(*c)) else {
            continue;
        };
        if mapping.columns.0.contains_key(&ch) || (ch == Channel::Time && step_clock.is_some()) {
            // The mapping takes this channel from another column (or the step clock is
            // the time).
            continue;
        }
        if let Some(other) = list.iter().find(|a| a.channel == ch) {
            problems.push(
                column_error(format!(
                    "two columns for {}: {:?} (column {}) and {:?} (column {}); map the one to \
                     use (columns={}:NAME)",
                    ch.label(),
                    table.columns[other.column].name,
                    table.columns[other.column].field,
                    col.name,
                    col.field,
                    ch.label()
                ))
                .at(hl, Some(col.field))
                .field(ch.label()),
            );
            continue;
        }
        list.push(Assigned {
            channel: ch,
            column: i,
            factor: 1.0,
            source: ChannelSource::Alias,
        });
    }
    list.sort_by_key(|a| a.channel);
    // Units.
    for a in &mut list {
        let col = &table.columns[a.column];
        let given = mapped_units
            .iter()
            .find(|(i, _)| *i == a.column)
            .and_then(|(_, u)| u.clone());
        let unit = match (&given, col.unit.is_empty()) {
            (Some(g), true) => g.clone(),
            (Some(g), false) if *g != col.unit => {
                problems.push(
                    DataError::new(
                        DataErrorKind::Unit,
                        format!(
                            "the mapping says {} is in {g:?}, the file says {:?}",
                            a.channel.label(),
                            col.unit
                        ),
                    )
                    .at(table.units_line(a.column), Some(col.field))
                    .field(a.channel.label()),
                );
                continue;
            }
            _ => col.unit.clone(),
        };
        if unit.is_empty() && !matches!(a.channel, Channel::Index | Channel::Strain) {
            problems.push(
                DataError::new(
                    DataErrorKind::Unit,
                    format!(
                        "no unit for {} (column {:?}): give a units row, write it in the header \
                         ({} [{}]) or in the mapping ({}:{} [unit])",
                        a.channel.label(),
                        col.name,
                        col.name,
                        a.channel.units().split(',').next().unwrap_or("s"),
                        a.channel.label(),
                        col.name
                    ),
                )
                .at(table.header_line(), Some(col.field))
                .field(a.channel.label()),
            );
            continue;
        }
        match a.channel.factor(&unit) {
            Some(f) => a.factor = f,
            None => problems.push(
                DataError::new(
                    DataErrorKind::Unit,
                    format!(
                        "unknown unit {:?} for {} (column {:?}); expected one of {}",
                        unit,
                        a.channel.label(),
                        col.name,
                        a.channel.units()
                    ),
                )
                .at(
                    if col.unit_from == UnitSource::None {
                        hl
                    } else {
                        table.units_line(a.column)
                    },
                    Some(col.field),
                )
                .field(a.channel.label()),
            ),
        }
    }
    let channels = Channels {
        list,
        force_axes: mapping.force_axes,
        rheometer,
    };
    match rheometer {
        Rheometer::Cross => required_channels(table, &channels, problems),
        Rheometer::Rotational { geometry } => {
            rotational_channels(table, &channels, geometry.is_some(), problems)
        }
    }
    channels
}

fn names(table: &Table) -> String {
    table
        .columns
        .iter()
        .skip(usize::from(table.label_column))
        .map(|c| format!("{:?}", c.name))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A rotational rheometer's channels: time, the shear rate, and the viscosity, the stress
/// or the torque (with a geometry).
fn rotational_channels(table: &Table, ch: &Channels, geometry: bool, problems: &mut Problems) {
    let hl = table.header_line();
    let has = |c: Channel| ch.get(c).is_some();
    let mut missing = Vec::new();
    for c in [Channel::Time, Channel::ShearRate] {
        if !has(c) {
            missing.push(c.label());
        }
    }
    if !has(Channel::Viscosity) && !has(Channel::ShearStress) {
        if has(Channel::Torque) && !geometry {
            problems.push(
                column_error(
                    "a torque without a stress or viscosity column: give instrument.geometry                      (parallel_plate: radius_m, gap_m; cone_plate: radius_m, angle_deg) to                      convert it"
                        .into(),
                )
                .at(hl, Some(table.columns[ch.get(Channel::Torque).map_or(0, |a| a.column)].field))
                .field("instrument.geometry"),
            );
        } else if !has(Channel::Torque) {
            missing.push("shear_stress (or viscosity, or torque)");
        }
    }
    if !missing.is_empty() {
        problems.push(
            column_error(format!(
                "missing column(s) {}; the header has {}: map them (columns={}:NAME,...)",
                missing.join(", "),
                names(table),
                missing[0].split(' ').next().unwrap_or("time")
            ))
            .at(hl, None)
            .field(missing[0].split(' ').next().unwrap_or("time")),
        );
    }
}

/// The channels that must be there, and those that go in pairs.
fn required_channels(table: &Table, ch: &Channels, problems: &mut Problems) {
    let hl = table.header_line();
    let has = |c: Channel| ch.get(c).is_some();
    let mut missing = Vec::new();
    if !has(Channel::Time) {
        missing.push("time");
    }
    let axes = has(Channel::Fx) || has(Channel::Fz);
    let flow = has(Channel::FParallel) || has(Channel::FPerp);
    if axes && flow {
        problems.push(
            column_error(
                "forces both as F_parallel/F_perp and as Fx/Fz: map the ones to use".into(),
            )
            .at(hl, None)
            .field("F_parallel"),
        );
    } else if axes {
        for (c, name) in [(Channel::Fx, "Fx"), (Channel::Fz, "Fz")] {
            if !has(c) {
                missing.push(name);
            }
        }
        if ch.force_axes.is_none() {
            problems.push(
                column_error(
                    "forces as Fx/Fz: say how the sensor's axes sit (force_axes=flow: they turn \
                     with the flow, Fx = F∥; force_axes=stage: x along the preshear direction, \
                     z along its vorticity), or map F_parallel and F_perp"
                        .into(),
                )
                .at(hl, None)
                .field("force_axes"),
            );
        }
    } else {
        for (c, name) in [
            (Channel::FParallel, "F_parallel"),
            (Channel::FPerp, "F_perp"),
        ] {
            if !has(c) {
                missing.push(name);
            }
        }
    }
    if !missing.is_empty() {
        problems.push(
            column_error(format!(
                "missing column(s) {}; the header has {}: map them (columns={}:NAME,...)",
                missing.join(", "),
                names(table),
                missing[0]
            ))
            .at(hl, None)
            .field(missing[0]),
        );
    }
    match (has(Channel::X), has(Channel::Z)) {
        (true, false) | (false, true) => {
            let (have, lack) = if has(Channel::X) {
                ("x", "z")
            } else {
                ("z", "x")
            };
            problems.push(
                column_error(format!(
                    "a {have} displacement column without {lack}: give both stages or neither"
                ))
                .at(hl, None)
                .field(lack),
            );
        }
        _ => {}
    }
}

/// Cells of used columns that are not numbers.
fn bad_cells(table: &Table, ch: &Channels, problems: &mut Problems) {
    for b in &table.bad_cells {
        if let Some(a) = ch.of_column(b.column)
            && a.channel != Channel::Index
        {
            problems.push(
                DataError::new(DataErrorKind::Value, b.message.clone())
                    .at(
                        table.rows.get(b.row).line,
                        Some(table.columns[b.column].field),
                    )
                    .field(a.channel.label()),
            );
        }
    }
}

/// A block's θ from its metadata (`theta_deg: 90`, `Angle: 1,5708 rad`).
fn block_theta(meta: &[(String, String)]) -> Option<Result<f64, String>> {
    let (_, v) = meta
        .iter()
        .find(|(k, _)| Channel::of(k) == Some(Channel::Theta))?;
    let t = v.trim().replace(',', ".");
    let (num, factor) = if let Some(n) = t.strip_suffix("rad") {
        (n, 180.0 / std::f64::consts::PI)
    } else {
        let n = t.trim_end_matches("deg").trim_end_matches('°');
        (n, 1.0)
    };
    Some(
        num.trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .map(|x| x * factor)
            .ok_or_else(|| format!("the block's angle {v:?} is not a number")),
    )
}

/// Step 2: θ of every row, snapped to the protocol's angles.
pub fn row_angles(
    table: &Table,
    ch: &Channels,
    setup: &Setup,
    opts: &Options,
    choices: &mut Vec<String>,
) -> Result<Vec<f64>, Rejected> {
    let mut problems = Problems::default();
    let theta_col = ch.get(Channel::Theta);
    let mut per_block: Vec<Option<f64>> = Vec::with_capacity(table.blocks.len());
    for b in &table.blocks {
        match block_theta(&b.meta) {
            None => per_block.push(None),
            Some(Ok(t)) => per_block.push(Some(t)),
            Some(Err(m)) => {
                problems.push(
                    DataError::new(DataErrorKind::Value, m)
                        .at(b.line, None)
                        .field("theta_deg"),
                );
                per_block.push(None);
            }
        }
    }
    let from_meta = per_block.iter().any(Option::is_some);
    let sources = [theta_col.is_some(), from_meta, !opts.theta_deg.is_empty()];
    if sources.iter().filter(|s| **s).count() > 1 {
        problems.push(
            DataError::new(
                DataErrorKind::Ambiguous,
                "the angle is given more than once (theta_deg column, block metadata, theta_deg \
                 parameter): give it one way",
            )
            .field("theta_deg"),
        );
        return Err(problems.rejected().unwrap_or_else(unreachable));
    }
    let blocks = table.blocks.len();
    if opts.theta_deg.len() > 1 && opts.theta_deg.len() != blocks {
        problems.push(
            DataError::new(
                DataErrorKind::Protocol,
                format!(
                    "{} angles given for a file of {blocks} block(s): give one angle, or one per \
                     block",
                    opts.theta_deg.len()
                ),
            )
            .field("theta_deg"),
        );
        return Err(problems.rejected().unwrap_or_else(unreachable));
    }
    if from_meta && let Some(k) = per_block.iter().position(Option::is_none) {
        problems.push(
            DataError::new(
                DataErrorKind::Protocol,
                "this block has no theta_deg while others have",
            )
            .at(table.blocks[k].line, None)
            .field("theta_deg"),
        );
    }
    let file_theta = match opts.theta_deg[..] {
        [t] => Some(t),
        _ => None,
    };
    if theta_col.is_none() && !from_meta && opts.theta_deg.is_empty() {
        if let [only] = setup.thetas[..] {
            choices.push(format!("theta_deg = {only}: the job's only angle"));
        } else {
            problems.push(
                DataError::new(
                    DataErrorKind::Protocol,
                    format!(
                        "which angle? The job has {} angles: pass theta_deg, or add a theta_deg \
                         column",
                        setup.thetas.len()
                    ),
                )
                .field("theta_deg"),
            );
            return Err(problems.rejected().unwrap_or_else(unreachable));
        }
    }
    let snap = |t: f64| setup.thetas.iter().copied().find(|u| (u - t).abs() <= 1e-6);
    let mut out = Vec::with_capacity(table.rows.len());
    let mut reported = Vec::new();
    for row in table.rows.iter() {
        let (t, col) = if let Some(a) = theta_col {
            (
                row.values[a.column] * a.factor,
                Some(table.columns[a.column].field),
            )
        } else if from_meta {
            (per_block[row.block].unwrap_or(f64::NAN), None)
        } else if opts.theta_deg.len() > 1 {
            (opts.theta_deg[row.block], None)
        } else if let Some(t) = file_theta {
            (t, None)
        } else {
            (setup.thetas[0], None)
        };
        match snap(t) {
            Some(t) => out.push(t),
            None => {
                out.push(f64::NAN);
                if t.is_nan() || reported.contains(&t.to_bits()) {
                    continue;
                }
                reported.push(t.to_bits());
                problems.push(
                    DataError::new(
                        DataErrorKind::Protocol,
                        format!(
                            "theta_deg = {t} is not an angle of the job's protocol ({:?})",
                            setup.thetas
                        ),
                    )
                    .at(row.line, col)
                    .field("theta_deg"),
                );
            }
        }
    }
    problems.result(out)
}

fn unreachable() -> Rejected {
    DataError::new(DataErrorKind::Syntax, "no problem recorded").into()
}

/// One angle's rows, split at the rotation.
#[derive(Debug)]
pub struct Segment<'a> {
    pub theta: f64,
    /// How messages name it: `theta_deg = 90`, or `program 1` (a program job's file).
    pub name: String,
    pub pre: RowSlice<'a>,
    pub post: RowSlice<'a>,
    pub t_rot: f64,
    /// Blocks (1-based).
    pub blocks: Vec<usize>,
    /// End of the preshear on its own clock (the window of η12_SS ends there).
    pub pre_end: f64,
}

/// Median time step of rows (for comparisons to a fraction of the sampling step).
pub(super) fn median_step(ch: &Channels, rows: RowSlice<'_>) -> f64 {
    let mut d: Vec<f64> = (1..rows.len())
        .map(|i| ch.time(&rows.get(i)) - ch.time(&rows.get(i - 1)))
        .filter(|d| *d > 0.0)
        .collect();
    if d.is_empty() {
        return 0.0;
    }
    let mid = d.len() / 2;
    *d.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// Step 3: group the rows by angle (each angle's rows contiguous), check that time increases
/// within each block, and split each angle into preshear and post-rotation rows.
pub fn segments<'a>(
    table: &'a Table,
    ch: &Channels,
    thetas: &[f64],
    opts: &Options,
    rests: &[(usize, f64, String)],
    name_of: &dyn Fn(f64) -> String,
    choices: &mut Vec<String>,
) -> Result<Vec<Segment<'a>>, Rejected> {
    let mut problems = Problems::default();
    let time_field = ch.get(Channel::Time).map(|a| table.columns[a.column].field);
    // Time increases within each block.
    for i in 1..table.rows.len() {
        let w = [table.rows.get(i - 1), table.rows.get(i)];
        let increases = ch.time(&w[1]) > ch.time(&w[0]);
        if w[0].block == w[1].block && !increases {
            problems.push(
                DataError::new(
                    DataErrorKind::Order,
                    format!(
                        "time {} is not after the previous row's {}",
                        fmt_num(ch.time(&w[1])),
                        fmt_num(ch.time(&w[0]))
                    ),
                )
                .at(w[1].line, time_field)
                .field("time"),
            );
        }
    }
    // Contiguous runs of one angle.
    let mut groups: Vec<(f64, usize, usize)> = Vec::new();
    for (k, &t) in thetas.iter().enumerate() {
        match groups.last_mut() {
            Some(g) if g.0 == t => g.2 = k + 1,
            _ => {
                if groups.iter().any(|g| g.0 == t) {
                    problems.push(
                        DataError::new(
                            DataErrorKind::Order,
                            format!("theta_deg = {t} appears again after other angles"),
                        )
                        .at(
                            table.rows.get(k).line,
                            ch.get(Channel::Theta)
                                .map(|a| table.columns[a.column].field),
                        )
                        .field("theta_deg"),
                    );
                }
                groups.push((t, k, k + 1));
            }
        }
    }
    if let Some(r) = problems.rejected() {
        return Err(r);
    }
    let mut out = Vec::new();
    for &(theta, a, b) in &groups {
        let name = name_of(theta);
        let rows = table.rows.slice(a..b);
        let mut blocks: Vec<usize> = rows.iter().map(|r| r.block).collect();
        blocks.dedup();
        match blocks[..] {
            [_] => {
                let t_rot = opts.rotation_at_s.unwrap_or(0.0);
                let tol = 1e-3 * median_step(ch, rows);
                let split = rows.partition_point(|r| ch.time(&r) < t_rot - tol);
                if opts.rotation_at_s.is_none() && split > 0 {
                    choices.push(format!(
                        "{name}: rotation at t = 0 s (rotation_at_s not given): \
                         the {split} rows before it are the preshear"
                    ));
                }
                let pre_end = t_rot;
                out.push(Segment {
                    theta,
                    name,
                    pre: rows.sub(0..split),
                    post: rows.sub(split..rows.len()),
                    t_rot,
                    blocks: vec![table.blocks[blocks[0]].number],
                    pre_end,
                });
            }
            [p, q] => {
                let split = rows.partition_point(|r| r.block == p);
                let (pre, post) = rows.split_at(split);
                let (pre_last, post_first) =
                    (ch.time(&pre.get(pre.len() - 1)), ch.time(&post.get(0)));
                let lines = |r: RowSlice<'_>| {
                    format!("lines {}–{}", r.get(0).line, r.get(r.len() - 1).line)
                };
                choices.push(format!(
                    "{name}: block {} ({}) is the preshear and block {} ({}) the \
                     rotation: the first and second of this angle's two blocks",
                    table.blocks[p].number,
                    lines(pre),
                    table.blocks[q].number,
                    lines(post)
                ));
                // A rest between the preshear and the rotation: its end is the rotation's
                // time when the clock runs on through it.
                let rest = rests.iter().find(|r| r.0 == q);
                if let Some((_, _, words)) = rest {
                    choices.push(format!(
                        "{name}: a rest between the preshear and the rotation, {words}: \
                         η12_SS from the end of the preshear, the strain after the rotation \
                         from the rotation block's start"
                    ));
                }
                let t_rot = match opts.rotation_at_s {
                    Some(t) => {
                        choices.push(format!(
                            "{name}: rotation at t = {t} s on block {}'s clock \
                             (rotation_at_s)",
                            table.blocks[q].number
                        ));
                        t
                    }
                    None if rest.is_some_and(|r| post_first > r.1) => {
                        let end = rest.map_or(pre_last, |r| r.1);
                        choices.push(format!(
                            "{name}: rotation at t = {} s, the rest's last time (the clock \
                             runs on through the rest into block {})",
                            fmt_num(end),
                            table.blocks[q].number
                        ));
                        end
                    }
                    None if post_first <= pre_last || rest.is_some() => {
                        choices.push(format!(
                            "{name}: rotation at t = 0 s on block {}'s clock (it \
                             restarts: its first time {} is not after the {}'s last {})",
                            table.blocks[q].number,
                            fmt_num(post_first),
                            if rest.is_some() { "rest" } else { "preshear" },
                            fmt_num(rest.map_or(pre_last, |r| r.1))
                        ));
                        0.0
                    }
                    None => {
                        choices.push(format!(
                            "{name}: rotation at t = {} s, the preshear's last \
                             time (the clock runs on from block {} into block {})",
                            fmt_num(pre_last),
                            table.blocks[p].number,
                            table.blocks[q].number
                        ));
                        pre_last
                    }
                };
                let tol = 1e-3 * median_step(ch, post);
                if let Some(r) = post.iter().find(|r| ch.time(r) < t_rot - tol) {
                    problems.push(
                        DataError::new(
                            DataErrorKind::Protocol,
                            format!(
                                "{name}: a row of the rotation block before the \
                                 rotation at t = {t_rot} s"
                            ),
                        )
                        .at(r.line, time_field)
                        .field("rotation_at_s"),
                    );
                    continue;
                }
                out.push(Segment {
                    theta,
                    name,
                    pre,
                    post,
                    t_rot,
                    blocks: vec![table.blocks[p].number, table.blocks[q].number],
                    pre_end: pre_last,
                });
            }
            _ => problems.push(
                DataError::new(
                    DataErrorKind::Protocol,
                    format!(
                        "{name} has {} blocks (lines {}–{}): at most two (the \
                         preshear, then the rotation); give each block its angle (a theta_deg \
                         line in its metadata, or theta_deg=a,b,... one per block)",
                        blocks.len(),
                        rows.get(0).line,
                        rows.get(rows.len() - 1).line
                    ),
                )
                .at(table.blocks[blocks[0]].line, None)
                .field("theta_deg"),
            ),
        }
    }
    problems.result(out)
}

/// Shortest text of a number for messages.
fn fmt_num(v: f64) -> String {
    format!("{v}")
}

/// η12_SS of one angle: (Pa·s, source, standard error, window).
type Steady = (f64, &'static str, Option<f64>, Option<[f64; 2]>);

/// Step 4: η12_SS from the last quarter of the preshear, or the value given.
fn steady_state(
    seg: &Segment<'_>,
    ch: &Channels,
    opts: &Options,
    setup: &Setup,
) -> Result<Steady, DataError> {
    let name = &seg.name;
    let (pre, t_rot) = (seg.pre, seg.t_rot);
    let time_field = ch.get(Channel::Time).map(|a| a.column + 1);
    if pre.is_empty() {
        return match opts.eta12_ss_pa_s {
            Some(v) => Ok((v, "given", None, None)),
            None => Err(DataError::new(
                DataErrorKind::Protocol,
                format!(
                    "{name}: the file has no preshear rows (time before \
                     rotation_at_s = {t_rot} s), so η12_SS must be given: pass eta12_ss_pa_s, \
                     or rotation_at_s if the file starts with the preshear"
                ),
            )
            .field("eta12_ss_pa_s")),
        };
    }
    if opts.eta12_ss_pa_s.is_some() {
        return Err(DataError::new(
            DataErrorKind::Ambiguous,
            format!(
                "{name}: the file has {} preshear rows, whose end gives η12_SS; \
                 leave eta12_ss_pa_s out",
                pre.len()
            ),
        )
        .field("eta12_ss_pa_s"));
    }
    let t0 = ch.time(&pre.get(0));
    let from = t0 + 0.75 * (seg.pre_end - t0);
    let mut tail: Vec<f64> = Vec::new();
    for r in pre.iter().filter(|r| ch.time(r) >= from) {
        let eta = ch.eta_pa_s(&r, 0.0, setup).0;
        if !eta.is_finite() {
            return Err(DataError::new(
                DataErrorKind::Value,
                format!(
                    "{name}: a preshear row without η12 (its {} is empty or not a number)",
                    ch.eta_field()
                ),
            )
            .at(r.line, None)
            .field(ch.eta_field()));
        }
        tail.push(eta);
    }
    if tail.len() < 3 {
        return Err(DataError::new(
            DataErrorKind::Protocol,
            format!(
                "{name}: only {} preshear rows in its last quarter; at least 3 are \
                 needed for η12_SS",
                tail.len()
            ),
        )
        .at(pre.get(pre.len() - 1).line, time_field)
        .field("time"));
    }
    let n = tail.len() as f64;
    let mean = tail.iter().sum::<f64>() / n;
    let var = tail.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    Ok((
        mean,
        "preshear",
        Some((var / n).sqrt()),
        Some([from, seg.pre_end]),
    ))
}

/// Step 5: the points of one angle, with their raw channels.
fn points(
    table: &Table,
    seg: &Segment<'_>,
    ch: &Channels,
    setup: &Setup,
) -> Result<(Measured, RawColumns), DataError> {
    let (theta, name) = (seg.theta, &seg.name);
    let (post, t_rot) = (seg.post, seg.t_rot);
    let time_field = ch.get(Channel::Time).map(|a| table.columns[a.column].field);
    let disp = ch.get(Channel::X).zip(ch.get(Channel::Z));
    let (s, c) = sin_cos_deg(theta);
    let first = post.get(0);
    let g0 = setup.rate * (ch.time(&first) - t_rot);
    // A rotational rheometer's strain column, or its deflection angle through the
    // geometry, reset here at the rotation block's start: (column, factor to strain).
    let strain_col = strain_source(ch).map(|(a, f, _)| (a, f));
    let mut points = Measured::with_capacity(theta, post.len());
    let mut raw = RawColumns::for_table(table, post.len());
    let mut last_strain = f64::NEG_INFINITY;
    for r in post.iter() {
        let strain = match (disp, strain_col) {
            (_, Some((g, f))) => g0 + ((r.values[g.column] - first.values[g.column]) * f).abs(),
            (None, None) => setup.rate * (ch.time(&r) - t_rot),
            (Some((x, z)), None) => {
                let dx = (r.values[x.column] - first.values[x.column]) * x.factor;
                let dz = (r.values[z.column] - first.values[z.column]) * z.factor;
                g0 + (dx * c - dz * s) / setup.gap_m
            }
        };
        if strain < last_strain || strain.is_nan() {
            if let Some((g, _)) = strain_col {
                return Err(DataError::new(
                    DataErrorKind::Order,
                    format!(
                        "the strain since the rotation goes back or is not a number ({strain} \
                         after {last_strain})"
                    ),
                )
                .at(r.line, Some(table.columns[g.column].field))
                .field(g.channel.label()));
            }
            return Err(DataError::new(
                DataErrorKind::Order,
                format!(
                    "strain from the stage displacements goes back ({strain} after \
                     {last_strain}): the stages moved against the rotated flow direction"
                ),
            )
            .at(r.line, disp.map(|(x, _)| table.columns[x.column].field))
            .field("x"));
        }
        last_strain = strain;
        if strain > 1.05 * setup.strain + 0.01 {
            return Err(DataError::new(
                DataErrorKind::Protocol,
                format!(
                    "{name}: strain {strain} after the rotation at t = {t_rot} s, \
                     beyond the protocol's {}: does the file start with the preshear? Pass \
                     rotation_at_s",
                    setup.strain
                ),
            )
            .at(r.line, time_field)
            .field("rotation_at_s"));
        }
        let (e12, e32) = ch.eta_pa_s(&r, theta, setup);
        if ch.rheometer.is_rotational() {
            rotational_row(table, ch, &r, e12)?;
        }
        points.strain.push(strain);
        points.eta12.push(e12 / setup.eta0_pa_s);
        points.eta32.push(e32 / setup.eta0_pa_s);
        raw.push(table, &r);
    }
    Ok((points, raw))
}

/// Where a rotational rheometer's strain comes from: its strain column, else its deflection
/// angle through the geometry; (column, factor to a strain, formula). None: rate × time.
fn strain_source(ch: &Channels) -> Option<(Assigned, f64, &'static str)> {
    let Rheometer::Rotational { geometry } = ch.rheometer else {
        return None;
    };
    if let Some(g) = ch.get(Channel::Strain) {
        return Some((
            g,
            g.factor,
            "rate_per_s * (t_first - rotation_at_s) + |strain - strain_first| (the strain \
             column reset at the rotation block's start)",
        ));
    }
    let (d, g) = ch.get(Channel::Deflection).zip(geometry)?;
    Some((
        d,
        d.factor * g.strain_per_radian(),
        match g {
            Geometry::ParallelPlate { .. } => {
                "rate_per_s * (t_first - rotation_at_s) + |deflection_angle - \
                 deflection_angle_first| radius_m / gap_m (the rim's strain, reset at the \
                 rotation block's start)"
            }
            Geometry::ConePlate { .. } => {
                "rate_per_s * (t_first - rotation_at_s) + |deflection_angle - \
                 deflection_angle_first| / angle_rad (reset at the rotation block's start)"
            }
        },
    ))
}

/// A rotational row's η12 is a number, and its viscosity agrees with its stress / rate
/// (to 2 %) where the file gives both.
fn rotational_row(table: &Table, ch: &Channels, r: &Row<'_>, eta: f64) -> Result<(), DataError> {
    let field = |c: Channel| ch.get(c).map(|a| table.columns[a.column].field);
    if !eta.is_finite() {
        return Err(DataError::new(
            DataErrorKind::Value,
            format!(
                "no η12 in this row: its {} is empty or not a number",
                ch.eta_field()
            ),
        )
        .at(
            r.line,
            field(Channel::Viscosity).or(field(Channel::ShearStress)),
        )
        .field(ch.eta_field()));
    }
    if ch.get(Channel::Viscosity).is_some()
        && let (Some(s), Some(g)) = (ch.stress(r), ch.value(r, Channel::ShearRate))
        && (s / g - eta).abs() > 0.02 * eta.abs() + 1e-12
    {
        return Err(DataError::new(
            DataErrorKind::Value,
            format!(
                "the viscosity {eta} Pa·s differs from stress / rate = {} Pa·s by more than 2 %: \
                 are the columns the same measurement? Map the ones to use",
                s / g
            ),
        )
        .at(r.line, field(Channel::Viscosity))
        .field("viscosity"));
    }
    Ok(())
}

/// One angle, converted.
fn angle(
    table: &Table,
    seg: &Segment<'_>,
    ch: &Channels,
    setup: &Setup,
    opts: &Options,
    program: Option<usize>,
) -> Result<AngleData, Vec<DataError>> {
    let (theta, name) = (seg.theta, &seg.name);
    let to_pa_s = 1.0 / (setup.plate_area_m2 * setup.rate);
    let time_field = ch.get(Channel::Time).map(|a| table.columns[a.column].field);
    let all = seg.pre.len() + seg.post.len();
    if seg.post.len() < 3 {
        let last = seg.post.last().or(seg.pre.last()).map_or(1, |r| r.line);
        return Err(vec![
            DataError::new(
                DataErrorKind::Protocol,
                format!(
                    "{name}: {} rows at or after the rotation (t = {} s); at least \
                     3 are needed",
                    seg.post.len(),
                    seg.t_rot
                ),
            )
            .at(last, time_field)
            .field("time"),
        ]);
    }
    // Both checks run, so that a file starting with its preshear hears of both
    // symptoms at once (no preshear rows, strain beyond the protocol).
    let steady = steady_state(seg, ch, opts, setup).and_then(|ss| {
        if ss.0.is_finite() && ss.0 > 0.0 {
            Ok(ss)
        } else {
            Err(DataError::new(
                DataErrorKind::Value,
                format!(
                    "{name}: η12_SS = {} Pa·s is not positive: {}",
                    ss.0,
                    if ch.rheometer.is_rotational() {
                        "check the signs of the stress and rate columns"
                    } else {
                        "check the sign convention of F_parallel (the force the suspension \
                         exerts along the flow)"
                    }
                ),
            )
            .field(ch.eta_field()))
        }
    });
    let series = match program {
        None => points(table, seg, ch, setup).map(|(m, r)| (m, r, None)),
        Some(k) => super::program::points(table, seg, ch, setup, to_pa_s, k)
            .map(|(m, r, meta)| (m, r, Some(meta))),
    };
    let ((ss_pa_s, source, ss_err, window), (mut points, raw, program_meta)) =
        match (steady, series) {
            (Ok(a), Ok(b)) => (a, b),
            (a, b) => return Err(a.err().into_iter().chain(b.err()).collect()),
        };
    let (n12, n32) = match &points.program {
        // A rotational rheometer does not measure η32: no noise level for it.
        None => (
            noise(&points.eta12),
            noise(&points.eta32).filter(|v| v.is_finite()),
        ),
        // Pooled within segments: η jumps where the direction does.
        Some(c) => (
            super::program::pooled_noise(&points.eta12, &c.segment),
            super::program::pooled_noise(&points.eta32, &c.segment),
        ),
    };
    points.eta12_err = n12;
    points.eta32_err = n32;
    let first_row = seg.pre.first().unwrap_or(seg.post.get(0));
    let meta = AngleMeta {
        theta_deg: theta,
        eta12_ss_pa_s: ss_pa_s,
        eta12_ss: ss_pa_s / setup.eta0_pa_s,
        eta12_ss_source: source.into(),
        eta12_ss_err_pa_s: ss_err,
        preshear_rows: seg.pre.len(),
        preshear_strain: seg
            .pre
            .first()
            .map(|r| setup.rate * (seg.pre_end - ch.time(&r))),
        eta12_ss_window_s: window,
        rows: all,
        lines: [first_row.line, seg.post.get(seg.post.len() - 1).line],
        strain_range: [
            points.strain.first().copied().unwrap_or(0.0),
            points.strain.last().copied().unwrap_or(0.0),
        ],
        noise_eta12: n12,
        noise_eta32: n32,
        rotation_at_s: seg.t_rot,
        blocks: seg.blocks.clone(),
        program: program_meta,
    };
    Ok(AngleData {
        theta_deg: theta,
        points,
        raw,
        meta,
    })
}

/// The columns as read and as used, for the provenance and the preview.
pub fn describe_columns(table: &Table, ch: &Channels) -> Vec<serde_json::Value> {
    table
        .columns
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let a = ch.of_column(i);
            let label = table.label_column && i == 0;
            json!({
                "name": c.name, "unit": c.unit, "unit_from": c.unit_from, "field": c.field,
                "role": if label { "label" } else if a.is_some() { "channel" } else { "raw" },
                "channel": a.map(|a| a.channel.label()),
                "channel_from": a.map(|a| a.source),
                "to_si": a.map(|a| a.factor),
                "cells_not_numbers": table.bad_counts.get(i).copied().unwrap_or(0),
            })
        })
        .collect()
}

/// Step 6: the provenance of a conversion.
#[allow(clippy::too_many_arguments)] // the inputs of one record, each used once
fn provenance(
    table: &Table,
    encoding: Encoding,
    ch: &Channels,
    mapping: &Mapping,
    setup: &Setup,
    opts: &Options,
    angles: &[AngleData],
    choices: &[String],
) -> serde_json::Value {
    let disp = ch.get(Channel::X).is_some();
    let to_pa_s = 1.0 / (setup.plate_area_m2 * setup.rate);
    let constants = match setup.rheometer {
        Rheometer::Cross => json!({
            "rate_per_s": setup.rate,
            "plate_area_m2": setup.plate_area_m2,
            "gap_m": setup.gap_m,
            "eta0_pa_s": setup.eta0_pa_s,
            "rotation_at_s": opts.rotation_at_s.unwrap_or(0.0),
            "eta12_ss_pa_s_given": opts.eta12_ss_pa_s,
            "eta_pa_s_per_newton": to_pa_s,
            "eta12_formula": "F_parallel / (plate_area_m2 * rate_per_s)",
            "eta32_formula": "F_perp / (plate_area_m2 * rate_per_s)",
            "force_formula": match (ch.get(Channel::Fx).is_some(), ch.force_axes) {
                (true, Some(ForceAxes::Stage)) => "F_parallel = Fx cos θ - Fz sin θ, F_perp = Fx sin θ + Fz cos θ (preshear: θ = 0)",
                (true, _) => "F_parallel = Fx, F_perp = Fz (sensor turns with the flow)",
                (false, _) => "as recorded",
            },
            "strain_formula": if disp && !setup.programs.is_empty() {
                "rate_per_s * (t_first - rotation_at_s) + sum |(x, z) - (x, z)_previous| / gap_m (the path along the stage positions)"
            } else if disp {
                "rate_per_s * (t_first - rotation_at_s) + ((x - x_first) cos θ - (z - z_first) sin θ) / gap_m"
            } else {
                "rate_per_s * (t - rotation_at_s)"
            },
        }),
        Rheometer::Rotational { geometry } => {
            let has = |c: Channel| ch.get(c).is_some();
            json!({
                "instrument": "rotational",
                "rate_per_s": setup.rate,
                "eta0_pa_s": setup.eta0_pa_s,
                "geometry": geometry,
                "rotation_at_s": opts.rotation_at_s.unwrap_or(0.0),
                "eta12_ss_pa_s_given": opts.eta12_ss_pa_s,
                "eta12_formula": if has(Channel::Viscosity) {
                    "viscosity (checked against shear_stress / shear_rate to 2 % where both are given)"
                } else if has(Channel::ShearStress) {
                    "shear_stress / shear_rate"
                } else {
                    "shear_stress(torque) / shear_rate"
                },
                "stress_formula": (!has(Channel::ShearStress) && !has(Channel::Viscosity))
                    .then(|| geometry.map(|g| g.formula())).flatten(),
                "eta32_formula": "not measured by a rotational rheometer (η32 points are null)",
                "strain_formula": strain_source(ch).map_or("rate_per_s * (t - rotation_at_s)", |s| s.2),
            })
        }
    };
    let mapped: serde_json::Map<String, serde_json::Value> = mapping
        .columns
        .0
        .iter()
        .map(|(c, m)| (c.label().to_string(), json!(m.column)))
        .collect();
    json!({
        "format": table.format,
        "encoding": encoding,
        "delimiter": table.delimiter.map(String::from),
        "decimal": table.decimal,
        "label_column": table.label_column.then(|| table.columns[0].name.clone()),
        "columns": describe_columns(table, ch),
        "mapping": mapped,
        "force_axes": ch.force_axes,
        "force_axes_from": mapping.force_axes_from,
        "blocks": table.blocks,
        "rows": table.rows.len(),
        "strain_from": if disp { "displacement" } else { "time" },
        "choices": choices,
        "constants": constants,
        "angles": angles.iter().map(|a| &a.meta).collect::<Vec<_>>(),
    })
}

/// Convert a table read from a file: every step above, every problem collected.
pub fn convert_table(
    table: &Table,
    encoding: Encoding,
    setup: &Setup,
    mapping: &Mapping,
    opts: &Options,
) -> Result<Converted, Rejected> {
    let (kept, split);
    let mut words: Vec<String> = Vec::new();
    let mut picked_thetas: Option<Vec<f64>> = None;
    // Of a rotation block after a rest (its index in the table read): the end of the rest on
    // the file's clock, and the rest in words.
    let mut rests: Vec<(usize, f64, String)> = Vec::new();
    let table = match setup.rheometer {
        Rheometer::Cross => {
            let judged = super::blocks::judge(table, mapping);
            words.extend(judged.iter().filter(|j| !j.used).map(|j| j.words.clone()));
            match super::blocks::used(&judged) {
                Some(keep) => {
                    kept = table.subset(&keep);
                    &kept
                }
                None => table,
            }
        }
        Rheometer::Rotational { .. } => {
            let said;
            (split, said) = rotational::split_steps(table, mapping, setup.rate);
            let table = split.as_ref().unwrap_or(table);
            words.extend(said);
            let picks = rotational::pick(table, mapping, setup, opts, &mut words)?;
            let judged = rotational::judge(table, mapping, &picks, setup.rate);
            words.extend(judged.into_iter().filter(|j| !j.used).map(|j| j.words));
            let keep: Vec<usize> = picks
                .iter()
                .flat_map(|p| [p.preshear, p.rotation])
                .collect();
            // The clock of the blocks between a preshear and its rotation (a rest).
            let clock = assign_channels(table, mapping, setup.rheometer, &mut Problems::default());
            for (k, p) in picks.iter().enumerate() {
                if p.rotation > p.preshear + 1 {
                    let (first, last) = (
                        table.blocks[p.preshear + 1].first_row,
                        table.blocks[p.rotation - 1].first_row + table.blocks[p.rotation - 1].rows,
                    );
                    let (t0, t1) = (
                        clock.time(&table.rows.get(first)),
                        clock.time(&table.rows.get(last - 1)),
                    );
                    rests.push((
                        2 * k + 1,
                        t1,
                        format!(
                            "{} rows from line {} to {} (t = {} to {} s)",
                            last - first,
                            table.rows.get(first).line,
                            table.rows.get(last - 1).line,
                            fmt_num(t0),
                            fmt_num(t1)
                        ),
                    ));
                }
            }
            kept = table.subset(&keep);
            let mut thetas = Vec::with_capacity(kept.rows.len());
            for (k, b) in kept.blocks.iter().enumerate() {
                thetas.extend(std::iter::repeat_n(picks[k / 2].theta, b.rows));
            }
            picked_thetas = Some(thetas);
            &kept
        }
    };
    let mut problems = Problems::default();
    for e in &table.problems {
        problems.push(e.clone());
    }
    let ch = assign_channels(table, mapping, setup.rheometer, &mut problems);
    bad_cells(table, &ch, &mut problems);
    if let Some(r) = problems.rejected() {
        return Err(r);
    }
    let mut choices: Vec<String> = ch
        .list
        .iter()
        .map(|a| {
            let c = &table.columns[a.column];
            let why = match a.source {
                ChannelSource::Upload => "the upload's mapping",
                ChannelSource::Profile => "the job's instrument profile",
                ChannelSource::Alias => "its name",
            };
            format!(
                "{} is column {} {:?} [{}] ({why})",
                a.channel.label(),
                c.field,
                c.name,
                c.unit
            )
        })
        .collect();
    if let Rheometer::Rotational { geometry } = setup.rheometer
        && let Some(d) = ch.get(Channel::Deflection)
    {
        let c = &table.columns[d.column];
        choices.push(match (ch.get(Channel::Strain), geometry) {
            (Some(_), _) => format!(
                "deflection_angle (column {} {:?}) not used: the strain column gives the strain",
                c.field, c.name
            ),
            (None, Some(g)) => format!(
                "the strain is the deflection angle (column {} {:?}) through the geometry: {}",
                c.field,
                c.name,
                g.strain_formula()
            ),
            (None, None) => format!(
                "deflection_angle (column {} {:?}) not converted: without instrument.geometry \
                 it is no strain; the strain is rate × time",
                c.field, c.name
            ),
        });
    }
    choices.extend(words);
    // A program job's file is one program's run: its rows keyed by the program's index.
    let program = match setup.programs.is_empty() {
        true => None,
        false => Some(super::program::which(
            table,
            &ch,
            setup,
            opts,
            &mut choices,
        )?),
    };
    let (thetas, name_of): (Vec<f64>, &dyn Fn(f64) -> String) = match program {
        None => (
            match picked_thetas {
                Some(t) => t,
                None => row_angles(table, &ch, setup, opts, &mut choices)?,
            },
            &|t| format!("theta_deg = {t}"),
        ),
        Some(k) => (vec![k as f64; table.rows.len()], &|t| {
            format!("program {t}")
        }),
    };
    let segs = segments(table, &ch, &thetas, opts, &rests, name_of, &mut choices)?;
    let mut problems = Problems::default();
    let mut angles = Vec::with_capacity(segs.len());
    for seg in &segs {
        match angle(table, seg, &ch, setup, opts, program) {
            Ok(a) => angles.push(a),
            Err(list) => list.into_iter().for_each(|e| problems.push(e)),
        }
    }
    if let Some(r) = problems.rejected() {
        return Err(r);
    }
    let provenance = provenance(
        table, encoding, &ch, mapping, setup, opts, &angles, &choices,
    );
    Ok(Converted { angles, provenance })
}

/// Standard deviation of one sample's noise from second differences (needs 5 samples).
pub fn noise(y: &[f64]) -> Option<f64> {
    if y.len() < 5 {
        return None;
    }
    let ss: f64 = y
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).powi(2))
        .sum();
    Some((ss / (6.0 * (y.len() - 2) as f64)).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn convert(bytes: &[u8], setup: &Setup, opts: &Options) -> Result<Converted, Rejected> {
        super::super::ingest::ingest(setup, None, bytes, opts)
    }

    fn setup() -> Setup {
        Setup {
            rate: 0.4,
            plate_area_m2: 1e-3,
            gap_m: 1e-3,
            eta0_pa_s: 2.0,
            thetas: vec![0.0, 90.0],
            strain: 5.0,
            programs: Vec::new(),
            rheometer: Rheometer::Cross,
        }
    }

    #[test]
    fn forces_become_viscosities_in_the_units_given() {
        // F = 0.8 mN on S = 1e-3 m² at 0.4/s: η = 2 Pa·s = η0.
        let mut csv = String::from("time,F_parallel,F_perp\nms,mN,µN\n");
        for k in 0..20 {
            csv.push_str(&format!("{},0.8,0\n", -1000 + 50 * k));
        }
        csv.push_str("0,0.8,400\n500,0.8,400\n1000,0.4,400\n");
        let opts = Options {
            theta_deg: vec![90.0],
            ..Options::default()
        };
        let c = convert(csv.as_bytes(), &setup(), &opts).unwrap();
        let a = &c.angles[0];
        assert_eq!(a.meta.eta12_ss_source, "preshear");
        assert!((a.meta.eta12_ss - 1.0).abs() < 1e-12);
        let p = a.points.to_points(0);
        assert_eq!(p.len(), 3);
        assert!((p[1].strain - 0.2).abs() < 1e-15 && (p[2].eta12 - 0.5).abs() < 1e-12);
        assert!((p[0].eta32 - 0.5).abs() < 1e-12);
    }

    #[test]
    fn with_stage_displacements_the_strain_is_the_motion_along_the_rotated_flow() {
        // θ = 90: e1' = −e3, so the strain grows as z decreases; x does not count.
        let csv =
            "t,F_par,F_perp,x,z\ns,N,N,mm,µm\n0.1,1,0,10,0\n0.6,1,0,10.3,-210\n1.1,1,0,10.1,-400\n";
        let opts = Options {
            theta_deg: vec![90.0],
            eta12_ss_pa_s: Some(2.0),
            ..Options::default()
        };
        let c = convert(csv.as_bytes(), &setup(), &opts).unwrap();
        let strains: Vec<f64> = c.angles[0].points.strain.clone();
        // The first row: 0.1 s after the rotation at the nominal rate.
        let want = [0.04, 0.04 + 0.21, 0.04 + 0.4];
        for (g, w) in strains.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{strains:?}");
        }
        assert_eq!(c.provenance["strain_from"], "displacement");
        let e = convert(b"t,F_par,F_perp,x\ns,N,N,mm\n0,1,0,1\n", &setup(), &opts)
            .unwrap_err()
            .errors
            .remove(0);
        assert_eq!(
            (e.kind, e.field.as_deref()),
            (DataErrorKind::Column, Some("z"))
        );
    }

    #[test]
    fn the_noise_estimate_ignores_a_smooth_signal() {
        let y: Vec<f64> = (0..1000).map(|k| (k as f64 * 1e-3).sin()).collect();
        assert!(noise(&y).unwrap() < 1e-6);
    }
}
