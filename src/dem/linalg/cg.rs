//! The block-Jacobi preconditioned conjugate gradient on any [`Operator`], in vectors kept
//! from solve to solve ([`CgWorkspace`]), with every sum in a fixed order.

use nalgebra::{Matrix6, Vector6};
use rayon::prelude::*;

use super::parallel::{
    CHUNK, TaskSizes, dot, map_chunks, on_threads, split_at_bounds, task_bounds, task_count,
};
use super::{Generalised, Operator, SolveError};

/// y = A x, each row from [`Operator::rows_product`].
pub fn apply(a: &impl Operator, x: &[Vector6<f64>], y: &mut [Vector6<f64>]) {
    apply_dot(a, x, y, TaskSizes::PRODUCTION.rows);
}

/// y = A x and x·y (partial sums per chunk, added in order), in tasks of at least
/// `min_rows` rows.
pub fn apply_dot(
    a: &impl Operator,
    x: &[Vector6<f64>],
    y: &mut [Vector6<f64>],
    min_rows: usize,
) -> f64 {
    let partial = map_chunks(y, min_rows, |chunk, ys| {
        a.rows_product(chunk * CHUNK, x, ys)
    });
    partial.iter().sum()
}

/// The vectors of the conjugate gradient (residual, preconditioned residual, direction,
/// and A times the direction), kept by the solver so that a solve allocates nothing, and
/// the sizes of the tasks its passes split into (the default: production's).
#[derive(Debug, Clone, Default)]
pub struct CgWorkspace {
    r: Generalised,
    z: Generalised,
    p: Generalised,
    ap: Generalised,
    pub tasks: TaskSizes,
}

/// Solve A u = f by conjugate gradients preconditioned with the block-diagonal M⁻¹
/// `preconditioner` (one 6×6 block per row), from the initial guess `u` (warm start), to
/// ‖f − A u‖ ≤ rtol ‖f‖, in the vectors of `work`. Returns the iterations used, or an
/// error if A is found not positive definite or the iteration does not converge in
/// `max_iterations`.
///
/// Each iteration makes three passes over the rows: the product with p·Ap, the updates of
/// u, r and z with r·z and r·r, and the new direction p.
pub fn pcg(
    a: &impl Operator,
    preconditioner: &[Matrix6<f64>],
    f: &[Vector6<f64>],
    u: &mut [Vector6<f64>],
    rtol: f64,
    max_iterations: usize,
    work: &mut CgWorkspace,
) -> Result<usize, SolveError> {
    let n = a.rows();
    let tasks = work.tasks;
    let norm_f = dot(f, f, tasks.light).sqrt();
    if norm_f == 0.0 {
        u.iter_mut().for_each(|x| *x = Vector6::zeros());
        return Ok(0);
    }
    let CgWorkspace { r, z, p, ap, .. } = work;
    ap.clear();
    ap.resize(n, Vector6::zeros());
    apply_dot(a, u, ap, tasks.rows);
    r.clear();
    r.extend(f.iter().zip(ap.iter()).map(|(a, b)| a - b));
    z.clear();
    z.extend(r.iter().zip(preconditioner).map(|(x, m)| m * x));
    p.clear();
    p.extend_from_slice(z);
    let mut rz = dot(r, z, tasks.light);
    let mut rr = dot(r, r, tasks.light);
    for iteration in 0..=max_iterations {
        let res = rr.sqrt();
        if !res.is_finite() {
            return Err(SolveError::NonFinite);
        }
        if res <= rtol * norm_f {
            return Ok(iteration);
        }
        let pap = apply_dot(a, p, ap, tasks.rows);
        if pap <= 0.0 {
            return Err(SolveError::NotPositiveDefinite {
                particle: usize::MAX,
            });
        }
        let alpha = rz / pap;
        let rz_new;
        (rz_new, rr) = update(
            preconditioner,
            alpha,
            p,
            ap,
            [&mut u[..], &mut r[..], &mut z[..]],
            tasks.rows,
        );
        let beta = rz_new / rz;
        rz = rz_new;
        new_direction(p, z, beta, tasks.light);
    }
    Err(SolveError::NoConvergence {
        iterations: max_iterations,
    })
}

/// u += α p, r −= α Ap, z = M⁻¹ r; returns (r·z, r·r), each summed per chunk in order;
/// in tasks of at least `min_rows` rows.
fn update(
    preconditioner: &[Matrix6<f64>],
    alpha: f64,
    p: &[Vector6<f64>],
    ap: &[Vector6<f64>],
    [u, r, z]: [&mut [Vector6<f64>]; 3],
    min_rows: usize,
) -> (f64, f64) {
    let n = u.len();
    let bounds = task_bounds(n.div_ceil(CHUNK), task_count(n, min_rows));
    let work: Vec<_> = bounds
        .iter()
        .copied()
        .zip(split_at_bounds(u, &bounds))
        .zip(split_at_bounds(r, &bounds))
        .zip(split_at_bounds(z, &bounds))
        .collect();
    let partial: Vec<(f64, f64)> = on_threads(work, |(((first, u), r), z)| {
        let mut out = Vec::with_capacity(u.len().div_ceil(CHUNK));
        for (c, ((u, r), z)) in u
            .chunks_mut(CHUNK)
            .zip(r.chunks_mut(CHUNK))
            .zip(z.chunks_mut(CHUNK))
            .enumerate()
        {
            let base = (first + c) * CHUNK;
            let (mut rz, mut rr) = (0.0, 0.0);
            for k in 0..u.len() {
                let g = base + k;
                u[k] += p[g] * alpha;
                r[k] -= ap[g] * alpha;
                z[k] = preconditioner[g] * r[k];
                rz += r[k].dot(&z[k]);
                rr += r[k].dot(&r[k]);
            }
            out.push((rz, rr));
        }
        out
    })
    .into_iter()
    .flatten()
    .collect();
    let rz: f64 = partial.iter().map(|x| x.0).sum();
    let rr: f64 = partial.iter().map(|x| x.1).sum();
    (rz, rr)
}

/// p = z + β p, in tasks of at least `min_rows` rows.
fn new_direction(p: &mut [Vector6<f64>], z: &[Vector6<f64>], beta: f64, min_rows: usize) {
    p.par_chunks_mut(CHUNK)
        .zip(z.par_chunks(CHUNK))
        .with_min_len((min_rows / CHUNK).max(1))
        .for_each(|(p, z)| {
            for (p, z) in p.iter_mut().zip(z) {
                *p = z + *p * beta;
            }
        });
}
