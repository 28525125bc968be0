//! `pushgrasp bench`: planner throughput on the built-in parts.
//!
//! Each (part, thread count) is run `--repeats` times; the figure reported is
//! the median wall time, as grasp-perturbation evaluations per second. Use it
//! on an otherwise idle machine.

use std::time::Instant;

use anyhow::Result;
use clap::Args;

use crate::args::{PlannerArgs, build_model, with_threads};

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Parts to run (default: every built-in part).
    #[arg(long, value_delimiter = ',', value_name = "NAMES")]
    pub shapes: Vec<String>,

    /// Thread counts to compare.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub threads: Vec<usize>,

    /// Runs per measurement (the median is reported).
    #[arg(long, default_value_t = 7)]
    pub repeats: usize,

    #[command(flatten)]
    pub planner: PlannerArgs,

    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,

    /// Measure the pipeline instead: the direct planner, the in-process runner
    /// without and with recording (logging overhead), at the first thread count.
    #[arg(long)]
    pub pipeline: bool,
}

#[derive(Debug, serde::Serialize)]
struct Measurement {
    shape: String,
    threads: usize,
    candidates: usize,
    perturbations: usize,
    median_s: f64,
    evaluations_per_second: f64,
}

#[derive(Debug, serde::Serialize)]
struct Summary {
    threads: usize,
    /// All parts' evaluations divided by the sum of their median times.
    evaluations_per_second: f64,
    /// Relative to the first thread count given.
    speedup: f64,
}

pub fn run(args: &BenchArgs) -> Result<()> {
    if args.pipeline {
        return run_pipeline(args);
    }
    let names: Vec<String> = if args.shapes.is_empty() {
        pushgrasp_shapes::builtin_names()
            .iter()
            .map(|s| s.to_string())
            .collect()
    } else {
        args.shapes.clone()
    };
    let mut measurements = Vec::new();
    for name in &names {
        let shape = crate::args::load_builtin(name)?;
        let model = build_model(&shape, args.planner.params())?;
        for &threads in &args.threads {
            let mut times: Vec<f64> = with_threads(threads, || {
                (0..args.repeats.max(1))
                    .map(|_| {
                        let start = Instant::now();
                        std::hint::black_box(pushgrasp_core::plan(&model));
                        start.elapsed().as_secs_f64()
                    })
                    .collect()
            })?;
            times.sort_by(f64::total_cmp);
            let median_s = times[times.len() / 2];
            let evaluations = (model.candidates.len() * model.params.perturbations) as f64;
            let m = Measurement {
                shape: name.clone(),
                threads,
                candidates: model.candidates.len(),
                perturbations: model.params.perturbations,
                median_s,
                evaluations_per_second: evaluations / median_s,
            };
            if !args.json {
                println!(
                    "{:<16} {:>2} thread(s)  |G| {:>5}  N {:>4}  median {:>8.4} s  {:>10.0} evaluations/s",
                    m.shape,
                    m.threads,
                    m.candidates,
                    m.perturbations,
                    m.median_s,
                    m.evaluations_per_second
                );
            }
            measurements.push(m);
        }
    }
    let total = |threads: usize| {
        let (evals, time) = measurements
            .iter()
            .filter(|m| m.threads == threads)
            .fold((0.0, 0.0), |(e, t), m| {
                (e + (m.candidates * m.perturbations) as f64, t + m.median_s)
            });
        evals / time
    };
    let base = total(args.threads[0]);
    let summary: Vec<Summary> = args
        .threads
        .iter()
        .map(|&threads| Summary {
            threads,
            evaluations_per_second: total(threads),
            speedup: total(threads) / base,
        })
        .collect();
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &serde_json::json!({ "measurements": measurements, "summary": summary })
            )?
        );
    } else {
        println!();
        for s in &summary {
            println!(
                "all parts, {} thread(s): {:.0} evaluations/s ({:.2}x of {} thread(s))",
                s.threads, s.evaluations_per_second, s.speedup, args.threads[0]
            );
        }
    }
    Ok(())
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
    use pushgrasp_events::{PlanRequest, ShapeInput};
    use pushgrasp_pipeline::{RunConfig, run_in_process};
    let threads = args.threads.first().copied().unwrap_or(2).max(1);
    let scratch = std::env::temp_dir().join(format!("pushgrasp-bench-{}", std::process::id()));
    let mut rows = Vec::new();
    let (mut total_direct, mut total_plain, mut total_recorded) = (0.0, 0.0, 0.0);
    for name in builtin_names(args) {
        let shape = crate::args::load_builtin(&name)?;
        let params = args.planner.params();
        let model = build_model(&shape, params.clone())?;
        let request = PlanRequest {
            shape: ShapeInput {
                name: name.clone(),
                units: shape.file.units.clone(),
                vertices: shape.vertices.iter().map(|p| [p.x, p.y]).collect(),
                center_of_mass: shape.center_of_mass.map(|p| [p.x, p.y]),
            },
            params: params.clone(),
        };
        let config = |record: Option<std::path::PathBuf>, i: usize| RunConfig {
            run_info: crate::run::run_info(
                &format!("bench-{name}-{i}"),
                &params,
                "in-process",
                threads as u32,
            ),
            workers: threads as u32,
            record_dir: record,
            cancel: Default::default(),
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
            run_in_process(request.clone(), &config(None, i), |_| {})?;
            plain.push(start.elapsed().as_secs_f64());
            let start = Instant::now();
            run_in_process(request.clone(), &config(Some(scratch.clone()), i), |_| {})?;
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
