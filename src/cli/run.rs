//! `shearlab run`: a job file run locally, its series printed (CSV or JSON) or written
//! atomically to a file, with a progress bar for simulations and resumable checkpoints.

use std::fs;
use std::io::{self, BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use shearlab::engine::{self, Report};
use shearlab::job::{self, JobSpec};
use shearlab::model::JamPhase;
use shearlab::output;

use super::{EXIT_FAILURE, EXIT_INVALID, EXIT_JAMMED, Format};

pub fn run(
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
    // A state file is read and its contents pinned (`dem.initial_sha256`), as a server does.
    let parsed = job::parse(&text).and_then(|spec| {
        shearlab::dem::initial::pin(
            spec,
            &shearlab::dem::initial::InitialStates::working_directory(),
        )
        .map(|(spec, _)| spec)
    });
    let spec = match parsed {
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
    // A model job's CSV is written while its angles are solved (output::stream_csv).
    if matches!(format, Format::Csv) && spec.kind == shearlab::job::Kind::Gw {
        return run_streamed(&spec, out);
    }
    let mut progress = ProgressBar::new(style, checkpoint_dir);
    // A CSV shows the series only: its features are not computed (engine::Needs).
    let needs = match format {
        Format::Csv => engine::Needs::SERIES,
        Format::Json => engine::Needs::EVERYTHING,
    };
    let never = std::sync::atomic::AtomicBool::new(false);
    let result = engine::run_needing(&spec, &mut progress, &resume, &never, needs);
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
    exit_status(&report)
}

/// A model job's CSV streamed to `out` (or stdout) as its angles are solved: into a file
/// beside the target, renamed only when complete.
fn run_streamed(spec: &shearlab::job::Job, out: Option<&Path>) -> ExitCode {
    match write_to(out, |w| output::stream_csv(spec, w)) {
        Ok(report) => exit_status(&report),
        // The reader has gone (`| head`): the run stopped there; the jams of the angles it
        // had done are still reported.
        Err(output::StreamError::Write { error, report })
            if error.kind() == io::ErrorKind::BrokenPipe =>
        {
            report.map_or(ExitCode::SUCCESS, |report| exit_status(&report))
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

/// The jams on stderr, and the exit status they give.
fn exit_status(report: &Report) -> ExitCode {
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
    write_to(out, |w| match format {
        Format::Csv => output::write_csv(report, w),
        Format::Json => output::write_json(spec, report, w),
    })
}

/// `write` to stdout, or to `out` atomically: beside the target and renamed once complete,
/// so that a failed run never leaves a partial file.
fn write_to<R, E: From<io::Error>>(
    out: Option<&Path>,
    write: impl FnOnce(&mut dyn Write) -> Result<R, E>,
) -> Result<R, E> {
    match out {
        None => {
            let stdout = io::stdout();
            let mut w = BufWriter::new(stdout.lock());
            let written = write(&mut w)?;
            w.flush()?;
            Ok(written)
        }
        Some(path) => {
            let tmp = path.with_extension("partial");
            let result = (|| {
                let mut w = BufWriter::new(fs::File::create(&tmp)?);
                let written = write(&mut w)?;
                w.into_inner().map_err(|e| e.into_error())?.sync_all()?;
                fs::rename(&tmp, path)?;
                Ok(written)
            })();
            if result.is_err() {
                let _ = fs::remove_file(&tmp);
            }
            result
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
