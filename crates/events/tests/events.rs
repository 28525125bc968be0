//! Schemas, round trips and total decoding.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use proptest::prelude::*;
use pushgrasp_core::mechanics::Scratch;
use pushgrasp_core::{ObjectModel as Model, PlanParams, Point, plan};
use pushgrasp_events::*;

fn model() -> Model {
    let rect = [
        Point::new(0.0, 0.0),
        Point::new(300.0, 0.0),
        Point::new(300.0, 120.0),
        Point::new(0.0, 120.0),
    ];
    Model::build(
        &rect,
        None,
        PlanParams {
            perturbations: 8,
            ..PlanParams::default()
        },
    )
    .unwrap()
}

/// One real instance of every event type.
fn samples() -> Vec<Event> {
    let model = model();
    let om = ObjectModel::from_model(&model, "rect", "px");
    let perturbations: Vec<_> = (0..3).map(|k| model.perturbation(k)).collect();
    let evaluation = model.evaluate(&perturbations[0], &mut Scratch::default());
    let (verdicts, aligned_edges) = EvalResult::encode_outcomes(&evaluation.outcomes);
    vec![
        Event::RunInfo(Box::new(RunInfo {
            run_id: "r".into(),
            pushgrasp_version: "0.1.0".into(),
            git_commit: "abc".into(),
            command_line: vec!["pushgrasp".into(), "plan".into()],
            mode: "in-process".into(),
            workers: 2,
            seed: 1,
            params: model.params.clone(),
            started_unix_ns: 1,
            batch_size: 4,
            lease_timeout_ms: 10_000,
            progress_every: 0,
            leases_per_worker: 1,
            protocol: RunInfo::CURRENT_PROTOCOL,
            workers_draw: true,
        })),
        Event::PlanRequest(Box::new(PlanRequest {
            shape: ShapeInput {
                name: "rect".into(),
                units: "px".into(),
                vertices: vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
                center_of_mass: None,
            },
            image: None,
            params: PlanParams::default(),
        })),
        Event::ObjectModel(Box::new(om.clone())),
        Event::WorkRequest(WorkRequest {
            worker: 1,
            finished: vec![3, 4],
        }),
        Event::PerturbationBatch(PerturbationBatch {
            lease: 0,
            attempt: 0,
            worker: 1,
            model_id: om.model_id.clone(),
            k_start: 0,
            k_end: 3,
            grasps: None,
            perturbations,
            validity: None,
        }),
        Event::WorkIdle(WorkIdle {
            worker: 0,
            done: true,
        }),
        Event::EvalResult(EvalResult {
            model_id: om.model_id.clone(),
            lease: 0,
            attempt: 0,
            worker: 1,
            k: 0,
            validity: evaluation.validity,
            log_density: evaluation.log_density,
            redraws: evaluation.redraws,
            grasps: None,
            verdicts,
            aligned_edges,
            eval_ns: 1234,
        }),
        Event::Progress(Progress {
            done: 3,
            total: 8,
            best: Some(2),
            q_star: 66.7,
            evaluations_per_second: 1e6,
        }),
        Event::Stop(Stop {
            reason: StopReason::RuleFired,
            perturbations: 3,
        }),
        Event::PlanResult(Box::new(PlanResult {
            model_id: om.model_id,
            report: plan(&model),
        })),
        Event::Tick(Tick { now_ms: 10 }),
        Event::LeaseRequeued(LeaseRequeued {
            lease: 1,
            worker: 2,
            k_start: 4,
            k_end: 8,
            reason: RequeueReason::WorkerGone,
        }),
        Event::WorkerLost(WorkerLost { worker: 2 }),
        Event::Deadline(Deadline { after_ms: 250 }),
        Event::Allocation(Allocation {
            model_id: "m1".into(),
            round: 3,
            k_start: 15,
            k_end: 20,
            grasps: Some(vec![1, 4, 9]),
        }),
    ]
}

fn encoded_samples() -> Vec<Vec<u8>> {
    samples()
        .iter()
        .enumerate()
        .map(|(i, e)| {
            encode(
                &Header::new("run-x", Stage::Worker, 1, i as u64, format!("sample={i}")),
                e,
            )
        })
        .collect()
}

#[test]
fn every_event_type_has_a_sample() {
    let names: Vec<&str> = samples().iter().map(Event::schema).collect();
    assert_eq!(names, EVENT_SCHEMAS);
}

#[test]
fn committed_schemas_are_generated_from_the_types() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../schemas");
    // Every event's schema, and the log's reference record.
    let generated: Vec<(&str, String)> = EVENT_SCHEMAS
        .iter()
        .map(|&name| (name, schema_json(name).unwrap()))
        .chain([(MESSAGE_REF_SCHEMA, message_ref_schema_json())])
        .collect();
    if std::env::var_os("PUSHGRASP_BLESS").is_some() {
        for (name, text) in &generated {
            std::fs::write(dir.join(format!("{name}.json")), text).unwrap();
        }
        return;
    }
    for (name, generated) in generated {
        let path = dir.join(format!("{name}.json"));
        let committed = std::fs::read_to_string(&path).unwrap();
        assert!(
            committed == generated,
            "schemas/{name}.json is out of date: run `PUSHGRASP_BLESS=1 cargo test -p pushgrasp-events` and review the diff"
        );
        assert_eq!(embedded_schema(name), Some(committed.as_str()));
        assert!(
            !committed.contains("\"$ref\""),
            "{name} must be self-contained"
        );
    }
}

#[test]
fn every_message_round_trips_and_validates_against_its_schema() {
    for (bytes, event) in encoded_samples().iter().zip(samples()) {
        let message = decode(bytes).unwrap();
        assert_eq!(message.event, event);
        assert_eq!(message.header.schema, event.schema());
        let value: serde_json::Value = pushgrasp_log::cbor_bytes_to_json(bytes).unwrap();
        let schema: serde_json::Value =
            serde_json::from_str(embedded_schema(event.schema()).unwrap()).unwrap();
        let validator = jsonschema::validator_for(&schema).unwrap();
        let errors: Vec<String> = validator
            .iter_errors(&value)
            .map(|e| format!("{e} at {}", e.instance_path()))
            .collect();
        assert!(errors.is_empty(), "{}: {errors:?}", event.schema());
    }
}

#[test]
fn the_fast_encoder_writes_ciborium_s_bytes() {
    for (i, e) in samples().iter().enumerate() {
        let header = Header::new("run-x", Stage::Worker, 1, i as u64, format!("sample={i}"));
        assert_eq!(
            encode(&header, e),
            encode_with_ciborium(&header, e),
            "{}",
            e.schema()
        );
    }
    // And every message of the golden recordings (older ones decode with defaults for
    // fields added since, so their bytes are not the logged ones: ciborium's are the
    // reference).
    let recordings = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../recordings");
    let (mut checked, mut same_as_logged) = (0, 0);
    for run in std::fs::read_dir(recordings).unwrap() {
        let run = run.unwrap().path();
        if !run.is_dir() {
            continue;
        }
        for file in std::fs::read_dir(&run).unwrap() {
            let log = pushgrasp_log::read(file.unwrap().path()).unwrap();
            for m in &log.messages {
                if let Ok(message) = decode(&m.data) {
                    let (header, event) = (&message.header, &message.event);
                    let ours = encode(header, event);
                    assert_eq!(ours, encode_with_ciborium(header, event), "{}", m.topic);
                    if ours == m.data {
                        same_as_logged += 1;
                    }
                    checked += 1;
                }
            }
        }
    }
    assert!(checked > 1000, "{checked} messages");
    assert!(
        same_as_logged * 10 > checked * 9,
        "{same_as_logged} of {checked}"
    );
}

#[test]
fn a_reference_round_trips_validates_and_matches_only_its_message() {
    let samples = encoded_samples();
    let (bytes, other) = (&samples[2], &samples[3]); // an object model, a work request
    let header = decode(bytes).unwrap().header;
    let reference = MessageRef::to_message(&header, bytes);
    let record = reference.encode();
    assert_eq!(MessageRef::decode(&record).unwrap(), reference);
    assert!(reference.refers_to(bytes));
    assert!(!reference.refers_to(other));
    assert!(!reference.refers_to(&bytes[..bytes.len() - 1]));
    assert!(record.len() < 200, "{} bytes", record.len());
    let value = pushgrasp_log::cbor_bytes_to_json(&record).unwrap();
    let schema: serde_json::Value =
        serde_json::from_str(embedded_schema(MESSAGE_REF_SCHEMA).unwrap()).unwrap();
    assert!(jsonschema::validator_for(&schema).unwrap().is_valid(&value));
    // Not a message, and a message is not a reference.
    assert!(decode(&record).is_err());
    assert!(MessageRef::decode(bytes).is_err());
    assert!(MessageRef::decode(&record[..record.len() - 1]).is_err());
}

/// What each protocol logs by reference: nothing before 3; the model and (except in the
/// plan's own log) the plan result from 3; the evaluation results as well from 4.
#[test]
fn each_protocol_references_what_it_says() {
    let (model, result, eval) = (
        "pushgrasp.ObjectModel",
        "pushgrasp.PlanResult",
        "pushgrasp.EvalResult",
    );
    for protocol in [1, 2] {
        for schema in [model, result, eval] {
            assert!(!received_by_reference(Stage::Aggregate, schema, protocol));
        }
    }
    assert!(received_by_reference(Stage::Worker, model, 3));
    assert!(received_by_reference(Stage::Perturb, result, 3));
    assert!(!received_by_reference(Stage::Plan, result, 3));
    assert!(!received_by_reference(Stage::Aggregate, eval, 3));
    assert!(received_by_reference(Stage::Aggregate, eval, 4));
    assert!(!received_by_reference(Stage::Plan, result, 4));
    assert!(!received_by_reference(
        Stage::Aggregate,
        "pushgrasp.Progress",
        4
    ));
    let current = RunInfo::CURRENT_PROTOCOL;
    assert!(received_by_reference(Stage::Aggregate, eval, current));
    for schema in [model, result, eval] {
        assert!(REFERENCED_SCHEMAS.contains(&schema));
    }
}

#[test]
fn a_message_of_one_type_fails_another_types_schema() {
    let bytes = &encoded_samples()[10]; // a Tick
    let value: serde_json::Value = pushgrasp_log::cbor_bytes_to_json(bytes).unwrap();
    let schema: serde_json::Value =
        serde_json::from_str(embedded_schema("pushgrasp.Stop").unwrap()).unwrap();
    assert!(!jsonschema::validator_for(&schema).unwrap().is_valid(&value));
}

#[test]
fn the_model_event_rebuilds_the_same_model() {
    let model = model();
    let event = ObjectModel::from_model(&model, "rect", "px");
    let rebuilt = event.to_model().unwrap();
    assert_eq!(rebuilt.nominal, model.nominal);
    assert_eq!(rebuilt.candidates, model.candidates);
    assert_eq!(rebuilt.push, model.push);
    assert_eq!(plan(&rebuilt), plan(&model));
    assert_eq!(event.digest(), event.model_id);
}

#[test]
fn wrong_version_unknown_schema_and_oversize_are_typed_errors() {
    let bytes = &encoded_samples()[10];
    let mut value = to_value(bytes).unwrap();
    let set = |value: &mut ciborium::Value, key: &str, new: ciborium::Value| {
        let header = value
            .as_map_mut()
            .unwrap()
            .iter_mut()
            .find(|(k, _)| k.as_text() == Some("header"))
            .unwrap();
        let field = header
            .1
            .as_map_mut()
            .unwrap()
            .iter_mut()
            .find(|(k, _)| k.as_text() == Some(key))
            .unwrap();
        field.1 = new;
    };
    set(&mut value, "version", 2.into());
    let mut out = Vec::new();
    ciborium::into_writer(&value, &mut out).unwrap();
    assert!(matches!(
        decode(&out),
        Err(DecodeError::WrongVersion { found: 2, .. })
    ));
    set(&mut value, "schema", "pushgrasp.Nope".into());
    out.clear();
    ciborium::into_writer(&value, &mut out).unwrap();
    assert_eq!(
        decode(&out),
        Err(DecodeError::UnknownSchema("pushgrasp.Nope".into()))
    );
    let huge = vec![0u8; MAX_MESSAGE_BYTES + 1];
    assert!(matches!(decode(&huge), Err(DecodeError::TooLarge { .. })));
    assert!(matches!(decode(&[]), Err(DecodeError::Malformed(_))));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        let _ = decode(&bytes);
        let _ = to_value(&bytes);
    }

    #[test]
    fn mutated_real_messages_never_panic(
        which in 0usize..13,
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        cut in any::<prop::sample::Index>(),
        truncate in any::<bool>(),
    ) {
        let mut bytes = encoded_samples()[which].clone();
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        if truncate {
            bytes.truncate(cut.index(bytes.len()));
        }
        let _ = decode(&bytes);
    }
}
