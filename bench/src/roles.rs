//! The role processes of the floor: the same nodes, services, ports, payloads and WaitSet
//! pattern as `plant`, `obstacle-sensor`, `leader` and `follower` in lockstep, with the control
//! work taken out. Each role copies the tick through and fills its payload trivially; every
//! payload is still sent whole (same types, same sizes, same copies).
//!
//! Like the real processes, a role blocks in its WaitSet until SIGTERM (the plant stops ticking
//! after the last tick but keeps waiting), so the parent reads their CPU time while they idle.
//! A role stopped before the last tick (a stalled run) says on stderr where it was.

use anyhow::Context;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetAttachmentId;
use shared::messages::{CommandWire, LeaderEvents, LeaderState, Measurement, Progress, Record, RecordRow, Scan, Truth};
use shared::transport::{
    self, CommandOutlet, Inlet, Ipc, Outlet, RECORD_WINDOW, Role, Timer, Topic, announce_ready, command_subscriber,
    events,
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

/// Robot names as the scenario gives them: `leader`, `f1`, `f2`, ….
pub fn robot_names(followers: usize) -> Vec<String> {
    std::iter::once("leader".to_string()).chain((1..=followers).map(|i| format!("f{i}"))).collect()
}

/// Writes one line to stderr in one write, so the roles' lines do not interleave.
fn say(line: String) {
    use std::io::Write;
    let _ = std::io::stderr().write_all(format!("{line}\n").as_bytes());
}

/// `wait_and_process` with the real processes' error pattern: the first error stops the loop and
/// is returned; SIGTERM/SIGINT end it with Ok.
fn serve(
    ws: &WaitSet<Ipc>,
    what: &str,
    mut step: impl FnMut(WaitSetAttachmentId<Ipc>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let mut failure = None;
    ws.wait_and_process(|id| match step(id) {
        Ok(()) => CallbackProgression::Continue,
        Err(e) => {
            failure = Some(e);
            CallbackProgression::Stop
        }
    })
    .map_err(transport::err(what))?;
    failure.map_or(Ok(()), Err)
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
        t.send(&self.truth)?;
        m.send(&self.measurement)?;
        Ok(())
    }

    fn poll(&mut self, subs: &[iceoryx2::port::subscriber::Subscriber<Ipc, CommandWire, ()>]) -> anyhow::Result<()> {
        for (r, sub) in subs.iter().enumerate() {
            while let Some(s) = sub.receive().map_err(transport::err("receive command"))? {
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
    let measurement = Outlet::<Measurement>::open(&node, &Topic::Measurement)?;
    let truth = Outlet::<Truth>::open(&node, &Topic::Truth)?;
    let record = Outlet::<Record>::open(&node, &Topic::Record)?;
    let progress = Inlet::<Progress>::open(&node, &Topic::Progress)?;
    let subs = robot_names(a.followers)
        .iter()
        .map(|n| command_subscriber(&node, n))
        .collect::<Result<Vec<_>, _>>()
        .context("opening the command services")?;
    let commands = transport::listener(&node, events::COMMANDS)?;
    let start = transport::listener(&node, events::START)?;
    // The real plant's watchdog timer (its realtime tick timer is not needed in lockstep).
    let timer = Timer::new()?;
    announce_ready(&node, Role::Plant)?;

    let ws = transport::waitset()?;
    {
        let g = ws.attach_notification(&start).map_err(transport::err("attach start"))?;
        let mut started = false;
        ws.wait_and_process(|id| {
            if id.has_event_from(&g) {
                started = true;
                return CallbackProgression::Stop;
            }
            CallbackProgression::Continue
        })
        .map_err(transport::err("wait for start"))?;
        if !started {
            return Ok(());
        }
    }

    let mut lp = PlantLoop {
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
    let g_cmd = ws.attach_notification(&commands).map_err(transport::err("attach commands"))?;
    let g_prog = ws.attach_notification(&progress.listener).map_err(transport::err("attach progress"))?;
    let g_timer = ws.attach_notification(&timer).map_err(transport::err("attach timer"))?;
    // The real plant's watchdog: iceoryx2 0.10 can lose a notification under load, so every
    // wake-up drains every input and a 20 ms timer wakes the plant if one was lost.
    timer.every(std::time::Duration::from_millis(20))?;
    // Loop-closure latency, measured as in `plant --latency-histogram`.
    let mut latency = a.latency_file.as_ref().map(|_| shared::latency::Latency::new());
    let mut published_ns = transport::now_ns();
    let mut latency_tick: Option<u64> = None;
    lp.publish(&measurement, &truth)?;
    let r = serve(&ws, "plant loop", |id| {
        if id.has_event_from(&g_timer) {
            timer.ack();
        }
        let _ = (&g_prog, &g_cmd);
        progress.drain_events()?;
        progress.for_each(|p| lp.recorded = Some(lp.recorded.map_or(p.tick, |r| r.max(p.tick))))?;
        commands.try_wait(|_| {}).map_err(transport::err("listen on commands"))?;
        if lp.done {
            return Ok(());
        }
        lp.poll(&subs)?;
        if let Some(h) = latency.as_mut() {
            if lp.have_all() && latency_tick != Some(lp.k) {
                h.record_ns(transport::now_ns() - published_ns);
                latency_tick = Some(lp.k);
            }
        }
        let recorder = record.subscribers() > 0;
        while !lp.done && lp.have_all() && (!recorder || lp.window_open()) {
            lp.finish(&record)?;
            if !lp.done {
                published_ns = transport::now_ns();
                lp.publish(&measurement, &truth)?;
            }
        }
        if let (true, Some(path)) = (lp.done, &a.latency_file) {
            if let Some(h) = latency.take() {
                h.write(path)?;
            }
        }
        Ok(())
    });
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

fn sensor(a: &RoleArgs) -> anyhow::Result<()> {
    let config = transport::config(&a.run_id)?;
    let node = transport::node(&config, "sensor")?;
    let truth = Inlet::<Truth>::open(&node, &Topic::Truth)?;
    let out = Outlet::<Scan>::open(&node, &Topic::Scan)?;
    announce_ready(&node, Role::Sensor)?;
    let ws = transport::waitset()?;
    let _g = ws.attach_notification(&truth.listener).map_err(transport::err("attach truth"))?;
    let mut t = Box::new(Truth::ZERO);
    let mut msg = Box::new(Scan::ZERO);
    let mut last: Option<u64> = None;
    let r = serve(&ws, "sensor loop", |_| {
        truth.drain_events()?;
        if truth.latest(&mut t)? && last != Some(t.tick) {
            last = Some(t.tick);
            msg.tick = t.tick;
            msg.robots = t.robots;
            out.send(&msg)?;
        }
        Ok(())
    });
    if last != Some(a.ticks - 1) {
        say(format!("[sensor] stopped before the end: last scan {last:?}"));
    }
    r
}

fn leader(a: &RoleArgs) -> anyhow::Result<()> {
    let config = transport::config(&a.run_id)?;
    let node = transport::node(&config, "leader")?;
    let measurement = Inlet::<Measurement>::open(&node, &Topic::Measurement)?;
    let scan = Inlet::<Scan>::open(&node, &Topic::Scan)?;
    let state_out = Outlet::<LeaderState>::open(&node, &Topic::Leader)?;
    // Opened like the real leader's; it sends only on IOAA/corrective ticks, the floor never.
    let _events_out = Outlet::<LeaderEvents>::open(&node, &Topic::LeaderEvents)?;
    let command = CommandOutlet::open(&node, 0, "leader")?;
    announce_ready(&node, Role::Robot(0))?;

    let ws = transport::waitset()?;
    let _gm = ws.attach_notification(&measurement.listener).map_err(transport::err("attach measurement"))?;
    let _gs = ws.attach_notification(&scan.listener).map_err(transport::err("attach scan"))?;
    let mut m = Box::new(Measurement::ZERO);
    let mut s = Box::new(Scan::ZERO);
    let (mut have_m, mut have_s) = (false, false);
    let mut state = Box::new(LeaderState::ZERO);
    let mut last: Option<u64> = None;
    let followers = a.followers as u32;
    let r = serve(&ws, "leader loop", |_| {
        measurement.drain_events()?;
        scan.drain_events()?;
        have_m |= measurement.latest(&mut m)?;
        have_s |= scan.latest(&mut s)?;
        if !(have_m && have_s && m.tick == s.tick && last.is_none_or(|l| m.tick > l)) {
            return Ok(());
        }
        let k = m.tick;
        last = Some(k);
        state.tick = k;
        state.followers = followers;
        state.z = m.z[0];
        state_out.send(&state)?;
        command.send(&CommandWire { tick: k, ..CommandWire::zero(0) })?;
        Ok(())
    });
    if last != Some(a.ticks - 1) {
        say(format!("[leader] stopped before the end: last tick {last:?}, measurement {}, scan {}", m.tick, s.tick));
    }
    r
}

fn follower(a: &RoleArgs) -> anyhow::Result<()> {
    anyhow::ensure!((1..=a.followers).contains(&a.index), "--index {}: followers are 1 to {}", a.index, a.followers);
    let name = format!("f{}", a.index);
    let config = transport::config(&a.run_id)?;
    let node = transport::node(&config, &name)?;
    let measurement = Inlet::<Measurement>::open(&node, &Topic::Measurement)?;
    let leader = Inlet::<LeaderState>::open(&node, &Topic::Leader)?;
    let command = CommandOutlet::open(&node, a.index, &name)?;
    announce_ready(&node, Role::Robot(a.index))?;

    let ws = transport::waitset()?;
    let _gm = ws.attach_notification(&measurement.listener).map_err(transport::err("attach measurement"))?;
    let _gl = ws.attach_notification(&leader.listener).map_err(transport::err("attach leader"))?;
    let mut m = Box::new(Measurement::ZERO);
    let mut l = Box::new(LeaderState::ZERO);
    let (mut have_m, mut have_l) = (false, false);
    let mut last: Option<u64> = None;
    let robot = a.index as u32;
    let r = serve(&ws, "follower loop", |_| {
        measurement.drain_events()?;
        leader.drain_events()?;
        have_m |= measurement.latest(&mut m)?;
        have_l |= leader.latest(&mut l)?;
        if !(have_m && have_l && m.tick == l.tick && last.is_none_or(|t| m.tick > t)) {
            return Ok(());
        }
        let k = m.tick;
        last = Some(k);
        command.send(&CommandWire { tick: k, ..CommandWire::zero(robot) })?;
        Ok(())
    });
    if last != Some(a.ticks - 1) {
        say(format!("[{name}] stopped before the end: last tick {last:?}, measurement {}, leader {}", m.tick, l.tick));
    }
    r
}
