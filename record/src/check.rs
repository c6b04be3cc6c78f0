//! Checks a written recording against the schemas it carries: every message's keys, all the way
//! down, are the keys its schema declares and requires, with values of the declared types. The
//! station's reports have free-object schemas (`messages::FaultJson` …); their messages must
//! decode as their `common::report` types and encode back to the same JSON, so that nothing in
//! them is unknown to the type.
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

/// `value` has exactly the keys `schema` declares, every one required, and values of the
/// declared types, recursively; `path` names where in the message.
pub fn conforms(value: &Value, schema: &Value, path: &str) -> Result<(), String> {
    let here = if path.is_empty() { "the message" } else { path };
    let wrong = || format!("{here}: {value} is not of type {}", schema["type"]);
    match schema["type"].as_str() {
        Some("object") => {
            let object = value.as_object().ok_or_else(wrong)?;
            // A free object: its type is checked by `decodes_as_its_report`.
            let Some(properties) = schema["properties"].as_object() else {
                return Ok(());
            };
            let keys: BTreeSet<&str> = object.keys().map(String::as_str).collect();
            let declared: BTreeSet<&str> = properties.keys().map(String::as_str).collect();
            let required: BTreeSet<&str> = schema["required"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(Value::as_str)
                .collect();
            if keys != declared {
                let extra: Vec<_> = keys.difference(&declared).collect();
                let missing: Vec<_> = declared.difference(&keys).collect();
                return Err(format!(
                    "{here}: keys {extra:?} are not in the schema, {missing:?} are missing"
                ));
            }
            if required != declared {
                let optional: Vec<_> = declared.difference(&required).collect();
                return Err(format!("{here}: the schema does not require {optional:?}"));
            }
            for (k, v) in object {
                conforms(v, &properties[k], &format!("{path}.{k}"))?;
            }
            Ok(())
        }
        Some("array") => {
            let items = value.as_array().ok_or_else(wrong)?;
            for (i, item) in items.iter().enumerate() {
                conforms(item, &schema["items"], &format!("{path}[{i}]"))?;
            }
            Ok(())
        }
        Some("number") if value.is_number() => Ok(()),
        Some("integer") if value.is_u64() || value.is_i64() => Ok(()),
        Some("boolean") if value.is_boolean() => Ok(()),
        Some("string") if value.is_string() => match schema["enum"].as_array() {
            Some(allowed) if !allowed.contains(value) => {
                Err(format!("{here}: {value} is none of {allowed:?}"))
            }
            _ => Ok(()),
        },
        Some("number" | "integer" | "boolean" | "string") => Err(wrong()),
        _ => Err(format!(
            "{here}: the schema's type {} is not checked",
            schema["type"]
        )),
    }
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
