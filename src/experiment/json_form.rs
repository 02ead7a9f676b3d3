//! The JSON export form of an upload (`{"columns": [{name, unit}], "rows": [[...]], ...meta}`)
//! read as a stream: each row becomes numbers the moment the parser reaches it and the row
//! limit is applied while reading, so a document past the limit is refused at its first row
//! too many, without being built. (A `serde_json::Value` tree of the document cost about
//! 50 bytes a cell: 1.6 GB for a 32 MiB body.) Other top-level keys are the block's
//! metadata, read as their JSON text within the metadata's byte limit.

use std::fmt;

use serde::Deserialize;
use serde::de::{self, DeserializeSeed, IgnoredAny, MapAccess, SeqAccess, Visitor};

use super::table::{
    BAD_CELLS_PER_COLUMN, BadCell, Block, Column, Format, MAX_META_BYTES, MAX_META_LINES, Rows,
    Table, UnitSource, check_header, too_much_metadata, unreachable_empty,
};
use super::{DataError, DataErrorKind, Problems, Rejected, line_col};

#[derive(Deserialize)]
struct JsonColumn {
    name: String,
    unit: String,
}

/// What the stream gives: every row's values (flat) and length, the cells that are not
/// numbers, the metadata as text; and whether a limit stopped it.
#[derive(Default)]
struct Sink {
    max_rows: usize,
    values: Vec<f64>,
    lengths: Vec<u32>,
    /// (row of the document, cell, what it holds), at most [`BAD_CELLS_PER_COLUMN`] a cell
    /// index.
    bad: Vec<(usize, usize, String)>,
    bad_kept: Vec<usize>,
    columns: Option<Vec<JsonColumn>>,
    rows_seen: bool,
    meta: Vec<(String, String)>,
    meta_bytes: usize,
    /// Rows beyond `max_rows` were found (the stream stopped at the first).
    over_rows: bool,
    /// The metadata passed its byte limit (the stream stopped there).
    over_meta: bool,
}

/// Read the JSON export form in `text`, at most `max_rows` rows.
pub(super) fn read(text: &str, max_rows: usize) -> Result<Table, Rejected> {
    let mut sink = Sink {
        max_rows,
        ..Sink::default()
    };
    let mut json = serde_json::Deserializer::from_str(text);
    let mut track = serde_path_to_error::Track::new();
    let parsed = Doc(&mut sink)
        .deserialize(serde_path_to_error::Deserializer::new(
            &mut json, &mut track,
        ))
        .and_then(|()| json.end());
    if sink.over_rows {
        return Err(DataError::new(
            DataErrorKind::TooLarge,
            format!("more than {max_rows} data rows"),
        )
        .field("rows")
        .into());
    }
    if sink.over_meta {
        return Err(too_much_metadata(sink.meta.len(), sink.meta_bytes, None).into());
    }
    if let Err(e) = parsed {
        let path = track.path().to_string();
        return Err(DataError::new(
            DataErrorKind::Syntax,
            format!("JSON export form: {path}: {e}"),
        )
        .at(e.line().max(1), Some(e.column().max(1)))
        .into());
    }
    let names: Vec<String> = sink
        .columns
        .iter()
        .flatten()
        .map(|c| c.name.clone())
        .collect();
    let at = |key: &str| line_col(text, text.find(key).unwrap_or(0)).0;
    check_header(at("\"columns\""), &names)?;
    if sink.lengths.is_empty() {
        return Err(DataError::new(DataErrorKind::Empty, "no rows")
            .at(at("\"rows\""), None)
            .into());
    }
    if sink.meta.len() > MAX_META_LINES {
        return Err(too_much_metadata(sink.meta.len(), sink.meta_bytes, None).into());
    }
    let lines = row_lines(text, sink.lengths.len());
    into_table(sink, &lines)
}

/// The table of the one block: rows of the wrong length are problems, cells that are not
/// finite numbers bad cells (NaN in their place).
fn into_table(sink: Sink, lines: &[usize]) -> Result<Table, Rejected> {
    let columns: Vec<Column> = sink
        .columns
        .unwrap_or_default()
        .into_iter()
        .enumerate()
        .map(|(i, c)| Column {
            name: c.name,
            unit: c.unit,
            field: i + 1,
            unit_from: UnitSource::Json,
            meaning: None,
        })
        .collect();
    let width = columns.len();
    let mut problems = Problems::default();
    let mut rows = Rows::new(width);
    // The table's row of each document row of the right length.
    let mut kept = vec![None; sink.lengths.len()];
    let mut start = 0;
    for (k, &n) in sink.lengths.iter().enumerate() {
        let n = n as usize;
        let line = lines.get(k).copied().unwrap_or(1);
        if n == width {
            kept[k] = Some(rows.len());
            rows.push(line, 0, &sink.values[start..start + n]);
        } else {
            problems.push(
                DataError::new(
                    DataErrorKind::Syntax,
                    format!("rows[{k}] has {n} values for {width} columns"),
                )
                .at(line, Some(n.min(width) + 1)),
            );
        }
        start += n;
    }
    let mut bad_counts = vec![0; width];
    for row in rows.iter() {
        for (i, v) in row.values.iter().enumerate() {
            bad_counts[i] += usize::from(v.is_nan());
        }
    }
    let bad_cells = sink
        .bad
        .into_iter()
        .filter_map(|(k, column, message)| {
            Some(BadCell {
                row: kept[k]?,
                column,
                message,
            })
        })
        .collect();
    if problems.full() || rows.is_empty() {
        return Err(problems.rejected().unwrap_or_else(unreachable_empty));
    }
    let problems = problems.rejected().map_or(Vec::new(), |r| r.errors);
    Ok(Table {
        format: Format::Json,
        delimiter: None,
        decimal: None,
        columns,
        label_column: false,
        blocks: vec![Block {
            number: 1,
            name: None,
            line: 1,
            units_line: None,
            meta: sink.meta,
            columns: (0..width).collect(),
            label: false,
            first_row: 0,
            rows: rows.len(),
        }],
        rows,
        first_cells: Vec::new(),
        bad_cells,
        bad_counts,
        problems,
    })
}

/// The document: an object whose `columns` and `rows` are read into the sink.
struct Doc<'s>(&'s mut Sink);

impl<'de> DeserializeSeed<'de> for Doc<'_> {
    type Value = ();

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for Doc<'_> {
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an object with `columns` and `rows`")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        let sink = self.0;
        while let Some(key) = map.next_key::<String>()? {
            match key.as_str() {
                "columns" if sink.columns.is_some() => {
                    return Err(de::Error::duplicate_field("columns"));
                }
                "columns" => sink.columns = Some(map.next_value()?),
                "rows" if sink.rows_seen => return Err(de::Error::duplicate_field("rows")),
                "rows" => {
                    sink.rows_seen = true;
                    map.next_value_seed(RowsSeed(sink))?;
                }
                _ => {
                    let mut budget = Budget {
                        left: MAX_META_BYTES.saturating_sub(sink.meta_bytes + key.len()),
                        over: false,
                    };
                    let value = map.next_value_seed(MetaText(&mut budget));
                    if budget.over {
                        sink.over_meta = true;
                        sink.meta_bytes = MAX_META_BYTES + 1;
                    }
                    let value = value?.bare();
                    sink.meta_bytes += key.len() + value.len();
                    sink.meta.push((key, value));
                }
            }
        }
        if sink.columns.is_none() {
            return Err(de::Error::missing_field("columns"));
        }
        if !sink.rows_seen {
            return Err(de::Error::missing_field("rows"));
        }
        Ok(())
    }
}

/// The `rows` array: at most `max_rows` rows are read; the first one more stops the stream.
struct RowsSeed<'s>(&'s mut Sink);

impl<'de> DeserializeSeed<'de> for RowsSeed<'_> {
    type Value = ();

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for RowsSeed<'_> {
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an array of rows")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        let sink = self.0;
        loop {
            if sink.lengths.len() == sink.max_rows {
                // One more row (skipped, not built) is one too many.
                if seq.next_element::<IgnoredAny>()?.is_some() {
                    sink.over_rows = true;
                    return Err(de::Error::custom("more rows than the limit"));
                }
                return Ok(());
            }
            let row = sink.lengths.len();
            if seq.next_element_seed(RowSeed { sink, row })?.is_none() {
                return Ok(());
            }
        }
    }
}

/// One row: its cells appended to the sink as numbers.
struct RowSeed<'s> {
    sink: &'s mut Sink,
    row: usize,
}

impl<'de> DeserializeSeed<'de> for RowSeed<'_> {
    type Value = ();

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for RowSeed<'_> {
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a row (an array of values)")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        let (sink, k) = (self.sink, self.row);
        let mut n = 0usize;
        while let Some(cell) = seq.next_element::<Cell>()? {
            match cell {
                Cell::Number(x) => sink.values.push(x),
                Cell::Not(what) => {
                    sink.values.push(f64::NAN);
                    if sink.bad_kept.len() <= n {
                        sink.bad_kept.resize(n + 1, 0);
                    }
                    if sink.bad_kept[n] < BAD_CELLS_PER_COLUMN {
                        sink.bad_kept[n] += 1;
                        sink.bad.push((k, n, format!("rows[{k}][{n}]: {what}")));
                    }
                }
            }
            n += 1;
        }
        sink.lengths.push(u32::try_from(n).unwrap_or(u32::MAX));
        Ok(())
    }
}

/// A cell: a finite number, or what it holds instead (for the bad cell's message).
enum Cell {
    Number(f64),
    Not(String),
}

impl<'de> Deserialize<'de> for Cell {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Cell, D::Error> {
        d.deserialize_any(CellVisitor)
    }
}

struct CellVisitor;

impl CellVisitor {
    fn not_a_number(what: impl fmt::Display) -> Cell {
        Cell::Not(format!("{what} is not a number"))
    }
}

impl<'de> Visitor<'de> for CellVisitor {
    type Value = Cell;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a value")
    }

    fn visit_f64<E>(self, x: f64) -> Result<Cell, E> {
        Ok(if x.is_finite() {
            Cell::Number(x)
        } else {
            Self::not_a_number(x)
        })
    }

    fn visit_i64<E>(self, x: i64) -> Result<Cell, E> {
        Ok(Cell::Number(x as f64))
    }

    fn visit_u64<E>(self, x: u64) -> Result<Cell, E> {
        Ok(Cell::Number(x as f64))
    }

    fn visit_bool<E>(self, b: bool) -> Result<Cell, E> {
        Ok(Self::not_a_number(b))
    }

    fn visit_str<E>(self, s: &str) -> Result<Cell, E> {
        Ok(Self::not_a_number(crate::text::quote(s)))
    }

    fn visit_unit<E: de::Error>(self) -> Result<Cell, E> {
        Ok(Cell::Not("null (missing value)".into()))
    }

    fn visit_none<E: de::Error>(self) -> Result<Cell, E> {
        self.visit_unit()
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Cell, A::Error> {
        while seq.next_element::<IgnoredAny>()?.is_some() {}
        Ok(Self::not_a_number("an array"))
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Cell, A::Error> {
        while map.next_entry::<IgnoredAny, IgnoredAny>()?.is_some() {}
        Ok(Self::not_a_number("an object"))
    }
}

/// What is left of the metadata's bytes; `over` once a value would pass it.
struct Budget {
    left: usize,
    over: bool,
}

/// A metadata value: a string (kept without its quotes), or another value's JSON text.
enum MetaValue {
    Str(String),
    Json(String),
}

impl MetaValue {
    fn bare(self) -> String {
        match self {
            MetaValue::Str(s) | MetaValue::Json(s) => s,
        }
    }

    fn json(self) -> String {
        match self {
            MetaValue::Str(s) => serde_json::to_string(&s).unwrap_or_default(),
            MetaValue::Json(t) => t,
        }
    }
}

/// A metadata value read within the budget: the stream stops when it is spent, so a huge
/// value is never built.
struct MetaText<'b>(&'b mut Budget);

impl MetaText<'_> {
    fn spend<E: de::Error>(&mut self, bytes: usize) -> Result<(), E> {
        match self.0.left.checked_sub(bytes) {
            Some(left) => {
                self.0.left = left;
                Ok(())
            }
            None => {
                self.0.over = true;
                Err(E::custom("too much metadata"))
            }
        }
    }

    fn json<E: de::Error>(mut self, text: String) -> Result<MetaValue, E> {
        self.spend(text.len())?;
        Ok(MetaValue::Json(text))
    }
}

impl<'de> DeserializeSeed<'de> for MetaText<'_> {
    type Value = MetaValue;

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<MetaValue, D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for MetaText<'_> {
    type Value = MetaValue;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a value")
    }

    fn visit_bool<E: de::Error>(self, b: bool) -> Result<MetaValue, E> {
        self.json(b.to_string())
    }

    fn visit_i64<E: de::Error>(self, x: i64) -> Result<MetaValue, E> {
        self.json(x.to_string())
    }

    fn visit_u64<E: de::Error>(self, x: u64) -> Result<MetaValue, E> {
        self.json(x.to_string())
    }

    fn visit_f64<E: de::Error>(self, x: f64) -> Result<MetaValue, E> {
        let text = serde_json::Number::from_f64(x).map_or_else(|| "null".into(), |n| n.to_string());
        self.json(text)
    }

    fn visit_str<E: de::Error>(mut self, s: &str) -> Result<MetaValue, E> {
        self.spend(s.len() + 2)?;
        Ok(MetaValue::Str(s.to_owned()))
    }

    fn visit_unit<E: de::Error>(self) -> Result<MetaValue, E> {
        self.json("null".into())
    }

    fn visit_none<E: de::Error>(self) -> Result<MetaValue, E> {
        self.visit_unit()
    }

    fn visit_seq<A: SeqAccess<'de>>(mut self, mut seq: A) -> Result<MetaValue, A::Error> {
        let mut parts = Vec::new();
        while let Some(part) = seq.next_element_seed(MetaText(&mut *self.0))? {
            self.spend(1)?;
            parts.push(part.json());
        }
        self.spend(2)?;
        Ok(MetaValue::Json(format!("[{}]", parts.join(","))))
    }

    fn visit_map<A: MapAccess<'de>>(mut self, mut map: A) -> Result<MetaValue, A::Error> {
        let mut parts = Vec::new();
        while let Some(key) = map.next_key::<String>()? {
            self.spend(key.len() + 4)?;
            let value = map.next_value_seed(MetaText(&mut *self.0))?;
            parts.push(format!("{}:{}", MetaValue::Str(key).json(), value.json()));
        }
        self.spend(2)?;
        Ok(MetaValue::Json(format!("{{{}}}", parts.join(","))))
    }
}

/// Line on which each of the first `max` elements of the top-level `"rows"` array starts (a
/// light scan: the parser gives no positions to the values it hands over).
fn row_lines(text: &str, max: usize) -> Vec<usize> {
    let mut lines = Vec::new();
    let (mut depth, mut line) = (0usize, 1usize);
    let (mut in_str, mut esc) = (false, false);
    let mut str_start = 0;
    let mut last_key = "";
    let mut in_rows = false;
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
                if depth == 1 {
                    last_key = &text[str_start..i];
                }
            }
            continue;
        }
        match c {
            '"' => {
                in_str = true;
                str_start = i + 1;
            }
            '{' | '[' => {
                if in_rows && depth == 2 {
                    lines.push(line);
                    if lines.len() >= max {
                        return lines;
                    }
                }
                if depth == 1 && c == '[' && last_key == "rows" {
                    in_rows = true;
                }
                depth += 1;
            }
            '}' | ']' => {
                depth = depth.saturating_sub(1);
                if in_rows && depth == 1 {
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
    use super::*;

    fn doc(rows: usize, tail: &str) -> String {
        let mut text = String::from(
            "{\"columns\": [{\"name\": \"time\", \"unit\": \"s\"}, {\"name\": \"F\", \"unit\": \"N\"}], \"rows\": [",
        );
        for k in 0..rows {
            text.push_str(&format!("{}[{k}, {}]", if k > 0 { "," } else { "" }, 2 * k));
        }
        text.push_str(tail);
        text
    }

    #[test]
    fn a_document_within_the_limit_is_read_into_numbers() {
        let t = read(
            &doc(
                3,
                "], \"instrument\": \"MCR\", \"theta_deg\": 45.0, \"gap\": [1, {\"a\": null}]}",
            ),
            3,
        )
        .unwrap();
        assert_eq!(t.rows.len(), 3);
        assert_eq!(t.rows.get(2).values, [2.0, 4.0]);
        assert_eq!(t.columns[1].name, "F");
        assert_eq!(
            t.blocks[0].meta,
            vec![
                ("instrument".to_string(), "MCR".to_string()),
                ("theta_deg".to_string(), "45.0".to_string()),
                ("gap".to_string(), "[1,{\"a\":null}]".to_string()),
            ]
        );
    }

    #[test]
    fn rows_past_the_limit_stop_the_stream_at_the_first_one_too_many() {
        // The row after the limit is skipped unbuilt and the stream stops there: what follows
        // (not even JSON) is never read, so the refusal is the row limit, not a syntax error.
        let e = read(&doc(6, "], oops, this is never read"), 5).unwrap_err();
        assert_eq!(e.errors[0].kind, DataErrorKind::TooLarge, "{:?}", e.errors);
        assert!(e.errors[0].message.contains("more than 5 data rows"));
        // At the limit exactly, the same document is read to its end (and its syntax error
        // found).
        let e = read(&doc(5, "], oops"), 5).unwrap_err();
        assert_eq!(e.errors[0].kind, DataErrorKind::Syntax);
        assert_eq!(read(&doc(5, "]}"), 5).unwrap().rows.len(), 5);
    }

    #[test]
    fn rows_before_columns_and_bad_cells_are_found_with_their_lines() {
        let text = "{\"rows\": [\n[0, 1],\n[1, \"x\"],\n[2],\n[3, null]\n],\n\"columns\": [{\"name\": \"time\", \"unit\": \"s\"}, {\"name\": \"F\", \"unit\": \"N\"}]}";
        let t = read(text, 10).unwrap();
        assert_eq!(t.rows.len(), 3);
        assert_eq!(t.rows.get(2).line, 5);
        assert_eq!(t.problems.len(), 1);
        assert_eq!(t.problems[0].line, Some(4));
        assert_eq!(t.bad_counts, [0, 2]);
        let rows: Vec<usize> = t.bad_cells.iter().map(|b| b.row).collect();
        assert_eq!(rows, [1, 2]);
        assert_eq!(t.bad_cells[0].message, "rows[1][1]: \"x\" is not a number");
        assert_eq!(t.bad_cells[1].message, "rows[3][1]: null (missing value)");
    }

    #[test]
    fn a_long_cell_is_quoted_short_and_too_much_metadata_stops_the_stream() {
        let long = "y".repeat(100_000);
        let t = read(&doc(1, &format!(",[1, \"{long}\"]]}}")), 10).unwrap();
        let message = &t.bad_cells[0].message;
        assert!(
            message.len() < 600 && message.contains("more characters"),
            "{message}"
        );
        let big = "z".repeat(MAX_META_BYTES + 1);
        let e = read(&doc(1, &format!("], \"note\": [\"{big}\"], oops")), 10).unwrap_err();
        assert!(e.errors[0].message.contains("metadata"), "{:?}", e.errors);
    }

    #[test]
    fn too_many_columns_or_a_too_long_name_is_refused_naming_the_column() {
        let long = "n".repeat(5000);
        let text = format!(
            "{{\"columns\": [{{\"name\": \"time\", \"unit\": \"s\"}}, {{\"name\": \"{long}\", \"unit\": \"N\"}}], \"rows\": [[0, 1]]}}"
        );
        let e = read(&text, 10).unwrap_err();
        assert_eq!(
            e.errors[0].field.as_deref(),
            Some("column 2"),
            "{:?}",
            e.errors
        );
        let many: Vec<String> = (0..=super::super::table::MAX_COLUMNS)
            .map(|k| format!("{{\"name\": \"c{k}\", \"unit\": \"\"}}"))
            .collect();
        let text = format!("{{\"columns\": [{}], \"rows\": [[0]]}}", many.join(","));
        let e = read(&text, 10).unwrap_err();
        assert_eq!(
            e.errors[0].field.as_deref(),
            Some("columns"),
            "{:?}",
            e.errors
        );
    }
}
