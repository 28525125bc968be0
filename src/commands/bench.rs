//! `pushgrasp bench`: planner throughput on the built-in parts.
//!
//! Each (part, thread count) is run `--repeats` times; the figures reported
//! are the median wall time and the median process CPU time, as
//! grasp-perturbation evaluations per second. Wall time is the figure on an
//! idle machine; on a loaded one the single-thread CPU figure is the steadier
//! one. `--baseline EXE` measures another pushgrasp executable (an older
//! build) the same way, part by part and interleaved, and prints the ratios;
//! `--command "ARGS"` times any pushgrasp command line against the baseline
//! and checks that both print the same result.

use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use pushgrasp_processes::procinfo::load_average;

use crate::args::{PlannerArgs, build_model, input_error, with_threads};

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Parts to run (default: every built-in part).
    #[arg(
        help_heading = "Bench",
        long,
        value_delimiter = ',',
        value_name = "NAMES"
    )]
    pub shapes: Vec<String>,

    /// Thread counts to compare.
    #[arg(
        help_heading = "Bench",
        long,
        value_delimiter = ',',
        default_value = "1,2"
    )]
    pub threads: Vec<usize>,

    /// Runs per measurement (the median is reported).
    #[arg(help_heading = "Bench", long, default_value_t = 7)]
    pub repeats: usize,

    #[command(flatten)]
    pub planner: PlannerArgs,

    /// Print JSON instead of the table.
    #[arg(help_heading = "Output", long)]
    pub json: bool,

    /// Measure the pipeline instead: the direct planner, the in-process runner
    /// without and with recording (logging overhead), at the first thread count.
    #[arg(help_heading = "Bench", long, conflicts_with = "processes")]
    pub pipeline: bool,

    /// Measure the stage processes: in-process runner with 2 threads, separate
    /// processes with 2 and 1 workers, and the start-up cost (spawn to first
    /// progress).
    #[arg(help_heading = "Bench", long)]
    pub processes: bool,

    /// Measure the station: latency p50/p99 of one-shot `plan` and of a station request
    /// over iceoryx2 and over HTTP, with 1, 4 and 16 clients, and requests per second
    /// (l_bracket from a polygon file; `--station-requests` per measurement).
    #[arg(help_heading = "Bench", long, conflicts_with_all = ["pipeline", "processes", "command"])]
    pub station: bool,

    /// With `--station`: requests per measurement.
    #[arg(help_heading = "Bench", long, default_value_t = 200, value_name = "N")]
    pub station_requests: usize,

    /// With `--station`: then N sequential requests, reporting failures and the station's
    /// resident memory after 500 and at the end.
    #[arg(help_heading = "Bench", long, default_value_t = 0, value_name = "N")]
    pub soak: usize,

    /// With `--station --soak`: SIGKILL a random worker process of the station N times at
    /// random moments during the soak, and count the answers identical to one-shot `plan`'s.
    #[arg(
        help_heading = "Bench",
        long,
        default_value_t = 0,
        value_name = "N",
        requires = "soak"
    )]
    pub kill_workers: usize,

    /// Measure warm runs: the median latency of a run on a warm pipeline
    /// (stage processes kept up between runs) next to a one-shot multi-process
    /// plan, per part (default: l_bracket) and worker count (--threads).
    #[arg(help_heading = "Bench", long, conflicts_with_all = ["pipeline", "processes", "station", "command"])]
    pub warm: bool,

    /// Another pushgrasp executable (for example a build of an older commit)
    /// to measure alongside, interleaved, for the ratios.
    #[arg(long, value_name = "EXE")]
    pub baseline: Option<std::path::PathBuf>,

    /// Time this pushgrasp command line (quoted, e.g. "sweep --all --json")
    /// as a child process, `--repeats` times, against `--baseline` if given.
    /// Split as a POSIX shell would (quotes and backslashes keep a path with
    /// spaces one argument), but nothing is expanded.
    #[arg(long, value_name = "ARGS", conflicts_with_all = ["pipeline", "processes"])]
    pub command: Option<String>,

    /// Measure a live adaptive `plan` (the `--policy` given) against `fixed`
    /// with the same N, in this mode (`in-process` or `processes`): median
    /// wall time of each, their ratio, whether g* agrees, per part and seed,
    /// and the adaptive run's speed-up between the first and last `--threads`.
    #[arg(help_heading = "Bench", long, value_name = "MODE", conflicts_with_all = ["pipeline", "processes", "command", "station"])]
    pub adaptive: Option<AdaptiveMode>,

    /// With `--adaptive`: the part seeds (`--seed` of each case).
    #[arg(
        help_heading = "Bench",
        long,
        value_delimiter = ',',
        default_value = "1,2,3,4,5"
    )]
    pub seeds: Vec<u64>,

    /// With `--command`: stop a run after this many seconds (it then counts as at least that).
    #[arg(long, value_name = "S", default_value_t = 600.0)]
    pub timeout: f64,
}

/// Where `bench --adaptive` runs the stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AdaptiveMode {
    InProcess,
    Processes,
}

#[derive(Debug, serde::Serialize)]
struct Measurement {
    shape: String,
    threads: usize,
    candidates: usize,
    perturbations: usize,
    median_s: f64,
    evaluations_per_second: f64,
    /// Median process CPU time (all threads).
    median_cpu_s: f64,
    evaluations_per_cpu_second: f64,
    /// The baseline executable's figure, measured interleaved (`--baseline`).
    baseline_evaluations_per_second: Option<f64>,
}

#[derive(Debug, serde::Serialize)]
struct Summary {
    threads: usize,
    /// All parts' evaluations divided by the sum of their median times.
    evaluations_per_second: f64,
    /// Relative to the first thread count given.
    speedup: f64,
    /// All parts' evaluations divided by the sum of their median CPU times.
    evaluations_per_cpu_second: f64,
    /// The baseline's figure the same way, and new over baseline.
    baseline_evaluations_per_second: Option<f64>,
    ratio_to_baseline: Option<f64>,
}

pub fn run(args: &BenchArgs) -> Result<()> {
    crate::args::positive_seconds("--timeout", args.timeout)?;
    if args.pipeline {
        return run_pipeline(args);
    }
    if args.processes {
        return run_processes(args);
    }
    if args.warm {
        return run_warm(args);
    }
    if args.command.is_some() {
        return run_command(args);
    }
    if args.station {
        let workers = args.threads.first().copied().unwrap_or(1);
        return crate::commands::station_bench::run(&crate::commands::station_bench::Settings {
            requests: args.station_requests.max(1),
            soak: args.soak,
            kill_workers: args.kill_workers,
            workers,
            json: args.json,
        });
    }
    if let Some(mode) = args.adaptive {
        return run_adaptive(args, mode);
    }
    let names: Vec<String> = if args.shapes.is_empty() {
        pushgrasp_shapes::builtin_names()
            .iter()
            .map(|s| s.to_string())
            .collect()
    } else {
        args.shapes.clone()
    };
    // One pool per thread count for the whole bench, as a planning service keeps
    // its threads: a new pool for every part measured thread start-up and empty
    // scratch space along with the planner.
    let pools = args
        .threads
        .iter()
        .map(|&threads| crate::args::thread_pool(threads))
        .collect::<Result<Vec<_>>>()?;
    let mut measurements = Vec::new();
    for name in &names {
        let shape = crate::args::load_builtin(name)?;
        let model = build_model(&shape, args.planner.params())?;
        for (&threads, pool) in args.threads.iter().zip(&pools) {
            let baseline = match &args.baseline {
                Some(exe) => Some(baseline_rate(exe, name, threads, args)?),
                None => None,
            };
            let (wall, cpu): (Vec<f64>, Vec<f64>) = pool.install(|| {
                // One unmeasured run first: on this VM a core that sat idle during
                // the other thread count's runs takes a while to run at full speed.
                std::hint::black_box(pushgrasp_core::plan(&model));
                (0..args.repeats.max(1))
                    .map(|_| {
                        let cpu0 = process_cpu_s();
                        let start = Instant::now();
                        std::hint::black_box(pushgrasp_core::plan(&model));
                        (start.elapsed().as_secs_f64(), process_cpu_s() - cpu0)
                    })
                    .unzip()
            });
            let (median_s, median_cpu_s) = (median(wall), median(cpu));
            let evaluations = (model.candidates.len() * model.params.perturbations) as f64;
            let m = Measurement {
                shape: name.clone(),
                threads,
                candidates: model.candidates.len(),
                perturbations: model.params.perturbations,
                median_s,
                evaluations_per_second: evaluations / median_s,
                median_cpu_s,
                evaluations_per_cpu_second: evaluations / median_cpu_s,
                baseline_evaluations_per_second: baseline,
            };
            if !args.json {
                let versus = m
                    .baseline_evaluations_per_second
                    .map_or(String::new(), |b| {
                        format!(
                            "  baseline {b:>10.0}/s ({:.2}x)",
                            m.evaluations_per_second / b
                        )
                    });
                println!(
                    "{:<16} {:>2} thread(s)  |G| {:>5}  N {:>4}  median {:>8.4} s  {:>10.0} evaluations/s  CPU {:>10.0}/s{versus}",
                    m.shape,
                    m.threads,
                    m.candidates,
                    m.perturbations,
                    m.median_s,
                    m.evaluations_per_second,
                    m.evaluations_per_cpu_second
                );
            }
            measurements.push(m);
        }
    }
    // All parts' evaluations over the sum of their median times (wall, CPU, baseline wall).
    let total = |threads: usize, time: &dyn Fn(&Measurement) -> Option<f64>| -> Option<f64> {
        let mut sums = (0.0, 0.0);
        for m in measurements.iter().filter(|m| m.threads == threads) {
            sums.0 += (m.candidates * m.perturbations) as f64;
            sums.1 += time(m)?;
        }
        Some(sums.0 / sums.1)
    };
    let wall = |m: &Measurement| Some(m.median_s);
    let cpu = |m: &Measurement| Some(m.median_cpu_s);
    let old = |m: &Measurement| {
        m.baseline_evaluations_per_second
            .map(|b| (m.candidates * m.perturbations) as f64 / b)
    };
    let base = total(args.threads[0], &wall).unwrap_or(f64::NAN);
    let summary: Vec<Summary> = args
        .threads
        .iter()
        .map(|&threads| {
            let rate = total(threads, &wall).unwrap_or(f64::NAN);
            let baseline = total(threads, &old);
            Summary {
                threads,
                evaluations_per_second: rate,
                speedup: rate / base,
                evaluations_per_cpu_second: total(threads, &cpu).unwrap_or(f64::NAN),
                baseline_evaluations_per_second: baseline,
                ratio_to_baseline: baseline.map(|b| rate / b),
            }
        })
        .collect();
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "measurements": measurements, "summary": summary, "load_average": load_average(),
            }))?
        );
    } else {
        println!();
        for s in &summary {
            let versus = match (s.baseline_evaluations_per_second, s.ratio_to_baseline) {
                (Some(b), Some(r)) => format!("; baseline {b:.0} evaluations/s, {r:.2}x"),
                _ => String::new(),
            };
            println!(
                "all parts, {} thread(s): {:.0} evaluations/s ({:.2}x of {} thread(s)), {:.0} per CPU second{versus}",
                s.threads,
                s.evaluations_per_second,
                s.speedup,
                args.threads[0],
                s.evaluations_per_cpu_second
            );
        }
        if let Some(load) = load_average() {
            println!("load average at the end: {load}");
        }
    }
    Ok(())
}

/// The baseline executable's median evaluations per second on one part.
fn baseline_rate(
    exe: &std::path::Path,
    shape: &str,
    threads: usize,
    args: &BenchArgs,
) -> Result<f64> {
    let mut command = vec![
        "bench".to_string(),
        "--json".into(),
        "--shapes".into(),
        shape.into(),
        "--threads".into(),
        threads.to_string(),
        "--repeats".into(),
        args.repeats.max(1).to_string(),
    ];
    command.extend(forwarded_planner_args());
    let run = run_child(exe, &command, args.timeout)?;
    let text = run
        .raw
        .with_context(|| format!("the baseline {} failed on {shape}", exe.display()))?;
    let doc: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("reading the baseline's bench output on {shape}"))?;
    doc["measurements"][0]["evaluations_per_second"]
        .as_f64()
        .with_context(|| format!("the baseline's bench output on {shape} has no figure"))
}

/// This command line's arguments after `bench`, minus the ones the baseline
/// run sets itself (or does not know): the planner options, passed through.
fn forwarded_planner_args() -> Vec<String> {
    const OWN: [&str; 8] = [
        "--baseline",
        "--shapes",
        "--threads",
        "--repeats",
        "--command",
        "--timeout",
        "--json",
        "bench",
    ];
    let mut out = Vec::new();
    let mut args = std::env::args()
        .skip(1)
        .skip_while(|a| a != "bench")
        .skip(1);
    while let Some(arg) = args.next() {
        let name = arg.split('=').next().unwrap_or("");
        if OWN.contains(&name) {
            if name != "--json" && !arg.contains('=') {
                args.next();
            }
            continue;
        }
        out.push(arg);
    }
    out
}

fn median(mut times: Vec<f64>) -> f64 {
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

fn builtin_names(args: &BenchArgs) -> Vec<String> {
    if args.shapes.is_empty() {
        pushgrasp_shapes::builtin_names()
            .iter()
            .map(|s| s.to_string())
            .collect()
    } else {
        args.shapes.clone()
    }
}

/// Direct planner vs in-process runner vs recorded runner, per part.
fn run_pipeline(args: &BenchArgs) -> Result<()> {
    use pushgrasp_run::{Mode, Run};
    let threads = args.threads.first().copied().unwrap_or(2).max(1);
    let scratch = std::env::temp_dir().join(format!("pushgrasp-bench-{}", std::process::id()));
    let mut rows = Vec::new();
    let (mut total_direct, mut total_plain, mut total_recorded) = (0.0, 0.0, 0.0);
    for name in builtin_names(args) {
        let shape = crate::args::load_builtin(&name)?;
        let params = args.planner.params();
        let model = build_model(&shape, params.clone())?;
        let request = shape.request(params.clone());
        let run = |record: Option<std::path::PathBuf>, i: usize| {
            let mode = Mode::InProcess;
            let info = crate::run::run_info(
                &format!("bench-{name}-{i}"),
                &params,
                mode.name(),
                threads as u32,
            );
            let mut run = Run::new(info, request.clone(), threads as u32, mode);
            run.record_dir = record;
            run
        };
        let direct = median(with_threads(threads, || {
            (0..args.repeats.max(1))
                .map(|_| {
                    let start = Instant::now();
                    std::hint::black_box(pushgrasp_core::plan(&model));
                    start.elapsed().as_secs_f64()
                })
                .collect()
        })?);
        let mut plain = Vec::new();
        let mut recorded = Vec::new();
        // Interleave the two so that machine noise hits both alike.
        for i in 0..args.repeats.max(1) {
            let start = Instant::now();
            run(None, i).execute(|_| {})?;
            plain.push(start.elapsed().as_secs_f64());
            let start = Instant::now();
            run(Some(scratch.clone()), i).execute(|_| {})?;
            recorded.push(start.elapsed().as_secs_f64());
        }
        let (plain, recorded) = (median(plain), median(recorded));
        total_direct += direct;
        total_plain += plain;
        total_recorded += recorded;
        if !args.json {
            println!(
                "{name:<16} direct {direct:>8.4} s  in-process {plain:>8.4} s  recorded {recorded:>8.4} s  recording overhead {:>+6.1}%",
                100.0 * (recorded / plain - 1.0)
            );
        }
        rows.push(serde_json::json!({
            "shape": name, "candidates": model.candidates.len(), "threads": threads,
            "direct_s": direct, "in_process_s": plain, "recorded_s": recorded,
        }));
    }
    let _ = std::fs::remove_dir_all(&scratch);
    let overhead = total_recorded / total_plain - 1.0;
    let runner = total_plain / total_direct - 1.0;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "rows": rows, "recording_overhead": overhead, "runner_overhead": runner,
            }))?
        );
    } else {
        println!(
            "\nall parts (sum of medians): recording overhead {:+.1}% (recorded vs in-process), in-process runner vs direct planner {:+.1}%",
            100.0 * overhead,
            100.0 * runner
        );
    }
    Ok(())
}

/// In-process (2 threads) vs separate processes (2 and 1 workers), per part.
fn run_processes(args: &BenchArgs) -> Result<()> {
    use pushgrasp_run::{Mode, ProcessMode, Run};
    let exe = std::env::current_exe()?;
    let (mut total_threads, mut total_two, mut total_one) = (0.0, 0.0, 0.0);
    let mut startups: Vec<(f64, f64)> = Vec::new();
    let mut recorded: Vec<f64> = Vec::new();
    let scratch = std::env::temp_dir().join(format!("pushgrasp-bench-{}", std::process::id()));
    for name in builtin_names(args) {
        let shape = crate::args::load_builtin(&name)?;
        let params = args.planner.params();
        let model = build_model(&shape, params.clone())?;
        let request = shape.request(params.clone());
        let (mut threads, mut two, mut one) = (Vec::new(), Vec::new(), Vec::new());
        let grasps = model.candidates.len() as f64;
        // Steady-state throughput: evaluations between the first progress event and the last.
        let rate = |marks: &[(u64, Instant)]| -> f64 {
            match (marks.first(), marks.last()) {
                (Some(&(d0, t0)), Some(&(d1, t1))) if d1 > d0 => {
                    (d1 - d0) as f64 * grasps / (t1 - t0).as_secs_f64()
                }
                _ => f64::NAN,
            }
        };
        for i in 0..args.repeats.max(1) {
            let info = crate::run::run_info(&format!("bench-{i}"), &params, "in-process", 2);
            let mut marks = Vec::new();
            Run::new(info, request.clone(), 2, Mode::InProcess)
                .execute(|p| marks.push((p.done, Instant::now())))?;
            threads.push(rate(&marks));
            let mut ignored = Vec::new();
            for (workers, rates, record) in [
                (2u32, &mut two, false),
                (1u32, &mut one, false),
                (2u32, &mut ignored, true),
            ] {
                let mode = Mode::Processes(ProcessMode::new(
                    exe.clone(),
                    pushgrasp_ipc::Prefix::unique(),
                    workers,
                    &model,
                ));
                let info = crate::run::run_info(
                    &format!("bench-{name}-{i}-{workers}"),
                    &params,
                    mode.name(),
                    workers,
                );
                let mut run = Run::new(info, request.clone(), workers, mode);
                run.record_dir = record.then(|| scratch.clone());
                let mut marks = Vec::new();
                let start = Instant::now();
                let run = run.execute(|p| marks.push((p.done, Instant::now())))?;
                let total = start.elapsed().as_secs_f64();
                rates.push(rate(&marks));
                if record {
                    recorded.push(total);
                } else if workers == 2
                    && let Some(s) = run.startup
                {
                    startups.push((s.as_secs_f64(), total));
                }
            }
        }
        let (threads, two, one) = (median(threads), median(two), median(one));
        total_threads += threads;
        total_two += two;
        total_one += one;
        println!(
            "{name:<16} |G| {:>5}  evaluations/s: in-process 2 threads {threads:>9.0}, processes 2 workers {two:>9.0}, 1 worker {one:>9.0}",
            model.candidates.len()
        );
    }
    let startup = median(startups.iter().map(|s| s.0).collect());
    let total = median(startups.iter().map(|s| s.1).collect());
    println!(
        "\nall parts (mean of medians): 2 worker processes reach {:.2} of the in-process throughput; 2 workers are {:.2}x 1 worker",
        total_two / total_threads,
        total_two / total_one,
    );
    println!(
        "start-up of a multi-process plan (spawn to first progress): median {:.1} ms; whole run median {:.1} ms, recorded {:.1} ms ({:+.1}%)",
        1e3 * startup,
        1e3 * total,
        1e3 * median(recorded.clone()),
        100.0 * (median(recorded) / total - 1.0)
    );
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(())
}

/// Warm runs vs one-shot multi-process plans, per part and worker count.
fn run_warm(args: &BenchArgs) -> Result<()> {
    use pushgrasp_run::{Mode, ProcessMode, Run, WarmConfig, WarmHandle};
    let exe = std::env::current_exe()?;
    let names = if args.shapes.is_empty() {
        vec!["l_bracket".to_string()]
    } else {
        args.shapes.clone()
    };
    // Many more warm runs than one-shot ones: each is short, and the median needs them.
    let one_shot_runs = args.repeats.max(1);
    let warm_runs = 20 * one_shot_runs;
    let mut rows = Vec::new();
    for name in &names {
        let shape = crate::args::load_builtin(name)?;
        let params = args.planner.params_for(&shape);
        let model = build_model(&shape, params.clone())?;
        let request = shape.request(params.clone());
        for &workers in &args.threads {
            let workers = workers.max(1) as u32;
            let mut one_shot = Vec::new();
            let mut results = Vec::new();
            for i in 0..one_shot_runs {
                let mode = Mode::Processes(ProcessMode::new(
                    exe.clone(),
                    pushgrasp_ipc::Prefix::unique(),
                    workers,
                    &model,
                ));
                let info = crate::run::run_info(
                    &format!("bench-{name}-cold-{workers}-{i}"),
                    &params,
                    mode.name(),
                    workers,
                );
                let start = Instant::now();
                let finished = Run::new(info, request.clone(), workers, mode).execute(|_| {})?;
                one_shot.push(start.elapsed().as_secs_f64());
                results.push(finished.result.report);
            }
            let config = WarmConfig::new(exe.clone(), pushgrasp_ipc::Prefix::unique(), workers);
            let pipeline = WarmHandle::start(config)?;
            let mut warm = Vec::new();
            // One run before the clock starts: the first run maps the services.
            for i in 0..=warm_runs {
                let mode = Mode::Station(pipeline.clone());
                let info = crate::run::run_info(
                    &format!("bench-{name}-warm-{workers}-{i}"),
                    &params,
                    mode.name(),
                    workers,
                );
                let run = Run::new(info, request.clone(), workers, mode);
                let start = Instant::now();
                let finished = run.execute(|_| {})?;
                if i > 0 {
                    warm.push(start.elapsed().as_secs_f64());
                }
                if finished.result.report != results[0] {
                    anyhow::bail!("a warm run of {name} gave another result than `plan`");
                }
            }
            let leftovers = pipeline.shutdown()?;
            if !leftovers.is_empty() {
                eprintln!(
                    "warning: {} shared-memory files of the warm pipeline remain",
                    leftovers.len()
                );
            }
            let (cold, hot) = (median(one_shot), median(warm));
            if !args.json {
                println!(
                    "{name:<16} {workers} worker(s): one-shot plan median {:>7.2} ms ({one_shot_runs} runs), \
                     warm run median {:>6.2} ms ({warm_runs} runs): {:.1}x faster",
                    1e3 * cold,
                    1e3 * hot,
                    cold / hot
                );
            }
            rows.push(serde_json::json!({
                "shape": name, "workers": workers,
                "one_shot_median_ms": 1e3 * cold, "warm_median_ms": 1e3 * hot,
                "one_shot_runs": one_shot_runs, "warm_runs": warm_runs,
                "speedup": cold / hot,
            }));
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    }
    Ok(())
}

/// One case of `bench --adaptive`: a part, a seed and a worker count.
#[derive(Debug, serde::Serialize)]
struct AdaptiveCase {
    shape: String,
    seed: u64,
    workers: usize,
    candidates: usize,
    fixed_s: f64,
    adaptive_s: f64,
    /// `fixed_s / adaptive_s`.
    speedup: f64,
    fixed_best: Option<usize>,
    adaptive_best: Option<usize>,
    same_best: bool,
    evaluations: u64,
    fixed_evaluations: u64,
}

/// Live adaptive runs against fixed ones with the same N, interleaved.
fn run_adaptive(args: &BenchArgs, mode: AdaptiveMode) -> Result<()> {
    use pushgrasp_core::allocation::Policy;
    use pushgrasp_run::{Mode, ProcessMode, Run};
    let exe = std::env::current_exe()?;
    let base = args.planner.params();
    anyhow::ensure!(
        !base.policy.is_fixed(),
        "bench --adaptive compares a --policy other than fixed with fixed"
    );
    let mut cases = Vec::new();
    for &workers in &args.threads {
        let workers = workers.max(1);
        for name in builtin_names(args) {
            let shape = crate::args::load_builtin(&name)?;
            for &seed in &args.seeds {
                let adaptive = pushgrasp_core::PlanParams {
                    seed,
                    ..base.clone()
                };
                let fixed = pushgrasp_core::PlanParams {
                    policy: Policy::Fixed,
                    ..adaptive.clone()
                };
                let model = build_model(&shape, fixed.clone())?;
                let time = |params: &pushgrasp_core::PlanParams,
                            i: usize|
                 -> Result<(f64, pushgrasp_core::PlanReport)> {
                    let request = shape.request(params.clone());
                    let mode = match mode {
                        AdaptiveMode::InProcess => Mode::InProcess,
                        AdaptiveMode::Processes => Mode::Processes(ProcessMode::new(
                            exe.clone(),
                            pushgrasp_ipc::Prefix::unique(),
                            workers as u32,
                            &model,
                        )),
                    };
                    let info = crate::run::run_info(
                        &format!("bench-adaptive-{name}-{seed}-{i}"),
                        params,
                        mode.name(),
                        workers as u32,
                    );
                    let start = Instant::now();
                    let out = Run::new(info, request, workers as u32, mode).execute(|_| {})?;
                    Ok((start.elapsed().as_secs_f64(), out.result.report))
                };
                let (mut fixed_times, mut adaptive_times) = (Vec::new(), Vec::new());
                let (mut fixed_report, mut adaptive_report) = (None, None);
                // Interleaved, so that machine noise hits both alike.
                for i in 0..args.repeats.max(1) {
                    let (t, r) = time(&fixed, i)?;
                    fixed_times.push(t);
                    fixed_report = Some(r);
                    let (t, r) = time(&adaptive, i)?;
                    adaptive_times.push(t);
                    adaptive_report = Some(r);
                }
                let (Some(f), Some(a)) = (fixed_report, adaptive_report) else {
                    continue;
                };
                let (fixed_s, adaptive_s) = (median(fixed_times), median(adaptive_times));
                let case = AdaptiveCase {
                    shape: name.clone(),
                    seed,
                    workers,
                    candidates: model.candidates.len(),
                    fixed_s,
                    adaptive_s,
                    speedup: fixed_s / adaptive_s,
                    fixed_best: f.best,
                    adaptive_best: a.best,
                    same_best: f.best == a.best,
                    evaluations: a.allocation.as_ref().map_or(0, |s| s.evaluations),
                    fixed_evaluations: f.perturbations * model.candidates.len() as u64,
                };
                if !args.json {
                    println!(
                        "{:<16} seed {:>2}  {} worker(s)  |G| {:>5}  fixed {:>8.4} s  adaptive {:>8.4} s  {:>5.2}x  evaluations {:>5.1}%  g* {}",
                        case.shape,
                        case.seed,
                        case.workers,
                        case.candidates,
                        case.fixed_s,
                        case.adaptive_s,
                        case.speedup,
                        100.0 * case.evaluations as f64 / case.fixed_evaluations.max(1) as f64,
                        if case.same_best { "same" } else { "differs" }
                    );
                }
                cases.push(case);
            }
        }
    }
    let summary: Vec<serde_json::Value> = args
        .threads
        .iter()
        .map(|&w| {
            let mine: Vec<&AdaptiveCase> = cases.iter().filter(|c| c.workers == w.max(1)).collect();
            let speedups: Vec<f64> = mine.iter().map(|c| c.speedup).collect();
            let fixed_total: f64 = mine.iter().map(|c| c.fixed_s).sum();
            let adaptive_total: f64 = mine.iter().map(|c| c.adaptive_s).sum();
            serde_json::json!({
                "workers": w.max(1),
                "cases": mine.len(),
                "median_speedup": if speedups.is_empty() { f64::NAN } else { median(speedups) },
                "total_speedup": fixed_total / adaptive_total,
                "same_best": mine.iter().filter(|c| c.same_best).count() as f64 / mine.len().max(1) as f64,
                "fixed_total_s": fixed_total,
                "adaptive_total_s": adaptive_total,
            })
        })
        .collect();
    let scaling = match (summary.first(), summary.last()) {
        (Some(a), Some(b)) if summary.len() > 1 => Some(
            a["adaptive_total_s"].as_f64().unwrap_or(f64::NAN)
                / b["adaptive_total_s"].as_f64().unwrap_or(f64::NAN),
        ),
        _ => None,
    };
    // Per case as well: the sum is dominated by the few parts a policy
    // cannot prune (long_strip's tied grasps), whose runs are fixed runs.
    let case_scaling = (args.threads.len() > 1).then(|| {
        let (first, last) = (
            args.threads[0].max(1),
            args.threads[args.threads.len() - 1].max(1),
        );
        let time_of = |c: &AdaptiveCase, workers| {
            cases
                .iter()
                .find(|o| o.workers == workers && o.shape == c.shape && o.seed == c.seed)
                .map(|o| o.adaptive_s)
        };
        let ratios: Vec<f64> = cases
            .iter()
            .filter(|c| c.workers == first)
            .filter_map(|c| Some(c.adaptive_s / time_of(c, last)?))
            .collect();
        if ratios.is_empty() {
            f64::NAN
        } else {
            median(ratios)
        }
    });
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "policy": base.policy.to_string(), "cases": cases, "summary": summary,
                "adaptive_scaling": scaling, "adaptive_scaling_median": case_scaling,
                "load_average": load_average(),
            }))?
        );
    } else {
        println!();
        for s in &summary {
            println!(
                "{} worker(s), {} cases: adaptive median {:.2}x faster than fixed (sum of medians {:.2}x), same g* in {:.1}%",
                s["workers"],
                s["cases"],
                s["median_speedup"].as_f64().unwrap_or(f64::NAN),
                s["total_speedup"].as_f64().unwrap_or(f64::NAN),
                100.0 * s["same_best"].as_f64().unwrap_or(f64::NAN)
            );
        }
        if let (Some(r), Some(m)) = (scaling, case_scaling) {
            println!(
                "adaptive runs: {} worker(s) {:.2}x faster than {} (median of the cases; sum of medians {:.2}x)",
                args.threads.last().copied().unwrap_or(1),
                m,
                args.threads[0],
                r
            );
        }
        if let Some(load) = load_average() {
            println!("load average at the end: {load}");
        }
    }
    Ok(())
}

/// Process CPU time (all threads) in seconds, for figures on a loaded machine.
fn process_cpu_s() -> f64 {
    use nix::time::{ClockId, clock_gettime};
    clock_gettime(ClockId::CLOCK_PROCESS_CPUTIME_ID)
        .map_or(f64::NAN, |t| t.tv_sec() as f64 + 1e-9 * t.tv_nsec() as f64)
}

/// CPU time of all waited-for children in seconds.
fn children_cpu_s() -> f64 {
    use nix::sys::resource::{UsageWho, getrusage};
    getrusage(UsageWho::RUSAGE_CHILDREN).map_or(f64::NAN, |u| {
        let t = |tv: nix::sys::time::TimeVal| tv.tv_sec() as f64 + 1e-6 * tv.tv_usec() as f64;
        t(u.user_time()) + t(u.system_time())
    })
}

/// One timed run of a child command.
struct ChildRun {
    wall_s: f64,
    cpu_s: f64,
    /// Standard output with timing fields removed (JSON), or verbatim.
    result: Option<String>,
    /// Standard output as printed (successful runs only).
    raw: Option<String>,
    timed_out: bool,
}

/// Runs `exe args`, killing it after `timeout`.
fn run_child(exe: &std::path::Path, args: &[String], timeout: f64) -> Result<ChildRun> {
    use std::process::{Command, Stdio};
    let cpu0 = children_cpu_s();
    let start = Instant::now();
    let mut child = Command::new(exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .with_context(|| format!("starting {}", exe.display()))?;
    let mut stdout = child.stdout.take();
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        if let Some(out) = stdout.as_mut() {
            let _ = std::io::Read::read_to_string(out, &mut text);
        }
        text
    });
    let mut timed_out = false;
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if start.elapsed().as_secs_f64() > timeout {
            let _ = child.kill();
            timed_out = true;
            break child.wait()?;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    let wall_s = start.elapsed().as_secs_f64();
    let text = reader.join().unwrap_or_default();
    let ok = status.success() && !timed_out;
    Ok(ChildRun {
        wall_s,
        cpu_s: children_cpu_s() - cpu0,
        result: ok.then(|| without_timings(&text)),
        raw: ok.then_some(text),
        timed_out,
    })
}

/// A JSON document with every timing- or identity-dependent field removed, so
/// that two runs of the same computation compare equal.
fn without_timings(text: &str) -> String {
    fn strip(value: &mut serde_json::Value) {
        match value {
            serde_json::Value::Object(map) => {
                for key in [
                    "elapsed_s",
                    "evaluations_per_second",
                    "run_id",
                    "run_dir",
                    "threads",
                ] {
                    map.remove(key);
                }
                map.values_mut().for_each(strip);
            }
            serde_json::Value::Array(items) => items.iter_mut().for_each(strip),
            _ => {}
        }
    }
    match serde_json::from_str::<serde_json::Value>(text) {
        Ok(mut value) => {
            strip(&mut value);
            value.to_string()
        }
        Err(_) => text.to_string(),
    }
}

/// `--command`: one pushgrasp command line, timed as a child process of this
/// executable and, with `--baseline`, of the baseline executable, alternately.
fn run_command(args: &BenchArgs) -> Result<()> {
    let command = command_words(args.command.as_deref().unwrap_or_default())?;
    let exe = std::env::current_exe()?;
    let mut runs: Vec<(&str, std::path::PathBuf, Vec<ChildRun>)> = vec![("new", exe, Vec::new())];
    if let Some(old) = &args.baseline {
        runs.push(("baseline", old.clone(), Vec::new()));
    }
    for _ in 0..args.repeats.max(1) {
        for (_, exe, results) in runs.iter_mut() {
            results.push(run_child(exe, &command, args.timeout)?);
        }
    }
    let summary = |results: &[ChildRun]| -> (f64, f64, bool) {
        let wall = median(results.iter().map(|r| r.wall_s).collect());
        let cpu = median(results.iter().map(|r| r.cpu_s).collect());
        (wall, cpu, results.iter().any(|r| r.timed_out))
    };
    let mut rows = Vec::new();
    for (label, exe, results) in &runs {
        let (wall, cpu, timed_out) = summary(results);
        let limit = if timed_out {
            " (stopped at the timeout)"
        } else {
            ""
        };
        if !args.json {
            println!(
                "{label:<9} {}: median wall {wall:.3} s, CPU {cpu:.3} s{limit}",
                exe.display()
            );
        }
        rows.push(serde_json::json!({
            "label": label, "exe": exe, "median_wall_s": wall, "median_cpu_s": cpu,
            "timed_out": timed_out,
        }));
    }
    let mut comparison = serde_json::Value::Null;
    if let [(_, _, new), (_, _, old)] = runs.as_slice() {
        let ((new_wall, new_cpu, _), (old_wall, old_cpu, old_timeout)) =
            (summary(new), summary(old));
        let same = new
            .iter()
            .zip(old)
            .all(|(a, b)| a.result.is_some() && a.result == b.result);
        let bound = if old_timeout { "at least " } else { "" };
        if !args.json {
            println!(
                "baseline / new: {bound}{:.2}x wall, {bound}{:.2}x CPU; results {}",
                old_wall / new_wall,
                old_cpu / new_cpu,
                if same {
                    "identical (timings aside)"
                } else {
                    "differ or incomplete"
                }
            );
        }
        comparison = serde_json::json!({
            "wall_ratio": old_wall / new_wall, "cpu_ratio": old_cpu / new_cpu,
            "baseline_timed_out": old_timeout, "identical_results": same,
        });
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "command": command, "runs": rows, "comparison": comparison,
                "load_average": load_average(),
            }))?
        );
    } else if let Some(load) = load_average() {
        println!("load average at the end: {load}");
    }
    Ok(())
}

/// `--command`'s words, split by shell quoting rules.
fn command_words(line: &str) -> Result<Vec<String>> {
    shlex::split(line).ok_or_else(|| {
        input_error(format!(
            "--command {line:?}: an unterminated quote or a trailing backslash"
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_command_line_keeps_quoted_paths_with_spaces_whole() {
        assert_eq!(
            command_words(r#"plan --polygon "my parts/a b.json" -n 20"#).unwrap(),
            ["plan", "--polygon", "my parts/a b.json", "-n", "20"]
        );
        assert_eq!(
            command_words(r"plan --polygon my\ part.json").unwrap(),
            ["plan", "--polygon", "my part.json"]
        );
        assert_eq!(
            command_words("  sweep\t--all   --json ").unwrap(),
            ["sweep", "--all", "--json"]
        );
        assert!(command_words(r#"plan --polygon "a.json"#).is_err());
    }

    #[test]
    fn timings_and_identities_do_not_make_results_differ() {
        let a = r#"{"rows":[{"q_star":83.0,"elapsed_s":0.5}],"run_id":"a","elapsed_s":1.0}"#;
        let b = r#"{"rows":[{"q_star":83.0,"elapsed_s":0.7}],"run_id":"b","elapsed_s":2.0}"#;
        let c = r#"{"rows":[{"q_star":82.0,"elapsed_s":0.5}],"run_id":"a","elapsed_s":1.0}"#;
        assert_eq!(without_timings(a), without_timings(b));
        assert_ne!(without_timings(a), without_timings(c));
        assert_eq!(without_timings("not json"), "not json");
    }
}
