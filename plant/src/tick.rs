//! The plant's state between wake-ups and its work at a tick: taking commands in, braking the
//! robots that are late or gone, integrating eq. (1), publishing and recording.

use anyhow::Context;
use formation_core::model::{Command, Pose};
use formation_core::plant::{Arrival, Plant, Punctuality};
use formation_core::scenario::{Limits, Scenario, TimingMode};
use formation_ipc::messages::{CommandWire, Measurement, Record, RecordRow, Truth};
use formation_ipc::transport::{self, CommandSubscriber, Outlet, RECORD_WINDOW, Topic, TransportError};
use std::time::{Duration, Instant};

/// Lockstep: how long the plant waits for a robot's command before it counts as lost.
pub(crate) const LOCKSTEP_STALL: Duration = Duration::from_secs(1);
/// How often the plant's watchdog wakes.
pub(crate) const WATCHDOG: Duration = Duration::from_millis(20);
/// Realtime: how often the plant looks for dead processes, on a thread of its own
/// ([`formation_ipc::transport::DeadNodeScan`]: a node scan costs 1-3 ms; missed deadlines
/// find a dead robot sooner).
pub(crate) const NODE_SCAN: Duration = Duration::from_millis(200);

/// The plant's state between wake-ups: the robots, their commands and how punctual they are,
/// the tick, and the messages it publishes.
pub(crate) struct Loop {
    pub(crate) plant: Plant,
    pub(crate) limits: Limits,
    pub(crate) names: Vec<String>,
    pub(crate) lost: Vec<bool>,
    pub(crate) punctuality: Vec<Punctuality>,
    pub(crate) waiting_since: Instant,
    pub(crate) mode: TimingMode,
    pub(crate) period_ns: i64,
    pub(crate) last_tick: u64,
    pub(crate) k: u64,
    pub(crate) robots: usize,
    pub(crate) latest: Vec<Option<CommandWire>>,
    /// When each robot sent its `latest` command (its [`formation_ipc::messages::CommandStamp`]).
    pub(crate) sent_ns: Vec<i64>,
    /// When tick k's publishing began (the loop closure and `--latency-histogram` count from it).
    pub(crate) published_ns: i64,
    pub(crate) applied: Vec<CommandWire>,
    /// The tick of each robot's newest command dealt with, applied or rejected (`None` before
    /// its first).
    pub(crate) used: Vec<Option<u64>>,
    pub(crate) recorded: Option<u64>,
    pub(crate) record: Box<Record>,
    pub(crate) measurement: Box<Measurement>,
    pub(crate) truth: Box<Truth>,
    pub(crate) z: Vec<Pose>,
    pub(crate) commands: Vec<Command>,
    pub(crate) started_ns: i64,
    pub(crate) done: bool,
}

impl Loop {
    pub(crate) fn new(s: &Scenario) -> Self {
        let robots = s.followers.len() + 1;
        Self {
            plant: Plant::new(s),
            limits: s.limits,
            names: s.robot_names(),
            lost: vec![false; robots],
            punctuality: vec![Punctuality::default(); robots],
            waiting_since: Instant::now(),
            mode: s.timing.mode,
            period_ns: (s.period * 1e9).round() as i64,
            last_tick: s.ticks(),
            k: 0,
            robots,
            latest: vec![None; robots],
            sent_ns: vec![0; robots],
            published_ns: 0,
            applied: (0..robots).map(|r| CommandWire::zero(r as u32)).collect(),
            used: vec![None; robots],
            recorded: None,
            record: Box::new(Record::ZERO),
            measurement: Box::new(Measurement::ZERO),
            truth: Box::new(Truth::ZERO),
            z: Vec::with_capacity(robots),
            commands: vec![Command::zeros(); robots],
            started_ns: 0,
            done: false,
        }
    }

    /// Takes the states after the last tick of a flight log: s_{K+1} = f(s_K, u_K) with the
    /// commands the log says were applied at K; the run goes on at K+1.
    pub(crate) fn resume_from(&mut self, log: &std::path::Path) -> anyhow::Result<()> {
        let contents = formation_log::flightlog::read_log(log).with_context(|| format!("reading {}", log.display()))?;
        let last = contents.ticks().last().with_context(|| format!("{} has no tick to resume from", log.display()))?;
        anyhow::ensure!(
            last.rows.len() == self.robots,
            "{} has {} robots, the scenario {}",
            log.display(),
            last.rows.len(),
            self.robots
        );
        let states: Vec<Pose> = last.rows.iter().map(|r| Pose::from(r.truth)).collect();
        let commands: Vec<Command> = last.rows.iter().map(|r| Command::new(r.command[0], r.command[1])).collect();
        self.plant.set_states(states);
        self.plant.integrate(&commands);
        self.commands.clone_from(&commands);
        for (a, r) in self.applied.iter_mut().zip(&last.rows) {
            a.u = r.command;
            a.estimate = r.estimate;
            a.desired = r.desired;
            a.l = r.l;
            a.phi = r.phi;
        }
        self.used = vec![Some(last.tick); self.robots];
        self.k = last.tick + 1;
        tracing::info!("plant: resuming at tick {} from {}", self.k, log.display());
        Ok(())
    }

    /// Publishes tick k's measurements and truth.
    pub(crate) fn publish(&mut self, m: &Outlet<Measurement>, t: &Outlet<Truth>) -> anyhow::Result<()> {
        self.published_ns = transport::now_ns();
        self.plant.measure(&mut self.z);
        self.measurement.tick = self.k;
        self.measurement.robots = self.robots as u32;
        self.truth.tick = self.k;
        self.truth.robots = self.robots as u32;
        for (r, (z, s)) in self.z.iter().zip(self.plant.states()).enumerate() {
            self.measurement.z[r] = [z.x, z.y, z.z];
            self.measurement.lost[r] = u8::from(self.lost[r]);
            self.measurement.applied[r] = [self.commands[r].x, self.commands[r].y];
            self.measurement.tracked[r] = self.applied[r].desired;
            self.truth.s[r] = [s.x, s.y, s.z];
        }
        // The measurement first: whoever the scan (made from the truth) wakes finds the
        // measurement of its tick already here.
        m.send(&self.measurement)?;
        t.send(&self.truth)?;
        Ok(())
    }

    pub(crate) fn poll(&mut self, subs: &[CommandSubscriber]) -> anyhow::Result<()> {
        for (r, sub) in subs.iter().enumerate() {
            while let Some(s) = sub.receive().map_err(|error| TransportError::Receive {
                topic: Topic::Command(self.names[r].clone()).name(),
                error,
            })? {
                let c = *s.payload();
                // The newest only (a bridge could reorder).
                let newer = self.latest[r].is_none_or(|l| c.tick >= l.tick);
                if c.robot as usize == r && c.tick <= self.k && newer {
                    self.latest[r] = Some(c);
                    self.sent_ns[r] = s.user_header().sent_ns;
                }
            }
        }
        Ok(())
    }

    /// Tick k's loop closure, if every robot sent its command of the tick: from publishing the
    /// measurements to the last robot's send.
    fn closure_ns(&self) -> Option<i64> {
        let all = self.latest.iter().all(|c| c.is_some_and(|c| c.tick == self.k));
        all.then(|| self.sent_ns.iter().map(|s| s - self.published_ns).max().unwrap_or(0))
    }

    /// Lockstep: every robot that is not lost has sent its command of tick k.
    pub(crate) fn have_all(&self) -> bool {
        self.latest.iter().zip(&self.lost).all(|(c, lost)| *lost || c.is_some_and(|c| c.tick == self.k))
    }

    /// Marks robot `r` lost (its commands are replaced by braking) and says so.
    pub(crate) fn lose(&mut self, r: usize, why: &str) {
        if !self.lost[r] {
            self.lost[r] = true;
            tracing::warn!("plant: {} lost at tick {} ({why}); braking it", self.names[r], self.k);
        }
    }

    /// Dead processes among the robots (their nodes are cleaned up on the way).
    pub(crate) fn scan_nodes(&mut self, config: &iceoryx2::config::Config) {
        for name in transport::reap_dead_nodes(config) {
            self.dead(&name);
        }
    }

    /// The process of node `name` died: if it is a robot's, that robot is lost.
    pub(crate) fn dead(&mut self, name: &str) {
        if let Some(r) = self.names.iter().position(|n| n == name) {
            self.lose(r, "process died");
        }
    }

    /// Lockstep: a robot that has not answered for [`LOCKSTEP_STALL`] is lost (e.g. stopped).
    pub(crate) fn check_stall(&mut self) {
        if self.waiting_since.elapsed() < LOCKSTEP_STALL {
            return;
        }
        for r in 0..self.robots {
            if !self.lost[r] && self.latest[r].is_none_or(|c| c.tick != self.k) {
                self.lose(r, "no command for 1 s");
            }
        }
    }

    /// Applies robot r's newest command.
    pub(crate) fn apply(&mut self, r: usize) {
        if let Some(c) = self.latest[r] {
            self.applied[r] = c;
            self.used[r] = Some(c.tick);
        }
    }

    /// A command the plant accepts: finite and within the scenario's limits.
    pub(crate) fn valid(&self, c: &CommandWire) -> bool {
        formation_core::plant::acceptable(&c.command(), &self.limits)
    }

    pub(crate) fn window_open(&self) -> bool {
        self.k < self.recorded.map_or(0, |r| r + 1) + RECORD_WINDOW
    }

    /// Records tick k with the commands that arrived for it (holding the last one of any robot
    /// that missed), integrates to k+1. `excused`: the plant itself published tick k late, so
    /// misses do not count toward a robot being lost (`formation_core::plant::excused`).
    pub(crate) fn finish(
        &mut self,
        out: &Outlet<Record>,
        period_error_ns: Option<i64>,
        excused: bool,
    ) -> anyhow::Result<()> {
        let k = self.k;
        let t = self.period_ns as f64 * 1e-9;
        for r in 0..self.robots {
            let newest = self.latest[r].map(|c| (c.tick, self.valid(&c)));
            let mut status = 0u8;
            let arrival = formation_core::plant::arrival(newest, k, self.used[r], self.lost[r]);
            match arrival {
                Arrival::OnTime => {
                    if self.lost[r] {
                        tracing::info!("plant: {} is back at tick {k}", self.names[r]);
                    }
                    self.lost[r] = false;
                    self.apply(r);
                }
                // Late: the robot is talking, only slowly (a remote robot's round trip, a slow
                // controller): its newest command goes on now, rather than the older one.
                Arrival::Late => {
                    status |= Record::MISSED;
                    self.apply(r);
                }
                Arrival::Rejected => {
                    status |= Record::REJECTED | Record::MISSED;
                    self.used[r] = newest.map(|(t, _)| t);
                }
                Arrival::Missing => status |= Record::MISSED,
            }
            if let Some(why) = self.punctuality[r].count(arrival, excused) {
                if self.mode == TimingMode::Realtime {
                    self.lose(r, why);
                }
            }
            if self.lost[r] {
                status |= Record::LOST;
                // Brake to a stop within the deceleration limits: no teleport.
                let a = &mut self.applied[r];
                let toward_zero = |x: f64, step: f64| x.signum() * (x.abs() - step).max(0.0);
                a.u = [toward_zero(a.u[0], self.limits.a_max * t), toward_zero(a.u[1], self.limits.alpha_max * t)];
            }
            self.record.status[r] = status;
            self.commands[r] = self.applied[r].command();
        }
        let closure = self.closure_ns();
        let rec = &mut *self.record;
        rec.tick = k;
        rec.robots = self.robots as u32;
        rec.flags = if k >= self.last_tick { Record::LAST } else { 0 };
        if let Some(e) = period_error_ns {
            rec.flags |= Record::HAS_PERIOD_ERROR;
            rec.period_error_ns = e;
        }
        if let Some(c) = closure {
            rec.flags |= Record::HAS_CLOSURE;
            rec.closure_ns = c;
        }
        for (r, s) in self.plant.states().iter().enumerate() {
            rec.rows[r] = RecordRow { truth: [s.x, s.y, s.z], command: self.applied[r] };
        }
        out.send(rec)?;
        self.plant.integrate(&self.commands);
        self.waiting_since = Instant::now();
        if k >= self.last_tick {
            self.done = true;
        } else {
            self.k += 1;
        }
        Ok(())
    }
}
