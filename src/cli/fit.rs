//! `shearlab fit`: a fit job run locally, its target a file — an exported series CSV (the
//! columns of `shearlab run`) or, with `--experiment`, a rheometer file converted for that
//! experiment job as an upload would be. Prints the fit's result (JSON) or its fitted series
//! (CSV).

use std::fs;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use serde_json::{Value, json};

use shearlab::engine;
use shearlab::fit::target::{Target, TargetAngle, complete};
use shearlab::job;
use shearlab::output;
use shearlab::series::Point;

use super::{EXIT_FAILURE, EXIT_INVALID, Format};

/// What `shearlab fit` is given besides FIT.json.
pub struct FitArgs {
    pub fit: PathBuf,
    pub target: Option<PathBuf>,
    pub experiment: Option<PathBuf>,
    pub theta_deg: Vec<f64>,
    pub eta12_ss: Option<f64>,
    pub format: Format,
}

fn invalid(what: &str, lines: &[String]) -> ExitCode {
    eprintln!("invalid {what}:");
    for l in lines {
        eprintln!("  {l}");
    }
    ExitCode::from(EXIT_INVALID)
}

pub fn fit(args: FitArgs) -> ExitCode {
    let read = |p: &Path| fs::read(p).map_err(|e| format!("cannot read {}: {e}", p.display()));
    let text = match read(&args.fit) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    let mut value: Value = match serde_json::from_slice(&text) {
        Ok(v) => v,
        Err(e) => return invalid(&format!("job {}", args.fit.display()), &[e.to_string()]),
    };
    if value["kind"].as_str() != Some("fit") || !value["fit"].is_object() {
        return invalid(
            &format!("job {}", args.fit.display()),
            &["kind: `shearlab fit` runs kind \"fit\" with a fit block".into()],
        );
    }
    // The target file: --target, or fit.target relative to FIT.json's folder.
    let file = match (&args.target, value["fit"]["target"].as_str()) {
        (Some(p), _) => p.clone(),
        (None, Some(name)) => args.fit.parent().unwrap_or(Path::new(".")).join(name),
        (None, None) => {
            return invalid(
                &format!("job {}", args.fit.display()),
                &["fit.target: the file to fit to (or --target FILE)".into()],
            );
        }
    };
    let bytes = match read(&file) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    let name = file.display().to_string();
    value["fit"]["target"] = json!(
        file.file_name()
            .map_or(name.clone(), |n| n.to_string_lossy().to_string())
    );
    let read_target = match &args.experiment {
        Some(exp) => match read(exp) {
            Ok(t) => from_upload(&t, exp, &bytes, &args.theta_deg),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(EXIT_FAILURE);
            }
        },
        None if args.eta12_ss.is_none() => Err((
            "arguments".to_string(),
            vec![
                "--eta12-ss: a series file does not carry η12_SS / η0: give it (the \
                  summary's eta12_ss), or fit an upload file with --experiment"
                    .to_string(),
            ],
        )),
        None => from_series(&bytes, value["phi"].as_f64(), args.eta12_ss)
            .map_err(|m| (format!("file {name}"), vec![m])),
    };
    let (phi, first_usable, angles, source) = match read_target {
        Ok(t) => t,
        Err((what, lines)) => return invalid(&what, &lines),
    };
    let target = Target {
        source,
        name: name.clone(),
        phi,
        first_usable_strain: first_usable,
        angles: angles
            .iter()
            .map(|(t, ss, pts)| TargetAngle {
                theta_deg: *t,
                eta12_ss: *ss,
                points: pts,
            })
            .collect(),
        // A program target is fitted through the service (its programs are in its spec).
        programs: Vec::new(),
    };
    if source == "file" {
        // φ is read from FIT.json for a series file: it is the target's.
        value.as_object_mut().map(|m| m.remove("phi"));
    }
    if let Err(errors) = complete(&mut value, &target) {
        let lines: Vec<String> = errors.iter().map(ToString::to_string).collect();
        return invalid(&format!("job {}", args.fit.display()), &lines);
    }
    let job = match job::from_value(value) {
        Ok(j) => j,
        Err(err) => {
            let lines: Vec<String> = err.errors().iter().map(ToString::to_string).collect();
            return invalid(&format!("job {}", args.fit.display()), &lines);
        }
    };
    let report = match engine::run(&job, &mut engine::NullSink) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    let out = io::stdout();
    let mut w = BufWriter::new(out.lock());
    let written = match args.format {
        Format::Csv => output::write_csv(&report, &mut w),
        Format::Json => {
            let doc = json!({"spec_hash": report.spec_hash, "fit": report.accuracy.fit(),
                "summary": report.summary, "eta12_ss": report.eta12_ss, "timing": report.timing});
            serde_json::to_writer_pretty(&mut w, &doc)
                .map_err(io::Error::other)
                .and_then(|()| writeln!(w))
        }
    }
    .and_then(|()| w.flush());
    match written {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: cannot write output: {e}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

type Angles = Vec<(f64, Option<f64>, Vec<Point>)>;
type Read = Result<(f64, f64, Angles, &'static str), (String, Vec<String>)>;

/// A rheometer file converted for the experiment job `exp` (as an upload would be).
fn from_upload(exp_text: &[u8], exp: &Path, bytes: &[u8], theta_deg: &[f64]) -> Read {
    let what = format!("job {}", exp.display());
    let parsed = job::parse(&String::from_utf8_lossy(exp_text)).map_err(|e| {
        (
            what.clone(),
            e.errors().iter().map(ToString::to_string).collect(),
        )
    })?;
    let profile = parsed.spec().instrument_profile.clone();
    let Some(plan) = parsed.plan().experiment().cloned() else {
        return Err((
            what,
            vec!["kind: --experiment takes an experiment job".into()],
        ));
    };
    let opts = shearlab::experiment::convert::Options {
        theta_deg: theta_deg.to_vec(),
        ..Default::default()
    };
    let converted =
        shearlab::experiment::ingest::ingest(&plan.conversion(), profile.as_ref(), bytes, &opts)
            .map_err(|r| {
                (
                    "file".to_string(),
                    r.errors.iter().map(ToString::to_string).collect(),
                )
            })?;
    let angles = converted
        .angles
        .into_iter()
        .map(|a| (a.theta_deg, Some(a.meta.eta12_ss), a.points.to_points(0)))
        .collect();
    Ok((
        plan.phi,
        plan.instrument.first_usable_strain,
        angles,
        "experiment",
    ))
}

/// An exported series CSV: columns by name (theta_deg, strain, eta12, eta32 required;
/// eta12_err, eta32_err used when present), an optional units row. η12_SS: `eta12_ss`.
fn from_series(
    bytes: &[u8],
    phi: Option<f64>,
    eta12_ss: Option<f64>,
) -> Result<(f64, f64, Angles, &'static str), String> {
    let text = String::from_utf8_lossy(bytes);
    let mut lines = text.lines().enumerate();
    let (_, header) = lines.next().ok_or("the file is empty")?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let col = |n: &str| names.iter().position(|c| *c == n);
    let need = |n: &str| {
        col(n).ok_or(format!(
            "line 1: no column {n:?} (the columns of `shearlab run`)"
        ))
    };
    let (t, g, e12, e32) = (
        need("theta_deg")?,
        need("strain")?,
        need("eta12")?,
        need("eta32")?,
    );
    let (r12, r32) = (col("eta12_err"), col("eta32_err"));
    let mut angles: Angles = Vec::new();
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if line.trim().is_empty() {
            continue;
        }
        let num = |k: usize| -> Result<f64, String> {
            cells
                .get(k)
                .and_then(|c| c.parse::<f64>().ok())
                .ok_or(format!(
                    "line {}: column {:?} is not a number",
                    i + 1,
                    names[k]
                ))
        };
        // A units row (`deg,1,eta0,…`) after the header.
        if i == 1 && cells.get(t).is_some_and(|c| c.parse::<f64>().is_err()) {
            continue;
        }
        let opt = |k: Option<usize>| {
            k.and_then(|k| cells.get(k))
                .and_then(|c| c.parse::<f64>().ok())
        };
        let p = Point {
            theta_deg: num(t)?,
            seq: 0,
            strain: num(g)?,
            eta12: num(e12)?,
            eta32: num(e32)?,
            eta12_h: f64::NAN,
            eta12_c: f64::NAN,
            eta32_h: f64::NAN,
            eta32_c: f64::NAN,
            xi: f64::NAN,
            eta12_err: opt(r12),
            eta32_err: opt(r32),
            fabric: [f64::NAN; 6],
            only_totals: true,
            program: None,
        };
        match angles.iter_mut().find(|a| a.0 == p.theta_deg) {
            Some(a) => a.2.push(p),
            None => angles.push((p.theta_deg, eta12_ss, vec![p])),
        }
    }
    let phi = phi.ok_or("phi: a series file does not say its φ: give it in FIT.json")?;
    Ok((phi, 0.0, angles, "file"))
}
