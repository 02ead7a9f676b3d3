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
use super::table::{self, Block, Decimal, Format, Lines, Table};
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
    let mut lines = DecodedLines::new(input)?;
    let table = read(&mut lines, &mapping, opts)?;
    let encoding = lines.encoding();
    drop(lines);
    convert::convert_table(&table, encoding, setup, &mapping, opts)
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
    #[schema(value_type = Vec<Object>)]
    pub blocks: Vec<Block>,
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

/// First rows of each block: the fields as written and the numbers read.
fn first_rows(table: &Table) -> Vec<PreviewRow> {
    let mut out = Vec::new();
    if table.first_cells.is_empty() {
        // The JSON form: the numbers are what is written.
        for (b, block) in table.blocks.iter().enumerate() {
            for i in (block.first_row..block.first_row + block.rows).take(5) {
                if out.len() >= 20 {
                    return out;
                }
                let r = table.rows.get(i);
                out.push(PreviewRow {
                    line: r.line,
                    block: b + 1,
                    cells: r.values.iter().map(|v| format!("{v}")).collect(),
                    values: values(r.values),
                });
            }
        }
        return out;
    }
    for (i, cells) in &table.first_cells {
        let r = table.rows.get(*i);
        out.push(PreviewRow {
            line: r.line,
            block: r.block + 1,
            cells: cells.clone(),
            values: values(r.values),
        });
    }
    out
}

fn values(v: &[f64]) -> Vec<Option<f64>> {
    v.iter().map(|v| v.is_finite().then_some(*v)).collect()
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
    };
    let fail = |mut out: Preview, r: Rejected| {
        (out.problems, out.more_problems) = problems_of(&r);
        out
    };
    let mapping = match mapping(profile, opts) {
        Ok(m) => m,
        Err(r) => return fail(out, r),
    };
    let mut lines = match DecodedLines::new(input) {
        Ok(l) => l,
        Err(e) => return fail(out, e.into()),
    };
    let encoding = lines.encoding();
    out.encoding = Some(encoding);
    let table = match read(&mut lines, &mapping, opts) {
        Ok(t) => t,
        Err(r) => {
            if r.kind() == DataErrorKind::Encoding {
                // Not this encoding after all: the bytes are refused as it.
                out.encoding = None;
            }
            return fail(out, r);
        }
    };
    drop(lines);
    out.format = Some(table.format);
    out.delimiter = table.delimiter.map(String::from);
    out.decimal = table.decimal;
    out.label_column = table.label_column.then(|| table.columns[0].name.clone());
    let mut ignored = Problems::default();
    let ch = convert::assign_channels(&table, &mapping, &mut ignored);
    out.columns = convert::describe_columns(&table, &ch);
    out.blocks = table.blocks.clone();
    out.rows = table.rows.len();
    out.first_rows = first_rows(&table);
    match convert::convert_table(&table, encoding, setup, &mapping, opts) {
        Ok(c) => {
            out.accepted = true;
            out.choices = c.provenance["choices"]
                .as_array()
                .map(|a| {
                    a.iter()
                        .filter_map(|v| v.as_str().map(str::to_string))
                        .collect()
                })
                .unwrap_or_default();
            out.angles = c.angles.into_iter().map(|a| a.meta).collect();
            out
        }
        Err(r) => fail(out, r),
    }
}
