//! The blocks of an export whose structure is explicit — TA TRIOS's JSON export
//! ([`super::trios_json`]) and RheoML ([`super::rheoml`]) — into the same [`Table`] the
//! delimited text layouts give: each block (step, segment) its own columns, units and rows;
//! a column is one name and unit across the blocks; a cell that is not a number is a
//! [`BadCell`] whose use decides whether it refuses the file.
//!
//! Their readers find the blocks; this keeps the table's bookkeeping (columns shared by
//! blocks, rows widened as new columns come, the first rows as written for the preview, the
//! row bound) in one place.

use std::collections::HashMap;

use super::table::{
    BadCell, Block, Column, Format, MAX_FIRST_CELLS, Rows, Table, UnitSource, push_bad,
    too_many_rows, unreachable_empty,
};
use super::{DataError, Problems, Rejected};

/// One cell of a row as the export gives it.
pub(super) enum Cell {
    /// A finite number, and how the file wrote it.
    Number(f64, String),
    /// Text, null or missing: what was written (empty for none) and why it is no number,
    /// naming its place in the document.
    Bad { written: String, message: String },
}

/// A table being built block by block.
pub(super) struct Builder {
    format: Format,
    max_rows: usize,
    columns: Vec<Column>,
    index: HashMap<(String, String, usize), usize>,
    blocks: Vec<Block>,
    rows: Rows,
    scratch: Vec<f64>,
    first_cells: Vec<(usize, Vec<String>)>,
    bad_cells: Vec<BadCell>,
    bad_counts: Vec<usize>,
    pub(super) problems: Problems,
}

impl Builder {
    pub(super) fn new(format: Format, max_rows: usize) -> Builder {
        Builder {
            format,
            max_rows,
            columns: Vec::new(),
            index: HashMap::new(),
            blocks: Vec::new(),
            rows: Rows::new(0),
            scratch: Vec::new(),
            first_cells: Vec::new(),
            bad_cells: Vec::new(),
            bad_counts: Vec::new(),
            problems: Problems::default(),
        }
    }

    /// A new block of `columns` (name, unit as written; empty: none), its first line and
    /// its metadata; the rows that follow are its own.
    pub(super) fn block(
        &mut self,
        name: Option<String>,
        line: usize,
        meta: Vec<(String, String)>,
        columns: &[(String, String)],
        unit_from: UnitSource,
    ) {
        let mut fields: Vec<usize> = Vec::with_capacity(columns.len());
        for (i, (name, unit)) in columns.iter().enumerate() {
            let nth = fields
                .iter()
                .filter(|&&k| self.columns[k].name == *name && self.columns[k].unit == *unit)
                .count();
            let key = (name.clone(), unit.clone(), nth);
            let k = match self.index.get(&key) {
                Some(&k) => k,
                None => {
                    let k = self.columns.len();
                    self.index.insert(key, k);
                    self.columns.push(Column {
                        name: name.clone(),
                        unit: unit.clone(),
                        field: i + 1,
                        unit_from: if unit.is_empty() {
                            UnitSource::None
                        } else {
                            unit_from
                        },
                        meaning: None,
                    });
                    k
                }
            };
            fields.push(k);
        }
        if self.columns.len() != self.rows.width() {
            self.rows.widen(self.columns.len());
            self.bad_counts.resize(self.columns.len(), 0);
        }
        self.blocks.push(Block {
            number: self.blocks.len() + 1,
            name,
            line,
            units_line: None,
            meta,
            columns: fields,
            label: false,
            first_row: self.rows.len(),
            rows: 0,
        });
    }

    /// A row of the last block, one cell per column of it, at `line`.
    pub(super) fn row(&mut self, line: usize, cells: Vec<Cell>) -> Result<(), Rejected> {
        let Some(b) = self.blocks.len().checked_sub(1) else {
            return Ok(());
        };
        if self.rows.len() >= self.max_rows {
            return Err(too_many_rows(self.max_rows, line));
        }
        debug_assert_eq!(cells.len(), self.blocks[b].columns.len());
        let row = self.rows.len();
        self.scratch.clear();
        self.scratch.resize(self.columns.len(), f64::NAN);
        let keep = self.blocks[b].rows < 5 && self.first_cells.len() < MAX_FIRST_CELLS;
        let mut written = Vec::with_capacity(if keep { cells.len() } else { 0 });
        for (i, cell) in cells.into_iter().enumerate() {
            let column = self.blocks[b].columns[i];
            let text = match cell {
                Cell::Number(v, text) => {
                    self.scratch[column] = v;
                    text
                }
                Cell::Bad { written, message } => {
                    push_bad(
                        &mut self.bad_counts,
                        &mut self.bad_cells,
                        row,
                        column,
                        message,
                    );
                    written
                }
            };
            if keep {
                written.push(text);
            }
        }
        if keep {
            self.first_cells.push((row, written));
        }
        self.blocks[b].rows += 1;
        self.rows.push(line, b, &self.scratch);
        Ok(())
    }

    /// The table, or why there is none: `empty` says what the document is when it has no
    /// row at all.
    pub(super) fn finish(mut self, empty: impl FnOnce() -> DataError) -> Result<Table, Rejected> {
        if self.rows.is_empty() {
            if self.problems.is_empty() {
                self.problems.push(empty());
            }
            return Err(self.problems.rejected().unwrap_or_else(unreachable_empty));
        }
        if self.problems.full() {
            return Err(self.problems.rejected().unwrap_or_else(unreachable_empty));
        }
        let problems = self.problems.rejected().map_or(Vec::new(), |r| r.errors);
        // Blocks without a row (a step the export lists with no data) are not tables.
        let mut blocks: Vec<Block> = self.blocks.into_iter().filter(|b| b.rows > 0).collect();
        let mut rows = Rows::new(self.rows.width());
        for (k, b) in blocks.iter_mut().enumerate() {
            b.number = k + 1;
            for i in b.first_row..b.first_row + b.rows {
                let r = self.rows.get(i);
                rows.push(r.line, k, r.values);
            }
        }
        Ok(Table {
            format: self.format,
            delimiter: None,
            decimal: None,
            columns: self.columns,
            label_column: false,
            blocks,
            rows,
            first_cells: self.first_cells,
            bad_cells: self.bad_cells,
            bad_counts: self.bad_counts,
            problems,
        })
    }
}

/// The line on which each element of the array at `path` (the keys of the objects that
/// lead to it, from the document's top) starts: JSON values carry no positions once parsed,
/// so a light scan of the text finds them, strings and escapes skipped.
pub(super) fn element_lines(text: &str, path: &[&str]) -> Vec<usize> {
    let mut lines = Vec::new();
    // Each open container: its bracket and the key it is the value of.
    let mut stack: Vec<(char, Option<&str>)> = Vec::new();
    let mut line = 1usize;
    let (mut in_str, mut esc) = (false, false);
    let mut str_start = 0;
    let mut last_str: Option<&str> = None;
    let mut key: Option<&str> = None;
    let at_path = |stack: &[(char, Option<&str>)]| {
        stack
            .last()
            .is_some_and(|(c, k)| *c == '[' && k.is_some() && *k == path.last().copied())
            && stack
                .iter()
                .filter_map(|(_, k)| *k)
                .eq(path.iter().copied())
    };
    for (i, c) in text.char_indices() {
        if c == '\n' {
            line += 1;
        }
        if in_str {
            if esc {
                esc = false;
            } else if c == '\\' {
                esc = true;
            } else if c == '"' {
                in_str = false;
                last_str = Some(&text[str_start..i]);
            }
            continue;
        }
        match c {
            '"' => {
                in_str = true;
                str_start = i + 1;
            }
            ':' => key = last_str.take(),
            ',' => {
                key = None;
                last_str = None;
            }
            '{' | '[' => {
                if at_path(&stack) {
                    lines.push(line);
                }
                // A container inside an array is no key's value.
                let k = if stack.last().is_some_and(|(b, _)| *b == '[') {
                    None
                } else {
                    key.take()
                };
                stack.push((c, k));
                last_str = None;
            }
            '}' | ']' => {
                let closing_target = at_path(&stack);
                stack.pop();
                if closing_target && c == ']' {
                    return lines;
                }
            }
            _ => {}
        }
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::super::DataErrorKind;
    use super::*;

    #[test]
    fn element_lines_follow_the_path_and_skip_strings() {
        let text = "{\"a\": {\"Rows\": [1]},\n \"Results\": {\"P\": {\"Rows\": [\n {\"x\": \"[{\"},\n [2],\n {}\n]}}}";
        assert_eq!(
            element_lines(text, &["Results", "P", "Rows"]),
            vec![3, 4, 5]
        );
        assert_eq!(element_lines(text, &["a", "Rows"]), Vec::<usize>::new());
        assert_eq!(
            element_lines("{\"rows\": [\n[0],\n[1]]}", &["rows"]),
            vec![2, 3]
        );
    }

    #[test]
    fn blocks_share_a_column_of_one_name_and_unit_and_widen_the_rows() {
        let mut b = Builder::new(Format::Json, 10);
        let cols = |c: &[(&str, &str)]| -> Vec<(String, String)> {
            c.iter()
                .map(|(n, u)| (n.to_string(), u.to_string()))
                .collect()
        };
        let n = |v: f64| Cell::Number(v, v.to_string());
        b.block(
            None,
            1,
            vec![],
            &cols(&[("t", "s"), ("F", "N")]),
            UnitSource::Json,
        );
        b.row(2, vec![n(0.0), n(1.0)]).unwrap();
        b.block(
            Some("two".into()),
            3,
            vec![],
            &cols(&[("t", "s"), ("G", "")]),
            UnitSource::Json,
        );
        b.row(
            4,
            vec![
                n(1.0),
                Cell::Bad {
                    written: "x".into(),
                    message: "\"x\" is not a number".into(),
                },
            ],
        )
        .unwrap();
        let t = b
            .finish(|| DataError::new(DataErrorKind::Empty, "none"))
            .unwrap();
        assert_eq!(t.columns.len(), 3);
        assert_eq!(t.columns[2].unit_from, UnitSource::None);
        assert_eq!(t.blocks[1].columns, vec![0, 2]);
        assert_eq!(t.rows.get(0).values[..2], [0.0, 1.0]);
        assert!(t.rows.get(0).values[2].is_nan());
        assert_eq!((t.bad_cells[0].row, t.bad_cells[0].column), (1, 2));
        assert_eq!(t.first_cells[1].1, vec!["1", "x"]);
        let mut b = Builder::new(Format::Json, 1);
        b.block(None, 1, vec![], &cols(&[("t", "s")]), UnitSource::Json);
        b.row(2, vec![n(0.0)]).unwrap();
        let e = b.row(3, vec![n(1.0)]).unwrap_err();
        assert_eq!(e.errors[0].kind, DataErrorKind::TooLarge);
    }
}
