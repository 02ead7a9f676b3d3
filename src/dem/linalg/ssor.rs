//! The block symmetric successive over-relaxation (SSOR) preconditioned conjugate gradient,
//! with Eisenstat's trick: an iteration costs two triangular sweeps over the 6×6 blocks,
//! which together read each off-diagonal block once, as one product with A does.
//!
//! A = D + L + Lᵀ (D the dense diagonal blocks, L the blocks below them in particle order).
//! With D̃ = D/ω the preconditioner is M = (D̃ + L) D̃⁻¹ (D̃ + Lᵀ) (up to a constant; ω = 1 is
//! symmetric Gauss–Seidel). Preconditioned CG on A is CG on the congruent system
//! B = (D̃ + L)⁻¹ A (D̃ + Lᵀ)⁻¹ preconditioned by D̃, and since A = (D̃ + L) + (D̃ + Lᵀ) + (D − 2D̃),
//!
//!   B p = t + (D̃ + L)⁻¹ (p + (1 − 2/ω) D t),   t = (D̃ + Lᵀ)⁻¹ p,
//!
//! so A itself is never multiplied inside the loop. The solution is kept in the original
//! variables (u += α t, t being (D̃ + Lᵀ)⁻¹ p), and the true residual f − A u = (D̃ + L) r̂ is
//! checked before stopping: the stopping rule is the block-Jacobi solver's,
//! ‖f − A u‖ ≤ rtol ‖f‖.
//!
//! The sweeps read the matrix's rows in place ([`BlockRows`] keeps each row's blocks below
//! the diagonal before those above): nothing is copied to prepare the preconditioner but
//! the diagonal blocks' inverses. The sweeps are sequential in particle order (no parallel
//! split: results are the same on any pool because nothing here runs on it, except the
//! fixed-chunk dot products).

use nalgebra::{Matrix6, Vector6};

use super::block_rows::{BlockRows, RowBlock};
use super::{Generalised, SolveError};

/// The vectors of the SSOR conjugate gradient, kept from solve to solve. `dq` holds D̃ q for
/// the last q = B p (the sweeps give it without a product with D, see [`sweeps`]).
#[derive(Debug, Clone, Default)]
pub struct SsorWorkspace {
    pub(super) r: Generalised,
    pub(super) z: Generalised,
    pub(super) p: Generalised,
    pub(super) s: Generalised,
    pub(super) t: Generalised,
    pub(super) dq: Generalised,
}

/// Σ over a row's blocks of R_kj x_j (the blocks as they act in row k), added to `sum` in
/// the blocks' order. Two blocks at a time ([`apply_lanes`]); the sums are added one block
/// after the other, so the bits are those of applying the blocks one by one (tested). (Four
/// at a time in this portable form compiled to more instructions with AVX2, 1.93e9 against
/// 1.68e9 in the sweeps of the callgrind run: the AVX2 kernels use [`lanes`] instead.)
#[inline(always)]
fn add_row(mut sum: [f64; 6], entries: &[RowBlock], x: &[Vector6<f64>], base: usize) -> [f64; 6] {
    let mut two = entries.chunks_exact(2);
    for bs in &mut two {
        let vs = apply_lanes::<2>([&bs[0], &bs[1]], [x, x], base);
        for v in vs {
            add_to(&mut sum, v);
        }
    }
    for b in two.remainder() {
        add_to(&mut sum, b.block.apply(&b.normal, &x[b.col - base].into()));
    }
    sum
}

/// `sum += v`, component by component.
#[inline(always)]
fn add_to(sum: &mut [f64; 6], v: [f64; 6]) {
    for (s, v) in sum.iter_mut().zip(v) {
        *s += v;
    }
}

/// [`BlockCoefficients::apply`](crate::dem::lubrication::BlockCoefficients::apply) for `W`
/// blocks at once (block l applied to `xs[l][block.col]`), lane l of every quantity
/// belonging to block l: the same operations in the same order per lane (hence the same
/// bits as W single applications), written so that the compiler keeps the blocks in the
/// lanes of a vector register (the single block's cross products cost more shuffles than
/// arithmetic). The portable kernels use W = 2 (row sums) and W = 4 (the start pass's two
/// blocks on two vectors); the AVX2 kernels use [`lanes`] (session 8 had W = 2 only).
#[inline(always)]
fn apply_lanes<const W: usize>(
    bs: [&RowBlock; W],
    xs: [&[Vector6<f64>]; W],
    base: usize,
) -> [[f64; 6]; W] {
    type L<const W: usize> = [f64; W];
    #[inline(always)]
    fn mul<const W: usize>(a: L<W>, b: L<W>) -> L<W> {
        std::array::from_fn(|l| a[l] * b[l])
    }
    #[inline(always)]
    fn add<const W: usize>(a: L<W>, b: L<W>) -> L<W> {
        std::array::from_fn(|l| a[l] + b[l])
    }
    #[inline(always)]
    fn sub<const W: usize>(a: L<W>, b: L<W>) -> L<W> {
        std::array::from_fn(|l| a[l] - b[l])
    }
    let xl: [&Vector6<f64>; W] = std::array::from_fn(|l| &xs[l][bs[l].col - base]);
    let lane = |i: usize| -> L<W> { std::array::from_fn(|l| xl[l][i]) };
    let (u, w) = ([lane(0), lane(1), lane(2)], [lane(3), lane(4), lane(5)]);
    let n: [L<W>; 3] = std::array::from_fn(|i| std::array::from_fn(|l| bs[l].normal[i]));
    let a: L<W> = std::array::from_fn(|l| bs[l].block.squeeze);
    let b: L<W> = std::array::from_fn(|l| bs[l].block.shear);
    let c: L<W> = std::array::from_fn(|l| bs[l].block.force_spin);
    let d: L<W> = std::array::from_fn(|l| bs[l].block.torque_velocity);
    let e: L<W> = std::array::from_fn(|l| bs[l].block.spin);
    let nu = add(add(mul(n[0], u[0]), mul(n[1], u[1])), mul(n[2], u[2]));
    let nw = add(add(mul(n[0], w[0]), mul(n[1], w[1])), mul(n[2], w[2]));
    let cross = |v: [L<W>; 3]| -> [L<W>; 3] {
        [
            sub(mul(n[1], v[2]), mul(n[2], v[1])),
            sub(mul(n[2], v[0]), mul(n[0], v[2])),
            sub(mul(n[0], v[1]), mul(n[1], v[0])),
        ]
    };
    let (nxu, nxw) = (cross(u), cross(w));
    let s = mul(sub(a, b), nu);
    let es = mul(e, nw);
    let mut out = [[0.0; W]; 6];
    for i in 0..3 {
        out[i] = add(add(mul(b, u[i]), mul(s, n[i])), mul(c, nxw[i]));
        out[i + 3] = sub(add(mul(d, nxu[i]), mul(e, w[i])), mul(es, n[i]));
    }
    std::array::from_fn(|l| out.map(|v| v[l]))
}

/// Σ over a row's blocks of R_kj x_j and of R_kj y_j, added to `sx` and `sy` (one pass over
/// the blocks for two vectors): each block's two products side by side in two lanes
/// ([`apply_lanes`]), and two blocks at a time in four, each sum in block order (the bits
/// of one-by-one applications, tested).
#[inline(always)]
fn add_row2(
    mut sx: [f64; 6],
    mut sy: [f64; 6],
    entries: &[RowBlock],
    x: &[Vector6<f64>],
    y: &[Vector6<f64>],
    base: usize,
) -> ([f64; 6], [f64; 6]) {
    let mut two = entries.chunks_exact(2);
    for bs in &mut two {
        let [vx0, vy0, vx1, vy1] =
            apply_lanes::<4>([&bs[0], &bs[0], &bs[1], &bs[1]], [x, y, x, y], base);
        add_to(&mut sx, vx0);
        add_to(&mut sy, vy0);
        add_to(&mut sx, vx1);
        add_to(&mut sy, vy1);
    }
    for b in two.remainder() {
        let [vx, vy] = apply_lanes::<2>([b, b], [x, y], base);
        add_to(&mut sx, vx);
        add_to(&mut sy, vy);
    }
    (sx, sy)
}

/// The row sums the kernels use: [`Scalar`] (portable, the reference bits) or, on x86_64
/// CPUs with AVX2, `Avx2` (the same operations per block in the four lanes of a register).
///
/// # Safety
///
/// Calling a method requires the CPU features the implementation uses: none for `Scalar`,
/// AVX2 for `Avx2` (so the generic kernels below are `unsafe fn` too, and only the `avx2`
/// kernels, reached after the CPU check, instantiate them with `Avx2`).
pub(super) trait RowSums {
    /// `sum` + Σ over `entries` of R_kj x_j, the blocks added in order ([`add_row`]);
    /// `x` starts at row `base` (x_j is `x[j - base]`: a domain's own rows, see
    /// [`super::domain_ssor`]).
    unsafe fn add_row(
        sum: [f64; 6],
        entries: &[RowBlock],
        x: &[Vector6<f64>],
        base: usize,
    ) -> [f64; 6];
    /// The same for two vectors at once ([`add_row2`]).
    unsafe fn add_row2(
        sx: [f64; 6],
        sy: [f64; 6],
        entries: &[RowBlock],
        x: &[Vector6<f64>],
        y: &[Vector6<f64>],
        base: usize,
    ) -> ([f64; 6], [f64; 6]);
}

/// The portable row sums, [`add_row`] and [`add_row2`].
pub(super) struct Scalar;

impl RowSums for Scalar {
    #[inline(always)]
    unsafe fn add_row(
        sum: [f64; 6],
        entries: &[RowBlock],
        x: &[Vector6<f64>],
        base: usize,
    ) -> [f64; 6] {
        add_row(sum, entries, x, base)
    }
    #[inline(always)]
    unsafe fn add_row2(
        sx: [f64; 6],
        sy: [f64; 6],
        entries: &[RowBlock],
        x: &[Vector6<f64>],
        y: &[Vector6<f64>],
        base: usize,
    ) -> ([f64; 6], [f64; 6]) {
        add_row2(sx, sy, entries, x, y, base)
    }
}

/// The row sums in AVX2 registers (used only from the `avx2` kernels, which the CPU check
/// guards).
#[cfg(target_arch = "x86_64")]
pub(super) struct Avx2;

#[cfg(target_arch = "x86_64")]
impl RowSums for Avx2 {
    #[inline(always)]
    unsafe fn add_row(
        sum: [f64; 6],
        entries: &[RowBlock],
        x: &[Vector6<f64>],
        base: usize,
    ) -> [f64; 6] {
        // SAFETY: the trait's contract: the caller runs on a CPU with AVX2.
        unsafe { lanes::add_row(sum, entries, x, base) }
    }
    #[inline(always)]
    unsafe fn add_row2(
        sx: [f64; 6],
        sy: [f64; 6],
        entries: &[RowBlock],
        x: &[Vector6<f64>],
        y: &[Vector6<f64>],
        base: usize,
    ) -> ([f64; 6], [f64; 6]) {
        // SAFETY: as in `add_row`.
        unsafe { lanes::add_row2(sx, sy, entries, x, y, base) }
    }
}

/// The block application in AVX2 registers, four blocks per register, written with the
/// intrinsics: the compiler did not vectorise [`apply_lanes`]`::<4>` to 256-bit registers
/// (it split it into 128-bit halves and spilled). Each lane does
/// [`BlockCoefficients::apply`](crate::dem::lubrication::BlockCoefficients::apply)'s
/// multiplications, additions and subtractions in its order (no FMA), and the row sums add
/// the blocks one after the other: the bits of the scalar code (tested).
#[cfg(target_arch = "x86_64")]
mod lanes {
    use super::{RowBlock, Vector6};
    use std::arch::x86_64::*;

    // Every function here is `unsafe` and `#[inline(always)]` without a target feature of
    // its own: the caller must run on a CPU with AVX2, and once inlined into the `avx2`
    // kernels (compiled with AVX2) the intrinsics inline too.

    /// A block row sum in registers: components 0–3 and 4–5.
    #[derive(Clone, Copy)]
    struct Sum(__m256d, __m128d);

    #[inline(always)]
    unsafe fn load(v: &[f64; 6]) -> Sum {
        // SAFETY: `v` has six elements, 0..4 and 4..6 are in bounds; AVX: the caller's.
        unsafe { Sum(_mm256_loadu_pd(v.as_ptr()), _mm_loadu_pd(v.as_ptr().add(4))) }
    }

    #[inline(always)]
    unsafe fn store(s: Sum) -> [f64; 6] {
        let mut out = [0.0; 6];
        // SAFETY: `out` has six elements, 0..4 and 4..6 are in bounds; AVX: the caller's.
        unsafe {
            _mm256_storeu_pd(out.as_mut_ptr(), s.0);
            _mm_storeu_pd(out.as_mut_ptr().add(4), s.1);
        }
        out
    }

    #[inline(always)]
    unsafe fn add(s: Sum, v: Sum) -> Sum {
        // SAFETY: AVX, the caller's.
        unsafe { Sum(_mm256_add_pd(s.0, v.0), _mm_add_pd(s.1, v.1)) }
    }

    /// The 4 × 4 transpose: lane l of output i is lane i of input l.
    #[inline(always)]
    unsafe fn transpose(r: [__m256d; 4]) -> [__m256d; 4] {
        // SAFETY: AVX, the caller's.
        unsafe {
            let t0 = _mm256_unpacklo_pd(r[0], r[1]);
            let t1 = _mm256_unpackhi_pd(r[0], r[1]);
            let t2 = _mm256_unpacklo_pd(r[2], r[3]);
            let t3 = _mm256_unpackhi_pd(r[2], r[3]);
            [
                _mm256_permute2f128_pd::<0x20>(t0, t2),
                _mm256_permute2f128_pd::<0x20>(t1, t3),
                _mm256_permute2f128_pd::<0x31>(t0, t2),
                _mm256_permute2f128_pd::<0x31>(t1, t3),
            ]
        }
    }

    // A block's eight numbers lie contiguous after its column, in this order: normal,
    // squeeze; shear, force_spin, torque_velocity, spin (`RowBlock` is `repr(C)`; the
    // coefficients' order is checked here, at compile time).
    const NORMAL: usize = std::mem::offset_of!(RowBlock, normal);
    const COEFFICIENTS: usize = std::mem::offset_of!(RowBlock, block);
    const _: () = {
        use crate::dem::lubrication::BlockCoefficients as C;
        use std::mem::offset_of;
        assert!(COEFFICIENTS == NORMAL + 24);
        assert!(offset_of!(C, squeeze) == 0);
        assert!(offset_of!(C, shear) == 8);
        assert!(offset_of!(C, force_spin) == 16);
        assert!(offset_of!(C, torque_velocity) == 24);
        assert!(offset_of!(C, spin) == 32);
        assert!(std::mem::size_of::<C>() == 40);
    };

    /// Blocks `b[l]` applied to the 6-vectors `x[l]`, one per lane; returns the four
    /// products, block by block.
    #[inline(always)]
    unsafe fn apply4(b: [&RowBlock; 4], x: [&Vector6<f64>; 4]) -> [Sum; 4] {
        // SAFETY: AVX, the caller's; the loads read whole 6-vectors, and from each block
        // the eight numbers at NORMAL..NORMAL + 64, inside the block (checked above).
        unsafe {
            let words = |r: &RowBlock, at: usize| {
                _mm256_loadu_pd(std::ptr::from_ref(r).cast::<u8>().add(at).cast::<f64>())
            };
            let [n0, n1, n2, a] = transpose(b.map(|r| words(r, NORMAL)));
            let [bb, c, d, e] = transpose(b.map(|r| words(r, NORMAL + 32)));
            let n = [n0, n1, n2];
            // The vectors' components into lanes: a 4 × 4 transpose of components 0–3
            // and an interleave of components 4–5.
            let xs = [
                load(&(*x[0]).into()),
                load(&(*x[1]).into()),
                load(&(*x[2]).into()),
                load(&(*x[3]).into()),
            ];
            let [u0, u1, u2, w0] = transpose([xs[0].0, xs[1].0, xs[2].0, xs[3].0]);
            let u = [u0, u1, u2];
            let h02 = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(xs[0].1), xs[2].1);
            let h13 = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(xs[1].1), xs[3].1);
            let w = [
                w0,
                _mm256_unpacklo_pd(h02, h13),
                _mm256_unpackhi_pd(h02, h13),
            ];
            let (mul, plus, minus) = (_mm256_mul_pd, _mm256_add_pd, _mm256_sub_pd);
            let nu = plus(plus(mul(n[0], u[0]), mul(n[1], u[1])), mul(n[2], u[2]));
            let nw = plus(plus(mul(n[0], w[0]), mul(n[1], w[1])), mul(n[2], w[2]));
            let nxu = [
                minus(mul(n[1], u[2]), mul(n[2], u[1])),
                minus(mul(n[2], u[0]), mul(n[0], u[2])),
                minus(mul(n[0], u[1]), mul(n[1], u[0])),
            ];
            let nxw = [
                minus(mul(n[1], w[2]), mul(n[2], w[1])),
                minus(mul(n[2], w[0]), mul(n[0], w[2])),
                minus(mul(n[0], w[1]), mul(n[1], w[0])),
            ];
            let s = mul(minus(a, bb), nu);
            let es = mul(e, nw);
            let f = |i: usize| plus(plus(mul(bb, u[i]), mul(s, n[i])), mul(c, nxw[i]));
            let t = |i: usize| minus(plus(mul(d, nxu[i]), mul(e, w[i])), mul(es, n[i]));
            let o = [f(0), f(1), f(2), t(0), t(1), t(2)];
            // Back to one 6-vector per block.
            let lo = transpose([o[0], o[1], o[2], o[3]]);
            let h0 = _mm256_unpacklo_pd(o[4], o[5]);
            let h1 = _mm256_unpackhi_pd(o[4], o[5]);
            [
                Sum(lo[0], _mm256_castpd256_pd128(h0)),
                Sum(lo[1], _mm256_castpd256_pd128(h1)),
                Sum(lo[2], _mm256_extractf128_pd::<1>(h0)),
                Sum(lo[3], _mm256_extractf128_pd::<1>(h1)),
            ]
        }
    }

    /// [`super::add_row`] in AVX2 registers: four blocks per application, the last group
    /// of two or three padded by repeating its first block (the padding's products are not
    /// added), a last single block in the scalar form.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[inline(always)]
    pub(super) unsafe fn add_row(
        sum: [f64; 6],
        entries: &[RowBlock],
        x: &[Vector6<f64>],
        base: usize,
    ) -> [f64; 6] {
        // SAFETY: AVX2, the caller's.
        unsafe {
            let mut acc = load(&sum);
            let mut four = entries.chunks_exact(4);
            for bs in &mut four {
                let v = apply4(
                    [&bs[0], &bs[1], &bs[2], &bs[3]],
                    [
                        &x[bs[0].col - base],
                        &x[bs[1].col - base],
                        &x[bs[2].col - base],
                        &x[bs[3].col - base],
                    ],
                );
                for v in v {
                    acc = add(acc, v);
                }
            }
            let rest = four.remainder();
            if let [b] = rest {
                // One block: the scalar form costs less than four padded lanes.
                let v = b.block.apply(&b.normal, &x[b.col - base].into());
                acc = add(acc, load(&v));
            } else if let Some(first) = rest.first() {
                let pick = |l: usize| rest.get(l).unwrap_or(first);
                let bs = [pick(0), pick(1), pick(2), pick(3)];
                let v = apply4(bs, bs.map(|b| &x[b.col - base]));
                for v in &v[..rest.len()] {
                    acc = add(acc, *v);
                }
            }
            store(acc)
        }
    }

    /// [`super::add_row2`] in AVX2 registers: two blocks per application, each on x and y.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[inline(always)]
    pub(super) unsafe fn add_row2(
        sx: [f64; 6],
        sy: [f64; 6],
        entries: &[RowBlock],
        x: &[Vector6<f64>],
        y: &[Vector6<f64>],
        base: usize,
    ) -> ([f64; 6], [f64; 6]) {
        // SAFETY: AVX2, the caller's.
        unsafe {
            let (mut ax, mut ay) = (load(&sx), load(&sy));
            let mut two = entries.chunks_exact(2);
            for bs in &mut two {
                let (b0, b1) = (&bs[0], &bs[1]);
                let [vx0, vy0, vx1, vy1] = apply4(
                    [b0, b0, b1, b1],
                    [
                        &x[b0.col - base],
                        &y[b0.col - base],
                        &x[b1.col - base],
                        &y[b1.col - base],
                    ],
                );
                ax = add(ax, vx0);
                ay = add(ay, vy0);
                ax = add(ax, vx1);
                ay = add(ay, vy1);
            }
            if let Some(b) = two.remainder().first() {
                let [vx, vy, _, _] = apply4(
                    [b, b, b, b],
                    [
                        &x[b.col - base],
                        &y[b.col - base],
                        &x[b.col - base],
                        &y[b.col - base],
                    ],
                );
                ax = add(ax, vx);
                ay = add(ay, vy);
            }
            (store(ax), store(ay))
        }
    }
}

/// Solve (D̃ + L) s = w (forward, rows in increasing order); `inverse` holds D⁻¹.
pub fn forward_sweep(
    rows: &BlockRows,
    inverse: &[Matrix6<f64>],
    omega: f64,
    w: &[Vector6<f64>],
    s: &mut [Vector6<f64>],
) {
    for k in 0..w.len() {
        let sum = add_row([0.0; 6], rows.lower(k), s, 0);
        s[k] = inverse[k] * (w[k] - Vector6::from(sum)) * omega;
    }
}

/// Solve (D̃ + Lᵀ) t = v (backward, rows in decreasing order); `inverse` holds D⁻¹.
pub fn backward_sweep(
    rows: &BlockRows,
    inverse: &[Matrix6<f64>],
    omega: f64,
    v: &[Vector6<f64>],
    t: &mut [Vector6<f64>],
) {
    for k in (0..v.len()).rev() {
        let sum = add_row([0.0; 6], rows.upper(k), t, 0);
        t[k] = inverse[k] * (v[k] - Vector6::from(sum)) * omega;
    }
}

/// The vectors one iteration reads and writes.
struct Iterate<'a> {
    p: &'a mut [Vector6<f64>],
    z: &'a [Vector6<f64>],
    t: &'a mut [Vector6<f64>],
    s: &'a mut [Vector6<f64>],
    dq: &'a mut [Vector6<f64>],
}

/// One product q = B p, fused with the new direction p = z + β p (β = 0: p = z), in two
/// sweeps: backward t = (D̃ + Lᵀ)⁻¹ p; forward s = (D̃ + L)⁻¹ (p + (1 − 2/ω) D t), which
/// row by row is s_k = ω D_k⁻¹ (p_k − Σ_{j<k} A_kj s_j) + (ω − 2) t_k, so that D t is never
/// formed. B p = t + s. The vectors the sweeps multiply by ω D_k⁻¹ are D̃ t_k and
/// D̃ s_k − (ω − 2) D̃ t_k, so D̃ q = D̃ (s + t) comes free into `dq` (the preconditioned
/// residual z = D̃ r̂ is then updated as z −= α D̃ q, without the dense product D̃ r̂ per
/// row that an iteration cost before session 8). Returns p·Bp (summed in chunks of
/// [`super::CHUNK`], in order).
#[inline(always)]
fn sweeps(
    rows: &BlockRows,
    inverse: &[Matrix6<f64>],
    omega: f64,
    beta: f64,
    v: Iterate<'_>,
) -> f64 {
    // SAFETY: the portable row sums need no CPU feature.
    unsafe { sweeps_with::<Scalar>(rows, inverse, omega, beta, v) }
}

/// [`sweeps`] with the row sums of `K`.
///
/// # Safety
///
/// The CPU has the features `K` needs ([`RowSums`]).
#[inline(always)]
unsafe fn sweeps_with<K: RowSums>(
    rows: &BlockRows,
    inverse: &[Matrix6<f64>],
    omega: f64,
    beta: f64,
    v: Iterate<'_>,
) -> f64 {
    let Iterate { p, z, t, s, dq } = v;
    let n = p.len();
    for k in (0..n).rev() {
        p[k] = z[k] + p[k] * beta;
        // SAFETY: this function's caller guarantees K's CPU features.
        let sum = unsafe { K::add_row([0.0; 6], rows.upper(k), t, 0) };
        let d_t = p[k] - Vector6::from(sum);
        t[k] = inverse[k] * d_t * omega;
        dq[k] = d_t;
    }
    let mut pq = 0.0;
    let mut chunk = 0.0;
    for k in 0..n {
        // SAFETY: as above.
        let sum = unsafe { K::add_row([0.0; 6], rows.lower(k), s, 0) };
        let d_s = p[k] - Vector6::from(sum);
        s[k] = inverse[k] * d_s * omega + t[k] * (omega - 2.0);
        // D̃ q = D̃ s + D̃ t = d_s + (ω − 2) D̃ t + D̃ t.
        dq[k] = d_s + dq[k] * (omega - 1.0);
        chunk += p[k].dot(&(s[k] + t[k]));
        if (k + 1) % super::CHUNK == 0 {
            pq += chunk;
            chunk = 0.0;
        }
    }
    pq + chunk
}

/// The start of a solve in one forward pass: row k of the residual w = f − A u of the
/// initial guess (the diagonal block, then the row's blocks in storage order, as
/// [`BlockRows::product`] sums them), and at once row k of r̂ = (D̃ + L)⁻¹ w and of
/// z = D̃ r̂ (the vector the forward step multiplies by ω D_k⁻¹), reading each row's blocks
/// once for both. Returns ‖w‖² (in chunks of [`super::CHUNK`], in order). Before session 8
/// this was a product with A into a vector, a second pass for w and a forward sweep.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn start(
    rows: &BlockRows,
    diagonal: &[Matrix6<f64>],
    inverse: &[Matrix6<f64>],
    omega: f64,
    f: &[Vector6<f64>],
    u: &[Vector6<f64>],
    r: &mut [Vector6<f64>],
    z: &mut [Vector6<f64>],
) -> f64 {
    // SAFETY: the portable row sums need no CPU feature.
    unsafe { start_with::<Scalar>(rows, diagonal, inverse, omega, f, u, r, z) }
}

/// [`start`] with the row sums of `K`.
///
/// # Safety
///
/// The CPU has the features `K` needs ([`RowSums`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn start_with<K: RowSums>(
    rows: &BlockRows,
    diagonal: &[Matrix6<f64>],
    inverse: &[Matrix6<f64>],
    omega: f64,
    f: &[Vector6<f64>],
    u: &[Vector6<f64>],
    r: &mut [Vector6<f64>],
    z: &mut [Vector6<f64>],
) -> f64 {
    let mut ww = 0.0;
    let mut chunk = 0.0;
    for k in 0..f.len() {
        // SAFETY: this function's caller guarantees K's CPU features.
        let (au, ar) = unsafe {
            K::add_row2(
                (diagonal[k] * u[k]).into(),
                [0.0; 6],
                rows.lower(k),
                u,
                r,
                0,
            )
        };
        // SAFETY: as above.
        let au = unsafe { K::add_row(au, rows.upper(k), u, 0) };
        let w = f[k] - Vector6::from(au);
        let d_r = w - Vector6::from(ar);
        r[k] = inverse[k] * d_r * omega;
        z[k] = d_r;
        chunk += w.dot(&w);
        if (k + 1) % super::CHUNK == 0 {
            ww += chunk;
            chunk = 0.0;
        }
    }
    ww + chunk
}

/// The vector updates of an iteration: u += α t, r̂ −= α q (q = s + t), z −= α D̃ q; returns
/// r̂·z (in chunks of [`super::CHUNK`], in order).
#[inline(always)]
fn update(alpha: f64, w: &mut SsorWorkspace, u: &mut [Vector6<f64>]) -> f64 {
    let SsorWorkspace { r, z, s, t, dq, .. } = w;
    let n = u.len();
    let mut rz = 0.0;
    for first in (0..n).step_by(super::CHUNK) {
        let mut partial = 0.0;
        for k in first..(first + super::CHUNK).min(n) {
            u[k] += t[k] * alpha;
            r[k] -= (s[k] + t[k]) * alpha;
            z[k] -= dq[k] * alpha;
            partial += r[k].dot(&z[k]);
        }
        rz += partial;
    }
    rz
}

/// ‖(D̃ + L) r̂‖² = ‖z + L r̂‖², the original residual f − A u of the current iterate.
#[inline(always)]
fn residual_norm2(rows: &BlockRows, r: &[Vector6<f64>], z: &[Vector6<f64>]) -> f64 {
    // SAFETY: the portable row sums need no CPU feature.
    unsafe { residual_norm2_with::<Scalar>(rows, r, z) }
}

/// [`residual_norm2`] with the row sums of `K`.
///
/// # Safety
///
/// The CPU has the features `K` needs ([`RowSums`]).
#[inline(always)]
unsafe fn residual_norm2_with<K: RowSums>(
    rows: &BlockRows,
    r: &[Vector6<f64>],
    z: &[Vector6<f64>],
) -> f64 {
    let mut rr = 0.0;
    for (k, zk) in z.iter().enumerate() {
        // SAFETY: this function's caller guarantees K's CPU features.
        let res = Vector6::from(unsafe { K::add_row((*zk).into(), rows.lower(k), r, 0) });
        rr += res.dot(&res);
    }
    rr
}

/// The kernels compiled for AVX2 (more registers, three-operand instructions). No FMA: the
/// same operations in the same order, the same bits as the generic build, as for the
/// product in [`super::block_rows`] (tested: `the_avx2_kernels_give_the_generic_bits`).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::*;

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn sweeps(
        rows: &BlockRows,
        inverse: &[Matrix6<f64>],
        omega: f64,
        beta: f64,
        v: Iterate<'_>,
    ) -> f64 {
        // SAFETY: this kernel runs only on CPUs with AVX2 (its caller checked).
        unsafe { super::sweeps_with::<Avx2>(rows, inverse, omega, beta, v) }
    }

    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn start(
        rows: &BlockRows,
        diagonal: &[Matrix6<f64>],
        inverse: &[Matrix6<f64>],
        omega: f64,
        f: &[Vector6<f64>],
        u: &[Vector6<f64>],
        r: &mut [Vector6<f64>],
        z: &mut [Vector6<f64>],
    ) -> f64 {
        // SAFETY: this kernel runs only on CPUs with AVX2 (its caller checked).
        unsafe { super::start_with::<Avx2>(rows, diagonal, inverse, omega, f, u, r, z) }
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn update(alpha: f64, w: &mut SsorWorkspace, u: &mut [Vector6<f64>]) -> f64 {
        super::update(alpha, w, u)
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn residual_norm2(
        rows: &BlockRows,
        r: &[Vector6<f64>],
        z: &[Vector6<f64>],
    ) -> f64 {
        // SAFETY: this kernel runs only on CPUs with AVX2 (its caller checked).
        unsafe { super::residual_norm2_with::<Avx2>(rows, r, z) }
    }
}

/// Whether the AVX2 kernels run (checked once per solve).
pub(super) fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Dispatch to the AVX2 or the generic kernel.
macro_rules! kernel {
    ($fast:expr, $name:ident($($arg:expr),* $(,)?)) => {{
        #[cfg(target_arch = "x86_64")]
        {
            if $fast {
                // SAFETY: `$fast` is `has_avx2()`: the CPU has AVX2.
                unsafe { avx2::$name($($arg),*) }
            } else {
                $name($($arg),*)
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = $fast;
            $name($($arg),*)
        }
    }};
}

/// Solve A u = f, A with diagonal blocks `diagonal` (their inverses `inverse`, from
/// [`super::block_jacobi`]) and off-diagonal rows `rows` (lower part first in each row,
/// [`BlockRows`]), by SSOR(ω)-preconditioned conjugate gradients from the initial guess
/// `u`, to ‖f − A u‖ ≤ rtol ‖f‖; rows cut into domains are solved by
/// [`super::domain_ssor`], SSOR within each domain. Returns the iterations used (each one B product: two
/// sweeps), or why it failed.
#[allow(clippy::too_many_arguments)]
pub fn pcg_ssor(
    diagonal: &[Matrix6<f64>],
    inverse: &[Matrix6<f64>],
    rows: &BlockRows,
    omega: f64,
    f: &[Vector6<f64>],
    u: &mut [Vector6<f64>],
    rtol: f64,
    max_iterations: usize,
    work: &mut SsorWorkspace,
) -> Result<usize, SolveError> {
    if rows.domains() > 1 {
        return super::domain_ssor::pcg_domain_ssor(
            diagonal,
            inverse,
            rows,
            omega,
            f,
            u,
            rtol,
            max_iterations,
            work,
        );
    }
    let n = diagonal.len();
    let fast = has_avx2();
    let light = super::TaskSizes::PRODUCTION.light;
    let norm_f = super::parallel::dot(f, f, light).sqrt();
    if norm_f == 0.0 {
        u.iter_mut().for_each(|x| *x = Vector6::zeros());
        return Ok(0);
    }
    let target = rtol * norm_f;
    for v in [
        &mut work.r,
        &mut work.z,
        &mut work.p,
        &mut work.s,
        &mut work.t,
        &mut work.dq,
    ] {
        v.clear();
        v.resize(n, Vector6::zeros());
    }
    // The true residual of the initial guess, and with it r̂ = (D̃ + L)⁻¹ r, z = D̃ r̂.
    let ww = kernel!(
        fast,
        start(
            rows,
            diagonal,
            inverse,
            omega,
            f,
            u,
            &mut work.r,
            &mut work.z
        )
    );
    let norm_r0 = ww.sqrt();
    if !norm_r0.is_finite() {
        return Err(SolveError::NonFinite);
    }
    if norm_r0 <= target {
        return Ok(0);
    }
    let mut rz = super::parallel::dot(&work.r, &work.z, light);
    let rz0 = rz;
    // ‖f − A u‖ is estimated from the D̃-norm of r̂ and calibrated at every true check.
    let mut calibration = 1.0;
    let mut beta = 0.0;
    for iteration in 1..=max_iterations {
        // p = z + β p, t = (D̃ + Lᵀ)⁻¹ p, s: B p = t + s, and D̃ (s + t).
        let pq = {
            let SsorWorkspace { z, p, s, t, dq, .. } = &mut *work;
            let v = Iterate {
                p: &mut p[..],
                z: &z[..],
                t: &mut t[..],
                s: &mut s[..],
                dq: &mut dq[..],
            };
            kernel!(fast, sweeps(rows, inverse, omega, beta, v))
        };
        if pq.is_nan() {
            return Err(SolveError::NonFinite);
        }
        if pq <= 0.0 {
            return Err(SolveError::NotPositiveDefinite {
                particle: usize::MAX,
            });
        }
        let alpha = rz / pq;
        let rz_new = kernel!(fast, update(alpha, &mut *work, &mut *u));
        if !rz_new.is_finite() {
            return Err(SolveError::NonFinite);
        }
        let estimate = norm_r0 * (rz_new.max(0.0) / rz0).sqrt() * calibration;
        if estimate <= target {
            // The true residual (D̃ + L) r̂ = z + L r̂.
            let true_norm = kernel!(fast, residual_norm2(rows, &work.r, &work.z)).sqrt();
            if true_norm <= target {
                return Ok(iteration);
            }
            calibration *= true_norm / estimate.max(f64::MIN_POSITIVE);
        }
        beta = rz_new / rz;
        rz = rz_new;
    }
    Err(SolveError::NoConvergence {
        iterations: max_iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::lubrication::BlockCoefficients;
    use nalgebra::DMatrix;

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

        /// `n` generalised vectors of such numbers.
        fn vectors(&mut self, n: usize) -> Vec<Vector6<f64>> {
            (0..n)
                .map(|_| Vector6::from_fn(|_, _| self.next()))
                .collect()
        }
    }

    /// A symmetric positive definite block system like a lubricated suspension's: pairs of
    /// random particles with a squeeze block a(n n) (stiff, up to 1e3) and a weaker shear and
    /// rotation part, each pair's 12×12 block PSD, plus a drag on the diagonal.
    struct System {
        diagonal: Vec<Matrix6<f64>>,
        rows: BlockRows,
        dense: DMatrix<f64>,
    }

    fn system(n: usize, pairs: usize, seed: u64) -> System {
        let mut g = Numbers(seed);
        let mut dense = DMatrix::<f64>::zeros(6 * n, 6 * n);
        for k in 0..n {
            for d in 0..3 {
                dense[(6 * k + d, 6 * k + d)] += 1.0;
                dense[(6 * k + 3 + d, 6 * k + 3 + d)] += 4.0 / 3.0;
            }
        }
        let mut list = Vec::new();
        for _ in 0..pairs {
            let i = (((g.next() + 1.0) * 0.5 * n as f64) as usize).min(n - 1);
            let mut j = (((g.next() + 1.0) * 0.5 * n as f64) as usize).min(n - 1);
            if j == i {
                j = (i + 1) % n;
            }
            let v = nalgebra::Vector3::new(g.next(), g.next(), g.next()).normalize();
            let normal = [v.x, v.y, v.z];
            let squeeze = 10f64.powf(3.0 * (g.next() + 1.0) / 2.0);
            let shear = 0.5 * (g.next() + 1.5);
            // The pair's 12×12 block [[K, −K], [−K, K]] of a PSD K: the ij block is −K.
            let mut k6 = Matrix6::zeros();
            let ij = BlockCoefficients {
                squeeze: -squeeze,
                shear: -shear,
                force_spin: 0.0,
                torque_velocity: 0.0,
                spin: -0.3 * shear,
            };
            ij.add_to(&normal, &mut k6);
            for r in 0..6 {
                for c in 0..6 {
                    let kv = -k6[(r, c)];
                    dense[(6 * i + r, 6 * i + c)] += kv;
                    dense[(6 * j + r, 6 * j + c)] += kv;
                    dense[(6 * i + r, 6 * j + c)] -= kv;
                    dense[(6 * j + r, 6 * i + c)] -= kv;
                }
            }
            list.push((i, j, normal, ij));
        }
        let diagonal: Vec<Matrix6<f64>> = (0..n)
            .map(|k| dense.fixed_view::<6, 6>(6 * k, 6 * k).into_owned())
            .collect();
        // Rows: for each row, its blocks in pair order (R_ij in row i, R_ijᵀ in row j).
        let mut rows = BlockRows::default();
        rows.row_ptr.push(0);
        for k in 0..n {
            for &(i, j, normal, block) in &list {
                if i == k {
                    rows.entries.push(RowBlock {
                        col: j,
                        normal,
                        block,
                    });
                } else if j == k {
                    rows.entries.push(RowBlock {
                        col: i,
                        normal,
                        block: block.transposed(),
                    });
                }
            }
            rows.row_ptr.push(rows.entries.len());
        }
        let rows = BlockRows::from_unordered(rows.row_ptr, rows.entries);
        System {
            diagonal,
            rows,
            dense,
        }
    }

    fn flat(v: &[Vector6<f64>]) -> nalgebra::DVector<f64> {
        nalgebra::DVector::from_iterator(6 * v.len(), v.iter().flat_map(|x| x.iter().copied()))
    }

    #[test]
    fn the_ssor_solve_is_the_dense_cholesky_solve() {
        for (seed, (n, pairs)) in [(3usize, 4usize), (40, 90), (200, 600)]
            .into_iter()
            .enumerate()
        {
            let s = system(n, pairs, seed as u64 + 5);
            // The test matrix is symmetric positive definite (the dense Cholesky exists).
            assert!((&s.dense - s.dense.transpose()).amax() < 1e-12);
            let chol = s.dense.clone().cholesky().expect("SPD");
            let mut g = Numbers(99 + seed as u64);
            let f: Vec<Vector6<f64>> = g.vectors(n);
            let exact = chol.solve(&flat(&f));
            let inverse = super::super::block_jacobi(&s.diagonal).expect("SPD blocks");
            for omega in [1.0, 1.4] {
                let mut u = vec![Vector6::zeros(); n];
                let mut work = SsorWorkspace::default();
                let it = pcg_ssor(
                    &s.diagonal,
                    &inverse,
                    &s.rows,
                    omega,
                    &f,
                    &mut u,
                    1e-10,
                    10_000,
                    &mut work,
                )
                .expect("converges");
                assert!(it > 0);
                // The stopping rule holds for the true residual...
                let au = &s.dense * flat(&u);
                let res = (flat(&f) - au).norm() / flat(&f).norm();
                assert!(res <= 1e-10, "n = {n}, ω = {omega}: residual {res:e}");
                // ...and the solution is the direct solve's, to the conditioning.
                let err = (flat(&u) - &exact).norm() / exact.norm();
                assert!(err < 1e-6, "n = {n}, ω = {omega}: error {err:e}");
                // A warm start at the answer needs no iteration.
                let mut again = u.clone();
                let it = pcg_ssor(
                    &s.diagonal,
                    &inverse,
                    &s.rows,
                    omega,
                    &f,
                    &mut again,
                    1e-10,
                    10_000,
                    &mut work,
                )
                .unwrap();
                assert_eq!(it, 0);
                assert_eq!(again, u);
            }
        }
    }

    #[test]
    fn the_sweeps_invert_their_triangles() {
        // (D̃ + L) s = w and (D̃ + Lᵀ) t = v checked against the dense triangles.
        let (n, omega) = (30, 1.3);
        let s = system(n, 70, 17);
        let inverse = super::super::block_jacobi(&s.diagonal).unwrap();
        let mut lower = s.dense.clone();
        for r in 0..6 * n {
            for c in 0..6 * n {
                if c / 6 > r / 6 {
                    lower[(r, c)] = 0.0;
                } else if c / 6 == r / 6 {
                    lower[(r, c)] /= omega;
                }
            }
        }
        let upper = lower.transpose();
        let mut g = Numbers(3);
        let w: Vec<Vector6<f64>> = g.vectors(n);
        let mut x = vec![Vector6::zeros(); n];
        forward_sweep(&s.rows, &inverse, omega, &w, &mut x);
        assert!((&lower * flat(&x) - flat(&w)).amax() < 1e-10);
        backward_sweep(&s.rows, &inverse, omega, &w, &mut x);
        assert!((&upper * flat(&x) - flat(&w)).amax() < 1e-10);
    }

    #[test]
    fn an_indefinite_matrix_is_reported_not_solved() {
        // Flip the sign of one pair's stiff squeeze in the off-diagonal blocks only: the
        // matrix is no longer positive definite, and the solve must say so (not return).
        let mut s = system(20, 40, 8);
        for b in s.rows.entries.iter_mut() {
            b.block.squeeze *= -3.0;
        }
        let inverse = super::super::block_jacobi(&s.diagonal).unwrap();
        let f: Vec<Vector6<f64>> = (0..20).map(|k| Vector6::repeat(k as f64 - 9.5)).collect();
        let mut u = vec![Vector6::zeros(); 20];
        let got = pcg_ssor(
            &s.diagonal,
            &inverse,
            &s.rows,
            1.0,
            &f,
            &mut u,
            1e-10,
            10_000,
            &mut SsorWorkspace::default(),
        );
        assert!(
            matches!(
                got,
                Err(SolveError::NotPositiveDefinite { .. }) | Err(SolveError::NoConvergence { .. })
            ),
            "{got:?}"
        );
    }

    /// Textbook preconditioned CG on the dense matrix with the SSOR preconditioner
    /// M = (D̃ + L) D̃⁻¹ (D̃ + Lᵀ) formed densely and applied by a dense LU solve, for exactly
    /// `iterations` iterations from `u0`: the independent reference of Eisenstat's form.
    fn reference_pcg(
        s: &System,
        omega: f64,
        f: &nalgebra::DVector<f64>,
        u0: &nalgebra::DVector<f64>,
        iterations: usize,
    ) -> nalgebra::DVector<f64> {
        let m = s.dense.nrows();
        let mut lower = s.dense.clone();
        let mut dt = DMatrix::<f64>::zeros(m, m);
        for r in 0..m {
            for c in 0..m {
                if c / 6 > r / 6 {
                    lower[(r, c)] = 0.0;
                } else if c / 6 == r / 6 {
                    lower[(r, c)] /= omega;
                    dt[(r, c)] = lower[(r, c)];
                }
            }
        }
        let precond = &lower * dt.clone().try_inverse().unwrap() * lower.transpose();
        let lu = precond.lu();
        let mut u = u0.clone();
        let mut r = f - &s.dense * &u;
        let mut z = lu.solve(&r).unwrap();
        let mut p = z.clone();
        let mut rz = r.dot(&z);
        for _ in 0..iterations {
            let q = &s.dense * &p;
            let alpha = rz / p.dot(&q);
            u += &p * alpha;
            r -= &q * alpha;
            z = lu.solve(&r).unwrap();
            let rz_new = r.dot(&z);
            p = &z + &p * (rz_new / rz);
            rz = rz_new;
        }
        u
    }

    #[test]
    fn the_iterates_are_textbook_ssor_pcg() {
        // Eisenstat's form (fused start, D̃ q from the sweeps, the solution in the original
        // variables) is the same Krylov method as textbook SSOR-PCG: after the same number
        // of iterations from the same guess, the same iterate to rounding.
        for (seed, (n, pairs)) in [(5usize, 8usize), (40, 90), (120, 300)]
            .into_iter()
            .enumerate()
        {
            let s = system(n, pairs, seed as u64 + 41);
            let mut g = Numbers(7 + seed as u64);
            let f: Vec<Vector6<f64>> = g.vectors(n);
            let u0: Vec<Vector6<f64>> = (0..n)
                .map(|_| Vector6::from_fn(|_, _| 0.1 * g.next()))
                .collect();
            let inverse = super::super::block_jacobi(&s.diagonal).unwrap();
            for omega in [1.0, 1.3] {
                for rtol in [1e-2, 1e-4, 1e-7] {
                    let mut u = u0.clone();
                    let it = pcg_ssor(
                        &s.diagonal,
                        &inverse,
                        &s.rows,
                        omega,
                        &f,
                        &mut u,
                        rtol,
                        10_000,
                        &mut SsorWorkspace::default(),
                    )
                    .unwrap();
                    let want = reference_pcg(&s, omega, &flat(&f), &flat(&u0), it);
                    // Rounding differs between the two forms and CG amplifies it over
                    // the iterations (up to ≈ 80 here, κ ≈ 1e3): 1e-7 is far below any
                    // tolerance asked of the solve, and far above rounding.
                    let err = (flat(&u) - &want).norm() / want.norm();
                    assert!(
                        err < 1e-7,
                        "n = {n}, ω = {omega}, rtol {rtol:e}, {it} iterations: {err:e}"
                    );
                    // The stopping rule holds on the true residual.
                    let res = (flat(&f) - &s.dense * flat(&u)).norm() / flat(&f).norm();
                    assert!(res <= rtol * (1.0 + 1e-8), "residual {res:e} > {rtol:e}");
                }
            }
        }
    }

    #[test]
    fn the_start_pass_is_the_residual_and_its_forward_sweep() {
        // The fused start against its definition: w = f − A u (dense), r̂ = (D̃ + L)⁻¹ w by
        // the separate forward sweep, z = D̃ r̂.
        let (n, omega) = (60, 1.2);
        let s = system(n, 150, 23);
        let inverse = super::super::block_jacobi(&s.diagonal).unwrap();
        let mut g = Numbers(5);
        let f: Vec<Vector6<f64>> = g.vectors(n);
        let u: Vec<Vector6<f64>> = g.vectors(n);
        let (mut r, mut z) = (vec![Vector6::zeros(); n], vec![Vector6::zeros(); n]);
        let ww = start(
            &s.rows,
            &s.diagonal,
            &inverse,
            omega,
            &f,
            &u,
            &mut r,
            &mut z,
        );
        let w = flat(&f) - &s.dense * flat(&u);
        assert!((ww.sqrt() - w.norm()).abs() < 1e-12 * w.norm());
        let w6: Vec<Vector6<f64>> = (0..n)
            .map(|k| Vector6::from_fn(|i, _| w[6 * k + i]))
            .collect();
        let mut want = vec![Vector6::zeros(); n];
        forward_sweep(&s.rows, &inverse, omega, &w6, &mut want);
        assert!((flat(&r) - flat(&want)).amax() < 1e-10 * flat(&want).amax());
        for k in 0..n {
            let dz = s.diagonal[k] * r[k] / omega;
            assert!((z[k] - dz).amax() < 1e-10 * (1.0 + dz.amax()), "row {k}");
        }
    }

    #[test]
    fn the_avx2_kernels_give_the_generic_bits() {
        #[cfg(target_arch = "x86_64")]
        {
            if !std::arch::is_x86_feature_detected!("avx2") {
                eprintln!("skipped: this CPU has no AVX2, only the generic kernels run here");
                return;
            }
            let bits = |v: &[Vector6<f64>]| -> Vec<u64> {
                v.iter()
                    .flat_map(|y| y.iter().map(|c| c.to_bits()))
                    .collect()
            };
            for (seed, n) in [1usize, 7, 64, 65, 200].into_iter().enumerate() {
                let s = system(n, 3 * n, seed as u64 + 61);
                let inverse = super::super::block_jacobi(&s.diagonal).unwrap();
                let mut g = Numbers(seed as u64);
                let mut vec6 = || -> Vec<Vector6<f64>> { g.vectors(n) };
                let (f, u, p0, z) = (vec6(), vec6(), vec6(), vec6());
                let omega = 1.1;
                // The start pass.
                let (mut r1, mut z1) = (vec![Vector6::zeros(); n], vec![Vector6::zeros(); n]);
                let (mut r2, mut z2) = (r1.clone(), z1.clone());
                let a = start(
                    &s.rows,
                    &s.diagonal,
                    &inverse,
                    omega,
                    &f,
                    &u,
                    &mut r1,
                    &mut z1,
                );
                // SAFETY: the CPU has AVX2, checked above.
                let b = unsafe {
                    avx2::start(
                        &s.rows,
                        &s.diagonal,
                        &inverse,
                        omega,
                        &f,
                        &u,
                        &mut r2,
                        &mut z2,
                    )
                };
                assert_eq!(a.to_bits(), b.to_bits());
                assert_eq!((bits(&r1), bits(&z1)), (bits(&r2), bits(&z2)));
                // The sweeps.
                let mut one = (
                    p0.clone(),
                    vec![Vector6::zeros(); n],
                    vec![Vector6::zeros(); n],
                );
                let mut two = one.clone();
                let (mut dq1, mut dq2) = (vec![Vector6::zeros(); n], vec![Vector6::zeros(); n]);
                let a = sweeps(
                    &s.rows,
                    &inverse,
                    omega,
                    0.7,
                    Iterate {
                        p: &mut one.0,
                        z: &z,
                        t: &mut one.1,
                        s: &mut one.2,
                        dq: &mut dq1,
                    },
                );
                // SAFETY: the CPU has AVX2, checked above.
                let b = unsafe {
                    avx2::sweeps(
                        &s.rows,
                        &inverse,
                        omega,
                        0.7,
                        Iterate {
                            p: &mut two.0,
                            z: &z,
                            t: &mut two.1,
                            s: &mut two.2,
                            dq: &mut dq2,
                        },
                    )
                };
                assert_eq!(a.to_bits(), b.to_bits(), "n = {n}");
                assert_eq!(bits(&one.0), bits(&two.0));
                assert_eq!(bits(&one.1), bits(&two.1));
                assert_eq!(bits(&one.2), bits(&two.2));
                assert_eq!(bits(&dq1), bits(&dq2));
                // The residual norm.
                let a = residual_norm2(&s.rows, &r1, &z1);
                // SAFETY: the CPU has AVX2, checked above.
                let b = unsafe { avx2::residual_norm2(&s.rows, &r1, &z1) };
                assert_eq!(a.to_bits(), b.to_bits());
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        eprintln!("skipped: not x86_64, there are no AVX2 kernels");
    }

    #[test]
    fn the_sweeps_give_b_p_and_its_scaled_form() {
        // One fused product against its definition: q = s + t = B p with
        // B = (D̃ + L)⁻¹ A (D̃ + Lᵀ)⁻¹ (dense), p = z + β p, and dq = D̃ q.
        let (n, omega, beta) = (50, 1.25, 0.4);
        let s = system(n, 120, 31);
        let inverse = super::super::block_jacobi(&s.diagonal).unwrap();
        let mut g = Numbers(13);
        let p0: Vec<Vector6<f64>> = g.vectors(n);
        let z: Vec<Vector6<f64>> = g.vectors(n);
        let (mut p, mut t, mut sv, mut dq) = (
            p0.clone(),
            vec![Vector6::zeros(); n],
            vec![Vector6::zeros(); n],
            vec![Vector6::zeros(); n],
        );
        let pq = sweeps(
            &s.rows,
            &inverse,
            omega,
            beta,
            Iterate {
                p: &mut p,
                z: &z,
                t: &mut t,
                s: &mut sv,
                dq: &mut dq,
            },
        );
        let m = 6 * n;
        let mut lower = s.dense.clone();
        let mut dt = DMatrix::<f64>::zeros(m, m);
        for r in 0..m {
            for c in 0..m {
                if c / 6 > r / 6 {
                    lower[(r, c)] = 0.0;
                } else if c / 6 == r / 6 {
                    lower[(r, c)] /= omega;
                    dt[(r, c)] = lower[(r, c)];
                }
            }
        }
        let pv = flat(&z) + flat(&p0) * beta;
        assert!((flat(&p) - &pv).amax() < 1e-15);
        let li = lower.clone().try_inverse().unwrap();
        let b = &li * &s.dense * li.transpose();
        let q = &b * &pv;
        let got = flat(&sv) + flat(&t);
        assert!((&got - &q).amax() < 1e-9 * q.amax(), "B p");
        assert!(
            (flat(&dq) - &dt * &q).amax() < 1e-9 * (&dt * &q).amax(),
            "D̃ q"
        );
        assert!((pq - pv.dot(&q)).abs() < 1e-9 * pv.dot(&q).abs());
    }

    #[test]
    fn the_lane_row_sums_give_the_one_by_one_bits() {
        // Rows of 0 to 9 blocks (every remainder of four and of two): apply_lanes's lanes
        // are the single application's operations, and the sums add the blocks in order;
        // the same for the two-vector sum of the start pass.
        let s = system(40, 200, 77);
        let mut g = Numbers(21);
        let x: Vec<Vector6<f64>> = g.vectors(40);
        let y: Vec<Vector6<f64>> = g.vectors(40);
        let mut lengths = std::collections::BTreeSet::new();
        let one_by_one = |start: [f64; 6], entries: &[RowBlock], x: &[Vector6<f64>]| {
            let mut want = start;
            for b in entries {
                let v = b.block.apply(&b.normal, &x[b.col].into());
                for (w, v) in want.iter_mut().zip(v) {
                    *w += v;
                }
            }
            want.map(f64::to_bits)
        };
        for k in 0..40 {
            let entries = &s.rows.entries[s.rows.row_ptr[k]..s.rows.row_ptr[k + 1]];
            for len in 0..=entries.len() {
                lengths.insert(len);
                let start = [0.5, -1.0, 2.0, 0.0, 1e-3, -7.0];
                let start_y = [3.0, 0.25, -2.0, 1e3, 0.0, 1.5];
                let part = &entries[..len];
                let got = add_row(start, part, &x, 0);
                assert_eq!(
                    got.map(f64::to_bits),
                    one_by_one(start, part, &x),
                    "row {k}, {len}"
                );
                let (gx, gy) = add_row2(start, start_y, part, &x, &y, 0);
                assert_eq!(gx.map(f64::to_bits), one_by_one(start, part, &x));
                assert_eq!(gy.map(f64::to_bits), one_by_one(start_y, part, &y));
                // The AVX2 register kernels (four lanes, padded last group).
                #[cfg(target_arch = "x86_64")]
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2, checked just above.
                    let got = unsafe { lanes::add_row(start, part, &x, 0) };
                    assert_eq!(
                        got.map(f64::to_bits),
                        one_by_one(start, part, &x),
                        "AVX2 row {k}, {len}"
                    );
                    // SAFETY: as above.
                    let (gx, gy) = unsafe { lanes::add_row2(start, start_y, part, &x, &y, 0) };
                    assert_eq!(gx.map(f64::to_bits), one_by_one(start, part, &x));
                    assert_eq!(gy.map(f64::to_bits), one_by_one(start_y, part, &y));
                }
            }
        }
        assert!(lengths.len() >= 8, "{lengths:?}");
    }
}
