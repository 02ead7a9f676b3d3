//! The Lees–Edwards periodic box with a two-component shift (dem-method.md §5), so that the
//! shear direction can point anywhere in the flow–vorticity plane and turn instantly.
//!
//! Axes: x = p1 (preshear flow), y = g (gradient), z = p2 (preshear vorticity). The box never
//! rotates; after a rotation the flow direction f = cos θ x̂ − sin θ ẑ is oblique to it. The
//! image of the box above (y + L_y) is displaced in-plane by the shift s = (s_x, 0, s_z).

use nalgebra::Vector3;

#[derive(Debug, Clone, PartialEq)]
pub struct LeesEdwardsBox {
    /// Side lengths (L_x, L_y, L_z).
    pub lengths: Vector3<f64>,
    /// In-plane shift of the image above; y component always 0, x in [0, L_x), z in [0, L_z).
    pub shift: Vector3<f64>,
}

/// Wrap a coordinate into [0, l); `rem_euclid` can return l itself for tiny negatives.
/// A coordinate already inside is returned as it is (what `rem_euclid` gives for it, exact,
/// without its libm `fmod`: most coordinates of a step are inside).
fn wrap(x: f64, l: f64) -> f64 {
    if (0.0..l).contains(&x) {
        return x;
    }
    let w = x.rem_euclid(l);
    if w >= l { 0.0 } else { w }
}

impl LeesEdwardsBox {
    pub fn new(lengths: Vector3<f64>) -> LeesEdwardsBox {
        LeesEdwardsBox {
            lengths,
            shift: Vector3::zeros(),
        }
    }

    /// Velocity of the image above relative to the box: Δu = γ̇ L_y f.
    pub fn velocity_jump(&self, flow: &Vector3<f64>, rate: f64) -> Vector3<f64> {
        flow * (rate * self.lengths.y)
    }

    /// Advance the shift by the imposed flow over dt; each in-plane component is wrapped on its
    /// own axis.
    pub fn advance(&mut self, flow: &Vector3<f64>, rate: f64, dt: f64) {
        let s = self.shift + self.velocity_jump(flow, rate) * dt;
        self.shift = Vector3::new(wrap(s.x, self.lengths.x), 0.0, wrap(s.z, self.lengths.z));
    }

    /// Bring a position back into the box. Returns it and the image crossing: −1 if it left
    /// through the top (its total velocity must lose Δu), +1 through the bottom, 0 otherwise.
    pub fn wrap_position(&self, x: &Vector3<f64>) -> (Vector3<f64>, i32) {
        let l = &self.lengths;
        let mut p = *x;
        let mut crossing = 0;
        if p.y >= l.y {
            p -= Vector3::new(0.0, l.y, 0.0) + self.shift;
            crossing = -1;
        } else if p.y < 0.0 {
            p += Vector3::new(0.0, l.y, 0.0) + self.shift;
            crossing = 1;
        }
        (Vector3::new(wrap(p.x, l.x), p.y, wrap(p.z, l.z)), crossing)
    }

    /// Minimum-image separation of d = x_j − x_i and the image index k of j (its image moves
    /// with U_j + k Δu). The gradient component first, with both shift components, then a full
    /// in-plane wrap: after subtracting s an in-plane component can lie anywhere in (−2L, L),
    /// so a single ±L correction (LF_DEM's) would lose close pairs.
    pub fn minimum_image(&self, d: &Vector3<f64>) -> (Vector3<f64>, i32) {
        let l = &self.lengths;
        let mut r = *d;
        let mut k = 0;
        if r.y > 0.5 * l.y {
            r -= Vector3::new(0.0, l.y, 0.0) + self.shift;
            k = -1;
        } else if r.y < -0.5 * l.y {
            r += Vector3::new(0.0, l.y, 0.0) + self.shift;
            k = 1;
        }
        r.x = wrap_in_plane(r.x, l.x);
        r.z = wrap_in_plane(r.z, l.z);
        (r, k)
    }
}

/// `c − l·round(c/l)` (the in-plane minimum image of one component), bit for bit, without
/// the division and libm's `round` (not inlined on baseline x86-64) for a component
/// already within 0.499 l: there c/l rounds to a value below ½ in magnitude, so
/// round(c/l) = ±0 and the formula gives c − (±0), which is c + 0.0 (+0.0 for c = −0.0,
/// as the formula gives). The components of pairs that do not straddle a periodic side,
/// most of a step's, take this path (docs/dem-engine.md, "The step's bookkeeping, session 8").
#[inline(always)]
fn wrap_in_plane(c: f64, l: f64) -> f64 {
    if c.abs() < 0.499 * l {
        c + 0.0
    } else {
        c - l * (c / l).round()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Nearest image by brute force over the lattice of images.
    fn brute_force(b: &LeesEdwardsBox, d: &Vector3<f64>) -> f64 {
        let l = &b.lengths;
        let mut best = f64::INFINITY;
        for k in -1..=1 {
            for a in -4..=4 {
                for c in -4..=4 {
                    let img = d
                        + (Vector3::new(0.0, l.y, 0.0) + b.shift) * k as f64
                        + Vector3::new(a as f64 * l.x, 0.0, c as f64 * l.z);
                    best = best.min(img.norm());
                }
            }
        }
        best
    }

    /// A deterministic scatter of points in the box (no RNG dependency here).
    fn points(n: usize, l: &Vector3<f64>) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|k| {
                let f = |m: f64| ((k as f64 + 1.0) * m).fract();
                Vector3::new(
                    f(0.754877666) * l.x,
                    f(0.569840291) * l.y,
                    f(0.362345134) * l.z,
                )
            })
            .collect()
    }

    #[test]
    fn minimum_image_is_the_nearest_image_for_any_two_component_shift() {
        let mut b = LeesEdwardsBox::new(Vector3::new(13.96, 13.96, 13.96));
        // θ = 90°: the shift grows along z; sweep it through a full wrap, including values
        // next to L_z where a single in-plane correction fails.
        let flow = Vector3::new(0.3f64.cos(), 0.0, -(0.3f64.sin()));
        let pts = points(60, &b.lengths);
        for step in 0..40 {
            b.advance(&flow, 1.0, 0.37 * step as f64);
            for s_z in [b.shift.z, 1e-9, b.lengths.z - 1e-9] {
                b.shift.z = s_z;
                for i in 0..pts.len() {
                    for j in 0..pts.len() {
                        let (r, _) = b.minimum_image(&(pts[j] - pts[i]));
                        let truth = brute_force(&b, &(pts[j] - pts[i]));
                        if truth < 0.5 * 13.96 {
                            assert!((r.norm() - truth).abs() < 1e-9, "{} vs {truth}", r.norm());
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn the_in_plane_wrap_is_the_rounding_formula_bit_for_bit() {
        // The fast path against c − l·round(c/l) itself, around every threshold: ±0, the
        // 0.499 l switch, ±l/2 (where round changes), ±l, ±3l/2 and far out.
        let l = 13.96;
        let mut values = vec![0.0, -0.0, 1e-300, -1e-300, f64::INFINITY, f64::NAN];
        for centre in [0.0, 0.499, 0.5, 1.0, 1.5, 2.0, 7.3] {
            for sign in [1.0, -1.0] {
                let c: f64 = sign * centre * l;
                let mut x = c;
                for _ in 0..40 {
                    x = x.next_up();
                    values.push(x);
                }
                let mut x = c;
                for _ in 0..40 {
                    x = x.next_down();
                    values.push(x);
                }
                for k in 0..200 {
                    values.push(c + (k as f64 - 100.0) * 1e-3 * l);
                }
            }
        }
        for c in values {
            let want = c - l * (c / l).round();
            let got = wrap_in_plane(c, l);
            assert!(
                got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "{c:e}: {got:e} vs {want:e}"
            );
        }
    }

    #[test]
    fn a_close_pair_across_the_gradient_boundary_is_found_when_the_shift_wraps() {
        let l = 10.0;
        let mut b = LeesEdwardsBox::new(Vector3::new(l, l, l));
        // i near the top, j near the bottom, displaced by the shift: a close pair through the
        // image above whatever the shift's z component.
        for s_z in [0.0, 1e-12, 0.5 * l, l - 1e-12] {
            b.shift = Vector3::new(2.0, 0.0, s_z);
            let xi = Vector3::new(1.0, l - 0.2, 0.5);
            let xj = b.wrap_position(&(xi + Vector3::new(0.3, 0.4, -0.2))).0;
            let (r, k) = b.minimum_image(&(xj - xi));
            assert!(
                (r - Vector3::new(0.3, 0.4, -0.2)).norm() < 1e-9,
                "s_z {s_z}: {r}"
            );
            assert_eq!(k, 1);
        }
    }

    #[test]
    fn shift_components_wrap_separately_and_crossings_are_reported() {
        let mut b = LeesEdwardsBox::new(Vector3::new(4.0, 5.0, 6.0));
        let flow = Vector3::new(0.0, 0.0, -1.0); // θ = 90°
        b.advance(&flow, 1.0, 1.0); // s_z = −5 → 1
        assert!((b.shift - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
        assert_eq!(b.velocity_jump(&flow, 2.0), Vector3::new(0.0, 0.0, -10.0));
        let (p, c) = b.wrap_position(&Vector3::new(1.0, 5.5, 0.5));
        assert_eq!(c, -1);
        assert!((p - Vector3::new(1.0, 0.5, 5.5)).norm() < 1e-12);
        let (q, c) = b.wrap_position(&p);
        assert_eq!((q, c), (p, 0));
        let (p, c) = b.wrap_position(&Vector3::new(3.9, -0.5, 5.5));
        assert_eq!(c, 1);
        assert!((p - Vector3::new(3.9, 4.5, 0.5)).norm() < 1e-12);
    }
}
