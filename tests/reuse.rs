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
        phi: 0.4,
        preshear_strain: 0.05,
        seed: Some(1),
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
    // The state's φ, preshear strain and seed, in the header's columns.
    let header: Vec<&str> = shown
        .lines()
        .find(|l| l.starts_with("state_hash\t"))
        .expect(&shown)
        .split('\t')
        .collect();
    let fields: Vec<&str> = row.split('\t').collect();
    assert_eq!(header.len(), fields.len(), "{shown}");
    let column = |name: &str| fields[header.iter().position(|h| *h == name).expect(name)];
    assert_eq!(
        (column("phi"), column("preshear_strain"), column("seed")),
        ("0.4", "0.05", "1")
    );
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

// ---- The cache through a real server (its worker keeps and hands out the states) ----

struct Http<'a> {
    s: &'a common::Server,
}

impl Http<'_> {
    async fn send(
        &self,
        method: reqwest::Method,
        path: &str,
        token: &str,
        body: Option<&Value>,
    ) -> (u16, String) {
        let mut r = self
            .s
            .http
            .request(method, self.s.url(path))
            .bearer_auth(token);
        if let Some(b) = body {
            r = r.json(b);
        }
        let r = r.send().await.unwrap();
        (r.status().as_u16(), r.text().await.unwrap())
    }

    async fn get(&self, path: &str, token: &str) -> Value {
        let (status, body) = self.send(reqwest::Method::GET, path, token, None).await;
        assert_eq!(status, 200, "GET {path}: {body}");
        serde_json::from_str(&body).unwrap()
    }

    /// Submit (no deduplication) and wait for the end; the finished job.
    async fn run(&self, spec: &Value, token: &str) -> Value {
        let (status, body) = self
            .send(
                reqwest::Method::POST,
                "/api/v1/jobs?dedup=false",
                token,
                Some(spec),
            )
            .await;
        assert_eq!(status, 201, "{body}");
        let id = serde_json::from_str::<Value>(&body).unwrap()["id"]
            .as_str()
            .unwrap()
            .to_string();
        for _ in 0..2400 {
            let job = self.get(&format!("/api/v1/jobs/{id}"), token).await;
            if ["succeeded", "failed", "cancelled"].contains(&job["status"].as_str().unwrap()) {
                assert_eq!(job["status"], "succeeded", "{job}");
                return job;
            }
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
        panic!("job {id} did not finish");
    }

    async fn csv(&self, id: &str, token: &str) -> String {
        let (status, body) = self
            .send(
                reqwest::Method::GET,
                &format!("/api/v1/jobs/{id}/series?format=csv"),
                token,
                None,
            )
            .await;
        assert_eq!(status, 200, "{body}");
        body
    }
}

/// A preshear long against its branches, so that skipping it shows in the CPU time.
fn served_dem(theta: Value) -> Value {
    json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 0.2}, "theta_deg": theta, "strain": 0.02},
        "dem": {"n": 60, "seed": 7, "replicas": 2, "output_every_strain": 0.01}})
}

async fn lab_token(
    store: &shearlab::store::Store,
    lab: &str,
    scope: shearlab::auth::Scope,
) -> String {
    store
        .create_token(&shearlab::store::NewToken {
            lab: lab.into(),
            scope,
            label: None,
            expires_at: None,
            limits: Default::default(),
        })
        .await
        .unwrap()
        .1
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_served_job_branches_from_the_state_another_job_of_its_lab_left_and_only_there() {
    use shearlab::auth::Scope;
    let s = common::Server::start_with(1, shearlab::api::auth::AuthMode::Token).await;
    let store = shearlab::store::Store::open(&s.db()).await.unwrap();
    store.create_lab("alpha").await.unwrap();
    store.create_lab("beta").await.unwrap();
    let alpha = lab_token(&store, "alpha", Scope::Write).await;
    let alpha_read = lab_token(&store, "alpha", Scope::Read).await;
    let beta = lab_token(&store, "beta", Scope::Write).await;
    let http = Http { s: &s };

    // Today θ = 90° in lab alpha: its worker keeps the two replicas' finished preshears.
    let a = http.run(&served_dem(json!([90])), &alpha).await;
    let a_id = a["id"].as_str().unwrap();
    let list = http.get("/api/v1/preshear-states", &alpha_read).await;
    let states = list["states"].as_array().unwrap().clone();
    assert_eq!(states.len(), 2, "{list}");
    for st in &states {
        assert_eq!(st["made_by_job"], a_id);
        assert_eq!(
            (
                &st["phi"],
                &st["particles"],
                &st["preshear_strain"],
                &st["seed"]
            ),
            (&json!(0.4), &json!(60), &json!(0.2), &json!(7))
        );
        assert_eq!(st["engine_version"], shearlab::dem::ENGINE_VERSION);
        assert!(st["bytes"].as_i64().unwrap() > 60 * 8 * 6, "{st}");
        assert!(st["created_at"].as_i64().unwrap() <= st["last_used_at"].as_i64().unwrap());
    }
    let mut replicas: Vec<i64> = states
        .iter()
        .map(|s| s["replica"].as_i64().unwrap())
        .collect();
    replicas.sort();
    assert_eq!(replicas, [0, 1]);
    let default_bytes = shearlab::store::DEFAULT_PRESHEAR_MAX_BYTES;
    assert_eq!(
        list["limits"],
        json!({"max_bytes": {"value": default_bytes, "origin": "default"},
               "max_age_s": {"value": shearlab::store::DEFAULT_PRESHEAR_MAX_AGE_S, "origin": "default"}})
    );
    let total: i64 = states.iter().map(|s| s["bytes"].as_i64().unwrap()).sum();
    assert_eq!(list["bytes"], total);
    // Lab beta keeps nothing of alpha's.
    let beta_list = http.get("/api/v1/preshear-states", &beta).await;
    assert_eq!(beta_list["states"], json!([]), "{beta_list}");

    // DELETE: another lab's state is a 404 like one that does not exist (beta keeps no
    // state yet), and a `read` token may list but not delete.
    let hash = states[0]["state_hash"].as_str().unwrap();
    let path = format!("/api/v1/preshear-states/{hash}");
    let foreign = http.send(reqwest::Method::DELETE, &path, &beta, None).await;
    let absent = http
        .send(
            reqwest::Method::DELETE,
            "/api/v1/preshear-states/0000",
            &beta,
            None,
        )
        .await;
    assert_eq!(foreign.0, 404, "{}", foreign.1);
    assert_eq!(foreign.1.replace(hash, "H"), absent.1.replace("0000", "H"));
    let read_only = http
        .send(reqwest::Method::DELETE, &path, &alpha_read, None)
        .await;
    assert_eq!(read_only.0, 403, "{}", read_only.1);
    assert_eq!(
        http.get("/api/v1/preshear-states", &alpha).await["states"]
            .as_array()
            .unwrap()
            .len(),
        2
    );

    // Tomorrow θ = 45°, 135° with the same preshear, in alpha and in beta.
    let later = served_dem(json!([45, 135]));
    let b = http.run(&later, &alpha).await;
    let b_id = b["id"].as_str().unwrap();
    let fresh = http.run(&later, &beta).await;
    let fresh_id = fresh["id"].as_str().unwrap();
    let summary = |id: String, token: String| {
        let http = &http;
        async move {
            http.get(&format!("/api/v1/jobs/{id}/summary"), &token)
                .await
        }
    };
    let sb = summary(b_id.into(), alpha.clone()).await;
    let sf = summary(fresh_id.into(), beta.clone()).await;
    let rb = &sb["accuracy"]["reused"]["preshear"];
    assert_eq!(
        (&rb["reused"], &rb["replicas_reused"]),
        (&json!(true), &json!(2)),
        "{sb}"
    );
    for st in rb["states"].as_array().unwrap() {
        assert_eq!(st["made_by_job"], a_id, "{st}");
        let kept = states
            .iter()
            .find(|k| k["state_hash"] == st["state_hash"])
            .expect("the state reused is one the list showed");
        assert_eq!(
            st["particle_steps"],
            json!(60 * kept["steps"].as_i64().unwrap())
        );
    }
    // Beta recomputes: no state of alpha's is ever used.
    let rf = &sf["accuracy"]["reused"]["preshear"];
    assert_eq!(
        (&rf["reused"], &rf["replicas_reused"]),
        (&json!(false), &json!(0)),
        "{sf}"
    );
    // Bit for bit the fresh computation, in the other lab and through `shearlab run`.
    let csv_b = http.csv(b_id, &alpha).await;
    assert_eq!(csv_b, http.csv(fresh_id, &beta).await);
    assert_eq!(csv_b, common::cli_csv(&later));
    assert!(csv_b.lines().count() > 2 * 3, "{csv_b}");
    // It did no preshear: 0.2 strain per replica against 2 × 0.02 of branches, so it took
    // far fewer time steps than the fresh run (which computed 10 times the strain). Counted
    // in steps, not CPU seconds: the server's process time also holds whatever else it ran.
    // (`accuracy.steps` counts the job's whole history, the reused preshear's steps
    // included, so the steps computed are those less the ones the reuse saved.)
    let computed = |s: &Value| {
        let a = &s["accuracy"];
        let saved = a["reused"]["particle_steps_saved_by_preshear"]
            .as_u64()
            .unwrap();
        a["steps"].as_u64().unwrap() - saved / a["particles"].as_u64().unwrap()
    };
    assert_eq!(computed(&sf), sf["accuracy"]["steps"].as_u64().unwrap());
    assert!(
        computed(&sb) < computed(&sf) / 2,
        "{} vs {}",
        computed(&sb),
        computed(&sf)
    );
    // The states were used once, and beta now keeps its own.
    let list = http.get("/api/v1/preshear-states", &alpha).await;
    assert!(
        list["states"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s["uses"] == 1),
        "{list}"
    );
    let beta_list = http.get("/api/v1/preshear-states", &beta).await;
    let beta_states = beta_list["states"].as_array().unwrap();
    assert_eq!(beta_states.len(), 2);
    assert!(beta_states.iter().all(|s| s["made_by_job"] == fresh_id));

    // Alpha deletes one of its states (beta's state of the same key stays).
    let gone = http
        .send(reqwest::Method::DELETE, &path, &alpha, None)
        .await;
    assert_eq!(gone.0, 204, "{}", gone.1);
    let again = http
        .send(reqwest::Method::DELETE, &path, &alpha, None)
        .await;
    assert_eq!(again.0, 404);
    let list = http.get("/api/v1/preshear-states", &alpha).await;
    assert_eq!(list["states"].as_array().unwrap().len(), 1, "{list}");
    assert_eq!(
        http.get("/api/v1/preshear-states", &beta).await["states"]
            .as_array()
            .unwrap()
            .len(),
        2
    );
    // A lab's own limit is shown as such.
    store
        .set_preshear_limits(
            "alpha",
            shearlab::store::PreshearLimits {
                max_bytes: Some(default_bytes / 2),
                max_age_s: None,
            },
        )
        .await
        .unwrap();
    let list = http.get("/api/v1/preshear-states", &alpha).await;
    assert_eq!(
        list["limits"]["max_bytes"],
        json!({"value": default_bytes / 2, "origin": "lab"})
    );
    assert_eq!(list["limits"]["max_age_s"]["origin"], "default");
    s.stop().await;
}

// ---- dem.initial: known by its contents, not by its name ----

const CONFIGURATION: &str = "tests/data/lfdem/D3N200VF0.45Bidi1.4_0.5Cubic_1.dat";
/// Another state at the same φ and N (an LF_DEM restart after 10 strain units).
const RESTART: &str = "tests/data/lfdem/preshear_phi0.45_N200_strain10.bin";

fn initial_spec(path: &str) -> Value {
    json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 0.02}, "theta_deg": [0], "strain": 0.01},
        "dem": {"initial": path, "compat": "lfdem"}})
}

fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    hex::encode(Sha256::digest(bytes))
}

#[test]
fn a_run_whose_state_file_changed_since_submission_fails_naming_it() {
    let restart = std::fs::read(RESTART).unwrap();
    let mut spec = initial_spec(CONFIGURATION);
    // Pinned to other contents than the file has now.
    spec["dem"]["initial_sha256"] = json!(sha256_hex(&restart));
    let e = engine::run(&job::from_value(spec.clone()).unwrap(), &mut NullSink)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("changed since the job was submitted") && e.contains(CONFIGURATION),
        "{e}"
    );
    // Pinned to its own contents, it runs; the pin is in the content hash.
    let own = sha256_hex(&std::fs::read(CONFIGURATION).unwrap());
    spec["dem"]["initial_sha256"] = json!(own);
    let pinned = job::from_value(spec.clone()).unwrap();
    assert!(engine::run(&pinned, &mut NullSink).is_ok());
    let unpinned = job::from_value(initial_spec(CONFIGURATION)).unwrap();
    assert_ne!(pinned.hash(), unpinned.hash());
    // Not a SHA-256, or without a file: refused by name.
    spec["dem"]["initial_sha256"] = json!("ABC");
    let e = job::from_value(spec.clone()).unwrap_err();
    assert!(
        e.errors().iter().any(|f| f.path == "dem.initial_sha256"),
        "{e}"
    );
    let mut no_file = served_dem(json!([90]));
    no_file["dem"]["initial_sha256"] = json!(own);
    let e = job::from_value(no_file).unwrap_err();
    assert!(
        e.errors().iter().any(|f| f.path == "dem.initial_sha256"),
        "{e}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_state_file_changed_under_the_same_name_is_a_new_job_and_never_reused() {
    let dir = tempfile::tempdir().unwrap();
    let states = dir.path().join("states");
    std::fs::create_dir_all(&states).unwrap();
    let configuration = std::fs::read(CONFIGURATION).unwrap();
    let restart = std::fs::read(RESTART).unwrap();
    std::fs::write(states.join("a.dat"), &configuration).unwrap();
    let db = format!("sqlite://{}/lab.db", dir.path().display());
    let mut server = common::spawn_serve_env(
        &db,
        3,
        &[("SHEARLAB_INITIAL_STATES_DIR", states.to_str().unwrap())],
    );
    let (http, base) = (reqwest::Client::new(), server.base.clone());
    let spec = initial_spec("a.dat");
    let submit = |query: &'static str| {
        let (http, base, spec) = (http.clone(), base.clone(), spec.clone());
        async move {
            let r = http
                .post(format!("{base}/api/v1/jobs{query}"))
                .json(&spec)
                .send()
                .await
                .unwrap();
            (r.status().as_u16(), r.json::<Value>().await.unwrap())
        }
    };
    let reused_of = |id: String| {
        let (http, base) = (http.clone(), base.clone());
        async move {
            common::get_json(&http, format!("{base}/api/v1/jobs/{id}/summary")).await["accuracy"]
                ["reused"]["preshear"]
                .clone()
        }
    };

    // The file's contents are pinned at submission, and its particles counted: the header
    // `# np1 np2 …` says 147 + 53.
    let (status, first) = submit("").await;
    assert_eq!(status, 201, "{first}");
    assert_eq!(
        first["spec"]["dem"]["initial_sha256"],
        sha256_hex(&configuration)
    );
    let header: Vec<usize> = String::from_utf8_lossy(&configuration)
        .lines()
        .nth(1)
        .unwrap()
        .split_whitespace()
        .skip(1)
        .take(2)
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(header.iter().sum::<usize>(), 200);
    assert_eq!(
        first["estimate"]["expected"]["particles"],
        json!([200]),
        "{first}"
    );
    assert!(
        first["estimate"]["expected"]["particle_steps"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    let first_id = first["id"].as_str().unwrap().to_string();
    assert_eq!(
        common::wait_for(&http, &base, &first_id).await["status"],
        "succeeded"
    );
    let kept = common::get_json(&http, format!("{base}/api/v1/preshear-states")).await;
    let kept = kept["states"].as_array().unwrap().clone();
    assert_eq!(kept.len(), 1, "{kept:?}");
    assert_eq!(
        (&kept[0]["particles"], &kept[0]["seed"], &kept[0]["phi"]),
        (&json!(200), &Value::Null, &json!(0.45))
    );
    let csv_first = common::text(
        &http,
        format!("{base}/api/v1/jobs/{first_id}/series?format=csv"),
    )
    .await;
    assert_eq!(csv_first, common::cli_csv(&initial_spec(CONFIGURATION)));

    // Other contents under the same name: another job (no deduplication to the first), which
    // computes its own preshear and gives the series of that file.
    std::fs::write(states.join("a.dat"), &restart).unwrap();
    let (status, second) = submit("").await;
    assert_eq!(
        status, 201,
        "deduplicated to the job of the old contents: {second}"
    );
    assert_ne!(second["spec_hash"], first["spec_hash"]);
    assert_eq!(
        second["spec"]["dem"]["initial_sha256"],
        sha256_hex(&restart)
    );
    let second_id = second["id"].as_str().unwrap().to_string();
    assert_eq!(
        common::wait_for(&http, &base, &second_id).await["status"],
        "succeeded"
    );
    let r = reused_of(second_id.clone()).await;
    assert_eq!(
        (&r["reused"], &r["replicas_reused"]),
        (&json!(false), &json!(0)),
        "{r}"
    );
    let csv_second = common::text(
        &http,
        format!("{base}/api/v1/jobs/{second_id}/series?format=csv"),
    )
    .await;
    assert_eq!(csv_second, common::cli_csv(&initial_spec(RESTART)));
    assert_ne!(csv_second, csv_first);

    // The old contents back: the state made from them is found again.
    std::fs::write(states.join("a.dat"), &configuration).unwrap();
    let (status, third) = submit("?dedup=false").await;
    assert_eq!(status, 201);
    assert_eq!(third["spec_hash"], first["spec_hash"]);
    let third_id = third["id"].as_str().unwrap().to_string();
    assert_eq!(
        common::wait_for(&http, &base, &third_id).await["status"],
        "succeeded"
    );
    let r = reused_of(third_id.clone()).await;
    assert_eq!(r["reused"], true, "{r}");
    assert_eq!(r["states"][0]["made_by_job"], json!(first_id));
    let csv_third = common::text(
        &http,
        format!("{base}/api/v1/jobs/{third_id}/series?format=csv"),
    )
    .await;
    assert_eq!(csv_third, csv_first);

    // A pin that is not the file's is refused at submission, by name.
    let mut wrong = initial_spec("a.dat");
    wrong["dem"]["initial_sha256"] = json!(sha256_hex(&restart));
    let r = http
        .post(format!("{base}/api/v1/jobs"))
        .json(&wrong)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 422);
    let v: Value = r.json().await.unwrap();
    assert!(
        v["errors"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["field"] == "dem.initial_sha256"),
        "{v}"
    );
    server.child.kill().unwrap();
    let _ = server.child.wait();
}
