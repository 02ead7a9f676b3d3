//! TA Instruments TRIOS's JSON export (TRIOS 5 on; docs/experiments-files.md "TRIOS JSON
//! export"): one document for a whole experiment, `Results` → a classification
//! (`Processed`) → `ResultsSteps` (each step's `Id` and `Name`), `ColumnHeaders` (each
//! column's key, `DisplayName`, `ValueType` and `Unit.Name`) and `Rows` (objects keyed by
//! the column keys, each with its `Results Step Id`).
//!
//! Each run of rows of one step is a block named by the step (`Peak hold - 1`), with the
//! columns that step's rows fill, in the export's order, named and united as the headers
//! say; text columns (`Status bits`, `Date and time`) are raw, never numbers.

use std::collections::HashMap;
use std::fmt;

use serde::Deserialize;
use serde::de::{MapAccess, Visitor};

use super::structured::{Builder, Cell, element_lines};
use super::table::{Format, Table, UnitSource};
use super::{DataError, DataErrorKind, Rejected, line_col};

/// An object's entries in the document's order (serde_json's maps sort their keys).
struct Ordered<T>(Vec<(String, T)>);

impl<'de, T: Deserialize<'de>> Deserialize<'de> for Ordered<T> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<T>(std::marker::PhantomData<T>);
        impl<'de, T: Deserialize<'de>> Visitor<'de> for V<T> {
            type Value = Ordered<T>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("an object")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> Result<Self::Value, A::Error> {
                let mut out = Vec::with_capacity(m.size_hint().unwrap_or(0));
                while let Some((k, v)) = m.next_entry()? {
                    out.push((k, v));
                }
                Ok(Ordered(out))
            }
        }
        d.deserialize_map(V(std::marker::PhantomData))
    }
}

#[derive(Deserialize)]
struct Named {
    #[serde(rename = "Name", default)]
    name: Option<String>,
}

#[derive(Deserialize)]
struct Doc {
    #[serde(rename = "Results")]
    results: Ordered<Classification>,
    #[serde(rename = "Sample", default)]
    sample: Option<Named>,
    #[serde(rename = "Procedure", default)]
    procedure: Option<Named>,
}

#[derive(Deserialize)]
struct Classification {
    #[serde(rename = "ResultsSteps", default)]
    steps: Vec<Step>,
    #[serde(rename = "ColumnHeaders")]
    headers: Ordered<Header>,
    #[serde(rename = "Rows")]
    rows: Vec<Ordered<serde_json::Value>>,
}

#[derive(Deserialize)]
struct Step {
    #[serde(rename = "Id")]
    id: String,
    #[serde(rename = "Name", default)]
    name: Option<String>,
}

#[derive(Deserialize)]
struct Header {
    #[serde(rename = "DisplayName", default)]
    display_name: Option<String>,
    #[serde(rename = "Unit", default)]
    unit: Option<Named>,
}

/// The key of the column that ties each row to its step.
const STEP_ID: &str = "Results Step Id";

/// The classification read: `Processed` (what TRIOS shows, with the user's edits) when
/// there is one, else the first.
const PREFERRED: &str = "Processed";

/// Is this JSON document a TRIOS export (a `Results` object, no `columns` of this
/// service's form)? A cheap pass that builds nothing.
pub(super) fn is_trios(text: &str) -> bool {
    #[derive(Deserialize)]
    struct Probe {
        #[serde(rename = "Results", default)]
        results: Option<serde::de::IgnoredAny>,
        #[serde(default)]
        columns: Option<serde::de::IgnoredAny>,
    }
    serde_json::from_str::<Probe>(text).is_ok_and(|p| p.results.is_some() && p.columns.is_none())
}

/// Read a TRIOS JSON export into one block per step.
pub(super) fn read(text: &str, max_rows: usize) -> Result<Table, Rejected> {
    let de = &mut serde_json::Deserializer::from_str(text);
    let doc: Doc = serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        Rejected::from(
            DataError::new(
                DataErrorKind::Syntax,
                format!("TRIOS JSON export: {path}: {inner}"),
            )
            .at(inner.line().max(1), Some(inner.column().max(1))),
        )
    })?;
    let Doc {
        results,
        sample,
        procedure,
    } = doc;
    let n = results.0.len();
    let Some(k) = results
        .0
        .iter()
        .position(|(c, _)| c == PREFERRED)
        .or((n > 0).then_some(0))
    else {
        let (l, c) = line_col(text, text.find("\"Results\"").unwrap_or(0));
        return Err(DataError::new(
            DataErrorKind::Empty,
            "no table: a TA TRIOS JSON export whose Results hold no classification \
             (Processed) of rows",
        )
        .at(l, Some(c))
        .field("Results")
        .into());
    };
    let (class, results) = results.0.into_iter().nth(k).expect("k < n");
    let lines = element_lines(text, &["Results", &class, "Rows"]);
    let steps: HashMap<&str, Option<&str>> = results
        .steps
        .iter()
        .map(|s| (s.id.as_str(), s.name.as_deref()))
        .collect();
    let mut meta = vec![("Results".to_string(), class.clone())];
    for (key, named) in [("Sample", &sample), ("Procedure", &procedure)] {
        if let Some(name) = named.as_ref().and_then(|n| n.name.clone()) {
            meta.push((key.to_string(), name));
        }
    }
    let mut b = Builder::new(Format::TriosJson, max_rows);
    let rows = &results.rows;
    let step_of = |r: &Ordered<serde_json::Value>| -> Option<String> {
        r.0.iter()
            .find(|(k, _)| k == STEP_ID)
            .and_then(|(_, v)| v.as_str().map(str::to_string))
    };
    let mut start = 0;
    while start < rows.len() {
        let step = step_of(&rows[start]);
        let end = (start..rows.len())
            .find(|&i| step_of(&rows[i]) != step)
            .unwrap_or(rows.len());
        let run = &rows[start..end];
        // The step's columns: those its rows fill, in the headers' order.
        let keys: Vec<&(String, Header)> = results
            .headers
            .0
            .iter()
            .filter(|(k, _)| k != STEP_ID)
            .filter(|(k, _)| {
                run.iter()
                    .any(|r| r.0.iter().any(|(rk, v)| rk == k && !v.is_null()))
            })
            .collect();
        let columns: Vec<(String, String)> = keys
            .iter()
            .map(|(k, h)| {
                (
                    h.display_name.clone().unwrap_or_else(|| k.clone()),
                    h.unit
                        .as_ref()
                        .and_then(|u| u.name.clone())
                        .unwrap_or_default(),
                )
            })
            .collect();
        let name = step.as_deref().map(|id| {
            steps
                .get(id)
                .copied()
                .flatten()
                .map_or_else(|| id.to_string(), str::to_string)
        });
        let mut block_meta = meta.clone();
        if let Some(id) = &step {
            block_meta.push((STEP_ID.to_string(), id.clone()));
        }
        let line_of = |i: usize| lines.get(i).copied().unwrap_or(1);
        b.block(name, line_of(start), block_meta, &columns, UnitSource::Json);
        for (i, row) in run.iter().enumerate() {
            let k = start + i;
            let cells = keys
                .iter()
                .map(|(key, _)| cell(k, key, row.0.iter().find(|(rk, _)| rk == key)))
                .collect();
            b.row(line_of(k), cells)?;
        }
        start = end;
    }
    b.finish(|| {
        let (l, c) = line_col(text, text.find("\"Rows\"").unwrap_or(0));
        DataError::new(
            DataErrorKind::Empty,
            format!("no table: a TA TRIOS JSON export whose Results.{class}.Rows are empty"),
        )
        .at(l, Some(c))
        .field("Rows")
    })
}

/// Row `k`'s cell of column `key`.
fn cell(k: usize, key: &str, v: Option<&(String, serde_json::Value)>) -> Cell {
    let place = format!("Rows[{k}][{key:?}]");
    match v.map(|(_, v)| v) {
        Some(serde_json::Value::Number(n)) => match n.as_f64().filter(|x| x.is_finite()) {
            Some(x) => Cell::Number(x, n.to_string()),
            None => Cell::Bad {
                written: n.to_string(),
                message: format!("{place}: {n} is not a finite number"),
            },
        },
        Some(serde_json::Value::String(s)) => Cell::Bad {
            written: s.clone(),
            message: format!("{place}: {s:?} is not a number"),
        },
        None | Some(serde_json::Value::Null) => Cell::Bad {
            written: String::new(),
            message: format!("{place}: no value"),
        },
        Some(other) => Cell::Bad {
            written: other.to_string(),
            message: format!("{place}: {other} is not a number"),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_of_two_steps_are_two_blocks_with_their_own_columns() {
        let text = r#"{"Schema": {"Url": "x"},
 "Sample": {"Name": "PS 45 %"},
 "Results": {"Processed": {
  "ResultsSteps": [{"Id": "a", "Name": "Peak hold - 1"}, {"Id": "b", "Name": "Flow sweep - 2"}],
  "ColumnHeaders": {
   "Step time_s": {"DisplayName": "Step time", "ValueType": "Number", "Unit": {"Name": "s"}},
   "Stress_Pa": {"DisplayName": "Stress", "ValueType": "Number", "Unit": {"Name": "Pa"}},
   "Tan(delta)": {"DisplayName": "Tan(delta)", "ValueType": "Number"},
   "Status bits": {"DisplayName": "Status bits", "ValueType": "Text"},
   "Results Step Id": {"DisplayName": "Results Step Id", "ValueType": "Uuid"}},
  "Rows": [
   {"Step time_s": 0.5, "Stress_Pa": 1.25, "Status bits": "0x100", "Results Step Id": "a"},
   {"Step time_s": 1.0, "Stress_Pa": 1.5, "Status bits": "0x100", "Results Step Id": "a"},
   {"Step time_s": 0.5, "Tan(delta)": 0.9, "Results Step Id": "b"}
  ]}}}"#;
        assert!(is_trios(text));
        assert!(!is_trios(r#"{"columns": [], "rows": [], "Results": 1}"#));
        let t = read(text, 100).unwrap();
        assert_eq!(t.blocks.len(), 2);
        let names: Vec<_> = t.blocks.iter().map(|b| b.name.clone().unwrap()).collect();
        assert_eq!(names, ["Peak hold - 1", "Flow sweep - 2"]);
        let cols = |b: usize| -> Vec<(String, String)> {
            t.blocks[b]
                .columns
                .iter()
                .map(|&c| (t.columns[c].name.clone(), t.columns[c].unit.clone()))
                .collect()
        };
        let s = |a: &str, b: &str| (a.to_string(), b.to_string());
        assert_eq!(
            cols(0),
            [s("Step time", "s"), s("Stress", "Pa"), s("Status bits", "")]
        );
        assert_eq!(cols(1), [s("Step time", "s"), s("Tan(delta)", "")]);
        assert_eq!((t.blocks[0].line, t.blocks[1].line), (12, 14));
        assert_eq!(t.rows.get(1).values[1], 1.5);
        assert_eq!(t.rows.get(2).line, 14);
        // The status text is a raw cell, not a number.
        assert_eq!(t.bad_counts[2], 2);
        assert!(t.bad_cells[0].message.contains("Rows[0][\"Status bits\"]"));
        assert!(
            t.blocks[0]
                .meta
                .contains(&("Sample".to_string(), "PS 45 %".to_string()))
        );
    }

    #[test]
    fn a_broken_export_names_its_path_and_an_empty_one_says_what_it_is() {
        let e = read(
            r#"{"Results": {"Processed": {"ColumnHeaders": {}, "Rows": 3}}}"#,
            10,
        )
        .unwrap_err();
        assert_eq!(e.errors[0].kind, DataErrorKind::Syntax);
        assert!(
            e.errors[0].message.contains("Results.Processed.Rows"),
            "{e:?}"
        );
        let e = read(
            "{\"Results\": {\"Processed\": {\"ColumnHeaders\": {},\n \"Rows\": []}}}",
            10,
        )
        .unwrap_err();
        assert_eq!(
            (e.errors[0].kind, e.errors[0].line),
            (DataErrorKind::Empty, Some(2))
        );
        assert!(e.errors[0].message.contains("TRIOS JSON export"));
    }
}
