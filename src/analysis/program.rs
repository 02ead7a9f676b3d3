//! Features of a flow program's series (docs/programs.md), per segment: what a change of
//! direction does (the η12 minimum over the η12 just before it, its strain, η32 at 0⁺), and
//! for force control how the plate's velocity turns away from the force (ψ − d at 0⁺, its
//! largest excursion, the sideways drift ∫ sin(ψ − d) dγ). A model's series gives them from
//! its points ([`features`]); a measured one (an experiment's upload) from local fits, each
//! with its standard error ([`measured_features`]).

use serde::Serialize;

use crate::angle::sin_cos_deg;
use crate::job::program::{ProgramPlan, Segment};
use crate::series::Point;

/// Features of one program.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProgramFeatures {
    pub program: usize,
    pub segments: Vec<SegmentFeatures>,
}

/// Features of one segment; `None` where the segment has too few points (it jammed, or it
/// reports only its 0⁺).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentFeatures {
    pub segment: usize,
    /// `shear`, `turn`, `force` or `flow`.
    pub kind: &'static str,
    pub points: usize,
    /// η12 just before the segment: the previous segment's last point, or η12_SS of the
    /// preshear for the first segment.
    pub eta12_before: Option<f64>,
    /// min η12 over the segment / `eta12_before`.
    pub eta12_min_ratio: Option<f64>,
    /// Segment strain of that minimum (the output point's).
    pub gamma_min: Option<f64>,
    /// η12 and η32 at the segment's 0⁺, over `eta12_before`.
    pub eta12_0_ratio: Option<f64>,
    pub eta32_0_ratio: Option<f64>,
    /// Standard errors of the above, where the source has noise (an experiment:
    /// [`measured_features`]); absent for the deterministic model.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub errors: Option<SegmentErrors>,
    /// Force control only: the velocity's angle from the force, degrees.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub force: Option<ForceFeatures>,
}

/// How the plate's velocity turns away from an imposed force.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ForceFeatures {
    /// ψ − d at the segment's 0⁺, degrees.
    pub deviation_0_deg: f64,
    /// The value of ψ − d of largest magnitude over the segment, degrees, and its strain.
    pub max_deviation_deg: f64,
    pub max_deviation_strain: f64,
    /// ∫ sin(ψ − d) dγ over the segment's output points (trapezoids): the plate's sideways
    /// displacement perpendicular to the force, in units of the gap; positive when the
    /// velocity turned to larger angles than the force (ψ > d), the plate then moving along
    /// −e3'(d) (u(ψ)·e3'(d) = sin(d − ψ)).
    pub sideways_drift: f64,
    /// Standard errors where the source has noise (the noise of ψ from second differences
    /// within the segment): of ψ − d at 0⁺ and of the drift.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub deviation_0_deg_err: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sideways_drift_err: Option<f64>,
}

/// Standard errors of a measured segment's features (noise propagated through the fits of
/// [`crate::analysis::noisy`], combined with the error of `eta12_before`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SegmentErrors {
    pub eta12_before: Option<f64>,
    pub eta12_min_ratio: Option<f64>,
    pub gamma_min: Option<f64>,
    pub eta12_0_ratio: Option<f64>,
    pub eta32_0_ratio: Option<f64>,
    /// The minimum lies at an end of the segment's data (it is then an average there).
    pub min_at_boundary: Option<bool>,
}

/// The noise a measured program's features are read with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    /// Standard deviation of one sample of η12 and of η32 (η0 units).
    pub eta12: f64,
    pub eta32: f64,
    /// Standard error of η12_SS (η0 units).
    pub eta12_ss_err: f64,
    /// Lowest usable strain after a change (η at 0⁺ is read there).
    pub first_usable_strain: f64,
}

/// The features of `points` (one program's series, in order) run by `plan`.
pub fn features(plan: &ProgramPlan, points: &[Point], eta12_ss: Option<f64>) -> ProgramFeatures {
    let program = points
        .first()
        .and_then(|p| p.program)
        .map_or(0, |a| a.program as usize);
    let mut before = eta12_ss;
    let mut segments = Vec::with_capacity(plan.segments.len());
    for (j, seg) in plan.segments.iter().enumerate() {
        let own: Vec<&Point> = points
            .iter()
            .filter(|p| p.program.is_some_and(|a| a.segment as usize == j))
            .collect();
        segments.push(segment_features(j, &seg.segment, &own, before));
        if let Some(last) = own.last() {
            before = Some(last.eta12);
        }
    }
    ProgramFeatures { program, segments }
}

fn segment_features(
    index: usize,
    segment: &Segment,
    points: &[&Point],
    before: Option<f64>,
) -> SegmentFeatures {
    let ratio = |x: f64| before.filter(|b| *b != 0.0).map(|b| x / b);
    let min = points
        .iter()
        .min_by(|a, b| a.eta12.total_cmp(&b.eta12))
        .filter(|_| points.len() > 1);
    let first = points.first();
    let force = match segment {
        Segment::Force(f) if !points.is_empty() => Some(force_features(f.direction_deg, points)),
        _ => None,
    };
    SegmentFeatures {
        segment: index,
        kind: segment.name(),
        points: points.len(),
        eta12_before: before,
        eta12_min_ratio: min.and_then(|p| ratio(p.eta12)),
        gamma_min: min.and_then(|p| p.program.map(|a| a.segment_strain)),
        eta12_0_ratio: first.and_then(|p| ratio(p.eta12)),
        eta32_0_ratio: first.and_then(|p| ratio(p.eta32)),
        errors: None,
        force,
    }
}

/// `x / b` with its standard error from those of x and b.
fn ratio_err(x: f64, ex: f64, b: f64, eb: f64) -> Option<(f64, f64)> {
    (b != 0.0 && b.is_finite()).then(|| {
        let r = x / b;
        (r, (ex / b).hypot(r * eb / b))
    })
}

/// The features of a measured program's series (an experiment's upload), each with its
/// standard error: instead of single samples, the local parabolas of
/// [`crate::analysis::noisy`] over each segment's strain — the minimum's vertex, the value
/// at the first usable strain (η at 0⁺), and η12 just before a segment read at the end of
/// the segment before it (a parabola over its last 0.05 of strain).
pub fn measured_features(
    plan: &ProgramPlan,
    points: &[Point],
    eta12_ss: Option<f64>,
    noise: &Noise,
) -> ProgramFeatures {
    use crate::analysis::noisy;
    let program = points
        .first()
        .and_then(|p| p.program)
        .map_or(0, |a| a.program as usize);
    let mut before = eta12_ss.map(|b| (b, noise.eta12_ss_err));
    let mut segments = Vec::with_capacity(plan.segments.len());
    for (j, seg) in plan.segments.iter().enumerate() {
        let own: Vec<&Point> = points
            .iter()
            .filter(|p| p.program.is_some_and(|a| a.segment as usize == j))
            .collect();
        let xs: Vec<f64> = own
            .iter()
            .filter_map(|p| p.program.map(|a| a.segment_strain))
            .collect();
        let y12: Vec<f64> = own.iter().map(|p| p.eta12).collect();
        let y32: Vec<f64> = own.iter().map(|p| p.eta32).collect();
        let mut f = segment_features(j, &seg.segment, &own, before.map(|b| b.0));
        let mut errors = SegmentErrors {
            eta12_before: before.map(|b| b.1),
            eta12_min_ratio: None,
            gamma_min: None,
            eta12_0_ratio: None,
            eta32_0_ratio: None,
            min_at_boundary: None,
        };
        let (mut min_ratio, mut gamma, mut r12, mut r32) = (None, None, None, None);
        if xs.len() == own.len() && !xs.is_empty() {
            let (b, eb) = before.unwrap_or((f64::NAN, 0.0));
            if let Some(m) = noisy::minimum(&xs, &y12, noise.eta12) {
                if let Some((r, e)) = ratio_err(m.value, m.value_err, b, eb) {
                    min_ratio = Some(r);
                    errors.eta12_min_ratio = Some(e);
                }
                gamma = Some(m.at);
                errors.gamma_min = m.at_err;
                errors.min_at_boundary = Some(!m.interior);
            }
            let at = noise.first_usable_strain.min(xs[xs.len() - 1]);
            if let Some(v) = noisy::value_at(&xs, &y12, noise.eta12, at)
                && let Some((r, e)) = ratio_err(v.value, v.value_err, b, eb)
            {
                r12 = Some(r);
                errors.eta12_0_ratio = Some(e);
            }
            if let Some(v) = noisy::value_at(&xs, &y32, noise.eta32, at)
                && let Some((r, e)) = ratio_err(v.value, v.value_err, b, eb)
            {
                r32 = Some(r);
                errors.eta32_0_ratio = Some(e);
            }
            // η12 at the segment's end, for the next one: a parabola over its last stretch.
            let back_x: Vec<f64> = xs.iter().rev().map(|x| -x).collect();
            let back_y: Vec<f64> = y12.iter().rev().copied().collect();
            before = noisy::value_at(&back_x, &back_y, noise.eta12, back_x[0])
                .map(|v| (v.value, v.value_err));
        }
        f.eta12_min_ratio = min_ratio;
        f.gamma_min = gamma;
        f.eta12_0_ratio = r12;
        f.eta32_0_ratio = r32;
        f.errors = Some(errors);
        if let (Some(force), Segment::Force(d)) = (f.force.as_mut(), &seg.segment) {
            force_errors(force, d.direction_deg, &own);
        }
        segments.push(f);
    }
    ProgramFeatures { program, segments }
}

/// The errors of a measured force segment's features, from the noise of ψ (second
/// differences within the segment): ψ − d at 0⁺ is one sample's, the drift's is that noise
/// (in radians, |d sin/dψ| ≤ 1) through the trapezoid weights.
fn force_errors(force: &mut ForceFeatures, direction_deg: f64, points: &[&Point]) {
    let dev: Vec<(f64, f64)> = points
        .iter()
        .filter_map(|p| {
            let at = p.program?;
            Some((at.segment_strain, at.direction_deg? - direction_deg))
        })
        .collect();
    if dev.len() < 5 {
        return;
    }
    let y: Vec<f64> = dev.iter().map(|d| d.1).collect();
    let Some(sigma) = crate::experiment::convert::noise(&y) else {
        return;
    };
    let n = dev.len();
    let weights = (0..n).map(|i| {
        let left = if i > 0 { dev[i].0 - dev[i - 1].0 } else { 0.0 };
        let right = if i + 1 < n {
            dev[i + 1].0 - dev[i].0
        } else {
            0.0
        };
        0.5 * (left + right)
    });
    let w2: f64 = weights.map(|w| w * w).sum();
    force.deviation_0_deg_err = Some(sigma);
    force.sideways_drift_err = Some(sigma.to_radians() * w2.sqrt());
}

fn force_features(direction_deg: f64, points: &[&Point]) -> ForceFeatures {
    // (segment strain, ψ − d) of each point.
    let deviations: Vec<(f64, f64)> = points
        .iter()
        .filter_map(|p| {
            let at = p.program?;
            Some((at.segment_strain, at.direction_deg? - direction_deg))
        })
        .collect();
    let (deviation_0_deg, mut max_deviation_strain, mut max_deviation_deg) = deviations
        .first()
        .map_or((0.0, 0.0, 0.0), |&(s, d)| (d, s, d));
    for &(s, d) in &deviations {
        if d.abs() > max_deviation_deg.abs() {
            (max_deviation_strain, max_deviation_deg) = (s, d);
        }
    }
    let sideways_drift = deviations
        .windows(2)
        .map(|w| {
            let (s0, d0) = w[0];
            let (s1, d1) = w[1];
            0.5 * (s1 - s0) * (sin_cos_deg(d0).0 + sin_cos_deg(d1).0)
        })
        .sum();
    ForceFeatures {
        deviation_0_deg,
        max_deviation_deg,
        max_deviation_strain,
        sideways_drift,
        deviation_0_deg_err: None,
        sideways_drift_err: None,
    }
}
