//! Multi-process tests: the test binary re-executes itself (`child_entry`, role chosen by an
//! environment variable, configuration passed with `IpcConfig::to_env`). Children are
//! SIGKILLed mid-way to check dead-node detection and cleanup. The `measure_*` tests print
//! figures (run with `--nocapture`) and assert nothing about timing.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::{Duration, Instant};

use common::{CHILD_ROLE, ChildProc, Domain, eventually, pct, say};
use pushgrasp_ipc::*;

const LIMIT: Duration = Duration::from_secs(20);
const TICK: Duration = Duration::from_millis(100);
const COUNT_VAR: &str = "PG_IPC_TEST_COUNT";
const SIZE_VAR: &str = "PG_IPC_TEST_SIZE";

/// Entry point of re-executed children; a no-op in the normal test run.
#[test]
fn child_entry() {
    let Ok(role) = std::env::var(CHILD_ROLE) else {
        return;
    };
    let cfg = IpcConfig::from_env()
        .unwrap()
        .expect("child needs the IPC config");
    match role.as_str() {
        "worker-hold" => worker_hold(&cfg),
        "perturb-hold" => perturb_hold(&cfg),
        "echo-server" => echo_server(&cfg),
        "results-publisher" => results_publisher(&cfg),
        "sigterm-loop" => sigterm_loop(&cfg),
        "aggregate-hold" => aggregate_hold(&cfg),
        other => panic!("unknown child role {other}"),
    }
}

fn env_num(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// A worker that sends one request and waits (the parent holds the request and kills it).
fn worker_hold(cfg: &IpcConfig) {
    let node = IpcNode::new(cfg, Role::Worker(1)).unwrap();
    let client = node.work_client().unwrap();
    say(format!("ready {}", client.id().0));
    let _ = client.call(b"give me work", LIMIT);
    say("finished");
}

/// A perturb stage that holds every request without responding (the parent kills it).
fn perturb_hold(cfg: &IpcConfig) {
    let node = IpcNode::new(cfg, Role::Perturb).unwrap();
    let server = node.work_server().unwrap();
    say("ready");
    let mut held = Vec::new();
    let deadline = Instant::now() + LIMIT;
    while Instant::now() < deadline {
        server.wakeup().wait(TICK).unwrap();
        while let Some(r) = server.receive().unwrap() {
            held.push(r);
            say("holding");
        }
    }
}

/// A perturb stage that answers every request with its payload, until SIGTERM.
fn echo_server(cfg: &IpcConfig) {
    let node = IpcNode::new(cfg, Role::Perturb).unwrap();
    let server = node.work_server().unwrap();
    let wl = WaitLoop::new().unwrap();
    let ws = wl.attach(&[((), server.wakeup())], Some(TICK)).unwrap();
    say("ready");
    let exit = ws
        .run(Duration::from_secs(1), |fired| {
            if fired.tick {
                node.cleanup_dead_nodes();
            }
            while let Some(req) = server.receive()? {
                let payload = req.payload().to_vec();
                server.respond(req, &payload)?;
            }
            Ok(Flow::Continue)
        })
        .unwrap();
    assert_eq!(exit, Exit::Terminated);
    say("terminated");
}

/// A worker that publishes COUNT results of SIZE bytes as fast as the subscriber takes them,
/// then stays alive (the samples live in its segment) until a control message arrives.
fn results_publisher(cfg: &IpcConfig) {
    let count = env_num(COUNT_VAR, 1000);
    let size = env_num(SIZE_VAR, 100 << 10);
    let node = IpcNode::new(cfg, Role::Worker(0)).unwrap();
    let p = node.results_publisher().unwrap();
    let control = node.control_subscriber().unwrap();
    let subscribed = eventually(LIMIT, Duration::from_millis(5), || {
        (p.subscriber_count() > 0).then_some(())
    });
    assert!(subscribed.is_some(), "no subscriber");
    let mut msg = vec![0x5a; size];
    let t0 = Instant::now();
    let mut retries = 0u64;
    for seq in 0..count as u64 {
        msg[..8].copy_from_slice(&seq.to_le_bytes());
        loop {
            match p.send(&msg) {
                Ok(_) => break,
                Err(IpcError::Backpressure { .. }) => retries += 1,
                Err(e) => panic!("send {seq}: {e}"),
            }
        }
    }
    say(format!(
        "sent {} {} {}",
        count,
        t0.elapsed().as_micros(),
        retries
    ));
    let deadline = Instant::now() + LIMIT;
    while Instant::now() < deadline {
        control.wakeup().wait(TICK).unwrap();
        if control.recv().unwrap().is_some() {
            break;
        }
    }
}

/// An aggregate stage that connects its results subscriber, then stops reading (the parent
/// kills it).
fn aggregate_hold(cfg: &IpcConfig) {
    let node = IpcNode::new(cfg, Role::Aggregate).unwrap();
    let sub = node.results_subscriber().unwrap();
    assert!(sub.recv().unwrap().is_none());
    say("ready");
    std::thread::sleep(LIMIT);
}

/// A process whose main loop only waits; SIGTERM must end it cleanly.
fn sigterm_loop(cfg: &IpcConfig) {
    let node = IpcNode::new(cfg, Role::custom("sigterm").unwrap()).unwrap();
    let wl = WaitLoop::new().unwrap();
    let ws = wl.attach::<()>(&[], Some(TICK)).unwrap();
    say("ready");
    let t0 = Instant::now();
    let exit = ws
        .run(Duration::from_secs(1), |_| {
            node.cleanup_dead_nodes();
            Ok(if t0.elapsed() > LIMIT {
                Flow::Stop
            } else {
                Flow::Continue
            })
        })
        .unwrap();
    assert_eq!(exit, Exit::Terminated);
    assert!(termination_requested(), "latched");
    say("terminated");
}

#[test]
fn sigkilled_worker_is_seen_leaving_and_cleaned_up() {
    let dom = Domain::new(IpcConfig::unique().with_workers(2));
    {
        let node = IpcNode::new(&dom.cfg, Role::Perturb).unwrap();
        let server = node.work_server().unwrap();
        let mut watch = PeerWatch::new([Role::Worker(1)]);
        let mut child = ChildProc::spawn("worker-hold", &dom.cfg, &[]);
        let line = child.line(LIMIT);
        let child_id = ClientId(line.strip_prefix("ready ").unwrap().parse().unwrap());

        let req = eventually(LIMIT, Duration::ZERO, || {
            server.wakeup().wait(TICK).unwrap();
            server.receive().unwrap()
        })
        .expect("request from the child");
        assert_eq!(req.client(), child_id, "stable client id across processes");
        assert_eq!(req.payload(), b"give me work");
        assert!(server.connected_clients().contains(&child_id));
        assert_eq!(
            watch.poll(&node).unwrap(),
            vec![PeerChange::Up(Role::Worker(1))]
        );

        // SIGKILL while its request is leased out.
        child.kill();
        let killed = Instant::now();
        // (b) the node is Dead at once, before anybody cleaned up.
        assert_eq!(node.peer_state(&Role::Worker(1)).unwrap(), PeerState::Dead);
        assert_eq!(
            watch.poll(&node).unwrap(),
            vec![PeerChange::Down(Role::Worker(1))]
        );
        let leftovers_before = leftover_files(&dom.cfg).unwrap().len();
        // Nothing changes for the server until a dead-node cleanup runs.
        assert!(server.is_connected(child_id));

        // (a) the server's tick: cleanup, then the client is gone.
        let mut cleaned = 0;
        let gone = eventually(Duration::from_secs(5), TICK, || {
            cleaned += node.cleanup_dead_nodes().cleaned;
            (!server.is_connected(child_id)).then(Instant::now)
        })
        .expect("dead client still listed");
        eprintln!(
            "[measure] SIGKILLed worker: client deregistered {:?} after the kill \
             ({cleaned} dead node cleaned; {leftovers_before} files of the prefix before cleanup)",
            gone - killed
        );
        assert_eq!(cleaned, 1);
        assert!(!req.is_client_waiting());
        assert_eq!(server.respond(req, b"batch").unwrap(), Reply::ClientGone);
        assert_eq!(
            node.peer_state(&Role::Worker(1)).unwrap(),
            PeerState::Absent
        );
    }
    // (c) nothing left.
    dom.finish();
}

#[test]
fn sigkilled_perturb_is_noticed_by_a_worker_and_can_restart() {
    let dom = Domain::new(IpcConfig::unique());
    {
        let node = IpcNode::new(&dom.cfg, Role::Worker(0)).unwrap();
        let client = node.work_client().unwrap();
        let mut watch = PeerWatch::new([Role::Perturb]);
        let mut child = ChildProc::spawn("perturb-hold", &dom.cfg, &[]);
        assert_eq!(child.line(LIMIT), "ready");
        assert_eq!(
            watch.poll(&node).unwrap(),
            vec![PeerChange::Up(Role::Perturb)]
        );
        let pending = client.request(b"give me work").unwrap();
        assert_eq!(child.line(LIMIT), "holding");

        child.kill();
        let killed = Instant::now();
        assert_eq!(
            watch.poll(&node).unwrap(),
            vec![PeerChange::Down(Role::Perturb)]
        );
        // The pending request still looks alive until somebody cleans up the dead node ...
        assert_eq!(pending.try_take().unwrap(), None);
        assert!(pending.is_server_holding());
        // ... which the worker does on its tick.
        let err = eventually(Duration::from_secs(5), TICK, || {
            node.cleanup_dead_nodes();
            pending.try_take().err()
        })
        .expect("server death not noticed");
        assert!(matches!(err, IpcError::ServerGone { .. }), "{err}");
        eprintln!(
            "[measure] SIGKILLed perturb: worker saw ServerGone after {:?}",
            killed.elapsed()
        );
        // The cleanup also rang the response wake-up with "notifier dead".
        assert!(client.wakeup().drain().unwrap().peer_gone);
        drop(pending);

        // A restarted perturb stage serves the same worker again.
        let mut echo = ChildProc::spawn("echo-server", &dom.cfg, &[]);
        assert_eq!(echo.line(LIMIT), "ready");
        assert_eq!(client.call(b"again", LIMIT).unwrap(), b"again");
        echo.terminate();
        assert_eq!(echo.line(LIMIT), "terminated");
        assert!(echo.wait_exit(LIMIT).success());
    }
    dom.finish();
}

#[test]
fn sigkilled_aggregate_makes_results_fail_in_bounded_time() {
    let bound = Duration::from_millis(200);
    let dom = Domain::new(
        IpcConfig::unique()
            .with_results_buffer(8)
            .with_backpressure(bound),
    );
    {
        let node = IpcNode::new(&dom.cfg, Role::Worker(0)).unwrap();
        let results = node.results_publisher().unwrap();
        let mut watch = PeerWatch::new([Role::Aggregate]);
        let mut child = ChildProc::spawn("aggregate-hold", &dom.cfg, &[]);
        assert_eq!(child.line(LIMIT), "ready");
        assert_eq!(
            watch.poll(&node).unwrap(),
            vec![PeerChange::Up(Role::Aggregate)]
        );
        assert_eq!(results.send(b"r0").unwrap(), 1);
        child.kill();
        assert_eq!(
            watch.poll(&node).unwrap(),
            vec![PeerChange::Down(Role::Aggregate)]
        );
        // The dead subscriber's queue still takes samples until it is full, then the bounded
        // backpressure fires: the worker is never blocked for longer than the bound.
        let mut sent = 1;
        let t0 = Instant::now();
        let err = loop {
            match results.send(b"r") {
                Ok(_) => sent += 1,
                Err(e) => break e,
            }
            assert!(sent <= 8, "buffer of 8 exceeded");
        };
        assert!(matches!(err, IpcError::Backpressure { .. }), "{err}");
        eprintln!(
            "[measure] SIGKILLed aggregate: {sent} results queued, then Backpressure after {:?}",
            t0.elapsed()
        );
        // After the dead-node cleanup nobody is subscribed: fails at once.
        // (A `try` cleanup can fail while another thread of this process, whatever its
        // prefix, is cleaning up: iceoryx2 serialises cleanups per process. Retry like a tick.)
        let cleaned = eventually(Duration::from_secs(5), TICK, || {
            node.cleanup_dead_nodes();
            (results.subscriber_count() == 0).then_some(())
        });
        assert!(cleaned.is_some(), "dead subscriber not cleaned up");
        // With no subscriber registered (checked above) the send fails with NoSubscriber
        // at once, without waiting for anyone.
        let res = results.send(b"r");
        assert!(matches!(res, Err(IpcError::NoSubscriber { .. })), "{res:?}");
    }
    dom.finish();
}

#[test]
fn sigterm_ends_the_wait_loop_cleanly() {
    let dom = Domain::new(IpcConfig::unique());
    {
        let node = IpcNode::new(&dom.cfg, Role::Plan).unwrap();
        let role = Role::custom("sigterm").unwrap();
        let mut child = ChildProc::spawn("sigterm-loop", &dom.cfg, &[]);
        assert_eq!(child.line(LIMIT), "ready");
        assert_eq!(node.peer_state(&role).unwrap(), PeerState::Alive);
        child.terminate();
        assert_eq!(child.line(LIMIT), "terminated");
        assert!(child.wait_exit(LIMIT).success());
        // A clean exit removes the node: not Dead, gone.
        assert_eq!(node.peer_state(&role).unwrap(), PeerState::Absent);
    }
    dom.finish();
}

#[test]
fn a_sigcont_right_after_sigterm_does_not_hide_it() {
    let dom = Domain::new(IpcConfig::unique());
    {
        let mut child = ChildProc::spawn("sigterm-loop", &dom.cfg, &[]);
        assert_eq!(child.line(LIMIT), "ready");
        // Stopped, the child gets both signals at once when continued: SIGTERM's handler
        // runs first, then SIGCONT's (iceoryx2 remembers only the last one).
        child.signal("STOP");
        child.terminate();
        child.signal("CONT");
        assert_eq!(child.line(LIMIT), "terminated");
        assert!(child.wait_exit(LIMIT).success());
    }
    dom.finish();
}

#[test]
fn measure_request_response_latency() {
    const WARMUP: usize = 200;
    const N: usize = 3000;
    let dom = Domain::new(IpcConfig::unique());
    {
        let node = IpcNode::new(&dom.cfg, Role::Worker(0)).unwrap();
        let client = node.work_client().unwrap();
        let mut echo = ChildProc::spawn("echo-server", &dom.cfg, &[]);
        assert_eq!(echo.line(LIMIT), "ready");
        let payload = [7u8; 64];
        let mut samples = Vec::with_capacity(N);
        for i in 0..WARMUP + N {
            let t0 = Instant::now();
            let resp = client.call(&payload, LIMIT).unwrap();
            let dt = t0.elapsed();
            assert_eq!(resp, payload);
            if i >= WARMUP {
                samples.push(dt);
            }
        }
        let total: Duration = samples.iter().sum();
        samples.sort();
        eprintln!(
            "[measure] request-response round trip, 64 B, two processes, WaitSet/event wake-ups \
             on both sides, {N} calls: p50 {:.1} us, p90 {:.1} us, p99 {:.1} us, max {:.1} us, \
             {:.0} calls/s",
            pct(&samples, 0.5),
            pct(&samples, 0.9),
            pct(&samples, 0.99),
            pct(&samples, 1.0),
            N as f64 / total.as_secs_f64()
        );
        echo.terminate();
        assert_eq!(echo.line(LIMIT), "terminated");
        assert!(echo.wait_exit(LIMIT).success());
    }
    dom.finish();
}

#[test]
fn measure_pubsub_throughput_100kib() {
    const N: usize = 2000;
    const SIZE: usize = 100 << 10;
    let dom = Domain::new(IpcConfig::unique().with_results_buffer(64));
    {
        let node = IpcNode::new(&dom.cfg, Role::Aggregate).unwrap();
        let sub = node.results_subscriber().unwrap();
        let control = node.control_publisher().unwrap();
        let mut child = ChildProc::spawn(
            "results-publisher",
            &dom.cfg,
            &[(COUNT_VAR, N.to_string()), (SIZE_VAR, SIZE.to_string())],
        );
        let mut next = 0u64;
        let mut first = None;
        let deadline = Instant::now() + Duration::from_secs(120);
        while next < N as u64 {
            assert!(Instant::now() < deadline, "only {next} of {N} arrived");
            match sub.recv().unwrap() {
                Some(msg) => {
                    first.get_or_insert_with(Instant::now);
                    assert_eq!(msg.len(), SIZE);
                    assert_eq!(u64::from_le_bytes(msg[..8].try_into().unwrap()), next);
                    next += 1;
                }
                None => {
                    sub.wakeup().wait(TICK).unwrap();
                }
            }
        }
        let elapsed = first.unwrap().elapsed();
        let line = child.line(LIMIT);
        let mut it = line.split_whitespace().skip(1);
        let _sent: usize = it.next().unwrap().parse().unwrap();
        let child_us: f64 = it.next().unwrap().parse().unwrap();
        let retries: u64 = it.next().unwrap().parse().unwrap();
        let mib = (N * SIZE) as f64 / f64::from(1 << 20);
        eprintln!(
            "[measure] pub-sub 100 KiB x {N}, two processes, no loss, copy-out on receive: \
             {:.0} msg/s, {:.0} MiB/s (subscriber clock); publisher clock {:.0} msg/s; \
             {retries} backpressure retries",
            N as f64 / elapsed.as_secs_f64(),
            mib / elapsed.as_secs_f64(),
            N as f64 / (child_us / 1e6),
        );
        control.send(b"done").unwrap();
        assert!(child.wait_exit(LIMIT).success());
    }
    dom.finish();
}
