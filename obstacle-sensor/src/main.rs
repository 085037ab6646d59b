//! The `obstacle-sensor` process: from the plant's true states, the obstacle-relative states
//! s_ob of every robot for every obstacle within d_l (IOAA Step 1), published each tick.

use clap::Parser;
use shared::messages::{Scan, Truth};
use shared::model::Pose;
use shared::process::{RunArgs, main_with};
use shared::sensor::scan;
use shared::transport::{self, Inlet, Outlet, Role, Topic, announce_ready};
use std::process::ExitCode;

/// The obstacle sensor of a formation run.
///
/// Each tick it reads the plant's true states and publishes, per robot, the obstacles within
/// the scenario's d_l as body-frame relative states [x_ob, y_ob, θ_ob].
///
/// `formation run` starts it. By hand: `obstacle-sensor --run-id ID --scenario runs/ID/scenario.toml`.
#[derive(Debug, Parser)]
#[command(name = "obstacle-sensor", version, about, long_about)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    main_with("obstacle-sensor", || run(&args))
}

fn run(args: &Args) -> anyhow::Result<()> {
    let scenario = args.run.scenario()?;
    let obstacles = scenario.obstacle_points();
    let config = transport::config(&args.run.run_id)?;
    let node = transport::node(&config, "sensor")?;
    let truth = Inlet::<Truth>::open(&node, &Topic::Truth)?;
    let out = Outlet::<Scan>::open(&node, &Topic::Scan)?;
    announce_ready(&node, Role::Sensor)?;
    let ws = transport::waitset()?;
    let g = ws.attach_notification(&truth.listener).map_err(transport::err("attach truth"))?;
    // iceoryx2 0.10 can lose a notification under load: a slow poll of the inputs bounds the
    // cost of one to 50 ms.
    let poll = transport::Timer::new()?;
    poll.every(std::time::Duration::from_millis(50))?;
    let gp = ws.attach_notification(&poll).map_err(transport::err("attach poll timer"))?;
    let mut t = Box::new(Truth::ZERO);
    let mut msg = Box::new(Scan::ZERO);
    let mut readings = Vec::new();
    let mut last: Option<u64> = None;
    let mut failure = None;
    transport::wait_and_process(&ws, |id| {
        let mut step = || -> anyhow::Result<()> {
            // Only what fired is acknowledged; the input is read on every wake-up all the same.
            if id.has_event_from(&gp) {
                poll.ack();
            }
            if id.has_event_from(&g) {
                truth.drain_events()?;
            }
            if truth.latest(&mut t)? && last != Some(t.tick) {
                last = Some(t.tick);
                msg.tick = t.tick;
                msg.robots = t.robots;
                for r in 0..t.robots as usize {
                    scan(&Pose::from(t.s[r]), &obstacles, scenario.ioaa.d_l, &mut readings);
                    msg.set(r, &readings);
                }
                out.send(&msg)?;
            }
            Ok(())
        };
        shared::process::keep_going(step(), &mut failure)
    })
    .map_err(transport::err("sensor loop"))?;
    failure.map_or(Ok(()), Err)
}
