//! Checks a written recording against the schemas it carries: every message's keys, all the way
//! down, are keys its schema declares, every key it requires is there, and the values are of the
//! declared types (`conforms`). The station's reports (`messages::FaultJson` …) must also decode
//! as their `common::report` types and encode back to the same JSON, so that nothing in them is
//! unknown to the type.
//!
//! For the tests: the writer's own and the end-to-end ones.

use crate::messages::{FaultJson, LatencyJson, SummaryJson};
use crate::RecordError;
use common::process::RunError;
use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Checks every message of the recording at `path`; returns the messages checked per topic.
pub fn recording(path: &Path) -> Result<BTreeMap<String, u64>, RunError> {
    let bad = |what: String| -> RunError {
        RecordError::Unreadable {
            path: path.to_path_buf(),
            what,
        }
        .into()
    };
    let buf = std::fs::read(path).map_err(RunError::io(format!("reading {}", path.display())))?;
    let stream = mcap::MessageStream::new(&buf).map_err(|e| bad(e.to_string()))?;
    let mut schemas: BTreeMap<u16, Value> = BTreeMap::new();
    let mut checked = BTreeMap::new();
    for message in stream {
        let message = message.map_err(|e| bad(e.to_string()))?;
        let topic = &message.channel.topic;
        let at = format!("{topic} at log time {} ns", message.log_time);
        let schema = match schemas.get(&message.channel.id) {
            Some(s) => s,
            None => {
                let data = match &message.channel.schema {
                    Some(s) => &s.data[..],
                    None => return Err(bad(format!("{topic} has no schema"))),
                };
                let schema = serde_json::from_slice(data)
                    .map_err(|e| bad(format!("{topic}: its schema is not JSON: {e}")))?;
                schemas.entry(message.channel.id).or_insert(schema)
            }
        };
        let value: Value = serde_json::from_slice(&message.data)
            .map_err(|e| bad(format!("{at}: not JSON: {e}")))?;
        conforms(&value, schema, "")
            .and_then(|()| decodes_as_its_report(&value, schema))
            .map_err(|e| bad(format!("{at}: {e}")))?;
        *checked.entry(topic.clone()).or_insert(0) += 1;
    }
    Ok(checked)
}

/// `value` is what `schema` says, recursively; `path` names where in the message. The subset of
/// JSON Schema the derived schemas use, and nothing of it ignored:
///
/// - `type`, one or a list (`["number", "null"]`: a non-finite number written as null);
/// - an object: every key `required` present, and none outside `properties` unless
///   `additionalProperties` is a schema (a map: every value of that schema); an object schema
///   with neither says nothing of its keys and is refused;
/// - `enum`, `const`, `oneOf` (exactly one alternative) and `anyOf` (at least one);
/// - `minimum` / `maximum`, and the one `pattern` used (`common::id::PATTERN`).
///
/// Which keys a schema requires is the schema's business: the derived ones require every key the
/// writer always writes (`file::tests` checks that only `/summary`'s `recording` is optional).
pub fn conforms(value: &Value, schema: &Value, path: &str) -> Result<(), String> {
    let here = if path.is_empty() { "the message" } else { path };
    let mut checked = false;
    if let Some(c) = schema.get("const") {
        if value != c {
            return Err(format!("{here}: {value} is not {c}"));
        }
        checked = true;
    }
    if let Some(allowed) = schema.get("enum") {
        let allowed = allowed.as_array().ok_or_else(|| unchecked(here, "enum"))?;
        if !allowed.contains(value) {
            return Err(format!("{here}: {value} is none of {allowed:?}"));
        }
        checked = true;
    }
    for key in ["oneOf", "anyOf"] {
        let Some(alternatives) = schema.get(key) else {
            continue;
        };
        let alternatives = alternatives
            .as_array()
            .ok_or_else(|| unchecked(here, key))?;
        let errors: Vec<String> = alternatives
            .iter()
            .filter_map(|s| conforms(value, s, path).err())
            .collect();
        let matched = alternatives.len() - errors.len();
        if matched == 0 {
            return Err(format!(
                "{here}: {value} is none of the schema's {key}: {}",
                errors.join("; ")
            ));
        }
        if key == "oneOf" && matched > 1 {
            return Err(format!(
                "{here}: {value} is {matched} of the schema's oneOf, not one"
            ));
        }
        checked = true;
    }
    let types: Vec<&str> = match schema.get("type") {
        None if checked => return Ok(()),
        None => return Err(unchecked(here, "absent type")),
        Some(Value::String(t)) => vec![t.as_str()],
        Some(Value::Array(ts)) => ts.iter().filter_map(Value::as_str).collect(),
        Some(t) => return Err(unchecked(here, &t.to_string())),
    };
    let wrong = || format!("{here}: {value} is not of type {}", schema["type"]);
    let is = |t: &str| types.contains(&t);
    match value {
        Value::Null if is("null") => Ok(()),
        Value::Bool(_) if is("boolean") => Ok(()),
        Value::Number(n) if is("number") || (is("integer") && (n.is_u64() || n.is_i64())) => {
            let n = n.as_f64().unwrap_or(f64::NAN);
            let below = schema["minimum"].as_f64().is_some_and(|min| n < min);
            let above = schema["maximum"].as_f64().is_some_and(|max| n > max);
            if below || above {
                return Err(format!(
                    "{here}: {value} is outside [{}, {}]",
                    schema["minimum"], schema["maximum"]
                ));
            }
            Ok(())
        }
        Value::String(s) if is("string") => match schema.get("pattern").map(Value::as_str) {
            None => Ok(()),
            Some(Some(common::id::PATTERN)) => s
                .parse::<common::id::ProcessId>()
                .map(|_| ())
                .map_err(|e| format!("{here}: {e}")),
            Some(p) => Err(unchecked(here, &format!("pattern {p:?}"))),
        },
        Value::Array(items) if is("array") => {
            for (i, item) in items.iter().enumerate() {
                conforms(item, &schema["items"], &format!("{path}[{i}]"))?;
            }
            Ok(())
        }
        Value::Object(object) if is("object") => {
            let properties = schema.get("properties").and_then(Value::as_object);
            let additional = schema.get("additionalProperties").filter(|a| a.is_object());
            if properties.is_none() && additional.is_none() {
                return Err(format!(
                    "{here}: the schema is a free object, which says nothing of its keys"
                ));
            }
            let missing: Vec<&str> = schema["required"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(Value::as_str)
                .filter(|k| !object.contains_key(*k))
                .collect();
            if !missing.is_empty() {
                return Err(format!("{here}: required keys {missing:?} are missing"));
            }
            let mut extra: BTreeSet<&str> = BTreeSet::new();
            for (k, v) in object {
                match properties.and_then(|p| p.get(k)).or(additional) {
                    Some(s) => conforms(v, s, &format!("{path}.{k}"))?,
                    None => {
                        extra.insert(k);
                    }
                }
            }
            if !extra.is_empty() {
                return Err(format!("{here}: keys {extra:?} are not in the schema"));
            }
            Ok(())
        }
        _ if types.iter().all(|t| {
            [
                "null", "boolean", "number", "integer", "string", "array", "object",
            ]
            .contains(t)
        }) =>
        {
            Err(wrong())
        }
        _ => Err(unchecked(here, &schema["type"].to_string())),
    }
}

fn unchecked(here: &str, what: &str) -> String {
    format!("{here}: the schema's {what} is not checked")
}

/// A station report's message decodes as its type and encodes back to the same JSON.
fn decodes_as_its_report(value: &Value, schema: &Value) -> Result<(), String> {
    match schema["title"].as_str() {
        Some("ringleader.Fault") => round_trips::<FaultJson>(value),
        Some("ringleader.Latency") => round_trips::<LatencyJson>(value),
        Some("ringleader.Summary") => round_trips::<SummaryJson>(value),
        _ => Ok(()),
    }
}

fn round_trips<T: Serialize + DeserializeOwned>(value: &Value) -> Result<(), String> {
    let typed: T = serde_json::from_value(value.clone()).map_err(|e| e.to_string())?;
    let back = serde_json::to_value(&typed).map_err(|e| e.to_string())?;
    if back == *value {
        Ok(())
    } else {
        Err(format!(
            "does not encode back the same as {}: {back}",
            std::any::type_name::<T>()
        ))
    }
}

#[cfg(test)]
mod tests {
    /// For a recording of a real run, which the writer's own test cannot make:
    /// `RINGLEADER_RECORDING=RUN_DIR/recording.mcap cargo test -p record -- --ignored`.
    #[test]
    #[ignore = "needs RINGLEADER_RECORDING, the path of a recording"]
    fn the_recording_named_by_ringleader_recording_conforms() {
        let path = std::env::var_os("RINGLEADER_RECORDING").expect("RINGLEADER_RECORDING");
        let checked = super::recording(std::path::Path::new(&path)).expect("conforms");
        println!("{checked:?}");
    }
}
