//! Leading-order lubrication resistance of two spheres (Jeffrey & Onishi 1984, Jeffrey
//! 1992), in LF_DEM's form (dem-method.md §2.2): only the 1/ξ squeeze terms (X^A, X^G, X^M)
//! and the ln(1/ξ) shear and pump terms (Y^A, Y^B, Y^C, Y^G, Y^H, Y^M), regularised by δ.
//!
//! Units: resistances in units of 6πη0 times the appropriate power of the small radius a,
//! so that forces come out in F0 = 6πη0a²γ̇ (§1).

use nalgebra::{Matrix3, SMatrix, Vector3};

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
