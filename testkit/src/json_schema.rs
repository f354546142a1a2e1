//! A JSON Schema checker for the tests: the subset schemars emits
//! (`type`, `properties`, `required`, `items`, `minItems`/`maxItems`,
//! `enum`, `const`, `oneOf`/`anyOf`, `minimum`/`maximum`, local `$ref`s
//! into `$defs`), strict in one way a general validator is not: an object
//! with `properties` is closed, so a field written but not in the schema
//! is an error. Enough to prove that what cpt writes matches the schema it
//! publishes; not a general validator.

use serde_json::Value;

/// Check `v` against `schema`; the first mismatch, with its JSON path.
pub fn validate(schema: &Value, v: &Value) -> Result<(), String> {
    check(schema, schema, v, "$")
}

fn resolve<'a>(root: &'a Value, s: &'a Value) -> Result<&'a Value, String> {
    match s.get("$ref").and_then(Value::as_str) {
        Some(r) => {
            let path = r
                .strip_prefix("#/")
                .ok_or_else(|| format!("non-local $ref {r}"))?;
            let mut at = root;
            for part in path.split('/') {
                at = at
                    .get(part)
                    .ok_or_else(|| format!("$ref {r} does not resolve"))?;
            }
            resolve(root, at)
        }
        None => Ok(s),
    }
}

fn type_ok(t: &str, v: &Value) -> bool {
    match t {
        "object" => v.is_object(),
        "array" => v.is_array(),
        "string" => v.is_string(),
        "boolean" => v.is_boolean(),
        "null" => v.is_null(),
        "number" => v.is_number(),
        "integer" => v.is_i64() || v.is_u64(),
        _ => false,
    }
}

fn check(root: &Value, s: &Value, v: &Value, at: &str) -> Result<(), String> {
    let s = resolve(root, s)?;
    match s {
        Value::Bool(true) => return Ok(()),
        Value::Bool(false) => return Err(format!("{at}: no value is allowed")),
        Value::Object(_) => {}
        _ => return Err(format!("{at}: the schema is not an object")),
    }
    if let Some(t) = s.get("type") {
        let ok = match t {
            Value::String(t) => type_ok(t, v),
            Value::Array(ts) => ts.iter().filter_map(Value::as_str).any(|t| type_ok(t, v)),
            _ => false,
        };
        if !ok {
            return Err(format!("{at}: {v} is not of type {t}"));
        }
    }
    if let Some(e) = s.get("enum").and_then(Value::as_array) {
        if !e.contains(v) {
            return Err(format!("{at}: {v} is not one of {e:?}"));
        }
    }
    if let Some(c) = s.get("const") {
        if c != v {
            return Err(format!("{at}: {v} is not {c}"));
        }
    }
    if let Some(n) = v.as_f64() {
        if let Some(min) = s.get("minimum").and_then(Value::as_f64) {
            if n < min {
                return Err(format!("{at}: {n} < minimum {min}"));
            }
        }
        if let Some(max) = s.get("maximum").and_then(Value::as_f64) {
            if n > max {
                return Err(format!("{at}: {n} > maximum {max}"));
            }
        }
    }
    for (key, exactly_one) in [("oneOf", true), ("anyOf", false)] {
        if let Some(alts) = s.get(key).and_then(Value::as_array) {
            let fits = alts
                .iter()
                .filter(|a| check(root, a, v, at).is_ok())
                .count();
            if fits == 0 || (exactly_one && fits > 1) {
                return Err(format!("{at}: {v} fits {fits} of the {key} alternatives"));
            }
        }
    }
    if let (Some(props), Some(o)) = (
        s.get("properties").and_then(Value::as_object),
        v.as_object(),
    ) {
        for (k, x) in o {
            let p = props
                .get(k)
                .ok_or_else(|| format!("{at}: field {k:?} is not in the schema"))?;
            check(root, p, x, &format!("{at}.{k}"))?;
        }
        for r in s
            .get("required")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            let r = r.as_str().unwrap_or_default();
            if !o.contains_key(r) {
                return Err(format!("{at}: required field {r:?} is missing"));
            }
        }
    }
    if let Some(a) = v.as_array() {
        if let Some(items) = s.get("items") {
            for (i, x) in a.iter().enumerate() {
                check(root, items, x, &format!("{at}[{i}]"))?;
            }
        }
        let n = a.len() as u64;
        if s.get("minItems")
            .and_then(Value::as_u64)
            .is_some_and(|m| n < m)
            || s.get("maxItems")
                .and_then(Value::as_u64)
                .is_some_and(|m| n > m)
        {
            return Err(format!("{at}: {n} items, outside minItems/maxItems"));
        }
    }
    Ok(())
}

/// Check every message of an MCAP file (a mission log) against the JSON
/// schema its channel carries; the messages checked per channel.
pub fn validate_mcap(bytes: &[u8]) -> Result<std::collections::BTreeMap<String, u64>, String> {
    let mut checked = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(bytes).map_err(|e| e.to_string())? {
        let m = m.map_err(|e| e.to_string())?;
        let topic = &m.channel.topic;
        let s = m
            .channel
            .schema
            .as_ref()
            .ok_or_else(|| format!("{topic}: no schema"))?;
        let schema: Value = serde_json::from_slice(&s.data).map_err(|e| format!("{topic}: {e}"))?;
        let v: Value = serde_json::from_slice(&m.data).map_err(|e| format!("{topic}: {e}"))?;
        validate(&schema, &v).map_err(|e| format!("{topic} at {}: {e}\n{v}", m.log_time))?;
        *checked.entry(topic.clone()).or_default() += 1;
    }
    Ok(checked)
}

#[cfg(test)]
mod tests {
    use super::validate;
    use serde_json::json;

    #[test]
    fn it_finds_a_wrong_type_an_extra_field_a_missing_field_and_a_bad_ref() {
        let s = json!({
            "type": "object",
            "properties": {"a": {"type": "integer", "minimum": 0}, "b": {"$ref": "#/$defs/B"}},
            "required": ["a"],
            "$defs": {"B": {"type": ["number", "null"]}},
        });
        assert!(validate(&s, &json!({"a": 1, "b": null})).is_ok());
        assert!(validate(&s, &json!({"a": 1, "b": 2.5})).is_ok());
        assert!(validate(&s, &json!({"a": -1}))
            .unwrap_err()
            .contains("minimum"));
        assert!(validate(&s, &json!({"a": 1.5}))
            .unwrap_err()
            .contains("type"));
        assert!(validate(&s, &json!({"a": 1, "c": 0}))
            .unwrap_err()
            .contains("\"c\""));
        assert!(validate(&s, &json!({"b": 1}))
            .unwrap_err()
            .contains("required"));
        assert!(validate(&s, &json!({"a": 1, "b": "x"}))
            .unwrap_err()
            .contains("$.b"));
        let tagged = json!({"oneOf": [
            {"type": "object", "properties": {"k": {"const": "x"}}, "required": ["k"]},
            {"type": "object", "properties": {"k": {"const": "y"}, "n": {"type": "integer"}}, "required": ["k", "n"]},
        ]});
        assert!(validate(&tagged, &json!({"k": "y", "n": 3})).is_ok());
        assert!(validate(&tagged, &json!({"k": "y"})).is_err());
        assert!(validate(&json!({"$ref": "#/$defs/Nope"}), &json!(1)).is_err());
    }
}
