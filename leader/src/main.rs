//! The `leader` process: tracks the reference trajectory with gain control (and corrective
//! control when the trajectory constraint changes), runs IOAA on the sensor's obstacle-relative
//! states, and publishes its state and the formation shape to the followers.

mod step;

use clap::Parser;
use formation_ipc::harness;
use formation_ipc::ports::LeaderPorts;
use formation_ipc::process::{RunArgs, main_with};
use formation_ipc::transport::{self, Role, Sizing, announce_ready};
use std::process::ExitCode;
use step::{GUARD_NS, Leader};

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
    formation_ipc::process::realtime_scheduling("leader", &scenario);
    let config = transport::config(&args.run.run_id)?;
    let node = transport::node(&config, "leader")?;
    let sizing = Sizing::of(&scenario)?;
    // One wake-up a tick, on the scan (a scan from a bridge may come before its measurement:
    // see `step::RETRY_NS`).
    let (ports, wakes) = LeaderPorts::open(&node, sizing)?;
    announce_ready(&node, Role::Robot(0), sizing)?;
    let mut leader = Leader::new(ports, &scenario, args.resume_from.as_deref())?;
    harness::run("leader loop", &wakes, transport::now_ns() + GUARD_NS, &mut leader)
}
