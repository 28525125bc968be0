//! Cost per message of logging ~2 KiB CBOR events, for the 10 % logging-overhead budget.
//!
//! `cargo bench -p pushgrasp-log --bench write`. Files go to /dev/shm when it exists, so disk
//! noise stays out; each sample includes `finish()`. The payloads are 4096 distinct CBOR maps
//! of about 2 KiB: half pseudo-random floats (incompressible), half a success bit array
//! (compressible), which is roughly what an evaluation result looks like.
#![allow(clippy::unwrap_used, missing_docs)]

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use ciborium::Value;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use pushgrasp_log::{Compression, LogWriter, MessageEncoding, WriterOptions, read_bytes};

const SIZE: usize = 2048;

fn payload(index: usize) -> Vec<u8> {
    let mut state = 0x9e37_79b9_7f4a_7c15u64 ^ (index as u64).wrapping_mul(0x2545_f491_4f6c_dd1d);
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let value = Value::Map(vec![
        (
            Value::Text("schema".into()),
            Value::Text("pushgrasp.EvalResult/1".into()),
        ),
        (Value::Text("k".into()), Value::Integer(index.into())),
        (
            Value::Text("success".into()),
            Value::Bytes(
                (0..SIZE / 2)
                    .map(|i| u8::from(next() % 5 != 0) << (i % 8))
                    .collect(),
            ),
        ),
        (
            Value::Text("contacts".into()),
            Value::Array(
                (0..SIZE / 2 / 9)
                    .map(|_| Value::Float((next() >> 11) as f64 / (1u64 << 53) as f64))
                    .collect(),
            ),
        ),
        (
            Value::Text("eval_ns".into()),
            Value::Integer((next() % 1_000_000).into()),
        ),
    ]);
    let mut out = Vec::new();
    ciborium::into_writer(&value, &mut out).unwrap();
    out
}

fn scratch_dir() -> tempfile::TempDir {
    let shm = PathBuf::from("/dev/shm");
    if shm.is_dir() {
        tempfile::tempdir_in(shm).unwrap()
    } else {
        tempfile::tempdir().unwrap()
    }
}

fn write_messages(compression: Compression, level: u32, payloads: &[Vec<u8>], n: u64) -> Duration {
    let dir = scratch_dir();
    let mut options = WriterOptions::default();
    options.compression = compression;
    options.compression_level = level;
    let mut w = LogWriter::create_at(
        dir.path().join("worker.mcap"),
        "worker",
        &BTreeMap::new(),
        options,
    )
    .unwrap();
    let s = w.add_schema("pushgrasp.EvalResult", b"{}").unwrap();
    let c = w
        .add_channel("results", s, MessageEncoding::Cbor, &BTreeMap::new())
        .unwrap();
    let start = Instant::now();
    for i in 0..n as usize {
        w.write(c, &payloads[i % payloads.len()]).unwrap();
        if i % 256 == 255 {
            w.flush().unwrap(); // the end of a batch
        }
    }
    w.finish().unwrap();
    start.elapsed()
}

fn bench(c: &mut Criterion) {
    let payloads: Vec<Vec<u8>> = (0..4096).map(payload).collect();
    let mean = payloads.iter().map(Vec::len).sum::<usize>() / payloads.len();
    eprintln!("payload size: {mean} bytes on average");

    let mut group = c.benchmark_group("write_2KiB_cbor");
    group.throughput(Throughput::Elements(1));
    group.sample_size(20);
    group.measurement_time(Duration::from_secs(6));
    for (name, compression, level) in [
        ("zstd", Compression::Zstd, 0),
        ("zstd_level1", Compression::Zstd, 1),
        ("lz4", Compression::Lz4, 0),
        ("none", Compression::None, 0),
    ] {
        group.bench_function(name, |b| {
            b.iter_custom(|iters| write_messages(compression, level, &payloads, iters))
        });
    }
    group.finish();

    // Reading back: cost per message of a verifying `read_bytes` of a zstd file.
    let dir = scratch_dir();
    let path = dir.path().join("worker.mcap");
    let mut w =
        LogWriter::create_at(&path, "worker", &BTreeMap::new(), WriterOptions::default()).unwrap();
    let s = w.add_schema("pushgrasp.EvalResult", b"{}").unwrap();
    let ch = w
        .add_channel("results", s, MessageEncoding::Cbor, &BTreeMap::new())
        .unwrap();
    const N: usize = 20_000;
    for p in payloads.iter().cycle().take(N) {
        w.write(ch, p).unwrap();
    }
    let summary = w.finish().unwrap();
    eprintln!(
        "zstd file: {} bytes for {N} messages ({:.2} of raw)",
        summary.bytes,
        summary.bytes as f64 / (N * mean) as f64
    );
    let bytes = std::fs::read(&path).unwrap();
    let mut group = c.benchmark_group("read_2KiB_cbor");
    group.throughput(Throughput::Elements(N as u64));
    group.sample_size(10);
    group.bench_function("zstd_read_bytes", |b| {
        b.iter(|| {
            let log = read_bytes(&bytes).unwrap();
            assert!(log.is_complete());
            log.messages.len()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
