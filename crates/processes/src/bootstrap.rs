//! The start-up message a stage process reads on its standard input.
//!
//! Framing: for each message, its length as 4 bytes little-endian, then the
//! encoded message. The first is the run's `RunInfo`; the contour stage also
//! gets the `PlanRequest`. The supervisor closes the pipe after writing.

use std::io::{Read, Write};

use pushgrasp_events::{Event, Message, decode};

use crate::common::ProcessError;

/// A decoded start-up message with its bytes.
pub type Received = (Message, Vec<u8>);

/// Largest accepted start-up message.
const MAX_BOOTSTRAP: usize = 64 << 20;

/// Writes `messages` (encoded) to `out`.
pub fn write(out: &mut impl Write, messages: &[&[u8]]) -> std::io::Result<()> {
    for m in messages {
        out.write_all(&(m.len() as u32).to_le_bytes())?;
        out.write_all(m)?;
    }
    out.flush()
}

/// Reads every framed message from `input` until it closes.
pub fn read(input: &mut impl Read) -> Result<Vec<Received>, ProcessError> {
    let mut all = Vec::new();
    input
        .take(MAX_BOOTSTRAP as u64 + 1)
        .read_to_end(&mut all)
        .map_err(|e| ProcessError::Bootstrap(format!("reading standard input: {e}")))?;
    let mut out = Vec::new();
    let mut rest = all.as_slice();
    while !rest.is_empty() {
        let (len, tail) = rest
            .split_first_chunk::<4>()
            .ok_or_else(|| ProcessError::Bootstrap("truncated length prefix".into()))?;
        let len = u32::from_le_bytes(*len) as usize;
        if len > tail.len() {
            return Err(ProcessError::Bootstrap(format!(
                "message of {len} bytes is cut short"
            )));
        }
        let (bytes, tail) = tail.split_at(len);
        let message = decode(bytes).map_err(|e| ProcessError::Bootstrap(e.to_string()))?;
        out.push((message, bytes.to_vec()));
        rest = tail;
    }
    match out.first() {
        Some((m, _)) if matches!(m.event, Event::RunInfo(_)) => Ok(out),
        _ => Err(ProcessError::Bootstrap(
            "the first start-up message must be the run's RunInfo (is this process started by `pushgrasp plan`?)".into(),
        )),
    }
}

/// Reads this process's start-up messages from standard input; returns them
/// with the run's identity (the first one).
pub fn start() -> Result<(Vec<Received>, pushgrasp_events::RunInfo), ProcessError> {
    let messages = read(&mut std::io::stdin().lock())?;
    let Some(Event::RunInfo(info)) = messages.first().map(|(m, _)| m.event.clone()) else {
        return Err(ProcessError::Bootstrap(
            "no RunInfo on standard input".into(),
        ));
    };
    Ok((messages, *info))
}
