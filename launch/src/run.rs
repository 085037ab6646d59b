//! `formation run`: the whole system as separate processes over iceoryx2.

use anyhow::{Context, bail};
use formation_core::faults::{CRASH_LOOP_BACKOFF_MS, Fault, FaultAction, FaultKind, FaultTarget, FaultTime};
use formation_core::scenario::Scenario;
use formation_ipc::children::{Children, StartFailure, wait_until_ready};
use formation_ipc::messages::{LeaderEvents, MAX_ROBOTS, Progress, Record};
use formation_ipc::ports::RecorderPorts;
use formation_ipc::transport::{self, Role, Sizing, Timer, TransportError, events, ready_id};
use formation_log::flightlog::{
    CorrectionRecord, EndRecord, FORMAT_VERSION, FaultRecord, LogHeader, LogRecord, LogWriter, RowRecord, TickFrame,
};
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use nix::sys::signal::Signal;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Where the process binaries are: next to the running `formation`.
fn bin_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the formation binary")?;
    exe.parent().map(Path::to_path_buf).context("the formation binary has no directory")
}

/// What `formation run` was asked to do.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The loaded scenario (overrides applied).
    pub scenario: Scenario,
    /// Output directory; `runs/<run id>` if none.
    pub out: Option<PathBuf>,
    /// How long every process has to connect.
    pub startup_timeout: Duration,
    /// No progress or summary output.
    pub quiet: bool,
    /// Only this host's share of a `[hosts]` scenario (with its bridge).
    pub host: Option<String>,
    /// The run id; a fresh one if none.
    pub run_id: Option<String>,
    /// Start `formation view` listening here beside the run (the main host only).
    pub view: Option<std::net::SocketAddr>,
}

/// A run that completed.
#[derive(Debug)]
pub struct RunOutcome {
    /// The run id.
    pub run_id: String,
    /// Where its files are.
    pub dir: PathBuf,
    /// Whether this launcher recorded the run (flight log, trajectory): false on a host of a
    /// multi-host run that has no plant.
    pub recorded: bool,
}

/// The launcher's view of the run while it records.
struct Recorder {
    log: LogWriter,
    /// Reused for every tick, so recording does not allocate.
    frame: Option<TickFrame>,
    pending: BTreeMap<u64, Vec<LogRecord>>,
    ticks: u64,
    last_tick: Option<u64>,
    lost: u64,
    done: bool,
}

impl Recorder {
    fn on_record(&mut self, rec: &Record, t: f64) -> anyhow::Result<()> {
        if let Some(last) = self.last_tick {
            if rec.tick <= last {
                return Ok(());
            }
            self.lost += rec.tick - last - 1;
        }
        let n = (rec.robots as usize).min(MAX_ROBOTS);
        let mut f = self.frame.take().unwrap_or(TickFrame {
            tick: 0,
            t: 0.0,
            rows: Vec::with_capacity(n),
            missed: Vec::new(),
            lost: Vec::new(),
            rejected: Vec::new(),
            period_error_ns: None,
        });
        f.tick = rec.tick;
        f.t = t;
        f.rows.clear();
        f.rows.extend(rec.rows[..n].iter().map(|r| {
            let c = &r.command;
            RowRecord { truth: r.truth, estimate: c.estimate, desired: c.desired, command: c.u, l: c.l, phi: c.phi }
        }));
        let flagged = |flag: u8| (0..n).filter(move |&r| rec.status[r] & flag != 0).map(|r| r as u16);
        f.missed.clear();
        f.missed.extend(flagged(Record::MISSED));
        f.lost.clear();
        f.lost.extend(flagged(Record::LOST));
        f.rejected.clear();
        f.rejected.extend(flagged(Record::REJECTED));
        f.period_error_ns = (rec.flags & Record::HAS_PERIOD_ERROR != 0).then_some(rec.period_error_ns);
        let record = LogRecord::Tick(f);
        let written = self.log.write(&record);
        if let LogRecord::Tick(f) = record {
            self.frame = Some(f);
        }
        written?;
        let later = self.pending.split_off(&(rec.tick + 1));
        for (_, recs) in std::mem::replace(&mut self.pending, later) {
            for r in recs {
                self.log.write(&r)?;
            }
        }
        self.ticks += 1;
        self.last_tick = Some(rec.tick);
        if rec.flags & Record::LAST != 0 {
            self.done = true;
        }
        Ok(())
    }

    fn on_events(&mut self, ev: &LeaderEvents) {
        let slot = self.pending.entry(ev.tick).or_default();
        slot.extend(ev.events().map(LogRecord::Ioaa));
        if ev.lambdas > 0 {
            slot.push(LogRecord::Correction(CorrectionRecord {
                tick: ev.tick,
                du: ev.du,
                lambda: ev.lambda[..(ev.lambdas as usize).min(3)].to_vec(),
            }));
        }
    }
}

/// A restarted process that fails again within this time is in a crash loop.
const CRASH_LOOP: Duration = Duration::from_secs(1);

/// What the launcher does about faults: injects them, notices failed children, restarts them.
struct Supervisor {
    policy: formation_core::faults::Supervision,
    injections: Vec<(Fault, f64)>,
    restarts: std::collections::HashMap<String, u32>,
    pending: Vec<(String, Instant)>,
    /// When each restarted process was last started (a crash loop backs off, a process that
    /// had been running does not).
    started: std::collections::HashMap<String, Instant>,
    rng: rand_chacha::ChaCha8Rng,
    followers: Vec<String>,
    log: Vec<FaultRecord>,
}

impl Supervisor {
    fn new(scenario: &Scenario) -> anyhow::Result<Self> {
        use rand::SeedableRng;
        let mut injections = Vec::new();
        for spec in &scenario.supervision.inject {
            let f: Fault = spec.parse().map_err(|e: String| anyhow::anyhow!(e))?;
            let first = match &f {
                Fault::Signal { time: FaultTime::At(t), .. } => *t,
                Fault::Signal { time: FaultTime::Every(p), .. } => *p,
                Fault::Delay { .. } => f64::INFINITY,
            };
            injections.push((f, first));
        }
        Ok(Self {
            policy: scenario.supervision.clone(),
            injections,
            restarts: Default::default(),
            pending: Vec::new(),
            started: Default::default(),
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(scenario.noise.seed ^ 0x5eed),
            followers: scenario.robot_names().into_iter().skip(1).collect(),
            log: Vec::new(),
        })
    }

    /// Extra arguments a process starts with (a delay fault, a lying controller).
    fn extra_args(&self, name: &str) -> Vec<String> {
        self.injections
            .iter()
            .filter_map(|(f, _)| match f {
                Fault::Delay { target, seconds } if target == name => {
                    Some(vec!["--delay-ms".to_string(), (seconds * 1e3).to_string()])
                }
                Fault::Signal { action: FaultAction::Lie, target: FaultTarget::Named(n), time: FaultTime::At(t) }
                    if n == name =>
                {
                    Some(vec!["--lie-at".to_string(), t.to_string()])
                }
                _ => None,
            })
            .flatten()
            .collect()
    }

    /// Fires the injections due at run time `t`.
    fn inject(&mut self, t: f64, children: &Children) {
        use rand::RngExt;
        for i in 0..self.injections.len() {
            let (f, due) = self.injections[i].clone();
            let Fault::Signal { action, target, time } = f else { continue };
            if t < due {
                continue;
            }
            let name = match target {
                FaultTarget::Named(n) => n,
                FaultTarget::RandomFollower => {
                    let alive: Vec<&String> = self.followers.iter().filter(|n| children.running(n)).collect();
                    if alive.is_empty() { String::new() } else { alive[self.rng.random_range(0..alive.len())].clone() }
                }
                FaultTarget::Random => {
                    let all =
                        ["plant", "sensor", "leader"].into_iter().chain(self.followers.iter().map(String::as_str));
                    let alive: Vec<&str> = all.filter(|n| children.running(n)).collect();
                    if alive.is_empty() {
                        String::new()
                    } else {
                        alive[self.rng.random_range(0..alive.len())].to_string()
                    }
                }
            };
            let kind = FaultKind::from(action);
            let sig = match action {
                FaultAction::Kill => Signal::SIGKILL,
                FaultAction::Stop => Signal::SIGSTOP,
                FaultAction::Cont => Signal::SIGCONT,
                FaultAction::Lie => {
                    // The follower was started with --lie-at and lies by itself.
                    self.log.push(FaultRecord { robot: name, kind, at: t });
                    self.injections[i].1 = f64::INFINITY;
                    continue;
                }
            };
            if !name.is_empty() && children.signal(&name, sig) {
                tracing::warn!("t = {t:.2} s: injected {kind} into {name}");
                self.log.push(FaultRecord { robot: name, kind, at: t });
            }
            self.injections[i].1 = match time {
                FaultTime::Every(p) => due + p,
                FaultTime::At(_) => f64::INFINITY,
            };
        }
    }

    /// Starts again, at run time `t`, every process whose restart backoff is over: its stale
    /// iceoryx2 resources go first so it can open its services again; `program` gives its
    /// binary and arguments.
    fn restart_due(
        &mut self,
        t: f64,
        children: &mut Children,
        config: &iceoryx2::config::Config,
        mut program: impl FnMut(&Self, &str) -> anyhow::Result<(&'static str, Vec<String>)>,
    ) -> anyhow::Result<()> {
        let now = Instant::now();
        let (due, later): (Vec<_>, Vec<_>) = self.pending.drain(..).partition(|(_, at)| *at <= now);
        self.pending = later;
        for (name, _) in due {
            transport::reap_dead_nodes(config);
            let (bin, args) = program(self, &name)?;
            children.spawn(&name, &bin_dir()?.join(bin), &args)?;
            self.started.insert(name.clone(), Instant::now());
            tracing::info!("t = {t:.2} s: restarted {name}");
            self.log.push(FaultRecord { robot: name, kind: FaultKind::Restart, at: t });
        }
        Ok(())
    }

    /// A child ended at run time `t`: note it and maybe schedule its restart.
    fn exited(&mut self, name: &str, status: std::process::ExitStatus, t: f64) -> anyhow::Result<()> {
        tracing::warn!("t = {t:.2} s: {name} ended ({status})");
        self.log.push(FaultRecord { robot: name.to_string(), kind: FaultKind::Exit, at: t });
        let n = self.restarts.entry(name.to_string()).or_default();
        let restart =
            self.policy.restart == formation_core::faults::RestartPolicy::OnFailure && *n < self.policy.max_restarts;
        if name == "plant" && !restart {
            bail!("the plant ended at t = {t:.2} s ({status}); the run cannot go on without it");
        }
        if restart {
            *n += 1;
            // Without a `backoff_ms`, a process that had run for CRASH_LOOP since its last
            // start is started again at once (a leader's followers brake meanwhile: a 200 ms
            // wait made a leader kill cost 2.6 s of formation instead of under 1 s), one that
            // failed sooner after a wait, so a crash loop does not spin.
            let now = Instant::now();
            let looping = self.started.get(name).is_some_and(|s| now.duration_since(*s) < CRASH_LOOP);
            let ms = self.policy.backoff_ms.unwrap_or(if looping { CRASH_LOOP_BACKOFF_MS } else { 0 });
            let wait = Duration::from_millis(ms);
            self.pending.push((name.to_string(), now + wait));
        }
        Ok(())
    }
}

/// Runs the scenario as processes; returns once every child is reaped and the namespace is gone.
pub fn run(opts: RunOptions) -> anyhow::Result<RunOutcome> {
    let scenario = opts.scenario;
    let global_id = opts.run_id.clone().unwrap_or_else(transport::new_run_id);
    // A host of a multi-host run has an iceoryx2 namespace of its own (hosts may share a
    // machine's shared memory); its bridge carries what crosses hosts.
    let place = match (&opts.host, &scenario.hosts) {
        (Some(h), Some(hosts)) => Some(Placement {
            run_id: global_id.clone(),
            host: h.clone(),
            processes: hosts.host(h).map_err(anyhow::Error::msg)?.processes.clone(),
            main: hosts.main_host() == h,
        }),
        (Some(h), None) => bail!("--host {h}: the scenario has no [hosts] section"),
        (None, _) => None,
    };
    let run_id = match &place {
        Some(p) => formation_core::hosts::local_run_id(&global_id, &p.host),
        None => global_id.clone(),
    };
    transport::check_run_id(&run_id)?;
    let dir = opts.out.unwrap_or_else(|| PathBuf::from("runs").join(&run_id));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let scenario_path = dir.join("scenario.toml");
    std::fs::write(&scenario_path, scenario.to_toml())
        .with_context(|| format!("cannot write {}", scenario_path.display()))?;
    std::fs::write(dir.join("run-id"), format!("{run_id}\n")).context("writing run-id")?;
    // For the stock iox2 tools: `cd DIR && iox2 service list` sees this run's services.
    std::fs::create_dir_all(dir.join("config")).context("creating config/")?;
    std::fs::write(dir.join("config").join("iceoryx2.toml"), transport::config_toml(&run_id)?)
        .context("writing config/iceoryx2.toml")?;
    let result = record_run(
        &scenario,
        &run_id,
        &dir,
        &scenario_path,
        Settings { startup_timeout: opts.startup_timeout, quiet: opts.quiet, view: opts.view },
        place.as_ref(),
    );
    // Whatever happened, the namespace goes (the children are reaped by now).
    let cleanup = transport::remove_namespace(&run_id);
    let outcome = result?;
    cleanup.with_context(|| format!("removing the iceoryx2 files of run {run_id}"))?;
    Ok(outcome)
}

/// Where this launcher's share of a multi-host run is.
#[derive(Debug, Clone)]
pub struct Placement {
    /// The run id every host shares (Zenoh keys).
    pub run_id: String,
    /// This host.
    pub host: String,
    /// The processes on it.
    pub processes: Vec<String>,
    /// It runs the plant (and so records).
    pub main: bool,
}

/// How `record_run` starts and reports.
#[derive(Debug, Clone, Copy)]
struct Settings {
    startup_timeout: Duration,
    quiet: bool,
    view: Option<std::net::SocketAddr>,
}

/// The name of the viewer among the launcher's children: not part of the run (no fault, no
/// restart, the run goes on without it).
const VIEWER: &str = "view";

/// How long the run waits for its viewer to attach before it starts without it.
const VIEWER_WAIT: Duration = Duration::from_secs(10);

fn record_run(
    scenario: &Scenario,
    run_id: &str,
    dir: &Path,
    scenario_path: &Path,
    settings: Settings,
    place: Option<&Placement>,
) -> anyhow::Result<RunOutcome> {
    let Settings { startup_timeout, quiet, view } = settings;
    let config = transport::config(run_id)?;
    let node = transport::node(&config, "launcher")?;
    let RecorderPorts { records, leader_events, progress, ready, start, timer } =
        RecorderPorts::open(&node, Sizing::of(scenario)?)?;

    let names = scenario.robot_names();
    let common = |extra: &[String]| -> Vec<String> {
        let mut v = vec!["--run-id".to_string(), run_id.to_string(), "--scenario".to_string()];
        v.push(scenario_path.display().to_string());
        v.extend_from_slice(extra);
        v
    };
    let mut sup = Supervisor::new(scenario)?;
    let mut children = Children::prefixed(Some(dir.join("logs")));
    let here = |p: &str| place.is_none_or(|pl| pl.processes.iter().any(|x| x == p));
    let bridge_name = place.map(|p| format!("bridge-{}", p.host));
    // The binary and arguments of each process (also for restarts).
    let program = |sup: &Supervisor, name: &str, restart: bool| -> (&'static str, Vec<String>) {
        if let (Some(b), Some(pl)) = (&bridge_name, place) {
            if name == b {
                let stats = dir.join(format!("{b}.json")).display().to_string();
                let args = [
                    "--run-id",
                    &pl.run_id,
                    "--scenario",
                    &scenario_path.display().to_string(),
                    "--host",
                    &pl.host,
                    "--stats",
                    &stats,
                ];
                return ("formation-bridge", args.iter().map(|s| s.to_string()).collect());
            }
        }
        let (bin, extra) = match names.iter().position(|n| n == name) {
            Some(0) => ("leader", Vec::new()),
            Some(i) => {
                let mut v = vec!["--slot".to_string(), i.to_string()];
                if restart {
                    v.push("--resume".into());
                }
                // Only a follower takes a delay or a lie (faults::Fault).
                v.extend(sup.extra_args(name));
                ("follower", v)
            }
            None if name == "plant" => ("plant", Vec::new()),
            None => ("obstacle-sensor", Vec::new()),
        };
        (bin, common(&extra))
    };
    // The main host (or a single-host run) waits for every process, remote ones through the
    // bridge; another host waits for its own.
    let waits_for = |p: &str| place.is_none_or(|pl| pl.main) || here(p);
    let mut expected: Vec<(EventId, String)> = Vec::new();
    let roles = [("plant", Role::Plant), ("sensor", Role::Sensor)]
        .into_iter()
        .map(|(n, r)| (n.to_string(), r))
        .chain(names.iter().enumerate().map(|(i, n)| (n.clone(), Role::Robot(i))));
    if let Some(b) = &bridge_name {
        let (bin, args) = program(&sup, b, false);
        children.spawn(b, &bin_dir()?.join(bin), &args)?;
    }
    for (name, role) in roles {
        if here(&name) {
            let (bin, args) = program(&sup, &name, false);
            children.spawn(&name, &bin_dir()?.join(bin), &args)?;
        }
        if waits_for(&name) {
            expected.push((ready_id(role), name));
        }
    }

    // Wait until every process has opened its ports.
    let started = wait_until_ready(&ready, &timer, &mut children, &mut expected, startup_timeout)?;
    if let Err(why) = started {
        let f = match why {
            StartFailure::Exited { name, status } => format!("{name} exited during start-up ({status})"),
            StartFailure::Interrupted => "interrupted during start-up".to_string(),
            StartFailure::Missing(missing) => {
                // Remote ones: say where they should be and what to check.
                let remote: Vec<String> = match (place, &scenario.hosts) {
                    (Some(_), Some(hosts)) => missing
                        .iter()
                        .filter(|m| !here(m))
                        .filter_map(|m| hosts.host_of(m).map(|h| format!("{m} on host {h}")))
                        .collect(),
                    _ => Vec::new(),
                };
                let hint = if remote.is_empty() {
                    String::new()
                } else {
                    format!(
                        " ({}: is `formation run ... --host HOST --run-id {}` running there, can its bridge \
                         reach this one, and is its certificate signed by the run's CA?)",
                        remote.join(", "),
                        place.map_or("", |p| p.run_id.as_str())
                    )
                };
                format!("{} did not come up within {:.1} s{hint}", missing.join(", "), startup_timeout.as_secs_f64())
            }
        };
        children.stop_all(Duration::from_secs(2));
        bail!("run {run_id}: {f}");
    }
    let ws = transport::waitset()?;

    if let Some(pl) = place.filter(|p| !p.main) {
        return host_loop(
            HostLoop { run_id, dir, pl, config: &config, timer: &timer, ws: &ws, quiet },
            &mut sup,
            &mut children,
            &|s, n| program(s, n, true),
        );
    }

    let header = LogHeader {
        format_version: FORMAT_VERSION,
        run_id: run_id.to_string(),
        mode: scenario.timing.mode,
        scenario_toml: scenario.to_toml(),
        robots: names.clone(),
        started_unix_ms: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64),
    };
    if let Some(addr) = view {
        // Started once every process is up, before the first tick; it attaches like `top`.
        let args = ["view", run_id, "--scenario", &scenario_path.display().to_string(), "--listen", &addr.to_string()]
            .map(String::from);
        let exe = std::env::current_exe().context("locating the formation binary")?;
        children.spawn(VIEWER, &exe, &args)?;
        // The viewer shows the run from its first tick: the plant starts once it announces
        // that it reads the records. A lockstep run of a few seconds was over before a viewer
        // on a loaded machine had attached, and it showed nothing.
        let mut viewer = vec![(ready_id(Role::Viewer), VIEWER.to_string())];
        match wait_until_ready(&ready, &timer, &mut children, &mut viewer, VIEWER_WAIT)? {
            Ok(()) => {}
            Err(StartFailure::Exited { name, status }) if name == VIEWER => {
                tracing::warn!("the viewer ended before the run started ({status}); the run goes on without it");
            }
            Err(StartFailure::Missing(_)) => {
                tracing::warn!("the viewer did not attach within {VIEWER_WAIT:?}; the run starts without it");
            }
            Err(StartFailure::Exited { name, status }) => {
                children.stop_all(Duration::from_secs(2));
                bail!("run {run_id}: {name} exited during start-up ({status})");
            }
            Err(StartFailure::Interrupted) => {
                children.stop_all(Duration::from_secs(2));
                bail!("run {run_id}: interrupted during start-up");
            }
        }
    }
    let log_path = dir.join("flight.log");
    let log = LogWriter::create(&log_path, &header).with_context(|| format!("creating {}", log_path.display()))?;
    let mut rec =
        Recorder { log, frame: None, pending: BTreeMap::new(), ticks: 0, last_tick: None, lost: 0, done: false };
    let total = scenario.ticks() + 1;
    let bar = crate::progress::bar(&scenario.name, "ticks", total, quiet);
    let started = Instant::now();
    start.notify().map_err(|error| TransportError::Notify { topic: events::START.into(), error })?;
    timer.every(Duration::from_millis(10))?;
    let mut last_progress = Instant::now();

    let g_rec = transport::attach(&ws, "records", &records.listener)?;
    let g_ev = transport::attach(&ws, "leader events", &leader_events.listener)?;
    let g_timer = transport::attach(&ws, "timer", &timer)?;
    let mut failure: Option<anyhow::Error> = None;
    let mut buf = Box::new(Record::ZERO);
    let result = transport::wait_and_process(&ws, "recording the run", |id| {
        let mut step = || -> anyhow::Result<()> {
            // Every wake-up (the 10 ms timer included) reads both inputs: a lost notification
            // must not hold the plant at its flow-control window.
            let _ = (&g_ev, &g_rec);
            {
                leader_events.drain_events()?;
                leader_events.for_each(|e| rec.on_events(e))?;
            }
            {
                records.drain_events()?;
                let mut last = None;
                let mut err = None;
                records.for_each_into(&mut buf, |r| {
                    if err.is_none() {
                        err = rec.on_record(r, scenario.time(r.tick)).err();
                    }
                    last = Some(r.tick);
                })?;
                if let Some(e) = err {
                    return Err(e);
                }
                if let Some(t) = last {
                    progress.send(&Progress { tick: t })?;
                }
            }
            if id.has_event_from(&g_timer) {
                timer.ack();
                let now_t = rec.last_tick.map_or(0.0, |k| scenario.time(k));
                while let Some((name, st)) = children.exited() {
                    if name == VIEWER {
                        tracing::warn!("t = {now_t:.2} s: the viewer ended ({st}); the run goes on without it");
                        continue;
                    }
                    sup.exited(&name, st, now_t)?;
                }
                sup.inject(now_t, &children);
                sup.restart_due(now_t, &mut children, &config, |sup, name| {
                    if name == "plant" {
                        // The new plant resumes from the last tick in the log.
                        rec.log.flush()?;
                        Ok(("plant", common(&["--resume-from".to_string(), log_path.display().to_string()])))
                    } else if name == "leader" {
                        // The new leader replays the log to where its predecessor was.
                        rec.log.flush()?;
                        let (bin, mut args) = program(sup, name, true);
                        args.extend(["--resume-from".to_string(), log_path.display().to_string()]);
                        Ok((bin, args))
                    } else {
                        Ok(program(sup, name, true))
                    }
                })?;
                for f in sup.log.drain(..) {
                    rec.log.write(&LogRecord::Fault(f))?;
                }
                if let Some(bar) = bar.as_ref().filter(|_| last_progress.elapsed() >= Duration::from_millis(100)) {
                    last_progress = Instant::now();
                    bar.set_position(rec.ticks);
                }
            }
            Ok(())
        };
        match step() {
            Ok(()) if rec.done => CallbackProgression::Stop,
            Ok(()) => CallbackProgression::Continue,
            Err(e) => {
                failure = Some(e);
                CallbackProgression::Stop
            }
        }
    });
    drop((g_rec, g_ev, g_timer));
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    let wall = started.elapsed().as_secs_f64();
    let (completed, reason) = match (&result, &failure) {
        (_, Some(e)) => (false, format!("{e:#}")),
        (Ok(WaitSetRunResult::StopRequest), None) if rec.done => (true, "completed".to_string()),
        (Ok(WaitSetRunResult::Interrupt), None) => (false, "interrupted (SIGINT)".to_string()),
        (Ok(WaitSetRunResult::TerminationRequest), None) => (false, "terminated (SIGTERM)".to_string()),
        (Ok(_), None) => (false, "stopped".to_string()),
        (Err(e), None) => (false, format!("{e:#}")),
    };
    // Anything the leader reported after the last record still goes in the log.
    for (_, recs) in std::mem::take(&mut rec.pending) {
        for r in recs {
            rec.log.write(&r)?;
        }
    }
    rec.log.write(&LogRecord::End(EndRecord { ticks: rec.ticks, reason: reason.clone(), wall_time_s: wall }))?;
    rec.log.finish().with_context(|| format!("writing {}", log_path.display()))?;
    let mut cpu = children.cpu_seconds();
    if let Ok(u) = nix::sys::resource::getrusage(nix::sys::resource::UsageWho::RUSAGE_SELF) {
        let secs = |t: nix::sys::time::TimeVal| t.tv_sec() as f64 + t.tv_usec() as f64 * 1e-6;
        cpu.push(("launcher".to_string(), secs(u.user_time()) + secs(u.system_time())));
    }
    children.stop_all(Duration::from_secs(3));
    drop(children);
    let lost = rec.lost;

    crate::report::write_run_outputs(&log_path, dir, scenario, lost, cpu, quiet)?;
    if !completed {
        bail!("run {run_id} did not complete: {reason} (partial results in {})", dir.display());
    }
    Ok(RunOutcome { run_id: run_id.to_string(), dir: dir.to_path_buf(), recorded: true })
}

/// The binary and arguments that (re)start a process.
type Program<'a> = dyn Fn(&Supervisor, &str) -> (&'static str, Vec<String>) + 'a;

/// What a host without the plant needs while it runs its share.
struct HostLoop<'a> {
    run_id: &'a str,
    dir: &'a Path,
    pl: &'a Placement,
    config: &'a iceoryx2::config::Config,
    timer: &'a Timer,
    ws: &'a iceoryx2::waitset::WaitSet<transport::Ipc>,
    quiet: bool,
}

/// A host of a multi-host run that has no plant: supervises its processes and its bridge until
/// the bridge reports that the main host ended the run (it exits with status 0), or until
/// SIGINT/SIGTERM. Its run directory has the logs and the bridge's counts (`bridge-HOST.json`).
fn host_loop(
    h: HostLoop<'_>,
    sup: &mut Supervisor,
    children: &mut Children,
    program: &Program<'_>,
) -> anyhow::Result<RunOutcome> {
    let bridge = format!("bridge-{}", h.pl.host);
    if !h.quiet {
        eprintln!(
            "host {} of run {}: {} up; waiting for the main host to end the run (Ctrl-C stops this host)",
            h.pl.host,
            h.pl.run_id,
            h.pl.processes.join(", ")
        );
    }
    let started = Instant::now();
    h.timer.every(Duration::from_millis(10))?;
    let g_timer = transport::attach(h.ws, "timer", h.timer)?;
    let mut ended = false;
    let mut failure: Option<anyhow::Error> = None;
    let mut faults = Vec::new();
    let result = transport::wait_and_process(h.ws, "supervising this host", |_| {
        h.timer.ack();
        let mut step = || -> anyhow::Result<()> {
            let t = started.elapsed().as_secs_f64();
            while let Some((name, st)) = children.exited() {
                if name == bridge && st.success() {
                    ended = true;
                    return Ok(());
                }
                sup.exited(&name, st, t)?;
            }
            sup.inject(t, children);
            sup.restart_due(t, children, h.config, |sup, name| Ok(program(sup, name)))?;
            faults.append(&mut sup.log);
            Ok(())
        };
        match step() {
            Ok(()) if ended => CallbackProgression::Stop,
            Ok(()) => CallbackProgression::Continue,
            Err(e) => {
                failure = Some(e);
                CallbackProgression::Stop
            }
        }
    });
    drop(g_timer);
    children.stop_all(Duration::from_secs(3));
    let reason = match (&result, &failure) {
        (_, Some(e)) => format!("{e:#}"),
        _ if ended => "completed".to_string(),
        (Ok(WaitSetRunResult::Interrupt), None) => "interrupted (SIGINT)".to_string(),
        (Ok(WaitSetRunResult::TerminationRequest), None) => "terminated (SIGTERM)".to_string(),
        (Ok(_), None) => "stopped".to_string(),
        (Err(e), None) => format!("{e:#}"),
    };
    let summary = serde_json::json!({
        "run_id": h.pl.run_id,
        "host": h.pl.host,
        "processes": h.pl.processes,
        "reason": reason,
        "wall_time_s": started.elapsed().as_secs_f64(),
        "faults": faults.iter().map(|f| serde_json::json!({"process": f.robot, "kind": f.kind, "at": f.at})).collect::<Vec<_>>(),
    });
    let path = h.dir.join("host-summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    if !ended {
        bail!("host {} of run {} did not complete: {reason} (logs in {})", h.pl.host, h.run_id, h.dir.display());
    }
    Ok(RunOutcome { run_id: h.run_id.to_string(), dir: h.dir.to_path_buf(), recorded: false })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::ExitStatusExt;

    fn supervisor(set: &[&str]) -> Supervisor {
        let mut o = vec!["supervision.restart=on-failure".to_string()];
        o.extend(set.iter().map(|s| s.to_string()));
        Supervisor::new(&Scenario::load("paper-part1", &o).unwrap()).unwrap()
    }

    fn wait_of(s: &Supervisor) -> Duration {
        s.pending.last().unwrap().1.saturating_duration_since(Instant::now())
    }

    #[test]
    fn a_process_that_was_running_restarts_at_once_and_a_crash_loop_backs_off() {
        let killed = std::process::ExitStatus::from_raw(9);
        let mut s = supervisor(&[]);
        s.exited("leader", killed, 4.0).unwrap();
        assert_eq!(wait_of(&s), Duration::ZERO);
        // Restarted just now and dead again: a crash loop.
        s.pending.clear();
        s.started.insert("leader".into(), Instant::now());
        s.exited("leader", killed, 4.1).unwrap();
        let w = wait_of(&s);
        assert!(w > Duration::from_millis(CRASH_LOOP_BACKOFF_MS - 50), "{w:?}");
        // An explicit backoff_ms is always waited.
        let mut s = supervisor(&["supervision.backoff_ms=100"]);
        s.exited("f1", killed, 6.0).unwrap();
        assert!(wait_of(&s) > Duration::from_millis(50));
    }
}
