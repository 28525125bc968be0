//! Single-process tests: every stage is a thread with its own node (iceoryx2 `ipc` ports are
//! not `Send`, so each thread builds its own). Every test uses its own prefix and asserts
//! that nothing is left in /dev/shm or the iceoryx2 root afterwards.
#![allow(clippy::unwrap_used)]

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Barrier, mpsc};
use std::thread;
use std::time::{Duration, Instant};

use common::{Domain, eventually};
use pushgrasp_ipc::*;

const LIMIT: Duration = Duration::from_secs(10);
const TICK: Duration = Duration::from_millis(100);

/// Receives one sample, sleeping on the subscriber's wake-up, for at most `limit`.
fn recv_within(sub: &Subscriber, limit: Duration) -> Option<Vec<u8>> {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(s) = sub.recv().unwrap() {
            return Some(s);
        }
        let now = Instant::now();
        if now >= deadline {
            return None;
        }
        sub.wakeup().wait((deadline - now).min(TICK)).unwrap();
    }
}

/// A publisher thread that serves late joiners: refreshes on join wake-ups and on its tick
/// until `stop` is signalled.
fn serve_history(publisher: &Publisher, stop: &mpsc::Receiver<()>) {
    let wl = WaitLoop::new().unwrap();
    let ws = wl
        .attach(&[((), publisher.join_wakeup().unwrap())], Some(TICK))
        .unwrap();
    while stop.try_recv().is_err() {
        match ws.wait(TICK).unwrap() {
            Wake::Events(_) => publisher.refresh().unwrap(),
            Wake::Timeout => {}
            Wake::Terminate => break,
        }
    }
}

#[test]
fn model_late_join_gets_history_including_large_models() {
    let dom = Domain::new(IpcConfig::unique().with_workers(2));
    let cfg = dom.cfg.clone();
    // 3 MB: larger than the 1 MiB initial slice, so the publisher's segment has to grow.
    let model: Arc<Vec<u8>> = Arc::new((0..3_000_000u32).map(|i| (i % 251) as u8).collect());
    let (published_tx, published_rx) = mpsc::channel();
    let (stop_tx, stop_rx) = mpsc::channel();
    let publisher = thread::spawn({
        let cfg = cfg.clone();
        let model = Arc::clone(&model);
        move || {
            let node = IpcNode::new(&cfg, Role::Contour).unwrap();
            let p = node.model_publisher().unwrap();
            assert_eq!(p.send(&model).unwrap(), 0, "nobody subscribed yet");
            published_tx.send(()).unwrap();
            serve_history(&p, &stop_rx);
        }
    });
    published_rx.recv_timeout(LIMIT).unwrap();

    for round in 0..2 {
        // A late worker, then the same worker "restarted".
        let node = IpcNode::new(&cfg, Role::Worker(0)).unwrap();
        let t0 = Instant::now();
        let sub = node.model_subscriber().unwrap();
        let got = recv_within(&sub, LIMIT).expect("history delivered to late subscriber");
        eprintln!(
            "[measure] model late join #{round}: 3 MB history after {:?}",
            t0.elapsed()
        );
        assert_eq!(got.len(), model.len());
        assert!(got == *model);
        assert!(
            sub.recv().unwrap().is_none(),
            "history holds only the newest model"
        );
    }

    stop_tx.send(()).unwrap();
    publisher.join().unwrap();
    dom.finish();
}

#[test]
fn history_reaches_a_late_subscriber_only_after_the_publisher_refreshes() {
    let dom = Domain::new(IpcConfig::unique());
    {
        let contour = IpcNode::new(&dom.cfg, Role::Contour).unwrap();
        let worker = IpcNode::new(&dom.cfg, Role::Worker(0)).unwrap();
        let p = contour.model_publisher().unwrap();
        p.send(b"model-v1").unwrap();
        p.send(b"model-v2").unwrap();
        let sub = worker.model_subscriber().unwrap();
        // iceoryx2 has no background thread: nothing arrives until the publisher acts.
        assert_eq!(sub.recv().unwrap(), None);
        assert!(
            p.join_wakeup().unwrap().drain().unwrap().any(),
            "join was announced"
        );
        p.refresh().unwrap();
        assert!(
            sub.wakeup().drain().unwrap().wakes > 0,
            "refresh rang the subscriber"
        );
        assert_eq!(sub.recv().unwrap().as_deref(), Some(&b"model-v2"[..]));
        assert_eq!(sub.recv().unwrap(), None);
        // A model sent now reaches the subscriber directly.
        p.send(b"model-v3").unwrap();
        assert_eq!(sub.recv().unwrap().as_deref(), Some(&b"model-v3"[..]));
    }
    dom.finish();
}

#[test]
fn work_round_trip_exposes_stable_client_ids() {
    let dom = Domain::new(IpcConfig::unique().with_workers(2));
    let cfg = dom.cfg.clone();
    const CLIENTS: usize = 2;
    const CALLS: usize = 3;
    let (ready_tx, ready_rx) = mpsc::channel();
    let barrier = Arc::new(Barrier::new(CLIENTS + 1));
    let server = thread::spawn({
        let cfg = cfg.clone();
        let barrier = Arc::clone(&barrier);
        move || {
            let node = IpcNode::new(&cfg, Role::Perturb).unwrap();
            let server = node.work_server().unwrap();
            ready_tx.send(()).unwrap();
            let wl = WaitLoop::new().unwrap();
            let ws = wl.attach(&[((), server.wakeup())], Some(TICK)).unwrap();
            let mut seen: BTreeMap<ClientId, Vec<Vec<u8>>> = BTreeMap::new();
            let deadline = Instant::now() + LIMIT;
            while seen.values().map(Vec::len).sum::<usize>() < CLIENTS * CALLS {
                assert!(Instant::now() < deadline, "requests did not arrive");
                if let Wake::Terminate = ws.wait(TICK).unwrap() {
                    panic!("unexpected termination request");
                }
                while let Some(req) = server.receive().unwrap() {
                    let mut response = req.client().to_string().into_bytes();
                    response.push(b':');
                    response.extend_from_slice(req.payload());
                    seen.entry(req.client())
                        .or_default()
                        .push(req.payload().to_vec());
                    assert_eq!(server.respond(req, &response).unwrap(), Reply::Delivered);
                }
            }
            let connected = server.connected_clients();
            barrier.wait(); // clients may go now
            // A clean drop deregisters a client at once.
            let gone = eventually(LIMIT, Duration::from_millis(10), || {
                server.connected_clients().is_empty().then_some(())
            });
            assert!(gone.is_some(), "clients still listed after they dropped");
            (seen, connected)
        }
    });
    ready_rx.recv_timeout(LIMIT).unwrap();

    let clients: Vec<_> = (0..CLIENTS)
        .map(|i| {
            let cfg = cfg.clone();
            let barrier = Arc::clone(&barrier);
            thread::spawn(move || {
                let node = IpcNode::new(&cfg, Role::Worker(i as u32)).unwrap();
                let client = node.work_client().unwrap();
                let id = client.id();
                for j in 0..CALLS {
                    let req = format!("w{i}-{j}");
                    let resp = client.call(req.as_bytes(), LIMIT).unwrap();
                    assert_eq!(resp, format!("{id}:{req}").into_bytes());
                }
                barrier.wait();
                id
            })
        })
        .collect();
    let ids: BTreeSet<ClientId> = clients.into_iter().map(|c| c.join().unwrap()).collect();
    let (seen, connected) = server.join().unwrap();
    assert_eq!(ids.len(), CLIENTS);
    assert_eq!(seen.keys().copied().collect::<BTreeSet<_>>(), ids);
    assert_eq!(connected.into_iter().collect::<BTreeSet<_>>(), ids);
    for (i, id) in ids.iter().enumerate() {
        assert_eq!(seen[id].len(), CALLS, "client {i}");
    }
    dom.finish();
}

#[test]
fn work_errors_are_bounded_and_typed() {
    let dom = Domain::new(IpcConfig::unique());
    {
        let worker = IpcNode::new(&dom.cfg, Role::Worker(0)).unwrap();
        let client = worker.work_client().unwrap();
        // Nobody serves yet.
        assert!(matches!(
            client.request(b"hello"),
            Err(IpcError::NoServer { .. })
        ));

        let perturb = IpcNode::new(&dom.cfg, Role::Perturb).unwrap();
        let server = perturb.work_server().unwrap();
        assert!(
            matches!(perturb.work_server(), Err(IpcError::Iceoryx { .. })),
            "a second server is refused"
        );

        // The server drops the request without responding.
        let pending = client.request(b"one").unwrap();
        assert!(server.wakeup().wait(LIMIT).unwrap().wakes > 0);
        let req = server.receive().unwrap().unwrap();
        assert_eq!(req.client(), client.id());
        assert!(req.is_client_waiting());
        drop(req);
        assert!(matches!(
            pending.try_take(),
            Err(IpcError::ServerGone { .. })
        ));

        // The server holds a request; the client gives up: the server learns it.
        let pending = client.request(b"two").unwrap();
        let held = server.receive().unwrap().unwrap();
        assert!(held.is_client_waiting());
        drop(pending);
        assert!(!held.is_client_waiting());
        assert_eq!(server.respond(held, b"late").unwrap(), Reply::ClientGone);

        // Nobody answers: the client's wait is bounded. A request withdrawn before the server
        // picked it up never reaches the server (fire-and-forget is off).
        let t0 = Instant::now();
        let err = client
            .call(b"three", Duration::from_millis(300))
            .unwrap_err();
        assert!(matches!(err, IpcError::Timeout { .. }), "{err}");
        assert!(t0.elapsed() >= Duration::from_millis(300));
        assert!(server.receive().unwrap().is_none());

        // Empty payloads and a normal exchange still work afterwards.
        let pending = client.request(b"").unwrap();
        let req = server.receive().unwrap().unwrap();
        assert!(req.payload().is_empty());
        assert_eq!(server.respond(req, b"").unwrap(), Reply::Delivered);
        assert!(
            client.wakeup().wait(LIMIT).unwrap().wakes > 0,
            "targeted wake-up"
        );
        assert_eq!(pending.try_take().unwrap(), Some(Vec::new()));
        // A finished PendingWork still counts as an active request until dropped.
        drop(pending);

        // A batch far above the initial response capacity (the server's segment grows).
        let big: Vec<u8> = (0..(2u32 << 20)).map(|i| (i % 253) as u8).collect();
        let pending = client.request(b"big please").unwrap();
        let req = server.receive().unwrap().unwrap();
        assert_eq!(server.respond(req, &big).unwrap(), Reply::Delivered);
        assert!(pending.try_take().unwrap() == Some(big));

        // Payload limit.
        let small = IpcConfig::new(dom.cfg.prefix().clone()).with_max_payload(8);
        let w2 = IpcNode::new(&small, Role::Worker(1)).unwrap();
        let c2 = w2.work_client().unwrap();
        assert!(matches!(
            c2.request(&[0u8; 9]),
            Err(IpcError::PayloadTooLarge { len: 9, max: 8, .. })
        ));
    }
    dom.finish();
}

#[test]
fn results_are_not_lost_with_a_slow_subscriber() {
    const PUBLISHERS: usize = 3;
    const PER_PUBLISHER: u32 = 300;
    // A tiny buffer makes the publishers hit backpressure constantly; the bound is generous.
    let dom = Domain::new(
        IpcConfig::unique()
            .with_workers(PUBLISHERS)
            .with_results_buffer(4)
            .with_backpressure(Duration::from_secs(5)),
    );
    let cfg = dom.cfg.clone();
    let node = IpcNode::new(&cfg, Role::Aggregate).unwrap();
    let sub = node.results_subscriber().unwrap();
    let workers: Vec<_> = (0..PUBLISHERS)
        .map(|w| {
            let cfg = cfg.clone();
            thread::spawn(move || {
                let node = IpcNode::new(&cfg, Role::Worker(w as u32)).unwrap();
                let p = node.results_publisher().unwrap();
                for seq in 0..PER_PUBLISHER {
                    let mut msg = vec![w as u8];
                    msg.extend_from_slice(&seq.to_le_bytes());
                    msg.resize(1024, 0xab);
                    assert_eq!(p.send(&msg).unwrap(), 1);
                }
            })
        })
        .collect();

    let mut next = [0u32; PUBLISHERS];
    let mut received = 0;
    let deadline = Instant::now() + Duration::from_secs(60);
    while received < PUBLISHERS * PER_PUBLISHER as usize {
        assert!(Instant::now() < deadline, "only {received} results arrived");
        match sub.recv().unwrap() {
            Some(msg) => {
                let w = msg[0] as usize;
                let seq = u32::from_le_bytes(msg[1..5].try_into().unwrap());
                assert_eq!(seq, next[w], "publisher {w}: out of order or lost");
                next[w] += 1;
                received += 1;
                if received % 16 == 0 {
                    thread::sleep(Duration::from_millis(2)); // slow consumer
                }
            }
            None => {
                sub.wakeup().wait(TICK).unwrap();
            }
        }
    }
    for w in workers {
        w.join().unwrap();
    }
    assert_eq!(sub.recv().unwrap(), None);
    drop(sub);
    drop(node);
    dom.finish();
}

#[test]
fn results_backpressure_is_bounded_when_the_subscriber_never_reads() {
    let bound = Duration::from_millis(150);
    let dom = Domain::new(
        IpcConfig::unique()
            .with_results_buffer(4)
            .with_backpressure(bound),
    );
    {
        let aggregate = IpcNode::new(&dom.cfg, Role::Aggregate).unwrap();
        let worker = IpcNode::new(&dom.cfg, Role::Worker(0)).unwrap();
        let p = worker.results_publisher().unwrap();
        assert!(matches!(
            p.send(b"nobody"),
            Err(IpcError::NoSubscriber { .. })
        ));

        let sub = aggregate.results_subscriber().unwrap(); // never reads
        for i in 0..4u8 {
            assert_eq!(p.send(&[i]).unwrap(), 1);
        }
        let t0 = Instant::now();
        let err = p.send(b"fifth").unwrap_err();
        let waited = t0.elapsed();
        assert!(matches!(err, IpcError::Backpressure { .. }), "{err}");
        eprintln!("[measure] results backpressure error after {waited:?} (bound {bound:?})");
        // The queued samples are intact, the failed one was not delivered.
        let all = sub.recv_all().unwrap();
        assert_eq!(all, vec![vec![0], vec![1], vec![2], vec![3]]);
        assert_eq!(p.send(b"again").unwrap(), 1);
        drop(sub);
        assert!(matches!(
            p.send(b"gone"),
            Err(IpcError::NoSubscriber { .. })
        ));
    }
    dom.finish();
}

#[test]
fn control_state_is_seen_by_a_late_joiner() {
    let dom = Domain::new(IpcConfig::unique());
    let cfg = dom.cfg.clone();
    let (published_tx, published_rx) = mpsc::channel();
    let mut stops = Vec::new();
    let mut handles = Vec::new();
    for (role, state) in [
        (Role::Plan, &b"CANCEL run 7"[..]),
        (Role::Aggregate, &b"STOP"[..]),
    ] {
        let cfg = cfg.clone();
        let published_tx = published_tx.clone();
        let (stop_tx, stop_rx) = mpsc::channel();
        stops.push(stop_tx);
        handles.push(thread::spawn(move || {
            let node = IpcNode::new(&cfg, role).unwrap();
            let p = node.control_publisher().unwrap();
            p.send(b"RUNNING").unwrap();
            p.send(state).unwrap(); // only the newest is the state
            published_tx.send(()).unwrap();
            serve_history(&p, &stop_rx);
        }));
    }
    for _ in 0..2 {
        published_rx.recv_timeout(LIMIT).unwrap();
    }

    let node = IpcNode::new(&cfg, Role::Worker(3)).unwrap();
    let sub = node.control_subscriber().unwrap();
    let mut states = BTreeSet::new();
    while states.len() < 2 {
        let s = recv_within(&sub, LIMIT).expect("control history for a late joiner");
        states.insert(s);
    }
    assert_eq!(
        states,
        BTreeSet::from([b"CANCEL run 7".to_vec(), b"STOP".to_vec()])
    );
    assert_eq!(sub.recv().unwrap(), None);
    for s in stops {
        s.send(()).unwrap();
    }
    for h in handles {
        h.join().unwrap();
    }
    drop(sub);
    drop(node);
    dom.finish();
}

#[test]
fn wakeups_wake_a_waitset() {
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    enum Src {
        Results,
        Control,
    }
    let dom = Domain::new(IpcConfig::unique());
    let cfg = dom.cfg.clone();
    {
        let node = IpcNode::new(&cfg, Role::Aggregate).unwrap();
        let results = node.results_subscriber().unwrap();
        let control = node.control_subscriber().unwrap();
        let wl = WaitLoop::new().unwrap();

        // No tick: a quiet wait times out.
        let quiet = wl
            .attach(&[(Src::Results, results.wakeup())], None)
            .unwrap();
        assert_eq!(
            quiet.wait(Duration::from_millis(50)).unwrap(),
            Wake::Timeout
        );
        drop(quiet);

        let ws = wl
            .attach(
                &[
                    (Src::Results, results.wakeup()),
                    (Src::Control, control.wakeup()),
                ],
                Some(TICK),
            )
            .unwrap();
        let (go_tx, go_rx) = mpsc::channel::<()>();
        let sender = thread::spawn({
            let cfg = cfg.clone();
            move || {
                let node = IpcNode::new(&cfg, Role::Worker(0)).unwrap();
                let r = node.results_publisher().unwrap();
                let c = node.control_publisher().unwrap();
                go_rx.recv_timeout(LIMIT).unwrap();
                let t0 = Instant::now();
                r.send(b"result").unwrap();
                c.send(b"STOP").unwrap();
                go_rx.recv_timeout(LIMIT).unwrap();
                t0
                // Dropping the notifiers here rings "peer gone".
            }
        });
        // Swallow the initial notifications (none expected, but be robust).
        let _ = ws.wait(Duration::ZERO).unwrap();
        go_tx.send(()).unwrap();
        let mut seen = BTreeSet::new();
        let mut ticks = 0;
        let deadline = Instant::now() + LIMIT;
        let mut first_wake = None;
        while seen.len() < 2 || ticks == 0 {
            assert!(Instant::now() < deadline, "seen {seen:?}, ticks {ticks}");
            if let Wake::Events(f) = ws.wait(Duration::from_secs(1)).unwrap() {
                if !f.sources.is_empty() && first_wake.is_none() {
                    first_wake = Some(Instant::now());
                }
                ticks += usize::from(f.tick);
                if f.has(Src::Results) {
                    assert_eq!(results.recv().unwrap().as_deref(), Some(&b"result"[..]));
                    seen.insert("results");
                }
                if f.has(Src::Control) {
                    assert_eq!(control.recv().unwrap().as_deref(), Some(&b"STOP"[..]));
                    seen.insert("control");
                }
            }
        }
        go_tx.send(()).unwrap();
        let t0 = sender.join().unwrap();
        if let Some(w) = first_wake {
            eprintln!(
                "[measure] send -> WaitSet wake-up (threads): {:?}",
                w.saturating_duration_since(t0)
            );
        }
        // The sender's node is gone: its notifiers were dropped.
        let gone = eventually(LIMIT, Duration::ZERO, || match ws.wait(TICK).unwrap() {
            Wake::Events(f) if !f.peer_gone.is_empty() => Some(f.peer_gone),
            _ => None,
        });
        assert!(gone.is_some(), "no peer-gone notification");
    }
    dom.finish();
}

#[test]
fn custom_root_is_removed_entirely() {
    let root = std::env::temp_dir().join(format!("pgipc-{}", Prefix::unique().id()));
    let dom = Domain::new(IpcConfig::unique().with_root(&root));
    {
        let node = IpcNode::new(&dom.cfg, Role::Plan).unwrap();
        let c = node.control_publisher().unwrap();
        let s = node.control_subscriber().unwrap();
        c.send(b"x").unwrap();
        assert_eq!(s.recv().unwrap().as_deref(), Some(&b"x"[..]));
        assert!(root.join("services").is_dir());
        assert!(!leftover_files(&dom.cfg).unwrap().is_empty());
        assert!(matches!(
            cleanup_prefix(&dom.cfg),
            Err(IpcError::PrefixInUse { .. })
        ));
    }
    dom.finish();
    assert!(
        !root.exists(),
        "custom root {} still exists",
        root.display()
    );
}

#[test]
fn peers_are_listed_by_role() {
    let dom = Domain::new(IpcConfig::unique());
    {
        let a = IpcNode::new(&dom.cfg, Role::Aggregate).unwrap();
        let mut watch = PeerWatch::new([Role::Perturb, Role::Aggregate]);
        assert_eq!(
            watch.poll(&a).unwrap(),
            vec![PeerChange::Up(Role::Aggregate)]
        );
        assert_eq!(a.peer_state(&Role::Perturb).unwrap(), PeerState::Absent);
        let p = IpcNode::new(&dom.cfg, Role::Perturb).unwrap();
        assert_eq!(a.peer_state(&Role::Perturb).unwrap(), PeerState::Alive);
        assert_eq!(watch.poll(&a).unwrap(), vec![PeerChange::Up(Role::Perturb)]);
        let peers = list_peers(&dom.cfg).unwrap();
        assert_eq!(peers.len(), 2);
        assert!(
            peers
                .iter()
                .all(|p| p.liveness == Liveness::Alive && p.pid == Some(std::process::id() as i32))
        );
        drop(p);
        assert_eq!(
            watch.poll(&a).unwrap(),
            vec![PeerChange::Down(Role::Perturb)]
        );
        assert_eq!(a.peer_state(&Role::Perturb).unwrap(), PeerState::Absent);
    }
    dom.finish();
}

#[test]
fn oversized_samples_are_refused_on_receive_and_skipped() {
    let dom = Domain::new(IpcConfig::unique());
    {
        let strict = IpcConfig::new(dom.cfg.prefix().clone()).with_max_payload(8);
        let worker = IpcNode::new(&dom.cfg, Role::Worker(0)).unwrap();
        let aggregate = IpcNode::new(&strict, Role::Aggregate).unwrap();
        let sub = aggregate.results_subscriber().unwrap();
        let p = worker.results_publisher().unwrap();
        p.send(&[1u8; 9]).unwrap();
        p.send(&[2u8; 8]).unwrap();
        assert!(matches!(
            sub.recv(),
            Err(IpcError::PayloadTooLarge { len: 9, max: 8, .. })
        ));
        assert_eq!(sub.recv().unwrap(), Some(vec![2u8; 8]));
        assert!(matches!(
            worker
                .results_publisher()
                .unwrap()
                .send(&vec![0u8; (64 << 20) + 1]),
            Err(IpcError::PayloadTooLarge { .. })
        ));
    }
    dom.finish();
}

mod arbitrary {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn names_never_panic(
            s in prop_oneof!["\\PC{0,40}", "pg_[a-z0-9_-]{0,10}_?", "(worker-)?[a-z0-9-]{0,12}"]
        ) {
            if let Ok(p) = s.parse::<Prefix>() {
                prop_assert_eq!(p.to_string(), s.clone());
            }
            if let Ok(r) = s.parse::<Role>() {
                prop_assert_eq!(r.to_string(), s);
            }
        }
    }

    #[test]
    fn arbitrary_bytes_arrive_unchanged() {
        let dom = Domain::new(IpcConfig::unique());
        {
            let a = IpcNode::new(&dom.cfg, Role::Aggregate).unwrap();
            let w = IpcNode::new(&dom.cfg, Role::Worker(0)).unwrap();
            let sub = a.results_subscriber().unwrap();
            let p = w.results_publisher().unwrap();
            let mut runner = proptest::test_runner::TestRunner::new(ProptestConfig::with_cases(64));
            runner
                .run(
                    &proptest::collection::vec(any::<u8>(), 0..70_000),
                    |bytes| {
                        p.send(&bytes).unwrap();
                        prop_assert_eq!(sub.recv().unwrap(), Some(bytes));
                        Ok(())
                    },
                )
                .unwrap();
        }
        dom.finish();
    }
}

#[test]
fn the_next_run_lock_removes_what_a_killed_run_left_under_its_prefix_once_no_node_uses_it() {
    let root = std::env::temp_dir().join(format!("pgipc-{}", Prefix::unique().id()));
    let dom = Domain::new(IpcConfig::unique().with_root(&root));
    // What a plan killed after its stages ended but before its own cleanup leaves: the
    // prefix's files, and a lock file naming the prefix that no process holds.
    let first = RunLock::acquire_in(&root, "Starter-1").unwrap();
    let killed = root
        .join("runs")
        .join("00000000000000000000000000000000killed.lock");
    std::fs::write(
        &killed,
        format!("pid 999999\nKilled-1\nprefix {}\n", dom.cfg.prefix()),
    )
    .unwrap();
    // And a run that is still alive: its node keeps the prefix from being swept.
    let node = IpcNode::new(&dom.cfg, Role::Plan).unwrap();
    let publisher = node.control_publisher().unwrap();
    publisher.send(b"x").unwrap();
    assert!(!leftover_files(&dom.cfg).unwrap().is_empty());
    let next = RunLock::acquire_in(&root, "Next-1").unwrap();
    assert!(killed.exists(), "the lock of a prefix in use was removed");
    assert!(!leftover_files(&dom.cfg).unwrap().is_empty());
    // The node gone (its process killed, say), the next acquire removes the rest.
    drop(publisher);
    drop(node);
    assert!(!leftover_files(&dom.cfg).unwrap().is_empty());
    let last = RunLock::acquire_in(&root, "Next-2").unwrap();
    assert!(!killed.exists(), "the free lock file is still there");
    let left = leftover_files(&dom.cfg).unwrap();
    assert!(left.is_empty(), "left behind: {left:#?}");
    drop((first, next, last));
    dom.finish();
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_lock_file_naming_no_valid_prefix_is_removed_without_touching_other_files() {
    let root = std::env::temp_dir().join(format!("pgipc-{}", Prefix::unique().id()));
    let dom = Domain::new(IpcConfig::unique().with_root(&root));
    let node = IpcNode::new(&dom.cfg, Role::Plan).unwrap();
    let first = RunLock::acquire_in(&root, "Starter-2").unwrap();
    // `pg_` alone (or an id outside [a-z0-9-]) would name every run's files.
    let runs = root.join("runs");
    for (name, line) in [
        ("a", "prefix pg_"),
        ("b", "prefix pg__"),
        ("c", "prefix pg_A_"),
    ] {
        std::fs::write(
            runs.join(format!("{name}.lock")),
            format!("pid 1\nX\n{line}\n"),
        )
        .unwrap();
    }
    drop(node);
    let before = leftover_files(&dom.cfg).unwrap();
    assert!(!before.is_empty());
    let next = RunLock::acquire_in(&root, "Next-3").unwrap();
    for name in ["a", "b", "c"] {
        assert!(!runs.join(format!("{name}.lock")).exists());
    }
    assert_eq!(leftover_files(&dom.cfg).unwrap(), before);
    drop((first, next));
    dom.finish();
    let _ = std::fs::remove_dir_all(&root);
}
