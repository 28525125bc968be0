//! `pushgrasp log info|cat|recover FILE` and `log export RUN_DIR`: MCAP logs for operators.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::{Args, Subcommand};

use crate::exit::Damaged;

/// The error (exit code 5) for a damaged or unfinished log: names the file, the kinds of
/// damage and how many messages were lost.
fn damaged(file: &std::path::Path, recovery: &pushgrasp_log::Recovery) -> Damaged {
    Damaged(format!(
        "{} is damaged or incomplete ({})",
        file.display(),
        recovery.describe()
    ))
}

/// An empty file is a log whose writer never flushed (every message lost): exit 5, like
/// other incomplete logs. A missing or non-MCAP file is invalid input (3).
fn read_error(file: &std::path::Path, doing: &str, e: pushgrasp_log::Error) -> anyhow::Error {
    match e {
        pushgrasp_log::Error::Empty => anyhow::Error::new(Damaged(format!(
            "{} is empty (0 bytes): the writer never flushed, so every message is lost",
            file.display()
        ))),
        // A file that is missing or not MCAP at all is the user's input, as for
        // `plan --polygon` (exit 3); a real log with damage is exit 5.
        e @ (pushgrasp_log::Error::NotMcap | pushgrasp_log::Error::Io { .. }) => {
            anyhow::Error::new(crate::exit::InputError(format!(
                "{doing} {}: {e}",
                file.display()
            )))
        }
        e => anyhow::Error::new(e).context(format!("{doing} {}", file.display())),
    }
}

#[derive(Debug, Args)]
pub struct LogArgs {
    #[command(subcommand)]
    pub command: LogCommand,
}

#[derive(Debug, Subcommand)]
pub enum LogCommand {
    /// Summary of a log: run info, channels, counts, time range, completeness.
    /// Exits 5 when the file is damaged or unfinished (after printing the summary).
    Info {
        file: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Every message as a JSON line (CBOR decoded), in file order. Exits 5 when the file
    /// is damaged or unfinished (after printing every readable message).
    Cat {
        file: PathBuf,
        /// Only topics containing this text (e.g. `eval_result`).
        #[arg(long)]
        topic: Option<String>,
    },
    /// Write a JSON-encoded copy of a recorded run that Foxglove opens without plugins.
    ///
    /// Every logged message as JSON (bytes as base64) with the JSON Schema of
    /// its JSON form, on `/<file>/...` topics (`/worker-1/out/eval_result`);
    /// `/scene`, a foxglove.SceneUpdate in metres at the part's true size;
    /// `/plot/q_star`, `/plot/gstar` (per perturbation) and `/plot/progress`
    /// for the Plot panel; `/result/grasps`, every candidate's Q at the end.
    /// The run's own logs are not changed. Exits 5 when a stage log is damaged,
    /// unfinished or unreadable (after writing what could be read).
    #[command(allow_negative_numbers = true)]
    Export {
        /// The run directory (`runs/<run-id>`).
        run_dir: PathBuf,
        /// The file to write (created or replaced).
        #[arg(long, short)]
        out: PathBuf,
        /// Millimetres per pixel, for a part in pixels (a shape file in `px`);
        /// parts in millimetres (CAD, scaled photos) need none.
        #[arg(long, value_name = "MM_PER_PX")]
        scale: Option<f64>,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Rewrite a truncated or damaged log into a finished one, keeping every readable
    /// message. Exits 5 when the input was damaged or unfinished (the output is written all
    /// the same, and says what was lost in its `pushgrasp.recovery` metadata), 0 when the
    /// input was already complete.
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
            let info = pushgrasp_log::info(file).map_err(|e| read_error(file, "reading", e))?;
            if *json {
                println!("{}", serde_json::to_string_pretty(&info.to_json())?);
            } else {
                print!("{info}");
            }
            if let Some(r) = info.status.recovery() {
                bail!(damaged(file, r));
            }
        }
        LogCommand::Cat { file, topic } => {
            let log = pushgrasp_log::read(file).map_err(|e| read_error(file, "reading", e))?;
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
                drop(out);
                bail!(damaged(file, r));
            }
        }
        LogCommand::Export {
            run_dir,
            out,
            scale,
            json,
        } => {
            let summary = super::export::export(run_dir, out, *scale)?;
            for w in &summary.warnings {
                eprintln!("warning: {w}");
            }
            if *json {
                println!("{}", serde_json::to_string_pretty(&summary)?);
            } else {
                println!(
                    "wrote {}: {} messages from {} stage logs as JSON, {} derived (scene at {} m per {}){}",
                    summary.output.display(),
                    summary.copied_messages,
                    summary.files,
                    summary.derived_messages,
                    summary.metres_per_unit,
                    summary.units,
                    if summary.skipped_messages > 0 {
                        format!(
                            "; {} undecodable messages left out",
                            summary.skipped_messages
                        )
                    } else {
                        String::new()
                    }
                );
            }
            if !summary.damaged.is_empty() {
                bail!(Damaged(format!(
                    "{}: damaged or incomplete stage logs, exported as far as readable: {}",
                    run_dir.display(),
                    summary.damaged.join(", ")
                )));
            }
        }
        LogCommand::Recover { file, output, json } => {
            let output = output.clone().unwrap_or_else(|| {
                let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or("log");
                file.with_file_name(format!("{stem}.recovered.mcap"))
            });
            let report = pushgrasp_log::recover(file, &output)
                .map_err(|e| read_error(file, "recovering", e))?;
            let recovery = report.input_status.recovery();
            if *json {
                println!(
                    "{}",
                    serde_json::json!({
                        "input": file,
                        "output": report.output,
                        "messages": report.messages,
                        "unreadable_bytes": report.unreadable_bytes,
                        "input_complete": report.input_status.is_complete(),
                        "damage": recovery.map(|r| r.damages().iter().map(ToString::to_string).collect::<Vec<_>>()),
                        "lost_messages": recovery.map(|r| r.lost_messages),
                        "lost_is_exact": recovery.map(|r| r.lost_is_exact),
                        "loss": recovery.map(|r| r.describe_loss()),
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
            if let Some(r) = recovery {
                bail!(damaged(file, r));
            }
        }
    }
    Ok(())
}
