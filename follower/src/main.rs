//! The `follower` process (one per follower): an EKF-style observer of the leader and of itself
//! (eqs. 3-7) and LQR gain control (eqs. 11-16) to its slot in the formation.

mod step;

use clap::Parser;
use formation_core::scenario::{SafetyMode, ScenarioError};
use formation_ipc::harness;
use formation_ipc::ports::FollowerPorts;
use formation_ipc::process::{RunArgs, main_with};
use formation_ipc::transport::{self, Role, Sizing, announce_ready};
use std::process::ExitCode;
use std::time::Duration;
use step::{Faults, Follower};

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
    let name = formation_core::scenario::robot_name(args.slot);
    formation_ipc::process::realtime_scheduling(&name, &scenario);
    let config = transport::config(&args.run.run_id)?;
    let node = transport::node(&config, &name)?;
    let sizing = Sizing::of(&scenario)?;
    // One wake-up a tick, on the leader's state (from a bridge it may come before this tick's
    // measurement or scan: see `step::RETRY`). The safety layer reads the scans.
    let with_scan = scenario.safety.mode == SafetyMode::Filter;
    let (ports, wakes) = FollowerPorts::open(&node, args.slot, &name, sizing, with_scan)?;
    announce_ready(&node, Role::Robot(args.slot), sizing)?;

    let faults = Faults { delay: Duration::from_secs_f64(args.delay_ms.max(0.0) / 1e3), lie_at: args.lie_at };
    let mut follower = Follower::new(args.slot, name, ports, scenario, args.resume, faults);
    let first = transport::now_ns() + follower.silence().as_nanos() as i64;
    harness::run("follower loop", &wakes, first, &mut follower)
}
