//! The `plant` process: owns the true state of every robot, integrates eq. (1) at T_c, publishes
//! each robot's measurement (and the truth for the sensor), applies each robot's latest command,
//! and records every tick for the launcher's flight log.

use anyhow::Context;
use clap::Parser;
use formation_core::model::{Command, Pose};
use formation_core::plant::{Arrival, Plant, Punctuality};
use formation_core::scenario::{Limits, Scenario, TimingMode};
use formation_ipc::messages::{CommandWire, MAX_ROBOTS, Measurement, Progress, Record, RecordRow, Truth};
use formation_ipc::process::{RunArgs, main_with};
use formation_ipc::transport::{
    self, Inlet, Ipc, Outlet, RECORD_WINDOW, Role, Timer, Topic, announce_ready, command_subscriber, events,
};
use iceoryx2::prelude::*;
use std::process::ExitCode;
use std::time::{Duration, Instant};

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

fn main() -> ExitCode {
    let args = Args::parse();
    main_with("plant", || run(&args))
}

/// Lockstep: how long the plant waits for a robot's command before it counts as lost.
const LOCKSTEP_STALL: Duration = Duration::from_secs(1);
/// How often the plant's watchdog wakes.
const WATCHDOG: Duration = Duration::from_millis(20);
/// Realtime: how often the plant looks for dead processes (a node scan costs about a
/// millisecond; missed deadlines find a dead robot sooner).
const NODE_SCAN: Duration = Duration::from_millis(200);

struct Loop {
    plant: Plant,
    limits: Limits,
    names: Vec<String>,
    lost: Vec<bool>,
    punctuality: Vec<Punctuality>,
    waiting_since: Instant,
    mode: TimingMode,
    period_ns: i64,
    last_tick: u64,
    k: u64,
    robots: usize,
    latest: Vec<Option<CommandWire>>,
    applied: Vec<CommandWire>,
    /// The tick of each robot's newest command dealt with, applied or rejected (`None` before
    /// its first).
    used: Vec<Option<u64>>,
    recorded: Option<u64>,
    record: Box<Record>,
    measurement: Box<Measurement>,
    truth: Box<Truth>,
    z: Vec<Pose>,
    commands: Vec<Command>,
    started_ns: i64,
    done: bool,
}

impl Loop {
    fn new(s: &Scenario) -> Self {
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
    fn resume_from(&mut self, log: &std::path::Path) -> anyhow::Result<()> {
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
    fn publish(&mut self, m: &Outlet<Measurement>, t: &Outlet<Truth>) -> anyhow::Result<()> {
        self.plant.measure(&mut self.z);
        self.measurement.tick = self.k;
        self.measurement.robots = self.robots as u32;
        self.truth.tick = self.k;
        self.truth.robots = self.robots as u32;
        for (r, (z, s)) in self.z.iter().zip(self.plant.states()).enumerate() {
            self.measurement.z[r] = [z.x, z.y, z.z];
            self.measurement.lost[r] = u8::from(self.lost[r]);
            self.measurement.applied[r] = [self.commands[r].x, self.commands[r].y];
            self.truth.s[r] = [s.x, s.y, s.z];
        }
        // The measurement first: whoever the scan (made from the truth) wakes finds the
        // measurement of its tick already here.
        m.send(&self.measurement)?;
        t.send(&self.truth)?;
        Ok(())
    }

    fn poll(&mut self, subs: &[iceoryx2::port::subscriber::Subscriber<Ipc, CommandWire, ()>]) -> anyhow::Result<()> {
        for (r, sub) in subs.iter().enumerate() {
            while let Some(s) = sub.receive().map_err(transport::err("receive command"))? {
                let c = *s.payload();
                // The newest only (a bridge could reorder).
                let newer = self.latest[r].is_none_or(|l| c.tick >= l.tick);
                if c.robot as usize == r && c.tick <= self.k && newer {
                    self.latest[r] = Some(c);
                }
            }
        }
        Ok(())
    }

    /// Lockstep: every robot that is not lost has sent its command of tick k.
    fn have_all(&self) -> bool {
        self.latest.iter().zip(&self.lost).all(|(c, lost)| *lost || c.is_some_and(|c| c.tick == self.k))
    }

    /// Marks robot `r` lost (its commands are replaced by braking) and says so.
    fn lose(&mut self, r: usize, why: &str) {
        if !self.lost[r] {
            self.lost[r] = true;
            tracing::warn!("plant: {} lost at tick {} ({why}); braking it", self.names[r], self.k);
        }
    }

    /// Dead processes among the robots (their nodes are cleaned up on the way).
    fn scan_nodes(&mut self, config: &iceoryx2::config::Config) {
        for name in transport::reap_dead_nodes(config) {
            if let Some(r) = self.names.iter().position(|n| *n == name) {
                self.lose(r, "process died");
            }
        }
    }

    /// Lockstep: a robot that has not answered for [`LOCKSTEP_STALL`] is lost (e.g. stopped).
    fn check_stall(&mut self) {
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
    fn apply(&mut self, r: usize) {
        if let Some(c) = self.latest[r] {
            self.applied[r] = c;
            self.used[r] = Some(c.tick);
        }
    }

    /// A command the plant accepts: finite and within the scenario's limits.
    fn valid(&self, c: &CommandWire) -> bool {
        formation_core::plant::acceptable(&c.command(), &self.limits)
    }

    fn window_open(&self) -> bool {
        self.k < self.recorded.map_or(0, |r| r + 1) + RECORD_WINDOW
    }

    /// Records tick k with the commands that arrived for it (holding the last one of any robot
    /// that missed), integrates to k+1. `excused`: the plant itself published tick k late, so
    /// misses do not count toward a robot being lost (`formation_core::plant::excused`).
    fn finish(&mut self, out: &Outlet<Record>, period_error_ns: Option<i64>, excused: bool) -> anyhow::Result<()> {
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
        let rec = &mut *self.record;
        rec.tick = k;
        rec.robots = self.robots as u32;
        rec.flags = if k >= self.last_tick { Record::LAST } else { 0 };
        if let Some(e) = period_error_ns {
            rec.flags |= Record::HAS_PERIOD_ERROR;
            rec.period_error_ns = e;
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

fn run(args: &Args) -> anyhow::Result<()> {
    let scenario = args.run.scenario()?;
    anyhow::ensure!(scenario.followers.len() < MAX_ROBOTS, "too many robots");
    let config = transport::config(&args.run.run_id)?;
    let node = transport::node(&config, "plant")?;
    let measurement = Outlet::<Measurement>::open(&node, &Topic::Measurement)?;
    let truth = Outlet::<Truth>::open(&node, &Topic::Truth)?;
    let record = Outlet::<Record>::open(&node, &Topic::Record)?;
    let progress = Inlet::<Progress>::open(&node, &Topic::Progress)?;
    let subs = scenario
        .robot_names()
        .iter()
        .map(|n| command_subscriber(&node, n))
        .collect::<Result<Vec<_>, _>>()
        .context("opening the command services")?;
    let commands = transport::listener(&node, events::COMMANDS)?;
    let start = transport::listener(&node, events::START)?;
    let timer = Timer::new()?;
    let watchdog = Timer::new()?;
    announce_ready(&node, Role::Plant)?;

    let ws = transport::waitset()?;
    if !args.no_wait && args.resume_from.is_none() {
        let g = ws.attach_notification(&start).map_err(transport::err("attach start"))?;
        let mut started = false;
        transport::wait_and_process(&ws, |id| {
            if id.has_event_from(&g) {
                started = true;
                return CallbackProgression::Stop;
            }
            CallbackProgression::Continue
        })
        .map_err(transport::err("wait for start"))?;
        drop(g);
        if !started {
            return Ok(()); // terminated before the start
        }
    }

    let mut lp = Loop::new(&scenario);
    if let Some(log) = &args.resume_from {
        lp.resume_from(log)?;
    }
    let g_cmd = ws.attach_notification(&commands).map_err(transport::err("attach commands"))?;
    let g_prog = ws.attach_notification(&progress.listener).map_err(transport::err("attach progress"))?;
    let g_timer = ws.attach_notification(&timer).map_err(transport::err("attach timer"))?;
    let g_watch = ws.attach_notification(&watchdog).map_err(transport::err("attach watchdog"))?;
    watchdog.every(WATCHDOG)?;
    let mut last_scan = Instant::now();
    // Tick k is due at started_ns + k·T. A resumed plant (k > 0) goes on from now: its next
    // tick is one period away, not k periods (which froze the run for as long as it had run).
    lp.started_ns = transport::now_ns() - lp.k as i64 * lp.period_ns;
    // --latency-histogram: tick k's publish time, the last tick whose latency is recorded.
    let mut latency = args.latency_histogram.as_ref().map(|_| formation_ipc::latency::Latency::new());
    let mut published_ns = transport::now_ns();
    let mut latency_tick: Option<u64> = None;
    lp.publish(&measurement, &truth)?;
    if lp.mode == TimingMode::Realtime {
        timer.fire_at(lp.started_ns + (lp.k as i64 + 1) * lp.period_ns)?;
    }
    let mut failure: Option<anyhow::Error> = None;
    let result = transport::wait_and_process(&ws, |id| {
        let mut step = || -> anyhow::Result<()> {
            // Every wake-up drains every listener and reads every input: iceoryx2 0.10 can lose
            // a notification under load (seen on formation/commands in long lockstep runs), and
            // the watchdog then costs one period instead of the run.
            progress.drain_events()?;
            progress.for_each(|p| lp.recorded = Some(lp.recorded.map_or(p.tick, |r| r.max(p.tick))))?;
            commands.try_wait(|_| {}).map_err(transport::err("listen on commands"))?;
            let _ = (&g_prog, &g_cmd);
            if id.has_event_from(&g_watch) {
                watchdog.ack();
                // A process restarted while the plant waits (lockstep, held up by a dead
                // sensor) gets the last measurement and truth within a watchdog period.
                measurement.update_connections()?;
                truth.update_connections()?;
                // Lockstep: only while the plant is held up waiting for a command;
                // realtime: every NODE_SCAN.
                let due = match lp.mode {
                    TimingMode::Lockstep => !lp.done && lp.waiting_since.elapsed() >= WATCHDOG,
                    TimingMode::Realtime => last_scan.elapsed() >= NODE_SCAN,
                };
                if due {
                    last_scan = Instant::now();
                    lp.scan_nodes(&config);
                    if lp.mode == TimingMode::Lockstep {
                        lp.check_stall();
                    }
                }
            }
            if lp.done {
                return Ok(());
            }
            lp.poll(&subs)?;
            if let Some(h) = latency.as_mut() {
                if lp.have_all() && latency_tick != Some(lp.k) {
                    h.record_ns(transport::now_ns() - published_ns);
                    latency_tick = Some(lp.k);
                }
            }
            match lp.mode {
                TimingMode::Lockstep => {
                    // Flow control only when a recorder listens (a hand-started plant may
                    // have none).
                    let recorder = record.subscribers() > 0;
                    while !lp.done && lp.have_all() && (!recorder || lp.window_open()) {
                        lp.finish(&record, None, false)?;
                        if !lp.done {
                            published_ns = transport::now_ns();
                            lp.publish(&measurement, &truth)?;
                        }
                    }
                }
                TimingMode::Realtime => {
                    if id.has_event_from(&g_timer) {
                        timer.ack();
                        let due = lp.started_ns + (lp.k as i64 + 1) * lp.period_ns;
                        let late = transport::now_ns() - due;
                        let excused = formation_core::plant::excused(due - published_ns, lp.period_ns);
                        lp.finish(&record, Some(late), excused)?;
                        if !lp.done {
                            published_ns = transport::now_ns();
                            lp.publish(&measurement, &truth)?;
                            timer.fire_at(due + lp.period_ns)?;
                        }
                    }
                }
            }
            if let (true, Some(path)) = (lp.done, &args.latency_histogram) {
                if let Some(h) = latency.take() {
                    h.write(path)?;
                }
            }
            Ok(())
        };
        formation_ipc::process::keep_going(step(), &mut failure)
    })
    .map_err(transport::err("plant loop"))?;
    if let Some(e) = failure {
        return Err(e);
    }
    let _ = result;
    drop((g_cmd, g_prog, g_timer, g_watch));
    Ok(())
}
