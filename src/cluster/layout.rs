//! The shared folder of a cluster job (`--slurm-dir DIR`), read by the server and written by
//! the tasks on the nodes; synchronous file I/O only (the track command has no runtime).
//!
//! ```text
//! DIR/jobs/<job id>/spec.json                      the canonical spec (written once, before any task)
//! DIR/jobs/<job id>/initial.state                  a copy of the checked `dem.initial` file, if any
//! DIR/jobs/<job id>/slurm/<submission>.sh          the batch script of each submission
//! DIR/jobs/<job id>/logs/<submission>_<array id>_<task>.out   the tasks' stdout and stderr
//! DIR/jobs/<job id>/tracks/replica<r>/<track>/samples.f64   the samples, 14 little-endian f64 per output
//! DIR/jobs/<job id>/tracks/replica<r>/<track>/committed     how many samples are complete (decimal)
//! DIR/jobs/<job id>/tracks/replica<r>/<track>/checkpoint.bin the latest checkpoint
//! DIR/jobs/<job id>/tracks/replica<r>/<track>/done.json     the track ended (steps, times, host;
//!                                                  `made_by_job` for a stored preshear state)
//! DIR/jobs/<job id>/tracks/replica<r>/<track>/error.json    the track stopped on a simulation error
//! ```
//!
//! `<track>` is `preshear` or `angle<a>` ([`Track::name`]). Every file but `samples.f64` is
//! written under a temporary name and renamed, so a reader sees the old or the new file,
//! never a part. `samples.f64` is append-only (record k at byte 112·k, rewritten with the
//! same bytes by a resumed task: the simulation is deterministic), and `committed` is
//! replaced after the records it counts are written and flushed: a reader reads `committed`
//! first and then only that many records. On NFS this relies on close-to-open consistency
//! (the reader opens both files afresh at every poll).

use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::dem::job::Sample;
use crate::job::plan::Track;

/// The copy of a job's `dem.initial` file in its folder.
pub const INITIAL_STATE: &str = "initial.state";

/// Numbers in one sample record.
pub const RECORD_VALUES: usize = 14;

/// Bytes of one sample record (14 f64).
pub const RECORD: usize = RECORD_VALUES * 8;

/// A sample's 14 numbers in record order: η12, η32, η12_h, η12_c, η32_h, η32_c, ξ, the
/// fabric (11, 22, 33, 12, 13, 23), the flow's direction.
pub fn sample_values(s: &Sample) -> [f64; RECORD_VALUES] {
    let f = s.fabric;
    [
        s.eta12,
        s.eta32,
        s.eta12_h,
        s.eta12_c,
        s.eta32_h,
        s.eta32_c,
        s.xi,
        f[0],
        f[1],
        f[2],
        f[3],
        f[4],
        f[5],
        s.direction_deg,
    ]
}

/// The sample of a record's numbers ([`sample_values`] read back).
pub fn sample_of(v: &[f64; RECORD_VALUES]) -> Sample {
    Sample {
        eta12: v[0],
        eta32: v[1],
        eta12_h: v[2],
        eta12_c: v[3],
        eta32_h: v[4],
        eta32_c: v[5],
        xi: v[6],
        fabric: [v[7], v[8], v[9], v[10], v[11], v[12]],
        direction_deg: v[13],
    }
}

/// The folder of one job inside the shared `DIR`.
pub fn job_dir(root: &Path, job_id: &str) -> PathBuf {
    root.join("jobs").join(job_id)
}

/// The files of one track inside a job's folder.
#[derive(Debug, Clone)]
pub struct TrackFiles {
    pub dir: PathBuf,
}

impl TrackFiles {
    pub fn new(job_dir: &Path, track: Track) -> TrackFiles {
        TrackFiles {
            dir: job_dir.join("tracks").join(track.name()),
        }
    }

    pub fn samples(&self) -> PathBuf {
        self.dir.join("samples.f64")
    }
    pub fn committed(&self) -> PathBuf {
        self.dir.join("committed")
    }
    pub fn checkpoint(&self) -> PathBuf {
        self.dir.join("checkpoint.bin")
    }
    pub fn done(&self) -> PathBuf {
        self.dir.join("done.json")
    }
    pub fn error(&self) -> PathBuf {
        self.dir.join("error.json")
    }

    /// Samples complete so far (0 when nothing was written).
    pub fn committed_count(&self) -> io::Result<usize> {
        match fs::read_to_string(self.committed()) {
            Ok(text) => text.trim().parse().map_err(|_| {
                io::Error::new(
                    io::ErrorKind::InvalidData,
                    format!("{}: not a count: {text:?}", self.committed().display()),
                )
            }),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(0),
            Err(e) => Err(e),
        }
    }

    /// Samples `from..` up to the committed count.
    pub fn read_samples(&self, from: usize) -> io::Result<Vec<Sample>> {
        let committed = self.committed_count()?;
        if committed <= from {
            return Ok(Vec::new());
        }
        let mut file = File::open(self.samples())?;
        file.seek(SeekFrom::Start((from * RECORD) as u64))?;
        let mut bytes = vec![0u8; (committed - from) * RECORD];
        file.read_exact(&mut bytes)?;
        Ok(bytes
            .chunks_exact(RECORD)
            .map(|r| {
                let mut s = [0.0; RECORD_VALUES];
                for (c, v) in s.iter_mut().enumerate() {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(&r[c * 8..c * 8 + 8]);
                    *v = f64::from_le_bytes(b);
                }
                sample_of(&s)
            })
            .collect())
    }

    pub fn read_done(&self) -> io::Result<Option<TrackDone>> {
        read_json(&self.done())
    }

    pub fn read_error(&self) -> io::Result<Option<TrackFailure>> {
        read_json(&self.error())
    }

    pub fn read_checkpoint(&self) -> io::Result<Option<Vec<u8>>> {
        match fs::read(self.checkpoint()) {
            Ok(b) => Ok(Some(b)),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(e),
        }
    }
}

/// Written by a task when its track ended.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrackDone {
    pub track: String,
    pub samples: usize,
    pub steps: u64,
    /// Restored from its own checkpoint (a resubmitted task).
    pub resumed: bool,
    pub wall_s: f64,
    pub cpu_s: f64,
    pub host: String,
    /// `SLURM_ARRAY_JOB_ID`, `SLURM_ARRAY_TASK_ID`, `SLURM_JOB_ID` of the task, if any.
    pub slurm_array_job_id: Option<String>,
    pub slurm_array_task_id: Option<String>,
    pub slurm_job_id: Option<String>,
    /// A preshear not run at all: the server wrote the lab's stored state of this
    /// preshear (`job::reuse`) as its end, made by this job.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub made_by_job: Option<String>,
}

/// Written by a task whose simulation stopped on an error (deterministic: not retried).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrackFailure {
    pub track: String,
    pub message: String,
    pub host: String,
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> io::Result<Option<T>> {
    match fs::read(path) {
        Ok(b) => serde_json::from_slice(&b).map(Some).map_err(|e| {
            io::Error::new(
                io::ErrorKind::InvalidData,
                format!("{}: {e}", path.display()),
            )
        }),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e),
    }
}

/// Write `bytes` to `path` under a temporary name in the same folder, flush, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    fs::create_dir_all(dir)?;
    let name = path
        .file_name()
        .map_or("file".into(), |n| n.to_string_lossy());
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    fs::rename(&tmp, path)
}

/// A track's writer: samples appended at their output index, then the committed count.
pub struct SampleWriter {
    files: TrackFiles,
    file: File,
    committed: usize,
}

impl SampleWriter {
    pub fn open(files: TrackFiles) -> io::Result<SampleWriter> {
        fs::create_dir_all(&files.dir)?;
        let committed = files.committed_count()?;
        let file = OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(files.samples())?;
        Ok(SampleWriter {
            files,
            file,
            committed,
        })
    }

    /// Write output `k`'s sample (the same bytes again for an output already committed).
    pub fn write(&mut self, k: usize, sample: &Sample) -> io::Result<()> {
        let mut bytes = [0u8; RECORD];
        for (c, v) in sample_values(sample).iter().enumerate() {
            bytes[c * 8..c * 8 + 8].copy_from_slice(&v.to_le_bytes());
        }
        self.file.seek(SeekFrom::Start((k * RECORD) as u64))?;
        self.file.write_all(&bytes)?;
        if k + 1 > self.committed {
            self.file.sync_data()?;
            write_atomic(&self.files.committed(), (k + 1).to_string().as_bytes())?;
            self.committed = k + 1;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_read_back_bit_for_bit_up_to_the_committed_count() {
        let root = std::env::temp_dir().join(format!("shearlab-layout-{}", uuid::Uuid::new_v4()));
        let files = TrackFiles::new(
            &root,
            Track::Branch {
                replica: 1,
                angle: 0,
            },
        );
        assert_eq!(files.committed_count().unwrap(), 0);
        assert!(files.read_samples(0).unwrap().is_empty());
        let mut w = SampleWriter::open(files.clone()).unwrap();
        let a: [f64; RECORD_VALUES] = std::array::from_fn(|i| (i as f64 + 0.1).sqrt() * -1e-300);
        let b: [f64; RECORD_VALUES] =
            std::array::from_fn(|i| f64::from_bits(0x3ff0_0000_0000_0001 + i as u64));
        w.write(0, &sample_of(&a)).unwrap();
        w.write(1, &sample_of(&b)).unwrap();
        // A resumed task writes output 0 again: nothing moves.
        let mut w = SampleWriter::open(files.clone()).unwrap();
        w.write(0, &sample_of(&a)).unwrap();
        assert_eq!(files.committed_count().unwrap(), 2);
        let read = files.read_samples(0).unwrap();
        assert_eq!(read.len(), 2);
        let (r0, r1) = (sample_values(&read[0]), sample_values(&read[1]));
        for (x, y) in r0.iter().chain(&r1).zip(a.iter().chain(&b)) {
            assert_eq!(x.to_bits(), y.to_bits());
        }
        assert_eq!(
            sample_values(&files.read_samples(1).unwrap()[0]).map(f64::to_bits),
            b.map(f64::to_bits)
        );
        assert!(files.read_samples(2).unwrap().is_empty());
        // Bytes beyond the committed count (a task killed mid-write) are not read.
        std::fs::OpenOptions::new()
            .append(true)
            .open(files.samples())
            .unwrap()
            .write_all(&[7u8; 50])
            .unwrap();
        assert_eq!(files.read_samples(0).unwrap().len(), 2);
        std::fs::remove_dir_all(&root).unwrap();
    }
}
