//! `pushgrasp stage NAME`: one pipeline stage as its own process.
//!
//! Started by `pushgrasp plan` (which passes the shared-memory configuration
//! in the environment and the run on standard input), not by hand.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use pushgrasp_ipc::IpcConfig;
use pushgrasp_processes::{StageKind, StageOptions, run_stage};

use crate::args::input_error;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum StageName {
    Contour,
    Perturb,
    Worker,
    Aggregate,
}

#[derive(Debug, Args)]
pub struct StageArgs {
    /// Which stage this process runs.
    pub stage: StageName,

    /// Worker number (workers only).
    #[arg(long, default_value_t = 0)]
    pub instance: u32,

    /// Record this stage to DIR/<run-id>/<stage>[-<instance>].mcap.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,

    /// Stay up and serve one run after another, as the warm pipeline's
    /// commands on standard input say.
    #[arg(long)]
    pub warm: bool,
}

pub fn run(args: &StageArgs) -> Result<()> {
    let Some(ipc) = IpcConfig::from_env().context("reading the shared-memory configuration")?
    else {
        bail!(input_error(format!(
            "no run to join: stage processes are started by `pushgrasp plan` (set {})",
            pushgrasp_ipc::env::PREFIX
        )));
    };
    let kind = match args.stage {
        StageName::Contour => StageKind::Contour,
        StageName::Perturb => StageKind::Perturb,
        StageName::Worker => StageKind::Worker(args.instance),
        StageName::Aggregate => StageKind::Aggregate,
    };
    let options = StageOptions {
        ipc,
        record_dir: args.record.clone(),
        warm: args.warm,
    };
    run_stage(kind, &options).with_context(|| format!("the {} stage failed", kind.label()))
}
