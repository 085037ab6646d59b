//! The follower's work at a wake-up, on the input harness: its inputs, the scan of its tick,
//! its neighbours, the normal tick and the brake for a lost leader.

use formation_core::controllers::{FollowerController, LeaderView};
use formation_core::model::{Command, Pose};
use formation_core::scenario::{Limits, Scenario, TimingMode};
use formation_core::sensor::{HeldScan, ObstacleReading, SCAN_HOLD_TICKS, SCAN_LATE_WARN};
use formation_core::watch::{FollowerTick, LeaderLoss, Restart};
use formation_ipc::harness::Step;
use formation_ipc::messages::{CommandWire, Measurement};
use formation_ipc::ports::FollowerPorts;
use nalgebra::Vector2;
use std::time::Duration;

/// Lockstep: how often a follower whose leader's state is late looks at the measurements.
const LOCKSTEP_POLL: Duration = Duration::from_millis(20);
/// How soon to look again when the leader's state came before this tick's measurement (or
/// scan): a bridge forwards the topics in the order they arrive.
const RETRY: Duration = Duration::from_millis(1);

/// Fault injection: a slow controller, a lying one.
pub struct Faults {
    /// Take this much longer for every tick.
    pub delay: Duration,
    /// From this run time (s), publish non-finite commands for 0.5 s.
    pub lie_at: Option<f64>,
}

/// The follower's work at a wake-up: its tick once the measurement and the leader's state of a
/// new tick are here (and, in `filter` mode, its scan), or a safe stop when the leader is lost.
pub struct Follower {
    slot: usize,
    name: String,
    ports: FollowerPorts,
    ctrl: FollowerController,
    realtime: bool,
    /// How long to sleep at most: after a tick, while the leader is late, while braking.
    silence: Duration,
    late_poll: Duration,
    brake_poll: Duration,
    limits: Limits,
    faults: Faults,
    held: HeldScan,
    readings: Vec<ObstacleReading>,
    others: Vec<Vector2<f64>>,
    loss: LeaderLoss,
    last: Option<u64>,
    /// For the run time of a tick.
    scenario: Scenario,
}

/// What a tick takes from its measurement besides its tick number.
struct Tick {
    k: u64,
    /// This robot's measurement.
    z: Pose,
    /// The plant is braking this robot.
    braked: bool,
}

impl Step for Follower {
    fn on_wake(&mut self, now: i64) -> anyhow::Result<i64> {
        let after = self.wake(now)?;
        Ok(now + after.as_nanos() as i64)
    }
}

impl Follower {
    /// Follower `slot` (1-based) of `scenario`, named `name`; `resume`: joining a run already
    /// under way (a restart).
    pub fn new(
        slot: usize,
        name: String,
        ports: FollowerPorts,
        scenario: Scenario,
        resume: bool,
        faults: Faults,
    ) -> Self {
        let realtime = scenario.timing.mode == TimingMode::Realtime;
        let period = Duration::from_secs_f64(scenario.period);
        // Realtime: the timer fires 3 periods after a tick if no leader state comes; it paces the
        // wait while the leader is late, and the brake while it is lost.
        let (silence, late_poll, brake_poll) = if realtime {
            (period * 3, period, period / 4)
        } else {
            (LOCKSTEP_POLL, LOCKSTEP_POLL, Duration::from_millis(2))
        };
        Self {
            slot,
            name,
            ports,
            ctrl: FollowerController::new(&scenario, slot - 1),
            realtime,
            silence,
            late_poll,
            brake_poll,
            limits: scenario.limits,
            faults,
            held: HeldScan::default(),
            readings: Vec::new(),
            others: Vec::with_capacity(scenario.followers.len()),
            loss: LeaderLoss::new(realtime, resume),
            last: None,
            scenario,
        }
    }

    /// How long to sleep at most before the first look.
    pub fn silence(&self) -> Duration {
        self.silence
    }

    /// One wake-up; returns how long to sleep at most before looking again.
    fn wake(&mut self, now: i64) -> anyhow::Result<Duration> {
        self.refresh()?;
        let (l, last) = (self.ports.leader.get(), self.last);
        let Some(m) = self.ports.measurement.get().filter(|m| last.is_none_or(|t| m.tick > t)) else {
            // Nothing new. A leader state ahead of the measurement (a bridge delivered it
            // first): look again shortly.
            let m = self.ports.measurement.get();
            let ahead = l.is_some_and(|l| m.is_none_or(|m| l.tick > m.tick));
            return Ok(if ahead { RETRY } else { self.silence });
        };
        let t = Tick { k: m.tick, z: Pose::from(m.z[self.slot]), braked: m.lost[self.slot] != 0 };
        let leader = l.filter(|l| l.tick == t.k).map(|l| l.view(self.slot - 1));
        let leader_tick = l.map(|l| l.tick);
        let applied = |r: usize| Command::new(m.applied[r][0], m.applied[r][1]);
        let (own_u, leader_u) = (applied(self.slot), applied(0));
        neighbours(m, self.slot, &mut self.others);
        self.ctrl.set_others_tracked(others_tracked(m, self.slot));
        if let Some(wait) = self.scan_for(&t, leader.is_some()) {
            return Ok(wait);
        }
        // Ticks were missed (the process was stopped, or far too slow): the observers start
        // again from this tick's measurements, whichever way the tick goes on.
        let missed = last.map_or(0, |j| t.k - j - 1);
        self.ctrl.set_applied(own_u, leader_u);
        let (k, decision) = (t.k, self.loss.decide(t.k, leader, leader_tick, now, missed));
        if decision.lost_now() {
            tracing::warn!("{}: the leader is lost at tick {k}; coming to a safe stop", self.name);
        }
        match decision {
            FollowerTick::Control { leader, back, restart } => self.control(&t, &leader, back, restart),
            FollowerTick::Brake { restart_own, .. } => self.brake(&t, restart_own),
            FollowerTick::Wait { .. } => Ok(self.late_poll),
        }
    }

    /// Takes what came on the inputs since the last look.
    fn refresh(&mut self) -> anyhow::Result<()> {
        self.ports.measurement.refresh()?;
        self.ports.leader.refresh()?;
        if let Some(s) = self.ports.scan.as_mut() {
            s.refresh()?;
        }
        Ok(())
    }

    /// In `filter` mode, this robot's obstacle readings for tick k into `readings`: the scan of
    /// tick k, or realtime a carried one. `Some`: no scan to go on with; look again after it.
    fn scan_for(&mut self, t: &Tick, leader_here: bool) -> Option<Duration> {
        let (k, scan) = (t.k, self.ports.scan.as_ref()?);
        if let Some(sc) = scan.get().filter(|s| s.tick == k) {
            sc.get(self.slot, &mut self.readings);
            self.held.keep(k, &t.z, &self.readings);
            return None;
        }
        // Realtime, the sensor down: once the leader has gone on without its scan (or
        // is lost), carry the last one, for SCAN_HOLD_TICKS at most (the leader's rule;
        // past it the plant brakes this robot).
        let go_on = self.realtime && (self.loss.is_lost() || leader_here);
        if !(go_on && self.held.carry(k, &t.z, SCAN_HOLD_TICKS, &mut self.readings)) {
            return Some(if leader_here { RETRY } else { self.late_poll });
        }
        if self.held.tick().is_some_and(|j| k - j == SCAN_LATE_WARN) {
            tracing::warn!("{}: no obstacle scan for {SCAN_LATE_WARN} ticks at tick {k}; carrying the last", self.name);
        }
        None
    }

    /// The normal tick: the leader's state of this tick is here.
    fn control(&mut self, t: &Tick, leader: &LeaderView, back: bool, restart: Restart) -> anyhow::Result<Duration> {
        let (k, z) = (t.k, &t.z);
        if back {
            tracing::info!("{}: the leader is back at tick {k}", self.name);
            self.ctrl.resume_leader(&leader.z);
        }
        // A restarted follower, or one that missed ticks (stopped, or far too slow): its
        // observers start again from this tick's measurements.
        match restart {
            Restart::Resume => self.ctrl.resume(z, &leader.z),
            Restart::CatchUp { missed } => self.ctrl.catch_up(z, &leader.z, missed, t.braked),
            Restart::None => {}
        }
        self.last = Some(k);
        let out = self.ctrl.step(z, leader, &self.readings, &self.others);
        std::thread::sleep(self.faults.delay);
        let mut wire = CommandWire::from_follower(k, self.slot as u32, &out);
        let time = self.scenario.time(k);
        if self.faults.lie_at.is_some_and(|at| time >= at && time < at + 0.5) {
            wire.u = [f64::NAN, f64::INFINITY];
        }
        self.ports.command.send(&wire)?;
        Ok(self.silence)
    }

    /// The leader is lost: a safe stop on this robot's own.
    fn brake(&mut self, t: &Tick, restart_own: bool) -> anyhow::Result<Duration> {
        if restart_own {
            self.ctrl.resume_own(&t.z);
        }
        self.last = Some(t.k);
        let out = self.ctrl.brake(&t.z, self.limits.a_max, self.limits.alpha_max, &self.readings, &self.others);
        self.ports.command.send(&CommandWire::from_follower(t.k, self.slot as u32, &out))?;
        Ok(self.brake_poll)
    }
}

/// The points the other robots tracked and whether the plant brakes them, in the order of
/// [`neighbours`] (for making way for the follower the formation waits for).
fn others_tracked(m: &Measurement, slot: usize) -> impl Iterator<Item = (Vector2<f64>, bool)> + '_ {
    let rows = m.tracked[..m.robots as usize].iter().zip(&m.lost).enumerate();
    rows.filter(move |(j, _)| *j != slot).map(|(_, (p, lost))| (Vector2::new(p[0], p[1]), *lost != 0))
}

/// The other robots' measured positions, for the safety layer.
fn neighbours(m: &Measurement, slot: usize, others: &mut Vec<Vector2<f64>>) {
    others.clear();
    others.extend(
        m.z[..m.robots as usize].iter().enumerate().filter(|(j, _)| *j != slot).map(|(_, p)| Vector2::new(p[0], p[1])),
    );
}
