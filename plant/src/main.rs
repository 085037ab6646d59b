//! The `plant` process: owns the true state of every robot, integrates eq. (1) at T_c, publishes
//! each robot's measurement (and the truth for the sensor), applies each robot's latest command,
//! and records every tick for the launcher's flight log.

use clap::Parser;
use formation_core::scenario::TimingMode;
use formation_ipc::harness;
use formation_ipc::process::{RunArgs, main_with};
use formation_ipc::transport::{self, Role, Sizing, announce_ready};
use std::process::ExitCode;

/// The plant of a formation run.
///
/// It integrates eq. (1) for every robot of the scenario at T_c = `period`. In lockstep it waits
/// for every robot's command of tick k before integrating (as fast as the machine allows); in
/// realtime it ticks on absolute timerfd deadlines and a command missing at the tick is a
/// deadline miss: the robot's newest command is applied (one that came late, after its own
/// tick, goes on at the next); a robot with nothing new for 3 ticks, or none on time for 10, is
/// braked until it is on time again.
///
/// `formation run` starts it. To start it by hand against a run id (e.g. with your own
/// controllers): `plant --run-id ID --scenario runs/ID/scenario.toml --no-wait`.
#[derive(Debug, Parser)]
#[command(name = "plant", version, about, long_about)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// Start ticking at once instead of waiting for the launcher's start event.
    #[arg(long)]
    no_wait: bool,
    /// A restarted plant: take the robots' states from the last tick of this flight log and go
    /// on from the tick after it (implies --no-wait).
    #[arg(long, value_name = "LOG")]
    resume_from: Option<std::path::PathBuf>,
    /// Measure the loop-closure latency of every tick (from publishing tick k's measurements
    /// until every robot's command of tick k is in) and write it as JSON (the percentiles and
    /// the HDR histogram's buckets, `formation_ipc::latency`) after the last tick. Lockstep and
    /// realtime (there, a tick whose commands are not all in before its deadline has no
    /// sample: it is a deadline miss). For benchmarks (`formation bench`); `formation run`
    /// does not pass it.
    #[arg(long, value_name = "FILE")]
    latency_histogram: Option<std::path::PathBuf>,
}

mod tick;
mod wake;

use formation_ipc::ports::PlantPorts as Ports;
use tick::Loop;
use wake::Wake;

fn main() -> ExitCode {
    let args = Args::parse();
    main_with("plant", || run(&args))
}

fn run(args: &Args) -> anyhow::Result<()> {
    let scenario = args.run.scenario()?;
    formation_ipc::process::realtime_scheduling("plant", &scenario);
    let sizing = Sizing::of(&scenario)?;
    let config = transport::config(&args.run.run_id)?;
    let node = transport::node(&config, "plant")?;
    let ports = Ports::open(&node, &scenario.robot_names(), sizing)?;
    announce_ready(&node, Role::Plant, sizing)?;
    if !args.no_wait && args.resume_from.is_none() && !harness::wait_for("start", &ports.start)? {
        return Ok(()); // terminated before the start
    }
    let mut lp = Loop::new(&scenario);
    if let Some(log) = &args.resume_from {
        lp.resume_from(log)?;
    }
    let mut wake = Wake::start(lp, &ports, &config, args.latency_histogram.as_deref())?;
    let first = wake.next_ns();
    // A lockstep tick goes when its last command is in, so every command (and the recorder's
    // progress, which opens the window) wakes the plant. A realtime tick goes at its deadline
    // whatever came: then the plant reads the commands only at its deadlines, N + 1 wake-ups a
    // tick fewer, and only drains their listeners. `--latency-histogram` times the last
    // command's arrival, so it keeps them waking the plant.
    let inputs = [&ports.wakes, &ports.progress.listener];
    let listen = scenario.timing.mode == TimingMode::Lockstep || args.latency_histogram.is_some();
    let (triggers, drained): (&[_], &[_]) = if listen { (&inputs, &[]) } else { (&[], &inputs) };
    harness::run_on("plant loop", triggers, drained, first, &mut wake)
}
