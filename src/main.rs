//! The `shearlab` command line: `run` a job locally, `serve` the HTTP service, `bench` speed
//! against accuracy, `openapi` print the API description.
//! Exit status of `run`: 0 done, 1 I/O or engine failure, 2 invalid job, 3 some angle jammed.

use std::fs;
use std::io::{self, BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

use shearlab::api::Limits;
use shearlab::api::auth::AuthMode;
use shearlab::dem::resistance::LinearSolver;
use shearlab::engine::{self, Report};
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
        /// Keep a simulation's checkpoints in this folder and resume from those found there
        /// (an interrupted run started again with the same job continues where it was).
        #[arg(long)]
        checkpoint_dir: Option<PathBuf>,
        /// Report progress on stderr as lines even when it is not a terminal.
        #[arg(long)]
        progress: bool,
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
        /// `none`: single user, no tokens, loopback addresses only; `token`: every API
        /// request needs a lab's bearer token (`shearlab admin create-token`).
        #[arg(long, env = "SHEARLAB_AUTH", value_enum, default_value_t = AuthMode::None)]
        auth: AuthMode,
    },
    /// Labs and tokens of a store (run on the server's machine; works while it serves).
    Admin {
        /// SQLite database URL of the store.
        #[arg(long, env = "SHEARLAB_DB", default_value = "sqlite://data/shearlab.db")]
        db: String,
        #[command(subcommand)]
        what: AdminCommand,
    },
    /// Write one lab's jobs to a folder: per job its record and spec (JSON), its series (CSV
    /// with a units row), summary, provenance and uploaded files, and a manifest with every
    /// file's SHA-256. The same data give the same bytes.
    Export {
        #[arg(long, env = "SHEARLAB_DB", default_value = "sqlite://data/shearlab.db")]
        db: String,
        #[arg(long)]
        lab: String,
        /// The folder to write (must not exist, or be empty).
        #[arg(long)]
        to: PathBuf,
    },
    /// Restore an exported folder into a store (the lab is created if needed; jobs already
    /// there identically are skipped, any difference is refused; all or nothing).
    Import {
        #[arg(long, env = "SHEARLAB_DB", default_value = "sqlite://data/shearlab.db")]
        db: String,
        /// The exported folder.
        from: PathBuf,
        /// Import into this lab instead of the exported one.
        #[arg(long)]
        lab: Option<String>,
    },
    /// Copy a database to a new file, consistently, while a server may be using it.
    Backup {
        /// SQLite database URL of the live store.
        #[arg(long, env = "SHEARLAB_DB", default_value = "sqlite://data/shearlab.db")]
        db: String,
        /// The backup file to write (must not exist; put it on shared storage).
        #[arg(long)]
        to: PathBuf,
    },
    /// Convert a cross-rheometer file for an experiment job, as an upload would (no server):
    /// the series as CSV (the columns of `run`) or JSON with provenance and summary.
    Convert {
        /// The data file (CSV, tab-separated instrument export, or JSON export form).
        file: PathBuf,
        /// The experiment's job specification (JSON).
        #[arg(long)]
        job: PathBuf,
        #[arg(long)]
        theta_deg: Option<f64>,
        /// Time of the rotation on the file's clock, s (earlier rows are the preshear).
        #[arg(long)]
        rotation_at_s: Option<f64>,
        /// Steady preshear viscosity, Pa·s, when the file has no preshear rows.
        #[arg(long)]
        eta12_ss_pa_s: Option<f64>,
        /// Decimal separator: detected unless given.
        #[arg(long, value_parser = ["point", "comma"])]
        decimal: Option<String>,
        #[arg(long, value_enum, default_value_t = Format::Csv)]
        format: Format,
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
enum AdminCommand {
    /// Create a lab.
    CreateLab { name: String },
    /// List the labs with their numbers of jobs and tokens.
    ListLabs,
    /// Create a token and print it (once: only its hash is stored).
    CreateToken {
        #[arg(long)]
        lab: String,
        #[arg(long, value_parser = ["read", "write", "admin"])]
        scope: String,
        /// Days until it expires (fractions allowed); never if absent.
        #[arg(long)]
        expires: Option<f64>,
        /// Who or what it is for.
        #[arg(long)]
        label: Option<String>,
        /// Requests per minute.
        #[arg(long, default_value_t = shearlab::auth::TokenLimits::default().rate_per_minute)]
        rate_per_minute: i64,
        /// Jobs submitted by it that may be queued or running at once.
        #[arg(long, default_value_t = shearlab::auth::TokenLimits::default().max_active_jobs)]
        max_active_jobs: i64,
        /// Bytes of experiment files per 24 hours.
        #[arg(long, default_value_t = shearlab::auth::TokenLimits::default().upload_bytes_per_day)]
        upload_bytes_per_day: i64,
    },
    /// List tokens (of one lab, or all), never their secrets.
    ListTokens {
        #[arg(long)]
        lab: Option<String>,
    },
    /// Revoke a token by its id (the 16 hex digits after `shl_`): it stops working at once.
    RevokeToken { id: String },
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
        Command::Run {
            job,
            format,
            out,
            checkpoint_dir,
            progress,
        } => run(&job, format, out.as_deref(), checkpoint_dir, progress),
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
            auth,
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
                auth,
            })
        }
        Command::Backup { db, to } => backup(&db, &to),
        Command::Admin { db, what } => admin(&db, what),
        Command::Export { db, lab, to } => in_runtime(shearlab::archive::export(&db, &lab, &to)),
        Command::Import { db, from, lab } => {
            in_runtime(shearlab::archive::import(&db, &from, lab.as_deref()))
        }
        Command::Openapi => {
            print!("{}", shearlab::api::openapi::yaml());
            ExitCode::SUCCESS
        }
        Command::Convert {
            file,
            job,
            theta_deg,
            rotation_at_s,
            eta12_ss_pa_s,
            decimal,
            format,
        } => {
            let opts = shearlab::experiment::convert::Options {
                theta_deg,
                rotation_at_s,
                eta12_ss_pa_s,
                decimal: decimal
                    .as_deref()
                    .and_then(shearlab::experiment::table::Decimal::parse)
                    .flatten(),
            };
            convert(&file, &job, &opts, format)
        }
    }
}

/// Run a store command to completion: its report on stdout, or its error on stderr.
fn in_runtime<E: std::fmt::Display>(
    task: impl std::future::Future<Output = Result<String, E>>,
) -> ExitCode {
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the runtime: {e}");
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    match runtime.block_on(task) {
        Ok(report) => {
            print!("{report}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

fn admin(db: &str, what: AdminCommand) -> ExitCode {
    use shearlab::admin;
    match what {
        AdminCommand::CreateLab { name } => in_runtime(admin::create_lab(db, &name)),
        AdminCommand::ListLabs => in_runtime(admin::list_labs(db)),
        AdminCommand::CreateToken {
            lab,
            scope,
            expires,
            label,
            rate_per_minute,
            max_active_jobs,
            upload_bytes_per_day,
        } => in_runtime(admin::create_token(
            db,
            admin::TokenOptions {
                lab,
                scope,
                expires_days: expires,
                label,
                limits: shearlab::auth::TokenLimits {
                    rate_per_minute,
                    max_active_jobs,
                    upload_bytes_per_day,
                },
            },
        )),
        AdminCommand::ListTokens { lab } => in_runtime(admin::list_tokens(db, lab.as_deref())),
        AdminCommand::RevokeToken { id } => in_runtime(admin::revoke_token(db, &id)),
    }
}

fn backup(db: &str, to: &Path) -> ExitCode {
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the runtime: {e}");
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    let result = runtime.block_on(async {
        let store = shearlab::store::Store::open_existing(db).await?;
        store.backup_to(to).await
    });
    match result {
        Ok(r) => {
            println!(
                "backup {}: {} jobs, {} points, {} bytes, integrity ok",
                to.display(),
                r.jobs,
                r.points,
                r.bytes
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: backup of {db} to {}: {e}", to.display());
            ExitCode::from(EXIT_FAILURE)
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

fn run(
    path: &Path,
    format: Format,
    out: Option<&Path>,
    checkpoint_dir: Option<PathBuf>,
    progress_lines: bool,
) -> ExitCode {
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
    let dem = spec.kind == shearlab::job::Kind::Dem;
    let style = if dem && io::stderr().is_terminal() {
        Some(ProgressStyle::Bar)
    } else if dem && progress_lines {
        Some(ProgressStyle::Lines)
    } else {
        None
    };
    let resume = match &checkpoint_dir {
        Some(dir) => match checkpoints::load(dir) {
            Ok(found) => found,
            Err(e) => {
                eprintln!("error: checkpoints in {}: {e}", dir.display());
                return ExitCode::from(EXIT_FAILURE);
            }
        },
        None => Default::default(),
    };
    let mut progress = ProgressBar::new(style, checkpoint_dir);
    let result = engine::run_resuming(&spec, &mut progress, &resume);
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

/// `shearlab convert`: exit 0 done, 1 I/O error, 2 invalid job or rejected file.
fn convert(
    file: &Path,
    job_path: &Path,
    opts: &shearlab::experiment::convert::Options,
    format: Format,
) -> ExitCode {
    use shearlab::experiment::{convert, summary};
    let read = |p: &Path| fs::read(p).map_err(|e| format!("cannot read {}: {e}", p.display()));
    let (bytes, job_text) = match (read(file), read(job_path)) {
        (Ok(b), Ok(j)) => (b, j),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    let plan = match job::parse(&String::from_utf8_lossy(&job_text)).map(job::Job::into_plan) {
        Ok(job::Plan::Experiment(plan)) => plan,
        Ok(_) => {
            eprintln!(
                "invalid job {}: kind is not \"experiment\"",
                job_path.display()
            );
            return ExitCode::from(EXIT_INVALID);
        }
        Err(err) => {
            eprintln!("invalid job {}:", job_path.display());
            for e in err.errors() {
                eprintln!("  {e}");
            }
            return ExitCode::from(EXIT_INVALID);
        }
    };
    let converted = match convert::convert(&bytes, &plan.conversion(), opts) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("rejected file {}: {e}", file.display());
            return ExitCode::from(EXIT_INVALID);
        }
    };
    let mut seq = 0;
    let mut angles = converted.angles;
    for a in &mut angles {
        for p in &mut a.points {
            p.seq = seq;
            seq += 1;
        }
    }
    let out = io::stdout();
    let mut w = BufWriter::new(out.lock());
    let result = match format {
        Format::Csv => (|| {
            writeln!(w, "{}", output::csv_header())?;
            let mut line = String::new();
            for p in angles.iter().flat_map(|a| &a.points) {
                line.clear();
                output::csv_row(p, &mut line);
                writeln!(w, "{line}")?;
            }
            w.flush()
        })(),
        Format::Json => {
            let inputs: Vec<_> = angles
                .iter()
                .map(|a| (a.points.as_slice(), &a.meta))
                .collect();
            let (summary, accuracy) = summary::summarize(
                &inputs,
                plan.eta0_pa_s(),
                plan.instrument.first_usable_strain,
            );
            let mut rows = Vec::new();
            for p in angles.iter().flat_map(|a| &a.points) {
                let mut row = String::new();
                output::json_row(p, &mut row);
                rows.push(serde_json::from_str::<serde_json::Value>(&row).unwrap_or_default());
            }
            let columns: Vec<serde_json::Value> = output::csv_columns()
                .map(|c| serde_json::json!({"name": c, "unit": shearlab::series::unit(c)}))
                .collect();
            let doc = serde_json::json!({"provenance": converted.provenance, "summary": summary,
                "accuracy": accuracy, "columns": columns, "rows": rows});
            serde_json::to_writer_pretty(&mut w, &doc)
                .map_err(io::Error::other)
                .and_then(|()| writeln!(w))
                .and_then(|()| w.flush())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: cannot write output: {e}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

#[derive(Clone, Copy, PartialEq)]
enum ProgressStyle {
    /// One line redrawn in place (a terminal).
    Bar,
    /// A line per percent (logs).
    Lines,
}

/// The CLI's sink: a progress bar on stderr (fraction done, elapsed time and ETA) and, if
/// asked, checkpoints kept in a folder.
struct ProgressBar {
    style: Option<ProgressStyle>,
    start: std::time::Instant,
    shown: f64,
    checkpoint_dir: Option<PathBuf>,
}

impl ProgressBar {
    fn new(style: Option<ProgressStyle>, checkpoint_dir: Option<PathBuf>) -> ProgressBar {
        ProgressBar {
            style,
            start: std::time::Instant::now(),
            shown: -1.0,
            checkpoint_dir,
        }
    }

    fn finish(&self) {
        if self.style == Some(ProgressStyle::Bar) && self.shown >= 0.0 {
            eprintln!();
        }
    }
}

impl engine::Sink for ProgressBar {
    fn points(&mut self, _batch: &[shearlab::series::Point]) -> std::ops::ControlFlow<()> {
        std::ops::ControlFlow::Continue(())
    }

    fn checkpoint(&mut self, track: &str, _strain: f64, data: Vec<u8>) {
        if let Some(dir) = &self.checkpoint_dir
            && let Err(e) = checkpoints::save(dir, track, &data)
        {
            eprintln!(
                "warning: checkpoint {track} not saved in {}: {e}",
                dir.display()
            );
        }
    }

    fn progress(&mut self, fraction: f64) -> std::ops::ControlFlow<()> {
        let Some(style) = self.style else {
            return std::ops::ControlFlow::Continue(());
        };
        let step = if style == ProgressStyle::Bar {
            0.002
        } else {
            0.01
        };
        if fraction - self.shown < step {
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
        if style == ProgressStyle::Lines {
            eprintln!(
                "progress {:5.1}%  {elapsed:.0} s elapsed, ETA {eta:.0} s",
                100.0 * fraction
            );
            return std::ops::ControlFlow::Continue(());
        }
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

/// Checkpoints of `shearlab run --checkpoint-dir`: one file per track, written beside and
/// renamed so that a crash mid-write leaves the previous checkpoint.
mod checkpoints {
    use std::collections::HashMap;
    use std::io;
    use std::path::Path;

    const SUFFIX: &str = ".ckpt";

    /// Track names contain `/`; file names use `--` instead (never in a track name).
    fn file_name(track: &str) -> String {
        format!("{}{SUFFIX}", track.replace('/', "--"))
    }

    pub fn save(dir: &Path, track: &str, data: &[u8]) -> io::Result<()> {
        std::fs::create_dir_all(dir)?;
        let target = dir.join(file_name(track));
        let tmp = dir.join(format!(".{}.tmp", file_name(track)));
        std::fs::write(&tmp, data)?;
        std::fs::rename(tmp, target)
    }

    /// Every checkpoint in `dir` (none if it does not exist yet).
    pub fn load(dir: &Path) -> io::Result<HashMap<String, Vec<u8>>> {
        let mut found = HashMap::new();
        let entries = match std::fs::read_dir(dir) {
            Ok(e) => e,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(found),
            Err(e) => return Err(e),
        };
        for entry in entries {
            let entry = entry?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if let Some(stem) = name.strip_suffix(SUFFIX)
                && !name.starts_with('.')
            {
                found.insert(stem.replace("--", "/"), std::fs::read(entry.path())?);
            }
        }
        Ok(found)
    }
}
