//! The `follower` process (one per follower): an EKF-style observer of the leader and of itself
//! (eqs. 3-7) and LQR gain control (eqs. 11-16) to its slot in the formation.

use clap::Parser;
use iceoryx2::prelude::*;
use shared::controllers::FollowerController;
use shared::messages::{CommandWire, LeaderState, Measurement, Scan};
use shared::model::Pose;
use shared::process::{RunArgs, main_with};
use shared::scenario::{SafetyMode, ScenarioError};
use shared::transport::{self, CommandOutlet, Inlet, Role, Topic, announce_ready};
use std::process::ExitCode;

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
}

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
    let _gm = ws.attach_notification(&measurement.listener).map_err(transport::err("attach measurement"))?;
    let _gl = ws.attach_notification(&leader.listener).map_err(transport::err("attach leader"))?;
    let _gs = match &scan {
        Some(s) => Some(ws.attach_notification(&s.listener).map_err(transport::err("attach scan"))?),
        None => None,
    };
    let mut sc = Box::new(Scan::ZERO);
    let mut have_s = !filter;
    let mut readings = Vec::new();
    let mut others = Vec::with_capacity(n);
    let mut m = Box::new(Measurement::ZERO);
    let mut l = Box::new(LeaderState::ZERO);
    let (mut have_m, mut have_l) = (false, false);
    let mut last: Option<u64> = None;
    let mut failure = None;
    ws.wait_and_process(|_| {
        let mut step = || -> anyhow::Result<()> {
            measurement.drain_events()?;
            leader.drain_events()?;
            have_m |= measurement.latest(&mut m)?;
            have_l |= leader.latest(&mut l)?;
            if let Some(s) = &scan {
                s.drain_events()?;
                have_s |= s.latest(&mut sc)?;
            }
            let scan_ok = !filter || sc.tick == m.tick;
            if !(have_m && have_l && have_s && scan_ok && m.tick == l.tick && last.is_none_or(|t| m.tick > t)) {
                return Ok(());
            }
            let k = m.tick;
            last = Some(k);
            readings.clear();
            if filter {
                sc.get(args.slot, &mut readings);
            }
            others.clear();
            others.extend(
                m.z[..m.robots as usize]
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != args.slot)
                    .map(|(_, p)| nalgebra::Vector2::new(p[0], p[1])),
            );
            let out = ctrl.step(&Pose::from(m.z[args.slot]), &l.view(index), &readings, &others);
            command.send(&CommandWire::from_follower(k, args.slot as u32, &out))?;
            Ok(())
        };
        match step() {
            Ok(()) => CallbackProgression::Continue,
            Err(e) => {
                failure = Some(e);
                CallbackProgression::Stop
            }
        }
    })
    .map_err(transport::err("follower loop"))?;
    failure.map_or(Ok(()), Err)
}
