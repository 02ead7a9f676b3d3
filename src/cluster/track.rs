//! `shearlab track`: one track of a simulation job run on a compute node from the job's
//! folder in the shared `DIR` ([`super::layout`]): its spec, its own latest checkpoint (a
//! resubmitted task resumes there) and, for a branch, its replica's preshear checkpoint.
//! Samples stream into the folder as they come, checkpoints replace each other atomically,
//! and `done.json` (or `error.json` for a simulation error) says how it ended.

use std::io;
use std::path::Path;
use std::time::Instant;

use std::sync::atomic::{AtomicBool, Ordering};

use super::layout::{SampleWriter, TrackDone, TrackFailure, TrackFiles, write_atomic};
use crate::dem::job::{Sample, Start, TrackContext, TrackSink, run_track};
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

struct FolderSink<'a> {
    writer: SampleWriter,
    files: TrackFiles,
    failed: Option<TrackError>,
    samples: usize,
    /// Raised on a write failure: the track stops at its next output.
    stop: &'a AtomicBool,
}

impl TrackSink for FolderSink<'_> {
    fn sample(&mut self, index: usize, sample: Sample) {
        self.samples = index + 1;
        if let Err(e) = self.writer.write(index, &sample) {
            self.failed
                .get_or_insert(io_err("writing a sample to", &self.files.samples(), e));
            self.stop.store(true, Ordering::Relaxed);
        }
    }

    fn overlap(&mut self, _overlap: f64) {}

    fn checkpoint(&mut self, _strain: f64, data: Vec<u8>) {
        if let Err(e) = write_atomic(&self.files.checkpoint(), &data) {
            // A branch cannot start without its preshear's last checkpoint, and a resubmitted
            // task would start over: stop rather than go on without it.
            self.failed
                .get_or_insert(io_err("writing", &self.files.checkpoint(), e));
            self.stop.store(true, Ordering::Relaxed);
        }
    }
}

/// Run `track` of the job in `job_dir`; returns what `done.json` records.
pub fn run(job_dir: &Path, track: Track) -> Result<TrackDone, TrackError> {
    let wall = Instant::now();
    let cpu = cpu_time::ProcessTime::try_now().ok();
    let spec_path = job_dir.join("spec.json");
    let text = std::fs::read_to_string(&spec_path).map_err(|e| io_err("reading", &spec_path, e))?;
    let mut job = crate::job::parse(&text)
        .map_err(|e| TrackError::Invalid(format!("{}: {e}", spec_path.display())))?;
    // The server copied the checked state file next to the spec.
    let initial = job_dir.join(crate::cluster::layout::INITIAL_STATE);
    if initial.is_file() {
        job.locate_initial(initial.to_string_lossy().into_owned());
    }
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
            let bytes = pre
                .read_checkpoint()
                .map_err(|e| io_err("reading", &pre.checkpoint(), e))?;
            Some(bytes.ok_or_else(|| {
                TrackError::Invalid(format!(
                    "track {track}: its preshear has no checkpoint ({} missing)",
                    pre.checkpoint().display()
                ))
            })?)
        }
    };
    let context =
        TrackContext::new(plan, job.hash()).map_err(|e| TrackError::Simulation(e.to_string()))?;
    let writer =
        SampleWriter::open(files.clone()).map_err(|e| io_err("opening", &files.samples(), e))?;
    let stop = AtomicBool::new(false);
    let mut sink = FolderSink {
        writer,
        files: files.clone(),
        failed: None,
        samples: 0,
        stop: &stop,
    };
    let host = crate::provenance::host();
    let ended = match &preshear {
        None => run_track(
            &context,
            track,
            Start::Packing,
            resume.as_deref(),
            &mut sink,
            &stop,
        ),
        Some(bytes) => context.presheared(track.replica(), bytes).and_then(|pre| {
            run_track(
                &context,
                track,
                Start::Presheared(&pre),
                resume.as_deref(),
                &mut sink,
                &stop,
            )
        }),
    };
    if let Some(e) = sink.failed {
        return Err(e);
    }
    let end = match ended {
        Ok(Some(end)) => end,
        Ok(None) => {
            return Err(TrackError::Io(format!(
                "track {track} stopped before its end"
            )));
        }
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
    let env = |k: &str| std::env::var(k).ok();
    let done = TrackDone {
        track: track.name(),
        samples: sink.samples,
        steps: end.state.steps,
        resumed: end.resumed,
        wall_s: wall.elapsed().as_secs_f64(),
        cpu_s: cpu
            .and_then(|c| c.try_elapsed().ok())
            .map_or(0.0, |d| d.as_secs_f64()),
        host,
        slurm_array_job_id: env("SLURM_ARRAY_JOB_ID"),
        slurm_array_task_id: env("SLURM_ARRAY_TASK_ID"),
        slurm_job_id: env("SLURM_JOB_ID"),
        made_by_job: None,
    };
    let bytes = serde_json::to_vec_pretty(&done).unwrap_or_default();
    write_atomic(&files.done(), &bytes).map_err(|e| io_err("writing", &files.done(), e))?;
    Ok(done)
}
