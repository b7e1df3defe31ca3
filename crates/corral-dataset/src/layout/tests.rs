//! Tests of the step record, tags, schemas and structural check.

use super::*;

/// Foxglove's JSON Schema reader (`parseJsonSchema` in foxglove/studio's mcap-support)
/// accepts only a single string `type` per field (no unions, no `null`), requires
/// `properties` on every object and a typed `items` on every array; anything else makes the
/// whole topic unreadable there.
fn check_foxglove(schema: &serde_json::Value, path: &str) {
    let ty = schema["type"]
        .as_str()
        .unwrap_or_else(|| panic!("{path}: type must be a string"));
    match ty {
        "object" => {
            let props = schema["properties"]
                .as_object()
                .unwrap_or_else(|| panic!("{path}: object without properties"));
            for (name, field) in props {
                check_foxglove(field, &format!("{path}.{name}"));
            }
        }
        "array" => check_foxglove(&schema["items"], &format!("{path}[]")),
        "boolean" | "string" | "number" | "integer" => {}
        other => panic!("{path}: type {other:?} is not readable by Foxglove"),
    }
}

#[test]
fn step_schema_is_valid_json_that_foxglove_reads() {
    let schema: serde_json::Value = serde_json::from_str(STEP_JSON_SCHEMA).unwrap();
    check_foxglove(&schema, "corral.Step");
}

/// Every key a step record can contain is declared in the schema, at every level.
#[test]
fn step_schema_declares_every_field() {
    fn walk(value: &serde_json::Value, schema: &serde_json::Value, path: &str) {
        match value {
            serde_json::Value::Object(map) => {
                for (k, v) in map {
                    let field = &schema["properties"][k];
                    assert!(field.is_object(), "{path}.{k} is not in the schema");
                    walk(v, field, &format!("{path}.{k}"));
                }
            }
            serde_json::Value::Array(items) => {
                for v in items {
                    walk(v, &schema["items"], &format!("{path}[]"));
                }
            }
            _ => {}
        }
    }
    let schema: serde_json::Value = serde_json::from_str(STEP_JSON_SCHEMA).unwrap();
    let episode = crate::fixtures::full_episode("s1-e000", 6);
    for step in &episode.steps {
        let message = StepMessage::from_step(step, &episode.meta.instruction);
        let value = serde_json::to_value(&message).unwrap();
        walk(&value, &schema, "corral.Step");
    }
}

#[test]
fn tag_floats_round_trip() {
    for v in [
        0.1 + 0.2,
        -0.0,
        5e-324,
        1e300,
        30.0,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ] {
        let text = format_f64(v);
        assert_eq!(
            parse_f64(&text).map(f64::to_bits),
            Some(v.to_bits()),
            "{text}"
        );
    }
    assert_eq!(format_f64(50.0), "50.0");
    assert_eq!(format_f64(f64::INFINITY), "inf");
    // NaN is never stored, so never read: every spelling is refused.
    for text in ["nan", "NaN", "-nan", "+NaN"] {
        assert_eq!(parse_f64(text).map(f64::to_bits), None, "{text}");
        let err = serde_json::from_str::<J64>(&format!("\"{text}\"")).unwrap_err();
        assert!(err.to_string().contains("bad float"), "{err}");
    }
}
