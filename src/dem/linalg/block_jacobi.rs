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
    diagonal
        .par_iter()
        .with_min_len(min_rows)
        .map(|d| spd_inverse(d).unwrap_or(Matrix6::from_element(f64::NAN)))
        .collect_into_vec(out);
    match out.iter().position(|b| b[(0, 0)].is_nan()) {
        Some(particle) => Err(SolveError::NotPositiveDefinite { particle }),
        None => Ok(()),
    }
}

/// The inverse of a symmetric positive definite 6×6 matrix (its lower triangle is read)
/// from its Cholesky factor L: A⁻¹ = L⁻ᵀ L⁻¹; `None` if A is not positive definite.
/// Unrolled on arrays: nalgebra's generic factor-and-solve took 3× longer, a tenth of a
/// step's time. Six divisions in all (the reciprocals of L's diagonal, multiplied by
/// everywhere else): with one division per entry of L and of L⁻¹ (36) the divider's
/// throughput was most of the cost (issue 14 part 4, session 8).
pub fn spd_inverse(a: &Matrix6<f64>) -> Option<Matrix6<f64>> {
    let mut l = [[0.0f64; 6]; 6];
    let mut reciprocal = [0.0f64; 6];
    for j in 0..6 {
        let d = l[j][..j].iter().fold(a[(j, j)], |d, x| d - x * x);
        // Not positive (or NaN): not positive definite.
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        let r = 1.0 / d.sqrt();
        reciprocal[j] = r;
        for i in j + 1..6 {
            let s = l[i][..j]
                .iter()
                .zip(&l[j][..j])
                .fold(a[(i, j)], |s, (x, y)| s - x * y);
            l[i][j] = s * r;
        }
    }
    // W = L⁻¹, lower triangular.
    let mut w = [[0.0f64; 6]; 6];
    for j in 0..6 {
        w[j][j] = reciprocal[j];
        for i in j + 1..6 {
            let mut s = 0.0;
            for k in j..i {
                s -= l[i][k] * w[k][j];
            }
            w[i][j] = s * reciprocal[i];
        }
    }
    // A⁻¹ = Wᵀ W: entry (i, j) = Σ_{k ≥ max(i, j)} w_ki w_kj.
    let mut inv = Matrix6::zeros();
    for i in 0..6 {
        for j in 0..=i {
            let mut s = 0.0;
            for row in w.iter().skip(i) {
                s += row[i] * row[j];
            }
            inv[(i, j)] = s;
            inv[(j, i)] = s;
        }
    }
    Some(inv)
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
}
