//! OpenAPI links: how the answer of one operation names the resources of others (a created
//! job's id for every `/jobs/{id}/…` operation, an upload's id for its `{upload_id}` routes,
//! a listed preshear state's key for its deletion, a created token's id for its revocation).
//! A client follows them; schemathesis' stateful phase chains requests along them, so that
//! the handlers behind an id are reached, not only their 404s.

use serde_json::{Map, Value, json};

/// A figure the links name (`{name}` of the figure route): any would do.
const LINKED_FIGURE: &str = "eta12.svg";

fn pointer(path: &str) -> String {
    path.replace('~', "~0").replace('/', "~1")
}

/// The operations under `prefix` (every method), with the path each is at.
fn operations(doc: &Value, accept: impl Fn(&str) -> bool) -> Vec<(String, String)> {
    let mut out = Vec::new();
    if let Some(Value::Object(paths)) = doc.get("paths") {
        for (path, item) in paths {
            if !accept(path) {
                continue;
            }
            if let Value::Object(methods) = item {
                for op in methods.values() {
                    if let Some(id) = op.get("operationId").and_then(Value::as_str) {
                        out.push((id.to_string(), path.clone()));
                    }
                }
            }
        }
    }
    out
}

/// Add `links` to the response `status` of `method path`.
fn link(doc: &mut Value, path: &str, method: &str, status: &str, links: Map<String, Value>) {
    let at = format!("/paths/{}/{method}/responses/{status}", pointer(path));
    if let Some(Value::Object(response)) = doc.pointer_mut(&at) {
        response.insert("links".into(), Value::Object(links));
    }
}

/// Write the links into the document (JSON, before utoipa reads it back).
pub fn apply(doc: &mut Value) {
    // A created (or deduplicated) job: every operation on it.
    let on_job = operations(doc, |p| {
        p.starts_with("/api/v1/jobs/{id}") && !p.contains("{upload_id}")
    });
    let mut links = Map::new();
    for (id, path) in &on_job {
        let mut parameters = json!({"id": "$response.body#/id"});
        if path.contains("{name}") {
            parameters["name"] = json!(LINKED_FIGURE);
        }
        links.insert(
            id.clone(),
            json!({"operationId": id, "parameters": parameters}),
        );
    }
    for status in ["200", "201"] {
        link(doc, "/api/v1/jobs", "post", status, links.clone());
    }
    // Every job of a listing, by its first.
    let mut listed = Map::new();
    for (id, path) in &on_job {
        let mut parameters = json!({"id": "$response.body#/jobs/0/id"});
        if path.contains("{name}") {
            parameters["name"] = json!(LINKED_FIGURE);
        }
        listed.insert(
            id.clone(),
            json!({"operationId": id, "parameters": parameters}),
        );
    }
    link(doc, "/api/v1/jobs", "get", "200", listed);
    // A stored upload: its own routes.
    let mut uploads = Map::new();
    for (id, _) in operations(doc, |p| p.contains("{upload_id}")) {
        uploads.insert(
            id.clone(),
            json!({"operationId": id, "parameters": {
                "id": "$request.path.id", "upload_id": "$response.body#/upload/id"}}),
        );
    }
    link(
        doc,
        "/api/v1/jobs/{id}/data",
        "post",
        "201",
        uploads.clone(),
    );
    let mut listed_uploads = Map::new();
    for (id, _) in operations(doc, |p| p.contains("{upload_id}")) {
        listed_uploads.insert(
            id.clone(),
            json!({"operationId": id, "parameters": {
                "id": "$request.path.id", "upload_id": "$response.body#/uploads/0/id"}}),
        );
    }
    link(doc, "/api/v1/jobs/{id}/data", "get", "200", listed_uploads);
    // A listed preshear state: its deletion.
    let mut states = Map::new();
    for (id, _) in operations(doc, |p| p.contains("{state_hash}")) {
        states.insert(
            id.clone(),
            json!({"operationId": id, "parameters": {"state_hash": "$response.body#/states/0/state_hash"}}),
        );
    }
    link(doc, "/api/v1/preshear-states", "get", "200", states);
    // A created token: its revocation.
    let mut tokens = Map::new();
    for (id, _) in operations(doc, |p| p.contains("{token_id}")) {
        tokens.insert(
            id.clone(),
            json!({"operationId": id, "parameters": {"token_id": "$response.body#/id"}}),
        );
    }
    link(doc, "/api/v1/tokens", "post", "201", tokens);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every operation with a path parameter is the target of a link, and every link names
    /// an operation of the document and only parameters it has.
    #[test]
    fn every_parameterised_operation_is_linked_to() {
        let doc = serde_json::to_value(super::super::openapi::document()).unwrap();
        let all = operations(&doc, |_| true);
        let mut targets = std::collections::BTreeSet::new();
        for item in doc["paths"].as_object().unwrap().values() {
            for op in item.as_object().unwrap().values() {
                for response in op["responses"]
                    .as_object()
                    .into_iter()
                    .flat_map(|r| r.values())
                {
                    for l in response["links"]
                        .as_object()
                        .into_iter()
                        .flat_map(|l| l.values())
                    {
                        let id = l["operationId"].as_str().unwrap();
                        let (_, path) = all.iter().find(|(o, _)| o == id).expect(id);
                        for p in l["parameters"].as_object().unwrap().keys() {
                            assert!(path.contains(&format!("{{{p}}}")), "{id}: {p}");
                        }
                        targets.insert(id.to_string());
                    }
                }
            }
        }
        for (id, path) in &all {
            if path.contains('{') {
                assert!(targets.contains(id), "{id} ({path}) is not linked to");
            }
        }
    }
}
