//! Experiments along flow programs (`protocol.programs`) against independent truth: files
//! synthesised here from the GW model's program output — the forces η12, η32 of each point
//! in its velocity frame, rotated onto the stage axes, with seeded noise of known size, and
//! the stage positions integrated along the path — must give back the GW points within the
//! noise, through the conversion and through the server (store, series, summary). And the
//! checks that refuse what does not fit: positions that disagree with the program, a path
//! beyond the stroke, a `flow` segment, a θ-style file, a force segment without positions.

mod common;

use serde_json::{Value, json};

use common::Server;
use shearlab::engine::{self, NullSink, Report};
use shearlab::experiment::convert::Options;
use shearlab::experiment::ingest;
use shearlab::series::Point;

const ETA0: f64 = 38.4;
const AREA: f64 = 1.2e-3;
const RATE: f64 = 0.4;
const GAP: f64 = 1e-3;
const PRESHEAR: f64 = 5.0;
/// Points per segment of the GW output: a sample every 0.005 strain units.
const PER_UNIT: usize = 200;

/// shear 0° then 90°, then a quarter turn on to 180°; force control along 30°.
fn programs() -> Value {
    json!([
        {"label": "a right angle, then a quarter turn", "segments": [
            {"shear": {"direction_deg": 0, "strain": 0.5}},
            {"shear": {"direction_deg": 90, "strain": 1.0}},
            {"turn": {"from_deg": 90, "to_deg": 180, "strain": 1.0}}]},
        {"label": "force at 30°", "segments": [
            {"force": {"direction_deg": 30, "strain": 1.0}}]}
    ])
}

fn experiment(programs: Value) -> Value {
    json!({"kind": "experiment", "phi": 0.45,
        "protocol": {"preshear": {"strain": PRESHEAR}, "programs": programs, "rate": RATE},
        "instrument": {"plate_area_m2": AREA, "gap_m": GAP},
        "sample": {"eta0_pa_s": ETA0}})
}

/// The GW truth: each program's points on a grid of 0.005 in every segment.
fn gw_truth() -> Report {
    // Every segment here is 0.5 or 1.0 long: 0.5 strain units of the grid each.
    let spec = json!({"kind": "gw", "phi": 0.45,
        "protocol": {"preshear": "steady", "programs": programs()},
        "output": {"strains": (0..=PER_UNIT).map(|k| k as f64 / PER_UNIT as f64).collect::<Vec<_>>()}});
    let job = shearlab::job::from_value(spec).unwrap();
    engine::run(&job, &mut NullSink).unwrap()
}

/// A seeded normal generator (xorshift64* and Box–Muller), written here.
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        ((x >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// Newtons of a viscosity in units of η0.
fn force(eta: f64) -> f64 {
    eta * ETA0 * AREA * RATE
}

/// The samples of a file: one per program strain, a segment's end being the next one's 0⁺
/// (the GW output gives both: the earlier one is dropped).
fn samples(points: &[Point]) -> Vec<Point> {
    let mut out: Vec<Point> = Vec::new();
    for p in points {
        if let Some(last) = out.last()
            && (last.strain - p.strain).abs() < 1e-12
        {
            out.pop();
        }
        out.push(*p);
    }
    out
}

/// A CSV file of a program's run: 100 preshear rows over the last 2.5 strain units of the
/// preshear (F along x at η12_SS), then the samples, forces on the stage axes (mN) with
/// noise `sigma_n` (N) on each, and the stage positions (mm) integrated along ψ.
/// `tilt_deg` turns the positions of segment `tilt_segment` away from the program.
fn program_file(
    points: &[Point],
    eta12_ss: f64,
    sigma_n: f64,
    positions: bool,
    tilt: Option<(u32, f64)>,
    seed: u64,
) -> String {
    let mut noise = Noise(seed);
    let mut out = String::from(if positions {
        "time,Fx,Fz,x,z\ns,mN,mN,mm,mm\n"
    } else {
        "time,Fx,Fz\ns,mN,mN\n"
    });
    let pre_s = 2.5 / RATE;
    for k in 0..100 {
        let t = -pre_s + pre_s * k as f64 / 100.0;
        let fx = force(eta12_ss) + sigma_n * noise.normal();
        let fz = sigma_n * noise.normal();
        let x = GAP * (PRESHEAR + RATE * t);
        out.push_str(&format!("{t},{},{}", fx * 1e3, fz * 1e3));
        if positions {
            out.push_str(&format!(",{},0", x * 1e3));
        }
        out.push('\n');
    }
    let (mut x, mut z) = (GAP * PRESHEAR, 0.0);
    let mut prev: Option<&Point> = None;
    for p in points {
        let at = p.program.unwrap();
        let psi = at.direction_deg.unwrap();
        // Trapezoids of u(ψ) = (cos ψ, −sin ψ) between samples (exact for the shear legs,
        // to O(h³) on the turn and under force control).
        if let Some(q) = prev {
            let qpsi = q.program.unwrap().direction_deg.unwrap();
            let dir = |a: f64| {
                let a = a + tilt.filter(|t| t.0 == at.segment).map_or(0.0, |t| t.1);
                let (s, c) = a.to_radians().sin_cos();
                (c, -s)
            };
            let (u0, u1) = if q.program.unwrap().segment == at.segment {
                (dir(qpsi), dir(psi))
            } else {
                // Across a corner the plate moved along the new direction.
                (dir(psi), dir(psi))
            };
            let dl = GAP * (p.strain - q.strain);
            x += 0.5 * dl * (u0.0 + u1.0);
            z += 0.5 * dl * (u0.1 + u1.1);
        }
        prev = Some(p);
        let (s, c) = psi.to_radians().sin_cos();
        let (f12, f32) = (force(p.eta12), force(p.eta32));
        // F∥ = Fx cos ψ − Fz sin ψ, F⊥ = Fx sin ψ + Fz cos ψ, inverted.
        let fx = c * f12 + s * f32 + sigma_n * noise.normal();
        let fz = -s * f12 + c * f32 + sigma_n * noise.normal();
        let t = p.strain / RATE;
        out.push_str(&format!("{t},{},{}", fx * 1e3, fz * 1e3));
        if positions {
            out.push_str(&format!(",{},{}", x * 1e3, z * 1e3));
        }
        out.push('\n');
    }
    out
}

/// How far a chord's direction may be from ψ: the largest change of ψ between neighbouring
/// samples (a chord lies between the directions of the steps it spans).
fn chord_bound(points: &[Point]) -> f64 {
    let psi: Vec<f64> = points
        .iter()
        .map(|p| p.program.unwrap().direction_deg.unwrap())
        .collect();
    psi.windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max)
        + 1e-9
}

fn convert(
    spec: &Value,
    file: &str,
    opts: &Options,
) -> Result<shearlab::experiment::convert::Converted, shearlab::experiment::Rejected> {
    let job = shearlab::job::from_value(spec.clone()).expect("valid experiment");
    let plan = job.plan().experiment().unwrap().clone();
    ingest::ingest(&plan.conversion(), None, file.as_bytes(), opts)
}

fn stage_axes(program: usize) -> Options {
    Options {
        force_axes: Some(shearlab::experiment::columns::ForceAxes::Stage),
        program: Some(program),
        ..Options::default()
    }
}

/// The measured points of a converted single-program file.
fn measured(c: &shearlab::experiment::convert::Converted) -> Vec<Point> {
    assert_eq!(c.angles.len(), 1);
    c.angles[0].points.to_points(0)
}

/// How much shorter than the strain the trapezoid chords of [`program_file`]'s positions
/// are: a step dl between directions ψ₀ and ψ₁ moves dl cos((ψ₁ − ψ₀)/2). The strain read
/// from the path may fall short of the truth by this much.
fn chord_deficit(points: &[Point]) -> f64 {
    points
        .windows(2)
        .filter(|w| w[0].program.unwrap().segment == w[1].program.unwrap().segment)
        .map(|w| {
            let d = w[1].program.unwrap().direction_deg.unwrap()
                - w[0].program.unwrap().direction_deg.unwrap();
            (w[1].strain - w[0].strain) * (1.0 - (0.5 * d).to_radians().cos())
        })
        .sum::<f64>()
        + 1e-9
}

/// Each measured point against the GW point at its (segment, segment strain): ψ within
/// `psi_tol` degrees, the segment strain within `strain_tol`, η12 and η32 within 5 σ, and
/// their RMS within 25 % of σ.
fn assert_recovers_along(
    measured: &[Point],
    truth: &[Point],
    sigma: f64,
    psi_tol: f64,
    strain_tol: f64,
) {
    assert_eq!(measured.len(), truth.len());
    let (mut ss12, mut ss32) = (0.0, 0.0);
    for (m, t) in measured.iter().zip(truth) {
        let (a, b) = (m.program.unwrap(), t.program.unwrap());
        assert_eq!((a.program, a.segment), (b.program, b.segment), "{m:?}");
        assert!(
            (a.segment_strain - b.segment_strain).abs() < strain_tol,
            "{a:?} {b:?}"
        );
        let dpsi = a.direction_deg.unwrap() - b.direction_deg.unwrap();
        assert!(dpsi.abs() < psi_tol, "ψ off by {dpsi}° at {a:?}");
        assert_eq!(m.theta_deg, a.direction_deg.unwrap());
        let (d12, d32) = (m.eta12 - t.eta12, m.eta32 - t.eta32);
        assert!(
            d12.abs() < 5.0 * sigma && d32.abs() < 5.0 * sigma,
            "{m:?} vs {t:?}"
        );
        ss12 += d12 * d12;
        ss32 += d32 * d32;
    }
    let n = measured.len() as f64;
    for rms in [(ss12 / n).sqrt(), (ss32 / n).sqrt()] {
        assert!((rms / sigma - 1.0).abs() < 0.25, "rms {rms} vs σ {sigma}");
    }
}

#[test]
fn a_program_upload_recovers_the_gw_truth_it_was_made_from_with_and_without_positions() {
    let gw = gw_truth();
    let spec = experiment(programs());
    let ss = gw.eta12_ss.unwrap();
    // 0.3 % of η12_SS on each force component.
    let sigma_n = 3e-3 * force(ss);
    let sigma = sigma_n / force(1.0);
    let path = samples(&gw.programs[0].points);
    for positions in [false, true] {
        let file = program_file(&path, ss, sigma_n, positions, None, 7);
        let c = convert(&spec, &file, &stage_axes(0)).unwrap();
        let m = measured(&c);
        // The shear and turn directions are the program's; with positions the strain is
        // the path's, short of the truth by the file's chords on the turn.
        let strain_tol = if positions {
            chord_deficit(&path)
        } else {
            1e-9
        };
        // ψ of the turn (90° over a strain of 1) follows the strain: off by as much.
        assert_recovers_along(&m, &path, sigma, 1e-9 + 90.0 * strain_tol, strain_tol);
        let meta = &c.angles[0].meta;
        assert!((meta.eta12_ss / ss - 1.0).abs() < 1e-3, "{meta:?}");
        // The per-sample noise estimate is the injected one.
        let err = m[0].eta12_err.unwrap();
        assert!((err / sigma - 1.0).abs() < 0.15, "{err} vs {sigma}");
        let program = meta.program.as_ref().unwrap();
        assert_eq!(program.max_direction_difference_deg.is_some(), positions);
        if positions {
            // Central chords of the straight legs and of the trapezoid arcs are along ψ; a
            // segment's first sample has only the forward chord, half a step's turning
            // (0.45° per 0.005 on the quarter turn) away.
            let worst = program.max_direction_difference_deg.unwrap();
            assert!(worst < 0.5 * 0.45 + 1e-6, "{program:?}");
            assert!(worst > 0.2, "the first sample of the turn: {program:?}");
        }
    }
    // Force control: ψ comes from the positions, within the chord's error on the GW ψ.
    let forced = samples(&gw.programs[1].points);
    let file = program_file(&forced, ss, sigma_n, true, None, 11);
    let m = measured(&convert(&spec, &file, &stage_axes(1)).unwrap());
    assert_recovers_along(
        &m,
        &forced,
        sigma,
        chord_bound(&forced),
        chord_deficit(&forced),
    );
    // Without positions a force segment cannot be read.
    let file = program_file(&forced, ss, sigma_n, false, None, 11);
    let e = convert(&spec, &file, &stage_axes(1)).unwrap_err();
    let first = &e.errors[0];
    assert_eq!(first.field.as_deref(), Some("x"));
    assert!(
        first.message.contains("force control") && first.message.contains("x and z"),
        "{first}"
    );
}

#[test]
fn with_stage_positions_the_strain_is_the_path_the_plate_took() {
    let gw = gw_truth();
    let spec = experiment(programs());
    let ss = gw.eta12_ss.unwrap();
    let sigma_n = 3e-3 * force(ss);
    let path = samples(&gw.programs[0].points);
    // The stages ran 2 % slow: every sample after the start came 2 % later than rate × t
    // says. The positions are where the plate was; rate × time would be 2 % long.
    let slow = |file: String| -> String {
        file.lines()
            .enumerate()
            .map(|(i, l)| {
                let (t, rest) = l.split_once(',').unwrap();
                match t.parse::<f64>() {
                    Ok(t) if i >= 102 => format!("{},{rest}\n", t * 1.02),
                    _ => format!("{l}\n"),
                }
            })
            .collect()
    };
    let file = slow(program_file(&path, ss, sigma_n, true, None, 7));
    let c = convert(&spec, &file, &stage_axes(0)).unwrap();
    let sigma = sigma_n / force(1.0);
    let deficit = chord_deficit(&path);
    assert_recovers_along(&measured(&c), &path, sigma, 1e-9 + 90.0 * deficit, deficit);
    let f = c.provenance["constants"]["strain_formula"]
        .as_str()
        .unwrap();
    assert!(f.contains("path along the stage positions"), "{f}");
    // Without positions the strain is rate × time: 2 % long at the end.
    let file = slow(program_file(&path, ss, sigma_n, false, None, 7));
    let c = convert(&spec, &file, &stage_axes(0)).unwrap();
    let last = *c.angles[0].points.strain.last().unwrap();
    let want = 1.02 * path.last().unwrap().strain;
    assert!((last - want).abs() < 1e-9, "{last} vs {want}");
}

#[test]
fn positions_that_disagree_with_the_program_name_the_sample_and_the_angle() {
    let gw = gw_truth();
    let spec = experiment(programs());
    let path = samples(&gw.programs[0].points);
    // The second segment's motion 8° off the program's 90°.
    let file = program_file(&path, gw.eta12_ss.unwrap(), 0.0, true, Some((1, 8.0)), 3);
    let e = convert(&spec, &file, &stage_axes(0)).unwrap_err();
    let first = &e.errors[0];
    let msg = first.to_string();
    assert!(first.line.is_some(), "{msg}");
    assert!(
        msg.contains("program 0, segment 1 (shear)") && msg.contains("8.000° apart"),
        "{msg}"
    );
    // 4° is within the tolerance (5°).
    let file = program_file(&path, gw.eta12_ss.unwrap(), 0.0, true, Some((1, 4.0)), 3);
    let c = convert(&spec, &file, &stage_axes(0)).unwrap();
    let worst = c.angles[0].meta.program.as_ref().unwrap();
    assert!((worst.max_direction_difference_deg.unwrap() - 4.0).abs() < 1e-6);
}

#[test]
fn a_theta_style_file_for_a_program_job_is_refused_with_the_reason() {
    let spec = experiment(programs());
    let mut file = String::from("time,F_parallel,F_perp\ns,mN,mN\n");
    for k in 0..20 {
        file.push_str(&format!("{},1,0\n", k as f64 * 0.1 - 1.0));
    }
    let opts = Options {
        theta_deg: vec![90.0],
        program: Some(0),
        ..Options::default()
    };
    let e = convert(&spec, &file, &opts).unwrap_err();
    let fields: Vec<_> = e.errors.iter().map(|e| e.field.clone().unwrap()).collect();
    assert!(fields.contains(&"theta_deg".to_string()), "{fields:?}");
    assert!(fields.contains(&"F_parallel".to_string()), "{fields:?}");
    assert!(e.errors[0].message.contains("θ-style"), "{}", e.errors[0]);
    // Which program, for a job of two, must be said.
    let e = convert(&spec, &file.replace("F_parallel,F_perp", "Fx,Fz"), &{
        let mut o = stage_axes(0);
        o.program = None;
        o
    })
    .unwrap_err();
    assert_eq!(e.errors[0].field.as_deref(), Some("program"));
}

/// The job's validation errors as (path, message).
fn invalid(spec: Value) -> Vec<(String, String)> {
    match shearlab::job::from_value(spec) {
        Ok(_) => Vec::new(),
        Err(shearlab::job::JobError::Invalid(list)) => {
            list.into_iter().map(|e| (e.path, e.message)).collect()
        }
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn the_stroke_check_follows_the_path_and_flow_segments_are_refused() {
    assert!(invalid(experiment(programs())).is_empty());
    // 5 mm of preshear along x, then 21 along 90° (z) fits 25 mm; 26 does not, and the
    // error names the segment and the excursion against the stroke.
    let long = |s: f64| {
        json!([{"segments": [{"shear": {"direction_deg": 0, "strain": 1}},
                             {"shear": {"direction_deg": 90, "strain": s}}]}])
    };
    assert!(invalid(experiment(long(24.0))).is_empty());
    let e = invalid(experiment(long(26.0)));
    assert_eq!(e.len(), 1, "{e:?}");
    assert_eq!(e[0].0, "protocol.programs[0].segments[1].shear");
    assert!(
        e[0].1.contains("stage z reaches 26.000 mm") && e[0].1.contains("1.000 mm beyond"),
        "{e:?}"
    );
    // Reversal: 10 forward and 10 back stays within 15 mm of travel along x.
    let back = json!([{"segments": [{"shear": {"direction_deg": 0, "strain": 10}},
                                    {"shear": {"direction_deg": 180, "strain": 10}}]}]);
    assert!(invalid(experiment(back)).is_empty());
    // A force segment's reach is the half-disc ahead of its force: 13 along 0° may drift
    // 13 mm to each side on z (26 > 25).
    let f = json!([{"segments": [{"force": {"direction_deg": 0, "strain": 13}}]}]);
    let e = invalid(experiment(f));
    assert!(
        e.iter()
            .any(|(p, m)| p == "protocol.programs[0].segments[0].force" && m.contains("half-disc")),
        "{e:?}"
    );
    // A flow segment needs other boundary conditions.
    let flow = json!([{"segments": [{"flow": {"velocity_gradient":
        [[1, 0, 0], [0, -1, 0], [0, 0, 0]], "strain": 1}}]}]);
    let e = invalid(experiment(flow));
    assert!(
        e.iter()
            .any(|(p, m)| p == "protocol.programs[0].segments[0].flow"
                && m.contains("boundary conditions")),
        "{e:?}"
    );
}

async fn upload(s: &Server, id: &str, query: &str, body: String) -> (u16, Value) {
    let r = s
        .http
        .post(s.url(&format!("/api/v1/jobs/{id}/data{query}")))
        .header("content-type", "text/plain")
        .body(body)
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_program_experiment_stores_serves_and_analyses_its_points() {
    let gw = gw_truth();
    let s = Server::start(1).await;
    let job = s.submit(&experiment(programs())).await;
    assert_eq!(job["status"], "awaiting_data", "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let ss = gw.eta12_ss.unwrap();
    let sigma_n = 3e-3 * force(ss);
    let sigma = sigma_n / force(1.0);
    let path = samples(&gw.programs[0].points);
    let forced = samples(&gw.programs[1].points);
    let (st, up) = upload(
        &s,
        &id,
        "?program=0&force_axes=stage",
        program_file(&path, ss, sigma_n, false, None, 5),
    )
    .await;
    assert_eq!(st, 201, "{up}");
    assert_eq!(up["job"]["status"], "awaiting_data");
    // The same program again: refused, naming it.
    let (st, again) = upload(
        &s,
        &id,
        "?program=0&force_axes=stage",
        program_file(&path, ss, sigma_n, false, None, 5),
    )
    .await;
    assert_eq!(st, 409, "{again}");
    assert!(
        again.to_string().contains("program 0 already has data"),
        "{again}"
    );
    let (st, up) = upload(
        &s,
        &id,
        "?program=1&force_axes=stage",
        program_file(&forced, ss, sigma_n, true, None, 6),
    )
    .await;
    assert_eq!(st, 201, "{up}");
    assert_eq!(up["job"]["status"], "succeeded", "{up}");
    // The series: the program columns, every point at its place, the GW truth within noise.
    let series: Value = s
        .http
        .get(s.url(&format!("/api/v1/jobs/{id}/series?format=json")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let names: Vec<&str> = series["columns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    let col = |n: &str| names.iter().position(|c| *c == n).unwrap();
    let rows = series["rows"].as_array().unwrap();
    assert_eq!(rows.len(), path.len() + forced.len());
    let (mut worst, mut n) = (0.0f64, 0);
    for row in rows {
        let v = |n: &str| row[col(n)].as_f64().unwrap();
        let truth = if v("program") == 0.0 { &path } else { &forced };
        // Program 1 was uploaded with positions: its strain is the path's, short of the
        // truth by the file's chords.
        let tol = if v("program") == 0.0 {
            1e-9
        } else {
            chord_deficit(&forced)
        };
        let t = truth
            .iter()
            .find(|t| {
                let a = t.program.unwrap();
                f64::from(a.segment) == v("segment")
                    && (a.segment_strain - v("segment_strain")).abs() < tol
            })
            .expect("a GW point at the measured point's place");
        worst = worst.max((v("eta12") - t.eta12).abs() / sigma);
        let bound = if v("program") == 0.0 {
            1e-9
        } else {
            chord_bound(&forced)
        };
        let dpsi = v("direction_deg") - t.program.unwrap().direction_deg.unwrap();
        assert!(dpsi.abs() < bound, "ψ off by {dpsi}°");
        n += 1;
    }
    assert_eq!(n, rows.len());
    assert!(worst < 5.0, "{worst} σ");
    // The summary: each program's segments with errors, the direction change's dip at 90°.
    let job: Value = s
        .http
        .get(s.url(&format!("/api/v1/jobs/{id}/summary")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let summary = &job["summary"]["programs"];
    assert_eq!(summary.as_array().map(Vec::len), Some(2), "{job}");
    let right_angle = &summary[0]["segments"][1];
    assert!(
        right_angle["errors"]["eta12_0_ratio"].as_f64().unwrap() > 0.0,
        "{right_angle}"
    );
    let force = &summary[1]["segments"][0]["force"];
    assert!(force["sideways_drift_err"].as_f64().is_some(), "{force}");
    // The stage programme along each program: program 0 ends where its legs and the
    // quarter turn (radius 2 gap/π) put it; under force control the path is not
    // prescribed (null positions, the force's direction given).
    let t: Value = s
        .http
        .get(s.url(&format!("/api/v1/jobs/{id}/trajectory?dt_s=0.05")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let programs = t["programs"].as_array().unwrap();
    assert_eq!(programs.len(), 2, "{t}");
    let last = |p: &Value, c: &str| p[c].as_array().unwrap().last().unwrap().as_f64();
    let r = 2.0 * GAP / std::f64::consts::PI;
    let (x, z) = ((PRESHEAR + 0.5) * GAP - r, -GAP - r);
    assert!(
        (last(&programs[0], "x_m").unwrap() - x).abs() < 1e-12,
        "{}",
        programs[0]
    );
    assert!((last(&programs[0], "z_m").unwrap() - z).abs() < 1e-12);
    assert_eq!(programs[0]["end_s"].as_f64(), Some((PRESHEAR + 2.5) / RATE));
    assert_eq!(programs[1]["segments"][0]["control"], "force");
    assert!(last(&programs[1], "x_m").is_none());
    assert_eq!(last(&programs[1], "force_direction_deg"), Some(30.0));
    // One program, as CSV, and the θ parameter refused with the reason.
    let csv = s
        .http
        .get(s.url(&format!(
            "/api/v1/jobs/{id}/trajectory?program=1&format=csv&dt_s=0.5"
        )))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        csv.starts_with("program,segment,t_s,strain,direction_deg,force_direction_deg,x_m,z_m"),
        "{csv}"
    );
    let r = s
        .http
        .get(s.url(&format!("/api/v1/jobs/{id}/trajectory?theta_deg=90")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);
    let p: Value = r.json().await.unwrap();
    assert!(p.to_string().contains("theta_deg"), "{p}");
    // Export and import keep every point's place in its program.
    let tmp = tempfile::tempdir().unwrap();
    let folder = tmp.path().join("export");
    let db2 = format!("sqlite://{}/other.db", tmp.path().display());
    let folder_s = folder.to_str().unwrap();
    for args in [
        vec![
            "export",
            "--db",
            &s.db(),
            "--lab",
            "local",
            "--to",
            folder_s,
        ],
        vec!["import", "--db", &db2, folder_s],
    ] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_shearlab"))
            .args(&args)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let one = shearlab::store::Store::open_existing(&s.db())
        .await
        .unwrap();
    let two = shearlab::store::Store::open_existing(&db2).await.unwrap();
    let (x, y) = (
        one.job_rows(&id).await.unwrap(),
        two.job_rows(&id).await.unwrap(),
    );
    assert_eq!(x.points.len(), rows.len());
    assert!(
        x.points.iter().all(|r| !matches!(
            r.get("segment_strain"),
            None | Some(shearlab::store::archive::Value::Null)
        )),
        "exported rows carry their places"
    );
    assert_eq!(x, y);
    s.stop().await;
}

#[test]
fn a_measured_programs_features_recover_the_gw_ones_within_their_errors() {
    use shearlab::analysis::program::{Noise, features, measured_features};
    use shearlab::job::OutputSpec;
    use shearlab::job::program::{Program, ProgramPlan};
    let gw = gw_truth();
    let ss = gw.eta12_ss.unwrap();
    let sigma_n = 3e-3 * force(ss);
    let spec = experiment(programs());
    let list: Vec<Program> = serde_json::from_value(programs()).unwrap();
    let first_usable = 0.01;
    for (k, positions) in [(0usize, false), (1, true)] {
        let truth = samples(&gw.programs[k].points);
        let file = program_file(&truth, ss, sigma_n, positions, None, 21 + k as u64);
        let c = convert(&spec, &file, &stage_axes(k)).unwrap();
        let meta = &c.angles[0].meta;
        let plan = ProgramPlan::resolve(&list[k], &OutputSpec::default());
        let noise = Noise {
            eta12: meta.noise_eta12.unwrap(),
            eta32: meta.noise_eta32.unwrap(),
            eta12_ss_err: meta.eta12_ss_err_pa_s.unwrap() / ETA0,
            first_usable_strain: first_usable,
        };
        let got = measured_features(&plan, &measured(&c), Some(meta.eta12_ss), &noise);
        // The truth: the GW series' own features (every 0.005), η at 0⁺ read where the
        // measurement reads it (the first usable strain), before the segment its last point.
        let want = features(&plan, &gw.programs[k].points, Some(ss));
        let within = |what: &str, g: Option<f64>, w: f64, e: Option<f64>| {
            let (g, e) = (g.unwrap(), e.unwrap());
            assert!(
                e > 0.0 && (g - w).abs() < 4.0 * e,
                "{what}: {g} ± {e} vs {w}"
            );
        };
        for (j, (g, w)) in got.segments.iter().zip(&want.segments).enumerate() {
            let e = g.errors.unwrap();
            let before = w.eta12_before.unwrap();
            let at = |s: f64| {
                gw.programs[k]
                    .points
                    .iter()
                    .find(|p| {
                        let a = p.program.unwrap();
                        a.segment as usize == j && (a.segment_strain - s).abs() < 1e-9
                    })
                    .copied()
                    .unwrap()
            };
            let p0 = at(first_usable);
            within(
                "eta12_0",
                g.eta12_0_ratio,
                p0.eta12 / before,
                e.eta12_0_ratio,
            );
            within(
                "eta32_0",
                g.eta32_0_ratio,
                p0.eta32 / before,
                e.eta32_0_ratio,
            );
            within("before", g.eta12_before, before, e.eta12_before);
            if k == 0 && j == 1 {
                // The right angle's dip: an interior minimum, its depth and strain.
                assert_eq!(e.min_at_boundary, Some(false), "{g:?}");
                within(
                    "min",
                    g.eta12_min_ratio,
                    w.eta12_min_ratio.unwrap(),
                    e.eta12_min_ratio,
                );
                within("gamma_min", g.gamma_min, w.gamma_min.unwrap(), e.gamma_min);
            }
            if let (Some(gf), Some(wf)) = (g.force, w.force) {
                within(
                    "deviation_0",
                    Some(gf.deviation_0_deg),
                    wf.deviation_0_deg,
                    gf.deviation_0_deg_err.map(|x| x.max(chord_bound(&truth))),
                );
                within(
                    "drift",
                    Some(gf.sideways_drift),
                    wf.sideways_drift,
                    gf.sideways_drift_err.map(|x| x.max(1e-6)),
                );
            }
        }
    }
}

#[test]
fn a_fit_to_a_program_experiment_recovers_the_gw_truth_it_was_made_from() {
    // Both programs uploaded (the path without positions, force control with them), noise
    // 0.3 % of η12_SS; the fit frees β from a wrong start and runs the model along the
    // target's programs at the measured places.
    use shearlab::fit::target::{Target, TargetAngle, complete};
    let gw = gw_truth();
    let ss = gw.eta12_ss.unwrap();
    let spec = experiment(programs());
    let sigma_n = 3e-3 * force(ss);
    let path = samples(&gw.programs[0].points);
    let forced = samples(&gw.programs[1].points);
    let measured_path = measured(
        &convert(
            &spec,
            &program_file(&path, ss, sigma_n, false, None, 11),
            &stage_axes(0),
        )
        .unwrap(),
    );
    let measured_force = measured(
        &convert(
            &spec,
            &program_file(&forced, ss, sigma_n, true, None, 12),
            &stage_axes(1),
        )
        .unwrap(),
    );
    let known: Vec<shearlab::job::program::Program> = serde_json::from_value(programs()).unwrap();
    fn target<'a>(
        points: [&'a [Point]; 2],
        ss: f64,
        programs: &[shearlab::job::program::Program],
    ) -> Target<'a> {
        Target {
            source: "experiment",
            name: "job p".into(),
            phi: 0.45,
            angles: points
                .iter()
                .enumerate()
                .map(|(k, pts)| TargetAngle {
                    theta_deg: k as f64,
                    eta12_ss: Some(ss),
                    points: pts,
                })
                .collect(),
            first_usable_strain: 0.01,
            programs: programs.to_vec(),
        }
    }
    let both = target([&measured_path, &measured_force], ss, &known);
    let mut value = json!({"kind": "fit", "fit": {"target": "p",
        "parameters": {"beta": {"start": 15.0, "min": 0.5, "max": 50}}}});
    complete(&mut value, &both).unwrap();
    let written: Vec<shearlab::job::program::Program> =
        serde_json::from_value(value["protocol"]["programs"].clone()).unwrap();
    assert_eq!(written, known);
    let data = &value["fit"]["data"]["angles"];
    assert_eq!(data[1]["program"], 1);
    // Every segment's first 0.01 is left out by default (the instrument settles after each
    // change of direction).
    let within = data[0]["segment_strain"].as_array().unwrap();
    assert!(within.iter().all(|g| g.as_f64().unwrap() >= 0.01));
    let segments: Vec<u64> = data[0]["segment"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j.as_u64().unwrap())
        .collect();
    assert!(segments.windows(2).all(|w| w[0] <= w[1]) && segments.contains(&2));
    let job = shearlab::job::from_value(value.clone()).unwrap();
    let report = engine::run(&job, &mut NullSink).unwrap();
    let fit = report.accuracy.fit().unwrap();
    let beta = &fit.parameters[0];
    let e = beta.stderr.unwrap();
    // The truth: the GW defaults' β = 7.
    assert!(
        (beta.value - 7.0).abs() < 3.0 * e,
        "β = {} ± {e}",
        beta.value
    );
    assert!((fit.chi2_dof - 1.0).abs() < 0.3, "{}", fit.chi2_dof);
    // The fitted model is stored as program series, one per program, with features.
    assert_eq!(report.programs.len(), 2);
    assert_eq!(report.program_summary.as_ref().map(Vec::len), Some(2));
    // A θ list beside a program target names its own field.
    let mut chosen = json!({"kind": "fit", "fit": {"target": "p",
        "parameters": {"beta": {}}, "fit_to": {"theta_deg": [90]}}});
    let e = complete(&mut chosen, &both).unwrap_err();
    assert_eq!(e[0].path, "fit.fit_to.theta_deg", "{e:?}");
    // Programs not known (a series file): refused with the reason, nothing written.
    let mut blind = json!({"kind": "fit", "fit": {"target": "p"}});
    let unknown = Target {
        programs: Vec::new(),
        ..target([&measured_path, &measured_force], ss, &known)
    };
    let e = complete(&mut blind, &unknown).unwrap_err();
    assert_eq!(e[0].path, "fit.target");
    assert!(e[0].message.contains("flow programs"), "{}", e[0].message);
    assert!(blind["fit"]["data"].is_null(), "nothing written: {blind}");
}
