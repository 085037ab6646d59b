//! iceoryx2 0.10's lost wake-up, tried standalone (../shared/SPEC.md §9, README "Looking
//! inside"): a listener with several notifiers can be left NOTIFIED with an empty socket. From
//! then on every `notify` sees NOTIFIED and sends nothing, so a WaitSet never wakes for that
//! listener again: only a `try_wait` (which finds the event bits, never lost) heals it.
//!
//! Where, in `iceoryx2-cal` 0.10 `event/common.rs` (`drain_events`) and
//! `event/trigger/unix_datagram_socket.rs` (`empty_buffer` reads one datagram and returns): a
//! listener that finds the state NOTIFIED swaps it to IDLE and reads one datagram, the one that
//! woke it, so a notifier that sends in between leaves its own in the socket: safe. A listener
//! that finds it PENDING (woken before its notifier's PENDING → NOTIFIED, e.g. because it
//! preempted that notifier on the same core) reads one datagram, *stores* IDLE, and reads one
//! more: a second notifier whose IDLE → PENDING and datagram fall between that store and that
//! read has its datagram swallowed, then sets NOTIFIED: stuck. The window is the few
//! instructions before a system call, after a rarer precondition.
//!
//! So this is an experiment run by hand, not a test CI can expect to fail without the guard:
//! `cargo test --release -p formation-ipc --test listener_race -- --ignored --nocapture`.
//! [`NOTIFIERS`] threads, each on its own node, notify one event, paced a few microseconds
//! apart (back-to-back ones are over before the listener first wakes), for [`BURST`], while
//! the main thread drains the listener from a WaitSet, as the plant drains
//! `formation/commands`. After each burst, when all is quiet, one more notification probes the
//! listener: if the WaitSet does not wake for it within [`PROBE`], the listener is stuck; the
//! test then heals it with `try_wait` (the guard every multi-notifier listener of the project
//! has, drained on a bounded schedule whatever the WaitSet reports) and checks that the probe's
//! event is there and that the WaitSet wakes again. It prints how often the listener stuck: on
//! the development machine (2 vCPUs), release build, `FORMATION_RACE_SECONDS=30`: 1 of 709 bursts
//! (832 205 drains), healed by the guard; in 3 s (debug): 0 of 68.

use formation_ipc::transport;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

/// Notifier threads besides the main thread's own.
const NOTIFIERS: usize = 8;
/// How long each burst of notifications lasts.
const BURST: Duration = Duration::from_millis(20);
/// The most a notifier waits between two notifications (it spins: a sleep would be 50 µs+).
const PACE_NS: u64 = 4_000;
/// How long the probe waits for the WaitSet to wake (the socket is local: microseconds).
const PROBE: Duration = Duration::from_millis(100);
/// How long the experiment runs (`FORMATION_RACE_SECONDS` to change it).
fn run_for() -> Duration {
    let s = std::env::var("FORMATION_RACE_SECONDS").ok().and_then(|s| s.parse::<f64>().ok()).unwrap_or(3.0);
    Duration::from_secs_f64(s.max(0.1))
}

#[test]
#[ignore = "an experiment run by hand: the race is too rare to show in a test's time (see the module doc)"]
fn a_listener_of_many_notifiers_can_stick_and_the_guard_heals_it() {
    let run = format!("t{}-race", std::process::id());
    let _clean = Namespace(run.clone());
    let cfg = transport::config(&run).unwrap();
    let node = transport::node(&cfg, "listener").unwrap();
    let listener = transport::listener(&node, "race", transport::Sizing::MAX).unwrap();
    let probe = transport::notifier(&node, "race", transport::Sizing::MAX).unwrap();
    let start = Arc::new(Barrier::new(NOTIFIERS + 1));
    let (done, stop) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicBool::new(false)));
    let threads: Vec<_> = (0..NOTIFIERS)
        .map(|i| {
            let (cfg, start, done, stop) = (cfg.clone(), start.clone(), done.clone(), stop.clone());
            std::thread::spawn(move || {
                let node = transport::node(&cfg, &format!("notifier{i}")).unwrap();
                let n = transport::notifier(&node, "race", transport::Sizing::MAX).unwrap();
                loop {
                    start.wait();
                    if stop.load(Ordering::SeqCst) {
                        return;
                    }
                    let (end, mut x) = (Instant::now() + BURST, i as u64 * 0x9E37_79B9 + 1);
                    while Instant::now() < end {
                        n.notify().unwrap();
                        // xorshift: a pause of 0 to PACE_NS, different for every thread.
                        x ^= x << 13;
                        x ^= x >> 7;
                        x ^= x << 17;
                        let until = Instant::now() + Duration::from_nanos(x % PACE_NS);
                        while Instant::now() < until {
                            std::hint::spin_loop();
                        }
                    }
                    done.fetch_add(1, Ordering::SeqCst);
                }
            })
        })
        .collect();
    let ws = transport::waitset().unwrap();
    let guard = ws.attach_notification(&listener).unwrap();
    let (mut rounds, mut stuck, mut drains) = (0u32, 0u32, 0u64);
    let (t0, run_for) = (Instant::now(), run_for());
    while t0.elapsed() < run_for {
        rounds += 1;
        done.store(0, Ordering::SeqCst);
        start.wait();
        // The burst: drain whenever the WaitSet says so, as a process loop does.
        while done.load(Ordering::SeqCst) < NOTIFIERS {
            let _ = ws.wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&guard) {
                        drains += 1;
                        let _ = listener.try_wait(|_| {});
                    }
                    CallbackProgression::Continue
                },
                Duration::from_millis(1),
            );
        }
        // Quiet now. What is left from the burst comes within a few wake-ups.
        for _ in 0..3 {
            let _ = ws.wait_and_process_once_with_timeout(
                |_| {
                    let _ = listener.try_wait(|_| {});
                    CallbackProgression::Continue
                },
                Duration::from_millis(2),
            );
        }
        // One notification of the probe; whether the WaitSet wakes for it within PROBE.
        let probed = || {
            probe.notify().unwrap();
            let mut woke = false;
            let _ = ws.wait_and_process_once_with_timeout(
                |id| {
                    woke |= id.has_event_from(&guard);
                    CallbackProgression::Continue
                },
                PROBE,
            );
            woke
        };
        if probed() {
            let _ = listener.try_wait(|_| {});
            continue;
        }
        stuck += 1;
        // The guard: a drain on the timer brings the probe's event back...
        let mut got = 0;
        listener.try_wait(|_| got += 1).unwrap();
        assert!(got > 0, "round {rounds}: the WaitSet missed the probe and try_wait found nothing");
        // ...and the listener wakes its WaitSet again.
        assert!(probed(), "round {rounds}: still stuck after the guard's drain");
        let _ = listener.try_wait(|_| {});
    }
    stop.store(true, Ordering::SeqCst);
    start.wait();
    threads.into_iter().for_each(|t| t.join().unwrap());
    println!(
        "listener race: {stuck} of {rounds} bursts ({NOTIFIERS} notifiers, {BURST:?} each, {drains} drains) left the listener stuck (healed by try_wait)"
    );
    drop(guard);
    drop(ws);
    drop((listener, probe, node));
    let _ = transport::remove_namespace(&run);
}

/// Removes the test's iceoryx2 namespace when dropped, also when the test fails.
struct Namespace(String);

impl Drop for Namespace {
    fn drop(&mut self) {
        let _ = transport::remove_namespace(&self.0);
    }
}
