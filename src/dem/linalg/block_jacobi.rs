//! The block-Jacobi preconditioner: the inverses of the 6×6 diagonal blocks of a
//! symmetric positive definite block matrix, by an unrolled 6×6 Cholesky.

use nalgebra::Matrix6;
use rayon::prelude::*;

use super::SolveError;
use super::parallel::TaskSizes;

/// Inverses of the diagonal blocks (each SPD: drag plus PSD pair contributions).
pub fn block_jacobi(diagonal: &[Matrix6<f64>]) -> Result<Vec<Matrix6<f64>>, SolveError> {
    let mut out = Vec::new();
    block_jacobi_into(diagonal, &mut out, TaskSizes::PRODUCTION.rows)?;
    Ok(out)
}

/// [`block_jacobi`] into `out`, reusing its memory, in tasks of at least `min_rows` rows. A
/// block that is not positive definite (NaN in its place) is reported by the first such
/// particle.
pub fn block_jacobi_into(
    diagonal: &[Matrix6<f64>],
    out: &mut Vec<Matrix6<f64>>,
    min_rows: usize,
) -> Result<(), SolveError> {
    // Each inverse is written in place (no Option of a 288-byte block to copy and collect:
    // the collecting form's instruction count moved by ≈ 15 % with unrelated code changes).
    out.resize(diagonal.len(), Matrix6::zeros());
    out.par_iter_mut()
        .zip(diagonal.par_iter())
        .with_min_len(min_rows)
        .for_each(|(inv, d)| {
            if !spd_inverse_into(d, inv) {
                *inv = Matrix6::from_element(f64::NAN);
            }
        });
    match out.iter().position(|b| b[(0, 0)].is_nan()) {
        Some(particle) => Err(SolveError::NotPositiveDefinite { particle }),
        None => Ok(()),
    }
}

/// The inverse of a symmetric positive definite 6×6 matrix (its lower triangle is read)
/// from its Cholesky factor L: A⁻¹ = L⁻ᵀ L⁻¹; `None` if A is not positive definite.
/// Unrolled on arrays: nalgebra's generic factor-and-solve took 3× longer, a tenth of a
/// step's time. Issue 14 part 4, session 8: six divisions in all (the reciprocals of L's
/// diagonal, multiplied by everywhere else; one division per entry of L and of L⁻¹, 36, kept
/// the divider busy), and every loop unrolled by a const column or row index (the loops
/// with bounds that depend on the outer index were not: ≈ 1,800 instructions per inverse
/// in callgrind).
pub fn spd_inverse(a: &Matrix6<f64>) -> Option<Matrix6<f64>> {
    let mut inv = Matrix6::zeros();
    spd_inverse_into(a, &mut inv).then_some(inv)
}

/// [`spd_inverse`] into `inv`; false (and `inv` unspecified) if A is not positive definite.
#[inline]
pub fn spd_inverse_into(a: &Matrix6<f64>, inv: &mut Matrix6<f64>) -> bool {
    let mut l = [[0.0f64; 6]; 6];
    let mut reciprocal = [0.0f64; 6];
    let ok = factor_column::<0>(a, &mut l, &mut reciprocal)
        && factor_column::<1>(a, &mut l, &mut reciprocal)
        && factor_column::<2>(a, &mut l, &mut reciprocal)
        && factor_column::<3>(a, &mut l, &mut reciprocal)
        && factor_column::<4>(a, &mut l, &mut reciprocal)
        && factor_column::<5>(a, &mut l, &mut reciprocal);
    if !ok {
        return false;
    }
    // W = L⁻¹, lower triangular.
    let mut w = [[0.0f64; 6]; 6];
    inverse_column::<0>(&l, &reciprocal, &mut w);
    inverse_column::<1>(&l, &reciprocal, &mut w);
    inverse_column::<2>(&l, &reciprocal, &mut w);
    inverse_column::<3>(&l, &reciprocal, &mut w);
    inverse_column::<4>(&l, &reciprocal, &mut w);
    inverse_column::<5>(&l, &reciprocal, &mut w);
    // A⁻¹ = Wᵀ W: entry (i, j) = Σ_{k ≥ max(i, j)} w_ki w_kj (every entry written).
    product_row::<0>(&w, inv);
    product_row::<1>(&w, inv);
    product_row::<2>(&w, inv);
    product_row::<3>(&w, inv);
    product_row::<4>(&w, inv);
    product_row::<5>(&w, inv);
    true
}

/// Column J of the Cholesky factor L (rows J..6) and 1/L_JJ; false if the pivot is not
/// positive (or NaN): A is not positive definite.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // indices: the unrolled form of the factor's sums
fn factor_column<const J: usize>(
    a: &Matrix6<f64>,
    l: &mut [[f64; 6]; 6],
    reciprocal: &mut [f64; 6],
) -> bool {
    let mut d = a[(J, J)];
    for k in 0..J {
        d -= l[J][k] * l[J][k];
    }
    if d.is_nan() || d <= 0.0 {
        return false;
    }
    let r = 1.0 / d.sqrt();
    reciprocal[J] = r;
    for i in J + 1..6 {
        let mut s = a[(i, J)];
        for k in 0..J {
            s -= l[i][k] * l[J][k];
        }
        l[i][J] = s * r;
    }
    true
}

/// Column J of W = L⁻¹ (forward substitution on the unit vector e_J).
#[inline(always)]
#[allow(clippy::needless_range_loop)] // indices: the unrolled form of the substitution
fn inverse_column<const J: usize>(l: &[[f64; 6]; 6], reciprocal: &[f64; 6], w: &mut [[f64; 6]; 6]) {
    w[J][J] = reciprocal[J];
    for i in J + 1..6 {
        let mut s = 0.0;
        for k in J..i {
            s -= l[i][k] * w[k][J];
        }
        w[i][J] = s * reciprocal[i];
    }
}

/// Row I of Wᵀ W up to the diagonal, mirrored into column I.
#[inline(always)]
fn product_row<const I: usize>(w: &[[f64; 6]; 6], inv: &mut Matrix6<f64>) {
    for j in 0..=I {
        let mut s = 0.0;
        for row in &w[I..] {
            s += row[I] * row[j];
        }
        inv[(I, j)] = s;
        inv[(j, I)] = s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_block_inverse_inverts_spd_blocks_and_rejects_the_others() {
        // Badly conditioned SPD blocks like a lubricated particle's (drag 1 next to pair
        // terms of 1e3): A A⁻¹ = 1 to the conditioning, and the inverse is symmetric.
        for seed in 0..50u32 {
            let b =
                Matrix6::from_fn(|i, j| ((seed * 36 + (6 * i + j) as u32) as f64 * 0.618).sin());
            let scale = 10f64.powi((seed % 4) as i32);
            let a = b * b.transpose() * scale + Matrix6::identity();
            let inv = spd_inverse(&a).expect("SPD");
            let cond = a.norm() * inv.norm();
            assert!(
                (a * inv - Matrix6::identity()).amax() < 1e-15 * cond,
                "seed {seed}"
            );
            assert_eq!(inv, inv.transpose());
        }
        let mut indefinite = Matrix6::identity();
        indefinite[(4, 4)] = -1e-9;
        assert_eq!(spd_inverse(&indefinite), None);
        let mut singular = Matrix6::identity();
        singular[(2, 2)] = 0.0;
        assert_eq!(spd_inverse(&singular), None);
        assert_eq!(spd_inverse(&(Matrix6::identity() * f64::NAN)), None);
    }

    #[test]
    fn the_preconditioner_is_the_blocks_inverses_whatever_its_previous_memory() {
        // Written in place into a reused vector (longer, then shorter than needed): each
        // block is spd_inverse's, bit for bit, on any task size; a block that is not
        // positive definite is reported by its particle.
        let blocks: Vec<Matrix6<f64>> = (0..37u32)
            .map(|s| {
                let b = Matrix6::from_fn(|i, j| ((s * 36 + (6 * i + j) as u32) as f64).cos());
                b * b.transpose() + Matrix6::identity()
            })
            .collect();
        let mut out = vec![Matrix6::from_element(7.0); 50];
        for (len, min_rows) in [(37, 1), (20, 4), (37, 64)] {
            block_jacobi_into(&blocks[..len], &mut out, min_rows).unwrap();
            assert_eq!(out.len(), len);
            for (d, inv) in blocks.iter().zip(&out) {
                assert_eq!(Some(*inv), spd_inverse(d));
            }
        }
        let mut bad = blocks.clone();
        bad[11][(3, 3)] = -1.0;
        assert_eq!(
            block_jacobi_into(&bad, &mut out, 1),
            Err(SolveError::NotPositiveDefinite { particle: 11 })
        );
    }
}
