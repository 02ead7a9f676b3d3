//! `shearlab track`: one track of a simulation job run on a compute node from the job's
//! folder in the shared `DIR` ([`super::layout`]): its spec, its own latest checkpoint (a
//! resubmitted task resumes there) and, for a branch, its replica's preshear checkpoint.
//! Samples stream into the folder as they come, checkpoints replace each other atomically,
//! and `done.json` (or `error.json` for a simulation error) says how it ended.

use std::io;
use std::ops::ControlFlow;
use std::path::Path;
use std::time::Instant;

use super::layout::{SampleWriter, TrackDone, TrackFailure, TrackFiles, write_atomic};
use crate::dem::job::{TrackObserver, run_track};
use crate::job::plan::Track;

#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// The folder's files could not be read or written.
    #[error("{0}")]
    Io(String),
    /// The spec or the track does not make sense (a wrong folder, another version).
    #[error("{0}")]
    Invalid(String),
    /// The simulation stopped (recorded in `error.json`).
    #[error("simulation: {0}")]
    Simulation(String),
}

fn io_err(what: &str, path: &Path, e: io::Error) -> TrackError {
    TrackError::Io(format!("{what} {}: {e}", path.display()))
}

struct FolderObserver {
    writer: SampleWriter,
    files: TrackFiles,
    failed: Option<TrackError>,
}

impl TrackObserver for FolderObserver {
    fn sample(&mut self, k: usize, sample: &[f64; 13]) -> ControlFlow<()> {
        match self.writer.write(k, sample) {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => {
                self.failed = Some(io_err("writing a sample to", &self.files.samples(), e));
                ControlFlow::Break(())
            }
        }
    }

    fn checkpoint(&mut self, _strain: f64, data: Vec<u8>) {
        if let Err(e) = write_atomic(&self.files.checkpoint(), &data) {
            // A lost checkpoint costs recomputation after a failure, not data; but a track
            // whose last checkpoint is missing cannot be branched from: fail then.
            self.failed
                .get_or_insert(io_err("writing", &self.files.checkpoint(), e));
        }
    }
}

/// Run `track` of the job in `job_dir`; returns what `done.json` records.
pub fn run(job_dir: &Path, track: Track) -> Result<TrackDone, TrackError> {
    let wall = Instant::now();
    let cpu = cpu_time::ProcessTime::try_now().ok();
    let spec_path = job_dir.join("spec.json");
    let text = std::fs::read_to_string(&spec_path).map_err(|e| io_err("reading", &spec_path, e))?;
    let job = crate::job::parse(&text)
        .map_err(|e| TrackError::Invalid(format!("{}: {e}", spec_path.display())))?;
    let plan = job
        .plan()
        .dem()
        .ok_or_else(|| TrackError::Invalid(format!("{}: not a simulation", spec_path.display())))?;
    if track.replica() >= plan.replicas.asked {
        return Err(TrackError::Invalid(format!(
            "track {track}: the job has {} replicas",
            plan.replicas.asked
        )));
    }
    let files = TrackFiles::new(job_dir, track);
    let resume = files
        .read_checkpoint()
        .map_err(|e| io_err("reading", &files.checkpoint(), e))?;
    let preshear = match track {
        Track::Preshear { .. } => None,
        Track::Branch { replica, .. } => {
            let pre = TrackFiles::new(job_dir, Track::Preshear { replica });
            let done = pre
                .read_done()
                .map_err(|e| io_err("reading", &pre.done(), e))?;
            if done.is_none() {
                return Err(TrackError::Invalid(format!(
                    "track {track}: its preshear has not finished ({} missing)",
                    pre.done().display()
                )));
            }
            pre.read_checkpoint()
                .map_err(|e| io_err("reading", &pre.checkpoint(), e))?
        }
    };
    let writer =
        SampleWriter::open(files.clone()).map_err(|e| io_err("opening", &files.samples(), e))?;
    let mut observer = FolderObserver {
        writer,
        files: files.clone(),
        failed: None,
    };
    let host = crate::provenance::host();
    let ended = run_track(plan, job.hash(), track, resume, preshear, &mut observer);
    if let Some(e) = observer.failed {
        return Err(e);
    }
    let end = match ended {
        Ok(end) => end,
        Err(e) => {
            let failure = TrackFailure {
                track: track.name(),
                message: e.to_string(),
                host,
            };
            let bytes = serde_json::to_vec_pretty(&failure).unwrap_or_default();
            write_atomic(&files.error(), &bytes)
                .map_err(|e| io_err("writing", &files.error(), e))?;
            return Err(TrackError::Simulation(e.to_string()));
        }
    };
    if end.stopped {
        return Err(TrackError::Io(format!(
            "track {track} stopped before its end"
        )));
    }
    let env = |k: &str| std::env::var(k).ok();
    let done = TrackDone {
        track: track.name(),
        samples: end.samples,
        steps: end.steps,
        resumed: end.resumed,
        wall_s: wall.elapsed().as_secs_f64(),
        cpu_s: cpu
            .and_then(|c| c.try_elapsed().ok())
            .map_or(0.0, |d| d.as_secs_f64()),
        host,
        slurm_array_job_id: env("SLURM_ARRAY_JOB_ID"),
        slurm_array_task_id: env("SLURM_ARRAY_TASK_ID"),
        slurm_job_id: env("SLURM_JOB_ID"),
    };
    let bytes = serde_json::to_vec_pretty(&done).unwrap_or_default();
    write_atomic(&files.done(), &bytes).map_err(|e| io_err("writing", &files.done(), e))?;
    Ok(done)
}
