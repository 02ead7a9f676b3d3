//! The polar sector grid of a sweep: angle = θ (0 to the right, counter-clockwise positive,
//! θ ∈ (−180°, 180°]), radius = strain since the rotation, colour = η12 or η32 divided by
//! η12_SS.
//!
//! The map never invents data. An angle the job did not compute is shown only when it follows
//! from a computed one by the symmetries of the protocol under the mirror e3 → −e3:
//! η12(−θ) = η12(θ) and η32(−θ) = −η32(θ) (such sectors are marked `mirrored`); a computed
//! angle is always shown as computed (never overwritten by its mirror). Each angle owns the
//! sector from halfway to its neighbour on either side, but never more than
//! [`MAX_HALF_WIDTH_DEG`] either way: a 30° sweep tiles the disc, while the other angles of a
//! one-angle experiment or of a 0/90/180° simulation stay empty, listed in `empty` so that a
//! drawing can hatch them. Radially the strain range [0, γ_max] is cut into `rings` equal rings, each
//! coloured by the angle's value linearly interpolated at the ring's middle strain; a ring past
//! an angle's last point (a jammed angle) has no sector. `strain_limit` shortens the radius
//! (never beyond the data), so that two sources can share one strain axis.
//!
//! `Half::Upper` keeps θ ∈ [0°, 180°] and `Half::Lower` θ ∈ [−180°, 0°]: the compare view puts
//! one source in each half, as Fig. 2(d–g) of the shear-rotation paper does.

use serde::Serialize;
use utoipa::ToSchema;

use super::Curve;

/// Widest an angle's sector reaches on either side of it, degrees: the half step of a 30° sweep
/// (the usual protocol), so that a coarser sampling shows its gaps instead of painting them
/// with the nearest angle.
pub const MAX_HALF_WIDTH_DEG: f64 = 15.0;

/// Which viscosity a map shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Quantity {
    Eta12,
    Eta32,
}

impl Quantity {
    pub fn parse(s: &str) -> Option<Quantity> {
        match s {
            "eta12" => Some(Quantity::Eta12),
            "eta32" => Some(Quantity::Eta32),
            _ => None,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Quantity::Eta12 => "eta12",
            Quantity::Eta32 => "eta32",
        }
    }

    /// Sign under θ → −θ.
    pub fn parity(self) -> f64 {
        match self {
            Quantity::Eta12 => 1.0,
            Quantity::Eta32 => -1.0,
        }
    }

    pub fn values(self, c: &Curve) -> &[f64] {
        match self {
            Quantity::Eta12 => &c.eta12,
            Quantity::Eta32 => &c.eta32,
        }
    }

    /// The standard errors of [`Self::values`], where the points have them.
    pub fn errors(self, c: &Curve) -> &[Option<f64>] {
        match self {
            Quantity::Eta12 => &c.eta12_err,
            Quantity::Eta32 => &c.eta32_err,
        }
    }

    /// The quantity's symbol.
    pub fn symbol(self) -> &'static str {
        match self {
            Quantity::Eta12 => "η12",
            Quantity::Eta32 => "η32",
        }
    }

    /// Axis text, with the unit.
    pub fn label(self) -> &'static str {
        match self {
            Quantity::Eta12 => "η12 / η0",
            Quantity::Eta32 => "η32 / η0",
        }
    }
}

/// Which part of the disc.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Half {
    Full,
    Upper,
    Lower,
}

impl Half {
    pub fn parse(s: &str) -> Option<Half> {
        match s {
            "full" => Some(Half::Full),
            "upper" => Some(Half::Upper),
            "lower" => Some(Half::Lower),
            _ => None,
        }
    }
}

/// One coloured cell of the map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, ToSchema)]
pub struct Sector {
    /// Angular extent in degrees (from < to; may pass ±180 in a full disc).
    pub theta_from_deg: f64,
    pub theta_to_deg: f64,
    /// The angle this sector shows.
    pub theta_deg: f64,
    /// Radial extent in strain units.
    pub strain_from: f64,
    pub strain_to: f64,
    /// Value divided by η12_SS.
    pub value: f64,
    /// Filled by symmetry from the computed angle −θ.
    pub mirrored: bool,
}

/// An angular range of the map that no computed angle (nor its mirror) covers: drawn empty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, ToSchema)]
pub struct EmptySector {
    /// Angular extent in degrees (from < to; may pass ±180 in a full disc).
    pub theta_from_deg: f64,
    pub theta_to_deg: f64,
}

/// A whole map.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct PolarGrid {
    pub quantity: Quantity,
    pub half: Half,
    /// The normalisation (units of η0).
    pub eta12_ss: f64,
    pub rings: usize,
    /// Outer radius of the map: the largest strain of any angle.
    pub strain_max: f64,
    /// Smallest and largest sector value.
    pub value_min: f64,
    pub value_max: f64,
    pub sectors: Vec<Sector>,
    /// The angular ranges without data (neither computed nor following by symmetry), over the
    /// whole radius. Radially, rings past an angle's last point (a jam) have no sector either.
    pub empty: Vec<EmptySector>,
    /// The values are a fit's residuals (data − model)/σ, not η/η12_SS: drawn on a diverging
    /// scale centred on 0.
    pub residual: bool,
    /// The strains of the labelled rings: round numbers (1, 2 or 5 × 10ᵏ apart) up to
    /// `strain_max`, so that a radius of 1.437 is read off rings at 0.5, 1 and 1.5.
    pub ring_labels: Vec<f64>,
}

impl PolarGrid {
    /// The same grid, its values said to be a fit's residuals.
    pub fn of_residuals(self) -> PolarGrid {
        PolarGrid {
            residual: true,
            ..self
        }
    }
}

/// Round strains for the labelled rings of a map of radius `strain_max`: the smallest step of
/// 1, 2 or 5 × 10ᵏ that gives at most four rings, and its multiples up to the radius.
pub fn ring_labels(strain_max: f64) -> Vec<f64> {
    if !(strain_max.is_finite() && strain_max > 0.0) {
        return Vec::new();
    }
    let power = (strain_max / 4.0).log10().floor() as i32;
    let decade = 10f64.powi(power);
    let multiple = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .find(|m| strain_max / (m * decade) <= 4.0 + 1e-9)
        .unwrap_or(10.0);
    // k·m / 10^−power for a step below 1: an integer over an integer, the decimal as printed
    // (3 × 0.1 would be 0.30000000000000004).
    let at = |k: f64| {
        if power < 0 {
            k * multiple / 10f64.powi(-power)
        } else {
            k * multiple * decade
        }
    };
    (1..)
        .map(|k: i32| at(f64::from(k)))
        .take_while(|v| *v <= strain_max * (1.0 + 1e-9))
        .collect()
}

/// θ = −180° and 180° are the same rotation: keep 180 (or −180 in the lower half).
fn canonical(theta: f64, half: Half) -> f64 {
    match half {
        Half::Lower if theta >= 180.0 => -180.0,
        Half::Lower => theta,
        _ if theta <= -180.0 => 180.0,
        _ => theta,
    }
}

/// The sector grid of `curves` (see the module documentation).
pub fn polar_grid(
    curves: &[Curve],
    quantity: Quantity,
    half: Half,
    eta12_ss: f64,
    rings: usize,
    strain_limit: Option<f64>,
) -> PolarGrid {
    let rings = rings.max(1);
    let placed = place_angles(curves, half);
    let bounds = sector_bounds(&placed, half);
    let empty = gaps(&bounds, half);
    let strain_max = placed
        .iter()
        .filter_map(|p| curves[p.curve].strain.last().copied())
        .fold(0.0f64, f64::max);
    let strain_max = match strain_limit {
        Some(l) if l > 0.0 => l.min(strain_max),
        _ => strain_max,
    };
    let mut sectors = Vec::with_capacity(placed.len() * rings);
    if strain_max > 0.0 && eta12_ss.is_finite() && eta12_ss != 0.0 {
        for (angle, &bound) in placed.iter().zip(&bounds) {
            let ring = Rings {
                count: rings,
                strain_max,
            };
            sectors.extend(ring_sectors(curves, angle, bound, ring, quantity, eta12_ss));
        }
    }
    let value_min = sectors
        .iter()
        .map(|s| s.value)
        .fold(f64::INFINITY, f64::min);
    let value_max = sectors
        .iter()
        .map(|s| s.value)
        .fold(f64::NEG_INFINITY, f64::max);
    PolarGrid {
        quantity,
        half,
        eta12_ss,
        rings,
        strain_max,
        value_min: if sectors.is_empty() { 0.0 } else { value_min },
        value_max: if sectors.is_empty() { 0.0 } else { value_max },
        sectors,
        empty,
        residual: false,
        ring_labels: ring_labels(strain_max),
    }
}

/// Sectors [`polar_grid`] answers for `curves` at `rings`: every placed angle (computed, or
/// filled by symmetry) times the rings, at most (an angle that jams early has fewer). The
/// size of the answer, known before any binning.
pub fn sector_count(curves: &[Curve], half: Half, rings: usize) -> usize {
    place_angles(curves, half)
        .len()
        .saturating_mul(rings.max(1))
}

/// An angle of the map and the curve that fills it.
#[derive(Debug, Clone, Copy)]
struct Placed {
    theta_deg: f64,
    curve: usize,
    /// Filled from the computed angle −θ by symmetry.
    mirrored: bool,
}

/// The angles of the map in increasing order: the computed ones, then the mirrors −θ of
/// those not computed themselves, within the half shown.
fn place_angles(curves: &[Curve], half: Half) -> Vec<Placed> {
    // Computed angles first so they win over mirrors.
    let mut placed: Vec<Placed> = Vec::new();
    let has = |placed: &[Placed], t: f64| placed.iter().any(|p| p.theta_deg == t);
    for (i, c) in curves.iter().enumerate() {
        if c.is_empty() {
            continue;
        }
        let t = canonical(c.theta_deg, half);
        if !has(&placed, t) {
            placed.push(Placed {
                theta_deg: t,
                curve: i,
                mirrored: false,
            });
        }
    }
    let computed = placed.len();
    for k in 0..computed {
        let Placed {
            theta_deg: t,
            curve: i,
            ..
        } = placed[k];
        let m = canonical(if t == 0.0 { 0.0 } else { -t }, half);
        if !has(&placed, m) {
            placed.push(Placed {
                theta_deg: m,
                curve: i,
                mirrored: true,
            });
        }
    }
    let (lo, hi) = half_range(half);
    placed.retain(|p| p.theta_deg >= lo && p.theta_deg <= hi);
    placed.sort_by(|a, b| a.theta_deg.total_cmp(&b.theta_deg));
    placed
}

/// The angles a half of the disc spans.
fn half_range(half: Half) -> (f64, f64) {
    match half {
        Half::Full => (f64::NEG_INFINITY, f64::INFINITY),
        Half::Upper => (0.0, 180.0),
        Half::Lower => (-180.0, 0.0),
    }
}

/// Each angle's sector spans half way to its neighbours (around the disc when it is full,
/// out to the edges of a half), at most [`MAX_HALF_WIDTH_DEG`] either side.
fn sector_bounds(placed: &[Placed], half: Half) -> Vec<(f64, f64)> {
    let n = placed.len();
    let (lo, hi) = half_range(half);
    let at = |k: usize| placed[k].theta_deg;
    let w = MAX_HALF_WIDTH_DEG;
    (0..n)
        .map(|k| {
            let t = at(k);
            if half == Half::Full {
                if n == 1 {
                    return (t - w, t + w);
                }
                let prev = if k == 0 { at(n - 1) - 360.0 } else { at(k - 1) };
                let next = if k + 1 == n { at(0) + 360.0 } else { at(k + 1) };
                (((prev + t) / 2.0).max(t - w), ((t + next) / 2.0).min(t + w))
            } else {
                let from = if k == 0 { lo } else { (at(k - 1) + t) / 2.0 };
                let to = if k + 1 == n {
                    hi
                } else {
                    (t + at(k + 1)) / 2.0
                };
                (from.max(t - w), to.min(t + w))
            }
        })
        .collect()
}

/// The angular ranges the sectors `bounds` (in increasing θ) leave uncovered.
fn gaps(bounds: &[(f64, f64)], half: Half) -> Vec<EmptySector> {
    // Below this a gap is rounding, not a missing angle.
    const TINY: f64 = 1e-9;
    let mut out = Vec::new();
    let mut push = |from: f64, to: f64| {
        if to - from > TINY {
            out.push(EmptySector {
                theta_from_deg: from,
                theta_to_deg: to,
            });
        }
    };
    match half {
        Half::Full => match bounds {
            [] => push(-180.0, 180.0),
            _ => {
                for (k, b) in bounds.iter().enumerate() {
                    let next = bounds.get(k + 1).map_or(bounds[0].0 + 360.0, |n| n.0);
                    push(b.1, next);
                }
            }
        },
        _ => {
            let (lo, hi) = half_range(half);
            let mut edge = lo;
            for b in bounds {
                push(edge, b.0);
                edge = b.1;
            }
            push(edge, hi);
        }
    }
    out
}

/// Equal strain rings out to `strain_max`.
#[derive(Debug, Clone, Copy)]
struct Rings {
    count: usize,
    strain_max: f64,
}

/// The sectors of one angle, ring by ring (none where its curve has no value).
fn ring_sectors(
    curves: &[Curve],
    angle: &Placed,
    (from, to): (f64, f64),
    rings: Rings,
    quantity: Quantity,
    eta12_ss: f64,
) -> Vec<Sector> {
    let curve = &curves[angle.curve];
    let sign = if angle.mirrored {
        quantity.parity()
    } else {
        1.0
    };
    let width = rings.strain_max / rings.count as f64;
    (0..rings.count)
        .filter_map(|r| {
            let mid = (r as f64 + 0.5) * width;
            let v = curve.at(quantity.values(curve), mid)?;
            Some(Sector {
                theta_from_deg: from,
                theta_to_deg: to,
                theta_deg: angle.theta_deg,
                strain_from: r as f64 * width,
                strain_to: if r + 1 == rings.count {
                    rings.strain_max
                } else {
                    (r + 1) as f64 * width
                },
                value: sign * v / eta12_ss,
                mirrored: angle.mirrored,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// η12 = 2 + cos θ·γ-ish and η32 = sin θ·(1 + γ): even and odd in θ like the physics.
    fn curve(theta: f64, strains: &[f64]) -> Curve {
        let mut c = Curve::new(theta);
        let t = theta.to_radians();
        for &s in strains {
            c.push(s, 2.0 + t.cos() * s, t.sin() * (1.0 + s));
        }
        c
    }

    fn strains() -> Vec<f64> {
        (0..=10).map(|k| k as f64 * 0.1).collect()
    }

    #[test]
    fn half_sweep_fills_the_disc_by_symmetry() {
        let s = strains();
        let curves: Vec<Curve> = [0.0, 30.0, 60.0, 90.0, 120.0, 150.0, 180.0]
            .iter()
            .map(|&t| curve(t, &s))
            .collect();
        let g = polar_grid(&curves, Quantity::Eta32, Half::Full, 2.0, 5, None);
        // 0 and 180 are their own mirrors; 30…150 gain −30…−150: 12 angles.
        assert_eq!(g.sectors.len(), 12 * 5);
        assert!(g.empty.is_empty(), "{:?}", g.empty);
        // The sectors tile the circle: widths add to 360° per ring.
        let total: f64 = g
            .sectors
            .iter()
            .filter(|s| s.strain_from == 0.0)
            .map(|s| s.theta_to_deg - s.theta_from_deg)
            .sum();
        assert!((total - 360.0).abs() < 1e-12);
        // A mirrored sector equals the analytic odd extension, −η32(θ) at −θ.
        for s in &g.sectors {
            let mid = 0.5 * (s.strain_from + s.strain_to);
            let expect = s.theta_deg.to_radians().sin() * (1.0 + mid) / 2.0;
            assert!((s.value - expect).abs() < 1e-12, "{s:?}");
        }
        assert!(g.sectors.iter().filter(|s| s.mirrored).count() == 5 * 5);
    }

    /// Total angular width of the sectors of the first ring and of the empty ranges.
    fn widths(g: &PolarGrid) -> (f64, f64) {
        let filled = g
            .sectors
            .iter()
            .filter(|s| s.strain_from == 0.0)
            .map(|s| s.theta_to_deg - s.theta_from_deg)
            .sum();
        let empty = g
            .empty
            .iter()
            .map(|e| e.theta_to_deg - e.theta_from_deg)
            .sum();
        (filled, empty)
    }

    #[test]
    fn a_one_angle_experiment_leaves_every_other_sector_empty() {
        let s = strains();
        let g = polar_grid(
            &[curve(90.0, &s)],
            Quantity::Eta32,
            Half::Full,
            1.0,
            4,
            None,
        );
        // 90° as measured and −90° by η32(−θ) = −η32(θ), each ±15°; nothing else.
        let mut angles: Vec<(f64, f64, f64, bool)> = g
            .sectors
            .iter()
            .filter(|x| x.strain_from == 0.0)
            .map(|x| (x.theta_deg, x.theta_from_deg, x.theta_to_deg, x.mirrored))
            .collect();
        angles.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert_eq!(
            angles,
            vec![(-90.0, -105.0, -75.0, true), (90.0, 75.0, 105.0, false)]
        );
        let gaps: Vec<(f64, f64)> = g
            .empty
            .iter()
            .map(|e| (e.theta_from_deg, e.theta_to_deg))
            .collect();
        assert_eq!(gaps, vec![(-75.0, 75.0), (105.0, 255.0)]);
        // Sectors and empty ranges partition the circle.
        let (filled, empty) = widths(&g);
        assert!((filled + empty - 360.0).abs() < 1e-12 && (filled - 60.0).abs() < 1e-12);
        // The upper half: only 90° itself, the rest of [0, 180] empty.
        let up = polar_grid(
            &[curve(90.0, &s)],
            Quantity::Eta12,
            Half::Upper,
            1.0,
            4,
            None,
        );
        assert_eq!(up.sectors.len(), 4);
        let gaps: Vec<(f64, f64)> = up
            .empty
            .iter()
            .map(|e| (e.theta_from_deg, e.theta_to_deg))
            .collect();
        assert_eq!(gaps, vec![(0.0, 75.0), (105.0, 180.0)]);
    }

    #[test]
    fn a_coarse_sweep_shows_its_gaps_and_a_fine_one_tiles() {
        let s = strains();
        // 0, 90, 180 (a typical simulation): each angle and −90° own ±15°, the rest is empty.
        let coarse: Vec<Curve> = [0.0, 90.0, 180.0].iter().map(|&t| curve(t, &s)).collect();
        let g = polar_grid(&coarse, Quantity::Eta12, Half::Full, 1.0, 3, None);
        let (filled, empty) = widths(&g);
        assert_eq!(g.sectors.len(), 4 * 3);
        assert!((filled - 4.0 * 30.0).abs() < 1e-12, "{filled}");
        assert!((empty - 4.0 * 60.0).abs() < 1e-12, "{empty}");
        assert!(
            g.sectors
                .iter()
                .all(|x| x.theta_to_deg - x.theta_from_deg <= 30.0)
        );
        // Steps of 20°: halfway to the neighbours is within the limit, the disc is tiled.
        let fine: Vec<Curve> = (0..=9).map(|k| curve(20.0 * k as f64, &s)).collect();
        let g = polar_grid(&fine, Quantity::Eta12, Half::Full, 1.0, 3, None);
        assert!(g.empty.is_empty(), "{:?}", g.empty);
        assert!((widths(&g).0 - 360.0).abs() < 1e-12);
    }

    #[test]
    fn eta12_mirror_is_even_and_computed_angles_win() {
        let s = strains();
        let mut minus = curve(-90.0, &s);
        // A computed −90° that differs from the mirror of +90° must be shown as computed.
        for v in &mut minus.eta12 {
            *v += 1.0;
        }
        let curves = vec![curve(90.0, &s), minus];
        let g = polar_grid(&curves, Quantity::Eta12, Half::Full, 1.0, 2, None);
        assert_eq!(g.sectors.len(), 2 * 2);
        assert!(g.sectors.iter().all(|x| !x.mirrored));
        let at = |t: f64| g.sectors.iter().find(|x| x.theta_deg == t).unwrap().value;
        assert!((at(-90.0) - at(90.0) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn halves_keep_their_side_and_minus_180_is_180() {
        let s = strains();
        let curves: Vec<Curve> = [-180.0, -60.0, 0.0, 60.0]
            .iter()
            .map(|&t| curve(t, &s))
            .collect();
        let up = polar_grid(&curves, Quantity::Eta12, Half::Upper, 1.0, 3, None);
        let angles: Vec<f64> = up.sectors.iter().step_by(3).map(|x| x.theta_deg).collect();
        assert_eq!(angles, vec![0.0, 60.0, 180.0]);
        assert_eq!(up.sectors[0].theta_from_deg, 0.0);
        assert_eq!(up.sectors.last().unwrap().theta_to_deg, 180.0);
        let down = polar_grid(&curves, Quantity::Eta12, Half::Lower, 1.0, 3, None);
        let angles: Vec<f64> = down
            .sectors
            .iter()
            .step_by(3)
            .map(|x| x.theta_deg)
            .collect();
        assert_eq!(angles, vec![-180.0, -60.0, 0.0]);
        let full = polar_grid(&curves, Quantity::Eta12, Half::Full, 1.0, 3, None);
        // −180 ≡ 180, 60 and −60 both computed: 4 angles.
        assert_eq!(full.sectors.len(), 4 * 3);
    }

    #[test]
    fn rings_interpolate_and_stop_at_a_jam() {
        let mut short = curve(90.0, &[0.0, 0.1, 0.2, 0.3]);
        short.theta_deg = 90.0;
        let long = curve(0.0, &strains());
        let g = polar_grid(&[long, short], Quantity::Eta12, Half::Full, 1.0, 10, None);
        assert_eq!(g.strain_max, 1.0);
        // 0° has all 10 rings; ±90° stop after strain 0.3 (rings centred at 0.05, 0.15, 0.25).
        let count = |t: f64| g.sectors.iter().filter(|x| x.theta_deg == t).count();
        assert_eq!((count(0.0), count(90.0), count(-90.0)), (10, 3, 3));
        // η12 at 0° is 2 + γ: the ring value is the line at the ring's middle strain.
        let first = g.sectors.iter().find(|x| x.theta_deg == 0.0).unwrap();
        assert!((first.value - 2.05).abs() < 1e-12);
    }

    #[test]
    fn a_strain_limit_shortens_the_radius_only() {
        let curves = [curve(0.0, &strains())];
        let g = polar_grid(&curves, Quantity::Eta12, Half::Full, 1.0, 4, Some(0.4));
        assert_eq!((g.strain_max, g.sectors.len()), (0.4, 4));
        // η12 at 0° is 2 + γ: the last ring is centred at γ = 0.35.
        assert!((g.sectors[3].value - 2.35).abs() < 1e-12);
        let g = polar_grid(&curves, Quantity::Eta12, Half::Full, 1.0, 4, Some(50.0));
        assert_eq!(g.strain_max, 1.0);
    }

    #[test]
    fn a_single_angle_is_its_own_sector_and_no_normalisation_means_no_sectors() {
        let g = polar_grid(
            &[curve(0.0, &strains())],
            Quantity::Eta12,
            Half::Full,
            2.0,
            4,
            None,
        );
        assert_eq!(g.sectors.len(), 4);
        assert_eq!(
            g.sectors[0].theta_to_deg - g.sectors[0].theta_from_deg,
            2.0 * MAX_HALF_WIDTH_DEG
        );
        let g = polar_grid(
            &[curve(0.0, &strains())],
            Quantity::Eta12,
            Half::Full,
            0.0,
            4,
            None,
        );
        assert!(g.sectors.is_empty());
    }

    #[test]
    fn ring_labels_are_round_strains_up_to_the_radius() {
        assert_eq!(ring_labels(2.0), vec![0.5, 1.0, 1.5, 2.0]);
        assert_eq!(ring_labels(1.437), vec![0.5, 1.0]);
        assert_eq!(ring_labels(0.3), vec![0.1, 0.2, 0.3]);
        assert_eq!(ring_labels(0.7), vec![0.2, 0.4, 0.6]);
        assert_eq!(ring_labels(40.0), vec![10.0, 20.0, 30.0, 40.0]);
        assert!(ring_labels(0.0).is_empty() && ring_labels(f64::NAN).is_empty());
        // Never more than four rings, never fewer than one, each printed as a short decimal.
        for k in 1..2000 {
            let r = f64::from(k) * 0.0137;
            let l = ring_labels(r);
            assert!(!l.is_empty() && l.len() <= 4, "{r}: {l:?}");
            assert!(*l.last().unwrap() <= r * (1.0 + 1e-9), "{r}: {l:?}");
            for v in &l {
                assert!(format!("{v}").len() <= 6, "{r}: {l:?}");
            }
        }
    }
}
