//! Compact point blocks (migration 0009): an upload's points stored per angle in blocks of
//! consecutive sequence numbers, each block one BLOB of little-endian f64 columns, instead
//! of one 20-column row (with a JSON text of raw channels) per point.
//!
//! A block holds measured points only (`only_totals`: η12, η32 and their errors; no parts,
//! ξ or fabric) with their raw channels: the file's line of each point and the value of each
//! of the file's other columns. Every value is stored as its f64 bits, so a point and its
//! raw channels read back bit for bit as the conversion made them.
//!
//! Format, version 1 (all little-endian):
//! ```text
//! u8 version = 1 · u32 n · f64 theta_deg
//! strain, eta12, eta32: a column each          column: u8 0 + f64 (all equal) | u8 1 + n f64
//! eta12_err, eta32_err: an optional column     u8 2 (all absent) | a column
//! lines:  u8 0 + u64 first (consecutive) | u8 1 + n u64
//! u16 raw columns; each: u16 name length, the name (UTF-8), a column
//! ```
//!
//! Version 2 holds a flow program's measured points (`protocol.programs`): version 1's
//! layout, its `theta_deg` the program's index, then
//! ```text
//! u32 program · segment, segment_strain, direction_deg: a column each
//! ```
//! (the segment index as an f64 column); each point's θ is its direction ψ, as for the GW
//! model's program points.

#[cfg(test)]
use serde_json::{Value, json};

use super::{Result, StoreError};
use crate::experiment::convert::Measured;
pub use crate::experiment::convert::RawColumns;
use crate::experiment::table::{MAX_COLUMN_NAME_BYTES, MAX_COLUMNS};
use crate::series::Point;

/// Points per block: blocks of ~100 kB, few enough rows that an upload of 2e6 points is
/// ~500 inserts, small enough that a page of a series decodes little it does not need.
pub const BLOCK_POINTS: usize = 4096;

const VERSION: u8 = 1;
/// A program's points ([`crate::experiment::convert::ProgramColumns`]).
const VERSION_PROGRAM: u8 = 2;

/// One decoded block.
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    pub points: Vec<Point>,
    pub raw: RawColumns,
}

fn put_f64s(out: &mut Vec<u8>, values: impl ExactSizeIterator<Item = f64> + Clone) {
    let mut it = values.clone();
    let first = it.next();
    if let Some(f) = first
        && it.all(|v| v.to_bits() == f.to_bits())
    {
        out.push(0);
        out.extend_from_slice(&f.to_le_bytes());
        return;
    }
    out.push(1);
    out.reserve(values.len() * 8);
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Encode consecutive measured points of one angle (seq numbers consecutive) with their raw
/// channels. The caller guarantees one angle, `only_totals`, and `raw` of the same length.
pub fn encode(points: &[Point], raw: &RawColumns) -> Vec<u8> {
    let n = points.len();
    let mut out = Vec::with_capacity(16 + n * 8 * (3 + raw.columns.len()));
    out.push(VERSION);
    out.extend_from_slice(&(n as u32).to_le_bytes());
    out.extend_from_slice(&points.first().map_or(0.0, |p| p.theta_deg).to_le_bytes());
    put_f64s(&mut out, points.iter().map(|p| p.strain));
    put_f64s(&mut out, points.iter().map(|p| p.eta12));
    put_f64s(&mut out, points.iter().map(|p| p.eta32));
    for err in [
        points.iter().map(|p| p.eta12_err).collect::<Vec<_>>(),
        points.iter().map(|p| p.eta32_err).collect::<Vec<_>>(),
    ] {
        if err.iter().all(Option::is_none) {
            out.push(2);
        } else {
            // A mix of present and absent errors is not made by the conversion; absent
            // ones would read back as NaN, so they are refused at `check`.
            put_f64s(&mut out, err.iter().map(|e| e.unwrap_or(f64::NAN)));
        }
    }
    let consecutive = raw.lines.windows(2).all(|w| w[1] == w[0].wrapping_add(1));
    if consecutive {
        out.push(0);
        out.extend_from_slice(&raw.lines.first().copied().unwrap_or(0).to_le_bytes());
    } else {
        out.push(1);
        for l in &raw.lines {
            out.extend_from_slice(&l.to_le_bytes());
        }
    }
    out.extend_from_slice(&(raw.columns.len() as u16).to_le_bytes());
    for (name, values) in &raw.columns {
        out.extend_from_slice(&(name.len() as u16).to_le_bytes());
        out.extend_from_slice(name.as_bytes());
        put_f64s(&mut out, values.iter().copied());
    }
    out
}

/// Encode points `range` of one angle's measured columns with their raw channels (the same
/// bytes as [`encode`] of those points: an error given for the angle is a constant column).
pub fn encode_measured(m: &Measured, range: std::ops::Range<usize>, raw: &RawColumns) -> Vec<u8> {
    let n = range.len();
    let mut out = Vec::with_capacity(16 + n * 8 * (3 + raw.columns.len()));
    out.push(if m.program.is_some() {
        VERSION_PROGRAM
    } else {
        VERSION
    });
    out.extend_from_slice(&(n as u32).to_le_bytes());
    out.extend_from_slice(&m.theta_deg.to_le_bytes());
    for col in [&m.strain, &m.eta12, &m.eta32] {
        put_f64s(&mut out, col[range.clone()].iter().copied());
    }
    for err in [m.eta12_err, m.eta32_err] {
        match err {
            None => out.push(2),
            Some(e) => put_f64s(&mut out, std::iter::repeat_n(e, n)),
        }
    }
    let lines = &raw.lines[range.clone()];
    if lines.windows(2).all(|w| w[1] == w[0].wrapping_add(1)) {
        out.push(0);
        out.extend_from_slice(&lines.first().copied().unwrap_or(0).to_le_bytes());
    } else {
        out.push(1);
        for l in lines {
            out.extend_from_slice(&l.to_le_bytes());
        }
    }
    out.extend_from_slice(&(raw.columns.len() as u16).to_le_bytes());
    for (name, values) in &raw.columns {
        out.extend_from_slice(&(name.len() as u16).to_le_bytes());
        out.extend_from_slice(name.as_bytes());
        put_f64s(&mut out, values[range.clone()].iter().copied());
    }
    if let Some(c) = &m.program {
        out.extend_from_slice(&c.program.to_le_bytes());
        put_f64s(
            &mut out,
            c.segment[range.clone()].iter().map(|&j| f64::from(j)),
        );
        put_f64s(&mut out, c.segment_strain[range.clone()].iter().copied());
        put_f64s(&mut out, c.direction_deg[range].iter().copied());
    }
    out
}

/// Whether measured columns and raw channels fit blocks: one raw value per point, names
/// short.
pub fn check_measured(m: &Measured, raw: &RawColumns) -> std::result::Result<(), String> {
    let n = m.len();
    let program_ok = m.program.as_ref().is_none_or(|c| {
        c.segment.len() == n && c.segment_strain.len() == n && c.direction_deg.len() == n
    });
    if m.eta12.len() != n
        || m.eta32.len() != n
        || !program_ok
        || raw.len() != n
        || raw.columns.iter().any(|(_, v)| v.len() != n)
    {
        return Err("raw channels and points differ in number".into());
    }
    if raw.columns.len() > MAX_COLUMNS
        || raw
            .columns
            .iter()
            .any(|(n, _)| n.len() > MAX_COLUMN_NAME_BYTES)
    {
        return Err("too many raw columns, or a column name too long".into());
    }
    Ok(())
}

/// Whether points and raw channels fit a block: measured points of one angle, each error
/// either present for all or for none, raw channels one per point, names short.
pub fn check(points: &[Point], raw: &RawColumns) -> std::result::Result<(), String> {
    if raw.len() != points.len() || raw.columns.iter().any(|(_, v)| v.len() != points.len()) {
        return Err("raw channels and points differ in number".into());
    }
    if raw.columns.len() > MAX_COLUMNS
        || raw
            .columns
            .iter()
            .any(|(n, _)| n.len() > MAX_COLUMN_NAME_BYTES)
    {
        return Err("too many raw columns, or a column name too long".into());
    }
    if let Some(p) = points.first() {
        let theta = p.theta_deg.to_bits();
        let some12 = p.eta12_err.is_some();
        let some32 = p.eta32_err.is_some();
        if points.iter().any(|q| {
            !q.only_totals
                || q.theta_deg.to_bits() != theta
                || q.eta12_err.is_some() != some12
                || q.eta32_err.is_some() != some32
        }) {
            return Err("a block holds measured points of one angle".into());
        }
    }
    Ok(())
}

struct Reader<'a> {
    data: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, k: usize) -> Result<&'a [u8]> {
        let end = self.at.checked_add(k).filter(|&e| e <= self.data.len());
        let end = end.ok_or_else(|| StoreError::Corrupt("point block: truncated".into()))?;
        let s = &self.data[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16> {
        Ok(u16::from_le_bytes(
            self.take(2)?.try_into().unwrap_or([0; 2]),
        ))
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().unwrap_or([0; 4]),
        ))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().unwrap_or([0; 8]),
        ))
    }
    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_bits(self.u64()?))
    }
    fn column_tagged(&mut self, tag: u8, n: usize) -> Result<Vec<f64>> {
        match tag {
            0 => Ok(vec![self.f64()?; n]),
            1 => {
                let bytes = self.take(n * 8)?;
                Ok(bytes
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                    .collect())
            }
            t => Err(StoreError::Corrupt(format!("point block: column tag {t}"))),
        }
    }
    fn column(&mut self, n: usize) -> Result<Vec<f64>> {
        let tag = self.u8()?;
        self.column_tagged(tag, n)
    }
    fn optional(&mut self, n: usize) -> Result<Option<Vec<f64>>> {
        match self.u8()? {
            2 => Ok(None),
            tag => self.column_tagged(tag, n).map(Some),
        }
    }
}

/// Decode a block whose first point has sequence number `seq_first`.
pub fn decode(data: &[u8], seq_first: u64) -> Result<Block> {
    let mut r = Reader { data, at: 0 };
    let version = r.u8()?;
    if version != VERSION && version != VERSION_PROGRAM {
        return Err(StoreError::Corrupt(format!(
            "point block: version {version}"
        )));
    }
    let n = r.u32()? as usize;
    // Every column is at least 8 bytes per point unless constant: a bound on n before
    // anything is allocated, so a damaged length cannot ask for gigabytes.
    if n > data.len() * 8 + BLOCK_POINTS {
        return Err(StoreError::Corrupt(format!("point block: {n} points")));
    }
    let theta = r.f64()?;
    let strain = r.column(n)?;
    let eta12 = r.column(n)?;
    let eta32 = r.column(n)?;
    let err12 = r.optional(n)?;
    let err32 = r.optional(n)?;
    let lines = match r.u8()? {
        0 => {
            let first = r.u64()?;
            (0..n as u64).map(|k| first + k).collect()
        }
        1 => (0..n).map(|_| r.u64()).collect::<Result<Vec<_>>>()?,
        t => return Err(StoreError::Corrupt(format!("point block: lines tag {t}"))),
    };
    let k = r.u16()? as usize;
    let mut columns = Vec::with_capacity(k);
    for _ in 0..k {
        let len = r.u16()? as usize;
        let name = std::str::from_utf8(r.take(len)?)
            .map_err(|_| StoreError::Corrupt("point block: column name".into()))?
            .to_string();
        columns.push((name, r.column(n)?));
    }
    let program = match version {
        VERSION_PROGRAM => {
            let index = r.u32()?;
            let segment = r.column(n)?;
            let segment_strain = r.column(n)?;
            let direction = r.column(n)?;
            let mut at = Vec::with_capacity(n);
            for i in 0..n {
                let j = segment[i];
                if !(j >= 0.0 && j <= f64::from(u32::MAX) && j.fract() == 0.0) {
                    return Err(StoreError::Corrupt(format!("point block: segment {j}")));
                }
                at.push(crate::series::ProgramAt {
                    program: index,
                    segment: j as u32,
                    segment_strain: segment_strain[i],
                    direction_deg: Some(direction[i]),
                    stress: None,
                });
            }
            Some(at)
        }
        _ => None,
    };
    let points = (0..n)
        .map(|i| Point {
            theta_deg: program
                .as_ref()
                .and_then(|p| p[i].direction_deg)
                .unwrap_or(theta),
            seq: seq_first + i as u64,
            strain: strain[i],
            eta12: eta12[i],
            eta32: eta32[i],
            eta12_h: f64::NAN,
            eta12_c: f64::NAN,
            eta32_h: f64::NAN,
            eta32_c: f64::NAN,
            xi: f64::NAN,
            eta12_err: err12.as_ref().map(|e| e[i]),
            eta32_err: err32.as_ref().map(|e| e[i]),
            fabric: [f64::NAN; 6],
            only_totals: true,
            program: program.as_ref().map(|p| p[i]),
        })
        .collect();
    Ok(Block {
        points,
        raw: RawColumns { lines, columns },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn measured(theta: f64, strain: f64, eta12: f64) -> Point {
        Point {
            theta_deg: theta,
            seq: 0,
            strain,
            eta12,
            eta32: -eta12 / 3.0,
            eta12_h: f64::NAN,
            eta12_c: f64::NAN,
            eta32_h: f64::NAN,
            eta32_c: f64::NAN,
            xi: f64::NAN,
            eta12_err: Some(0.125),
            eta32_err: None,
            fabric: [f64::NAN; 6],
            only_totals: true,
            program: None,
        }
    }

    #[test]
    fn a_block_reads_back_bit_for_bit() {
        // Values whose bits matter: a subnormal, -0.0, the last digit of a parsed decimal.
        let values = [0.1 + 0.2, -0.0, 5e-324, 1.0 / 3.0, 123.456e7];
        let points: Vec<Point> = values
            .iter()
            .enumerate()
            .map(|(i, &v)| measured(45.0, i as f64 * 0.01, v))
            .collect();
        let raw = RawColumns {
            lines: vec![7, 8, 10, 11, 12],
            columns: vec![
                ("t [s]".into(), values.to_vec()),
                ("note".into(), vec![f64::NAN; 5]),
            ],
        };
        check(&points, &raw).unwrap();
        let data = encode(&points, &raw);
        let back = decode(&data, 40).unwrap();
        for (i, (a, b)) in points.iter().zip(&back.points).enumerate() {
            assert_eq!(b.seq, 40 + i as u64);
            assert_eq!(a.strain.to_bits(), b.strain.to_bits());
            assert_eq!(a.eta12.to_bits(), b.eta12.to_bits());
            assert_eq!(a.eta32.to_bits(), b.eta32.to_bits());
            assert_eq!(a.eta12_err, b.eta12_err);
            assert_eq!(b.eta32_err, None);
            assert!(b.only_totals && b.xi.is_nan());
        }
        assert_eq!(back.raw.lines, raw.lines);
        assert_eq!(back.raw.columns[0].1[3].to_bits(), (1.0f64 / 3.0).to_bits());
        // The raw JSON: the line, then each column, NaN as null.
        let json: Value = serde_json::from_str(&back.raw.json(1)).unwrap();
        assert_eq!(json["line"], json!(8));
        assert_eq!(json["note"], Value::Null);
        assert_eq!(
            json["t [s]"].as_f64().map(f64::to_bits),
            Some((-0.0f64).to_bits())
        );
    }

    #[test]
    fn measured_columns_encode_as_their_points_do() {
        let points: Vec<Point> = (0..9)
            .map(|i| measured(30.0, 0.1 * i as f64, 1.0 / (1.0 + i as f64)))
            .collect();
        let m = Measured::from_points(30.0, &points);
        let raw = RawColumns {
            lines: (5..14).collect(),
            columns: vec![("F".into(), (0..9).map(|i| i as f64 * 0.3).collect())],
        };
        check_measured(&m, &raw).unwrap();
        let part = |r: std::ops::Range<usize>| RawColumns {
            lines: raw.lines[r.clone()].to_vec(),
            columns: vec![("F".into(), raw.columns[0].1[r].to_vec())],
        };
        assert_eq!(
            encode_measured(&m, 2..7, &raw),
            encode(&points[2..7], &part(2..7))
        );
    }

    #[test]
    fn a_programs_block_reads_back_its_places_bit_for_bit() {
        let mut m = Measured::with_capacity(3.0, 0);
        m.program = Some(crate::experiment::convert::ProgramColumns {
            program: 3,
            ..Default::default()
        });
        for i in 0..6 {
            let at = crate::series::ProgramAt {
                program: 3,
                segment: (i / 3) as u32,
                segment_strain: 0.1 * (i % 3) as f64,
                direction_deg: Some(90.0 * (i / 3) as f64 + 1.0 / 3.0),
                stress: None,
            };
            let mut p = measured(at.direction_deg.unwrap(), 0.1 * i as f64, 1.0 + i as f64);
            p.program = Some(at);
            m.push_point(&p);
        }
        m.eta12_err = Some(0.125);
        let raw = RawColumns {
            lines: (1..7).collect(),
            columns: vec![],
        };
        check_measured(&m, &raw).unwrap();
        let data = encode_measured(&m, 1..6, &raw);
        let back = decode(&data, 10).unwrap();
        assert_eq!(back.points.len(), 5);
        for (k, p) in back.points.iter().enumerate() {
            let i = k + 1;
            let at = p.program.unwrap();
            assert_eq!((at.program, at.segment), (3, (i / 3) as u32));
            assert_eq!(
                at.segment_strain.to_bits(),
                (0.1 * (i % 3) as f64).to_bits()
            );
            assert_eq!(p.theta_deg.to_bits(), at.direction_deg.unwrap().to_bits());
            assert_eq!(p.eta12.to_bits(), m.eta12[i].to_bits());
        }
        for cut in 0..data.len() {
            assert!(decode(&data[..cut], 0).is_err(), "cut at {cut}");
        }
    }

    #[test]
    fn a_damaged_block_is_an_error_not_a_panic() {
        let points = vec![measured(0.0, 0.0, 1.0), measured(0.0, 0.1, 2.0)];
        let raw = RawColumns {
            lines: vec![1, 2],
            columns: vec![],
        };
        let data = encode(&points, &raw);
        for cut in 0..data.len() {
            assert!(decode(&data[..cut], 0).is_err(), "cut at {cut}");
        }
        let mut bad = data.clone();
        bad[0] = 9;
        assert!(decode(&bad, 0).is_err());
    }

    #[test]
    fn mixed_angles_or_lengths_do_not_fit_a_block() {
        let points = vec![measured(0.0, 0.0, 1.0), measured(90.0, 0.1, 2.0)];
        let raw = RawColumns {
            lines: vec![1, 2],
            columns: vec![],
        };
        assert!(check(&points, &raw).is_err());
        let raw1 = RawColumns {
            lines: vec![1],
            columns: vec![],
        };
        assert!(check(&points[..1], &raw).is_err());
        assert!(check(&points[..1], &raw1).is_ok());
    }
}
