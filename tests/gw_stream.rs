//! A model job's CSV streamed while its angles are solved (`output::stream_csv`, what
//! `shearlab run` writes) against the CSV of the same job's whole report (`output::write_csv`
//! after `engine::run`, the service's path): the same bytes for every kind of model job —
//! exact and adaptive, jams in the rotation and in the preshear, angles derived by the mirror
//! rule before and after their source, with and without jams — on pools of one, two and
//! three threads, and the same jams and point counts in the two reports; and what a stream
//! holds at once.

use std::io::{self, Write};
use std::sync::atomic::{AtomicUsize, Ordering};

use serde_json::{Value, json};

use shearlab::engine::{self, NullSink, Report};
use shearlab::job;
use shearlab::output;

fn jobs() -> Vec<(&'static str, Value)> {
    let sweep: Vec<u32> = (0..=36).map(|k| 5 * k).collect();
    vec![
        (
            "sweep",
            json!({"kind": "gw", "phi": 0.45,
                "protocol": {"theta_deg": sweep, "strain": 4.0}, "output": {"points": 150}}),
        ),
        (
            "mirror, derived before and after the source",
            json!({"kind": "gw", "phi": 0.55,
                "protocol": {"theta_deg": [30, -30, -90, 90, 45], "strain": 3, "mirror": true},
                "output": {"points": 60}}),
        ),
        (
            "mirror, adaptive",
            json!({"kind": "gw", "phi": 0.55, "gw": {"method": "adaptive"},
                "protocol": {"theta_deg": [-30, 30, 90, -90], "strain": 3, "mirror": true},
                "output": {"points": 60}}),
        ),
        (
            "jams in the rotation",
            json!({"kind": "gw", "phi": 0.5795,
                "protocol": {"theta_deg": [0, 20, 90, 180], "strain": 5.0},
                "output": {"points": 200}, "tolerance": 1e-9}),
        ),
        (
            "jams in the rotation, adaptive",
            json!({"kind": "gw", "phi": 0.5795, "gw": {"method": "adaptive"},
                "protocol": {"theta_deg": [0, 20, 90, 180], "strain": 5.0},
                "output": {"points": 100}, "tolerance": 1e-8}),
        ),
        (
            "jams in the preshear",
            json!({"kind": "gw", "phi": 0.5799,
                "protocol": {"preshear": {"strain": 10.0}, "theta_deg": [0, 90], "strain": 1.0}}),
        ),
        (
            "mirror with jams",
            json!({"kind": "gw", "phi": 0.5795,
                "protocol": {"theta_deg": [-20, 20, 90, -90], "strain": 5.0, "mirror": true},
                "output": {"points": 120}, "tolerance": 1e-9}),
        ),
        (
            "one angle",
            json!({"kind": "gw", "phi": 0.3, "protocol": {"theta_deg": [135], "strain": 2.0}}),
        ),
    ]
}

fn whole(job: &job::Job) -> (Report, Vec<u8>) {
    let report = engine::run(job, &mut NullSink).expect("engine runs");
    let mut csv = Vec::new();
    output::write_csv(&report, &mut csv).unwrap();
    (report, csv)
}

fn streamed(job: &job::Job) -> (Report, Vec<u8>) {
    let mut csv = Vec::new();
    let report = output::stream_csv(job, &mut csv).expect("stream runs");
    (report, csv)
}

/// The accuracy as JSON, without what the mirror rule reused (a stream solves every angle).
fn accuracy_but_reuse(r: &Report) -> Value {
    let mut a = serde_json::to_value(&r.accuracy).unwrap();
    a.as_object_mut().unwrap().remove("reused");
    a
}

#[test]
fn the_streamed_csv_is_the_whole_reports_csv_byte_for_byte() {
    for threads in [1, 2, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        for (name, spec) in jobs() {
            let job = job::from_value(spec).expect("valid job");
            let (full, expected) = whole(&job);
            // The premise of each case.
            if name.contains("jam") {
                assert!(full.jammed().count() > 0, "{name}: nothing jammed");
            }
            let mirrored = |r: &Report| {
                let reused = serde_json::to_value(&r.accuracy).unwrap()["reused"].clone();
                reused["mirrored_angles"].as_array().map_or(0, Vec::len)
            };
            if name.contains("mirror") {
                assert_eq!(
                    mirrored(&full),
                    2,
                    "{name}: the mirror rule derives two angles"
                );
            }
            let (stream, got) = pool.install(|| streamed(&job));
            assert!(
                got == expected,
                "{name}, {threads} threads: the streamed CSV differs ({} vs {} bytes)",
                got.len(),
                expected.len()
            );
            // The stream keeps no points, but the same angles, jams and totals.
            assert!(stream.angles.iter().all(|a| a.points.is_empty()), "{name}");
            let angles = |r: &Report| {
                r.angles
                    .iter()
                    .map(|a| (a.theta_deg, a.jam.map(|j| j.strain.to_bits())))
                    .collect::<Vec<_>>()
            };
            assert_eq!(angles(&stream), angles(&full), "{name}");
            assert_eq!(stream.timing.points, full.timing.points, "{name}");
            assert_eq!(stream.eta12_ss, full.eta12_ss, "{name}");
            let (mut ours, mut theirs) = (accuracy_but_reuse(&stream), accuracy_but_reuse(&full));
            if mirrored(&full) > 0 {
                // The stream solved the derived angles too: more adaptive steps, if any.
                for a in [&mut ours, &mut theirs] {
                    let a = a.as_object_mut().unwrap();
                    a.remove("adaptive_steps");
                    a.remove("adaptive_rejected");
                }
            }
            assert_eq!(ours, theirs, "{name}");
            assert_eq!(mirrored(&stream), 0, "{name}: a stream solves every angle");
            assert!(stream.summary.is_none());
        }
    }
}

/// A writer that fails after `left` bytes.
struct FailsAfter {
    left: usize,
    written: usize,
}

impl Write for FailsAfter {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if buf.len() > self.left {
            return Err(io::Error::other("disk full"));
        }
        self.left -= buf.len();
        self.written += buf.len();
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

#[test]
fn a_failed_write_ends_the_stream_with_the_writers_error() {
    let (_, spec) = jobs().remove(0);
    let job = job::from_value(spec).unwrap();
    let (_, expected) = whole(&job);
    let mut w = FailsAfter {
        left: expected.len() / 3,
        written: 0,
    };
    match output::stream_csv(&job, &mut w) {
        Err(output::StreamError::Write { error, report }) => {
            assert_eq!(error.to_string(), "disk full");
            assert!(
                report.is_some_and(|r| r.stopped),
                "the run stopped at the failed write"
            );
        }
        other => panic!("expected the write error, got {other:?}"),
    }
    // Whole angles were written before it, never a torn row.
    assert!(w.written > 0 && w.written < expected.len());
    assert_eq!(expected[w.written - 1], b'\n');
}

#[test]
fn other_kinds_are_not_streamed() {
    let spec = json!({"kind": "dem", "phi": 0.5, "dem": {"n": 60, "seed": 3},
        "protocol": {"preshear": {"strain": 0.5}, "theta_deg": [0], "strain": 0.1}});
    let Ok(job) = job::from_value(spec) else {
        panic!("a small DEM job is valid");
    };
    let mut sink = Vec::new();
    let refused = output::stream_csv(&job, &mut sink);
    assert!(
        matches!(
            refused,
            Err(output::StreamError::NotAModelJob(job::Kind::Dem))
        ),
        "{refused:?}"
    );
    assert!(
        sink.is_empty(),
        "nothing written for a job that does not stream"
    );
}

/// A consumer that only counts: the outputs made and not yet taken, at most.
struct Counting {
    made: AtomicUsize,
}

impl shearlab::model::AngleConsumer for Counting {
    type Open = ();
    type Done = ();
    fn open(&self, _: usize, _: f64, _: usize) {}
    fn point(&self, _: &mut (), _: &shearlab::series::Point) {}
    fn close(&self, _: (), _: Option<shearlab::model::Jam>) {
        self.made.fetch_add(1, Ordering::SeqCst);
    }
}

/// An ascending symmetric sweep (−90 … 90, every negative angle derived from a positive one
/// listed after it) streams with a few angles held, not half of them, on pools of 1–3.
#[test]
fn a_stream_holds_a_few_angles_whatever_the_order_of_mirrored_angles() {
    let sweep: Vec<i32> = (-18..=18).map(|k| 5 * k).collect();
    let job = job::from_value(json!({"kind": "gw", "phi": 0.45,
        "protocol": {"theta_deg": sweep, "strain": 4.0, "mirror": true},
        "output": {"points": 400}}))
    .unwrap();
    for threads in [1, 2, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let counting = Counting {
            made: AtomicUsize::new(0),
        };
        let (mut taken, mut held) = (0, 0);
        let report = pool.install(|| {
            engine::stream_model(&job, &counting, &mut |()| {
                taken += 1;
                held = held.max(counting.made.load(Ordering::SeqCst) - taken + 1);
                std::ops::ControlFlow::Continue(())
            })
        });
        let report = report.expect("a model job").expect("runs");
        assert_eq!(taken, sweep.len());
        assert_eq!(report.angles.len(), sweep.len());
        assert!(
            held <= 2 * threads + 1,
            "{threads} threads: {held} angles held at once"
        );
    }
}
