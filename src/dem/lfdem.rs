//! Interoperability with LF_DEM (docs/dem-lfdem.md): its initial-configuration text format
//! (two `#` header lines `# np1 np2 vf lx ly lz vf1 vf2 disp` and their values, then one
//! `x y z radius` line per particle) and its binary restart states (positions, box,
//! Lees–Edwards offset, contact springs; [`parse_binary`]). LF_DEM's axes are x flow,
//! y vorticity, z gradient; ours are x flow, y gradient, z vorticity, so
//! (x, y, z)_ours = (x, z, −y)_LF_DEM, wrapped into the box (a proper rotation: handedness is
//! kept).

use nalgebra::Vector3;

use super::lees_edwards::LeesEdwardsBox;

/// A configuration read from an LF_DEM file.
#[derive(Debug, Clone, PartialEq)]
pub struct Configuration {
    pub radii: Vec<f64>,
    pub positions: Vec<Vector3<f64>>,
    pub cell: LeesEdwardsBox,
    /// The volume fraction the header states.
    pub phi: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct ParseError {
    pub line: usize,
    pub message: String,
}

fn fail(line: usize, message: impl Into<String>) -> ParseError {
    ParseError {
        line,
        message: message.into(),
    }
}

fn numbers(text: &str, line: usize, want: usize) -> Result<Vec<f64>, ParseError> {
    let values: Vec<f64> = text
        .split_whitespace()
        .enumerate()
        .map(|(k, t)| {
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    fail(
                        line,
                        format!("column {}: {t:?} is not a finite number", k + 1),
                    )
                })
        })
        .collect::<Result<_, _>>()?;
    if values.len() < want {
        return Err(fail(
            line,
            format!("expected {want} numbers, found {}", values.len()),
        ));
    }
    Ok(values)
}

/// Parse an LF_DEM configuration.
pub fn parse(text: &str) -> Result<Configuration, ParseError> {
    let mut lines = text.lines().enumerate().map(|(k, l)| (k + 1, l.trim()));
    let (n1, first) = lines.next().ok_or_else(|| fail(1, "empty file"))?;
    if !first.starts_with('#') || !first.contains("np1") {
        return Err(fail(
            n1,
            "expected the header `# np1 np2 vf lx ly lz vf1 vf2 disp`",
        ));
    }
    let (n2, values) = lines
        .next()
        .ok_or_else(|| fail(2, "missing the header values"))?;
    let header = numbers(values.trim_start_matches('#'), n2, 6)?;
    let (np1, np2) = (header[0], header[1]);
    if np1 < 0.0 || np2 < 0.0 || np1.fract() != 0.0 || np2.fract() != 0.0 {
        return Err(fail(n2, "np1 and np2 must be non-negative integers"));
    }
    let (lx, ly, lz) = (header[3], header[4], header[5]);
    if !(lx > 0.0 && ly > 0.0 && lz > 0.0) {
        return Err(fail(n2, "box lengths must be positive"));
    }
    let cell = LeesEdwardsBox::new(Vector3::new(lx, lz, ly));
    // The header's count is checked against the file before anything is sized by it: a
    // particle line is at least 4 numbers and 4 separators ("0 0 0 1\n").
    let expected = np1 + np2;
    let room = (text.len() / 8 + 1) as f64;
    if expected > room {
        return Err(fail(
            n2,
            format!(
                "np1 + np2 = {expected} particles, more than the {} bytes of the file can hold",
                text.len()
            ),
        ));
    }
    let expected = expected as usize;
    let mut radii = Vec::with_capacity(expected);
    let mut positions = Vec::with_capacity(expected);
    for (n, line) in lines {
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let v = numbers(line, n, 4)?;
        if v[3] <= 0.0 {
            return Err(fail(
                n,
                format!("column 4: radius {} is not positive", v[3]),
            ));
        }
        let x = Vector3::new(v[0], v[2], -v[1]);
        positions.push(cell.wrap_position(&x).0);
        radii.push(v[3]);
    }
    if radii.len() != expected {
        return Err(fail(
            n2,
            format!(
                "the header announces {expected} particles, the file has {}",
                radii.len()
            ),
        ));
    }
    Ok(Configuration {
        radii,
        positions,
        cell,
        phi: header[2],
    })
}

/// One contact of an LF_DEM binary state, as stored: LF_DEM's particle indices (0-based,
/// p0 < p1; its normal points from p0 to p1) and the tangential and rolling spring stretches
/// in LF_DEM's axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StoredContact {
    pub p0: usize,
    pub p1: usize,
    pub disp_tan: [f64; 3],
    pub disp_rolling: [f64; 3],
}

/// An LF_DEM binary restart state (what `LF_DEM -n conf.bin` reads and its
/// `outputConfigurationBinary` writes), exactly as stored, in LF_DEM's axes (x flow,
/// y vorticity, z gradient). Layout (little endian): format 2 is `i32 −1, i32 2, i32 np`,
/// format 1 starts at `np`; then `f64 vf, lx, ly, lz, disp_x, disp_y` (the Lees–Edwards
/// offset of the image above, in the flow–vorticity plane), `np × f64 [x, y, z, radius]`,
/// `u32 ncontacts` and per contact `p0, p1` (u32; u16 in early format-1 files) and
/// `f64 [disp_tan x, y, z, disp_rolling x, y, z]`.
#[derive(Debug, Clone, PartialEq)]
pub struct BinaryState {
    /// 1 or 2.
    pub format: u32,
    pub phi: f64,
    /// (lx, ly, lz), LF_DEM's axes.
    pub lengths: [f64; 3],
    /// Lees–Edwards offset (disp_x, disp_y), LF_DEM's axes.
    pub shift: [f64; 2],
    /// Per particle `[x, y, z, radius]`, LF_DEM's axes.
    pub particles: Vec<[f64; 4]>,
    pub contacts: Vec<StoredContact>,
}

/// A contact to restore: particles i < j (the stretch is j's displacement relative to i)
/// and its tangential stretch in our axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestartContact {
    pub i: usize,
    pub j: usize,
    pub stretch: Vector3<f64>,
}

/// A state to restart from: the configuration (our axes, the shift in the box) and the
/// contact springs.
#[derive(Debug, Clone, PartialEq)]
pub struct Restart {
    pub configuration: Configuration,
    pub contacts: Vec<RestartContact>,
}

/// A binary state that cannot be used: where (byte offset), which field, why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("byte {offset}: {field}: {message}")]
pub struct BinaryError {
    pub offset: usize,
    pub field: String,
    pub message: String,
}

/// Reads the fields of a binary state in order, naming each one in its errors.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn fail(&self, at: usize, field: &str, message: impl Into<String>) -> BinaryError {
        BinaryError {
            offset: at,
            field: field.to_string(),
            message: message.into(),
        }
    }

    fn take<const W: usize>(&mut self, field: &str) -> Result<[u8; W], BinaryError> {
        let end = self.at + W;
        let Some(chunk) = self.bytes.get(self.at..end) else {
            return Err(self.fail(
                self.at,
                field,
                format!(
                    "the file ends after {} bytes, {W} more are needed",
                    self.bytes.len()
                ),
            ));
        };
        self.at = end;
        Ok(chunk.try_into().expect("a slice of W bytes"))
    }

    fn i32(&mut self, field: &str) -> Result<i32, BinaryError> {
        self.take::<4>(field).map(i32::from_le_bytes)
    }

    fn u32(&mut self, field: &str) -> Result<u32, BinaryError> {
        self.take::<4>(field).map(u32::from_le_bytes)
    }

    fn u16(&mut self, field: &str) -> Result<u16, BinaryError> {
        self.take::<2>(field).map(u16::from_le_bytes)
    }

    /// A finite f64.
    fn f64(&mut self, field: &str) -> Result<f64, BinaryError> {
        let at = self.at;
        let v = self.take::<8>(field).map(f64::from_le_bytes)?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.fail(at, field, format!("{v} is not a finite number")))
        }
    }
}

/// Bytes of one contact record with u32 and with u16 particle indices.
const CONTACT_U32: usize = 8 + 6 * 8;
const CONTACT_U16: usize = 4 + 6 * 8;

/// Parse an LF_DEM binary state (formats 1 and 2; format 3, with fixed wall particles, is
/// refused, and so are rolling springs: rolling friction is not simulated, and LF_DEM's
/// default leaves them zero).
pub fn parse_binary(bytes: &[u8]) -> Result<BinaryState, BinaryError> {
    let mut r = Reader { bytes, at: 0 };
    let first = r.i32("format switch or np")?;
    let (format, np) = if first == -1 {
        let at = r.at;
        let version = r.i32("format")?;
        if version != 2 {
            return Err(r.fail(
                at,
                "format",
                match version {
                    3 => "format 3 (fixed-velocity wall particles) is not supported".to_string(),
                    v => format!("unknown format {v} (1 and 2 are read)"),
                },
            ));
        }
        (2, r.i32("np")?)
    } else {
        (1, first)
    };
    let np_at = r.at - 4;
    if np <= 0 {
        return Err(r.fail(np_at, "np", format!("{np} particles")));
    }
    let np = np as usize;
    // The particle block must fit before anything is allocated for it.
    let header = 6 * 8;
    if bytes.len() < r.at + header + np * 32 + 4 {
        return Err(r.fail(
            np_at,
            "np",
            format!(
                "{np} particles need {} bytes, the file has {}",
                r.at + header + np * 32 + 4,
                bytes.len()
            ),
        ));
    }
    let phi = r.f64("vf")?;
    let mut lengths = [0.0; 3];
    for (k, name) in ["lx", "ly", "lz"].into_iter().enumerate() {
        let at = r.at;
        lengths[k] = r.f64(name)?;
        if lengths[k] <= 0.0 {
            return Err(r.fail(
                at,
                name,
                format!("box length {} is not positive", lengths[k]),
            ));
        }
    }
    let shift = [r.f64("disp_x")?, r.f64("disp_y")?];
    let mut particles = Vec::with_capacity(np);
    for p in 0..np {
        let mut v = [0.0; 4];
        for (k, name) in ["x", "y", "z", "radius"].into_iter().enumerate() {
            let at = r.at;
            v[k] = r.f64(&format!("particle {p} {name}"))?;
            if k == 3 && v[3] <= 0.0 {
                return Err(r.fail(
                    at,
                    &format!("particle {p} radius"),
                    format!("{} is not positive", v[3]),
                ));
            }
        }
        particles.push(v);
    }
    let count_at = r.at;
    let count = r.u32("ncontacts")? as usize;
    let rest = bytes.len() - r.at;
    let wide = if rest == count * CONTACT_U32 {
        true
    } else if format == 1 && rest == count * CONTACT_U16 {
        false
    } else {
        return Err(r.fail(
            count_at,
            "ncontacts",
            format!(
                "{count} contacts need {} bytes after it, the file has {rest}",
                count * CONTACT_U32
            ),
        ));
    };
    let mut contacts = Vec::with_capacity(count);
    for c in 0..count {
        let at = r.at;
        let (p0, p1) = if wide {
            (
                r.u32(&format!("contact {c} p0"))? as usize,
                r.u32(&format!("contact {c} p1"))? as usize,
            )
        } else {
            (
                usize::from(r.u16(&format!("contact {c} p0"))?),
                usize::from(r.u16(&format!("contact {c} p1"))?),
            )
        };
        if p0 >= np || p1 >= np || p0 == p1 {
            return Err(r.fail(
                at,
                &format!("contact {c}"),
                format!("particles ({p0}, {p1}) are not two of the {np}"),
            ));
        }
        let mut d = [0.0; 6];
        let rolling_at = at + if wide { 8 } else { 4 } + 24;
        for (k, name) in [
            "disp_tan x",
            "disp_tan y",
            "disp_tan z",
            "disp_rolling x",
            "disp_rolling y",
            "disp_rolling z",
        ]
        .into_iter()
        .enumerate()
        {
            d[k] = r.f64(&format!("contact {c} {name}"))?;
        }
        if d[3..].iter().any(|&x| x != 0.0) {
            return Err(r.fail(
                rolling_at,
                &format!("contact {c} disp_rolling"),
                format!(
                    "{:?} is not zero: rolling friction is not simulated",
                    &d[3..]
                ),
            ));
        }
        contacts.push(StoredContact {
            p0,
            p1,
            disp_tan: [d[0], d[1], d[2]],
            disp_rolling: [d[3], d[4], d[5]],
        });
    }
    Ok(BinaryState {
        format,
        phi,
        lengths,
        shift,
        particles,
        contacts,
    })
}

/// LF_DEM's (x, y, z) → ours (x, z, −y).
fn to_ours(v: [f64; 3]) -> Vector3<f64> {
    Vector3::new(v[0], v[2], -v[1])
}

impl BinaryState {
    /// The state in our axes: positions wrapped into the box, the offset (disp_x, disp_y)
    /// as the in-plane shift (x, −y wrapped), every contact's tangential stretch; contact
    /// pairs keep LF_DEM's order.
    pub fn restart(&self) -> Restart {
        let [lx, ly, lz] = self.lengths;
        let mut cell = LeesEdwardsBox::new(Vector3::new(lx, lz, ly));
        let s = to_ours([self.shift[0], self.shift[1], 0.0]);
        // A zero-length advance wraps each in-plane component into the box.
        cell.shift = s;
        cell.advance(&Vector3::zeros(), 0.0, 0.0);
        let positions = self
            .particles
            .iter()
            .map(|p| cell.wrap_position(&to_ours([p[0], p[1], p[2]])).0)
            .collect();
        let radii = self.particles.iter().map(|p| p[3]).collect();
        let contacts = self
            .contacts
            .iter()
            .map(|c| RestartContact {
                i: c.p0,
                j: c.p1,
                stretch: to_ours(c.disp_tan),
            })
            .collect();
        Restart {
            configuration: Configuration {
                radii,
                positions,
                cell,
                phi: self.phi,
            },
            contacts,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_header_count_beyond_the_file_is_refused_before_anything_is_allocated() {
        // 10^15 particles announced in a 60-byte file: sizing vectors by it would abort.
        let text =
            "# np1 np2 vf lx ly lz vf1 vf2 disp\n# 1000000000000000 0 0.5 10 10 10\n1 1 1 1\n";
        let e = parse(text).unwrap_err().to_string();
        assert!(e.contains("1000000000000000 particles"), "{e}");
        assert!(e.contains("line 2"), "{e}");
        // The same header with the count the file has is read.
        let ok = "# np1 np2 vf lx ly lz vf1 vf2 disp\n# 1 0 0.5 10 10 10\n1 1 1 1\n";
        assert_eq!(parse(ok).unwrap().radii, vec![1.0]);
    }

    #[test]
    fn a_binary_count_beyond_the_file_is_refused() {
        // Format 2, np = i32::MAX, then nothing.
        let mut bytes = Vec::new();
        for v in [-1i32, 2, i32::MAX] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        let e = parse_binary(&bytes).unwrap_err().to_string();
        assert!(e.contains(&format!("{} particles need", i32::MAX)), "{e}");
    }
}
