//! Stress of the particle system (dem-method.md §6), in simulation units (multiply by 6π for
//! units of η0 γ̇): solvent 2E∞/(6π), lubrication stresslets S^GU (from the non-affine
//! velocities) and S^ME (from the imposed strain), contacts sym(r ⊗ F_c).

use nalgebra::{Matrix3, Vector3, Vector6};

use super::lubrication::{CoefficientTable, GapFactors, LubricationModel, PairCoefficients};
use super::resistance::{Hydrodynamics, PairGeometry};

/// Which coefficients the rotational term of S^GU uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RotationalStresslet {
    /// Y^H, as Jeffrey & Onishi and the symmetry R_SU = R_FEᵀ require (default).
    #[default]
    JeffreyOnishi,
    /// Y^M, as LF_DEM does (compatibility mode, to reproduce its numbers).
    LfDem,
}

fn sym(a: &Vector3<f64>, b: &Vector3<f64>) -> Matrix3<f64> {
    (a * b.transpose() + b * a.transpose()) * 0.5
}

/// Σ over lubricated pairs of S^GU + S^ME for both particles (not yet divided by the volume).
/// `velocities` are the non-affine (u, ω) of every particle. Isotropic parts are kept, as
/// LF_DEM does (irrelevant for η12 and η32).
pub fn lubrication_stresslets(
    radii: &[f64],
    pairs: &[PairGeometry],
    h: &Hydrodynamics,
    velocities: &[Vector6<f64>],
    e_inf: &Matrix3<f64>,
    rotational: RotationalStresslet,
) -> Matrix3<f64> {
    let table = CoefficientTable::new(radii);
    lubrication_stresslets_with(&table, radii, pairs, h, velocities, e_inf, rotational)
}

/// [`lubrication_stresslets`] with the coefficient table of `radii` (the simulation's,
/// built once; the same numbers as computing them per pair).
pub fn lubrication_stresslets_with(
    table: &CoefficientTable,
    radii: &[f64],
    pairs: &[PairGeometry],
    h: &Hydrodynamics,
    velocities: &[Vector6<f64>],
    e_inf: &Matrix3<f64>,
    rotational: RotationalStresslet,
) -> Matrix3<f64> {
    let mut total = Matrix3::zeros();
    for p in pairs {
        if p.reduced_gap <= 0.0 {
            continue;
        }
        let Some(gap) = h.factors(p.reduced_gap) else {
            continue;
        };
        table.with(radii, p.i, p.j, |c| {
            add_pair_stresslet(c, p, gap, h, velocities, e_inf, rotational, &mut total)
        });
    }
    total
}

/// Add S^GU + S^ME of one lubricated pair to `total`, particle i's then j's.
#[allow(clippy::too_many_arguments)]
fn add_pair_stresslet(
    c: &PairCoefficients,
    p: &PairGeometry,
    gap: GapFactors,
    h: &Hydrodynamics,
    velocities: &[Vector6<f64>],
    e_inf: &Matrix3<f64>,
    rotational: RotationalStresslet,
    total: &mut Matrix3<f64>,
) {
    {
        let n = p.normal;
        let proj = n * n.transpose();
        let (kappa, ell) = (gap.squeeze, gap.shear);
        let en = e_inf * n;
        let e = n.dot(&en);
        let u = [
            velocities[p.i].fixed_rows::<3>(0).into_owned(),
            velocities[p.j].fixed_rows::<3>(0).into_owned(),
        ];
        let w = [
            velocities[p.i].fixed_rows::<3>(3).into_owned(),
            velocities[p.j].fixed_rows::<3>(3).into_owned(),
        ];
        let rot = match rotational {
            RotationalStresslet::JeffreyOnishi => c.yh,
            RotationalStresslet::LfDem => c.ym,
        };
        for a in 0..2 {
            let (ai, aj) = (2 * a, 2 * a + 1); // (α i), (α j) in [ii, ij, ji, jj]
            let mut s = proj * (-(c.xg[ai] * n.dot(&u[0]) + c.xg[aj] * n.dot(&u[1])) * kappa);
            s += proj * (1.5 * (c.xm[ai] + c.xm[aj]) * kappa * e);
            if h.model == LubricationModel::Full {
                for (b, k) in [(0, ai), (1, aj)] {
                    s -= (sym(&n, &u[b]) - proj * n.dot(&u[b])) * (2.0 * ell * c.yg[k]);
                    s -= sym(&n, &w[b].cross(&n)) * (2.0 * ell * rot[k]);
                }
                s += (sym(&n, &en) - proj * e) * (2.0 * (c.ym[ai] + c.ym[aj]) * ell);
            }
            *total += s;
        }
    }
}

/// The solvent's stress 2E∞/(6π).
pub fn solvent(e_inf: &Matrix3<f64>) -> Matrix3<f64> {
    e_inf * (2.0 / (6.0 * std::f64::consts::PI))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::cells::neighbours;
    use crate::dem::lfdem;
    use crate::dem::linalg::TaskSizes;
    use crate::dem::resistance::{assemble, strain_forces};

    fn pairs_of(c: &lfdem::Configuration, h: &Hydrodynamics) -> Vec<PairGeometry> {
        neighbours(&c.cell, &c.positions, 3.5)
            .into_iter()
            .filter_map(|nb| {
                let mean = 0.5 * (c.radii[nb.i] + c.radii[nb.j]);
                let r = nb.separation.norm();
                let gap = r / mean - 2.0;
                (gap < h.max_gap).then(|| PairGeometry {
                    i: nb.i,
                    j: nb.j,
                    normal: nb.separation / r,
                    reduced_gap: gap,
                })
            })
            .collect()
    }

    #[test]
    fn the_reference_configuration_reproduces_lf_dem_at_strain_zero() {
        // dem-method.md §6: LF_DEM (compatibility choice Y^M) on this file at strain 0:
        // η12 = 5.2027, 745 lubricated pairs, max non-affine speed 0.988912, max non-affine
        // angular speed 0.328082.
        let text = include_str!("../../tests/data/lfdem/D3N200VF0.45Bidi1.4_0.5Cubic_1.dat");
        let c = lfdem::parse(text).unwrap();
        assert_eq!(c.radii.len(), 200);
        let h = Hydrodynamics::default();
        let pairs = pairs_of(&c, &h);
        assert!(
            pairs.iter().all(|p| p.reduced_gap > 0.0),
            "no contacts at the start"
        );
        assert_eq!(pairs.len(), 745);
        let mut e_inf = Matrix3::zeros();
        e_inf[(0, 1)] = 0.5;
        e_inf[(1, 0)] = 0.5;
        let m = assemble(&c.radii, &pairs, &h);
        let f = strain_forces(&c.radii, &pairs, &h, &e_inf, TaskSizes::PRODUCTION);
        let mut v = vec![Vector6::zeros(); c.radii.len()];
        m.solve_pcg(&f, &mut v, 1e-13, 10_000).unwrap();
        let speed = v
            .iter()
            .map(|x| x.fixed_rows::<3>(0).norm())
            .fold(0.0, f64::max);
        let spin = v
            .iter()
            .map(|x| x.fixed_rows::<3>(3).norm())
            .fold(0.0, f64::max);
        assert!(
            (speed - 0.988912).abs() < 2e-6,
            "max non-affine speed {speed}"
        );
        assert!(
            (spin - 0.328082).abs() < 2e-6,
            "max non-affine angular speed {spin}"
        );
        let volume = c.cell.lengths.x * c.cell.lengths.y * c.cell.lengths.z;
        let eta12 = |rot| {
            let s = solvent(&e_inf)
                + lubrication_stresslets(&c.radii, &pairs, &h, &v, &e_inf, rot) / volume;
            6.0 * std::f64::consts::PI * s[(0, 1)]
        };
        let compat = eta12(RotationalStresslet::LfDem);
        assert!((compat - 5.2027).abs() < 5e-5, "eta12 {compat}");
        // The Jeffrey–Onishi choice is 3–9e-4 higher (§6, one significant digit: 9.05e-4 here).
        let jo = eta12(RotationalStresslet::JeffreyOnishi);
        let rel = (jo - compat) / compat;
        assert!((3e-4..9.5e-4).contains(&rel), "J&O vs LF_DEM: {rel:e}");
    }

    #[test]
    fn with_jeffrey_onishi_the_stresslet_power_equals_the_strain_force_power() {
        // R_SU = R_FEᵀ: Σ_i S_i^GU(𝒰):E∞ = −(R_FE:E∞)·𝒰 for any velocities 𝒰 (§6).
        let text = include_str!("../../tests/data/lfdem/D3N200VF0.45Bidi1.4_0.5Cubic_1.dat");
        let c = lfdem::parse(text).unwrap();
        let h = Hydrodynamics::default();
        let pairs = pairs_of(&c, &h);
        let mut e_inf = Matrix3::zeros();
        e_inf[(0, 1)] = 0.5;
        e_inf[(1, 0)] = 0.5;
        let v: Vec<Vector6<f64>> = (0..c.radii.len())
            .map(|k| Vector6::from_fn(|i, _| ((k * 6 + i) as f64 * 0.7548).sin()))
            .collect();
        let zero = Matrix3::zeros();
        // S^GU alone: stresslets at E∞ = 0 minus nothing (S^ME vanishes with E∞ = 0).
        let s_gu = lubrication_stresslets(
            &c.radii,
            &pairs,
            &h,
            &v,
            &zero,
            RotationalStresslet::JeffreyOnishi,
        );
        let f = strain_forces(&c.radii, &pairs, &h, &e_inf, TaskSizes::PRODUCTION);
        let power: f64 = f.iter().zip(&v).map(|(a, b)| a.dot(b)).sum();
        let lhs = s_gu.dot(&e_inf);
        assert!(
            (lhs + power).abs() < 1e-10 * power.abs().max(1.0),
            "{lhs} vs {}",
            -power
        );
    }
}
