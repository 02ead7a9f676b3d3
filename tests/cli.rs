//! `shearlab run` as a user calls it: CSV and JSON output, exit statuses, jammed angles on
//! stderr, invalid jobs naming the field, atomic `--out`.

use std::path::Path;
use std::process::{Command, Output};

fn shearlab(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_shearlab"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn write_job(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn run_prints_csv_with_the_core_columns_first() {
    let out = shearlab(&["run", "examples/sweep-045.json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("theta_deg,strain,eta12,eta32,eta12_h,eta12_c,eta32_h,eta32_c,xi"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|v| {
                    if v.is_empty() {
                        f64::NAN
                    } else {
                        v.parse().unwrap()
                    }
                })
                .collect()
        })
        .collect();
    // The model is deterministic: its uncertainty columns are empty.
    assert!(header.contains(",xi,eta12_err,eta32_err,a11,"));
    assert!(rows.iter().all(|r| r[9].is_nan() && r[10].is_nan()));
    // 7 angles × (200 strains + 0⁺).
    assert_eq!(rows.len(), 7 * 201);
    let columns = header.split(',').count();
    for r in &rows {
        assert_eq!(r.len(), columns);
        // η12 = η12_h + η12_c and η32 = η32_h + η32_c.
        assert!((r[2] - r[4] - r[5]).abs() <= 1e-12 * r[2].abs());
        assert!((r[3] - r[6] - r[7]).abs() <= 1e-12 * r[2].abs());
    }
    // The first row is θ = 0 at γ = 0⁺ in the steady state: η12 = 3.54211 (docs).
    assert_eq!((rows[0][0], rows[0][1]), (0.0, 0.0));
    assert!((rows[0][2] - 3.54211).abs() < 5e-6);
}

#[test]
fn run_json_carries_series_summary_accuracy_and_timing() {
    let out = shearlab(&["run", "examples/sweep-045.json", "--format", "json"]);
    assert!(out.status.success());
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["series"].as_array().unwrap().len(), 7);
    assert_eq!(doc["series"][3]["theta_deg"], 90.0);
    assert_eq!(
        doc["series"][3]["columns"]["eta12"]
            .as_array()
            .unwrap()
            .len(),
        201
    );
    assert_eq!(doc["summary"]["angles"].as_array().unwrap().len(), 7);
    assert!(doc["summary"]["harmonics"].as_array().unwrap().len() == 201);
    assert_eq!(doc["accuracy"]["method"], "exact");
    assert!(doc["timing"]["wall_s"].as_f64().unwrap() > 0.0);
    assert_eq!(doc["spec_hash"].as_str().unwrap().len(), 64);
    assert_eq!(doc["columns"][2]["unit"], "eta0");
}

#[test]
fn jammed_angles_go_to_stderr_with_exit_3_and_the_rest_still_prints() {
    let dir = tempfile::tempdir().unwrap();
    let job = write_job(
        dir.path(),
        "jam.json",
        r#"{"kind": "gw", "phi": 0.5795,
        "protocol": {"theta_deg": [0, 90], "strain": 5}, "output": {"points": 100}}"#,
    );
    let out = shearlab(&["run", &job]);
    assert_eq!(out.status.code(), Some(3));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("theta_deg=90: jammed"), "{err}");
    let strain: f64 = err
        .split("strain=")
        .nth(1)
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(strain > 0.0 && strain < 5.0);
    let text = String::from_utf8(out.stdout).unwrap();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(rows.iter().filter(|r| r.starts_with("0.0,")).count(), 101);
    let jammed: Vec<f64> = rows
        .iter()
        .filter(|r| r.starts_with("90.0,"))
        .map(|r| r.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert!(!jammed.is_empty() && jammed.iter().all(|g| *g < strain));
}

#[test]
fn an_invalid_job_exits_2_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let job = write_job(
        dir.path(),
        "bad.json",
        r#"{"kind": "gw", "phi": 0.45,
        "protocol": {"theta_deg": [0, 10, 20, 400], "strain": 10}}"#,
    );
    let out = shearlab(&["run", &job]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.contains("protocol.theta_deg[3]: 400 is outside [-180, 180]"),
        "{err}"
    );
    assert!(out.stdout.is_empty());
    let job = write_job(
        dir.path(),
        "typo.json",
        r#"{"kind": "gw", "phi": 0.45, "phy": 1,
        "protocol": {"theta_deg": 0, "strain": 10}}"#,
    );
    let out = shearlab(&["run", &job]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8(out.stderr)
            .unwrap()
            .contains("phy: unknown field `phy`")
    );
}

#[test]
fn a_missing_file_is_an_io_error_not_a_panic() {
    let out = shearlab(&["run", "/nonexistent/job.json"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8(out.stderr)
            .unwrap()
            .contains("cannot read /nonexistent/job.json")
    );
}

#[test]
fn out_writes_the_file_and_leaves_no_partial_file_on_failure() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("series.csv");
    let out = shearlab(&[
        "run",
        "examples/sweep-045.json",
        "--out",
        target.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    assert!(out.stdout.is_empty());
    let text = std::fs::read_to_string(&target).unwrap();
    assert_eq!(text.lines().count(), 1 + 7 * 201);
    // A directory that does not exist: error, and nothing left behind.
    let bad = dir.path().join("missing").join("series.csv");
    let out = shearlab(&[
        "run",
        "examples/sweep-045.json",
        "--out",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn bench_fit_runs_a_tiny_case_and_refuses_bad_arguments() {
    // A tiny case (not a measurement): 2 angles × 12 strains, 2 starts, one and two threads,
    // one repetition. Its rows: both parameter sets on both thread counts, the χ²/dof of a
    // fit to data with known noise near 1 (24 or 48 values: within a wide band).
    let out = shearlab(&[
        "bench",
        "fit",
        "--points",
        "12",
        "--repeat",
        "1",
        "--starts",
        "2",
        "--threads",
        "1,2",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .filter(|l| l.starts_with("| alpha0") || l.starts_with("| beta"))
        .map(|l| l.split('|').map(str::trim).collect())
        .collect();
    assert_eq!(rows.len(), 4, "{text}");
    let threads: Vec<&str> = rows.iter().map(|r| r[3]).collect();
    assert_eq!(threads, ["1", "2", "1", "2"], "{text}");
    for r in &rows {
        assert_eq!(r[2], "2", "{text}");
        assert_eq!(r[4], "48", "{text}");
        let wall: f64 = r[5].trim_end_matches(" s").parse().unwrap();
        let cpu: f64 = r[6].trim_end_matches(" s").parse().unwrap();
        assert!(wall >= 0.0 && cpu >= 0.0, "{text}");
    }
    let out = shearlab(&["bench", "fit", "--points", "1"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--points"));
}
