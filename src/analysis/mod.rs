//! Features of shear-rotation series, the same for every source (model, DEM, experiment):
//! the steady value, per angle the minimum of η12 and η32 at 0⁺ (normalised by η12_SS), and
//! for a sweep the sin θ and sin 2θ harmonics of η32(θ) at each strain.

pub mod compare;
pub mod noisy;
pub mod program;
pub mod simulated;
pub mod statistics;

use std::collections::BTreeMap;

use serde::Serialize;

use crate::angle::sin_cos_deg;
use crate::series::Point;

/// Features of one angle's series.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AngleFeatures {
    pub theta_deg: f64,
    pub points: usize,
    /// min η12 / η12_SS over the points at or after the first usable strain.
    pub eta12_min_ratio: Option<f64>,
    /// Strain of that minimum (refined by a parabola through its neighbours when interior).
    pub gamma_min: Option<f64>,
    /// The minimum sits at the first or last point: the series is monotone there, so
    /// `gamma_min` is the end of the data, not a dip.
    pub min_at_boundary: bool,
    /// Strain of the first usable point (0 for models: γ = 0⁺).
    pub first_strain: Option<f64>,
    /// η12 / η12_SS at the first usable point.
    pub eta12_0_ratio: Option<f64>,
    /// η32 / η12_SS at the first usable point.
    pub eta32_0_ratio: Option<f64>,
    /// Standard errors of the features above, where the source has them (simulations:
    /// [`simulated`]; experiments: [`noisy`]); absent for the model.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eta12_min_ratio_err: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gamma_min_err: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eta12_0_ratio_err: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eta32_0_ratio_err: Option<f64>,
    /// Features whose effect is not larger than their error: the field's name → the reason
    /// in words (absent when every feature is resolved or there are no errors).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub unresolved: BTreeMap<&'static str, String>,
}

/// Flag the features of `f` whose effect is smaller than `sigmas` standard errors: the depth
/// 1 − η12_min/η12_SS of the minimum (and with it γ_min; a minimum at an end of the data is
/// no dip at all), the change 1 − η12(first)/η12_SS, and η32(first)/η12_SS against 0.
pub fn flag_unresolved(f: &mut AngleFeatures, sigmas: f64) {
    let mut flags: BTreeMap<&'static str, String> = BTreeMap::new();
    let flag =
        |flags: &mut BTreeMap<&'static str, String>, feature: &'static str, reason: String| {
            flags.entry(feature).or_insert(reason);
        };
    if let Some(r) = f.eta12_min_ratio {
        if f.min_at_boundary {
            flag(
                &mut flags,
                "eta12_min_ratio",
                "no interior minimum: η12 is lowest at an end of the data".into(),
            );
        } else if let Some(e) = f.eta12_min_ratio_err
            && 1.0 - r < sigmas * e
        {
            flag(
                &mut flags,
                "eta12_min_ratio",
                format!(
                    "the minimum is shallower (1 − η12_min/η12_SS = {:.3}) than {sigmas} \
                     standard errors ({:.3})",
                    1.0 - r,
                    sigmas * e
                ),
            );
        }
    }
    if flags.contains_key("eta12_min_ratio") {
        flag(
            &mut flags,
            "gamma_min",
            "the strain of a minimum that is not resolved".into(),
        );
    } else if let (Some(g), Some(e), Some(g0)) = (f.gamma_min, f.gamma_min_err, f.first_strain)
        && g - g0 < sigmas * e
    {
        flag(
            &mut flags,
            "gamma_min",
            format!(
                "the minimum's strain ({g:.3}) is within {sigmas} standard errors ({:.3}) of \
                 the first usable strain",
                sigmas * e
            ),
        );
    }
    if let (Some(r), Some(e)) = (f.eta12_0_ratio, f.eta12_0_ratio_err)
        && (1.0 - r).abs() < sigmas * e
    {
        flag(
            &mut flags,
            "eta12_0_ratio",
            format!(
                "η12 at the first usable strain differs from η12_SS by less ({:.3}) than \
                 {sigmas} standard errors ({:.3})",
                (1.0 - r).abs(),
                sigmas * e
            ),
        );
    }
    if let (Some(r), Some(e)) = (f.eta32_0_ratio, f.eta32_0_ratio_err)
        && r.abs() < sigmas * e
    {
        flag(
            &mut flags,
            "eta32_0_ratio",
            format!(
                "η32 at the first usable strain is consistent with 0 ({r:.3} against {sigmas} \
                 standard errors, {:.3})",
                sigmas * e
            ),
        );
    }
    for (feature, reason) in flags {
        f.unresolved.entry(feature).or_insert(reason);
    }
}

/// Least-squares sine harmonics of η32(θ) at one strain: η32 ≈ a1 sin θ + a2 sin 2θ. Odd
/// symmetry in θ leaves no cosine terms.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Harmonics {
    pub strain: f64,
    /// Amplitudes in units of η0.
    pub sin1: f64,
    pub sin2: f64,
    /// The same divided by η12_SS (when known).
    pub sin1_ratio: Option<f64>,
    pub sin2_ratio: Option<f64>,
    /// Angles that entered the fit.
    pub angles: usize,
    /// RMS of the residual, units of η0.
    pub rms_residual: f64,
    /// Standard errors of the amplitudes from the scatter about the fit (s² = RSS/(n − 2),
    /// times the diagonal of (AᵀA)⁻¹), units of η0 and of η12_SS; absent with no angle beyond
    /// the two amplitudes (an exact fit has no scatter to judge by).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sin1_err: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sin2_err: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sin1_ratio_err: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sin2_ratio_err: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub eta12_ss: Option<f64>,
    pub angles: Vec<AngleFeatures>,
    /// One entry per strain where at least two angles with distinct |θ| ∉ {0, 180} have data.
    pub harmonics: Vec<Harmonics>,
    /// How a simulation's feature errors were obtained (absent for other sources).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub feature_errors: Option<simulated::FeatureErrors>,
}

/// Mean of a steady signal (e.g. the end of a preshear).
pub fn steady_value(values: &[f64]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// Minimum of a sampled curve: (strain, value, interior). An interior minimum is refined by
/// the vertex of the parabola through it and its two neighbours.
pub fn minimum(strains: &[f64], values: &[f64]) -> Option<(f64, f64, bool)> {
    let n = strains.len().min(values.len());
    let (k, _) = values[..n]
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    // A curve flat to rounding (θ = 0 in steady state) has no minimum worth a strain.
    let top = values[..n].iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let bottom = values[k];
    if values[..n]
        .iter()
        .all(|v| (v - bottom).abs() <= 1e-12 * top)
    {
        return Some((strains[0], values[0], false));
    }
    if k == 0 || k + 1 == n {
        return Some((strains[k], values[k], false));
    }
    let (x0, x1, x2) = (strains[k - 1], strains[k], strains[k + 1]);
    let (y0, y1, y2) = (values[k - 1], values[k], values[k + 1]);
    let num = (x1 - x0).powi(2) * (y1 - y2) - (x1 - x2).powi(2) * (y1 - y0);
    let den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0);
    if den == 0.0 || !num.is_finite() || !den.is_finite() {
        return Some((x1, y1, true));
    }
    let xv = x1 - 0.5 * num / den;
    if !(xv > x0 && xv < x2) {
        return Some((x1, y1, true));
    }
    // Lagrange form of the parabola at its vertex.
    let yv = y0 * (xv - x1) * (xv - x2) / ((x0 - x1) * (x0 - x2))
        + y1 * (xv - x0) * (xv - x2) / ((x1 - x0) * (x1 - x2))
        + y2 * (xv - x0) * (xv - x1) / ((x2 - x0) * (x2 - x1));
    Some((xv, yv.min(y1), true))
}

/// The strain from which points count as at or after `first_usable`: `first_usable` less a
/// thousandth of the median sampling step, because sampled strains carry rounding (the sample
/// meant at 0.01 may be 0.00999…) and an exact comparison would skip it.
pub fn usable_threshold(points: &[Point], first_usable: f64) -> f64 {
    usable_threshold_of_strains(points.iter().map(|p| p.strain), first_usable)
}

/// [`usable_threshold`] of strains in order.
pub fn usable_threshold_of_strains(
    strains: impl Iterator<Item = f64> + Clone,
    first_usable: f64,
) -> f64 {
    let mut steps: Vec<f64> = strains
        .clone()
        .zip(strains.skip(1))
        .map(|(a, b)| b - a)
        .filter(|d| *d > 0.0)
        .collect();
    if steps.is_empty() {
        return first_usable;
    }
    let mid = steps.len() / 2;
    let (_, median, _) = steps.select_nth_unstable_by(mid, f64::total_cmp);
    first_usable - 1e-3 * *median
}

/// Features of one angle; `first_usable_strain` drops earlier points (0 keeps γ = 0⁺).
pub fn angle_features(
    theta_deg: f64,
    points: &[Point],
    eta12_ss: Option<f64>,
    first_usable_strain: f64,
) -> AngleFeatures {
    let from = usable_threshold(points, first_usable_strain);
    let usable: Vec<&Point> = points.iter().filter(|p| p.strain >= from).collect();
    let strains: Vec<f64> = usable.iter().map(|p| p.strain).collect();
    let eta12: Vec<f64> = usable.iter().map(|p| p.eta12).collect();
    let ratio = |v: f64| eta12_ss.filter(|ss| *ss != 0.0).map(|ss| v / ss);
    let min = minimum(&strains, &eta12);
    let first = usable.first();
    AngleFeatures {
        theta_deg,
        points: points.len(),
        eta12_min_ratio: min.and_then(|(_, v, _)| ratio(v)),
        gamma_min: min.map(|(g, _, _)| g),
        min_at_boundary: min.is_some_and(|(_, _, interior)| !interior),
        first_strain: first.map(|p| p.strain),
        eta12_0_ratio: first.and_then(|p| ratio(p.eta12)),
        eta32_0_ratio: first.and_then(|p| ratio(p.eta32)),
        eta12_min_ratio_err: None,
        gamma_min_err: None,
        eta12_0_ratio_err: None,
        eta32_0_ratio_err: None,
        unresolved: BTreeMap::new(),
    }
}

/// Fit η32(θ) ≈ a1 sin θ + a2 sin 2θ by least squares: (a1, a2, rms residual), or `None` if
/// the angles do not determine both amplitudes (fewer than two distinct |θ| in (0, 180)).
pub fn sine_harmonics(thetas_deg: &[f64], eta32: &[f64]) -> Option<(f64, f64, f64)> {
    let rows: Vec<(f64, f64, f64)> = thetas_deg
        .iter()
        .zip(eta32)
        .map(|(&t, &y)| {
            let (s1, s2) = sines(t);
            (s1, s2, y)
        })
        .collect();
    fit_sines(&rows).map(|f| (f.a1, f.a2, f.rms))
}

/// (sin θ, sin 2θ) for θ in degrees.
fn sines(theta_deg: f64) -> (f64, f64) {
    let (s, c) = sin_cos_deg(theta_deg);
    (s, 2.0 * s * c)
}

/// A least-squares fit of y on (sin θ, sin 2θ).
#[derive(Debug, Clone, Copy, PartialEq)]
struct SineFit {
    a1: f64,
    a2: f64,
    rms: f64,
    /// Standard errors of a1 and a2 (more rows than amplitudes only).
    err: Option<(f64, f64)>,
}

/// Least squares of y on (sin θ, sin 2θ) rows.
fn fit_sines(rows: &[(f64, f64, f64)]) -> Option<SineFit> {
    let (mut s11, mut s12, mut s22, mut r1, mut r2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(u, v, y) in rows {
        s11 += u * u;
        s12 += u * v;
        s22 += v * v;
        r1 += u * y;
        r2 += v * y;
    }
    let det = s11 * s22 - s12 * s12;
    if det.is_nan() || det <= 1e-10 * s11 * s22 {
        return None;
    }
    let a1 = (r1 * s22 - r2 * s12) / det;
    let a2 = (s11 * r2 - s12 * r1) / det;
    let ss: f64 = rows
        .iter()
        .map(|&(u, v, y)| (y - a1 * u - a2 * v).powi(2))
        .sum();
    // (AᵀA)⁻¹ = [s22, −s12; −s12, s11] / det, scaled by the residual variance.
    let err = (rows.len() > 2).then(|| {
        let var = ss / (rows.len() - 2) as f64;
        ((var * s22 / det).sqrt(), (var * s11 / det).sqrt())
    });
    Some(SineFit {
        a1,
        a2,
        rms: (ss / rows.len() as f64).sqrt(),
        err,
    })
}

/// Harmonics at every strain shared by the angles (strains equal to 1e-12 relative). Each
/// angle's points are in increasing strain, so the angles are merged with one cursor each.
pub fn harmonics(series: &[(f64, &[Point])], eta12_ss: Option<f64>) -> Vec<Harmonics> {
    let thetas: Vec<f64> = series.iter().map(|(t, _)| *t).collect();
    harmonics_by(&thetas, eta12_ss, |k, c| {
        series[k].1.get(c).map(|p| (p.strain, p.eta32))
    })
}

/// [`harmonics`] of series given as columns: (θ, strains, η32).
pub fn harmonics_of_columns(
    series: &[(f64, &[f64], &[f64])],
    eta12_ss: Option<f64>,
) -> Vec<Harmonics> {
    let thetas: Vec<f64> = series.iter().map(|(t, _, _)| *t).collect();
    harmonics_by(&thetas, eta12_ss, |k, c| {
        let (_, s, e) = series[k];
        s.get(c).zip(e.get(c)).map(|(s, e)| (*s, *e))
    })
}

/// The harmonics of series `k` = 0.. (angle `thetas[k]`) whose point `c` is `at(k, c)`
/// (strain, η32), `None` past its end.
fn harmonics_by(
    thetas: &[f64],
    eta12_ss: Option<f64>,
    at: impl Fn(usize, usize) -> Option<(f64, f64)>,
) -> Vec<Harmonics> {
    let sines: Vec<(f64, f64)> = thetas.iter().map(|theta| sines(*theta)).collect();
    let mut cursor = vec![0usize; thetas.len()];
    let mut out = Vec::new();
    let mut rows: Vec<(f64, f64, f64)> = Vec::with_capacity(thetas.len());
    let ss = eta12_ss.filter(|v| *v != 0.0);
    loop {
        let next = cursor
            .iter()
            .enumerate()
            .filter_map(|(k, &c)| at(k, c).map(|p| p.0))
            .min_by(f64::total_cmp);
        let Some(strain) = next else { break };
        let same = |s: f64| (s - strain).abs() <= 1e-12 * strain.abs();
        rows.clear();
        for k in 0..thetas.len() {
            if let Some((s, eta32)) = at(k, cursor[k])
                && same(s)
            {
                rows.push((sines[k].0, sines[k].1, eta32));
                cursor[k] += 1;
            }
        }
        if let Some(f) = fit_sines(&rows) {
            let (e1, e2) = (f.err.map(|e| e.0), f.err.map(|e| e.1));
            out.push(Harmonics {
                strain,
                sin1: f.a1,
                sin2: f.a2,
                sin1_ratio: ss.map(|ss| f.a1 / ss),
                sin2_ratio: ss.map(|ss| f.a2 / ss),
                angles: rows.len(),
                rms_residual: f.rms,
                sin1_err: e1,
                sin2_err: e2,
                sin1_ratio_err: ss.zip(e1).map(|(ss, e)| e / ss.abs()),
                sin2_ratio_err: ss.zip(e2).map(|(ss, e)| e / ss.abs()),
            });
        }
    }
    out
}

/// All features of a job's series.
pub fn summarize(
    series: &[(f64, &[Point])],
    eta12_ss: Option<f64>,
    first_usable_strain: f64,
) -> Summary {
    use rayon::prelude::*;
    // Each angle's features and the harmonics over the angles are independent: computed side
    // by side (the same operations on any thread, so the same bits).
    let (angles, harmonics) = rayon::join(
        || {
            series
                .par_iter()
                .map(|(theta, points)| {
                    angle_features(*theta, points, eta12_ss, first_usable_strain)
                })
                .collect()
        },
        || harmonics(series, eta12_ss),
    );
    Summary {
        eta12_ss,
        angles,
        harmonics,
        feature_errors: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(theta_deg: f64, strain: f64, eta12: f64, eta32: f64) -> Point {
        Point {
            theta_deg,
            seq: 0,
            strain,
            eta12,
            eta32,
            eta12_h: eta12,
            eta12_c: 0.0,
            eta32_h: eta32,
            eta32_c: 0.0,
            xi: 0.0,
            eta12_err: None,
            eta32_err: None,
            fabric: [0.0; 6],
            only_totals: false,
            program: None,
        }
    }

    #[test]
    fn the_minimum_of_a_sampled_parabola_is_its_vertex() {
        let strains: Vec<f64> = (0..20).map(|k| 0.1 * k as f64).collect();
        let values: Vec<f64> = strains
            .iter()
            .map(|g| 2.0 + 3.0 * (g - 0.737).powi(2))
            .collect();
        let (g, v, interior) = minimum(&strains, &values).unwrap();
        assert!(interior);
        assert!((g - 0.737).abs() < 1e-12 && (v - 2.0).abs() < 1e-12);
    }

    #[test]
    fn a_monotone_or_flat_curve_has_its_minimum_at_the_boundary() {
        let strains = [0.0, 1.0, 2.0];
        assert_eq!(minimum(&strains, &[3.0, 2.0, 1.0]), Some((2.0, 1.0, false)));
        assert_eq!(minimum(&strains, &[1.0, 1.0, 1.0]), Some((0.0, 1.0, false)));
        assert_eq!(minimum(&[], &[]), None);
    }

    #[test]
    fn sine_harmonics_are_recovered_exactly_and_need_two_distinct_angles() {
        let thetas = [-150.0, -90.0, -30.0, 0.0, 45.0, 120.0, 180.0];
        let eta32: Vec<f64> = thetas
            .iter()
            .map(|t: &f64| {
                let r = t.to_radians();
                0.7 * r.sin() - 0.2 * (2.0 * r).sin()
            })
            .collect();
        let (a1, a2, rms) = sine_harmonics(&thetas, &eta32).unwrap();
        assert!((a1 - 0.7).abs() < 1e-14 && (a2 + 0.2).abs() < 1e-14 && rms < 1e-14);
        // ±θ carry the same information; 0 and 180 none.
        assert_eq!(
            sine_harmonics(&[30.0, -30.0, 0.0, 180.0], &[1.0, -1.0, 0.0, 0.0]),
            None
        );
    }

    /// The amplitudes' standard errors match their scatter over many noisy sweeps (a second
    /// method: Monte Carlo), and an exact fit (two angles) has none.
    #[test]
    fn sine_harmonic_errors_match_the_scatter_of_noisy_sweeps() {
        let thetas = [-150.0, -90.0, -30.0, 30.0, 60.0, 90.0, 120.0, 150.0];
        let sigma = 0.05;
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut gauss = || {
            // xorshift64* then Box–Muller: deterministic normal deviates.
            let mut uniform = || {
                state ^= state >> 12;
                state ^= state << 25;
                state ^= state >> 27;
                ((state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 + 0.5)
                    / (1u64 << 53) as f64
            };
            let (u, v) = (uniform(), uniform());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        };
        let trials = 4000;
        let (mut a1s, mut a2s, mut e1s, mut e2s) = (Vec::new(), Vec::new(), 0.0, 0.0);
        for _ in 0..trials {
            let rows: Vec<(f64, f64, f64)> = thetas
                .iter()
                .map(|&t| {
                    let (u, v) = sines(t);
                    (u, v, 0.7 * u - 0.2 * v + sigma * gauss())
                })
                .collect();
            let f = fit_sines(&rows).unwrap();
            let (e1, e2) = f.err.unwrap();
            a1s.push(f.a1);
            a2s.push(f.a2);
            e1s += e1 * e1 / trials as f64;
            e2s += e2 * e2 / trials as f64;
        }
        let sd = |x: &[f64]| {
            let m = x.iter().sum::<f64>() / x.len() as f64;
            (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (x.len() - 1) as f64).sqrt()
        };
        // The RMS of the reported errors and the observed spread agree within 5 % (4000
        // trials: the spread's own sampling error is about 1 %).
        for (spread, said) in [(sd(&a1s), e1s.sqrt()), (sd(&a2s), e2s.sqrt())] {
            assert!((said / spread - 1.0).abs() < 0.05, "{said} vs {spread}");
        }
        let exact = fit_sines(&[
            (sines(30.0).0, sines(30.0).1, 1.0),
            (sines(60.0).0, sines(60.0).1, 0.5),
        ])
        .unwrap();
        assert_eq!(exact.err, None);
    }

    #[test]
    fn features_normalise_by_the_steady_value() {
        let pts: Vec<Point> = [0.0, 0.1, 0.2, 0.3, 0.4]
            .iter()
            .zip([8.0, 6.0, 5.0, 6.0, 8.0])
            .map(|(&g, v)| point(90.0, g, v, 0.5 * v))
            .collect();
        let f = angle_features(90.0, &pts, Some(10.0), 0.0);
        assert_eq!(f.eta12_0_ratio, Some(0.8));
        assert_eq!(f.eta32_0_ratio, Some(0.4));
        assert!((f.gamma_min.unwrap() - 0.2).abs() < 1e-12);
        assert!((f.eta12_min_ratio.unwrap() - 0.5).abs() < 1e-12);
        // Dropping the points before the first usable strain.
        let f = angle_features(90.0, &pts, Some(10.0), 0.15);
        assert_eq!(f.first_strain, Some(0.2));
        assert_eq!(steady_value(&[1.0, 2.0, 3.0]), Some(2.0));
    }

    #[test]
    fn harmonics_group_points_by_strain_across_angles() {
        let mut series = Vec::new();
        for t in [30.0f64, 60.0, 90.0, 150.0] {
            let r = t.to_radians();
            let pts: Vec<Point> = (0..3)
                .map(|k| {
                    let g = k as f64;
                    point(t, g, 1.0, (1.0 + g) * r.sin() + g * (2.0 * r).sin())
                })
                .collect();
            series.push((t, pts));
        }
        // One angle stops early (as a jammed one does).
        series[3].1.truncate(2);
        let view: Vec<(f64, &[Point])> = series.iter().map(|(t, p)| (*t, p.as_slice())).collect();
        let h = harmonics(&view, Some(2.0));
        assert_eq!(h.len(), 3);
        for (k, row) in h.iter().enumerate() {
            let g = k as f64;
            assert!((row.sin1 - (1.0 + g)).abs() < 1e-13 && (row.sin2 - g).abs() < 1e-13);
            assert_eq!(row.sin1_ratio, Some(row.sin1 / 2.0));
        }
        assert_eq!((h[0].angles, h[2].angles), (4, 3));
    }
}
