//! `shearlab convert`: a cross-rheometer file converted for an experiment job as an upload
//! would be, without a server.

use std::fs;
use std::io::{self, BufWriter, Write};
use std::path::Path;
use std::process::ExitCode;

use shearlab::job;
use shearlab::output;

use super::{EXIT_FAILURE, EXIT_INVALID, Format};

/// The job's conversion setup and profile, or the exit code of its error.
fn experiment_of(
    job_path: &Path,
    job_text: &[u8],
) -> Result<
    (
        job::ExperimentPlan,
        Option<shearlab::experiment::columns::InstrumentProfile>,
    ),
    ExitCode,
> {
    let parsed = job::parse(&String::from_utf8_lossy(job_text));
    let profile = parsed
        .as_ref()
        .ok()
        .and_then(|j| j.spec().instrument_profile.clone());
    match parsed.map(job::Job::into_plan) {
        Ok(job::Plan::Experiment(plan)) => Ok((plan, profile)),
        Ok(_) => {
            eprintln!(
                "invalid job {}: kind is not \"experiment\"",
                job_path.display()
            );
            Err(ExitCode::from(EXIT_INVALID))
        }
        Err(err) => {
            eprintln!("invalid job {}:", job_path.display());
            for e in err.errors() {
                eprintln!("  {e}");
            }
            Err(ExitCode::from(EXIT_INVALID))
        }
    }
}

/// `shearlab convert --preview`: how the file is read, as the API's preview answers (JSON);
/// exit 0 whether or not the conversion would accept it, 1 I/O error, 2 invalid job.
pub fn preview(
    file: &Path,
    job_path: &Path,
    opts: &shearlab::experiment::convert::Options,
) -> ExitCode {
    let read = |p: &Path| fs::read(p).map_err(|e| format!("cannot read {}: {e}", p.display()));
    let (bytes, job_text) = match (read(file), read(job_path)) {
        (Ok(b), Ok(j)) => (b, j),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    let (plan, profile) = match experiment_of(job_path, &job_text) {
        Ok(x) => x,
        Err(code) => return code,
    };
    let p =
        shearlab::experiment::ingest::preview(&plan.conversion(), profile.as_ref(), &bytes, opts);
    let out = io::stdout();
    let mut w = BufWriter::new(out.lock());
    match serde_json::to_writer_pretty(&mut w, &p)
        .map_err(io::Error::other)
        .and_then(|()| writeln!(w))
        .and_then(|()| w.flush())
    {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: cannot write output: {e}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

/// `shearlab convert`: exit 0 done, 1 I/O error, 2 invalid job or rejected file.
/// The features of a program file's points (one program), with their errors.
fn program_summary(
    plan: &shearlab::job::ExperimentPlan,
    angles: &[shearlab::experiment::convert::AngleData],
    numbered: &[Vec<shearlab::series::Point>],
) -> Vec<shearlab::analysis::program::ProgramFeatures> {
    angles
        .iter()
        .zip(numbered)
        .filter_map(|(a, points)| {
            let program = plan.programs.get(a.meta.program.as_ref()?.program)?;
            Some(shearlab::experiment::program::features(
                program,
                points,
                &a.meta,
                plan.eta0_pa_s(),
                plan.instrument.first_usable_strain,
            ))
        })
        .collect()
}

pub fn convert(
    file: &Path,
    job_path: &Path,
    opts: &shearlab::experiment::convert::Options,
    format: Format,
) -> ExitCode {
    use shearlab::experiment::summary;
    let read = |p: &Path| fs::read(p).map_err(|e| format!("cannot read {}: {e}", p.display()));
    let (bytes, job_text) = match (read(file), read(job_path)) {
        (Ok(b), Ok(j)) => (b, j),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    let (plan, profile) = match experiment_of(job_path, &job_text) {
        Ok(x) => x,
        Err(code) => return code,
    };
    let setup = plan.conversion();
    let converted =
        match shearlab::experiment::ingest::ingest(&setup, profile.as_ref(), &bytes, opts) {
            Ok(c) => c,
            Err(r) => {
                eprintln!("rejected file {}:", file.display());
                for e in &r.errors {
                    eprintln!("  {e}");
                }
                if r.omitted > 0 {
                    eprintln!("  and {} more", r.omitted);
                }
                return ExitCode::from(EXIT_INVALID);
            }
        };
    let angles = converted.angles;
    let mut seq = 0;
    let numbered: Vec<Vec<shearlab::series::Point>> = angles
        .iter()
        .map(|a| {
            let p = a.points.to_points(seq);
            seq += p.len() as u64;
            p
        })
        .collect();
    let out = io::stdout();
    let mut w = BufWriter::new(out.lock());
    let result = match format {
        // A program job's file: the program columns, as the series route writes them.
        Format::Csv if !plan.programs.is_empty() => (|| {
            writeln!(w, "{}", output::program_csv_header())?;
            let (mut line, mut numbers) = (String::new(), output::ShortestF64::new());
            for p in numbered.iter().flatten() {
                line.clear();
                output::program_csv_row(&mut numbers, p, &mut line);
                writeln!(w, "{line}")?;
            }
            w.flush()
        })(),
        Format::Csv => (|| {
            writeln!(w, "{}", output::csv_header())?;
            let mut line = String::new();
            for p in numbered.iter().flatten() {
                line.clear();
                output::csv_row(p, &mut line);
                writeln!(w, "{line}")?;
            }
            w.flush()
        })(),
        Format::Json if !plan.programs.is_empty() => {
            let summary = program_summary(&plan, &angles, &numbered);
            let doc = serde_json::json!({"provenance": converted.provenance,
                "summary": {"programs": summary}});
            serde_json::to_writer_pretty(&mut w, &doc)
                .map_err(io::Error::other)
                .and_then(|()| writeln!(w))
                .and_then(|()| w.flush())
        }
        Format::Json => {
            let inputs: Vec<_> = angles.iter().map(|a| (&a.points, &a.meta)).collect();
            let (summary, accuracy) = summary::summarize(
                &inputs,
                plan.eta0_pa_s(),
                plan.instrument.first_usable_strain,
            );
            let mut rows = Vec::new();
            for p in numbered.iter().flatten() {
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
