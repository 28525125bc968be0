//! `pushgrasp`: robust parallel-jaw push-grasp planning under shape uncertainty.

mod args;
mod commands;
mod exit;
mod image;
mod pictures;
mod report;
mod run;

use clap::{Parser, Subcommand};

/// mimalloc instead of the system allocator: a run's messages and results
/// are many short-lived buffers, and glibc's malloc and free were about a
/// sixth of the instructions of an adaptive in-process run.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// `--version`: the package version and the git commit of the build (the
/// same commit every log's run_info records; `unknown` outside a checkout).
const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (git ",
    env!("PUSHGRASP_GIT_COMMIT"),
    ")"
);

/// Plans parallel-jaw push grasps on polygonal parts with uncertain shape.
///
/// For each candidate grasp, pushgrasp estimates by Monte Carlo over sampled
/// shape perturbations a lower bound Q (in percent) on the probability that
/// jaw 1 pushes the part into alignment without slipping and jaw 2 then
/// achieves force closure. It ranks the grasps and reports the best, g*.
///
/// Exit codes: 0 success, 1 runtime failure, 2 bad usage, 3 invalid input
/// (polygon, file, image or parameter value), 4 replay divergence, 5 damaged
/// or incomplete logs, 130 interrupted (SIGINT), 143 terminated (SIGTERM).
#[derive(Debug, Parser)]
#[command(name = "pushgrasp", version = VERSION, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Rank every candidate grasp of one part (the main job).
    #[command(allow_negative_numbers = true)]
    Plan(commands::plan::PlanArgs),
    /// Evaluate one jaw-1 approach on one exact shape and explain every step.
    #[command(allow_negative_numbers = true)]
    Eval(commands::eval::EvalArgs),
    /// The paper's parameter grid (d_C x |Phi| x rho): Q*, time and |G| per setting.
    #[command(allow_negative_numbers = true)]
    Sweep(commands::sweep::SweepArgs),
    /// Q*(n) for n = 1..N and the n after which g* stops changing, as CSV.
    #[command(allow_negative_numbers = true)]
    Convergence(commands::convergence::ConvergenceArgs),
    /// List the built-in parts.
    Shapes(commands::shapes::ShapesArgs),
    /// Planner throughput on the built-in parts (median of repeated runs).
    #[command(allow_negative_numbers = true)]
    Bench(commands::bench::BenchArgs),
    /// Counterfactual runs of allocation policies over recorded verdicts:
    /// evaluations used, regret against the reference best, summary and plot.
    #[command(allow_negative_numbers = true)]
    Experiment(commands::experiment::ExperimentArgs),
    /// Verify, re-aggregate or explain a recorded run (`plan --record`).
    #[command(allow_negative_numbers = true)]
    Replay(commands::replay::ReplayArgs),
    /// Finish a recorded run whose aggregator, perturb stage or supervisor died.
    #[command(allow_negative_numbers = true)]
    Resume(commands::resume::ResumeArgs),
    /// Inspect, print or recover an MCAP log file.
    Log(commands::log::LogArgs),
    /// Contour a photo of a part into its outline (shape file).
    #[command(allow_negative_numbers = true)]
    Contour(image::ContourArgs),
    /// A long-running grasp station: serves plan requests over iceoryx2 and HTTP.
    #[command(allow_negative_numbers = true)]
    Station(commands::station::StationArgs),
    /// Ask a running station for a plan (same flags and output as `plan`).
    #[command(allow_negative_numbers = true)]
    Request(commands::request::RequestArgs),
    /// Run one pipeline stage as its own process (started by `plan`).
    #[command(hide = true)]
    Stage(commands::stage::StageArgs),
}

/// Restores the default SIGPIPE action, so that output into a closed pipe
/// (`pushgrasp log cat ... | head`) ends the process quietly, as Unix tools
/// do. Not for `plan`, which writes to its stage processes' pipes and must see
/// a closed pipe as an error rather than die, nor for the station, which must outlive a closed
/// stderr pipe.
#[allow(unsafe_code)]
fn quiet_broken_pipes() {
    use nix::sys::signal::{SigHandler, Signal, signal};
    // SAFETY: runs first in `main`, before any thread exists, and installs the
    // default disposition (no handler code runs in signal context).
    let _ = unsafe { signal(Signal::SIGPIPE, SigHandler::SigDfl) };
}

/// Loads the shared-memory library's configuration once, quietly: without a
/// config file iceoryx2 warns "No config file was loaded" on the terminal at
/// its first use, which says nothing to a user (the defaults are what we
/// want). Its other warnings keep their level (`IOX2_LOG_LEVEL`).
fn quiet_ipc_config_lookup() {
    use iceoryx2::prelude::{LogLevel, set_log_level, set_log_level_from_env_or_default};
    set_log_level(LogLevel::Error);
    let _ = iceoryx2::config::Config::global_config();
    set_log_level_from_env_or_default();
}

fn main() {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(error) => {
            let code = exit::code_for_clap(&error);
            let _ = error.print();
            std::process::exit(code);
        }
    };
    quiet_ipc_config_lookup();
    if !matches!(
        cli.command,
        Command::Plan(_) | Command::Stage(_) | Command::Station(_)
    ) {
        quiet_broken_pipes();
    }
    let result = match &cli.command {
        Command::Plan(a) => commands::plan::run(a),
        Command::Eval(a) => commands::eval::run(a),
        Command::Sweep(a) => commands::sweep::run(a),
        Command::Convergence(a) => commands::convergence::run(a),
        Command::Shapes(a) => commands::shapes::run(a),
        Command::Bench(a) => commands::bench::run(a),
        Command::Experiment(a) => commands::experiment::run(a),
        Command::Replay(a) => commands::replay::run(a),
        Command::Resume(a) => commands::resume::run(a),
        Command::Log(a) => commands::log::run(a),
        Command::Contour(a) => image::run_contour(a),
        Command::Station(a) => commands::station::run(a),
        Command::Request(a) => commands::request::run(a),
        Command::Stage(a) => commands::stage::run(a),
    };
    match result {
        Ok(()) => std::process::exit(exit::OK),
        Err(error) => {
            eprintln!("error: {}", exit::describe(&error));
            std::process::exit(exit::code_for(&error));
        }
    }
}
