//! The station's JSON Schemas in `schemas/` are generated from its types, and real
//! documents validate against them.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use pushgrasp_station::wire::{REQUEST_SCHEMA, RESPONSE_SCHEMA, schema_json};
use pushgrasp_station::{
    ErrorKind, PhotoInput, PlanCall, PlanParameters, StationBlock, StationRequest, StationResponse,
};

fn schema_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../schemas")
}

#[test]
fn committed_station_schemas_are_generated_from_the_types() {
    for name in [REQUEST_SCHEMA, RESPONSE_SCHEMA] {
        let generated = schema_json(name).unwrap();
        let path = schema_dir().join(format!("{name}.json"));
        if std::env::var_os("PUSHGRASP_BLESS").is_some() {
            std::fs::write(&path, &generated).unwrap();
            continue;
        }
        let committed = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            committed == generated,
            "schemas/{name}.json is out of date: run `PUSHGRASP_BLESS=1 cargo test -p pushgrasp-station --test schemas` and review the diff"
        );
        assert!(
            !committed.contains("\"$ref\""),
            "{name} must be self-contained"
        );
    }
}

#[test]
fn requests_and_answers_validate_against_their_schemas() {
    let validator = |name: &str| {
        let schema: serde_json::Value = serde_json::from_str(&schema_json(name).unwrap()).unwrap();
        jsonschema::validator_for(&schema).unwrap()
    };
    let requests = validator(REQUEST_SCHEMA);
    let plan = StationRequest::Plan(Box::new(PlanCall {
        request_id: "cell-7-0001".into(),
        shape: Some(serde_json::json!({"vertices": [[0, 0], [10, 0], [0, 10]]})),
        image: Some(PhotoInput {
            bytes: vec![1, 2, 3],
            ..PhotoInput::default()
        }),
        params: PlanParameters {
            seed: Some(3),
            stop: Some("window".into()),
            policy: Some("prune".into()),
            ..PlanParameters::default()
        },
        deadline_ms: Some(100),
        ..PlanCall::default()
    }));
    for request in [
        plan,
        StationRequest::Cancel {
            request_id: "x".into(),
        },
        StationRequest::Status,
    ] {
        let json = serde_json::to_value(&request).unwrap();
        assert!(requests.is_valid(&json), "{json}");
    }
    assert!(!requests.is_valid(&serde_json::json!({"type": "plan", "rho": 2})));
    // The photo's bytes are a CBOR byte string over iceoryx2, which no JSON
    // Schema `type` describes: the field says base64 and names no type, as
    // the pipeline's CBOR schemas do, so a generic reader (Python `cbor2` +
    // `jsonschema`) validates the CBOR form and the JSON form alike.
    let schema: serde_json::Value =
        serde_json::from_str(&schema_json(REQUEST_SCHEMA).unwrap()).unwrap();
    let mut byte_fields = Vec::new();
    find_byte_fields(&schema, "", &mut byte_fields);
    assert!(!byte_fields.is_empty());
    for (path, field) in &byte_fields {
        assert!(field.get("type").is_none(), "{path}: {field}");
    }
    assert!(
        byte_fields
            .iter()
            .any(|(p, _)| p.ends_with("/image/properties/bytes")),
        "{byte_fields:?}"
    );
    let responses = validator(RESPONSE_SCHEMA);
    for response in [
        StationResponse::Planned {
            request_id: "r".into(),
            result: serde_json::json!({"best": null}),
            text: "g* = ...\n".into(),
            station: StationBlock {
                run_id: "s-1-000001".into(),
                queue_wait_ms: 0.1,
                latency_ms: 3.0,
                cached: false,
                deadline_hit: false,
                run_dir: None,
            },
        },
        StationResponse::Error {
            request_id: "r".into(),
            kind: ErrorKind::Busy,
            code: 1,
            message: "busy".into(),
            retry_after_ms: Some(1000),
        },
    ] {
        let json = serde_json::to_value(&response).unwrap();
        assert!(responses.is_valid(&json), "{json}");
    }
}

/// Every sub-schema of `value` with `contentEncoding: base64`, with its JSON pointer.
fn find_byte_fields(
    value: &serde_json::Value,
    path: &str,
    out: &mut Vec<(String, serde_json::Value)>,
) {
    match value {
        serde_json::Value::Object(map) => {
            if map.get("contentEncoding").and_then(|v| v.as_str()) == Some("base64") {
                out.push((path.to_string(), value.clone()));
            }
            for (k, v) in map {
                find_byte_fields(v, &format!("{path}/{k}"), out);
            }
        }
        serde_json::Value::Array(items) => {
            for (i, v) in items.iter().enumerate() {
                find_byte_fields(v, &format!("{path}/{i}"), out);
            }
        }
        _ => {}
    }
}
