//! The `follower` process (one per follower): an EKF-style observer of the leader and of itself
//! (eqs. 3-7) and LQR gain control (eqs. 11-16) to its slot in the formation.

use clap::Parser;
use formation_core::controllers::FollowerController;
use formation_core::model::Pose;
use formation_core::scenario::{SafetyMode, ScenarioError, TimingMode};
use formation_core::sensor::{HeldScan, SCAN_HOLD_TICKS, SCAN_LATE_WARN};
use formation_core::watch::LeaderWatch;
use formation_ipc::harness::{self, Latest, Step};
use formation_ipc::messages::{CommandWire, LeaderState, Measurement, Scan};
use formation_ipc::process::{RunArgs, main_with};
use formation_ipc::transport::{self, CommandOutlet, Role, Topic, announce_ready};
use std::process::ExitCode;
use std::time::Duration;

/// One follower of a formation run.
///
/// Each tick, once it has its measurement and the leader's state for that tick, it runs the same
/// `FollowerController` as `formation sim` and publishes its command for the plant.
///
/// `formation run` starts one per slot. To replace follower 1 with your own build, start it by
/// hand: `follower --run-id ID --scenario runs/ID/scenario.toml --slot 1` (only one process can
/// publish a robot's command: a second one is refused).
#[derive(Debug, Parser)]
#[command(name = "follower", version, about, long_about)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// Which follower: 1 for f1, 2 for f2, … (the scenario's `[[followers]]` in order).
    #[arg(long, value_name = "N")]
    slot: usize,
    /// Joining a run already under way (a restart): start the observers from the first
    /// measurements instead of the scenario's initial estimates.
    #[arg(long)]
    resume: bool,
    /// Fault injection: take this much longer for every tick (a slow controller).
    #[arg(long, value_name = "MS", default_value_t = 0.0)]
    delay_ms: f64,
    /// Fault injection: from this run time (s), publish non-finite commands for 0.5 s (a lying
    /// controller; the plant rejects them and holds the last good command).
    #[arg(long, value_name = "S")]
    lie_at: Option<f64>,
}

/// Lockstep: how often a follower whose leader's state is late looks at the measurements.
const LOCKSTEP_POLL: Duration = Duration::from_millis(20);
/// How soon to look again when the leader's state came before this tick's measurement (or
/// scan): a bridge forwards the topics in the order they arrive.
const RETRY: Duration = Duration::from_millis(1);

fn main() -> ExitCode {
    let args = Args::parse();
    main_with("follower", || run(&args))
}

/// The follower's work at a wake-up: its tick once the measurement and the leader's state of a
/// new tick are here (and, in `filter` mode, its scan), or a safe stop when the leader is lost.
struct Follower {
    slot: usize,
    name: String,
    measurement: Latest<Measurement>,
    leader: Latest<LeaderState>,
    /// The safety layer needs this robot's obstacle scan; in paper mode it is not read.
    scan: Option<Latest<Scan>>,
    command: CommandOutlet,
    ctrl: FollowerController,
    realtime: bool,
    /// How long to sleep at most: after a tick, while the leader is late, while braking.
    silence: Duration,
    late_poll: Duration,
    brake_poll: Duration,
    limits: formation_core::scenario::Limits,
    delay: Duration,
    lie_at: Option<f64>,
    held: HeldScan,
    readings: Vec<formation_core::sensor::ObstacleReading>,
    others: Vec<nalgebra::Vector2<f64>>,
    resume: bool,
    watch: LeaderWatch,
    last: Option<u64>,
    /// For the run time of a tick.
    scenario: formation_core::scenario::Scenario,
}

impl Step for Follower {
    fn on_wake(&mut self, now: i64) -> anyhow::Result<i64> {
        let after = self.wake(now)?;
        Ok(now + after.as_nanos() as i64)
    }
}

impl Follower {
    /// One wake-up; returns how long to sleep at most before looking again.
    fn wake(&mut self, now: i64) -> anyhow::Result<Duration> {
        self.measurement.refresh()?;
        self.leader.refresh()?;
        if let Some(s) = self.scan.as_mut() {
            s.refresh()?;
        }
        let (l, last) = (self.leader.get(), self.last);
        let Some(m) = self.measurement.get().filter(|m| last.is_none_or(|t| m.tick > t)) else {
            // Nothing new. A leader state ahead of the measurement (a bridge delivered it
            // first): look again shortly.
            let m = self.measurement.get();
            let ahead = l.is_some_and(|l| m.is_none_or(|m| l.tick > m.tick));
            return Ok(if ahead { RETRY } else { self.silence });
        };
        let k = m.tick;
        let l = l.filter(|l| l.tick == k);
        let leader_tick = self.leader.get().map(|l| l.tick);
        let z = Pose::from(m.z[self.slot]);
        if let Some(scan) = &self.scan {
            if let Some(sc) = scan.get().filter(|s| s.tick == k) {
                sc.get(self.slot, &mut self.readings);
                self.held.keep(k, &z, &self.readings);
            } else {
                // Realtime, the sensor down: once the leader has gone on without its scan (or
                // is lost), carry the last one, for SCAN_HOLD_TICKS at most (the leader's rule;
                // past it the plant brakes this robot).
                let go_on = self.realtime && (self.watch.is_lost() || l.is_some());
                if !(go_on && self.held.carry(k, &z, SCAN_HOLD_TICKS, &mut self.readings)) {
                    return Ok(if l.is_some() { RETRY } else { self.late_poll });
                }
                if self.held.tick().is_some_and(|j| k - j == SCAN_LATE_WARN) {
                    tracing::warn!(
                        "{}: no obstacle scan for {SCAN_LATE_WARN} ticks at tick {k}; carrying the last",
                        self.name
                    );
                }
            }
        }
        self.others.clear();
        let slot = self.slot;
        self.others.extend(
            m.z[..m.robots as usize]
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != slot)
                .map(|(_, p)| nalgebra::Vector2::new(p[0], p[1])),
        );
        // Ticks were missed (the process was stopped, or far too slow): the observers start
        // again from this tick's measurements, whichever way the tick goes on.
        let skipped = last.is_some_and(|t| k > t + 1);
        let applied = |r: usize| formation_core::model::Command::new(m.applied[r][0], m.applied[r][1]);
        self.ctrl.set_applied(applied(slot), applied(0));
        if let Some(l) = l {
            // The leader's state of this tick is here: normal control.
            if self.watch.heard() {
                tracing::info!("{}: the leader is back at tick {k}", self.name);
                self.ctrl.resume_leader(&Pose::from(l.z));
            }
            // A restarted follower, or one that missed ticks (stopped, or far too slow): its
            // observers start again from this tick's measurements.
            if self.resume {
                self.ctrl.resume(&z, &Pose::from(l.z));
                self.resume = false;
            } else if skipped {
                let missed = last.map_or(0, |t| k - t - 1);
                self.ctrl.catch_up(&z, &Pose::from(l.z), missed, m.lost[slot] != 0);
            }
            self.last = Some(k);
            let out = self.ctrl.step(&z, &l.view(slot - 1), &self.readings, &self.others);
            std::thread::sleep(self.delay);
            let mut wire = CommandWire::from_follower(k, slot as u32, &out);
            let t = self.scenario.time(k);
            if self.lie_at.is_some_and(|at| t >= at && t < at + 0.5) {
                wire.u = [f64::NAN, f64::INFINITY];
            }
            self.command.send(&wire)?;
            return Ok(self.silence);
        }
        // No leader state for this tick (yet): is the leader lost?
        if self.watch.missing(k, leader_tick, self.realtime, now) {
            tracing::warn!("{}: the leader is lost at tick {k}; coming to a safe stop", self.name);
        }
        if self.watch.is_lost() && !self.resume {
            if skipped {
                self.ctrl.resume_own(&z);
            }
            self.last = Some(k);
            let out = self.ctrl.brake(&z, self.limits.a_max, self.limits.alpha_max, &self.readings, &self.others);
            self.command.send(&CommandWire::from_follower(k, slot as u32, &out))?;
            return Ok(self.brake_poll);
        }
        Ok(self.late_poll)
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    let scenario = args.run.scenario()?;
    let n = scenario.followers.len();
    if args.slot == 0 || args.slot > n {
        return Err(ScenarioError {
            origin: args.run.scenario.clone(),
            detail: format!("--slot {}: the scenario has followers 1 to {n}", args.slot),
        }
        .into());
    }
    let name = formation_core::scenario::robot_name(args.slot);
    let config = transport::config(&args.run.run_id)?;
    let node = transport::node(&config, &name)?;
    // One wake-up a tick, on the leader's state: the leader's state of tick k is published after
    // the leader read the measurement and the scan of tick k, so both are in this process's
    // queues when it comes (on one host; from a bridge they may come after it: see `RETRY`).
    let measurement = Latest::open(&node, &Topic::Measurement, Measurement::ZERO)?;
    let (leader, wakes) = harness::trigger(&node, &Topic::Leader, LeaderState::ZERO)?;
    let scan = match scenario.safety.mode {
        SafetyMode::Filter => Some(Latest::open(&node, &Topic::Scan, Scan::ZERO)?),
        SafetyMode::Paper => None,
    };
    let command = CommandOutlet::open(&node, args.slot, &name)?;
    announce_ready(&node, Role::Robot(args.slot))?;

    let realtime = scenario.timing.mode == TimingMode::Realtime;
    let period = Duration::from_secs_f64(scenario.period);
    // Realtime: the timer fires 3 periods after a tick if no leader state comes; it paces the
    // wait while the leader is late, and the brake while it is lost.
    let (silence, late_poll, brake_poll) = if realtime {
        (period * 3, period, period / 4)
    } else {
        (LOCKSTEP_POLL, LOCKSTEP_POLL, Duration::from_millis(2))
    };
    let mut follower = Follower {
        slot: args.slot,
        name,
        measurement,
        leader,
        scan,
        command,
        ctrl: FollowerController::new(&scenario, args.slot - 1),
        realtime,
        silence,
        late_poll,
        brake_poll,
        limits: scenario.limits,
        delay: Duration::from_secs_f64(args.delay_ms.max(0.0) / 1e3),
        lie_at: args.lie_at,
        held: HeldScan::default(),
        readings: Vec::new(),
        others: Vec::with_capacity(n),
        resume: args.resume,
        watch: LeaderWatch::default(),
        last: None,
        scenario,
    };
    harness::run("follower loop", &wakes, transport::now_ns() + silence.as_nanos() as i64, &mut follower)
}
