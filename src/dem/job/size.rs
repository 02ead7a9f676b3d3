//! `dem.n: "auto"`: the size a tolerance needs. The replicas of a tolerance bound the
//! statistical error at one size; this adds the other half, the finite-size shift (N = 200,
//! 500 and 2000 differ systematically in dense suspensions).
//!
//! The rule (docs/dem-engine.md, "The size a tolerance needs"): run the whole job (its
//! replicas as the tolerance asks) at `n_start`, then at twice that, and compare the two:
//!
//! - the shift of η12_SS, relative: |η12_SS(2N) − η12_SS(N)| / η12_SS(2N), less the combined
//!   standard error of the two values (√(σ₁² + σ₂²) / η12_SS(2N)), floored at 0: the part
//!   of the difference their statistical errors do not explain;
//! - the shift of the normalised series the tolerance is on, η12/η12_SS at every output
//!   point (same strains at both sizes): the largest |Δ| less its combined standard error,
//!   floored at 0.
//!
//! The finite-size shift is the larger of the two. If it exceeds the tolerance, N doubles
//! again (and is compared with the previous size) while 2N ≤ `max_n`; otherwise the last
//! size is the result. The points stored are the largest size's; `accuracy.size` lists
//! every size run with its values and every comparison with its numbers, so the decision
//! can be checked from the report alone, and says which of the two limited the result
//! (`limited_by`: the larger of the final statistical error and the final shift).

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::sync::atomic::AtomicBool;

use serde::Serialize;

use super::{DemError, DemOutcome, Observer};
use crate::job::plan::{AutoSize, DemPlan, Packing};
use crate::series::Point;

/// One size of the study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SizeRun {
    pub n: usize,
    pub replicas: u32,
    pub eta12_ss: Option<f64>,
    /// The standard error of η12_SS used in the comparison (over replicas, else by block
    /// averaging).
    pub eta12_ss_err: Option<f64>,
    /// Largest standard error of η12/η12_SS over the points (the statistical error).
    pub max_relative_error: Option<f64>,
    pub steps: u64,
}

/// The comparison of two consecutive sizes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SizeComparison {
    pub from_n: usize,
    pub to_n: usize,
    /// |Δη12_SS| / η12_SS(to) and its combined relative standard error.
    pub eta12_ss_difference: f64,
    pub eta12_ss_difference_err: f64,
    /// max(0, difference − its error).
    pub eta12_ss_shift: f64,
    /// The same for η12/η12_SS, the largest over the output points.
    pub points_shift: f64,
    /// max(eta12_ss_shift, points_shift): what the tolerance is compared with.
    pub shift: f64,
    /// Whether a larger size was run after this comparison.
    pub grew: bool,
}

/// What `dem.n: "auto"` did (in `accuracy.size`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SizeStudy {
    pub rule: &'static str,
    pub tolerance: f64,
    pub n_start: usize,
    pub max_n: usize,
    pub sizes: Vec<SizeRun>,
    pub comparisons: Vec<SizeComparison>,
    /// The points are of this size.
    pub n: usize,
    /// The last comparison's shift is within the tolerance.
    pub finite_size_met: bool,
    /// `"finite size"` or `"statistical error"`: the larger of the last shift and the
    /// largest size's statistical error (`max_relative_error`).
    pub limited_by: &'static str,
}

pub const RULE: &str = "run n_start, then 2×; grow (2×) while the finite-size shift — max over \
    η12_SS (relative) and η12/η12_SS at every point of |Δ| less its combined standard error — \
    exceeds the tolerance and 2N ≤ max_n";

/// The plan at one size (no further sizing).
fn at_size(plan: &DemPlan, n: usize) -> DemPlan {
    let mut p = plan.clone();
    if let Packing::Generated { n: count, .. } = &mut p.packing {
        *count = n;
    }
    p.auto_size = None;
    p
}

/// Buffers one size's points, passes progress on (scaled into the size's share) and its
/// checkpoints under a name of its own (`n<N>/<track>`).
struct SizeObserver<'a> {
    inner: &'a mut dyn Observer,
    points: Vec<Vec<Point>>,
    prefix: String,
    /// This size's share of the whole: done before it, and its own part.
    before: f64,
    share: f64,
}

impl Observer for SizeObserver<'_> {
    fn point(&mut self, angle: usize, p: Point) -> ControlFlow<()> {
        self.points[angle].push(p);
        ControlFlow::Continue(())
    }

    fn progress(&mut self, fraction: f64) -> ControlFlow<()> {
        self.inner
            .progress((self.before + self.share * fraction).min(0.999))
    }

    fn checkpoint(&mut self, track: &str, strain: f64, data: Vec<u8>) {
        self.inner
            .checkpoint(&format!("{}{track}", self.prefix), strain, data);
    }
}

/// The statistical error of η12_SS used for the comparison.
fn ss_err(o: &DemOutcome) -> Option<f64> {
    o.accuracy
        .eta12_ss_err_replicas
        .or(o.accuracy.eta12_ss_err_blocks)
}

/// Compare two sizes' outcomes and points (same plan but N).
fn compare(
    a: (&DemOutcome, &[Vec<Point>], usize),
    b: (&DemOutcome, &[Vec<Point>], usize),
) -> SizeComparison {
    let (ea, eb) = (
        a.0.eta12_ss.unwrap_or(f64::NAN),
        b.0.eta12_ss.unwrap_or(f64::NAN),
    );
    let (sa, sb) = (ss_err(a.0).unwrap_or(0.0), ss_err(b.0).unwrap_or(0.0));
    let difference = (eb - ea).abs() / eb.abs();
    let difference_err = sa.hypot(sb) / eb.abs();
    let eta12_ss_shift = (difference - difference_err).max(0.0);
    let mut points_shift: f64 = 0.0;
    for (pa, pb) in a.1.iter().zip(b.1) {
        for (p, q) in pa.iter().zip(pb) {
            let (y, z) = (p.eta12 / ea, q.eta12 / eb);
            let err = (p.eta12_err.unwrap_or(0.0) / ea).hypot(q.eta12_err.unwrap_or(0.0) / eb);
            points_shift = points_shift.max(((z - y).abs() - err).max(0.0));
        }
    }
    SizeComparison {
        from_n: a.2,
        to_n: b.2,
        eta12_ss_difference: difference,
        eta12_ss_difference_err: difference_err,
        eta12_ss_shift,
        points_shift,
        shift: eta12_ss_shift.max(points_shift),
        grew: false,
    }
}

/// Run `plan` (with `dem.n: "auto"`) size by size as the rule says; emit the largest
/// size's points at the end.
pub(super) fn solve_sized(
    plan: &DemPlan,
    auto: AutoSize,
    spec_hash: &str,
    observer: &mut dyn Observer,
    resume: &HashMap<String, Vec<u8>>,
    halt: &AtomicBool,
) -> Result<DemOutcome, DemError> {
    let tolerance = plan.replicas.tolerance.unwrap_or(0.0);
    let sizes = auto.sizes();
    // Progress as a share of the worst case (every size), in step-cost units: monotone.
    let weight = |n: usize| {
        crate::job::cost::cpu_s_per_step(plan, n) * crate::job::cost::steps_per_strain(plan, n)
    };
    let total: f64 = sizes.iter().map(|&n| weight(n)).sum();
    let mut done = 0.0;
    let mut runs: Vec<(usize, DemOutcome, Vec<Vec<Point>>)> = Vec::new();
    let mut comparisons: Vec<SizeComparison> = Vec::new();
    for &n in &sizes {
        let sized = at_size(plan, n);
        let prefix = format!("n{n}/");
        let own: HashMap<String, Vec<u8>> = resume
            .iter()
            .filter_map(|(k, v)| k.strip_prefix(&prefix).map(|t| (t.to_string(), v.clone())))
            .collect();
        let mut buffer = SizeObserver {
            inner: &mut *observer,
            points: vec![Vec::new(); plan.theta_deg.len()],
            prefix,
            before: done / total,
            share: weight(n) / total,
        };
        let outcome = super::solve_fixed(&sized, spec_hash, &mut buffer, &own, halt)?;
        let points = buffer.points;
        done += weight(n);
        if outcome.stopped {
            return Ok(outcome);
        }
        runs.push((n, outcome, points));
        if let [.., a, b] = runs.as_slice() {
            let c = compare((&a.1, &a.2, a.0), (&b.1, &b.2, b.0));
            let grow = c.shift > tolerance;
            comparisons.push(c);
            if !grow {
                break;
            }
            if let Some(last) = comparisons.last_mut() {
                // Grows unless this was the largest size allowed (the loop ends).
                last.grew = sizes.last() != Some(&n);
            }
        }
    }
    let study_sizes = runs
        .iter()
        .map(|(n, o, _)| SizeRun {
            n: *n,
            replicas: o.accuracy.replicas,
            eta12_ss: o.eta12_ss,
            eta12_ss_err: ss_err(o),
            max_relative_error: o.accuracy.max_relative_error,
            steps: o.accuracy.steps,
        })
        .collect();
    let steps: u64 = runs.iter().map(|r| r.1.accuracy.steps).sum();
    let (n, mut outcome, points) = runs.pop().expect("at least one size ran");
    let last_shift = comparisons.last().map_or(f64::INFINITY, |c| c.shift);
    let statistical = outcome.accuracy.max_relative_error.unwrap_or(f64::INFINITY);
    // Emit the chosen size's points in the order its run gave them (angle-major).
    'emit: for (angle, series) in points.into_iter().enumerate() {
        for p in series {
            if observer.point(angle, p).is_break() {
                outcome.stopped = true;
                break 'emit;
            }
        }
    }
    outcome.accuracy.steps = steps;
    outcome.accuracy.size = Some(Box::new(SizeStudy {
        rule: RULE,
        tolerance,
        n_start: auto.start,
        max_n: auto.max,
        sizes: study_sizes,
        comparisons,
        n,
        finite_size_met: last_shift <= tolerance,
        limited_by: if last_shift >= statistical {
            "finite size"
        } else {
            "statistical error"
        },
    }));
    Ok(outcome)
}
