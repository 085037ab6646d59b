//! The role processes of the floor: the same nodes, services, ports, payloads and loops as
//! `plant`, `obstacle-sensor`, `leader` and `follower` in lockstep, with the control work taken
//! out. The sensor, leader and follower roles run on the real processes' harness
//! (`formation_ipc::harness`: one trigger, the same latest-value reads, one watch timer). Each role copies the tick through and fills its payload trivially; every
//! payload is still sent whole (same types, same sizes, same copies).
//!
//! Like the real processes, a role blocks in its WaitSet until SIGTERM (the plant stops ticking
//! after the last tick but keeps waiting), so the parent reads their CPU time while they idle.
//! A role stopped before the last tick (a stalled run) says on stderr where it was.

use anyhow::Context;
use formation_ipc::harness::{self, Latest, Step};
use formation_ipc::messages::{CommandWire, LeaderState, Measurement, Record, RecordRow, Scan, Truth};
use formation_ipc::ports::{FollowerPorts, LeaderPorts, PlantPorts};
use formation_ipc::transport::{
    self, CommandOutlet, Outlet, RECORD_WINDOW, Role, Sizing, Topic, TransportError, announce_ready, events,
};

/// What a role process is told on its command line.
#[derive(Debug, Clone)]
pub struct RoleArgs {
    /// The run's namespace.
    pub run_id: String,
    /// Robot index (0 leader, i for f_i); 0 for the plant and the sensor.
    pub index: usize,
    /// Number of followers.
    pub followers: usize,
    /// Ticks of the run (0..ticks).
    pub ticks: u64,
    /// The plant: where to write the loop-closure latency histogram after the last tick.
    pub latency_file: Option<std::path::PathBuf>,
}

/// Which process a role is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RoleKind {
    /// The plant: measurement, truth, record; waits for every command.
    Plant,
    /// The obstacle sensor: truth → scan.
    Sensor,
    /// The leader: measurement + scan → leader state + command.
    Leader,
    /// A follower: measurement + leader state → command.
    Follower,
}

impl RoleKind {
    /// The argument value.
    pub fn as_str(self) -> &'static str {
        match self {
            RoleKind::Plant => "plant",
            RoleKind::Sensor => "sensor",
            RoleKind::Leader => "leader",
            RoleKind::Follower => "follower",
        }
    }
}

/// Runs role `kind`.
pub fn run(kind: RoleKind, a: &RoleArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.ticks >= 1, "--ticks must be at least 1");
    // If the parent dies without reaping us, we end too (the WaitSet sees SIGTERM).
    nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM).context("prctl(PR_SET_PDEATHSIG)")?;
    match kind {
        RoleKind::Plant => plant(a),
        RoleKind::Sensor => sensor(a),
        RoleKind::Leader => leader(a),
        RoleKind::Follower => follower(a),
    }
}

pub use formation_core::scenario::robot_names;

/// Writes one line to stderr in one write, so the roles' lines do not interleave.
fn say(line: String) {
    use std::io::Write;
    let _ = std::io::stderr().write_all(format!("{line}\n").as_bytes());
}

/// The plant's lockstep state, as in `plant/src/main.rs` minus eq. (1) and the noise.
struct PlantLoop {
    last_tick: u64,
    k: u64,
    robots: usize,
    latest: Vec<Option<CommandWire>>,
    applied: Vec<CommandWire>,
    recorded: Option<u64>,
    record: Box<Record>,
    measurement: Box<Measurement>,
    truth: Box<Truth>,
    done: bool,
}

impl PlantLoop {
    fn publish(&mut self, m: &Outlet<Measurement>, t: &Outlet<Truth>) -> anyhow::Result<()> {
        self.measurement.tick = self.k;
        self.measurement.robots = self.robots as u32;
        self.truth.tick = self.k;
        self.truth.robots = self.robots as u32;
        // The measurement first, as the real plant: whoever the scan wakes finds it here.
        m.send(&self.measurement)?;
        t.send(&self.truth)?;
        Ok(())
    }

    fn poll(&mut self, subs: &[transport::CommandSubscriber]) -> anyhow::Result<()> {
        for (r, sub) in subs.iter().enumerate() {
            let fail = |error| TransportError::Receive { topic: events::COMMANDS.into(), error };
            while let Some(s) = sub.receive().map_err(fail)? {
                let c = *s.payload();
                if c.robot as usize == r && c.tick <= self.k {
                    self.latest[r] = Some(c);
                }
            }
        }
        Ok(())
    }

    fn have_all(&self) -> bool {
        self.latest.iter().all(|c| c.is_some_and(|c| c.tick == self.k))
    }

    fn window_open(&self) -> bool {
        self.k < self.recorded.map_or(0, |r| r + 1) + RECORD_WINDOW
    }

    fn finish(&mut self, out: &Outlet<Record>) -> anyhow::Result<()> {
        let k = self.k;
        let rec = &mut *self.record;
        rec.tick = k;
        rec.robots = self.robots as u32;
        rec.flags = if k >= self.last_tick { Record::LAST } else { 0 };
        for r in 0..self.robots {
            let fresh = self.latest[r].filter(|c| c.tick == k);
            rec.status[r] = if fresh.is_none() { Record::MISSED } else { 0 };
            if let Some(c) = fresh {
                self.applied[r] = c;
            }
            rec.rows[r] = RecordRow { truth: [0.0; 3], command: self.applied[r] };
        }
        out.send(rec)?;
        if k >= self.last_tick {
            self.done = true;
        } else {
            self.k += 1;
        }
        Ok(())
    }
}

fn plant(a: &RoleArgs) -> anyhow::Result<()> {
    let robots = a.followers + 1;
    let config = transport::config(&a.run_id)?;
    let node = transport::node(&config, "plant")?;
    let sizing = Sizing::followers(a.followers)?;
    let ports = PlantPorts::open(&node, &robot_names(a.followers), sizing)?;
    announce_ready(&node, Role::Plant, sizing)?;
    if !harness::wait_for("start", &ports.start)? {
        return Ok(());
    }
    let lp = PlantLoop {
        last_tick: a.ticks - 1,
        k: 0,
        robots,
        latest: vec![None; robots],
        applied: (0..robots).map(|r| CommandWire::zero(r as u32)).collect(),
        recorded: None,
        record: Box::new(Record::ZERO),
        measurement: Box::new(Measurement::ZERO),
        truth: Box::new(Truth::ZERO),
        done: false,
    };
    // Loop-closure latency, measured as in `plant --latency-histogram`.
    let latency = a.latency_file.as_ref().map(|_| formation_ipc::latency::Latency::new());
    let mut role = PlantRole {
        lp,
        ports: &ports,
        latency,
        latency_file: a.latency_file.clone(),
        published_ns: transport::now_ns(),
        latency_tick: None,
    };
    role.lp.publish(&ports.measurement, &ports.truth)?;
    // The real plant's loop: woken by the commands and the progress, each drained at every
    // wake-up, and its 20 ms watchdog (iceoryx2 0.10 can lose a notification under load).
    let r = harness::run_on("plant loop", &[&ports.wakes, &ports.progress.listener], &[], role.watchdog(), &mut role);
    let lp = &role.lp;
    if !lp.done {
        let commands: Vec<Option<u64>> = lp.latest.iter().map(|c| c.map(|c| c.tick)).collect();
        say(format!(
            "[plant] stopped before the end: at tick {}, latest commands {commands:?}, recorded {:?}, window {}",
            lp.k,
            lp.recorded,
            if lp.window_open() { "open" } else { "closed" }
        ));
    }
    r
}

/// The plant role's step: the real plant's lockstep step minus eq. (1), the noise and the node
/// scan.
struct PlantRole<'a> {
    lp: PlantLoop,
    ports: &'a PlantPorts,
    latency: Option<formation_ipc::latency::Latency>,
    latency_file: Option<std::path::PathBuf>,
    published_ns: i64,
    latency_tick: Option<u64>,
}

impl PlantRole<'_> {
    /// The real plant's watchdog period, from now.
    fn watchdog(&self) -> i64 {
        transport::now_ns() + PLANT_WATCHDOG_NS
    }
}

impl Step for PlantRole<'_> {
    fn on_wake(&mut self, now: i64) -> anyhow::Result<i64> {
        let (lp, p) = (&mut self.lp, self.ports);
        p.progress.for_each(|p| lp.recorded = Some(lp.recorded.map_or(p.tick, |r| r.max(p.tick))))?;
        if lp.done {
            return Ok(now + PLANT_WATCHDOG_NS);
        }
        lp.poll(&p.commands)?;
        if let Some(h) = self.latency.as_mut() {
            if lp.have_all() && self.latency_tick != Some(lp.k) {
                h.record_ns(transport::now_ns() - self.published_ns);
                self.latency_tick = Some(lp.k);
            }
        }
        let recorder = p.record.subscribers() > 0;
        while !lp.done && lp.have_all() && (!recorder || lp.window_open()) {
            lp.finish(&p.record)?;
            if !lp.done {
                self.published_ns = transport::now_ns();
                lp.publish(&p.measurement, &p.truth)?;
            }
        }
        if let (true, Some(path)) = (lp.done, &self.latency_file) {
            if let Some(h) = self.latency.take() {
                h.write(path)?;
            }
        }
        Ok(now + PLANT_WATCHDOG_NS)
    }
}

/// The real loops' pacing in lockstep: the leader's guard, the follower's poll, the sensor's
/// poll, and the retry when the trigger came before the measurement.
const LEADER_GUARD_NS: i64 = 50_000_000;
const FOLLOWER_POLL_NS: i64 = 20_000_000;
const SENSOR_POLL_NS: i64 = 50_000_000;
const RETRY_NS: i64 = 1_000_000;
const PLANT_WATCHDOG_NS: i64 = 20_000_000;

/// The sensor role: a scan per new truth, on the real sensor's harness.
struct SensorRole {
    truth: Latest<Truth>,
    out: Outlet<Scan>,
    msg: Box<Scan>,
    last: Option<u64>,
}

impl Step for SensorRole {
    fn on_wake(&mut self, now: i64) -> anyhow::Result<i64> {
        self.truth.refresh()?;
        if let Some(t) = self.truth.get().filter(|t| self.last != Some(t.tick)) {
            self.last = Some(t.tick);
            self.msg.tick = t.tick;
            self.msg.robots = t.robots;
            self.out.send(&self.msg)?;
        }
        Ok(now + SENSOR_POLL_NS)
    }
}

fn sensor(a: &RoleArgs) -> anyhow::Result<()> {
    let config = transport::config(&a.run_id)?;
    let node = transport::node(&config, "sensor")?;
    let sizing = Sizing::followers(a.followers)?;
    let (truth, wakes) = harness::trigger(&node, &Topic::Truth, sizing, Truth::ZERO)?;
    let out = Outlet::<Scan>::open(&node, &Topic::Scan, sizing)?;
    announce_ready(&node, Role::Sensor, sizing)?;
    let mut role = SensorRole { truth, out, msg: Box::new(Scan::ZERO), last: None };
    let r = harness::run("sensor loop", &wakes, transport::now_ns() + SENSOR_POLL_NS, &mut role);
    if role.last != Some(a.ticks - 1) {
        say(format!("[sensor] stopped before the end: last scan {:?}", role.last));
    }
    r
}

/// The leader role: woken by the scan, its tick once the measurement of the scan's tick is
/// here; it copies the tick through.
struct LeaderRole {
    measurement: Latest<Measurement>,
    scan: Latest<Scan>,
    state_out: Outlet<LeaderState>,
    command: CommandOutlet,
    state: Box<LeaderState>,
    followers: u32,
    last: Option<u64>,
}

impl Step for LeaderRole {
    fn on_wake(&mut self, now: i64) -> anyhow::Result<i64> {
        self.measurement.refresh()?;
        self.scan.refresh()?;
        let (Some(m), Some(s)) = (self.measurement.get(), self.scan.get()) else { return Ok(now + LEADER_GUARD_NS) };
        if self.last.is_some_and(|l| m.tick <= l) || s.tick != m.tick {
            return Ok(if s.tick > m.tick { now + RETRY_NS } else { now + LEADER_GUARD_NS });
        }
        let k = m.tick;
        self.last = Some(k);
        self.state.tick = k;
        self.state.followers = self.followers;
        self.state.z = m.z[0];
        self.state_out.send(&self.state)?;
        self.command.send(&CommandWire { tick: k, ..CommandWire::zero(0) })?;
        Ok(now + LEADER_GUARD_NS)
    }
}

fn leader(a: &RoleArgs) -> anyhow::Result<()> {
    let config = transport::config(&a.run_id)?;
    let node = transport::node(&config, "leader")?;
    let sizing = Sizing::followers(a.followers)?;
    // The real leader's ports; the events outlet sends only on IOAA/corrective ticks, the floor
    // never.
    let (LeaderPorts { measurement, scan, state_out, events_out: _events_out, command }, wakes) =
        LeaderPorts::open(&node, sizing)?;
    announce_ready(&node, Role::Robot(0), sizing)?;
    let mut role = LeaderRole {
        measurement,
        scan,
        state_out,
        command,
        state: Box::new(LeaderState::ZERO),
        followers: a.followers as u32,
        last: None,
    };
    let r = harness::run("leader loop", &wakes, transport::now_ns() + LEADER_GUARD_NS, &mut role);
    if role.last != Some(a.ticks - 1) {
        let (m, s) = (role.measurement.get().map(|m| m.tick), role.scan.get().map(|s| s.tick));
        say(format!("[leader] stopped before the end: last tick {:?}, measurement {m:?}, scan {s:?}", role.last));
    }
    r
}

/// A follower role: woken by the leader's state, its tick once the measurement of that tick is
/// here; it copies the tick through.
struct FollowerRole {
    measurement: Latest<Measurement>,
    leader: Latest<LeaderState>,
    command: CommandOutlet,
    robot: u32,
    last: Option<u64>,
}

impl Step for FollowerRole {
    fn on_wake(&mut self, now: i64) -> anyhow::Result<i64> {
        self.measurement.refresh()?;
        self.leader.refresh()?;
        let (Some(m), Some(l)) = (self.measurement.get(), self.leader.get()) else { return Ok(now + FOLLOWER_POLL_NS) };
        if self.last.is_some_and(|t| m.tick <= t) || l.tick != m.tick {
            return Ok(if l.tick > m.tick { now + RETRY_NS } else { now + FOLLOWER_POLL_NS });
        }
        let k = m.tick;
        self.last = Some(k);
        self.command.send(&CommandWire { tick: k, ..CommandWire::zero(self.robot) })?;
        Ok(now + FOLLOWER_POLL_NS)
    }
}

fn follower(a: &RoleArgs) -> anyhow::Result<()> {
    anyhow::ensure!((1..=a.followers).contains(&a.index), "--index {}: followers are 1 to {}", a.index, a.followers);
    let name = formation_core::scenario::robot_name(a.index);
    let config = transport::config(&a.run_id)?;
    let node = transport::node(&config, &name)?;
    let sizing = Sizing::followers(a.followers)?;
    // The real follower's ports, as in paper mode (no scan).
    let (FollowerPorts { measurement, leader, scan: _, command }, wakes) =
        FollowerPorts::open(&node, a.index, &name, sizing, false)?;
    announce_ready(&node, Role::Robot(a.index), sizing)?;
    let mut role = FollowerRole { measurement, leader, command, robot: a.index as u32, last: None };
    let r = harness::run("follower loop", &wakes, transport::now_ns() + FOLLOWER_POLL_NS, &mut role);
    if role.last != Some(a.ticks - 1) {
        let (m, l) = (role.measurement.get().map(|m| m.tick), role.leader.get().map(|l| l.tick));
        say(format!("[{name}] stopped before the end: last tick {:?}, measurement {m:?}, leader {l:?}", role.last));
    }
    r
}
