//! The off-diagonal part of a symmetric block-sparse matrix as its product reads it: per
//! row, its 6×6 blocks in compact form ([`BlockCoefficients`] and a normal), stored
//! contiguously row after row, each row's blocks below the diagonal first; and the product
//! of a range of rows, on AVX2 where the CPU has it (the same operations in the same order:
//! the same bits).

use nalgebra::{Matrix6, Vector6};

use crate::dem::lubrication::BlockCoefficients;

/// One off-diagonal block of a row: the column particle and the block as it acts on that
/// particle's velocities (R_ij in the row of i, R_ijᵀ in the row of j).
/// `repr(C)`: the AVX2 row sums load a block's normal and coefficients as two 4-lane words
/// (`ssor::lanes`).
#[derive(Debug, Clone, Copy)]
#[repr(C)]
pub struct RowBlock {
    pub col: usize,
    pub normal: [f64; 3],
    pub block: BlockCoefficients,
}

/// The off-diagonal blocks of row k are `entries[row_ptr[k]..row_ptr[k + 1]]`: first those
/// below the diagonal (column < k), up to `lower_end[k]`, then those above it, each part in
/// the order it was built (pair order for the resistance matrix). With the rows cut into
/// domains (contiguous ranges of rows, `domain_bounds`, for the domain-split SSOR of
/// [`super::domain_ssor`]) the blocks whose column is in another domain come between the two
/// parts, in `lower_end[k]..upper_start[k]`; with one domain that range is empty. The SSOR sweeps
/// ([`super::ssor`]) read the two parts in place: keeping them apart here is what lets the
/// preconditioner's preparation skip copying the rows into a split (issue 14 part 4,
/// session 8: that copy was ≈ 40 % of the preparation).
#[derive(Debug, Clone, Default)]
pub struct BlockRows {
    pub row_ptr: Vec<usize>,
    pub lower_end: Vec<usize>,
    pub upper_start: Vec<usize>,
    /// The first row of each domain, and the number of rows (empty: one domain).
    pub domain_bounds: Vec<usize>,
    pub entries: Vec<RowBlock>,
}

impl BlockRows {
    /// The number of rows.
    pub fn rows(&self) -> usize {
        self.row_ptr.len().saturating_sub(1)
    }

    /// Row k's blocks below the diagonal (columns < k) in k's domain.
    #[inline(always)]
    pub fn lower(&self, k: usize) -> &[RowBlock] {
        &self.entries[self.row_ptr[k]..self.lower_end[k]]
    }

    /// Row k's blocks whose column is in another domain (none with one domain).
    #[inline(always)]
    pub fn cross(&self, k: usize) -> &[RowBlock] {
        &self.entries[self.lower_end[k]..self.upper_start[k]]
    }

    /// Row k's blocks above the diagonal (columns > k) in k's domain.
    #[inline(always)]
    pub fn upper(&self, k: usize) -> &[RowBlock] {
        &self.entries[self.upper_start[k]..self.row_ptr[k + 1]]
    }

    /// The number of domains the rows are cut into (1 unless [`Self::domain_bounds`] says
    /// more).
    pub fn domains(&self) -> usize {
        self.domain_bounds.len().saturating_sub(1).max(1)
    }

    /// Rows from `row_ptr` and `entries` in any order within each row: reorders each row
    /// stably into its lower part then its upper part and sets `lower_end` (for matrices
    /// built outside the assembly, e.g. in tests).
    pub fn from_unordered(row_ptr: Vec<usize>, entries: Vec<RowBlock>) -> BlockRows {
        let mut ordered = Vec::with_capacity(entries.len());
        let mut lower_end = Vec::with_capacity(row_ptr.len().saturating_sub(1));
        for k in 0..row_ptr.len().saturating_sub(1) {
            let row = &entries[row_ptr[k]..row_ptr[k + 1]];
            ordered.extend(row.iter().filter(|b| b.col < k));
            lower_end.push(ordered.len());
            ordered.extend(row.iter().filter(|b| b.col >= k));
        }
        BlockRows {
            row_ptr,
            upper_start: lower_end.clone(),
            lower_end,
            domain_bounds: Vec::new(),
            entries: ordered,
        }
    }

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

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic generator of test numbers (splitmix64) in [-1, 1).
    struct Numbers(u64);

    impl Numbers {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    /// Random diagonal blocks, rows of 0 to 7 blocks on random columns, and a vector x.
    fn random_system(n: usize, seed: u64) -> (Vec<Matrix6<f64>>, BlockRows, Vec<Vector6<f64>>) {
        let mut g = Numbers(seed);
        let diagonal: Vec<Matrix6<f64>> =
            (0..n).map(|_| Matrix6::from_fn(|_, _| g.next())).collect();
        let mut rows = BlockRows::default();
        rows.row_ptr.push(0);
        for _ in 0..n {
            let count = ((g.next() + 1.0) * 4.0) as usize;
            for _ in 0..count {
                let col = (((g.next() + 1.0) * 0.5 * n as f64) as usize).min(n - 1);
                let v = nalgebra::Vector3::new(g.next(), g.next(), g.next() + 2.0).normalize();
                let normal = [v.x, v.y, v.z];
                let block = BlockCoefficients {
                    squeeze: 1e3 * g.next(),
                    shear: g.next(),
                    force_spin: g.next(),
                    torque_velocity: g.next(),
                    spin: g.next(),
                };
                rows.entries.push(RowBlock { col, normal, block });
            }
            rows.row_ptr.push(rows.entries.len());
        }
        let rows = BlockRows::from_unordered(rows.row_ptr, rows.entries);
        let x = (0..n).map(|_| Vector6::from_fn(|_, _| g.next())).collect();
        (diagonal, rows, x)
    }

    #[test]
    fn the_avx2_row_product_gives_the_generic_bits() {
        #[cfg(target_arch = "x86_64")]
        {
            if !std::arch::is_x86_feature_detected!("avx2") {
                eprintln!("skipped: this CPU has no AVX2, only the generic product runs here");
                return;
            }
            // Sizes around the chunk of 64 rows and odd ones, whole and partial row ranges.
            for (seed, n) in [1usize, 2, 7, 63, 64, 65, 129, 300].into_iter().enumerate() {
                let (diagonal, rows, x) = random_system(n, seed as u64 + 11);
                for (first, len) in [(0, n), (n / 3, n - n / 3), (n / 4, n / 2)] {
                    let mut generic = vec![Vector6::zeros(); len];
                    let mut avx2 = vec![Vector6::repeat(f64::NAN); len];
                    let d1 = rows.product_generic(&diagonal, first, &x, &mut generic);
                    // SAFETY: the CPU has AVX2, checked above.
                    let d2 = unsafe { rows.product_avx2(&diagonal, first, &x, &mut avx2) };
                    assert_eq!(
                        d1.to_bits(),
                        d2.to_bits(),
                        "n = {n}, rows {first}+{len}: x·y"
                    );
                    let bits = |v: &[Vector6<f64>]| -> Vec<u64> {
                        v.iter()
                            .flat_map(|y| y.iter().map(|c| c.to_bits()))
                            .collect()
                    };
                    assert_eq!(bits(&generic), bits(&avx2), "n = {n}, rows {first}+{len}");
                    // The product is the matrix's: row k = D_k x_k + Σ its blocks (a second
                    // method: the dense blocks), to rounding.
                    for (offset, y) in generic.iter().enumerate() {
                        let k = first + offset;
                        let mut want = diagonal[k] * x[k];
                        for b in &rows.entries[rows.row_ptr[k]..rows.row_ptr[k + 1]] {
                            want += b.block.matrix(&nalgebra::Vector3::from(b.normal)) * x[b.col];
                        }
                        assert!((y - want).amax() <= 1e-12 * (1.0 + want.amax()), "row {k}");
                    }
                }
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        eprintln!("skipped: not x86_64, there is no AVX2 product");
    }
}
