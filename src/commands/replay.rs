//! `pushgrasp replay RUN_DIR`: verify, re-aggregate or explain a recorded run.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use pushgrasp_core::StopRule;
use pushgrasp_pipeline::replay::{self, Outcome, ReplayError, StageStatus};

use crate::args::{input_error, parse_stop_rule};
use crate::exit::{Damaged, Diverged};
use crate::pictures::PictureArgs;

#[derive(Debug, Args)]
#[command(group = clap::ArgGroup::new("mode").required(true).args(["verify", "aggregate_only", "explain"]))]
pub struct ReplayArgs {
    /// The run directory (`DIR/<run-id>` of `plan --record`).
    pub run_dir: PathBuf,

    /// Re-run every stage on its logged inputs and compare with its logged
    /// outputs; exit 0 only when every log is complete, undamaged and
    /// identical, 4 when the code computes something else on complete inputs,
    /// 5 when logs are damaged or incomplete (what could be read is checked).
    #[arg(long)]
    pub verify: bool,

    /// Fold the logged evaluation results again (no physics), optionally with
    /// another --stop rule or -n. Exits 4 when the fold differs from the logged
    /// plan result, 5 when a result it needed (or the logged plan result) was
    /// lost in damaged logs.
    #[arg(long)]
    pub aggregate_only: bool,

    /// Explain one logged (grasp, perturbation) pair with today's code. Exits 4
    /// when the logged verdict differs, 5 when the pair was lost in damaged logs.
    #[arg(long, requires_all = ["grasp", "perturbation"])]
    pub explain: bool,

    /// With --aggregate-only: the stop rule to apply instead of the run's.
    #[arg(long, value_parser = parse_stop_rule, value_name = "RULE")]
    pub stop: Option<StopRule>,

    /// With --aggregate-only: run this allocation policy over the logged
    /// verdicts (`NAME[:KEY=VALUE,...]`, see `plan --help`), a counterfactual run.
    #[arg(long, value_name = "POLICY", requires = "aggregate_only")]
    pub policy: Option<pushgrasp_core::allocation::Policy>,

    /// With --aggregate-only: the number of perturbations to fold instead of the run's N.
    #[arg(short = 'n', long, value_name = "N", value_parser = crate::args::parse_perturbations)]
    pub perturbations: Option<usize>,

    /// With --explain: the candidate grasp index.
    #[arg(long, value_name = "I", value_parser = crate::args::parse_size)]
    pub grasp: Option<usize>,

    /// With --explain: the perturbation index k.
    #[arg(long, value_name = "K", value_parser = crate::args::parse_whole_number)]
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
        .map_err(crate::exit::run_dir_error)
        .with_context(|| format!("reading {}", args.run_dir.display()))?;
    if args.verify {
        let report = replay::verify(&run).map_err(classify)?;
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
                    StageStatus::Damaged {
                        inputs,
                        outputs,
                        unverified_outputs,
                        unlogged_outputs,
                        damage,
                        ..
                    } => format!(
                        "DAMAGED log ({damage}); what could be read matches: {inputs} inputs, {outputs} outputs identical, {unverified_outputs} logged outputs after lost data unverifiable, {unlogged_outputs} replayed outputs not in the log"
                    ),
                    StageStatus::Diverged(d) => format!("DIVERGED at {} #{}", d.schema, d.sequence),
                };
                let extra = match (s.rejected, s.undecodable) {
                    (0, 0) => String::new(),
                    (r, u) => format!(
                        " [{r} rejected inputs, {u} log messages undecodable or unresolved]"
                    ),
                };
                println!("{:<12} {status}{extra}", s.stage);
            }
            for w in &report.idle_workers {
                println!(
                    "{:<12} took no part: no log, and no stage heard from it",
                    format!("worker-{w}")
                );
            }
            for m in &report.missing {
                println!("missing: {m}");
            }
            match report.outcome {
                Outcome::Complete => println!("verified: every log is complete and identical"),
                Outcome::Damaged => println!(
                    "NOT VERIFIED: {} damaged or incomplete log(s); what could be read matches",
                    report.damaged.len()
                ),
                Outcome::Diverged => {}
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
        if report.outcome == Outcome::Damaged {
            bail!(Damaged(format!(
                "the run's logs are damaged or incomplete, so it could not be verified: {}",
                report.damaged.join("; ")
            )));
        }
        return Ok(());
    }
    if args.aggregate_only
        && let Some(policy) = args.policy
    {
        let r = replay::aggregate_with_policy(&run, policy, args.stop, args.perturbations)?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&r)?);
        } else {
            let rep = &r.report;
            println!(
                "policy {}: {} perturbations, {} evaluations ({:.1}% of the fixed run's {}), stopped: {}; g* = {}, Q* = {:.1}%",
                rep.policy,
                rep.perturbations,
                rep.evaluations,
                100.0 * rep.evaluations as f64 / rep.fixed_evaluations.max(1) as f64,
                rep.fixed_evaluations,
                serde_json::to_value(rep.stop)?.as_str().unwrap_or_default(),
                rep.best.map_or("-".into(), |b| b.to_string()),
                rep.q_star
            );
        }
        if let Some(m) = r.missing {
            let what = match m.grasp {
                Some(g) => format!("grasp {g} on perturbation k = {}", m.k),
                None => format!("any grasp on perturbation k = {}", m.k),
            };
            bail!(Damaged(format!(
                "the recording lacks a verdict the policy asked for: {what}; the counterfactual run stopped there (record a complete run: fixed policy, no --stop)"
            )));
        }
        return Ok(());
    }
    if args.aggregate_only {
        let r = replay::aggregate_only(&run, args.stop, args.perturbations).map_err(classify)?;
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
            for d in &r.damaged {
                println!("damaged: {d}");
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
        return match r.outcome {
            Outcome::Complete => Ok(()),
            Outcome::Diverged => bail!(Diverged(
                "the re-aggregation differs from the logged plan result".into()
            )),
            Outcome::Damaged => bail!(Damaged(format!(
                "{}; damaged: {}",
                match r.missing_from {
                    Some(k) => format!("the result for k = {k} was lost, so the fold is partial"),
                    None => "the logged plan result was lost, so nothing confirms the fold".into(),
                },
                r.damaged.join("; ")
            ))),
        };
    }
    let (Some(grasp), Some(k)) = (args.grasp, args.perturbation) else {
        bail!(input_error(
            "--explain needs --grasp I and --perturbation K"
        ));
    };
    let logged = replay::explain_logged(&run, grasp, k).map_err(|e| match e {
        ReplayError::Damaged(m) => anyhow::Error::new(Damaged(m)),
        e => input_error(e.to_string()),
    })?;
    let units = run.object_model().map_or("", |m| m.units.as_str());
    args.pictures.write_explanation(
        &logged.part,
        &logged.explanation,
        &format!("grasp {grasp} on perturbation {k}"),
        units,
    )?;
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "logged_verdict": logged.logged_verdict, "explanation": logged.explanation })
        );
    } else {
        print!(
            "{}",
            crate::commands::eval::render(&logged.explanation, units)
        );
        match logged.logged_verdict {
            Some(v) if v == logged.explanation.outcome.verdict => {
                println!("the recording logged the same verdict")
            }
            Some(v) => println!("the recording logged a DIFFERENT verdict: {}", v.describe()),
            None if logged.outcome == Outcome::Damaged => println!(
                "the recording's result for this pair is not in the readable logs (damaged: {})",
                logged.damaged.join("; ")
            ),
            None => println!("the recording has no logged result for this pair"),
        }
    }
    match logged.outcome {
        Outcome::Complete => Ok(()),
        Outcome::Diverged => bail!(Diverged(format!(
            "the recording logged another verdict for grasp {grasp} on perturbation {k}"
        ))),
        Outcome::Damaged => bail!(Damaged(format!(
            "the logged result for grasp {grasp} on perturbation {k} was lost; damaged: {}",
            logged.damaged.join("; ")
        ))),
    }
}

/// Maps a replay error to its exit code: lost data is [`Damaged`] (5).
fn classify(e: ReplayError) -> anyhow::Error {
    match e {
        ReplayError::Damaged(m) => anyhow::Error::new(Damaged(m)),
        e => anyhow::Error::new(e),
    }
}
