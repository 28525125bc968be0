//! `pushgrasp plan`: rank every candidate grasp of one part.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use pushgrasp_ipc::{Prefix, RunLock};
use pushgrasp_run::{Mode, ProcessMode, Run, RunFailure};

use crate::args::{PlannerArgs, ShapeArgs, build_model, input_error};
use crate::pictures::PictureArgs;
use crate::report::PlanDocument;
use crate::run::{ProgressView, new_run_id, record_dir, run_info, watch_signals};

/// The most evaluation workers `--workers` accepts: each is a process (or
/// thread) with its own shared-memory ports, and far more than the cores only
/// adds start-up time and contention.
pub const MAX_WORKERS: usize = 64;

#[derive(Debug, Args)]
pub struct PlanArgs {
    #[command(flatten)]
    pub shape: ShapeArgs,

    #[command(flatten)]
    pub planner: PlannerArgs,

    /// Evaluation workers: worker processes, or threads with --in-process (0:
    /// one per core; at most 64).
    #[arg(
        long,
        alias = "threads",
        default_value_t = 0,
        value_name = "M",
        help_heading = "Run",
        value_parser = crate::args::parse_size
    )]
    pub workers: usize,

    /// Run every stage as a thread of this process instead of separate
    /// processes over shared memory.
    #[arg(long, help_heading = "Run")]
    pub in_process: bool,

    /// Seconds a worker may hold a lease before it is given to another worker.
    #[arg(long, default_value_t = 10.0, value_name = "S", help_heading = "Run")]
    pub lease_timeout: f64,

    /// iceoryx2 prefix id for this run's services (default: derived from the
    /// run id). Lets tools and tests attach to a run.
    #[arg(long, value_name = "ID", hide = true)]
    pub ipc_prefix: Option<String>,

    /// Record every stage to DIR/<run-id>/<stage>.mcap (default DIR: ./runs).
    #[arg(long, value_name = "DIR", num_args = 0..=1, help_heading = "Run")]
    pub record: Option<Option<PathBuf>>,

    /// Run id for the recording (default: UTC time plus a random suffix).
    #[arg(long, value_name = "ID", help_heading = "Run")]
    pub run_id: Option<String>,

    /// Print one JSON document on stdout (progress goes to stderr as JSON Lines).
    #[arg(long, help_heading = "Output")]
    pub json: bool,

    /// No progress output.
    #[arg(long, short = 'q', help_heading = "Output")]
    pub quiet: bool,

    /// Number of grasps in the ranked table.
    #[arg(long, default_value_t = 10, help_heading = "Output", value_parser = crate::args::parse_size)]
    pub top: usize,

    #[command(flatten)]
    pub pictures: PictureArgs,
}

pub fn run(args: &PlanArgs) -> Result<()> {
    let shape = args.shape.load()?;
    let params = args.planner.params_for(&shape);
    // Validate up front so bad input fails with a clear message before any stage starts.
    let model = build_model(&shape, params.clone())?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if args.workers > MAX_WORKERS {
        bail!(input_error(format!(
            "--workers {} is more than {MAX_WORKERS}; this machine has {cores} core(s), and \
             `--workers 0` (the default) runs one worker per core",
            args.workers
        )));
    }
    let workers = match args.workers {
        0 => cores.min(MAX_WORKERS),
        n => n,
    } as u32;
    if !(args.lease_timeout.is_finite() && args.lease_timeout > 0.0) {
        bail!(input_error(
            "--lease-timeout must be a positive number of seconds"
        ));
    }
    let run_id = args.run_id.clone().unwrap_or_else(new_run_id);
    // A bad --run-id is the user's input: say so before any stage starts.
    pushgrasp_log::StageLog::new(&run_id, "plan", None)
        .map_err(|e| input_error(format!("--run-id: {e}")))?;
    // One live multi-process run per run id (for this user): a second start is refused,
    // not merged. Held until the run is over.
    let mut live = match args.in_process {
        true => None,
        false => Some(RunLock::acquire(&run_id).context("starting the run")?),
    };
    let mode = if args.in_process {
        Mode::InProcess
    } else {
        let prefix = match &args.ipc_prefix {
            Some(id) => Prefix::for_run(id).map_err(|e| input_error(e.to_string()))?,
            None => Prefix::for_run_id(&run_id),
        };
        // So that the next run removes this one's shared memory should this process be
        // killed before it does.
        if let Some(lock) = &mut live {
            lock.name_prefix(&prefix).context("starting the run")?;
        }
        let exe = std::env::current_exe().context("locating the pushgrasp executable")?;
        Mode::Processes(ProcessMode::new(exe, prefix, workers, &model))
    };
    let mut info = run_info(&run_id, &params, mode.name(), workers);
    info.lease_timeout_ms = (args.lease_timeout * 1000.0).round() as u64;
    let mut run = Run::new(info, shape.request(params), workers, mode);
    let signals = watch_signals()?;
    run.cancel = signals.cancel.clone();
    run.record_dir = record_dir(&args.record);
    let view = ProgressView::new(model.params.perturbations as u64, args.json, args.quiet);
    // The latest progress, to report the best result so far if a signal stops the run.
    let latest = std::cell::RefCell::new(None::<pushgrasp_events::Progress>);
    let start = Instant::now();
    let outcome = run.execute(|p| {
        view.update(p);
        *latest.borrow_mut() = Some(p.clone());
    });
    view.finish();
    let finished = match outcome {
        Ok(f) => f,
        Err(e) => {
            if let Some(signal) = signals.received() {
                return interrupted(signal, latest.borrow().as_ref(), args);
            }
            if matches!(e, RunFailure::Cancelled) {
                bail!("{}", RunFailure::Cancelled);
            }
            return Err(e).context("the planning pipeline failed");
        }
    };
    for stopped in &finished.stopped_workers {
        eprintln!(
            "warning: {stopped}; its leases went to the other workers after the lease timeout"
        );
    }
    for lost in &finished.lost_workers {
        eprintln!("warning: {lost}; its work was given to the other workers");
    }
    if !finished.leftovers.is_empty() {
        eprintln!(
            "warning: {} shared-memory files of the run could not be removed",
            finished.leftovers.len()
        );
    }
    let elapsed = start.elapsed().as_secs_f64();
    let report = &finished.result.report;
    let workers = workers as usize;
    let (document, redraw) =
        plan_document(&shape, &model, report, elapsed, workers, run_id, &finished);
    if let Some(warning) = redraw {
        eprintln!("warning: {warning}");
    }
    args.pictures
        .write_plan(&model, report, &shape.file.name, &shape.file.units)?;
    if args.json {
        println!("{}", serde_json::to_string(&document)?);
    } else {
        print!("{}", document.render_text(report, args.top));
        if let Some(dir) = &finished.run_dir {
            println!("recorded to {}", dir.display());
        }
    }
    Ok(())
}

/// The `plan --json` document of a finished run (the station answers with the same), and
/// the redraw warning (already in its `warnings`) for stderr.
pub fn plan_document(
    shape: &crate::args::LoadedShape,
    model: &pushgrasp_core::ObjectModel,
    report: &pushgrasp_core::PlanReport,
    elapsed: f64,
    workers: usize,
    run_id: String,
    finished: &pushgrasp_run::Finished,
) -> (PlanDocument, Option<String>) {
    let mut document = PlanDocument::new(shape, model, report, elapsed, workers);
    document.run_id = Some(run_id);
    document.run_dir = finished.run_dir.clone();
    document.warnings = crate::args::model_warnings(model);
    let redraw = crate::report::redraw_warning(model, report);
    if let Some(warning) = &redraw {
        document.warnings.push(warning.clone());
    }
    (document, redraw)
}

/// A run stopped by SIGINT or SIGTERM: the best result so far, marked as
/// interrupted (on stdout, as the result would have been), then the error
/// that sets the exit code. The stages have finished any recording by now.
fn interrupted(
    signal: crate::exit::Interrupted,
    latest: Option<&pushgrasp_events::Progress>,
    args: &PlanArgs,
) -> Result<()> {
    if args.json {
        let document = serde_json::json!({
            "interrupted": true,
            "signal": signal.signal(),
            "perturbations": latest.map_or(0, |p| p.done),
            "requested": latest.map(|p| p.total),
            "best": latest.and_then(|p| p.best.map(|index| serde_json::json!({
                "index": index,
                "q": p.q_star,
            }))),
        });
        println!("{document}");
    } else {
        match latest.and_then(|p| p.best.map(|b| (p, b))) {
            Some((p, best)) => println!(
                "INTERRUPTED after {} of {} perturbations: best so far g* = grasp {best}, \
                 Q* = {:.1}% (not a final result)",
                p.done, p.total, p.q_star
            ),
            None => println!("INTERRUPTED before the first perturbation was folded: no result"),
        }
    }
    Err(
        anyhow::Error::new(signal).context(if args.record.is_some() {
            "the run was stopped; the recording was finished cleanly"
        } else {
            "the run was stopped"
        }),
    )
}
