//! The `leader` process: tracks the reference trajectory with gain control (and corrective
//! control when the trajectory constraint changes), runs IOAA on the sensor's obstacle-relative
//! states, and publishes its state and the formation shape to the followers.

use clap::Parser;
use shared::controllers::LeaderController;
use shared::messages::{CommandWire, LeaderEvents, LeaderState, Measurement, Scan};
use shared::model::Pose;
use shared::process::{RunArgs, main_with};
use shared::transport::{self, CommandOutlet, Inlet, Outlet, Role, Topic, announce_ready};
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

fn main() -> ExitCode {
    let args = Args::parse();
    main_with("leader", || run(&args))
}

fn run(args: &Args) -> anyhow::Result<()> {
    let scenario = args.run.scenario()?;
    let config = transport::config(&args.run.run_id)?;
    let node = transport::node(&config, "leader")?;
    let measurement = Inlet::<Measurement>::open(&node, &Topic::Measurement)?;
    let scan = Inlet::<Scan>::open(&node, &Topic::Scan)?;
    let state_out = Outlet::<LeaderState>::open(&node, &Topic::Leader)?;
    let events_out = Outlet::<LeaderEvents>::open(&node, &Topic::LeaderEvents)?;
    let command = CommandOutlet::open(&node, 0, "leader")?;
    announce_ready(&node, Role::Robot(0))?;

    let mut ctrl = LeaderController::new(&scenario);
    let mut lost = vec![false; scenario.followers.len() + 1];
    let mut last: Option<u64> = None;
    if let Some(log) = &args.resume_from {
        last = replay(&mut ctrl, &scenario, log, &mut lost)?;
        tracing::info!("leader: resuming after tick {last:?} from {}", log.display());
    }
    let ws = transport::waitset()?;
    let gm = ws.attach_notification(&measurement.listener).map_err(transport::err("attach measurement"))?;
    let gs = ws.attach_notification(&scan.listener).map_err(transport::err("attach scan"))?;
    // iceoryx2 0.10 can lose a notification under load: a slow poll of the inputs bounds the
    // cost of one to 50 ms.
    let poll = transport::Timer::new()?;
    poll.every(std::time::Duration::from_millis(50))?;
    let gp = ws.attach_notification(&poll).map_err(transport::err("attach poll timer"))?;
    let mut m = Box::new(Measurement::ZERO);
    let mut s = Box::new(Scan::ZERO);
    let mut have_m = false;
    let mut have_s = false;
    let mut state = Box::new(LeaderState::ZERO);
    let mut ev = Box::new(LeaderEvents::ZERO);
    let mut readings = Vec::new();
    let mut others = Vec::with_capacity(scenario.followers.len());
    let mut failure = None;
    transport::wait_and_process(&ws, |id| {
        let mut step = || -> anyhow::Result<()> {
            // Only what fired is acknowledged (a read of a quiet timerfd or listener is a wasted
            // system call); every input is read on every wake-up all the same.
            if id.has_event_from(&gp) {
                poll.ack();
            }
            if id.has_event_from(&gm) {
                measurement.drain_events()?;
            }
            if id.has_event_from(&gs) {
                scan.drain_events()?;
            }
            have_m |= measurement.latest(&mut m)?;
            have_s |= scan.latest(&mut s)?;
            if !(have_m && have_s && m.tick == s.tick && last.is_none_or(|l| m.tick > l)) {
                return Ok(());
            }
            let k = m.tick;
            last = Some(k);
            // The plant says which robots it has lost: say so once per change.
            for (r, (was, now)) in lost.iter_mut().zip(&m.lost[..m.robots as usize]).enumerate().skip(1) {
                if *was != (*now != 0) {
                    *was = *now != 0;
                    ctrl.set_lost(r - 1, *was);
                    let state = if *was { "lost (the plant is braking it)" } else { "back" };
                    tracing::warn!("leader: f{r} is {state} at tick {k}");
                }
            }
            s.get(0, &mut readings);
            others.clear();
            others.extend(m.z[1..m.robots as usize].iter().map(|p| nalgebra::Vector2::new(p[0], p[1])));
            ctrl.set_applied(shared::model::Command::new(m.applied[0][0], m.applied[0][1]));
            let out = ctrl.step(k, &Pose::from(m.z[0]), &readings, &others);
            state.fill(&out.msg, [out.reference.x, out.reference.y], out.gain_fallback);
            state_out.send(&state)?;
            let e = &out.msg.estimate;
            command.send(&CommandWire {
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
                events_out.send(&ev)?;
            }
            Ok(())
        };
        shared::process::keep_going(step(), &mut failure)
    })
    .map_err(transport::err("leader loop"))?;
    failure.map_or(Ok(()), Err)
}

/// Replays the ticks of the flight log at `log` through `ctrl` as the live loop would have fed
/// them (noise-free, the logged true poses are the measurements; the scan is the sensor's
/// function of them), and returns the last tick replayed. Lost robots are taken over too.
fn replay(
    ctrl: &mut LeaderController,
    scenario: &shared::scenario::Scenario,
    log: &std::path::Path,
    lost: &mut [bool],
) -> anyhow::Result<Option<u64>> {
    use anyhow::Context;
    let contents = shared::flightlog::read_log(log).with_context(|| format!("reading {}", log.display()))?;
    let obstacles = scenario.obstacle_points();
    let (mut readings, mut others) = (Vec::new(), Vec::new());
    let mut applied: Option<shared::model::Command> = None;
    let mut last = None;
    for t in contents.ticks() {
        anyhow::ensure!(
            t.rows.len() == lost.len(),
            "{} has {} robots, the scenario {}",
            log.display(),
            t.rows.len(),
            lost.len()
        );
        for (r, l) in lost.iter_mut().enumerate().skip(1) {
            *l = t.lost.contains(&(r as u16));
            ctrl.set_lost(r - 1, *l);
        }
        let z = Pose::from(t.rows[0].truth);
        shared::sensor::scan(&z, &obstacles, scenario.ioaa.d_l, &mut readings);
        others.clear();
        others.extend(t.rows[1..].iter().map(|r| nalgebra::Vector2::new(r.truth[0], r.truth[1])));
        if let Some(u) = applied {
            ctrl.set_applied(u);
        }
        ctrl.step(t.tick, &z, &readings, &others);
        applied = Some(shared::model::Command::new(t.rows[0].command[0], t.rows[0].command[1]));
        last = Some(t.tick);
    }
    Ok(last)
}
