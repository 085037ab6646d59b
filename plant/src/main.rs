//! The `plant` process: owns the true state of every robot, integrates eq. (1) at T_c and publishes each robot's measurement.

use clap::Parser;

/// The plant process of a formation run: owns the true state of every robot, integrates eq. (1) at T_c and publishes each robot's measurement.
#[derive(Debug, Parser)]
#[command(name = "plant", version, about, long_about)]
struct Args {
    /// Run id (the iceoryx2 namespace) to join.
    #[arg(long)]
    run_id: String,
    /// Scenario name or file.
    #[arg(long)]
    scenario: String,
}

fn main() {
    let args = Args::parse();
    println!("plant: would join run {} with scenario {}", args.run_id, args.scenario);
}
