//! The `follower` process: observes the leader and itself (eqs. 3-7) and drives to its slot with LQR gain control (eqs. 11-16).

use clap::Parser;

/// The follower process of a formation run: observes the leader and itself (eqs. 3-7) and drives to its slot with LQR gain control (eqs. 11-16).
#[derive(Debug, Parser)]
#[command(name = "follower", version, about, long_about)]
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
    println!("follower: would join run {} with scenario {}", args.run_id, args.scenario);
}
