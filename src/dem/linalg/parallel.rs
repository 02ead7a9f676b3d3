//! Deterministic parallel loops over generalised vectors: fixed chunks of particles, one
//! fixed range of chunks per thread, partial sums added in chunk order. Results never
//! depend on the number of threads or on the task sizes.

use nalgebra::Vector6;
use rayon::prelude::*;

/// Particles per chunk in parallel loops: fixed, so that results never depend on the
/// number of threads (partial sums are taken per chunk and added in chunk order).
pub const CHUNK: usize = 64;

/// The smallest rayon task of each kind of loop, in particles (rows) or pairs; below twice
/// these sizes a loop runs on the calling thread. The production sizes
/// ([`TaskSizes::PRODUCTION`], the default) were measured on the 2-core VM of the benchmark
/// (docs/benchmarks.md, "DEM step cost"): rayon's fork–join costs 5–10 µs there, and
/// splitting the conjugate gradient's passes in two made a step slower, not faster, at every
/// N up to 2000 (N = 2000: 26.1 against 21.5 wall ms per step, the per-row work of both
/// cores slowing as the vectors move between their caches each pass), with work stealing
/// and with fixed per-thread ranges alike; so the solver and the assembly run serially up to
/// N ≈ 4000 and split only beyond, where each task has ≳ 100 µs of work. Parallelism pays
/// one level up: a job's angles and replicas run one per core.
///
/// Results never depend on these sizes: the chunks and the order of every sum are fixed.
/// That is what [`TaskSizes::ONE_CHUNK`] is for: a simulation set to it
/// (`Simulation::set_task_sizes`) splits even a small system across threads, so that a
/// test can check that the split changes no bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TaskSizes {
    /// Rows (particles) per task of the solver's passes, the preconditioner and the
    /// assembly of the diagonal blocks.
    pub rows: usize,
    /// Pairs per task of the pair loops (pair blocks, strain forces, pair geometry).
    pub pairs: usize,
    /// Rows per task of the light loops (dot products, the new direction, the rows' entries).
    pub light: usize,
}

impl TaskSizes {
    /// The sizes of production runs (measured, see the type's documentation).
    pub const PRODUCTION: TaskSizes = TaskSizes {
        rows: 2048,
        pairs: 8192,
        light: 8192,
    };
    /// One chunk per task: every loop of more than one chunk splits across the threads
    /// (for tests that exercise the parallel split; slower on small systems).
    pub const ONE_CHUNK: TaskSizes = TaskSizes {
        rows: CHUNK,
        pairs: CHUNK,
        light: CHUNK,
    };
}

impl Default for TaskSizes {
    fn default() -> Self {
        TaskSizes::PRODUCTION
    }
}

/// How many tasks a loop over `rows` rows splits into: one per thread, each of at least
/// `min_rows` rows (1: run on the calling thread).
pub(super) fn task_count(rows: usize, min_rows: usize) -> usize {
    rayon::current_num_threads()
        .min(rows / min_rows.max(1))
        .min(rows.div_ceil(CHUNK))
        .max(1)
}

/// The first chunk of each of `tasks` contiguous ranges of `chunks` chunks, and the end.
pub(super) fn task_bounds(chunks: usize, tasks: usize) -> Vec<usize> {
    (0..=tasks).map(|t| t * chunks / tasks).collect()
}

/// `v` cut at the chunk bounds (in rows: bound × CHUNK, capped at the length).
pub(super) fn split_at_bounds<'a, T>(mut v: &'a mut [T], bounds: &[usize]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(bounds.len());
    for w in bounds.windows(2) {
        let rows = ((w[1] - w[0]) * CHUNK).min(v.len());
        let (piece, rest) = v.split_at_mut(rows);
        out.push(piece);
        v = rest;
    }
    out
}

/// Run `f` on each work item, item t on thread t of the pool, every time the same
/// (`rayon::broadcast`); results in item order. A single item runs on the calling thread.
///
/// Why not work stealing: the conjugate gradient passes over the same rows forty times a
/// solve, and with a fixed range per thread each core keeps the matrix rows and vectors of
/// its range in its own cache, where stolen ranges move between the caches. Measured at
/// N = 2000 with 2 threads (harness, forced split): 22.7–24.0 wall ms per step with fixed
/// ranges against 25.2–25.5 with stealing, and a product alone 79 µs against 120 µs on one
/// thread when the host gave the VM two cores; but one thread (21.5) still won a whole
/// step, hence [`TaskSizes::PRODUCTION`].
pub(super) fn on_threads<W: Send, T: Send>(work: Vec<W>, f: impl Fn(W) -> T + Sync) -> Vec<T> {
    if work.len() <= 1 {
        return work.into_iter().map(f).collect();
    }
    let slots: Vec<std::sync::Mutex<Option<W>>> = work
        .into_iter()
        .map(|w| std::sync::Mutex::new(Some(w)))
        .collect();
    let results: Vec<Option<T>> = rayon::broadcast(|ctx| {
        let w = slots.get(ctx.index())?.lock().ok()?.take()?;
        Some(f(w))
    });
    results.into_iter().flatten().collect()
}

/// `f(chunk index, chunk)` over the chunks of `y`, results in chunk order, split into one
/// fixed range of chunks per thread when there are at least `min_rows` rows per thread.
/// The chunks and their results are the same whatever the thread count.
pub fn map_chunks<T: Send>(
    y: &mut [Vector6<f64>],
    min_rows: usize,
    f: impl Fn(usize, &mut [Vector6<f64>]) -> T + Sync,
) -> Vec<T> {
    let chunks = y.len().div_ceil(CHUNK);
    let bounds = task_bounds(chunks, task_count(y.len(), min_rows));
    let work: Vec<(usize, &mut [Vector6<f64>])> = bounds
        .iter()
        .copied()
        .zip(split_at_bounds(y, &bounds))
        .collect();
    on_threads(work, |(first, ys)| {
        ys.chunks_mut(CHUNK)
            .enumerate()
            .map(|(c, ys)| f(first + c, ys))
            .collect::<Vec<T>>()
    })
    .into_iter()
    .flatten()
    .collect()
}

/// Σ a·b over generalised vectors, in fixed chunks added in order (deterministic), in tasks
/// of at least `min_rows` rows.
pub fn dot(a: &[Vector6<f64>], b: &[Vector6<f64>], min_rows: usize) -> f64 {
    let partial: Vec<f64> = a
        .par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .with_min_len((min_rows / CHUNK).max(1))
        .map(|(x, y)| x.iter().zip(y).map(|(p, q)| p.dot(q)).sum::<f64>())
        .collect();
    partial.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_are_the_same_on_any_number_of_threads() {
        // The fixed per-thread ranges cover every chunk once, in order, whatever the pool
        // (including more threads than a system has chunks for), and write only their rows.
        let expected: Vec<(usize, usize)> = (0..5)
            .map(|c| (c, if c < 4 { CHUNK } else { 17 }))
            .collect();
        for threads in 1..=3 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut y = vec![Vector6::zeros(); 4 * CHUNK + 17];
            let got = pool.install(|| {
                map_chunks(&mut y, CHUNK, |c, ys| {
                    ys.iter_mut().for_each(|v| *v = Vector6::repeat(c as f64));
                    (c, ys.len())
                })
            });
            assert_eq!(got, expected, "{threads} threads");
            assert!(
                y.iter()
                    .enumerate()
                    .all(|(k, v)| v[0] == (k / CHUNK) as f64)
            );
        }
    }
}
