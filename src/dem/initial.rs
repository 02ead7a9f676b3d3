//! Where a simulation's `dem.initial` state file may come from, and reading it in bounded
//! memory. The CLI (`shearlab run`) reads the path it is given, relative to its working
//! directory; a server reads only files inside its operator's `--initial-states-dir`
//! (none by default: the API then refuses `dem.initial`), after canonicalising the path
//! (no `..`, no symlink out of the directory), and only regular files no larger than its
//! `--max-initial-state-bytes`. Every read stops at a byte bound, so `/dev/zero` or a
//! growing file cannot exhaust memory.

use std::io::Read;
use std::path::{Path, PathBuf};

/// Largest state file any reader accepts (the server's own limit may be lower). An LF_DEM
/// binary restart of 10⁵ particles with their contacts is ≈ 10 MB.
pub const HARD_MAX_BYTES: u64 = 1 << 30;

/// The server's default limit on a state file's size.
pub const DEFAULT_MAX_BYTES: u64 = 64 << 20;

/// Which `dem.initial` paths a runner may read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    /// Any path, relative to the working directory (the CLI: the user names their own files).
    WorkingDirectory,
    /// Only files inside this directory (canonical: absolute, symlinks resolved).
    Directory(PathBuf),
    /// No files at all (a server without `--initial-states-dir`).
    Refused,
}

/// The policy for `dem.initial`: where files may be and how large they may be.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InitialStates {
    pub source: Source,
    /// Largest file read, bytes (at most [`HARD_MAX_BYTES`]).
    pub max_bytes: u64,
}

impl Default for InitialStates {
    /// A server's default: no state files.
    fn default() -> Self {
        InitialStates {
            source: Source::Refused,
            max_bytes: DEFAULT_MAX_BYTES,
        }
    }
}

/// Why a state file is not read. The messages say what to change; the caller names the
/// field (`dem.initial`).
#[derive(Debug, thiserror::Error)]
pub enum InitialError {
    #[error(
        "this server reads no state files (its operator enables them with \
         --initial-states-dir DIR; files are then named relative to DIR)"
    )]
    Refused,
    #[error("cannot read {path}: no such file{place}")]
    NotFound { path: String, place: &'static str },
    #[error("{path:?} leads out of the initial-states directory (through `..` or a symlink)")]
    Escapes { path: String },
    #[error("{path:?} is not a regular file")]
    NotRegular { path: String },
    #[error("{path:?} is larger than the limit of {max} bytes (--max-initial-state-bytes)")]
    TooLarge { path: String, max: u64 },
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("the initial-states directory {dir}: {source}")]
    Directory { dir: String, source: std::io::Error },
}

impl InitialStates {
    /// The CLI's policy: any path the user gives, the hard size bound.
    pub fn working_directory() -> Self {
        InitialStates {
            source: Source::WorkingDirectory,
            max_bytes: HARD_MAX_BYTES,
        }
    }

    /// A server's policy: files inside `dir` (checked to be a directory now), or none.
    pub fn confined(dir: Option<&Path>, max_bytes: u64) -> Result<Self, InitialError> {
        let source = match dir {
            None => Source::Refused,
            Some(dir) => {
                let failed = |source| InitialError::Directory {
                    dir: dir.display().to_string(),
                    source,
                };
                let canonical = dir.canonicalize().map_err(failed)?;
                if !canonical.is_dir() {
                    return Err(failed(std::io::Error::other("not a directory")));
                }
                Source::Directory(canonical)
            }
        };
        Ok(InitialStates {
            source,
            max_bytes: max_bytes.min(HARD_MAX_BYTES),
        })
    }

    /// The file `path` names under this policy, checked: inside the directory once every
    /// symlink is resolved, a regular file, within the size limit.
    pub fn resolve(&self, path: &str) -> Result<PathBuf, InitialError> {
        let missing = || InitialError::NotFound {
            path: path.into(),
            place: match self.source {
                Source::Directory(_) => " in the initial-states directory",
                _ => "",
            },
        };
        let file = match &self.source {
            Source::Refused => return Err(InitialError::Refused),
            Source::WorkingDirectory => PathBuf::from(path),
            Source::Directory(dir) => {
                let joined = dir.join(path);
                let canonical = joined.canonicalize().map_err(|e| match e.kind() {
                    std::io::ErrorKind::NotFound => missing(),
                    _ => InitialError::Io {
                        path: path.into(),
                        source: e,
                    },
                })?;
                if !canonical.starts_with(dir) {
                    return Err(InitialError::Escapes { path: path.into() });
                }
                canonical
            }
        };
        let meta = std::fs::metadata(&file).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => missing(),
            _ => InitialError::Io {
                path: path.into(),
                source: e,
            },
        })?;
        if !meta.is_file() {
            return Err(InitialError::NotRegular { path: path.into() });
        }
        if meta.len() > self.max_bytes {
            return Err(InitialError::TooLarge {
                path: path.into(),
                max: self.max_bytes,
            });
        }
        Ok(file)
    }

    /// Read the file `path` names: [`resolve`](Self::resolve), then at most `max_bytes`
    /// (a file that grew past the limit since is refused, never read to its end).
    pub fn read(&self, path: &str) -> Result<Vec<u8>, InitialError> {
        let file = self.resolve(path)?;
        let io = |source| InitialError::Io {
            path: path.into(),
            source,
        };
        let opened = std::fs::File::open(&file).map_err(io)?;
        // The file opened may not be the one checked (replaced meanwhile): check it again.
        let meta = opened.metadata().map_err(io)?;
        if !meta.is_file() {
            return Err(InitialError::NotRegular { path: path.into() });
        }
        let mut bytes = Vec::with_capacity(meta.len().min(self.max_bytes) as usize);
        opened
            .take(self.max_bytes + 1)
            .read_to_end(&mut bytes)
            .map_err(io)?;
        if bytes.len() as u64 > self.max_bytes {
            return Err(InitialError::TooLarge {
                path: path.into(),
                max: self.max_bytes,
            });
        }
        Ok(bytes)
    }
}

/// Check a job's `dem.initial` against `states` and point its plan at the checked file (a
/// job without one passes unchanged).
pub fn confine(job: &mut crate::job::Job, states: &InitialStates) -> Result<(), InitialError> {
    let Some(path) = job.spec().dem.as_ref().and_then(|d| d.initial.clone()) else {
        return Ok(());
    };
    let file = states.resolve(&path)?;
    job.locate_initial(file.to_string_lossy().into_owned());
    Ok(())
}

/// SHA-256 (hex) of a state file's contents (`dem.initial_sha256`).
pub fn sha256(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    hex::encode(Sha256::digest(bytes))
}

/// Check a job's `dem.initial` against `states`, read it, and pin its contents: the job
/// comes back with `dem.initial_sha256` set to the SHA-256 of the bytes read (so its content
/// hash and its preshear key name the contents; a run whose file changed since fails) and
/// its plan pointed at the checked file, with the file's particle count. A job without a
/// file passes unchanged (`None`). Refused, naming the field: a file `states` does not
/// allow, one that is not an LF_DEM configuration or restart state, a volume fraction other
/// than `phi`, and contents other than a given `dem.initial_sha256`.
pub fn pin(
    job: crate::job::Job,
    states: &InitialStates,
) -> Result<(crate::job::Job, Option<usize>), crate::job::JobError> {
    use crate::job::{FieldError, JobError};
    let Some(d) = job.spec().dem.as_ref() else {
        return Ok((job, None));
    };
    let Some(path) = d.initial.clone() else {
        return Ok((job, None));
    };
    let refuse = |field: &str, message: String| {
        JobError::Invalid(vec![FieldError {
            path: field.into(),
            message,
        }])
    };
    let bytes = states
        .read(&path)
        .map_err(|e| refuse("dem.initial", e.to_string()))?;
    let sha = sha256(&bytes);
    if let Some(given) = &d.initial_sha256
        && *given != sha
    {
        return Err(refuse(
            "dem.initial_sha256",
            format!("{path:?} has sha-256 {sha}, not {given}: the file is not the one meant"),
        ));
    }
    let (particles, phi) = crate::dem::job::initial_summary(&path, &bytes).map_err(|e| {
        let m = e.to_string();
        refuse(
            "dem.initial",
            m.strip_prefix("dem.initial: ").unwrap_or(&m).to_string(),
        )
    })?;
    if (phi - job.phi).abs() > 1e-3 {
        return Err(refuse(
            "phi",
            format!(
                "{} differs from the volume fraction {phi} of dem.initial {path}",
                job.phi
            ),
        ));
    }
    let mut spec = job.into_spec();
    if let Some(d) = spec.dem.as_mut() {
        d.initial_sha256 = Some(sha);
    }
    let mut job = spec.into_valid()?;
    confine(&mut job, states).map_err(|e| refuse("dem.initial", e.to_string()))?;
    Ok((job, Some(particles)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir_with(files: &[(&str, &[u8])]) -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        for (name, bytes) in files {
            std::fs::write(dir.path().join(name), bytes).unwrap();
        }
        dir
    }

    #[test]
    fn a_server_without_a_directory_reads_nothing() {
        let states = InitialStates::default();
        assert!(matches!(states.read("a.dat"), Err(InitialError::Refused)));
    }

    #[test]
    fn files_inside_the_directory_are_read_whole() {
        let dir = dir_with(&[("a.dat", b"# np1 np2\n")]);
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        std::fs::write(dir.path().join("sub/b.dat"), b"xyz").unwrap();
        let states = InitialStates::confined(Some(dir.path()), 100).unwrap();
        assert_eq!(states.read("a.dat").unwrap(), b"# np1 np2\n");
        assert_eq!(states.read("sub/b.dat").unwrap(), b"xyz");
        assert!(matches!(
            states.read("missing.dat"),
            Err(InitialError::NotFound { .. })
        ));
    }

    #[test]
    fn dot_dot_and_symlinks_out_of_the_directory_are_refused() {
        let outside = dir_with(&[("secret", b"x")]);
        let dir = dir_with(&[("a.dat", b"x")]);
        std::os::unix::fs::symlink(outside.path().join("secret"), dir.path().join("link")).unwrap();
        std::os::unix::fs::symlink(dir.path().join("a.dat"), dir.path().join("inside")).unwrap();
        let states = InitialStates::confined(Some(dir.path()), 100).unwrap();
        let secret = format!(
            "../{}/secret",
            outside.path().file_name().unwrap().to_str().unwrap()
        );
        assert!(matches!(
            states.read(&secret),
            Err(InitialError::Escapes { .. })
        ));
        assert!(matches!(
            states.read("link"),
            Err(InitialError::Escapes { .. })
        ));
        // A link that stays inside is the file it points at.
        assert_eq!(states.read("inside").unwrap(), b"x");
    }

    #[test]
    fn devices_directories_and_oversized_files_are_refused() {
        let dir = dir_with(&[("big.dat", &[b'#'; 101]), ("ok.dat", &[b'#'; 100])]);
        std::os::unix::fs::symlink("/dev/zero", dir.path().join("zero")).unwrap();
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        let states = InitialStates::confined(Some(dir.path()), 100).unwrap();
        assert!(matches!(
            states.read("big.dat"),
            Err(InitialError::TooLarge { max: 100, .. })
        ));
        assert_eq!(states.read("ok.dat").unwrap().len(), 100);
        assert!(matches!(
            states.read("sub"),
            Err(InitialError::NotRegular { .. })
        ));
        // /dev/zero through a link is outside the directory; named directly by the CLI it is
        // not a regular file: never read until memory runs out.
        assert!(states.read("zero").is_err());
        let cli = InitialStates::working_directory();
        assert!(matches!(
            cli.read("/dev/zero"),
            Err(InitialError::NotRegular { .. })
        ));
    }

    #[test]
    fn the_directory_must_exist() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("none");
        assert!(matches!(
            InitialStates::confined(Some(&missing), 100),
            Err(InitialError::Directory { .. })
        ));
    }
}
