//! Instrument files as the field writes them: for each vendor's layout feature
//! (docs/experiments-files.md), a file written here that reproduces it, read by the preview
//! (the library's, as the API's and `shearlab convert --preview` answer it) with the right
//! blocks, names, units and numbers; and the conversion of the blocks it can use.

use serde_json::{Value, json};
use shearlab::experiment::convert::{Options, Setup};
use shearlab::experiment::decode::Encoding;
use shearlab::experiment::ingest;
use shearlab::experiment::rotational::Rheometer;

const AREA: f64 = 1e-3;
const RATE: f64 = 0.5;
const ETA0: f64 = 2.0;

fn setup() -> Setup {
    Setup {
        rate: RATE,
        plate_area_m2: AREA,
        gap_m: 1e-3,
        eta0_pa_s: ETA0,
        thetas: vec![90.0],
        strain: 5.0,
        programs: Vec::new(),
        rheometer: Rheometer::Cross,
    }
}

fn preview_with(bytes: &[u8], opts: &Options) -> Value {
    serde_json::to_value(ingest::preview(&setup(), None, bytes, opts)).unwrap()
}

fn preview(bytes: &[u8]) -> Value {
    preview_with(bytes, &Options::default())
}

fn utf16le(text: &str) -> Vec<u8> {
    let mut out = vec![0xFF, 0xFE];
    out.extend(text.encode_utf16().flat_map(u16::to_le_bytes));
    out
}

fn utf16be(text: &str) -> Vec<u8> {
    let mut out = vec![0xFE, 0xFF];
    out.extend(text.encode_utf16().flat_map(u16::to_be_bytes));
    out
}

/// (name, unit) of every column of block `b`.
fn columns(v: &Value, b: usize) -> Vec<(String, Value)> {
    v["blocks"][b]["columns"]
        .as_array()
        .unwrap_or_else(|| panic!("no block {b}: {v}"))
        .iter()
        .map(|c| (c["name"].as_str().unwrap().to_string(), c["unit"].clone()))
        .collect()
}

fn names(v: &Value) -> Vec<Value> {
    v["blocks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["name"].clone())
        .collect()
}

fn cols(list: &[(&str, Option<&str>)]) -> Vec<(String, Value)> {
    list.iter()
        .map(|(n, u)| (n.to_string(), u.map_or(Value::Null, |u| json!(u))))
        .collect()
}

/// An Anton Paar RheoCompass viscosity curve (English UI): project, two tests of one result
/// and one interval each, the names, meaning and bracketed units rows, the empty first
/// column, a status with commas inside its tab-separated field and a non-ASCII ™.
fn rheocompass_en() -> String {
    let mut t = String::from("Project:\tViscosity Curve | LAB-PC, 8/1/2019 | 1\r\n\r\n");
    for (test, scale) in [("Curve-30C", 1.0), ("Curve-40C", 0.5)] {
        t.push_str(&format!(
            "Test:\t{test}\r\n\r\nResult:\tViscosity curve 1\r\n\r\n\
             Interval and data points:\t1\t4\r\n\
             Interval data:\tPoint No.\tTime\tShear Rate\tShear Stress\tViscosity\tTorque\tStatus\r\n\
             \t\tConstant component\t\t\t\t\t\r\n\
             \t\t[s]\t[1/s]\t[Pa]\t[mPa·s]\t[µN·m]\t\r\n"
        ));
        for (k, rate) in [0.01, 0.1, 1.0, 100.0].iter().enumerate() {
            let stress = 0.2 * scale * rate;
            let status = if k == 0 {
                "ME-,taD,TruStrain™"
            } else {
                "Dy_auto"
            };
            t.push_str(&format!(
                "\t{}\t{}\t{rate}\t{stress}\t{}\t{}\t{status}\r\n",
                k + 1,
                10 * (k + 1),
                stress / rate * 1e3,
                stress * 32.7
            ));
        }
        t.push_str("\r\n");
    }
    t
}

#[test]
fn rheocompass_tests_and_intervals_are_blocks_with_names_meaning_and_units() {
    let v = preview(&utf16le(&rheocompass_en()));
    assert_eq!(v["encoding"], "utf16-le");
    assert_eq!(v["delimiter"], "\t");
    assert_eq!(v["decimal"], "point");
    assert_eq!(
        names(&v),
        [
            json!("Curve-30C / Viscosity curve 1, interval 1"),
            json!("Curve-40C / Viscosity curve 1, interval 1")
        ]
    );
    let want = cols(&[
        ("Interval data:", None),
        ("Point No.", None),
        ("Time", Some("s")),
        ("Shear Rate", Some("1/s")),
        ("Shear Stress", Some("Pa")),
        ("Viscosity", Some("mPa·s")),
        ("Torque", Some("µN·m")),
        ("Status", None),
    ]);
    for b in 0..2 {
        assert_eq!(columns(&v, b), want, "block {b}: {v}");
        assert_eq!(v["blocks"][b]["rows"], 4);
    }
    let block = &v["blocks"][1];
    assert_eq!(block["line"], 21, "the header row's line: {block}");
    assert_eq!(block["columns"][0]["role"], "label");
    assert_eq!(block["columns"][2]["meaning"], "Constant component");
    assert_eq!(block["columns"][2]["channel"], "time");
    assert_eq!(block["columns"][3]["meaning"], Value::Null);
    // The meaning row is not the units row, nor is the units row data.
    let first = &v["blocks"][0]["first_rows"][0];
    assert_eq!(first["line"], 11);
    assert_eq!(first["fields"][7], "ME-,taD,TruStrain™");
    let stress = 0.2 * 1.0 * 0.01;
    assert_eq!(
        first["values"],
        json!([
            null,
            1.0,
            10.0,
            0.01,
            stress,
            stress / 0.01 * 1e3,
            stress * 32.7,
            null
        ])
    );
    // A flow curve: not what a cross-rheometer job converts, and said so.
    let words = v["blocks"][0]["conversion"].as_str().unwrap();
    assert!(
        words.contains("the shear rate varies from 0.01 to 100 1/s: a flow curve")
            && words.ends_with("not used"),
        "{words}"
    );
    assert_eq!(v["accepted"], false);
}

#[test]
fn rheocompass_in_french_with_decimal_commas_and_laos_waveform_rows() {
    let mut t = String::from(
        "Projet:\tLAOS Carbopol\r\n\r\nTest:\tCarbopol\r\n\r\nRésultat:\tLAOS 1\r\n\r\n\
         Intervalle et points de données:\t1\t2\r\n\
         Interval données:\tPoint No.\tTemps\tContrainte de Cisaillement\tCouple\tEtat\t\
         Déformation de Cisaillement (pour déformation sinusoïdale)\t\
         Contrainte de Cisaillement (pour déformation sinusoïdale)\r\n\
         \t\t\t\t\t\tSinusoïdes\tSinusoïdes\r\n\
         \t\t[s]\t[Pa]\t[mN·m]\t\t[1]\t[Pa]\r\n",
    );
    // A measuring point, then its waveform: rows with only the last two cells.
    for p in 1..=2 {
        t.push_str(&format!(
            "\t{p}\t{p}0\t1,5{p}\t0,053\tTruStrain™\t-1E-05\t0,24\r\n"
        ));
        for k in 0..3 {
            t.push_str(&format!("\t\t\t\t\t\t0,00{k}5\t0,2{k}\r\n"));
        }
    }
    // An interval whose points could not be measured: rows without a number.
    t.push_str(
        "\r\nIntervalle et points de données:\t2\t2\r\n\
         Interval données:\tPoint No.\tTemps\tContrainte de Cisaillement\tCouple\tEtat\t\
         Déformation de Cisaillement (pour déformation sinusoïdale)\t\
         Contrainte de Cisaillement (pour déformation sinusoïdale)\r\n\
         \t\t\t\t\t\tSinusoïdes\tSinusoïdes\r\n\
         \t\t[s]\t[Pa]\t[mN·m]\t\t[1]\t[Pa]\r\n\
         \t1  (invalide)\t\t\t\t\t\t\r\n\t2  (invalide)\t\t\t\t\t\t\r\n",
    );
    let v = preview(&utf16le(&t));
    assert_eq!(v["decimal"], "comma");
    assert_eq!(
        names(&v),
        [
            json!("Carbopol / LAOS 1, interval 1"),
            json!("Carbopol / LAOS 1, interval 2")
        ]
    );
    assert_eq!(v["blocks"][1]["rows"], 2);
    assert_eq!(
        v["blocks"][1]["conversion"],
        "block 2 'Carbopol / LAOS 1, interval 2': no measured values: every one of its 2 rows \
         is empty or text (points the instrument marked invalid): not used"
    );
    assert_eq!(
        v["blocks"][1]["first_rows"][1]["fields"][1],
        "2  (invalide)"
    );
    assert_eq!(
        v["blocks"][1]["first_rows"][1]["values"],
        json!([null, null, null, null, null, null, null, null])
    );
    let c = columns(&v, 0);
    assert_eq!(c[2], ("Temps".into(), json!("s")));
    assert_eq!(c[4], ("Couple".into(), json!("mN·m")));
    assert_eq!(c[5], ("Etat".into(), Value::Null));
    assert_eq!(
        c[6],
        (
            "Déformation de Cisaillement (pour déformation sinusoïdale)".into(),
            json!("1")
        ),
        "parentheses that are part of the name"
    );
    let b = &v["blocks"][0];
    assert_eq!(b["columns"][7]["meaning"], "Sinusoïdes");
    assert_eq!(b["columns"][2]["channel"], "time", "Temps is time");
    assert_eq!(b["rows"], 8, "the waveform rows are rows of the block");
    let wave = &b["first_rows"][1];
    assert_eq!(
        wave["values"],
        json!([null, null, null, null, null, null, 0.0005, 0.2])
    );
    assert_eq!(b["first_rows"][0]["values"][3], 1.51);
}

#[test]
fn rheocompass_in_german_names_its_blocks_too() {
    let t = "Projekt:\tP\n\nTest:\tT1\n\nErgebnis:\tFließkurve 1\n\n\
             Intervall und Messpunkte:\t1\t3\n\
             Intervalldaten:\tMesspunkt\tZeit\tScherrate\tSchubspannung\tStatus\n\
             \t\t[s]\t[1/s]\t[Pa]\t[]\n\
             \t1\t1\t2\t3\tDy_auto\n\t2\t2\t2\t3\tDy_auto\n\t3\t3\t2\t3\tDy_auto\n";
    let v = preview(t.as_bytes());
    assert_eq!(names(&v), [json!("T1 / Fließkurve 1, interval 1")]);
    assert_eq!(columns(&v, 0)[3], ("Scherrate".into(), json!("1/s")));
    let words = v["blocks"][0]["conversion"].as_str().unwrap();
    assert!(words.contains("a constant shear rate of 2 1/s"), "{words}");
}

#[test]
fn a_spreadsheet_resave_in_windows_1252_with_padding_and_quotes() {
    // As a spreadsheet saves a RheoCompass export: 8-bit (µ = 0xB5, · = 0xB7), LF, every
    // row padded to the widest, the value with a comma quoted, trailing zeros dropped.
    let text = "Project:\t\"Viscosity Curve | PC, 8/1/2019 | 1\"\t\t\t\t\t\n\
                \t\t\t\t\t\t\n\
                Test:\tCurve-80C\t\t\t\t\t\n\
                Result:\tViscosity curve 1\t\t\t\t\t\n\
                Interval and data points:\t1\t2\t\t\t\t\n\
                Interval data:\tPoint No.\tTime\tShear Rate\tViscosity\tTorque\tStatus\n\
                \t\tConstant component\t\t\t\t\n\
                \t\t[s]\t[1/s]\t[mPa\u{B7}s]\t[\u{B5}N\u{B7}m]\t\n\
                \t1\t10\t0.01\t-22.4\t-0.0073\tDy_auto\n\
                \t2\t20\t0.0147\t-16.7\t-0.008\tDy_auto\n\
                \t\t\t\t\t\t\n";
    // Encode as Windows-1252: every char here is below U+0100.
    let bytes: Vec<u8> = text.chars().map(|c| c as u32 as u8).collect();
    assert!(std::str::from_utf8(&bytes).is_err());
    let v = preview(&bytes);
    assert_eq!(v["encoding"], "windows-1252", "{v}");
    let choices = v["choices"].to_string();
    assert!(
        choices.contains("encoding windows-1252") && choices.contains("0xB7 at line 8"),
        "{choices}"
    );
    let c = columns(&v, 0);
    assert_eq!(c[4], ("Viscosity".into(), json!("mPa·s")));
    assert_eq!(c[5], ("Torque".into(), json!("µN·m")));
    assert_eq!(v["blocks"][0]["rows"], 2);
    assert!(
        v["blocks"][0]["meta"]
            .to_string()
            .contains("Viscosity Curve | PC, 8/1/2019 | 1"),
        "the quoted value, without its quotes: {v}"
    );
    // The upload's word wins: Latin-1 reads the same bytes the same here.
    let v = preview_with(
        &bytes,
        &Options {
            encoding: Some(Encoding::Latin1),
            ..Options::default()
        },
    );
    assert_eq!(v["encoding"], "latin-1");
    assert_eq!(columns(&v, 0)[5], ("Torque".into(), json!("µN·m")));
}

/// TA TRIOS "Export to text": a key/value header, bracketed option sections, then
/// `[step]` sections whose columns change from step to step.
fn trios_text(sep: &str) -> String {
    let mut t = [
        "Filename|Carbopol run",
        "Instrument name|ARG2_11C4624",
        "rundate|27/07/2022",
        "Procedure name|Peak hold",
        "|Flow sweep",
        "proceduresegments|Peak hold#Flow sweep#",
        "[File Parameters]",
        "Trios version|5.1.0.46403",
        "Instrument firmware version|8.38",
        "[Geometry Parameters]",
        "Gap|2.5 mm",
        "[step]",
        "Peak hold - 1",
        "Time|Step time|Stress|Shear rate|Strain|Viscosity|Tan(delta)",
        "s|s|Pa|1/s|%|Pa.s|",
    ]
    .join("\n")
        + "\n";
    for k in 1..=4 {
        t.push_str(&format!(
            "{}|{}|{}|0.5|{}|{}|0.1\n",
            4.6 + k as f64,
            k,
            2.0 + k as f64 * 0.01,
            50 * k,
            4.0 + k as f64 * 0.02
        ));
    }
    t.push_str(
        "\n[step]\nFlow sweep - 2\nStress|Shear rate|Viscosity|Step time|Time\nPa|1/s|Pa.s|s|s\n",
    );
    for (k, rate) in [0.01, 1.0, 1000.0].iter().enumerate() {
        t.push_str(&format!(
            "{}|{rate}|{}|{}|{}\n",
            1.5 * rate,
            1.5,
            5.44e-4 * (k + 1) as f64,
            100 + k
        ));
    }
    t.push('\n');
    t.replace('|', sep)
}

/// The two steps of [`trios_text`] and [`trios_json`], as the preview names, counts and
/// words them: a constant-rate peak hold and a flow sweep.
fn assert_peak_hold_and_flow_sweep(v: &Value, what: &str) {
    assert_eq!(
        names(v),
        [json!("Peak hold - 1"), json!("Flow sweep - 2")],
        "{what}: {v}"
    );
    let b = &v["blocks"];
    assert_eq!(
        (b[0]["rows"].clone(), b[1]["rows"].clone()),
        (json!(4), json!(3)),
        "{what}"
    );
    let w0 = b[0]["conversion"].as_str().unwrap();
    let w1 = b[1]["conversion"].as_str().unwrap();
    assert!(
        w0.starts_with("block 1 'Peak hold - 1': a constant shear rate of 0.5 1/s over 4 rows"),
        "{what}: {w0}"
    );
    assert!(
        w1.starts_with(
            "block 2 'Flow sweep - 2': the shear rate varies from 0.01 to 1000 1/s: a flow curve, not a transient"
        ),
        "{what}: {w1}"
    );
}

#[test]
fn trios_text_steps_are_blocks_with_their_own_columns() {
    for sep in ["\t", ","] {
        let v = preview(trios_text(sep).as_bytes());
        assert_peak_hold_and_flow_sweep(&v, sep);
        assert_eq!(
            columns(&v, 0),
            cols(&[
                ("Time", Some("s")),
                ("Step time", Some("s")),
                ("Stress", Some("Pa")),
                ("Shear rate", Some("1/s")),
                ("Strain", Some("%")),
                ("Viscosity", Some("Pa.s")),
                ("Tan(delta)", None),
            ]),
            "{sep:?}"
        );
        assert_eq!(
            columns(&v, 1),
            cols(&[
                ("Stress", Some("Pa")),
                ("Shear rate", Some("1/s")),
                ("Viscosity", Some("Pa.s")),
                ("Step time", Some("s")),
                ("Time", Some("s")),
            ]),
            "{sep:?}"
        );
        assert_eq!(
            v["blocks"][1]["first_rows"][0]["values"],
            json!([0.015, 0.01, 1.5, 5.44e-4, 100.0])
        );
        let meta = v["blocks"][0]["meta"].to_string();
        assert!(
            meta.contains("Trios version") && meta.contains("27/07/2022"),
            "the header lines are metadata: {meta}"
        );
    }
}

/// TA TRIOS's JSON export of the same experiment as [`trios_text`]: `ResultsSteps`, the
/// `ColumnHeaders` of all steps (display names, units, a `Tan(delta)` without one, a text
/// `Status bits`), and `Rows` objects each naming its step by `Results Step Id`.
fn trios_json() -> String {
    let mut t = String::from(
        "{\n \"Schema\": {\"Url\": \"https://example.org/TRIOSJSONExportSchema\"},\n \
         \"Sample\": {\"Name\": \"Carbopol run\"},\n \"Procedure\": {\"Name\": \"Peak hold\"},\n \
         \"Results\": {\"Processed\": {\n  \"ResultsSteps\": [\
         {\"Id\": \"7f-1\", \"Name\": \"Peak hold - 1\"}, {\"Id\": \"7f-2\", \"Name\": \"Flow sweep - 2\"}],\n  \
         \"ColumnHeaders\": {\n   \
         \"Time_s\": {\"DisplayName\": \"Time\", \"ValueType\": \"Number\", \"Unit\": {\"Name\": \"s\"}},\n   \
         \"Step time_s\": {\"DisplayName\": \"Step time\", \"ValueType\": \"Number\", \"Unit\": {\"Name\": \"s\"}},\n   \
         \"Stress_Pa\": {\"DisplayName\": \"Stress\", \"ValueType\": \"Number\", \"Unit\": {\"Name\": \"Pa\"}},\n   \
         \"Shear rate_1/s\": {\"DisplayName\": \"Shear rate\", \"ValueType\": \"Number\", \"Unit\": {\"Name\": \"1/s\"}},\n   \
         \"Viscosity_Pa.s\": {\"DisplayName\": \"Viscosity\", \"ValueType\": \"Number\", \"Unit\": {\"Name\": \"Pa.s\"}},\n   \
         \"Tan(delta)\": {\"DisplayName\": \"Tan(delta)\", \"ValueType\": \"Number\"},\n   \
         \"Status bits\": {\"DisplayName\": \"Status bits\", \"ValueType\": \"Text\"},\n   \
         \"Results Step Id\": {\"DisplayName\": \"Results Step Id\", \"ValueType\": \"Uuid\"}},\n  \
         \"Rows\": [\n",
    );
    let mut rows = Vec::new();
    for k in 1..=4 {
        rows.push(format!(
            "   {{\"Time_s\": {}, \"Step time_s\": {k}, \"Stress_Pa\": {}, \"Shear rate_1/s\": 0.5, \
             \"Viscosity_Pa.s\": {}, \"Tan(delta)\": 0.1, \"Status bits\": \"0x100\", \
             \"Results Step Id\": \"7f-1\"}}",
            4.6 + k as f64,
            2.0 + k as f64 * 0.01,
            4.0 + k as f64 * 0.02
        ));
    }
    for (k, rate) in [0.01, 1.0, 1000.0].iter().enumerate() {
        rows.push(format!(
            "   {{\"Stress_Pa\": {}, \"Shear rate_1/s\": {rate}, \"Viscosity_Pa.s\": 1.5, \
             \"Step time_s\": {}, \"Time_s\": {}, \"Tan(delta)\": null, \"Results Step Id\": \"7f-2\"}}",
            1.5 * rate,
            5.44e-4 * (k + 1) as f64,
            100 + k
        ));
    }
    t.push_str(&rows.join(",\n"));
    t.push_str("\n  ]}}\n}\n");
    t
}

#[test]
fn trios_json_steps_are_blocks_with_their_own_columns() {
    let v = preview(trios_json().as_bytes());
    assert_eq!(v["format"], "trios-json", "{v}");
    assert_peak_hold_and_flow_sweep(&v, "TRIOS JSON");
    // The columns each step fills, in the headers' order; the step id is structure, not
    // a column.
    assert_eq!(
        columns(&v, 0),
        cols(&[
            ("Time", Some("s")),
            ("Step time", Some("s")),
            ("Stress", Some("Pa")),
            ("Shear rate", Some("1/s")),
            ("Viscosity", Some("Pa.s")),
            ("Tan(delta)", None),
            ("Status bits", None),
        ])
    );
    assert_eq!(
        columns(&v, 1),
        cols(&[
            ("Time", Some("s")),
            ("Step time", Some("s")),
            ("Stress", Some("Pa")),
            ("Shear rate", Some("1/s")),
            ("Viscosity", Some("Pa.s")),
        ])
    );
    let b = &v["blocks"];
    // Each block's first line is its first row's (the rows start on line 17).
    assert_eq!(
        (b[0]["line"].clone(), b[1]["line"].clone()),
        (json!(17), json!(21))
    );
    assert_eq!(b[1]["first_rows"][0]["line"], 21);
    assert_eq!(
        b[1]["first_rows"][0]["values"],
        json!([100.0, 5.44e-4, 0.015, 0.01, 1.5])
    );
    // The status text is kept as written, and is no number.
    assert_eq!(b[0]["first_rows"][0]["fields"][6], "0x100");
    assert_eq!(b[0]["first_rows"][0]["values"][6], Value::Null);
    assert_eq!(b[0]["first_rows"][1]["values"][2], json!(2.02));
    let meta = b[0]["meta"].to_string();
    assert!(
        meta.contains("Carbopol run") && meta.contains("7f-1"),
        "the sample and the step id are metadata: {meta}"
    );
    // This service's own JSON form still reads as before.
    let own = json!({"columns": [{"name": "time", "unit": "s"}, {"name": "F_parallel", "unit": "mN"},
        {"name": "F_perp", "unit": "mN"}], "rows": [[0.0, 1.0, 0.0], [0.5, 1.0, 0.0]]});
    let v = preview(own.to_string().as_bytes());
    assert_eq!(
        (v["format"].clone(), v["blocks"][0]["rows"].clone()),
        (json!("json"), json!(2))
    );
}

/// RheoML as TRIOS writes it: metadata elements, then one `ExperimentalData` per segment,
/// each point an element of value elements with a `unit` attribute.
fn rheoml_doc(segments: &[(&str, &str)]) -> String {
    let mut t = String::from(
        "\u{FEFF}<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<RheoML_Dataset>\n  <Source>\n    \
         <RawDataFile>C:\\TA\\Carbopol.tri</RawDataFile>\n    <Date>2026-12-01</Date>\n  </Source>\n",
    );
    for (k, (kind, points)) in segments.iter().enumerate() {
        t.push_str(&format!(
            "  <ExperimentalData DataType=\"{kind}\" SegmentNumber=\"{}\">\n{points}  </ExperimentalData>\n",
            k + 1
        ));
    }
    t.push_str("</RheoML_Dataset>\n");
    t
}

#[test]
fn rheoml_segments_are_blocks_with_their_fields_and_units() {
    let flow: String = [0.5, 1.0, 1.5]
        .iter()
        .map(|t| {
            format!(
                "    <RVM><Time unit=\"s\">{t}</Time><ShearRate unit=\"1/s\">0.5</ShearRate>\
                 <ShearStress unit=\"Pa\">{}</ShearStress><Viscosity unit=\"Pa.s\">2</Viscosity></RVM>\n",
                1.0 + t
            )
        })
        .collect();
    let osc = "    <DMA><Frequency unit=\"Hz\">1</Frequency><StorageModulus unit=\"Pa\">89.2</StorageModulus>\
               <LossModulus unit=\"Pa\">20.5</LossModulus></DMA>\n    \
               <DMA><Frequency unit=\"Hz\">2</Frequency><StorageModulus unit=\"Pa\">91</StorageModulus></DMA>\n";
    let v = preview(rheoml_doc(&[("RVM", &flow), ("DMA", osc)]).as_bytes());
    assert_eq!(
        (v["format"].clone(), v["encoding"].clone()),
        (json!("rheoml"), json!("utf8-bom")),
        "{v}"
    );
    assert_eq!(
        names(&v),
        [json!("RVM, segment 1"), json!("DMA, segment 2")]
    );
    assert_eq!(
        columns(&v, 0),
        cols(&[
            ("Time", Some("s")),
            ("ShearRate", Some("1/s")),
            ("ShearStress", Some("Pa")),
            ("Viscosity", Some("Pa.s")),
        ])
    );
    assert_eq!(
        columns(&v, 1),
        cols(&[
            ("Frequency", Some("Hz")),
            ("StorageModulus", Some("Pa")),
            ("LossModulus", Some("Pa")),
        ])
    );
    let b = &v["blocks"];
    assert_eq!(
        (b[0]["line"].clone(), b[0]["rows"].clone()),
        (json!(7), json!(3))
    );
    assert_eq!(b[0]["first_rows"][2]["line"], 10);
    assert_eq!(b[0]["first_rows"][2]["values"], json!([1.5, 0.5, 2.5, 2.0]));
    // A point without a field: an empty cell.
    assert_eq!(b[1]["first_rows"][1]["values"], json!([2.0, 91.0, null]));
    let channels: Vec<Value> = b[0]["columns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["role"].clone())
        .collect();
    assert_eq!(channels.len(), 4);
    assert!(
        b[0]["meta"].to_string().contains("Source/RawDataFile"),
        "{}",
        b[0]["meta"]
    );
    let w0 = b[0]["conversion"].as_str().unwrap();
    assert!(
        w0.starts_with("block 1 'RVM, segment 1': a constant shear rate of 0.5 1/s over 3 rows"),
        "{w0}"
    );
}

#[test]
fn trios_lims_steps_with_variables_units_and_data_point_rows() {
    let mut t = String::from(
        "[Version]\nTA Instruments LIMS export format version\t0\n[Header]\nDocument ID\txxx\n\
         Run date\tMM/DD/YYYY\n[Geometry: Standard]\nDiameter\t0.0 mm\n\
         [Procedure: Steps]\nStep 1\tConditioning-Sample : Temperature 150 °C Soak Time 180.0 s\n\
         Step 2\tOscillation-Temperature Sweep : Start temperature 150 °C\n\
         [Analysis]\nAnalysis name\tWLF\nC1\t8.86\n",
    );
    for (k, temp) in [150.0, 140.0].iter().enumerate() {
        t.push_str(&format!(
            "[Step]\nStep name\tFrequency sweep ({temp:.1} °C)\nNumber of points\t2\n\
             Variables\tRun time\tTemperature\tAngular frequency\tOscillation displacement (cmd)\t\
             Raw phase (torque)\tOscillation torque\tStatus bits\tTorque transducer\tStorage modulus\n\
             Units\ts\t°C\trad/s\trad\t°\tg.cm\t\t\tPa\n"
        ));
        for p in 0..2 {
            t.push_str(&format!(
                "Data point\t{}\t{temp}\t{}\t1.2e-4\t45.5\t0.33\t0xB4453\tFRT\t{}\n",
                100 * k + p,
                0.628 * (p + 1) as f64,
                1000 + p
            ));
        }
    }
    let v = preview(t.as_bytes());
    assert_eq!(
        names(&v),
        [
            json!("Frequency sweep (150.0 °C)"),
            json!("Frequency sweep (140.0 °C)")
        ],
        "{v}"
    );
    let c = columns(&v, 1);
    assert_eq!(c[0], ("Variables".into(), Value::Null));
    assert_eq!(
        c[4],
        ("Oscillation displacement (cmd)".into(), json!("rad"))
    );
    assert_eq!(c[5], ("Raw phase (torque)".into(), json!("°")));
    assert_eq!(c[6], ("Oscillation torque".into(), json!("g.cm")));
    assert_eq!(c[7], ("Status bits".into(), Value::Null));
    let b = &v["blocks"][1];
    assert_eq!(b["columns"][0]["role"], "label");
    assert_eq!(b["rows"], 2);
    assert_eq!(
        b["first_rows"][1]["values"],
        json!([
            null, 101.0, 140.0, 1.256, 1.2e-4, 45.5, 0.33, null, null, 1001.0
        ])
    );
    assert!(
        b["conversion"]
            .as_str()
            .unwrap()
            .contains("an oscillatory test"),
        "{b}"
    );
    let meta = v["blocks"][0]["meta"].to_string();
    assert!(
        meta.contains("Analysis name") && meta.contains("WLF"),
        "{meta}"
    );
}

#[test]
fn malvern_rspace_action_names_mark_the_steps() {
    let mut t = String::from(
        "Action Name;Time (sequence)(s);Time (action)(s);Shear stress(Pa);Shear rate(s-¹);\
         Shear modulus (elastic component)(Pa);Torque(N m);Temperature(°C)\n",
    );
    for k in 0..3 {
        t.push_str(&format!(
            "Pre Shear Initial;{},3;{k},000;53,{k}1;50,00;;2,24E-003;20,93\n",
            112 + k
        ));
    }
    for (k, rate) in ["1,000E-003", "1,000E+000", "1,000E+003"]
        .iter()
        .enumerate()
    {
        t.push_str(&format!(
            "Flow Curve Up;{},0;{k},000;4,433E+003;{rate};;1,9E-001;20,95\n",
            200 + k
        ));
    }
    t.push_str("Oscillation Single Frequency (1);300,0;0,000;;;1,5E+002;;21,00\n");
    t.push_str("Oscillation Single Frequency (1);300,1;0,100;1,2;;1,6E+002;;21,00\n");
    let v = preview(t.as_bytes());
    assert_eq!(v["delimiter"], ";");
    assert_eq!(v["decimal"], "comma");
    assert_eq!(
        names(&v),
        [
            json!("Pre Shear Initial"),
            json!("Flow Curve Up"),
            json!("Oscillation Single Frequency (1)")
        ]
    );
    assert_eq!(
        columns(&v, 1),
        cols(&[
            ("Action Name", None),
            ("Time (sequence)", Some("s")),
            ("Time (action)", Some("s")),
            ("Shear stress", Some("Pa")),
            ("Shear rate", Some("s-¹")),
            ("Shear modulus (elastic component)", Some("Pa")),
            ("Torque", Some("N m")),
            ("Temperature", Some("°C")),
        ])
    );
    let rows: Vec<Value> = v["blocks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| json!([b["line"], b["rows"]]))
        .collect();
    assert_eq!(rows, [json!([1, 3]), json!([5, 3]), json!([8, 2])]);
    let flow = &v["blocks"][1];
    assert_eq!(
        flow["first_rows"][2]["values"],
        json!([null, 202.0, 2.0, 4433.0, 1000.0, null, 0.19, 20.95])
    );
    let words = flow["conversion"].as_str().unwrap();
    assert!(
        words.contains("the shear rate varies from 0.001 to 1000 s-¹: a flow curve"),
        "{words}"
    );
}

#[test]
fn rheowin_free_text_seg_pt_trailing_separators_and_an_unescaped_quote() {
    // 8-bit, tab-separated, a trailing separator on every line, `name in unit` cells, blank
    // cells as one space, a lone `"` in a header cell.
    let text = "HAAKE RheoWin 4.91.0010\t\n\
                Job: reversal test\t\n\
                Sample: suspension 45 %\t\n\
                \t\n\
                seg|pt\tt in s\t\u{3C4} in Pa\t\u{3B3}\u{307} in 1/s\t\u{3B7} in Pas\tT in \u{B0}C\tRemark \"comment\t\n\
                1|1\t0,50\t1,20\t0,500\t2,40\t25,0\t \t\n\
                1|2\t1,00\t1,21\t0,500\t2,42\t25,0\t \t\n\
                2|1\t1,50\t-1,19\t-0,500\t2,38\t25,0\tok\t\n\
                2|2\t2,00\t-1,18\t-0,500\t2,36\t25,0\t \t\n";
    let v = preview(text.as_bytes());
    assert_eq!(names(&v), [json!("segment 1"), json!("segment 2")], "{v}");
    let c = columns(&v, 0);
    assert_eq!(c[1], ("t".into(), json!("s")));
    assert_eq!(c[4], ("η".into(), json!("Pas")));
    assert_eq!(c[5], ("T".into(), json!("°C")));
    assert_eq!(c[6], ("Remark \"comment".into(), Value::Null));
    assert_eq!(c.len(), 8, "the trailing separator's empty column: {c:?}");
    assert_eq!(
        v["blocks"][1]["first_rows"][0]["values"],
        json!([null, 1.5, -1.19, -0.5, 2.38, 25.0, null, null])
    );
    assert_eq!(v["blocks"][1]["line"], 8);
}

/// A CETR UMT tribometer log: preamble, one `key = value` block per step, the names, the
/// units, a blank line, the data; forces in grams-force.
fn cetr(rows: &[[f64; 3]]) -> String {
    let mut t = String::from(
        "Created by CETR Data Viewer ver.2.19.106 05/12/22 14:43:46\r\n\
         Total number of runs - 1\r\nTotal number of steps = 1\r\n\
         C:\\Documents and Settings\\user\\wear.tst\r\n\r\nRun # 1\r\n\
         Step No. 1\r\n\r\nStep Type Code: 0\r\nRadius       = 3.9493\r\n\
         Data Count   = 110\r\nStarted at: 12:21:58.029 12 May 2022\r\n\r\n\
         Fx,Fz,Y,T,COF\r\ng,g,mm,sec,\r\n\r\n",
    );
    for r in rows {
        t.push_str(&format!("{},{},-0.69,{},0.038\r\n", r[1], r[2], r[0]));
    }
    t.push_str("\r\n\r\n");
    t
}

#[test]
fn a_raw_force_log_in_grams_force_is_read_and_converted() {
    // η = F / (S · rate): 100 gf = 0.980665 N on 1e-3 m² at 0.5/s is 1961.33 Pa·s.
    let mut rows = Vec::new();
    for k in 0..20 {
        rows.push([-2.0 + 0.1 * k as f64, 100.0, 0.0]);
    }
    for k in 0..10 {
        rows.push([0.1 * k as f64, 50.0, -20.0]);
    }
    let text = cetr(&rows);
    let v = preview(text.as_bytes());
    assert_eq!(names(&v), [json!("Step No. 1")], "{v}");
    assert_eq!(
        columns(&v, 0),
        cols(&[
            ("Fx", Some("g")),
            ("Fz", Some("g")),
            ("Y", Some("mm")),
            ("T", Some("sec")),
            ("COF", None),
        ])
    );
    assert!(v["blocks"][0]["meta"].to_string().contains("3.9493"));
    let opts = Options {
        force_axes: Some(shearlab::experiment::columns::ForceAxes::Flow),
        ..Options::default()
    };
    let p = ingest::preview(&setup(), None, text.as_bytes(), &opts);
    assert!(p.accepted, "{:?}", p.problems);
    let a = &p.angles[0];
    let want = 100.0 * 9.806_65e-3 / (AREA * RATE);
    assert!(
        (a.eta12_ss_pa_s - want).abs() < 1e-9 * want,
        "{}",
        a.eta12_ss_pa_s
    );
    let c = ingest::ingest(&setup(), None, text.as_bytes(), &opts).unwrap();
    let pts = c.angles[0].points.to_points(0);
    assert!((pts[0].eta32 * ETA0 - (-20.0 * 9.806_65e-3 / (AREA * RATE))).abs() < 1e-9);
}

#[test]
fn the_conversion_reads_its_blocks_and_names_the_others() {
    // A TRIOS-style file: a flow sweep, then the preshear and the rotation of the cross
    // rheometer as two steps.
    let mut t = String::from("[step]\nFlow sweep - 1\nStress\tShear rate\tTime\nPa\t1/s\ts\n");
    for (k, r) in [0.1, 1.0, 10.0].iter().enumerate() {
        t.push_str(&format!("{}\t{r}\t{k}\n", 2.0 * r));
    }
    // F = η·S·rate: 1 mN is η = 2 Pa·s = η0.
    t.push_str("\n[step]\nPreshear - 2\nTime\tF_parallel\tF_perp\ns\tmN\tmN\n");
    for k in 0..20 {
        t.push_str(&format!("{}\t1\t0\n", k as f64 * 0.5));
    }
    t.push_str("\n[step]\nRotation - 3\nTime\tF_parallel\tF_perp\ns\tmN\tmN\n");
    for k in 0..10 {
        t.push_str(&format!("{}\t0.5\t0.25\n", k as f64 * 0.5));
    }
    let v = preview(t.as_bytes());
    assert_eq!(v["accepted"], true, "{v}");
    assert_eq!(v["angles"][0]["blocks"], json!([2, 3]));
    assert!((v["angles"][0]["eta12_ss"].as_f64().unwrap() - 1.0).abs() < 1e-12);
    let used: Vec<Value> = v["blocks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["used"].clone())
        .collect();
    assert_eq!(used, [json!(false), json!(true), json!(true)]);
    let choices = v["choices"].to_string();
    assert!(
        choices.contains("block 1 'Flow sweep - 1': the shear rate varies from 0.1 to 10 1/s")
            && choices.contains("block 2 (lines 13–32) is the preshear and block 3 (lines 38–47)"),
        "{choices}"
    );
}

#[test]
fn files_with_no_data_say_what_they_are() {
    let xml = "\u{FEFF}<?xml version=\"1.0\" encoding=\"utf-8\"?>\n\
               <Export Version=\"1.24.0.0\" GateVersion=\"1.21.0.0\">\n\
               <Object Type=\"Rheo.Repository.Project.TableWindow\">\n\
               <Property Name=\"TableWindowShowUnit\">true</Property>\n</Object>\n</Export>\n";
    let v = preview(xml.as_bytes());
    assert_eq!(v["encoding"], "utf8-bom");
    let m = v["problems"][0]["message"].as_str().unwrap();
    assert!(
        m.contains("RheoCompass XML export of a table window's layout")
            && m.contains("no measured values"),
        "{v}"
    );
    assert_eq!(v["problems"][0]["line"], 1);
    // RheoML whose segment holds no point, and XML of another kind.
    let v = preview(rheoml_doc(&[("RVM", "")]).as_bytes());
    let p = &v["problems"][0];
    assert_eq!(
        (p["kind"].clone(), p["line"].clone()),
        (json!("empty"), json!(2)),
        "{v}"
    );
    assert!(
        p["message"].as_str().unwrap().contains(
            "a RheoML document with 1 ExperimentalData element(s) without a measured point"
        ),
        "{v}"
    );
    let v = preview(b"<?xml version=\"1.0\"?>\n<svg width=\"10\"></svg>\n");
    assert!(
        v["problems"][0]["message"]
            .as_str()
            .unwrap()
            .contains("an XML document that is not RheoML"),
        "{v}"
    );
    let v = preview(b"<RheoML_Dataset>\n<ExperimentalData>\n</RheoML_Dataset>\n");
    assert_eq!(
        (
            v["problems"][0]["kind"].clone(),
            v["problems"][0]["line"].clone()
        ),
        (json!("syntax"), json!(3)),
        "{v}"
    );
    let empty = "Project:\tP\r\n\r\nTest:\tT\r\n\r\nResult:\tR\r\n\r\n";
    let v = preview(&utf16be(empty));
    assert_eq!(v["encoding"], "utf16-be");
    let p = &v["problems"][0];
    assert_eq!(p["kind"], "empty");
    assert!(
        p["message"]
            .as_str()
            .unwrap()
            .contains("RheoCompass export (7 lines"),
        "{v}"
    );
}

#[test]
fn utf16_without_a_mark_reads_with_the_uploads_encoding() {
    let text = "time\tF_parallel\tF_perp\ns\tN\tN\n0\t1\t0\n1\t1\t0\n";
    let bytes = utf16le(text)[2..].to_vec();
    let v = preview(&bytes);
    assert_eq!(v["problems"][0]["kind"], "encoding");
    let v = preview_with(
        &bytes,
        &Options {
            encoding: Some(Encoding::Utf16Le),
            ..Options::default()
        },
    );
    assert_eq!(v["encoding"], "utf16-le");
    assert_eq!(v["blocks"][0]["rows"], 2, "{v}");
    assert!(
        v["choices"]
            .to_string()
            .contains("the upload's encoding parameter")
    );
}

/// The preview carries the file's channels against time for a plot before storing: in SI
/// (mN read as N), every row of a short file, a long file thinned evenly to at most
/// `PREVIEW_SERIES_ROWS` rows with its last row kept, each value the file's own.
#[test]
fn the_preview_carries_the_channels_against_time_in_si_units() {
    let row = |k: i64| {
        let t = k as f64 / 100.0;
        (t, 1000.0 + (k % 7) as f64, if t < 0.0 { 0.0 } else { 50.0 })
    };
    let file = |n: i64| {
        let mut text = String::from("time,F_parallel,F_perp\ns,mN,mN\n");
        for k in -n..=n {
            let (t, a, b) = row(k);
            text.push_str(&format!("{t:.2},{a},{b}\n"));
        }
        text
    };
    let v = preview(file(200).as_bytes());
    let s = &v["series"];
    assert_eq!(s["rows"], 401, "{s}");
    assert_eq!(s["every"], 1);
    let chans: Vec<&str> = s["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["channel"].as_str().unwrap())
        .collect();
    assert_eq!(chans, ["F_parallel", "F_perp"]);
    assert_eq!(s["channels"][0]["unit"], "N");
    for (k, t) in s["time_s"].as_array().unwrap().iter().enumerate() {
        let (tt, a, b) = row(k as i64 - 200);
        assert!((t.as_f64().unwrap() - tt).abs() < 1e-12);
        assert!((s["channels"][0]["values"][k].as_f64().unwrap() - a / 1000.0).abs() < 1e-12);
        assert!((s["channels"][1]["values"][k].as_f64().unwrap() - b / 1000.0).abs() < 1e-12);
    }
    // 5001 rows: every third, the last one kept.
    let v = preview(file(2500).as_bytes());
    let s = &v["series"];
    assert_eq!(
        (s["rows"].as_u64(), s["every"].as_u64()),
        (Some(5001), Some(3))
    );
    let time = s["time_s"].as_array().unwrap();
    assert!(time.len() <= ingest::PREVIEW_SERIES_ROWS, "{}", time.len());
    assert_eq!(time[1].as_f64(), Some(-24.97));
    assert_eq!(time.last().unwrap().as_f64(), Some(25.0));
    // No time channel: no series, and no error for it.
    let v = preview(b"F_parallel,F_perp\nN,N\n1,0\n1,0\n");
    assert!(v["series"].is_null(), "{}", v["series"]);
}

#[test]
fn a_cross_rheometer_file_in_trios_layout_reads_the_step_clock_not_the_coarse_total_time() {
    // TRIOS writes its total time to 0.1 s on rows 10 ms apart: as the time it would not
    // increase. The step clock restarts at each step and resolves them.
    let mut t = String::from("Filename\tcross.tri\n\n");
    let mut total = 100.0;
    for (k, (rows, fpar, fperp)) in [(40, 1e-3, 0.0), (20, 0.8e-3, 0.1e-3)].iter().enumerate() {
        t.push_str(&format!(
            "[step]\nPeak hold - {}\nTime\tStep time\tF_parallel\tF_perp\ns\ts\tN\tN\n",
            k + 1
        ));
        for i in 0..*rows {
            let step = 0.01 * i as f64;
            total += 0.01;
            t.push_str(&format!("{total:.1}\t{step:.2}\t{fpar}\t{fperp}\n"));
        }
        t.push('\n');
    }
    let c = ingest::ingest(&setup(), None, t.as_bytes(), &Options::default())
        .unwrap_or_else(|e| panic!("{e:?}"));
    let a = &c.angles[0];
    assert_eq!(a.meta.rotation_at_s, 0.0, "the step clock restarts");
    assert_eq!(a.meta.preshear_rows, 40);
    // η12_SS = F / (S · rate) = 1e-3 / (1e-3 · 0.5) = 2 Pa·s; strain = rate · step time.
    assert!((a.meta.eta12_ss_pa_s - 2.0).abs() < 1e-12);
    for (i, s) in a.points.strain.iter().enumerate() {
        assert!((s - RATE * 0.01 * i as f64).abs() < 1e-12, "{i}: {s}");
    }
    let choices = c.provenance["choices"].to_string();
    assert!(
        choices.contains(r#"time is column 2 \"Step time\""#),
        "{choices}"
    );
}

/// The inverse of a matrix by Gauss–Jordan elimination with partial pivoting (the test's
/// own: the reader only multiplies by the calibration).
fn inverse(m: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let n = m.len();
    let mut a: Vec<Vec<f64>> = m
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let mut row = r.clone();
            row.extend((0..n).map(|j| f64::from(u8::from(i == j))));
            row
        })
        .collect();
    for c in 0..n {
        let p = (c..n)
            .max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))
            .unwrap();
        a.swap(c, p);
        let d = a[c][c];
        a[c].iter_mut().for_each(|x| *x /= d);
        for i in 0..n {
            if i != c {
                let f = a[i][c];
                let pivot = a[c].clone();
                a[i].iter_mut().zip(&pivot).for_each(|(x, y)| *x -= f * y);
            }
        }
    }
    a.into_iter().map(|r| r[n..].to_vec()).collect()
}

/// A six-axis sensor's calibration: N/V and N·m/V with cross-talk, as such sensors ship.
fn calibration() -> Vec<Vec<f64>> {
    (0..6)
        .map(|i| {
            (0..6)
                .map(|j| {
                    let base = if i < 3 { 20.0 } else { 0.5 };
                    if i == j {
                        base
                    } else {
                        base * 0.02 * (i as f64 - j as f64 + 0.5)
                    }
                })
                .collect()
        })
        .collect()
}

/// An MCC DAQami-style export: a preamble, then sample number, time and CH0…CH5, the
/// voltages made from `loads` (Fx, Fy, Fz in N, Tx, Ty, Tz in N·m per row) through the
/// inverse calibration, the amplifier's gain and the offsets.
fn daq_file(loads: &[(f64, [f64; 6])], gain: f64, offsets: [f64; 6]) -> String {
    let inv = inverse(&calibration());
    let mut t = String::from(
        "DAQami export\nDevice: USB-1608G (01A2B3C4)\nStart time: 12/25/2026 8:00:00 AM\n\
         Sample rate: 100 Hz\n\nSample,Time (s),CH0,CH1,CH2,CH3,CH4,CH5\n",
    );
    for (n, (time, f)) in loads.iter().enumerate() {
        let v: Vec<String> = (0..6)
            .map(|i| {
                let x = gain * (0..6).map(|j| inv[i][j] * f[j]).sum::<f64>() + offsets[i];
                format!("{x:.12e}")
            })
            .collect();
        t.push_str(&format!("{n},{time:.2},{}\n", v.join(",")));
    }
    t
}

#[test]
fn raw_voltages_of_a_six_axis_sensor_become_the_forces_that_made_them() {
    use shearlab::experiment::columns::InstrumentProfile;
    use shearlab::experiment::daq::{Sensor, Zero};
    // The stage x axis is the sensor's +Fy, the stage z its −Fx; a normal force and torques
    // load the other axes, which the calibration's cross-talk couples in.
    let offsets = [0.012, -0.034, 0.05, 0.001, -0.002, 0.0007];
    let (fpar_pre, fpar, fperp) = (1e-3, 0.8e-3, 0.2e-3);
    let mut loads = Vec::new();
    for k in 0..100 {
        loads.push((0.01 * k as f64, [0.0; 6]));
    }
    for k in 0..2000 {
        // The preshear along e1 = stage x, to t = 21 s.
        loads.push((
            1.0 + 0.01 * k as f64,
            [0.0, fpar_pre, 0.5, 0.01, -0.02, 0.001],
        ));
    }
    for k in 0..200 {
        // θ = 90: e1' = −z, e3' = x; stage (x, z) = (F⊥, −F∥), sensor Fy = x, Fx = −z.
        loads.push((
            21.0 + 0.01 * k as f64,
            [fpar, fperp, 0.5, 0.01, -0.02, 0.001],
        ));
    }
    let gain = 100.0;
    let text = daq_file(&loads, gain, offsets);
    let mut setup = setup();
    setup.strain = 2.0;
    let sensor = |zero: Zero| InstrumentProfile {
        name: Some("cross rheometer, six-axis sensor on a USB-1608G".into()),
        columns: Default::default(),
        force_axes: None,
        sensor: Some(Sensor {
            voltage_columns: (0..6).map(|k| format!("CH{k}")).collect(),
            calibration: Some(calibration()),
            channels: None,
            amplifier_gain: gain,
            excitation_v: None,
            sample_rate_hz: None,
            zero,
            stage_x: "Fy".into(),
            stage_z: "-Fx".into(),
        }),
    };
    let opts = Options {
        rotation_at_s: Some(21.0),
        ..Options::default()
    };
    let to_eta = 1.0 / (AREA * RATE * ETA0);
    for (what, zero) in [
        ("zero from the rows before 1 s", Zero::BeforeS(1.0)),
        ("zero given in volts", Zero::Volts(offsets.to_vec())),
    ] {
        let profile = sensor(zero);
        assert!(profile.problems().is_empty(), "{:?}", profile.problems());
        let c = ingest::ingest(&setup, Some(&profile), text.as_bytes(), &opts)
            .unwrap_or_else(|e| panic!("{what}: {e:?}"));
        let a = &c.angles[0];
        let zero_rows = if what.contains("before") { 0 } else { 100 };
        assert_eq!(a.meta.preshear_rows, 2000 + zero_rows, "{what}");
        if zero_rows == 0 {
            assert!(
                (a.meta.eta12_ss_pa_s - fpar_pre / (AREA * RATE)).abs() < 1e-9,
                "{what}"
            );
        }
        assert_eq!(a.points.len(), 200);
        for (e12, e32) in a.points.eta12.iter().zip(&a.points.eta32) {
            assert!((e12 - fpar * to_eta).abs() < 1e-9 * to_eta, "{what}: {e12}");
            assert!(
                (e32 - fperp * to_eta).abs() < 1e-9 * to_eta,
                "{what}: {e32}"
            );
        }
        let choices = c.provenance["choices"].to_string();
        assert!(
            choices.contains("forces from the voltages of a six-axis sensor"),
            "{choices}"
        );
    }
    // Bad input: a voltage that is not a number, a voltage column the file lacks.
    let profile = sensor(Zero::BeforeS(1.0));
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut cells: Vec<String> = lines[150].split(',').map(String::from).collect();
    cells[4] = "overrange".into();
    lines[150] = cells.join(",");
    let bad = lines.join("\n");
    let r = ingest::ingest(&setup, Some(&profile), bad.as_bytes(), &opts).expect_err("refused");
    let e = &r.errors[0];
    assert_eq!((e.line, e.column), (Some(151), Some(5)), "{e}");
    assert_eq!(e.field.as_deref(), Some("CH2"), "{e}");
    let short = text.replace(",CH5\n", ",CH6\n");
    let r = ingest::ingest(&setup, Some(&profile), short.as_bytes(), &opts).expect_err("refused");
    assert_eq!(r.errors[0].field.as_deref(), Some("CH5"), "{}", r.errors[0]);
    assert!(r.errors[0].to_string().contains("voltage_columns[5]"));
}

/// A DAQ export without a time column (`Sample,CH0,…,CH5`) of a sensor calibrated channel
/// by channel through a bridge: each voltage is (F_k − offset_k) / gain_k mV/V of the
/// excitation, amplified, plus the bridge's own offset in volts.
fn daq_bridge_file(
    loads: &[[f64; 6]],
    gains: &[(f64, f64); 6],
    amp: f64,
    excitation: f64,
    bridge: [f64; 6],
    preamble_rate: bool,
) -> String {
    let mut t = String::from("TracerDAQ export\nDevice: USB-2408\n");
    if preamble_rate {
        t.push_str("Sample rate: 100 Hz\n");
    }
    t.push_str("\nSample,CH0,CH1,CH2,CH3,CH4,CH5\n");
    for (n, f) in loads.iter().enumerate() {
        let v: Vec<String> = (0..6)
            .map(|k| {
                let mv_per_v = (f[k] - gains[k].1) / gains[k].0;
                format!("{:.12e}", mv_per_v * amp * excitation / 1000.0 + bridge[k])
            })
            .collect();
        t.push_str(&format!("{n},{}\n", v.join(",")));
    }
    t
}

#[test]
fn a_gain_and_offset_per_channel_a_bridge_excitation_and_the_time_from_the_sample_rate() {
    use shearlab::experiment::columns::InstrumentProfile;
    use shearlab::experiment::daq::{ChannelGain, Sensor, Zero};
    // N per mV/V and N (N·m for the torques) per channel, as load cells are calibrated.
    let gains = [
        (2.5, 0.01),
        (2.0, -0.02),
        (10.0, 0.5),
        (0.1, 0.0),
        (0.1, 0.001),
        (0.05, 0.0),
    ];
    let bridge = [0.003, -0.001, 0.002, 0.0, 0.0005, -0.0002];
    let (amp, excitation) = (200.0, 10.0);
    let (fpar_pre, fpar, fperp) = (1e-3, 0.8e-3, 0.2e-3);
    // 100 samples a second: sample n is at n / 100 s. The preshear to 21 s, then θ = 90.
    let loads: Vec<[f64; 6]> = (0..2300)
        .map(|n| {
            if n < 2100 {
                [0.0, fpar_pre, 0.5, 0.01, -0.02, 0.001]
            } else {
                [fpar, fperp, 0.5, 0.01, -0.02, 0.001]
            }
        })
        .collect();
    let profile = |rate: Option<f64>| InstrumentProfile {
        name: Some("cross rheometer, load cells on a bridge amplifier".into()),
        columns: Default::default(),
        force_axes: None,
        sensor: Some(Sensor {
            voltage_columns: (0..6).map(|k| format!("CH{k}")).collect(),
            calibration: None,
            channels: Some(
                gains
                    .iter()
                    .map(|&(gain, offset)| ChannelGain { gain, offset })
                    .collect(),
            ),
            amplifier_gain: amp,
            excitation_v: Some(excitation),
            sample_rate_hz: rate,
            zero: Zero::Volts(bridge.to_vec()),
            stage_x: "Fy".into(),
            stage_z: "-Fx".into(),
        }),
    };
    let mut setup = setup();
    setup.strain = 1.0;
    let opts = Options {
        rotation_at_s: Some(21.0),
        ..Options::default()
    };
    let to_eta = 1.0 / (AREA * RATE * ETA0);
    for (what, preamble, rate) in [
        ("the preamble's rate", true, None),
        ("the profile's rate", false, Some(100.0)),
    ] {
        let p = profile(rate);
        assert!(p.problems().is_empty(), "{:?}", p.problems());
        let text = daq_bridge_file(&loads, &gains, amp, excitation, bridge, preamble);
        let c = ingest::ingest(&setup, Some(&p), text.as_bytes(), &opts)
            .unwrap_or_else(|e| panic!("{what}: {e:?}"));
        let a = &c.angles[0];
        // Rows before t = 21 s, i.e. samples 0…2099, are the preshear: the clock is right.
        assert_eq!(a.meta.preshear_rows, 2100, "{what}");
        assert!(
            (a.meta.eta12_ss_pa_s - fpar_pre / (AREA * RATE)).abs() < 1e-9,
            "{what}: {}",
            a.meta.eta12_ss_pa_s
        );
        assert_eq!(a.points.len(), 200, "{what}");
        for (e12, e32) in a.points.eta12.iter().zip(&a.points.eta32) {
            assert!((e12 - fpar * to_eta).abs() < 1e-9 * to_eta, "{what}: {e12}");
            assert!(
                (e32 - fperp * to_eta).abs() < 1e-9 * to_eta,
                "{what}: {e32}"
            );
        }
        let choices = c.provenance["choices"].to_string();
        assert!(
            choices.contains("time from the sample number")
                && choices.contains("the bridge's excitation 10 V")
                && choices.contains("gains per channel"),
            "{what}: {choices}"
        );
    }
    // No rate anywhere: refused, naming what would give it.
    let text = daq_bridge_file(&loads, &gains, amp, excitation, bridge, false);
    let r = ingest::ingest(&setup, Some(&profile(None)), text.as_bytes(), &opts)
        .expect_err("no sample rate");
    assert_eq!(
        r.errors[0].field.as_deref(),
        Some("sample_rate_hz"),
        "{}",
        r.errors[0]
    );
    assert_eq!(r.errors[0].line, Some(4));
}
