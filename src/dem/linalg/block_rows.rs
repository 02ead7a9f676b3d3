//! The off-diagonal part of a symmetric block-sparse matrix as its product reads it: per
//! row, its 6×6 blocks in compact form ([`BlockCoefficients`] and a normal), stored
//! contiguously row after row; and the product of a range of rows, on AVX2 where the CPU
//! has it (the same operations in the same order: the same bits).

use nalgebra::{Matrix6, Vector6};

use crate::dem::lubrication::BlockCoefficients;

/// One off-diagonal block of a row: the column particle and the block as it acts on that
/// particle's velocities (R_ij in the row of i, R_ijᵀ in the row of j).
#[derive(Debug, Clone, Copy)]
pub struct RowBlock {
    pub col: usize,
    pub normal: [f64; 3],
    pub block: BlockCoefficients,
}

/// The off-diagonal blocks of row k are `entries[row_ptr[k]..row_ptr[k + 1]]`.
#[derive(Debug, Clone, Default)]
pub struct BlockRows {
    pub row_ptr: Vec<usize>,
    pub entries: Vec<RowBlock>,
}

impl BlockRows {
    /// Rows `first..first + ys.len()` of A x into `ys`, A having the dense diagonal blocks
    /// `diagonal` and these off-diagonal rows: each row the diagonal block and then the
    /// off-diagonal blocks in row order. Returns Σ x_k·y_k over these rows.
    pub fn product(
        &self,
        diagonal: &[Matrix6<f64>],
        first: usize,
        x: &[Vector6<f64>],
        ys: &mut [Vector6<f64>],
    ) -> f64 {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            return unsafe { self.product_avx2(diagonal, first, x, ys) };
        }
        self.product_generic(diagonal, first, x, ys)
    }

    #[inline(always)]
    fn product_generic(
        &self,
        diagonal: &[Matrix6<f64>],
        first: usize,
        x: &[Vector6<f64>],
        ys: &mut [Vector6<f64>],
    ) -> f64 {
        let mut dot = 0.0;
        for (offset, yk) in ys.iter_mut().enumerate() {
            let k = first + offset;
            let mut sum: [f64; 6] = (diagonal[k] * x[k]).into();
            for b in &self.entries[self.row_ptr[k]..self.row_ptr[k + 1]] {
                let v = b.block.apply(&b.normal, &x[b.col].into());
                for (s, v) in sum.iter_mut().zip(v) {
                    *s += v;
                }
            }
            *yk = sum.into();
            dot += x[k].dot(yk);
        }
        dot
    }

    /// The same code compiled for AVX2 (more registers, three-operand instructions: the
    /// product is compute bound once its data sit in cache). No FMA: the same operations
    /// in the same order, so the same bits as the baseline build.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn product_avx2(
        &self,
        diagonal: &[Matrix6<f64>],
        first: usize,
        x: &[Vector6<f64>],
        ys: &mut [Vector6<f64>],
    ) -> f64 {
        self.product_generic(diagonal, first, x, ys)
    }
}
