//! The hot path allocates nothing of its own: a publish (loan, send, notify) and a latest-value
//! read of every per-tick payload, counted by a global allocator in this test binary.
#![allow(unsafe_code)] // the counting allocator

use formation_ipc::harness::Latest;
use formation_ipc::messages::{CommandWire, LeaderState, Measurement, Record, Scan};
use formation_ipc::transport::{self, CommandOutlet, Outlet, Topic};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    /// Allocations by this thread while counting is on (`None`: off).
    static COUNT: Cell<Option<u64>> = const { Cell::new(None) };
}

// SAFETY: every call is passed to the system allocator unchanged; the counter is a const
// thread-local Cell, which neither allocates nor locks.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        COUNT.with(|c| c.set(c.get().map(|n| n + 1)));
        // SAFETY: the caller's contract is the system allocator's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// Allocations `f` makes on this thread.
fn allocations(f: impl FnOnce()) -> u64 {
    COUNT.with(|c| c.set(Some(0)));
    f();
    COUNT.with(|c| c.replace(None)).unwrap_or(0)
}

#[test]
fn sending_and_reading_the_per_tick_payloads_allocates_no_more_than_iceoryx2_itself() {
    let run = format!("t{}-alloc", std::process::id());
    let _clean = Namespace(run.clone());
    let cfg = transport::config(&run).unwrap();
    let node = transport::node(&cfg, "alloc-test").unwrap();
    let sizing = transport::Sizing::followers(2).unwrap();
    let m_out = Outlet::<Measurement>::open(&node, &Topic::Measurement, sizing).unwrap();
    let l_out = Outlet::<LeaderState>::open(&node, &Topic::Leader, sizing).unwrap();
    let c_out = CommandOutlet::open(&node, 1, "f1", sizing).unwrap();
    let mut m_in = Latest::open(&node, &Topic::Measurement, sizing, Measurement::ZERO).unwrap();
    let mut l_in = Latest::open(&node, &Topic::Leader, sizing, LeaderState::ZERO).unwrap();
    let commands = transport::command_subscriber(&node, "f1", sizing).unwrap();
    let s_out = Outlet::<Scan>::open(&node, &Topic::Scan, sizing).unwrap();
    let mut s_in = Latest::open(&node, &Topic::Scan, sizing, Scan::ZERO).unwrap();
    let r_out = Outlet::<Record>::open(&node, &Topic::Record, sizing).unwrap();
    let r_in = transport::Reader::<Record>::open(&node, &Topic::Record, sizing).unwrap();
    // iceoryx2 0.10 itself allocates once per loan (`ChunkMutSharedState::new` in
    // `Publisher::loan_uninit`; `send_copy` loans too): measured on a bare publisher here.
    let raw = transport::open_topic::<LeaderState>(&node, &Topic::Command("probe".into()), sizing).unwrap();
    let raw = raw.publisher_builder().create().unwrap();
    let bare = |p: &iceoryx2::port::publisher::Publisher<transport::Ipc, LeaderState, ()>| {
        p.loan_uninit().unwrap().write_payload(LeaderState::ZERO).send().unwrap();
    };
    bare(&raw);
    let per_loan = allocations(|| (0..100).for_each(|_| bare(&raw))) / 100;

    let (mut m, mut l) = (Box::new(Measurement::ZERO), Box::new(LeaderState::ZERO));
    let (mut sc, mut r, mut r_buf) = (Box::new(Scan::ZERO), Box::new(Record::ZERO), Box::new(Record::ZERO));
    (m.robots, sc.robots, r.robots) = (3, 3, 3);
    let mut c = CommandWire::zero(1);
    let mut send = |k: u64| {
        (m.tick, l.tick, c.tick, sc.tick, r.tick) = (k, k, k, k, k);
        m_out.send(&m).unwrap();
        l_out.send(&l).unwrap();
        c_out.send(&c).unwrap();
        s_out.send(&sc).unwrap();
        r_out.send(&r).unwrap();
    };
    let mut read = |k: u64| {
        assert!(m_in.refresh().unwrap() && l_in.refresh().unwrap() && s_in.refresh().unwrap());
        assert_eq!(m_in.get().map(|m| m.tick), Some(k));
        assert_eq!(l_in.get().map(|l| l.tick), Some(k));
        assert_eq!(s_in.get().map(|s| s.tick), Some(k));
        while let Some(s) = commands.receive().unwrap() {
            assert_eq!(s.payload().tick, k);
        }
        r_in.for_each_into(&mut r_buf, |r| assert_eq!(r.tick, k)).unwrap();
    };
    // The first ones connect the ports (that may allocate); the ticks after are the hot path.
    send(0);
    read(0);
    let (mut sends, mut reads) = (0, 0);
    for k in 1..=1000 {
        sends += allocations(|| send(k));
        reads += allocations(|| read(k));
    }
    assert_eq!(reads, 0, "{reads} allocations in 1000 ticks of reads");
    // Five samples a tick (measurement, leader state, command, scan, record), each sent,
    // notified and its error path left unbuilt: iceoryx2's loans and nothing of ours.
    assert_eq!(sends, 5 * 1000 * per_loan, "{sends} allocations in 1000 ticks of sends ({per_loan} per bare loan)");
    drop((m_out, l_out, c_out, m_in, l_in, commands, raw, s_out, s_in, r_out, r_in));
    drop(node);
    let _ = transport::remove_namespace(&run);
    assert!(transport::namespace_files(&run).is_empty());
}

/// Removes the test's iceoryx2 namespace when dropped, also when the test fails.
struct Namespace(String);

impl Drop for Namespace {
    fn drop(&mut self) {
        let _ = transport::remove_namespace(&self.0);
    }
}
