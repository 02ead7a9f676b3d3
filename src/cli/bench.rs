//! `shearlab bench`: speed against accuracy of the GW model and of the DEM step.

use std::io::{self, Write};
use std::process::ExitCode;

use shearlab::bench;
use shearlab::dem::resistance::{LinearSolver, Preconditioner};

use super::EXIT_FAILURE;

/// The solver and thread lists of `bench dem`.
pub fn parse_dem_bench(
    solvers: &[String],
    threads: &[String],
) -> Result<(Vec<LinearSolver>, Vec<usize>), String> {
    let solvers = solvers
        .iter()
        .map(|s| match s.split_once(':') {
            None if s == "cholesky" => Ok(LinearSolver::Cholesky),
            None if s == "default" => Ok(LinearSolver::PCG),
            Some(("pcg", tol)) => match tol.parse::<f64>() {
                Ok(t) if t > 0.0 && t < 1.0 => Ok(LinearSolver::Pcg {
                    rel_tol: Some(t),
                    preconditioner: Preconditioner::BlockJacobi,
                }),
                _ => Err(format!(
                    "--solvers: {s}: the tolerance must be a number in (0, 1)"
                )),
            },
            Some(("ssor", rest)) => {
                let (tol, omega) = rest.split_once(':').unwrap_or((rest, "1"));
                match (tol.parse::<f64>(), omega.parse::<f64>()) {
                    (Ok(t), Ok(w)) if t > 0.0 && t < 1.0 && w > 0.0 && w < 2.0 => {
                        Ok(LinearSolver::Pcg {
                            rel_tol: Some(t),
                            preconditioner: Preconditioner::Ssor { omega: w },
                        })
                    }
                    _ => Err(format!(
                        "--solvers: {s}: expected ssor:RTOL or ssor:RTOL:OMEGA, RTOL in (0, 1), OMEGA in (0, 2)"
                    )),
                }
            }
            Some(("domains", k)) => match k.parse::<usize>() {
                Ok(k) if (2..=64).contains(&k) => Ok(LinearSolver::Pcg {
                    rel_tol: None,
                    preconditioner: Preconditioner::DomainSsor {
                        omega: 1.0,
                        domains: k,
                    },
                }),
                _ => Err(format!(
                    "--solvers: {s}: expected domains:K, K the number of domains, 2 to 64"
                )),
            },
            _ => Err(format!(
                "--solvers: {s}: expected cholesky, default, pcg:RTOL, ssor:RTOL[:OMEGA] or domains:K"
            )),
        })
        .collect::<Result<Vec<_>, _>>()?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut counts = Vec::new();
    for t in threads {
        let count = match t.as_str() {
            "all" => cores,
            other => match other.parse::<usize>() {
                Ok(k) if k > 0 => k,
                _ => return Err(format!("--threads: {t}: expected a positive count or all")),
            },
        };
        if !counts.contains(&count) {
            counts.push(count);
        }
    }
    Ok((solvers, counts))
}

pub fn bench_dem(c: &bench::DemBench) -> Result<(), String> {
    println!(
        "DEM step cost: phi = {}, mu = 0.5, kn = 1e4, kt = 5e3, max_displacement = 1e-3, seed {}; each N sheared {} strain at max_displacement {:e} first (untimed), then per solver and thread count: {} strain settled, {} strain timed (its steps plus the output step at its end), median of {} from the same state (Cholesky on 1 thread only: its factorisation is sequential); particles {}; wall and process CPU time, phases in CPU ms per step",
        c.phi,
        c.seed,
        c.preshear,
        c.preshear_disp_max,
        c.settle,
        c.window,
        c.repeat,
        match c.particle_order {
            shearlab::dem::simulation::ParticleOrder::Given =>
                "in the packing's order, never sorted",
            shearlab::dem::simulation::ParticleOrder::SpaceFilling { .. } =>
                "in Morton order, sorted every 0.25 strain",
        }
    );
    let mut all = Vec::new();
    for &n in &c.ns {
        let state = match c.tile_from {
            Some(n0) if n > n0 => {
                let mut size = n0;
                while size < n {
                    size *= 8;
                }
                if size != n {
                    return Err(format!(
                        "--tile-from {n0}: N = {n} is not {n0} times a power of 8"
                    ));
                }
                let mut state = bench::sheared_state(c, n0)?;
                bench::apply_particle_order(c, &mut state);
                while state.n < n {
                    state = bench::tiled(&state)?;
                }
                state
            }
            _ => {
                let mut state = bench::sheared_state(c, n)?;
                bench::apply_particle_order(c, &mut state);
                state
            }
        };
        print!(
            "\n{}\n{}",
            bench::format_state(&state),
            bench::dem_table_header()
        );
        let rows = bench::dem_rows(c, &state, &mut |r| {
            print!("{}", bench::format_dem_row(r));
            io::stdout().flush().ok();
        })?;
        if c.step_error {
            println!(
                "time-step error over the window (|eta12(max_displacement 5e-4) - eta12(1e-3)| / eta12, PCG 1e-10, 1 thread): {:.1e}",
                bench::time_step_error(c, &state)?
            );
        }
        all.extend(rows);
        // The fit so far after every N (the largest N take longest: a run stopped early
        // still leaves the exponents over the N it finished).
        if c.ns.len() > 1 && all.iter().any(|r| r.n != all[0].n) {
            println!(
                "\ngrowth with N so far (ms per step ~ N^b, peak RSS ~ N^b):\n{}",
                bench::format_exponents(&all)
            );
        }
    }
    Ok(())
}

/// `shearlab bench fit`.
pub fn bench_fit(points: usize, repeat: usize, starts: Option<u32>, threads: &[usize]) -> ExitCode {
    if !(3..=100_000).contains(&points) || threads.iter().any(|&t| !(1..=256).contains(&t)) {
        eprintln!(
            "error: --points must be in [3, 100000] and every --threads in [1, 256] \
             (got {points}, {threads:?})"
        );
        return ExitCode::from(EXIT_FAILURE);
    }
    if let Some(n) = starts
        && !(1..=shearlab::job::fit::MAX_STARTS).contains(&n)
    {
        eprintln!(
            "error: --starts {n} is outside [1, {}]",
            shearlab::job::fit::MAX_STARTS
        );
        return ExitCode::from(EXIT_FAILURE);
    }
    match bench::fit_search(points, repeat, starts, threads) {
        Ok(rows) => {
            println!(
                "GW global fits: synthetic target at phi = 0.5, 2 angles (90, 180) x {points} strains (to 2), noise 0.3 % of eta12_SS, from beta = 3, alpha0 = 2"
            );
            print!("{}", bench::format_search_table(&rows));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

pub fn bench_gw(repeat: usize) -> ExitCode {
    let tolerances = [1e-4, 1e-6, 1e-8, 1e-10, 1e-12];
    match bench::gw(repeat, &tolerances) {
        Ok(rows) => {
            println!(
                "GW shear-rotation sweep: phi = 0.55, 37 angles x 1000 strains (to 10), steady preshear, 1 thread"
            );
            print!("{}", bench::format_table(&rows));
            match bench::programs(repeat) {
                Ok(programs) => {
                    println!(
                        "\nGW flow programs: phi = 0.55, 8 programs of one segment each (strain 10, 1000 strains + 0+), {} threads",
                        rayon::current_num_threads()
                    );
                    print!("{}", bench::format_program_table(&programs));
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(EXIT_FAILURE);
                }
            }
            match bench::fits(repeat) {
                Ok(fits) => {
                    println!(
                        "\nGW fits (Levenberg–Marquardt, exact solves): synthetic target at phi = 0.5, 5 angles x 200 strains (to 2), noise 0.3 % of eta12_SS, both quantities normalised, {} threads",
                        rayon::current_num_threads()
                    );
                    print!("{}", bench::format_fit_table(&fits));
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::from(EXIT_FAILURE)
                }
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

/// `shearlab bench cost`: estimate against measurement, exit 1 outside a factor 2 in CPU.
pub fn bench_cost(c: &bench::CostBench) -> ExitCode {
    println!(
        "Cost estimate against whole DEM jobs: phi = {}, preshear {} from a seeded packing (seed {}), theta = {:?}, strain {} each, {} replica(s); each job estimated (job::cost, {}) then run once; CPU is process time",
        c.phi,
        c.preshear,
        c.seed,
        c.theta_deg,
        c.strain,
        c.replicas,
        shearlab::job::cost::CALIBRATION.measured
    );
    print!("\n{}", bench::cost_table_header());
    io::stdout().flush().ok();
    let rows = match bench::cost_rows(c, &mut |r| {
        print!("{}", bench::format_cost_row(r));
        io::stdout().flush().ok();
    }) {
        Ok(rows) => rows,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let worst = rows
        .iter()
        .map(|r| r.cpu_ratio().ln().abs())
        .fold(0.0, f64::max)
        .exp();
    let ok = worst <= 2.0;
    println!(
        "\nworst CPU ratio (estimate / measured, or its inverse): {worst:.2}: {}",
        if ok {
            "within a factor 2"
        } else {
            "OUTSIDE a factor 2"
        }
    );
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
