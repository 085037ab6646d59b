//! One floor run: this executable re-executed as plant, sensor, leader and one process per
//! follower in a fresh namespace, and the recorder in this process, as `formation run` records
//! (same ports, same ready/start handshake, same acks), minus the flight log.

use crate::procs::{self, Children, StartFailure};
use crate::roles::{RoleKind, robot_names};
use anyhow::{Context, bail};
use formation_ipc::messages::{LeaderEvents, Progress, Record};
use formation_ipc::ports::RecorderPorts;
use formation_ipc::transport::{self, Role, Sizing, TransportError, events, ready_id};
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use std::path::Path;
use std::time::{Duration, Instant};

/// Removes a run's namespace when dropped (declare it before anything that holds a port of
/// the run, so it goes last).
struct Namespace(String);

impl Drop for Namespace {
    fn drop(&mut self) {
        if let Err(e) = transport::remove_namespace(&self.0) {
            eprintln!("formation-bench: removing the namespace of run {}: {e}", self.0);
        }
    }
}

/// A file removed when dropped.
pub struct TempFile(pub std::path::PathBuf);

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// What one floor run measured.
#[derive(Debug, Clone)]
pub struct FloorOutcome {
    /// Its namespace.
    pub run_id: String,
    /// Ticks recorded.
    pub ticks: u64,
    /// From the start event to the last record, as `formation run` times it (s).
    pub wall_s: f64,
    /// CPU seconds per process (`/proc/<pid>/stat`, read after the last tick while they idle),
    /// then `recorder` (this thread, getrusage).
    pub cpu: Vec<(String, f64)>,
    /// CPU seconds of all of them from getrusage: the reaped children plus the recorder thread.
    pub total_cpu_s: f64,
    /// No record came for the stall time: the run was stopped; `ticks` is how far it got.
    pub stalled: bool,
    /// The plant's loop-closure latency (none if the run stalled).
    pub latency: Option<formation_ipc::latency::Latency>,
    /// VmRSS of the roles and this process after the last tick (kB).
    pub rss_kb_total: u64,
    /// The run's /dev/shm files after the last tick (bytes).
    pub shm_bytes: u64,
}

/// Runs one floor run of `ticks` ticks with `followers` followers; `exe` is this executable. A
/// run with no record for `stall` is stopped and reported as stalled.
pub fn run(
    exe: &Path,
    followers: usize,
    ticks: u64,
    startup_timeout: Duration,
    stall: Duration,
) -> anyhow::Result<FloorOutcome> {
    // The id is used as it comes: the listeners' socket paths hold it twice and are near the
    // 108-byte limit. It changes every millisecond; wait for a fresh one if it is taken.
    let mut run_id = transport::new_run_id();
    while transport::root_dir(&run_id).exists() {
        std::thread::sleep(Duration::from_millis(1));
        run_id = transport::new_run_id();
    }
    let _ns = Namespace(run_id.clone());
    let children0 = procs::reaped_children_cpu_s()?;
    let r = record(exe, &run_id, followers, ticks, startup_timeout, stall)
        .with_context(|| format!("floor run {run_id}"))?;
    let children1 = procs::reaped_children_cpu_s()?;
    let mut cpu = r.cpu;
    cpu.push(("recorder".to_string(), r.recorder_cpu_s));
    let total_cpu_s = children1 - children0 + r.recorder_cpu_s;
    Ok(FloorOutcome {
        run_id,
        ticks: r.ticks,
        wall_s: r.wall_s,
        cpu,
        total_cpu_s,
        stalled: r.stalled,
        latency: r.latency,
        rss_kb_total: r.rss_kb_total,
        shm_bytes: r.shm_bytes,
    })
}

/// What [`record`] returns.
struct Recorded {
    wall_s: f64,
    ticks: u64,
    cpu: Vec<(String, f64)>,
    recorder_cpu_s: f64,
    stalled: bool,
    latency: Option<formation_ipc::latency::Latency>,
    rss_kb_total: u64,
    shm_bytes: u64,
}

/// Spawns the roles, records the run and reaps them.
fn record(
    exe: &Path,
    run_id: &str,
    followers: usize,
    ticks: u64,
    startup_timeout: Duration,
    stall: Duration,
) -> anyhow::Result<Recorded> {
    let cpu0 = procs::thread_cpu_s()?;
    let config = transport::config(run_id)?;
    let node = transport::node(&config, "launcher")?;
    let RecorderPorts { records, leader_events, progress, ready, start, timer } =
        RecorderPorts::open(&node, Sizing::followers(followers)?)?;
    let latency_path = std::env::temp_dir().join(format!("formation-bench-{run_id}-latency.json"));
    let _latency_file = TempFile(latency_path.clone());

    let common = |role: RoleKind, index: usize| -> Vec<String> {
        [
            "--role",
            role.as_str(),
            "--run-id",
            run_id,
            "--index",
            &index.to_string(),
            "--followers",
            &followers.to_string(),
            "--role-ticks",
            &ticks.to_string(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let mut children = Children::default();
    let mut expected: Vec<(EventId, String)> = Vec::new();
    let mut plant_args = common(RoleKind::Plant, 0);
    plant_args.extend(["--latency-file".to_string(), latency_path.display().to_string()]);
    children.spawn("plant", exe, &plant_args)?;
    expected.push((ready_id(Role::Plant), "plant".into()));
    children.spawn("sensor", exe, &common(RoleKind::Sensor, 0))?;
    expected.push((ready_id(Role::Sensor), "sensor".into()));
    children.spawn("leader", exe, &common(RoleKind::Leader, 0))?;
    expected.push((ready_id(Role::Robot(0)), "leader".into()));
    for (i, name) in robot_names(followers).iter().enumerate().skip(1) {
        children.spawn(name, exe, &common(RoleKind::Follower, i))?;
        expected.push((ready_id(Role::Robot(i)), name.clone()));
    }

    match procs::wait_until_ready(&ready, &timer, &mut children, &mut expected, startup_timeout)? {
        Ok(()) => {}
        Err(StartFailure::Exited { name, status }) => bail!("{name} exited during start-up ({status})"),
        Err(StartFailure::Missing(m)) => bail!("{} did not come up within {startup_timeout:?}", m.join(", ")),
        Err(StartFailure::Interrupted) => bail!("interrupted during start-up"),
    }
    let ws = transport::waitset()?;

    let mut got = 0u64;
    let mut last_tick: Option<u64> = None;
    let mut done = false;
    let mut stalled = false;
    let mut last_seen = Instant::now();
    let started = Instant::now();
    start.notify().map_err(|error| TransportError::Notify { topic: events::START.into(), error })?;
    timer.every(Duration::from_millis(100))?;
    let g_rec = transport::attach(&ws, "records", &records.listener)?;
    let g_ev = transport::attach(&ws, "leader events", &leader_events.listener)?;
    let g_timer = transport::attach(&ws, "timer", &timer)?;
    let mut failure: Option<anyhow::Error> = None;
    let mut buf = Box::new(Record::ZERO);
    let mut ev = Box::new(LeaderEvents::ZERO);
    let result = transport::wait_and_process(&ws, "recording the run", |id| {
        let mut step = || -> anyhow::Result<()> {
            if id.has_event_from(&g_ev) {
                leader_events.drain_events()?;
                leader_events.for_each(|e| *ev = *e)?;
            }
            if id.has_event_from(&g_rec) {
                records.drain_events()?;
                let mut last = None;
                let mut err = None;
                records.for_each_into(&mut buf, |r| {
                    if last_tick.is_some_and(|l| r.tick <= l) {
                        return;
                    }
                    if r.tick != last_tick.map_or(0, |l| l + 1) && err.is_none() {
                        err =
                            Some(anyhow::anyhow!("record of tick {} after {:?}: records were lost", r.tick, last_tick));
                    }
                    got += 1;
                    last_tick = Some(r.tick);
                    done |= r.flags & Record::LAST != 0;
                    last = Some(r.tick);
                })?;
                if let Some(e) = err {
                    return Err(e);
                }
                if let Some(t) = last {
                    last_seen = Instant::now();
                    progress.send(&Progress { tick: t })?;
                }
            }
            if id.has_event_from(&g_timer) {
                timer.ack();
                if let Some((name, st)) = children.exited() {
                    bail!("{name} exited during the run ({st})");
                }
                if last_seen.elapsed() > stall {
                    stalled = true;
                }
            }
            Ok(())
        };
        match step() {
            Ok(()) if done || stalled => CallbackProgression::Stop,
            Ok(()) => CallbackProgression::Continue,
            Err(e) => {
                failure = Some(e);
                CallbackProgression::Stop
            }
        }
    });
    let wall = started.elapsed().as_secs_f64();
    let recorder_cpu = procs::thread_cpu_s()? - cpu0;
    drop((g_rec, g_ev, g_timer));
    if let Some(e) = failure {
        return Err(e);
    }
    match result? {
        WaitSetRunResult::StopRequest if done || stalled => {}
        r => bail!("recording ended early ({r:?}) after {got} ticks"),
    }
    anyhow::ensure!(stalled || got == ticks, "recorded {got} ticks of {ticks}");

    // Every role has handled its last tick (or is stuck) and idles in its WaitSet: its CPU time
    // is final.
    let hz = procs::clock_ticks();
    let cpu =
        children.procs().iter().map(|p| (p.name.clone(), procs::proc_cpu_s(p.pid(), hz).unwrap_or(f64::NAN))).collect();
    let rss_kb_total = children.procs().iter().filter_map(|p| procs::rss_kb(p.pid())).sum::<u64>()
        + procs::rss_kb(std::process::id()).unwrap_or(0);
    let shm_bytes = procs::shm_bytes(run_id);
    let st = children.stop_all(Duration::from_secs(3));
    if !stalled {
        procs::check_statuses(&st)?;
    }
    let latency = if stalled { None } else { Some(formation_ipc::latency::Latency::read(&latency_path)?) };
    Ok(Recorded {
        wall_s: wall,
        ticks: got,
        cpu,
        recorder_cpu_s: recorder_cpu,
        stalled,
        latency,
        rss_kb_total,
        shm_bytes,
    })
}
