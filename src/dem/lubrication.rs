//! Leading-order lubrication resistance of two spheres (Jeffrey & Onishi 1984, Jeffrey
//! 1992), in LF_DEM's form (dem-method.md §2.2): only the 1/ξ squeeze terms (X^A, X^G, X^M)
//! and the ln(1/ξ) shear and pump terms (Y^A, Y^B, Y^C, Y^G, Y^H, Y^M), regularised by δ.
//!
//! Units: resistances in units of 6πη0 times the appropriate power of the small radius a,
//! so that forces come out in F0 = 6πη0a²γ̇ (§1).

use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3};

/// Functions of the size ratio λ = a_j / a_i (J&O normalisation).
pub mod ratio {
    pub fn g1a(l: f64) -> f64 {
        2.0 * l * l / (1.0 + l).powi(3)
    }
    pub fn g2a(l: f64) -> f64 {
        (4.0 / 15.0) * l * (2.0 + l + 2.0 * l * l) / (1.0 + l).powi(3)
    }
    pub fn g2b(l: f64) -> f64 {
        -(1.0 / 5.0) * l * (4.0 + l) / (1.0 + l).powi(2)
    }
    pub fn g2c(l: f64) -> f64 {
        (2.0 / 5.0) * l / (1.0 + l)
    }
    pub fn g4c(l: f64) -> f64 {
        (4.0 / 5.0) * l * l / (1.0 + l).powi(4)
    }
    pub fn g1g(l: f64) -> f64 {
        3.0 * l * l / (1.0 + l).powi(3)
    }
    pub fn g2g(l: f64) -> f64 {
        (1.0 / 10.0) * l * (4.0 - l + 7.0 * l * l) / (1.0 + l).powi(3)
    }
    pub fn g2h(l: f64) -> f64 {
        (1.0 / 10.0) * l * (2.0 - l) / (1.0 + l).powi(2)
    }
    pub fn g5h(l: f64) -> f64 {
        (1.0 / 20.0) * l * l * (1.0 + 7.0 * l) / (1.0 + l).powi(2)
    }
    pub fn g1m(l: f64) -> f64 {
        (6.0 / 5.0) * l * l / (1.0 + l).powi(3)
    }
    pub fn g4m(l: f64) -> f64 {
        (6.0 / 5.0) * l.powi(3) / (1.0 + l).powi(3)
    }
    pub fn g2m(l: f64) -> f64 {
        (6.0 / 25.0) * l * (1.0 - l + 4.0 * l * l) / (1.0 + l).powi(3)
    }
    pub fn g5m(l: f64) -> f64 {
        (3.0 / 50.0) * l * l * (7.0 - 10.0 * l + 7.0 * l * l) / (1.0 + l).powi(3)
    }
}

/// One resistance function for the four particle pairings (ii, ij, ji, jj) = J&O (11, 12,
/// 21, 22), before multiplication by the gap factor κ (X functions) or ℓ (Y functions).
pub type Pairing = [f64; 4];

pub const II: usize = 0;
pub const IJ: usize = 1;
pub const JI: usize = 2;
pub const JJ: usize = 3;

/// The resistance prefactors of a pair of radii (a_i, a_j), ordered i → j.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairCoefficients {
    pub xa: Pairing,
    pub ya: Pairing,
    pub yb: Pairing,
    pub yc: Pairing,
    pub xg: Pairing,
    pub yg: Pairing,
    pub yh: Pairing,
    pub xm: Pairing,
    pub ym: Pairing,
}

impl PairCoefficients {
    /// Coefficients for radii `a_i`, `a_j` (dem-method.md §2.2 table; λ = a_j/a_i, μ = 1/λ).
    pub fn new(a_i: f64, a_j: f64) -> PairCoefficients {
        use ratio::*;
        let l = a_j / a_i;
        let m = 1.0 / l;
        let (i2, j2) = (a_i * a_i, a_j * a_j);
        let (i3, j3) = (i2 * a_i, j2 * a_j);
        let s3 = (a_i + a_j).powi(3);
        // A, C, M: f_21 = f_12, f_22(λ) = f_11(1/λ).
        let symmetric = |ii: f64, ij: f64, jj: f64| [ii, ij, ij, jj];
        // B, G: f_21(λ) = −f_12(1/λ), f_22(λ) = −f_11(1/λ).
        let odd = |ci: f64, cj: f64| [ci, -ci, cj, -cj];
        PairCoefficients {
            xa: symmetric(a_i * g1a(l), -a_i * g1a(l), a_j * g1a(m)),
            ya: symmetric(a_i * g2a(l), -a_i * g2a(l), a_j * g2a(m)),
            yb: odd((2.0 / 3.0) * i2 * g2b(l), (2.0 / 3.0) * j2 * g2b(m)),
            yc: symmetric(
                (4.0 / 3.0) * i3 * g2c(l),
                s3 / 6.0 * g4c(l),
                (4.0 / 3.0) * j3 * g2c(m),
            ),
            xg: odd((2.0 / 3.0) * i2 * g1g(l), (2.0 / 3.0) * j2 * g1g(m)),
            yg: odd((2.0 / 3.0) * i2 * g2g(l), (2.0 / 3.0) * j2 * g2g(m)),
            // H: f_21(λ) = f_12(1/λ), f_22(λ) = f_11(1/λ).
            yh: [
                (4.0 / 3.0) * i3 * g2h(l),
                (4.0 / 3.0) * i3 * g5h(l),
                (4.0 / 3.0) * j3 * g5h(m),
                (4.0 / 3.0) * j3 * g2h(m),
            ],
            xm: symmetric(
                (10.0 / 9.0) * i3 * g1m(l),
                (10.0 / 9.0) * i3 * g4m(l),
                (10.0 / 9.0) * j3 * g1m(m),
            ),
            ym: symmetric(
                (10.0 / 9.0) * i3 * g2m(l),
                (10.0 / 9.0) * i3 * g5m(l),
                (10.0 / 9.0) * j3 * g2m(m),
            ),
        }
    }
}

/// Which lubrication modes act (job field `dem.lubrication`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LubricationModel {
    /// Squeeze only: X^A in the translation block, no rotational coupling.
    Normal,
    /// Squeeze, shear and pump modes (LF_DEM's "tangential", the paper's setup).
    Full,
}

/// The 12×12 resistance of a lubricated pair acting on its non-affine velocities
/// (u_i, ω_i, u_j, ω_j), dem-method.md §2.3: the hydrodynamic force and torque are minus this
/// times the velocities. `n` is the unit vector from i to j.
pub fn pair_resistance(
    c: &PairCoefficients,
    n: &Vector3<f64>,
    gap: GapFactors,
    model: LubricationModel,
) -> SMatrix<f64, 12, 12> {
    let p = n * n.transpose();
    let q = Matrix3::identity() - p;
    let cross = n.cross_matrix();
    let (kappa, ell) = (gap.squeeze, gap.shear);
    let mut r = SMatrix::<f64, 12, 12>::zeros();
    for (a, alpha) in [(0usize, 0usize), (1, 1)] {
        for (b, beta) in [(0usize, 0usize), (1, 1)] {
            let ab = 2 * alpha + beta; // index into (ii, ij, ji, jj)
            let ba = 2 * beta + alpha;
            let (row, col) = (6 * a, 6 * b);
            let translation = match model {
                LubricationModel::Normal => p * (c.xa[ab] * kappa),
                LubricationModel::Full => p * (c.xa[ab] * kappa) + q * (c.ya[ab] * ell),
            };
            r.fixed_view_mut::<3, 3>(row, col).copy_from(&translation);
            if model == LubricationModel::Full {
                // Force on α from ω_β carries the transposed index.
                r.fixed_view_mut::<3, 3>(row, col + 3)
                    .copy_from(&(cross * (c.yb[ba] * ell)));
                r.fixed_view_mut::<3, 3>(row + 3, col)
                    .copy_from(&(cross * (-c.yb[ab] * ell)));
                r.fixed_view_mut::<3, 3>(row + 3, col + 3)
                    .copy_from(&(q * (c.yc[ab] * ell)));
            }
        }
    }
    r
}

/// One 6×6 block of a pair's resistance, in the form every lubrication and dashpot block
/// takes (dem-method.md §2.3), with P = n nᵀ, Q = 1 − P and [n]× the cross product matrix:
///
/// ```text
/// [ a P + b Q   c [n]× ]
/// [ d [n]×      e Q    ]
/// ```
///
/// Five numbers and the pair's normal instead of 36 entries: the matrix–vector product of
/// the conjugate gradient applies the blocks from this form ([`Self::apply`]), which reads
/// a quarter of the memory of a dense block per pair (the product's cost is memory bound).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BlockCoefficients {
    /// a: the squeeze (normal translation).
    pub squeeze: f64,
    /// b: tangential translation (shear).
    pub shear: f64,
    /// c: force from spin.
    pub force_spin: f64,
    /// d: torque from velocity.
    pub torque_velocity: f64,
    /// e: spin (rotation about axes normal to n).
    pub spin: f64,
}

impl BlockCoefficients {
    /// The transposed block: the same form with (c, d) → (−d, −c), since [n]×ᵀ = −[n]×.
    pub fn transposed(&self) -> BlockCoefficients {
        BlockCoefficients {
            force_spin: -self.torque_velocity,
            torque_velocity: -self.force_spin,
            ..*self
        }
    }

    /// The block times x = (u, ω), for the unit normal `n`.
    #[inline(always)]
    pub fn apply(&self, n: &[f64; 3], x: &[f64; 6]) -> [f64; 6] {
        let (u, w) = ([x[0], x[1], x[2]], [x[3], x[4], x[5]]);
        let nu = n[0] * u[0] + n[1] * u[1] + n[2] * u[2];
        let nw = n[0] * w[0] + n[1] * w[1] + n[2] * w[2];
        let cross = |v: [f64; 3]| {
            [
                n[1] * v[2] - n[2] * v[1],
                n[2] * v[0] - n[0] * v[2],
                n[0] * v[1] - n[1] * v[0],
            ]
        };
        let (nxu, nxw) = (cross(u), cross(w));
        let s = (self.squeeze - self.shear) * nu;
        let (b, c, d, e) = (self.shear, self.force_spin, self.torque_velocity, self.spin);
        let es = e * nw;
        [
            b * u[0] + s * n[0] + c * nxw[0],
            b * u[1] + s * n[1] + c * nxw[1],
            b * u[2] + s * n[2] + c * nxw[2],
            d * nxu[0] + e * w[0] - es * n[0],
            d * nxu[1] + e * w[1] - es * n[1],
            d * nxu[2] + e * w[2] - es * n[2],
        ]
    }

    /// Add the block to the dense 6×6 block `m` (the diagonal blocks of R are sums of the
    /// pairs' ii and jj blocks with different normals, stored dense).
    #[inline(always)]
    pub fn add_to(&self, n: &[f64; 3], m: &mut Matrix6<f64>) {
        let (a_b, b, c, d, e) = (
            self.squeeze - self.shear,
            self.shear,
            self.force_spin,
            self.torque_velocity,
            self.spin,
        );
        for r in 0..3 {
            for k in 0..3 {
                let nn = n[r] * n[k];
                let delta = if r == k { 1.0 } else { 0.0 };
                m[(r, k)] += b * delta + a_b * nn;
                m[(r + 3, k + 3)] += e * (delta - nn);
            }
        }
        // [n]× = [[0, −n_z, n_y], [n_z, 0, −n_x], [−n_y, n_x, 0]].
        for (r, k, v) in [
            (0, 1, -n[2]),
            (0, 2, n[1]),
            (1, 0, n[2]),
            (1, 2, -n[0]),
            (2, 0, -n[1]),
            (2, 1, n[0]),
        ] {
            m[(r, k + 3)] += c * v;
            m[(r + 3, k)] += d * v;
        }
    }

    /// The dense 6×6 block (for the Cholesky factorisation and for tests).
    pub fn matrix(&self, n: &Vector3<f64>) -> Matrix6<f64> {
        let p = n * n.transpose();
        let q = Matrix3::identity() - p;
        let cross = n.cross_matrix();
        let mut m = Matrix6::zeros();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Matrix3::identity() * self.shear + p * (self.squeeze - self.shear)));
        m.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(cross * self.force_spin));
        m.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(cross * self.torque_velocity));
        m.fixed_view_mut::<3, 3>(3, 3).copy_from(&(q * self.spin));
        m
    }
}

/// The resistance of a pair in compact form: its blocks ii, ij and jj (ji = ijᵀ) with the
/// unit normal n from i to j. The same matrix as [`pair_resistance`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompactPair {
    pub normal: [f64; 3],
    pub ii: BlockCoefficients,
    pub ij: BlockCoefficients,
    pub jj: BlockCoefficients,
}

impl CompactPair {
    /// The pair's resistance times (u_i, ω_i, u_j, ω_j): the rows of i and of j.
    pub fn apply(&self, xi: &[f64; 6], xj: &[f64; 6]) -> ([f64; 6], [f64; 6]) {
        let n = &self.normal;
        let add = |a: [f64; 6], b: [f64; 6]| std::array::from_fn(|k| a[k] + b[k]);
        (
            add(self.ii.apply(n, xi), self.ij.apply(n, xj)),
            add(self.ij.transposed().apply(n, xi), self.jj.apply(n, xj)),
        )
    }
}

impl CompactPair {
    /// [`Self::apply`] to (0, ω) on i and (u_j, ω) on j, the dashpot's affine velocities
    /// (the time step's right-hand side), with the work the two share done once: n·ω and
    /// n × ω for all four blocks, n·u_j and n × u_j for the two on j, and no terms of the
    /// zero velocity. The same operations on every nonzero term, hence the same bits as
    /// `apply` wherever its result is nonzero (tested); an entry that is zero may differ
    /// in the sign of its zero, which no sum into the right-hand side can see.
    #[inline]
    pub fn apply_affine(&self, uj: &[f64; 3], w: &[f64; 3]) -> ([f64; 6], [f64; 6]) {
        let n = &self.normal;
        let cross = |v: &[f64; 3]| {
            [
                n[1] * v[2] - n[2] * v[1],
                n[2] * v[0] - n[0] * v[2],
                n[0] * v[1] - n[1] * v[0],
            ]
        };
        let nw = n[0] * w[0] + n[1] * w[1] + n[2] * w[2];
        let nxw = cross(w);
        let nu = n[0] * uj[0] + n[1] * uj[1] + n[2] * uj[2];
        let nxu = cross(uj);
        // A block on (0, ω): its force-from-spin c and spin e parts only.
        let on_i = |c: f64, e: f64| -> [f64; 6] {
            let es = e * nw;
            [
                c * nxw[0],
                c * nxw[1],
                c * nxw[2],
                e * w[0] - es * n[0],
                e * w[1] - es * n[1],
                e * w[2] - es * n[2],
            ]
        };
        // A block on (u_j, ω), as [`BlockCoefficients::apply`].
        let on_j = |b: &BlockCoefficients| -> [f64; 6] {
            let s = (b.squeeze - b.shear) * nu;
            let (sh, c, d, e) = (b.shear, b.force_spin, b.torque_velocity, b.spin);
            let es = e * nw;
            [
                sh * uj[0] + s * n[0] + c * nxw[0],
                sh * uj[1] + s * n[1] + c * nxw[1],
                sh * uj[2] + s * n[2] + c * nxw[2],
                d * nxu[0] + e * w[0] - es * n[0],
                d * nxu[1] + e * w[1] - es * n[1],
                d * nxu[2] + e * w[2] - es * n[2],
            ]
        };
        let add = |a: [f64; 6], b: [f64; 6]| std::array::from_fn(|k| a[k] + b[k]);
        // ijᵀ has force-from-spin −d_ij (and the spin e_ij).
        (
            add(on_i(self.ii.force_spin, self.ii.spin), on_j(&self.ij)),
            add(on_i(-self.ij.torque_velocity, self.ij.spin), on_j(&self.jj)),
        )
    }
}

/// [`pair_resistance`] in compact form: block (α, β) has a = X^A_αβ κ, b = Y^A_αβ ℓ,
/// c = Y^B_βα ℓ, d = −Y^B_αβ ℓ, e = Y^C_αβ ℓ (only a with the normal model).
pub fn compact_pair_resistance(
    c: &PairCoefficients,
    n: &Vector3<f64>,
    gap: GapFactors,
    model: LubricationModel,
) -> CompactPair {
    let (kappa, ell) = (gap.squeeze, gap.shear);
    let block = |ab: usize, ba: usize| match model {
        LubricationModel::Normal => BlockCoefficients {
            squeeze: c.xa[ab] * kappa,
            ..BlockCoefficients::default()
        },
        LubricationModel::Full => BlockCoefficients {
            squeeze: c.xa[ab] * kappa,
            shear: c.ya[ab] * ell,
            force_spin: c.yb[ba] * ell,
            torque_velocity: -c.yb[ab] * ell,
            spin: c.yc[ab] * ell,
        },
    };
    CompactPair {
        normal: [n.x, n.y, n.z],
        ii: block(II, II),
        ij: block(IJ, JI),
        jj: block(JJ, JJ),
    }
}

/// [`PairCoefficients`] looked up by radius class: a packing with few distinct radii (the
/// bidisperse packings have two) needs only their combinations, computed once instead of
/// once per pair and solve. Radii outside the table are computed on demand, with the same
/// result.
#[derive(Debug, Clone)]
pub struct CoefficientTable {
    classes: usize,
    /// Class of each particle (`u8::MAX`: not in the table).
    class: Vec<u8>,
    table: Vec<PairCoefficients>,
}

impl CoefficientTable {
    /// Most distinct radii tabulated.
    pub const MAX_CLASSES: usize = 8;

    pub fn new(radii: &[f64]) -> CoefficientTable {
        let mut distinct: Vec<f64> = Vec::new();
        let class = radii
            .iter()
            .map(
                |&a| match distinct.iter().position(|&d| d.to_bits() == a.to_bits()) {
                    Some(k) => k as u8,
                    None if distinct.len() < Self::MAX_CLASSES => {
                        distinct.push(a);
                        (distinct.len() - 1) as u8
                    }
                    None => u8::MAX,
                },
            )
            .collect();
        let table = distinct
            .iter()
            .flat_map(|&ai| {
                distinct
                    .iter()
                    .map(move |&aj| PairCoefficients::new(ai, aj))
            })
            .collect();
        CoefficientTable {
            classes: distinct.len(),
            class,
            table,
        }
    }

    /// `f` of the coefficients of particles i and j (ordered i → j) of `radii`, the radii
    /// the table was built from: [`Self::get`] without copying the table's entry.
    #[inline]
    pub fn with<R>(
        &self,
        radii: &[f64],
        i: usize,
        j: usize,
        f: impl FnOnce(&PairCoefficients) -> R,
    ) -> R {
        let (ci, cj) = (self.class[i], self.class[j]);
        if ci == u8::MAX || cj == u8::MAX {
            f(&PairCoefficients::new(radii[i], radii[j]))
        } else {
            f(&self.table[ci as usize * self.classes + cj as usize])
        }
    }

    /// The coefficients of particles i and j (ordered i → j) of `radii`, the radii the
    /// table was built from.
    #[inline]
    pub fn get(&self, radii: &[f64], i: usize, j: usize) -> PairCoefficients {
        let (ci, cj) = (self.class[i], self.class[j]);
        if ci == u8::MAX || cj == u8::MAX {
            PairCoefficients::new(radii[i], radii[j])
        } else {
            self.table[ci as usize * self.classes + cj as usize]
        }
    }
}

/// Regularised gap factors of a pair at reduced gap ξ (dem-method.md §2.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GapFactors {
    /// κ = 1/(ξ + δ), multiplies the X functions.
    pub squeeze: f64,
    /// ℓ = ln κ if κ > 1 else 0, multiplies the Y functions.
    pub shear: f64,
}

/// Default regularisation δ (`lub_reduce_parameter`).
pub const DEFAULT_REGULARISATION: f64 = 1e-3;

impl GapFactors {
    pub fn new(reduced_gap: f64, regularisation: f64) -> GapFactors {
        let squeeze = 1.0 / (reduced_gap + regularisation);
        let shear = if squeeze > 1.0 { squeeze.ln() } else { 0.0 };
        GapFactors { squeeze, shear }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &Pairing, b: &Pairing, what: &str) {
        for k in 0..4 {
            assert!(
                (a[k] - b[k]).abs() < 1e-6,
                "{what}[{k}]: {} vs {}",
                a[k],
                b[k]
            );
        }
    }

    fn pm(x: f64) -> Pairing {
        [x, -x, -x, x]
    }

    #[test]
    fn coefficient_table_of_the_method_document() {
        // dem-method.md §2.2, reference values [CHK].
        let c = PairCoefficients::new(1.0, 1.0);
        close(&c.xa, &pm(0.25), "XA(1,1)");
        close(&c.ya, &pm(1.0 / 6.0), "YA(1,1)");
        close(
            &c.yb,
            &[-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0, 1.0 / 6.0],
            "YB(1,1)",
        );
        close(
            &c.yc,
            &[4.0 / 15.0, 1.0 / 15.0, 1.0 / 15.0, 4.0 / 15.0],
            "YC(1,1)",
        );
        close(&c.xg, &[0.25, -0.25, 0.25, -0.25], "XG(1,1)");
        close(
            &c.yg,
            &[1.0 / 12.0, -1.0 / 12.0, 1.0 / 12.0, -1.0 / 12.0],
            "YG(1,1)",
        );
        close(
            &c.yh,
            &[1.0 / 30.0, 2.0 / 15.0, 2.0 / 15.0, 1.0 / 30.0],
            "YH(1,1)",
        );
        close(&c.xm, &[1.0 / 6.0; 4], "XM(1,1)");
        close(
            &c.ym,
            &[2.0 / 15.0, 1.0 / 30.0, 1.0 / 30.0, 2.0 / 15.0],
            "YM(1,1)",
        );

        let c = PairCoefficients::new(1.0, 1.4);
        close(&c.xa, &pm(0.283565), "XA(1,1.4)");
        close(&c.ya, &pm(0.197685), "YA(1,1.4)");
        close(&c.yb, &[-0.175, 0.175, -0.299444, 0.299444], "YB(1,1.4)");
        close(
            &c.yc,
            &[0.311111, 0.108889, 0.108889, 0.609778],
            "YC(1,1.4)",
        );
        close(
            &c.xg,
            &[0.283565, -0.283565, 0.396991, -0.396991],
            "XG(1,1.4)",
        );
        close(
            &c.yg,
            &[0.110185, -0.110185, 0.127037, -0.127037],
            "YG(1,1.4)",
        );
        close(&c.yh, &[0.019444, 0.245, 0.190556, 0.114333], "YH(1,1.4)");
        close(
            &c.xm,
            &[0.189043, 0.264660, 0.264660, 0.370525],
            "XM(1,1.4)",
        );
        close(
            &c.ym,
            &[0.200926, 0.063519, 0.063519, 0.241370],
            "YM(1,1.4)",
        );

        let c = PairCoefficients::new(1.4, 1.4);
        close(&c.xa, &pm(0.35), "XA(1.4,1.4)");
        close(&c.ya, &pm(0.233333), "YA(1.4,1.4)");
        close(
            &c.yb,
            &[-0.326667, 0.326667, -0.326667, 0.326667],
            "YB(1.4,1.4)",
        );
        close(
            &c.yc,
            &[0.731733, 0.182933, 0.182933, 0.731733],
            "YC(1.4,1.4)",
        );
        close(&c.xg, &[0.49, -0.49, 0.49, -0.49], "XG(1.4,1.4)");
        close(
            &c.yg,
            &[0.163333, -0.163333, 0.163333, -0.163333],
            "YG(1.4,1.4)",
        );
        close(
            &c.yh,
            &[0.091467, 0.365867, 0.365867, 0.091467],
            "YH(1.4,1.4)",
        );
        close(&c.xm, &[0.457333; 4], "XM(1.4,1.4)");
        close(
            &c.ym,
            &[0.365867, 0.091467, 0.091467, 0.365867],
            "YM(1.4,1.4)",
        );
    }

    #[test]
    fn relabelling_a_pair_swaps_ii_jj_and_ij_ji_and_flips_the_odd_functions() {
        let a = PairCoefficients::new(1.0, 1.4);
        let b = PairCoefficients::new(1.4, 1.0);
        let swap =
            |p: &Pairing, sign: f64| [sign * p[JJ], sign * p[JI], sign * p[IJ], sign * p[II]];
        close(&b.xa, &swap(&a.xa, 1.0), "XA");
        close(&b.ya, &swap(&a.ya, 1.0), "YA");
        close(&b.yc, &swap(&a.yc, 1.0), "YC");
        close(&b.yh, &swap(&a.yh, 1.0), "YH");
        close(&b.xm, &swap(&a.xm, 1.0), "XM");
        close(&b.ym, &swap(&a.ym, 1.0), "YM");
        close(&b.yb, &swap(&a.yb, -1.0), "YB");
        close(&b.xg, &swap(&a.xg, -1.0), "XG");
        close(&b.yg, &swap(&a.yg, -1.0), "YG");
    }

    #[test]
    fn closed_forms_and_translational_invariance() {
        for (ai, aj) in [(1.0, 1.0), (1.0, 1.4), (1.4, 1.0), (1.4, 1.4)] {
            let c = PairCoefficients::new(ai, aj);
            let s3 = (ai + aj) * (ai + aj) * (ai + aj);
            let xa = 2.0 * ai * ai * aj * aj / s3;
            let ya = (4.0 / 15.0) * ai * aj * (2.0 * ai * ai + ai * aj + 2.0 * aj * aj) / s3;
            close(&c.xa, &pm(xa), "XA closed form");
            close(&c.ya, &pm(ya), "YA closed form");
            for (name, p) in [("XA", c.xa), ("YA", c.ya)] {
                assert!(
                    (p[II] + p[JI]).abs() < 1e-15 && (p[IJ] + p[JJ]).abs() < 1e-15,
                    "{name}"
                );
            }
            assert!((c.yb[II] + c.yb[IJ]).abs() < 1e-15 && (c.yb[JI] + c.yb[JJ]).abs() < 1e-15);
            for p in [c.xg, c.yg] {
                assert!(p.iter().sum::<f64>().abs() < 1e-15);
            }
            // X^G_ii + X^G_ji = (a_i + a_j) X^A_ii: the squeeze cancels the affine separation.
            assert!((c.xg[II] + c.xg[JI] - (ai + aj) * c.xa[II]).abs() < 1e-14);
        }
    }

    #[test]
    fn two_sphere_squeeze_speed_of_the_method_document() {
        // §9.3: unit forces ±n at ξ = 0.01, δ = 1e−3; speed 1/(a* + X^A_ii κ).
        for ((ai, aj), expected) in [((1.0, 1.0), 0.043053), ((1.0, 1.4), 0.037933)] {
            let c = PairCoefficients::new(ai, aj);
            let gap = GapFactors::new(0.01, DEFAULT_REGULARISATION);
            let reduced_radius = ai * aj / (ai + aj);
            let speed = 1.0 / (reduced_radius + c.xa[II] * gap.squeeze);
            assert!((speed - expected).abs() < 1e-6, "{speed}");
        }
    }

    #[test]
    fn a_pair_block_is_symmetric_psd_with_seven_zero_modes() {
        // §2.3 / §9.2: 3 translations, 3 rigid rotations of the pair, the spin about n.
        let n = Vector3::new(0.3, -0.5, 0.81).normalize();
        for (ai, aj) in [(1.0, 1.0), (1.0, 1.4), (1.4, 1.0)] {
            let c = PairCoefficients::new(ai, aj);
            for kappa in [1.01f64, 2.0, 1000.0] {
                let gap = GapFactors {
                    squeeze: kappa,
                    shear: kappa.ln(),
                };
                let r = pair_resistance(&c, &n, gap, LubricationModel::Full);
                assert!((r - r.transpose()).amax() < 1e-14);
                let eig = nalgebra::SymmetricEigen::new(r).eigenvalues;
                let top = eig.amax();
                assert!(
                    eig.min() > -1e-12 * top,
                    "negative eigenvalue {}",
                    eig.min()
                );
                let zeros = eig.iter().filter(|l| l.abs() < 1e-10 * top).count();
                assert_eq!(zeros, 7, "({ai}, {aj}) kappa {kappa}: {eig}");
                // Translating the pair as a whole produces no force or torque.
                let v = Vector3::new(0.2, 1.0, -0.7);
                let mut u = SMatrix::<f64, 12, 1>::zeros();
                u.fixed_view_mut::<3, 1>(0, 0).copy_from(&v);
                u.fixed_view_mut::<3, 1>(6, 0).copy_from(&v);
                assert!((r * u).amax() < 1e-13 * top);
            }
        }
    }

    #[test]
    fn the_compact_blocks_are_the_dense_pair_resistance() {
        // The compact form (five numbers per block) against the 12×12 matrix built entry by
        // entry: the same matrix, and the same products, for both models and every pairing.
        let n = Vector3::new(0.3, -0.5, 0.81).normalize();
        let x = [
            [0.3, -1.2, 0.7, 0.25, -0.4, 1.1],
            [-0.8, 0.5, 0.9, -0.6, 0.15, 0.35],
        ];
        for model in [LubricationModel::Full, LubricationModel::Normal] {
            for (ai, aj) in [(1.0, 1.0), (1.0, 1.4), (1.4, 1.0)] {
                let c = PairCoefficients::new(ai, aj);
                let gap = GapFactors::new(0.02, DEFAULT_REGULARISATION);
                let dense = pair_resistance(&c, &n, gap, model);
                let compact = compact_pair_resistance(&c, &n, gap, model);
                let scale = dense.amax();
                let blocks = [
                    (0, 0, compact.ii),
                    (0, 6, compact.ij),
                    (6, 0, compact.ij.transposed()),
                    (6, 6, compact.jj),
                ];
                for (row, col, b) in blocks {
                    let d = dense.fixed_view::<6, 6>(row, col).into_owned();
                    assert!(
                        (b.matrix(&n) - d).amax() < 1e-14 * scale,
                        "{model:?} {row} {col}"
                    );
                    let mut added = Matrix6::identity();
                    b.add_to(&compact.normal, &mut added);
                    assert!((added - Matrix6::identity() - d).amax() < 1e-14 * scale);
                }
                let v = SMatrix::<f64, 12, 1>::from_fn(|k, _| x[k / 6][k % 6]);
                let product = dense * v;
                let (yi, yj) = compact.apply(&x[0], &x[1]);
                for k in 0..6 {
                    assert!((yi[k] - product[k]).abs() < 1e-13 * scale);
                    assert!((yj[k] - product[k + 6]).abs() < 1e-13 * scale);
                }
            }
        }
    }

    #[test]
    fn the_affine_dashpot_product_has_the_bits_of_the_block_product() {
        // `apply_affine(u_j, ω)` against `apply((0, ω), (u_j, ω))` on contact and
        // lubrication blocks of both models, every pairing, random normals and velocities
        // (and velocities with zero components): equal bits wherever the entry is nonzero,
        // zeros where it is zero.
        let mut rng = crate::dem::rng::Rng::new(17);
        let mut uniform = move || 2.0 * rng.uniform() - 1.0;
        for case in 0..2000 {
            let model = if case % 5 == 0 {
                LubricationModel::Normal
            } else {
                LubricationModel::Full
            };
            let (ai, aj) = [(1.0, 1.0), (1.0, 1.4), (1.4, 1.0), (1.4, 1.4)][case % 4];
            let c = PairCoefficients::new(ai, aj);
            let gap = if case % 3 == 0 {
                GapFactors {
                    squeeze: 1e3,
                    shear: 1e3f64.ln(),
                }
            } else {
                GapFactors::new(0.4 * uniform().abs(), DEFAULT_REGULARISATION)
            };
            let n = Vector3::new(uniform(), uniform(), uniform()).normalize();
            let mut uj = [uniform(), uniform(), uniform()];
            let mut w = [uniform(), uniform(), uniform()];
            if case % 7 == 0 {
                uj[1] = 0.0;
                w = [0.0, 0.0, -0.5];
            }
            let pair = compact_pair_resistance(&c, &n, gap, model);
            let (yi, yj) = pair.apply(
                &[0.0, 0.0, 0.0, w[0], w[1], w[2]],
                &[uj[0], uj[1], uj[2], w[0], w[1], w[2]],
            );
            let (fi, fj) = pair.apply_affine(&uj, &w);
            for k in 0..6 {
                for (want, got) in [(yi[k], fi[k]), (yj[k], fj[k])] {
                    if want == 0.0 {
                        assert_eq!(got, 0.0, "case {case} entry {k}");
                    } else {
                        assert_eq!(got.to_bits(), want.to_bits(), "case {case} entry {k}");
                    }
                }
            }
        }
    }

    #[test]
    fn the_coefficient_table_gives_the_coefficients_of_every_pair() {
        // Two classes (bidisperse) and more distinct radii than the table holds: every
        // lookup equals a fresh computation, to the bit.
        let radii: Vec<f64> = (0..40).map(|k| 1.0 + 0.05 * (k % 12) as f64).collect();
        for radii in [vec![1.0, 1.4, 1.4, 1.0, 1.0], radii] {
            let table = CoefficientTable::new(&radii);
            for i in 0..radii.len() {
                for j in 0..radii.len() {
                    assert_eq!(
                        table.get(&radii, i, j),
                        PairCoefficients::new(radii[i], radii[j])
                    );
                }
            }
        }
    }

    #[test]
    fn the_normal_model_only_resists_the_squeeze() {
        let n = Vector3::new(0.0, 0.0, 1.0);
        let c = PairCoefficients::new(1.0, 1.4);
        let r = pair_resistance(
            &c,
            &n,
            GapFactors::new(0.01, 1e-3),
            LubricationModel::Normal,
        );
        // Only the zz entries of the four translation blocks.
        let nonzero: Vec<(usize, usize)> = (0..12)
            .flat_map(|i| (0..12).map(move |j| (i, j)))
            .filter(|&(i, j)| r[(i, j)] != 0.0)
            .collect();
        assert_eq!(nonzero, vec![(2, 2), (2, 8), (8, 2), (8, 8)]);
    }

    #[test]
    fn the_log_factor_is_floored_at_zero() {
        assert_eq!(GapFactors::new(0.999, 1e-3).shear, 0.0);
        assert_eq!(GapFactors::new(2.0, 1e-3).shear, 0.0);
        let g = GapFactors::new(0.0, 1e-3);
        assert!((g.squeeze - 1000.0).abs() < 1e-9 && (g.shear - 1000f64.ln()).abs() < 1e-12);
    }
}
