//! Fuzz targets on stable Rust (proptest): event decoding, the MCAP reader, `verify` and
//! `recover` on damaged run directories, and the stage machines on random event sequences.
//!
//! Each target checks a contract, not only "no panic":
//!
//! * decoding: random and mutated CBOR either fails with an error or gives a message that
//!   encodes and decodes to itself;
//! * the reader: a damaged file never reads as complete, and what it reports as read plus
//!   lost never exceeds what the file said it held (and equals it when the count is exact);
//! * verify: a run directory with any byte changed, cut or removed never verifies as
//!   complete and never reports a divergence (the code did not change); `recover` on each
//!   damaged file writes a complete file with every readable message;
//! * stage machines: random sequences of real events never panic, and the same sequence
//!   gives the same outputs twice (determinism).
//!
//! CI runs a small budget. The documented long run (README, "Fuzzing"):
//!
//! ```text
//! PUSHGRASP_FUZZ_EVENTS=1000000 PUSHGRASP_FUZZ_RUNS=100000 \
//!   cargo test --release -p pushgrasp-pipeline --test fuzz -- --nocapture
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use pushgrasp_events::{Event, Message, RunInfo, Stage, decode, encode};
use pushgrasp_log::{ReadOptions, ReadStatus, read_bytes_with};
use pushgrasp_pipeline::replay::{Outcome, load_run, verify};
use pushgrasp_pipeline::{Machine, StageMachine};

/// Cases for a target: `PUSHGRASP_FUZZ_<NAME>` if set, otherwise the CI budget.
fn cases(var: &str, ci: u32) -> u32 {
    std::env::var(format!("PUSHGRASP_FUZZ_{var}"))
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(ci)
}

fn runner(cases: u32) -> TestRunner {
    TestRunner::new(Config {
        cases,
        failure_persistence: None,
        max_shrink_iters: 200,
        ..Config::default()
    })
}

/// The golden run every damage starts from.
fn golden() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../recordings/golden-plug")
}

struct Corpus {
    /// Every stage file of the golden run: (file name, bytes).
    files: Vec<(String, Vec<u8>)>,
    /// Every logged message's bytes.
    messages: Vec<Vec<u8>>,
    /// Every decoded message.
    decoded: Vec<Message>,
    run_info: RunInfo,
}

fn corpus() -> &'static Corpus {
    static CORPUS: OnceLock<Corpus> = OnceLock::new();
    CORPUS.get_or_init(|| {
        let mut files = Vec::new();
        for entry in std::fs::read_dir(golden()).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "mcap") {
                let name = path.file_name().unwrap().to_string_lossy().into_owned();
                files.push((name, std::fs::read(&path).unwrap()));
            }
        }
        files.sort();
        assert!(files.len() >= 6, "{files:?}");
        let mut messages = Vec::new();
        let mut decoded = Vec::new();
        for (_, bytes) in &files {
            let log = pushgrasp_log::read_bytes(bytes).unwrap();
            assert!(log.is_complete());
            for m in log.messages {
                if m.message_encoding.as_ref() == "cbor"
                    && let Ok(d) = decode(&m.data)
                {
                    decoded.push(d);
                    messages.push(m.data);
                }
            }
        }
        let run_info = decoded
            .iter()
            .find_map(|m| match &m.event {
                Event::RunInfo(r) => Some(r.clone()),
                _ => None,
            })
            .unwrap();
        Corpus {
            files,
            messages,
            decoded,
            run_info: *run_info,
        }
    })
}

/// A damage to bytes.
#[derive(Debug, Clone)]
enum Mutation {
    Flip { at: usize, mask: u8 },
    Zero { at: usize, len: usize },
    Truncate { at: usize },
    Insert { at: usize, bytes: Vec<u8> },
    Remove { at: usize, len: usize },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    // Positions are fractions of the length (any length), applied in `apply`.
    let at = any::<usize>();
    prop_oneof![
        4 => (at, 1u8..=255).prop_map(|(at, mask)| Mutation::Flip { at, mask }),
        2 => (at, 1usize..64).prop_map(|(at, len)| Mutation::Zero { at, len }),
        2 => at.prop_map(|at| Mutation::Truncate { at }),
        1 => (at, prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
        1 => (at, 1usize..64).prop_map(|(at, len)| Mutation::Remove { at, len }),
    ]
}

/// Applies `m` to `bytes`; returns whether the bytes changed.
fn apply(m: &Mutation, bytes: &mut Vec<u8>) -> bool {
    if bytes.is_empty() {
        return false;
    }
    let before = bytes.clone();
    let n = bytes.len();
    match m {
        Mutation::Flip { at, mask } => bytes[at % n] ^= mask,
        Mutation::Zero { at, len } => {
            let at = at % n;
            let end = (at + len).min(n);
            bytes[at..end].fill(0);
        }
        Mutation::Truncate { at } => bytes.truncate(at % n),
        Mutation::Insert { at, bytes: extra } => {
            let at = at % (n + 1);
            bytes.splice(at..at, extra.iter().copied());
        }
        Mutation::Remove { at, len } => {
            let at = at % n;
            let end = (at + len).min(n);
            bytes.drain(at..end);
        }
    }
    *bytes != before
}

fn options() -> ReadOptions {
    let mut o = ReadOptions::default();
    o.max_record_bytes = 16 * 1024 * 1024;
    o
}

static EVENT_CASES: AtomicU64 = AtomicU64::new(0);

/// Decoding either fails or gives a message that re-encodes to a message equal to itself.
fn check_decode(bytes: &[u8]) {
    EVENT_CASES.fetch_add(1, Ordering::Relaxed);
    if let Ok(m) = decode(bytes) {
        // Bytes, not values, are compared: a mutated float may be NaN.
        let encoded = encode(&m.header, &m.event);
        let again = decode(&encoded).expect("a decoded message re-encodes");
        assert_eq!(encode(&again.header, &again.event), encoded);
    }
}

#[test]
fn event_decoding_of_random_and_mutated_cbor() {
    let total = cases("EVENTS", 3000);
    let corpus = corpus();
    // Half mutated real messages, a quarter random bytes, a quarter random CBOR values.
    let mutated = (
        0..corpus.messages.len(),
        prop::collection::vec(mutation(), 1..4),
    );
    runner(total / 2)
        .run(&mutated, |(i, ms)| {
            let mut bytes = corpus.messages[i].clone();
            for m in &ms {
                apply(m, &mut bytes);
            }
            check_decode(&bytes);
            Ok(())
        })
        .unwrap();
    runner(total / 4)
        .run(&prop::collection::vec(any::<u8>(), 0..512), |bytes| {
            check_decode(&bytes);
            Ok(())
        })
        .unwrap();
    runner(total - total / 2 - total / 4)
        .run(&cbor_value(), |value| {
            let mut bytes = Vec::new();
            ciborium::ser::into_writer(&value, &mut bytes).unwrap();
            check_decode(&bytes);
            Ok(())
        })
        .unwrap();
    let done = EVENT_CASES.load(Ordering::Relaxed);
    eprintln!("fuzz: {done} event decoding cases, no panic");
    assert!(done >= u64::from(total));
}

/// Random CBOR documents shaped like messages: maps with header-like keys and any values.
fn cbor_value() -> impl Strategy<Value = ciborium::Value> {
    use ciborium::Value;
    let leaf = prop_oneof![
        any::<i64>().prop_map(|i| Value::Integer(i.into())),
        any::<f64>().prop_map(Value::Float),
        any::<bool>().prop_map(Value::Bool),
        "[a-z.A-Z]{0,24}".prop_map(Value::Text),
        prop::collection::vec(any::<u8>(), 0..32).prop_map(Value::Bytes),
        Just(Value::Null),
        prop::sample::select(vec![
            "pushgrasp.EvalResult",
            "pushgrasp.PerturbationBatch",
            "pushgrasp.RunInfo",
            "pushgrasp.ObjectModel",
            "pushgrasp.Progress",
        ])
        .prop_map(|s| Value::Text(s.to_string())),
    ];
    leaf.prop_recursive(4, 64, 8, |inner| {
        let key = prop::sample::select(vec![
            "header",
            "body",
            "schema",
            "version",
            "run_id",
            "stage",
            "instance",
            "sequence",
            "key",
            "k",
            "verdicts",
            "worker",
            "perturbations",
        ]);
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..8).prop_map(ciborium::Value::Array),
            prop::collection::vec((key.prop_map(|k| Value::Text(k.into())), inner), 0..8)
                .prop_map(Value::Map),
        ]
    })
}

#[test]
fn the_mcap_reader_on_mutated_files_never_calls_damage_complete() {
    let total = cases("FILES", 300);
    let corpus = corpus();
    let strategy = (
        0..corpus.files.len(),
        prop::collection::vec(mutation(), 1..4),
    );
    let damaged = Cell::new(0u64);
    runner(total)
        .run(&strategy, |(i, ms)| {
            let (name, original) = &corpus.files[i];
            let mut bytes = original.clone();
            let mut changed = false;
            for m in &ms {
                changed |= apply(m, &mut bytes);
            }
            changed &= bytes != *original;
            let Ok(log) = read_bytes_with(&bytes, &options()) else {
                return Ok(()); // empty or not MCAP: an error, as documented
            };
            if let ReadStatus::Recovered(r) = &log.status {
                damaged.set(damaged.get() + 1);
                for p in &r.problems {
                    prop_assert!(!p.detail.contains("panicked"), "{name}: {p}");
                }
                if let Some(expected) = r.expected_messages {
                    let read = log.messages.len() as u64;
                    if r.lost_is_exact {
                        prop_assert_eq!(read + r.lost_messages, expected, "{}: {}", name, r);
                    }
                }
                prop_assert!(!r.describe().is_empty());
            } else {
                prop_assert!(!changed, "{name}: damaged bytes read as complete ({ms:?})");
            }
            Ok(())
        })
        .unwrap();
    eprintln!(
        "fuzz: {total} damaged MCAP files, {} read as damaged, no panic",
        damaged.get()
    );
}

static RUN_CASES: AtomicU64 = AtomicU64::new(0);

#[test]
fn verify_and_recover_on_damaged_run_directories_keep_the_exit_code_contract() {
    let total = cases("RUNS", 40);
    let tmp = tempfile::tempdir().unwrap();
    // [complete (unchanged), damaged, not replayable]
    let counts = [AtomicU64::new(0), AtomicU64::new(0), AtomicU64::new(0)];
    // Each case replays a whole run: the long budget needs every core. Each thread has its
    // own runner (and so its own random seed).
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get() as u32);
    let threads = threads.min(total.max(1));
    std::thread::scope(|scope| {
        for t in 0..threads {
            let share = total / threads + u32::from(t < total % threads);
            let (tmp, counts) = (tmp.path(), &counts);
            scope.spawn(move || damage_run_directories(share, tmp, counts));
        }
    });
    let count = |i: usize| counts[i].load(Ordering::Relaxed);
    eprintln!(
        "fuzz: {} damaged run directories: {} complete (unchanged), {} damaged, 0 diverged, {} not replayable; no panic",
        RUN_CASES.load(Ordering::Relaxed),
        count(0),
        count(1),
        count(2)
    );
}

/// `cases` damaged copies of the golden run, each verified and recovered.
fn damage_run_directories(cases: u32, tmp: &Path, counts: &[AtomicU64; 3]) {
    let corpus = corpus();
    let damage = prop::collection::vec(
        (
            0..corpus.files.len(),
            prop_oneof![
                9 => mutation().prop_map(Some),
                1 => Just(None), // remove the file
            ],
        ),
        1..4,
    );
    let count = |i: usize| {
        counts[i].fetch_add(1, Ordering::Relaxed);
    };
    runner(cases)
        .run(&damage, |damage| {
            let case = RUN_CASES.fetch_add(1, Ordering::Relaxed);
            let dir = tmp.join(format!("run-{case}"));
            std::fs::create_dir_all(&dir).unwrap();
            let mut files: Vec<Option<Vec<u8>>> =
                corpus.files.iter().map(|(_, b)| Some(b.clone())).collect();
            for (i, m) in &damage {
                match m {
                    Some(m) => {
                        if let Some(b) = files[*i].as_mut() {
                            apply(m, b);
                        }
                    }
                    None => files[*i] = None,
                }
            }
            let changed = files
                .iter()
                .zip(&corpus.files)
                .any(|(f, (_, original))| f.as_ref() != Some(original));
            for (f, (name, _)) in files.iter().zip(&corpus.files) {
                if let Some(bytes) = f {
                    std::fs::write(dir.join(name), bytes).unwrap();
                }
            }
            let outcome = match load_run(&dir) {
                Ok(run) => match verify(&run) {
                    Ok(report) => Some(report.outcome),
                    Err(_) => None,
                },
                Err(_) => None,
            };
            match outcome {
                Some(Outcome::Complete) => {
                    count(0);
                    prop_assert!(!changed, "damage verified as complete: {damage:?}");
                }
                Some(Outcome::Damaged) => count(1),
                Some(Outcome::Diverged) => {
                    prop_assert!(false, "damage reported as a divergence: {damage:?}")
                }
                None => count(2), // no stage logs at all, or no run info anywhere
            }
            // recover: every damaged file becomes a complete one with its readable messages.
            for (f, (name, original)) in files.iter().zip(&corpus.files) {
                let Some(bytes) = f else { continue };
                if bytes == original {
                    continue;
                }
                let input = dir.join(name);
                let output = dir.join(format!("{name}.recovered"));
                let Ok(log) = read_bytes_with(bytes, &ReadOptions::default()) else {
                    continue;
                };
                let report = pushgrasp_log::recover(&input, &output)
                    .unwrap_or_else(|e| panic!("recover {name} ({damage:?}): {e}"));
                prop_assert!(!report.input_status.is_complete(), "{name}: {damage:?}");
                prop_assert_eq!(report.messages, log.messages.len() as u64);
                prop_assert!(pushgrasp_log::read(&output).unwrap().is_complete());
            }
            std::fs::remove_dir_all(&dir).unwrap();
            Ok(())
        })
        .unwrap();
}

/// The event without its measurement fields (timings differ from run to run).
fn untimed(mut event: Event) -> Event {
    match &mut event {
        Event::EvalResult(r) => r.eval_ns = 0,
        Event::Progress(p) => p.evaluations_per_second = 0.0,
        _ => {}
    }
    event
}

#[test]
fn stage_machines_on_random_event_sequences_never_panic_and_are_deterministic() {
    let total = cases("MACHINES", 150);
    let corpus = corpus();
    let stage = prop::sample::select(vec![
        Stage::Contour,
        Stage::Perturb,
        Stage::Worker,
        Stage::Aggregate,
    ]);
    let sequence = prop::collection::vec(0..corpus.decoded.len(), 0..40);
    let handled = Cell::new(0u64);
    runner(total)
        .run(&(stage, sequence), |(stage, sequence)| {
            let run = |_: ()| {
                let mut m = Machine::for_run(&corpus.run_info, stage, 0);
                let mut outputs = Vec::new();
                for &i in &sequence {
                    let out = m.handle(&corpus.decoded[i]).map_err(|e| e.to_string());
                    outputs.push(
                        out.map(|events| events.into_iter().map(untimed).collect::<Vec<_>>()),
                    );
                }
                // Compared as text: a float in an output may be NaN.
                format!("{outputs:?} {}", m.is_finished())
            };
            let first = run(());
            let second = run(());
            prop_assert_eq!(first, second);
            handled.set(handled.get() + sequence.len() as u64);
            Ok(())
        })
        .unwrap();
    eprintln!(
        "fuzz: {total} random event sequences ({} events) into the stage machines, no panic",
        handled.get()
    );
}

/// The outcome of `verify` on the golden run with `damage` applied.
fn verify_damaged(
    damage: &[(usize, Mutation)],
) -> Option<pushgrasp_pipeline::replay::VerifyReport> {
    let corpus = corpus();
    let tmp = tempfile::tempdir().unwrap();
    let mut files: Vec<Vec<u8>> = corpus.files.iter().map(|(_, b)| b.clone()).collect();
    for (i, m) in damage {
        apply(m, &mut files[*i]);
    }
    for (bytes, (name, _)) in files.iter().zip(&corpus.files) {
        std::fs::write(tmp.path().join(name), bytes).unwrap();
    }
    load_run(tmp.path()).ok().and_then(|run| verify(&run).ok())
}

/// Cases the long fuzz run found reported as a divergence or as complete (shrunk by proptest).
#[test]
fn damage_found_by_the_long_fuzz_run_is_not_a_divergence() {
    let cases = [
        vec![(
            3,
            Mutation::Zero {
                at: 6438988146723875505,
                len: 9,
            },
        )],
        vec![
            (
                4,
                Mutation::Flip {
                    at: 472139680535888779,
                    mask: 2,
                },
            ),
            (
                4,
                Mutation::Zero {
                    at: 5466254900373220749,
                    len: 44,
                },
            ),
        ],
        vec![
            (
                0,
                Mutation::Zero {
                    at: 202197279870137397,
                    len: 11,
                },
            ),
            (
                0,
                Mutation::Zero {
                    at: 12398779769134685744,
                    len: 21,
                },
            ),
        ],
    ];
    for damage in cases {
        let report = verify_damaged(&damage);
        let outcome = report.as_ref().map(|r| r.outcome);
        assert!(
            !matches!(outcome, Some(Outcome::Diverged | Outcome::Complete)),
            "{damage:?}: {report:#?}"
        );
    }
}
