//! The `obstacle-sensor` process: from the plant's true states, the obstacle-relative states
//! s_ob of every robot for every obstacle within d_l (IOAA Step 1), published each tick.

use clap::Parser;
use formation_core::model::Pose;
use formation_core::sensor::scan;
use formation_ipc::harness::{self, Latest, Step};
use formation_ipc::messages::{Scan, Truth};
use formation_ipc::process::{RunArgs, main_with};
use formation_ipc::transport::{self, Outlet, Role, Sizing, Topic, announce_ready};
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

/// iceoryx2 0.10 can lose a notification under load: a look at the truth at least this often
/// bounds the cost of one.
const POLL_NS: i64 = 50_000_000;

/// The sensor's work at a wake-up: a scan of every robot for each new truth.
struct Sensor {
    truth: Latest<Truth>,
    out: Outlet<Scan>,
    obstacles: Vec<nalgebra::Vector2<f64>>,
    d_l: f64,
    msg: Box<Scan>,
    readings: Vec<formation_core::sensor::ObstacleReading>,
    last: Option<u64>,
}

impl Step for Sensor {
    fn on_wake(&mut self, now_ns: i64) -> anyhow::Result<i64> {
        self.truth.refresh()?;
        if let Some(t) = self.truth.get().filter(|t| self.last != Some(t.tick)) {
            self.last = Some(t.tick);
            self.msg.tick = t.tick;
            self.msg.robots = t.robots;
            for r in 0..t.robots as usize {
                scan(&Pose::from(t.s[r]), &self.obstacles, self.d_l, &mut self.readings);
                self.msg.set(r, &self.readings);
            }
            self.out.send(&self.msg)?;
        }
        Ok(now_ns + POLL_NS)
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    let scenario = args.run.scenario()?;
    formation_ipc::process::realtime_scheduling("obstacle-sensor", &scenario);
    let config = transport::config(&args.run.run_id)?;
    let node = transport::node(&config, "sensor")?;
    let sizing = Sizing::of(&scenario)?;
    let (truth, wakes) = harness::trigger(&node, &Topic::Truth, sizing, Truth::ZERO)?;
    let out = Outlet::<Scan>::open(&node, &Topic::Scan, sizing)?;
    announce_ready(&node, Role::Sensor, sizing)?;
    let mut sensor = Sensor {
        truth,
        out,
        obstacles: scenario.obstacle_points(),
        d_l: scenario.ioaa.d_l,
        msg: Box::new(Scan::ZERO),
        readings: Vec::new(),
        last: None,
    };
    harness::run("sensor loop", &wakes, transport::now_ns() + POLL_NS, &mut sensor)
}
