//! Compat mode (`dem.compat: "lfdem"`) against LF_DEM's own output, and restarts from its
//! binary states (tests/data/lfdem/README.md says what each file is and how it was made).

use serde_json::json;

use shearlab::dem::contact::ContactLaw;
use shearlab::dem::lfdem;
use shearlab::dem::resistance::{ContactDamping, Hydrodynamics};
use shearlab::dem::simulation::{Numerics, Simulation};
use shearlab::engine::{self, NullSink};
use shearlab::job;

const N500: &str = include_str!("data/lfdem/D3N500VF0.55Bidi1.4_0.5Cubic_1.dat");
const N500_OUTPUT: &str = include_str!("data/lfdem/lfdem_output_N500_phi0.55_fresh_0.2strain.dat");
const STATE: &str = "tests/data/lfdem/preshear_phi0.45_N200_strain10.bin";

/// Rows of numbers of a whitespace- or comma-separated table (comment and header lines
/// skipped).
fn table(text: &str, sep: Option<char>) -> Vec<Vec<f64>> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .filter_map(|l| {
            let fields: Vec<&str> = match sep {
                Some(c) => l.split(c).collect(),
                None => l.split_whitespace().collect(),
            };
            fields.iter().map(|t| t.trim().parse().ok()).collect()
        })
        .collect()
}

/// `ours` equals LF_DEM's printed `theirs` to its 6 significant digits (one unit of the
/// last), or within 1e-6 of `scale` (parts much smaller than the total).
fn printed(theirs: f64, ours: f64, scale: f64) -> bool {
    let unit = if theirs == 0.0 {
        1e-6
    } else {
        10f64.powf(theirs.abs().log10().floor() - 5.0)
    };
    (ours - theirs).abs() <= unit.max(1e-6 * scale)
}

#[test]
fn compat_mode_follows_lf_dem_through_contacts_over_the_n500_run() {
    // 0.2 strain of shear along x from the N = 500, φ = 0.55 file; contacts form from
    // strain ≈ 0.04 and reach 2.2 per particle. Target: η within 1e-5 of LF_DEM at every
    // output; every other column it prints agrees to its printed digits, and the number of
    // time steps per interval is the same.
    let c = lfdem::parse(N500).unwrap();
    let rows = table(N500_OUTPUT, None);
    assert_eq!(rows.len(), 21);
    let hydro = Hydrodynamics {
        damping: ContactDamping::RelaxationTime {
            tau_n: 1e-3,
            kn: 1e4,
        },
        ..Hydrodynamics::default()
    };
    let law = ContactLaw {
        kn: 1e4,
        kt: 5e3,
        mu: 0.5,
    };
    let mut sim = Simulation::new(
        c.radii,
        c.positions,
        c.cell,
        hydro,
        law,
        Numerics::lfdem(1e-3),
    )
    .unwrap();
    let mut steps = 0;
    let mut worst: f64 = 0.0;
    eprintln!("strain  LF_DEM η  shearlab η  rel. diff");
    for (k, r) in rows.iter().enumerate() {
        let strain = 0.01 * k as f64;
        let o = sim.advance_to(strain).unwrap();
        let rel = (o.eta12 - r[3]) / r[3];
        eprintln!("{strain:.2}  {:.6}  {:.6}  {rel:+.2e}", r[3], o.eta12);
        worst = worst.max(rel.abs());
        assert!(
            rel.abs() <= 1e-5,
            "strain {strain}: η {} against {}",
            o.eta12,
            r[3]
        );
        let s = o.stress;
        let columns = [
            ("contact", r[4], o.eta12_c - o.eta12_dashpot),
            ("dashpot", r[5], o.eta12_dashpot),
            ("hydro", r[6], o.eta12_h),
            ("N1", r[9], s[(0, 0)] - s[(1, 1)]),
            ("N2", r[10], s[(1, 1)] - s[(2, 2)]),
            ("min gap", r[14], o.min_gap),
            ("max velocity", r[20], o.max_speed),
        ];
        for (name, theirs, ours) in columns {
            // Gaps to 1e-7 of a radius; parts of η to 1e-6 of η.
            let scale = if name == "min gap" { 0.1 } else { r[3] };
            assert!(
                printed(theirs, ours, scale),
                "strain {strain}: {name} {ours} against {theirs}"
            );
        }
        assert_eq!(
            2.0 * o.contacts as f64 / 500.0,
            r[17],
            "contacts at {strain}"
        );
        assert_eq!(
            (o.lubricated_pairs + o.contacts) as f64,
            r[19],
            "pairs at {strain}"
        );
        // LF_DEM's dt column is the mean step of the interval, its zero-length output step
        // left out (the strain-0 row shows the initial placeholder).
        let taken = sim.steps - steps;
        steps = sim.steps;
        if k > 0 {
            assert_eq!(
                taken - 1,
                (0.01 / r[22]).round() as u64,
                "steps at {strain}"
            );
        }
    }
    eprintln!("worst {worst:.2e}");
}

#[test]
fn the_binary_reader_gives_the_state_of_the_text_files() {
    // The same LF_DEM state written as binary and as text (15 significant digits): every
    // value read from the binary file, rounded to 15 digits, is the text's value.
    let state = lfdem::parse_binary(&std::fs::read(STATE).unwrap()).unwrap();
    let digits15 = |x: f64| format!("{x:.14e}").parse::<f64>().unwrap();
    assert_eq!(state.format, 2);
    assert_eq!(state.lengths, [13.9626; 3]);
    assert_eq!(state.shift, [13.962599999998826, 0.0]);
    let positions = table(
        include_str!("data/lfdem/preshear_phi0.45_N200_strain10_positions.csv"),
        Some(','),
    );
    assert_eq!(positions.len(), 200);
    assert_eq!(state.particles.len(), 200);
    for (k, (p, text)) in state.particles.iter().zip(&positions).enumerate() {
        for d in 0..4 {
            assert_eq!(digits15(p[d]), text[d], "particle {k} column {d}");
        }
    }
    let contacts = table(
        include_str!("data/lfdem/preshear_phi0.45_N200_strain10_contacts.csv"),
        Some(','),
    );
    assert_eq!(contacts.len(), 213);
    assert_eq!(state.contacts.len(), 213);
    for (k, (c, text)) in state.contacts.iter().zip(&contacts).enumerate() {
        assert_eq!(
            (c.p0 as f64, c.p1 as f64),
            (text[0], text[1]),
            "contact {k}"
        );
        let stored = [c.disp_tan, c.disp_rolling].concat();
        for d in 0..6 {
            assert_eq!(digits15(stored[d]), text[2 + d], "contact {k} column {d}");
        }
    }
    // In our axes (x flow, y gradient, z vorticity = −y of LF_DEM): (x, z, −y), wrapped.
    let r = state.restart();
    let l = 13.9626;
    for (k, (ours, p)) in r
        .configuration
        .positions
        .iter()
        .zip(&state.particles)
        .enumerate()
    {
        let back_y = (l - ours.z) % l;
        assert!(ours.x == p[0] && ours.y == p[2], "particle {k}");
        assert!((back_y - p[1]).abs() < 1e-12 || (back_y - p[1]).abs() > l - 1e-12);
    }
    assert_eq!(r.configuration.cell.shift.x, 13.962599999998826);
    assert_eq!(r.contacts.len(), 213);
    let (c, s) = (&state.contacts[0], &r.contacts[0]);
    assert_eq!((s.i, s.j), (c.p0, c.p1));
    assert_eq!(
        [s.stretch.x, s.stretch.y, s.stretch.z],
        [c.disp_tan[0], c.disp_tan[2], -c.disp_tan[1]]
    );
}

#[test]
fn bad_binary_states_are_refused_with_the_byte_and_the_field() {
    let good = std::fs::read(STATE).unwrap();
    let refused = |bytes: &[u8], want: &str| {
        let e = lfdem::parse_binary(bytes).unwrap_err().to_string();
        assert!(e.contains(want), "wanted …{want}…, got {e}");
    };
    refused(
        &good[..2],
        "byte 0: format switch or np: the file ends after 2 bytes",
    );
    refused(
        &good[..100],
        "byte 8: np: 200 particles need 6464 bytes, the file has 100",
    );
    // Truncated in the contacts, or one contact record short.
    refused(
        &good[..good.len() - 10],
        "byte 6460: ncontacts: 213 contacts need 11928 bytes",
    );
    let mut more = good.clone();
    more.extend([0u8; 56]);
    refused(&more, "the file has 11984");
    // A NaN position, a negative radius, a zero box.
    let mut nan = good.clone();
    nan[60 + 32 * 5 + 8..60 + 32 * 5 + 16].copy_from_slice(&f64::NAN.to_le_bytes());
    refused(&nan, "byte 228: particle 5 y: NaN is not a finite number");
    let mut radius = good.clone();
    radius[60 + 24..60 + 32].copy_from_slice(&(-1.0f64).to_le_bytes());
    refused(&radius, "byte 84: particle 0 radius: -1 is not positive");
    let mut side = good.clone();
    side[20..28].copy_from_slice(&0.0f64.to_le_bytes());
    refused(&side, "byte 20: lx: box length 0 is not positive");
    // An unknown format, the wall format, a particle index out of range, rolling springs.
    let mut format = good.clone();
    format[4..8].copy_from_slice(&3i32.to_le_bytes());
    refused(
        &format,
        "byte 4: format: format 3 (fixed-velocity wall particles)",
    );
    format[4..8].copy_from_slice(&7i32.to_le_bytes());
    refused(&format, "byte 4: format: unknown format 7");
    let mut index = good.clone();
    index[6464..6468].copy_from_slice(&500u32.to_le_bytes());
    refused(
        &index,
        "byte 6464: contact 0: particles (500, 107) are not two of the 200",
    );
    let mut rolling = good.clone();
    rolling[6464 + 32..6464 + 40].copy_from_slice(&1e-3f64.to_le_bytes());
    refused(
        &rolling,
        "byte 6496: contact 0 disp_rolling: [0.001, 0.0, 0.0] is not zero",
    );
    // Text where a binary state is expected does not panic either.
    refused(N500.as_bytes(), "byte");
    // Through a job, the error names dem.initial and the file.
    let dir = tempfile::tempdir_in("tests/data").unwrap();
    let path = dir.path().join("short.bin");
    std::fs::write(&path, &good[..good.len() - 10]).unwrap();
    let rel = match path.strip_prefix(std::env::current_dir().unwrap()) {
        Ok(rel) => rel.to_path_buf(),
        Err(_) => path.clone(),
    };
    let spec = job::from_value(json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 0}, "theta_deg": [90], "strain": 0.01},
        "dem": {"initial": rel.to_str().unwrap(), "compat": "lfdem"}}))
    .unwrap();
    let e = engine::run(&spec, &mut NullSink).unwrap_err().to_string();
    assert!(
        e.contains("dem.initial: ") && e.contains("short.bin: byte 6460: ncontacts"),
        "{e}"
    );
}

#[test]
fn a_rotation_from_an_lf_dem_state_follows_lf_dem() {
    // LF_DEM's 10-strain preshear state, restarted with no preshear of our own and the flow
    // turned by 90°: η12 and η32 (LF_DEM's η32 has the opposite sign) within 1e-5 of η12
    // before the turn (19.9323, LF_DEM's value for this state) at every output over the
    // first 0.4 strain.
    let spec = job::from_value(json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 0}, "theta_deg": [90], "strain": 0.4},
        "dem": {"initial": STATE, "compat": "lfdem"}}))
    .unwrap();
    let r = engine::run(&spec, &mut NullSink).unwrap();
    let before = 19.9323;
    let ss = r.eta12_ss.unwrap();
    assert!((ss - before).abs() <= 1e-4, "η12 before the turn {ss}");
    let rows = table(
        include_str!("data/lfdem/lfdem_rotation_phi0.45_N200_theta090_0.4strain.csv"),
        Some(','),
    );
    assert_eq!(rows.len(), 41);
    let points = &r.angles[0].points;
    assert_eq!(points.len(), 41);
    let mut worst: f64 = 0.0;
    eprintln!("strain  LF_DEM η12  shearlab η12  −LF_DEM η32  shearlab η32  worst/η12_SS");
    for (p, row) in points.iter().zip(&rows) {
        assert!((p.strain - row[0]).abs() < 1e-12);
        let (d12, d32) = ((p.eta12 - row[1]) / before, (p.eta32 + row[4]) / before);
        eprintln!(
            "{:.2}  {:.6}  {:.6}  {:.6}  {:.6}  {:.1e}",
            p.strain,
            row[1],
            p.eta12,
            -row[4],
            p.eta32,
            d12.abs().max(d32.abs())
        );
        worst = worst.max(d12.abs()).max(d32.abs());
        assert!(
            d12.abs() <= 1e-5,
            "η12 at {}: {} against {}",
            p.strain,
            p.eta12,
            row[1]
        );
        assert!(
            d32.abs() <= 1e-5,
            "η32 at {}: {} against {}",
            p.strain,
            p.eta32,
            -row[4]
        );
    }
    eprintln!("worst {worst:.2e}");
    // Right after the turn the springs still carry the preshear load: η32(0⁺) is large.
    assert!(points[0].eta32 > 10.0, "{}", points[0].eta32);
}

#[test]
fn no_preshear_needs_a_given_state() {
    let err = job::from_value(json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 0}, "theta_deg": [90], "strain": 0.1},
        "dem": {"n": 60}}))
    .unwrap_err();
    assert!(
        err.errors()
            .iter()
            .any(|e| e.path == "protocol.preshear.strain"
                && e.message.contains("0 (no preshear) needs dem.initial")),
        "{err}"
    );
    // Below one output interval but not zero is still refused.
    let err = job::from_value(json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 0.005}, "theta_deg": [90], "strain": 0.1},
        "dem": {"initial": STATE}}))
    .unwrap_err();
    assert!(
        err.to_string().contains("protocol.preshear.strain"),
        "{err}"
    );
}
