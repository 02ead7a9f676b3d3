//! The stage displacements that realise a shear-rotation protocol on the cross rheometer.
//!
//! Stage x moves along the preshear direction e1, stage z along e3 (the preshear's vorticity
//! direction); the gradient e2 is normal to the plates. The top plate moves relative to the
//! bottom one at v = rate · gap along the current flow direction: first e1 for the preshear
//! strain, then e1' = cos θ e1 − sin θ e3 (the convention of the model's shear frame) for the
//! strain after the rotation. Both legs are straight, so a path's extent on each axis is
//! reached at its corners, and its span is what must fit a stage's stroke. A flow
//! program's path ([`program_spans`]) follows its segments: straight legs, arcs, and for
//! force control the half-disc the velocity stays in.

use serde::Serialize;

use crate::angle::sin_cos_deg;
use crate::job::program::{Program, Segment};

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

/// An interval on one stage axis, m.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Range {
    lo: f64,
    hi: f64,
}

impl Range {
    const POINT: Range = Range { lo: 0.0, hi: 0.0 };
    fn with(self, v: f64) -> Range {
        Range {
            lo: self.lo.min(v),
            hi: self.hi.max(v),
        }
    }
    fn cover(self, o: Range) -> Range {
        self.with(o.lo).with(o.hi)
    }
    fn plus(self, o: Range) -> Range {
        Range {
            lo: self.lo + o.lo,
            hi: self.hi + o.hi,
        }
    }
}

/// Where one segment takes the plate relative to its start, per axis (x, z): the range
/// of the path, and the range of its end (a point, unless the direction is an output).
fn segment_reach(gap_m: f64, segment: &Segment) -> ([Range; 2], [Range; 2]) {
    let length = segment.strain() * gap_m;
    // u(ψ) = (cos ψ, −sin ψ) on (x, z).
    let at = |psi_deg: f64, r: f64| {
        let (s, c) = sin_cos_deg(psi_deg);
        [r * c, -r * s]
    };
    // The multiples of 90° strictly inside (a, b): where cos or sin has an extremum.
    let quarters = |a: f64, b: f64| {
        let (lo, hi) = (a.min(b), a.max(b));
        let first = (lo / 90.0).floor() as i64 + 1;
        let last = (hi / 90.0).ceil() as i64 - 1;
        (first..=last).map(|k| k as f64 * 90.0)
    };
    let straight = |d: f64| {
        let e = at(d, length);
        let r = [Range::POINT.with(e[0]), Range::POINT.with(e[1])];
        let end = [Range { lo: e[0], hi: e[0] }, Range { lo: e[1], hi: e[1] }];
        (r, end)
    };
    match segment {
        Segment::Shear(d) => straight(d.direction_deg),
        Segment::Turn(t) if (t.to_deg - t.from_deg).abs() < 1e-9 => straight(t.from_deg),
        Segment::Turn(t) => {
            // dψ/dl = ω: x = (sin ψ − sin ψ0)/ω, z = (cos ψ − cos ψ0)/ω, extremes at the
            // ends and where ψ crosses a multiple of 90°.
            let omega = (t.to_deg - t.from_deg).to_radians() / length;
            let pos = |psi: f64| {
                let (s, c) = sin_cos_deg(psi);
                let (s0, c0) = sin_cos_deg(t.from_deg);
                [(s - s0) / omega, (c - c0) / omega]
            };
            let mut r = [Range::POINT; 2];
            for psi in quarters(t.from_deg, t.to_deg).chain([t.to_deg]) {
                let p = pos(psi);
                r = [r[0].with(p[0]), r[1].with(p[1])];
            }
            let e = pos(t.to_deg);
            (
                r,
                [Range { lo: e[0], hi: e[0] }, Range { lo: e[1], hi: e[1] }],
            )
        }
        Segment::Force(f) => {
            // The velocity stays within 90° of the force (docs/programs.md): every point
            // of the path, and its end, lies in the half-disc of radius `length` ahead of d.
            let d = f.direction_deg;
            let mut r = [Range::POINT; 2];
            for psi in quarters(d - 90.0, d + 90.0).chain([d - 90.0, d + 90.0]) {
                let p = at(psi, length);
                r = [r[0].with(p[0]), r[1].with(p[1])];
            }
            (r, r)
        }
        // No flow segment reaches an experiment (refused at validation): no motion.
        Segment::Flow(_) => ([Range::POINT; 2], [Range::POINT; 2]),
    }
}

/// The span (max − min, m) of a program's path on the x and z stages after the preshear
/// (`[0]`) and after each segment (`[j + 1]`): the preshear along x, then each segment's
/// path. A force segment's direction is an output, so its reach is bounded by the
/// half-disc its velocity stays in, and the segments after it start anywhere in it: the
/// spans are an upper bound there, exact for shear and turn segments.
pub fn program_spans(gap_m: f64, preshear: f64, program: &Program) -> Vec<[f64; 2]> {
    let start = [
        Range {
            lo: preshear * gap_m,
            hi: preshear * gap_m,
        },
        Range::POINT,
    ];
    let mut extent = [Range::POINT.with(preshear * gap_m), Range::POINT];
    let mut at = start;
    let mut out = vec![[extent[0].hi - extent[0].lo, extent[1].hi - extent[1].lo]];
    for segment in &program.segments {
        let (reach, end) = segment_reach(gap_m, segment);
        for axis in 0..2 {
            extent[axis] = extent[axis].cover(at[axis].plus(reach[axis]));
            at[axis] = at[axis].plus(end[axis]);
        }
        out.push([extent[0].hi - extent[0].lo, extent[1].hi - extent[1].lo]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::job::program::{Directed, Turn};

    #[test]
    fn a_programs_spans_follow_its_path() {
        let shear = |d: f64, s: f64| {
            Segment::Shear(Directed {
                direction_deg: d,
                strain: s,
            })
        };
        // 2 along x, then 3 along 90° (−z), then 1 back along 180°.
        let p = Program {
            label: None,
            segments: vec![shear(90.0, 3.0), shear(180.0, 1.0)],
        };
        let s = program_spans(1e-3, 2.0, &p);
        assert_eq!(s.len(), 3);
        assert!((s[0][0] - 2e-3).abs() < 1e-15 && s[0][1] == 0.0);
        assert!((s[1][1] - 3e-3).abs() < 1e-15);
        assert!((s[2][0] - 2e-3).abs() < 1e-15, "{s:?}");
        // A full circle of circumference 2π g: its diameter 2 g on both axes.
        let c = Program {
            label: None,
            segments: vec![Segment::Turn(Turn {
                from_deg: 0.0,
                to_deg: 360.0,
                strain: std::f64::consts::TAU,
            })],
        };
        let s = program_spans(1e-3, 0.0, &c);
        assert!(
            (s[1][0] - 2e-3).abs() < 1e-15 && (s[1][1] - 2e-3).abs() < 1e-15,
            "{s:?}"
        );
        // Force along 0 for 1: anywhere within the half-disc ahead, x ∈ [0, 1], z ∈ [−1, 1].
        let f = Program {
            label: None,
            segments: vec![Segment::Force(Directed {
                direction_deg: 0.0,
                strain: 1.0,
            })],
        };
        let s = program_spans(1e-3, 0.0, &f);
        assert!((s[1][0] - 1e-3).abs() < 1e-15 && (s[1][1] - 2e-3).abs() < 1e-15);
    }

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
