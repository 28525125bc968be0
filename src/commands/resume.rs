//! `pushgrasp resume RUN_DIR`: finish a recorded run whose aggregator, perturb stage or
//! supervisor died, from what its workers logged.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use pushgrasp_pipeline::replay;
use pushgrasp_pipeline::resume::{ResumeError, resume};

use crate::args::input_error;
use crate::exit::Damaged;

#[derive(Debug, Args)]
pub struct ResumeArgs {
    /// The run directory (`DIR/<run-id>` of `plan --record`).
    pub run_dir: PathBuf,

    /// Print one JSON document: the plan report and what the continuation did.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &ResumeArgs) -> Result<()> {
    if !args.run_dir.is_dir() {
        bail!(input_error(format!(
            "{} is not a run directory",
            args.run_dir.display()
        )));
    }
    let run = replay::load_run(&args.run_dir)
        .map_err(crate::exit::run_dir_error)
        .with_context(|| format!("reading {}", args.run_dir.display()))?;
    let resumed = match resume(&run) {
        Ok(r) => r,
        Err(e @ ResumeError::Incomplete { .. }) => bail!(Damaged(e.to_string())),
        Err(e) => return Err(e).context("resuming the run"),
    };
    let report = &resumed.result.report;
    if args.json {
        let doc = serde_json::json!({
            "run_dir": args.run_dir,
            "already_complete": resumed.already_complete,
            "reused": resumed.reused,
            "evaluated": resumed.evaluated,
            "logs": resumed.logs,
            "report": report,
        });
        println!("{}", serde_json::to_string(&doc)?);
        return Ok(());
    }
    if resumed.already_complete {
        println!("the run is complete: nothing to resume");
    } else {
        println!(
            "resumed: {} logged perturbation results reused, {} evaluated now",
            resumed.reused, resumed.evaluated
        );
        for log in &resumed.logs {
            println!("recorded to {}", log.display());
        }
    }
    println!(
        "{} perturbations{}: g* = {}, Q* = {:.1}%",
        report.perturbations,
        if report.stopped_early {
            " (stopped early by the rule)"
        } else {
            ""
        },
        report.best.map_or("-".into(), |b| b.to_string()),
        report.q_star
    );
    for (rank, &i) in report.ranking().iter().take(5).enumerate() {
        let g = &report.grasps[i];
        println!(
            "{:>4}  grasp {:>5}  Q {:>5.1}  [{:.1}, {:.1}]",
            rank + 1,
            i,
            g.q,
            g.ci95.0,
            g.ci95.1
        );
    }
    Ok(())
}
