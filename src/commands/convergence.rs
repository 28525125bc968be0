//! `pushgrasp convergence`: Q*(n) for every prefix of the perturbations (the paper's Fig. 7).

use anyhow::Result;
use clap::Args;

use crate::args::{PlannerArgs, ShapeArgs, build_model, with_threads};

#[derive(Debug, Args)]
pub struct ConvergenceArgs {
    #[command(flatten)]
    pub shape: ShapeArgs,

    #[command(flatten)]
    pub planner: PlannerArgs,

    /// Worker threads (0: one per core).
    #[arg(help_heading = "Run", long, default_value_t = 0, value_parser = crate::args::parse_size)]
    pub threads: usize,

    /// Print JSON instead of CSV.
    #[arg(help_heading = "Output", long)]
    pub json: bool,

    #[command(flatten)]
    pub pictures: crate::pictures::PictureArgs,
}

#[derive(Debug, serde::Serialize)]
struct ConvergenceDocument {
    shape: String,
    perturbations: u64,
    q_star: Vec<f64>,
    best: Vec<usize>,
    best_stable_from: usize,
    final_best: Option<usize>,
    final_q_star: f64,
}

pub fn run(args: &ConvergenceArgs) -> Result<()> {
    let shape = args.shape.load()?;
    let mut params = args.planner.params_for(&shape);
    // The paper's convergence study uses 500 perturbations.
    params.perturbations = args.planner.sampling.perturbations.unwrap_or(500);
    let model = build_model(&shape, params)?;
    let report = with_threads(args.threads, || pushgrasp_core::plan(&model))?;
    let c = &report.convergence;
    args.pictures.write_convergence(&shape.file.name, c)?;
    if args.json {
        let doc = ConvergenceDocument {
            shape: shape.file.name.clone(),
            perturbations: report.perturbations,
            q_star: c.q_star.clone(),
            best: c.best.clone(),
            best_stable_from: c.best_stable_from(),
            final_best: report.best,
            final_q_star: report.q_star,
        };
        println!("{}", serde_json::to_string(&doc)?);
        return Ok(());
    }
    println!(
        "# shape={} perturbations={} best_stable_from={}",
        shape.file.name,
        report.perturbations,
        c.best_stable_from()
    );
    let mut out = crate::report::csv_writer(std::io::stdout().lock());
    out.write_record(["n", "q_star", "best_grasp", "best_changed"])?;
    for (i, (q, b)) in c.q_star.iter().zip(&c.best).enumerate() {
        let changed = i > 0 && c.best[i - 1] != *b;
        out.write_record([
            (i + 1).to_string(),
            q.to_string(),
            b.to_string(),
            u8::from(changed).to_string(),
        ])?;
    }
    out.flush()?;
    Ok(())
}
