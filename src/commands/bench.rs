//! `pushgrasp bench`: planner throughput on the built-in parts.
//!
//! Each (part, thread count) is run `--repeats` times; the figure reported is
//! the median wall time, as grasp-perturbation evaluations per second. Use it
//! on an otherwise idle machine.

use std::time::Instant;

use anyhow::Result;
use clap::Args;

use crate::args::{PlannerArgs, ShapeArgs, build_model, with_threads};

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
    let names: Vec<String> = if args.shapes.is_empty() {
        pushgrasp_shapes::builtin_names().iter().map(|s| s.to_string()).collect()
    } else {
        args.shapes.clone()
    };
    let mut measurements = Vec::new();
    for name in &names {
        let shape = ShapeArgs {
            shape: Some(name.clone()),
            polygon: None,
            com: None,
        }
        .load()?;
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
                    m.shape, m.threads, m.candidates, m.perturbations, m.median_s, m.evaluations_per_second
                );
            }
            measurements.push(m);
        }
    }
    let total = |threads: usize| {
        let (evals, time) = measurements
            .iter()
            .filter(|m| m.threads == threads)
            .fold((0.0, 0.0), |(e, t), m| (e + (m.candidates * m.perturbations) as f64, t + m.median_s));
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
        println!("{}", serde_json::to_string_pretty(&serde_json::json!({ "measurements": measurements, "summary": summary }))?);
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
