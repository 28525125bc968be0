//! `pushgrasp bench --station`: latency of one-shot `plan` against a station request over
//! iceoryx2 and over HTTP, sequential and with concurrent clients; `--soak N`: N sequential
//! requests with the station's resident memory, each answer compared with one-shot `plan`'s;
//! `--kill-workers K`: K worker processes SIGKILLed at random moments during the soak.

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use pushgrasp_processes::procinfo::resident_kib;
use pushgrasp_station::{PlanCall, StationRequest, StationResponse};

/// The longest one request may take (a planned request takes milliseconds; a station that
/// stops answering fails the bench instead of hanging it).
const REQUEST_LIMIT: Duration = Duration::from_secs(60);

/// A station child process for the bench (killed when dropped).
struct BenchStation {
    child: Child,
    name: String,
    http: String,
}

impl BenchStation {
    /// Starts the station; its JSON Lines event log goes to `event_log` (kept when the bench
    /// fails, to see what the station did).
    fn start(
        exe: &std::path::Path,
        workers: usize,
        restart_limit: usize,
        event_log: &std::path::Path,
    ) -> Result<BenchStation> {
        let name = format!("bench-{}", std::process::id());
        let mut child = Command::new(exe)
            .args(["station", "--name", &name, "--http", "127.0.0.1:0"])
            .args([
                "--cache",
                "0",
                "--queue",
                "64",
                "--workers",
                &workers.to_string(),
                "--restart-limit",
                &restart_limit.to_string(),
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .context("starting the station")?;
        let stderr = child.stderr.take().context("the station's stderr")?;
        let mut log = std::fs::File::create(event_log)
            .with_context(|| format!("creating {}", event_log.display()))?;
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut sent = false;
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let _ = writeln!(log, "{line}");
                if !sent
                    && let Ok(v) = serde_json::from_str::<serde_json::Value>(&line)
                    && v["type"] == "listening"
                {
                    let _ = tx.send(v["data"]["http"].as_str().unwrap_or_default().to_string());
                    sent = true;
                }
            }
        });
        let http = rx
            .recv_timeout(Duration::from_secs(60))
            .context("the station did not start listening")?;
        Ok(BenchStation {
            child,
            name,
            http: format!("http://{http}"),
        })
    }

    fn rss_kib(&self) -> Option<u64> {
        resident_kib(self.child.id())
    }

    /// The resident memory of the station and of its stage processes together.
    fn total_rss_kib(&self, client: &pushgrasp_station::ipc::StationClient) -> Option<u64> {
        let stages = match client.call(&StationRequest::Status, Duration::from_secs(10)) {
            Ok(StationResponse::Status(status)) => status.processes,
            _ => return None,
        };
        let stages: u64 = stages.iter().filter_map(|p| resident_kib(p.pid)).sum();
        Some(self.rss_kib()? + stages)
    }
}

impl BenchStation {
    fn stop(mut self) -> Result<()> {
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(self.child.id() as i32),
            nix::sys::signal::Signal::SIGTERM,
        )?;
        self.child.wait()?;
        Ok(())
    }
}

impl Drop for BenchStation {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (p * (sorted.len() - 1) as f64).round() as usize;
    sorted[rank.min(sorted.len() - 1)]
}

#[derive(Debug, serde::Serialize)]
struct Row {
    what: String,
    clients: usize,
    requests: usize,
    p50_ms: f64,
    p99_ms: f64,
    requests_per_second: f64,
}

fn row(what: &str, clients: usize, mut latencies: Vec<f64>, wall: Duration) -> Row {
    latencies.sort_by(f64::total_cmp);
    Row {
        what: what.to_string(),
        clients,
        requests: latencies.len(),
        p50_ms: percentile(&latencies, 0.5),
        p99_ms: percentile(&latencies, 0.99),
        requests_per_second: latencies.len() as f64 / wall.as_secs_f64(),
    }
}

fn call_of(part: &serde_json::Value) -> StationRequest {
    StationRequest::Plan(Box::new(PlanCall {
        shape: Some(part.clone()),
        ..PlanCall::default()
    }))
}

fn ipc_once(
    client: &pushgrasp_station::ipc::StationClient,
    request: &StationRequest,
) -> Result<f64> {
    ipc_answer(client, request).map(|(ms, _)| ms)
}

/// One request: its latency (ms) and the `plan --json` document of the answer.
fn ipc_answer(
    client: &pushgrasp_station::ipc::StationClient,
    request: &StationRequest,
) -> Result<(f64, serde_json::Value)> {
    let start = Instant::now();
    match client.call(request, REQUEST_LIMIT)? {
        StationResponse::Planned { result, .. } => {
            Ok((start.elapsed().as_secs_f64() * 1000.0, result))
        }
        other => bail!("the station answered {other:?}"),
    }
}

/// A small deterministic generator for the kill schedule (splitmix64).
struct Moments(u64);

impl Moments {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
}

/// The station's worker processes (from its status).
fn worker_pids(client: &pushgrasp_station::ipc::StationClient) -> Vec<u32> {
    match client.call(&StationRequest::Status, Duration::from_secs(10)) {
        Ok(StationResponse::Status(status)) => status
            .processes
            .iter()
            .filter(|p| p.name.starts_with("worker-"))
            .map(|p| p.pid)
            .collect(),
        _ => Vec::new(),
    }
}

/// Kills `kills` random workers of station `name`, each while the request of a random index
/// (counted by `done`) of the `soak` runs, at a random moment within it; returns the kills
/// that hit a live process.
fn kill_workers(
    name: &str,
    kills: usize,
    soak: usize,
    seed: u64,
    done: &AtomicUsize,
    over: &AtomicBool,
) -> Result<usize> {
    let client = pushgrasp_station::ipc::StationClient::connect(name)?;
    let mut moments = Moments(seed);
    let mut schedule: Vec<usize> = (0..kills)
        .map(|_| moments.below(soak as u64) as usize)
        .collect();
    schedule.sort_unstable();
    let mut hit = 0;
    for at in schedule {
        while done.load(Ordering::Relaxed) < at {
            if over.load(Ordering::Relaxed) {
                return Ok(hit);
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        // Somewhere inside the request (a warm request takes a few milliseconds).
        std::thread::sleep(Duration::from_micros(moments.below(4000)));
        let pids = worker_pids(&client);
        if pids.is_empty() {
            continue;
        }
        let victim = pids[moments.below(pids.len() as u64) as usize];
        let killed = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(victim as i32),
            nix::sys::signal::Signal::SIGKILL,
        );
        if killed.is_ok() {
            hit += 1;
        }
    }
    Ok(hit)
}

fn http_once(agent: &ureq::Agent, url: &str, body: &str) -> Result<f64> {
    let start = Instant::now();
    let mut response = agent
        .post(&format!("{url}/v1/plan"))
        .header("Content-Type", "application/json")
        .send(body)?;
    let text = response.body_mut().read_to_string()?;
    if response.status() != 200 {
        bail!("HTTP {}: {text}", response.status());
    }
    Ok(start.elapsed().as_secs_f64() * 1000.0)
}

/// What `bench --station` measures.
pub struct Settings {
    /// Requests per measurement.
    pub requests: usize,
    /// Sequential requests of the soak (0: none).
    pub soak: usize,
    /// Worker processes SIGKILLed during the soak.
    pub kill_workers: usize,
    /// The station's `--workers`.
    pub workers: usize,
    pub json: bool,
}

/// Runs the bench.
pub fn run(settings: &Settings) -> Result<()> {
    let &Settings {
        requests,
        soak,
        kill_workers: kills,
        workers,
        json,
    } = settings;
    let exe = std::env::current_exe().context("locating the pushgrasp executable")?;
    let dir = std::env::temp_dir().join(format!("pushgrasp-bench-station-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let part_path = dir.join("l_bracket.json");
    let part_text = pushgrasp_shapes::builtin_json("l_bracket").context("the l_bracket")?;
    std::fs::write(&part_path, part_text)?;
    let part: serde_json::Value = serde_json::from_str(part_text)?;
    let mut rows = Vec::new();
    // One-shot plan (stage processes, as `plan` runs by default).
    let mut latencies = Vec::new();
    let mut reference = None;
    let start = Instant::now();
    eprintln!("bench: {} one-shot plans", requests.min(50));
    for _ in 0..requests.min(50) {
        let t = Instant::now();
        let o = Command::new(&exe)
            .args(["plan", "--json", "-q", "--polygon"])
            .arg(&part_path)
            .args(["--workers", &workers.to_string()])
            .output()?;
        if !o.status.success() {
            bail!("plan failed: {}", String::from_utf8_lossy(&o.stderr));
        }
        latencies.push(t.elapsed().as_secs_f64() * 1000.0);
        if reference.is_none() {
            reference = Some(pushgrasp_station::wire::comparable_result(
                serde_json::from_slice(&o.stdout)?,
            ));
        }
    }
    rows.push(row("one-shot plan", 1, latencies, start.elapsed()));
    let reference = reference.context("no one-shot plan ran")?;
    // Room for every kill within a minute, beyond the usual limit.
    let event_log = dir.join("station-events.jsonl");
    let station = BenchStation::start(&exe, workers, 20 + kills, &event_log)?;
    let measured = measure_station(&station, &part, &reference, requests, soak, kills);
    station.stop()?;
    let (rows_of_station, soak_report) = measured
        .with_context(|| format!("the station's event log is kept in {}", event_log.display()))?;
    rows.extend(rows_of_station);
    let _ = std::fs::remove_dir_all(&dir);
    if json {
        println!(
            "{}",
            serde_json::json!({ "rows": rows, "soak": soak_report, "workers": workers })
        );
        return Ok(());
    }
    println!(
        "l_bracket from a polygon file, default parameters, {workers} worker process(es) of the warm backend, no cache"
    );
    println!(
        "{:<20} {:>7} {:>8} {:>9} {:>9} {:>10}",
        "", "clients", "requests", "p50 ms", "p99 ms", "req/s"
    );
    for r in &rows {
        println!(
            "{:<20} {:>7} {:>8} {:>9.2} {:>9.2} {:>10.1}",
            r.what, r.clients, r.requests, r.p50_ms, r.p99_ms, r.requests_per_second
        );
    }
    if let Some(s) = soak_report {
        println!("soak: {s}");
    }
    Ok(())
}

/// The station's rows (sequential and concurrent clients over each interface) and the soak.
fn measure_station(
    station: &BenchStation,
    part: &serde_json::Value,
    reference: &serde_json::Value,
    requests: usize,
    soak: usize,
    kills: usize,
) -> Result<(Vec<Row>, Option<serde_json::Value>)> {
    let mut rows = Vec::new();
    let request = call_of(part);
    let body = match &request {
        StationRequest::Plan(call) => serde_json::to_string(call)?,
        _ => unreachable!("a plan request"),
    };
    for clients in [1usize, 4, 16] {
        for over_http in [false, true] {
            let per_client = requests.div_ceil(clients);
            eprintln!(
                "bench: {} station requests over {} from {clients} client(s)",
                per_client * clients,
                if over_http { "HTTP" } else { "iceoryx2" }
            );
            let start = Instant::now();
            let latencies: Vec<f64> = std::thread::scope(|scope| -> Result<Vec<f64>> {
                let handles: Vec<_> = (0..clients)
                    .map(|_| {
                        let (name, url, request, body) =
                            (&station.name, &station.http, &request, &body);
                        scope.spawn(move || -> Result<Vec<f64>> {
                            let mut out = Vec::with_capacity(per_client);
                            if over_http {
                                let agent: ureq::Agent = ureq::Agent::config_builder()
                                    .http_status_as_error(false)
                                    .timeout_global(Some(REQUEST_LIMIT))
                                    .build()
                                    .into();
                                for _ in 0..per_client {
                                    out.push(http_once(&agent, url, body)?);
                                }
                            } else {
                                let client = pushgrasp_station::ipc::StationClient::connect(name)?;
                                for _ in 0..per_client {
                                    out.push(ipc_once(&client, request)?);
                                }
                            }
                            Ok(out)
                        })
                    })
                    .collect();
                let mut all = Vec::new();
                for h in handles {
                    all.extend(
                        h.join()
                            .map_err(|_| anyhow::anyhow!("a client panicked"))??,
                    );
                }
                Ok(all)
            })?;
            let what = if over_http {
                "station, HTTP"
            } else {
                "station, iceoryx2"
            };
            rows.push(row(what, clients, latencies, start.elapsed()));
        }
    }
    let mut soak_report = None;
    if soak > 0 {
        let client = pushgrasp_station::ipc::StationClient::connect(&station.name)?;
        let (mut failed, mut identical, mut latencies) = (0usize, 0usize, Vec::new());
        let (mut rss_after_500, mut total_after_500) = (None, None);
        let seed = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(1, |d| d.as_nanos() as u64);
        let done = Arc::new(AtomicUsize::new(0));
        let over = Arc::new(AtomicBool::new(false));
        let killer = (kills > 0).then(|| {
            let (name, done, over) = (station.name.clone(), done.clone(), over.clone());
            std::thread::spawn(move || kill_workers(&name, kills, soak, seed, &done, &over))
        });
        let start = Instant::now();
        eprintln!("bench: soak of {soak} requests, {kills} worker kill(s)");
        for i in 0..soak {
            match ipc_answer(&client, &request) {
                Ok((ms, answer)) => {
                    latencies.push(ms);
                    if pushgrasp_station::wire::comparable_result(answer) == *reference {
                        identical += 1;
                    }
                }
                Err(_) => failed += 1,
            }
            done.store(i + 1, Ordering::Relaxed);
            if i + 1 == 500.min(soak) {
                rss_after_500 = station.rss_kib();
                total_after_500 = station.total_rss_kib(&client);
            }
        }
        over.store(true, Ordering::Relaxed);
        let killed = match killer {
            Some(k) => k
                .join()
                .map_err(|_| anyhow::anyhow!("the killer thread panicked"))??,
            None => 0,
        };
        let restarts = match client.call(&StationRequest::Status, Duration::from_secs(10)) {
            Ok(StationResponse::Status(s)) => Some(s.restarts),
            _ => None,
        };
        let rss_end = station.rss_kib();
        let total_end = station.total_rss_kib(&client);
        let growth = match (rss_after_500, rss_end) {
            (Some(a), Some(b)) if a > 0 => Some(100.0 * (b as f64 - a as f64) / a as f64),
            _ => None,
        };
        let r = row("soak, iceoryx2", 1, latencies, start.elapsed());
        soak_report = Some(serde_json::json!({
            "requests": soak, "failed": failed, "identical_to_plan": identical,
            "workers_killed": killed, "station_restarts": restarts, "kill_seed": seed,
            "rss_kib_after_500": rss_after_500,
            "rss_kib_end": rss_end, "rss_growth_percent": growth,
            "with_stage_processes_rss_kib_after_500": total_after_500,
            "with_stage_processes_rss_kib_end": total_end,
            "p50_ms": r.p50_ms, "p99_ms": r.p99_ms, "requests_per_second": r.requests_per_second,
        }));
    }
    Ok((rows, soak_report))
}
