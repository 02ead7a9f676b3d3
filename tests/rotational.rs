//! Conventional rotational rheometers' reversals as experiments (issue 28 §2,
//! docs/experiments-files.md "Conventional rotational rheometers"): a GW run at θ = 180 plus
//! seeded noise, written in each vendor's layout (RheoCompass in English and German, TRIOS
//! text, CSV and JSON, RheoML, rSpace) as a constant-rate step and the same rate reversed, must give back
//! the model's η12_min/η12_SS and γ_min within their errors, with η32 unresolved; bad input
//! is refused naming its line, column and field; the job schema's rules; and the API case of
//! the issue (the job with no plate area, a TRIOS file uploaded with no parameters).

mod common;

use serde_json::{Value, json};

use common::Server;
use shearlab::analysis::{self, AngleFeatures};
use shearlab::engine::{self, NullSink};
use shearlab::experiment::convert::{Options, Setup};
use shearlab::experiment::rotational::{Geometry, Rheometer};
use shearlab::experiment::{DataErrorKind, ingest, summary};
use shearlab::series::Point;

const ETA0: f64 = 0.98;
const RATE: f64 = 0.5;
/// Sampling step of the files, s: a strain step of 0.005.
const DT: f64 = 0.01;
const PRESHEAR: f64 = 10.0;
const STRAIN: f64 = 4.0;
/// A cone of 25 mm radius, 1°: 3/(2π R³) Pa per N·m.
const CONE: Geometry = Geometry::ConePlate {
    radius_m: 0.025,
    angle_deg: 1.0,
};

struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// The GW truth at θ = 180 on the files' strain grid, and its η12_SS (η0).
fn truth() -> (Vec<Point>, f64) {
    let strains: Vec<f64> = (0..=(STRAIN / (RATE * DT)).round() as usize)
        .map(|k| RATE * DT * k as f64)
        .collect();
    let spec = json!({"kind": "gw", "phi": 0.45,
        "protocol": {"theta_deg": [180], "strain": STRAIN},
        "output": {"strains": strains}});
    let spec = shearlab::job::parse(&spec.to_string()).unwrap();
    let report = engine::run(&spec, &mut NullSink).unwrap();
    let ss = report.eta12_ss.unwrap();
    (report.angles[0].points.clone(), ss)
}

/// One row of a measurement: step time (s), signed rate (1/s), viscosity (Pa·s), strain
/// since the step's start (signed, a fraction).
#[derive(Clone, Copy)]
struct Sample {
    t: f64,
    rate: f64,
    eta: f64,
    strain: f64,
}

/// The preshear (η12_SS plus noise, +RATE for PRESHEAR strain) and the reversal (the GW
/// curve plus noise, −RATE), in Pa·s.
fn run(points: &[Point], ss: f64, sigma: f64, seed: u64) -> (Vec<Sample>, Vec<Sample>) {
    let mut rng = Noise(seed);
    let n = (PRESHEAR / (RATE * DT)).round() as usize;
    let pre = (1..=n)
        .map(|k| {
            let t = DT * k as f64;
            Sample {
                t,
                rate: RATE,
                eta: (ss + sigma * rng.normal()) * ETA0,
                strain: RATE * t,
            }
        })
        .collect();
    let rev = points
        .iter()
        .map(|p| Sample {
            t: p.strain / RATE,
            rate: -RATE,
            eta: (p.eta12 + sigma * rng.normal()) * ETA0,
            strain: -p.strain,
        })
        .collect();
    (pre, rev)
}

fn num(v: f64) -> String {
    format!("{v:.9e}")
}

fn utf16le(text: &str) -> Vec<u8> {
    let mut out = vec![0xFF, 0xFE];
    out.extend(text.encode_utf16().flat_map(u16::to_le_bytes));
    out
}

/// Anton Paar RheoCompass, English UI: UTF-16 LE, project/test/result lines, two intervals
/// with the names, meaning and bracketed units rows, the empty first column; viscosity in
/// mPa·s, torque in µN·m, a status column.
fn rheocompass(pre: &[Sample], rev: &[Sample]) -> Vec<u8> {
    let mut t = String::from(
        "Project:\tReversal | LAB-PC, 1/12/2026 | 1\r\n\r\nTest:\tReversal 25C\r\n\r\nResult:\tReversal 1\r\n\r\n",
    );
    let mut total = 0.0;
    for (k, rows) in [pre, rev].iter().enumerate() {
        t.push_str(&format!(
            "Interval and data points:\t{}\t{}\r\n\
             Interval data:\tPoint No.\tTime\tInterval Time\tShear Rate\tShear Stress\tViscosity\tTorque\tStatus\r\n\
             \t\tConstant component\t\t\t\t\t\t\r\n\
             \t\t[s]\t[s]\t[1/s]\t[Pa]\t[mPa·s]\t[µN·m]\t\r\n",
            k + 1,
            rows.len()
        ));
        let start = total;
        for (i, s) in rows.iter().enumerate() {
            let stress = s.eta * s.rate;
            total = start + s.t;
            t.push_str(&format!(
                "\t{}\t{}\t{}\t{}\t{}\t{}\t{}\tDy_auto\r\n",
                i + 1,
                num(total + 0.123),
                num(s.t),
                num(s.rate),
                num(stress),
                num(s.eta * 1e3),
                num(stress / CONE.stress_per_torque() * 1e6)
            ));
        }
        t.push_str("\r\n");
    }
    utf16le(&t)
}

/// RheoCompass, German UI, torque only (`Drehmoment [mN·m]`), `Zeit` and `Scherrate`: the
/// stress comes from the cone's geometry.
fn rheocompass_de_torque(pre: &[Sample], rev: &[Sample]) -> Vec<u8> {
    let mut t = String::from(
        "Projekt:\tUmkehr\r\n\r\nTest:\tUmkehr 25C\r\n\r\nErgebnis:\tUmkehr 1\r\n\r\n",
    );
    for (k, rows) in [pre, rev].iter().enumerate() {
        t.push_str(&format!(
            "Intervall und Messpunkte:\t{}\t{}\r\n\
             Intervalldaten:\tMesspunkt\tZeit\tScherrate\tDrehmoment\r\n\
             \t\t\t\t\r\n\
             \t\t[s]\t[1/s]\t[mN·m]\r\n",
            k + 1,
            rows.len()
        ));
        for (i, s) in rows.iter().enumerate() {
            t.push_str(&format!(
                "\t{}\t{}\t{}\t{}\r\n",
                i + 1,
                num(s.t),
                num(s.rate),
                num(s.eta * s.rate / CONE.stress_per_torque() * 1e3)
            ));
        }
        t.push_str("\r\n");
    }
    utf16le(&t)
}

/// TA TRIOS "Export to text" (tab) or its CSV export (comma): a key/value header, option
/// sections, then `[step]` sections with the step's name, the names, the units row and the
/// rows; the total time runs on, the step time restarts; strain in %.
fn trios(pre: &[Sample], rev: &[Sample], sep: &str) -> Vec<u8> {
    let mut t = format!(
        "Filename{sep}reversal.tri\nInstrument name{sep}DHR-3\nProcedure name{sep}reversal\n\
         {sep}Peak hold - 1\n{sep}Peak hold - 2\n\n[Geometry Parameters]\nDiameter{sep}50 mm\n\n"
    );
    let mut total = 0.0;
    for (k, rows) in [pre, rev].iter().enumerate() {
        t.push_str(&format!(
            "[step]\nPeak hold - {}\nTime{sep}Step time{sep}Stress{sep}Shear rate{sep}Strain{sep}Viscosity\n\
             s{sep}s{sep}Pa{sep}1/s{sep}%{sep}Pa.s\n",
            k + 1
        ));
        let start = total;
        for s in rows.iter() {
            total = start + s.t + 0.5;
            t.push_str(&format!(
                "{}{sep}{}{sep}{}{sep}{}{sep}{}{sep}{}\n",
                num(total),
                num(s.t),
                num(s.eta * s.rate),
                num(s.rate),
                num(100.0 * s.strain),
                num(s.eta)
            ));
        }
        t.push('\n');
    }
    t.into_bytes()
}

/// A number as rSpace writes it: decimal comma, a three-digit exponent (`4,43300E+003`).
fn rspace_num(v: f64) -> String {
    let s = format!("{v:.8E}");
    let (m, e) = s.split_once('E').unwrap();
    let e: i32 = e.parse().unwrap();
    format!(
        "{}E{}{:03}",
        m.replace('.', ","),
        if e < 0 { '-' } else { '+' },
        e.abs()
    )
}

/// Malvern rSpace: one header row with units in parentheses (`Shear rate(s-¹)`), `;` and
/// decimal commas, an `Action Name` column whose changes mark the steps, empty cells.
fn rspace(pre: &[Sample], rev: &[Sample]) -> Vec<u8> {
    let mut t = String::from(
        "Action Name;Time (sequence)(s);Time (action)(s);Shear stress(Pa);Shear rate(s-¹);\
         Shear strain(%);Normal force(N);Viscosity(Pa s)\n",
    );
    let mut total = 0.0;
    for (name, rows) in [("Pre Shear", pre), ("Reverse Shear", rev)] {
        let start = total;
        for s in rows.iter() {
            total = start + s.t + 0.25;
            t.push_str(&format!(
                "{name};{};{};{};{};{};;{}\n",
                rspace_num(total),
                rspace_num(s.t),
                rspace_num(s.eta * s.rate),
                rspace_num(s.rate),
                rspace_num(100.0 * s.strain),
                rspace_num(s.eta)
            ));
        }
    }
    t.into_bytes()
}

/// TA TRIOS's JSON export: `Results.Processed` with its `ResultsSteps`, `ColumnHeaders`
/// (keys `Name_unit`, display names, units) and `Rows` objects tied to their step by
/// `Results Step Id`; a text column (`Status bits`); the step time restarts.
fn trios_json(pre: &[Sample], rev: &[Sample]) -> Vec<u8> {
    let header = |key: &str, name: &str, unit: Option<&str>, ty: &str| {
        let unit = unit.map_or(String::new(), |u| {
            format!(", \"Unit\": {{\"Name\": \"{u}\"}}")
        });
        format!("\"{key}\": {{\"DisplayName\": \"{name}\", \"ValueType\": \"{ty}\"{unit}}}")
    };
    let headers = [
        header("Time_s", "Time", Some("s"), "Number"),
        header("Step time_s", "Step time", Some("s"), "Number"),
        header("Stress_Pa", "Stress", Some("Pa"), "Number"),
        header("Shear rate_1/s", "Shear rate", Some("1/s"), "Number"),
        header("Strain_%", "Strain", Some("%"), "Number"),
        header("Viscosity_Pa.s", "Viscosity", Some("Pa.s"), "Number"),
        header("Status bits", "Status bits", None, "Text"),
        header("Results Step Id", "Results Step Id", None, "Uuid"),
    ];
    let mut t = format!(
        "{{\n \"Schema\": {{\"Url\": \"https://example.org/TRIOSJSONExportSchema\"}},\n \
         \"Sample\": {{\"Name\": \"PS beads 45 %\"}},\n \"Procedure\": {{\"Name\": \"reversal\"}},\n \
         \"Results\": {{\"Processed\": {{\n  \"ResultsSteps\": [\
         {{\"Id\": \"s-1\", \"Name\": \"Peak hold - 1\"}}, {{\"Id\": \"s-2\", \"Name\": \"Peak hold - 2\"}}],\n  \
         \"ColumnHeaders\": {{\n   {}}},\n  \"Rows\": [\n",
        headers.join(",\n   ")
    );
    let mut total = 0.0;
    let mut first = true;
    for (k, rows) in [pre, rev].iter().enumerate() {
        let start = total;
        for s in rows.iter() {
            total = start + s.t + 0.5;
            if !first {
                t.push_str(",\n");
            }
            first = false;
            t.push_str(&format!(
                "   {{\"Time_s\": {}, \"Step time_s\": {}, \"Stress_Pa\": {}, \"Shear rate_1/s\": {}, \
                 \"Strain_%\": {}, \"Viscosity_Pa.s\": {}, \"Status bits\": \"0x120B6457\", \
                 \"Results Step Id\": \"s-{}\"}}",
                num(total),
                num(s.t),
                num(s.eta * s.rate),
                num(s.rate),
                num(100.0 * s.strain),
                num(s.eta),
                k + 1
            ));
        }
    }
    t.push_str("\n  ]}}\n}\n");
    t.into_bytes()
}

/// RheoML, the XML exchange layout TRIOS writes: metadata elements, then one
/// `ExperimentalData` per segment whose points hold one element per value with its unit.
fn rheoml(pre: &[Sample], rev: &[Sample]) -> Vec<u8> {
    let mut t = String::from(
        "\u{FEFF}<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<RheoML_Dataset>\n  <Source>\n    \
         <RawDataFile>C:\\TA\\reversal.tri</RawDataFile>\n    <Date>2026-12-01</Date>\n  </Source>\n  \
         <Sample><SampleName>PS beads 45 %</SampleName></Sample>\n",
    );
    for (k, rows) in [pre, rev].iter().enumerate() {
        t.push_str(&format!(
            "  <ExperimentalData DataType=\"RVM\" SegmentNumber=\"{}\">\n",
            k + 1
        ));
        for s in rows.iter() {
            t.push_str(&format!(
                "    <RVM><StepTime unit=\"s\">{}</StepTime><ShearStress unit=\"Pa\">{}</ShearStress>\
                 <ShearRate unit=\"1/s\">{}</ShearRate><Strain unit=\"%\">{}</Strain>\
                 <Viscosity unit=\"Pa.s\">{}</Viscosity></RVM>\n",
                num(s.t),
                num(s.eta * s.rate),
                num(s.rate),
                num(100.0 * s.strain),
                num(s.eta)
            ));
        }
        t.push_str("  </ExperimentalData>\n");
    }
    t.push_str("</RheoML_Dataset>\n");
    t.into_bytes()
}

/// A vendor's layout: the preshear and reversal rows to the file's bytes.
type Writer = fn(&[Sample], &[Sample]) -> Vec<u8>;

fn setup(geometry: Option<Geometry>) -> Setup {
    Setup {
        rate: RATE,
        plate_area_m2: 0.0,
        gap_m: 1e-3,
        eta0_pa_s: ETA0,
        thetas: vec![180.0],
        strain: STRAIN,
        rheometer: Rheometer::Rotational { geometry },
        programs: Vec::new(),
    }
}

/// The model's features on the files' samples, from the first usable strain on.
fn model(points: &[Point], ss: f64) -> AngleFeatures {
    let series = [(180.0, points)];
    analysis::summarize(&series, Some(ss), 0.01)
        .angles
        .remove(0)
}

#[test]
fn a_reversal_in_each_vendor_layout_gives_back_the_gw_features() {
    let (points, ss) = truth();
    let m = model(&points, ss);
    // The reversal's dip is deep: well resolved by 0.3 % noise.
    assert!(m.eta12_min_ratio.unwrap() < 0.9, "{m:?}");
    let sigma = 0.003 * ss;
    let files: [(&str, Writer, Option<Geometry>); 7] = [
        ("RheoCompass", rheocompass, None),
        (
            "RheoCompass (German, torque)",
            rheocompass_de_torque,
            Some(CONE),
        ),
        ("TRIOS text", |p, r| trios(p, r, "\t"), None),
        ("TRIOS CSV", |p, r| trios(p, r, ","), None),
        ("rSpace", rspace, None),
        ("TRIOS JSON", trios_json, None),
        ("RheoML", rheoml, None),
    ];
    for (k, (vendor, write, geometry)) in files.into_iter().enumerate() {
        let (pre, rev) = run(&points, ss, sigma, 0x5eed_0000 + k as u64);
        let bytes = write(&pre, &rev);
        let c = ingest::ingest(&setup(geometry), None, &bytes, &Options::default())
            .unwrap_or_else(|r| panic!("{vendor}: {r:?}"));
        assert_eq!(c.angles.len(), 1, "{vendor}");
        let a = &c.angles[0];
        assert_eq!(a.theta_deg, 180.0);
        assert_eq!(a.points.len(), points.len(), "{vendor}");
        assert_eq!(a.meta.preshear_rows, pre.len(), "{vendor}");
        assert_eq!(
            a.meta.rotation_at_s, 0.0,
            "{vendor}: the step clock restarts"
        );
        // η32 is not measured: NaN points (null in the API), no noise level.
        assert!(a.points.eta32.iter().all(|v| v.is_nan()), "{vendor}");
        assert_eq!(a.meta.noise_eta32, None);
        // The strain since the rotation: the GW grid (the strain column reset, or rate × t).
        for (got, p) in a.points.strain.iter().zip(&points) {
            assert!(
                (got - p.strain).abs() < 1e-7,
                "{vendor}: {got} vs {}",
                p.strain
            );
        }
        let choices = c.provenance["choices"].to_string();
        assert!(
            choices.contains("is the preshear and block") && choices.contains("that reverses"),
            "{vendor}: {choices}"
        );
        let (summary, accuracy) = summary::summarize(&[(&a.points, &a.meta)], ETA0, 0.01);
        let (g, e) = (&summary.angles[0], &accuracy.angles[0]);
        // The noise estimate is the injected noise (800 samples: ±3.5 % at 1σ).
        let noise = e.noise_eta12.unwrap();
        assert!(
            (noise / sigma - 1.0).abs() < 0.15,
            "{vendor}: noise {noise} vs {sigma}"
        );
        // η12_SS from the preshear's last quarter (500 samples).
        assert!(
            (e.eta12_ss - ss).abs() < 4.0 * sigma / 500f64.sqrt(),
            "{vendor}: η12_SS {} vs {ss}",
            e.eta12_ss
        );
        let (r, r_err) = (g.eta12_min_ratio.unwrap(), g.eta12_min_ratio_err.unwrap());
        assert!(r_err < 0.003, "{vendor}: {r_err}");
        assert!(
            (r - m.eta12_min_ratio.unwrap()).abs() <= 4.0 * r_err,
            "{vendor}: η12_min/η12_SS {r} ± {r_err}, model {:?}",
            m.eta12_min_ratio
        );
        let (gm, gm_err) = (g.gamma_min.unwrap(), g.gamma_min_err.unwrap());
        assert!(!g.min_at_boundary);
        assert!(
            (gm - m.gamma_min.unwrap()).abs() <= 4.0 * gm_err,
            "{vendor}: γ_min {gm} ± {gm_err}, model {:?}",
            m.gamma_min
        );
        assert_eq!(g.eta32_0_ratio, None);
        assert_eq!(
            g.unresolved.get("eta32_0_ratio").map(String::as_str),
            Some("not measured by a rotational rheometer"),
            "{vendor}"
        );
        assert!(summary.harmonics.is_empty());
    }
}

/// The first problem of a refused rotational file: (kind, line, column, field, message).
fn refused(
    bytes: &[u8],
    setup: &Setup,
    opts: &Options,
) -> (
    DataErrorKind,
    Option<usize>,
    Option<usize>,
    Option<String>,
    String,
) {
    let r = ingest::ingest(setup, None, bytes, opts).expect_err("refused");
    let e = &r.errors[0];
    (e.kind, e.line, e.column, e.field.clone(), e.to_string())
}

type Cells = (String, String, String, String);

fn as_ref(v: &[Cells]) -> Vec<(&str, &str, &str, &str)> {
    v.iter()
        .map(|r| (r.0.as_str(), r.1.as_str(), r.2.as_str(), r.3.as_str()))
        .collect()
}

/// A small TRIOS-like reversal: `rows` of (step time, stress, rate, viscosity) per step.
fn small(steps: &[&[(&str, &str, &str, &str)]]) -> Vec<u8> {
    let mut t = String::new();
    for (k, rows) in steps.iter().enumerate() {
        t.push_str(&format!(
            "[step]\nPeak hold - {}\nStep time\tStress\tShear rate\tViscosity\ns\tPa\t1/s\tPa.s\n",
            k + 1
        ));
        for r in rows.iter() {
            t.push_str(&format!("{}\t{}\t{}\t{}\n", r.0, r.1, r.2, r.3));
        }
        t.push('\n');
    }
    t.into_bytes()
}

#[test]
fn bad_rotational_files_are_refused_with_their_place() {
    let pre: Vec<Cells> = (1..=40)
        .map(|k| {
            (
                format!("{}", 0.5 * k as f64),
                "1".into(),
                "0.5".into(),
                "2".into(),
            )
        })
        .collect();
    let rev = |stress: &str, visc: &str| -> Vec<Cells> {
        (0..8)
            .map(|k| {
                let s = if k == 3 { stress } else { "-1" };
                let v = if k == 3 { visc } else { "2" };
                (
                    format!("{}", 0.5 * k as f64),
                    s.into(),
                    "-0.5".into(),
                    v.into(),
                )
            })
            .collect()
    };
    let job = Setup {
        rate: 0.5,
        strain: 2.0,
        eta0_pa_s: 1.0,
        ..setup(None)
    };
    let opts = Options::default();
    // The good file converts: η12 = 2 Pa·s throughout.
    let good = small(&[&as_ref(&pre), &as_ref(&rev("-1", "2"))]);
    let c = ingest::ingest(&job, None, &good, &opts).unwrap();
    assert!((c.angles[0].meta.eta12_ss_pa_s - 2.0).abs() < 1e-12);
    assert!(
        c.angles[0]
            .points
            .eta12
            .iter()
            .all(|v| (v - 2.0).abs() < 1e-12)
    );
    // Header lines: step 1 at 1–4, rows 5–44, blank 45; step 2 at 46–49, rows 50–57.
    // The viscosity disagrees with stress / rate on the reversal's fourth row (line 53).
    let bad = small(&[&as_ref(&pre), &as_ref(&rev("-1", "2.5"))]);
    let e = refused(&bad, &job, &opts);
    assert_eq!(
        (e.0, e.1, e.2, e.3.as_deref()),
        (DataErrorKind::Value, Some(53), Some(4), Some("viscosity")),
        "{}",
        e.4
    );
    assert!(e.4.contains("differs from stress / rate"), "{}", e.4);
    // An empty stress and viscosity on that row: both cells named.
    let bad = small(&[&as_ref(&pre), &as_ref(&rev("", ""))]);
    let r = ingest::ingest(&job, None, &bad, &opts).expect_err("refused");
    let places: Vec<_> = r
        .errors
        .iter()
        .map(|e| (e.kind, e.line, e.column, e.field.as_deref()))
        .collect();
    assert_eq!(
        places,
        [
            (
                DataErrorKind::Value,
                Some(53),
                Some(2),
                Some("shear_stress")
            ),
            (DataErrorKind::Value, Some(53), Some(4), Some("viscosity"))
        ]
    );
    // Two steps of the same sign: no reversal; every block said in words.
    let same: Vec<Cells> = rev("-1", "2")
        .into_iter()
        .map(|(t, _, _, v)| (t, "1".into(), "0.5".into(), v))
        .collect();
    let e = refused(&small(&[&as_ref(&pre), &as_ref(&same)]), &job, &opts);
    assert_eq!(
        (e.0, e.3.as_deref()),
        (DataErrorKind::Protocol, Some("rotation_block"))
    );
    assert!(
        e.4.contains("block 2 'Peak hold - 2': a constant shear rate of 0.5 1/s"),
        "{}",
        e.4
    );
    // A block number the file does not have.
    let e = refused(
        &good,
        &job,
        &Options {
            preshear_block: Some(9),
            ..Options::default()
        },
    );
    assert_eq!(e.3.as_deref(), Some("preshear_block"), "{}", e.4);
    assert!(e.4.contains("blocks 1 to 2"), "{}", e.4);
    // The job's rate is not the file's.
    let e = refused(
        &good,
        &Setup {
            rate: 5.0,
            ..job.clone()
        },
        &opts,
    );
    assert_eq!(
        (e.0, e.1, e.3.as_deref()),
        (DataErrorKind::Protocol, Some(3), Some("shear_rate"))
    );
    // A torque without a geometry.
    let mut torque =
        String::from("[step]\nPeak hold - 1\nStep time\tTorque\tShear rate\ns\tmN.m\t1/s\n");
    (1..=12).for_each(|k| torque.push_str(&format!("{k}\t1\t0.5\n")));
    torque.push_str("\n[step]\nPeak hold - 2\nStep time\tTorque\tShear rate\ns\tmN.m\t1/s\n");
    (0..4).for_each(|k| torque.push_str(&format!("{k}\t-1\t-0.5\n")));
    let torque = torque.as_bytes();
    let e = refused(torque, &job, &opts);
    assert_eq!(
        (e.0, e.1, e.3.as_deref()),
        (DataErrorKind::Column, Some(3), Some("instrument.geometry")),
        "{}",
        e.4
    );
    // With the geometry it converts: τ = 3 M / (2π R³), η = τ / rate.
    let c = ingest::ingest(
        &Setup {
            rheometer: Rheometer::Rotational {
                geometry: Some(CONE),
            },
            ..job.clone()
        },
        None,
        torque,
        &opts,
    )
    .unwrap();
    let want = 1e-3 * CONE.stress_per_torque() / 0.5;
    assert!((c.angles[0].meta.eta12_ss_pa_s - want).abs() < 1e-9 * want);
}

#[test]
fn the_job_schema_of_a_rotational_experiment() {
    let base = json!({"kind": "experiment", "phi": 0.45,
        "protocol": {"preshear": {"strain": 10}, "theta_deg": [180], "strain": 10, "rate": 0.5},
        "instrument": {"type": "rotational"}, "sample": {"eta0_pa_s": 0.98}});
    // The issue's job: valid with no plate area.
    assert!(shearlab::job::parse(&base.to_string()).is_ok());
    let paths = |spec: Value| -> Vec<String> {
        match shearlab::job::parse(&spec.to_string()) {
            Ok(_) => Vec::new(),
            Err(shearlab::job::JobError::Invalid(list)) => {
                list.into_iter().map(|f| f.path).collect()
            }
            Err(e) => vec![format!("not a rule: {e}")],
        }
    };
    let mut s = base.clone();
    s["protocol"]["theta_deg"] = json!([90, 180]);
    assert_eq!(paths(s), ["protocol.theta_deg"]);
    let mut s = base.clone();
    s["instrument"] = json!({"type": "rotational", "geometry": {"kind": "cone_plate", "radius_m": -1, "angle_deg": 1}});
    assert_eq!(paths(s), ["instrument.geometry.radius_m"]);
    let mut s = base.clone();
    s["instrument"] = json!({"type": "cross"});
    assert_eq!(paths(s), ["instrument.plate_area_m2"]);
    let mut s = base.clone();
    s["instrument"] = json!({"plate_area_m2": 1e-3, "geometry": {"kind": "parallel_plate", "radius_m": 0.02, "gap_m": 1e-3}});
    assert_eq!(paths(s), ["instrument.geometry"]);
    let mut s = base;
    s["instrument"] = json!({"type": "rotationl"});
    assert!(shearlab::job::parse(&s.to_string()).is_err());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trios_reversal_uploads_to_the_issues_job_with_no_parameters() {
    let (points, ss) = truth();
    let (pre, rev) = run(&points, ss, 0.003 * ss, 0x5eed_7777);
    let s = Server::start(1).await;
    let spec = json!({"kind": "experiment", "phi": 0.45,
        "protocol": {"preshear": {"strain": PRESHEAR}, "theta_deg": [180], "strain": STRAIN, "rate": RATE},
        "instrument": {"type": "rotational"}, "sample": {"eta0_pa_s": ETA0}});
    let job = s.submit(&spec).await;
    assert_eq!(job["status"], "awaiting_data", "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let r = s
        .http
        .post(s.url(&format!("/api/v1/jobs/{id}/data")))
        .header("content-type", "text/plain")
        .body(trios(&pre, &rev, "\t"))
        .send()
        .await
        .unwrap();
    let st = r.status().as_u16();
    let up: Value = r.json().await.unwrap();
    assert_eq!(st, 201, "{up}");
    assert_eq!(up["job"]["status"], "succeeded");
    let summary: Value = s
        .get(&format!("/api/v1/jobs/{id}/summary"))
        .await
        .json()
        .await
        .unwrap();
    let a = &summary["summary"]["angles"][0];
    assert_eq!(a["theta_deg"], 180.0);
    assert_eq!(
        a["unresolved"]["eta32_0_ratio"],
        "not measured by a rotational rheometer"
    );
    let m = model(&points, ss);
    let err = summary["accuracy"]["angles"][0]["eta12_min_ratio_err"]
        .as_f64()
        .unwrap();
    assert!(
        (a["eta12_min_ratio"].as_f64().unwrap() - m.eta12_min_ratio.unwrap()).abs() <= 4.0 * err,
        "{a}"
    );
    // η32 is null in the series.
    let series: Value = s
        .get(&format!("/api/v1/jobs/{id}/series?format=json"))
        .await
        .json()
        .await
        .unwrap();
    let rows = series["rows"].as_array().unwrap();
    assert_eq!(rows.len(), points.len());
    assert!(
        rows.iter().all(|r| r[3].is_null() && r[2].is_number()),
        "{}",
        rows[0]
    );
    // A refused file leaves nothing: a rate the job does not state.
    let r = s
        .http
        .post(s.url(&format!("/api/v1/jobs/{id}/data")))
        .header("content-type", "text/plain")
        .body(small_file_at_rate(5.0))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 422);
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["errors"][0]["field"], "shear_rate", "{p}");
    s.stop().await;
}

fn small_file_at_rate(rate: f64) -> Vec<u8> {
    let row = |t: f64, r: f64| format!("{t}\t{}\t{r}\n", r * 2.0);
    let mut t = String::from("[step]\nPeak hold - 1\nStep time\tStress\tShear rate\ns\tPa\t1/s\n");
    (1..=10).for_each(|k| t.push_str(&row(k as f64, rate)));
    t.push_str("\n[step]\nPeak hold - 2\nStep time\tStress\tShear rate\ns\tPa\t1/s\n");
    (0..5).for_each(|k| t.push_str(&row(k as f64 * 0.1, -rate)));
    t.into_bytes()
}

/// One row of a step file: the file's total time (s), the signed rate (1/s), η (Pa·s, NaN
/// for a rest's empty viscosity cell), the deflection angle (rad).
#[derive(Clone, Copy)]
struct Row {
    t: f64,
    rate: f64,
    eta: f64,
    phi: f64,
}

/// TRIOS "Export to text" of steps (name, rows): `Time` on the file's clock, and with
/// `step_clock` a `Step time` restarting at each step (from the previous step's last time).
fn trios_steps(steps: &[(&str, Vec<Row>)], step_clock: bool) -> Vec<u8> {
    let mut t = String::from("Filename\tsteps.tri\nProcedure name\tsteps\n\n");
    let mut last = 0.0;
    for (name, rows) in steps {
        let clock = if step_clock { "\tStep time" } else { "" };
        let unit = if step_clock { "\ts" } else { "" };
        t.push_str(&format!(
            "[step]\n{name}\nTime{clock}\tStress\tShear rate\tViscosity\ns{unit}\tPa\t1/s\tPa.s\n"
        ));
        let start = last;
        for r in rows {
            let step = if step_clock {
                format!("\t{}", num(r.t - start))
            } else {
                String::new()
            };
            let visc = if r.eta.is_nan() {
                String::new()
            } else {
                num(r.eta)
            };
            let stress = if r.eta.is_nan() { 0.0 } else { r.eta * r.rate };
            t.push_str(&format!(
                "{}{step}\t{}\t{}\t{visc}\n",
                num(r.t),
                num(stress),
                num(r.rate)
            ));
            last = r.t;
        }
        t.push('\n');
    }
    t.into_bytes()
}

/// The preshear's rows at +RATE to t = PRESHEAR / RATE, a rest of `rest_s` (rate 0, no
/// viscosity), then the reversal at −RATE sampled at the GW points after 0 (the first one
/// a sampling step after the rotation), on one running clock.
fn with_rest(pre: &[Sample], rev: &[Sample], rest_s: f64) -> (Vec<Row>, Vec<Row>, Vec<Row>) {
    let row = |t, s: &Sample| Row {
        t,
        rate: s.rate,
        eta: s.eta,
        phi: 0.0,
    };
    let pre: Vec<Row> = pre.iter().map(|s| row(s.t, s)).collect();
    let end = pre.last().unwrap().t;
    let rest: Vec<Row> = (1..=(rest_s / DT).round() as usize)
        .map(|k| Row {
            t: end + DT * k as f64,
            // An instrument at rest reads noise, not zero.
            rate: if k % 2 == 0 { 1e-5 } else { -1e-5 },
            eta: f64::NAN,
            phi: 0.0,
        })
        .collect();
    let end = rest.last().map_or(end, |r| r.t);
    let rev = rev[1..].iter().map(|s| row(end + s.t, s)).collect();
    (pre, rest, rev)
}

/// A converted reversal against the GW truth: the strain grid, η12_min/η12_SS and γ_min
/// within their errors.
fn assert_gw_features(
    what: &str,
    c: &shearlab::experiment::convert::Converted,
    want: &[Point],
    m: &AngleFeatures,
) {
    assert_eq!(c.angles.len(), 1, "{what}");
    let a = &c.angles[0];
    assert_eq!(a.points.len(), want.len(), "{what}");
    for (got, p) in a.points.strain.iter().zip(want) {
        assert!(
            (got - p.strain).abs() < 1e-7,
            "{what}: strain {got} vs {}",
            p.strain
        );
    }
    let (summary, _) = summary::summarize(&[(&a.points, &a.meta)], ETA0, 0.01);
    let g = &summary.angles[0];
    let (r, r_err) = (g.eta12_min_ratio.unwrap(), g.eta12_min_ratio_err.unwrap());
    assert!(
        (r - m.eta12_min_ratio.unwrap()).abs() <= 4.0 * r_err,
        "{what}: η12_min/η12_SS {r} ± {r_err}, model {:?}",
        m.eta12_min_ratio
    );
    let (gm, gm_err) = (g.gamma_min.unwrap(), g.gamma_min_err.unwrap());
    assert!(
        (gm - m.gamma_min.unwrap()).abs() <= 4.0 * gm_err,
        "{what}: γ_min {gm} ± {gm_err}, model {:?}",
        m.gamma_min
    );
}

#[test]
fn a_reversal_inside_one_block_and_a_rest_before_it_give_back_the_gw_features() {
    let (points, ss) = truth();
    let m = model(&points[1..], ss);
    let sigma = 0.003 * ss;
    let (pre, rev) = run(&points, ss, sigma, 0x5eed_1234);
    let choices =
        |c: &shearlab::experiment::convert::Converted| c.provenance["choices"].to_string();
    // 1. One step whose rate turns from +0.5 to −0.5: the rotation is where its sign changes.
    let (p, _, r) = with_rest(&pre, &rev, 0.0);
    let one = trios_steps(&[("Peak hold - 1", [p.clone(), r.clone()].concat())], false);
    let c = ingest::ingest(&setup(None), None, &one, &Options::default())
        .unwrap_or_else(|e| panic!("{e:?}"));
    assert_gw_features("one block", &c, &points[1..], &m);
    let a = &c.angles[0];
    assert_eq!(a.meta.preshear_rows, pre.len());
    assert!((a.meta.rotation_at_s - p.last().unwrap().t).abs() < 1e-12);
    assert!(
        choices(&c).contains("its shear rate changes within the block: read as 2 steps"),
        "{}",
        choices(&c)
    );
    // The preview shows the file's one block, used, with both of its steps in words.
    let v = ingest::preview(&setup(None), None, &one, &Options::default());
    assert!(v.accepted, "{:?}", v.problems);
    assert_eq!(v.blocks.len(), 1);
    assert!(v.blocks[0].used);
    assert!(
        v.blocks[0].conversion.contains("the preshear of θ = 180")
            && v.blocks[0].conversion.contains("the rotation to θ = 180"),
        "{}",
        v.blocks[0].conversion
    );
    // Named by the file's number: the preshear is its first step, the rotation its last.
    let named = Options {
        preshear_block: Some(1),
        rotation_block: Some(1),
        ..Options::default()
    };
    let c = ingest::ingest(&setup(None), None, &one, &named).unwrap();
    assert_gw_features("one block, named", &c, &points[1..], &m);

    // 2. A rest of 5 s between the preshear and the reversal, on a running clock: in its own
    // step, or inside the one step; the strain after the rotation does not count the rest.
    let (p, rest, r) = with_rest(&pre, &rev, 5.0);
    let rest_end = rest.last().unwrap().t;
    let three = trios_steps(
        &[
            ("Peak hold - 1", p.clone()),
            ("Peak hold - 2", rest.clone()),
            ("Peak hold - 3", r.clone()),
        ],
        false,
    );
    let inside = trios_steps(&[("Peak hold - 1", [p, rest, r].concat())], false);
    for (what, bytes) in [
        ("a rest step", &three),
        ("a rest inside the block", &inside),
    ] {
        let c = ingest::ingest(&setup(None), None, bytes, &Options::default())
            .unwrap_or_else(|e| panic!("{what}: {e:?}"));
        assert_gw_features(what, &c, &points[1..], &m);
        assert!(
            (c.angles[0].meta.rotation_at_s - rest_end).abs() < 1e-12,
            "{what}: {}",
            c.angles[0].meta.rotation_at_s
        );
        assert_eq!(c.angles[0].meta.preshear_rows, pre.len(), "{what}");
        let words = choices(&c);
        assert!(
            words.contains("a rest between the preshear and the rotation, 500 rows")
                && words.contains("the rest's last time"),
            "{what}: {words}"
        );
    }
    let v = ingest::preview(&setup(None), None, &three, &Options::default());
    assert!(
        v.blocks[1]
            .conversion
            .contains("at rest over 500 rows: the rest between the preshear and the rotation"),
        "{}",
        v.blocks[1].conversion
    );
    assert!(!v.blocks[1].used && v.blocks[0].used && v.blocks[2].used);
    // With a step clock the rotation is at 0 on the rotation step's clock.
    let (p, rest, r) = with_rest(&pre, &rev, 5.0);
    let clocked = trios_steps(
        &[
            ("Peak hold - 1", p),
            ("Peak hold - 2", rest),
            ("Peak hold - 3", r),
        ],
        true,
    );
    let c = ingest::ingest(&setup(None), None, &clocked, &Options::default()).unwrap();
    assert_gw_features("a rest step, step clock", &c, &points[1..], &m);
    assert_eq!(c.angles[0].meta.rotation_at_s, 0.0);
}

/// RheoCompass with a deflection angle and no strain column, its rate `rate_file` (the
/// instrument's, a little off the job's), each reversal row's angle from the GW strain.
fn rheocompass_deflection(
    pre: &[Sample],
    rev: &[Sample],
    rate_file: f64,
    rad_per_strain: f64,
) -> Vec<u8> {
    let mut t = String::from(
        "Project:\tDeflection\r\n\r\nTest:\tReversal\r\n\r\nResult:\tReversal 1\r\n\r\n",
    );
    for (k, rows) in [pre, rev].iter().enumerate() {
        t.push_str(&format!(
            "Interval and data points:\t{}\t{}\r\n\
             Interval data:\tPoint No.\tInterval Time\tShear Rate\tShear Stress\tDeflection Angle\r\n\
             \t\t\t\t\t\r\n\
             \t\t[s]\t[1/s]\t[Pa]\t[mrad]\r\n",
            k + 1,
            rows.len()
        ));
        let sign = if k == 0 { 1.0 } else { -1.0 };
        for (i, s) in rows.iter().enumerate() {
            // The strain since the step's start, as the motor moved: |γ| = rate_file · t.
            let gamma = if k == 0 { RATE * s.t } else { -s.strain };
            let row = Row {
                t: gamma.abs() / rate_file,
                rate: sign * rate_file,
                eta: s.eta,
                phi: gamma * rad_per_strain,
            };
            t.push_str(&format!(
                "\t{}\t{}\t{}\t{}\t{}\r\n",
                i + 1,
                num(row.t),
                num(row.rate),
                num(row.eta * row.rate),
                num(row.phi * 1e3)
            ));
        }
        t.push_str("\r\n");
    }
    utf16le(&t)
}

#[test]
fn the_strain_from_the_deflection_angle_through_the_geometry() {
    let (points, ss) = truth();
    let m = model(&points, ss);
    let (pre, rev) = run(&points, ss, 0.003 * ss, 0x5eed_4321);
    // The motor runs at 0.49/s, the job says 0.5: rate × time would be 2 % off the strain the
    // deflection angle gives (0.08 at γ = 4).
    let plate = Geometry::ParallelPlate {
        radius_m: 0.02,
        gap_m: 1e-3,
    };
    for (what, g, rad_per_strain) in [
        ("cone 1°", CONE, 1f64.to_radians()),
        ("plates R = 20 mm, h = 1 mm", plate, 1e-3 / 0.02),
    ] {
        let bytes = rheocompass_deflection(&pre, &rev, 0.49, rad_per_strain);
        let c = ingest::ingest(&setup(Some(g)), None, &bytes, &Options::default())
            .unwrap_or_else(|e| panic!("{what}: {e:?}"));
        assert_gw_features(what, &c, &points, &m);
        let f = c.provenance["constants"]["strain_formula"]
            .as_str()
            .unwrap();
        assert!(f.contains("deflection_angle"), "{what}: {f}");
        // Without a geometry the angle is no strain: rate × time, and the choices say so.
        let c = ingest::ingest(&setup(None), None, &bytes, &Options::default()).unwrap();
        let last = *c.angles[0].points.strain.last().unwrap();
        assert!((last - 0.5 / 0.49 * STRAIN).abs() < 1e-6, "{what}: {last}");
        assert!(
            c.provenance["choices"]
                .to_string()
                .contains("without instrument.geometry it is no strain"),
            "{what}"
        );
    }
    // A deflection angle in an unknown unit is refused at its cell.
    let bytes = rheocompass_deflection(&pre[..40], &rev[..40], 0.5, 1f64.to_radians());
    let text = String::from_utf16(
        &bytes[2..]
            .chunks(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]))
            .collect::<Vec<_>>(),
    )
    .unwrap()
    .replace("[mrad]", "[grad]");
    let (kind, line, column, field, msg) =
        refused(&utf16le(&text), &setup(Some(CONE)), &Options::default());
    assert_eq!(kind, DataErrorKind::Unit, "{msg}");
    assert_eq!((line, column), (Some(10), Some(6)), "{msg}");
    assert_eq!(field.as_deref(), Some("deflection_angle"), "{msg}");
}
