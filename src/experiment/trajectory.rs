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
    program_extents(gap_m, preshear, program)
        .iter()
        .map(|e| [e[0].hi - e[0].lo, e[1].hi - e[1].lo])
        .collect()
}

/// The extent (x, z ranges from the start, m) of a program's path after the preshear and
/// after each segment ([`program_spans`]'s, before taking their widths).
fn program_extents(gap_m: f64, preshear: f64, program: &Program) -> Vec<[Range; 2]> {
    let start = [
        Range {
            lo: preshear * gap_m,
            hi: preshear * gap_m,
        },
        Range::POINT,
    ];
    let mut extent = [Range::POINT.with(preshear * gap_m), Range::POINT];
    let mut at = start;
    let mut out = vec![extent];
    for segment in &program.segments {
        let (reach, end) = segment_reach(gap_m, segment);
        for axis in 0..2 {
            extent[axis] = extent[axis].cover(at[axis].plus(reach[axis]));
            at[axis] = at[axis].plus(end[axis]);
        }
        out.push(extent);
    }
    out
}

/// One program's stage programme: the preshear along x, then each segment's path, sampled
/// every `dt_s` and at every segment boundary.
///
/// Under force control the instrument holds the force, not the path: the plate's direction
/// is an output, so from a `force` segment's start on the positions (and in it the
/// velocity's direction) are not prescribed and are `null`; `force_direction_deg` gives the
/// force's direction there. The start positions centre the path's extent in the stroke,
/// the force segments' reach bounded as the stroke check bounds it ([`program_spans`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProgramPath {
    /// Its index in `protocol.programs`.
    pub program: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    pub start_x_m: f64,
    pub start_z_m: f64,
    /// Time of the program's start (the end of the preshear) and of its end, s.
    pub program_at_s: f64,
    pub end_s: f64,
    /// Each segment's start and end, s from the start of the preshear.
    pub segments: Vec<SegmentSpan>,
    /// Samples: time, strain since the program's start (negative in the preshear), the
    /// segment (`null` in the preshear), the velocity's direction ψ, the force's direction
    /// under force control, and the top plate's displacement from the start.
    pub t_s: Vec<f64>,
    pub strain: Vec<f64>,
    pub segment: Vec<Option<u32>>,
    pub direction_deg: Vec<Option<f64>>,
    pub force_direction_deg: Vec<Option<f64>>,
    pub x_m: Vec<Option<f64>>,
    pub z_m: Vec<Option<f64>>,
}

/// A segment's place in time and how it is driven.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentSpan {
    /// `shear`, `turn` or `force`.
    pub kind: &'static str,
    pub start_s: f64,
    pub end_s: f64,
    /// `position` (the stages follow the path) or `force` (the force is held).
    pub control: &'static str,
}

/// The stage programme of `program` (index `index`), sampled every `dt_s`.
pub fn program_path(
    gap_m: f64,
    stroke_m: f64,
    rate: f64,
    preshear: f64,
    index: usize,
    program: &Program,
    dt_s: f64,
) -> ProgramPath {
    let t0 = preshear / rate;
    let mut bounds = vec![0.0];
    for s in &program.segments {
        bounds.push(bounds.last().copied().unwrap_or(0.0) + s.strain());
    }
    let total = bounds.last().copied().unwrap_or(0.0);
    let t_end = t0 + total / rate;
    let extent = program_extents(gap_m, preshear, program)
        .pop()
        .unwrap_or([Range::POINT; 2]);
    let centre = |r: Range| (stroke_m - (r.hi - r.lo)) / 2.0 - r.lo;
    let mut times: Vec<f64> = (0..=(t_end / dt_s).floor() as usize)
        .map(|i| i as f64 * dt_s)
        .collect();
    times.extend(bounds.iter().map(|b| t0 + b / rate));
    times.sort_by(f64::total_cmp);
    times.dedup_by(|a, b| (*a - *b).abs() <= 1e-12 * t_end.max(1.0));
    // Each segment's start position, as long as no force segment came before.
    let mut starts: Vec<Option<(f64, f64)>> = Vec::with_capacity(program.segments.len());
    let mut at = Some((preshear * gap_m, 0.0));
    for s in &program.segments {
        starts.push(at);
        at = match (at, s) {
            (Some(p), Segment::Shear(_) | Segment::Turn(_)) => {
                let (_, e) = place(gap_m, s, s.strain());
                Some((p.0 + e.0, p.1 + e.1))
            }
            _ => None,
        };
    }
    let mut path = ProgramPath {
        program: index,
        label: program.label.clone(),
        start_x_m: centre(extent[0]),
        start_z_m: centre(extent[1]),
        program_at_s: t0,
        end_s: t_end,
        segments: program
            .segments
            .iter()
            .enumerate()
            .map(|(j, s)| SegmentSpan {
                kind: s.name(),
                start_s: t0 + bounds[j] / rate,
                end_s: t0 + bounds[j + 1] / rate,
                control: if matches!(s, Segment::Force(_)) {
                    "force"
                } else {
                    "position"
                },
            })
            .collect(),
        t_s: Vec::with_capacity(times.len()),
        strain: Vec::with_capacity(times.len()),
        segment: Vec::with_capacity(times.len()),
        direction_deg: Vec::with_capacity(times.len()),
        force_direction_deg: Vec::with_capacity(times.len()),
        x_m: Vec::with_capacity(times.len()),
        z_m: Vec::with_capacity(times.len()),
    };
    for t in times {
        let strain = (t - t0) * rate;
        let (segment, direction, force, xz) = if strain < 0.0 || program.segments.is_empty() {
            (None, Some(0.0), None, Some((rate * gap_m * t, 0.0)))
        } else {
            // The segment this strain is in; a boundary belongs to the segment it starts.
            let j = (0..program.segments.len())
                .rfind(|&j| bounds[j] <= strain * (1.0 + 1e-12))
                .unwrap_or(0);
            let s = &program.segments[j];
            let within = (strain - bounds[j]).clamp(0.0, s.strain());
            let (psi, d) = place(gap_m, s, within);
            let force = match s {
                Segment::Force(f) => Some(f.direction_deg),
                _ => None,
            };
            let xz = starts[j]
                .filter(|_| force.is_none())
                .map(|p| (p.0 + d.0, p.1 + d.1));
            (Some(j as u32), psi.filter(|_| force.is_none()), force, xz)
        };
        path.t_s.push(t);
        path.strain.push(strain);
        path.segment.push(segment);
        path.direction_deg.push(direction);
        path.force_direction_deg.push(force);
        path.x_m.push(xz.map(|p| p.0));
        path.z_m.push(xz.map(|p| p.1));
    }
    path
}

/// Where a `shear` or `turn` segment has taken the plate after `within` of its strain: the
/// velocity's direction there and the displacement (x, z, m) from the segment's start.
fn place(gap_m: f64, segment: &Segment, within: f64) -> (Option<f64>, (f64, f64)) {
    let l = within * gap_m;
    match segment {
        Segment::Shear(d) => {
            let (s, c) = sin_cos_deg(d.direction_deg);
            (Some(d.direction_deg), (l * c, -l * s))
        }
        Segment::Turn(t) => {
            let psi = t.from_deg + (t.to_deg - t.from_deg) * within / t.strain;
            let omega = (t.to_deg - t.from_deg).to_radians() / (t.strain * gap_m);
            // Equal ends: a straight leg (as the stroke check has it).
            if (t.to_deg - t.from_deg).abs() < 1e-9 {
                let (s, c) = sin_cos_deg(t.from_deg);
                return (Some(psi), (l * c, -l * s));
            }
            let (s, c) = sin_cos_deg(psi);
            let (s0, c0) = sin_cos_deg(t.from_deg);
            (Some(psi), ((s - s0) / omega, (c - c0) / omega))
        }
        Segment::Force(_) | Segment::Flow(_) => (None, (0.0, 0.0)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::job::program::{Directed, Turn};

    #[test]
    fn a_program_path_is_the_theta_path_it_spells_a_circle_closes_and_force_is_not_prescribed() {
        let (gap, stroke, rate, pre) = (1e-3, 0.05, 0.4, 5.0);
        // A one-segment shear along 120° is the θ = 120° programme, sample by sample.
        let one = &crate::job::program::theta_programs(&[120.0], 3.0)[0];
        let p = program_path(gap, stroke, rate, pre, 0, one, 0.5);
        let a = path(gap, stroke, rate, pre, 3.0, 120.0, 0.5);
        assert_eq!(p.t_s, a.t_s);
        assert!((p.start_x_m - a.start_x_m).abs() < 1e-15);
        assert!((p.start_z_m - a.start_z_m).abs() < 1e-15);
        assert!((p.end_s - a.end_s).abs() < 1e-12);
        for k in 0..a.t_s.len() {
            assert!((p.x_m[k].unwrap() - a.x_m[k]).abs() < 1e-15, "{k}");
            assert!((p.z_m[k].unwrap() - a.z_m[k]).abs() < 1e-15, "{k}");
        }
        // Shear along 90° for 1, then a full circle of strain 2π: radius = gap, every
        // sample of the circle at that distance from its centre, and back at its start.
        let circle = Program {
            label: None,
            segments: vec![
                Segment::Shear(Directed {
                    direction_deg: 90.0,
                    strain: 1.0,
                }),
                Segment::Turn(Turn {
                    from_deg: 90.0,
                    to_deg: 450.0,
                    strain: std::f64::consts::TAU,
                }),
            ],
        };
        let c = program_path(gap, stroke, rate, pre, 1, &circle, 0.05);
        let start = (pre * gap, -gap);
        let on: Vec<(f64, f64)> = (0..c.t_s.len())
            .filter(|&k| c.segment[k] == Some(1))
            .map(|k| (c.x_m[k].unwrap(), c.z_m[k].unwrap()))
            .collect();
        assert!((on[0].0 - start.0).abs() < 1e-15 && (on[0].1 - start.1).abs() < 1e-15);
        let last = on.last().unwrap();
        assert!(
            (last.0 - start.0).hypot(last.1 - start.1) < 1e-12,
            "{last:?}"
        );
        // The centre from the extremes (sampled every 0.02 rad: within 5e-5 of the radius).
        let mid = |f: fn(&(f64, f64)) -> f64| {
            let (lo, hi) = on
                .iter()
                .map(f)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                    (lo.min(v), hi.max(v))
                });
            (lo + hi) / 2.0
        };
        let (centre_x, centre_z) = (mid(|p| p.0), mid(|p| p.1));
        let (lo, hi) = on[..on.len() - 1]
            .iter()
            .map(|p| (p.0 - centre_x).hypot(p.1 - centre_z))
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), r| {
                (lo.min(r), hi.max(r))
            });
        assert!(
            hi - lo < 1e-3 * gap && (hi / gap - 1.0).abs() < 1e-2,
            "{lo} {hi}"
        );
        // Placed at its start positions, the whole path stays within both strokes.
        for k in 0..c.t_s.len() {
            let x = c.start_x_m + c.x_m[k].unwrap();
            let z = c.start_z_m + c.z_m[k].unwrap();
            assert!((-1e-15..=stroke + 1e-15).contains(&x) && (-1e-15..=stroke).contains(&z));
        }
        // Force control after a shear: positions and ψ not prescribed from the force's start.
        let forced = Program {
            label: Some("f".into()),
            segments: vec![
                Segment::Shear(Directed {
                    direction_deg: 0.0,
                    strain: 1.0,
                }),
                Segment::Force(Directed {
                    direction_deg: 30.0,
                    strain: 1.0,
                }),
            ],
        };
        let f = program_path(gap, stroke, rate, pre, 2, &forced, 0.5);
        assert_eq!(f.segments[1].control, "force");
        for k in 0..f.t_s.len() {
            let in_force = f.segment[k] == Some(1);
            assert_eq!(f.x_m[k].is_none(), in_force, "{k}");
            assert_eq!(f.force_direction_deg[k], in_force.then_some(30.0));
            assert_eq!(f.direction_deg[k].is_none(), in_force);
        }
    }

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
