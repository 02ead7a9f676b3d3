//! The `shearlab` command line: `run` a job locally, `serve` the HTTP service, `bench` speed
//! against accuracy, `openapi` print the API description.
//! Exit status of `run`: 0 done, 1 I/O or engine failure, 2 invalid job, 3 some angle jammed.

use std::fs;
use std::io::{self, BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

use shearlab::api::Limits;
use shearlab::dem::resistance::LinearSolver;
use shearlab::engine::{self, NullSink, Report};
use shearlab::job::{self, JobSpec};
use shearlab::model::JamPhase;
use shearlab::queue::QueueConfig;
use shearlab::server::{self, ServerConfig};
use shearlab::{bench, output};

#[derive(Parser)]
#[command(
    name = "shearlab",
    version,
    about = "Rheology of dense suspensions under shear rotation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a job file locally and print its series.
    Run {
        /// Job specification (JSON).
        job: PathBuf,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Csv)]
        format: Format,
        /// Write to this file (atomically) instead of standard output.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Serve the HTTP API, queue and worker pool on a SQLite store.
    Serve {
        /// Address to listen on.
        #[arg(long, env = "SHEARLAB_ADDR", default_value = "127.0.0.1:8080")]
        addr: std::net::SocketAddr,
        /// SQLite database URL (file and folder are created and migrated).
        #[arg(long, env = "SHEARLAB_DB", default_value = "sqlite://data/shearlab.db")]
        db: String,
        /// General workers (a fast lane for cheap jobs comes on top); default: cores.
        #[arg(long, env = "SHEARLAB_WORKERS")]
        workers: Option<usize>,
        /// Job lease in seconds: a job whose server died is re-queued after this.
        #[arg(long, env = "SHEARLAB_LEASE_SECS", default_value_t = 15)]
        lease_secs: u64,
        /// Seconds a shutdown waits for running jobs before releasing them to the queue.
        #[arg(long, env = "SHEARLAB_GRACE_SECS", default_value_t = 10)]
        grace_secs: u64,
    },
    /// Print the OpenAPI description (YAML), as committed in api/openapi.yaml.
    Openapi,
    /// Measure speed against accuracy.
    Bench {
        #[command(subcommand)]
        what: BenchTarget,
    },
}

#[derive(Subcommand)]
enum BenchTarget {
    /// GW model: exact propagator vs adaptive integrator on a 37-angle × 1000-strain sweep.
    Gw {
        /// Repetitions per row (the median is reported).
        #[arg(long, default_value_t = 5)]
        repeat: usize,
    },
    /// DEM: cost per step, its split and its growth with N, for each linear solver and
    /// thread count, measured on sheared states (README, "DEM benchmark").
    Dem {
        /// Particle numbers, comma separated.
        #[arg(long, value_delimiter = ',', default_value = "500,1000,2000")]
        n: Vec<usize>,
        #[arg(long, default_value_t = 0.55)]
        phi: f64,
        /// Strain sheared from the packing before anything is timed.
        #[arg(long, default_value_t = 1.0)]
        preshear: f64,
        /// Step size (max_displacement) of that preshear.
        #[arg(long, default_value_t = 5e-3)]
        preshear_disp_max: f64,
        /// Strain run at max_displacement 1e-3 before timing.
        #[arg(long, default_value_t = 0.002)]
        settle: f64,
        /// Strain timed (its steps and the output step at its end).
        #[arg(long, default_value_t = 0.01)]
        window: f64,
        /// Repetitions of each measurement from the same state (median reported).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        /// Solvers: `cholesky`, `pcg:RTOL`, comma separated.
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "cholesky,pcg:1e-6,pcg:1e-10"
        )]
        solvers: Vec<String>,
        /// Thread counts; `all` is every core.
        #[arg(long, value_delimiter = ',', default_value = "1,all")]
        threads: Vec<String>,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum Format {
    Csv,
    Json,
}

const EXIT_FAILURE: u8 = 1;
const EXIT_INVALID: u8 = 2;
const EXIT_JAMMED: u8 = 3;

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Run { job, format, out } => run(&job, format, out.as_deref()),
        Command::Bench {
            what: BenchTarget::Gw { repeat },
        } => bench_gw(repeat),
        Command::Bench {
            what:
                BenchTarget::Dem {
                    n,
                    phi,
                    preshear,
                    preshear_disp_max,
                    settle,
                    window,
                    repeat,
                    solvers,
                    threads,
                    seed,
                },
        } => {
            let config =
                parse_dem_bench(&solvers, &threads).map(|(solvers, threads)| bench::DemBench {
                    ns: n,
                    phi,
                    preshear,
                    preshear_disp_max,
                    settle,
                    window,
                    repeat,
                    solvers,
                    threads,
                    seed,
                });
            match config.and_then(|c| bench_dem(&c)) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::from(EXIT_FAILURE)
                }
            }
        }
        Command::Serve {
            addr,
            db,
            workers,
            lease_secs,
            grace_secs,
        } => {
            let mut queue = QueueConfig::default();
            if let Some(w) = workers {
                queue.workers = w.max(1);
            }
            queue.lease = server::seconds(lease_secs.max(1));
            queue.grace = server::seconds(grace_secs);
            serve(ServerConfig {
                addr,
                db,
                queue,
                limits: Limits::default(),
            })
        }
        Command::Openapi => {
            print!("{}", shearlab::api::openapi::yaml());
            ExitCode::SUCCESS
        }
    }
}

fn serve(config: ServerConfig) -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,tower_http=info".into()),
        )
        .with_writer(io::stderr)
        .with_ansi(io::stderr().is_terminal())
        .init();
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the runtime: {e}");
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    let result = runtime.block_on(server::run(
        config,
        |addr| {
            // Machine-readable: tests and scripts read the bound address from here.
            println!("listening on http://{addr}");
            let _ = io::stdout().flush();
        },
        server::signal(),
    ));
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

fn run(path: &Path, format: Format, out: Option<&Path>) -> ExitCode {
    let text = match fs::read(path) {
        Ok(bytes) => match String::from_utf8(bytes) {
            Ok(text) => text,
            Err(e) => {
                eprintln!("invalid job {}: not UTF-8 text ({e})", path.display());
                return ExitCode::from(EXIT_INVALID);
            }
        },
        Err(e) => {
            eprintln!("error: cannot read {}: {e}", path.display());
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    let spec = match job::parse(&text) {
        Ok(spec) => spec,
        Err(err) => {
            eprintln!("invalid job {}:", path.display());
            for e in err.errors() {
                eprintln!("  {e}");
            }
            return ExitCode::from(EXIT_INVALID);
        }
    };
    // Simulations take a while: show progress on stderr when it is a terminal.
    let mut progress =
        ProgressBar::new(spec.kind == shearlab::job::Kind::Dem && io::stderr().is_terminal());
    let result = if progress.enabled {
        engine::run(&spec, &mut progress)
    } else {
        engine::run(&spec, &mut NullSink)
    };
    progress.finish();
    let report = match result {
        Ok(report) => report,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    if let Err(e) = write_report(&spec, &report, format, out)
        && e.kind() != io::ErrorKind::BrokenPipe
    {
        eprintln!("error: cannot write output: {e}");
        return ExitCode::from(EXIT_FAILURE);
    }
    let mut jammed = false;
    for (theta, jam) in report.jammed() {
        jammed = true;
        let phase = match jam.phase {
            JamPhase::Preshear => " during the preshear",
            JamPhase::Rotation => "",
        };
        eprintln!(
            "theta_deg={theta}: jammed{phase} at strain={} (xi reached xi_J); points before it are kept",
            jam.strain
        );
    }
    if jammed {
        ExitCode::from(EXIT_JAMMED)
    } else {
        ExitCode::SUCCESS
    }
}

/// A progress bar on stderr: fraction done, elapsed time and ETA.
struct ProgressBar {
    enabled: bool,
    start: std::time::Instant,
    shown: f64,
}

impl ProgressBar {
    fn new(enabled: bool) -> ProgressBar {
        ProgressBar {
            enabled,
            start: std::time::Instant::now(),
            shown: -1.0,
        }
    }

    fn finish(&self) {
        if self.enabled && self.shown >= 0.0 {
            eprintln!();
        }
    }
}

impl engine::Sink for ProgressBar {
    fn points(&mut self, _batch: &[shearlab::series::Point]) -> std::ops::ControlFlow<()> {
        std::ops::ControlFlow::Continue(())
    }

    fn progress(&mut self, fraction: f64) -> std::ops::ControlFlow<()> {
        if fraction - self.shown < 0.002 {
            return std::ops::ControlFlow::Continue(());
        }
        self.shown = fraction;
        let elapsed = self.start.elapsed().as_secs_f64();
        let eta = if fraction > 0.0 {
            elapsed * (1.0 - fraction) / fraction
        } else {
            f64::NAN
        };
        let width = 40;
        let filled = ((fraction * width as f64) as usize).min(width);
        eprint!(
            "\r[{}{}] {:5.1}%  {:.0} s elapsed, ETA {:.0} s ",
            "#".repeat(filled),
            " ".repeat(width - filled),
            100.0 * fraction,
            elapsed,
            eta
        );
        std::ops::ControlFlow::Continue(())
    }
}

fn write_report(
    spec: &JobSpec,
    report: &Report,
    format: Format,
    out: Option<&Path>,
) -> io::Result<()> {
    let write = |w: &mut dyn Write| match format {
        Format::Csv => output::write_csv(report, w),
        Format::Json => output::write_json(spec, report, w),
    };
    match out {
        None => {
            let stdout = io::stdout();
            let mut w = BufWriter::new(stdout.lock());
            write(&mut w)?;
            w.flush()
        }
        Some(path) => {
            // Write beside the target and rename: a failed run never leaves a partial file.
            let tmp = path.with_extension("partial");
            let result = (|| {
                let mut w = BufWriter::new(fs::File::create(&tmp)?);
                write(&mut w)?;
                w.into_inner().map_err(|e| e.into_error())?.sync_all()?;
                fs::rename(&tmp, path)
            })();
            if result.is_err() {
                let _ = fs::remove_file(&tmp);
            }
            result
        }
    }
}

/// The solver and thread lists of `bench dem`.
fn parse_dem_bench(
    solvers: &[String],
    threads: &[String],
) -> Result<(Vec<LinearSolver>, Vec<usize>), String> {
    let solvers = solvers
        .iter()
        .map(|s| match s.split_once(':') {
            None if s == "cholesky" => Ok(LinearSolver::Cholesky),
            Some(("pcg", tol)) => match tol.parse::<f64>() {
                Ok(t) if t > 0.0 && t < 1.0 => Ok(LinearSolver::Pcg { rel_tol: Some(t) }),
                _ => Err(format!(
                    "--solvers: {s}: the tolerance must be a number in (0, 1)"
                )),
            },
            _ => Err(format!("--solvers: {s}: expected cholesky or pcg:RTOL")),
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

fn bench_dem(c: &bench::DemBench) -> Result<(), String> {
    println!(
        "DEM step cost: phi = {}, mu = 0.5, kn = 1e4, kt = 5e3, max_displacement = 1e-3, seed {}; each N sheared {} strain at max_displacement {:e} first (untimed), then per solver and thread count: {} strain settled, {} strain timed (its steps plus the output step at its end), median of {} from the same state (Cholesky on 1 thread only: its factorisation is sequential); wall and process CPU time, phases in CPU ms per step",
        c.phi, c.seed, c.preshear, c.preshear_disp_max, c.settle, c.window, c.repeat
    );
    let mut all = Vec::new();
    for &n in &c.ns {
        let state = bench::sheared_state(c, n)?;
        print!(
            "\n{}\n{}",
            bench::format_state(&state),
            bench::dem_table_header()
        );
        let rows = bench::dem_rows(c, &state, &mut |r| {
            print!("{}", bench::format_dem_row(r));
            io::stdout().flush().ok();
        })?;
        println!(
            "time-step error over the window (|eta12(max_displacement 5e-4) - eta12(1e-3)| / eta12, PCG 1e-10, 1 thread): {:.1e}",
            bench::time_step_error(c, &state)?
        );
        all.extend(rows);
    }
    print!("\n{}", bench::format_exponents(&all));
    Ok(())
}

fn bench_gw(repeat: usize) -> ExitCode {
    let tolerances = [1e-4, 1e-6, 1e-8, 1e-10, 1e-12];
    match bench::gw(repeat, &tolerances) {
        Ok(rows) => {
            println!(
                "GW shear-rotation sweep: phi = 0.55, 37 angles x 1000 strains (to 10), steady preshear, 1 thread"
            );
            print!("{}", bench::format_table(&rows));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}
