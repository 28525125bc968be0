//! `pushgrasp replay RUN_DIR`: verify, re-aggregate or explain a recorded run.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use pushgrasp_core::StopRule;
use pushgrasp_pipeline::replay::{self, StageStatus};

use crate::args::{input_error, parse_stop_rule};
use crate::exit::Diverged;
use crate::pictures::PictureArgs;

#[derive(Debug, Args)]
#[command(group = clap::ArgGroup::new("mode").required(true).args(["verify", "aggregate_only", "explain"]))]
pub struct ReplayArgs {
    /// The run directory (`DIR/<run-id>` of `plan --record`).
    pub run_dir: PathBuf,

    /// Re-run every stage on its logged inputs and compare with its logged
    /// outputs; exit 0 when identical, 4 at the first divergence.
    #[arg(long)]
    pub verify: bool,

    /// Fold the logged evaluation results again (no physics), optionally with
    /// another --stop rule or -n.
    #[arg(long)]
    pub aggregate_only: bool,

    /// Explain one logged (grasp, perturbation) pair with today's code.
    #[arg(long, requires_all = ["grasp", "perturbation"])]
    pub explain: bool,

    /// With --aggregate-only: the stop rule to apply instead of the run's.
    #[arg(long, value_parser = parse_stop_rule, value_name = "RULE")]
    pub stop: Option<StopRule>,

    /// With --aggregate-only: the number of perturbations to fold instead of the run's N.
    #[arg(short = 'n', long, value_name = "N")]
    pub perturbations: Option<usize>,

    /// With --explain: the candidate grasp index.
    #[arg(long, value_name = "I")]
    pub grasp: Option<usize>,

    /// With --explain: the perturbation index k.
    #[arg(long, value_name = "K")]
    pub perturbation: Option<u64>,

    /// Print JSON.
    #[arg(long)]
    pub json: bool,

    #[command(flatten)]
    pub pictures: PictureArgs,
}

pub fn run(args: &ReplayArgs) -> Result<()> {
    if !args.run_dir.is_dir() {
        bail!(input_error(format!(
            "{} is not a run directory",
            args.run_dir.display()
        )));
    }
    let run = replay::load_run(&args.run_dir)
        .with_context(|| format!("reading {}", args.run_dir.display()))?;
    if args.verify {
        let report = replay::verify(&run)?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            for s in &report.stages {
                let status = match &s.status {
                    StageStatus::Identical { inputs, outputs } => {
                        format!("identical ({inputs} inputs, {outputs} outputs)")
                    }
                    StageStatus::Origin { outputs } => {
                        format!("origin of the run ({outputs} messages sent)")
                    }
                    StageStatus::Truncated {
                        inputs,
                        outputs,
                        unlogged_outputs,
                    } => format!(
                        "identical up to the end of the truncated log ({inputs} inputs, {outputs} outputs; {unlogged_outputs} replayed outputs were never logged)"
                    ),
                    StageStatus::Diverged(d) => format!("DIVERGED at {} #{}", d.schema, d.sequence),
                };
                let extra = match (s.rejected, s.undecodable) {
                    (0, 0) => String::new(),
                    (r, u) => format!(" [{r} rejected inputs, {u} undecodable log messages]"),
                };
                println!("{:<12} {status}{extra}", s.stage);
            }
            for m in &report.missing {
                println!("missing: {m}");
            }
            if let Some(d) = report.first_divergence() {
                println!(
                    "first divergence: stage {}, event {} (sequence {}){}{}, at {}: logged {} vs replayed {}",
                    d.stage,
                    d.schema,
                    d.sequence,
                    d.k.map_or(String::new(), |k| format!(", k = {k}")),
                    d.grasp.map_or(String::new(), |g| format!(", grasp {g}")),
                    if d.path.is_empty() {
                        "the message"
                    } else {
                        &d.path
                    },
                    d.logged,
                    d.replayed
                );
            }
        }
        if let Some(d) = report.first_divergence() {
            bail!(Diverged(format!(
                "replay diverged from the recording in stage {} ({})",
                d.stage, d.schema
            )));
        }
        return Ok(());
    }
    if args.aggregate_only {
        let r = replay::aggregate_only(&run, args.stop, args.perturbations)?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&r)?);
        } else {
            let rep = &r.report;
            println!(
                "re-aggregated {} perturbations ({} requested{}): g* = {}, Q* = {:.1}%",
                rep.perturbations,
                r.requested,
                if rep.stopped_early {
                    ", stopped early by the rule"
                } else {
                    ""
                },
                rep.best.map_or("-".into(), |b| b.to_string()),
                rep.q_star
            );
            if let Some(k) = r.missing_from {
                println!("missing: the logs hold no result for k = {k}; the fold stops there");
            }
            match r.matches_logged {
                Some(true) => println!("identical to the logged plan result"),
                Some(false) => println!("DIFFERENT from the logged plan result"),
                None => {}
            }
            for (rank, &i) in rep.ranking().iter().take(5).enumerate() {
                let g = &rep.grasps[i];
                println!(
                    "{:>4}  grasp {:>5}  Q {:>5.1}  [{:.1}, {:.1}]",
                    rank + 1,
                    i,
                    g.q,
                    g.ci95.0,
                    g.ci95.1
                );
            }
        }
        return Ok(());
    }
    let (Some(grasp), Some(k)) = (args.grasp, args.perturbation) else {
        bail!(input_error(
            "--explain needs --grasp I and --perturbation K"
        ));
    };
    let logged = replay::explain_logged(&run, grasp, k).map_err(|e| input_error(e.to_string()))?;
    args.pictures.write_explanation(
        &logged.part,
        &logged.explanation,
        &format!("grasp {grasp} on perturbation {k}"),
    )?;
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "logged_verdict": logged.logged_verdict, "explanation": logged.explanation })
        );
    } else {
        print!("{}", crate::commands::eval::render(&logged.explanation));
        match logged.logged_verdict {
            Some(v) if v == logged.explanation.outcome.verdict => {
                println!("the recording logged the same verdict")
            }
            Some(v) => println!("the recording logged a DIFFERENT verdict: {}", v.describe()),
            None => println!("the recording has no logged result for this pair (truncated run?)"),
        }
    }
    Ok(())
}
