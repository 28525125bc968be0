//! `pushgrasp plan`: rank every candidate grasp of one part.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use pushgrasp_events::{PlanRequest, ShapeInput};
use pushgrasp_pipeline::{RunConfig, RunError, run_in_process};

use crate::args::{PlannerArgs, ShapeArgs, build_model};
use crate::pictures::PictureArgs;
use crate::report::PlanDocument;
use crate::run::{ProgressView, cancel_on_signals, new_run_id, record_dir, run_info};

#[derive(Debug, Args)]
pub struct PlanArgs {
    #[command(flatten)]
    pub shape: ShapeArgs,

    #[command(flatten)]
    pub planner: PlannerArgs,

    /// Worker threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,

    /// Record every stage to DIR/<run-id>/<stage>.mcap (default DIR: ./runs).
    #[arg(long, value_name = "DIR", num_args = 0..=1)]
    pub record: Option<Option<PathBuf>>,

    /// Run id for the recording (default: UTC time plus a random suffix).
    #[arg(long, value_name = "ID")]
    pub run_id: Option<String>,

    /// Print one JSON document on stdout (progress goes to stderr as JSON Lines).
    #[arg(long)]
    pub json: bool,

    /// No progress output.
    #[arg(long, short = 'q')]
    pub quiet: bool,

    /// Number of grasps in the ranked table.
    #[arg(long, default_value_t = 10)]
    pub top: usize,

    #[command(flatten)]
    pub pictures: PictureArgs,
}

pub fn run(args: &PlanArgs) -> Result<()> {
    let shape = args.shape.load()?;
    let params = args.planner.params();
    // Validate up front so bad input fails with a clear message before any stage starts.
    let model = build_model(&shape, params.clone())?;
    let workers = match args.threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    } as u32;
    let run_id = args.run_id.clone().unwrap_or_else(new_run_id);
    let config = RunConfig {
        run_info: run_info(&run_id, &params, "in-process", workers),
        workers,
        record_dir: record_dir(&args.record),
        cancel: cancel_on_signals()?,
    };
    let request = PlanRequest {
        shape: ShapeInput {
            name: shape.file.name.clone(),
            units: shape.file.units.clone(),
            vertices: shape.vertices.iter().map(|p| [p.x, p.y]).collect(),
            center_of_mass: shape.center_of_mass.map(|p| [p.x, p.y]),
        },
        params,
    };
    let view = ProgressView::new(model.params.perturbations as u64, args.json, args.quiet);
    let start = Instant::now();
    let outcome = run_in_process(request, &config, |p| view.update(p));
    view.finish();
    let output = match outcome {
        Ok(o) => o,
        Err(RunError::Cancelled) => {
            bail!("interrupted: the run was cancelled; any recording was finished cleanly")
        }
        Err(e) => return Err(e).context("the planning pipeline failed"),
    };
    let elapsed = start.elapsed().as_secs_f64();
    let report = output.result.report;
    let mut document = PlanDocument::new(&shape, &model, &report, elapsed, workers as usize);
    document.run_id = Some(run_id);
    document.run_dir = output.run_dir.clone();
    args.pictures
        .write_plan(&model, &report, &shape.file.name)?;
    if args.json {
        println!("{}", serde_json::to_string(&document)?);
    } else {
        print!("{}", document.render_text(&report, args.top));
        if let Some(dir) = &output.run_dir {
            println!("recorded to {}", dir.display());
        }
    }
    Ok(())
}
