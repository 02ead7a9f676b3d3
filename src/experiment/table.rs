//! The three input formats, read into one [`Table`] of numbers with the column names and
//! units as the file gives them:
//!
//! 1. CSV: a header row, a units row, data rows; delimiter `,` or `;` (a `;` file may use a
//!    decimal comma). Lines before the header are kept as metadata.
//! 2. Instrument text exports: tab-separated blocks, each with optional `key<TAB>value` (or
//!    `key: value`) metadata lines, a header row, a units row and data rows; blocks are
//!    separated by blank lines and must have the same columns. A block's metadata may give
//!    its angle (`theta_deg`).
//! 3. This service's JSON export form: `{"columns": [{"name", "unit"}], "rows": [[...]]}`
//!    (other top-level keys are kept as metadata).
//!
//! The header row is the first row naming a time column. The decimal separator is detected
//! from the data: `.` or `,` (never both, never `1,234`-like numbers only: those could be
//! thousands); when the file cannot tell, the caller must say (`decimal`).

use serde::{Deserialize, Serialize};

use super::{DataError, DataErrorKind, line_col};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    Csv,
    InstrumentText,
    Json,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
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

/// A column as the file names it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Column {
    pub name: String,
    pub unit: String,
    /// Field number, 1-based.
    pub field: usize,
}

/// Metadata of a block (lines before its header).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Block {
    /// Line of its header row.
    pub line: usize,
    pub meta: Vec<(String, String)>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub line: usize,
    pub block: usize,
    pub values: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub format: Format,
    pub delimiter: Option<char>,
    /// The decimal separator used (`None`: the numbers have no fractional part).
    pub decimal: Option<Decimal>,
    pub columns: Vec<Column>,
    pub blocks: Vec<Block>,
    pub rows: Vec<Row>,
}

/// Is this header cell a time column? (Identifies the header row.)
pub type IsTime<'a> = &'a dyn Fn(&str) -> bool;

/// Read `text` (already decoded). `decimal`: the caller's word, `None` to detect.
pub fn parse(
    text: &str,
    decimal: Option<Decimal>,
    is_time: IsTime<'_>,
    max_rows: usize,
) -> Result<Table, DataError> {
    if text.trim().is_empty() {
        return Err(DataError::new(DataErrorKind::Empty, "the file is empty"));
    }
    if text.trim_start().starts_with('{') {
        return json(text, max_rows);
    }
    delimited(text, decimal, is_time, max_rows)
}

fn strip_cell(s: &str) -> &str {
    let s = s.trim();
    s.strip_prefix('"')
        .and_then(|t| t.strip_suffix('"'))
        .unwrap_or(s)
        .trim()
}

/// A unit cell: `mN`, `[mN]`, `(mN)`.
fn strip_unit(s: &str) -> String {
    let s = strip_cell(s);
    let inner = s
        .strip_prefix('[')
        .and_then(|t| t.strip_suffix(']'))
        .or_else(|| s.strip_prefix('(').and_then(|t| t.strip_suffix(')')))
        .unwrap_or(s);
    inner.trim().to_string()
}

enum State {
    Seeking,
    Units(Vec<String>, usize),
    Data,
}

fn delimited(
    text: &str,
    decimal: Option<Decimal>,
    is_time: IsTime<'_>,
    max_rows: usize,
) -> Result<Table, DataError> {
    let syntax = |m: String| DataError::new(DataErrorKind::Syntax, m);
    let mut delimiter: Option<char> = None;
    let mut columns: Vec<Column> = Vec::new();
    let mut blocks: Vec<Block> = Vec::new();
    let mut meta: Vec<(String, String)> = Vec::new();
    // Data cells kept as text until the decimal separator is known: (line, block, cells).
    let mut data: Vec<(usize, usize, Vec<&str>)> = Vec::new();
    let mut state = State::Seeking;
    let mut header_cells: Vec<String> = Vec::new();
    for (k, raw) in text.split('\n').enumerate() {
        let line = k + 1;
        let l = raw.strip_suffix('\r').unwrap_or(raw);
        if l.trim().is_empty() {
            match state {
                State::Units(_, at) => {
                    return Err(syntax(format!(
                        "the header row at line {at} has no units row after it"
                    ))
                    .at(line, None));
                }
                State::Data => state = State::Seeking,
                State::Seeking => {}
            }
            continue;
        }
        match state {
            State::Seeking => {
                let candidates: &[char] = match delimiter {
                    Some(d) => &[d][..],
                    None => &['\t', ';', ','][..],
                };
                let header = candidates.iter().find_map(|&d| {
                    let cells: Vec<String> =
                        l.split(d).map(|c| strip_cell(c).to_string()).collect();
                    (cells.len() > 1 && cells.iter().any(|c| is_time(c))).then_some((d, cells))
                });
                match header {
                    Some((d, cells)) => {
                        delimiter = Some(d);
                        header_cells = cells.clone();
                        state = State::Units(cells, line);
                    }
                    None => {
                        let (key, value) = match l.split_once('\t').or_else(|| l.split_once(':')) {
                            Some((k, v)) => (k, v),
                            None => (l, ""),
                        };
                        meta.push((strip_cell(key).to_string(), strip_cell(value).to_string()));
                    }
                }
            }
            State::Units(names, at) => {
                let d = delimiter.unwrap_or(',');
                let units: Vec<String> = l.split(d).map(strip_unit).collect();
                if units.len() != names.len() {
                    return Err(syntax(format!(
                        "the units row has {} fields, the header row (line {at}) {}",
                        units.len(),
                        names.len()
                    ))
                    .at(line, None));
                }
                let cols: Vec<Column> = names
                    .iter()
                    .zip(units)
                    .enumerate()
                    .map(|(i, (name, unit))| Column {
                        name: name.clone(),
                        unit,
                        field: i + 1,
                    })
                    .collect();
                if blocks.is_empty() {
                    columns = cols;
                } else if cols
                    .iter()
                    .map(|c| (&c.name, &c.unit))
                    .ne(columns.iter().map(|c| (&c.name, &c.unit)))
                {
                    return Err(DataError::new(
                        DataErrorKind::Column,
                        format!(
                            "this block's columns ({}) differ from the first block's ({})",
                            describe(&cols),
                            describe(&columns)
                        ),
                    )
                    .at(at, None));
                }
                blocks.push(Block {
                    line: at,
                    meta: std::mem::take(&mut meta),
                });
                state = State::Data;
            }
            State::Data => {
                let d = delimiter.unwrap_or(',');
                let cells: Vec<&str> = l.split(d).collect();
                if cells.len() != header_cells.len() {
                    return Err(syntax(format!(
                        "{} fields where the header has {}",
                        cells.len(),
                        header_cells.len()
                    ))
                    .at(line, Some(cells.len().min(header_cells.len()) + 1)));
                }
                if data.len() >= max_rows {
                    return Err(DataError::new(
                        DataErrorKind::TooLarge,
                        format!("more than {max_rows} data rows"),
                    )
                    .at(line, None));
                }
                data.push((line, blocks.len() - 1, cells));
            }
        }
    }
    if let State::Units(_, at) = state {
        return Err(syntax("the header row has no units row after it".into()).at(at, None));
    }
    if blocks.is_empty() {
        return Err(syntax(
            "no header row: no line names a time column (time, t) with other columns beside it"
                .into(),
        )
        .at(1, None));
    }
    if data.is_empty() {
        return Err(
            DataError::new(DataErrorKind::Empty, "no data rows after the units row")
                .at(blocks[0].line + 2, None),
        );
    }
    let delimiter = delimiter.unwrap_or(',');
    let decimal = detect_decimal(&data, decimal, delimiter)?;
    let mut rows = Vec::with_capacity(data.len());
    for (line, block, cells) in &data {
        let mut values = Vec::with_capacity(cells.len());
        for (i, c) in cells.iter().enumerate() {
            let v = number(c, decimal).map_err(|m| {
                DataError::new(DataErrorKind::Value, m)
                    .at(*line, Some(i + 1))
                    .field(columns[i].name.clone())
            })?;
            values.push(v);
        }
        rows.push(Row {
            line: *line,
            block: *block,
            values,
        });
    }
    Ok(Table {
        format: if delimiter == '\t' {
            Format::InstrumentText
        } else {
            Format::Csv
        },
        delimiter: Some(delimiter),
        decimal,
        columns,
        blocks,
        rows,
    })
}

fn describe(cols: &[Column]) -> String {
    cols.iter()
        .map(|c| format!("{} [{}]", c.name, c.unit))
        .collect::<Vec<_>>()
        .join(", ")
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

type Cells<'a> = [(usize, usize, Vec<&'a str>)];

/// The decimal separator of the data cells: the caller's if given (and then every cell must
/// agree), else the one the cells show; both, or only thousands-like commas, is ambiguous.
fn detect_decimal(
    data: &Cells<'_>,
    asked: Option<Decimal>,
    delimiter: char,
) -> Result<Option<Decimal>, DataError> {
    let ambiguous = |m: String| DataError::new(DataErrorKind::Ambiguous, m);
    let mut comma: Option<(usize, usize)> = None;
    let mut point: Option<(usize, usize)> = None;
    let mut comma_clear = false;
    for (line, _, cells) in data {
        for (i, raw) in cells.iter().enumerate() {
            let c = strip_cell(raw);
            let (has_c, has_p) = (c.contains(','), c.contains('.'));
            if has_c && has_p {
                return Err(ambiguous(format!(
                    "{c:?} has both ',' and '.': thousands separators are not accepted"
                ))
                .at(*line, Some(i + 1)));
            }
            if has_c {
                comma.get_or_insert((*line, i + 1));
                comma_clear |= !thousands_like(c);
            }
            if has_p {
                point.get_or_insert((*line, i + 1));
            }
        }
    }
    debug_assert!(delimiter != ',' || comma.is_none());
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

/// One number; NaN, infinities and empty cells are refused.
fn number(raw: &str, decimal: Option<Decimal>) -> Result<f64, String> {
    let s = strip_cell(raw);
    if s.is_empty() {
        return Err("empty value".into());
    }
    let parsed = if decimal == Some(Decimal::Comma) {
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

#[derive(Deserialize)]
struct JsonColumn {
    name: String,
    unit: String,
}

#[derive(Deserialize)]
struct JsonDoc {
    columns: Vec<JsonColumn>,
    rows: Vec<Vec<serde_json::Value>>,
    #[serde(flatten)]
    meta: serde_json::Map<String, serde_json::Value>,
}

fn json(text: &str, max_rows: usize) -> Result<Table, DataError> {
    let de = &mut serde_json::Deserializer::from_str(text);
    let doc: JsonDoc = serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        DataError::new(
            DataErrorKind::Syntax,
            format!("JSON export form: {path}: {inner}"),
        )
        .at(inner.line().max(1), Some(inner.column().max(1)))
    })?;
    if doc.rows.len() > max_rows {
        return Err(DataError::new(
            DataErrorKind::TooLarge,
            format!("{} rows is more than {max_rows}", doc.rows.len()),
        ));
    }
    let lines = row_lines(text);
    let columns: Vec<Column> = doc
        .columns
        .into_iter()
        .enumerate()
        .map(|(i, c)| Column {
            name: c.name,
            unit: c.unit,
            field: i + 1,
        })
        .collect();
    if doc.rows.is_empty() {
        let (l, _) = line_col(text, text.find("\"rows\"").unwrap_or(0));
        return Err(DataError::new(DataErrorKind::Empty, "no rows").at(l, None));
    }
    let mut rows = Vec::with_capacity(doc.rows.len());
    for (k, row) in doc.rows.iter().enumerate() {
        let line = lines.get(k).copied().unwrap_or(1);
        if row.len() != columns.len() {
            return Err(DataError::new(
                DataErrorKind::Syntax,
                format!(
                    "rows[{k}] has {} values for {} columns",
                    row.len(),
                    columns.len()
                ),
            )
            .at(line, Some(row.len().min(columns.len()) + 1)));
        }
        let mut values = Vec::with_capacity(row.len());
        for (i, v) in row.iter().enumerate() {
            let x = match v {
                serde_json::Value::Number(n) => n.as_f64().filter(|x| x.is_finite()),
                _ => None,
            };
            let Some(x) = x else {
                let what = if v.is_null() {
                    "null (missing value)".to_string()
                } else {
                    format!("{v} is not a number")
                };
                return Err(DataError::new(
                    DataErrorKind::Value,
                    format!("rows[{k}][{i}]: {what}"),
                )
                .at(line, Some(i + 1))
                .field(columns[i].name.clone()));
            };
            values.push(x);
        }
        rows.push(Row {
            line,
            block: 0,
            values,
        });
    }
    let meta = doc
        .meta
        .into_iter()
        .map(|(k, v)| {
            let v = match v {
                serde_json::Value::String(s) => s,
                other => other.to_string(),
            };
            (k, v)
        })
        .collect();
    Ok(Table {
        format: Format::Json,
        delimiter: None,
        decimal: None,
        columns,
        blocks: vec![Block { line: 1, meta }],
        rows,
    })
}

/// Line on which each element of the top-level `"rows"` array starts (a light scan: JSON
/// values carry no positions once parsed).
fn row_lines(text: &str) -> Vec<usize> {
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

    fn is_time(s: &str) -> bool {
        s.eq_ignore_ascii_case("time")
    }

    #[test]
    fn decimal_commas_are_detected_and_ambiguity_refused() {
        let t = parse("time;F\ns;N\n0,5;1,25\n1,0;2\n", None, &is_time, 100).unwrap();
        assert_eq!(t.decimal, Some(Decimal::Comma));
        assert_eq!(t.rows[0].values, vec![0.5, 1.25]);
        let e = parse("time;F\ns;N\n1,250;1,500\n", None, &is_time, 100).unwrap_err();
        assert_eq!(
            (e.kind, e.line, e.column),
            (DataErrorKind::Ambiguous, Some(3), Some(1))
        );
        let t = parse(
            "time;F\ns;N\n1,250;1,500\n",
            Some(Decimal::Comma),
            &is_time,
            100,
        )
        .unwrap();
        assert_eq!(t.rows[0].values, vec![1.25, 1.5]);
        let e = parse("time;F\ns;N\n0,5;1.5\n", None, &is_time, 100).unwrap_err();
        assert_eq!(
            (e.kind, e.line, e.column),
            (DataErrorKind::Ambiguous, Some(3), Some(1))
        );
    }

    #[test]
    fn json_rows_know_their_lines() {
        let text = "{\"columns\": [{\"name\": \"time\", \"unit\": \"s\"}],\n \"rows\": [\n [0.0],\n [null]\n]}";
        let e = parse(text, None, &is_time, 100).unwrap_err();
        assert_eq!(
            (e.kind, e.line, e.column),
            (DataErrorKind::Value, Some(4), Some(1))
        );
    }
}
