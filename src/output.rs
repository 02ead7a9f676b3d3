//! Writing a job's results: CSV (one row per point, the core columns first) and JSON (the
//! same series as columns per angle, plus the spec, summary, accuracy and timing).

use std::io::{self, Write};

use serde::Serialize;
use serde::ser::SerializeMap;

use crate::engine::Report;
use crate::job::JobSpec;
use crate::series::{Point, unit};

/// Shortest representation that reads back to the same f64 ("3.54211", "1e-20", "1e20"), with
/// `nan` for a non-finite value. One buffer serves every number a writer prints.
///
/// Żmij (the `zmij` crate, in the tree through serde_json) finds the same shortest digits as
/// Ryū at a fraction of the cost, which is most of a model job's run time; it spells positive
/// exponents `1e+20` where Ryū, and so every file shearlab has written, says `1e20`, so the
/// sign is dropped (a test checks both agree on every class of value).
#[derive(Default)]
pub struct ShortestF64 {
    digits: zmij::Buffer,
    respelled: String,
}

impl ShortestF64 {
    pub fn new() -> Self {
        Self::default()
    }

    /// `x` in shortest round-trip form.
    pub fn format(&mut self, x: f64) -> &str {
        if !x.is_finite() {
            return "nan";
        }
        let Self { digits, respelled } = self;
        let s = digits.format_finite(x);
        // Below 1e16 the form is positional or has a negative exponent: no sign to drop.
        if x.abs() < 1e16 {
            return s;
        }
        match s.split_once("e+") {
            None => s,
            Some((mantissa, exponent)) => {
                respelled.clear();
                respelled.push_str(mantissa);
                respelled.push('e');
                respelled.push_str(exponent);
                respelled
            }
        }
    }
}

/// Shortest round-trip form of `x` (see [`ShortestF64`]).
pub fn fmt_f64(buf: &mut ShortestF64, x: f64) -> &str {
    buf.format(x)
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
    csv_row_with(&mut ShortestF64::new(), p, out)
}

/// [`csv_row`] with the caller's number buffer (for writers of many rows).
pub fn csv_row_with(numbers: &mut ShortestF64, p: &Point, out: &mut String) {
    for (i, v) in p.values().into_iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        if let Some(v) = v {
            out.push_str(numbers.format(v));
        }
    }
}

/// One row as a JSON array; a missing value is `null`.
pub fn json_row(p: &Point, out: &mut String) {
    json_row_with(&mut ShortestF64::new(), p, out)
}

/// [`json_row`] with the caller's number buffer (for writers of many rows).
pub fn json_row_with(numbers: &mut ShortestF64, p: &Point, out: &mut String) {
    out.push('[');
    for (i, v) in p.values().into_iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        match v {
            Some(v) if v.is_finite() => out.push_str(numbers.format(v)),
            _ => out.push_str("null"),
        }
    }
    out.push(']');
}

/// The whole series as CSV: header, then every angle's points in order. Blocks of rows are
/// formatted in parallel (numbers are most of a model job's run time) and written in order.
pub fn write_csv(report: &Report, w: &mut dyn Write) -> io::Result<()> {
    use rayon::prelude::*;
    const ROWS_PER_BLOCK: usize = 2048;
    // Bounds the text held at once to about 16 blocks (≈ 9 MB), whatever the series' length.
    const BLOCKS_AT_ONCE: usize = 16;
    w.write_all(format!("{}\n", csv_header()).as_bytes())?;
    let points: Vec<&Point> = report.angles.iter().flat_map(|a| &a.points).collect();
    for window in points.chunks(ROWS_PER_BLOCK * BLOCKS_AT_ONCE) {
        let blocks: Vec<String> = window
            .par_chunks(ROWS_PER_BLOCK)
            .map(|rows| {
                let mut numbers = ShortestF64::new();
                let mut block = String::with_capacity(rows.len() * 280);
                for p in rows {
                    csv_row_with(&mut numbers, p, &mut block);
                    block.push('\n');
                }
                block
            })
            .collect();
        for block in &blocks {
            w.write_all(block.as_bytes())?;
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

#[derive(Serialize)]
struct JsonReport<'a> {
    shearlab_version: &'static str,
    spec: &'a JobSpec,
    spec_hash: &'a str,
    eta12_ss: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    eta12_ss_parts: Option<crate::dem::job::ViscosityParts>,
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
        eta12_ss_parts: report.eta12_ss_parts,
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

#[cfg(test)]
mod tests {
    use super::ShortestF64;

    /// Ryū is the second method: every file shearlab wrote before used it, byte for byte.
    fn same_as_ryu(x: f64) {
        let mut ours = ShortestF64::new();
        let mut ryu = ryu::Buffer::new();
        let expected = if x.is_finite() {
            ryu.format_finite(x)
        } else {
            "nan"
        };
        let got = ours.format(x);
        assert_eq!(got, expected, "bits {:#018x}", x.to_bits());
        if x.is_finite() {
            assert_eq!(got.parse::<f64>().unwrap().to_bits(), x.to_bits(), "{got}");
        }
    }

    #[test]
    fn every_class_of_value_is_spelled_as_ryu_spells_it() {
        let edges = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.1,
            1.0 / 3.0,
            3.54211,
            1e-5,
            1e-7,
            123456.0,
            1e15,
            9.999999999999998e15,
            1e16,
            1.2345e16,
            1e21,
            1e22,
            1e23,
            -1.5e300,
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
            f64::from_bits(0x000f_ffff_ffff_ffff), // the largest subnormal
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for x in edges {
            same_as_ryu(x);
        }
        // Every decade, both signs, and a million bit patterns (xorshift, fixed seed).
        for e in -324..=308 {
            for m in [1.0, 1.5, 9.87654321] {
                same_as_ryu(m * 10f64.powi(e));
                same_as_ryu(-m * 10f64.powi(e));
            }
        }
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        for _ in 0..1_000_000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            same_as_ryu(f64::from_bits(state));
        }
    }

    #[test]
    fn one_buffer_serves_many_numbers() {
        let mut numbers = ShortestF64::new();
        let big = numbers.format(2.5e30).to_owned();
        assert_eq!(big, "2.5e30");
        assert_eq!(numbers.format(0.25), "0.25");
        assert_eq!(numbers.format(-7e100), "-7e100");
    }
}
