//! Audits of damaged recordings are honest: `replay --verify`, `--aggregate-only`,
//! `--explain`, `log info` and `log recover` exit 5 (damaged or incomplete logs) when data
//! were lost, name the file, the kind of damage and the messages lost, and still check what
//! could be read. Exit 4 stays reserved for code that computes something else.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

#[path = "../crates/pipeline/tests/common/tamper.rs"]
mod tamper;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn pushgrasp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn json(o: &Output) -> serde_json::Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("bad JSON ({e}): {}", text(o)))
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pushgrasp-audit-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Records `plan --seed 11` (the reproduction) on two workers into `dir/<id>` and
/// returns that.
fn record(dir: &Path, id: &str) -> PathBuf {
    let o = pushgrasp(&[
        "plan",
        "--in-process",
        "--workers",
        "2",
        "--seed",
        "11",
        "--quiet",
        "--run-id",
        id,
        "--record",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    dir.join(id)
}

fn edit(path: &Path, f: impl FnOnce(&mut Vec<u8>)) {
    let mut bytes = std::fs::read(path).unwrap();
    f(&mut bytes);
    std::fs::write(path, &bytes).unwrap();
}

/// Offsets and lengths of the top-level chunk records of an MCAP file.
fn chunks(path: &Path) -> Vec<(usize, usize)> {
    let b = std::fs::read(path).unwrap();
    let mut pos = 8;
    let mut out = Vec::new();
    while pos + 9 <= b.len() {
        let opcode = b[pos];
        let len = u64::from_le_bytes(b[pos + 1..pos + 9].try_into().unwrap()) as usize;
        if opcode == 0x06 {
            out.push((pos, 9 + len));
        }
        if opcode == 0x0f {
            break;
        }
        pos += 9 + len;
    }
    out
}

/// The number of messages the message-index records right after the chunk at
/// `chunk_start` list: how many messages that chunk holds.
fn messages_indexed_after(path: &Path, chunk_start: usize) -> u64 {
    let b = std::fs::read(path).unwrap();
    let record_len = |pos: usize| u64::from_le_bytes(b[pos + 1..pos + 9].try_into().unwrap());
    let mut pos = chunk_start + 9 + record_len(chunk_start) as usize;
    let mut messages = 0;
    // A message index: opcode 0x07, length, channel id (u16), then an array
    // (u32 byte length) of (log time, offset) pairs of 16 bytes each.
    while b[pos] == 0x07 {
        let array_bytes = u32::from_le_bytes(b[pos + 11..pos + 15].try_into().unwrap());
        messages += u64::from(array_bytes) / 16;
        pos += 9 + record_len(pos) as usize;
    }
    messages
}

/// The log of the worker that evaluated the most (the one with the most chunks): which
/// worker gets how many leases depends on timing, so tests pick their victim by content.
fn busiest_worker(run: &Path) -> PathBuf {
    ["worker-0.mcap", "worker-1.mcap"]
        .map(|name| run.join(name))
        .into_iter()
        .max_by_key(|path| chunks(path).len())
        .unwrap()
}

fn stage<'a>(report: &'a serde_json::Value, label: &str) -> &'a serde_json::Value {
    report["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["stage"] == label)
        .unwrap_or_else(|| panic!("no stage {label} in {report}"))
}

#[test]
fn a_flipped_byte_in_the_aggregate_log_is_reported_as_damage_with_the_messages_lost() {
    let dir = temp_dir("flip");
    let run = record(&dir, "audit-flip");
    let victim = run.join("aggregate.mcap");
    // A byte in the middle of the largest chunk's compressed records: that chunk is lost.
    let (largest, len) = chunks(&victim)
        .into_iter()
        .max_by_key(|&(_, len)| len)
        .unwrap();
    let in_largest_chunk = messages_indexed_after(&victim, largest);
    assert!(in_largest_chunk > 0);
    edit(&victim, |b| b[largest + len / 2] ^= 0xff);

    let o = pushgrasp(&["replay", run.to_str().unwrap(), "--verify"]);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    let all = text(&o);
    assert!(all.contains("aggregate.mcap"), "{all}");
    assert!(all.contains("corrupted chunk"), "{all}");
    assert!(all.contains("messages lost"), "{all}");
    assert!(!all.contains("aggregate    identical"), "{all}");

    let o = pushgrasp(&["replay", run.to_str().unwrap(), "--verify", "--json"]);
    assert_eq!(o.status.code(), Some(5));
    let report = json(&o);
    assert_eq!(report["outcome"], "damaged");
    let agg = stage(&report, "aggregate");
    assert_eq!(agg["status"]["status"], "damaged", "{agg}");
    assert_eq!(agg["status"]["lost_is_exact"], true, "{agg}");
    assert_eq!(
        agg["status"]["lost_messages"].as_u64().unwrap(),
        in_largest_chunk,
        "{agg}"
    );
    // The other stages are intact and still verified.
    assert_eq!(stage(&report, "worker-0")["status"]["status"], "identical");

    // log info says the same, with exit 5, and the loss adds up.
    let info = pushgrasp(&["log", "info", victim.to_str().unwrap(), "--json"]);
    assert_eq!(info.status.code(), Some(5), "{}", text(&info));
    let status = &json(&info)["status"];
    assert_eq!(status["complete"], false);
    assert!(
        status["damage"]
            .as_array()
            .unwrap()
            .iter()
            .any(|d| d == "corrupted chunk"),
        "{status}"
    );
    let expected = status["expected_messages"].as_u64().unwrap();
    let read = status["recovered_messages"].as_u64().unwrap();
    assert_eq!(status["lost_messages"].as_u64().unwrap(), expected - read);
    assert_eq!(expected - read, in_largest_chunk, "{status}");

    // log recover writes what it can, says what was lost, and exits 5.
    let out = dir.join("aggregate.recovered.mcap");
    let r = pushgrasp(&[
        "log",
        "recover",
        victim.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(5), "{}", text(&r));
    assert!(text(&r).contains(&format!("{} of {expected} messages lost", expected - read)));
    let back = pushgrasp(&["log", "info", out.to_str().unwrap()]);
    assert_eq!(back.status.code(), Some(0), "{}", text(&back));

    // Every evaluation result is still in the workers' logs: the fold is complete and
    // matches the logged plan result.
    let again = pushgrasp(&[
        "replay",
        run.to_str().unwrap(),
        "--aggregate-only",
        "--json",
    ]);
    assert_eq!(again.status.code(), Some(0), "{}", text(&again));
    assert_eq!(json(&again)["matches_logged"], true);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_zeroed_range_in_a_first_chunk_does_not_stop_the_rest_from_being_replayed() {
    let dir = temp_dir("zeroed");
    let run = record(&dir, "audit-zero");
    let victim = busiest_worker(&run);
    let label = victim.file_stem().unwrap().to_str().unwrap().to_string();
    let (first, _) = chunks(&victim)[0];
    // Inside the chunk that holds the worker's run info and object model.
    edit(&victim, |b| b[first + 200..first + 216].fill(0));

    let o = pushgrasp(&["replay", run.to_str().unwrap(), "--verify", "--json"]);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    let report = json(&o);
    let worker = &stage(&report, &label)["status"];
    assert_eq!(worker["status"], "damaged", "{worker}");
    assert!(worker["inputs"].as_u64().unwrap() > 0, "{worker}");
    assert!(worker["outputs"].as_u64().unwrap() > 0, "{worker}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_damaged_length_field_resumes_reading_at_the_next_chunk() {
    let dir = temp_dir("length");
    let run = record(&dir, "audit-len");
    let victim = busiest_worker(&run);
    let chunks = chunks(&victim);
    assert!(chunks.len() >= 3, "{chunks:?}");
    let (second, _) = chunks[1];
    let in_second_chunk = messages_indexed_after(&victim, second);
    assert!(in_second_chunk > 0);
    // The record length of the second chunk becomes garbage.
    edit(&victim, |b| b[second + 3..second + 9].fill(0x7f));
    let info = pushgrasp(&["log", "info", victim.to_str().unwrap(), "--json"]);
    assert_eq!(info.status.code(), Some(5));
    let status = &json(&info)["status"];
    let expected = status["expected_messages"].as_u64().unwrap();
    let read = status["recovered_messages"].as_u64().unwrap();
    let lost = status["lost_messages"].as_u64().unwrap();
    assert_eq!(lost, expected - read, "{status}");
    // Exactly the damaged chunk's messages are lost; every other chunk, the ones
    // after the damage included, is read. (How many messages a chunk holds
    // depends on timing, so the count comes from the file itself.)
    assert_eq!(lost, in_second_chunk, "{status}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn lost_results_make_aggregate_only_and_explain_exit_5_not_0() {
    let dir = temp_dir("lost");
    let run = record(&dir, "audit-lost");
    // Cut every log that holds evaluation results after its first chunk (run info and
    // model) inside its second one; a worker that got too few leases for a second chunk
    // is left whole, but the busiest one always has one.
    let busiest = busiest_worker(&run);
    let mut cut = Vec::new();
    for name in ["aggregate.mcap", "worker-0.mcap", "worker-1.mcap"] {
        let path = run.join(name);
        if let Some(&(second, len)) = chunks(&path).get(1) {
            edit(&path, |b| b.truncate(second + len / 2));
            cut.push(path);
        }
    }
    assert!(cut.contains(&busiest), "{cut:?}");
    assert!(cut.contains(&run.join("aggregate.mcap")), "{cut:?}");
    let busiest_name = busiest.file_name().unwrap().to_str().unwrap();
    let o = pushgrasp(&[
        "replay",
        run.to_str().unwrap(),
        "--aggregate-only",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    let r = json(&o);
    let k = r["missing_from"].as_u64().unwrap();
    assert!(!r["damaged"].as_array().unwrap().is_empty());

    let o = pushgrasp(&[
        "replay",
        run.to_str().unwrap(),
        "--explain",
        "--grasp",
        "0",
        "--perturbation",
        &k.to_string(),
    ]);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    assert!(text(&o).contains(busiest_name), "{}", text(&o));

    let o = pushgrasp(&["replay", run.to_str().unwrap(), "--verify"]);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_empty_or_absent_stage_log_is_damage_not_a_failure_or_success() {
    let dir = temp_dir("absent");
    let run = record(&dir, "audit-absent");
    std::fs::write(run.join("worker-0.mcap"), b"").unwrap();
    let o = pushgrasp(&["replay", run.to_str().unwrap(), "--verify"]);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    assert!(text(&o).contains("worker-0"), "{}", text(&o));
    let info = pushgrasp(&["log", "info", run.join("worker-0.mcap").to_str().unwrap()]);
    assert_eq!(info.status.code(), Some(5), "{}", text(&info));

    std::fs::remove_file(run.join("worker-0.mcap")).unwrap();
    let o = pushgrasp(&["replay", run.to_str().unwrap(), "--verify"]);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    assert!(text(&o).contains("worker-0"), "{}", text(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A worker process still starting when a run ends is stopped before it logs anything
/// (seen with 2 worker processes on a loaded machine). If the complete perturb and
/// aggregate logs hold no message from it, it took no part and its missing log is not
/// damage; a worker they heard from, or any worker when they are incomplete, stays
/// expected.
#[test]
fn only_a_worker_no_stage_heard_from_may_have_no_log() {
    use pushgrasp_events::Stage;
    let dir = temp_dir("idle");
    let run = record(&dir, "audit-idle");
    let mut recording = pushgrasp_pipeline::replay::load_run(&run).unwrap();
    recording.stages.retain(|s| s.label() != "worker-1");
    assert_eq!(recording.absent_stages(), ["worker-1"]);
    assert!(recording.idle_workers().is_empty());

    let from_worker_1 =
        |m: &pushgrasp_events::Message| m.header.stage == Stage::Worker && m.header.instance == 1;
    for s in &mut recording.stages {
        s.entries.retain(|e| !from_worker_1(&e.message));
    }
    assert_eq!(recording.idle_workers(), [1]);
    assert!(recording.absent_stages().is_empty());

    let perturb = recording
        .stages
        .iter_mut()
        .find(|s| s.stage == Stage::Perturb);
    perturb.unwrap().complete = false;
    assert!(recording.idle_workers().is_empty());
    assert_eq!(recording.absent_stages(), ["worker-1"]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Since protocol 3 the object model is held in full by `contour.mcap` alone, and the
/// other stages log a reference to it. Without that file every stage that received the
/// model is damaged (exit 5), named, with the reference it cannot resolve; with the file
/// back, the same run verifies.
#[test]
fn a_reference_no_log_resolves_is_damage_and_names_the_missing_message() {
    let dir = temp_dir("unresolved");
    let run = record(&dir, "audit-unresolved");
    let contour = run.join("contour.mcap");
    let kept = dir.join("contour.mcap.kept");
    std::fs::rename(&contour, &kept).unwrap();
    let o = pushgrasp(&["replay", run.to_str().unwrap(), "--verify"]);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    for stage in ["aggregate", "perturb", "worker-0", "worker-1"] {
        let named = format!("{stage}.mcap): unresolved reference");
        assert!(text(&o).contains(&named), "{stage}: {}", text(&o));
    }
    assert!(
        text(&o).contains("pushgrasp.ObjectModel sent by contour"),
        "{}",
        text(&o)
    );
    std::fs::rename(&kept, &contour).unwrap();
    let o = pushgrasp(&["replay", run.to_str().unwrap(), "--verify"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The end-to-end divergence: a run recorded by the binary, one worker's logged verdict
/// changed in a log that stays undamaged and complete, so that today's code computes
/// something else from the same inputs. `replay --verify` exits 4 (not 5, not 0) and names
/// the stage.
#[test]
fn a_logged_result_the_code_does_not_compute_makes_verify_exit_4() {
    let dir = temp_dir("diverged");
    let run = record(&dir, "audit-diverged");
    let stage = tamper::tamper_first_worker_result(&run, &dir);
    let info = pushgrasp(&[
        "log",
        "info",
        run.join(format!("{stage}.mcap")).to_str().unwrap(),
    ]);
    assert_eq!(
        info.status.code(),
        Some(0),
        "the tampered log is undamaged: {}",
        text(&info)
    );
    let o = pushgrasp(&["replay", run.to_str().unwrap(), "--verify"]);
    assert_eq!(o.status.code(), Some(4), "{}", text(&o));
    assert!(text(&o).contains(&format!("stage {stage}")), "{}", text(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A small deterministic generator (xorshift64*), so that failures reproduce.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// The exit-code contract through the binary: every randomly damaged copy of a run makes
/// `replay --verify` exit 5 (never 0, never 4, never a failure or a panic), and `log
/// recover` of each damaged file exit 5 with a complete output. The long run of this
/// contract is the `fuzz` target of `pushgrasp-pipeline`; this checks the exit codes.
#[test]
fn randomly_damaged_run_directories_always_exit_5() {
    let dir = temp_dir("random");
    let original = record(&dir, "audit-random");
    let names: Vec<String> = {
        let mut n: Vec<String> = std::fs::read_dir(&original)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        n.sort();
        n
    };
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    for case in 0..12 {
        let run = dir.join(format!("case-{case}"));
        std::fs::create_dir_all(&run).unwrap();
        for name in &names {
            std::fs::copy(original.join(name), run.join(name)).unwrap();
        }
        let victim = run.join(&names[rng.below(names.len())]);
        let what = rng.below(3);
        let mut bytes = std::fs::read(&victim).unwrap();
        let at = rng.below(bytes.len());
        match what {
            0 => bytes[at] ^= 1 + rng.below(255) as u8,
            1 => {
                let end = (at + 16).min(bytes.len());
                if bytes[at..end].iter().all(|&b| b == 0) {
                    bytes[at] = 1;
                } else {
                    bytes[at..end].fill(0);
                }
            }
            _ => bytes.truncate(at),
        }
        std::fs::write(&victim, &bytes).unwrap();
        let o = pushgrasp(&["replay", run.to_str().unwrap(), "--verify"]);
        assert_eq!(
            o.status.code(),
            Some(5),
            "case {case}: damage {what} at {at} of {}: {}",
            victim.display(),
            text(&o)
        );
        if !bytes.is_empty() {
            let out = dir.join(format!("case-{case}.recovered.mcap"));
            let r = pushgrasp(&[
                "log",
                "recover",
                victim.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
            ]);
            // 5: recovered with losses; 3: nothing recoverable (not an MCAP file any more,
            // which is reported like any other non-MCAP input).
            match r.status.code() {
                Some(5) => {
                    let back = pushgrasp(&["log", "info", out.to_str().unwrap()]);
                    assert_eq!(back.status.code(), Some(0), "case {case}: {}", text(&back));
                }
                Some(3) => assert!(text(&r).contains("MCAP"), "case {case}: {}", text(&r)),
                other => panic!("case {case}: log recover exited {other:?}: {}", text(&r)),
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
