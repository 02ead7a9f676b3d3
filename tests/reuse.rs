//! Computing only what a question needs (issue 19, `job::reuse`): angles derived by the
//! mirror symmetry, and preshear states reused across jobs (`accuracy.reused`).

mod common;

use serde_json::{Value, json};

use shearlab::engine::{self, NullSink, Report};
use shearlab::job;

fn run(spec: Value) -> Report {
    engine::run(&job::from_value(spec).unwrap(), &mut NullSink).unwrap()
}

fn gw(method: &str, mirror: bool) -> Value {
    json!({"kind": "gw", "phi": 0.55, "gw": {"method": method},
        "protocol": {"theta_deg": [30, -30, -90, 90], "strain": 3, "mirror": mirror},
        "output": {"points": 60}})
}

fn reused(r: &Report) -> Value {
    serde_json::to_value(&r.accuracy).unwrap()["reused"].clone()
}

#[test]
fn a_gw_job_with_mirrored_angles_is_the_full_computation_bit_for_bit() {
    for method in ["exact", "adaptive"] {
        let derived = run(gw(method, true));
        let full = run(gw(method, false));
        assert_eq!(derived.angles.len(), 4);
        for (d, f) in derived.angles.iter().zip(&full.angles) {
            assert_eq!(d.theta_deg, f.theta_deg);
            assert_eq!(d.points.len(), f.points.len());
            // Point's PartialEq compares every f64 exactly; bits make -0 vs 0 count too.
            for (a, b) in d.points.iter().zip(&f.points) {
                assert_eq!(a, b, "{method} θ = {}", d.theta_deg);
                assert_eq!(a.eta32.to_bits(), b.eta32.to_bits());
                assert_eq!(a.fabric.map(f64::to_bits), b.fabric.map(f64::to_bits));
            }
        }
        // The mirror symmetry is real, not an artefact: η32 is odd and far from zero.
        let at = |t: f64| derived.angles.iter().find(|a| a.theta_deg == t).unwrap();
        let (p, m) = (at(30.0).points[5], at(-30.0).points[5]);
        assert!(p.eta32.abs() > 0.1 && m.eta32 == -p.eta32 && m.eta12 == p.eta12);
        assert_eq!(derived.summary, full.summary);
        // Half the angles computed, and the report says which were derived from which.
        let r = reused(&derived);
        assert_eq!(r["mirror"], true);
        assert_eq!(
            (&r["tracks_simulated"], &r["tracks_derived"]),
            (&json!(2), &json!(2))
        );
        assert_eq!(
            r["mirrored_angles"],
            json!([{"theta_deg": -30.0, "from_theta_deg": 30.0},
                   {"theta_deg": -90.0, "from_theta_deg": 90.0}])
        );
        let r = reused(&full);
        assert_eq!(
            (&r["tracks_simulated"], &r["tracks_derived"]),
            (&json!(4), &json!(0))
        );
        if method == "adaptive" {
            // The adaptive integrator took steps for half the angles only.
            let steps = |r: &Report| r.accuracy.gw().unwrap().adaptive_steps.unwrap();
            assert!(
                steps(&derived) * 2 <= steps(&full) + 2,
                "{} vs {}",
                steps(&derived),
                steps(&full)
            );
        }
    }
}

#[test]
fn the_mirror_rule_is_in_the_schema() {
    // `true` is the default and canonical form (absent: the hash of existing jobs stays).
    let on = job::from_value(gw("exact", true)).unwrap();
    let mut absent = gw("exact", true);
    absent["protocol"].as_object_mut().unwrap().remove("mirror");
    assert_eq!(on.hash(), job::from_value(absent).unwrap().hash());
    assert!(on.spec().protocol.mirror.is_none());
    let off = job::from_value(gw("exact", false)).unwrap();
    assert_ne!(on.hash(), off.hash());
    // ±180 is one rotation and 0 the preshear continued: never derived.
    let mut s = gw("exact", true);
    s["protocol"]["theta_deg"] = json!([180, -180, 0, 45]);
    let r = run(s);
    assert_eq!(reused(&r)["tracks_derived"], 0);
    // An experiment has nothing to mirror: the field is refused by name.
    let e = job::from_value(json!({"kind": "experiment", "phi": 0.5,
        "protocol": {"preshear": {"strain": 5}, "theta_deg": [90], "strain": 1, "rate": 1,
                     "mirror": false},
        "instrument": {"plate_area_m2": 1e-3, "gap_m": 1e-3},
        "sample": {"eta0_pa_s": 1.0}}))
    .expect_err("refused");
    assert!(
        e.errors().iter().any(|f| f.path == "protocol.mirror"),
        "{e}"
    );
}

/// Keeps the finished preshear states a run hands over, by replica.
#[derive(Default)]
struct KeepStates(std::collections::BTreeMap<u32, (String, u64, Vec<u8>)>);

impl engine::Sink for KeepStates {
    fn points(&mut self, _batch: &[shearlab::series::Point]) -> std::ops::ControlFlow<()> {
        std::ops::ControlFlow::Continue(())
    }
    fn preshear_state(&mut self, replica: u32, state_hash: &str, steps: u64, data: Vec<u8>) {
        self.0
            .insert(replica, (state_hash.to_string(), steps, data));
    }
}

fn dem(theta: Value, mu: f64) -> job::Job {
    job::from_value(json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 0.05}, "theta_deg": theta, "strain": 0.03},
        "dem": {"n": 60, "seed": 7, "replicas": 2, "mu": mu}}))
    .unwrap()
}

#[test]
fn a_later_job_with_the_same_preshear_starts_from_its_state_bit_for_bit() {
    // Today θ = 90; tomorrow θ = 45, 135 with the same preshear.
    let mut first = KeepStates::default();
    engine::run(&dem(json!([90]), 0.5), &mut first).unwrap();
    assert_eq!(first.0.len(), 2, "one finished preshear per replica");
    let later = dem(json!([45, 135]), 0.5);
    let fresh = engine::run(&later, &mut NullSink).unwrap();
    let resume: std::collections::HashMap<String, Vec<u8>> = first
        .0
        .iter()
        .map(|(r, (_, _, data))| (format!("replica{r}/preshear"), data.clone()))
        .collect();
    let mut second = KeepStates::default();
    let reusing = engine::run_resuming(&later, &mut second, &resume).unwrap();
    for (a, b) in reusing.angles.iter().zip(&fresh.angles) {
        assert_eq!(a.points, b.points, "θ = {}", a.theta_deg);
    }
    assert_eq!(reusing.eta12_ss, fresh.eta12_ss);
    assert!(second.0.is_empty(), "a reused preshear is not kept again");
    let r = reused(&reusing);
    assert_eq!(r["preshear"]["reused"], true);
    assert_eq!(r["preshear"]["replicas_reused"], 2);
    assert_eq!(
        r["preshear"]["states"][0]["state_hash"],
        json!(first.0[&0].0)
    );
    // What the preshears saved: particles × their time steps.
    let steps: u64 = first.0.values().map(|(_, s, _)| s).sum();
    assert_eq!(r["particle_steps_saved_by_preshear"], json!(60 * steps));
    assert_eq!(reused(&fresh)["preshear"]["reused"], false);

    // A state of another preshear (another μ) under the same track name is never used:
    // the job computes its own, as a fresh run does.
    let other = dem(json!([45, 135]), 1.0);
    let own = engine::run(&other, &mut NullSink).unwrap();
    let refused = engine::run_resuming(&other, &mut NullSink, &resume).unwrap();
    assert_eq!(refused.angles[0].points, own.angles[0].points);
    assert_eq!(reused(&refused)["preshear"]["replicas_reused"], 0);
}

async fn store() -> (tempfile::TempDir, shearlab::store::Store, String) {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}/s.db", dir.path().display());
    let store = shearlab::store::Store::open(&url).await.unwrap();
    (dir, store, url)
}

fn state<'a>(lab: &'a str, hash: &'a str, data: &'a [u8]) -> shearlab::store::NewPreshearState<'a> {
    shearlab::store::NewPreshearState {
        lab,
        state_hash: hash,
        made_by_job: "job-a",
        replica: 0,
        steps: 10,
        particles: 60,
        data,
    }
}

#[tokio::test]
async fn stored_preshear_states_stay_in_their_lab_within_its_limits_across_restarts() {
    use shearlab::store::PreshearLimits;
    let (_dir, store, url) = store().await;
    store.create_lab("other").await.unwrap();
    store
        .put_preshear_state(&state("local", "h1", &[1; 100]))
        .await
        .unwrap();
    // Another lab never sees it.
    assert!(
        store
            .take_preshear_state("other", "h1")
            .await
            .unwrap()
            .is_none()
    );
    let (data, maker) = store
        .take_preshear_state("local", "h1")
        .await
        .unwrap()
        .unwrap();
    assert_eq!((data.len(), maker.as_str()), (100, "job-a"));
    // A limit of 250 bytes keeps the two most recently used of three 100-byte states.
    store
        .set_preshear_limits(
            "local",
            PreshearLimits {
                max_bytes: Some(250),
                max_age_s: None,
            },
        )
        .await
        .unwrap();
    store
        .put_preshear_state(&state("local", "h2", &[2; 100]))
        .await
        .unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(5)).await;
    store
        .take_preshear_state("local", "h1")
        .await
        .unwrap()
        .unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(5)).await;
    store
        .put_preshear_state(&state("local", "h3", &[3; 100]))
        .await
        .unwrap();
    let kept: Vec<String> = store
        .preshear_states("local")
        .await
        .unwrap()
        .into_iter()
        .map(|s| s.state_hash)
        .collect();
    assert_eq!(kept, ["h3", "h1"], "h2 was the least recently used");
    let total: i64 = store
        .preshear_states("local")
        .await
        .unwrap()
        .iter()
        .map(|s| s.bytes)
        .sum();
    assert!(total <= 250);
    // A state larger than the limit is not kept at all.
    store
        .put_preshear_state(&state("local", "big", &[4; 300]))
        .await
        .unwrap();
    assert!(
        store
            .take_preshear_state("local", "big")
            .await
            .unwrap()
            .is_none()
    );
    // The states survive a restart of the server (a reopened store).
    drop(store);
    let store = shearlab::store::Store::open(&url).await.unwrap();
    assert!(
        store
            .take_preshear_state("local", "h3")
            .await
            .unwrap()
            .is_some()
    );
    // Age limit 0: every state is older than that and goes.
    store
        .set_preshear_limits(
            "local",
            PreshearLimits {
                max_bytes: None,
                max_age_s: Some(0),
            },
        )
        .await
        .unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(5)).await;
    assert!(
        store
            .take_preshear_state("local", "h3")
            .await
            .unwrap()
            .is_none()
    );
    assert!(store.preshear_states("local").await.unwrap().is_empty());
}

/// `shearlab admin preshear-states`: what a lab keeps, and its limits, shown and set.
#[tokio::test]
async fn the_admin_cli_shows_a_labs_preshear_states_and_sets_their_limits() {
    let (_dir, store, url) = store().await;
    store
        .put_preshear_state(&state("local", "h1", &[1; 100]))
        .await
        .unwrap();
    let admin = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_shearlab"))
            .args(["admin", "--db", &url, "preshear-states"])
            .args(args)
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).to_string(),
            String::from_utf8_lossy(&out.stderr).to_string(),
        )
    };
    let (code, shown, _) = admin(&["local"]);
    assert_eq!(code, Some(0));
    let default_bytes = shearlab::store::DEFAULT_PRESHEAR_MAX_BYTES;
    let bytes = store.preshear_states("local").await.unwrap()[0].bytes;
    assert!(
        shown.contains(&format!("1 preshear states, {bytes} bytes"))
            && shown.contains(&format!("max_bytes {default_bytes} (default)")),
        "{shown}"
    );
    let row = shown.lines().find(|l| l.starts_with("h1\t")).expect(&shown);
    assert!(row.contains("\tjob-a\t"), "{row}");
    // Limits set per lab; a byte limit below what is kept evicts it at once.
    let (code, shown, _) = admin(&["local", "--max-bytes", "0", "--max-age-days", "2"]);
    assert_eq!(code, Some(0));
    assert!(
        shown.contains("0 preshear states, 0 bytes; max_bytes 0 (lab), max_age_s 172800 (lab)"),
        "{shown}"
    );
    assert!(store.preshear_states("local").await.unwrap().is_empty());
    let (_, shown, _) = admin(&["local", "--defaults"]);
    assert!(
        shown.contains(&format!("max_bytes {default_bytes} (default)")),
        "{shown}"
    );
    // Bad input is named.
    let (code, _, err) = admin(&["nolab"]);
    assert_eq!(code, Some(1));
    assert!(err.contains("no lab named \"nolab\""), "{err}");
    let (code, _, err) = admin(&["local", "--max-age-days", "-1"]);
    assert_ne!(code, Some(0));
    assert!(
        err.contains("--max-age-days") && err.contains("\"-1\""),
        "{err}"
    );
    let (code, _, err) = admin(&["local", "--max-bytes", "-5"]);
    assert_eq!(code, Some(1));
    assert!(err.contains("max_bytes must be at least 0"), "{err}");
}
