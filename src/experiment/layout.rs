//! The delimited-text layouts, read line by line into blocks (docs/experiments-files.md has
//! the vendors' layouts this was built on).
//!
//! A block is a header row, then at most two rows of text — a *meaning* row
//! (RheoCompass: `Constant component`, `Sinusoïdes`; all empty, too) and a units row, the
//! units row being the last text row before the numbers — then rows of numbers. A header is
//! a line of at least two names and no number (a leading label cell — empty, `Interval
//! data:`, `Variables` — set aside); it is a header only if rows of numbers of its width
//! follow after at most two text rows and a few blank lines: otherwise it was metadata
//! (`Filename<TAB>run.tri`), and the lines read since are read again. Lines before a header
//! are the block's metadata (`key<TAB>value`, `key: value`, `key = value`, free text).
//!
//! A block ends at a blank line, a `[step]`-like section line, a header row, a label cell
//! other than the block's (`Interval and data points:` after rows whose label is empty;
//! `Data point` is TRIOS LIMS's on every row), or a line of another width whose first cell
//! is text. A text column of step names (Malvern rSpace `Action Name`) or a RheoWin
//! `seg|pt` column starts a new block, of the same columns, where its value changes. Each
//! block has its own columns; the table's columns are all of them (see
//! [`Column`](super::table::Column)).

use std::collections::HashMap;

use super::columns::{Channel, key, looks_like_unit, split_unit};
use super::table::{
    BadCell, Block, ChannelOf, Column, Decimal, DecimalScan, Format, MAX_FIRST_CELLS, Rows, Table,
    UnitSource, decide_decimal, number, number_shaped, push_bad, section, split_fields, strip_cell,
    strip_unit, too_many_rows, unreachable_empty,
};
use super::{DataError, DataErrorKind, Problems, Rejected};

/// Header cells that make the first field a label column (TA TRIOS LIMS export).
const LABEL_WORDS: [&str; 2] = ["variables", "units"];

/// Names (as [`key`] gives them) of a text column whose changes start a block.
const STEP_COLUMNS: [&str; 5] = ["actionname", "action", "stepname", "step", "segmentname"];

/// Text rows (meaning, units) between a header and its rows.
const MAX_TEXT_ROWS: usize = 2;

/// Blank lines between a header and its rows (CETR: after the units row).
const MAX_BLANKS: usize = 3;

/// A label cell: empty, `...:`, or a LIMS word.
fn label_cell(c: &str) -> bool {
    c.is_empty() || c.ends_with(':') || LABEL_WORDS.contains(&key(c).as_str())
}

/// Cells up to the last non-empty one.
fn trimmed_len<S: AsRef<str>>(cells: &[S]) -> usize {
    cells
        .iter()
        .rposition(|c| !strip_cell(c.as_ref()).is_empty())
        .map_or(0, |i| i + 1)
}

/// (number-shaped cells, other non-empty cells) from field `from` on.
fn census<S: AsRef<str>>(cells: &[S], from: usize) -> (usize, usize) {
    let (mut numbers, mut texts) = (0, 0);
    for c in cells.iter().skip(from) {
        let c = strip_cell(c.as_ref());
        if c.is_empty() {
            continue;
        }
        if number_shaped(c) {
            numbers += 1;
        } else {
            texts += 1;
        }
    }
    (numbers, texts)
}

/// A line of names: two at least, no number (a label cell set aside).
fn header_like<S: AsRef<str>>(cells: &[S]) -> bool {
    if cells.len() < 2 {
        return false;
    }
    let label = usize::from(label_cell(strip_cell(cells[0].as_ref())));
    let (numbers, texts) = census(cells, label);
    numbers == 0 && texts >= 2
}

/// A row of numbers: two at least, and no more text than numbers.
fn data_like<S: AsRef<str>>(cells: &[S], from: usize) -> bool {
    let (numbers, texts) = census(cells, from);
    numbers >= 2 && numbers >= texts
}

/// A row of units: every cell (from `from`) empty, bracketed, or a unit.
fn units_like<S: AsRef<str>>(cells: &[S], from: usize) -> bool {
    cells.iter().skip(from).all(|c| {
        let c = strip_cell(c.as_ref());
        c.is_empty()
            || (c.starts_with('[') && c.ends_with(']'))
            || (c.starts_with('(') && c.ends_with(')'))
            || looks_like_unit(c)
    })
}

/// A line of white space and separators only.
fn blank(l: &str) -> bool {
    l.chars()
        .all(|c| c.is_whitespace() || matches!(c, '\t' | ';' | ','))
}

/// A header read, waiting for its rows.
pub(super) struct Candidate {
    line: usize,
    raw: String,
    delim: char,
    cells: Vec<String>,
    label: bool,
    text_rows: Vec<(usize, Vec<String>)>,
    blanks: usize,
    /// Lines read since the header, to read again if it is none.
    pending: Vec<(usize, String)>,
}

pub(super) enum State {
    Seeking,
    Candidate(Box<Candidate>),
    Data,
}

/// What starts a new block inside a table.
#[derive(Clone, Copy)]
enum StepColumn {
    /// Its text (Malvern `Action Name`).
    Name(usize),
    /// The segment before `|` (RheoWin `seg|pt`).
    Segment(usize),
}

/// The block being read.
struct Current {
    width: usize,
    min_width: usize,
    label: Option<bool>,
    label_value: String,
    step: Option<StepColumn>,
    step_value: Option<String>,
}

/// What the file said last of its tests, results and intervals (RheoCompass names its
/// blocks with them).
#[derive(Default)]
struct Context {
    test: Option<String>,
    result: Option<String>,
    interval: Option<String>,
    /// Seen: `Project`, `Test`, `Result` lines (a RheoCompass export).
    rheocompass: bool,
}

pub(super) struct Reader<'c> {
    channel_of: ChannelOf<'c>,
    max_rows: usize,
    delimiter: Option<char>,
    columns: Vec<Column>,
    index: HashMap<(String, String, usize), usize>,
    blocks: Vec<Block>,
    current: Option<Current>,
    meta: Vec<(String, String)>,
    context: Context,
    /// The line after a section line names its step.
    step_name_next: bool,
    /// Metadata lines and bytes read so far (all blocks).
    pub(super) meta_lines: usize,
    pub(super) meta_bytes: usize,
    /// The line of the first metadata line past the bound, once there is one.
    pub(super) meta_over_at: Option<usize>,
    /// Lines read, for the message of a file with no table.
    lines: usize,
    rows: Rows,
    scratch: Vec<f64>,
    first_cells: Vec<(usize, Vec<String>)>,
    bad_cells: Vec<BadCell>,
    bad_counts: Vec<usize>,
    scan: DecimalScan,
    pub(super) problems: Problems,
}

impl<'c> Reader<'c> {
    pub(super) fn new(channel_of: ChannelOf<'c>, max_rows: usize) -> Self {
        Reader {
            channel_of,
            max_rows,
            delimiter: None,
            columns: Vec::new(),
            index: HashMap::new(),
            blocks: Vec::new(),
            current: None,
            meta: Vec::new(),
            context: Context::default(),
            step_name_next: false,
            meta_lines: 0,
            meta_bytes: 0,
            meta_over_at: None,
            lines: 0,
            rows: Rows::new(0),
            scratch: Vec::new(),
            first_cells: Vec::new(),
            bad_cells: Vec::new(),
            bad_counts: Vec::new(),
            scan: DecimalScan::default(),
            problems: Problems::default(),
        }
    }

    pub(super) fn line(&mut self, state: State, line: usize, l: &str) -> Result<State, Rejected> {
        self.lines = self.lines.max(line);
        match state {
            State::Seeking => Ok(self.seeking(line, l)),
            State::Candidate(c) => self.candidate(*c, line, l),
            State::Data => self.data(line, l),
        }
    }

    fn push_meta(&mut self, k: String, v: String) {
        self.meta_lines += 1;
        self.meta_bytes += k.len() + v.len();
        let word = key(&k);
        match word.as_str() {
            "project" | "projet" | "projekt" => self.context.rheocompass = true,
            "test" => {
                self.context.rheocompass = true;
                self.context.test = Some(v.clone());
                self.context.result = None;
                self.context.interval = None;
            }
            "result" | "résultat" | "ergebnis" => {
                self.context.rheocompass = true;
                self.context.result = Some(v.clone());
                self.context.interval = None;
            }
            w if w.starts_with("interval")
                && !["intervaldata", "intervaldonnées", "intervalldaten"].contains(&w) =>
            {
                if let Some(n) = v.split_whitespace().next() {
                    self.context.interval = Some(n.to_string());
                }
            }
            _ => {}
        }
        self.meta.push((k, v));
    }

    /// The header candidate of a line, if it is one.
    fn candidate_of(&self, line: usize, l: &str) -> Option<Candidate> {
        let delims: &[char] = match self.delimiter {
            Some(ref d) => std::slice::from_ref(d),
            None if l.contains('\t') => &['\t'],
            None => &[';', ','],
        };
        delims.iter().find_map(|&d| {
            if !l.contains(d) {
                return None;
            }
            let cells: Vec<String> = split_fields(l, d)
                .into_iter()
                .map(|c| strip_cell(c).to_string())
                .collect();
            header_like(&cells).then(|| Candidate {
                line,
                raw: l.to_string(),
                delim: d,
                label: label_cell(&cells[0]),
                cells,
                text_rows: Vec::new(),
                blanks: 0,
                pending: Vec::new(),
            })
        })
    }

    fn seeking(&mut self, line: usize, l: &str) -> State {
        if blank(l) {
            return State::Seeking;
        }
        if let Some(name) = section(l) {
            // TRIOS names a `[step]` on the line after it (not its option sections).
            self.step_name_next = name.trim().eq_ignore_ascii_case("step");
            self.push_meta("section".into(), name.trim().to_string());
            return State::Seeking;
        }
        if let Some(c) = self.candidate_of(line, l) {
            return State::Candidate(Box::new(c));
        }
        if let (Some(b), Some(d)) = (self.blocks.last(), self.delimiter) {
            let cells = split_fields(l, d);
            let numbers = cells
                .iter()
                .filter(|c| number_shaped(strip_cell(c)))
                .count();
            let width = b.columns.len();
            if cells.len() == width && numbers + 1 >= cells.len() && numbers > 1 {
                self.problems.push(
                    DataError::new(
                        DataErrorKind::Syntax,
                        "a data row outside any block: no header row above it since the \
                         previous block ended (a blank line or a label ends a block)",
                    )
                    .at(line, None),
                );
                return State::Seeking;
            }
        }
        self.meta_line(line, l);
        State::Seeking
    }

    /// A metadata line (file line `line`): a step name, `key<TAB>value`, `key: value`,
    /// `key = value`, text.
    fn meta_line(&mut self, line: usize, l: &str) {
        // The first line past the metadata's bound: the error names it, not the line the
        // reader's look-ahead had reached.
        if self.meta_over_at.is_none()
            && (self.meta_lines >= super::table::MAX_META_LINES
                || self.meta_bytes + l.len() > super::table::MAX_META_BYTES)
        {
            self.meta_over_at = Some(line);
        }
        let trimmed = l.trim();
        if self.step_name_next && !trimmed.contains('\t') {
            self.push_meta("step".into(), strip_cell(trimmed).to_string());
            self.step_name_next = false;
            return;
        }
        self.step_name_next = false;
        // At the first separator of a key and its value, whichever it is.
        let (k, value) = match l.find(['\t', ':', '=', ';', ',']) {
            Some(i) => (&l[..i], &l[i + 1..]),
            None => (l, ""),
        };
        let k = strip_cell(k);
        let k = k.strip_suffix(':').unwrap_or(k).trim();
        let value = value
            .split('\t')
            .map(strip_cell)
            .filter(|v| !v.is_empty())
            .collect::<Vec<_>>()
            .join(" ");
        self.push_meta(k.to_string(), value);
    }

    /// A line after a header: blank, a text row, its first row of numbers, or the sign
    /// that the header was none.
    fn candidate(&mut self, mut c: Candidate, line: usize, l: &str) -> Result<State, Rejected> {
        if blank(l) {
            c.blanks += 1;
            if c.blanks <= MAX_BLANKS {
                c.pending.push((line, l.to_string()));
                return Ok(State::Candidate(Box::new(c)));
            }
            return self.not_a_header(c, line, l);
        }
        if section(l).is_some() {
            return self.not_a_header(c, line, l);
        }
        let cells: Vec<&str> = split_fields(l, c.delim)
            .into_iter()
            .map(strip_cell)
            .collect();
        let width = c.cells.len();
        let min_width = trimmed_len(&c.cells);
        let fits = cells.len() >= min_width && trimmed_len(&cells) <= width;
        let from = usize::from(c.label);
        // After a units row, a row of the header's width is a row even without a number
        // (RheoCompass writes `1  (invalide)` for a point it could not measure).
        let after_units = c.text_rows.last().is_some_and(|(_, r)| units_like(r, from));
        let unmeasured = after_units
            && cells.len() == width
            && (!c.label || cells[0].is_empty())
            && !header_like(&cells);
        if fits && (data_like(&cells, from) || unmeasured) {
            super::table::check_header(c.line, &c.cells)?;
            self.open_block(c);
            return self.data(line, l);
        }
        let (numbers, texts) = census(&cells, from);
        if numbers == 0
            && texts > 0
            && trimmed_len(&cells) <= width
            && c.text_rows.len() < MAX_TEXT_ROWS
        {
            c.text_rows
                .push((line, cells.iter().map(|s| s.to_string()).collect()));
            c.pending.push((line, l.to_string()));
            return Ok(State::Candidate(Box::new(c)));
        }
        self.not_a_header(c, line, l)
    }

    /// The candidate was metadata: it and the lines after it are read again as such.
    fn not_a_header(&mut self, c: Candidate, line: usize, l: &str) -> Result<State, Rejected> {
        self.meta_line(c.line, &c.raw);
        let mut state = State::Seeking;
        for (n, text) in c.pending {
            state = self.line(state, n, &text)?;
        }
        self.line(state, line, l)
    }

    /// The end of the file in a candidate: a header with no rows is an error if it looks
    /// like one (a units row, or a channel named), else it was metadata.
    pub(super) fn end_candidate(&mut self, c: Candidate) {
        let names_channel = c
            .cells
            .iter()
            .any(|n| (self.channel_of)(split_unit(n).0).is_some());
        if let Some((units_line, _)) = c.text_rows.last() {
            self.problems.push(
                DataError::new(
                    DataErrorKind::Empty,
                    format!(
                        "no data rows after the header (line {}) and its units row (line \
                         {units_line})",
                        c.line
                    ),
                )
                .at(units_line + 1, None),
            );
        } else if names_channel {
            self.problems.push(
                DataError::new(DataErrorKind::Empty, "a header row with no rows after it")
                    .at(c.line, None),
            );
        } else {
            self.meta_line(c.line, &c.raw);
        }
    }

    /// The table's column of a name and unit (the n-th of its name in its block).
    fn column(&mut self, col: Column, nth: usize) -> usize {
        let k = (col.name.clone(), col.unit.clone(), nth);
        if let Some(&i) = self.index.get(&k) {
            return i;
        }
        let i = self.columns.len();
        self.index.insert(k, i);
        self.columns.push(col);
        i
    }

    /// The block's name: its step as written, else its test, result and interval.
    fn block_name(&self) -> Option<String> {
        let named = ["step", "stepname", "nomdel'étape", "schrittname"];
        if let Some((_, v)) = self
            .meta
            .iter()
            .find(|(k, v)| !v.is_empty() && named.contains(&key(k).as_str()))
        {
            return Some(v.clone());
        }
        if let Some(n) = &self.context.interval {
            let parts: Vec<&str> = [&self.context.test, &self.context.result]
                .into_iter()
                .flatten()
                .map(String::as_str)
                .collect();
            return Some(if parts.is_empty() {
                format!("interval {n}")
            } else {
                format!("{}, interval {n}", parts.join(" / "))
            });
        }
        self.meta
            .iter()
            .rev()
            .find(|(k, v)| {
                v.is_empty() && key(k).starts_with("step") && k.chars().any(|c| c.is_ascii_digit())
            })
            .map(|(k, _)| k.clone())
    }

    /// A header with its text rows is a block's: its columns, units and meaning.
    fn open_block(&mut self, c: Candidate) {
        if self.delimiter.is_none() {
            self.delimiter = Some(c.delim);
        }
        let mut rows = c.text_rows.iter();
        let (units, meaning) = match (rows.next(), rows.next()) {
            (Some(a), Some(b)) => (Some(b), Some(a)),
            (Some(a), None) => (Some(a), None),
            _ => (None, None),
        };
        let mut fields = Vec::with_capacity(c.cells.len());
        let mut step = None;
        for (i, cell) in c.cells.iter().enumerate() {
            let label = c.label && i == 0;
            let (name, in_header) = if label {
                (cell.as_str(), None)
            } else {
                split_unit(cell)
            };
            let row_unit = units
                .and_then(|(_, r)| r.get(i))
                .filter(|_| !label)
                .map(|u| strip_unit(u))
                .filter(|u| !u.is_empty());
            let (unit, unit_from) = match (row_unit, in_header) {
                (Some(r), Some(hu)) if r != hu => {
                    let at = units.map_or(c.line, |(l, _)| *l);
                    self.problems.push(
                        DataError::new(
                            DataErrorKind::Unit,
                            format!(
                                "the header cell {cell:?} says {hu:?}, the units row {r:?}: \
                                 which is it?"
                            ),
                        )
                        .at(at, Some(i + 1))
                        .field(name),
                    );
                    (r, UnitSource::UnitsRow)
                }
                (Some(r), _) => (r, UnitSource::UnitsRow),
                (None, Some(hu)) => (hu.to_string(), UnitSource::HeaderCell),
                (None, None) => (String::new(), UnitSource::None),
            };
            let meaning = meaning
                .and_then(|(_, r)| r.get(i))
                .filter(|m| !m.is_empty() && !label)
                .cloned();
            if !label && step.is_none() {
                let k = key(name);
                if STEP_COLUMNS.contains(&k.as_str()) {
                    step = Some(StepColumn::Name(i));
                } else if k == "seg|pt" {
                    step = Some(StepColumn::Segment(i));
                }
            }
            fields.push(Column {
                name: name.to_string(),
                unit,
                field: i + 1,
                unit_from,
                meaning,
            });
        }
        let mut columns: Vec<usize> = Vec::with_capacity(fields.len());
        for col in fields {
            let nth = columns
                .iter()
                .filter(|&&k| self.columns[k].name == col.name && self.columns[k].unit == col.unit)
                .count();
            columns.push(self.column(col, nth));
        }
        if self.columns.len() != self.rows.width() {
            self.rows.widen(self.columns.len());
            self.bad_counts.resize(self.columns.len(), 0);
        }
        let name = self.block_name();
        self.blocks.push(Block {
            number: self.blocks.len() + 1,
            name,
            line: c.line,
            units_line: units.map(|(l, _)| *l),
            meta: std::mem::take(&mut self.meta),
            label: c.label,
            columns,
            first_row: self.rows.len(),
            rows: 0,
        });
        self.current = Some(Current {
            width: c.cells.len(),
            min_width: trimmed_len(&c.cells),
            label: None,
            label_value: String::new(),
            step,
            step_value: None,
        });
    }

    fn end_block(&mut self) {
        self.current = None;
    }

    /// A line in a block: a row, or the end of the block.
    fn data(&mut self, line: usize, l: &str) -> Result<State, Rejected> {
        if blank(l) {
            self.end_block();
            return Ok(State::Seeking);
        }
        let d = self.delimiter.unwrap_or(',');
        let cells = split_fields(l, d);
        let lead = cells.first().map_or("", |c| strip_cell(c));
        let Some(cur) = &self.current else {
            return Ok(self.seeking(line, l));
        };
        let labelled = cur.label == Some(true);
        let same_label = labelled && lead == cur.label_value;
        let ends = section(l).is_some()
            || (labelled && !same_label)
            || (!same_label && header_like(&cells))
            || ((cells.len() < cur.min_width || trimmed_len(&cells) > cur.width)
                && !lead.is_empty()
                && !number_shaped(lead));
        if ends {
            self.end_block();
            return Ok(self.seeking(line, l));
        }
        self.data_row(line, &cells)?;
        Ok(State::Data)
    }

    /// A new block of the same columns where a step column changes.
    fn split_block(&mut self, line: usize, name: String) {
        let last = self
            .blocks
            .last()
            .cloned()
            .unwrap_or_else(|| unreachable!());
        self.blocks.push(Block {
            number: self.blocks.len() + 1,
            name: Some(name),
            line,
            meta: Vec::new(),
            first_row: self.rows.len(),
            rows: 0,
            ..last
        });
    }

    fn data_row(&mut self, line: usize, cells: &[&str]) -> Result<(), Rejected> {
        let block = self.blocks.len() - 1;
        let channel_of = self.channel_of;
        let Some(cur) = self.current.as_mut() else {
            return Ok(());
        };
        if cur.label.is_none() {
            // Decided on the first data row: a first field that is no channel, whose header
            // cell is a label (empty, `...:`, `Variables`) or whose data are empty.
            let b = &self.blocks[block];
            let head = self.columns[b.columns[0]].name.as_str();
            let is_channel = channel_of(head).is_some_and(|c| c != Channel::Index);
            let lead = cells.first().map_or("", |c| strip_cell(c));
            let label = !is_channel && (b.label || head.is_empty() || lead.is_empty());
            cur.label = Some(label);
            cur.label_value = if label {
                lead.to_string()
            } else {
                String::new()
            };
            self.blocks[block].label = label;
        }
        let (width, min_width) = (cur.width, cur.min_width);
        if cells.len() < min_width || trimmed_len(cells) > width {
            self.problems.push(
                DataError::new(
                    DataErrorKind::Syntax,
                    format!(
                        "{} fields where the header (line {}) has {}",
                        trimmed_len(cells).max(cells.len().min(width)),
                        self.blocks[block].line,
                        width
                    ),
                )
                .at(line, Some(cells.len().min(width) + 1)),
            );
            return Ok(());
        }
        if self.rows.len() >= self.max_rows {
            return Err(too_many_rows(self.max_rows, line));
        }
        if let Some(step) = cur.step {
            let (value, name) = match step {
                StepColumn::Name(k) => {
                    let v = cells.get(k).map_or("", |c| strip_cell(c)).to_string();
                    (v.clone(), v)
                }
                StepColumn::Segment(k) => {
                    let v = cells.get(k).map_or("", |c| strip_cell(c));
                    let seg = v.split('|').next().unwrap_or("").trim().to_string();
                    (seg.clone(), format!("segment {seg}"))
                }
            };
            if cur.step_value.as_deref() != Some(value.as_str()) {
                let first = cur.step_value.is_none();
                cur.step_value = Some(value);
                if first && self.blocks[block].rows == 0 {
                    if self.blocks[block].name.is_none() {
                        self.blocks[block].name = Some(name);
                    }
                } else {
                    self.split_block(line, name);
                }
            }
        }
        let block = self.blocks.len() - 1;
        let label = self.blocks[block].label;
        let row = self.rows.len();
        if self.blocks[block].rows < 5 && self.first_cells.len() < MAX_FIRST_CELLS {
            self.first_cells
                .push((row, cells.iter().map(|c| c.trim().to_string()).collect()));
        }
        self.blocks[block].rows += 1;
        self.scratch.clear();
        self.scratch.resize(self.columns.len(), f64::NAN);
        for i in 0..width {
            if label && i == 0 {
                continue;
            }
            let column = self.blocks[block].columns[i];
            let c = cells.get(i).map_or("", |c| strip_cell(c));
            self.scan.cell(c, line, i + 1);
            match number(c) {
                Ok(v) => self.scratch[column] = v,
                Err(message) => push_bad(
                    &mut self.bad_counts,
                    &mut self.bad_cells,
                    row,
                    column,
                    message,
                ),
            }
        }
        self.rows.push(line, block, &self.scratch);
        Ok(())
    }

    /// What a file with no table seems to be, for its error.
    fn no_table(&self) -> String {
        if self.context.rheocompass {
            return format!(
                "no table: an Anton Paar RheoCompass export ({} lines: project, test and \
                 result lines) with no interval data (no `Interval data:` header followed by \
                 rows of numbers); export the test's data with its table",
                self.lines
            );
        }
        format!(
            "no table: {} lines, none a header row (two names at least) followed by rows of \
             numbers of its width; a file of metadata only, or an export without its data",
            self.lines
        )
    }

    pub(super) fn finish(mut self, decimal: Option<Decimal>) -> Result<Table, Rejected> {
        if self.blocks.is_empty() {
            let message = self.no_table();
            if self.problems.is_empty() {
                self.problems
                    .push(DataError::new(DataErrorKind::Empty, message).at(1, None));
            }
            return Err(self.problems.rejected().unwrap_or_else(unreachable_empty));
        }
        if self.rows.is_empty() && self.problems.is_empty() {
            let b = &self.blocks[0];
            return Err(
                DataError::new(DataErrorKind::Empty, "no data rows after the header")
                    .at(b.units_line.unwrap_or(b.line) + 1, None)
                    .into(),
            );
        }
        let delimiter = self.delimiter.unwrap_or(',');
        let (decimal, undecided) = match decide_decimal(&self.scan, decimal) {
            Ok(d) => (d, false),
            Err(e) => {
                self.problems.push(e);
                (None, true)
            }
        };
        let mut bad_cells = self.bad_cells;
        if undecided {
            // The separator is the problem: the cells it leaves unread are not more problems.
            bad_cells.clear();
        }
        if self.problems.full() || self.rows.is_empty() {
            return Err(self.problems.rejected().unwrap_or_else(unreachable_empty));
        }
        let problems = self.problems.rejected().map_or(Vec::new(), |r| r.errors);
        let mut bad_counts = self.bad_counts;
        bad_counts.resize(self.columns.len(), 0);
        let label = self.blocks[0].label && self.blocks[0].columns.first() == Some(&0);
        Ok(Table {
            format: if delimiter == '\t' {
                Format::InstrumentText
            } else {
                Format::Csv
            },
            delimiter: Some(delimiter),
            decimal,
            columns: self.columns,
            label_column: label,
            blocks: self.blocks,
            rows: self.rows,
            first_cells: self.first_cells,
            bad_cells,
            bad_counts,
            problems,
        })
    }
}
