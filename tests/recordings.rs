//! Golden recordings replay exactly; killed and damaged runs are recovered, not crashed on.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn pushgrasp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn json(o: &Output) -> serde_json::Value {
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("bad JSON ({e}): {}", String::from_utf8_lossy(&o.stdout)))
}

fn golden() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings");
    let mut runs: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .unwrap()
                    .to_string_lossy()
                    .starts_with("golden-")
        })
        .collect();
    runs.sort();
    runs
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pushgrasp-rec-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn golden_recordings_replay_identically() {
    let runs = golden();
    assert!(runs.len() >= 3, "expected golden recordings in recordings/");
    for run in runs {
        let run = run.to_str().unwrap();
        let o = pushgrasp(&["replay", run, "--verify", "--json"]);
        assert_eq!(
            o.status.code(),
            Some(0),
            "{run}: {}",
            String::from_utf8_lossy(&o.stdout)
        );
        let report = json(&o);
        assert!(report["missing"].as_array().unwrap().is_empty());
        for stage in report["stages"].as_array().unwrap() {
            let status = stage["status"]["status"].as_str().unwrap();
            assert!(
                status == "identical" || status == "origin",
                "{run}: {stage}"
            );
        }
        let again = json(&pushgrasp(&["replay", run, "--aggregate-only", "--json"]));
        assert_eq!(again["matches_logged"], true, "{run}");
        let size: u64 = std::fs::read_dir(run)
            .unwrap()
            .map(|e| e.unwrap().metadata().unwrap().len())
            .sum();
        assert!(size < 1_000_000, "{run} is {size} bytes");
    }
}

#[test]
fn a_killed_run_leaves_logs_that_recover_and_replay_up_to_the_loss() {
    let dir = temp_dir("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
        .args([
            // One process, so that SIGKILL cuts every log (a killed supervisor
            // instead leaves stages that finish their logs and exit).
            "plan",
            "--in-process",
            "--shape",
            "plug",
            "--rho",
            "10",
            "-n",
            "200000",
            "--quiet",
            "--run-id",
            "killed",
            "--record",
        ])
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let run = dir.join("killed");
    // Wait until the aggregator's log holds flushed results (readable messages, not a
    // size: its first chunk, the model, is large), then kill without warning.
    let start = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(100));
        let log = run.join("aggregate.mcap");
        let readable = serde_json::from_slice::<serde_json::Value>(
            &pushgrasp(&["log", "info", log.to_str().unwrap(), "--json"]).stdout,
        )
        .ok()
        .and_then(|info| info["messages"].as_u64())
        .unwrap_or(0);
        if readable > 20 || start.elapsed() > Duration::from_secs(30) {
            break;
        }
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();

    let o = pushgrasp(&["replay", run.to_str().unwrap(), "--verify", "--json"]);
    // Truncated logs: what could be read is verified, but the audit is incomplete (5).
    assert_eq!(
        o.status.code(),
        Some(5),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let report = json(&o);
    assert_eq!(report["outcome"], "damaged");
    let missing: Vec<String> = report["missing"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_str().unwrap().to_string())
        .collect();
    assert!(
        missing.iter().any(|m| m.contains("truncated")),
        "{missing:?}"
    );
    assert!(
        missing.iter().any(|m| m.contains("no plan result")),
        "{missing:?}"
    );

    let recovered = pushgrasp(&[
        "log",
        "recover",
        run.join("aggregate.mcap").to_str().unwrap(),
        "--json",
    ]);
    // The output is written, but messages were lost: exit 5.
    assert_eq!(recovered.status.code(), Some(5));
    let r = json(&recovered);
    assert!(r["messages"].as_u64().unwrap() > 10, "{r}");
    assert_eq!(r["input_complete"], false);
    assert_eq!(r["damage"][0], "truncated", "{r}");
    let info = json(&pushgrasp(&[
        "log",
        "info",
        r["output"].as_str().unwrap(),
        "--json",
    ]));
    assert_eq!(info["status"]["complete"], true, "{info}");

    let again = json(&pushgrasp(&[
        "replay",
        run.to_str().unwrap(),
        "--aggregate-only",
        "--json",
    ]));
    let folded = again["report"]["perturbations"].as_u64().unwrap();
    assert!(folded > 0 && folded < 200_000);
    assert_eq!(again["missing_from"].as_u64(), Some(folded));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_flipped_byte_is_reported_not_crashed_on() {
    let dir = temp_dir("flipped");
    let source = &golden()[0];
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    for entry in std::fs::read_dir(source).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, run.join(path.file_name().unwrap())).unwrap();
    }
    let victim = run.join("worker-0.mcap");
    let mut bytes = std::fs::read(&victim).unwrap();
    let middle = bytes.len() * 3 / 4;
    bytes[middle] ^= 0x5a;
    std::fs::write(&victim, &bytes).unwrap();

    let info = pushgrasp(&["log", "info", victim.to_str().unwrap(), "--json"]);
    assert_eq!(
        info.status.code(),
        Some(5),
        "{}",
        String::from_utf8_lossy(&info.stderr)
    );
    assert_eq!(json(&info)["status"]["complete"], false);
    let o = pushgrasp(&["replay", run.to_str().unwrap(), "--verify"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(o.status.code(), Some(5), "{stderr}");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("worker-0"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
