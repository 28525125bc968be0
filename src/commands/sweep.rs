//! `pushgrasp sweep`: the paper's section V-C parameter grid.

use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;

use crate::args::{PlannerArgs, ShapeArgs, build_model};

#[derive(Debug, Args)]
pub struct SweepArgs {
    #[command(flatten)]
    pub shape: ShapeArgs,

    /// Sweep every built-in part.
    #[arg(help_heading = "Sweep", long, conflicts_with_all = ["shape", "polygon", "outline"])]
    pub all: bool,

    /// d_C values (fractions of R_max).
    #[arg(
        help_heading = "Sweep",
        long,
        value_delimiter = ',',
        default_value = "0,0.03,0.06,0.09"
    )]
    pub dc_values: Vec<f64>,

    /// |Phi| values (odd).
    #[arg(
        help_heading = "Sweep",
        long,
        value_delimiter = ',',
        default_value = "5,9,15"
    )]
    pub angle_counts: Vec<usize>,

    /// rho values.
    #[arg(
        help_heading = "Sweep",
        long,
        value_delimiter = ',',
        default_value = "1.5,3,5,7.5,10,15,20"
    )]
    pub rho_values: Vec<f64>,

    #[command(flatten)]
    pub planner: PlannerArgs,

    /// Worker threads (0: one per core). Settings run side by side, each on
    /// one thread, so a row's time is its single-thread time.
    #[arg(help_heading = "Run", long, default_value_t = 0, value_parser = crate::args::parse_size)]
    pub threads: usize,

    /// Print JSON instead of the table.
    #[arg(help_heading = "Output", long)]
    pub json: bool,
}

#[derive(Debug, serde::Serialize)]
struct Row {
    shape: String,
    d_c: f64,
    rho: f64,
    angles: usize,
    candidates: usize,
    q_star: f64,
    best: Option<usize>,
    elapsed_s: f64,
    nominal_force_closure: usize,
    nominal_also_best: usize,
    nominal_mean_q_relative: Option<f64>,
}

type Job<'a> = (&'a crate::args::LoadedShape, f64, usize, f64);

/// Runs every job once, largest first, on `args.threads` threads (0: one per
/// core), each job on a single thread; the rows come back in job order.
fn run_jobs(jobs: &[Job<'_>], args: &SweepArgs) -> Result<Vec<Row>> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let threads = if args.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        args.threads
    };
    // Largest settings first, so that no long job starts last.
    let mut dispatch: Vec<usize> = (0..jobs.len()).collect();
    dispatch.sort_by(|&a, &b| {
        let cost = |j: &Job<'_>| j.3 * j.2 as f64 * j.0.vertices.len() as f64;
        cost(&jobs[b]).total_cmp(&cost(&jobs[a])).then(a.cmp(&b))
    });
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<Row>>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    let pools = (0..threads.min(jobs.len()).max(1))
        .map(|_| rayon::ThreadPoolBuilder::new().num_threads(1).build())
        .collect::<Result<Vec<_>, _>>()
        .context("starting the sweep threads")?;
    std::thread::scope(|scope| {
        for pool in &pools {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&index) = dispatch.get(i) else { break };
                    let row = pool.install(|| run_job(&jobs[index], args));
                    if let Ok(mut r) = results.lock() {
                        r[index] = Some(row);
                    }
                }
            });
        }
    });
    let results = results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a sweep thread panicked"))?;
    results
        .into_iter()
        .map(|r| r.unwrap_or_else(|| Err(anyhow::anyhow!("a sweep job did not run"))))
        .collect()
}

fn run_job(&(shape, d_c, angles, rho): &Job<'_>, args: &SweepArgs) -> Result<Row> {
    let mut params = args.planner.params_for(shape);
    params.coarse_filter = d_c;
    params.angle_count = angles;
    params.density = rho;
    let model = build_model(shape, params)?;
    let start = Instant::now();
    let report = pushgrasp_core::plan(&model);
    let elapsed_s = start.elapsed().as_secs_f64();
    Ok(Row {
        shape: shape.file.name.clone(),
        d_c,
        rho,
        angles,
        candidates: model.candidates.len(),
        q_star: report.q_star,
        best: report.best,
        elapsed_s,
        nominal_force_closure: report.nominal.force_closure.len(),
        nominal_also_best: report.nominal.also_best,
        nominal_mean_q_relative: report.nominal.mean_q_relative,
    })
}

#[derive(Debug, serde::Serialize)]
struct SweepDocument {
    rows: Vec<Row>,
    /// Section V-B over all rows: mean fraction of nominal force-closure grasps that are best.
    nominal_fraction_best_mean: f64,
    /// Section V-B over all rows: mean of (mean Q of nominal force-closure grasps / Q*).
    nominal_mean_q_relative_mean: Option<f64>,
}

pub fn run(args: &SweepArgs) -> Result<()> {
    let shapes = if args.all {
        pushgrasp_shapes::builtin_names()
            .iter()
            .map(|name| crate::args::load_builtin(name))
            .collect::<Result<Vec<_>>>()?
    } else {
        vec![args.shape.load()?]
    };
    if !args.json {
        println!(
            "{:<16} {:>5} {:>5} {:>4} {:>6} {:>6} {:>9}  {:>9}",
            "shape", "d_C", "rho", "|Phi|", "|G|", "Q*", "time (s)", "nominal FC"
        );
    }
    // Every (shape, setting) is one job; the jobs run side by side, each on
    // one thread, so both cores stay busy to the end of the sweep (a single
    // plan at a small setting is too short to split well).
    let mut jobs = Vec::new();
    for shape in &shapes {
        for &d_c in &args.dc_values {
            for &angles in &args.angle_counts {
                for &rho in &args.rho_values {
                    jobs.push((shape, d_c, angles, rho));
                }
            }
        }
    }
    let rows = run_jobs(&jobs, args)?;
    for row in &rows {
        if !args.json {
            println!(
                "{:<16} {:>5} {:>5} {:>5} {:>6} {:>6.1} {:>9.3}  {:>4} ({} best)",
                row.shape,
                row.d_c,
                row.rho,
                row.angles,
                row.candidates,
                row.q_star,
                row.elapsed_s,
                row.nominal_force_closure,
                row.nominal_also_best
            );
        }
    }
    let with_fc: Vec<&Row> = rows
        .iter()
        .filter(|r| r.nominal_force_closure > 0)
        .collect();
    let fraction_best_mean = with_fc
        .iter()
        .map(|r| r.nominal_also_best as f64 / r.nominal_force_closure as f64)
        .sum::<f64>()
        / with_fc.len().max(1) as f64;
    let relative: Vec<f64> = rows
        .iter()
        .filter_map(|r| r.nominal_mean_q_relative)
        .collect();
    let relative_mean =
        (!relative.is_empty()).then(|| relative.iter().sum::<f64>() / relative.len() as f64);
    if args.json {
        let doc = SweepDocument {
            rows,
            nominal_fraction_best_mean: fraction_best_mean,
            nominal_mean_q_relative_mean: relative_mean,
        };
        println!("{}", serde_json::to_string(&doc)?);
    } else {
        println!(
            "\nignoring uncertainty, over {} settings: {:.1}% of the nominal force-closure grasps are also best; their mean Q is {} of Q*",
            rows.len(),
            100.0 * fraction_best_mean,
            relative_mean.map_or("n/a".into(), |r| format!("{:.0}%", 100.0 * r))
        );
    }
    Ok(())
}
