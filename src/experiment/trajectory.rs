//! The stage displacements that realise a shear-rotation protocol on the cross rheometer.
//!
//! Stage x moves along the preshear direction e1, stage z along e3 (the preshear's vorticity
//! direction); the gradient e2 is normal to the plates. The top plate moves relative to the
//! bottom one at v = rate · gap along the current flow direction: first e1 for the preshear
//! strain, then e1' = cos θ e1 − sin θ e3 (the convention of the model's shear frame) for the
//! strain after the rotation. Both legs are straight, so a path's extent on each axis is
//! reached at its corners, and its span is what must fit a stage's stroke.

use serde::Serialize;

use crate::angle::sin_cos_deg;

/// Corners of the path, (x, z) in metres from the start: start, rotation, end.
pub fn corners(gap_m: f64, preshear: f64, strain: f64, theta_deg: f64) -> [(f64, f64); 3] {
    let (s, c) = sin_cos_deg(theta_deg);
    let xr = preshear * gap_m;
    [
        (0.0, 0.0),
        (xr, 0.0),
        (xr + strain * gap_m * c, -strain * gap_m * s),
    ]
}

/// Span (max − min) of the path on the x and z stages, metres.
pub fn span(gap_m: f64, preshear: f64, strain: f64, theta_deg: f64) -> [f64; 2] {
    let k = corners(gap_m, preshear, strain, theta_deg);
    let range = |f: fn(&(f64, f64)) -> f64| {
        let (lo, hi) = k
            .iter()
            .map(f)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            });
        hi - lo
    };
    [range(|p| p.0), range(|p| p.1)]
}

/// One angle's stage programme.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnglePath {
    pub theta_deg: f64,
    /// Stage positions at t = 0 that centre the path in the stroke (each stage's travel is
    /// [0, stroke]).
    pub start_x_m: f64,
    pub start_z_m: f64,
    /// Time of the rotation and of the end, seconds from the start of the preshear.
    pub rotation_at_s: f64,
    pub end_s: f64,
    /// Stage velocities before and after the rotation, m/s.
    pub velocity_preshear: [f64; 2],
    pub velocity_rotated: [f64; 2],
    /// Sampled top-plate displacement (relative to the bottom plate, from the start).
    pub t_s: Vec<f64>,
    pub x_m: Vec<f64>,
    pub z_m: Vec<f64>,
}

/// The programme of one angle, sampled every `dt_s` (and at the rotation and the end).
pub fn path(
    gap_m: f64,
    stroke_m: f64,
    rate: f64,
    preshear: f64,
    strain: f64,
    theta_deg: f64,
    dt_s: f64,
) -> AnglePath {
    let (s, c) = sin_cos_deg(theta_deg);
    let v = rate * gap_m;
    let t_rot = preshear / rate;
    let t_end = t_rot + strain / rate;
    let k = corners(gap_m, preshear, strain, theta_deg);
    let lo = |f: fn(&(f64, f64)) -> f64| k.iter().map(f).fold(f64::INFINITY, f64::min);
    let hi = |f: fn(&(f64, f64)) -> f64| k.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
    let centre = |lo: f64, hi: f64| (stroke_m - (hi - lo)) / 2.0 - lo;
    let mut times: Vec<f64> = Vec::new();
    let n = (t_end / dt_s).floor() as usize;
    for i in 0..=n {
        times.push(i as f64 * dt_s);
    }
    times.push(t_rot);
    times.push(t_end);
    times.sort_by(f64::total_cmp);
    times.dedup_by(|a, b| (*a - *b).abs() <= 1e-12 * t_end.max(1.0));
    let at = |t: f64| {
        if t <= t_rot {
            (v * t, 0.0)
        } else {
            let u = v * (t - t_rot);
            (k[1].0 + u * c, -u * s)
        }
    };
    let (x_m, z_m) = times.iter().map(|&t| at(t)).unzip();
    AnglePath {
        theta_deg,
        start_x_m: centre(lo(|p| p.0), hi(|p| p.0)),
        start_z_m: centre(lo(|p| p.1), hi(|p| p.1)),
        rotation_at_s: t_rot,
        end_s: t_end,
        velocity_preshear: [v, 0.0],
        velocity_rotated: [v * c, -v * s],
        t_s: times,
        x_m,
        z_m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reversal_comes_back_and_a_right_angle_moves_z() {
        // 10 + 10 strain units at 1 mm: θ = 180 returns to the start, θ = 0 goes 20 mm.
        assert_eq!(span(1e-3, 10.0, 10.0, 180.0), [0.01, 0.0]);
        let s = span(1e-3, 10.0, 10.0, 0.0);
        assert!((s[0] - 0.02).abs() < 1e-15 && s[1] == 0.0);
        assert_eq!(span(1e-3, 10.0, 10.0, 90.0), [0.01, 0.01]);
        let p = path(1e-3, 0.025, 0.4, 10.0, 10.0, 90.0, 1.0);
        assert_eq!((p.rotation_at_s, p.end_s), (25.0, 50.0));
        let last = p.t_s.len() - 1;
        assert!((p.x_m[last] - 0.01).abs() < 1e-15 && (p.z_m[last] + 0.01).abs() < 1e-15);
        // Centred: 7.5 mm of margin on each side of x's 10 mm.
        assert!((p.start_x_m - 0.0075).abs() < 1e-15);
    }
}
