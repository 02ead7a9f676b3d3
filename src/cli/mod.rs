//! The `shearlab` command line, one module per group of subcommands: [`run`] (a job file,
//! locally), [`convert`] (a rheometer file, locally), [`serve`] (the HTTP service),
//! [`store`] (admin, export, import, backup of a store), [`bench`] (speed against accuracy),
//! [`track`] (one track of a simulation, as a Slurm task runs it);
//! `openapi` prints the API description.
//! Exit status of `run`: 0 done, 1 I/O or engine failure, 2 invalid job, 3 some angle jammed.

mod bench;
mod convert;
mod fit;
mod run;
mod serve;
mod store;
mod track;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

use shearlab::api::Limits;
use shearlab::api::auth::AuthMode;
use shearlab::queue::QueueConfig;
use shearlab::queue::executor::{Executor, SlurmConfig};
use shearlab::server::{self, ServerConfig};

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
    /// Fit the GW model to a file locally (docs/fit.md): FIT.json is a job of kind "fit"
    /// whose `fit.target` is the file (relative to FIT.json), an exported series CSV or, with
    /// --experiment, a rheometer file. Prints the result (JSON) or the fitted series (CSV).
    Fit {
        /// Fit specification (JSON, kind "fit").
        fit: PathBuf,
        /// The file fitted to, instead of `fit.target`.
        #[arg(long)]
        target: Option<PathBuf>,
        /// The target is a rheometer file, converted for this experiment job (JSON).
        #[arg(long)]
        experiment: Option<PathBuf>,
        /// The rheometer file's angle, or one per block (with --experiment).
        #[arg(long, value_delimiter = ',')]
        theta_deg: Vec<f64>,
        /// η12_SS / η0 of a series file (the summary's eta12_ss).
        #[arg(long)]
        eta12_ss: Option<f64>,
        #[arg(long, value_enum, default_value_t = Format::Json)]
        format: Format,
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
        #[command(flatten)]
        limits: Box<ServeLimits>,
        #[command(flatten)]
        cluster: ClusterArgs,
        #[command(flatten)]
        files: Box<ServeFiles>,
    },
    /// Run one track of a simulation job from its folder in the Slurm executor's shared
    /// directory (what each Slurm array task runs; docs/slurm.md).
    Track {
        /// The job's folder, `DIR/jobs/<id>` (its spec.json, its tracks).
        dir: PathBuf,
        /// `preshear`, or `angle<a>` (a branch: index into the job's theta_deg).
        #[arg(long)]
        track: String,
        /// The replica (default: the array task's index, $SLURM_ARRAY_TASK_ID).
        #[arg(long, env = "SLURM_ARRAY_TASK_ID")]
        replica: u32,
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
        /// The data file (CSV, tab-separated instrument export, JSON export form, TA TRIOS
        /// JSON export or RheoML).
        file: PathBuf,
        /// The experiment's job specification (JSON).
        #[arg(long)]
        job: PathBuf,
        /// The file's angle, or one per block (`90,180`).
        #[arg(long, value_delimiter = ',')]
        theta_deg: Vec<f64>,
        /// Time of the rotation on the file's clock, s (earlier rows are the preshear).
        #[arg(long)]
        rotation_at_s: Option<f64>,
        /// Steady preshear viscosity, Pa·s, when the file has no preshear rows.
        #[arg(long)]
        eta12_ss_pa_s: Option<f64>,
        /// A rotational rheometer's file: the preshear block (1-based, as the preview
        /// numbers them).
        #[arg(long)]
        preshear_block: Option<usize>,
        /// A rotational rheometer's file: the rotation block.
        #[arg(long)]
        rotation_block: Option<usize>,
        /// Decimal separator: detected unless given.
        #[arg(long, value_parser = ["point", "comma"])]
        decimal: Option<String>,
        /// Explicit column mapping, e.g. `F_parallel:Force parallel,F_perp:Kraft 2 [mN]`.
        #[arg(long)]
        columns: Option<String>,
        /// Axes of Fx/Fz columns: flow or stage.
        #[arg(long, value_parser = ["flow", "stage"])]
        force_axes: Option<String>,
        /// A program job's file: the index of its program in protocol.programs (default:
        /// the job's only program).
        #[arg(long)]
        program: Option<usize>,
        /// The file's encoding, when its bytes do not tell (else UTF-8 or UTF-16 by their
        /// byte-order mark, Windows-1252 for 8-bit text).
        #[arg(long, value_parser = ["utf-8", "utf-16le", "utf-16be", "windows-1252", "latin-1"])]
        encoding: Option<String>,
        /// Print how the file is read (the API's preview: blocks, columns, units, first
        /// rows, what the conversion makes of each block) as JSON, instead of converting.
        #[arg(long)]
        preview: bool,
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

/// Where `serve` runs simulations (docs/slurm.md).
#[derive(clap::Args)]
struct ClusterArgs {
    /// `local`: this server's worker pool; `slurm`: simulations as Slurm job arrays through
    /// the shared folder `--slurm-dir` (models and experiments always run here).
    #[arg(long, env = "SHEARLAB_EXECUTOR", value_enum, default_value_t = ExecutorKind::Local)]
    executor: ExecutorKind,
    /// The folder the server and the compute nodes share (the cluster file system); the
    /// database stays on the server's local disk.
    #[arg(long, env = "SHEARLAB_SLURM_DIR")]
    slurm_dir: Option<PathBuf>,
    /// Slurm partition of the tasks.
    #[arg(long, env = "SHEARLAB_SLURM_PARTITION")]
    slurm_partition: Option<String>,
    /// Slurm account charged.
    #[arg(long, env = "SHEARLAB_SLURM_ACCOUNT")]
    slurm_account: Option<String>,
    /// Time limit of each task, [D-]HH:MM:SS (a task stopped by it resumes from its checkpoint).
    #[arg(long, env = "SHEARLAB_SLURM_TIME")]
    slurm_time: Option<String>,
    /// CPUs per task.
    #[arg(long, env = "SHEARLAB_SLURM_CPUS_PER_TASK", default_value_t = 1)]
    slurm_cpus_per_task: u32,
    /// Attempts per track: a lost task (node failure, time limit, preemption) is resubmitted
    /// from its checkpoint until this many were lost, then the job fails.
    #[arg(long, env = "SHEARLAB_SLURM_MAX_ATTEMPTS", default_value_t = 3)]
    slurm_max_attempts: u32,
    /// One more sbatch argument, verbatim (repeatable; in the variable, one per line).
    #[arg(long, env = "SHEARLAB_SLURM_SBATCH_ARG", value_delimiter = '\n')]
    slurm_sbatch_arg: Vec<String>,
    /// A file of shell lines run before each task's command (module loads, environment).
    #[arg(long, env = "SHEARLAB_SLURM_PROLOGUE")]
    slurm_prologue: Option<PathBuf>,
    /// The shearlab binary as the compute nodes see it (default: this one's path).
    #[arg(long, env = "SHEARLAB_SLURM_BINARY")]
    slurm_binary: Option<PathBuf>,
    /// Simulations estimated below this many particle-steps (particles × replicas × strain
    /// of all tracks ÷ max_displacement) stay local; 0 sends every simulation to Slurm.
    #[arg(long, env = "SHEARLAB_SLURM_LOCAL_BELOW", default_value_t = shearlab::queue::executor::DEFAULT_LOCAL_BELOW)]
    slurm_local_below: f64,
    /// Milliseconds between two looks at squeue and the shared folder.
    #[arg(long, env = "SHEARLAB_SLURM_POLL_MS", default_value_t = 1000)]
    slurm_poll_ms: u64,
}

#[derive(Clone, Copy, ValueEnum)]
enum ExecutorKind {
    Local,
    Slurm,
}

impl ClusterArgs {
    /// The executor, or what is wrong with the flags (naming the flag).
    fn executor(self) -> Result<Executor, String> {
        let ExecutorKind::Slurm = self.executor else {
            return Ok(Executor::Local);
        };
        let dir = self
            .slurm_dir
            .ok_or("--executor slurm needs --slurm-dir (SHEARLAB_SLURM_DIR): the folder the server and the nodes share")?;
        std::fs::create_dir_all(&dir)
            .map_err(|e| format!("--slurm-dir {}: cannot create it: {e}", dir.display()))?;
        // Absolute: the tasks run in other working directories.
        let dir = std::fs::canonicalize(&dir)
            .map_err(|e| format!("--slurm-dir {}: {e}", dir.display()))?;
        if let Some(t) = &self.slurm_time
            && !valid_slurm_time(t)
        {
            return Err(format!(
                "--slurm-time {t:?}: expected [D-]HH:MM:SS, MM:SS or minutes"
            ));
        }
        if self.slurm_max_attempts == 0 {
            return Err("--slurm-max-attempts: at least 1".into());
        }
        if self.slurm_cpus_per_task == 0 {
            return Err("--slurm-cpus-per-task: at least 1".into());
        }
        if !(self.slurm_local_below.is_finite() && self.slurm_local_below >= 0.0) {
            return Err(format!(
                "--slurm-local-below {}: a number of particle-steps ≥ 0",
                self.slurm_local_below
            ));
        }
        let mut c = SlurmConfig::new(dir);
        c.partition = self.slurm_partition;
        c.account = self.slurm_account;
        c.time = self.slurm_time;
        c.cpus_per_task = self.slurm_cpus_per_task;
        c.max_attempts = self.slurm_max_attempts;
        c.sbatch_args = self
            .slurm_sbatch_arg
            .into_iter()
            .filter(|a| !a.trim().is_empty())
            .collect();
        if let Some(p) = self.slurm_prologue {
            c.prologue = Some(
                std::fs::read_to_string(&p)
                    .map_err(|e| format!("--slurm-prologue {}: {e}", p.display()))?,
            );
        }
        if let Some(b) = self.slurm_binary {
            c.binary = b;
        }
        c.local_below = self.slurm_local_below;
        c.poll = std::time::Duration::from_millis(self.slurm_poll_ms.max(50));
        Ok(Executor::Slurm(c))
    }
}

/// `[D-]HH:MM:SS`, `MM:SS`, `HH:MM:SS` or whole minutes, as sbatch's `--time` takes them.
fn valid_slurm_time(t: &str) -> bool {
    let (days, rest) = match t.split_once('-') {
        Some((d, r)) => (Some(d), r),
        None => (None, t),
    };
    let digits = |s: &str| !s.is_empty() && s.len() <= 4 && s.chars().all(|c| c.is_ascii_digit());
    days.is_none_or(digits)
        && !rest.is_empty()
        && rest.split(':').count() <= 3
        && rest.split(':').all(digits)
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
    /// Revoke a token by its id (the 16 hex digits after `shl_`): it, and every token made
    /// from it through the API, stop working at once.
    RevokeToken { id: String },
    /// Set a lab's storage quotas (absent: the server's `--lab-max-*` defaults).
    SetQuota {
        lab: String,
        /// Points the lab may store.
        #[arg(long)]
        max_points: Option<i64>,
        /// Bytes of upload files the lab may store.
        #[arg(long)]
        max_upload_bytes: Option<i64>,
    },
    /// Show a lab's stored preshear states (reused by later jobs with the same preshear)
    /// and their limits; with a flag, set the limits first (evicting what they exclude).
    PreshearStates {
        lab: String,
        /// Bytes of states the lab keeps (0: keep none).
        #[arg(long, allow_negative_numbers = true)]
        max_bytes: Option<i64>,
        /// Days since a state's last use before it is dropped.
        #[arg(long, value_parser = days, allow_negative_numbers = true)]
        max_age_days: Option<f64>,
        /// Set both limits back to the defaults (1 GiB, 30 days); a flag left out of a
        /// setting also goes back to its default.
        #[arg(long, conflicts_with_all = ["max_bytes", "max_age_days"])]
        defaults: bool,
    },
}

/// A number of days: finite and at least 0, at most 10^6 (so its seconds fit any store).
fn days(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(d) if d.is_finite() && (0.0..=1e6).contains(&d) => Ok(d),
        _ => Err(format!("{s:?} is not a number of days from 0 to 1000000")),
    }
}

#[derive(Subcommand)]
enum BenchTarget {
    /// Global fits of two (β, α0) and four (β, α0, χ0, φ_J) parameters to θ = 90°, 180° ×
    /// `points` strains, CPU and wall time per fit on each thread count (docs/benchmarks.md,
    /// "Fits").
    Fit {
        /// Strains per angle.
        #[arg(long, default_value_t = 200)]
        points: usize,
        /// Repetitions per row (the median is reported).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        /// Starts of each global search (default: the fit's own default, 8 · 2^k).
        #[arg(long)]
        starts: Option<u32>,
        /// Thread counts, comma separated.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
    },
    /// GW model: exact propagator vs adaptive integrator on a 37-angle × 1000-strain sweep.
    Gw {
        /// Repetitions per row (the median is reported).
        #[arg(long, default_value_t = 5)]
        repeat: usize,
    },
    /// DEM: cost per step, its split and its growth with N, for each linear solver and
    /// thread count, measured on sheared states (docs/benchmarks.md, "DEM step cost").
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
        /// Solvers: `cholesky`, `default` (the default solver and its step rule),
        /// `pcg:RTOL` (block-Jacobi), `ssor:RTOL[:OMEGA]` (block SSOR, ω = 1 by default),
        /// `domains:K` (block SSOR within K domains of particles, one thread each, at the
        /// step rule's tolerance; with `--particle-order sorted`), comma separated.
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
        /// Keep the prepared sheared states in this directory and reuse them (the
        /// preparation is untimed but takes minutes at N >= 2000).
        #[arg(long)]
        state_cache: Option<std::path::PathBuf>,
        /// Build each N larger than this by repeating this N's sheared state 2 x 2 x 2
        /// (N must be it times a power of 8).
        #[arg(long)]
        tile_from: Option<usize>,
        /// Skip the time-step error (three more windows per N).
        #[arg(long)]
        no_step_error: bool,
        /// Time every row under force control too (a flow program's `force` segment).
        #[arg(long)]
        force_control: bool,
        /// The particles' order in memory while timed: `given` (the packing's random
        /// order, never sorted: the default, as in jobs) or `sorted` (Morton order).
        #[arg(long, default_value = "given", value_parser = ["sorted", "given"])]
        particle_order: String,
    },
    /// The cost estimate (`job::cost`) against whole DEM jobs: each N's job is estimated,
    /// run once, and the estimated steps, CPU and wall time printed beside the measured
    /// ones with their ratios; fails (exit 1) if a CPU ratio is outside [1/2, 2]
    /// (docs/benchmarks.md, "Cost estimate").
    Cost {
        /// Particle numbers, comma separated.
        #[arg(long, value_delimiter = ',', default_value = "100,200,400")]
        n: Vec<usize>,
        #[arg(long, default_value_t = 0.55)]
        phi: f64,
        /// Preshear strain from the packing.
        #[arg(long, default_value_t = 1.0)]
        preshear: f64,
        /// Angles, comma separated.
        #[arg(long, value_delimiter = ',', default_value = "0,90")]
        theta_deg: Vec<f64>,
        /// Strain after the rotation.
        #[arg(long, default_value_t = 0.25)]
        strain: f64,
        #[arg(long, default_value_t = 1)]
        replicas: u32,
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

/// Parse the command line and run it.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            job,
            format,
            out,
            checkpoint_dir,
            progress,
        } => run::run(&job, format, out.as_deref(), checkpoint_dir, progress),
        Command::Bench { what } => bench(what),
        Command::Fit {
            fit,
            target,
            experiment,
            theta_deg,
            eta12_ss,
            format,
        } => fit::fit(fit::FitArgs {
            fit,
            target,
            experiment,
            theta_deg,
            eta12_ss,
            format,
        }),
        Command::Serve {
            addr,
            db,
            workers,
            lease_secs,
            grace_secs,
            auth,
            limits,
            cluster,
            files,
        } => {
            let mut queue = queue_config(workers, lease_secs, grace_secs);
            let initial_states = match shearlab::dem::initial::InitialStates::confined(
                files.initial_states_dir.as_deref(),
                files.max_initial_state_bytes,
            ) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: --initial-states-dir: {e}");
                    return ExitCode::from(EXIT_INVALID);
                }
            };
            queue.initial_states = initial_states.clone();
            let mut limits = (*limits).into_limits();
            limits.initial_states = initial_states;
            queue.executor = match cluster.executor() {
                Ok(e) => e,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(EXIT_INVALID);
                }
            };
            serve::serve(ServerConfig {
                addr,
                db,
                queue,
                limits,
                auth,
                store: shearlab::store::StoreOptions {
                    max_pages: files.max_db_pages,
                    disk_reserve_bytes: Some(files.disk_reserve_bytes),
                },
            })
        }
        Command::Track {
            dir,
            track,
            replica,
        } => track::track(&dir, &track, replica),
        Command::Backup { db, to } => store::backup(&db, &to),
        Command::Admin { db, what } => store::admin(&db, what),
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
            preshear_block,
            rotation_block,
            decimal,
            columns,
            force_axes,
            program,
            encoding,
            preview,
            format,
        } => {
            let mut opts = match conversion_options(
                theta_deg,
                rotation_at_s,
                eta12_ss_pa_s,
                decimal,
                columns,
                force_axes,
                encoding,
            ) {
                Ok(opts) => shearlab::experiment::convert::Options {
                    preshear_block,
                    rotation_block,
                    ..opts
                },
                Err(e) => {
                    eprintln!("error: --columns: {e}");
                    return ExitCode::from(EXIT_INVALID);
                }
            };
            opts.program = program;
            if preview {
                return convert::preview(&file, &job, &opts);
            }
            convert::convert(&file, &job, &opts, format)
        }
    }
}

/// `shearlab bench gw|dem`.
fn bench(what: BenchTarget) -> ExitCode {
    match what {
        BenchTarget::Gw { repeat } => bench::bench_gw(repeat),
        BenchTarget::Fit {
            points,
            repeat,
            starts,
            threads,
        } => bench::bench_fit(points, repeat, starts, &threads),
        BenchTarget::Cost {
            n,
            phi,
            preshear,
            theta_deg,
            strain,
            replicas,
            seed,
        } => bench::bench_cost(&shearlab::bench::CostBench {
            ns: n,
            phi,
            preshear,
            theta_deg,
            strain,
            replicas,
            seed,
        }),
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
            state_cache,
            tile_from,
            no_step_error,
            force_control,
            particle_order,
        } => {
            let config = bench::parse_dem_bench(&solvers, &threads).map(|(solvers, threads)| {
                shearlab::bench::DemBench {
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
                    state_cache,
                    tile_from,
                    step_error: !no_step_error,
                    force_control,
                    particle_order: if particle_order == "given" {
                        shearlab::dem::simulation::ParticleOrder::Given
                    } else {
                        shearlab::dem::simulation::ParticleOrder::MORTON
                    },
                }
            });
            match config.and_then(|c| bench::bench_dem(&c)) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::from(EXIT_FAILURE)
                }
            }
        }
    }
}

/// The queue's settings from `serve`'s options (at least one worker, a lease of a second).
/// Limits of `serve` against hostile or careless use (docs/operations.md#limits).
#[derive(clap::Args)]
struct ServeLimits {
    /// Streams (WebSocket, events) one token may hold open at once.
    #[arg(long, env = "SHEARLAB_MAX_STREAMS_PER_TOKEN", default_value_t = Limits::default().streams_per_token)]
    max_streams_per_token: usize,
    /// Streams the tokens of one lab may hold open at once.
    #[arg(long, env = "SHEARLAB_MAX_STREAMS_PER_LAB", default_value_t = Limits::default().streams_per_lab)]
    max_streams_per_lab: usize,
    /// Heavy reads (series, polar, compare, trajectory, figures, exports) one token may have
    /// answered at once (then 429).
    #[arg(long, env = "SHEARLAB_MAX_HEAVY_READS_PER_TOKEN", default_value_t = Limits::default().heavy_reads_per_token)]
    max_heavy_reads_per_token: usize,
    /// Requests without a valid token one client address may make per minute (then 429).
    #[arg(long, env = "SHEARLAB_BAD_TOKEN_RATE_PER_MINUTE", default_value_t = Limits::default().bad_token_rate_per_minute)]
    bad_token_rate_per_minute: i64,
    /// Largest simulation accepted: particles × replicas × total strain.
    #[arg(long, env = "SHEARLAB_MAX_JOB_PARTICLE_STRAIN", default_value_t = Limits::default().max_job_particle_strain)]
    max_job_particle_strain: f64,
    /// Largest estimated simulation memory accepted, bytes.
    #[arg(long, env = "SHEARLAB_MAX_JOB_MEMORY_BYTES", default_value_t = Limits::default().max_job_memory_bytes)]
    max_job_memory_bytes: f64,
    /// Points a lab may store, unless its own setting says otherwise.
    #[arg(long, env = "SHEARLAB_LAB_MAX_POINTS", default_value_t = Limits::default().lab_max_points)]
    lab_max_points: i64,
    /// Bytes of upload files a lab may store, unless its own setting says otherwise.
    #[arg(long, env = "SHEARLAB_LAB_MAX_UPLOAD_BYTES", default_value_t = Limits::default().lab_max_upload_bytes)]
    lab_max_upload_bytes: i64,
    /// The work one response may do, in points (samples, rows, points read), summed over
    /// the whole response; more is refused with 422 naming the parameter.
    #[arg(long, env = "SHEARLAB_MAX_RESPONSE_POINTS", default_value_t = Limits::default().max_response_points)]
    max_response_points: u64,
    /// Seconds a connection may take to send a request head (and may stay idle between
    /// two requests); then it is closed.
    #[arg(long, env = "SHEARLAB_HEADER_TIMEOUT_SECS", default_value_t = 10)]
    header_timeout_secs: u64,
    /// Connections open at once, all peers together (default 4096); at most the file limit
    /// less 128 descriptors kept for the store.
    #[arg(long, env = "SHEARLAB_MAX_CONNECTIONS")]
    max_connections: Option<usize>,
    /// Connections one peer address may hold open at once.
    #[arg(long, env = "SHEARLAB_MAX_CONNECTIONS_PER_PEER", default_value_t = Limits::default().connections.per_peer)]
    max_connections_per_peer: usize,
    /// Seconds between a WebSocket's pings; a peer silent for two intervals is dropped.
    #[arg(long, env = "SHEARLAB_WS_PING_SECS", default_value_t = 20)]
    ws_ping_secs: u64,
}

/// The files `serve` reads and writes beyond its requests.
#[derive(clap::Args)]
struct ServeFiles {
    /// Directory of initial states a job's `dem.initial` may name (relative to it; no way
    /// out through `..` or symlinks). Without it, jobs from the API cannot read files.
    #[arg(long, env = "SHEARLAB_INITIAL_STATES_DIR")]
    initial_states_dir: Option<PathBuf>,
    /// Largest `dem.initial` file read, bytes (at most 1 GiB).
    #[arg(long, env = "SHEARLAB_MAX_INITIAL_STATE_BYTES", default_value_t = shearlab::dem::initial::DEFAULT_MAX_BYTES)]
    max_initial_state_bytes: u64,
    /// Cap on the database file, in pages of 4096 bytes (SQLite's `max_page_count`): a
    /// disk quota for the store; writes past it fail as on a full disk (docs/operations.md).
    #[arg(long, env = "SHEARLAB_MAX_DB_PAGES")]
    max_db_pages: Option<u64>,
    /// Bytes of the disk reserve kept beside the database (`<db>-reserve`): room a full
    /// filesystem gives back for a job's end record, a cancel and a deletion
    /// (docs/operations.md). 0: none.
    #[arg(long, env = "SHEARLAB_DISK_RESERVE_BYTES", default_value_t = shearlab::store::DEFAULT_DISK_RESERVE_BYTES)]
    disk_reserve_bytes: u64,
}

impl ServeLimits {
    fn into_limits(self) -> Limits {
        Limits {
            streams_per_token: self.max_streams_per_token.max(1),
            streams_per_lab: self.max_streams_per_lab.max(1),
            heavy_reads_per_token: self.max_heavy_reads_per_token.max(1),
            bad_token_rate_per_minute: self.bad_token_rate_per_minute.max(1),
            max_job_particle_strain: self.max_job_particle_strain,
            max_job_memory_bytes: self.max_job_memory_bytes,
            lab_max_points: self.lab_max_points,
            lab_max_upload_bytes: self.lab_max_upload_bytes,
            max_response_points: self.max_response_points.max(1),
            connections: shearlab::api::listener::ConnectionLimits {
                head_timeout: server::seconds(self.header_timeout_secs.max(1)),
                per_peer: self.max_connections_per_peer.max(1),
                total: self.max_connections,
                ws_ping: server::seconds(self.ws_ping_secs.max(1)),
            },
            ..Limits::default()
        }
    }
}

fn queue_config(workers: Option<usize>, lease_secs: u64, grace_secs: u64) -> QueueConfig {
    let mut queue = QueueConfig::default();
    if let Some(w) = workers {
        queue.workers = w.max(1);
    }
    queue.lease = server::seconds(lease_secs.max(1));
    queue.grace = server::seconds(grace_secs);
    queue
}

/// How `convert` reads a file, from its options (an unreadable `--columns` is the error).
fn conversion_options(
    theta_deg: Vec<f64>,
    rotation_at_s: Option<f64>,
    eta12_ss_pa_s: Option<f64>,
    decimal: Option<String>,
    columns: Option<String>,
    force_axes: Option<String>,
    encoding: Option<String>,
) -> Result<shearlab::experiment::convert::Options, String> {
    let columns =
        shearlab::experiment::columns::ColumnMap::parse(columns.as_deref().unwrap_or_default())
            .map_err(|e| e.to_string())?;
    Ok(shearlab::experiment::convert::Options {
        theta_deg,
        rotation_at_s,
        eta12_ss_pa_s,
        decimal: decimal
            .as_deref()
            .and_then(shearlab::experiment::table::Decimal::parse)
            .flatten(),
        columns,
        force_axes: force_axes
            .as_deref()
            .and_then(shearlab::experiment::columns::ForceAxes::parse),
        encoding: encoding
            .as_deref()
            .and_then(shearlab::experiment::decode::Encoding::parse),
        program: None,
        preshear_block: None,
        rotation_block: None,
    })
}

/// Run a store command to completion: its report on stdout, or its error on stderr.
pub(crate) fn in_runtime<E: std::fmt::Display>(
    task: impl std::future::Future<Output = Result<String, E>>,
) -> ExitCode {
    let runtime = match runtime() {
        Ok(rt) => rt,
        Err(code) => return code,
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

/// A runtime for a store or server command, or the error that it could not start.
fn runtime() -> Result<tokio::runtime::Runtime, ExitCode> {
    tokio::runtime::Runtime::new().map_err(|e| {
        eprintln!("error: cannot start the runtime: {e}");
        ExitCode::from(EXIT_FAILURE)
    })
}
