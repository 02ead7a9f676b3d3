//! Profile likelihood of each freed parameter: χ² minimised over the others with the
//! parameter held on a sequence of values, and the interval where it stays within
//! Δχ² = s² of the best (s² = χ²/dof, the scale of the covariance errors: with correct
//! weights s² ≈ 1 and this is the textbook Δχ² = 1), reported beside the covariance error.
//!
//! For a model linear in its parameters the profile is the parabola whose half-width is
//! the covariance error, so the two agree exactly; where the model is nonlinear over the
//! interval they part, and by more than [`TRUST_FACTOR`] on either side the covariance error
//! is not to be trusted (`docs/fit.md`).
//!
//! The search along each side steps out by the covariance error (or a tenth of the range
//! where there is none) at 0.5, 1, 1.5, 2, 3, 4, 6, 8, 12, 16 of it until Δχ² passes s², then
//! finds the crossing by the secant method on √(Δχ²/s²) − 1 (exact in one step for a
//! parabola), within the parameter's bounds: a side that reaches its bound below s² is
//! open (`lower`/`upper` null). The minimisation over the others is the caller's (the fit's
//! own Levenberg–Marquardt, warm-started from the neighbouring profile point).

use serde::Serialize;

/// Beyond this ratio between a side of the profile interval and the covariance error (or
/// below its inverse) the covariance error is not to be trusted.
pub const TRUST_FACTOR: f64 = 2.0;

/// The steps out from the best value, in covariance errors.
const STEPS: [f64; 10] = [0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0];

/// Secant iterations for a crossing, and how close (in Δχ²/s²) is close enough.
const MAX_SECANT: usize = 12;
const CROSSING_TOL: f64 = 1e-6;

/// χ² minimised over the other parameters with parameter k held at a value, started from
/// a full parameter vector: `(k, value, warm) → (χ², minimiser)`, `None` to stop.
pub type Minimise<'m> = dyn FnMut(usize, f64, &[f64]) -> Option<(f64, Vec<f64>)> + 'm;

/// One parameter's profile.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Profile {
    /// The interval's ends; `null` where the profile stays below Δχ² = s² up to the bound.
    pub lower: Option<f64>,
    pub upper: Option<f64>,
    /// The ends over the covariance error: 1 and 1 for a linear model.
    pub lower_ratio: Option<f64>,
    pub upper_ratio: Option<f64>,
    /// Whether the covariance error describes the interval (both sides within a factor of
    /// [`TRUST_FACTOR`] of it, neither open).
    pub covariance_trusted: bool,
    /// The points computed: (value, Δχ²/s²), in increasing value.
    pub points: Vec<[f64; 2]>,
    /// Profile minimisations run (each a local fit of the other parameters), and the model
    /// evaluations they took (counted by the caller, who evaluates).
    pub minimisations: usize,
    pub evaluations: u64,
}

/// The facts the profile of parameter `k` starts from.
pub struct Start<'a> {
    pub k: usize,
    pub best: &'a [f64],
    pub chi2: f64,
    /// s² = χ²/dof.
    pub s2: f64,
    pub stderr: Option<f64>,
    pub min: f64,
    pub max: f64,
}

/// The profile of parameter `s.k`: `minimise(k, value, warm)` returns χ² minimised over
/// the other parameters with parameter k at `value`, started from `warm` (the full
/// parameter vector), and the minimiser (full vector); `None` stops the profile (stopped,
/// or the model failed there: the side is then open).
pub fn profile(s: &Start, minimise: &mut Minimise<'_>) -> Profile {
    let p0 = s.best[s.k];
    let h = s
        .stderr
        .filter(|e| e.is_finite() && *e > 0.0)
        .unwrap_or(0.1 * (s.max - s.min));
    let scale = s.s2.max(f64::MIN_POSITIVE);
    let mut points = vec![[p0, 0.0]];
    let mut minimisations = 0;
    let mut ends = [None, None];
    for (side, dir) in [(0, -1.0), (1, 1.0)] {
        let bound = if dir < 0.0 { s.min } else { s.max };
        let mut prev = (p0, 0.0, s.best.to_vec());
        for step in STEPS {
            let v = (p0 + dir * step * h).clamp(s.min, s.max);
            if v == prev.0 {
                break;
            }
            minimisations += 1;
            let Some((chi2, at)) = minimise(s.k, v, &prev.2) else {
                break;
            };
            let d = ((chi2 - s.chi2) / scale).max(0.0);
            points.push([v, d]);
            if d >= 1.0 {
                let (end, used) = crossing(s, (prev.0, prev.1, &prev.2), (v, d, &at), minimise);
                minimisations += used;
                ends[side] = end;
                if let Some(e) = end {
                    points.push([e, 1.0]);
                }
                break;
            }
            prev = (v, d, at);
            if v == bound {
                break;
            }
        }
    }
    points.sort_by(|a, b| a[0].total_cmp(&b[0]));
    points.dedup_by(|a, b| a[0] == b[0]);
    let ratio = |end: Option<f64>| {
        let e = s.stderr.filter(|e| *e > 0.0)?;
        end.map(|x| (x - p0).abs() / e)
    };
    let (lower_ratio, upper_ratio) = (ratio(ends[0]), ratio(ends[1]));
    let within =
        |r: Option<f64>| r.is_some_and(|r| (1.0 / TRUST_FACTOR..=TRUST_FACTOR).contains(&r));
    Profile {
        lower: ends[0],
        upper: ends[1],
        lower_ratio,
        upper_ratio,
        covariance_trusted: within(lower_ratio) && within(upper_ratio),
        points,
        minimisations,
        evaluations: 0,
    }
}

/// Where √(Δχ²/s²) crosses 1 between `a` (below) and `b` (above): the secant method on
/// g = √d − 1 kept inside the bracket (Illinois), warm-started from the nearer end.
fn crossing(
    s: &Start,
    a: (f64, f64, &[f64]),
    b: (f64, f64, &[f64]),
    minimise: &mut Minimise<'_>,
) -> (Option<f64>, usize) {
    let scale = s.s2.max(f64::MIN_POSITIVE);
    let g = |d: f64| d.sqrt() - 1.0;
    let (mut lo, mut hi) = ((a.0, g(a.1), a.2.to_vec()), (b.0, g(b.1), b.2.to_vec()));
    let mut used = 0;
    let mut side = 0i8;
    for _ in 0..MAX_SECANT {
        if hi.1.abs() < CROSSING_TOL {
            return (Some(hi.0), used);
        }
        if lo.1.abs() < CROSSING_TOL {
            return (Some(lo.0), used);
        }
        let v = hi.0 - hi.1 * (hi.0 - lo.0) / (hi.1 - lo.1);
        if !v.is_finite() {
            break;
        }
        used += 1;
        let warm = if (v - lo.0).abs() < (v - hi.0).abs() {
            &lo.2
        } else {
            &hi.2
        };
        let Some((chi2, at)) = minimise(s.k, v, warm) else {
            return (None, used);
        };
        let gv = g(((chi2 - s.chi2) / scale).max(0.0));
        if gv.abs() < CROSSING_TOL {
            return (Some(v), used);
        }
        // Illinois: halve the kept end's value when the same end is kept twice.
        if gv < 0.0 {
            lo = (v, gv, at);
            if side == -1 {
                hi.1 /= 2.0;
            }
            side = -1;
        } else {
            hi = (v, gv, at);
            if side == 1 {
                lo.1 /= 2.0;
            }
            side = 1;
        }
    }
    // Not converged to the tolerance: the bracket's interpolation.
    (Some(hi.0 - hi.1 * (hi.0 - lo.0) / (hi.1 - lo.1)), used)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::lm::{self, Problem};
    use nalgebra::{DMatrix, DVector};

    /// Residuals (m(p) − y)/σ of a model given as a function, its Jacobian by forward
    /// differences, one parameter optionally held.
    struct Curve<'a> {
        x: &'a [f64],
        y: &'a [f64],
        sigma: f64,
        model: fn(f64, &[f64]) -> f64,
        held: Option<(usize, f64)>,
    }

    impl Curve<'_> {
        fn full(&self, u: &[f64]) -> Vec<f64> {
            match self.held {
                None => u.to_vec(),
                Some((k, v)) => {
                    let mut p = u.to_vec();
                    p.insert(k, v);
                    p
                }
            }
        }
        fn chi2(&self, p: &[f64]) -> f64 {
            self.x
                .iter()
                .zip(self.y)
                .map(|(x, y)| ((self.model)(*x, p) - y) / self.sigma)
                .map(|r| r * r)
                .sum()
        }
    }

    impl Problem for Curve<'_> {
        fn residuals(&mut self, u: &DVector<f64>) -> DVector<f64> {
            let p = self.full(u.as_slice());
            DVector::from_iterator(
                self.x.len(),
                self.x
                    .iter()
                    .zip(self.y)
                    .map(|(x, y)| ((self.model)(*x, &p) - y) / self.sigma),
            )
        }
        fn jacobian(&mut self, u: &DVector<f64>, r: &DVector<f64>) -> DMatrix<f64> {
            let mut j = DMatrix::zeros(r.len(), u.len());
            for k in 0..u.len() {
                let mut v = u.clone();
                let h = 1e-7 * u[k].abs().max(1.0);
                v[k] += h;
                j.set_column(k, &((self.residuals(&v) - r) / h));
            }
            j
        }
    }

    /// Fit, then profile every parameter: (best, stderr, s², profiles).
    fn fit_and_profile(
        x: &[f64],
        y: &[f64],
        sigma: f64,
        model: fn(f64, &[f64]) -> f64,
        start: &[f64],
        bounds: &[(f64, f64)],
    ) -> (Vec<f64>, Vec<f64>, f64, Vec<Profile>) {
        let settings = lm::Settings {
            max_iterations: 200,
            ..lm::Settings::default()
        };
        let mut c = Curve {
            x,
            y,
            sigma,
            model,
            held: None,
        };
        let out = lm::minimize(
            &mut c,
            DVector::from_column_slice(start),
            settings,
            &mut |_| std::ops::ControlFlow::Continue(()),
        );
        let best: Vec<f64> = out.u.iter().copied().collect();
        let r = c.residuals(&out.u);
        let j = c.jacobian(&out.u, &r);
        let chi2 = r.norm_squared();
        let s2 = chi2 / (x.len() - best.len()) as f64;
        let (cov, _, _) = lm::covariance(&j, 1e-12);
        let stderr: Vec<f64> = (0..best.len()).map(|k| (s2 * cov[(k, k)]).sqrt()).collect();
        let profiles = (0..best.len())
            .map(|k| {
                let start = Start {
                    k,
                    best: &best,
                    chi2,
                    s2,
                    stderr: Some(stderr[k]),
                    min: bounds[k].0,
                    max: bounds[k].1,
                };
                profile(&start, &mut |k, v, warm| {
                    let mut held = Curve {
                        x,
                        y,
                        sigma,
                        model,
                        held: Some((k, v)),
                    };
                    let mut u: Vec<f64> = warm.to_vec();
                    u.remove(k);
                    if u.is_empty() {
                        return Some((held.chi2(&[v]), vec![v]));
                    }
                    let o = lm::minimize(&mut held, DVector::from_vec(u), settings, &mut |_| {
                        std::ops::ControlFlow::Continue(())
                    });
                    let p = held.full(o.u.as_slice());
                    Some((held.chi2(&p), p))
                })
            })
            .collect();
        (best, stderr, s2, profiles)
    }

    /// Seeded scatter (a fixed pattern of ±1 and ±0.5: the tests need data, not chance).
    fn scatter(i: usize) -> f64 {
        [0.8, -1.1, 0.3, 1.4, -0.6, -0.9, 0.5, -0.2, 1.0, -1.2][i % 10]
    }

    #[test]
    fn a_linear_models_profile_interval_is_its_covariance_interval() {
        // y = a + b x: χ² is a paraboloid, its profile a parabola of half-width σ_k.
        let x: Vec<f64> = (0..20).map(|i| i as f64 * 0.5).collect();
        let y: Vec<f64> = x
            .iter()
            .enumerate()
            .map(|(i, x)| 2.0 + 0.7 * x + 0.3 * scatter(i))
            .collect();
        let line: fn(f64, &[f64]) -> f64 = |x, p| p[0] + p[1] * x;
        let (best, stderr, _, profiles) =
            fit_and_profile(&x, &y, 0.3, line, &[0.0, 0.0], &[(-100.0, 100.0); 2]);
        for k in 0..2 {
            let p = &profiles[k];
            let (lo, hi) = (p.lower.unwrap(), p.upper.unwrap());
            assert!(
                (best[k] - lo - stderr[k]).abs() < 1e-5 * stderr[k],
                "{k}: {lo} vs {} − {}",
                best[k],
                stderr[k]
            );
            assert!(
                (hi - best[k] - stderr[k]).abs() < 1e-5 * stderr[k],
                "{k}: {hi}"
            );
            assert!(p.covariance_trusted);
            assert!((p.lower_ratio.unwrap() - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn an_exponentials_profile_is_the_closed_form_and_distrusts_the_covariance() {
        // y = e^p at one place, n points: χ²(p) = Σ (e^p − y_i)²/σ², minimum at
        // e^p̂ = ȳ, Δχ² = n (e^p − ȳ)²/σ², so the interval is e^p ∈ ȳ ± δ with
        // δ = s σ/√n (s² = χ²/dof). The covariance error δ/ȳ is symmetric; with δ = 0.9 ȳ
        // the lower side is ln 10 / 0.9 = 2.6 errors away: not to be trusted.
        let n = 10;
        let x = vec![0.0; n];
        let noise: Vec<f64> = (0..n).map(scatter).collect();
        let mean_noise = noise.iter().sum::<f64>() / n as f64;
        let ss: f64 = noise.iter().map(|e| (e - mean_noise).powi(2)).sum();
        // σ = 1 and y = ȳ + scatter: s² = ss/(n − 1); choose ȳ so that δ = 0.9 ȳ.
        let delta = (ss / (n - 1) as f64).sqrt() / (n as f64).sqrt();
        let ybar = delta / 0.9;
        let y: Vec<f64> = noise.iter().map(|e| ybar + e - mean_noise).collect();
        let exp: fn(f64, &[f64]) -> f64 = |_, p| p[0].exp();
        let (best, stderr, _, profiles) =
            fit_and_profile(&x, &y, 1.0, exp, &[0.0], &[(-20.0, 5.0)]);
        assert!(
            (best[0] - ybar.ln()).abs() < 1e-7,
            "{} vs {}",
            best[0],
            ybar.ln()
        );
        assert!((stderr[0] - 0.9).abs() < 1e-5, "{}", stderr[0]);
        let p = &profiles[0];
        let (lo, hi) = (p.lower.unwrap(), p.upper.unwrap());
        assert!(
            (lo - (ybar - delta).ln()).abs() < 1e-5,
            "{lo} vs {}",
            (ybar - delta).ln()
        );
        assert!(
            (hi - (ybar + delta).ln()).abs() < 1e-5,
            "{hi} vs {}",
            (ybar + delta).ln()
        );
        assert!((p.lower_ratio.unwrap() - 10f64.ln() / 0.9).abs() < 1e-4);
        assert!(!p.covariance_trusted);
        // With δ ≥ ȳ no lower end exists: e^p > 0 never reaches ȳ − δ; open at the bound.
        let y2: Vec<f64> = noise.iter().map(|e| 0.8 * delta + e - mean_noise).collect();
        let (_, _, _, open) = fit_and_profile(&x, &y2, 1.0, exp, &[0.0], &[(-20.0, 5.0)]);
        assert!(
            open[0].lower.is_none() && open[0].upper.is_some(),
            "{:?}",
            open[0]
        );
        assert!(!open[0].covariance_trusted);
    }
}
