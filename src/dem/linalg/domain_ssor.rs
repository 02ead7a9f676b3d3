//! Block SSOR on domains: the SSOR-preconditioned conjugate gradient of [`super::ssor`] with
//! the sweeps cut at the bounds of a few contiguous ranges of rows (domains), so that each
//! domain's sweeps run on a thread of their own.
//!
//! With the rows in a space-filling order ([`crate::dem::simulation::ParticleOrder`]) a
//! contiguous range of rows is a compact region of the box, and most pairs join particles of
//! one domain. Write A = D + L + Lᵀ + C, L the blocks below the diagonal within a domain, C
//! every block between two domains. The preconditioner is M = (D̃ + L) D̃⁻¹ (D̃ + Lᵀ): SSOR
//! within each domain and block-Jacobi between them (the sequential SSOR's M is this one with
//! one domain). Eisenstat's trick still applies, with C as an extra term:
//!
//!   B p = t + (D̃ + L)⁻¹ (p + (1 − 2/ω) D t + C t),   t = (D̃ + Lᵀ)⁻¹ p,
//!
//! so an iteration reads each block once, as before: the backward sweep (Lᵀ, in each
//! domain), then the forward sweep (L), which also reads the cross blocks C on the finished
//! t. Each iteration has three points where the domains wait for each other: after the
//! backward sweeps (the forward sweep reads the other domains' t), after the forward sweeps
//! (p·Bp is a sum over all), after the updates (r̂·z is).
//!
//! Results do not depend on the number of threads: the domains are fixed by the matrix
//! (`BlockRows::domain_bounds`, set by the assembly), a thread runs whole domains, and
//! every sum is taken per domain in chunks of [`super::CHUNK`] and added in domain order.
//! They do depend on the number of domains (one more iteration in nine or so, measured in
//! docs/benchmarks.md): the number of domains is a solver setting, never the thread count.
//!
//! Every vector a phase writes is cut into the domains' own ranges (`split_at_bounds`), so
//! the phases are plain safe Rust: a domain reads another's rows only of a vector no phase
//! is writing (t in the forward sweep, u in the start pass).

use nalgebra::{Matrix6, Vector6};

use super::SolveError;
use super::block_rows::BlockRows;
use super::parallel::{CHUNK, on_threads};
use super::ssor::{RowSums, Scalar, SsorWorkspace};

/// `v` cut at the row bounds `bounds` (first row of each domain, then the end).
fn split_rows<'a, T>(mut v: &'a mut [T], bounds: &[usize]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(bounds.len().saturating_sub(1));
    for w in bounds.windows(2) {
        let (piece, rest) = v.split_at_mut(w[1] - w[0]);
        out.push(piece);
        v = rest;
    }
    out
}

/// `v` cut at the row bounds, read only.
fn cut_rows<'a, T>(v: &'a [T], bounds: &[usize]) -> Vec<&'a [T]> {
    bounds.windows(2).map(|w| &v[w[0]..w[1]]).collect()
}

/// Σ in chunks of [`CHUNK`] rows (counted from the domain's first row), added in order.
#[inline(always)]
fn chunked(len: usize, mut term: impl FnMut(usize) -> f64) -> f64 {
    let mut total = 0.0;
    let mut chunk = 0.0;
    for k in 0..len {
        chunk += term(k);
        if (k + 1) % CHUNK == 0 {
            total += chunk;
            chunk = 0.0;
        }
    }
    total + chunk
}

/// The start pass of one domain (rows `a..a + r.len()`): w = f − A u (all of the row's
/// blocks, cross ones included, on the whole u), r̂ = (D̃ + L)⁻¹ w and z = D̃ r̂ on the
/// domain's rows. Returns (‖w‖², r̂·z) over the domain.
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
    a: usize,
    f: &[Vector6<f64>],
    u: &[Vector6<f64>],
    r: &mut [Vector6<f64>],
    z: &mut [Vector6<f64>],
) -> (f64, f64) {
    let mut ww = 0.0;
    let mut chunk = 0.0;
    for i in 0..r.len() {
        let k = a + i;
        // SAFETY: this function's caller guarantees K's CPU features.
        let (au, ar) = unsafe {
            let au = K::add_row((diagonal[k] * u[k]).into(), rows.lower(k), u, 0);
            let ar = K::add_row([0.0; 6], rows.lower(k), r, a);
            let au = K::add_row(au, rows.cross(k), u, 0);
            (K::add_row(au, rows.upper(k), u, 0), ar)
        };
        let w = f[i] - Vector6::from(au);
        let d_r = w - Vector6::from(ar);
        r[i] = inverse[k] * d_r * omega;
        z[i] = d_r;
        chunk += w.dot(&w);
        if (i + 1) % CHUNK == 0 {
            ww += chunk;
            chunk = 0.0;
        }
    }
    let rz = chunked(r.len(), |i| r[i].dot(&z[i]));
    (ww + chunk, rz)
}

/// The backward sweep of one domain: p = z + β p, t = (D̃ + Lᵀ)⁻¹ p and D̃ t into `dq`.
///
/// # Safety
///
/// As [`start_with`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn backward_with<K: RowSums>(
    rows: &BlockRows,
    inverse: &[Matrix6<f64>],
    omega: f64,
    beta: f64,
    a: usize,
    z: &[Vector6<f64>],
    p: &mut [Vector6<f64>],
    t: &mut [Vector6<f64>],
    dq: &mut [Vector6<f64>],
) {
    for i in (0..p.len()).rev() {
        let k = a + i;
        p[i] = z[i] + p[i] * beta;
        // SAFETY: this function's caller guarantees K's CPU features.
        let sum = unsafe { K::add_row([0.0; 6], rows.upper(k), t, a) };
        let d_t = p[i] - Vector6::from(sum);
        t[i] = inverse[k] * d_t * omega;
        dq[i] = d_t;
    }
}

/// The forward sweep of one domain on the whole t (the cross blocks read the other domains'
/// rows): s = (D̃ + L)⁻¹ (p + (1 − 2/ω) D t + C t) row by row as in the sequential sweeps,
/// and D̃ q into `dq`. Returns p·Bp over the domain.
///
/// # Safety
///
/// As [`start_with`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn forward_with<K: RowSums>(
    rows: &BlockRows,
    inverse: &[Matrix6<f64>],
    omega: f64,
    a: usize,
    p: &[Vector6<f64>],
    t: &[Vector6<f64>],
    s: &mut [Vector6<f64>],
    dq: &mut [Vector6<f64>],
) -> f64 {
    let mut pq = 0.0;
    let mut chunk = 0.0;
    for i in 0..s.len() {
        let k = a + i;
        // SAFETY: this function's caller guarantees K's CPU features.
        let (lower, cross) = unsafe {
            (
                K::add_row([0.0; 6], rows.lower(k), s, a),
                K::add_row([0.0; 6], rows.cross(k), t, 0),
            )
        };
        // C t enters with the sign of p: A t = (D̃ + L) t + p + (D − 2D̃) t + C t.
        let d_s = p[i] + Vector6::from(cross) - Vector6::from(lower);
        let tk = t[k];
        s[i] = inverse[k] * d_s * omega + tk * (omega - 2.0);
        dq[i] = d_s + dq[i] * (omega - 1.0);
        chunk += p[i].dot(&(s[i] + tk));
        if (i + 1) % CHUNK == 0 {
            pq += chunk;
            chunk = 0.0;
        }
    }
    pq + chunk
}

/// The vector updates of one domain (u += α t, r̂ −= α q, z −= α D̃ q); returns r̂·z over it.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn update(
    alpha: f64,
    t: &[Vector6<f64>],
    s: &[Vector6<f64>],
    dq: &[Vector6<f64>],
    u: &mut [Vector6<f64>],
    r: &mut [Vector6<f64>],
    z: &mut [Vector6<f64>],
) -> f64 {
    for k in 0..u.len() {
        u[k] += t[k] * alpha;
        r[k] -= (s[k] + t[k]) * alpha;
        z[k] -= dq[k] * alpha;
    }
    chunked(u.len(), |k| r[k].dot(&z[k]))
}

/// ‖(D̃ + L) r̂‖² over one domain (the true residual's rows: the cross blocks are not in
/// the preconditioner, so the domain's own r̂ gives them).
///
/// # Safety
///
/// As [`start_with`].
#[inline(always)]
unsafe fn residual_with<K: RowSums>(
    rows: &BlockRows,
    a: usize,
    r: &[Vector6<f64>],
    z: &[Vector6<f64>],
) -> f64 {
    // A loop, not [`chunked`]'s closure: a closure does not inherit the AVX2 kernel's target
    // feature, and the intrinsics in it were called out of line (measured: 5 % of a step).
    let mut rr = 0.0;
    let mut chunk = 0.0;
    for (i, zi) in z.iter().enumerate() {
        // SAFETY: this function's caller guarantees K's CPU features.
        let res = Vector6::from(unsafe { K::add_row((*zi).into(), rows.lower(a + i), r, a) });
        chunk += res.dot(&res);
        if (i + 1) % CHUNK == 0 {
            rr += chunk;
            chunk = 0.0;
        }
    }
    rr + chunk
}

/// The kernels compiled for AVX2 (as [`super::ssor`]'s: no FMA, the generic bits).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::super::ssor::Avx2;
    use super::*;

    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn start(
        rows: &BlockRows,
        diagonal: &[Matrix6<f64>],
        inverse: &[Matrix6<f64>],
        omega: f64,
        a: usize,
        f: &[Vector6<f64>],
        u: &[Vector6<f64>],
        r: &mut [Vector6<f64>],
        z: &mut [Vector6<f64>],
    ) -> (f64, f64) {
        // SAFETY: this kernel runs only on CPUs with AVX2 (its caller checked).
        unsafe { super::start_with::<Avx2>(rows, diagonal, inverse, omega, a, f, u, r, z) }
    }

    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn backward(
        rows: &BlockRows,
        inverse: &[Matrix6<f64>],
        omega: f64,
        beta: f64,
        a: usize,
        z: &[Vector6<f64>],
        p: &mut [Vector6<f64>],
        t: &mut [Vector6<f64>],
        dq: &mut [Vector6<f64>],
    ) {
        // SAFETY: as above.
        unsafe { super::backward_with::<Avx2>(rows, inverse, omega, beta, a, z, p, t, dq) }
    }

    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn forward(
        rows: &BlockRows,
        inverse: &[Matrix6<f64>],
        omega: f64,
        a: usize,
        p: &[Vector6<f64>],
        t: &[Vector6<f64>],
        s: &mut [Vector6<f64>],
        dq: &mut [Vector6<f64>],
    ) -> f64 {
        // SAFETY: as above.
        unsafe { super::forward_with::<Avx2>(rows, inverse, omega, a, p, t, s, dq) }
    }

    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn update(
        alpha: f64,
        t: &[Vector6<f64>],
        s: &[Vector6<f64>],
        dq: &[Vector6<f64>],
        u: &mut [Vector6<f64>],
        r: &mut [Vector6<f64>],
        z: &mut [Vector6<f64>],
    ) -> f64 {
        super::update(alpha, t, s, dq, u, r, z)
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn residual(
        rows: &BlockRows,
        a: usize,
        r: &[Vector6<f64>],
        z: &[Vector6<f64>],
    ) -> f64 {
        // SAFETY: as above.
        unsafe { super::residual_with::<Avx2>(rows, a, r, z) }
    }
}

/// The generic kernels under the AVX2 kernels' names (for the dispatch).
mod generic {
    use super::*;

    #[allow(clippy::too_many_arguments)]
    pub(super) fn start(
        rows: &BlockRows,
        diagonal: &[Matrix6<f64>],
        inverse: &[Matrix6<f64>],
        omega: f64,
        a: usize,
        f: &[Vector6<f64>],
        u: &[Vector6<f64>],
        r: &mut [Vector6<f64>],
        z: &mut [Vector6<f64>],
    ) -> (f64, f64) {
        // SAFETY: the portable row sums need no CPU feature.
        unsafe { super::start_with::<Scalar>(rows, diagonal, inverse, omega, a, f, u, r, z) }
    }

    #[allow(clippy::too_many_arguments)]
    pub(super) fn backward(
        rows: &BlockRows,
        inverse: &[Matrix6<f64>],
        omega: f64,
        beta: f64,
        a: usize,
        z: &[Vector6<f64>],
        p: &mut [Vector6<f64>],
        t: &mut [Vector6<f64>],
        dq: &mut [Vector6<f64>],
    ) {
        // SAFETY: as above.
        unsafe { super::backward_with::<Scalar>(rows, inverse, omega, beta, a, z, p, t, dq) }
    }

    #[allow(clippy::too_many_arguments)]
    pub(super) fn forward(
        rows: &BlockRows,
        inverse: &[Matrix6<f64>],
        omega: f64,
        a: usize,
        p: &[Vector6<f64>],
        t: &[Vector6<f64>],
        s: &mut [Vector6<f64>],
        dq: &mut [Vector6<f64>],
    ) -> f64 {
        // SAFETY: as above.
        unsafe { super::forward_with::<Scalar>(rows, inverse, omega, a, p, t, s, dq) }
    }

    pub(super) use super::update;

    pub(super) fn residual(
        rows: &BlockRows,
        a: usize,
        r: &[Vector6<f64>],
        z: &[Vector6<f64>],
    ) -> f64 {
        // SAFETY: as above.
        unsafe { super::residual_with::<Scalar>(rows, a, r, z) }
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
                generic::$name($($arg),*)
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = $fast;
            generic::$name($($arg),*)
        }
    }};
}

/// The domains of each thread's task: thread t runs domains t, t + T, … (T tasks).
fn tasks_of<W>(items: Vec<W>, threads: usize) -> Vec<Vec<W>> {
    let mut tasks: Vec<Vec<W>> = (0..threads).map(|_| Vec::new()).collect();
    for (d, w) in items.into_iter().enumerate() {
        tasks[d % threads].push(w);
    }
    tasks
}

/// Run `f` on every domain's work item, the domains spread over the pool's threads
/// ([`tasks_of`], one fixed set per thread); the results in domain order.
fn per_domain<W: Send, T: Send + Copy + Default>(
    items: Vec<W>,
    threads: usize,
    f: impl Fn(W) -> T + Sync,
) -> Vec<T> {
    let domains = items.len();
    let indexed: Vec<(usize, W)> = items.into_iter().enumerate().collect();
    let done = on_threads(tasks_of(indexed, threads), |task| {
        task.into_iter().map(|(d, w)| (d, f(w))).collect::<Vec<_>>()
    });
    let mut out = vec![T::default(); domains];
    for (d, v) in done.into_iter().flatten() {
        out[d] = v;
    }
    out
}

/// Solve A u = f by conjugate gradients preconditioned by block SSOR(ω) within each of the
/// rows' domains (`rows.domain_bounds`), to ‖f − A u‖ ≤ rtol ‖f‖ (the sequential SSOR's
/// stopping rule). Returns the iterations used, or why it failed.
#[allow(clippy::too_many_arguments)]
pub fn pcg_domain_ssor(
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
    let n = diagonal.len();
    let bounds = &rows.domain_bounds[..];
    debug_assert!(bounds.len() >= 2 && bounds[bounds.len() - 1] == n);
    let domains = bounds.len() - 1;
    let threads = rayon::current_num_threads().clamp(1, domains);
    let fast = super::ssor::has_avx2();
    let sum = |v: &[f64]| v.iter().sum::<f64>();
    let norm_f = sum(&per_domain(cut_rows(f, bounds), threads, |fd| {
        chunked(fd.len(), |k| fd[k].dot(&fd[k]))
    }))
    .sqrt();
    if norm_f == 0.0 {
        u.iter_mut().for_each(|x| *x = Vector6::zeros());
        return Ok(0);
    }
    let target = rtol * norm_f;
    let SsorWorkspace { r, z, p, s, t, dq } = work;
    for v in [&mut *r, &mut *z, &mut *p, &mut *s, &mut *t, &mut *dq] {
        v.clear();
        v.resize(n, Vector6::zeros());
    }
    let starts = &bounds[..domains];
    // The start: w = f − A u, r̂ = (D̃ + L)⁻¹ w, z = D̃ r̂, and r̂·z.
    let sums: Vec<(f64, f64)> = {
        let u: &[Vector6<f64>] = u;
        let items: Vec<_> = starts
            .iter()
            .zip(cut_rows(f, bounds))
            .zip(split_rows(r, bounds).into_iter().zip(split_rows(z, bounds)))
            .map(|((&a, fd), (rd, zd))| (a, fd, rd, zd))
            .collect();
        per_domain(items, threads, |(a, fd, rd, zd)| {
            kernel!(
                fast,
                start(rows, diagonal, inverse, omega, a, fd, u, rd, zd)
            )
        })
    };
    let norm_r0 = sums.iter().map(|s| s.0).sum::<f64>().sqrt();
    if !norm_r0.is_finite() {
        return Err(SolveError::NonFinite);
    }
    if norm_r0 <= target {
        return Ok(0);
    }
    let mut rz = sums.iter().map(|s| s.1).sum::<f64>();
    let rz0 = rz;
    let mut calibration = 1.0;
    let mut beta = 0.0;
    for iteration in 1..=max_iterations {
        // Backward sweeps: p = z + β p, t = (D̃ + Lᵀ)⁻¹ p, D̃ t.
        {
            let items: Vec<_> = starts
                .iter()
                .zip(cut_rows(z, bounds))
                .zip(split_rows(p, bounds))
                .zip(
                    split_rows(t, bounds)
                        .into_iter()
                        .zip(split_rows(dq, bounds)),
                )
                .map(|(((&a, zd), pd), (td, dqd))| (a, zd, pd, td, dqd))
                .collect();
            per_domain(items, threads, |(a, zd, pd, td, dqd)| {
                kernel!(
                    fast,
                    backward(rows, inverse, omega, beta, a, zd, pd, td, dqd)
                );
            });
        }
        // Forward sweeps on the finished t: s, D̃ q, p·Bp.
        let pq = {
            let tv: &[Vector6<f64>] = t;
            let items: Vec<_> = starts
                .iter()
                .zip(cut_rows(p, bounds))
                .zip(
                    split_rows(s, bounds)
                        .into_iter()
                        .zip(split_rows(dq, bounds)),
                )
                .map(|((&a, pd), (sd, dqd))| (a, pd, sd, dqd))
                .collect();
            sum(&per_domain(items, threads, |(a, pd, sd, dqd)| {
                kernel!(fast, forward(rows, inverse, omega, a, pd, tv, sd, dqd))
            }))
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
        let rz_new = {
            let items: Vec<_> = cut_rows(t, bounds)
                .into_iter()
                .zip(cut_rows(s, bounds))
                .zip(cut_rows(dq, bounds))
                .zip(
                    split_rows(u, bounds)
                        .into_iter()
                        .zip(split_rows(r, bounds))
                        .zip(split_rows(z, bounds)),
                )
                .map(|(((td, sd), dqd), ((ud, rd), zd))| (td, sd, dqd, ud, rd, zd))
                .collect();
            sum(&per_domain(items, threads, |(td, sd, dqd, ud, rd, zd)| {
                kernel!(fast, update(alpha, td, sd, dqd, ud, rd, zd))
            }))
        };
        if !rz_new.is_finite() {
            return Err(SolveError::NonFinite);
        }
        let estimate = norm_r0 * (rz_new.max(0.0) / rz0).sqrt() * calibration;
        if estimate <= target {
            let items: Vec<_> = starts
                .iter()
                .zip(cut_rows(r, bounds))
                .zip(cut_rows(z, bounds))
                .map(|((&a, rd), zd)| (a, rd, zd))
                .collect();
            let true_norm = sum(&per_domain(items, threads, |(a, rd, zd)| {
                kernel!(fast, residual(rows, a, rd, zd))
            }))
            .sqrt();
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
    use nalgebra::{DMatrix, DVector};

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

    /// A symmetric positive definite system of `n` particles and `pairs` random pairs with
    /// lubrication-like blocks, built through the assembly's own row structure cut into
    /// `domains`; with its dense form.
    fn system(
        n: usize,
        pairs: usize,
        domains: usize,
        seed: u64,
    ) -> (Vec<Matrix6<f64>>, BlockRows, DMatrix<f64>) {
        use crate::dem::resistance::{PairBlock, ResistanceMatrix};
        let mut g = Numbers(seed);
        let mut list = Vec::new();
        while list.len() < pairs {
            let i = ((g.next() + 1.0) * 0.5 * n as f64) as usize % n;
            // Mostly near neighbours in index (as a space-filling order makes them), some far.
            let j = if g.next() > -0.6 {
                (i + 1 + ((g.next() + 1.0) * 4.0) as usize) % n
            } else {
                ((g.next() + 1.0) * 0.5 * n as f64) as usize % n
            };
            if i == j {
                continue;
            }
            let v = nalgebra::Vector3::new(g.next(), g.next(), g.next()).normalize();
            let block = BlockCoefficients {
                squeeze: -(5.0 + 50.0 * (g.next() + 1.0)),
                shear: -(0.5 + (g.next() + 1.0)),
                force_spin: 0.3 * g.next(),
                torque_velocity: 0.3 * g.next(),
                spin: -(0.2 + 0.2 * (g.next() + 1.0)),
            };
            list.push(PairBlock {
                i: i.min(j),
                j: i.max(j),
                normal: [v.x, v.y, v.z],
                block,
            });
        }
        // Diagonal blocks dominant enough for positive definiteness: the sum of the
        // off-diagonal blocks' norms plus a drag.
        let mut dense = DMatrix::<f64>::zeros(6 * n, 6 * n);
        for p in &list {
            let b = p.block.matrix(&nalgebra::Vector3::from(p.normal));
            // (A pair may be listed twice: its blocks add up.)
            let mut ij = dense.view_mut((6 * p.i, 6 * p.j), (6, 6));
            ij += b;
            let mut ji = dense.view_mut((6 * p.j, 6 * p.i), (6, 6));
            ji += b.transpose();
        }
        let mut diagonal = Vec::with_capacity(n);
        for k in 0..n {
            let mut weight = 1.0;
            for c in 0..n {
                if c != k {
                    weight += dense.view((6 * k, 6 * c), (6, 6)).norm();
                }
            }
            let mut d = Matrix6::<f64>::identity() * weight;
            d[(0, 1)] = 0.1 * g.next();
            d[(1, 0)] = d[(0, 1)];
            dense.view_mut((6 * k, 6 * k), (6, 6)).copy_from(&d);
            diagonal.push(d);
        }
        let m = ResistanceMatrix::from_blocks_in_domains(diagonal.clone(), list, domains);
        (diagonal, m.block_rows().clone(), dense)
    }

    fn flat(v: &[Vector6<f64>]) -> DVector<f64> {
        DVector::from_iterator(6 * v.len(), v.iter().flat_map(|x| x.iter().copied()))
    }

    /// Textbook PCG on the dense matrix with M = (D̃ + L) D̃⁻¹ (D̃ + Lᵀ), L the blocks below
    /// the diagonal within a domain only, formed densely: the independent reference.
    fn reference(
        dense: &DMatrix<f64>,
        bounds: &[usize],
        omega: f64,
        f: &DVector<f64>,
        iterations: usize,
    ) -> DVector<f64> {
        let m = dense.nrows();
        let domain = |row: usize| bounds.partition_point(|&b| b <= row / 6);
        let mut lower = DMatrix::<f64>::zeros(m, m);
        let mut dt = DMatrix::<f64>::zeros(m, m);
        for r in 0..m {
            for c in 0..m {
                if r / 6 == c / 6 {
                    lower[(r, c)] = dense[(r, c)] / omega;
                    dt[(r, c)] = lower[(r, c)];
                } else if c / 6 < r / 6 && domain(r) == domain(c) {
                    lower[(r, c)] = dense[(r, c)];
                }
            }
        }
        let precond = &lower * dt.try_inverse().unwrap() * lower.transpose();
        let lu = precond.lu();
        let mut u = DVector::zeros(m);
        let mut r = f.clone();
        let mut z = lu.solve(&r).unwrap();
        let mut p = z.clone();
        let mut rz = r.dot(&z);
        for _ in 0..iterations {
            let q = dense * &p;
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

    fn solve(
        diagonal: &[Matrix6<f64>],
        rows: &BlockRows,
        f: &[Vector6<f64>],
        rtol: f64,
        threads: usize,
    ) -> (usize, Vec<Vector6<f64>>) {
        let inverse = super::super::block_jacobi(diagonal).unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut u = vec![Vector6::zeros(); diagonal.len()];
        let it = pool
            .install(|| {
                pcg_domain_ssor(
                    diagonal,
                    &inverse,
                    rows,
                    1.0,
                    f,
                    &mut u,
                    rtol,
                    10_000,
                    &mut SsorWorkspace::default(),
                )
            })
            .unwrap();
        (it, u)
    }

    #[test]
    fn the_iterates_are_textbook_pcg_with_ssor_in_each_domain() {
        for (seed, (n, pairs, domains)) in
            [(40usize, 100usize, 2usize), (150, 500, 3), (200, 700, 4)]
                .into_iter()
                .enumerate()
        {
            let (diagonal, rows, dense) = system(n, pairs, domains, 3 + seed as u64);
            assert_eq!(rows.domains(), domains);
            let cross: usize = (0..n).map(|k| rows.cross(k).len()).sum();
            assert!(cross > 0, "the test needs blocks between domains");
            let mut g = Numbers(50 + seed as u64);
            let f: Vec<Vector6<f64>> = (0..n).map(|_| Vector6::from_fn(|_, _| g.next())).collect();
            for rtol in [1e-3, 1e-8] {
                let (it, u) = solve(&diagonal, &rows, &f, rtol, 1);
                let want = reference(&dense, &rows.domain_bounds, 1.0, &flat(&f), it);
                let err = (flat(&u) - &want).norm() / want.norm();
                assert!(
                    err < 1e-9,
                    "n = {n}, {domains} domains, rtol {rtol:e}, {it} iterations: {err:e}"
                );
                let res = (flat(&f) - &dense * flat(&u)).norm() / flat(&f).norm();
                assert!(res <= rtol * (1.0 + 1e-8), "residual {res:e} > {rtol:e}");
            }
        }
    }

    #[test]
    fn the_bits_do_not_depend_on_the_threads() {
        let (diagonal, rows, _) = system(300, 1200, 4, 17);
        let mut g = Numbers(9);
        let f: Vec<Vector6<f64>> = (0..300)
            .map(|_| Vector6::from_fn(|_, _| g.next()))
            .collect();
        let bits = |u: &[Vector6<f64>]| {
            u.iter()
                .flat_map(|v| v.iter().map(|c| c.to_bits()))
                .collect::<Vec<u64>>()
        };
        let (it1, u1) = solve(&diagonal, &rows, &f, 1e-9, 1);
        for threads in [2, 3, 5] {
            let (it, u) = solve(&diagonal, &rows, &f, 1e-9, threads);
            assert_eq!(it, it1, "{threads} threads");
            assert_eq!(bits(&u), bits(&u1), "{threads} threads");
        }
    }

    #[test]
    fn the_row_structure_puts_other_domains_blocks_between_the_parts() {
        let (_, rows, _) = system(130, 400, 2, 5);
        let bounds = &rows.domain_bounds;
        assert_eq!(bounds, &vec![0, 65, 130]);
        let domain = |k: usize| bounds.partition_point(|&b| b <= k);
        for k in 0..130 {
            assert!(
                rows.lower(k)
                    .iter()
                    .all(|b| b.col < k && domain(b.col) == domain(k))
            );
            assert!(
                rows.upper(k)
                    .iter()
                    .all(|b| b.col > k && domain(b.col) == domain(k))
            );
            assert!(rows.cross(k).iter().all(|b| domain(b.col) != domain(k)));
        }
    }
}
