//! DEM ensembles and restarts through the engine: replicas are independent seeds whose mean
//! and standard error are the points; a tolerance adds replicas; a run restored from
//! checkpoints taken mid-way gives the uninterrupted run's points bit for bit; "auto"
//! stiffness moves kn the way the measured overlap says.

use std::collections::HashMap;
use std::ops::ControlFlow;

use serde_json::{Value, json};

use shearlab::engine::{self, NullSink, Report, Sink};
use shearlab::job;
use shearlab::series::Point;

fn spec(dem: Value, extra: Value) -> job::Job {
    let mut s = json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 0.04}, "theta_deg": [0, 90], "strain": 0.02},
        "dem": {"n": 60, "seed": 5}});
    for (k, v) in dem.as_object().unwrap() {
        s["dem"][k] = v.clone();
    }
    for (k, v) in extra.as_object().unwrap() {
        s[k] = v.clone();
    }
    job::from_value(s).unwrap()
}

fn run(s: &job::Job) -> Report {
    engine::run(s, &mut NullSink).unwrap()
}

fn points(r: &Report) -> Vec<Point> {
    r.angles.iter().flat_map(|a| a.points.clone()).collect()
}

fn accuracy(r: &Report) -> Value {
    serde_json::to_value(&r.accuracy).unwrap()
}

#[test]
fn replicas_are_seeds_and_points_their_mean_with_its_standard_error() {
    let pair = run(&spec(json!({"replicas": 2}), json!({})));
    let a = run(&spec(json!({"seed": 5}), json!({})));
    let b = run(&spec(json!({"seed": 6}), json!({})));
    let (pp, pa, pb) = (points(&pair), points(&a), points(&b));
    assert_eq!(pp.len(), pa.len());
    for ((p, x), y) in pp.iter().zip(&pa).zip(&pb) {
        assert_eq!(
            (p.seq, p.theta_deg, p.strain),
            (x.seq, x.theta_deg, x.strain)
        );
        let close = |u: f64, v: f64| (u - v).abs() <= 1e-12 * v.abs().max(1.0);
        assert!(close(p.eta12, 0.5 * (x.eta12 + y.eta12)));
        assert!(close(p.eta32, 0.5 * (x.eta32 + y.eta32)));
        assert!(close(p.fabric[3], 0.5 * (x.fabric[3] + y.fabric[3])));
        // Two samples: s = |x − y|/√2, standard error s/√2 = |x − y|/2.
        assert!(close(p.eta12_err.unwrap(), 0.5 * (x.eta12 - y.eta12).abs()));
        assert!(close(p.eta32_err.unwrap(), 0.5 * (x.eta32 - y.eta32).abs()));
        assert!(x.eta12_err.is_none(), "one replica has no error bar");
    }
    let ss = pair.eta12_ss.unwrap();
    // The steady split: hydrodynamic + contact = total.
    let parts = pair.eta12_ss_parts.unwrap();
    let (h, c) = (parts.hydrodynamic, parts.contact);
    assert!(
        (h + c - ss).abs() < 1e-9 * ss && h > 1.0,
        "{h} + {c} vs {ss}"
    );
    assert!((ss - 0.5 * (a.eta12_ss.unwrap() + b.eta12_ss.unwrap())).abs() < 1e-12 * ss);
    let acc = accuracy(&pair);
    assert_eq!(acc["replicas"], 2);
    let replica_err = acc["eta12_ss_err_replicas"].as_f64().unwrap();
    assert!((replica_err - 0.5 * (a.eta12_ss.unwrap() - b.eta12_ss.unwrap()).abs()).abs() < 1e-12);
    // One sample in the averaged tail (the last quarter of 4 outputs): no block error.
    assert_eq!(acc["eta12_ss_samples"], 1);
    assert!(acc["eta12_ss_err_blocks"].is_null());
    let long = run(&spec(
        json!({}),
        json!({"protocol": {"preshear": {"strain": 0.16}, "theta_deg": [0], "strain": 0.01}}),
    ));
    let long_acc = accuracy(&long);
    assert_eq!(long_acc["eta12_ss_samples"], 4);
    let blocks = long_acc["eta12_ss_err_blocks"].as_f64().unwrap();
    assert!(blocks > 0.0 && blocks < long.eta12_ss.unwrap());
    assert_eq!(
        acc["steps"].as_u64().unwrap(),
        accuracy(&a)["steps"].as_u64().unwrap() + accuracy(&b)["steps"].as_u64().unwrap()
    );
}

#[test]
fn a_tolerance_adds_replicas_until_met_or_capped() {
    // Loose: the pilot of two replicas already meets it.
    let loose = run(&spec(json!({}), json!({"tolerance": 1.0})));
    let acc = accuracy(&loose);
    assert_eq!(
        (acc["replicas"].as_u64(), acc["tolerance_met"].as_bool()),
        (Some(2), Some(true))
    );
    let worst = acc["max_relative_error"].as_f64().unwrap();
    assert!(worst <= 1.0);
    // Tight: the pilot's error asks for more than the cap of 3; the cap is reported.
    let tight = run(&spec(
        json!({"max_replicas": 3}),
        json!({"tolerance": 1e-3}),
    ));
    let acc = accuracy(&tight);
    assert_eq!(acc["replicas"], 3);
    assert_eq!(acc["tolerance_met"], false);
    // The points are those of the fixed three-replica ensemble.
    let three = run(&spec(json!({"replicas": 3}), json!({})));
    for (p, q) in points(&tight).iter().zip(points(&three).iter()) {
        assert_eq!((p.seq, p.eta12, p.eta12_err), (q.seq, q.eta12, q.eta12_err));
    }
    // A tolerance between the two: the number of replicas follows SE ∝ 1/√R from the pilot.
    let pilot = run(&spec(json!({"replicas": 2}), json!({})));
    let pilot_worst = accuracy(&pilot)["max_relative_error"]
        .as_f64()
        .unwrap_or(0.0);
    let tol = (pilot_worst / 2.0).max(1e-3);
    let mid = run(&spec(
        json!({"max_replicas": 64}),
        json!({"tolerance": tol}),
    ));
    let expected = ((2.0 * (pilot_worst / tol).powi(2)).ceil() as u64).clamp(2, 64);
    assert_eq!(accuracy(&mid)["replicas"].as_u64().unwrap(), expected);
}

/// Keeps every checkpoint, and a snapshot of them taken when the `at`-th arrives.
struct Recorder {
    at: usize,
    seen: usize,
    latest: HashMap<String, Vec<u8>>,
    snapshot: Option<HashMap<String, Vec<u8>>>,
}

impl Sink for Recorder {
    fn points(&mut self, _batch: &[Point]) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
    fn checkpoint(&mut self, track: &str, _strain: f64, data: Vec<u8>) {
        self.latest.insert(track.to_string(), data);
        self.seen += 1;
        if self.seen == self.at {
            self.snapshot = Some(self.latest.clone());
        }
    }
}

#[test]
fn a_run_restored_from_mid_run_checkpoints_gives_the_same_points() {
    let s = spec(
        json!({"replicas": 2, "checkpoint_every_strain": 0.01}),
        json!({"protocol": {"preshear": {"strain": 0.04}, "theta_deg": [0, 60, 120], "strain": 0.04}}),
    );
    let mut probe = Recorder {
        at: 0,
        seen: 0,
        latest: HashMap::new(),
        snapshot: None,
    };
    let whole = engine::run(&s, &mut probe).unwrap();
    // Preshears checkpoint at every output (4 each), branches at every output after 0⁺.
    assert!(probe.latest.contains_key("replica1/preshear"));
    assert!(probe.latest.contains_key("replica0/angle2"));
    let total = probe.seen;
    for at in [3, total / 2, total - 2] {
        let mut rec = Recorder {
            at,
            seen: 0,
            latest: HashMap::new(),
            snapshot: None,
        };
        engine::run(&s, &mut rec).unwrap();
        let resume = rec.snapshot.unwrap();
        let again = engine::run_resuming(&s, &mut NullSink, &resume).unwrap();
        assert_eq!(
            points(&again),
            points(&whole),
            "restored at checkpoint {at}"
        );
        assert_eq!(again.eta12_ss, whole.eta12_ss);
        let resumed = accuracy(&again)["resumed_tracks"].as_u64().unwrap();
        assert!(resumed >= 1, "at {at}: nothing was restored");
    }
    // Checkpoints of another job are not used.
    let other = spec(json!({"replicas": 2, "seed": 9}), json!({}));
    let r = engine::run_resuming(&other, &mut NullSink, &probe.latest).unwrap();
    assert_eq!(accuracy(&r)["resumed_tracks"], 0);
    // Garbage is ignored, not trusted.
    let garbage: HashMap<String, Vec<u8>> =
        [("replica0/preshear".to_string(), vec![1, 2, 3])].into();
    let r = engine::run_resuming(&s, &mut NullSink, &garbage).unwrap();
    assert_eq!(points(&r), points(&whole));
}

#[test]
fn auto_stiffness_moves_kn_towards_the_overlap_target() {
    // Past the tuning's start strain (0.2), at a dilute φ whose overlaps stay far below
    // 5 %: the tuning softens kn (and kt) from 1e4, never below its floor of 1e3.
    let s = spec(
        json!({"kn": "auto", "kt": "auto"}),
        json!({"phi": 0.45, "protocol": {"preshear": {"strain": 0.25}, "theta_deg": [0], "strain": 0.05}}),
    );
    let r = run(&s);
    let acc = accuracy(&r);
    assert_eq!(
        (acc["kn_auto"].as_bool(), acc["kt_auto"].as_bool()),
        (Some(true), Some(true))
    );
    let overlap = acc["max_overlap"].as_f64().unwrap();
    let kn = acc["kn_final"].as_f64().unwrap();
    assert!(overlap < 0.05, "overlap {overlap}");
    assert!((1e3..1e4).contains(&kn), "kn {kn}");
    // Fixed stiffness stays fixed.
    let fixed = run(&spec(json!({}), json!({})));
    assert_eq!(accuracy(&fixed)["kn_final"], 1e4);
}
