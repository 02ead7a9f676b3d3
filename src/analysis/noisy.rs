//! Features of noisy series (experiments): local least-squares parabolas instead of single
//! samples, so that a feature averages the noise of the points around it and comes with a
//! standard error (from the noise level σ of one sample and the fit's design).
//!
//! - the minimum: a moving average (±[`COARSE_HALF_WIDTH`] in strain) locates it roughly;
//!   if it is not within half that distance of an end of the data, a parabola is fitted over
//!   ±H around it (H = half the strain of the minimum above the first usable strain,
//!   within [coarse, [`MAX_HALF_WIDTH`]]) and recentred on its vertex until it settles (at
//!   most H away from the rough location, so noise cannot walk it off); its vertex gives the
//!   value and the strain, with delta-method errors;
//! - the value at a strain γ1 (η at 0⁺): a parabola over [γ1, γ1 + [`START_WIDTH`]],
//!   evaluated at γ1.

/// Half-width in strain of the moving average that locates a minimum.
pub const COARSE_HALF_WIDTH: f64 = 0.1;
/// Largest half-width of the parabola around a minimum.
pub const MAX_HALF_WIDTH: f64 = 0.5;
/// Strain range of the fit that gives the value at the first usable strain.
pub const START_WIDTH: f64 = 0.05;

/// How a fitted feature was read off the samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Estimator {
    /// A least-squares parabola over the window, at a strain (or its vertex).
    Parabola,
    /// The mean of the samples in the window (a minimum at an end of the data).
    Average,
    /// One sample (too few for a fit).
    Sample,
}

/// A fitted feature.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Fit {
    pub value: f64,
    pub value_err: f64,
    /// Strain of the feature (the vertex; the point where the value is read).
    pub at: f64,
    pub at_err: Option<f64>,
    /// Samples in the fit, and the strain window.
    pub points: usize,
    pub window: [f64; 2],
    /// A minimum inside the data (not at one of its ends).
    pub interior: bool,
    pub estimator: Estimator,
}

/// Least squares y ≈ c0 + c1 u + c2 u², u = x − x0: coefficients and (XᵀX)⁻¹.
fn quadratic(xs: &[f64], ys: &[f64], x0: f64) -> Option<([f64; 3], [[f64; 3]; 3])> {
    let mut s = [0.0f64; 5];
    let mut r = [0.0f64; 3];
    for (&x, &y) in xs.iter().zip(ys) {
        let u = x - x0;
        let mut p = 1.0;
        for (k, sk) in s.iter_mut().enumerate() {
            *sk += p;
            if k < 3 {
                r[k] += p * y;
            }
            p *= u;
        }
    }
    let m = [[s[0], s[1], s[2]], [s[1], s[2], s[3]], [s[2], s[3], s[4]]];
    let inv = inverse3(&m)?;
    let c = [0, 1, 2].map(|i| (0..3).map(|j| inv[i][j] * r[j]).sum::<f64>());
    Some((c, inv))
}

fn inverse3(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let cof = |i: usize, j: usize| {
        let (a, b) = ((i + 1) % 3, (i + 2) % 3);
        let (c, d) = ((j + 1) % 3, (j + 2) % 3);
        m[a][c] * m[b][d] - m[a][d] * m[b][c]
    };
    let det = m[0][0] * cof(0, 0) + m[0][1] * cof(0, 1) + m[0][2] * cof(0, 2);
    let scale = m[0][0] * m[1][1] * m[2][2];
    if !(det.is_finite() && det.abs() > 1e-14 * scale.abs()) {
        return None;
    }
    let mut inv = [[0.0; 3]; 3];
    for (i, row) in inv.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            // The inverse is the transposed cofactor matrix over the determinant.
            *v = cof(j, i) / det;
        }
    }
    Some(inv)
}

fn quad_form(g: &[f64; 3], inv: &[[f64; 3]; 3]) -> f64 {
    (0..3)
        .map(|i| (0..3).map(|j| g[i] * inv[i][j] * g[j]).sum::<f64>())
        .sum()
}

/// Indices of the samples with strain in [lo, hi] (strains non-decreasing).
fn range(xs: &[f64], lo: f64, hi: f64) -> std::ops::Range<usize> {
    xs.partition_point(|&x| x < lo)..xs.partition_point(|&x| x <= hi)
}

/// The value at `x0` from a parabola over [x0, x0 + START_WIDTH] (the first samples if the
/// window holds fewer than 4). `sigma`: noise of one sample.
pub fn value_at(xs: &[f64], ys: &[f64], sigma: f64, x0: f64) -> Option<Fit> {
    let mut r = range(xs, x0, x0 + START_WIDTH);
    if r.len() < 4 {
        r = r.start..(r.start + 4).min(xs.len());
    }
    if r.len() < 4 {
        let k = r.start.min(xs.len().checked_sub(1)?);
        return Some(Fit {
            value: ys[k],
            value_err: sigma,
            at: xs[k],
            at_err: None,
            points: 1,
            window: [xs[k], xs[k]],
            interior: false,
            estimator: Estimator::Sample,
        });
    }
    let (c, inv) = quadratic(&xs[r.clone()], &ys[r.clone()], x0)?;
    Some(Fit {
        value: c[0],
        value_err: sigma * inv[0][0].sqrt(),
        at: x0,
        at_err: None,
        points: r.len(),
        window: [xs[r.start], xs[r.end - 1]],
        interior: false,
        estimator: Estimator::Parabola,
    })
}

/// The minimum of a noisy curve (strains non-decreasing); see the module documentation.
pub fn minimum(xs: &[f64], ys: &[f64], sigma: f64) -> Option<Fit> {
    let n = xs.len().min(ys.len());
    if n < 3 {
        return None;
    }
    let (xs, ys) = (&xs[..n], &ys[..n]);
    // Moving average by prefix sums.
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0.0);
    for &y in ys {
        prefix.push(prefix.last().copied().unwrap_or(0.0) + y);
    }
    let h = COARSE_HALF_WIDTH;
    let avg = |k: usize| {
        let r = range(xs, xs[k] - h, xs[k] + h);
        ((prefix[r.end] - prefix[r.start]) / r.len() as f64, r.len())
    };
    let (k, (coarse, m)) = (0..n)
        .map(|k| (k, avg(k)))
        .min_by(|a, b| a.1.0.total_cmp(&b.1.0))?;
    let (first, last) = (xs[0], xs[n - 1]);
    let boundary = Fit {
        value: coarse,
        value_err: sigma / (m as f64).sqrt(),
        at: xs[k],
        at_err: None,
        points: m,
        window: [xs[k] - h, xs[k] + h],
        interior: false,
        estimator: Estimator::Average,
    };
    if xs[k] - first < 0.5 * h || last - xs[k] < 0.5 * h {
        return Some(boundary);
    }
    let half = (0.5 * (xs[k] - first)).clamp(h, MAX_HALF_WIDTH);
    let rough = xs[k];
    let mut centre = rough;
    const ITERATIONS: usize = 30;
    for iteration in 0..ITERATIONS {
        let r = range(xs, centre - half, centre + half);
        if r.len() < 5 {
            return Some(boundary);
        }
        let (c, inv) = quadratic(&xs[r.clone()], &ys[r.clone()], centre)?;
        if c[2] <= 0.0 {
            return Some(boundary);
        }
        let u = -c[1] / (2.0 * c[2]);
        if u.abs() >= half {
            // The vertex is outside the window: move half a window towards it.
            centre += 0.5 * half * u.signum();
            if centre <= first || centre >= last {
                return Some(boundary);
            }
            continue;
        }
        // Settled, or (noise moving samples in and out of the window) as good as it gets:
        // the vertex is inside the window, which is what the fit needs.
        if u.abs() > 1e-3 * half && iteration + 1 < ITERATIONS && (centre + u - rough).abs() <= half
        {
            centre += u;
            continue;
        }
        let value = c[0] - c[1] * c[1] / (4.0 * c[2]);
        let gv = [1.0, -c[1] / (2.0 * c[2]), c[1] * c[1] / (4.0 * c[2] * c[2])];
        let gu = [0.0, -1.0 / (2.0 * c[2]), c[1] / (2.0 * c[2] * c[2])];
        return Some(Fit {
            value,
            value_err: sigma * quad_form(&gv, &inv).sqrt(),
            at: centre + u,
            at_err: Some(sigma * quad_form(&gu, &inv).sqrt()),
            points: r.len(),
            window: [xs[r.start], xs[r.end - 1]],
            interior: true,
            estimator: Estimator::Parabola,
        });
    }
    Some(boundary)
}

/// A fitted feature as weights on the samples it was read from: to first order in the noise,
/// value = Σ_k value[k] y[start + k], and likewise the strain of a vertex. Exact for a value
/// read off a parabola at a fixed strain and for an average; for a vertex, the gradient of
/// the delta method (the value at the vertex moves to first order as the parabola's value
/// at that fixed strain, which is why the errors above are what they are).
#[derive(Debug, Clone, PartialEq)]
pub struct Linear {
    pub start: usize,
    pub value: Vec<f64>,
    /// Weights of the strain of an interior minimum.
    pub at: Option<Vec<f64>>,
}

impl Linear {
    /// Σ w_k y_k over the fit's samples of a series `ys` on the same strains.
    pub fn apply(&self, weights: &[f64], ys: &[f64]) -> f64 {
        weights
            .iter()
            .zip(&ys[self.start..])
            .map(|(w, y)| w * y)
            .sum()
    }
}

/// The weights of `fit`, a fit of `ys` at strains `xs` by [`minimum`] or [`value_at`].
pub fn linearization(xs: &[f64], ys: &[f64], fit: &Fit) -> Option<Linear> {
    match fit.estimator {
        Estimator::Sample => {
            let k = xs.iter().position(|&x| x == fit.at)?;
            Some(Linear {
                start: k,
                value: vec![1.0],
                at: None,
            })
        }
        Estimator::Average => {
            let r = range(xs, fit.window[0], fit.window[1]);
            let m = r.len();
            (m > 0).then(|| Linear {
                start: r.start,
                value: vec![1.0 / m as f64; m],
                at: None,
            })
        }
        Estimator::Parabola => {
            let r = range(xs, fit.window[0], fit.window[1]);
            let (c, inv) = quadratic(&xs[r.clone()], &ys[r.clone()], fit.at)?;
            // Centred at the point read: the value is c0; at a vertex (c1 = 0 there) its
            // strain moves by −δc1/(2 c2).
            let row = |i: usize| -> Vec<f64> {
                xs[r.clone()]
                    .iter()
                    .map(|&x| {
                        let u = x - fit.at;
                        inv[i][0] + inv[i][1] * u + inv[i][2] * u * u
                    })
                    .collect()
            };
            let at = (fit.interior && c[2] > 0.0)
                .then(|| row(1).into_iter().map(|w| -w / (2.0 * c[2])).collect());
            Some(Linear {
                start: r.start,
                value: row(0),
                at,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_parabola_is_fitted_exactly_and_its_errors_scale_with_sigma() {
        let xs: Vec<f64> = (0..400).map(|k| 0.005 * k as f64).collect();
        let ys: Vec<f64> = xs.iter().map(|x| 3.0 + 2.0 * (x - 0.4).powi(2)).collect();
        let f = minimum(&xs, &ys, 0.01).unwrap();
        assert!(f.interior);
        assert!((f.at - 0.4).abs() < 1e-9 && (f.value - 3.0).abs() < 1e-12);
        let g = minimum(&xs, &ys, 0.02).unwrap();
        assert!((g.value_err / f.value_err - 2.0).abs() < 1e-12);
        let v = value_at(&xs, &ys, 0.01, 0.01).unwrap();
        assert!((v.value - (3.0 + 2.0 * 0.39f64.powi(2))).abs() < 1e-12);
        // A monotone curve: the minimum is its end.
        let down: Vec<f64> = xs.iter().map(|x| -x).collect();
        let m = minimum(&xs, &down, 0.01).unwrap();
        assert!(!m.interior && m.at > 1.9);
    }

    /// The weights reproduce the fit, and their norm is the error the fit states (for
    /// independent noise of one σ): the same numbers by two routes.
    #[test]
    fn the_linearization_reproduces_the_fit_and_its_errors() {
        let xs: Vec<f64> = (0..120).map(|k| 0.01 * k as f64).collect();
        // A dip with a wiggle, so that the vertex is not exactly the generating minimum.
        let ys: Vec<f64> = xs
            .iter()
            .map(|x| 2.0 + (x - 0.55).powi(2) + 0.01 * (17.0 * x).sin())
            .collect();
        let sigma = 0.1;
        let min = minimum(&xs, &ys, sigma).unwrap();
        assert!(min.interior && min.estimator == Estimator::Parabola);
        let lin = linearization(&xs, &ys, &min).unwrap();
        assert!((lin.apply(&lin.value, &ys) - min.value).abs() < 1e-9);
        let norm = |w: &[f64]| sigma * w.iter().map(|w| w * w).sum::<f64>().sqrt();
        assert!((norm(&lin.value) / min.value_err - 1.0).abs() < 1e-6);
        let at = lin.at.as_ref().unwrap();
        assert!((norm(at) / min.at_err.unwrap() - 1.0).abs() < 1e-6);
        let v = value_at(&xs, &ys, sigma, 0.02).unwrap();
        let lin = linearization(&xs, &ys, &v).unwrap();
        assert!((lin.apply(&lin.value, &ys) - v.value).abs() < 1e-12);
        assert!((norm(&lin.value) / v.value_err - 1.0).abs() < 1e-9);
        // A monotone curve: an average of the window at its end.
        let down: Vec<f64> = xs.iter().map(|x| -x).collect();
        let m = minimum(&xs, &down, sigma).unwrap();
        let lin = linearization(&xs, &down, &m).unwrap();
        assert_eq!(m.estimator, Estimator::Average);
        assert!((lin.apply(&lin.value, &down) - m.value).abs() < 1e-12);
    }
}
