//! `pushgrasp log info|cat|recover FILE`: MCAP logs for operators.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};

#[derive(Debug, Args)]
pub struct LogArgs {
    #[command(subcommand)]
    pub command: LogCommand,
}

#[derive(Debug, Subcommand)]
pub enum LogCommand {
    /// Summary of a log: run info, channels, counts, time range, completeness.
    Info {
        file: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Every message as a JSON line (CBOR decoded), in file order.
    Cat {
        file: PathBuf,
        /// Only topics containing this text (e.g. `eval_result`).
        #[arg(long)]
        topic: Option<String>,
    },
    /// Rewrite a truncated or damaged log into a finished one, keeping every readable message.
    Recover {
        file: PathBuf,
        /// Output file (default: FILE with `.recovered.mcap`).
        #[arg(long, short)]
        output: Option<PathBuf>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(args: &LogArgs) -> Result<()> {
    match &args.command {
        LogCommand::Info { file, json } => {
            let info =
                pushgrasp_log::info(file).with_context(|| format!("reading {}", file.display()))?;
            if *json {
                println!("{}", serde_json::to_string_pretty(&info.to_json())?);
            } else {
                print!("{info}");
            }
        }
        LogCommand::Cat { file, topic } => {
            let log =
                pushgrasp_log::read(file).with_context(|| format!("reading {}", file.display()))?;
            use std::io::Write as _;
            let mut out = std::io::stdout().lock();
            for m in &log.messages {
                if topic
                    .as_ref()
                    .is_some_and(|t| !m.topic.contains(t.as_str()))
                {
                    continue;
                }
                if writeln!(out, "{}", pushgrasp_log::message_json_line(m)).is_err() {
                    break; // a closed pipe (e.g. `| head`) is not an error
                }
            }
            if let Some(r) = log.status.recovery() {
                eprintln!(
                    "warning: {} is not a finished log; {} messages recovered, {} bytes unreadable",
                    file.display(),
                    r.messages,
                    r.unreadable_bytes
                );
            }
        }
        LogCommand::Recover { file, output, json } => {
            let output = output.clone().unwrap_or_else(|| {
                let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or("log");
                file.with_file_name(format!("{stem}.recovered.mcap"))
            });
            let report = pushgrasp_log::recover(file, &output)
                .with_context(|| format!("recovering {}", file.display()))?;
            if *json {
                println!(
                    "{}",
                    serde_json::json!({
                        "input": file,
                        "output": report.output,
                        "messages": report.messages,
                        "unreadable_bytes": report.unreadable_bytes,
                        "input_complete": report.input_status.is_complete(),
                    })
                );
            } else {
                println!(
                    "recovered {} messages from {} into {} ({} bytes unreadable{})",
                    report.messages,
                    file.display(),
                    report.output.display(),
                    report.unreadable_bytes,
                    if report.input_status.is_complete() {
                        "; the input was already complete"
                    } else {
                        ""
                    }
                );
            }
        }
    }
    Ok(())
}
