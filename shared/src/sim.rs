//! The in-process simulator: plant, sensor, leader and followers in one loop, in the order the
//! processes run them in lockstep (measure → scan → leader → followers → integrate).

use crate::controllers::{FollowerController, LeaderController, LeaderOutput};
use crate::model::{Command, Pose};
use crate::plant::Plant;
use crate::record::{CSV_HEADER, Metrics, Row, Summary, write_row};
use crate::scenario::Scenario;
use crate::sensor::{ObstacleReading, scan};
use nalgebra::Vector2;
use std::io::{self, Write};

/// One whole-system simulation of a scenario.
#[derive(Debug, Clone)]
pub struct Simulation {
    scenario: Scenario,
    plant: Plant,
    leader: LeaderController,
    followers: Vec<FollowerController>,
    obstacles: Vec<Vector2<f64>>,
    k: u64,
    z: Vec<Pose>,
    scan: Vec<ObstacleReading>,
    rows: Vec<Row>,
    commands: Vec<Command>,
}

/// What one tick produced.
#[derive(Debug, Clone)]
pub struct Tick<'a> {
    /// Tick index k.
    pub k: u64,
    /// Its time (s).
    pub t: f64,
    /// One row per robot (leader, f1, …).
    pub rows: &'a [Row],
    /// The leader's output (message, events, correction).
    pub leader: LeaderOutput,
    /// Whether any follower fell back to the last good gain.
    pub follower_fallbacks: usize,
}

impl Simulation {
    /// A simulation at t = 0.
    pub fn new(scenario: &Scenario) -> Self {
        let n = scenario.followers.len() + 1;
        Self {
            plant: Plant::new(scenario),
            leader: LeaderController::new(scenario),
            followers: (0..scenario.followers.len()).map(|i| FollowerController::new(scenario, i)).collect(),
            obstacles: scenario.obstacle_points(),
            scenario: scenario.clone(),
            k: 0,
            z: Vec::with_capacity(n),
            scan: Vec::new(),
            rows: Vec::with_capacity(n),
            commands: Vec::with_capacity(n),
        }
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Whether every tick 0..=N has run.
    pub fn done(&self) -> bool {
        self.k > self.scenario.ticks()
    }

    /// Runs tick k: measure, scan, leader, followers, record, then integrate to k+1.
    pub fn step(&mut self) -> Tick<'_> {
        let k = self.k;
        self.plant.measure(&mut self.z);
        let truth = self.plant.states().to_vec();
        scan(&truth[0], &self.obstacles, self.scenario.ioaa.d_l, &mut self.scan);
        let lo = self.leader.step(k, &self.z[0], &self.scan);
        self.rows.clear();
        self.commands.clear();
        self.rows.push(Row {
            truth: truth[0],
            estimate: lo.msg.estimate,
            desired: lo.reference,
            command: lo.msg.u,
            l: 0.0,
            phi: 0.0,
        });
        self.commands.push(lo.msg.u);
        let mut fallbacks = 0;
        for (i, f) in self.followers.iter_mut().enumerate() {
            let out = f.step(&self.z[i + 1], &lo.msg);
            fallbacks += usize::from(out.gain_fallback);
            self.rows.push(Row {
                truth: truth[i + 1],
                estimate: out.estimate,
                desired: out.desired,
                command: out.u,
                l: out.slot.l,
                phi: out.slot.phi,
            });
            self.commands.push(out.u);
        }
        self.plant.integrate(&self.commands);
        self.k += 1;
        Tick { k, t: self.scenario.time(k), rows: &self.rows, leader: lo, follower_fallbacks: fallbacks }
    }

    /// Runs the whole scenario, writing `trajectory.csv` rows to `csv` and returning the
    /// summary. `progress` is called after every tick with (k, N).
    pub fn run<W: Write>(mut self, csv: &mut W, mut progress: impl FnMut(u64, u64)) -> io::Result<Summary> {
        let start = std::time::Instant::now();
        let names = self.scenario.robot_names();
        let total = self.scenario.ticks();
        let mut metrics = Metrics::new(&self.scenario);
        writeln!(csv, "{CSV_HEADER}")?;
        while !self.done() {
            let tick = self.step();
            for (name, row) in names.iter().zip(tick.rows) {
                write_row(csv, tick.t, name, row)?;
            }
            metrics.add_tick(tick.t, tick.rows);
            metrics.add_events(tick.t, &tick.leader.events);
            if let Some(c) = &tick.leader.correction {
                metrics.add_correction(tick.t, c.du, &c.lambda);
            }
            for _ in 0..(usize::from(tick.leader.gain_fallback) + tick.follower_fallbacks) {
                metrics.add_gain_fallback();
            }
            let k = tick.k;
            progress(k, total);
        }
        csv.flush()?;
        Ok(metrics.finish(start.elapsed().as_secs_f64()))
    }
}
