//! The `obstacle-sensor` process: publishes the obstacle-relative states s_ob of every robot within d_l.

use clap::Parser;

/// The obstacle-sensor process of a formation run: publishes the obstacle-relative states s_ob of every robot within d_l.
#[derive(Debug, Parser)]
#[command(name = "obstacle-sensor", version, about, long_about)]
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
    println!("obstacle-sensor: would join run {} with scenario {}", args.run_id, args.scenario);
}
