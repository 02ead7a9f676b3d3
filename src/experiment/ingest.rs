//! The one way in for an experiment file, shared by the API's upload and preview and by
//! `shearlab convert`: decode the bytes, read the layout with the job's profile and the
//! upload's mapping, convert; or, for a preview, say how the file was read (encoding,
//! format, separators, blocks, columns and what each was taken for, its first rows) and what
//! the conversion makes of it, problems included.

use std::io::BufRead;

use serde::Serialize;
use utoipa::ToSchema;

use super::columns::{InstrumentProfile, Mapping};
use super::convert::{self, AngleMeta, Converted, Options, Setup};
use super::decode::{DecodedLines, Encoding};
use super::rotational::{self, Rheometer};
use super::table::{self, Decimal, Format, Lines, Table};
use super::{DataError, DataErrorKind, Problems, Rejected};

/// The mapping of an upload: the job's profile under the upload's own.
pub fn mapping(profile: Option<&InstrumentProfile>, opts: &Options) -> Result<Mapping, Rejected> {
    Mapping::new(profile, &opts.columns, opts.force_axes).map_err(|m| {
        DataError::new(DataErrorKind::Column, format!("the mapping: {m}"))
            .field("columns")
            .into()
    })
}

/// Decode, read and convert a file.
pub fn ingest(
    setup: &Setup,
    profile: Option<&InstrumentProfile>,
    bytes: &[u8],
    opts: &Options,
) -> Result<Converted, Rejected> {
    ingest_from(setup, profile, bytes, opts)
}

/// Decode, read and convert a file as it is read from `input`: line by line, each data row
/// into the table of numbers as it comes (the text is never held whole).
pub fn ingest_from(
    setup: &Setup,
    profile: Option<&InstrumentProfile>,
    input: impl BufRead,
    opts: &Options,
) -> Result<Converted, Rejected> {
    let mapping = mapping(profile, opts)?;
    let mut lines = DecodedLines::with_encoding(input, opts.encoding)?;
    let table = read(&mut lines, &mapping, opts)?;
    let (encoding, choice) = (lines.encoding(), lines.choice());
    drop(lines);
    let mut said: Vec<String> = choice.into_iter().collect();
    let table = sensor_forces(table, profile, &mapping, &mut said)?;
    let mut c = convert::convert_table(&table, encoding, setup, &mapping, opts)?;
    if let Some(list) = c.provenance["choices"].as_array_mut() {
        list.splice(0..0, said.into_iter().map(serde_json::Value::from));
    }
    Ok(c)
}

/// A profile's six-axis sensor: the file's voltages to forces ([`super::daq`]).
fn sensor_forces(
    table: Table,
    profile: Option<&InstrumentProfile>,
    mapping: &Mapping,
    choices: &mut Vec<String>,
) -> Result<Table, Rejected> {
    match profile.and_then(|p| p.sensor.as_ref()) {
        Some(sensor) => super::daq::forces(&table, sensor, mapping, choices),
        None => Ok(table),
    }
}

fn read(lines: &mut dyn Lines, mapping: &Mapping, opts: &Options) -> Result<Table, Rejected> {
    let channel_of = |c: &str| mapping.channel_of(c);
    table::read(lines, opts.decimal, &channel_of, convert::MAX_ROWS)
}

/// One problem as the preview shows it.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PreviewProblem {
    /// `syntax`, `column`, `unit`, `value`, `order`, `ambiguous`, `protocol`, ...
    pub kind: &'static str,
    pub line: Option<usize>,
    pub column: Option<usize>,
    pub field: Option<String>,
    pub message: String,
}

/// A column of a block as the file has it and as it was taken.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PreviewColumn {
    /// As written (without its unit).
    pub name: String,
    /// As written, without brackets; null: the file gives none.
    pub unit: Option<String>,
    /// The vendor's meaning row under it (RheoCompass), if any.
    pub meaning: Option<String>,
    /// Field on the line, 1-based.
    pub field: usize,
    /// `label` (not data), `channel` (a channel by its name or the mapping) or `raw`.
    pub role: &'static str,
    pub channel: Option<&'static str>,
}

/// A first row of a block: its fields as written, the numbers read (null: empty, text, or
/// the label column).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PreviewBlockRow {
    pub line: usize,
    pub fields: Vec<String>,
    pub values: Vec<Option<f64>>,
}

/// A block (step, test, interval, action) of the file: its own table.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PreviewBlock {
    /// 1-based, in the file.
    pub number: usize,
    /// The step, test, interval or action as the file writes it.
    pub name: Option<String>,
    /// Its first line (the header row; a block a step column starts: its first row).
    pub line: usize,
    pub units_line: Option<usize>,
    pub rows: usize,
    /// Metadata lines before its header, as (key, value).
    #[schema(value_type = Vec<Vec<String>>)]
    pub meta: Vec<(String, String)>,
    pub columns: Vec<PreviewColumn>,
    /// Its first rows (at most 5).
    pub first_rows: Vec<PreviewBlockRow>,
    /// The conversion reads it.
    pub used: bool,
    /// What the conversion makes of it, in words.
    pub conversion: String,
}

/// A first row as the file has it and as it was read.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PreviewRow {
    pub line: usize,
    /// 1-based.
    pub block: usize,
    /// The fields as written.
    pub cells: Vec<String>,
    /// The numbers read from them (null: not a number, or the label column).
    pub values: Vec<Option<f64>>,
}

/// How a file was read, and what the conversion makes of it.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Preview {
    /// The upload would be accepted as it is.
    pub accepted: bool,
    pub encoding: Option<Encoding>,
    pub format: Option<Format>,
    pub delimiter: Option<String>,
    pub decimal: Option<Decimal>,
    /// The header cell of the label column, when the rows have one.
    pub label_column: Option<String>,
    /// Each column: name, unit (and where it was written), field, role (channel, raw,
    /// label), channel and where that came from, factor to SI, cells that are not numbers.
    #[schema(value_type = Vec<Object>)]
    pub columns: Vec<serde_json::Value>,
    /// Every block with its name, columns, units and first rows, and what the conversion
    /// makes of it.
    pub blocks: Vec<PreviewBlock>,
    pub rows: usize,
    /// The first rows of each block (at most 5 each, 20 in all).
    pub first_rows: Vec<PreviewRow>,
    /// What the conversion derived per angle (when accepted).
    #[schema(value_type = Vec<Object>)]
    pub angles: Vec<AngleMeta>,
    /// Every choice made (which column is which channel, which block is the preshear, the
    /// rotation time).
    pub choices: Vec<String>,
    pub problems: Vec<PreviewProblem>,
    /// Problems beyond those listed.
    pub more_problems: usize,
    /// The file's force (or stress, rate, viscosity, torque) channels against its time, for a
    /// plot before storing; null when the file has no time channel or none of those.
    pub series: Option<PreviewSeries>,
}

/// Most rows of a preview's channel series (a longer file is thinned to every k-th row).
pub const PREVIEW_SERIES_ROWS: usize = 2000;

/// A file's channels against time as read, in SI units, evenly thinned to at most
/// [`PREVIEW_SERIES_ROWS`] rows (the last row always kept).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PreviewSeries {
    /// Rows of the file with a time.
    pub rows: usize,
    /// Every `every`-th of them is here.
    pub every: usize,
    /// Time, s, on the file's clock (a step clock restarts at each block).
    pub time_s: Vec<f64>,
    /// The block (1-based, as in `blocks`) of each row.
    pub block: Vec<usize>,
    pub channels: Vec<PreviewChannelSeries>,
}

/// One channel of [`PreviewSeries`].
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PreviewChannelSeries {
    /// `F_parallel`, `F_perp`, `Fx`, `Fz`, `shear_stress`, `shear_rate`, `viscosity`, `torque`.
    pub channel: &'static str,
    /// The column's name as written.
    pub column: String,
    /// SI unit of the values: `N`, `Pa`, `1/s`, `Pa·s`, `N·m`.
    pub unit: &'static str,
    /// Null: the cell is empty or not a number.
    pub values: Vec<Option<f64>>,
}

/// The channels a preview plots, with their SI units.
fn plotted_unit(ch: convert::Assigned) -> Option<&'static str> {
    use super::columns::Channel as C;
    Some(match ch.channel {
        C::FParallel | C::FPerp | C::Fx | C::Fz => "N",
        C::ShearStress => "Pa",
        C::ShearRate => "1/s",
        C::Viscosity => "Pa·s",
        C::Torque => "N·m",
        _ => return None,
    })
}

/// The channels of `table` against its time channel (see [`PreviewSeries`]).
fn preview_series(table: &Table, ch: &convert::Channels) -> Option<PreviewSeries> {
    use super::columns::Channel as C;
    let time = ch.get(C::Time)?;
    let plotted: Vec<(convert::Assigned, &'static str)> = ch
        .list
        .iter()
        .filter_map(|a| plotted_unit(*a).map(|u| (*a, u)))
        .collect();
    if plotted.is_empty() {
        return None;
    }
    let timed: Vec<usize> = (0..table.rows.len())
        .filter(|&i| table.rows.get(i).values[time.column].is_finite())
        .collect();
    let every = timed.len().div_ceil(PREVIEW_SERIES_ROWS).max(1);
    let kept: Vec<usize> = timed
        .iter()
        .enumerate()
        .filter(|(k, _)| k % every == 0 || k + 1 == timed.len())
        .map(|(_, i)| *i)
        .collect();
    let number = |b: usize| table.blocks.get(b).map_or(b + 1, |x| x.number);
    Some(PreviewSeries {
        rows: timed.len(),
        every,
        time_s: kept
            .iter()
            .map(|&i| table.rows.get(i).values[time.column] * time.factor)
            .collect(),
        block: kept
            .iter()
            .map(|&i| number(table.rows.get(i).block))
            .collect(),
        channels: plotted
            .into_iter()
            .map(|(a, unit)| PreviewChannelSeries {
                channel: a.channel.label(),
                column: table.columns[a.column].name.clone(),
                unit,
                values: kept
                    .iter()
                    .map(|&i| {
                        let v = table.rows.get(i).values[a.column] * a.factor;
                        v.is_finite().then_some(v)
                    })
                    .collect(),
            })
            .collect(),
    })
}

fn problems_of(r: &Rejected) -> (Vec<PreviewProblem>, usize) {
    (
        r.errors
            .iter()
            .map(|e| PreviewProblem {
                kind: e.kind.as_str(),
                line: e.line,
                column: e.column,
                field: e.field.clone(),
                message: e.to_string(),
            })
            .collect(),
        r.omitted,
    )
}

/// First rows of each block: the fields as written and the numbers read, at most
/// [`LEGACY_FIRST_ROWS`] in all.
fn first_rows(table: &Table) -> Vec<PreviewRow> {
    let mut out = Vec::new();
    for (b, block) in table.blocks.iter().enumerate() {
        for r in block_rows(table, b) {
            if out.len() >= LEGACY_FIRST_ROWS {
                return out;
            }
            out.push(PreviewRow {
                line: r.line,
                block: block.number,
                cells: r.fields,
                values: r.values,
            });
        }
    }
    out
}

/// First rows of all blocks in the answer's `first_rows`.
const LEGACY_FIRST_ROWS: usize = 20;

/// The first rows of block `b` (at most 5), values in the block's field order.
fn block_rows(table: &Table, b: usize) -> Vec<PreviewBlockRow> {
    let block = &table.blocks[b];
    let range = block.first_row..block.first_row + block.rows;
    let at = |i: usize| {
        let r = table.rows.get(i);
        let v: Vec<Option<f64>> = block
            .columns
            .iter()
            .enumerate()
            .map(|(k, &c)| {
                let x = r.values[c];
                (x.is_finite() && !(block.label && k == 0)).then_some(x)
            })
            .collect();
        (r.line, v)
    };
    if table.first_cells.is_empty() {
        // The JSON form: the numbers are what is written.
        return range
            .take(5)
            .map(|i| {
                let (line, values) = at(i);
                let fields = values
                    .iter()
                    .map(|v| v.map_or(String::new(), |x| format!("{x}")))
                    .collect();
                PreviewBlockRow {
                    line,
                    fields,
                    values,
                }
            })
            .collect();
    }
    table
        .first_cells
        .iter()
        .filter(|(i, _)| range.contains(i))
        .map(|(i, cells)| {
            let (line, values) = at(*i);
            PreviewBlockRow {
                line,
                fields: cells.clone(),
                values,
            }
        })
        .collect()
}

/// Every block as the preview shows it, judged for the conversion.
fn blocks(table: &Table, mapping: &Mapping, setup: &Setup, opts: &Options) -> Vec<PreviewBlock> {
    let judged = match setup.rheometer {
        Rheometer::Cross => super::blocks::judge(table, mapping),
        Rheometer::Rotational { .. } => rotational::judge_file(table, mapping, setup, opts),
    };
    table
        .blocks
        .iter()
        .zip(judged)
        .enumerate()
        .map(|(b, (block, j))| PreviewBlock {
            number: block.number,
            name: block.name.clone(),
            line: block.line,
            units_line: block.units_line,
            rows: block.rows,
            meta: block.meta.clone(),
            columns: block
                .columns
                .iter()
                .enumerate()
                .map(|(k, &c)| {
                    let col = &table.columns[c];
                    let label = block.label && k == 0;
                    let channel = (!label)
                        .then(|| mapping.channel_of(&col.name))
                        .flatten()
                        .filter(|ch| {
                            setup.rheometer.reads(*ch) || mapping.columns.0.contains_key(ch)
                        })
                        .map(|ch| ch.label());
                    PreviewColumn {
                        name: col.name.clone(),
                        unit: (!col.unit.is_empty()).then(|| col.unit.clone()),
                        meaning: col.meaning.clone(),
                        field: k + 1,
                        role: if label {
                            "label"
                        } else if channel.is_some() {
                            "channel"
                        } else {
                            "raw"
                        },
                        channel,
                    }
                })
                .collect(),
            first_rows: block_rows(table, b),
            used: j.used,
            conversion: j.words,
        })
        .collect()
}

/// Read and convert a file without storing anything, and say how it went.
pub fn preview(
    setup: &Setup,
    profile: Option<&InstrumentProfile>,
    bytes: &[u8],
    opts: &Options,
) -> Preview {
    preview_from(setup, profile, bytes, opts)
}

/// [`preview`] of a file read from `input`, line by line.
pub fn preview_from(
    setup: &Setup,
    profile: Option<&InstrumentProfile>,
    input: impl BufRead,
    opts: &Options,
) -> Preview {
    let mut out = Preview {
        accepted: false,
        encoding: None,
        format: None,
        delimiter: None,
        decimal: None,
        label_column: None,
        columns: Vec::new(),
        blocks: Vec::new(),
        rows: 0,
        first_rows: Vec::new(),
        angles: Vec::new(),
        choices: Vec::new(),
        problems: Vec::new(),
        more_problems: 0,
        series: None,
    };
    let fail = |mut out: Preview, r: Rejected| {
        (out.problems, out.more_problems) = problems_of(&r);
        out
    };
    let mapping = match mapping(profile, opts) {
        Ok(m) => m,
        Err(r) => return fail(out, r),
    };
    let mut lines = match DecodedLines::with_encoding(input, opts.encoding) {
        Ok(l) => l,
        Err(e) => return fail(out, e.into()),
    };
    let read = read(&mut lines, &mapping, opts);
    let (encoding, choice) = (lines.encoding(), lines.choice());
    drop(lines);
    out.encoding = Some(encoding);
    out.choices.extend(choice);
    let table = match read {
        Ok(t) => t,
        Err(r) => {
            if r.kind() == DataErrorKind::Encoding {
                // Not this encoding after all: the bytes are refused as it.
                out.encoding = None;
            }
            return fail(out, r);
        }
    };
    let table = match sensor_forces(table, profile, &mapping, &mut out.choices) {
        Ok(t) => t,
        Err(r) => return fail(out, r),
    };
    out.format = Some(table.format);
    out.delimiter = table.delimiter.map(String::from);
    out.decimal = table.decimal;
    out.label_column = table.label_column.then(|| table.columns[0].name.clone());
    let mut ignored = Problems::default();
    let ch = convert::assign_channels(&table, &mapping, setup.rheometer, &mut ignored);
    out.columns = convert::describe_columns(&table, &ch);
    out.series = preview_series(&table, &ch);
    out.blocks = blocks(&table, &mapping, setup, opts);
    out.rows = table.rows.len();
    out.first_rows = first_rows(&table);
    match convert::convert_table(&table, encoding, setup, &mapping, opts) {
        Ok(c) => {
            out.accepted = true;
            out.choices.extend(
                c.provenance["choices"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(|v| v.as_str().map(str::to_string)),
            );
            out.angles = c.angles.into_iter().map(|a| a.meta).collect();
            out
        }
        Err(r) => fail(out, r),
    }
}
