//! The leader's work at a wake-up, on the input harness: its inputs, the scan of its tick (or,
//! realtime, a carried one), the robots the plant has lost, the controller's tick and what it
//! publishes.

use formation_core::controllers::{LeaderController, LeaderOutput};
use formation_core::model::{Command, Pose};
use formation_core::scenario::{Scenario, TimingMode};
use formation_core::sensor::{HeldScan, ObstacleReading, SCAN_HOLD_TICKS, SCAN_LATE_WARN, ScanClock};
use formation_ipc::harness::{Latest, Step};
use formation_ipc::messages::{CommandWire, LeaderEvents, LeaderState, Measurement, Scan};
use formation_ipc::ports::LeaderPorts;
use formation_ipc::transport::{CommandOutlet, Outlet};
use nalgebra::Vector2;
use std::path::Path;

/// Realtime: how long after its tick's measurement the scan may come before the leader goes on
/// with the last one (a scan comes within ~0.1 ms of the measurement when the sensor is up).
const SCAN_WAIT_NS: i64 = 2_000_000;
/// How soon to look again when the scan came before its tick's measurement (a bridge forwards
/// the topics in the order they arrive), and the least wait of the timer.
const RETRY_NS: i64 = 1_000_000;
/// Lockstep, or before the first scan: how often the leader looks at its inputs unprompted.
pub const GUARD_NS: i64 = 50_000_000;

/// The leader's outlets and the messages it fills for them.
struct Outlets {
    state_out: Outlet<LeaderState>,
    events_out: Outlet<LeaderEvents>,
    command: CommandOutlet,
    state: Box<LeaderState>,
    ev: Box<LeaderEvents>,
}

/// The leader's work at a wake-up: its tick once the measurement and the scan (or, realtime,
/// a carried scan) of a new tick are here.
pub struct Leader {
    measurement: Latest<Measurement>,
    scan: Latest<Scan>,
    out: Outlets,
    ctrl: LeaderController,
    realtime: bool,
    period_ns: i64,
    /// Per robot (the leader's own row unused): the plant has lost it.
    lost: Vec<bool>,
    /// The last tick done.
    last: Option<u64>,
    held: HeldScan,
    clock: ScanClock,
    /// Realtime: going on with a carried scan.
    holding: bool,
    readings: Vec<ObstacleReading>,
    others: Vec<Vector2<f64>>,
}

impl Step for Leader {
    fn on_wake(&mut self, now: i64) -> anyhow::Result<i64> {
        self.refresh()?;
        let last = self.last;
        // A copy of the measurement: the steps below take `&mut self`.
        let Some(&m) = self.measurement.get().filter(|m| last.is_none_or(|l| m.tick > l)) else {
            return Ok(self.idle(now));
        };
        let k = m.tick;
        let z = Pose::from(m.z[0]);
        if let Some(wake) = self.scan_for(k, &z, now) {
            return Ok(wake);
        }
        self.last = Some(k);
        self.note_lost(&m, k);
        self.others.clear();
        self.others.extend(m.z[1..m.robots as usize].iter().map(|p| Vector2::new(p[0], p[1])));
        self.ctrl.set_applied(Command::new(m.applied[0][0], m.applied[0][1]));
        self.ctrl.set_braked(m.lost[0] != 0);
        self.ctrl.set_tracked(m.tracked[1..m.robots as usize].iter().map(|p| Vector2::new(p[0], p[1])));
        let out = self.ctrl.step(k, &z, &self.readings, &self.others);
        self.out.publish(k, out)?;
        Ok(self.look_at(k + 1, now))
    }
}

impl Leader {
    /// The leader of `scenario` on `ports`. `resume_from`: a restarted leader, the flight log
    /// whose ticks it replays to take up its predecessor's state (see `--resume-from`).
    pub fn new(ports: LeaderPorts, scenario: &Scenario, resume_from: Option<&Path>) -> anyhow::Result<Self> {
        let mut ctrl = LeaderController::new(scenario);
        let mut lost = vec![false; scenario.followers.len() + 1];
        let mut last: Option<u64> = None;
        if let Some(log) = resume_from {
            last = formation_log::replay::leader(&mut ctrl, scenario, log, &mut lost)?;
            tracing::info!("leader: resuming after tick {last:?} from {}", log.display());
        }
        // Realtime: a scan not in SCAN_WAIT after it is due (the tick of the last fresh scan's
        // arrival on, one period a tick) is not coming (the sensor is down or restarting); the
        // leader goes on with its last scan carried to its new pose, for SCAN_HOLD_TICKS at most,
        // then stops commanding (the plant brakes it). Lockstep waits for the scan, as the plant
        // waits for the command.
        let period_ns = (scenario.period * 1e9).round() as i64;
        let LeaderPorts { measurement, scan, state_out, events_out, command } = ports;
        let (state, ev) = (Box::new(LeaderState::ZERO), Box::new(LeaderEvents::ZERO));
        Ok(Self {
            measurement,
            scan,
            out: Outlets { state_out, events_out, command, state, ev },
            ctrl,
            realtime: scenario.timing.mode == TimingMode::Realtime,
            period_ns,
            lost,
            last,
            held: HeldScan::default(),
            clock: ScanClock::new(period_ns),
            holding: false,
            readings: Vec::new(),
            others: Vec::with_capacity(scenario.followers.len()),
        })
    }

    /// Takes what came on the inputs since the last look.
    fn refresh(&mut self) -> anyhow::Result<()> {
        self.measurement.refresh()?;
        self.scan.refresh()?;
        Ok(())
    }

    /// No new measurement: when to look again.
    fn idle(&self, now: i64) -> i64 {
        // Nothing new. A scan ahead of the measurement (a bridge delivered it first):
        // look again shortly.
        let m = self.measurement.get();
        let ahead = self.scan.get().is_some_and(|s| m.is_none_or(|m| s.tick > m.tick));
        let k = self.last.map_or(0, |l| l + 1);
        if ahead { now + RETRY_NS } else { self.look_at(k, now).max(now + self.period_ns / 2) }
    }

    /// The obstacle readings of tick k (the leader measured at `z`) into `readings`: the scan of
    /// tick k, or realtime, once it is late, the last one carried. `Some`: no scan to go on
    /// with; look again then.
    fn scan_for(&mut self, k: u64, z: &Pose, now: i64) -> Option<i64> {
        if let Some(s) = self.scan.get().filter(|s| s.tick == k) {
            let gap = self.held.tick().map_or(0, |j| k.saturating_sub(j));
            if std::mem::take(&mut self.holding) && gap > SCAN_LATE_WARN {
                tracing::info!("leader: the obstacle scan is back at tick {k}");
            }
            self.clock.fresh(k, now);
            s.get(0, &mut self.readings);
            self.held.keep(k, z, &self.readings);
            return None;
        }
        let late = self.realtime && self.clock.late(k, now, SCAN_WAIT_NS);
        if !(late && self.held.carry(k, z, SCAN_HOLD_TICKS, &mut self.readings)) {
            if late && self.holding {
                tracing::warn!("leader: no obstacle scan since tick {:?}; stopping", self.held.tick());
                self.holding = false;
            }
            return Some(if late { now + GUARD_NS.min(self.period_ns) } else { self.look_at(k, now) });
        }
        self.holding = true;
        if self.held.tick().is_some_and(|j| k - j == SCAN_LATE_WARN) {
            tracing::warn!("leader: no obstacle scan for {SCAN_LATE_WARN} ticks at tick {k}; carrying the last");
        }
        None
    }

    /// The plant says which robots it has lost: say so once per change.
    fn note_lost(&mut self, m: &Measurement, k: u64) {
        for (r, (was, now)) in self.lost.iter_mut().zip(&m.lost[..m.robots as usize]).enumerate().skip(1) {
            if *was != (*now != 0) {
                *was = *now != 0;
                self.ctrl.set_lost(r - 1, *was);
                let state = if *was { "lost (the plant is braking it)" } else { "back" };
                tracing::warn!("leader: f{r} is {state} at tick {k}");
            }
        }
    }

    /// When to look again for the scan of tick k, at the latest.
    fn look_at(&self, k: u64, now: i64) -> i64 {
        match self.clock.look_at(k, now, SCAN_WAIT_NS, RETRY_NS) {
            Some(t) if self.realtime => t,
            _ => now + GUARD_NS,
        }
    }
}

impl Outlets {
    /// Publishes tick k's output: the leader state, the leader's command, and its IOAA events and
    /// corrective control if it has any.
    fn publish(&mut self, k: u64, out: &LeaderOutput) -> anyhow::Result<()> {
        self.state.fill(&out.msg, [out.reference.x, out.reference.y], out.gain_fallback);
        self.state_out.send(&self.state)?;
        let e = &out.msg.estimate;
        self.command.send(&CommandWire {
            tick: k,
            robot: 0,
            gain_fallback: u32::from(out.gain_fallback),
            u: [out.msg.u.x, out.msg.u.y],
            estimate: [e.x, e.y, e.z],
            desired: [out.reference.x, out.reference.y],
            l: 0.0,
            phi: 0.0,
        })?;
        if !out.events.is_empty() || out.correction.is_some() {
            let ev = &mut self.ev;
            ev.tick = k;
            ev.set_events(&out.events);
            ev.lambdas = 0;
            if let Some(c) = &out.correction {
                ev.du = [c.du.x, c.du.y];
                ev.lambdas = c.lambda.len().min(3) as u32;
                for (w, l) in ev.lambda.iter_mut().zip(&c.lambda) {
                    *w = *l;
                }
            }
            self.events_out.send(ev)?;
        }
        Ok(())
    }
}
