//! The command stream of a warm stage process (one that serves run after run).
//!
//! A warm stage reads commands from its standard input, which the warm
//! supervisor keeps open for the life of the process. Framing: a tag byte,
//! the payload length as 4 bytes little-endian, the payload.
//!
//! | tag | payload | meaning |
//! |---|---|---|
//! | `M` | an encoded message | one start-up message of the next run (`RunInfo` first) |
//! | `B` | the record directory (UTF-8, empty: none) | begin the run made of the `M`s before it |
//! | `E` | empty | end the current run now: finish its log, answer `ended` |
//!
//! The stage answers on its standard output, one line each: `ready` once its
//! ports are open, `ended` after each `E` (its log of the run is complete).
//! The end of standard input means the supervisor is gone.

use std::collections::VecDeque;
use std::io::Write;
use std::os::fd::AsFd;
use std::path::PathBuf;

use pushgrasp_events::{Event, RunInfo, decode};

use crate::bootstrap::Received;
use crate::common::ProcessError;

const MESSAGE: u8 = b'M';
const BEGIN: u8 = b'B';
const END: u8 = b'E';

/// Largest accepted frame (a plan request with an image is the largest).
const MAX_FRAME: usize = 64 << 20;

/// One run handed to a warm stage.
#[derive(Debug)]
pub struct Begin {
    /// The start-up messages the routing table gives the stage, `RunInfo` first.
    pub start: Vec<Received>,
    pub info: RunInfo,
    pub record_dir: Option<PathBuf>,
}

/// What the supervisor asked for.
#[derive(Debug)]
pub enum Command {
    Begin(Box<Begin>),
    End,
}

/// The frames that hand a run to a stage.
pub fn encode_begin(messages: &[&[u8]], record_dir: Option<&std::path::Path>) -> Vec<u8> {
    let mut out = Vec::new();
    for m in messages {
        frame(&mut out, MESSAGE, m);
    }
    let dir = record_dir.map(|d| d.to_string_lossy().into_owned());
    frame(&mut out, BEGIN, dir.unwrap_or_default().as_bytes());
    out
}

/// The frame that ends the current run.
pub fn encode_end() -> Vec<u8> {
    let mut out = Vec::new();
    frame(&mut out, END, &[]);
    out
}

fn frame(out: &mut Vec<u8>, tag: u8, payload: &[u8]) {
    out.push(tag);
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(payload);
}

/// Reads commands from standard input without blocking.
#[derive(Debug)]
pub struct Commands {
    buffer: Vec<u8>,
    messages: Vec<Received>,
    ready: VecDeque<Command>,
    closed: bool,
}

impl Commands {
    /// Switches standard input to non-blocking reads.
    pub fn from_stdin() -> Result<Commands, ProcessError> {
        use nix::fcntl::{FcntlArg, OFlag, fcntl};
        let stdin = std::io::stdin();
        let flags = fcntl(stdin.as_fd(), FcntlArg::F_GETFL)
            .map_err(|e| ProcessError::Bootstrap(format!("standard input: {e}")))?;
        let flags = OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK;
        fcntl(stdin.as_fd(), FcntlArg::F_SETFL(flags))
            .map_err(|e| ProcessError::Bootstrap(format!("standard input: {e}")))?;
        Ok(Commands {
            buffer: Vec::new(),
            messages: Vec::new(),
            ready: VecDeque::new(),
            closed: false,
        })
    }

    /// Whether standard input has ended (the supervisor is gone).
    pub fn closed(&self) -> bool {
        self.closed
    }

    /// Reads what is available; returns the next complete command, if any.
    pub fn poll(&mut self) -> Result<Option<Command>, ProcessError> {
        if let Some(c) = self.ready.pop_front() {
            return Ok(Some(c));
        }
        let stdin = std::io::stdin();
        let mut chunk = [0u8; 64 << 10];
        while !self.closed {
            match nix::unistd::read(stdin.as_fd(), &mut chunk) {
                Ok(0) => self.closed = true,
                Ok(n) => self.buffer.extend_from_slice(&chunk[..n]),
                Err(nix::errno::Errno::EAGAIN) => break,
                Err(nix::errno::Errno::EINTR) => continue,
                Err(e) => return Err(ProcessError::Bootstrap(format!("standard input: {e}"))),
            }
        }
        self.parse()?;
        Ok(self.ready.pop_front())
    }

    fn parse(&mut self) -> Result<(), ProcessError> {
        let mut used = 0;
        loop {
            let rest = &self.buffer[used..];
            let Some((&tag, tail)) = rest.split_first() else {
                break;
            };
            let Some((len, tail)) = tail.split_first_chunk::<4>() else {
                break;
            };
            let len = u32::from_le_bytes(*len) as usize;
            if len > MAX_FRAME {
                return Err(ProcessError::Bootstrap(format!(
                    "a command of {len} bytes is too large"
                )));
            }
            if tail.len() < len {
                break;
            }
            let payload = &tail[..len];
            match tag {
                MESSAGE => {
                    let message =
                        decode(payload).map_err(|e| ProcessError::Bootstrap(e.to_string()))?;
                    self.messages.push((message, payload.to_vec()));
                }
                BEGIN => {
                    let start = std::mem::take(&mut self.messages);
                    let Some(Event::RunInfo(info)) = start.first().map(|(m, _)| m.event.clone())
                    else {
                        return Err(ProcessError::Bootstrap(
                            "a run began without its RunInfo".into(),
                        ));
                    };
                    let dir = String::from_utf8_lossy(payload).into_owned();
                    self.ready.push_back(Command::Begin(Box::new(Begin {
                        start,
                        info: *info,
                        record_dir: (!dir.is_empty()).then(|| PathBuf::from(dir)),
                    })));
                }
                END => self.ready.push_back(Command::End),
                other => {
                    return Err(ProcessError::Bootstrap(format!(
                        "unknown command tag {other:#04x}"
                    )));
                }
            }
            used += 5 + len;
        }
        self.buffer.drain(..used);
        Ok(())
    }
}

/// The answer of a warm contour stage to a request it cannot plan, followed by the
/// reason ([`escape`]d).
pub const INVALID: &str = "invalid ";

/// One line: backslashes and line breaks escaped.
pub fn escape(text: &str) -> String {
    text.replace('\\', "\\\\").replace('\n', "\\n")
}

/// The text [`escape`] was given.
pub fn unescape(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        if c != '\\' {
            out.push(c);
            continue;
        }
        match chars.next() {
            Some('n') => out.push('\n'),
            Some(other) => out.push(other),
            None => out.push('\\'),
        }
    }
    out
}

/// Tells the supervisor something on standard output (`ready`, `ended`).
pub fn answer(line: &str) -> Result<(), ProcessError> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{line}")
        .and_then(|_| out.flush())
        .map_err(|e| ProcessError::Failed(format!("answering the supervisor: {e}")))
}

/// How one run of a warm stage ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunEnd {
    /// The stage finished the run by itself (one-shot stages only).
    Done,
    /// The supervisor ended the run.
    Ended,
    /// SIGINT/SIGTERM: the process stops.
    Terminated,
}

/// Checks the command stream during a run: `Some(end)` when the run must end now.
pub fn check_during_run(commands: Option<&mut Commands>) -> Result<Option<RunEnd>, ProcessError> {
    let Some(commands) = commands else {
        return Ok(None);
    };
    match commands.poll()? {
        Some(Command::End) => Ok(Some(RunEnd::Ended)),
        Some(Command::Begin(b)) => Err(ProcessError::Bootstrap(format!(
            "run {} began before the current run ended",
            b.info.run_id
        ))),
        None if commands.closed() => Err(ProcessError::PeerDied("plan".into())),
        None => Ok(None),
    }
}

/// How often a warm stage between runs looks at its peers: seldom, so that an idle
/// station costs next to no CPU (a peer listing scans the node directory). The death
/// of the supervisor is signalled at once (`PR_SET_PDEATHSIG`), and the next run's
/// command wakes the stage.
const IDLE_TICK: std::time::Duration = std::time::Duration::from_secs(1);

/// The life of a warm stage: answers `ready`, then serves every run it is
/// given with `one_run` (called with the run's options, start-up messages and
/// the command stream), answering `ended` after each. Between runs it calls
/// `idle_tick` every [`IDLE_TICK`] (watching its peers). Returns on SIGTERM/SIGINT.
pub fn serve(
    options: &crate::StageOptions,
    mut idle_tick: impl FnMut() -> Result<(), ProcessError>,
    mut one_run: impl FnMut(
        &crate::StageOptions,
        Vec<Received>,
        &RunInfo,
        &mut Commands,
    ) -> Result<RunEnd, ProcessError>,
) -> Result<(), ProcessError> {
    use pushgrasp_ipc::{InputFd, WaitLoop, Wake};
    let mut commands = Commands::from_stdin()?;
    let input = InputFd::stdin()
        .ok_or_else(|| ProcessError::Bootstrap("standard input is closed".into()))?;
    answer("ready")?;
    loop {
        // Looked at before sleeping: a command may already be buffered.
        match commands.poll()? {
            Some(Command::Begin(begin)) => {
                let run_options = crate::StageOptions {
                    ipc: options.ipc.clone(),
                    record_dir: begin.record_dir.clone(),
                    warm: true,
                };
                match one_run(&run_options, begin.start, &begin.info, &mut commands)? {
                    RunEnd::Terminated => return Ok(()),
                    RunEnd::Ended | RunEnd::Done => answer("ended")?,
                }
                continue;
            }
            // Nothing of a run to finish (a stage started after the run began ends it at once).
            Some(Command::End) => {
                answer("ended")?;
                continue;
            }
            None if commands.closed() => return Err(ProcessError::PeerDied("plan".into())),
            None => {}
        }
        let wait = WaitLoop::new()?;
        let attached = wait.attach_with_input(&[], Some(((), &input)), Some(IDLE_TICK))?;
        loop {
            match attached.wait(IDLE_TICK)? {
                Wake::Terminate => return Ok(()),
                Wake::Timeout => {}
                Wake::Events(fired) => {
                    if fired.tick {
                        idle_tick()?;
                    }
                    if !fired.sources.is_empty() {
                        break;
                    }
                }
            }
        }
    }
}
