//! `pushgrasp experiment`: counterfactual runs of allocation policies over
//! recorded verdicts (no physics once the recordings exist).

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use pushgrasp_core::allocation::counterfactual::{
    Judged, VerdictMatrix, judge, replication_order, simulate,
};
use pushgrasp_core::allocation::{AllocationReport, Policy};
use pushgrasp_core::mechanics::Scratch;
use pushgrasp_core::{ObjectModel, PlanParams, StopRule};
use rayon::prelude::*;

use crate::args::{build_model, input_error, load_builtin, parse_stop_rule, with_threads};
use crate::exit::Damaged;

#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Built-in parts to record, comma-separated (default: every built-in part).
    #[arg(long, value_delimiter = ',', value_name = "NAMES")]
    pub shapes: Vec<String>,

    /// Seeds of the recorded runs: one recording per part and seed.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1,2,3,4,5",
        value_name = "SEEDS",
        value_parser = crate::args::parse_seed
    )]
    pub part_seeds: Vec<u64>,

    /// Perturbations recorded per part and seed; the reference best is taken over all of them.
    #[arg(long, default_value_t = 2000, value_name = "N", value_parser = crate::args::parse_size)]
    pub reference: usize,

    /// Judge against a held-out reference: record twice `--reference`
    /// perturbations, run the policies over the first half and take the
    /// reference best from the second. Without it a policy that evaluates the
    /// leading grasps on most of the recorded perturbations is judged
    /// against its own verdicts (a fixed run over all of them is always right).
    #[arg(long, conflicts_with = "recordings")]
    pub held_out: bool,

    /// Use these complete recordings (`plan --record -n 2000` run directories)
    /// instead of recording; repeatable.
    #[arg(long = "recording", value_name = "RUN_DIR", conflicts_with = "shapes")]
    pub recordings: Vec<PathBuf>,

    /// A policy to compare, `NAME[:KEY=VALUE,...]`; repeatable (default: every
    /// policy with its default parameters).
    #[arg(long = "policy", value_name = "POLICY")]
    pub policies: Vec<Policy>,

    /// Replications per recording: replication 0 uses the recorded order, the
    /// others a shuffle of the recorded perturbations keyed by --seed.
    #[arg(long, default_value_t = 20, value_name = "R", value_parser = crate::args::parse_whole_number)]
    pub replications: u64,

    /// N of each counterfactual run; `fixed` evaluates every grasp on all N.
    #[arg(short = 'n', long, default_value_t = 500, value_name = "N", value_parser = crate::args::parse_whole_number)]
    pub perturbations: u64,

    /// A choice within this many Q points of the reference best counts as good.
    #[arg(long, default_value_t = 1.0, value_name = "POINTS")]
    pub epsilon: f64,

    /// Key of the replications' shuffles and of the policies' own randomness.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,

    /// A stop rule applied on top of every policy (as `plan --stop`).
    #[arg(long, default_value = "fixed", value_parser = parse_stop_rule, value_name = "RULE")]
    pub stop: StopRule,

    /// Print one JSON document (runs, summary, timings) instead of CSV.
    #[arg(long)]
    pub json: bool,

    /// Write the summary table (Markdown) here as well as to stderr.
    #[arg(long, value_name = "FILE")]
    pub summary: Option<PathBuf>,

    /// Write the regret-against-evaluations plot (SVG) here.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,

    /// Worker threads (0: one per core).
    #[arg(long, default_value_t = 0, value_parser = crate::args::parse_size)]
    pub threads: usize,
}

/// A complete recording: every grasp on every perturbation.
struct Dataset {
    part: String,
    part_seed: u64,
    matrix: VerdictMatrix,
    reference_q: Vec<f64>,
}

#[derive(Debug, Clone, serde::Serialize)]
struct Row {
    part: String,
    part_seed: u64,
    replication: u64,
    policy: String,
    stop: pushgrasp_core::allocation::StopReason,
    fraction_of_fixed: f64,
    #[serde(flatten)]
    judged: Judged,
}

#[derive(Debug, Clone, serde::Serialize)]
struct PolicySummary {
    policy: String,
    runs: usize,
    median_evaluations: f64,
    median_fraction_of_fixed: f64,
    /// Share of runs whose regret is at most `epsilon`.
    p_within_epsilon: f64,
    mean_regret: f64,
    worst_regret: f64,
    /// Median evaluations of `prune` divided by this policy's (when both ran).
    prune_over_this: Option<f64>,
}

#[derive(Debug, serde::Serialize)]
struct Timings {
    recording_s: f64,
    counterfactual_s: f64,
    counterfactual_runs: usize,
}

#[derive(Debug, serde::Serialize)]
struct Document<'a> {
    epsilon: f64,
    perturbations: u64,
    replications: u64,
    recordings: Vec<(String, u64, usize)>,
    summary: &'a [PolicySummary],
    timings: &'a Timings,
    runs: &'a [Row],
}

/// Fractions of the fixed run's evaluations at which the regret curve is sampled.
fn curve_fractions() -> Vec<f64> {
    (0..=40)
        .map(|i| 10f64.powf(-3.0 + 3.0 * i as f64 / 40.0))
        .collect()
}

/// Regret of the run's current choice at each fraction of the fixed evaluations.
fn regret_curve(report: &AllocationReport, reference_q: &[f64], q_star: f64) -> Vec<f64> {
    let mut used = Vec::with_capacity(report.convergence.best.len());
    let mut total = 0u64;
    for a in &report.allocations {
        let per_k = a.len(reference_q.len()) as u64;
        for _ in a.k_start..a.k_end.min(report.perturbations) {
            total += per_k;
            used.push(total);
        }
    }
    let fixed = report.fixed_evaluations.max(1) as f64;
    curve_fractions()
        .iter()
        .map(|f| {
            let budget = f * fixed;
            let done = used.partition_point(|&u| u as f64 <= budget);
            match done {
                0 => f64::NAN,
                n => {
                    let chosen = report.convergence.best[n - 1];
                    (q_star - reference_q[chosen]).max(0.0)
                }
            }
        })
        .collect()
}

fn record(model: &ObjectModel) -> VerdictMatrix {
    let n = model.params.perturbations as u64;
    let rows: Vec<Vec<bool>> = (0..n)
        .into_par_iter()
        .map_init(Scratch::default, |scratch, k| {
            model
                .evaluate_k(k, scratch)
                .outcomes
                .iter()
                .map(|o| o.verdict.is_success())
                .collect()
        })
        .collect();
    let mut matrix = VerdictMatrix::new(model.candidates.len());
    for row in &rows {
        // Every row has one flag per candidate by construction.
        let _ = matrix.push(row);
    }
    matrix
}

/// The recorded perturbations before row `at` and from it on, as two matrices.
fn split_rows(matrix: &VerdictMatrix, at: usize) -> (VerdictMatrix, VerdictMatrix) {
    let (mut head, mut tail) = (
        VerdictMatrix::new(matrix.grasps()),
        VerdictMatrix::new(matrix.grasps()),
    );
    let mut flags = Vec::with_capacity(matrix.grasps());
    for row in 0..matrix.perturbations() {
        flags.clear();
        flags.extend((0..matrix.grasps()).map(|g| matrix.success(row, g)));
        // Every row has one flag per candidate by construction.
        let _ = if row < at { &mut head } else { &mut tail }.push(&flags);
    }
    (head, tail)
}

fn load_recording(dir: &std::path::Path) -> Result<Dataset> {
    if !dir.is_dir() {
        bail!(input_error(format!(
            "{} is not a run directory",
            dir.display()
        )));
    }
    let run = pushgrasp_pipeline::replay::load_run(dir)
        .map_err(crate::exit::run_dir_error)
        .with_context(|| format!("reading {}", dir.display()))?;
    let event = run.object_model().ok_or_else(|| {
        Damaged(format!(
            "{}: the recording has no object model",
            dir.display()
        ))
    })?;
    let grasps = event.candidates.points.len();
    let n = event.params.perturbations as u64;
    let results = run.eval_results();
    let mut matrix = VerdictMatrix::new(grasps);
    for k in 0..n {
        let lacking = |why: &str| {
            Damaged(format!(
                "{}: the recording lacks verdicts for perturbation k = {k} ({why}); experiments need complete runs (every grasp on all N perturbations, `plan --record` with the fixed policy and no --stop)",
                dir.display()
            ))
        };
        let r = results.get(&k).ok_or_else(|| lacking("no result logged"))?;
        if r.grasps.is_some() {
            return Err(lacking("only a subset of the grasps was evaluated").into());
        }
        let outcomes = r
            .outcomes()
            .ok_or_else(|| lacking("unknown verdict codes"))?;
        let flags: Vec<bool> = outcomes.iter().map(|o| o.verdict.is_success()).collect();
        matrix
            .push(&flags)
            .map_err(|e| Damaged(format!("{}: {e}", dir.display())))?;
    }
    let reference_q = matrix.reference_q();
    Ok(Dataset {
        part: event.shape_name.clone(),
        part_seed: event.params.seed,
        matrix,
        reference_q,
    })
}

fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    let m = values.len() / 2;
    if values.len() % 2 == 1 {
        values[m]
    } else {
        0.5 * (values[m - 1] + values[m])
    }
}

fn summarise(policies: &[Policy], rows: &[Row], epsilon: f64) -> Vec<PolicySummary> {
    let mut out: Vec<PolicySummary> = policies
        .iter()
        .map(|p| {
            let label = p.to_string();
            let mine: Vec<&Row> = rows.iter().filter(|r| r.policy == label).collect();
            let runs = mine.len().max(1) as f64;
            PolicySummary {
                policy: label,
                runs: mine.len(),
                median_evaluations: median(
                    &mut mine
                        .iter()
                        .map(|r| r.judged.evaluations as f64)
                        .collect::<Vec<_>>(),
                ),
                median_fraction_of_fixed: median(
                    &mut mine.iter().map(|r| r.fraction_of_fixed).collect::<Vec<_>>(),
                ),
                p_within_epsilon: mine.iter().filter(|r| r.judged.regret <= epsilon).count() as f64
                    / runs,
                mean_regret: mine.iter().map(|r| r.judged.regret).sum::<f64>() / runs,
                worst_regret: mine.iter().map(|r| r.judged.regret).fold(0.0, f64::max),
                prune_over_this: None,
            }
        })
        .collect();
    let prune = out
        .iter()
        .find(|s| s.policy.starts_with("prune"))
        .map(|s| s.median_evaluations);
    for s in &mut out {
        s.prune_over_this = prune.map(|p| p / s.median_evaluations);
    }
    out
}

fn summary_markdown(summary: &[PolicySummary], epsilon: f64, timings: &Timings) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "| policy | runs | median evaluations | median fraction of fixed | P(regret <= {epsilon} pt) | mean regret | worst regret | prune / policy |"
    );
    let _ = writeln!(t, "|---|---:|---:|---:|---:|---:|---:|---:|");
    for s in summary {
        let _ = writeln!(
            t,
            "| `{}` | {} | {:.0} | {:.3} | {:.3} | {:.2} | {:.2} | {} |",
            s.policy,
            s.runs,
            s.median_evaluations,
            s.median_fraction_of_fixed,
            s.p_within_epsilon,
            s.mean_regret,
            s.worst_regret,
            s.prune_over_this
                .map_or("-".to_string(), |r| format!("{r:.2}x"))
        );
    }
    let _ = writeln!(
        t,
        "\nrecording: {:.1} s; {} counterfactual runs: {:.2} s",
        timings.recording_s, timings.counterfactual_runs, timings.counterfactual_s
    );
    t
}

pub fn run(args: &ExperimentArgs) -> Result<()> {
    if !(args.epsilon.is_finite() && args.epsilon >= 0.0) {
        bail!(input_error(format!(
            "--epsilon must be >= 0 (got {})",
            args.epsilon
        )));
    }
    if args.perturbations == 0 || args.replications == 0 {
        bail!(input_error("-n and --replications must be at least 1"));
    }
    let policies = if args.policies.is_empty() {
        Policy::all_defaults()
    } else {
        args.policies.clone()
    };
    let started = Instant::now();
    let datasets: Vec<Dataset> = if args.recordings.is_empty() {
        let names: Vec<String> = if args.shapes.is_empty() {
            pushgrasp_shapes::builtin_names()
                .iter()
                .map(|s| s.to_string())
                .collect()
        } else {
            args.shapes.clone()
        };
        if args.reference == 0 {
            bail!(input_error("--reference must be at least 1"));
        }
        let mut out = Vec::new();
        for name in &names {
            let shape = load_builtin(name)?;
            for &seed in &args.part_seeds {
                let recorded = if args.held_out { 2 } else { 1 } * args.reference;
                let params = PlanParams {
                    perturbations: recorded,
                    seed,
                    ..PlanParams::default()
                };
                let model = build_model(&shape, params)?;
                let all = with_threads(args.threads, || record(&model))?;
                let (matrix, reference_q) = if args.held_out {
                    let (runs, held_out) = split_rows(&all, args.reference);
                    (runs, held_out.reference_q())
                } else {
                    let reference_q = all.reference_q();
                    (all, reference_q)
                };
                out.push(Dataset {
                    part: name.clone(),
                    part_seed: seed,
                    matrix,
                    reference_q,
                });
            }
        }
        out
    } else {
        args.recordings
            .iter()
            .map(|d| load_recording(d))
            .collect::<Result<_>>()?
    };
    let recording_s = started.elapsed().as_secs_f64();

    let started = Instant::now();
    let policy_count = policies.len();
    let tasks: Vec<(usize, u64, usize)> = (0..datasets.len())
        .flat_map(|d| {
            (0..args.replications).flat_map(move |r| (0..policy_count).map(move |p| (d, r, p)))
        })
        .collect();
    let results: Vec<(Row, Vec<f64>)> = with_threads(args.threads, || {
        tasks
            .par_iter()
            .map(|&(d, r, p)| {
                let data = &datasets[d];
                let order = replication_order(data.matrix.perturbations(), args.seed, r);
                let report = simulate(
                    policies[p],
                    &data.matrix,
                    &order,
                    args.perturbations,
                    args.seed.wrapping_add(r),
                    args.stop,
                )?;
                let judged = judge(&report, &data.reference_q, args.epsilon);
                let curve = regret_curve(&report, &data.reference_q, judged.reference_q_star);
                Ok((
                    Row {
                        part: data.part.clone(),
                        part_seed: data.part_seed,
                        replication: r,
                        policy: policies[p].to_string(),
                        stop: report.stop,
                        fraction_of_fixed: report.evaluations as f64
                            / report.fixed_evaluations.max(1) as f64,
                        judged,
                    },
                    curve,
                ))
            })
            .collect::<Result<Vec<_>, pushgrasp_core::allocation::AllocationError>>()
    })?
    .context("running the policies")?;
    let timings = Timings {
        recording_s,
        counterfactual_s: started.elapsed().as_secs_f64(),
        counterfactual_runs: results.len(),
    };
    let rows: Vec<Row> = results.iter().map(|(r, _)| r.clone()).collect();
    let summary = summarise(&policies, &rows, args.epsilon);
    let table = summary_markdown(&summary, args.epsilon, &timings);
    eprint!("{table}");
    if let Some(path) = &args.summary {
        std::fs::write(path, &table).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.svg {
        let fractions = curve_fractions();
        let series: Vec<pushgrasp_render::RegretSeries> = policies
            .iter()
            .map(|p| {
                let label = p.to_string();
                let points = fractions
                    .iter()
                    .enumerate()
                    .filter_map(|(i, &f)| {
                        let values: Vec<f64> = results
                            .iter()
                            .filter(|(r, _)| r.policy == label)
                            .map(|(_, c)| c[i])
                            .filter(|v| v.is_finite())
                            .collect();
                        (!values.is_empty())
                            .then(|| (f, values.iter().sum::<f64>() / values.len() as f64))
                    })
                    .collect();
                pushgrasp_render::RegretSeries {
                    label: p.name().to_string(),
                    points,
                }
            })
            .collect();
        let title = format!(
            "mean regret against evaluations ({} recordings x {} replications, N = {})",
            datasets.len(),
            args.replications,
            args.perturbations
        );
        std::fs::write(path, pushgrasp_render::regret_svg(&series, &title))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        let doc = Document {
            epsilon: args.epsilon,
            perturbations: args.perturbations,
            replications: args.replications,
            recordings: datasets
                .iter()
                .map(|d| (d.part.clone(), d.part_seed, d.matrix.perturbations()))
                .collect(),
            summary: &summary,
            timings: &timings,
            runs: &rows,
        };
        println!("{}", serde_json::to_string(&doc)?);
        return Ok(());
    }
    let mut out = crate::report::csv_writer(std::io::stdout().lock());
    out.write_record([
        "part",
        "part_seed",
        "replication",
        "policy",
        "stop",
        "perturbations",
        "evaluations",
        "fixed_evaluations",
        "fraction_of_fixed",
        "chosen",
        "chosen_reference_q",
        "reference_best",
        "reference_q_star",
        "regret",
        "within_epsilon",
    ])?;
    for r in &rows {
        let j = &r.judged;
        let opt = |v: Option<usize>| v.map_or(String::new(), |v| v.to_string());
        out.write_record([
            r.part.clone(),
            r.part_seed.to_string(),
            r.replication.to_string(),
            r.policy.clone(),
            serde_json::to_value(r.stop)?
                .as_str()
                .unwrap_or_default()
                .to_string(),
            j.perturbations.to_string(),
            j.evaluations.to_string(),
            j.fixed_evaluations.to_string(),
            r.fraction_of_fixed.to_string(),
            opt(j.chosen),
            j.chosen_reference_q.to_string(),
            opt(j.reference_best),
            j.reference_q_star.to_string(),
            j.regret.to_string(),
            j.within_epsilon.to_string(),
        ])?;
    }
    out.flush()?;
    Ok(())
}
