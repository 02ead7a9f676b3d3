//! `shearlab track DIR --track preshear|angle<a> --replica R`: one track of a simulation
//! job, as a Slurm array task runs it ([`shearlab::cluster::track`]). Exit status 0 done,
//! 1 a simulation error (recorded in the track's error.json) or an I/O failure, 2 a bad
//! track or job folder.

use std::path::Path;
use std::process::ExitCode;

use shearlab::cluster::track::{self, TrackError};
use shearlab::job::plan::Track;

use super::{EXIT_FAILURE, EXIT_INVALID};

pub fn track(dir: &Path, kind: &str, replica: u32) -> ExitCode {
    let parsed = match kind {
        "preshear" => Some(Track::Preshear { replica }),
        other => other
            .strip_prefix("angle")
            .and_then(|a| a.parse().ok())
            .map(|angle| Track::Branch { replica, angle }),
    };
    let Some(t) = parsed else {
        eprintln!("error: --track {kind:?}: expected preshear or angle<index>, e.g. angle0");
        return ExitCode::from(EXIT_INVALID);
    };
    eprintln!("shearlab track {t} in {}", dir.display());
    match track::run(dir, t) {
        Ok(done) => {
            eprintln!(
                "track {t} done: {} samples, {} steps, {:.2} s wall, {:.2} s CPU{}",
                done.samples,
                done.steps,
                done.wall_s,
                done.cpu_s,
                if done.resumed {
                    ", resumed from its checkpoint"
                } else {
                    ""
                }
            );
            ExitCode::SUCCESS
        }
        Err(e @ TrackError::Invalid(_)) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_INVALID)
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}
