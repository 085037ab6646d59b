//! The `leader` process: tracks the reference trajectory with gain control (and corrective
//! control when the trajectory constraint changes), runs IOAA on the sensor's obstacle-relative
//! states, and publishes its state and the formation shape to the followers.

use clap::Parser;
use formation_core::controllers::LeaderController;
use formation_core::model::Pose;
use formation_core::scenario::TimingMode;
use formation_core::sensor::{HeldScan, SCAN_HOLD_TICKS, SCAN_LATE_WARN, ScanClock};
use formation_ipc::harness::{self, Latest, Step};
use formation_ipc::messages::{CommandWire, LeaderEvents, LeaderState, Measurement, Scan};
use formation_ipc::process::{RunArgs, main_with};
use formation_ipc::transport::{self, CommandOutlet, Outlet, Role, Topic, announce_ready};
use std::process::ExitCode;

/// The leader of a formation run.
///
/// Each tick, once it has its measurement and its obstacle scan for that tick, it runs the same
/// `LeaderController` as `formation sim` and publishes the leader state (estimate, u_l,k,
/// u_l,k+1, each follower's slot, IOAA mode) and its own command.
///
/// `formation run` starts it. To run your own leader instead, start the run and replace this
/// process: `leader --run-id ID --scenario runs/ID/scenario.toml` (only one process can publish
/// the leader's command).
#[derive(Debug, Parser)]
#[command(name = "leader", version, about, long_about)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// A restarted leader: replay this flight log's ticks through the controller (measurement
    /// = the logged true pose, the scan from it, the logged applied commands) to take up its
    /// predecessor's reference progress, corrective-control switch, IOAA state (latched
    /// obstacles, shape filters, detour) and observer, then go on with the next live tick.
    #[arg(long, value_name = "LOG")]
    resume_from: Option<std::path::PathBuf>,
}

/// Realtime: how long after its tick's measurement the scan may come before the leader goes on
/// with the last one (a scan comes within ~0.1 ms of the measurement when the sensor is up).
const SCAN_WAIT_NS: i64 = 2_000_000;
/// How soon to look again when the scan came before its tick's measurement (a bridge forwards
/// the topics in the order they arrive), and the least wait of the timer.
const RETRY_NS: i64 = 1_000_000;
/// Lockstep, or before the first scan: how often the leader looks at its inputs unprompted.
const GUARD_NS: i64 = 50_000_000;

fn main() -> ExitCode {
    let args = Args::parse();
    main_with("leader", || run(&args))
}

/// The leader's work at a wake-up: its tick once the measurement and the scan (or, realtime,
/// a carried scan) of a new tick are here.
struct Leader {
    measurement: Latest<Measurement>,
    scan: Latest<Scan>,
    state_out: Outlet<LeaderState>,
    events_out: Outlet<LeaderEvents>,
    command: CommandOutlet,
    ctrl: LeaderController,
    realtime: bool,
    period_ns: i64,
    lost: Vec<bool>,
    last: Option<u64>,
    held: HeldScan,
    clock: ScanClock,
    holding: bool,
    state: Box<LeaderState>,
    ev: Box<LeaderEvents>,
    readings: Vec<formation_core::sensor::ObstacleReading>,
    others: Vec<nalgebra::Vector2<f64>>,
}

impl Leader {
    /// When to look again for the scan of tick k, at the latest.
    fn look_at(&self, k: u64, now: i64) -> i64 {
        match self.clock.look_at(k, now, SCAN_WAIT_NS, RETRY_NS) {
            Some(t) if self.realtime => t,
            _ => now + GUARD_NS,
        }
    }
}

impl Step for Leader {
    fn on_wake(&mut self, now: i64) -> anyhow::Result<i64> {
        self.measurement.refresh()?;
        self.scan.refresh()?;
        let last = self.last;
        let Some(m) = self.measurement.get().filter(|m| last.is_none_or(|l| m.tick > l)) else {
            // Nothing new. A scan ahead of the measurement (a bridge delivered it first):
            // look again shortly.
            let m = self.measurement.get();
            let ahead = self.scan.get().is_some_and(|s| m.is_none_or(|m| s.tick > m.tick));
            let k = last.map_or(0, |l| l + 1);
            return Ok(if ahead { now + RETRY_NS } else { self.look_at(k, now).max(now + self.period_ns / 2) });
        };
        let k = m.tick;
        let z = Pose::from(m.z[0]);
        if let Some(s) = self.scan.get().filter(|s| s.tick == k) {
            let gap = self.held.tick().map_or(0, |j| k.saturating_sub(j));
            if std::mem::take(&mut self.holding) && gap > SCAN_LATE_WARN {
                tracing::info!("leader: the obstacle scan is back at tick {k}");
            }
            self.clock.fresh(k, now);
            s.get(0, &mut self.readings);
            self.held.keep(k, &z, &self.readings);
        } else {
            let late = self.realtime && self.clock.late(k, now, SCAN_WAIT_NS);
            if !(late && self.held.carry(k, &z, SCAN_HOLD_TICKS, &mut self.readings)) {
                if late && self.holding {
                    tracing::warn!("leader: no obstacle scan since tick {:?}; stopping", self.held.tick());
                    self.holding = false;
                }
                return Ok(if late { now + GUARD_NS.min(self.period_ns) } else { self.look_at(k, now) });
            }
            self.holding = true;
            if self.held.tick().is_some_and(|j| k - j == SCAN_LATE_WARN) {
                tracing::warn!("leader: no obstacle scan for {SCAN_LATE_WARN} ticks at tick {k}; carrying the last");
            }
        }
        self.last = Some(k);
        // The plant says which robots it has lost: say so once per change.
        for (r, (was, now)) in self.lost.iter_mut().zip(&m.lost[..m.robots as usize]).enumerate().skip(1) {
            if *was != (*now != 0) {
                *was = *now != 0;
                self.ctrl.set_lost(r - 1, *was);
                let state = if *was { "lost (the plant is braking it)" } else { "back" };
                tracing::warn!("leader: f{r} is {state} at tick {k}");
            }
        }
        self.others.clear();
        self.others.extend(m.z[1..m.robots as usize].iter().map(|p| nalgebra::Vector2::new(p[0], p[1])));
        self.ctrl.set_applied(formation_core::model::Command::new(m.applied[0][0], m.applied[0][1]));
        self.ctrl.set_braked(m.lost[0] != 0);
        let out = self.ctrl.step(k, &z, &self.readings, &self.others);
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
        Ok(self.look_at(k + 1, now))
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    let scenario = args.run.scenario()?;
    let config = transport::config(&args.run.run_id)?;
    let node = transport::node(&config, "leader")?;
    // One wake-up a tick, on the scan: the plant publishes the measurement of tick k before the
    // truth the sensor scans, so the scan of tick k finds the measurement already here (on one
    // host; from a bridge it may come later: see `RETRY_NS`). The measurement is read only.
    let measurement = Latest::open(&node, &Topic::Measurement, Measurement::ZERO)?;
    let (scan, wakes) = harness::trigger(&node, &Topic::Scan, Scan::ZERO)?;
    let state_out = Outlet::<LeaderState>::open(&node, &Topic::Leader)?;
    let events_out = Outlet::<LeaderEvents>::open(&node, &Topic::LeaderEvents)?;
    let command = CommandOutlet::open(&node, 0, "leader")?;
    announce_ready(&node, Role::Robot(0))?;

    let mut ctrl = LeaderController::new(&scenario);
    let mut lost = vec![false; scenario.followers.len() + 1];
    let mut last: Option<u64> = None;
    if let Some(log) = &args.resume_from {
        last = formation_log::replay::leader(&mut ctrl, &scenario, log, &mut lost)?;
        tracing::info!("leader: resuming after tick {last:?} from {}", log.display());
    }
    // Realtime: a scan not in SCAN_WAIT after it is due (the tick of the last fresh scan's
    // arrival on, one period a tick) is not coming (the sensor is down or restarting); the
    // leader goes on with its last scan carried to its new pose, for SCAN_HOLD_TICKS at most,
    // then stops commanding (the plant brakes it). Lockstep waits for the scan, as the plant
    // waits for the command.
    let period_ns = (scenario.period * 1e9).round() as i64;
    let mut leader = Leader {
        measurement,
        scan,
        state_out,
        events_out,
        command,
        ctrl,
        realtime: scenario.timing.mode == TimingMode::Realtime,
        period_ns,
        lost,
        last,
        held: HeldScan::default(),
        clock: ScanClock::new(period_ns),
        holding: false,
        state: Box::new(LeaderState::ZERO),
        ev: Box::new(LeaderEvents::ZERO),
        readings: Vec::new(),
        others: Vec::with_capacity(scenario.followers.len()),
    };
    harness::run("leader loop", &wakes, transport::now_ns() + GUARD_NS, &mut leader)
}
