//! Exit codes, documented in the README and in `pushgrasp --help`.

use std::fmt;

/// Success.
pub const OK: i32 = 0;
/// A runtime failure (I/O, a stage that died, an internal error).
pub const FAILURE: i32 = 1;
/// Bad command-line usage is reported by the argument parser itself, with code 2.
/// Invalid input: a bad polygon, shape file, image or parameter value.
pub const INPUT: i32 = 3;
/// A replay found a divergence from the recording.
pub const DIVERGED: i32 = 4;
/// A log needed for the answer is damaged or incomplete (truncated, a corrupt
/// chunk, a bad summary, lost messages): the audit could not be completed.
pub const DAMAGED: i32 = 5;
/// Interrupted by SIGINT (Ctrl-C), as shells report it: 128 + 2.
pub const INTERRUPTED: i32 = 130;
/// Stopped by SIGTERM: 128 + 15.
pub const TERMINATED: i32 = 143;
/// Bad command-line usage (clap's own code): an unknown option, a missing
/// value, conflicting options.
pub const USAGE: i32 = 2;

/// An error caused by the user's input; maps to [`INPUT`].
#[derive(Debug)]
pub struct InputError(pub String);

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InputError {}

/// A run stopped by a signal; maps to [`INTERRUPTED`] or [`TERMINATED`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interrupted {
    /// SIGINT (Ctrl-C).
    Interrupted,
    /// SIGTERM.
    Terminated,
}

impl Interrupted {
    /// The signal's name.
    pub fn signal(self) -> &'static str {
        match self {
            Interrupted::Interrupted => "SIGINT",
            Interrupted::Terminated => "SIGTERM",
        }
    }
}

impl fmt::Display for Interrupted {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "interrupted by {}", self.signal())
    }
}

impl std::error::Error for Interrupted {}

/// The exit code for a command-line parsing error: a value that does not
/// parse or is out of range (`--stop windo`, `--vertex-sigma foo:1`,
/// `--seed -1`) is invalid input like `--rho 0`; anything else (an unknown
/// option, a missing value) is usage.
pub fn code_for_clap(error: &clap::Error) -> i32 {
    use clap::error::ErrorKind;
    match error.kind() {
        ErrorKind::DisplayHelp
        | ErrorKind::DisplayVersion
        | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => OK,
        // (`InvalidValue` is also clap's kind for a missing value: usage.)
        ErrorKind::ValueValidation => INPUT,
        _ => USAGE,
    }
}

/// Sorts an error reading a log file into the policy: a file that is missing,
/// unreadable or not an MCAP file is invalid input; an empty file (a writer
/// that never flushed) is a damaged log.
pub fn log_error(error: pushgrasp_log::Error) -> anyhow::Error {
    use pushgrasp_log::Error;
    match &error {
        Error::Io { .. } | Error::NotMcap => InputError(error.to_string()).into(),
        Error::Empty => Damaged(error.to_string()).into(),
        _ => error.into(),
    }
}

/// Sorts an error loading a run directory into the policy (see [`log_error`]);
/// a directory without stage logs is invalid input.
pub fn run_dir_error(error: pushgrasp_pipeline::replay::ReplayError) -> anyhow::Error {
    use pushgrasp_pipeline::replay::ReplayError;
    match error {
        ReplayError::Log(e) => log_error(e),
        ReplayError::Empty(_) => InputError(error.to_string()).into(),
        other => other.into(),
    }
}

/// An error and its causes on one line, each cause once: many library
/// errors already include their cause's text in their own message, and
/// printing the chain after it would say the same thing twice.
pub fn describe(error: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in error.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

/// The exit code for an error chain.
pub fn code_for(error: &anyhow::Error) -> i32 {
    if let Some(signal) = error.chain().find_map(|e| e.downcast_ref::<Interrupted>()) {
        return match signal {
            Interrupted::Interrupted => INTERRUPTED,
            Interrupted::Terminated => TERMINATED,
        };
    }
    if error.chain().any(|e| e.is::<InputError>()) {
        INPUT
    } else if error.chain().any(|e| e.is::<Damaged>()) {
        DAMAGED
    } else if error.chain().any(|e| e.is::<Diverged>()) {
        DIVERGED
    } else {
        FAILURE
    }
}

/// A replay divergence; maps to [`DIVERGED`].
#[derive(Debug)]
pub struct Diverged(pub String);

impl fmt::Display for Diverged {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Diverged {}

/// Damaged or incomplete logs; maps to [`DAMAGED`].
#[derive(Debug)]
pub struct Damaged(pub String);

impl fmt::Display for Damaged {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Damaged {}

#[cfg(test)]
mod tests {
    use super::*;

    /// An error that repeats its cause in its own message.
    #[derive(Debug)]
    struct Repeats(std::io::Error);

    impl std::fmt::Display for Repeats {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "aggregate stage failed: {}", self.0)
        }
    }

    impl std::error::Error for Repeats {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.0)
        }
    }

    #[test]
    fn a_cause_already_in_the_message_is_not_printed_twice() {
        let io = std::io::Error::other("the model is missing");
        let error = anyhow::Error::new(Repeats(io)).context("the pipeline failed");
        assert_eq!(
            describe(&error),
            "the pipeline failed: aggregate stage failed: the model is missing"
        );
        let plain = anyhow::anyhow!("disk full").context("could not write the log");
        assert_eq!(describe(&plain), "could not write the log: disk full");
    }
}
