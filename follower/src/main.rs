//! The `follower` process (one per follower): an EKF-style observer of the leader and of itself
//! (eqs. 3-7) and LQR gain control (eqs. 11-16) to its slot in the formation.

use clap::Parser;
use shared::controllers::FollowerController;
use shared::messages::{CommandWire, LeaderState, Measurement, Scan};
use shared::model::Pose;
use shared::process::{RunArgs, main_with};
use shared::scenario::{SafetyMode, ScenarioError, TimingMode};
use shared::transport::Timer;
use shared::transport::{self, CommandOutlet, Inlet, Role, Topic, announce_ready};
use std::process::ExitCode;
use std::time::{Duration, Instant};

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

/// Ticks without the leader's state, while measurements go on, after which the leader is lost.
const LEADER_LOST_TICKS: u64 = 5;
/// Lockstep: how long a measurement may wait for the leader's state of its tick (the plant
/// gives up on a silent robot after the same time).
const LEADER_LOST_WAIT: Duration = Duration::from_secs(1);

fn main() -> ExitCode {
    let args = Args::parse();
    main_with("follower", || run(&args))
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
    let name = format!("f{}", args.slot);
    let config = transport::config(&args.run.run_id)?;
    let node = transport::node(&config, &name)?;
    let measurement = Inlet::<Measurement>::open(&node, &Topic::Measurement)?;
    let leader = Inlet::<LeaderState>::open(&node, &Topic::Leader)?;
    // The safety layer needs this robot's obstacle scan; in paper mode it is not used.
    let filter = scenario.safety.mode == SafetyMode::Filter;
    let scan = if filter { Some(Inlet::<Scan>::open(&node, &Topic::Scan)?) } else { None };
    let command = CommandOutlet::open(&node, args.slot, &name)?;
    announce_ready(&node, Role::Robot(args.slot))?;

    let index = args.slot - 1;
    let mut ctrl = FollowerController::new(&scenario, index);
    let ws = transport::waitset()?;
    let gm = ws.attach_notification(&measurement.listener).map_err(transport::err("attach measurement"))?;
    let gl = ws.attach_notification(&leader.listener).map_err(transport::err("attach leader"))?;
    let gs = match &scan {
        Some(s) => Some(ws.attach_notification(&s.listener).map_err(transport::err("attach scan"))?),
        None => None,
    };
    let mut sc = Box::new(Scan::ZERO);
    let mut have_s = !filter;
    let mut readings = Vec::new();
    let mut others = Vec::with_capacity(n);
    // Armed only while a measurement waits for the leader's state, so an idle follower sleeps.
    let watchdog = Timer::new()?;
    // iceoryx2 0.10 can lose a notification under load: a slow poll bounds its cost to 50 ms.
    let poll = Timer::new()?;
    poll.every(Duration::from_millis(50))?;
    let gp = ws.attach_notification(&poll).map_err(transport::err("attach poll timer"))?;
    let gw = ws.attach_notification(&watchdog).map_err(transport::err("attach watchdog"))?;
    let mut resume = args.resume;
    let mut leader_lost = false;
    let mut waiting: Option<(u64, Instant)> = None;
    let limits = scenario.limits;
    let delay = Duration::from_secs_f64(args.delay_ms.max(0.0) / 1e3);
    let mut m = Box::new(Measurement::ZERO);
    let mut l = Box::new(LeaderState::ZERO);
    let (mut have_m, mut have_l) = (false, false);
    let mut last: Option<u64> = None;
    let mut failure = None;
    transport::wait_and_process(&ws, |id| {
        let mut step = || -> anyhow::Result<()> {
            // Only what fired is acknowledged (a read of a quiet timerfd or listener is a wasted
            // system call); every input is read on every wake-up all the same.
            let watchdog_fired = id.has_event_from(&gw);
            if watchdog_fired {
                watchdog.ack();
            }
            if id.has_event_from(&gp) {
                poll.ack();
            }
            if id.has_event_from(&gm) {
                measurement.drain_events()?;
            }
            if id.has_event_from(&gl) {
                leader.drain_events()?;
            }
            have_m |= measurement.latest(&mut m)?;
            have_l |= leader.latest(&mut l)?;
            if let Some(s) = &scan {
                if gs.as_ref().is_some_and(|g| id.has_event_from(g)) {
                    s.drain_events()?;
                }
                have_s |= s.latest(&mut sc)?;
            }
            let scan_ok = !filter || sc.tick == m.tick;
            if !(have_m && have_s && scan_ok && last.is_none_or(|t| m.tick > t)) {
                return Ok(());
            }
            let k = m.tick;
            let fill = |readings: &mut Vec<_>, others: &mut Vec<nalgebra::Vector2<f64>>| {
                readings.clear();
                if filter {
                    sc.get(args.slot, readings);
                }
                others.clear();
                others.extend(
                    m.z[..m.robots as usize]
                        .iter()
                        .enumerate()
                        .filter(|(j, _)| *j != args.slot)
                        .map(|(_, p)| nalgebra::Vector2::new(p[0], p[1])),
                );
            };
            let z = Pose::from(m.z[args.slot]);
            // Ticks were missed (the process was stopped, or far too slow): the observers
            // start again from this tick's measurements, whichever way the tick goes on.
            let skipped = last.is_some_and(|t| k > t + 1);
            let applied = |r: usize| shared::model::Command::new(m.applied[r][0], m.applied[r][1]);
            ctrl.set_applied(applied(args.slot), applied(0));
            if have_l && l.tick == k {
                // The leader's state of this tick is here: normal control.
                if waiting.take().is_some() {
                    watchdog.disarm()?;
                }
                if leader_lost {
                    tracing::info!("{name}: the leader is back at tick {k}");
                    leader_lost = false;
                    ctrl.resume_leader(&Pose::from(l.z));
                }
                // A restarted follower, or one that missed ticks (stopped, or far too slow):
                // its observers start again from this tick's measurements.
                if resume || skipped {
                    ctrl.resume(&z, &Pose::from(l.z));
                    resume = false;
                }
                last = Some(k);
                fill(&mut readings, &mut others);
                let out = ctrl.step(&z, &l.view(index), &readings, &others);
                std::thread::sleep(delay);
                let mut wire = CommandWire::from_follower(k, args.slot as u32, &out);
                let t = scenario.time(k);
                if args.lie_at.is_some_and(|at| t >= at && t < at + 0.5) {
                    wire.u = [f64::NAN, f64::INFINITY];
                }
                command.send(&wire)?;
                return Ok(());
            }
            // No leader state for this tick (yet): is the leader lost?
            // The watchdog is armed once when the wait for tick k starts (and again each time
            // it fires while the wait goes on), and disarmed when the leader's state comes: a
            // follower whose leader is on time never wakes for it.
            let since = match waiting {
                Some((t, at)) if t == k => {
                    if watchdog_fired && !leader_lost {
                        watchdog.fire_at(transport::now_ns() + 10_000_000)?;
                    }
                    at
                }
                _ => {
                    waiting = Some((k, Instant::now()));
                    if !leader_lost {
                        watchdog.fire_at(transport::now_ns() + 10_000_000)?;
                    }
                    Instant::now()
                }
            };
            // Only a leader that was heard from can be lost (a restarted follower waits for it).
            let gap = if have_l { k.saturating_sub(l.tick) } else { 0 };
            let lost = match scenario.timing.mode {
                TimingMode::Realtime => gap >= LEADER_LOST_TICKS,
                TimingMode::Lockstep => since.elapsed() >= LEADER_LOST_WAIT,
            };
            if !leader_lost && lost {
                tracing::warn!("{name}: the leader is lost at tick {k}; coming to a safe stop");
                leader_lost = true;
            }
            if leader_lost && !resume {
                if skipped {
                    ctrl.resume_own(&z);
                }
                last = Some(k);
                fill(&mut readings, &mut others);
                let out = ctrl.brake(&z, limits.a_max, limits.alpha_max, &readings, &others);
                command.send(&CommandWire::from_follower(k, args.slot as u32, &out))?;
            }
            Ok(())
        };
        shared::process::keep_going(step(), &mut failure)
    })
    .map_err(transport::err("follower loop"))?;
    failure.map_or(Ok(()), Err)
}
