//! Runs are isolated from each other and from other local accounts (issue 9, item 3):
//! run ids map to distinct shared-memory prefixes, a live id is not started twice, stages
//! accept only their own run's messages from the stage that may send them, orphans of a
//! killed `plan` clean up (and the next `plan` after one killed with its stages), and a
//! planted global management segment is refused.
//! Every test uses its own run ids and prefixes.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use common::{
    Frozen, Running, files_starting_with, pids_with_env, prefix_env, stage_pids, supervisor_env,
};

use pushgrasp_events::{Event, encode};
use pushgrasp_ipc::{IpcConfig, Prefix};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
}

fn pushgrasp(args: &[&str]) -> Output {
    bin().args(args).output().expect("the binary runs")
}

/// A name unique to this test process and test.
fn unique(test: &str) -> String {
    format!("i{}-{test}", std::process::id() % 100_000)
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pushgrasp-iso-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const LONG_RUN: [&str; 9] = common::plug_run("1500");

/// A run that lasts many seconds, for tests that kill its supervisor in the middle: on a
/// fast host [`LONG_RUN`] is over in under 0.2 s, and a kill after the stages have ended
/// is not the case such a test is about.
const ENDLESS_RUN: [&str; 9] = common::plug_run("200000");

/// A run of a few perturbations, for tests about its start.
const SHORT_RUN: [&str; 6] = ["plan", "--shape", "plug", "-n", "50", "-q"];

/// The plan document without its timings and identity, as comparable text.
fn result_of(stdout: &[u8]) -> String {
    let mut doc: serde_json::Value = serde_json::from_slice(stdout).unwrap_or_else(|e| {
        panic!(
            "no plan document ({e}): {}",
            String::from_utf8_lossy(stdout)
        )
    });
    let obj = doc.as_object_mut().unwrap();
    for key in ["elapsed_s", "evaluations_per_second", "run_id", "run_dir"] {
        obj.remove(key);
    }
    obj["params"].as_object_mut().unwrap().remove("threads");
    serde_json::to_string(&doc).unwrap()
}

fn reference() -> String {
    let o = pushgrasp(&[&LONG_RUN[..], &["--in-process", "--json", "-q"]].concat());
    assert!(o.status.success());
    result_of(&o.stdout)
}

fn leftovers_of_prefix_id(id: &str) -> Vec<PathBuf> {
    let cfg = IpcConfig::new(Prefix::for_run(id).unwrap());
    let mut left = pushgrasp_ipc::leftover_files(&cfg).unwrap();
    left.extend(files_starting_with(&format!("pg_{id}_")));
    left
}

/// `pushgrasp <args> --json` in the background.
fn start(args: &[&str]) -> Running {
    let mut command = bin();
    command.args(args).args(["--json"]);
    Running::spawn(command)
}

#[test]
fn run_ids_that_a_filter_would_merge_run_side_by_side() {
    let reference = reference();
    let tail = unique("collide");
    let long = "x".repeat(40);
    let pairs = [
        (format!("Collide-{tail}"), format!("collide-{tail}")),
        (format!("a{long}{tail}"), format!("b{long}{tail}")),
        (format!("{tail}_1"), format!("{tail}-1")),
    ];
    for (a, b) in &pairs {
        let runs = [a, b].map(|id| start(&[&LONG_RUN[..], &["-q", "--run-id", id]].concat()));
        for (id, run) in [a, b].into_iter().zip(runs) {
            let (status, stdout, stderr) = run.finish(Duration::from_secs(120));
            assert!(status.success(), "{id}: {stderr}");
            assert_eq!(result_of(&stdout), reference, "{id}");
            let head = format!("pg_{}", Prefix::run_id_hash(id));
            let left = files_starting_with(&head);
            assert!(left.is_empty(), "{id} left {left:?}");
        }
    }
}

#[test]
fn a_second_start_of_a_live_run_id_is_refused() {
    let id = unique("live");
    let mut first = start(&[&LONG_RUN[..], &["--run-id", &id]].concat());
    first.wait_for_progress(50);
    // The first run cannot end while its workers are frozen.
    let frozen = first.freeze_workers(&supervisor_env(first.child.id()), 2);
    let second = pushgrasp(&["plan", "--shape", "plug", "-n", "50", "-q", "--run-id", &id]);
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("already in use by a live run"), "{stderr}");
    assert!(
        first.is_live(),
        "the first run ended during the second start"
    );
    frozen.thaw();
    let (status, stdout, stderr) = first.finish(Duration::from_secs(120));
    assert!(status.success(), "{stderr}");
    assert_eq!(result_of(&stdout), reference());
    // Once it is over, the id is free again.
    let again = pushgrasp(&["plan", "--shape", "plug", "-n", "50", "-q", "--run-id", &id]);
    assert!(again.status.success());
}

/// The encoded plan result of another, short recorded run, as the aggregator logged it.
fn foreign_result(dir: &Path) -> (pushgrasp_events::Message, Vec<u8>) {
    let o = pushgrasp(&[
        "plan",
        "--in-process",
        "--shape",
        "rectangle",
        "-n",
        "30",
        "-q",
        "--run-id",
        "foreign",
        "--record",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let run = pushgrasp_pipeline::replay::load_run(&dir.join("foreign")).unwrap();
    let message = run
        .stages
        .iter()
        .flat_map(|s| &s.entries)
        .map(|e| &e.message)
        .find(|m| matches!(m.event, Event::PlanResult(_)))
        .expect("the foreign run has a result")
        .clone();
    let bytes = encode(&message.header, &message.event);
    (message, bytes)
}

#[test]
fn a_foreign_or_forged_plan_result_on_the_control_service_is_logged_and_ignored() {
    let dir = temp_dir("foreign");
    let (foreign, foreign_bytes) = foreign_result(&dir);
    let id = unique("victim");
    // Same run id, but claiming to come from a worker, which may not decide a run.
    let mut forged = foreign.header.clone();
    forged.run_id = id.clone();
    forged.stage = pushgrasp_events::Stage::Worker;
    let forged_bytes = encode(&forged, &foreign.event);

    let mut run = start(
        &[
            &LONG_RUN[..],
            &["--ipc-prefix", &id, "--run-id", &id, "--record"],
            &[dir.to_str().unwrap()],
        ]
        .concat(),
    );
    run.wait_for_progress(50);
    // Sent while the run cannot end, so the plan process reads every sample before the
    // run's own result (on which it stops reading). With nothing else on the control topic
    // meanwhile, its buffer (newest samples win) keeps at least one of each kind.
    let frozen = run.freeze_workers(&prefix_env(&id), 2);
    {
        let cfg = IpcConfig::new(Prefix::for_run(&id).unwrap()).with_workers(2);
        let node =
            pushgrasp_ipc::IpcNode::new(&cfg, pushgrasp_ipc::Role::Custom("intruder".into()))
                .unwrap();
        let control = node.control_publisher().unwrap();
        for bytes in [&foreign_bytes, &forged_bytes] {
            let (mut sent, started) = (0, Instant::now());
            while sent < 3 && started.elapsed() < Duration::from_secs(10) {
                if control.send(bytes).is_ok_and(|n| n > 0) {
                    sent += 1;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            assert_eq!(sent, 3);
        }
    }
    assert!(run.is_live(), "the run ended while its workers were frozen");
    frozen.thaw();
    let (status, stdout, stderr) = run.finish(Duration::from_secs(120));
    assert!(status.success(), "{stderr}");
    assert_eq!(
        result_of(&stdout),
        reference(),
        "the run printed a foreign result"
    );
    let rejected = pushgrasp(&[
        "log",
        "cat",
        dir.join(&id).join("plan.mcap").to_str().unwrap(),
        "--topic",
        "rejected",
    ]);
    let lines = String::from_utf8_lossy(&rejected.stdout).to_string();
    assert!(lines.contains("of run \\\"foreign\\\""), "{lines}");
    assert!(
        lines.contains("claims to come from the worker stage"),
        "{lines}"
    );
    assert!(leftovers_of_prefix_id(&id).is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Kills `plan` with SIGKILL at several moments, from right after the start to the middle
/// of a run that would last many seconds ([`ENDLESS_RUN`]); every time its stages must be
/// gone, with every file of the run, within 10 s
/// (they go within milliseconds; the bound leaves room for a machine loaded by the
/// parallel tests, under which 2 s was once exceeded). `PUSHGRASP_ORPHAN_TRIALS=N` runs N
/// trials (kills spread over the first 600 ms) instead and prints each time: the measurement
/// of the 2 s target in the README.
#[test]
fn orphans_of_a_killed_plan_exit_and_remove_the_run_promptly() {
    let mut delays_ms = vec![0u64, 20, 60, 150, 400, 0];
    if let Some(trials) = std::env::var("PUSHGRASP_ORPHAN_TRIALS")
        .ok()
        .and_then(|t| t.parse::<u64>().ok())
    {
        delays_ms = (0..trials).map(|t| (t * 37) % 600).collect();
    }
    let last = delays_ms.len() - 1;
    let mut times = Vec::new();
    for (trial, delay) in delays_ms.into_iter().enumerate() {
        let id = unique(&format!("orphan{trial}"));
        let mut run = start(&[&ENDLESS_RUN[..], &["--ipc-prefix", &id, "--run-id", &id]].concat());
        let supervisor = supervisor_env(run.child.id());
        let frozen = if trial == last {
            // In the middle of the run, once the workers have folded results, and killed
            // while the run is live: its workers are frozen around the kill.
            run.wait_for_progress(150);
            Some(run.freeze_workers(&supervisor, 2))
        } else {
            std::thread::sleep(Duration::from_millis(delay));
            None
        };
        run.child.kill().unwrap();
        let killed = Instant::now();
        run.child.wait().unwrap();
        drop(frozen);
        let (mut stages, mut left) = (Vec::new(), Vec::new());
        while killed.elapsed() < Duration::from_secs(10) {
            stages = pids_with_env(&supervisor);
            left = leftovers_of_prefix_id(&id);
            if stages.is_empty() && left.is_empty() {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let took = killed.elapsed();
        assert!(
            stages.is_empty() && left.is_empty(),
            "trial {trial}: stages {stages:?} and {} files still there after {took:?}, among them {:?}",
            left.len(),
            &left[..left.len().min(3)]
        );
        assert!(
            took < Duration::from_secs(10),
            "trial {trial} (kill after {delay} ms): orphans took {took:?}"
        );
        times.push(took);
    }
    times.sort();
    eprintln!(
        "orphans: {} trials, gone after median {:?}, slowest {:?}",
        times.len(),
        times[times.len() / 2],
        times[times.len() - 1]
    );
}

/// `plan` killed together with its stages (SIGKILL to the process group): no orphan is
/// left to remove the run, so the next `plan` of the user does, through the prefix the
/// killed run's lock file names.
#[test]
fn the_next_plan_removes_what_a_plan_killed_with_its_stages_left() {
    use std::os::unix::process::CommandExt;
    let id = unique("groupkill");
    let mut command = bin();
    command
        .args(ENDLESS_RUN)
        .args(["--ipc-prefix", &id, "--run-id", &id, "--json"])
        .process_group(0);
    let mut run = Running::spawn(command);
    let supervisor = supervisor_env(run.child.id());
    run.wait_for_progress(50);
    assert!(!leftovers_of_prefix_id(&id).is_empty());
    // The run's lock file: its second line is the run id.
    let runs = pushgrasp_ipc::default_root().join("runs");
    let (lock, named) = std::fs::read_dir(&runs)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter_map(|e| Some((e.path(), std::fs::read_to_string(e.path()).ok()?)))
        .find(|(_, text)| text.lines().nth(1) == Some(id.as_str()))
        .expect("the run's lock file");
    assert!(named.contains(&format!("prefix pg_{id}_")), "{named}");
    let stages = pids_with_env(&supervisor);
    assert!(!stages.is_empty());
    let group = nix::unistd::Pid::from_raw(run.child.id() as i32);
    nix::sys::signal::killpg(group, nix::sys::signal::Signal::SIGKILL).unwrap();
    run.child.wait().unwrap();
    // Until every stage has exited: gone, or a zombie without threads. Only then are its
    // locks, which iceoryx2 reads as the node's life, released: a zombie leader's other
    // threads may still be exiting with the process's files.
    let exited = |pid: &i32| {
        let zombie = std::fs::read_to_string(format!("/proc/{pid}/stat")).map(|stat| {
            stat.rsplit(')')
                .next()
                .is_some_and(|rest| matches!(rest.trim_start().chars().next(), Some('Z' | 'X')))
        });
        let threads = std::fs::read_dir(format!("/proc/{pid}/task")).map(|d| d.count());
        match (zombie, threads) {
            (Err(_), _) | (_, Err(_)) => true,
            (Ok(zombie), Ok(threads)) => zombie && threads <= 1,
        }
    };
    let killed = Instant::now();
    while !stages.iter().all(exited) {
        assert!(
            killed.elapsed() < Duration::from_secs(10),
            "a stage outlived SIGKILL"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    // The next run (another id) takes a run lock, and with it removes the rest, unless a
    // plan of a test beside this one already did.
    let next = pushgrasp(&[&SHORT_RUN[..], &["--run-id", &unique("groupkill-next")]].concat());
    assert!(
        next.status.success(),
        "{}",
        String::from_utf8_lossy(&next.stderr)
    );
    let left = leftovers_of_prefix_id(&id);
    assert!(
        left.is_empty(),
        "{} files left, among them {:?}",
        left.len(),
        &left[..left.len().min(3)]
    );
    assert!(!lock.exists(), "the killed run's lock file is still there");
}

/// The name iceoryx2 0.10 gives the global management segment of prefix `pg_<id>_`.
fn global_segment(id: &str) -> PathBuf {
    let cfg = IpcConfig::new(Prefix::for_run(id).unwrap());
    if let Some(existing) = pushgrasp_ipc::global_segments(&cfg).unwrap().pop() {
        return existing;
    }
    // What iceoryx2 0.10 names it (a hash of the node directory, then the version).
    PathBuf::from(format!(
        "/dev/shm/pg_{id}_9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt"
    ))
}

#[test]
fn the_global_management_segment_is_private_while_a_run_lives() {
    use std::os::unix::fs::PermissionsExt;
    let id = unique("mode");
    let mut run = start(&[&LONG_RUN[..], &["--ipc-prefix", &id]].concat());
    run.wait_for_progress(50);
    // Read while the run is live: its workers are frozen around the read.
    let frozen = run.freeze_workers(&prefix_env(&id), 2);
    let mode = std::fs::metadata(global_segment(&id))
        .unwrap()
        .permissions()
        .mode();
    frozen.thaw();
    let (status, _, stderr) = run.finish(Duration::from_secs(120));
    assert!(status.success(), "{stderr}");
    assert_eq!(mode & 0o777, 0o600, "mode {:o}", mode & 0o777);
    assert!(leftovers_of_prefix_id(&id).is_empty());
}

#[test]
fn a_planted_global_management_segment_is_refused_at_once() {
    let root = nix::unistd::geteuid().is_root();
    for (case, contents) in [("empty", &b""[..]), ("full", &[0u8; 16][..])] {
        let id = unique(&format!("plant-{case}"));
        let path = global_segment(&id);
        std::fs::write(&path, contents).unwrap();
        let foreign = root
            && nix::unistd::chown(&path, Some(nix::unistd::Uid::from_raw(65534)), None).is_ok();
        let run = start(&[&SHORT_RUN[..], &["--ipc-prefix", &id]].concat());
        let (status, _, stderr) = run.finish(Duration::from_secs(20));
        if foreign {
            assert_eq!(status.code(), Some(1), "{case}: {stderr}");
            assert!(stderr.contains("uid 65534"), "{case}: {stderr}");
            assert!(stderr.contains(path.to_str().unwrap()), "{case}: {stderr}");
            // (As root, the run's own cleanup may already have removed it.)
            let _ = std::fs::remove_file(&path);
        } else {
            // Not root: a file of our own. An empty one is a crashed start and is replaced.
            eprintln!("not root: planting as this user only ({case})");
            if contents.is_empty() {
                assert!(status.success(), "{case}: {stderr}");
            }
            let _ = std::fs::remove_file(&path);
        }
        assert!(leftovers_of_prefix_id(&id).is_empty());
    }
}

/// A start-up that never completes does not hold `plan` past a SIGTERM: with the perturb
/// and contour stages stopped (SIGSTOP) as soon as they exist, no perturbation can ever be
/// evaluated, and SIGTERM ends the run with 143, its stages and files gone, well before the
/// supervisor's own start-up limit (30 s) would have given up. The 20 s bound only catches
/// a hang.
#[test]
fn sigterm_during_a_start_up_that_never_completes_ends_plan_with_143() {
    let id = unique("startup-term");
    let var = prefix_env(&id);
    let mut run = start(&[&SHORT_RUN[..], &["--workers", "1", "--ipc-prefix", &id]].concat());
    let started = Instant::now();
    let mut frozen = Vec::new();
    for stage in ["stage perturb", "stage contour"] {
        let pid = loop {
            if let Some(&pid) = stage_pids(&var, stage).first() {
                break pid;
            }
            assert!(run.is_live(), "the run ended before its {stage} existed");
            assert!(started.elapsed() < Duration::from_secs(30), "no {stage}");
            std::thread::sleep(Duration::from_millis(1));
        };
        frozen.push(Frozen::stop(vec![pid]));
    }
    assert!(
        run.is_live(),
        "the run ended while its stages were being stopped"
    );
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        run.is_live(),
        "a run without its perturb stage cannot finish"
    );
    common::signal(run.child.id() as i32, nix::sys::signal::Signal::SIGTERM);
    let (status, _, stderr) = run.finish(Duration::from_secs(20));
    assert_eq!(status.code(), Some(143), "{stderr}");
    drop(frozen);
    common::wait_until_gone(&var, &format!("pg_{id}_"), Duration::from_secs(10));
    assert!(leftovers_of_prefix_id(&id).is_empty());
}
