//! `pushgrasp plan`: rank every candidate grasp of one part.

use std::time::Instant;

use anyhow::Result;
use clap::Args;

use crate::args::{PlannerArgs, ShapeArgs, build_model, with_threads};
use crate::report::PlanDocument;

#[derive(Debug, Args)]
pub struct PlanArgs {
    #[command(flatten)]
    pub shape: ShapeArgs,

    #[command(flatten)]
    pub planner: PlannerArgs,

    /// Worker threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,

    /// Print one JSON document instead of the table.
    #[arg(long)]
    pub json: bool,

    /// Number of grasps in the ranked table.
    #[arg(long, default_value_t = 10)]
    pub top: usize,
}

pub fn run(args: &PlanArgs) -> Result<()> {
    let shape = args.shape.load()?;
    let model = build_model(&shape, args.planner.params())?;
    let (report, elapsed, threads) = with_threads(args.threads, || {
        let start = Instant::now();
        let report = pushgrasp_core::plan(&model);
        (
            report,
            start.elapsed().as_secs_f64(),
            rayon::current_num_threads(),
        )
    })?;
    let document = PlanDocument::new(&shape, &model, &report, elapsed, threads);
    if args.json {
        println!("{}", serde_json::to_string(&document)?);
    } else {
        print!("{}", document.render_text(&report, args.top));
    }
    Ok(())
}
