//! Tampering with a recorded result so that the log stays undamaged but its content is
//! not what today's code computes: the divergence `replay --verify` must report (shared by
//! the pipeline's replay tests and the binary's audit tests, which include this file).
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::Path;

use pushgrasp_events::{Event, decode, encode};
use pushgrasp_log::{LogWriter, MessageEncoding};

/// Rewrites `file` into `out` with the verdict of grasp 3 in its first evaluation result
/// changed; whether the file held an evaluation result to change.
pub fn tamper(file: &Path, out: &Path) -> bool {
    let log = pushgrasp_log::read(file).unwrap();
    let mut w =
        LogWriter::create_at(out, "worker", log.run_info().unwrap(), Default::default()).unwrap();
    let mut channels = BTreeMap::new();
    let mut tampered = false;
    for m in &log.messages {
        let ch = *channels.entry(m.channel_id).or_insert_with(|| {
            let c = log.channel(m.channel_id).unwrap();
            let s = log.schema(c.schema_id).unwrap();
            let sid = w.add_schema(&s.name, &s.data).unwrap();
            let stream = c.topic.trim_start_matches("/worker/").to_string();
            let enc = if c.message_encoding == "json" {
                MessageEncoding::Json
            } else {
                MessageEncoding::Cbor
            };
            w.add_channel(&stream, sid, enc, &BTreeMap::new()).unwrap()
        });
        let mut data = m.data.clone();
        if !tampered
            && let Ok(msg) = decode(&data)
            && let Event::EvalResult(mut r) = msg.event
        {
            r.verdicts[3] = if r.verdicts[3] == 0 { 7 } else { 0 };
            data = encode(&msg.header, &Event::EvalResult(r));
            tampered = true;
        }
        w.write(ch, &data).unwrap();
    }
    w.finish().unwrap();
    tampered
}

/// Tampers with the first worker log of `run` (`worker-0`, `worker-1`, ...) that holds an
/// evaluation result (which worker evaluated what depends on timing), keeping the original
/// in `scratch`; the tampered stage's label.
pub fn tamper_first_worker_result(run: &Path, scratch: &Path) -> String {
    let original = scratch.join("original-worker.mcap");
    (0..16)
        .map(|i| format!("worker-{i}"))
        .find(|label| {
            let worker = run.join(format!("{label}.mcap"));
            if !worker.exists() {
                return false;
            }
            std::fs::rename(&worker, &original).unwrap();
            let changed = tamper(&original, &worker);
            if !changed {
                std::fs::rename(&original, &worker).unwrap();
            }
            changed
        })
        .expect("no worker log holds an evaluation result")
}
