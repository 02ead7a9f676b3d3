//! The job spec's schema as strict as its validation: one schema per kind (`oneOf` with a
//! discriminator on `kind`, each with only the blocks its kind takes and the fields it
//! requires), and every range, length and count of the validation's table
//! ([`crate::job::limits`]) written into the schemas it applies to. The document is edited as
//! JSON after utoipa made it: the table is data, read here and by the validation, never a
//! second list of numbers.

use serde_json::{Map, Value, json};

use crate::job::Kind;
use crate::job::limits::{self, Measure, Range, Size};

/// The component holding a kind's schema.
pub fn variant_name(kind: Kind) -> String {
    let k = kind.as_str();
    format!("{}{}JobSpec", k[..1].to_uppercase(), &k[1..])
}

/// Split `JobSpec` into one schema per kind and write the table's limits in.
pub fn apply(doc: &mut Value) {
    let Some(spec) = doc.pointer("/components/schemas/JobSpec").cloned() else {
        return;
    };
    let mut refs = Vec::new();
    let mut mapping = Map::new();
    for kind in limits::ALL {
        let name = variant_name(*kind);
        let mut variant = spec.clone();
        restrict(&mut variant, *kind);
        doc["components"]["schemas"][&name] = variant;
        let at = format!("#/components/schemas/{name}");
        refs.push(json!({"$ref": at}));
        mapping.insert(kind.as_str().into(), Value::String(at));
    }
    doc["components"]["schemas"]["JobSpec"] = json!({
        "description": spec.get("description").cloned().unwrap_or(Value::Null),
        "oneOf": refs,
        "discriminator": {"propertyName": "kind", "mapping": mapping},
    });
    for range in limits::ranges() {
        for kind in range.kinds {
            let start = format!("/components/schemas/{}", variant_name(*kind));
            for at in targets(doc, &start, range.field, &|s| {
                is_type(s, "number") || is_type(s, "integer")
            }) {
                if let Some(schema) = doc.pointer_mut(&at) {
                    bound(schema, &range);
                }
            }
        }
    }
    for size in limits::sizes() {
        let wanted = match size.measure {
            Measure::Chars => "string",
            Measure::Items => "array",
        };
        for kind in limits::ALL {
            let start = format!("/components/schemas/{}", variant_name(*kind));
            for at in targets(doc, &start, size.field, &|s| is_type(s, wanted)) {
                if let Some(schema) = doc.pointer_mut(&at) {
                    measure(schema, &size);
                }
            }
        }
    }
}

/// A kind's copy of the spec's schema: its own `kind`, without the blocks it refuses, with
/// the fields it requires.
fn restrict(variant: &mut Value, kind: Kind) {
    let Some(object) = variant.as_object_mut() else {
        return;
    };
    object.insert("title".into(), json!(format!("A {} job", kind.as_str())));
    if let Some(Value::Object(properties)) = object.get_mut("properties") {
        for (block, kinds) in limits::BLOCKS {
            if !kinds.contains(&kind) {
                properties.remove(*block);
            }
        }
        properties.insert(
            "kind".into(),
            json!({"type": "string", "enum": [kind.as_str()]}),
        );
    }
    let mut required = vec![json!("kind")];
    required.extend(limits::required(kind).iter().map(|f| json!(f)));
    object.insert("required".into(), Value::Array(required));
}

/// Whether a schema's `type` is (or includes) `name`.
fn is_type(schema: &Value, name: &str) -> bool {
    match schema.get("type") {
        Some(Value::String(t)) => t == name,
        Some(Value::Array(ts)) => ts.iter().any(|t| t == name),
        _ => false,
    }
}

/// The JSON pointers of the schemas a dotted `field` path names from `start`: through
/// `$ref` (a reference to a schema without properties of its own is copied in place first,
/// so that `dem.kn` and `dem.kt` get their own bounds), `oneOf`/`anyOf`/`allOf`
/// alternatives and array items; those `wanted` accepts.
fn targets(
    doc: &mut Value,
    start: &str,
    field: &str,
    wanted: &dyn Fn(&Value) -> bool,
) -> Vec<String> {
    let path: Vec<&str> = field.split('.').collect();
    let mut out = Vec::new();
    walk(doc, start.to_string(), &path, wanted, &mut out, 0);
    out.sort();
    out.dedup();
    out
}

fn walk(
    doc: &mut Value,
    at: String,
    path: &[&str],
    wanted: &dyn Fn(&Value) -> bool,
    out: &mut Vec<String>,
    depth: usize,
) {
    if depth > 16 {
        return;
    }
    let Some(node) = doc.pointer(&at).cloned() else {
        return;
    };
    if let Some(target) = node.get("$ref").and_then(Value::as_str) {
        let target = target.trim_start_matches('#').to_string();
        let Some(referred) = doc.pointer(&target).cloned() else {
            return;
        };
        if referred.get("properties").is_none() {
            // A scalar's schema (a stiffness, a count, an angle list): copy it in place so
            // that the bounds of this field are not those of every field of its type.
            let mut copy = referred;
            if let (Some(copy), Some(node)) = (copy.as_object_mut(), node.as_object()) {
                for (k, v) in node.iter().filter(|(k, _)| *k != "$ref") {
                    copy.insert(k.clone(), v.clone());
                }
            }
            if let Some(slot) = doc.pointer_mut(&at) {
                *slot = copy;
            }
            walk(doc, at, path, wanted, out, depth + 1);
        } else {
            walk(doc, target, path, wanted, out, depth + 1);
        }
        return;
    }
    for key in ["oneOf", "anyOf", "allOf"] {
        if let Some(Value::Array(alternatives)) = node.get(key) {
            for i in 0..alternatives.len() {
                walk(doc, format!("{at}/{key}/{i}"), path, wanted, out, depth + 1);
            }
        }
    }
    match path.split_first() {
        None => {
            if wanted(&node) {
                out.push(at.clone());
            }
            // A list's items take the range of its values.
            if node.get("items").is_some() && !wanted(&node) {
                walk(doc, format!("{at}/items"), path, wanted, out, depth + 1);
            }
        }
        // `[]`: the items of this array (a list of lists: a velocity gradient's rows).
        Some((&"[]", rest)) => {
            walk(doc, format!("{at}/items"), rest, wanted, out, depth + 1);
        }
        Some((first, rest)) => {
            if node.get("items").is_some() {
                walk(doc, format!("{at}/items"), path, wanted, out, depth + 1);
            }
            if node.pointer(&format!("/properties/{first}")).is_some() {
                walk(
                    doc,
                    format!("{at}/properties/{first}"),
                    rest,
                    wanted,
                    out,
                    depth + 1,
                );
            }
        }
    }
}

/// Write a range into a numeric schema, keeping a bound already there if it is tighter.
fn bound(schema: &mut Value, range: &Range) {
    let Some(object) = schema.as_object_mut() else {
        return;
    };
    let number = |x: f64| {
        if range.integer {
            json!(x as i64)
        } else {
            json!(x)
        }
    };
    let (min_key, other) = if range.min_open {
        ("exclusiveMinimum", "minimum")
    } else {
        ("minimum", "exclusiveMinimum")
    };
    let lower = [min_key, other]
        .iter()
        .filter_map(|k| object.get(*k).and_then(Value::as_f64))
        .fold(f64::NEG_INFINITY, f64::max);
    if range.min >= lower {
        object.remove(other);
        object.insert(min_key.into(), number(range.min));
    }
    let (max_key, other) = if range.max_open {
        ("exclusiveMaximum", "maximum")
    } else {
        ("maximum", "exclusiveMaximum")
    };
    let upper = [max_key, other]
        .iter()
        .filter_map(|k| object.get(*k).and_then(Value::as_f64))
        .fold(f64::INFINITY, f64::min);
    if range.max <= upper {
        object.remove(other);
        object.insert(max_key.into(), number(range.max));
    }
}

/// Write a length or count into a string or array schema.
fn measure(schema: &mut Value, size: &Size) {
    let Some(object) = schema.as_object_mut() else {
        return;
    };
    let (min, max) = match size.measure {
        Measure::Chars => ("minLength", "maxLength"),
        Measure::Items => ("minItems", "maxItems"),
    };
    if size.min > 0 {
        object.insert(min.into(), json!(size.min));
    }
    object.insert(max.into(), json!(size.max));
    if size.free_text {
        // `char::is_control`: the C0 and C1 controls and DEL.
        object.insert(
            "pattern".into(),
            json!("^[^\\u0000-\\u001f\\u007f-\\u009f]*$"),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc() -> Value {
        serde_json::to_value(super::super::openapi::document()).unwrap()
    }

    #[test]
    fn every_limit_of_the_table_lands_in_the_document() {
        let mut d = doc();
        for range in limits::ranges() {
            let mut landed = 0;
            for kind in range.kinds {
                let start = format!("/components/schemas/{}", variant_name(*kind));
                let found = targets(&mut d, &start, range.field, &|s| {
                    is_type(s, "number") || is_type(s, "integer")
                });
                // A kind without the block (a GW job's `dem`) has nothing to bound.
                landed += found.len();
                // At least as tight as the range (another range of the table may bound the
                // same field tighter for a kind: DEM's φ).
                for at in found {
                    let s = d.pointer(&at).unwrap();
                    let lo = ["minimum", "exclusiveMinimum"]
                        .iter()
                        .filter_map(|k| s[*k].as_f64())
                        .fold(f64::NEG_INFINITY, f64::max);
                    let hi = ["maximum", "exclusiveMaximum"]
                        .iter()
                        .filter_map(|k| s[*k].as_f64())
                        .fold(f64::INFINITY, f64::min);
                    assert!(
                        lo >= range.min && hi <= range.max,
                        "{} at {at}: {s}",
                        range.field
                    );
                }
            }
            assert!(landed > 0, "{} is in no schema", range.field);
        }
        for size in limits::sizes() {
            let wanted = if size.measure == Measure::Chars {
                "string"
            } else {
                "array"
            };
            let start = format!("/components/schemas/{}", variant_name(Kind::Experiment));
            let start_gw = format!("/components/schemas/{}", variant_name(Kind::Gw));
            let found: Vec<String> = [start, start_gw]
                .iter()
                .flat_map(|s| targets(&mut d, s, size.field, &|v| is_type(v, wanted)))
                .collect();
            assert!(!found.is_empty(), "{}", size.field);
        }
    }

    #[test]
    fn each_kind_has_its_schema_behind_the_discriminator() {
        let d = doc();
        let spec = &d["components"]["schemas"]["JobSpec"];
        assert_eq!(spec["discriminator"]["propertyName"], "kind");
        assert_eq!(spec["oneOf"].as_array().unwrap().len(), 4);
        let dem = &d["components"]["schemas"]["DemJobSpec"];
        assert_eq!(dem["properties"]["kind"]["enum"], json!(["dem"]));
        assert!(dem["properties"].get("gw").is_none());
        assert!(dem["properties"].get("dem").is_some());
        let e = &d["components"]["schemas"]["ExperimentJobSpec"];
        assert!(
            e["required"]
                .as_array()
                .unwrap()
                .contains(&json!("instrument"))
        );
        // A kind's own bound at the top level: DEM's φ and tolerance are not GW's.
        assert_eq!(dem["properties"]["phi"]["maximum"].as_f64(), Some(0.64));
        let gw = &d["components"]["schemas"]["GwJobSpec"];
        assert_eq!(
            gw["properties"]["phi"]["exclusiveMaximum"].as_f64(),
            Some(1.0)
        );
        assert_eq!(
            gw["properties"]["tolerance"]["minimum"].as_f64(),
            Some(1e-14)
        );
    }
}
