//! Writing a job's results: CSV (one row per point, the core columns first) and JSON (the
//! same series as columns per angle, plus the spec, summary, accuracy and timing).

use std::io::{self, Write};

use serde::Serialize;
use serde::ser::SerializeMap;

use crate::engine::Report;
use crate::job::JobSpec;
use crate::series::{Point, unit};

/// Shortest representation that reads back to the same f64 ("3.54211", "1e-20").
pub fn fmt_f64(buf: &mut ryu::Buffer, x: f64) -> &str {
    if x.is_finite() {
        buf.format_finite(x)
    } else {
        "nan"
    }
}

/// All column names of the CSV, in order.
pub fn csv_columns() -> impl Iterator<Item = &'static str> {
    crate::series::columns()
}

/// Header row of the CSV.
pub fn csv_header() -> String {
    csv_columns().collect::<Vec<_>>().join(",")
}

/// One CSV row (no newline); a value the source does not have is an empty field.
pub fn csv_row(p: &Point, out: &mut String) {
    let mut buf = ryu::Buffer::new();
    for (i, v) in p.values().into_iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        if let Some(v) = v {
            out.push_str(fmt_f64(&mut buf, v));
        }
    }
}

/// One row as a JSON array; a missing value is `null`.
pub fn json_row(p: &Point, out: &mut String) {
    let mut buf = ryu::Buffer::new();
    out.push('[');
    for (i, v) in p.values().into_iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        match v {
            Some(v) if v.is_finite() => out.push_str(buf.format_finite(v)),
            _ => out.push_str("null"),
        }
    }
    out.push(']');
}

/// The whole series as CSV: header, then every angle's points in order.
pub fn write_csv(report: &Report, w: &mut dyn Write) -> io::Result<()> {
    writeln!(w, "{}", csv_header())?;
    let mut line = String::with_capacity(256);
    for angle in &report.angles {
        for p in &angle.points {
            line.clear();
            csv_row(p, &mut line);
            line.push('\n');
            w.write_all(line.as_bytes())?;
        }
    }
    Ok(())
}

/// The points of one angle as named columns (strain, eta12, ...), in CSV order.
struct Columns<'a>(&'a [Point]);

impl Serialize for Columns<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(None)?;
        for (k, name) in csv_columns().enumerate().skip(1) {
            let column: Vec<Option<f64>> = self.0.iter().map(|p| p.values()[k]).collect();
            map.serialize_entry(name, &column)?;
        }
        map.end()
    }
}

#[derive(Serialize)]
struct ColumnInfo {
    name: &'static str,
    unit: &'static str,
}

#[derive(Serialize)]
struct JsonAngle<'a> {
    theta_deg: f64,
    jam: Option<crate::model::Jam>,
    points: usize,
    columns: Columns<'a>,
}

/// The hydrodynamic/contact split of a steady value.
#[derive(Serialize)]
struct Parts {
    hydrodynamic: f64,
    contact: f64,
}

#[derive(Serialize)]
struct JsonReport<'a> {
    shearlab_version: &'static str,
    spec: &'a JobSpec,
    spec_hash: &'a str,
    eta12_ss: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    eta12_ss_parts: Option<Parts>,
    columns: Vec<ColumnInfo>,
    series: Vec<JsonAngle<'a>>,
    summary: &'a crate::analysis::Summary,
    accuracy: &'a crate::engine::Accuracy,
    timing: &'a crate::engine::Timing,
}

/// The JSON document of a run.
pub fn write_json(spec: &JobSpec, report: &Report, w: &mut dyn Write) -> io::Result<()> {
    let doc = JsonReport {
        shearlab_version: env!("CARGO_PKG_VERSION"),
        spec,
        spec_hash: &report.spec_hash,
        eta12_ss: report.eta12_ss,
        eta12_ss_parts: report.eta12_ss_parts.map(|(hydrodynamic, contact)| Parts {
            hydrodynamic,
            contact,
        }),
        columns: csv_columns()
            .map(|name| ColumnInfo {
                name,
                unit: unit(name),
            })
            .collect(),
        series: report
            .angles
            .iter()
            .map(|a| JsonAngle {
                theta_deg: a.theta_deg,
                jam: a.jam,
                points: a.points.len(),
                columns: Columns(&a.points),
            })
            .collect(),
        summary: &report.summary,
        accuracy: &report.accuracy,
        timing: &report.timing,
    };
    serde_json::to_writer_pretty(&mut *w, &doc).map_err(io::Error::other)?;
    writeln!(w)
}
