//! `pushgrasp sweep`: the paper's section V-C parameter grid.

use std::time::Instant;

use anyhow::Result;
use clap::Args;

use crate::args::{PlannerArgs, ShapeArgs, build_model, with_threads};

#[derive(Debug, Args)]
pub struct SweepArgs {
    #[command(flatten)]
    pub shape: ShapeArgs,

    /// Sweep every built-in part.
    #[arg(long, conflicts_with_all = ["shape", "polygon"])]
    pub all: bool,

    /// d_C values (fractions of R_max).
    #[arg(long, value_delimiter = ',', default_value = "0,0.03,0.06,0.09")]
    pub dc_values: Vec<f64>,

    /// |Phi| values (odd).
    #[arg(long, value_delimiter = ',', default_value = "5,9,15")]
    pub angle_counts: Vec<usize>,

    /// rho values.
    #[arg(long, value_delimiter = ',', default_value = "1.5,3,5,7.5,10,15,20")]
    pub rho_values: Vec<f64>,

    #[command(flatten)]
    pub planner: PlannerArgs,

    /// Worker threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,

    /// Print JSON instead of the table.
    #[arg(long)]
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
    let mut rows = Vec::new();
    for shape in &shapes {
        for &d_c in &args.dc_values {
            for &angles in &args.angle_counts {
                for &rho in &args.rho_values {
                    let mut params = args.planner.params();
                    params.coarse_filter = d_c;
                    params.angle_count = angles;
                    params.density = rho;
                    let model = build_model(shape, params)?;
                    let (report, elapsed_s) = with_threads(args.threads, || {
                        let start = Instant::now();
                        let r = pushgrasp_core::plan(&model);
                        (r, start.elapsed().as_secs_f64())
                    })?;
                    let row = Row {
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
                    };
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
                    rows.push(row);
                }
            }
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
