//! A WaitSet-based main loop: sleep until a wake-up, a periodic tick, a timeout, or a
//! termination request (SIGINT/SIGTERM).

use std::time::Duration;

use iceoryx2::prelude::{CallbackProgression, WaitSet, WaitSetBuilder, WaitSetGuard, ipc};
use iceoryx2::waitset::WaitSetRunResult;

use crate::error::{IpcError, Result};
use crate::event::{Drained, Wakeup};
use crate::node::{latch_termination, termination_requested};

/// Owns the iceoryx2 WaitSet. Attach wake-ups with [`WaitLoop::attach`]; the returned
/// [`Attached`] borrows both, so keep the `WaitLoop` and the service handles alive in the
/// enclosing scope.
///
/// ```no_run
/// # use pushgrasp_ipc::*;
/// # use std::time::Duration;
/// # fn f(node: &IpcNode) -> Result<()> {
/// #[derive(Clone, Copy, PartialEq, Eq, Debug)]
/// enum Src { Work, Control }
/// let server = node.work_server()?;
/// let control = node.control_subscriber()?;
/// let wl = WaitLoop::new()?;
/// let attached = wl.attach(
///     &[(Src::Work, server.wakeup()), (Src::Control, control.wakeup())],
///     Some(Duration::from_millis(200)),
/// )?;
/// loop {
///     match attached.wait(Duration::from_secs(1))? {
///         Wake::Terminate => break,
///         Wake::Timeout => {}
///         Wake::Events(fired) => {
///             if fired.tick { node.cleanup_dead_nodes(); }
///             if fired.has(Src::Work) { while let Some(_req) = server.receive()? {} }
///             if fired.has(Src::Control) { while let Some(_c) = control.recv()? {} }
///         }
///     }
/// }
/// # Ok(()) }
/// ```
#[derive(Debug)]
pub struct WaitLoop {
    ws: WaitSet<ipc::Service>,
}

/// Wake-ups attached to a [`WaitLoop`], each labelled with a caller-chosen key `K`.
pub struct Attached<'a, K> {
    ws: &'a WaitSet<ipc::Service>,
    sources: Vec<(K, &'a Wakeup, WaitSetGuard<'a, 'a, ipc::Service>)>,
    input: Option<(K, WaitSetGuard<'a, 'a, ipc::Service>)>,
    tick: Option<WaitSetGuard<'a, 'static, ipc::Service>>,
}

impl<K: std::fmt::Debug> std::fmt::Debug for Attached<'_, K> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Attached")
            .field(
                "sources",
                &self
                    .sources
                    .iter()
                    .map(|s| (&s.0, s.1.service()))
                    .collect::<Vec<_>>(),
            )
            .field("tick", &self.tick.is_some())
            .finish()
    }
}

/// What one [`Attached::wait`] returned.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Wake<K> {
    /// At least one wake-up fired and/or the tick elapsed.
    Events(Fired<K>),
    /// Nothing happened within the timeout.
    Timeout,
    /// SIGINT or SIGTERM was received: finish up (e.g. close the MCAP file) and exit.
    Terminate,
}

/// The sources that fired in one wait. Their wake-ups are already drained: consume the data
/// channels (subscriber, server, pending request) now.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fired<K> {
    /// Keys of the wake-ups that fired, in attachment order.
    pub sources: Vec<K>,
    /// Keys whose service reported that a notifier went away (a peer exited, or died and was
    /// cleaned up).
    pub peer_gone: Vec<K>,
    /// The periodic tick elapsed.
    pub tick: bool,
}

impl<K: PartialEq> Fired<K> {
    /// Whether the wake-up with key `k` fired.
    pub fn has(&self, k: K) -> bool {
        self.sources.contains(&k)
    }
}

/// Returned by the callback of [`Attached::run`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Keep looping.
    Continue,
    /// Leave the loop.
    Stop,
}

/// Why [`Attached::run`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// The callback returned [`Flow::Stop`].
    Stopped,
    /// SIGINT or SIGTERM was received.
    Terminated,
}

impl WaitLoop {
    /// Creates the WaitSet (with iceoryx2's SIGINT/SIGTERM handling).
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`] if the WaitSet cannot be created.
    pub fn new() -> Result<Self> {
        let ws = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| IpcError::iox("create waitset", "waitset", e))?;
        Ok(Self { ws })
    }

    /// Attaches wake-ups (each with a key) and an optional periodic tick (use 100–250 ms and
    /// run [`IpcNode::cleanup_dead_nodes`](crate::IpcNode::cleanup_dead_nodes) on it).
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`] if an attachment fails (e.g. the same wake-up twice).
    pub fn attach<'a, K: Copy>(
        &'a self,
        sources: &[(K, &'a Wakeup)],
        tick: Option<Duration>,
    ) -> Result<Attached<'a, K>> {
        self.attach_with_input(sources, None, tick)
    }

    /// Like [`WaitLoop::attach`], and also wakes (reporting `input`'s key) while `input`
    /// is readable: data, or its end (the caller reads it; until then it fires again).
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`] if an attachment fails.
    pub fn attach_with_input<'a, K: Copy>(
        &'a self,
        sources: &[(K, &'a Wakeup)],
        input: Option<(K, &'a crate::InputFd)>,
        tick: Option<Duration>,
    ) -> Result<Attached<'a, K>> {
        let input = match input {
            Some((k, fd)) => Some((
                k,
                self.ws
                    .attach_notification(fd)
                    .map_err(|e| IpcError::iox("attach input to waitset", "input", e))?,
            )),
            None => None,
        };
        let mut attached = Vec::with_capacity(sources.len());
        for &(k, w) in sources {
            let guard = self
                .ws
                .attach_notification(&w.listener)
                .map_err(|e| IpcError::iox("attach to waitset", w.service(), e))?;
            attached.push((k, w, guard));
        }
        let tick = match tick {
            Some(t) => Some(
                self.ws
                    .attach_interval(t)
                    .map_err(|e| IpcError::iox("attach tick to waitset", "waitset", e))?,
            ),
            None => None,
        };
        Ok(Attached {
            ws: &self.ws,
            sources: attached,
            input,
            tick,
        })
    }
}

impl<K: Copy> Attached<'_, K> {
    /// Sleeps until a wake-up fires, the tick elapses, `timeout` passes, or termination is
    /// requested. Fired wake-ups are drained before returning.
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`] if the WaitSet or a listener fails.
    pub fn wait(&self, timeout: Duration) -> Result<Wake<K>> {
        if termination_requested() {
            return Ok(Wake::Terminate);
        }
        let mut fired = Vec::new();
        let mut tick = false;
        let mut input_ready = false;
        let result = self
            .ws
            .wait_and_process_once_with_timeout(
                |id| {
                    for (i, (_, _, guard)) in self.sources.iter().enumerate() {
                        if id.has_event_from(guard) && !fired.contains(&i) {
                            fired.push(i);
                        }
                    }
                    if let Some(t) = &self.tick
                        && id.has_event_from(t)
                    {
                        tick = true;
                    }
                    if let Some((_, g)) = &self.input
                        && id.has_event_from(g)
                    {
                        input_ready = true;
                    }
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(|e| IpcError::iox("wait on waitset", "waitset", e))?;
        match result {
            WaitSetRunResult::TerminationRequest => {
                latch_termination();
                return Ok(Wake::Terminate);
            }
            // A signal interrupted the wait: SIGINT/SIGTERM are latched by the check;
            // anything else is a spurious wake-up.
            WaitSetRunResult::Interrupt if termination_requested() => return Ok(Wake::Terminate),
            _ => {}
        }
        fired.sort_unstable();
        let mut sources = Vec::with_capacity(fired.len());
        let mut peer_gone = Vec::new();
        for i in fired {
            let (k, w, _) = &self.sources[i];
            let d: Drained = w.drain()?;
            sources.push(*k);
            if d.peer_gone {
                peer_gone.push(*k);
            }
        }
        if let Some((k, _)) = &self.input
            && input_ready
        {
            sources.push(*k);
        }
        if sources.is_empty() && !tick {
            return Ok(Wake::Timeout);
        }
        Ok(Wake::Events(Fired {
            sources,
            peer_gone,
            tick,
        }))
    }

    /// Loops over [`Attached::wait`] (each bounded by `max_sleep`), calling `f` for every
    /// [`Fired`] (timeouts are skipped), until `f` returns [`Flow::Stop`] or termination is
    /// requested.
    ///
    /// # Errors
    /// The first error of `wait` or of `f`.
    pub fn run(
        &self,
        max_sleep: Duration,
        mut f: impl FnMut(&Fired<K>) -> Result<Flow>,
    ) -> Result<Exit> {
        loop {
            match self.wait(max_sleep)? {
                Wake::Terminate => return Ok(Exit::Terminated),
                Wake::Timeout => {}
                Wake::Events(fired) => {
                    if f(&fired)? == Flow::Stop {
                        return Ok(Exit::Stopped);
                    }
                }
            }
        }
    }
}
