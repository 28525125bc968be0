//! `pushgrasp bench --station`: latency of one-shot `plan` against a station request over
//! iceoryx2 and over HTTP, sequential and with concurrent clients; `--soak N`: N sequential
//! requests with the station's resident memory.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use pushgrasp_station::{PlanCall, StationRequest, StationResponse};

/// A station child process for the bench (killed when dropped).
struct BenchStation {
    child: Child,
    name: String,
    http: String,
}

impl BenchStation {
    fn start(exe: &std::path::Path, workers: usize) -> Result<BenchStation> {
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
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .context("starting the station")?;
        let stderr = child.stderr.take().context("the station's stderr")?;
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut sent = false;
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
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
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).ok()?;
        status
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
    }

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
    let start = Instant::now();
    match client.call(request, Duration::from_secs(600))? {
        StationResponse::Planned { .. } => Ok(start.elapsed().as_secs_f64() * 1000.0),
        other => bail!("the station answered {other:?}"),
    }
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

/// Runs the bench; `requests` per measurement, `soak` sequential requests if non-zero.
pub fn run(requests: usize, soak: usize, workers: usize, json: bool) -> Result<()> {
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
    let start = Instant::now();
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
    }
    rows.push(row("one-shot plan", 1, latencies, start.elapsed()));
    let station = BenchStation::start(&exe, workers)?;
    let request = call_of(&part);
    let body = match &request {
        StationRequest::Plan(call) => serde_json::to_string(call)?,
        _ => unreachable!("a plan request"),
    };
    for clients in [1usize, 4, 16] {
        for over_http in [false, true] {
            let per_client = requests.div_ceil(clients);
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
        let (mut failed, mut rss_after_500, mut latencies) = (0usize, None, Vec::new());
        let start = Instant::now();
        for i in 0..soak {
            match ipc_once(&client, &request) {
                Ok(ms) => latencies.push(ms),
                Err(_) => failed += 1,
            }
            if i + 1 == 500.min(soak) {
                rss_after_500 = station.rss_kib();
            }
        }
        let rss_end = station.rss_kib();
        let growth = match (rss_after_500, rss_end) {
            (Some(a), Some(b)) if a > 0 => Some(100.0 * (b as f64 - a as f64) / a as f64),
            _ => None,
        };
        let r = row("soak, iceoryx2", 1, latencies, start.elapsed());
        soak_report = Some(serde_json::json!({
            "requests": soak, "failed": failed, "rss_kib_after_500": rss_after_500,
            "rss_kib_end": rss_end, "rss_growth_percent": growth,
            "p50_ms": r.p50_ms, "p99_ms": r.p99_ms, "requests_per_second": r.requests_per_second,
        }));
    }
    station.stop()?;
    let _ = std::fs::remove_dir_all(&dir);
    if json {
        println!(
            "{}",
            serde_json::json!({ "rows": rows, "soak": soak_report, "workers": workers })
        );
        return Ok(());
    }
    println!("l_bracket from a polygon file, default parameters, {workers} worker(s), no cache");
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
