//! `pushgrasp station` and `pushgrasp request`: answers equal to `plan --json` over each
//! interface, the Python client, a full queue, deadlines, cancelling, garbage on the
//! service, SIGTERM with a request in flight, retention and the cache. Every test runs its
//! own station (its own name, so its own iceoryx2 prefix) on 127.0.0.1 and checks that no
//! shared memory of it is left.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;
use common::ScratchDir;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pushgrasp_station::{StationRequest, StationResponse};

const EXE: &str = env!("CARGO_BIN_EXE_pushgrasp");

fn pushgrasp(args: &[&str]) -> Output {
    Command::new(EXE)
        .args(args)
        .output()
        .expect("the binary runs")
}

fn temp_dir(name: &str) -> ScratchDir {
    ScratchDir::new(&format!("st-{name}"))
}

/// A station name unique to this test process and test.
fn station_name(test: &str) -> String {
    format!("t{}-{test}", std::process::id() % 100_000)
}

/// A running `pushgrasp station`, killed if the test fails before stopping it.
struct StationProcess {
    name: String,
    child: Option<Child>,
    events: Arc<Mutex<Vec<serde_json::Value>>>,
    http: Option<String>,
}

impl StationProcess {
    fn start(test: &str, extra: &[&str]) -> StationProcess {
        let name = station_name(test);
        let mut args = vec!["station", "--name", &name];
        if !extra.contains(&"--workers") {
            args.extend_from_slice(&["--workers", "1"]);
        }
        args.extend_from_slice(extra);
        let mut child = Command::new(EXE)
            .args(&args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let events = Arc::new(Mutex::new(Vec::new()));
        let stderr = child.stderr.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        {
            let events = events.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                    let Ok(value) = serde_json::from_str::<serde_json::Value>(&line) else {
                        eprintln!("station stderr: {line}");
                        continue;
                    };
                    if value["type"] == "listening" {
                        let _ = tx.send(value["data"]["http"].as_str().map(str::to_string));
                    }
                    events.lock().unwrap().push(value);
                }
            });
        }
        let http = rx
            .recv_timeout(Duration::from_secs(60))
            .expect("the station starts listening");
        StationProcess {
            name,
            child: Some(child),
            events,
            http: http.map(|a| format!("http://{a}")),
        }
    }

    fn url(&self) -> &str {
        self.http.as_deref().unwrap()
    }

    fn events_of(&self, kind: &str) -> Vec<serde_json::Value> {
        self.events
            .lock()
            .unwrap()
            .iter()
            .filter(|e| e["type"] == kind)
            .cloned()
            .collect()
    }

    /// SIGTERM, then the exit code (143) and a check that nothing of the station is left.
    fn terminate(mut self) -> i32 {
        let mut child = self.child.take().unwrap();
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(child.id() as i32),
            nix::sys::signal::Signal::SIGTERM,
        )
        .unwrap();
        let start = Instant::now();
        let status = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break status;
            }
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "the station did not stop on SIGTERM"
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        assert_no_leftovers(&self.name);
        status.code().unwrap_or(-1)
    }
}

impl Drop for StationProcess {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Neither the station's domain nor that of its stage processes left anything behind.
fn assert_no_leftovers(name: &str) {
    let station = pushgrasp_station::ipc::station_ipc_config(name).unwrap();
    let stages = pushgrasp_ipc::IpcConfig::new(pushgrasp_station::ipc::warm_prefix(name).unwrap());
    for cfg in [station, stages] {
        assert_domain_clean(&cfg);
    }
}

fn assert_domain_clean(cfg: &pushgrasp_ipc::IpcConfig) {
    let left = pushgrasp_ipc::leftover_files(cfg).unwrap();
    assert!(left.is_empty(), "files left behind: {left:?}");
    let prefix = cfg.prefix().to_string();
    for dir in [PathBuf::from("/dev/shm"), pushgrasp_ipc::default_root()] {
        let mut found = Vec::new();
        let mut stack = vec![dir];
        while let Some(dir) = stack.pop() {
            for entry in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
                if entry.file_type().is_ok_and(|t| t.is_dir()) {
                    stack.push(entry.path());
                } else if entry.file_name().to_string_lossy().starts_with(&prefix) {
                    found.push(entry.path());
                }
            }
        }
        assert!(found.is_empty(), "left behind: {found:?}");
    }
}

/// A `plan --json` document without what may differ between runs (timings, run id and
/// directory, thread count) and without the station block.
fn comparable(document: &str) -> String {
    let document: serde_json::Value = serde_json::from_str(document).unwrap();
    assert!(
        document["params"].is_object(),
        "not a plan document: {document}"
    );
    serde_json::to_string(&pushgrasp_station::wire::comparable_result(document)).unwrap()
}

fn stdout_of(o: &Output) -> String {
    assert!(
        o.status.success(),
        "failed ({:?}): {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout.clone()).unwrap()
}

/// A part file and plan flags that are not all defaults, so that the parameters are seen
/// to reach the station.
fn part_and_flags(dir: &Path) -> Vec<String> {
    let part = dir.join("part.json");
    std::fs::write(
        &part,
        r#"{"name": "notched", "vertices": [[0,0],[120,0],[120,40],[70,40],[70,25],[50,25],[50,40],[0,40]]}"#,
    )
    .unwrap();
    [
        "--polygon",
        part.to_str().unwrap(),
        "-n",
        "40",
        "--seed",
        "9",
        "--vertex-sigma",
        "rel:0.03",
        "--rho",
        "2",
        "--stop",
        "window:10",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// What `plan --json --in-process` prints for `flags`.
fn plan_json(flags: &[String]) -> String {
    stdout_of(&pushgrasp(&with(
        &["plan", "--json", "--in-process"],
        flags,
    )))
}

/// What `request --json --station NAME` prints for `flags`.
fn request_json(name: &str, flags: &[String]) -> String {
    stdout_of(&pushgrasp(&with(
        &["request", "--json", "--station", name],
        flags,
    )))
}

fn with<'a>(base: &'a [&'a str], flags: &'a [String]) -> Vec<&'a str> {
    let mut v = base.to_vec();
    v.extend(flags.iter().map(String::as_str));
    v
}

fn http_json(
    method: &str,
    url: &str,
    body: Option<&str>,
) -> (u16, Option<String>, serde_json::Value) {
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .build()
        .into();
    let mut response = match (method, body) {
        ("POST", Some(body)) => agent
            .post(url)
            .header("Content-Type", "application/json")
            .send(body)
            .unwrap(),
        ("DELETE", _) => agent.delete(url).call().unwrap(),
        _ => agent.get(url).call().unwrap(),
    };
    let status = response.status().as_u16();
    let retry = response
        .headers()
        .get("retry-after")
        .and_then(|v| v.to_str().ok())
        .map(str::to_string);
    let text = response.body_mut().read_to_string().unwrap();
    let value = serde_json::from_str(&text).unwrap_or(serde_json::Value::String(text));
    (status, retry, value)
}

#[test]
fn a_station_starts_answers_health_and_metrics_and_stops_without_leftovers() {
    let station = StationProcess::start("life", &["--http", "127.0.0.1:0"]);
    let (status, _, body) = http_json("GET", &format!("{}/healthz", station.url()), None);
    assert_eq!(status, 200, "{body}");
    let o = pushgrasp(&["station", "status", "--name", &station.name, "--json"]);
    let status: serde_json::Value = serde_json::from_str(&stdout_of(&o)).unwrap();
    assert_eq!(status["name"], station.name.as_str());
    assert_eq!(status["queue_capacity"], 64);
    assert_eq!(status["http"], station.url().trim_start_matches("http://"));
    let (code, _, metrics) = http_json("GET", &format!("{}/metrics", station.url()), None);
    assert_eq!(code, 200);
    let metrics = metrics.as_str().unwrap().to_string();
    assert!(
        metrics.contains("pushgrasp_station_queue_depth"),
        "{metrics}"
    );
    assert_eq!(station.terminate(), 143);
}

/// A request to a station that does not run says so (exit 1) and leaves nothing in shared
/// memory: the client made the station's domain to look for it and removes it again.
#[test]
fn a_request_to_no_station_says_so_and_leaves_no_shared_memory() {
    let name = station_name("absent");
    let out = pushgrasp(&["request", "--station", &name, "--shape", "plug"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!("no station `{name}` is running")),
        "{stderr}"
    );
    assert_no_leftovers(&name);
}

#[test]
fn an_iceoryx2_request_equals_plan_json_and_a_repeat_comes_from_the_cache() {
    let dir = temp_dir("ipc");
    let flags = part_and_flags(&dir);
    let station = StationProcess::start("ipc", &[]);
    let plan = plan_json(&flags);
    let request = request_json(&station.name, &flags);
    assert_eq!(comparable(&request), comparable(&plan));
    let first: serde_json::Value = serde_json::from_str(&request).unwrap();
    assert_eq!(first["station"]["cached"], false);
    // The same part, parameters and seed again: from the cache, the same result.
    let again = request_json(&station.name, &flags);
    let second: serde_json::Value = serde_json::from_str(&again).unwrap();
    assert_eq!(second["station"]["cached"], true);
    assert_eq!(second["station"]["run_id"], first["station"]["run_id"]);
    assert_eq!(comparable(&again), comparable(&plan));
    // The text is plan's text (but for its last line, the time taken).
    let plan_text = stdout_of(&pushgrasp(&with(&["plan", "--in-process", "-q"], &flags)));
    let text = stdout_of(&pushgrasp(&with(
        &["request", "--station", &station.name],
        &flags,
    )));
    let untimed = |t: &str| -> Vec<String> {
        t.lines()
            .filter(|l| !l.starts_with("time "))
            .map(str::to_string)
            .collect()
    };
    assert_eq!(untimed(&text), untimed(&plan_text));
    assert!(text.lines().any(|l| l.starts_with("time ")), "{text}");
    let answered = station.events_of("answered");
    assert!(
        answered.iter().any(|e| e["data"]["outcome"] == "cached"),
        "{answered:?}"
    );
    assert_eq!(station.terminate(), 143);
}

#[test]
fn a_cad_outline_through_the_station_equals_plan_of_the_outline() {
    let outline = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/bracket.svg");
    let flags: Vec<String> = ["--outline", outline, "-n", "20", "--seed", "4"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let station = StationProcess::start("outline", &[]);
    let plan = plan_json(&flags);
    let request = request_json(&station.name, &flags);
    assert_eq!(comparable(&request), comparable(&plan));
    // The station planned the part in the outline's millimetres.
    let document: serde_json::Value = serde_json::from_str(&request).unwrap();
    assert_eq!(document["shape"]["units"], "mm", "{document}");
    assert_eq!(station.terminate(), 143);
}

#[test]
fn an_http_request_equals_plan_json_and_its_run_can_be_fetched() {
    let dir = temp_dir("http");
    let flags = part_and_flags(&dir);
    let station = StationProcess::start("http", &["--http", "127.0.0.1:0"]);
    let plan = plan_json(&flags);
    let request = stdout_of(&pushgrasp(&with(
        &["request", "--json", "--url", station.url()],
        &flags,
    )));
    assert_eq!(comparable(&request), comparable(&plan));
    let answer: serde_json::Value = serde_json::from_str(&request).unwrap();
    let run_id = answer["station"]["run_id"].as_str().unwrap();
    let (status, _, stored) =
        http_json("GET", &format!("{}/v1/runs/{run_id}", station.url()), None);
    assert_eq!(status, 200, "{stored}");
    assert_eq!(stored["type"], "planned");
    let mut result = answer.clone();
    result.as_object_mut().unwrap().remove("station");
    assert_eq!(stored["result"], result);
    let (status, _, _) = http_json(
        "GET",
        &format!("{}/v1/runs/nothing-here", station.url()),
        None,
    );
    assert_eq!(status, 404);
    let (_, _, metrics) = http_json("GET", &format!("{}/metrics", station.url()), None);
    let metrics = metrics.as_str().unwrap().to_string();
    assert!(
        metrics
            .contains(r#"pushgrasp_station_requests_total{interface="http",outcome="planned"} 1"#),
        "{metrics}"
    );
    assert!(
        metrics.contains("pushgrasp_station_latency_seconds_bucket"),
        "{metrics}"
    );
    assert_eq!(station.terminate(), 143);
}

#[test]
fn bad_requests_get_plans_error_class_and_the_station_goes_on() {
    let station = StationProcess::start("bad", &["--http", "127.0.0.1:0"]);
    // Garbage bytes on the iceoryx2 service.
    let client = pushgrasp_station::ipc::StationClient::connect(&station.name).unwrap();
    for garbage in [&b"garbage"[..], b"", &[0xff; 64][..]] {
        let bytes = client.call_bytes(garbage, Duration::from_secs(30)).unwrap();
        let answer: StationResponse = pushgrasp_station::wire::from_cbor(&bytes).unwrap();
        let StationResponse::Error { kind, code, .. } = answer else {
            panic!("{answer:?}");
        };
        assert_eq!(kind, pushgrasp_station::ErrorKind::BadRequest);
        assert_eq!(code, 3);
    }
    // A self-intersecting polygon: the message plan gives, exit code 3.
    let dir = temp_dir("bad");
    let bowtie = dir.join("bowtie.json");
    std::fs::write(
        &bowtie,
        r#"{"vertices": [[0,0],[100,100],[100,0],[0,100]]}"#,
    )
    .unwrap();
    let plan = pushgrasp(&[
        "plan",
        "--in-process",
        "--polygon",
        bowtie.to_str().unwrap(),
    ]);
    assert_eq!(plan.status.code(), Some(3));
    let plan_message = String::from_utf8_lossy(&plan.stderr).to_string();
    let core = plan_message.trim().rsplit(": ").next().unwrap().to_string();
    let (status, _, answer) = http_json(
        "POST",
        &format!("{}/v1/plan", station.url()),
        Some(r#"{"shape": {"vertices": [[0,0],[100,100],[100,0],[0,100]]}}"#),
    );
    assert_eq!(status, 422, "{answer}");
    assert_eq!(answer["code"], 3);
    assert!(
        answer["message"].as_str().unwrap().ends_with(&core),
        "{answer} vs {plan_message}"
    );
    // A parameter plan rejects, and an unreadable photo.
    let (status, _, answer) = http_json(
        "POST",
        &format!("{}/v1/plan", station.url()),
        Some(r#"{"params": {"stop": "windo"}}"#),
    );
    assert_eq!(
        (status, answer["code"].clone()),
        (422, 3.into()),
        "{answer}"
    );
    let (status, _, answer) = http_json(
        "POST",
        &format!("{}/v1/plan", station.url()),
        Some(r#"{"image": {"bytes": "bm90IGFuIGltYWdl"}}"#),
    );
    assert_eq!(
        (status, answer["code"].clone()),
        (422, 3.into()),
        "{answer}"
    );
    let (status, _, _) = http_json("POST", &format!("{}/v1/plan", station.url()), Some("{nope"));
    assert_eq!(status, 400);
    // ... and the station still plans.
    let answer = client
        .call(
            &StationRequest::Plan(Box::new(pushgrasp_station::PlanCall {
                builtin: Some("plug".into()),
                params: pushgrasp_station::PlanParameters {
                    perturbations: Some(5),
                    ..Default::default()
                },
                ..Default::default()
            })),
            Duration::from_secs(60),
        )
        .unwrap();
    assert!(
        matches!(answer, StationResponse::Planned { .. }),
        "{answer:?}"
    );
    drop(client);
    assert_eq!(station.terminate(), 143);
}

/// A request that runs for many seconds on one worker (stopped by the test).
fn long_call(request_id: &str) -> String {
    format!(
        r#"{{"request_id": "{request_id}", "builtin": "plug", "params": {{"perturbations": 2000000}}}}"#
    )
}

fn wait_for(what: &str, mut condition: impl FnMut() -> bool) {
    let start = Instant::now();
    while !condition() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "waited for {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_full_queue_answers_busy_at_once_and_cancel_ends_queued_and_running_requests() {
    let station = StationProcess::start("busy", &["--http", "127.0.0.1:0", "--queue", "1"]);
    let url = station.url().to_string();
    let spawn = |id: &'static str| {
        let url = url.clone();
        std::thread::spawn(move || {
            http_json("POST", &format!("{url}/v1/plan"), Some(&long_call(id)))
        })
    };
    let running = spawn("long-1");
    wait_for("the first request to run", || {
        let (_, _, s) = http_json("GET", &format!("{url}/v1/status"), None);
        s["running"] == "long-1"
    });
    let queued = spawn("long-2");
    wait_for("the second request to wait", || {
        let (_, _, s) = http_json("GET", &format!("{url}/v1/status"), None);
        s["queued"] == 1
    });
    let start = Instant::now();
    let (status, retry, answer) = http_json(
        "POST",
        &format!("{url}/v1/plan"),
        Some(&long_call("long-3")),
    );
    assert!(
        start.elapsed() < Duration::from_secs(5),
        "busy took {:?}",
        start.elapsed()
    );
    assert_eq!(status, 503, "{answer}");
    assert_eq!(retry.as_deref(), Some("1"));
    assert_eq!(answer["kind"], "busy");
    // Cancel the queued one (HTTP) and the running one (the command-line client, iceoryx2).
    let (status, _, answer) = http_json("DELETE", &format!("{url}/v1/plan/long-2"), None);
    assert_eq!(
        (status, answer["found"].clone()),
        (200, true.into()),
        "{answer}"
    );
    let (status, _, answer) = queued.join().unwrap();
    assert_eq!(
        (status, answer["kind"].clone()),
        (409, "cancelled".into()),
        "{answer}"
    );
    let o = pushgrasp(&["request", "--station", &station.name, "--cancel", "long-1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (status, _, answer) = running.join().unwrap();
    assert_eq!(
        (status, answer["kind"].clone()),
        (409, "cancelled".into()),
        "{answer}"
    );
    let o = pushgrasp(&["request", "--station", &station.name, "--cancel", "long-1"]);
    assert_eq!(o.status.code(), Some(3), "nothing left to cancel");
    assert_eq!(station.terminate(), 143);
}

#[test]
fn a_deadline_answers_the_best_result_so_far_marked_as_such_and_it_replays() {
    let dir = temp_dir("deadline");
    let runs = dir.join("runs");
    let station = StationProcess::start("deadline", &["--record", runs.to_str().unwrap()]);
    let start = Instant::now();
    let o = pushgrasp(&[
        "request",
        "--json",
        "--station",
        &station.name,
        "--shape",
        "plug",
        "-n",
        "2000000",
        "--deadline-ms",
        "400",
    ]);
    let answer: serde_json::Value = serde_json::from_str(&stdout_of(&o)).unwrap();
    assert!(
        start.elapsed() < Duration::from_secs(30),
        "{:?}",
        start.elapsed()
    );
    // The normal plan document of what was folded by the deadline.
    assert_eq!(answer["station"]["deadline_hit"], true, "{answer}");
    let done = answer["perturbations"].as_u64().unwrap();
    assert!(done < 2_000_000, "{answer}");
    assert!(answer["best"].is_object(), "{answer}");
    assert_eq!(answer["params"]["perturbations"], 2_000_000, "{answer}");
    // Recorded as stopped by the deadline, and the recording replays exactly.
    let run_dir = answer["station"]["run_dir"].as_str().unwrap();
    let o = pushgrasp(&["replay", run_dir, "--verify"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let answered = station.events_of("answered");
    assert!(
        answered.iter().any(|e| e["data"]["outcome"] == "deadline"),
        "{answered:?}"
    );
    assert_eq!(station.terminate(), 143);
}

#[test]
fn sigterm_with_a_request_in_flight_answers_it_and_finishes_the_recording() {
    let dir = temp_dir("sigterm");
    let runs = dir.join("runs");
    let station = StationProcess::start(
        "term",
        &["--http", "127.0.0.1:0", "--record", runs.to_str().unwrap()],
    );
    let url = station.url().to_string();
    let in_flight = {
        let url = url.clone();
        std::thread::spawn(move || {
            http_json("POST", &format!("{url}/v1/plan"), Some(&long_call("t-1")))
        })
    };
    wait_for("the request to run", || {
        let (_, _, s) = http_json("GET", &format!("{url}/v1/status"), None);
        s["running"] == "t-1"
    });
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(station.terminate(), 143);
    let (status, _, answer) = in_flight.join().unwrap();
    assert_eq!(status, 409, "{answer}");
    assert_eq!(answer["kind"], "cancelled");
    // Every log of the cancelled run is a complete MCAP file.
    let run_dirs: Vec<PathBuf> = std::fs::read_dir(&runs)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    assert_eq!(run_dirs.len(), 1, "{run_dirs:?}");
    let logs: Vec<PathBuf> = std::fs::read_dir(&run_dirs[0])
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    assert!(!logs.is_empty());
    for log in logs {
        let o = pushgrasp(&["log", "info", log.to_str().unwrap()]);
        assert!(
            o.status.success(),
            "{}: {}",
            log.display(),
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

#[test]
fn retain_keeps_the_last_n_run_directories_and_they_replay() {
    let dir = temp_dir("retain");
    let runs = dir.join("runs");
    let station = StationProcess::start(
        "retain",
        &["--record", runs.to_str().unwrap(), "--retain", "2"],
    );
    let mut run_ids = Vec::new();
    for seed in 1..=4 {
        let seed = seed.to_string();
        let o = pushgrasp(&[
            "request",
            "--json",
            "--station",
            &station.name,
            "-n",
            "8",
            "--seed",
            &seed,
        ]);
        let answer: serde_json::Value = serde_json::from_str(&stdout_of(&o)).unwrap();
        run_ids.push(answer["station"]["run_id"].as_str().unwrap().to_string());
    }
    let mut kept: Vec<String> = std::fs::read_dir(&runs)
        .unwrap()
        .flatten()
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .collect();
    kept.sort();
    assert_eq!(kept, run_ids[2..].to_vec());
    let o = pushgrasp(&[
        "replay",
        runs.join(&run_ids[3]).to_str().unwrap(),
        "--verify",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(station.terminate(), 143);
}

/// The interpreter with the iceoryx2 and cbor2 packages (`.ci/run` sets PUSHGRASP_PYTHON).
fn python() -> Option<PathBuf> {
    let candidate = std::env::var_os("PUSHGRASP_PYTHON").map(PathBuf::from)?;
    let ok = Command::new(&candidate)
        .args(["-c", "import iceoryx2, cbor2"])
        .output()
        .is_ok_and(|o| o.status.success());
    ok.then_some(candidate)
}

#[test]
fn the_python_client_gets_the_same_answer_as_plan() {
    let Some(python) = python() else {
        assert!(
            std::env::var("CI").is_err(),
            "CI=true but PUSHGRASP_PYTHON has no iceoryx2 and cbor2"
        );
        eprintln!("skipped: set PUSHGRASP_PYTHON to a Python with iceoryx2 and cbor2");
        return;
    };
    let dir = temp_dir("python");
    let part = dir.join("part.json");
    std::fs::write(&part, pushgrasp_shapes::builtin_json("t_bracket").unwrap()).unwrap();
    let station = StationProcess::start("python", &[]);
    let client = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/python/station_client.py");
    let o = Command::new(python)
        .arg(client)
        .args([
            "--station",
            &station.name,
            "--polygon",
            part.to_str().unwrap(),
        ])
        .args(["--seed", "4", "--param", "perturbations=30"])
        .output()
        .unwrap();
    let answer = stdout_of(&o);
    let plan = stdout_of(&pushgrasp(&[
        "plan",
        "--json",
        "--in-process",
        "--polygon",
        part.to_str().unwrap(),
        "--seed",
        "4",
        "-n",
        "30",
    ]));
    assert_eq!(comparable(&answer), comparable(&plan));
    assert_eq!(station.terminate(), 143);
}

/// `station status --json` of a running station.
fn status_of(name: &str) -> serde_json::Value {
    serde_json::from_str(&stdout_of(&pushgrasp(&[
        "station", "status", "--name", name, "--json",
    ])))
    .unwrap()
}

/// The pid of the station's stage process `label` (`perturb`, `worker-0`, ...).
fn stage_pid(name: &str, label: &str) -> u32 {
    let status = status_of(name);
    let processes = status["processes"].as_array().unwrap();
    let found = processes.iter().find(|p| p["name"] == label);
    found.unwrap_or_else(|| panic!("no {label} in {status}"))["pid"]
        .as_u64()
        .unwrap() as u32
}

fn sigkill(pid: u32) {
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(pid as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .unwrap();
}

fn metric(url: &str, name: &str) -> f64 {
    let (_, _, text) = http_json("GET", &format!("{url}/metrics"), None);
    let text = text.as_str().unwrap().to_string();
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' '))
        .unwrap_or_else(|| panic!("no {name} in {text}"))
        .trim()
        .parse()
        .unwrap()
}

#[test]
fn the_station_runs_on_warm_stage_processes_that_stay_up() {
    let station = StationProcess::start("warm", &["--workers", "2"]);
    let status = status_of(&station.name);
    assert_eq!(status["backend"], "warm", "{status}");
    let names: Vec<&str> = status["processes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    for label in ["contour", "perturb", "aggregate", "worker-0", "worker-1"] {
        assert!(names.contains(&label), "{status}");
    }
    let before = stage_pid(&station.name, "aggregate");
    for seed in ["1", "2"] {
        let o = pushgrasp(&[
            "request",
            "--station",
            &station.name,
            "-n",
            "10",
            "--seed",
            seed,
        ]);
        stdout_of(&o);
    }
    assert_eq!(stage_pid(&station.name, "aggregate"), before);
    assert_eq!(status_of(&station.name)["restarts"], 0);
    assert_eq!(station.terminate(), 143);
}

#[test]
fn a_worker_killed_during_a_request_is_restarted_and_the_answer_is_unchanged() {
    let station = StationProcess::start("wkill", &["--workers", "2", "--http", "127.0.0.1:0"]);
    let flags: Vec<String> = ["--shape", "l_bracket", "-n", "20000", "--seed", "5"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let plan = plan_json(&flags);
    let victim = stage_pid(&station.name, "worker-0");
    let name = station.name.clone();
    let request = {
        let flags = flags.clone();
        std::thread::spawn(move || {
            pushgrasp(&with(
                &[
                    "request",
                    "--json",
                    "--request-id",
                    "wk-1",
                    "--station",
                    &name,
                ],
                &flags,
            ))
        })
    };
    wait_for("the request to run", || {
        status_of(&station.name)["running"] == "wk-1"
    });
    std::thread::sleep(Duration::from_millis(100));
    sigkill(victim);
    let answer = stdout_of(&request.join().unwrap());
    assert_eq!(comparable(&answer), comparable(&plan));
    // The restart happened during this request: its event names it.
    let restarts = station.events_of("restart");
    assert!(
        restarts.iter().any(|e| e["data"]["request_id"] == "wk-1"),
        "the worker was not replaced during the request: {restarts:?}"
    );
    assert!(status_of(&station.name)["restarts"].as_u64().unwrap() >= 1);
    assert!(metric(station.url(), "pushgrasp_station_restarts") >= 1.0);
    // The answer goes out before the pipeline settles and the status takes the new pids.
    wait_for("the restarted worker in the status", || {
        stage_pid(&station.name, "worker-0") != victim
    });
    assert_eq!(station.terminate(), 143);
}

#[test]
fn perturb_killed_between_requests_the_next_request_is_served_identically() {
    let dir = temp_dir("pkill");
    let flags = part_and_flags(&dir);
    let station = StationProcess::start("pkill", &["--workers", "2", "--cache", "0"]);
    let plan = plan_json(&flags);
    let ask = || request_json(&station.name, &flags);
    assert_eq!(comparable(&ask()), comparable(&plan));
    let victim = stage_pid(&station.name, "perturb");
    sigkill(victim);
    assert_eq!(comparable(&ask()), comparable(&plan));
    // As above: the status takes the new pid once the pipeline has settled.
    wait_for("the restarted perturb stage in the status", || {
        stage_pid(&station.name, "perturb") != victim
    });
    assert!(status_of(&station.name)["restarts"].as_u64().unwrap() >= 1);
    assert_eq!(station.terminate(), 143);
}

#[test]
fn past_its_restart_limit_the_station_reports_unhealthy_with_the_reason() {
    let station =
        StationProcess::start("limit", &["--restart-limit", "1", "--http", "127.0.0.1:0"]);
    let url = station.url().to_string();
    for _ in 0..2 {
        let victim = stage_pid(&station.name, "perturb");
        sigkill(victim);
        wait_for("the perturb stage to be replaced or given up", || {
            let status = status_of(&station.name);
            !status["problem"].is_null()
                || status["processes"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|p| p["name"] == "perturb" && p["pid"] != victim)
        });
    }
    let (status, _, body) = http_json("GET", &format!("{url}/healthz"), None);
    assert_eq!(status, 503, "{body}");
    assert!(body.as_str().unwrap().contains("restarts"), "{body}");
    // A request is answered with the reason, not left hanging.
    let o = pushgrasp(&["request", "--station", &station.name, "-n", "5"]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("restarts"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(station.terminate(), 143);
}

#[test]
fn an_adaptive_request_equals_plan_with_the_same_policy() {
    let station = StationProcess::start("policy", &["--workers", "2"]);
    let flags: Vec<String> = [
        "--shape",
        "plug",
        "-n",
        "200",
        "--seed",
        "3",
        "--policy",
        "prune:delta=0.1",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let plan = plan_json(&flags);
    let request = request_json(&station.name, &flags);
    assert_eq!(comparable(&request), comparable(&plan));
    let answer: serde_json::Value = serde_json::from_str(&request).unwrap();
    assert!(answer["allocation"].is_object(), "{answer}");
    let used = answer["evaluations"].as_u64().unwrap();
    assert!(
        used < answer["fixed_evaluations"].as_u64().unwrap(),
        "{answer}"
    );
    assert_eq!(station.terminate(), 143);
}
