//! `"kind": "dem"` jobs: schema rules, the engine (preshear once, every angle branched from
//! it, θ = 0 continuing the preshear unchanged), the CLI and the service.

mod common;

use serde_json::{Value, json};

use shearlab::engine::{self, NullSink};
use shearlab::job;

fn small(extra: Value) -> Value {
    let mut spec = json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 0.04}, "theta_deg": [0, 90], "strain": 0.02},
        "dem": {"n": 60, "seed": 5}});
    if let Value::Object(m) = extra {
        for (k, v) in m {
            spec[k] = v;
        }
    }
    spec
}

fn refused(spec: Value, path: &str, rule: &str) {
    let err = job::from_value(spec).expect_err("refused");
    assert!(
        err.errors()
            .iter()
            .any(|e| e.path == path && e.message.contains(rule)),
        "wanted {path}: …{rule}…, got {err}"
    );
}

#[test]
fn dem_schema_rules() {
    let ok = job::from_value(small(json!({}))).unwrap();
    let d = ok.dem.clone().unwrap();
    assert_eq!(
        (d.mu, d.kn, d.kt, d.max_displacement, d.output_every_strain),
        (
            0.5,
            job::Stiffness::Value(1e4),
            job::Stiffness::Value(5e3),
            1e-3,
            0.01
        )
    );
    let mut s = small(json!({}));
    s["dem"]["n"] = json!(10);
    refused(s, "dem.n", "10 is outside [50, 100000]");
    let mut s = small(json!({}));
    s["dem"]["replicas"] = json!(100);
    refused(s, "dem.replicas", "100 is outside [1, 64]");
    let mut s = small(json!({"tolerance": 1e-5}));
    s["dem"]["replicas"] = json!(2);
    refused(s, "tolerance", "1e-5 is outside [0.001, 1]");
    let mut s = small(json!({"tolerance": 0.1}));
    s["dem"]["max_replicas"] = json!(1);
    refused(s, "dem.max_replicas", "needs at least 2 replicas");
    let mut s = small(json!({}));
    s["dem"]["replicas"] = json!(2);
    s["dem"]["initial"] = json!("a.dat");
    refused(s, "dem.replicas", "need generated packings");
    let mut s = small(json!({}));
    s["protocol"]["preshear"] = json!("steady");
    refused(s, "protocol.preshear", "needs {\"strain\": ...}");
    refused(
        small(json!({"output": {"points": 10}})),
        "output",
        "not used by kind \"dem\"",
    );
    refused(
        small(json!({"gw": {"beta": 7}})),
        "gw",
        "only for kind \"gw\"",
    );
    let mut s = small(json!({}));
    s["dem"]["kn"] = json!("soft");
    refused(s, "dem.kn", "expected a stiffness (number) or \"auto\"");
    let mut s = small(json!({}));
    s["dem"]["kn"] = json!("auto");
    assert_eq!(
        job::from_value(s).unwrap().dem.clone().unwrap().kn,
        job::Stiffness::Auto
    );
    let mut s = small(json!({}));
    s["dem"]["output_every_strain"] = json!(0.0);
    refused(s, "dem.output_every_strain", "0 is outside [0.0001, 1]");
    refused(small(json!({"phi": 0.66})), "phi", "above 0.64");
    let mut s = small(json!({}));
    s["dem"]["contact_damping"] = json!({"relaxation_time": -1});
    refused(s, "dem.contact_damping.relaxation_time", "outside (0, 1]");
    let gw = json!({"kind": "gw", "phi": 0.4, "protocol": {"theta_deg": 0, "strain": 1}, "dem": {"n": 100}});
    refused(gw, "dem", "only for kind \"dem\"");
}

#[test]
fn angles_branch_from_one_preshear_and_theta_zero_continues_it() {
    let a = job::from_value(small(json!({}))).unwrap();
    let ra = engine::run(&a, &mut NullSink).unwrap();
    assert_eq!(ra.angles.len(), 2);
    for angle in &ra.angles {
        let strains: Vec<f64> = angle.points.iter().map(|p| p.strain).collect();
        assert_eq!(strains, vec![0.0, 0.01, 0.02]);
        assert!(
            angle
                .points
                .iter()
                .all(|p| p.non_finite_field().is_none() && p.eta12 > 1.0)
        );
        for p in &angle.points {
            assert!((p.eta12_h + p.eta12_c - p.eta12).abs() < 1e-8 * p.eta12);
            let trace = p.fabric[0] + p.fabric[1] + p.fabric[2];
            assert!((trace - 1.0).abs() < 1e-12 || trace == 0.0);
        }
    }
    // Both branches start from the same state: at 0⁺ the hydrodynamic stress of the
    // rotated flow differs, but the fabric is the same tensor seen in two frames.
    let (p0, p90) = (&ra.angles[0].points[0], &ra.angles[1].points[0]);
    assert!(
        (p0.fabric[1] - p90.fabric[1]).abs() < 1e-12,
        "a22 is frame independent here"
    );
    assert!(
        (p0.fabric[0] - p90.fabric[2]).abs() < 1e-12,
        "a11 at 0° is a33 at 90°"
    );
    // θ = 0 changes nothing: a longer preshear reaches the same state.
    let b = job::from_value(small(
        json!({"protocol": {"preshear": {"strain": 0.06}, "theta_deg": [0], "strain": 0.01}}),
    ))
    .unwrap();
    let rb = engine::run(&b, &mut NullSink).unwrap();
    let (end_a, start_b) = (ra.angles[0].points.last().unwrap(), &rb.angles[0].points[0]);
    assert!(
        (end_a.eta12 - start_b.eta12).abs() < 1e-9 * start_b.eta12,
        "{} vs {}",
        end_a.eta12,
        start_b.eta12
    );
    // Angles run in parallel but are independent and numbered as a sequential run would:
    // the 90° branch alone gives the same points, and sequence numbers go angle by angle.
    let c = job::from_value(small(
        json!({"protocol": {"preshear": {"strain": 0.04}, "theta_deg": [90], "strain": 0.02}}),
    ))
    .unwrap();
    let rc = engine::run(&c, &mut NullSink).unwrap();
    for (p, q) in ra.angles[1].points.iter().zip(&rc.angles[0].points) {
        assert_eq!(
            (p.strain, p.eta12, p.eta32, p.fabric),
            (q.strain, q.eta12, q.eta32, q.fabric)
        );
    }
    let seqs: Vec<u64> = ra
        .angles
        .iter()
        .flat_map(|a| a.points.iter().map(|p| p.seq))
        .collect();
    assert_eq!(seqs, (0..6).collect::<Vec<u64>>());
    let acc = serde_json::to_value(&ra.accuracy).unwrap();
    assert_eq!(acc["method"], "dem");
    assert!(acc["steps"].as_u64().unwrap() > 0);
    assert!(ra.eta12_ss.unwrap() > 1.0);
    // Features start after the contact relaxation (γ = 0.02), not at 0⁺.
    let f = &ra.summary.as_ref().unwrap().angles[1];
    assert_eq!(f.first_strain, Some(0.02));
    let p = ra.angles[1].points.last().unwrap();
    assert_eq!(f.eta12_0_ratio, Some(p.eta12 / ra.eta12_ss.unwrap()));
}

#[test]
fn the_cli_runs_a_dem_job() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_shearlab"))
        .args(["run", "examples/dem-small.json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.starts_with("theta_deg,strain,eta12,eta32"));
    assert_eq!(text.lines().count(), 1 + 3 * 6);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_service_runs_and_streams_a_dem_job() {
    let s = common::Server::start(1).await;
    let job = s.submit(&small(json!({}))).await;
    let id = job["id"].as_str().unwrap();
    // The lane follows the estimate, not the kind: a simulation this small (a fraction of a
    // second) takes the fast lane like a model.
    let expected = job["estimate"]["expected"]["wall_s"].as_f64().unwrap();
    assert!(expected < 2.0, "{job}");
    assert_eq!(job["priority"], 0, "a short simulation takes the fast lane");
    let done = s.wait(id).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["points"], 2 * 3);
    let csv = s.series_csv(id).await;
    assert_eq!(csv.lines().count(), 1 + 6);
    let summary: Value = s
        .get(&format!("/api/v1/jobs/{id}/summary"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(summary["accuracy"]["method"], "dem");
    let parts = &summary["summary"]["eta12_ss_parts"];
    let ss = summary["summary"]["eta12_ss"].as_f64().unwrap();
    let (h, c) = (
        parts["hydrodynamic"].as_f64().unwrap(),
        parts["contact"].as_f64().unwrap(),
    );
    assert!((h + c - ss).abs() < 1e-9 * ss, "{summary}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cheap_job_is_not_starved_behind_a_simulation() {
    // One general worker busy with a long simulation: the fast lane still runs GW at once.
    let s = common::Server::start(1).await;
    let long =
        small(json!({"protocol": {"preshear": {"strain": 2.0}, "theta_deg": [0], "strain": 1.0}}));
    let dem = s.submit(&long).await;
    let dem_id = dem["id"].as_str().unwrap();
    loop {
        if s.job(dem_id).await["status"] == "running" {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    let gw = s.submit(&common::sweep(5, 50)).await;
    let done = s.wait(gw["id"].as_str().unwrap()).await;
    assert_eq!(done["status"], "succeeded");
    assert_eq!(
        s.job(dem_id).await["status"],
        "running",
        "the simulation is still going"
    );
    let r = s.post(&format!("/api/v1/jobs/{dem_id}/cancel")).await;
    assert_eq!(r.status(), 202);
    assert_eq!(s.wait(dem_id).await["status"], "cancelled");
    s.stop().await;
}

#[test]
fn a_job_from_the_lf_dem_file_in_compat_mode_reproduces_the_reference() {
    // dem-method.md §6: from this file LF_DEM gives η12 = 5.22886 after 0.02 strain; with a
    // preshear of 0.02 sampled every 0.01, η12_SS (the last quarter of the preshear outputs)
    // is that value, and the θ = 0 branch starts from it.
    let spec = job::from_value(json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 0.02}, "theta_deg": [0], "strain": 0.01},
        "dem": {"initial": "tests/data/lfdem/D3N200VF0.45Bidi1.4_0.5Cubic_1.dat", "compat": "lfdem"}}))
    .unwrap();
    let r = engine::run(&spec, &mut NullSink).unwrap();
    let ss = r.eta12_ss.unwrap();
    assert!((ss - 5.22886).abs() < 5e-6, "{ss}");
    assert!((r.angles[0].points[0].eta12 - 5.22886).abs() < 5e-6);
    assert_eq!(serde_json::to_value(&r.accuracy).unwrap()["particles"], 200);
    // Bad initial files are named.
    let mut bad = json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 0.02}, "theta_deg": [0], "strain": 0.01},
        "dem": {"initial": "no/such/file.dat"}});
    let spec = job::from_value(bad.clone()).unwrap();
    let e = engine::run(&spec, &mut NullSink).unwrap_err().to_string();
    assert!(
        e.contains("dem.initial: cannot read no/such/file.dat: no such file"),
        "{e}"
    );
    bad["dem"]["initial"] = json!("../outside/file.dat");
    refused(bad.clone(), "dem.initial", "relative path without `..`");
    bad["dem"]["initial"] = json!("tests/data/lfdem/D3N200VF0.45Bidi1.4_0.5Cubic_1.dat");
    bad["phi"] = json!(0.5);
    let spec = job::from_value(bad).unwrap();
    let e = engine::run(&spec, &mut NullSink).unwrap_err().to_string();
    assert!(
        e.contains("phi: 0.5 differs from the volume fraction 0.45"),
        "{e}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_simulation_killed_mid_run_resumes_from_its_checkpoints_with_the_same_series() {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/lab.db", dir.path().display());
    let http = reqwest::Client::new();
    let spec = json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 0.2}, "theta_deg": [0, 90], "strain": 0.2},
        "dem": {"n": 80, "seed": 3, "replicas": 2, "checkpoint_every_strain": 0.05}});
    let server = common::spawn_serve(&db, 1);
    let id = common::submit_to(&http, &server.base, &spec).await;
    // Kill it once the branches are under way (points stored, more to come).
    let mut server = server;
    loop {
        let j = common::get_json(&http, format!("{}/api/v1/jobs/{id}", server.base)).await;
        assert!(
            ["queued", "running"].contains(&j["status"].as_str().unwrap()),
            "finished before the kill: {j}"
        );
        if j["points"].as_i64().unwrap() >= 5 {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    server.child.kill().unwrap();
    server.child.wait().unwrap();
    let mut restarted = common::spawn_serve(&db, 1);
    let job = common::wait_for(&http, &restarted.base, &id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert!(job["attempts"].as_i64().unwrap() >= 2, "{job}");
    let summary = common::get_json(
        &http,
        format!("{}/api/v1/jobs/{id}/summary", restarted.base),
    )
    .await;
    // Provenance: the killed attempt has no end, the second one succeeded.
    let p = common::get_json(
        &http,
        format!("{}/api/v1/jobs/{id}/provenance", restarted.base),
    )
    .await;
    let runs = p["runs"].as_array().unwrap();
    assert!(runs.len() >= 2, "{p}");
    assert!(runs[0]["outcome"].is_null() && runs[0]["ended_at"].is_null());
    assert_eq!(runs.last().unwrap()["outcome"], "succeeded");
    let resumed = summary["accuracy"]["resumed_tracks"].as_u64().unwrap();
    assert!(
        resumed >= 2,
        "both preshears come from checkpoints: {summary}"
    );
    let csv = common::text(&http, format!("{}/api/v1/jobs/{id}/series", restarted.base)).await;
    // The same series, byte for byte, as one uninterrupted run with the same seeds.
    assert_eq!(csv, common::cli_csv(&spec));
    assert_eq!(csv.lines().count(), 1 + 2 * 21);
    restarted.child.kill().unwrap();
    restarted.child.wait().unwrap();
}

#[test]
fn the_cli_resumes_a_killed_simulation_from_its_checkpoint_folder() {
    let dir = tempfile::tempdir().unwrap();
    let job = dir.path().join("job.json");
    let ckpt = dir.path().join("ckpt");
    let spec = json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 0.2}, "theta_deg": [0, 90], "strain": 0.2},
        "dem": {"n": 80, "seed": 4, "checkpoint_every_strain": 0.05}});
    std::fs::write(&job, spec.to_string()).unwrap();
    let bin = env!("CARGO_BIN_EXE_shearlab");
    let mut child = std::process::Command::new(bin)
        .arg("run")
        .arg(&job)
        .arg("--checkpoint-dir")
        .arg(&ckpt)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once a branch has checkpointed (the preshear's end is saved before).
    let branch = ckpt.join("replica0--angle0.ckpt");
    while !branch.exists() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "finished before the kill"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(ckpt.join("replica0--preshear.ckpt").exists());
    let resumed = std::process::Command::new(bin)
        .arg("run")
        .arg(&job)
        .arg("--checkpoint-dir")
        .arg(&ckpt)
        .output()
        .unwrap();
    assert!(resumed.status.success());
    assert_eq!(
        String::from_utf8(resumed.stdout).unwrap(),
        common::cli_csv(&spec),
        "the same series as an uninterrupted run"
    );
    // Every track has ended now: a third run restores all three and recomputes nothing.
    let again = std::process::Command::new(bin)
        .args(["run", "--format", "json", "--checkpoint-dir"])
        .arg(&ckpt)
        .arg(&job)
        .output()
        .unwrap();
    let doc: Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(doc["accuracy"]["resumed_tracks"], 3, "{}", doc["accuracy"]);
}

/// Everything one track gives, kept.
#[derive(Default)]
struct KeptTrack {
    samples: Vec<(usize, shearlab::dem::job::Sample)>,
    checkpoints: Vec<Vec<u8>>,
}

impl shearlab::dem::job::TrackSink for KeptTrack {
    fn sample(&mut self, index: usize, sample: shearlab::dem::job::Sample) {
        self.samples.push((index, sample));
    }
    fn overlap(&mut self, overlap: f64) {
        assert!(overlap.is_finite());
    }
    fn checkpoint(&mut self, _strain: f64, data: Vec<u8>) {
        self.checkpoints.push(data);
    }
}

/// Checkpoints of a whole run, by track.
#[derive(Default)]
struct KeptCheckpoints(std::collections::HashMap<String, Vec<u8>>);

impl engine::Sink for KeptCheckpoints {
    fn points(&mut self, _batch: &[shearlab::series::Point]) -> std::ops::ControlFlow<()> {
        std::ops::ControlFlow::Continue(())
    }
    fn checkpoint(&mut self, track: &str, _strain: f64, data: Vec<u8>) {
        self.0.insert(track.to_string(), data);
    }
}

#[test]
fn a_track_run_on_its_own_gives_what_it_gives_in_the_whole_job() {
    use shearlab::dem::job::{DemError, Start, TrackContext, run_track};
    use shearlab::job::plan::{Plan, Track};
    use std::sync::atomic::AtomicBool;

    // Checkpoints every other output, so that a track keeps more than its last one.
    let job = job::from_value(small(
        json!({"dem": {"n": 60, "seed": 5, "checkpoint_every_strain": 0.02}}),
    ))
    .unwrap();
    let mut whole = KeptCheckpoints::default();
    let report = engine::run(&job, &mut whole).unwrap();
    let Plan::Dem(plan) = job.plan() else {
        panic!("a DEM plan")
    };
    let context = TrackContext::new(plan, job.hash()).unwrap();
    let go = AtomicBool::new(false);

    // The preshear alone ends with the checkpoint the whole job kept for it.
    let preshear = Track::Preshear { replica: 0 };
    let mut pre = KeptTrack::default();
    let end = run_track(&context, preshear, Start::Packing, None, &mut pre, &go)
        .unwrap()
        .expect("not stopped");
    assert_eq!(
        pre.samples.iter().map(|s| s.0).collect::<Vec<_>>(),
        (0..plan.preshear_outputs.len()).collect::<Vec<_>>()
    );
    assert_eq!(pre.checkpoints.last(), whole.0.get(&preshear.name()));
    assert!(!end.resumed);

    // A branch from the preshear's end state, and one from its checkpoint alone (as an
    // executor elsewhere would run it), both give the job's points bit for bit (one
    // replica: a point is its sample) and the job's last checkpoint.
    let from_checkpoint = context
        .presheared(0, pre.checkpoints.last().unwrap())
        .unwrap();
    for (angle, series) in report.angles.iter().enumerate() {
        let branch = Track::Branch { replica: 0, angle };
        for start in [&end.state, &from_checkpoint] {
            let mut kept = KeptTrack::default();
            run_track(
                &context,
                branch,
                Start::Presheared(start),
                None,
                &mut kept,
                &go,
            )
            .unwrap()
            .expect("not stopped");
            let got: Vec<_> = kept
                .samples
                .iter()
                .map(|(_, s)| (s.eta12, s.eta32, s.xi, s.fabric))
                .collect();
            let want: Vec<_> = series
                .points
                .iter()
                .map(|p| (p.eta12, p.eta32, p.xi, p.fabric))
                .collect();
            assert_eq!(got, want, "{branch}");
            assert_eq!(kept.checkpoints.last(), whole.0.get(&branch.name()));
        }
    }

    // Resumed from its own last checkpoint, a branch gives its samples again and has nothing
    // left to run; a checkpoint of another track is not used.
    let branch = Track::Branch {
        replica: 0,
        angle: 1,
    };
    let own = whole.0.get(&branch.name()).unwrap();
    let mut kept = KeptTrack::default();
    let resumed = run_track(
        &context,
        branch,
        Start::Presheared(&end.state),
        Some(own),
        &mut kept,
        &go,
    )
    .unwrap()
    .unwrap();
    assert!(resumed.resumed);
    assert_eq!(kept.samples.len(), plan.branch_outputs.len());
    assert!(kept.checkpoints.is_empty());
    let other = whole.0.get("replica0/angle0").unwrap();
    let mut kept = KeptTrack::default();
    let fresh = run_track(
        &context,
        branch,
        Start::Presheared(&end.state),
        Some(other),
        &mut kept,
        &go,
    )
    .unwrap()
    .unwrap();
    assert!(!fresh.resumed);

    // A stop flag set before the first output stops the track with nothing given.
    let stop = AtomicBool::new(true);
    let mut kept = KeptTrack::default();
    assert!(
        run_track(&context, preshear, Start::Packing, None, &mut kept, &stop)
            .unwrap()
            .is_none()
    );
    assert!(kept.samples.is_empty());

    // A start of the wrong kind, an angle the job lacks, an unfinished or foreign preshear
    // checkpoint: each a clear error naming the track.
    let wrong = |r: Result<_, DemError>, track: Track, why: &str| match r {
        Err(DemError::Track { track: t, reason }) => {
            assert_eq!(t, track);
            assert!(reason.contains(why), "{reason}");
        }
        other => panic!("wanted a track error, got {:?}", other.map(|_| ())),
    };
    let mut sink = KeptTrack::default();
    wrong(
        run_track(&context, branch, Start::Packing, None, &mut sink, &go).map(|_| ()),
        branch,
        "presheared state",
    );
    let nowhere = Track::Branch {
        replica: 0,
        angle: 7,
    };
    wrong(
        run_track(
            &context,
            nowhere,
            Start::Presheared(&end.state),
            None,
            &mut sink,
            &go,
        )
        .map(|_| ()),
        nowhere,
        "2 angles",
    );
    wrong(
        context.presheared(0, &pre.checkpoints[0]).map(|_| ()),
        preshear,
        "not finished",
    );
    wrong(
        context.presheared(0, own).map(|_| ()),
        preshear,
        "not one of this job",
    );
}
