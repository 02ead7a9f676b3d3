//! Speed-versus-error benchmarks. `shearlab bench gw`: the exact GW propagator against the
//! adaptive integrator at several tolerances, on the same 37-angle × 1000-strain sweep.
//! `shearlab bench dem`: the DEM step cost per linear solver and thread count on sheared
//! states, split per phase, with the deviation from the direct solve and the time-step error.

use std::time::Instant;

use crate::engine::{self, EngineError, NullSink, Report};
use crate::job::{self, GwMethod, Job};

/// The benchmark sweep: φ = 0.55, θ = −180°, −170°, …, 180° (37 angles), steady preshear,
/// 1000 linearly spaced strains up to 10 (plus γ = 0⁺), paper parameters.
pub fn gw_sweep_spec(method: GwMethod, tolerance: f64) -> Job {
    let thetas: Vec<String> = (-18..=18).map(|k| (10 * k).to_string()).collect();
    let method = match method {
        GwMethod::Exact => "exact",
        GwMethod::Adaptive => "adaptive",
    };
    let text = format!(
        r#"{{"kind": "gw", "phi": 0.55,
            "protocol": {{"preshear": "steady", "theta_deg": [{}], "strain": 10.0}},
            "gw": {{"method": "{method}"}},
            "output": {{"points": 1000, "spacing": "linear"}},
            "tolerance": {tolerance:e}}}"#,
        thetas.join(", ")
    );
    job::parse(&text).expect("the benchmark spec is valid")
}

/// One row of the table.
#[derive(Debug, Clone)]
pub struct Row {
    pub method: GwMethod,
    pub tolerance: f64,
    /// Median wall time of the whole job (solve + analysis), seconds.
    pub wall_s: f64,
    pub points: usize,
    /// max |Δη12| / |η12| against the exact solution.
    pub eta12_rel_err: f64,
    /// max |Δη32| / η12_SS against the exact solution.
    pub eta32_err: f64,
    /// The error the run itself reported.
    pub reported_error: f64,
    pub steps: Option<u64>,
}

fn timed(spec: &Job, repeats: usize) -> Result<(Report, f64), EngineError> {
    // One untimed run first: page faults and cold caches are not the method's cost.
    engine::run(spec, &mut NullSink)?;
    let mut times = Vec::with_capacity(repeats);
    let mut last = None;
    for _ in 0..repeats.max(1) {
        let t = Instant::now();
        let report = engine::run(spec, &mut NullSink)?;
        times.push(t.elapsed().as_secs_f64());
        last = Some(report);
    }
    times.sort_by(f64::total_cmp);
    let report = last.expect("at least one repeat ran");
    Ok((report, times[times.len() / 2]))
}

/// Max errors of `report` against `exact` (same angles and strains).
pub fn errors_against(report: &Report, exact: &Report) -> (f64, f64) {
    let ss = exact.eta12_ss.unwrap_or(1.0);
    let mut e12: f64 = 0.0;
    let mut e32: f64 = 0.0;
    for (a, b) in report.angles.iter().zip(&exact.angles) {
        if a.points.len() != b.points.len() {
            return (f64::INFINITY, f64::INFINITY);
        }
        for (p, q) in a.points.iter().zip(&b.points) {
            e12 = e12.max((p.eta12 - q.eta12).abs() / q.eta12.abs());
            e32 = e32.max((p.eta32 - q.eta32).abs() / ss);
        }
    }
    (e12, e32)
}

/// Run the table: exact first, then the adaptive integrator at each tolerance.
pub fn gw(repeats: usize, tolerances: &[f64]) -> Result<Vec<Row>, EngineError> {
    let (exact, exact_time) = timed(&gw_sweep_spec(GwMethod::Exact, 1e-9), repeats)?;
    let mut rows = vec![Row {
        method: GwMethod::Exact,
        tolerance: 0.0,
        wall_s: exact_time,
        points: exact.timing.points,
        eta12_rel_err: 0.0,
        eta32_err: 0.0,
        reported_error: exact.accuracy.gw().map_or(f64::NAN, |a| a.error_estimate),
        steps: None,
    }];
    for &tol in tolerances {
        let (report, time) = timed(&gw_sweep_spec(GwMethod::Adaptive, tol), repeats)?;
        let (e12, e32) = errors_against(&report, &exact);
        rows.push(Row {
            method: GwMethod::Adaptive,
            tolerance: tol,
            wall_s: time,
            points: report.timing.points,
            eta12_rel_err: e12,
            eta32_err: e32,
            reported_error: report.accuracy.gw().map_or(f64::NAN, |a| a.error_estimate),
            steps: report.accuracy.gw().and_then(|a| a.adaptive_steps),
        });
    }
    Ok(rows)
}

/// One row of the flow-program table: 8 programs of one segment kind.
#[derive(Debug, Clone)]
pub struct ProgramRow {
    pub kind: &'static str,
    pub points: usize,
    /// Median wall time of the whole job, seconds.
    pub wall_s: f64,
    pub adaptive_steps: Option<u64>,
    pub reported_error: f64,
}

/// The benchmark programs: φ = 0.55, steady preshear, 8 programs of one segment of strain 10
/// each (shear along 10°, 20° … 80°; turns from 0 to those angles × 4; force along them; an
/// extension-and-shear flow scaled by k), 1000 strains per segment plus 0⁺.
pub fn program_spec(kind: &str) -> Job {
    let programs: Vec<String> = (1..=8)
        .map(|k| {
            let d = 10 * k;
            let segment = match kind {
                "shear" => format!(r#"{{"shear": {{"direction_deg": {d}, "strain": 10}}}}"#),
                "turn" => format!(
                    r#"{{"turn": {{"from_deg": 0, "to_deg": {}, "strain": 10}}}}"#,
                    4 * d
                ),
                "force" => format!(r#"{{"force": {{"direction_deg": {d}, "strain": 10}}}}"#),
                _ => format!(
                    r#"{{"flow": {{"velocity_gradient": [[0.1, 1, 0], [0, -0.1, 0], [0, {}, 0]], "strain": 10}}}}"#,
                    0.1 * k as f64
                ),
            };
            format!(r#"{{"segments": [{segment}]}}"#)
        })
        .collect();
    let text = format!(
        r#"{{"kind": "gw", "phi": 0.55,
            "protocol": {{"preshear": "steady", "programs": [{}]}},
            "output": {{"points": 1000}}}}"#,
        programs.join(", ")
    );
    job::parse(&text).expect("the benchmark programs are valid")
}

/// The flow-program table: one row per segment kind.
pub fn programs(repeats: usize) -> Result<Vec<ProgramRow>, EngineError> {
    ["shear", "turn", "force", "flow"]
        .into_iter()
        .map(|kind| {
            let (report, wall_s) = timed(&program_spec(kind), repeats)?;
            let accuracy = report.accuracy.gw();
            Ok(ProgramRow {
                kind,
                points: report.timing.points,
                wall_s,
                adaptive_steps: accuracy.and_then(|a| a.adaptive_steps),
                reported_error: accuracy.map_or(f64::NAN, |a| a.error_estimate),
            })
        })
        .collect()
}

/// The flow-program table as Markdown.
pub fn format_program_table(rows: &[ProgramRow]) -> String {
    let mut s = String::from(
        "| segments | points | wall time (median) | per point | adaptive steps | reported error |\n\
         |---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {:.2} ms | {:.2} µs | {} | {:.1e} |\n",
            r.kind,
            r.points,
            r.wall_s * 1e3,
            r.wall_s * 1e6 / r.points.max(1) as f64,
            r.adaptive_steps.map_or("—".to_string(), |n| n.to_string()),
            r.reported_error,
        ));
    }
    s
}

/// The table as Markdown, as printed by `shearlab bench gw` and copied into docs/benchmarks.md.
pub fn format_table(rows: &[Row]) -> String {
    let mut s = String::from(
        "| method | tolerance | wall time (median) | steps | max rel. error η12 | max error η32 / η12_SS | reported error |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let (method, tol) = match r.method {
            GwMethod::Exact => ("exact (modal, expm check)", "—".to_string()),
            GwMethod::Adaptive => ("adaptive DP5(4)", format!("{:.0e}", r.tolerance)),
        };
        let err = |e: f64| {
            if r.method == GwMethod::Exact {
                "(reference)".to_string()
            } else {
                format!("{e:.1e}")
            }
        };
        s.push_str(&format!(
            "| {method} | {tol} | {:.2} ms | {} | {} | {} | {:.1e} |\n",
            r.wall_s * 1e3,
            r.steps.map_or("—".to_string(), |n| n.to_string()),
            err(r.eta12_rel_err),
            err(r.eta32_err),
            r.reported_error,
        ));
    }
    s
}

/// What `shearlab bench dem` measures (see docs/benchmarks.md, "DEM step cost").
#[derive(Debug, Clone)]
pub struct DemBench {
    pub ns: Vec<usize>,
    pub phi: f64,
    /// Strain sheared (from the seeded packing, untimed) to reach a realistic contact
    /// network, with `preshear_disp_max` as the step size.
    pub preshear: f64,
    pub preshear_disp_max: f64,
    /// Strain run at the measured numerics before timing (time step and warm start settle).
    pub settle: f64,
    /// Strain timed: its steps plus the output step at its end, as in a run.
    pub window: f64,
    pub repeat: usize,
    pub solvers: Vec<crate::dem::resistance::LinearSolver>,
    pub threads: Vec<usize>,
    pub seed: u64,
    /// A directory where the prepared sheared states are kept (JSON, one per N, φ, seed and
    /// preshear) and read back by later runs, so that the untimed preparation (minutes at
    /// N ≥ 2000) is done once; `None`: prepare every time.
    pub state_cache: Option<std::path::PathBuf>,
    /// Build the states of larger N by repeating the sheared state of this N 2 × 2 × 2 times
    /// (as often as needed: N must be this times a power of 8), instead of shearing a new
    /// packing: the same contact network per particle at a fraction of the preparation.
    pub tile_from: Option<usize>,
    /// Measure the time-step error after each N's rows (three more windows at PCG 1e-10).
    pub step_error: bool,
    /// Time every row under force control too (a `force` segment: the traction held along
    /// 90° at the state's own traction size), beside the same row under rate control.
    pub force_control: bool,
    /// The particles' order in memory while timed (`Given`: the prepared state is put back
    /// in the packing's order and never sorted, the layout before particle sorting).
    pub particle_order: crate::dem::simulation::ParticleOrder,
}

/// Put a prepared state's particles in the bench's order: for `Given`, back in the
/// packing's order (before tiling, so that the copies are in it too).
pub fn apply_particle_order(b: &DemBench, state: &mut ShearedState) {
    if b.particle_order == crate::dem::simulation::ParticleOrder::Given {
        state.sim.unsort_particles();
    }
}

/// A prepared sheared state as the cache keeps it.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct CachedState {
    eta12: f64,
    contacts: usize,
    pairs: usize,
    prepare_s: f64,
    state: crate::dem::simulation::SimulationState,
}

/// Milliseconds per step in each phase of [`crate::dem::simulation::StepTimings`].
#[derive(Debug, Clone, Copy, Default)]
pub struct Phases {
    pub neighbours: f64,
    pub assembly: f64,
    pub factorisation: f64,
    pub solve: f64,
    pub contacts: f64,
    pub stress: f64,
    /// The rest of the step (moving particles, velocities, bookkeeping).
    pub other: f64,
}

/// One row of `shearlab bench dem`.
#[derive(Debug, Clone)]
pub struct DemRow {
    pub n: usize,
    pub solver: crate::dem::resistance::LinearSolver,
    pub threads: usize,
    /// Timed under force control ([`DemBench::force_control`]) rather than rate control.
    pub force_control: bool,
    /// Steps in the timed window (the output step included).
    pub steps: u64,
    pub steps_per_strain: f64,
    /// Median, smallest and largest wall time per step over the repeats.
    pub ms_per_step: f64,
    pub ms_min: f64,
    pub ms_max: f64,
    /// Process CPU time per step of the median run (all threads).
    pub cpu_ms_per_step: f64,
    /// CPU milliseconds per step in each phase (median run).
    pub phases: Phases,
    pub iterations_per_solve: f64,
    /// Iterations per predictor and per corrector solve.
    pub iterations_split: (f64, f64),
    pub analyses: u64,
    pub reuses: u64,
    pub factor_nonzeros: usize,
    pub eta12: f64,
    pub contacts: usize,
    /// |η12 − η12(Cholesky)| / η12(Cholesky) at the end of the window, same start (runs
    /// are bitwise independent of the thread count, so one reference serves all).
    pub eta12_deviation: Option<f64>,
    pub load: String,
    /// Peak resident memory of the process over this row's runs (the prepared state, its
    /// copy being run and the solver's work space), if the system tells.
    pub peak_rss: Option<u64>,
}

/// The prepared sheared state of one N.
#[derive(Debug, Clone)]
pub struct ShearedState {
    pub n: usize,
    pub sim: crate::dem::simulation::Simulation,
    pub prepare_s: f64,
    pub eta12: f64,
    pub contacts: usize,
    pub pairs: usize,
    /// Read from [`DemBench::state_cache`] (then `prepare_s` is the time of the run that
    /// prepared it).
    pub cached: bool,
    /// Repeated 2 × 2 × 2 from the state of this N ([`tiled`]).
    pub tiled_from: Option<usize>,
}

/// The sheared state `s` repeated 2 × 2 × 2 times: a Lees–Edwards box of twice each side
/// whose shift is twice the original (the original's image above is displaced by its shift,
/// so the copy above is too), each pair repeated between the copies of its particles that
/// are its minimum image in the large box, contacts with their stretch, the warm start
/// repeated. The large box is a sheared state with the same structure per particle (and
/// the same stress, up to rounding); its cost per step is that of a sheared state of 8 N.
pub fn tiled(s: &ShearedState) -> Result<ShearedState, String> {
    use crate::dem::lees_edwards::LeesEdwardsBox;
    use crate::dem::resistance::Hydrodynamics;
    use crate::dem::simulation::{PAPER_CONTACTS, PairState, Simulation, SimulationState};
    use nalgebra::Vector3;
    let small = &s.sim;
    let n = small.radii.len();
    let (l, shift) = (small.cell.lengths, small.cell.shift);
    let mut big = LeesEdwardsBox::new(l * 2.0);
    big.shift = shift * 2.0;
    let offsets: Vec<Vector3<f64>> = (0..8usize)
        .map(|c| {
            let (a, b, d) = ((c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64);
            Vector3::new(a * l.x, b * l.y, d * l.z) + shift * b
        })
        .collect();
    let mut positions = Vec::with_capacity(8 * n);
    let mut radii = Vec::with_capacity(8 * n);
    for off in &offsets {
        for (x, a) in small.positions.iter().zip(&small.radii) {
            positions.push(big.wrap_position(&(x + off)).0);
            radii.push(*a);
        }
    }
    let state = small.state();
    let mut pairs: Vec<PairState> = Vec::with_capacity(8 * state.pairs.len());
    for c in 0..8 {
        for p in &state.pairs {
            let xi = positions[c * n + p.i];
            let (r, _) = small
                .cell
                .minimum_image(&(small.positions[p.j] - small.positions[p.i]));
            let miss =
                |copy: usize| (big.minimum_image(&(positions[copy * n + p.j] - xi)).0 - r).norm();
            let best = (0..8)
                .min_by(|&a, &b| miss(a).total_cmp(&miss(b)))
                .expect("eight copies");
            if miss(best) > 1e-9 * l.norm() {
                return Err(format!(
                    "tiling: pair ({}, {}) has no partner copy at its separation",
                    p.i, p.j
                ));
            }
            pairs.push(PairState {
                i: c * n + p.i,
                j: best * n + p.j,
                ..*p
            });
        }
    }
    let warm = state
        .warm
        .as_ref()
        .map(|w| (0..8).flat_map(|_| w.iter().copied()).collect());
    let warm_change = state
        .warm_change
        .as_ref()
        .map(|(dt, w)| (*dt, (0..8).flat_map(|_| w.iter().copied()).collect()));
    let tiled_state = SimulationState {
        particles: 8 * n,
        positions: positions.iter().map(|x| [x.x, x.y, x.z]).collect(),
        shift: [big.shift.x, big.shift.y, big.shift.z],
        pairs,
        warm,
        warm_change,
        // The large box's particles are in the small one's slot order, copy after copy.
        order: Vec::new(),
        ..state
    };
    let mut sim = Simulation::new(
        radii,
        positions,
        big,
        Hydrodynamics::default(),
        PAPER_CONTACTS,
        small.numerics(),
    )
    .map_err(|e| e.to_string())?;
    sim.restore(&tiled_state)?;
    Ok(ShearedState {
        n: 8 * n,
        sim,
        prepare_s: s.prepare_s,
        eta12: s.eta12,
        contacts: 8 * s.contacts,
        pairs: 8 * s.pairs,
        cached: s.cached,
        tiled_from: Some(s.tiled_from.unwrap_or(n)),
    })
}

/// Reset the process's peak resident set size (Linux: `/proc/self/clear_refs`, value 5), so
/// that [`peak_rss_bytes`] measures from here; false where that is not possible (the peak is
/// then the process's since its start).
pub fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// The process's peak resident set size in bytes (Linux `VmHWM`), if known.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// The 1-, 5- and 15-minute load averages of the machine (Linux), for the record.
pub fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

/// Shear a seeded packing to the bench's preshear strain (untimed).
pub fn sheared_state(b: &DemBench, n: usize) -> Result<ShearedState, String> {
    use crate::dem::packing::generate;
    use crate::dem::resistance::{Hydrodynamics, LinearSolver};
    use crate::dem::simulation::{Numerics, PAPER_CONTACTS, Simulation};
    let t = Instant::now();
    let cache_file = b.state_cache.as_ref().map(|dir| {
        dir.join(format!(
            "dem-bench-n{n}-phi{}-seed{}-preshear{}-disp{:e}.json",
            b.phi, b.seed, b.preshear, b.preshear_disp_max
        ))
    });
    let p = generate(n, 1.4, b.phi, b.seed).map_err(|e| e.to_string())?;
    let mut sim = Simulation::new(
        p.radii,
        p.positions,
        p.cell,
        Hydrodynamics::default(),
        PAPER_CONTACTS,
        Numerics {
            disp_max: b.preshear_disp_max,
            solver: LinearSolver::PCG,
            ..Numerics::default()
        },
    )
    .map_err(|e| e.to_string())?;
    if let Some(file) = cache_file.as_ref().filter(|f| f.exists()) {
        let text = std::fs::read_to_string(file).map_err(|e| format!("{}: {e}", file.display()))?;
        let cached: CachedState =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", file.display()))?;
        sim.restore(&cached.state)
            .map_err(|e| format!("{}: {e}", file.display()))?;
        return Ok(ShearedState {
            n,
            pairs: cached.pairs,
            sim,
            prepare_s: cached.prepare_s,
            eta12: cached.eta12,
            contacts: cached.contacts,
            cached: true,
            tiled_from: None,
        });
    }
    let o = sim.advance_to(b.preshear).map_err(|e| e.to_string())?;
    let state = ShearedState {
        n,
        pairs: o.lubricated_pairs + o.contacts,
        sim,
        prepare_s: t.elapsed().as_secs_f64(),
        eta12: o.eta12,
        contacts: o.contacts,
        cached: false,
        tiled_from: None,
    };
    if let Some(file) = &cache_file {
        let cached = CachedState {
            eta12: state.eta12,
            contacts: state.contacts,
            pairs: state.pairs,
            prepare_s: state.prepare_s,
            state: state.sim.state(),
        };
        let text = serde_json::to_string(&cached).map_err(|e| e.to_string())?;
        std::fs::write(file, text).map_err(|e| format!("{}: {e}", file.display()))?;
    }
    Ok(state)
}

/// Time every solver × thread count on one sheared state, `repeat` times each from the
/// same start (so every repeat does the same work; the median is reported).
pub fn dem_rows(
    b: &DemBench,
    state: &ShearedState,
    on_row: &mut dyn FnMut(&DemRow),
) -> Result<Vec<DemRow>, String> {
    use crate::dem::resistance::LinearSolver;
    use crate::dem::simulation::Numerics;
    let mut rows: Vec<DemRow> = Vec::new();
    let controls: &[bool] = if b.force_control {
        &[false, true]
    } else {
        &[false]
    };
    for &solver in &b.solvers {
        for (&threads, &force_control) in b
            .threads
            .iter()
            .flat_map(|t| controls.iter().map(move |c| (t, c)))
        {
            // faer's factorisation runs sequentially (deterministic): more threads would
            // only share the assembly, so Cholesky is timed on one thread.
            if solver == LinearSolver::Cholesky && threads > 1 {
                continue;
            }
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .map_err(|e| e.to_string())?;
            let mut runs = Vec::new();
            let peak_reset = reset_peak_rss();
            for _ in 0..b.repeat.max(1) {
                let mut sim = state.sim.clone();
                sim.set_numerics(Numerics {
                    disp_max: 1e-3,
                    solver,
                    particle_order: b.particle_order,
                    ..sim.numerics()
                });
                let start = sim.strain;
                if force_control {
                    let o = sim.clone().advance_to(start).map_err(|e| e.to_string())?;
                    let size = (o.stress[(0, 1)].powi(2) + o.stress[(2, 1)].powi(2)).sqrt();
                    sim.set_control(crate::dem::simulation::FlowControl::Force {
                        direction_deg: 90.0,
                        magnitude: size,
                    });
                }
                let run = pool.install(|| -> Result<_, String> {
                    sim.advance_to(start + b.settle)
                        .map_err(|e| e.to_string())?;
                    sim.reset_timings();
                    let cpu = cpu_time::ProcessTime::now();
                    let t = Instant::now();
                    let o = sim
                        .advance_to(start + b.settle + b.window)
                        .map_err(|e| e.to_string())?;
                    Ok((t.elapsed(), cpu.elapsed(), o))
                })?;
                runs.push((run, sim.timings, sim.factor_nonzeros()));
            }
            runs.sort_by_key(|a| a.0.0);
            let per_step =
                |d: std::time::Duration, steps: u64| d.as_secs_f64() * 1e3 / steps.max(1) as f64;
            let ((wall, cpu, o), tm, nnz) = &runs[runs.len() / 2];
            let steps = tm.steps;
            let known =
                tm.neighbours + tm.assembly + tm.factorisation + tm.solve + tm.contacts + tm.stress;
            let phases = Phases {
                neighbours: per_step(tm.neighbours, steps),
                assembly: per_step(tm.assembly, steps),
                factorisation: per_step(tm.factorisation, steps),
                solve: per_step(tm.solve, steps),
                contacts: per_step(tm.contacts, steps),
                stress: per_step(tm.stress, steps),
                other: per_step(tm.total.saturating_sub(known), steps),
            };
            let reference = rows
                .iter()
                .find(|r| r.solver == LinearSolver::Cholesky && r.force_control == force_control)
                .map(|r| r.eta12);
            rows.push(DemRow {
                n: state.n,
                solver,
                threads,
                force_control,
                steps,
                steps_per_strain: steps as f64 / b.window,
                ms_per_step: per_step(*wall, steps),
                ms_min: per_step(runs[0].0.0, steps),
                ms_max: per_step(runs[runs.len() - 1].0.0, steps),
                cpu_ms_per_step: per_step(*cpu, steps),
                phases,
                iterations_per_solve: tm.solver.iterations as f64 / tm.solver.solves.max(1) as f64,
                iterations_split: (
                    tm.solver.predictor.1 as f64 / tm.solver.predictor.0.max(1) as f64,
                    tm.solver.corrector.1 as f64 / tm.solver.corrector.0.max(1) as f64,
                ),
                analyses: tm.solver.analyses,
                reuses: tm.solver.reuses,
                factor_nonzeros: *nnz,
                eta12: o.eta12,
                contacts: o.contacts,
                eta12_deviation: reference.map(|e| (o.eta12 - e).abs() / e.abs()),
                load: load_average(),
                peak_rss: peak_rss_bytes().filter(|_| peak_reset),
            });
            on_row(rows.last().expect("pushed above"));
        }
    }
    Ok(rows)
}

/// η12 at the end of the window from the sheared state with PCG at 1e-10 (Cholesky to
/// ~1e-12) and `disp_max`, on one thread.
fn eta12_at_step(b: &DemBench, state: &ShearedState, disp_max: f64) -> Result<f64, String> {
    use crate::dem::resistance::LinearSolver;
    use crate::dem::simulation::Numerics;
    let mut sim = state.sim.clone();
    sim.set_numerics(Numerics {
        disp_max,
        solver: LinearSolver::Pcg {
            rel_tol: Some(1e-10),
            preconditioner: Default::default(),
        },
        ..sim.numerics()
    });
    let end = sim.strain + b.settle + b.window;
    sim.advance_to(end - b.window).map_err(|e| e.to_string())?;
    Ok(sim.advance_to(end).map_err(|e| e.to_string())?.eta12)
}

/// The time-step error the solver's error is compared with: |η12(disp_max 5e-4) −
/// η12(1e-3)| / η12 at the end of the same window from the same state.
pub fn time_step_error(b: &DemBench, state: &ShearedState) -> Result<f64, String> {
    let coarse = eta12_at_step(b, state, 1e-3)?;
    let fine = eta12_at_step(b, state, 5e-4)?;
    Ok((coarse - fine).abs() / fine.abs())
}

fn solver_name(s: &crate::dem::resistance::LinearSolver) -> String {
    use crate::dem::resistance::{LinearSolver, Preconditioner};
    match s {
        LinearSolver::Cholesky => "Cholesky".into(),
        LinearSolver::Pcg {
            rel_tol,
            preconditioner,
        } => {
            // The bench's rows run at max_displacement 1e-3.
            let tol = rel_tol.map_or(
                format!(
                    "{:.0e} (step rule)",
                    crate::dem::resistance::step_tolerance(1e-3)
                ),
                |t| format!("{t:.0e}"),
            );
            match preconditioner {
                Preconditioner::BlockJacobi => format!("PCG {tol}"),
                Preconditioner::Ssor { omega } => format!("SSOR({omega}) PCG {tol}"),
                Preconditioner::DomainSsor { omega, domains } => {
                    format!("SSOR({omega}) in {domains} domains PCG {tol}")
                }
            }
        }
    }
}

/// A row's solver column: the solver, and the control when it is force control.
fn row_solver(r: &DemRow) -> String {
    if r.force_control {
        format!("{}, force control", solver_name(&r.solver))
    } else {
        solver_name(&r.solver)
    }
}

/// The state line printed before each N's rows.
pub fn format_state(s: &ShearedState) -> String {
    format!(
        "N = {}: sheared state at strain {:.3}{} prepared in {:.1} s{}: eta12 = {:.2}, {} pairs, {} contacts ({:.2} per particle); load {}\n",
        s.n,
        s.sim.strain,
        s.tiled_from.map_or(String::new(), |n0| format!(
            ", the N = {n0} state repeated 2 x 2 x 2 per factor 8 (its eta12, its counts x 8),"
        )),
        s.prepare_s,
        if s.cached {
            " (read from the state cache)"
        } else {
            ""
        },
        s.eta12,
        s.pairs,
        s.contacts,
        2.0 * s.contacts as f64 / s.n as f64,
        load_average()
    )
}

/// Header of the DEM table.
pub fn dem_table_header() -> String {
    "| N | solver | threads | steps/strain | wall ms/step median (min–max) | CPU ms/step | wall s per strain | CPU s per strain | neighbours | assembly | factorisation | solve | contacts | stress | other | iter./solve (predictor/corrector) | analyses/reuses | factor nnz | η12 end | Δη12 vs Cholesky | peak RSS MB | load |\n\
     |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
        .to_string()
}

/// One row of the DEM table (phases in ms per step).
pub fn format_dem_row(r: &DemRow) -> String {
    let p = &r.phases;
    format!(
        "| {} | {} | {} | {:.0} | {:.1} ({:.1}–{:.1}) | {:.1} | {:.0} | {:.0} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {} | {} | {:.3} | {} | {} | {} |\n",
        r.n,
        row_solver(r),
        r.threads,
        r.steps_per_strain,
        r.ms_per_step,
        r.ms_min,
        r.ms_max,
        r.cpu_ms_per_step,
        r.ms_per_step * r.steps_per_strain / 1e3,
        r.cpu_ms_per_step * r.steps_per_strain / 1e3,
        p.neighbours,
        p.assembly,
        p.factorisation,
        p.solve,
        p.contacts,
        p.stress,
        p.other,
        if r.iterations_per_solve > 0.0 {
            format!(
                "{:.1} ({:.1}/{:.1})",
                r.iterations_per_solve, r.iterations_split.0, r.iterations_split.1
            )
        } else {
            "—".into()
        },
        if r.analyses + r.reuses > 0 {
            format!("{}/{}", r.analyses, r.reuses)
        } else {
            "—".into()
        },
        if r.factor_nonzeros > 0 {
            r.factor_nonzeros.to_string()
        } else {
            "—".into()
        },
        r.eta12,
        match (r.eta12_deviation, r.solver) {
            (Some(d), _) => format!("{d:.1e}"),
            (None, crate::dem::resistance::LinearSolver::Cholesky) => "(reference)".into(),
            // No Cholesky row in this run (`--solvers` without it): nothing to compare.
            (None, _) => "—".into(),
        },
        r.peak_rss
            .map_or("?".to_string(), |b| format!("{:.1}", b as f64 / 1e6)),
        r.load,
    )
}

/// Least-squares exponents b of ms per step ≈ c N^b (wall and CPU), per solver and
/// thread count.
pub fn format_exponents(rows: &[DemRow]) -> String {
    let mut s = String::from(
        "| solver | threads | N fitted | cost exponent, wall (fit over N) | cost exponent, CPU | memory exponent (peak RSS) |\n|---|---|---|---|---|---|\n",
    );
    let mut keys: Vec<(String, usize)> = Vec::new();
    for r in rows {
        let k = (row_solver(r), r.threads);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for (name, threads) in keys {
        let selected: Vec<&DemRow> = rows
            .iter()
            .filter(|r| row_solver(r) == name && r.threads == threads)
            .collect();
        if selected.len() < 2 {
            continue;
        }
        let fit = |y: &dyn Fn(&DemRow) -> f64| {
            let pts: Vec<(f64, f64)> = selected
                .iter()
                .map(|r| ((r.n as f64).ln(), y(r).ln()))
                .collect();
            let m = pts.len() as f64;
            let (sx, sy) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
            let (mx, my) = (sx / m, sy / m);
            let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
            let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
            sxy / sxx
        };
        let memory = if selected.iter().all(|r| r.peak_rss.is_some()) {
            format!("{:.2}", fit(&|r| r.peak_rss.unwrap_or(1) as f64))
        } else {
            "?".into()
        };
        let ns: Vec<String> = selected.iter().map(|r| r.n.to_string()).collect();
        s.push_str(&format!(
            "| {name} | {threads} | {} | {:.2} | {:.2} | {memory} |\n",
            ns.join(", "),
            fit(&|r| r.ms_per_step),
            fit(&|r| r.cpu_ms_per_step)
        ));
    }
    s
}

/// One row of the fit table printed beside the GW table.
#[derive(Debug, Clone)]
pub struct FitRow {
    pub freed: String,
    /// `local` (from the start) or `global` (the default design of starts).
    pub search: &'static str,
    /// Data values fitted.
    pub values: usize,
    /// Median wall time of the whole fit (minimisation, errors, series), seconds.
    pub wall_s: f64,
    pub iterations: usize,
    pub evaluations: u64,
    pub solves: u64,
    pub chi2_dof: f64,
}

/// xorshift64* and Box–Muller: the benchmark's seeded noise.
fn normals(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    let mut uniform = move || {
        s ^= s >> 12;
        s ^= s << 25;
        s ^= s >> 27;
        ((s.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    move || {
        let (u, v) = (uniform(), uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// A synthetic fit target's `fit.data.angles`: the GW model at φ = 0.5 with the paper's
/// parameters at `thetas`, `points` strains evenly to 2 each, noise 0.3 % of η12_SS (seed 1).
fn synthetic_angles(points: usize, thetas: &[f64]) -> Result<Vec<serde_json::Value>, EngineError> {
    let strains: Vec<f64> = (1..=points)
        .map(|k| 2.0 * k as f64 / points as f64)
        .collect();
    let spec = serde_json::json!({"kind": "gw", "phi": 0.5,
        "protocol": {"theta_deg": thetas, "strain": 2.0}, "output": {"strains": strains}});
    let truth = engine::run(
        &job::from_value(spec).expect("the benchmark target is valid"),
        &mut NullSink,
    )?;
    let ss = truth.eta12_ss.unwrap_or(1.0);
    let sigma = 0.003 * ss;
    let mut noise = normals(1);
    Ok(truth
        .angles
        .iter()
        .map(|a| {
            let n = a.points.len();
            serde_json::json!({"theta_deg": a.theta_deg, "eta12_ss": ss,
                "strain": a.points.iter().map(|p| p.strain).collect::<Vec<_>>(),
                "eta12": a.points.iter().map(|p| p.eta12 + sigma * noise()).collect::<Vec<_>>(),
                "eta32": a.points.iter().map(|p| p.eta32 + sigma * noise()).collect::<Vec<_>>(),
                "eta12_err": vec![sigma; n], "eta32_err": vec![sigma; n]})
        })
        .collect())
}

/// One row of `shearlab bench fit`: a global fit on a thread count.
#[derive(Debug, Clone)]
pub struct SearchRow {
    pub freed: String,
    pub starts: u32,
    pub threads: usize,
    pub values: usize,
    /// Median wall and CPU (the process's) seconds of one whole fit (search, errors,
    /// profiles, series).
    pub wall_s: f64,
    pub cpu_s: f64,
    pub evaluations: u64,
    pub chi2_dof: f64,
}

/// `shearlab bench fit`: global fits (the default design of starts, or `starts`) of two
/// (β, α0) and four (β, α0, χ0, φ_J) parameters to θ = 90° and 180° × `points` strains of
/// the synthetic target, from the issue-31 start, on one thread and on `threads`.
pub fn fit_search(
    points: usize,
    repeats: usize,
    starts: Option<u32>,
    threads: &[usize],
) -> Result<Vec<SearchRow>, EngineError> {
    let angles = synthetic_angles(points, &[90.0, 180.0])?;
    let sets = [
        serde_json::json!({"beta": {"start": 3, "min": 0.5, "max": 50},
                           "alpha0": {"start": 2, "min": 0.5, "max": 20}}),
        serde_json::json!({"beta": {"start": 3, "min": 0.5, "max": 50},
                           "alpha0": {"start": 2, "min": 0.5, "max": 20},
                           "chi0": {"start": 4, "min": 0.1, "max": 20},
                           "phi_j": {"start": 0.6, "min": 0.56, "max": 0.7}}),
    ];
    let mut rows = Vec::new();
    for parameters in sets {
        let freed = parameters
            .as_object()
            .map(|m| m.keys().cloned().collect::<Vec<_>>().join(", "))
            .unwrap_or_default();
        let mut fit = serde_json::json!({"target": "benchmark", "parameters": parameters,
            "data": {"source": "experiment", "angles": angles}});
        if let Some(n) = starts {
            fit["starts"] = serde_json::json!(n);
        }
        let spec = serde_json::json!({"kind": "fit", "phi": 0.5,
            "protocol": {"theta_deg": [90.0, 180.0], "strain": 2.0}, "fit": fit});
        let job = job::from_value(spec).expect("the benchmark fit is valid");
        for &t in threads {
            let Ok(pool) = rayon::ThreadPoolBuilder::new().num_threads(t).build() else {
                continue;
            };
            let mut times = Vec::new();
            let mut last = None;
            pool.install(|| -> Result<(), EngineError> {
                for _ in 0..repeats.max(1) {
                    let report = engine::run(&job, &mut NullSink)?;
                    times.push((report.timing.wall_s, report.timing.cpu_s));
                    last = Some(report);
                }
                Ok(())
            })?;
            let Some(fit) = last.as_ref().and_then(|r| r.accuracy.fit()) else {
                continue;
            };
            let median = |k: usize| {
                let mut v: Vec<f64> = times
                    .iter()
                    .map(|x| if k == 0 { x.0 } else { x.1 })
                    .collect();
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            rows.push(SearchRow {
                freed: freed.clone(),
                starts: fit.search.starts,
                threads: t,
                values: fit.values,
                wall_s: median(0),
                cpu_s: median(1),
                evaluations: fit.evaluations,
                chi2_dof: fit.chi2_dof,
            });
        }
    }
    Ok(rows)
}

/// The `bench fit` table as Markdown.
pub fn format_search_table(rows: &[SearchRow]) -> String {
    let mut s = String::from(
        "| parameters freed | starts | threads | values fitted | wall per fit (median) | CPU per fit | evaluations | χ²/dof |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.3} s | {:.3} s | {} | {:.3} |\n",
            r.freed, r.starts, r.threads, r.values, r.wall_s, r.cpu_s, r.evaluations, r.chi2_dof
        ));
    }
    s
}

/// The benchmark fits: a synthetic target (φ = 0.5, paper parameters, θ = 60°…180° by 30°,
/// 200 strains to 2 each, noise 0.3 % of η12_SS, seed 1), fitted from β = 4, χ0 = 4,
/// α0 = 3 with 1, 2 and 3 parameters freed by a local search, and a global search of two
/// (β, α0) on θ = 90° and 180° only (2 × 200 points, the issue-31 case's shape).
pub fn fits(repeats: usize) -> Result<Vec<FitRow>, EngineError> {
    let angles = synthetic_angles(200, &[60.0, 90.0, 120.0, 150.0, 180.0])?;
    let two: Vec<serde_json::Value> = angles
        .iter()
        .filter(|a| a["theta_deg"] == 90.0 || a["theta_deg"] == 180.0)
        .cloned()
        .collect();
    let sets = [
        (
            serde_json::json!({"beta": {"start": 4, "min": 0.5, "max": 40}}),
            "local",
            &angles,
        ),
        (
            serde_json::json!({"beta": {"start": 4, "min": 0.5, "max": 40},
                           "chi0": {"start": 4, "min": 0.1, "max": 20}}),
            "local",
            &angles,
        ),
        (
            serde_json::json!({"beta": {"start": 4, "min": 0.5, "max": 40},
                           "chi0": {"start": 4, "min": 0.1, "max": 20},
                           "alpha0": {"start": 3, "min": 0.1, "max": 20}}),
            "local",
            &angles,
        ),
        (
            serde_json::json!({"beta": {"start": 3, "min": 0.5, "max": 50},
                           "alpha0": {"start": 2, "min": 0.5, "max": 20}}),
            "global",
            &two,
        ),
    ];
    let mut rows = Vec::new();
    for (parameters, search, angles) in sets {
        let data = serde_json::json!({"source": "experiment", "angles": angles});
        let thetas: Vec<f64> = angles
            .iter()
            .filter_map(|a| a["theta_deg"].as_f64())
            .collect();
        let freed = parameters
            .as_object()
            .map(|m| m.keys().cloned().collect::<Vec<_>>().join(", "))
            .unwrap_or_default();
        let spec = serde_json::json!({"kind": "fit", "phi": 0.5,
            "protocol": {"theta_deg": thetas, "strain": 2.0},
            "fit": {"target": "benchmark", "parameters": parameters, "data": data,
                    "search": search}});
        let job = job::from_value(spec).expect("the benchmark fit is valid");
        let (report, wall_s) = timed(&job, repeats)?;
        let Some(fit) = report.accuracy.fit() else {
            continue;
        };
        rows.push(FitRow {
            freed,
            search,
            values: fit.values,
            wall_s,
            iterations: fit.iterations.len().saturating_sub(1),
            evaluations: fit.evaluations,
            solves: fit.solves,
            chi2_dof: fit.chi2_dof,
        });
    }
    Ok(rows)
}

/// The fit table as Markdown (printed by `shearlab bench gw` after the GW table).
pub fn format_fit_table(rows: &[FitRow]) -> String {
    let mut s = String::from(
        "| parameters freed | search | values fitted | wall time per fit (median) | iterations | evaluations | GW solves | χ²/dof |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {:.1} ms | {} | {} | {} | {:.3} |\n",
            r.freed,
            r.search,
            r.values,
            r.wall_s * 1e3,
            r.iterations,
            r.evaluations,
            r.solves,
            r.chi2_dof
        ));
    }
    s
}

/// What `shearlab bench cost` runs: whole DEM jobs, estimated then measured
/// (docs/benchmarks.md, "Cost estimate").
#[derive(Debug, Clone)]
pub struct CostBench {
    pub ns: Vec<usize>,
    pub phi: f64,
    pub preshear: f64,
    pub theta_deg: Vec<f64>,
    pub strain: f64,
    pub replicas: u32,
    pub seed: u64,
}

impl CostBench {
    /// The job of one N.
    pub fn spec(&self, n: usize) -> Result<Job, String> {
        job::from_value(serde_json::json!({"kind": "dem", "phi": self.phi,
            "label": format!("bench cost N = {n}"),
            "protocol": {"preshear": {"strain": self.preshear}, "theta_deg": self.theta_deg,
                         "strain": self.strain},
            "dem": {"n": n, "seed": self.seed, "replicas": self.replicas}}))
        .map_err(|e| e.to_string())
    }
}

/// One job of `shearlab bench cost`: the estimate made before it ran, and what it took.
#[derive(Debug, Clone)]
pub struct CostRow {
    pub n: usize,
    pub tracks: usize,
    pub estimated_steps: f64,
    pub steps: u64,
    pub estimated_cpu_s: f64,
    pub cpu_s: f64,
    pub estimated_wall_s: f64,
    pub wall_s: f64,
    pub cores: usize,
    pub load: String,
}

impl CostRow {
    /// Estimated over measured CPU time: the figure the factor-2 check is on.
    pub fn cpu_ratio(&self) -> f64 {
        self.estimated_cpu_s / self.cpu_s
    }

    pub fn steps_ratio(&self) -> f64 {
        self.estimated_steps / self.steps.max(1) as f64
    }

    pub fn wall_ratio(&self) -> f64 {
        self.estimated_wall_s / self.wall_s
    }
}

/// Run each N's job once (no warm-up: a job runs once in service too), after estimating it
/// with this machine's cores.
pub fn cost_rows(b: &CostBench, on_row: &mut dyn FnMut(&CostRow)) -> Result<Vec<CostRow>, String> {
    use crate::job::cost;
    let machine = cost::Machine::here();
    let mut rows = Vec::new();
    for &n in &b.ns {
        let spec = b.spec(n)?;
        let e = cost::estimate(
            spec.plan(),
            None,
            &machine,
            &cost::Reuse::of_plan(spec.plan()),
        );
        let report = engine::run(&spec, &mut NullSink).map_err(|e| e.to_string())?;
        let steps = match &report.accuracy {
            engine::Accuracy::Dem(a) => a.steps,
            _ => 0,
        };
        rows.push(CostRow {
            n,
            tracks: e.expected.tracks,
            estimated_steps: e.expected.steps,
            steps,
            estimated_cpu_s: e.expected.cpu_hours * 3600.0,
            cpu_s: report.timing.cpu_s,
            estimated_wall_s: e.expected.wall_s,
            wall_s: report.timing.wall_s,
            cores: machine.cores,
            load: load_average(),
        });
        on_row(rows.last().expect("pushed above"));
    }
    Ok(rows)
}

/// Header of the cost table.
pub fn cost_table_header() -> String {
    "| N | tracks | steps est. | steps | ratio | CPU s est. | CPU s | ratio | wall s est. | wall s | ratio | cores | load |\n\
     |---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
        .to_string()
}

/// One row of the cost table.
pub fn format_cost_row(r: &CostRow) -> String {
    format!(
        "| {} | {} | {:.0} | {} | {:.2} | {:.1} | {:.1} | {:.2} | {:.1} | {:.1} | {:.2} | {} | {} |\n",
        r.n,
        r.tracks,
        r.estimated_steps,
        r.steps,
        r.steps_ratio(),
        r.estimated_cpu_s,
        r.cpu_s,
        r.cpu_ratio(),
        r.estimated_wall_s,
        r.wall_s,
        r.wall_ratio(),
        r.cores,
        r.load
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::resistance::LinearSolver;
    use crate::dem::simulation::Numerics;

    #[test]
    fn a_tiled_sheared_state_has_the_stress_and_structure_of_the_original() {
        // A periodic repeat of a periodic state is the same suspension: the solve of the
        // large box is the repeated solve of the small one, so the stress (per volume) is the
        // same and every pair and contact is there eight times.
        let b = DemBench {
            ns: vec![],
            phi: 0.5,
            preshear: 0.05,
            preshear_disp_max: 5e-3,
            settle: 0.0,
            window: 0.0,
            repeat: 1,
            solvers: vec![],
            threads: vec![],
            seed: 3,
            state_cache: None,
            tile_from: None,
            step_error: false,
            force_control: false,
            particle_order: crate::dem::simulation::ParticleOrder::Given,
        };
        let small = sheared_state(&b, 120).unwrap();
        let big = tiled(&small).unwrap();
        assert_eq!(big.sim.radii.len(), 960);
        let strain = small.sim.strain;
        let observe = |s: &ShearedState| {
            let mut sim = s.sim.clone();
            sim.set_numerics(Numerics {
                solver: LinearSolver::Cholesky,
                ..sim.numerics()
            });
            sim.advance_to(strain).unwrap()
        };
        let (o1, o8) = (observe(&small), observe(&big));
        assert!(o1.contacts > 0);
        assert_eq!(o8.contacts, 8 * o1.contacts);
        assert_eq!(o8.lubricated_pairs, 8 * o1.lubricated_pairs);
        for (a, b) in [
            (o1.eta12, o8.eta12),
            (o1.eta12_c, o8.eta12_c),
            (o1.eta32, o8.eta32),
        ] {
            assert!((a - b).abs() <= 1e-8 * o1.eta12.abs(), "{a} vs {b}");
        }
    }
}
