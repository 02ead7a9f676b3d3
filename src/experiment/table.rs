//! The input layouts, read into one [`Table`] of numbers with the column names and units as
//! the file gives them (docs/experiments-files.md has examples of each):
//!
//! 1. Delimited text (`,`, `;` or tab; a `;` or tab file may use a decimal comma): a header
//!    row, then a units row or units in the header cells (`Time [s]`, `F_parallel (mN)`),
//!    then data rows. Lines before a header are the block's metadata (`key<TAB>value` or
//!    `key: value`). Instrument exports put a label or nothing in the first field of every
//!    row (`Interval data:<TAB>Point No.<TAB>Time...`, `<TAB>1<TAB>0,0000...`): that field
//!    is a label column, kept out of the data.
//! 2. Several blocks (intervals) per file: a block ends at a blank line, at a line whose
//!    label field is filled, at a `[step]`-like section line (TA TRIOS text exports: the
//!    line after it names the step) or at a new header row. Blocks must have the same
//!    columns; a block's metadata may give its angle (`theta_deg`).
//! 3. This service's JSON export form: `{"columns": [{"name", "unit"}], "rows": [[...]]}`
//!    (other top-level keys are kept as metadata).
//!
//! The header row is the first row naming a time column (by alias or by the caller's
//! mapping). A cell that is not a number is kept as a problem of its column ([`BadCell`]):
//! whether that refuses the file depends on whether the column is used. The decimal
//! separator is detected from the number-shaped cells: `.` or `,` (never both, never
//! `1,234`-like numbers only: those could be thousands); when the file cannot tell, the
//! caller must say (`decimal`). Every problem found is reported, with its line and field.

use serde::{Deserialize, Serialize};

use super::columns::Channel;
use super::layout::{Reader, State};
use super::{DataError, DataErrorKind, Rejected};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    Csv,
    InstrumentText,
    Json,
    /// TA TRIOS's JSON export ([`super::trios_json`]).
    TriosJson,
    /// RheoML, the XML exchange layout TRIOS writes ([`super::rheoml`]).
    Rheoml,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Decimal {
    Point,
    Comma,
}

impl Decimal {
    pub fn parse(s: &str) -> Option<Option<Decimal>> {
        match s {
            "auto" => Some(None),
            "point" => Some(Some(Decimal::Point)),
            "comma" => Some(Some(Decimal::Comma)),
            _ => None,
        }
    }
}

/// Where a column's unit was written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum UnitSource {
    UnitsRow,
    HeaderCell,
    Json,
    /// An XML attribute (RheoML's `unit`).
    Attribute,
    /// Nowhere (a mapping may give it).
    None,
}

/// A column as the file names it. A table's columns are those of all its blocks: a column
/// is one name and unit (the n-th of that name in its block); a block that lacks it has
/// NaN there.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Column {
    pub name: String,
    /// As written, without brackets; empty: none given.
    pub unit: String,
    /// Field number on the line, 1-based (in the first block that has the column).
    pub field: usize,
    pub unit_from: UnitSource,
    /// The vendor's "meaning" row under the name (RheoCompass: `Constant component`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub meaning: Option<String>,
}

/// A block (interval, step, action) of the file: its own table. Its metadata (lines before
/// its header), its columns and its rows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Block {
    /// 1-based, in the file (a conversion may use some blocks only).
    pub number: usize,
    /// The step, test, interval or action as the file writes it.
    pub name: Option<String>,
    /// Line of its header row (of its first row for a block that a step column starts).
    pub line: usize,
    /// Line of its units row, if it has one.
    pub units_line: Option<usize>,
    pub meta: Vec<(String, String)>,
    /// The table's column of each field of the block, in field order.
    #[serde(skip)]
    pub columns: Vec<usize>,
    /// The first field is a label column (empty, `Data point`, ...), not data.
    #[serde(skip)]
    pub label: bool,
    /// Its rows are `rows[first_row..first_row + rows]` of the table.
    pub first_row: usize,
    pub rows: usize,
}

/// The data rows of a table, compact: one flat array of values (row after row, one per
/// column), the line and the block of each row. 8 bytes a value and 12 a row, instead of a
/// heap vector per row: a 2e6-row file of three columns takes 72 MB.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Rows {
    width: usize,
    values: Vec<f64>,
    lines: Vec<u64>,
    blocks: Vec<u32>,
}

/// One row: its line, its block (0-based) and its values (one per column; NaN where the
/// cell is not a number, see [`Table::bad_cells`], and in the label column).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row<'a> {
    pub line: usize,
    pub block: usize,
    pub values: &'a [f64],
}

impl Rows {
    pub fn new(width: usize) -> Rows {
        Rows {
            width,
            ..Rows::default()
        }
    }

    pub fn len(&self) -> usize {
        self.lines.len()
    }

    /// Values per row.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Rows of `width` values: the new ones NaN (a block with new columns came).
    pub fn widen(&mut self, width: usize) {
        if width == self.width {
            return;
        }
        let old = std::mem::take(&mut self.values);
        self.values = Vec::with_capacity(self.lines.len() * width);
        for row in old.chunks(self.width.max(1)).take(self.lines.len()) {
            self.values.extend_from_slice(row);
            self.values
                .extend(std::iter::repeat_n(f64::NAN, width - self.width));
        }
        self.width = width;
    }

    pub fn is_empty(&self) -> bool {
        self.lines.is_empty()
    }

    /// Append a row of `width` values.
    pub fn push(&mut self, line: usize, block: usize, values: &[f64]) {
        debug_assert_eq!(values.len(), self.width);
        self.values.extend_from_slice(values);
        self.lines.push(line as u64);
        self.blocks.push(block as u32);
    }

    pub fn get(&self, i: usize) -> Row<'_> {
        Row {
            line: self.lines[i] as usize,
            block: self.blocks[i] as usize,
            values: &self.values[i * self.width..(i + 1) * self.width],
        }
    }

    /// Rows `range` as a slice.
    pub fn slice(&self, range: std::ops::Range<usize>) -> RowSlice<'_> {
        RowSlice {
            rows: self,
            start: range.start,
            end: range.end,
        }
    }

    pub fn all(&self) -> RowSlice<'_> {
        self.slice(0..self.len())
    }

    pub fn iter(&self) -> impl Iterator<Item = Row<'_>> + '_ {
        (0..self.len()).map(|i| self.get(i))
    }
}

/// Consecutive rows of a [`Rows`].
#[derive(Debug, Clone, Copy)]
pub struct RowSlice<'a> {
    rows: &'a Rows,
    start: usize,
    end: usize,
}

impl<'a> RowSlice<'a> {
    pub fn len(&self) -> usize {
        self.end - self.start
    }

    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }

    /// Row `i` of the slice.
    pub fn get(&self, i: usize) -> Row<'a> {
        self.rows.get(self.start + i)
    }

    pub fn first(&self) -> Option<Row<'a>> {
        (!self.is_empty()).then(|| self.get(0))
    }

    pub fn last(&self) -> Option<Row<'a>> {
        (!self.is_empty()).then(|| self.get(self.len() - 1))
    }

    pub fn iter(&self) -> impl Iterator<Item = Row<'a>> + 'a {
        let rows = self.rows;
        (self.start..self.end).map(move |i| rows.get(i))
    }

    /// Rows `range` of this slice.
    pub fn sub(&self, range: std::ops::Range<usize>) -> RowSlice<'a> {
        RowSlice {
            rows: self.rows,
            start: self.start + range.start,
            end: self.start + range.end,
        }
    }

    pub fn split_at(&self, k: usize) -> (RowSlice<'a>, RowSlice<'a>) {
        (self.sub(0..k), self.sub(k..self.len()))
    }

    /// The first row (index in the slice) for which `pred` is false; `pred` must be true
    /// on a prefix and false after, as for slices.
    pub fn partition_point(&self, pred: impl Fn(Row<'a>) -> bool) -> usize {
        let (mut lo, mut hi) = (0, self.len());
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            if pred(self.get(mid)) {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        lo
    }
}

/// A cell that is not a finite number.
#[derive(Debug, Clone, PartialEq)]
pub struct BadCell {
    /// Index into [`Table::rows`] and [`Table::columns`].
    pub row: usize,
    pub column: usize,
    pub message: String,
}

/// Bad cells kept per column (the rest are counted).
pub(super) const BAD_CELLS_PER_COLUMN: usize = super::MAX_PROBLEMS;

/// Count a cell that is not a number in its column, keeping the first
/// [`BAD_CELLS_PER_COLUMN`] of each column.
pub(super) fn push_bad(
    counts: &mut [usize],
    cells: &mut Vec<BadCell>,
    row: usize,
    column: usize,
    message: String,
) {
    counts[column] += 1;
    if counts[column] <= BAD_CELLS_PER_COLUMN {
        cells.push(BadCell {
            row,
            column,
            message,
        });
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub format: Format,
    pub delimiter: Option<char>,
    /// The decimal separator used (`None`: the numbers have no fractional part).
    pub decimal: Option<Decimal>,
    pub columns: Vec<Column>,
    /// The first field is a label column (its header cell is `columns[0].name`).
    pub label_column: bool,
    pub blocks: Vec<Block>,
    pub rows: Rows,
    /// The first data rows of each block (at most 5 each, [`MAX_FIRST_CELLS`] in all) as
    /// written: (row, the fields trimmed), for the preview.
    pub first_cells: Vec<(usize, Vec<String>)>,
    /// Cells that are not numbers, at most [`BAD_CELLS_PER_COLUMN`] per column.
    pub bad_cells: Vec<BadCell>,
    /// Bad cells per column, all of them.
    pub bad_counts: Vec<usize>,
    /// Problems of the layout that still let the rest be read (rows of the wrong length, a
    /// data row outside a block, the decimal separator): the conversion reports them with
    /// its own.
    pub problems: Vec<DataError>,
}

/// First rows kept as written, all blocks together.
pub const MAX_FIRST_CELLS: usize = 500;

impl Table {
    /// The line of the first header row.
    pub fn header_line(&self) -> usize {
        self.blocks.first().map_or(1, |b| b.line)
    }

    /// The line of the units (the units row, else the header).
    pub fn units_line(&self, column: usize) -> usize {
        let h = self.header_line();
        match self.columns.get(column).map(|c| c.unit_from) {
            Some(UnitSource::UnitsRow) => self
                .blocks
                .first()
                .and_then(|b| b.units_line)
                .unwrap_or(h + 1),
            _ => h,
        }
    }

    /// The same rows in other blocks, which partition the rows in order (a block read as
    /// several steps, [`super::rotational::split_steps`]).
    pub fn regrouped(&self, blocks: Vec<Block>) -> Table {
        let mut rows = Rows::new(self.rows.width());
        for (k, b) in blocks.iter().enumerate() {
            for i in b.first_row..b.first_row + b.rows {
                let r = self.rows.get(i);
                rows.push(r.line, k, r.values);
            }
        }
        Table {
            format: self.format,
            delimiter: self.delimiter,
            decimal: self.decimal,
            columns: self.columns.clone(),
            label_column: self.label_column,
            blocks,
            rows,
            first_cells: self.first_cells.clone(),
            bad_cells: self.bad_cells.clone(),
            bad_counts: self.bad_counts.clone(),
            problems: self.problems.clone(),
        }
    }

    /// The table of some of its blocks only (indices, in order), with their columns alone:
    /// what a conversion reads when the other blocks are not of its kind.
    pub fn subset(&self, keep: &[usize]) -> Table {
        let mut columns: Vec<Column> = Vec::new();
        let mut map: Vec<Option<usize>> = vec![None; self.columns.len()];
        for &b in keep {
            for &c in &self.blocks[b].columns {
                if map[c].is_none() {
                    map[c] = Some(columns.len());
                    columns.push(self.columns[c].clone());
                }
            }
        }
        let width = columns.len();
        let mut out = Table {
            format: self.format,
            delimiter: self.delimiter,
            decimal: self.decimal,
            label_column: keep.first().is_some_and(|&b| {
                self.blocks[b].label && map[self.blocks[b].columns[0]] == Some(0)
            }),
            columns,
            blocks: Vec::with_capacity(keep.len()),
            rows: Rows::new(width),
            first_cells: Vec::new(),
            bad_cells: Vec::new(),
            bad_counts: vec![0; width],
            problems: self.problems.clone(),
        };
        let mut scratch = vec![f64::NAN; width];
        for (k, &b) in keep.iter().enumerate() {
            let block = &self.blocks[b];
            let first_row = out.rows.len();
            let data: Vec<usize> = block
                .columns
                .iter()
                .skip(usize::from(block.label))
                .filter_map(|&c| map[c])
                .collect();
            for i in block.first_row..block.first_row + block.rows {
                let r = self.rows.get(i);
                scratch.fill(f64::NAN);
                for (c, m) in map.iter().enumerate() {
                    if let Some(m) = m {
                        scratch[*m] = r.values[c];
                    }
                }
                for &c in &data {
                    if scratch[c].is_nan() {
                        out.bad_counts[c] += 1;
                    }
                }
                out.rows.push(r.line, k, &scratch);
            }
            let moved = |row: usize| first_row + row - block.first_row;
            let inside =
                |row: usize| (block.first_row..block.first_row + block.rows).contains(&row);
            out.first_cells.extend(
                self.first_cells
                    .iter()
                    .filter(|(row, _)| inside(*row))
                    .map(|(row, cells)| (moved(*row), cells.clone())),
            );
            out.bad_cells.extend(
                self.bad_cells
                    .iter()
                    .filter(|c| inside(c.row))
                    .filter_map(|c| {
                        map[c.column].map(|column| BadCell {
                            row: moved(c.row),
                            column,
                            message: c.message.clone(),
                        })
                    }),
            );
            out.blocks.push(Block {
                columns: block.columns.iter().filter_map(|&c| map[c]).collect(),
                first_row,
                ..block.clone()
            });
        }
        out
    }
}

/// What each header cell is: the caller's mapping and the aliases (identifies the header row
/// and keeps channel columns out of the label column).
pub type ChannelOf<'a> = &'a dyn Fn(&str) -> Option<Channel>;

/// A source of lines as `str::split('\n')` gives them (without the `\n`; after a last `\n`,
/// one more, empty line), decoded as they are read ([`super::decode::DecodedLines`]).
pub trait Lines {
    /// The next line into `buf` (cleared first); `Ok(false)` at the end of the file.
    fn next_line(&mut self, buf: &mut String) -> Result<bool, DataError>;
}

/// The lines of a text in memory.
pub struct TextLines<'a> {
    rest: Option<&'a str>,
}

impl<'a> TextLines<'a> {
    pub fn new(text: &'a str) -> TextLines<'a> {
        TextLines { rest: Some(text) }
    }
}

impl Lines for TextLines<'_> {
    fn next_line(&mut self, buf: &mut String) -> Result<bool, DataError> {
        buf.clear();
        let Some(rest) = self.rest else {
            return Ok(false);
        };
        match rest.split_once('\n') {
            Some((l, r)) => {
                buf.push_str(l);
                self.rest = Some(r);
            }
            None => {
                buf.push_str(rest);
                self.rest = None;
            }
        }
        Ok(true)
    }
}

/// Read `text` (already decoded). `decimal`: the caller's word, `None` to detect.
pub fn parse(
    text: &str,
    decimal: Option<Decimal>,
    channel_of: ChannelOf<'_>,
    max_rows: usize,
) -> Result<Table, Rejected> {
    read(&mut TextLines::new(text), decimal, channel_of, max_rows)
}

/// Read a file line by line: each line is looked at once and dropped, each data row goes
/// into the table as numbers as it comes (the decimal separator is decided at the end from
/// what every cell showed, see [`DecimalScan`]), so memory is the table of numbers, not the
/// text. The JSON export form is read as a stream of rows too, by `json_form`, from the
/// file's text.
pub fn read(
    lines: &mut dyn Lines,
    decimal: Option<Decimal>,
    channel_of: ChannelOf<'_>,
    max_rows: usize,
) -> Result<Table, Rejected> {
    let mut buf = String::new();
    let mut line = 0;
    loop {
        if !lines.next_line(&mut buf)? {
            return Err(DataError::new(DataErrorKind::Empty, "the file is empty").into());
        }
        line += 1;
        if !buf.trim().is_empty() {
            break;
        }
    }
    let structured = buf.trim_start().starts_with('{') || buf.trim_start().starts_with('<');
    if structured {
        // One document, read whole; blank lines before it keep its line numbers.
        let mut text = "\n".repeat(line - 1);
        text.push_str(&buf);
        while lines.next_line(&mut buf)? {
            text.push('\n');
            text.push_str(&buf);
        }
        if text.trim_start().starts_with('{') {
            // TRIOS's JSON export, read whole (its steps' tables are small); the service's
            // own form as a stream of rows.
            if super::trios_json::is_trios(&text) {
                return super::trios_json::read(&text, max_rows);
            }
            return super::json_form::read(&text, max_rows);
        }
        if super::rheoml::is_rheoml(&text) {
            return super::rheoml::read(&text, max_rows);
        }
        return Err(markup(&text, line).into());
    }
    let mut reader = Reader::new(channel_of, max_rows);
    let mut state = State::Seeking;
    loop {
        let l = buf.strip_suffix('\r').unwrap_or(&buf);
        state = reader.line(state, line, l)?;
        if reader.meta_lines > MAX_META_LINES || reader.meta_bytes > MAX_META_BYTES {
            let at = reader.meta_over_at.unwrap_or(line);
            return Err(too_much_metadata(reader.meta_lines, reader.meta_bytes, Some(at)).into());
        }
        if !lines.next_line(&mut buf)? {
            break;
        }
        line += 1;
    }
    if let State::Candidate(c) = state {
        reader.end_candidate(*c);
    }
    reader.finish(decimal)
}

/// An XML document (its first line, `line`, opens with `<`) that is not RheoML: no table
/// this reader knows. What it is, from its first 64 kB: a RheoCompass table-window layout
/// holds no values.
fn markup(text: &str, line: usize) -> DataError {
    let mut end = text.len().min(1 << 16);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let head = &text[..end];
    let what = if head.contains("Rheo.Repository") && head.contains("TableWindow") {
        "an Anton Paar RheoCompass XML export of a table window's layout (its columns, \
         fonts and printer settings): it holds no measured values; export the data from \
         RheoCompass as text (tab-separated .csv or .txt)"
    } else if head.contains("Rheo.Repository") || head.contains("<Export") {
        "an Anton Paar RheoCompass XML export: it is read only as text exports \
         (tab-separated .csv or .txt)"
    } else {
        "an XML document that is not RheoML (no RheoML_Dataset root): its data are read \
         only from RheoML, a delimited text export (CSV, tab- or semicolon-separated) or a \
         JSON export"
    };
    DataError::new(DataErrorKind::Syntax, format!("no table: {what}"))
        .at(line, Some(1))
        .field("file")
}

/// The fields of a line: split at `d`, except inside a quoted field (`"a, b"`, `""` for a
/// quote). A `"` that does not close before a separator is a character like any other
/// (RheoWin writes one in a header cell).
pub(super) fn split_fields(l: &str, d: char) -> Vec<&str> {
    if !l.contains('"') {
        return l.split(d).collect();
    }
    let mut out = Vec::new();
    let mut start = 0;
    let bytes = l.as_bytes();
    while start <= l.len() {
        let rest = &l[start..];
        let lead = rest.len() - rest.trim_start_matches([' ']).len();
        if rest[lead..].starts_with('"') {
            // The closing quote: a `"` not doubled, followed by a separator or the end.
            let mut i = start + lead + 1;
            let mut close = None;
            while i < l.len() {
                if bytes[i] == b'"' {
                    if bytes.get(i + 1) == Some(&b'"') {
                        i += 2;
                        continue;
                    }
                    let after = l[i + 1..].trim_start_matches(' ');
                    if after.is_empty() || after.starts_with(d) {
                        close = Some(l.len() - after.len());
                        break;
                    }
                }
                i += 1;
            }
            if let Some(end) = close {
                out.push(&l[start..end]);
                start = end + d.len_utf8();
                if end == l.len() {
                    break;
                }
                continue;
            }
        }
        match rest.find(d) {
            Some(k) => {
                out.push(&rest[..k]);
                start += k + d.len_utf8();
            }
            None => {
                out.push(rest);
                break;
            }
        }
    }
    out
}

pub(super) fn strip_cell(s: &str) -> &str {
    let s = s.trim();
    s.strip_prefix('"')
        .and_then(|t| t.strip_suffix('"'))
        .unwrap_or(s)
        .trim()
}

/// A unit cell: `mN`, `[mN]`, `(mN)`.
pub(super) fn strip_unit(s: &str) -> String {
    let s = strip_cell(s);
    let inner = s
        .strip_prefix('[')
        .and_then(|t| t.strip_suffix(']'))
        .or_else(|| s.strip_prefix('(').and_then(|t| t.strip_suffix(')')))
        .unwrap_or(s);
    inner.trim().to_string()
}

/// Could this cell be a number with either decimal separator (`-1,5e3`, `0.25`, `12`)?
pub(super) fn number_shaped(c: &str) -> bool {
    let s = c.trim_start_matches(['+', '-']);
    let (mantissa, exp) = match s.find(['e', 'E']) {
        Some(i) => (&s[..i], Some(&s[i + 1..])),
        None => (s, None),
    };
    let mut seps = 0;
    let mut digits = 0;
    for b in mantissa.bytes() {
        match b {
            b'0'..=b'9' => digits += 1,
            b'.' | b',' => seps += 1,
            _ => return false,
        }
    }
    let exp_ok = exp.is_none_or(|e| {
        let e = e.trim_start_matches(['+', '-']);
        !e.is_empty() && e.bytes().all(|b| b.is_ascii_digit())
    });
    digits > 0 && seps <= 1 && exp_ok
}

/// A `[step]`-like section line: one cell in brackets.
pub(super) fn section(l: &str) -> Option<&str> {
    let t = l.trim();
    (!t.contains('\t'))
        .then(|| t.strip_prefix('[').and_then(|t| t.strip_suffix(']')))
        .flatten()
}

/// Columns a file may have: every column not mapped to a channel is kept as a raw channel
/// of its points, and the store keeps at most this many (`store::blocks`).
pub const MAX_COLUMNS: usize = u16::MAX as usize;

/// Bytes of a column's name, at most (the store's bound on a raw channel's name).
pub const MAX_COLUMN_NAME_BYTES: usize = 4096;

/// A header (at `line`) past [`MAX_COLUMNS`] or with a name past [`MAX_COLUMN_NAME_BYTES`]:
/// refused when the header is read, before any row is converted.
pub(super) fn check_header(line: usize, cells: &[String]) -> Result<(), DataError> {
    if cells.len() > MAX_COLUMNS {
        return Err(DataError::new(
            DataErrorKind::Column,
            format!(
                "the header has {} columns, more than the {MAX_COLUMNS} a file may have",
                cells.len()
            ),
        )
        .at(line, Some(MAX_COLUMNS + 1))
        .field("columns"));
    }
    if let Some((i, cell)) = cells
        .iter()
        .enumerate()
        .find(|(_, c)| c.len() > MAX_COLUMN_NAME_BYTES)
    {
        return Err(DataError::new(
            DataErrorKind::Column,
            format!(
                "column {}'s name {} is {} bytes long, more than the {MAX_COLUMN_NAME_BYTES} \
                 a column's name may have",
                i + 1,
                crate::text::quote(cell),
                cell.len()
            ),
        )
        .at(line, Some(i + 1))
        .field(format!("column {}", i + 1)));
    }
    Ok(())
}

/// Metadata lines (lines before a header: `key<TAB>value`, sections, step names, blank
/// lines) a file may have in all. An instrument writes tens; the bound keeps a file of
/// millions of such lines from costing gigabytes in memory and in every later read of its
/// provenance.
pub const MAX_META_LINES: usize = 10_000;

/// Bytes of metadata (keys and values) a file may have in all.
pub const MAX_META_BYTES: usize = 1 << 20;

/// The error for metadata past [`MAX_META_LINES`] or [`MAX_META_BYTES`], at `line`.
pub(super) fn too_much_metadata(lines: usize, bytes: usize, line: Option<usize>) -> DataError {
    let e = DataError::new(
        DataErrorKind::TooLarge,
        format!(
            "the file's metadata (lines before a header, or the JSON export's other keys) \
             passes its limit of {MAX_META_LINES} lines and {MAX_META_BYTES} bytes \
             ({lines} lines, {bytes} bytes so far)"
        ),
    )
    .field("metadata");
    match line {
        Some(l) => e.at(l, None),
        None => e,
    }
}

/// What the data cells showed of the decimal separator, gathered row by row (the first
/// comma, the first point, whether a comma is not `1,234`-like, the first cell with both),
/// decided at the end. A cell is read as a number with either separator (`,` taken for `.`):
/// whenever the decision is not `comma`, a cell with a comma that reads as a number makes
/// the decision itself a problem, so no value is ever kept under the wrong separator.
#[derive(Debug, Default)]
pub(super) struct DecimalScan {
    comma: Option<(usize, usize)>,
    point: Option<(usize, usize)>,
    comma_clear: bool,
    /// A digits-only cell with both `,` and `.`: (line, field, the cell).
    both: Option<(usize, usize, String)>,
}

impl DecimalScan {
    pub(super) fn cell(&mut self, c: &str, line: usize, field: usize) {
        let (has_c, has_p) = (c.contains(','), c.contains('.'));
        if !(has_c || has_p) {
            return;
        }
        let digits_only = c
            .bytes()
            .all(|b| b.is_ascii_digit() || b"+-.,eE".contains(&b));
        if has_c && has_p && digits_only && self.both.is_none() {
            self.both = Some((line, field, c.to_string()));
        }
        if !number_shaped(c) {
            return;
        }
        if has_c {
            self.comma.get_or_insert((line, field));
            self.comma_clear |= !thousands_like(c);
        }
        if has_p {
            self.point.get_or_insert((line, field));
        }
    }
}

/// The error for a row past the bound of `max` data rows, at `line`.
pub(super) fn too_many_rows(max: usize, line: usize) -> Rejected {
    DataError::new(
        DataErrorKind::TooLarge,
        format!("more than {max} data rows"),
    )
    .at(line, None)
    .into()
}

pub(super) fn unreachable_empty() -> Rejected {
    DataError::new(DataErrorKind::Empty, "no data rows").into()
}

/// `1,234`-like: could be a thousands separator as well as a decimal comma.
fn thousands_like(s: &str) -> bool {
    let s = s.trim_start_matches(['+', '-']);
    match s.split_once(',') {
        Some((int, frac)) => {
            (1..=3).contains(&int.len())
                && int.bytes().all(|b| b.is_ascii_digit())
                && frac.len() == 3
                && frac.bytes().all(|b| b.is_ascii_digit())
        }
        None => false,
    }
}

/// The decimal separator of the number-shaped data cells: the caller's if given (and then
/// every cell must agree), else the one the cells show; both, or only thousands-like commas,
/// is ambiguous.
pub(super) fn decide_decimal(
    scan: &DecimalScan,
    asked: Option<Decimal>,
) -> Result<Option<Decimal>, DataError> {
    let ambiguous = |m: String| DataError::new(DataErrorKind::Ambiguous, m);
    if let Some((l, f, c)) = &scan.both {
        return Err(ambiguous(format!(
            "{c:?} has both ',' and '.': thousands separators are not accepted"
        ))
        .at(*l, Some(*f)));
    }
    let (comma, point, comma_clear) = (scan.comma, scan.point, scan.comma_clear);
    match asked {
        Some(Decimal::Point) => {
            if let Some((l, c)) = comma {
                return Err(DataError::new(
                    DataErrorKind::Value,
                    "a ',' in a number, but decimal=point was asked",
                )
                .at(l, Some(c)));
            }
            Ok(Some(Decimal::Point))
        }
        Some(Decimal::Comma) => {
            if let Some((l, c)) = point {
                return Err(DataError::new(
                    DataErrorKind::Value,
                    "a '.' in a number, but decimal=comma was asked",
                )
                .at(l, Some(c)));
            }
            Ok(Some(Decimal::Comma))
        }
        None => match (comma, point) {
            (Some((cl, cc)), Some((pl, pc))) => Err(ambiguous(format!(
                "mixed decimal separators: a ',' here and a '.' at line {pl}, column {pc}"
            ))
            .at(cl, Some(cc))),
            (Some((l, c)), None) if !comma_clear => Err(ambiguous(
                "every number with a ',' looks like 1,234: a thousands separator or a decimal \
                 comma? Pass decimal=comma if it is a decimal comma"
                    .to_string(),
            )
            .at(l, Some(c))),
            (Some(_), None) => Ok(Some(Decimal::Comma)),
            (None, Some(_)) => Ok(Some(Decimal::Point)),
            (None, None) => Ok(None),
        },
    }
}

/// One number, a `,` read as the decimal point (see [`DecimalScan`]); NaN, infinities and
/// empty cells are refused. `s` is stripped.
pub(super) fn number(s: &str) -> Result<f64, String> {
    if s.is_empty() {
        return Err("empty value".into());
    }
    let parsed = if s.contains(',') {
        s.replace(',', ".").parse::<f64>()
    } else {
        s.parse::<f64>()
    };
    match parsed {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("{s:?} is not a finite number")),
        Err(_) => Err(format!("{s:?} is not a number")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channel_of(s: &str) -> Option<Channel> {
        Channel::of(s)
    }

    fn read(text: &str, decimal: Option<Decimal>) -> Result<Table, Rejected> {
        parse(text, decimal, &channel_of, 100)
    }

    /// The first problem, fatal or carried by the table for the conversion to report.
    fn first(r: Result<Table, Rejected>) -> DataError {
        match r {
            Err(mut r) => r.errors.remove(0),
            Ok(mut t) => t.problems.remove(0),
        }
    }

    #[test]
    fn decimal_commas_are_detected_and_ambiguity_refused() {
        let t = read("time;F\ns;N\n0,5;1,25\n1,0;2\n", None).unwrap();
        assert_eq!(t.decimal, Some(Decimal::Comma));
        assert_eq!(t.rows.get(0).values, [0.5, 1.25]);
        let e = first(read("time;F\ns;N\n1,250;1,500\n", None));
        assert_eq!(
            (e.kind, e.line, e.column),
            (DataErrorKind::Ambiguous, Some(3), Some(1))
        );
        let t = read("time;F\ns;N\n1,250;1,500\n", Some(Decimal::Comma)).unwrap();
        assert_eq!(t.rows.get(0).values, [1.25, 1.5]);
        let e = first(read("time;F\ns;N\n0,5;1.5\n", None));
        assert_eq!(
            (e.kind, e.line, e.column),
            (DataErrorKind::Ambiguous, Some(3), Some(1))
        );
    }

    #[test]
    fn json_rows_know_their_lines() {
        let text = "{\"columns\": [{\"name\": \"time\", \"unit\": \"s\"}],\n \"rows\": [\n [0.0],\n [null]\n]}";
        let t = read(text, None).unwrap();
        assert_eq!(t.rows.get(1).line, 4);
        assert_eq!(t.bad_cells.len(), 1);
        assert_eq!((t.bad_cells[0].row, t.bad_cells[0].column), (1, 0));
    }

    #[test]
    fn an_instrument_export_with_a_label_column_and_intervals_is_read_as_two_blocks() {
        let text = "Project:\tshear rotation\nInterval and data points:\t1\t3\n\
            Interval data:\tPoint No.\tTime\tForce parallel\tStatus\n\
            \t\t[s]\t[mN]\t\n\
            \t1\t0,0\t7,8\tDy_auto\n\t2\t0,5\t7,9\tDy_auto\n\
            Interval and data points:\t2\t2\n\
            Interval data:\tPoint No.\tTime\tForce parallel\tStatus\n\
            \t\t[s]\t[mN]\t\n\
            \t1\t0,0\t1,5\t\n\t2\t0,5\t1,25\t\n";
        let t = read(text, None).unwrap();
        assert!(t.label_column);
        assert_eq!(t.decimal, Some(Decimal::Comma));
        assert_eq!(t.blocks.len(), 2);
        assert_eq!(
            (t.blocks[1].line, t.blocks[1].first_row, t.blocks[1].rows),
            (8, 2, 2)
        );
        assert_eq!(
            t.blocks[1].meta,
            vec![("Interval and data points".into(), "2 2".into())]
        );
        assert_eq!(t.columns[2].unit, "s");
        assert_eq!(t.rows.get(3).values[1..4], [2.0, 0.5, 1.25]);
        assert_eq!(t.rows.get(3).line, 11);
        // The text column has bad cells, left for the conversion to judge (it is unused).
        assert_eq!(t.bad_counts[4], 4);
    }

    #[test]
    fn units_in_the_header_cells_and_trios_steps() {
        let t = read("Time [s],F_parallel (mN),F_perp (mN)\n0,1,2\n1,1,2\n", None).unwrap();
        assert_eq!(t.columns[1].name, "F_parallel");
        assert_eq!(
            (t.columns[1].unit.as_str(), t.columns[1].unit_from),
            ("mN", UnitSource::HeaderCell)
        );
        assert_eq!(t.rows.len(), 2);
        let trios = "Filename\trun.tri\n[step]\nPeak hold - 1\nTime\tFx\ns\tN\n1\t2\n2\t3\n\n\
            [step]\nPeak hold - 2\nTime\tFx\ns\tN\n1\t4\n";
        let t = read(trios, None).unwrap();
        assert_eq!(t.blocks.len(), 2);
        assert!(
            t.blocks[1]
                .meta
                .contains(&("step".into(), "Peak hold - 2".into()))
        );
        assert!(!t.label_column);
    }

    #[test]
    fn every_bad_row_is_reported() {
        let t = read("time,F\ns,N\n0,1\n1\n2,2\n3,3,3\n", None).unwrap();
        let lines: Vec<_> = t.problems.iter().map(|e| e.line).collect();
        assert_eq!(lines, vec![Some(4), Some(6)]);
    }
}
