//! Writer, reader, recovery and run-directory tests.
#![allow(clippy::unwrap_used)]

mod common;

use std::collections::BTreeMap;
use std::time::Duration;

use common::*;
use pushgrasp_log::{
    Error, LogWriter, MessageEncoding, ProblemKind, RECOVERY_METADATA, ReadStatus, StageLog,
    WriterOptions, info, list_run, now_ns, read, read_bytes, read_run, recover,
};

fn recovery(status: &ReadStatus) -> &pushgrasp_log::Recovery {
    status.recovery().expect("expected a Recovered status")
}

#[test]
fn round_trip_preserves_everything() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("worker-0.mcap");
    let t0 = now_ns().unwrap();
    let mut f = Fixture::new(&path, manual_flush_options(4 * 1024));
    for i in 0..600 {
        f.write(i, 300);
        if i % 50 == 49 {
            f.writer.flush().unwrap();
        }
    }
    let extra = BTreeMap::from([("evaluations".to_owned(), "600".to_owned())]);
    f.writer.write_metadata("final_stats", &extra).unwrap();
    let written = f.written.clone();
    let summary = f.writer.finish().unwrap();
    let t1 = now_ns().unwrap();
    assert_eq!(summary.messages, 600);
    assert!(summary.chunks > 10, "small chunks: {}", summary.chunks);
    assert_eq!(summary.bytes, std::fs::metadata(&path).unwrap().len());

    let log = read(&path).unwrap();
    assert_eq!(log.status, ReadStatus::Complete);
    let header = log.header.as_ref().unwrap();
    assert!(
        header.library.starts_with("pushgrasp-log/"),
        "{}",
        header.library
    );
    assert!(
        header.library.contains("mcap-rust/0.26"),
        "{}",
        header.library
    );
    assert_eq!(header.profile, "");

    // run_info first, byte-exact; the later metadata record after it.
    assert_eq!(log.metadata[0].name, "run_info");
    assert_eq!(log.metadata[0].entries, run_info());
    assert_eq!(log.metadata(pushgrasp_log::RUN_INFO), Some(&run_info()));
    assert_eq!(log.metadata("final_stats"), Some(&extra));

    // Schemas byte-exact, jsonschema, never id 0.
    let names: Vec<_> = log.schemas.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "pushgrasp.EvalResult",
            "pushgrasp.ObjectModel",
            "foxglove.SceneUpdate"
        ]
    );
    for (s, bytes) in log
        .schemas
        .iter()
        .zip([RESULT_SCHEMA, MODEL_SCHEMA, VIZ_SCHEMA])
    {
        assert_ne!(s.id, 0);
        assert_eq!(s.encoding, "jsonschema");
        assert_eq!(s.data, bytes);
    }
    // Channels.
    let results = log.channel_by_topic("/worker/results").unwrap();
    assert_eq!(results.message_encoding, "cbor");
    assert_eq!(results.metadata["schema_path"], "schemas/eval_result.json");
    assert_eq!(
        log.schema(results.schema_id).unwrap().name,
        "pushgrasp.EvalResult"
    );
    assert_eq!(
        log.channel_by_topic("/worker/viz")
            .unwrap()
            .message_encoding,
        "json"
    );

    // Messages: the exact bytes, stamps and order.
    assert_same(&log.messages, &written);
    for topic in ["/worker/results", "/worker/in/model", "/worker/viz"] {
        let seqs: Vec<u32> = log
            .messages
            .iter()
            .filter(|m| &*m.topic == topic)
            .map(|m| m.sequence)
            .collect();
        assert_eq!(seqs, (1..=200).collect::<Vec<u32>>(), "{topic}");
    }
    assert!(
        log.messages
            .windows(2)
            .all(|w| w[0].log_time <= w[1].log_time)
    );
    assert!(log.messages.iter().all(|m| (t0..=t1).contains(&m.log_time)));
    for (i, m) in log.messages.iter().enumerate() {
        if i % 5 == 4 {
            assert_eq!(m.publish_time, 1_000 + i as u64);
        } else {
            assert_eq!(m.publish_time, m.log_time);
        }
    }
    assert_eq!(
        log.messages[0].schema_name.as_deref(),
        Some("pushgrasp.EvalResult")
    );
    assert_eq!(log.stats.chunks, summary.chunks);
    assert!(log.stats.compressions.contains("zstd"));
    assert!(log.stats.has_summary);
}

#[test]
fn the_mcap_crate_reads_our_files() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.mcap");
    let mut f = Fixture::new(&path, manual_flush_options(8 * 1024));
    for i in 0..90 {
        f.write(i, 200);
    }
    f.writer.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let stats = summary.stats.unwrap();
    assert_eq!(stats.message_count, 90);
    assert_eq!(stats.metadata_count, 1);
    assert!(summary.schemas.keys().all(|&id| id != 0));
    let mut n = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert!(m.channel.schema.is_some());
        n += 1;
    }
    assert_eq!(n, 90);
}

#[test]
fn the_stage_file_layout_is_used() {
    let root = tempfile::tempdir().unwrap();
    let log = StageLog::new("2026-08-20T10-00-00Z-ab12", "worker", Some("3")).unwrap();
    let w = LogWriter::create(root.path(), &log, &run_info(), WriterOptions::default()).unwrap();
    let expected = root
        .path()
        .join("2026-08-20T10-00-00Z-ab12")
        .join("worker-3.mcap");
    assert_eq!(w.path(), expected);
    drop(w);
    // A second writer for the same stage file must not clobber the first.
    let again = LogWriter::create(root.path(), &log, &run_info(), WriterOptions::default());
    match again {
        Err(Error::Io { source, .. }) => {
            assert_eq!(source.kind(), std::io::ErrorKind::AlreadyExists)
        }
        other => panic!("expected AlreadyExists, got {other:?}"),
    }
}

#[test]
fn writer_misuse_is_a_typed_error() {
    let dir = tempfile::tempdir().unwrap();
    let mut a = LogWriter::create_at(
        dir.path().join("a.mcap"),
        "perturb",
        &BTreeMap::new(),
        WriterOptions::default(),
    )
    .unwrap();
    let mut b = LogWriter::create_at(
        dir.path().join("b.mcap"),
        "worker",
        &BTreeMap::new(),
        WriterOptions::default(),
    )
    .unwrap();
    assert!(matches!(
        a.add_schema("x", b"{not json"),
        Err(Error::InvalidSchema { .. })
    ));
    assert!(matches!(
        a.add_schema("", b"{}"),
        Err(Error::InvalidSchema { .. })
    ));
    let s = a.add_schema("pushgrasp.Batch", b"{}").unwrap();
    assert_eq!(a.add_schema("pushgrasp.Batch", b"{}").unwrap(), s);
    assert!(matches!(
        b.add_channel("out", s, MessageEncoding::Cbor, &BTreeMap::new()),
        Err(Error::UnknownId { what: "schema", .. })
    ));
    assert!(matches!(
        a.add_channel("/out", s, MessageEncoding::Cbor, &BTreeMap::new()),
        Err(Error::InvalidName { .. })
    ));
    let c = a
        .add_channel("batches", s, MessageEncoding::Cbor, &BTreeMap::new())
        .unwrap();
    assert_eq!(
        a.add_channel("batches", s, MessageEncoding::Cbor, &BTreeMap::new())
            .unwrap(),
        c
    );
    assert_eq!(a.topic(c), Some("/perturb/batches"));
    assert!(matches!(
        b.write(c, b"x"),
        Err(Error::UnknownId {
            what: "channel",
            ..
        })
    ));
    assert!(matches!(
        LogWriter::create_at(
            dir.path().join("c.mcap"),
            "Bad-Stage",
            &BTreeMap::new(),
            WriterOptions::default()
        ),
        Err(Error::InvalidName { .. })
    ));
}

#[test]
fn a_dropped_writer_leaves_a_complete_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.mcap");
    let mut f = Fixture::new(&path, manual_flush_options(4 * 1024));
    for i in 0..100 {
        f.write(i, 200);
    }
    let written = f.written.clone();
    drop(f); // no flush, no finish
    let log = read(&path).unwrap();
    assert_eq!(log.status, ReadStatus::Complete);
    assert_same(&log.messages, &written);
}

#[test]
fn a_killed_writer_keeps_everything_up_to_its_last_flush() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.mcap");
    let mut f = Fixture::new(&path, manual_flush_options(1024 * 1024));
    for i in 0..120 {
        f.write(i, 200);
    }
    f.writer.flush().unwrap();
    let flushed = f.written.clone();
    let flushed_len = std::fs::metadata(&path).unwrap().len();
    for i in 120..130 {
        f.write(i, 200); // still in the open chunk: lost
    }
    std::mem::forget(f.writer); // like SIGKILL: no Drop, no finish
    // The open chunk is built in memory: none of it reached the file.
    assert_eq!(std::fs::metadata(&path).unwrap().len(), flushed_len);
    let log = read(&path).unwrap();
    let r = recovery(&log.status);
    assert_same(&log.messages, &flushed);
    assert_eq!(r.messages, 120);
    assert!(r.stopped_by.is_none(), "{r}");
    assert_eq!(r.unreadable_bytes, 0);
    assert_eq!(log.run_info(), Some(&run_info()));

    // Killed right after a flush, before any further message: the file just stops.
    let path = dir.path().join("w2.mcap");
    let mut f = Fixture::new(&path, manual_flush_options(1024 * 1024));
    for i in 0..10 {
        f.write(i, 200);
    }
    f.writer.flush().unwrap();
    let flushed = f.written.clone();
    std::mem::forget(f.writer);
    let log = read(&path).unwrap();
    let r = recovery(&log.status);
    assert_same(&log.messages, &flushed);
    assert!(r.stopped_by.is_none(), "{r}");
    assert_eq!(r.unreadable_bytes, 0);
    let kinds: Vec<_> = r.problems.iter().map(|p| p.kind).collect();
    assert_eq!(
        kinds,
        [ProblemKind::MissingDataEnd, ProblemKind::Unfinished]
    );
}

#[test]
fn an_open_chunk_on_disk_is_reported_and_skipped() {
    // This crate's writer keeps an open chunk in memory, but mcap's seeking writer (like
    // other libraries' writers) puts it in the file as it grows, behind a placeholder
    // length: reading stops there.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.mcap");
    let file = std::fs::File::create(&path).unwrap();
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .chunk_size(Some(64 * 1024 * 1024))
        .create(std::io::BufWriter::new(file))
        .unwrap();
    let schema = w
        .add_schema("pushgrasp.EvalResult", "jsonschema", RESULT_SCHEMA)
        .unwrap();
    let channel = w
        .add_channel(schema, "/worker/results", "cbor", &BTreeMap::new())
        .unwrap();
    let mut flushed = Vec::new();
    // 30 messages and a flush, then about 1 MB more, which spills the open chunk.
    for i in 0..1000u32 {
        let data = payload(0, i as usize, 1000);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: i + 1,
            log_time: u64::from(i),
            publish_time: u64::from(i),
        };
        w.write_to_known_channel(&header, &data).unwrap();
        if i < 30 {
            flushed.push(data);
        }
        if i == 29 {
            w.flush().unwrap();
        }
    }
    let on_disk = std::fs::read(&path).unwrap();
    std::mem::forget(w);
    let log = read_bytes(&on_disk).unwrap();
    let r = recovery(&log.status);
    let read: Vec<&[u8]> = log.messages.iter().map(|m| &m.data[..]).collect();
    let expected: Vec<&[u8]> = flushed.iter().map(|d| &d[..]).collect();
    assert_eq!(read, expected);
    let stop = r.stopped_by.as_ref().unwrap();
    assert_eq!(stop.kind, ProblemKind::OpenChunk, "{r}");
    assert_eq!(r.unreadable_bytes, on_disk.len() as u64 - stop.offset);
}

/// Truncating the file at byte length L keeps every message of every chunk that was complete
/// (flushed) before L, and nothing but a prefix of what was written.
#[test]
fn truncation_keeps_every_flushed_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.mcap");
    let mut f = Fixture::new(&path, manual_flush_options(1024 * 1024));
    // (file length after the flush, messages written before it)
    let mut flush_points = vec![];
    for batch in 0..20 {
        for i in 0..25 {
            f.write(batch * 25 + i, 150 + 40 * (i % 4));
        }
        f.writer.flush().unwrap();
        flush_points.push((
            std::fs::metadata(&path).unwrap().len() as usize,
            f.written.len(),
        ));
    }
    let unfinished = std::fs::read(&path).unwrap();
    let written = f.written.clone();
    f.writer.finish().unwrap();
    let finished = std::fs::read(&path).unwrap();
    assert!(finished.starts_with(&unfinished));

    let mut lengths: Vec<usize> = (1..finished.len()).step_by(97).collect();
    for &(len, _) in &flush_points {
        lengths.extend([len - 9, len - 1, len, len + 1, len + 9, len + 20]);
    }
    lengths.extend(finished.len() - 40..finished.len());
    for l in lengths {
        let l = l.min(finished.len() - 1);
        let log = read_bytes(&finished[..l]).unwrap();
        let r = recovery(&log.status);
        let n = log.messages.len();
        let expected_at_least = flush_points
            .iter()
            .filter(|(len, _)| *len <= l)
            .map(|&(_, count)| count)
            .max()
            .unwrap_or(0);
        assert!(n >= expected_at_least, "L={l}: {n} < {expected_at_least}");
        assert_same(&log.messages, &written[..n]);
        assert_eq!(r.messages, n);
        assert!(r.unreadable_bytes <= l as u64);
        assert!(!r.problems.is_empty());
    }
    // The complete file, and the unfinished copy taken before finish().
    assert!(read_bytes(&finished).unwrap().is_complete());
    let log = read_bytes(&unfinished).unwrap();
    assert_same(&log.messages, &written);
    assert!(!log.is_complete());
}

#[test]
fn damaged_chunks_are_skipped_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.mcap");
    let mut f = Fixture::new(&path, manual_flush_options(4 * 1024));
    for i in 0..300 {
        f.write(i, 300);
    }
    let written = f.written.clone();
    f.writer.finish().unwrap();
    let pristine = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&pristine).unwrap().unwrap();
    let chunk = &summary.chunk_indexes[3];
    let mut bytes = pristine.clone();
    // A byte inside the compressed records of chunk 3.
    let at = (chunk.chunk_start_offset + chunk.chunk_length - 20) as usize;
    bytes[at] ^= 0x5a;
    let log = read_bytes(&bytes).unwrap();
    let r = recovery(&log.status);
    assert_eq!(log.stats.bad_chunks, 1);
    assert!(r.stopped_by.is_none());
    assert!(
        r.problems
            .iter()
            .any(|p| p.kind == ProblemKind::BadChunk && p.offset == chunk.chunk_start_offset)
    );
    assert_eq!(r.unreadable_bytes, chunk.chunk_length);
    // Everything but the messages of that one chunk, in order.
    let lost = written.len() - log.messages.len();
    assert!(lost > 0 && lost < 40, "lost {lost}");
    let first_lost = log
        .messages
        .iter()
        .zip(&written)
        .position(|(r, w)| r.data != w.data)
        .unwrap();
    assert_same(&log.messages[..first_lost], &written[..first_lost]);
    assert_same(&log.messages[first_lost..], &written[first_lost + lost..]);

    // A flipped byte in the summary: all messages, but not complete.
    let mut bytes = pristine.clone();
    let at = pristine.len() - 100;
    bytes[at] ^= 0x01;
    let log = read_bytes(&bytes).unwrap();
    assert_same(&log.messages, &written);
    assert!(
        recovery(&log.status)
            .problems
            .iter()
            .any(|p| p.kind == ProblemKind::BadSummary)
    );

    // A flipped byte in the header's library string: caught by the data-section CRC.
    let mut bytes = pristine.clone();
    bytes[30] ^= 0x01;
    let log = read_bytes(&bytes).unwrap();
    assert_same(&log.messages, &written);
    assert!(
        recovery(&log.status)
            .problems
            .iter()
            .any(|p| p.kind == ProblemKind::DataCrc)
    );
}

#[test]
fn inputs_that_are_not_mcap_are_errors() {
    assert!(matches!(read_bytes(b""), Err(Error::Empty)));
    assert!(matches!(
        read_bytes(b"\x89MCAQ0\r\n...."),
        Err(Error::NotMcap)
    ));
    assert!(matches!(read_bytes(&[0u8; 4096]), Err(Error::NotMcap)));
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    assert!(matches!(read(&empty), Err(Error::Empty)));
    assert!(matches!(
        read(dir.path().join("missing.mcap")),
        Err(Error::Io { .. })
    ));
    // Magic only: an MCAP start with nothing after it.
    let log = read_bytes(mcap::MAGIC).unwrap();
    assert!(log.messages.is_empty() && !log.is_complete());
}

#[test]
fn maybe_flush_flushes_after_the_interval() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.mcap");
    let mut options = manual_flush_options(1024 * 1024);
    options.flush_interval = Duration::from_millis(50);
    options.sync_interval = Some(Duration::from_millis(10));
    let mut f = Fixture::new(&path, options);
    f.write(0, 100);
    std::thread::sleep(Duration::from_millis(60));
    // Either the write flushed by itself (a slow machine) or maybe_flush does now.
    let _ = f.writer.maybe_flush().unwrap();
    assert!(!f.writer.maybe_flush().unwrap(), "nothing is pending");
    let log = read_bytes(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(log.messages.len(), 1, "the message is on disk");
    // write() also flushes once the interval has passed.
    std::thread::sleep(Duration::from_millis(60));
    f.write(1, 100);
    let log = read_bytes(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(log.messages.len(), 2);
    f.writer.finish().unwrap();
}

#[test]
fn recover_rewrites_a_truncated_file_into_a_complete_one() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("worker-1.mcap");
    let mut f = Fixture::new(&path, manual_flush_options(4 * 1024));
    for i in 0..400 {
        f.write(i, 250);
    }
    let written = f.written.clone();
    f.writer.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let damaged = read(&cut).unwrap();
    assert!(!damaged.is_complete());
    let n = damaged.messages.len();
    assert!(n > 100 && n < 400);

    let out = dir.path().join("cut.recovered.mcap");
    let report = recover(&cut, &out).unwrap();
    assert_eq!(report.messages, n as u64);
    assert_eq!(report.schemas, 3);
    assert_eq!(report.channels, 3);
    assert_eq!(report.metadata_records, 1);
    assert_eq!(report.input_status, damaged.status);
    assert!(report.unreadable_bytes > 0);
    assert!(!dir.path().join("cut.recovered.mcap.partial").exists());

    let back = read(&out).unwrap();
    assert_eq!(back.status, ReadStatus::Complete);
    assert_same(&back.messages, &written[..n]);
    assert_eq!(back.schemas, damaged.schemas);
    assert_eq!(back.channels, damaged.channels);
    assert_eq!(back.metadata[0], damaged.metadata[0]);
    let rec = back.metadata(RECOVERY_METADATA).unwrap();
    assert_eq!(rec["source_status"], "recovered");
    assert_eq!(rec["messages"], n.to_string());
    assert_eq!(back.header, damaged.header);

    // A complete input recovers to the same messages; the input is never the output.
    let out2 = dir.path().join("again.mcap");
    let report = recover(&path, &out2).unwrap();
    assert!(report.input_status.is_complete());
    assert_same(&read(&out2).unwrap().messages, &written);
    assert!(matches!(
        recover(&path, &path),
        Err(Error::OutputIsInput { .. })
    ));
}

#[test]
fn info_summarises_complete_and_recovered_files() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.mcap");
    let mut f = Fixture::new(&path, manual_flush_options(4 * 1024));
    for i in 0..60 {
        f.write(i, 300);
    }
    let first = f.written[0].stamp.log_time;
    let last = f.written[59].stamp.log_time;
    f.writer.finish().unwrap();
    let i = info(&path).unwrap();
    assert!(i.is_complete());
    assert_eq!(i.messages, 60);
    assert_eq!(i.run_info, run_info());
    assert_eq!(i.log_time_range, Some((first, last)));
    assert_eq!(i.channels.len(), 3);
    assert!(
        i.channels.iter().all(|c| c.messages == 20
            && c.first_sequence == Some(1)
            && c.last_sequence == Some(20))
    );
    assert_eq!(
        i.channels[0].schema.as_deref(),
        Some("pushgrasp.EvalResult")
    );
    assert!(i.chunks > 1);
    let text = i.to_string();
    assert!(text.contains("status:    complete"), "{text}");
    assert!(text.contains("/worker/results"), "{text}");
    let json = i.to_json();
    assert_eq!(json["status"]["complete"], true);
    assert_eq!(json["channels"][2]["message_encoding"], "json");

    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let i = info(&path).unwrap();
    assert!(!i.is_complete());
    assert!(i.messages < 60);
    assert_eq!(i.to_json()["status"]["complete"], false);
    assert!(i.to_string().contains("DAMAGED"));
}

#[test]
fn cat_renders_json_lines() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.mcap");
    let mut f = Fixture::new(&path, WriterOptions::default());
    for i in 0..3 {
        f.write(i, 64);
    }
    f.writer.finish().unwrap();
    let log = read(&path).unwrap();
    let lines: Vec<serde_json::Value> = log
        .messages
        .iter()
        .map(|m| serde_json::from_str(&pushgrasp_log::message_json_line(m)).unwrap())
        .collect();
    assert_eq!(lines[0]["topic"], "/worker/results");
    assert_eq!(lines[0]["sequence"], 1);
    assert_eq!(lines[0]["data"]["k"], 0);
    assert!(lines[0]["data"]["success"].is_string(), "bytes as base64");
    assert_eq!(lines[1]["data"]["channel"], 1);
    assert_eq!(lines[2]["data"]["i"], 2, "a json channel is parsed");
    assert!(lines.iter().all(|l| l.get("error").is_none()));
}

#[test]
fn a_run_directory_is_listed_and_merged_by_log_time() {
    let root = tempfile::tempdir().unwrap();
    let run = "run-merge";
    let mut writers = Vec::new();
    for (stage, instance) in [
        ("perturb", None),
        ("worker", Some("0")),
        ("worker", Some("1")),
    ] {
        let log = StageLog::new(run, stage, instance).unwrap();
        let mut w =
            LogWriter::create(root.path(), &log, &run_info(), WriterOptions::default()).unwrap();
        let s = w.add_schema("pushgrasp.Event", b"{}").unwrap();
        let c = w
            .add_channel("out", s, MessageEncoding::Cbor, &BTreeMap::new())
            .unwrap();
        let c2 = w
            .add_channel("other", s, MessageEncoding::Cbor, &BTreeMap::new())
            .unwrap();
        writers.push((w, c, c2));
    }
    for i in 0..90usize {
        let (w, c, c2) = &mut writers[i % 3];
        let ch = if i % 2 == 0 { *c } else { *c2 };
        w.write(ch, &payload(0, i, 40)).unwrap();
    }
    for (w, _, _) in writers {
        w.finish().unwrap();
    }
    let dir = root.path().join(run);
    std::fs::write(dir.join("aggregate.mcap"), b"").unwrap(); // killed before its first flush
    std::fs::write(dir.join("worker-0.recovered.mcap"), b"").unwrap();

    let listing = list_run(&dir).unwrap();
    let names: Vec<_> = listing.files.iter().map(|f| f.file_name.as_str()).collect();
    assert_eq!(
        names,
        [
            "aggregate.mcap",
            "perturb.mcap",
            "worker-0.mcap",
            "worker-1.mcap"
        ]
    );
    assert_eq!(listing.files[2].name.stage, "worker");
    assert_eq!(listing.files[2].name.instance.as_deref(), Some("0"));
    assert_eq!(listing.ignored, [dir.join("worker-0.recovered.mcap")]);

    let run_log = read_run(&dir).unwrap();
    assert_eq!(run_log.files.len(), 3);
    assert_eq!(run_log.unreadable.len(), 1);
    assert!(matches!(run_log.unreadable[0].1, Error::Empty));
    assert!(!run_log.all_complete());
    assert_eq!(run_log.message_count(), 90);
    let merged: Vec<_> = run_log.merged().collect();
    // Sorted by (log_time, file name, position in file).
    let key = |m: &pushgrasp_log::RunMessage<'_>| {
        let f = run_log
            .files
            .iter()
            .find(|f| f.file.file_name == m.file.file_name)
            .unwrap();
        let pos = f
            .log
            .messages
            .iter()
            .position(|x| std::ptr::eq(x, m.message))
            .unwrap();
        (m.message.log_time, m.file.file_name.clone(), pos)
    };
    let keys: Vec<_> = merged.iter().map(key).collect();
    let mut sorted = keys.clone();
    sorted.sort();
    assert_eq!(keys, sorted);
    // Writes were sequential on one clock, so the merge is the write order.
    let ks: Vec<u64> = merged
        .iter()
        .map(|m| ciborium::from_reader::<ciborium::Value, _>(&m.message.data[..]).unwrap())
        .map(|v| cbor_k(&v))
        .collect();
    let mut by_k = ks.clone();
    by_k.sort();
    if keys.windows(2).all(|w| w[0].0 < w[1].0) {
        assert_eq!(ks, by_k);
    }
}

fn cbor_k(v: &ciborium::Value) -> u64 {
    let ciborium::Value::Map(entries) = v else {
        panic!("not a map")
    };
    for (k, v) in entries {
        if k.as_text() == Some("k") {
            return u64::try_from(v.as_integer().unwrap()).unwrap();
        }
    }
    panic!("no k")
}
