//! The job spec's schema against the server (issue 32 §1): every bound the served document
//! states (ranges, lengths, counts, the free-text pattern) is probed through
//! `POST /api/v1/estimate`, starting from the document's own examples. A value at the bound
//! is not refused for its range, one just past it is refused naming the field; and every
//! bounded schema of the GW, DEM and experiment kinds is probed. The schema is read from the
//! server, the answers are the validation's: a second list of limits on either side fails.

mod common;

use std::collections::BTreeSet;

use common::Server;
use serde_json::{Value, json};

/// One step of a path into a body.
#[derive(Clone, Debug)]
enum Step {
    Key(String),
    Index(usize),
}

/// The path as the server names fields: `protocol.theta_deg[0]`.
fn field(path: &[Step]) -> String {
    let mut out = String::new();
    for step in path {
        match step {
            Step::Key(k) if out.is_empty() => out.push_str(k),
            Step::Key(k) => {
                out.push('.');
                out.push_str(k);
            }
            Step::Index(i) => out.push_str(&format!("[{i}]")),
        }
    }
    out
}

fn at_mut<'a>(body: &'a mut Value, path: &[Step]) -> &'a mut Value {
    path.iter().fold(body, |v, step| match step {
        Step::Key(k) => &mut v[k.as_str()],
        Step::Index(i) => &mut v[*i],
    })
}

fn deref<'a>(doc: &'a Value, ptr: &str) -> (&'a Value, String) {
    let node = doc.pointer(ptr).unwrap_or_else(|| panic!("{ptr}"));
    match node.get("$ref").and_then(Value::as_str) {
        Some(r) => deref(doc, r.trim_start_matches('#')),
        None => (node, ptr.to_string()),
    }
}

fn type_of(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "boolean",
        Value::Number(n) if n.is_i64() || n.is_u64() => "integer",
        Value::Number(_) => "number",
        Value::String(_) => "string",
        Value::Array(_) => "array",
        Value::Object(_) => "object",
    }
}

fn has_type(schema: &Value, t: &str) -> bool {
    let types: Vec<&str> = match schema.get("type") {
        Some(Value::String(s)) => vec![s.as_str()],
        Some(Value::Array(a)) => a.iter().filter_map(Value::as_str).collect(),
        _ if schema.get("properties").is_some() => vec!["object"],
        _ => return false,
    };
    types.contains(&t) || (t == "integer" && types.contains(&"number"))
}

/// The schemas (JSON pointers, references followed) a value is checked against at `ptr`:
/// the alternatives of a `oneOf` whose type the value has.
fn schemas_for(doc: &Value, ptr: &str, value: &Value, out: &mut Vec<String>) {
    let (node, ptr) = deref(doc, ptr);
    if let Some(Value::Array(alternatives)) = node.get("oneOf") {
        for i in 0..alternatives.len() {
            schemas_for(doc, &format!("{ptr}/oneOf/{i}"), value, out);
        }
        return;
    }
    let t = type_of(value);
    if has_type(node, t) {
        if t == "object"
            && let Some(props) = node.get("properties")
            && !value
                .as_object()
                .unwrap()
                .keys()
                .all(|k| props.get(k).is_some())
        {
            return;
        }
        out.push(ptr);
    }
}

const BOUNDS: [&str; 8] = [
    "minimum",
    "maximum",
    "exclusiveMinimum",
    "exclusiveMaximum",
    "minLength",
    "maxLength",
    "minItems",
    "maxItems",
];

fn bounded(schema: &Value) -> bool {
    BOUNDS.iter().any(|b| schema.get(*b).is_some()) || schema.get("pattern").is_some()
}

/// Every bounded schema reachable from `ptr`.
fn reachable(doc: &Value, ptr: &str, seen: &mut BTreeSet<String>, out: &mut BTreeSet<String>) {
    let (node, ptr) = deref(doc, ptr);
    if !seen.insert(ptr.clone()) {
        return;
    }
    if bounded(node) {
        out.insert(ptr.clone());
    }
    for key in ["oneOf", "anyOf", "allOf"] {
        if let Some(Value::Array(a)) = node.get(key) {
            for i in 0..a.len() {
                reachable(doc, &format!("{ptr}/{key}/{i}"), seen, out);
            }
        }
    }
    if node.get("items").is_some() {
        reachable(doc, &format!("{ptr}/items"), seen, out);
    }
    if let Some(Value::Object(props)) = node.get("properties") {
        for k in props.keys() {
            reachable(doc, &format!("{ptr}/properties/{k}"), seen, out);
        }
    }
}

/// A probe: a body, the field changed, whether the value is past the bound, what bound.
struct Probe {
    body: Value,
    field: String,
    past: bool,
    what: String,
    /// What a refusal of the value for this bound says (the validation's words).
    words: String,
}

/// Every leaf of `value` at `path` (checked against `ptr`), with its probes.
fn probes(
    doc: &Value,
    base: &Value,
    ptr: &str,
    path: &[Step],
    covered: &mut BTreeSet<String>,
    out: &mut Vec<Probe>,
) {
    let value = path.iter().fold(base, |v, step| match step {
        Step::Key(k) => &v[k.as_str()],
        Step::Index(i) => &v[*i],
    });
    let mut schemas = Vec::new();
    schemas_for(doc, ptr, value, &mut schemas);
    for s in &schemas {
        let schema = doc.pointer(s).unwrap();
        let mut with = |v: Value, past: bool, what: String, words: &str| {
            let mut body = base.clone();
            *at_mut(&mut body, path) = v;
            out.push(Probe {
                body,
                field: field(path),
                past,
                what: format!("{} {what}", field(path)),
                words: words.to_string(),
            });
        };
        if bounded(schema) {
            covered.insert(s.clone());
        }
        let integer = has_type(schema, "integer") && !has_type(schema, "number");
        if value.is_number() {
            if let Some(lo) = schema["minimum"].as_f64() {
                let below = if integer { lo - 1.0 } else { lo.next_down() };
                with(
                    num(lo, integer),
                    false,
                    format!("= minimum {lo}"),
                    "is outside",
                );
                with(num(below, integer), true, format!("below minimum {lo}"), "");
            }
            if let Some(hi) = schema["maximum"].as_f64() {
                let above = if integer { hi + 1.0 } else { hi.next_up() };
                with(
                    num(hi, integer),
                    false,
                    format!("= maximum {hi}"),
                    "is outside",
                );
                with(num(above, integer), true, format!("above maximum {hi}"), "");
            }
            if let Some(lo) = schema["exclusiveMinimum"].as_f64() {
                with(
                    json!(lo.next_up()),
                    false,
                    format!("just above {lo}"),
                    "is outside",
                );
                with(json!(lo), true, format!("= exclusiveMinimum {lo}"), "");
            }
            if let Some(hi) = schema["exclusiveMaximum"].as_f64() {
                with(
                    json!(hi.next_down()),
                    false,
                    format!("just below {hi}"),
                    "is outside",
                );
                with(json!(hi), true, format!("= exclusiveMaximum {hi}"), "");
            }
        }
        if value.is_string() {
            if let Some(max) = schema["maxLength"].as_u64() {
                let max = max as usize;
                let words = format!("than {max} characters");
                with(
                    json!("a".repeat(max)),
                    false,
                    format!("{max} characters"),
                    &words,
                );
                with(
                    json!("a".repeat(max + 1)),
                    true,
                    format!("{} characters", max + 1),
                    "",
                );
            }
            if let Some(min) = schema["minLength"].as_u64().filter(|m| *m > 0) {
                with(
                    json!("a".repeat(min as usize)),
                    false,
                    format!("{min} characters"),
                    "is empty",
                );
                with(
                    json!("a".repeat(min as usize - 1)),
                    true,
                    "too short".into(),
                    "",
                );
            }
            if schema.get("pattern").is_some() {
                with(json!("a\u{7}b"), true, "a control character".into(), "");
            }
        }
        if let Some(list) = value.as_array() {
            if let Some(max) = schema["maxItems"].as_u64().map(|m| m as usize)
                && max <= 5000
            {
                let words = format!("more than {max}");
                with(
                    json!(items(doc, s, list, max)),
                    false,
                    format!("{max} items"),
                    &words,
                );
                with(
                    json!(items(doc, s, list, max + 1)),
                    true,
                    format!("{} items", max + 1),
                    "",
                );
            }
            if let Some(min) = schema["minItems"].as_u64().map(|m| m as usize) {
                with(
                    json!(items(doc, s, list, min)),
                    false,
                    format!("{min} items"),
                    "at least",
                );
                if min > 0 {
                    with(
                        json!(items(doc, s, list, min - 1)),
                        true,
                        format!("{} items", min - 1),
                        "",
                    );
                }
            }
        }
    }
    match value {
        Value::Object(map) => {
            for k in map.keys() {
                // The schema of a property: in whichever alternative has it.
                for s in &schemas {
                    if doc.pointer(&format!("{s}/properties/{k}")).is_some() {
                        let mut p = path.to_vec();
                        p.push(Step::Key(k.clone()));
                        probes(doc, base, &format!("{s}/properties/{k}"), &p, covered, out);
                    }
                }
            }
        }
        Value::Array(list) => {
            for i in 0..list.len() {
                for s in &schemas {
                    if doc.pointer(&format!("{s}/items")).is_some() {
                        let mut p = path.to_vec();
                        p.push(Step::Index(i));
                        probes(doc, base, &format!("{s}/items"), &p, covered, out);
                    }
                }
            }
        }
        _ => {}
    }
}

fn num(x: f64, integer: bool) -> Value {
    if integer { json!(x as i64) } else { json!(x) }
}

/// `n` distinct items for the array at `ptr`: numbers spread over the items' range,
/// numbered strings, or copies of the list's first item.
fn items(doc: &Value, ptr: &str, list: &[Value], n: usize) -> Vec<Value> {
    let (item, _) = deref(doc, &format!("{ptr}/items"));
    let first = list.first().cloned().unwrap_or(Value::Null);
    (0..n)
        .map(|i| match &first {
            Value::Number(_) => {
                let lo = item["minimum"].as_f64().unwrap_or(0.0);
                let hi = item["maximum"].as_f64().unwrap_or(lo + n as f64);
                let x = if n > 1 {
                    lo + (hi - lo) * i as f64 / (n - 1) as f64
                } else {
                    lo
                };
                // Four decimals keep a long list within the test server's body limit.
                json!((x * 1e4).round() / 1e4)
            }
            Value::String(_) => json!(format!("t{i}")),
            other => other.clone(),
        })
        .collect()
}

#[tokio::test]
async fn every_bound_of_the_job_schema_is_the_servers() {
    let s = Server::start(1).await;
    let doc: Value = s
        .http
        .get(s.url("/api/v1/openapi.json"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let examples = doc["paths"]["/api/v1/estimate"]["post"]["requestBody"]["content"]
        ["application/json"]["examples"]
        .as_object()
        .expect("the estimate's examples")
        .clone();
    let mapping = &doc["components"]["schemas"]["JobSpec"]["discriminator"]["mapping"];
    let mut covered = BTreeSet::new();
    let mut wanted = BTreeSet::new();
    let mut all = Vec::new();
    for (name, example) in &examples {
        let body = &example["value"];
        let kind = body["kind"].as_str().unwrap();
        if kind == "fit" {
            // A fit's target must exist; its own block is checked by tests/fit_service.rs.
            continue;
        }
        let root = mapping[kind].as_str().unwrap().trim_start_matches('#');
        reachable(&doc, root, &mut BTreeSet::new(), &mut wanted);
        // The example itself is accepted.
        let r = s
            .http
            .post(s.url("/api/v1/estimate"))
            .json(body)
            .send()
            .await
            .unwrap();
        assert_eq!(
            r.status(),
            200,
            "example {name}: {}",
            r.text().await.unwrap()
        );
        probes(&doc, body, root, &[], &mut covered, &mut all);
    }
    let mut accepted = 0;
    for probe in &all {
        let r = s
            .http
            .post(s.url("/api/v1/estimate"))
            .json(&probe.body)
            .send()
            .await
            .unwrap();
        let status = r.status().as_u16();
        let answer: Value = r.json().await.unwrap();
        let errors: Vec<(String, String)> = answer["errors"]
            .as_array()
            .map(|e| {
                e.iter()
                    .map(|f| {
                        (
                            f["field"].as_str().unwrap_or("").to_string(),
                            f["message"].as_str().unwrap_or("").to_string(),
                        )
                    })
                    .collect()
            })
            .unwrap_or_default();
        let on_field = |f: &str| {
            f == probe.field
                || f.strip_prefix(probe.field.as_str())
                    .is_some_and(|rest| rest.starts_with('.') || rest.starts_with('['))
        };
        if probe.past {
            assert!(
                (400..500).contains(&status) && errors.iter().any(|(f, _)| on_field(f)),
                "{}: the schema refuses it, the server answered {status} {answer}",
                probe.what
            );
        } else {
            // Not refused for its range (a rule between two fields may still refuse it:
            // φ at 1⁻ is not below gw.phi_j).
            let by_range = errors
                .iter()
                .any(|(f, m)| on_field(f) && (status == 400 || m.contains(&probe.words)));
            assert!(
                !by_range,
                "{}: the schema allows it, the server answered {status} {answer}",
                probe.what
            );
            accepted += usize::from(status == 200);
        }
    }
    let missed: Vec<&String> = wanted.difference(&covered).collect();
    assert!(
        missed.is_empty(),
        "bounded schemas no example reaches: {missed:#?}"
    );
    assert!(all.len() > 100, "{} probes", all.len());
    eprintln!(
        "{} probes of {} bounded schemas; {accepted} at a bound accepted outright",
        all.len(),
        covered.len()
    );
    s.stop().await;
}
