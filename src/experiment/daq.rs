//! A six-axis force sensor recorded as raw voltages (a data-acquisition export, MCC DAQami /
//! TracerDAQ style: a preamble, then a time and the voltage channels `CH0`…`CH5`), turned
//! into the forces on the stage axes before the conversion reads them
//! (`docs/experiments-files.md`, "Raw voltages of a six-axis sensor").
//!
//! The calibration belongs to the sensor, not to one file, so it is part of the job's
//! instrument profile (`instrument_profile.sensor`), where every file of that instrument
//! finds it:
//!
//! (F_x, F_y, F_z, T_x, T_y, T_z) = C · (V − V0) / amplifier_gain
//!
//! with C the sensor's 6 × 6 calibration matrix (N/V in its first three rows, N·m/V in the
//! last three, as six-axis sensors ship it), V the six voltages as recorded, V0 their zero
//! (the offsets in volts, or the mean of the rows recorded before a time, unloaded, which are
//! then not data), and the stage axes two of the sensor's force axes, each with its sign
//! (`stage_x: "Fy"`, `stage_z: "-Fx"`). The forces are then `Fx`/`Fz` columns in N on the
//! stage axes (`force_axes: stage`), and the provenance's `choices` say how they were made.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::columns::{Channel, Mapping, key};
use super::table::{BadCell, Block, Column, Rows, Table, UnitSource};
use super::{DataError, DataErrorKind, Problems, Rejected};

/// A six-axis force/torque sensor's calibration, for files of its raw voltages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Sensor {
    /// The file's six voltage columns, in the order of the matrix's columns.
    #[serde(default = "default_voltages")]
    pub voltage_columns: Vec<String>,
    /// The calibration matrix C, 6 rows of 6: (Fx, Fy, Fz in N; Tx, Ty, Tz in N·m) per volt
    /// at the sensor's output (per mV/V with `excitation_v`). Either this or `channels`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<Vec<Vec<f64>>>,
    /// A gain and an offset per voltage column instead of a matrix (a sensor calibrated
    /// axis by axis, no cross-talk): component k = gain_k · (V_k − V0_k) + offset_k, in the
    /// order Fx, Fy, Fz, Tx, Ty, Tz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channels: Option<Vec<ChannelGain>>,
    /// The amplifier's gain between the sensor and the recorder (1: none).
    #[serde(default = "one")]
    pub amplifier_gain: f64,
    /// The bridge's excitation voltage, V: the calibration is then per mV/V of the bridge's
    /// output ratio (N per mV/V, as strain-gauge load cells are calibrated), and a recorded
    /// voltage V is 1000 · V / (amplifier_gain · excitation_v) mV/V.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub excitation_v: Option<f64>,
    /// Samples per second, for a file without a time column in seconds: the time is then
    /// the sample number over the rate (the rate of the file's preamble, `Sample rate: 100
    /// Hz`, when this is not given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_rate_hz: Option<f64>,
    /// The voltages of the unloaded sensor (default: zero volts).
    #[serde(default = "no_zero")]
    pub zero: Zero,
    /// The sensor's force axis along the stage x axis (the preshear direction e1), with its
    /// sign: `Fx`, `-Fy`, ...
    pub stage_x: String,
    /// The sensor's force axis along the stage z axis (the preshear's vorticity e3).
    pub stage_z: String,
}

/// One channel's calibration: its gain (N or N·m per volt, or per mV/V with
/// `excitation_v`) and offset (N or N·m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ChannelGain {
    pub gain: f64,
    #[serde(default)]
    pub offset: f64,
}

/// The zero of the voltages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Zero {
    /// The six offsets, in volts as recorded.
    Volts(Vec<f64>),
    /// The mean of the rows recorded before this time (s, on the file's clock), the sensor
    /// unloaded; those rows are the zero, not data.
    BeforeS(f64),
}

fn default_voltages() -> Vec<String> {
    (0..6).map(|k| format!("CH{k}")).collect()
}

fn one() -> f64 {
    1.0
}

fn no_zero() -> Zero {
    Zero::Volts(vec![0.0; 6])
}

/// A sensor axis with its sign: (index 0–2 of Fx, Fy, Fz; ±1).
fn axis(s: &str) -> Option<(usize, f64)> {
    let t = s.trim();
    let (sign, name) = match t.strip_prefix('-') {
        Some(n) => (-1.0, n),
        None => (1.0, t.strip_prefix('+').unwrap_or(t)),
    };
    let k = ["Fx", "Fy", "Fz"]
        .iter()
        .position(|a| a.eq_ignore_ascii_case(name))?;
    Some((k, sign))
}

impl Sensor {
    /// Problems of the sensor, as (field path, message).
    pub fn problems(&self, path: &str) -> Vec<(String, String)> {
        let mut out = Vec::new();
        let mut say = |field: &str, m: String| out.push((format!("{path}.{field}"), m));
        if self.voltage_columns.len() != 6 {
            say(
                "voltage_columns",
                format!("{} names; six are needed", self.voltage_columns.len()),
            );
        }
        for (k, c) in self.voltage_columns.iter().enumerate() {
            if c.trim().is_empty() || c.chars().count() > 200 {
                say(
                    &format!("voltage_columns[{k}]"),
                    "empty or longer than 200 characters".into(),
                );
            } else if self.voltage_columns[..k].iter().any(|o| key(o) == key(c)) {
                say(
                    &format!("voltage_columns[{k}]"),
                    format!("{c:?} is named twice"),
                );
            }
        }
        match (&self.calibration, &self.channels) {
            (Some(_), Some(_)) => say(
                "channels",
                "both a calibration matrix and a gain per channel: give one".into(),
            ),
            (None, None) => say(
                "calibration",
                "a 6 × 6 calibration matrix, or a gain and offset per channel (channels), is \
                 needed"
                    .into(),
            ),
            (Some(c), None) if c.len() != 6 || c.iter().any(|r| r.len() != 6) => say(
                "calibration",
                "a 6 × 6 matrix is needed (6 rows of 6 numbers: Fx, Fy, Fz, Tx, Ty, Tz per volt)"
                    .into(),
            ),
            (Some(c), None) => {
                if let Some((i, j)) = (0..36)
                    .map(|n| (n / 6, n % 6))
                    .find(|&(i, j)| !c[i][j].is_finite())
                {
                    say(
                        &format!("calibration[{i}][{j}]"),
                        "not a finite number".into(),
                    );
                }
            }
            (None, Some(ch)) if ch.len() != 6 => say(
                "channels",
                format!(
                    "{} channels; six are needed (Fx, Fy, Fz, Tx, Ty, Tz)",
                    ch.len()
                ),
            ),
            (None, Some(ch)) => {
                for (k, c) in ch.iter().enumerate() {
                    if !c.gain.is_finite() || c.gain == 0.0 {
                        say(
                            &format!("channels[{k}].gain"),
                            format!("{} is not a finite, non-zero gain", c.gain),
                        );
                    }
                    if !c.offset.is_finite() {
                        say(
                            &format!("channels[{k}].offset"),
                            format!("{} is not a finite offset", c.offset),
                        );
                    }
                }
            }
        }
        for (field, v) in [
            ("excitation_v", self.excitation_v),
            ("sample_rate_hz", self.sample_rate_hz),
        ] {
            if let Some(x) = v
                && !(x.is_finite() && x > 0.0)
            {
                say(field, format!("{x} is not a positive number"));
            }
        }
        if !(self.amplifier_gain.is_finite() && self.amplifier_gain > 0.0) {
            say(
                "amplifier_gain",
                format!("{} is not a positive number", self.amplifier_gain),
            );
        }
        match &self.zero {
            Zero::Volts(v) if v.len() != 6 || v.iter().any(|x| !x.is_finite()) => say(
                "zero.volts",
                "six finite offsets in volts are needed".into(),
            ),
            Zero::BeforeS(t) if !t.is_finite() => {
                say("zero.before_s", format!("{t} is not a finite time"))
            }
            _ => {}
        }
        let (x, z) = (axis(&self.stage_x), axis(&self.stage_z));
        for (field, v, a) in [("stage_x", &self.stage_x, x), ("stage_z", &self.stage_z, z)] {
            if a.is_none() {
                say(
                    field,
                    format!(
                        "{v:?} is not a force axis of the sensor (Fx, Fy, Fz, with an optional sign)"
                    ),
                );
            }
        }
        if let (Some(x), Some(z)) = (x, z)
            && x.0 == z.0
        {
            say("stage_z", "the same sensor axis as stage_x".into());
        }
        out
    }

    /// The matrix (rows Fx … Tz, columns the voltages) and the offsets added after it.
    fn matrix(&self) -> ([[f64; 6]; 6], [f64; 6]) {
        let mut m = [[0.0; 6]; 6];
        let mut add = [0.0; 6];
        if let Some(c) = &self.calibration {
            for (i, row) in c.iter().take(6).enumerate() {
                for (j, x) in row.iter().take(6).enumerate() {
                    m[i][j] = *x;
                }
            }
        } else if let Some(ch) = &self.channels {
            for (k, c) in ch.iter().take(6).enumerate() {
                m[k][k] = c.gain;
                add[k] = c.offset;
            }
        }
        (m, add)
    }

    /// What one recorded volt is in the calibration's input: volts at the sensor, or mV/V
    /// of the bridge's output ratio with an excitation.
    fn input_per_volt(&self) -> f64 {
        match self.excitation_v {
            Some(e) => 1e3 / (self.amplifier_gain * e),
            None => 1.0 / self.amplifier_gain,
        }
    }

    /// The formula, for the provenance.
    fn formula(&self) -> String {
        let input = match self.excitation_v {
            Some(e) => format!(
                "1000 (V - V0) / ({} × {e} V) in mV/V (the bridge's excitation {e} V)",
                self.amplifier_gain
            ),
            None => format!("(V - V0) / {}", self.amplifier_gain),
        };
        let calibration = match &self.channels {
            Some(_) => "G · x + offset with G the gains per channel (no cross-talk)",
            None => "C · x with C the 6 × 6 calibration",
        };
        format!(
            "(Fx, Fy, Fz, Tx, Ty, Tz) = {calibration}, x = {input}, V = ({}); stage x = {}, \
             stage z = {}",
            self.voltage_columns.join(", "),
            self.stage_x.trim(),
            self.stage_z.trim()
        )
    }
}

/// Factor to volts of a voltage column's unit (none written: volts).
fn volts(unit: &str) -> Option<f64> {
    match unit.trim() {
        "" | "V" | "v" | "Volts" | "volts" => Some(1.0),
        "mV" => Some(1e-3),
        "µV" | "μV" | "uV" => Some(1e-6),
        _ => None,
    }
}

/// The table with the sensor's forces on the stage axes as two more columns, `Fx` and `Fz`
/// in N, every block's; the zero rows (before `zero.before_s`) left out. Every problem with
/// its line, column and field; the choices in words.
pub fn forces(
    table: &Table,
    sensor: &Sensor,
    mapping: &Mapping,
    choices: &mut Vec<String>,
) -> Result<Table, Rejected> {
    let mut problems = Problems::default();
    let hl = table.header_line();
    let skip = usize::from(table.label_column);
    let find = |name: &str| {
        table
            .columns
            .iter()
            .enumerate()
            .skip(skip)
            .find(|(_, c)| key(&c.name) == key(name))
            .map(|(i, _)| i)
    };
    let mut cols: Vec<(usize, f64)> = Vec::with_capacity(6);
    for (k, name) in sensor.voltage_columns.iter().enumerate() {
        match find(name) {
            None => problems.push(
                DataError::new(
                    DataErrorKind::Column,
                    format!(
                        "the sensor's voltage {name:?} (instrument_profile.sensor.voltage_columns[{k}]) \
                         is not a column of the file"
                    ),
                )
                .at(hl, None)
                .field(name.clone()),
            ),
            Some(i) => match volts(&table.columns[i].unit) {
                Some(f) => cols.push((i, f)),
                None => problems.push(
                    DataError::new(
                        DataErrorKind::Unit,
                        format!(
                            "unknown unit {:?} for the voltage {name:?}; expected V, mV, µV or none (V)",
                            table.columns[i].unit
                        ),
                    )
                    .at(table.units_line(i), Some(table.columns[i].field))
                    .field(name.clone()),
                ),
            },
        }
    }
    // The file's own forces would be a second source of them.
    for c in table.columns.iter().skip(skip) {
        if let Some(ch) = mapping.channel_of(&c.name).filter(|ch| {
            matches!(
                ch,
                Channel::Fx | Channel::Fz | Channel::FParallel | Channel::FPerp
            )
        }) {
            problems.push(
                DataError::new(
                    DataErrorKind::Column,
                    format!(
                        "the file has a force column {:?} and the profile a sensor whose voltages \
                         give the forces: map the one to use, or leave the sensor out",
                        c.name
                    ),
                )
                .at(hl, Some(c.field))
                .field(ch.label()),
            );
        }
    }
    let time = table
        .columns
        .iter()
        .enumerate()
        .skip(skip)
        .find(|(_, c)| mapping.channel_of(&c.name) == Some(Channel::Time))
        .map(|(i, c)| (i, Channel::Time.factor(&c.unit).unwrap_or(1.0)));
    if let Some(r) = problems.rejected() {
        return Err(r);
    }
    // The time of every row: the file's, else the sample number over the sample rate.
    let clock = match time {
        Some((c, f)) => table.rows.iter().map(|r| r.values[c] * f).collect(),
        None => {
            let (t, said) = sample_clock(table, sensor, mapping)?;
            choices.push(said);
            t
        }
    };
    let derived = time.is_none();
    // The voltages of every row, the empty ones refused at their cell.
    let mut v = vec![[0.0; 6]; table.rows.len()];
    for (n, row) in table.rows.iter().enumerate() {
        for (k, &(c, f)) in cols.iter().enumerate() {
            let x = row.values[c] * f;
            if !x.is_finite() {
                problems.push(
                    DataError::new(
                        DataErrorKind::Value,
                        format!(
                            "the voltage {:?} is empty or not a number",
                            sensor.voltage_columns[k]
                        ),
                    )
                    .at(row.line, Some(table.columns[c].field))
                    .field(sensor.voltage_columns[k].clone()),
                );
            }
            v[n][k] = x;
        }
    }
    if let Some(r) = problems.rejected() {
        return Err(r);
    }
    let zero_rows = |until: f64| -> Vec<bool> { clock.iter().map(|t| *t < until).collect() };
    let (v0, dropped) =
        match &sensor.zero {
            Zero::Volts(o) => {
                let mut v0 = [0.0; 6];
                v0.copy_from_slice(&o[..6]);
                choices.push(format!(
                    "the zero of the voltages: the profile's offsets {o:?} V"
                ));
                (v0, vec![false; table.rows.len()])
            }
            Zero::BeforeS(until) => {
                let zero = zero_rows(*until);
                let n = zero.iter().filter(|z| **z).count();
                if n == 0 {
                    return Err(DataError::new(
                    DataErrorKind::Protocol,
                    format!(
                        "no row before t = {until} s (instrument_profile.sensor.zero.before_s) to \
                         take the sensor's zero from"
                    ),
                )
                .at(table.rows.get(0).line, time.map(|(c, _)| table.columns[c].field))
                .field("instrument_profile.sensor.zero.before_s")
                .into());
                }
                let mut v0 = [0.0; 6];
                for (k, x) in v0.iter_mut().enumerate() {
                    *x = (0..v.len())
                        .filter(|&i| zero[i])
                        .map(|i| v[i][k])
                        .sum::<f64>()
                        / n as f64;
                }
                let lines: Vec<usize> = (0..v.len())
                    .filter(|&i| zero[i])
                    .map(|i| table.rows.get(i).line)
                    .collect();
                choices.push(format!(
                "the zero of the voltages: the mean of the {n} rows before t = {until} s (lines \
                 {}–{}, the sensor unloaded: not data), {:?} V",
                lines[0],
                lines[lines.len() - 1],
                v0
            ));
                (v0, zero)
            }
        };
    choices.push(format!(
        "forces from the voltages of a six-axis sensor: {}",
        sensor.formula()
    ));
    let (ax, az) = (
        axis(&sensor.stage_x).unwrap_or((0, 1.0)),
        axis(&sensor.stage_z).unwrap_or((2, 1.0)),
    );
    let (c, add) = sensor.matrix();
    let per_volt = sensor.input_per_volt();
    let force = |v: &[f64; 6], (k, sign): (usize, f64)| {
        sign * ((0..6).map(|j| c[k][j] * (v[j] - v0[j])).sum::<f64>() * per_volt + add[k])
    };
    // The new table: the rows kept, two more columns (three with the time made here).
    let width = table.columns.len();
    let extra = 2 + usize::from(derived);
    let last_field = table.columns.iter().map(|c| c.field).max().unwrap_or(0);
    let mut columns = table.columns.clone();
    for (k, name) in ["Fx", "Fz"].iter().enumerate() {
        columns.push(Column {
            name: (*name).into(),
            unit: "N".into(),
            field: last_field + 1 + k,
            unit_from: UnitSource::HeaderCell,
            meaning: Some("from the sensor's voltages".into()),
        });
    }
    if derived {
        columns.push(Column {
            name: "time".into(),
            unit: "s".into(),
            field: last_field + 3,
            unit_from: UnitSource::HeaderCell,
            meaning: Some("from the sample number and the sample rate".into()),
        });
    }
    let mut rows = Rows::new(width + extra);
    let mut moved: Vec<Option<usize>> = vec![None; table.rows.len()];
    let mut blocks: Vec<Block> = Vec::with_capacity(table.blocks.len());
    let mut scratch = vec![0.0; width + extra];
    for (b, block) in table.blocks.iter().enumerate() {
        let first_row = rows.len();
        for i in block.first_row..block.first_row + block.rows {
            if dropped[i] {
                continue;
            }
            let r = table.rows.get(i);
            scratch[..width].copy_from_slice(r.values);
            scratch[width] = force(&v[i], ax);
            scratch[width + 1] = force(&v[i], az);
            if derived {
                scratch[width + 2] = clock[i];
            }
            moved[i] = Some(rows.len());
            rows.push(r.line, blocks.len(), &scratch);
        }
        let n = rows.len() - first_row;
        if n > 0 || dropped.iter().all(|d| !d) {
            let mut cols = block.columns.clone();
            cols.extend(width..width + extra);
            blocks.push(Block {
                columns: cols,
                first_row,
                rows: n,
                ..block.clone()
            });
        } else {
            choices.push(format!(
                "block {}: every row is before the zero's end: the sensor's zero, not data",
                table.blocks[b].number
            ));
        }
    }
    Ok(Table {
        format: table.format,
        delimiter: table.delimiter,
        decimal: table.decimal,
        columns,
        label_column: table.label_column,
        blocks,
        rows,
        first_cells: table
            .first_cells
            .iter()
            .filter_map(|(r, cells)| moved[*r].map(|m| (m, cells.clone())))
            .collect(),
        bad_cells: table
            .bad_cells
            .iter()
            .filter_map(|c| {
                moved[c.row].map(|row| BadCell {
                    row,
                    column: c.column,
                    message: c.message.clone(),
                })
            })
            .collect(),
        bad_counts: {
            let mut b = table.bad_counts.clone();
            b.resize(width + extra, 0);
            b
        },
        problems: table.problems.clone(),
    })
}

/// Names (as [`key`] gives them) of a DAQ export's sample-number column.
const SAMPLE_COLUMNS: [&str; 6] = [
    "sample",
    "samplenumber",
    "sampleno",
    "sample#",
    "scan",
    "scannumber",
];

/// Preamble keys of the sample rate (`Sample rate: 100 Hz`).
const RATE_KEYS: [&str; 5] = [
    "samplerate",
    "samplingrate",
    "scanrate",
    "rate",
    "samplespersecond",
];

/// A rate as a preamble writes it: `100 Hz`, `1 kHz`, `1000 S/s`, `100`.
fn rate_hz(v: &str) -> Option<f64> {
    let v = v.trim();
    let end = v
        .find(|c: char| !(c.is_ascii_digit() || matches!(c, '.' | ',' | '+' | '-' | 'e' | 'E')))
        .unwrap_or(v.len());
    let x: f64 = v[..end].replace(',', ".").parse().ok()?;
    let factor = match v[end..].trim() {
        "" | "Hz" | "S/s" | "samples/s" | "/s" => 1.0,
        "kHz" | "kS/s" => 1e3,
        _ => return None,
    };
    Some(x * factor).filter(|r| r.is_finite() && *r > 0.0)
}

/// The time of every row of a file without a time column: (sample − first sample) / rate,
/// the rate the profile's `sample_rate_hz` or the preamble's; and the choice in words.
fn sample_clock(
    table: &Table,
    sensor: &Sensor,
    mapping: &Mapping,
) -> Result<(Vec<f64>, String), Rejected> {
    let hl = table.header_line();
    let skip = usize::from(table.label_column);
    let sample = table
        .columns
        .iter()
        .enumerate()
        .skip(skip)
        .find(|(_, c)| {
            SAMPLE_COLUMNS.contains(&key(&c.name).as_str())
                || mapping.channel_of(&c.name) == Some(Channel::Index)
        })
        .map(|(i, _)| i);
    let Some(sample) = sample else {
        return Err(DataError::new(
            DataErrorKind::Column,
            "the file has no time column and no sample number (`Sample`) to make one from: \
             map the time (columns=time:NAME)",
        )
        .at(hl, None)
        .field("time")
        .into());
    };
    let preamble = table
        .blocks
        .iter()
        .flat_map(|b| &b.meta)
        .find_map(|(k, v)| {
            RATE_KEYS
                .contains(&key(k).as_str())
                .then(|| (k.clone(), v.clone(), rate_hz(v)))
        });
    let (rate, source) = match (sensor.sample_rate_hz, &preamble) {
        (Some(r), _) => (r, "instrument_profile.sensor.sample_rate_hz".to_string()),
        (None, Some((k, v, Some(r)))) => (*r, format!("the preamble's `{k}: {v}`")),
        (None, Some((k, v, None))) => {
            return Err(DataError::new(
                DataErrorKind::Unit,
                format!(
                    "the preamble's sample rate `{k}: {v}` is not a rate (Hz, kHz, S/s): give \
                     instrument_profile.sensor.sample_rate_hz"
                ),
            )
            .at(hl, None)
            .field("sample_rate_hz")
            .into());
        }
        (None, None) => {
            return Err(DataError::new(
                DataErrorKind::Column,
                "the file has no time column, and neither its preamble (`Sample rate: 100 Hz`) \
                 nor instrument_profile.sensor.sample_rate_hz gives the sample rate to make \
                 one from the sample number",
            )
            .at(hl, None)
            .field("sample_rate_hz")
            .into());
        }
    };
    let mut problems = Problems::default();
    let col = &table.columns[sample];
    for r in table.rows.iter().filter(|r| !r.values[sample].is_finite()) {
        problems.push(
            DataError::new(
                DataErrorKind::Value,
                format!("the sample number {:?} is empty or not a number", col.name),
            )
            .at(r.line, Some(col.field))
            .field(col.name.clone()),
        );
    }
    if let Some(r) = problems.rejected() {
        return Err(r);
    }
    let first = table.rows.get(0).values[sample];
    let t = table
        .rows
        .iter()
        .map(|r| (r.values[sample] - first) / rate)
        .collect();
    let said = format!(
        "time from the sample number: t = ({} - {first}) / {rate} Hz (the rate from {source}); \
         the file has no time column",
        col.name
    );
    Ok((t, said))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_axes_and_their_problems() {
        assert_eq!(axis("-Fy"), Some((1, -1.0)));
        assert_eq!(axis(" fz "), Some((2, 1.0)));
        assert_eq!(axis("Tx"), None);
        let s = Sensor {
            voltage_columns: default_voltages(),
            calibration: Some(vec![vec![1.0; 6]; 5]),
            channels: None,
            amplifier_gain: 0.0,
            excitation_v: Some(-1.0),
            sample_rate_hz: None,
            zero: Zero::Volts(vec![0.0; 6]),
            stage_x: "Fx".into(),
            stage_z: "-fx".into(),
        };
        let paths: Vec<String> = s.problems("p").into_iter().map(|p| p.0).collect();
        assert_eq!(
            paths,
            [
                "p.calibration",
                "p.excitation_v",
                "p.amplifier_gain",
                "p.stage_z"
            ]
        );
        let gains = Sensor {
            calibration: None,
            channels: Some(vec![
                ChannelGain {
                    gain: 0.0,
                    offset: 0.0
                };
                6
            ]),
            amplifier_gain: 1.0,
            excitation_v: None,
            stage_z: "Fz".into(),
            ..s.clone()
        };
        let paths: Vec<String> = gains.problems("p").into_iter().map(|p| p.0).collect();
        assert_eq!(paths[0], "p.channels[0].gain");
        assert_eq!(paths.len(), 6);
        assert_eq!(rate_hz("100 Hz"), Some(100.0));
        assert_eq!(rate_hz("1,5 kHz"), Some(1500.0));
        assert_eq!(rate_hz("fast"), None);
    }
}
