//! Speed-versus-error benchmarks (`shearlab bench gw`): the exact GW propagator against the
//! adaptive integrator at several tolerances, on the same 37-angle × 1000-strain sweep.

use std::time::Instant;

use crate::engine::{self, EngineError, NullSink, Report};
use crate::job::{self, GwMethod, JobSpec};

/// The benchmark sweep: φ = 0.55, θ = −180°, −170°, …, 180° (37 angles), steady preshear,
/// 1000 linearly spaced strains up to 10 (plus γ = 0⁺), paper parameters.
pub fn gw_sweep_spec(method: GwMethod, tolerance: f64) -> JobSpec {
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

fn timed(spec: &JobSpec, repeats: usize) -> Result<(Report, f64), EngineError> {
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

/// The table as Markdown, as printed by `shearlab bench gw` and copied into README.md.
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

/// One row of `shearlab bench dem`.
#[derive(Debug, Clone)]
pub struct DemRow {
    pub n: usize,
    pub steps: u64,
    pub ms_per_step: f64,
    pub eta12: f64,
    pub contacts: usize,
}

/// Time the DEM step on fresh packings: shear to `warmup` strain, then time `window` more.
pub fn dem(ns: &[usize], phi: f64, warmup: f64, window: f64) -> Result<Vec<DemRow>, String> {
    use crate::dem::packing::generate;
    use crate::dem::resistance::Hydrodynamics;
    use crate::dem::simulation::{Numerics, PAPER_CONTACTS, Simulation};
    let mut rows = Vec::new();
    for &n in ns {
        let p = generate(n, 1.4, phi, 1).map_err(|e| e.to_string())?;
        let mut sim = Simulation::new(
            p.radii,
            p.positions,
            p.cell,
            Hydrodynamics::default(),
            PAPER_CONTACTS,
            Numerics::default(),
        )
        .map_err(|e| e.to_string())?;
        sim.advance_to(warmup).map_err(|e| e.to_string())?;
        let (s0, t) = (sim.steps, Instant::now());
        let o = sim.advance_to(warmup + window).map_err(|e| e.to_string())?;
        let steps = sim.steps - s0;
        rows.push(DemRow {
            n,
            steps,
            ms_per_step: t.elapsed().as_secs_f64() * 1e3 / steps.max(1) as f64,
            eta12: o.eta12,
            contacts: o.contacts,
        });
    }
    Ok(rows)
}

/// The DEM table, with the cost exponent between consecutive sizes.
pub fn format_dem_table(rows: &[DemRow]) -> String {
    let mut s = String::from(
        "| N | steps timed | ms per step | cost exponent vs previous N | η12 at end | contacts |\n|---|---|---|---|---|---|\n",
    );
    for (k, r) in rows.iter().enumerate() {
        let exponent = if k == 0 {
            "—".to_string()
        } else {
            let prev = &rows[k - 1];
            format!(
                "{:.2}",
                (r.ms_per_step / prev.ms_per_step).ln() / (r.n as f64 / prev.n as f64).ln()
            )
        };
        s.push_str(&format!(
            "| {} | {} | {:.1} | {exponent} | {:.2} | {} |\n",
            r.n, r.steps, r.ms_per_step, r.eta12, r.contacts
        ));
    }
    s
}
