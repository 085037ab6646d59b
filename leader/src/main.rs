//! The `leader` process: tracks the reference trajectory (gain and corrective control), runs IOAA and publishes its state and the formation shape.

use clap::Parser;

/// The leader process of a formation run: tracks the reference trajectory (gain and corrective control), runs IOAA and publishes its state and the formation shape.
#[derive(Debug, Parser)]
#[command(name = "leader", version, about, long_about)]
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
    println!("leader: would join run {} with scenario {}", args.run_id, args.scenario);
}
