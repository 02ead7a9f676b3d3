//! From a rheometer file to points: channels and units, θ of each row, strain, viscosities,
//! η12_SS, the noise level, and the provenance of every constant used.
//!
//! - Channels (names case-insensitive, `_`, `-` and spaces ignored): `time`/`t`;
//!   `F_parallel`/`F_par`/`F∥` (force along the current flow direction e1');
//!   `F_perp`/`F_perpendicular`/`F⊥` (along the current vorticity e3'); optional stage
//!   displacements `x`/`stage_x` and `z`/`stage_z` (both or neither); optional
//!   `theta_deg`/`theta`/`θ`. Other columns are kept as raw channels, unconverted.
//! - Units: time s, ms, min; force N, mN, µN (also `uN`, `μN`); length m, mm, µm; angle
//!   deg, rad. Anything else is an error naming the cell.
//! - The rotation happens at `rotation_at_s` on the file's clock (default 0): rows before it
//!   are the preshear, rows from it on the series. Strain after the rotation is
//!   rate · (t − t_rot), or, with displacements, the nominal strain of the first row plus the
//!   displacement along e1' since it over the gap.
//! - η = F / (S · rate) in Pa·s; the points hold η / η0.
//! - η12_SS: the mean η12 over the last quarter (in time) of the preshear rows when the file
//!   has them, else the value the caller gives; both at once is ambiguous and refused.
//! - Noise: the standard deviation of one sample, from second differences
//!   (Σ (y₊ − 2y + y₋)² / (6 (n − 2)): a smooth signal contributes O(h⁴), white noise 6σ²);
//!   it is each point's `eta12_err` / `eta32_err`.

use serde::Serialize;
use serde_json::json;

use super::decode::{self, Encoding};
use super::table::{self, Decimal, Format, Table};
use super::{DataError, DataErrorKind};
use crate::angle::sin_cos_deg;
use crate::series::Point;

/// What the job says about the run.
#[derive(Debug, Clone, PartialEq)]
pub struct Setup {
    pub rate: f64,
    pub plate_area_m2: f64,
    pub gap_m: f64,
    pub eta0_pa_s: f64,
    /// The protocol's angles, degrees.
    pub thetas: Vec<f64>,
    /// The protocol's strain after the rotation: data reaching far beyond it mean the
    /// rotation time is wrong (a file that starts with the preshear at t = 0).
    pub strain: f64,
}

/// What the uploader says about the file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Options {
    pub theta_deg: Option<f64>,
    pub rotation_at_s: Option<f64>,
    pub eta12_ss_pa_s: Option<f64>,
    pub decimal: Option<Decimal>,
}

/// Largest number of data rows in one file.
pub const MAX_ROWS: usize = 2_000_000;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Channel {
    Time,
    FParallel,
    FPerp,
    X,
    Z,
    Theta,
}

impl Channel {
    pub fn of(name: &str) -> Option<Channel> {
        let key: String = name
            .chars()
            .filter(|c| !matches!(c, '_' | '-' | ' '))
            .flat_map(char::to_lowercase)
            .collect();
        Some(match key.as_str() {
            "time" | "t" => Channel::Time,
            "fparallel" | "fpar" | "f∥" => Channel::FParallel,
            "fperp" | "fperpendicular" | "f⊥" => Channel::FPerp,
            "x" | "stagex" | "xstage" => Channel::X,
            "z" | "stagez" | "zstage" => Channel::Z,
            "thetadeg" | "theta" | "θ" => Channel::Theta,
            _ => return None,
        })
    }

    fn label(self) -> &'static str {
        match self {
            Channel::Time => "time",
            Channel::FParallel => "F_parallel",
            Channel::FPerp => "F_perp",
            Channel::X => "x",
            Channel::Z => "z",
            Channel::Theta => "theta_deg",
        }
    }

    /// Factor to SI (s, N, m, degrees) of a unit, if it is one of this channel's.
    fn factor(self, unit: &str) -> Option<f64> {
        let u = unit.trim();
        let micro = |rest: &str| {
            ["µ", "μ", "u"]
                .iter()
                .any(|p| u.strip_prefix(p) == Some(rest))
        };
        match self {
            Channel::Time => match u {
                "s" => Some(1.0),
                "ms" => Some(1e-3),
                "min" => Some(60.0),
                _ => None,
            },
            Channel::FParallel | Channel::FPerp => match u {
                "N" => Some(1.0),
                "mN" => Some(1e-3),
                _ if micro("N") => Some(1e-6),
                _ => None,
            },
            Channel::X | Channel::Z => match u {
                "m" => Some(1.0),
                "mm" => Some(1e-3),
                _ if micro("m") => Some(1e-6),
                _ => None,
            },
            Channel::Theta => match u {
                "deg" | "°" | "degree" | "degrees" => Some(1.0),
                "rad" => Some(180.0 / std::f64::consts::PI),
                _ => None,
            },
        }
    }

    fn units(self) -> &'static str {
        match self {
            Channel::Time => "s, ms, min",
            Channel::FParallel | Channel::FPerp => "N, mN, µN",
            Channel::X | Channel::Z => "m, mm, µm",
            Channel::Theta => "deg, rad",
        }
    }
}

/// One angle of an upload.
#[derive(Debug, Clone, PartialEq)]
pub struct AngleData {
    pub theta_deg: f64,
    /// Points (seq not yet assigned), only totals, in η0.
    pub points: Vec<Point>,
    /// Raw channels of each point as JSON text: the file's values in the file's units, and
    /// its line.
    pub raw: Vec<String>,
    pub meta: AngleMeta,
}

/// What was derived for one angle, kept with the upload.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct AngleMeta {
    pub theta_deg: f64,
    pub eta12_ss_pa_s: f64,
    /// η12_SS / η0.
    pub eta12_ss: f64,
    /// `preshear` (from the file) or `given`.
    pub eta12_ss_source: String,
    /// Standard error of η12_SS (preshear), Pa·s.
    pub eta12_ss_err_pa_s: Option<f64>,
    pub preshear_rows: usize,
    /// Strain sheared in the file's preshear rows (rate × duration up to the rotation).
    pub preshear_strain: Option<f64>,
    /// Time window averaged for η12_SS, s on the file's clock.
    pub eta12_ss_window_s: Option<[f64; 2]>,
    pub rows: usize,
    pub lines: [usize; 2],
    pub strain_range: [f64; 2],
    /// Noise of one sample, in η0 (second differences).
    pub noise_eta12: Option<f64>,
    pub noise_eta32: Option<f64>,
}

/// A converted upload.
#[derive(Debug, Clone, PartialEq)]
pub struct Converted {
    pub angles: Vec<AngleData>,
    /// Format, encoding, separators, columns with units and factors, every constant.
    pub provenance: serde_json::Value,
}

fn column_error(m: String) -> DataError {
    DataError::new(DataErrorKind::Column, m)
}

/// Decode, read and convert a file.
pub fn convert(bytes: &[u8], setup: &Setup, opts: &Options) -> Result<Converted, DataError> {
    let (text, encoding) = decode::decode(bytes)?;
    let is_time = |c: &str| Channel::of(c) == Some(Channel::Time);
    let table = table::parse(&text, opts.decimal, &is_time, MAX_ROWS)?;
    convert_table(&table, encoding, setup, opts)
}

fn header_line(table: &Table) -> usize {
    table.blocks.first().map_or(1, |b| b.line)
}

pub fn convert_table(
    table: &Table,
    encoding: Encoding,
    setup: &Setup,
    opts: &Options,
) -> Result<Converted, DataError> {
    let hl = header_line(table);
    // Channels: which field holds what, and its factor to SI.
    let mut fields: Vec<(Channel, usize, f64)> = Vec::new();
    for (i, col) in table.columns.iter().enumerate() {
        let Some(ch) = Channel::of(&col.name) else {
            continue;
        };
        if let Some((_, j, _)) = fields.iter().find(|(c, _, _)| *c == ch) {
            return Err(column_error(format!(
                "two columns for {}: {:?} (column {}) and {:?} (column {})",
                ch.label(),
                table.columns[*j].name,
                j + 1,
                col.name,
                i + 1
            ))
            .at(hl, Some(i + 1))
            .field(ch.label()));
        }
        let factor = ch.factor(&col.unit).ok_or_else(|| {
            DataError::new(
                DataErrorKind::Unit,
                format!(
                    "unknown unit {:?} for {} (column {:?}); expected one of {}",
                    col.unit,
                    ch.label(),
                    col.name,
                    ch.units()
                ),
            )
            .at(hl + usize::from(table.format != Format::Json), Some(i + 1))
            .field(ch.label())
        })?;
        fields.push((ch, i, factor));
    }
    let find = |ch: Channel| {
        fields
            .iter()
            .find(|(c, _, _)| *c == ch)
            .map(|&(_, i, f)| (i, f))
    };
    let mut missing = Vec::new();
    for ch in [Channel::Time, Channel::FParallel, Channel::FPerp] {
        if find(ch).is_none() {
            missing.push(ch.label());
        }
    }
    if !missing.is_empty() {
        let have: Vec<&str> = table.columns.iter().map(|c| c.name.as_str()).collect();
        return Err(column_error(format!(
            "missing column(s) {}; the header has {}",
            missing.join(", "),
            have.join(", ")
        ))
        .at(hl, None)
        .field(missing[0]));
    }
    let (ti, tf) = find(Channel::Time).unwrap_or((0, 1.0));
    let (pi, pf) = find(Channel::FParallel).unwrap_or((0, 1.0));
    let (qi, qf) = find(Channel::FPerp).unwrap_or((0, 1.0));
    let disp = match (find(Channel::X), find(Channel::Z)) {
        (Some(x), Some(z)) => Some((x, z)),
        (None, None) => None,
        (one, _) => {
            let (have, lack) = if one.is_some() {
                ("x", "z")
            } else {
                ("z", "x")
            };
            return Err(column_error(format!(
                "a {have} displacement column without {lack}: give both stages or neither"
            ))
            .at(hl, None)
            .field(lack));
        }
    };
    let theta_col = find(Channel::Theta);

    // θ of every row.
    let block_theta: Vec<Option<(f64, usize)>> = table
        .blocks
        .iter()
        .map(|b| {
            b.meta
                .iter()
                .find(|(k, _)| Channel::of(k) == Some(Channel::Theta))
                .map(|(_, v)| (v, b.line))
        })
        .map(|m| match m {
            None => Ok(None),
            Some((v, line)) => v
                .trim()
                .trim_end_matches('°')
                .trim()
                .replace(',', ".")
                .parse::<f64>()
                .ok()
                .filter(|t| t.is_finite())
                .map(|t| Some((t, line)))
                .ok_or_else(|| {
                    DataError::new(
                        DataErrorKind::Value,
                        format!("the block's theta_deg {v:?} is not a number"),
                    )
                    .field("theta_deg")
                }),
        })
        .collect::<Result<_, _>>()?;
    let sources = [
        theta_col.is_some(),
        block_theta.iter().any(Option::is_some),
        opts.theta_deg.is_some(),
    ];
    if sources.iter().filter(|s| **s).count() > 1 {
        return Err(DataError::new(
            DataErrorKind::Ambiguous,
            "the angle is given more than once (theta_deg column, block metadata, theta_deg \
             parameter): give it one way",
        )
        .field("theta_deg"));
    }
    let snap = |t: f64| setup.thetas.iter().copied().find(|u| (u - t).abs() <= 1e-6);
    let mut row_theta: Vec<f64> = Vec::with_capacity(table.rows.len());
    for row in &table.rows {
        let (t, col) = if let Some((i, f)) = theta_col {
            (row.values[i] * f, Some(i + 1))
        } else if sources[1] {
            match block_theta[row.block] {
                Some((t, _)) => (t, None),
                None => {
                    return Err(DataError::new(
                        DataErrorKind::Protocol,
                        "this block has no theta_deg while others have",
                    )
                    .at(table.blocks[row.block].line, None)
                    .field("theta_deg"));
                }
            }
        } else if let Some(t) = opts.theta_deg {
            (t, None)
        } else if let [only] = setup.thetas[..] {
            (only, None)
        } else {
            return Err(DataError::new(
                DataErrorKind::Protocol,
                format!(
                    "which angle? The job has {} angles: pass theta_deg, or add a theta_deg \
                     column",
                    setup.thetas.len()
                ),
            )
            .field("theta_deg"));
        };
        let Some(t) = snap(t) else {
            return Err(DataError::new(
                DataErrorKind::Protocol,
                format!(
                    "theta_deg = {t} is not an angle of the job's protocol ({:?})",
                    setup.thetas
                ),
            )
            .at(row.line, col)
            .field("theta_deg"));
        };
        row_theta.push(t);
    }

    // Group rows by angle; each angle's rows must be contiguous.
    let mut groups: Vec<(f64, usize, usize)> = Vec::new();
    for (k, &t) in row_theta.iter().enumerate() {
        match groups.last_mut() {
            Some(g) if g.0 == t => g.2 = k + 1,
            _ => {
                if groups.iter().any(|g| g.0 == t) {
                    return Err(DataError::new(
                        DataErrorKind::Order,
                        format!("theta_deg = {t} appears again after other angles"),
                    )
                    .at(table.rows[k].line, theta_col.map(|(i, _)| i + 1))
                    .field("theta_deg"));
                }
                groups.push((t, k, k + 1));
            }
        }
    }

    let t_rot = opts.rotation_at_s.unwrap_or(0.0);
    let to_pa_s = 1.0 / (setup.plate_area_m2 * setup.rate);
    let mut angles = Vec::new();
    for &(theta, a, b) in &groups {
        let rows = &table.rows[a..b];
        for w in rows.windows(2) {
            if w[1].values[ti] * tf <= w[0].values[ti] * tf {
                return Err(DataError::new(
                    DataErrorKind::Order,
                    format!(
                        "time {} is not after the previous row's {}",
                        w[1].values[ti], w[0].values[ti]
                    ),
                )
                .at(w[1].line, Some(ti + 1))
                .field("time"));
            }
        }
        let split = rows.partition_point(|r| r.values[ti] * tf < t_rot);
        let (pre, post) = rows.split_at(split);
        if post.len() < 3 {
            return Err(DataError::new(
                DataErrorKind::Protocol,
                format!(
                    "theta_deg = {theta}: {} rows at or after the rotation (t = {t_rot} s); at \
                     least 3 are needed",
                    post.len()
                ),
            )
            .at(rows[rows.len() - 1].line, Some(ti + 1))
            .field("time"));
        }
        // η12_SS.
        let (ss_pa_s, source, ss_err, window) = if pre.is_empty() {
            match opts.eta12_ss_pa_s {
                Some(v) => (v, "given", None, None),
                None => {
                    return Err(DataError::new(
                        DataErrorKind::Protocol,
                        format!(
                            "theta_deg = {theta}: the file has no preshear rows (time before \
                             rotation_at_s = {t_rot} s), so η12_SS must be given: pass \
                             eta12_ss_pa_s, or rotation_at_s if the file starts with the preshear"
                        ),
                    )
                    .field("eta12_ss_pa_s"));
                }
            }
        } else {
            if opts.eta12_ss_pa_s.is_some() {
                return Err(DataError::new(
                    DataErrorKind::Ambiguous,
                    format!(
                        "theta_deg = {theta}: the file has {} preshear rows, whose end gives \
                         η12_SS; leave eta12_ss_pa_s out",
                        pre.len()
                    ),
                )
                .field("eta12_ss_pa_s"));
            }
            let t0 = pre[0].values[ti] * tf;
            let from = t0 + 0.75 * (t_rot - t0);
            let tail: Vec<f64> = pre
                .iter()
                .filter(|r| r.values[ti] * tf >= from)
                .map(|r| r.values[pi] * pf * to_pa_s)
                .collect();
            if tail.len() < 3 {
                return Err(DataError::new(
                    DataErrorKind::Protocol,
                    format!(
                        "theta_deg = {theta}: only {} preshear rows in its last quarter; at least \
                         3 are needed for η12_SS",
                        tail.len()
                    ),
                )
                .at(pre[pre.len() - 1].line, None)
                .field("time"));
            }
            let n = tail.len() as f64;
            let mean = tail.iter().sum::<f64>() / n;
            let var = tail.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
            (
                mean,
                "preshear",
                Some((var / n).sqrt()),
                Some([from, t_rot]),
            )
        };
        if !(ss_pa_s.is_finite() && ss_pa_s > 0.0) {
            return Err(DataError::new(
                DataErrorKind::Value,
                format!(
                    "theta_deg = {theta}: η12_SS = {ss_pa_s} Pa·s is not positive: check the sign \
                     convention of F_parallel (the force the suspension exerts along the flow)"
                ),
            )
            .field("F_parallel"));
        }
        // Strain after the rotation.
        let (s, c) = sin_cos_deg(theta);
        let first = &post[0];
        let g0 = setup.rate * (first.values[ti] * tf - t_rot);
        let mut points = Vec::with_capacity(post.len());
        let mut raw = Vec::with_capacity(post.len());
        let mut last_strain = f64::NEG_INFINITY;
        for r in post {
            let strain = match disp {
                None => setup.rate * (r.values[ti] * tf - t_rot),
                Some(((xi, xf), (zi, zf))) => {
                    let dx = (r.values[xi] - first.values[xi]) * xf;
                    let dz = (r.values[zi] - first.values[zi]) * zf;
                    g0 + (dx * c - dz * s) / setup.gap_m
                }
            };
            if strain < last_strain {
                return Err(DataError::new(
                    DataErrorKind::Order,
                    format!(
                        "strain from the stage displacements goes back ({strain} after \
                         {last_strain}): the stages moved against the rotated flow direction"
                    ),
                )
                .at(r.line, disp.map(|((xi, _), _)| xi + 1))
                .field("x"));
            }
            last_strain = strain;
            if strain > 1.05 * setup.strain + 0.01 {
                return Err(DataError::new(
                    DataErrorKind::Protocol,
                    format!(
                        "theta_deg = {theta}: strain {strain} after the rotation at t = {t_rot} s, \
                         beyond the protocol's {}: does the file start with the preshear? Pass \
                         rotation_at_s",
                        setup.strain
                    ),
                )
                .at(r.line, Some(ti + 1))
                .field("rotation_at_s"));
            }
            let eta12_pa_s = r.values[pi] * pf * to_pa_s;
            let eta32_pa_s = r.values[qi] * qf * to_pa_s;
            points.push(Point {
                theta_deg: theta,
                seq: 0,
                strain,
                eta12: eta12_pa_s / setup.eta0_pa_s,
                eta32: eta32_pa_s / setup.eta0_pa_s,
                eta12_h: f64::NAN,
                eta12_c: f64::NAN,
                eta32_h: f64::NAN,
                eta32_c: f64::NAN,
                xi: f64::NAN,
                eta12_err: None,
                eta32_err: None,
                fabric: [f64::NAN; 6],
                only_totals: true,
            });
            let mut channels = serde_json::Map::new();
            channels.insert("line".into(), json!(r.line));
            for (col, v) in table.columns.iter().zip(&r.values) {
                let mut key = col.name.clone();
                while channels.contains_key(&key) {
                    key.push('\'');
                }
                channels.insert(key, json!(v));
            }
            raw.push(serde_json::Value::Object(channels).to_string());
        }
        let e12: Vec<f64> = points.iter().map(|p| p.eta12).collect();
        let e32: Vec<f64> = points.iter().map(|p| p.eta32).collect();
        let (n12, n32) = (noise(&e12), noise(&e32));
        for p in &mut points {
            p.eta12_err = n12;
            p.eta32_err = n32;
        }
        let meta = AngleMeta {
            theta_deg: theta,
            eta12_ss_pa_s: ss_pa_s,
            eta12_ss: ss_pa_s / setup.eta0_pa_s,
            eta12_ss_source: source.into(),
            eta12_ss_err_pa_s: ss_err,
            preshear_rows: pre.len(),
            preshear_strain: pre
                .first()
                .map(|r| setup.rate * (t_rot - r.values[ti] * tf)),
            eta12_ss_window_s: window,
            rows: rows.len(),
            lines: [rows[0].line, rows[rows.len() - 1].line],
            strain_range: [
                points.first().map_or(0.0, |p| p.strain),
                points.last().map_or(0.0, |p| p.strain),
            ],
            noise_eta12: n12,
            noise_eta32: n32,
        };
        angles.push(AngleData {
            theta_deg: theta,
            points,
            raw,
            meta,
        });
    }
    let columns: Vec<serde_json::Value> = table
        .columns
        .iter()
        .map(|c| {
            let ch = Channel::of(&c.name);
            json!({
                "name": c.name, "unit": c.unit, "field": c.field,
                "channel": ch.map(Channel::label),
                "to_si": ch.and_then(|ch| ch.factor(&c.unit)),
            })
        })
        .collect();
    let provenance = json!({
        "format": table.format,
        "encoding": encoding,
        "delimiter": table.delimiter.map(String::from),
        "decimal": table.decimal,
        "columns": columns,
        "blocks": table.blocks,
        "rows": table.rows.len(),
        "strain_from": if disp.is_some() { "displacement" } else { "time" },
        "constants": {
            "rate_per_s": setup.rate,
            "plate_area_m2": setup.plate_area_m2,
            "gap_m": setup.gap_m,
            "eta0_pa_s": setup.eta0_pa_s,
            "rotation_at_s": t_rot,
            "eta12_ss_pa_s_given": opts.eta12_ss_pa_s,
            "eta_pa_s_per_newton": to_pa_s,
            "eta12_formula": "F_parallel / (plate_area_m2 * rate_per_s)",
            "eta32_formula": "F_perp / (plate_area_m2 * rate_per_s)",
            "strain_formula": if disp.is_some() {
                "rate_per_s * (t_first - rotation_at_s) + ((x - x_first) cos θ - (z - z_first) sin θ) / gap_m"
            } else {
                "rate_per_s * (t - rotation_at_s)"
            },
        },
        "angles": angles.iter().map(|a| &a.meta).collect::<Vec<_>>(),
    });
    Ok(Converted { angles, provenance })
}

/// Standard deviation of one sample's noise from second differences (needs 5 samples).
pub fn noise(y: &[f64]) -> Option<f64> {
    if y.len() < 5 {
        return None;
    }
    let ss: f64 = y
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).powi(2))
        .sum();
    Some((ss / (6.0 * (y.len() - 2) as f64)).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> Setup {
        Setup {
            rate: 0.4,
            plate_area_m2: 1e-3,
            gap_m: 1e-3,
            eta0_pa_s: 2.0,
            thetas: vec![0.0, 90.0],
            strain: 5.0,
        }
    }

    #[test]
    fn forces_become_viscosities_in_the_units_given() {
        // F = 0.8 mN on S = 1e-3 m² at 0.4/s: η = 2 Pa·s = η0.
        let mut csv = String::from("time,F_parallel,F_perp\nms,mN,µN\n");
        for k in 0..20 {
            csv.push_str(&format!("{},0.8,0\n", -1000 + 50 * k));
        }
        csv.push_str("0,0.8,400\n500,0.8,400\n1000,0.4,400\n");
        let opts = Options {
            theta_deg: Some(90.0),
            ..Options::default()
        };
        let c = convert(csv.as_bytes(), &setup(), &opts).unwrap();
        let a = &c.angles[0];
        assert_eq!(a.meta.eta12_ss_source, "preshear");
        assert!((a.meta.eta12_ss - 1.0).abs() < 1e-12);
        let p = &a.points;
        assert_eq!(p.len(), 3);
        assert!((p[1].strain - 0.2).abs() < 1e-15 && (p[2].eta12 - 0.5).abs() < 1e-12);
        assert!((p[0].eta32 - 0.5).abs() < 1e-12);
    }

    #[test]
    fn with_stage_displacements_the_strain_is_the_motion_along_the_rotated_flow() {
        // θ = 90: e1' = −e3, so the strain grows as z decreases; x does not count.
        let csv =
            "t,F_par,F_perp,x,z\ns,N,N,mm,µm\n0.1,1,0,10,0\n0.6,1,0,10.3,-210\n1.1,1,0,10.1,-400\n";
        let opts = Options {
            theta_deg: Some(90.0),
            eta12_ss_pa_s: Some(2.0),
            ..Options::default()
        };
        let c = convert(csv.as_bytes(), &setup(), &opts).unwrap();
        let strains: Vec<f64> = c.angles[0].points.iter().map(|p| p.strain).collect();
        // The first row: 0.1 s after the rotation at the nominal rate.
        let want = [0.04, 0.04 + 0.21, 0.04 + 0.4];
        for (g, w) in strains.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{strains:?}");
        }
        assert_eq!(c.provenance["strain_from"], "displacement");
        let e = convert(b"t,F_par,F_perp,x\ns,N,N,mm\n0,1,0,1\n", &setup(), &opts).unwrap_err();
        assert_eq!(
            (e.kind, e.field.as_deref()),
            (DataErrorKind::Column, Some("z"))
        );
    }

    #[test]
    fn the_noise_estimate_ignores_a_smooth_signal() {
        let y: Vec<f64> = (0..1000).map(|k| (k as f64 * 1e-3).sin()).collect();
        assert!(noise(&y).unwrap() < 1e-6);
    }
}
