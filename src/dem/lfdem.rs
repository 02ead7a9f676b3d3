//! Interoperability with LF_DEM: its initial-configuration text format (two `#` header lines
//! `# np1 np2 vf lx ly lz vf1 vf2 disp` and their values, then one `x y z radius` line per
//! particle). LF_DEM's axes are x flow, y vorticity, z gradient; ours are x flow, y gradient,
//! z vorticity, so (x, y, z)_ours = (x, z, −y)_LF_DEM, wrapped into the box (a proper
//! rotation: handedness is kept).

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
    let expected = (np1 + np2) as usize;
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
