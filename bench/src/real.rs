//! One real run: `formation run SCENARIO --mode lockstep|realtime --quiet --set duration=D`,
//! with the binaries next to this executable, its processes' CPU time sampled from `/proc`.

use crate::procs::{self, Children};
use anyhow::Context;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// How often the processes of a real run are sampled. Each sample reads two `/proc` files per
/// process and lists /dev/shm: at N = 64 every 10 ms that was 14 000 file reads a second on the
/// machine whose chain it measures (the `/proc` times count in 10 ms ticks anyway).
const SAMPLE_EVERY: Duration = Duration::from_millis(100);

/// How long after every process is there the steady window starts (start-up done).
const SETTLE: Duration = Duration::from_secs(1);

/// What one real run measured.
#[derive(Debug, Clone)]
pub struct RealOutcome {
    /// Its run id (from its run directory).
    pub run_id: String,
    /// Ticks recorded (`summary.json → timing.ticks`).
    pub ticks: u64,
    /// From the start event to the last record (`summary.json → timing.wall_time_s`).
    pub wall_s: f64,
    /// The whole `formation run` process, start-up and output included (s).
    pub process_wall_s: f64,
    /// CPU seconds per process: its last `/proc/<pid>/stat` sample before it ended; `recorder`
    /// is `formation` at the last sample while its children were alive.
    pub cpu: Vec<(String, f64)>,
    /// `formation`'s own CPU including writing trajectory.csv and summary.json afterwards.
    pub formation_cpu_s: f64,
    /// CPU seconds of `formation` and all its children from getrusage (the whole command).
    pub total_cpu_s: f64,
    /// The run stopped making progress and was terminated; `ticks` is how far it got.
    pub stalled: bool,
    /// The plant's loop-closure latency (with `latency`, unless stalled).
    pub latency: Option<formation_ipc::latency::Latency>,
    /// The largest sum of VmRSS of `formation` and its children seen in one sample (kB).
    pub rss_kb_total: u64,
    /// The largest total size of the run's /dev/shm files seen in one sample (bytes).
    pub shm_bytes: u64,
    /// Processes of the run: `formation` and its children (at most seen in one sample).
    pub processes: usize,
    /// Realtime runs: the plant's tick timing from the flight log.
    pub realtime: Option<RealtimeFigures>,
    /// The CPU of the steady part of the run (start-up and teardown left out), if it lasted
    /// long enough to have one.
    pub steady: Option<SteadyCpu>,
}

/// CPU over the steady part of a run: from [`SETTLE`] after every process was there to the
/// last sample before the first one ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SteadyCpu {
    /// The window's length (s).
    pub seconds: f64,
    /// CPU seconds of the whole tree (formation and its children) in it.
    pub tree_s: f64,
    /// CPU seconds of the follower processes in it.
    pub followers_s: f64,
}

impl SteadyCpu {
    /// From samples `(time s, tree CPU s, followers' CPU s, processes)`.
    fn of(series: &[(f64, f64, f64, usize)]) -> Option<Self> {
        let most = series.iter().map(|s| s.3).max()?;
        let first = series.iter().position(|s| s.3 == most)?;
        let from = series[first..].iter().position(|s| s.0 >= series[first].0 + SETTLE.as_secs_f64())? + first;
        let to = series[from..].iter().position(|s| s.3 < most).map_or(series.len(), |i| i + from) - 1;
        let (a, b) = (series[from], series[to]);
        (b.0 - a.0 >= SETTLE.as_secs_f64()).then_some(SteadyCpu {
            seconds: b.0 - a.0,
            tree_s: b.1 - a.1,
            followers_s: b.2 - a.2,
        })
    }
}

/// The timing of a realtime run, from its flight log (every tick's `period_error_ns`: how
/// late the plant woke after its absolute deadline) and summary (deadline misses).
#[derive(Debug, Clone)]
pub struct RealtimeFigures {
    /// |actual tick period − T| of consecutive ticks (ns in the histogram).
    pub period_error: formation_ipc::latency::Latency,
    /// How late the plant woke after each deadline (ns in the histogram).
    pub wakeup_late: formation_ipc::latency::Latency,
    /// Commands not there at their tick, summed over the robots (`summary.json`).
    pub deadline_misses: u64,
}

/// How `formation run` is to tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// As fast as the chain goes.
    Lockstep,
    /// At 1/T on absolute deadlines.
    Realtime,
}

impl Mode {
    fn as_str(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
    }
}

/// The period error and wake-up lateness of every tick of the flight log at `path`.
fn realtime_figures(path: &Path, deadline_misses: u64) -> anyhow::Result<RealtimeFigures> {
    use formation_log::flightlog::LogRecord;
    let log = formation_log::flightlog::read_log(path).with_context(|| format!("reading {}", path.display()))?;
    let mut f = RealtimeFigures {
        period_error: formation_ipc::latency::Latency::new(),
        wakeup_late: formation_ipc::latency::Latency::new(),
        deadline_misses,
    };
    let mut prev: Option<(u64, i64)> = None;
    for r in &log.records {
        if let LogRecord::Tick(t) = r {
            if let Some(e) = t.period_error_ns {
                f.wakeup_late.record_ns(e);
                if let Some((_, pe)) = prev.filter(|(pk, _)| t.tick == pk + 1) {
                    f.period_error.record_ns((e - pe).abs());
                }
                prev = Some((t.tick, e));
            }
        }
    }
    anyhow::ensure!(!f.wakeup_late.is_empty(), "{}: no tick has a period error (not a realtime run?)", path.display());
    Ok(f)
}

/// A directory removed when dropped.
pub(crate) struct TempDir(pub(crate) PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[derive(Debug, Default)]
struct Samples {
    /// pid → (label, last CPU seconds).
    kids: BTreeMap<u32, (String, f64)>,
    formation_last: f64,
    formation_with_children: f64,
    /// The run made no progress for the stall time and was terminated.
    stalled: bool,
    /// Largest VmRSS sum of formation and its children in one sample (kB).
    rss_kb_max: u64,
    /// Largest /dev/shm use of the run in one sample (bytes).
    shm_max: u64,
    /// Most processes (formation and its children) seen in one sample.
    procs_max: usize,
    /// Every sample: (s since the first, tree CPU s, followers' CPU s, processes).
    series: Vec<(f64, f64, f64, usize)>,
}

/// Whether `label` names a process of the run.
fn is_role(label: &str) -> bool {
    matches!(label, "plant" | "sensor" | "leader")
        || label.strip_prefix('f').is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

fn signal(pid: u32, sig: Signal) {
    if let Ok(p) = i32::try_from(pid) {
        let _ = kill(Pid::from_raw(p), sig);
    }
}

/// Samples `pid` and its children every [`SAMPLE_EVERY`] until `stop` says so (or hangs up).
///
/// A lockstep run keeps its processes busy; if their CPU time stands still for `stall` while
/// they are alive, the run is stuck (every process blocked in its WaitSet): `formation` gets
/// SIGTERM (it then stops its children and writes its partial results), and if it is still
/// there `stall` later, it and its children get SIGKILL.
fn sample(pid: u32, out: &Path, stall: Duration, stop: &mpsc::Receiver<()>) -> Samples {
    let hz = procs::clock_ticks();
    let mut run_id: Option<String> = None;
    let mut s = Samples::default();
    let mut last_sum = f64::NAN;
    let mut last_change = Instant::now();
    let mut terminated_at: Option<Instant> = None;
    let t0 = Instant::now();
    loop {
        if let Some(c) = procs::proc_cpu_s(pid, hz) {
            s.formation_last = c;
            let kids = procs::children_of(pid);
            let (mut sum, mut followers) = (0.0, 0.0);
            for k in &kids {
                if let Some(c) = procs::proc_cpu_s(*k, hz) {
                    let e = s.kids.entry(*k).or_insert_with(|| (procs::label_of(*k), 0.0));
                    if !is_role(&e.0) {
                        // First seen between fork and exec (the launcher's argv) or without argv.
                        e.0 = procs::label_of(*k);
                    }
                    e.1 = c;
                    sum += c;
                    if e.0.starts_with('f') && is_role(&e.0) {
                        followers += c;
                    }
                }
            }
            s.series.push((t0.elapsed().as_secs_f64(), c + sum, followers, kids.len() + 1));
            if !kids.is_empty() && terminated_at.is_none() {
                s.formation_with_children = c;
            }
            let rss: u64 = std::iter::once(pid).chain(kids.iter().copied()).filter_map(procs::rss_kb).sum();
            s.rss_kb_max = s.rss_kb_max.max(rss);
            s.procs_max = s.procs_max.max(kids.len() + 1);
            if run_id.is_none() {
                run_id = std::fs::read_to_string(out.join("run-id")).ok().map(|t| t.trim().to_string());
            }
            if let Some(id) = &run_id {
                s.shm_max = s.shm_max.max(procs::shm_bytes(id));
            }
            if kids.is_empty() || sum != last_sum {
                last_sum = sum;
                last_change = Instant::now();
            } else if terminated_at.is_none() && last_change.elapsed() > stall {
                s.stalled = true;
                terminated_at = Some(Instant::now());
                signal(pid, Signal::SIGTERM);
            }
            if terminated_at.is_some_and(|t| t.elapsed() > stall) {
                for k in &kids {
                    signal(*k, Signal::SIGKILL);
                }
                signal(pid, Signal::SIGKILL);
            }
        }
        match stop.recv_timeout(SAMPLE_EVERY) {
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            _ => return s,
        }
    }
}

/// The directory of this executable, where the release binaries are.
pub fn bin_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating formation-bench")?;
    exe.parent().map(Path::to_path_buf).context("formation-bench has no directory")
}

/// The binaries `formation run` starts, next to `formation`.
const PROCESS_BINARIES: [&str; 5] = ["formation", "leader", "follower", "obstacle-sensor", "formation-bridge"];

/// A copy of the binary directory in which `plant` is a script that runs the real plant with
/// `--latency-histogram FILE` (`formation run` starts the processes next to its own
/// executable, and `/proc/self/exe` of a hard link is the link). Removed when dropped.
pub(crate) struct LatencyBinDir {
    pub(crate) dir: TempDir,
    pub(crate) histogram: PathBuf,
}

impl LatencyBinDir {
    pub(crate) fn new(bin_dir: &Path, n: usize) -> anyhow::Result<Self> {
        use std::os::unix::fs::PermissionsExt;
        let dir = TempDir(bin_dir.join(format!(".formation-bench-{}-bin{n}", std::process::id())));
        let _ = std::fs::remove_dir_all(&dir.0);
        std::fs::create_dir_all(&dir.0).with_context(|| format!("creating {}", dir.0.display()))?;
        for b in PROCESS_BINARIES {
            let from = bin_dir.join(b);
            let to = dir.0.join(b);
            if std::fs::hard_link(&from, &to).is_err() {
                std::fs::copy(&from, &to).with_context(|| format!("copying {} to {}", from.display(), to.display()))?;
            }
        }
        let histogram = dir.0.join("latency.json");
        let plant = bin_dir.join("plant");
        anyhow::ensure!(plant.exists(), "{} is missing", plant.display());
        let quote = |p: &Path| format!("'{}'", p.display().to_string().replace('\'', "'\\''"));
        let script = format!("#!/bin/sh\nexec {} --latency-histogram {} \"$@\"\n", quote(&plant), quote(&histogram));
        let path = dir.0.join("plant");
        std::fs::write(&path, script).with_context(|| format!("writing {}", path.display()))?;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755))?;
        Ok(Self { dir, histogram })
    }
}

/// Runs the real system once for `duration` simulated seconds on `scenario` (a name or a
/// file) in `mode`; a run that makes no progress for `stall` is terminated and reported as
/// stalled. With `latency`, the plant measures the loop-closure latency (see
/// [`LatencyBinDir`]). `set`: more `--set KEY=VALUE` overrides. Lockstep runs must not miss a
/// command; realtime runs report their misses.
#[allow(clippy::too_many_arguments)]
pub fn run(
    bin_dir: &Path,
    scenario: &str,
    mode: Mode,
    duration: f64,
    n: usize,
    stall: Duration,
    latency: bool,
    set: &[String],
) -> anyhow::Result<RealOutcome> {
    for b in PROCESS_BINARIES.iter().chain(&["plant"]) {
        let p = bin_dir.join(b);
        anyhow::ensure!(
            p.exists(),
            "{} is missing: build the workspace (`cargo build --release --workspace`)",
            p.display()
        );
    }
    let wrapped = if latency { Some(LatencyBinDir::new(bin_dir, n)?) } else { None };
    let formation = wrapped.as_ref().map_or_else(|| bin_dir.join("formation"), |w| w.dir.0.join("formation"));
    let dir = TempDir(std::env::temp_dir().join(format!("formation-bench-{}-real{n}", std::process::id())));
    let _ = std::fs::remove_dir_all(&dir.0);
    let args: Vec<String> = ["run", scenario, "--mode", mode.as_str(), "--quiet", "--no-plots", "--set"]
        .iter()
        .map(|s| s.to_string())
        .chain([format!("duration={duration}")])
        .chain(set.iter().flat_map(|kv| ["--set".to_string(), kv.clone()]))
        .chain(["--out".to_string(), dir.0.display().to_string()])
        .collect();
    let cpu0 = procs::reaped_children_cpu_s()?;
    let t0 = Instant::now();
    let mut children = Children::default();
    children.spawn("formation", &formation, &args)?;
    let pid = children.procs()[0].pid();
    let (tx, rx) = mpsc::channel();
    let out = dir.0.clone();
    let sampler = std::thread::spawn(move || sample(pid, &out, stall, &rx));
    let waited = children.wait_all();
    let process_wall_s = t0.elapsed().as_secs_f64();
    drop(tx);
    let samples = sampler.join().map_err(|_| anyhow::anyhow!("the sampler thread panicked"))?;
    let total_cpu_s = procs::reaped_children_cpu_s()? - cpu0;
    let waited = waited?;
    if !samples.stalled {
        procs::check_statuses(&waited).context("formation run")?;
    }

    let summary_path = dir.0.join("summary.json");
    let summary = std::fs::read_to_string(&summary_path)
        .with_context(|| format!("reading {}", summary_path.display()))
        .and_then(|text| {
            serde_json::from_str::<serde_json::Value>(&text)
                .with_context(|| format!("parsing {}", summary_path.display()))
        });
    let mut missed_total = 0;
    let (run_id, ticks, wall_s) = match (&summary, samples.stalled) {
        (Ok(v), stalled) => {
            let t = &v["timing"];
            let ticks = t["ticks"].as_u64().context("summary.json: no timing.ticks")?;
            let wall_s = t["wall_time_s"].as_f64().context("summary.json: no timing.wall_time_s")?;
            if !stalled {
                let lost = t["lost_records"].as_u64().unwrap_or(0);
                anyhow::ensure!(lost == 0, "the real run lost {lost} records");
                let missed: u64 =
                    t["deadline_misses"].as_object().map_or(0, |m| m.values().filter_map(|x| x.as_u64()).sum());
                anyhow::ensure!(
                    mode == Mode::Realtime || missed == 0,
                    "the real run missed {missed} commands in lockstep"
                );
                missed_total = missed;
            }
            (v["run_id"].as_str().unwrap_or("?").to_string(), ticks, wall_s)
        }
        // Killed before it could write its summary.
        (Err(_), true) => ("?".to_string(), 0, f64::NAN),
        (Err(e), false) => return Err(anyhow::anyhow!("{e:#}")),
    };
    if samples.stalled {
        // Keep what it wrote (flight log, partial summary) for a look.
        let kept = std::env::temp_dir().join(format!("formation-bench-stalled-{run_id}"));
        if std::fs::rename(&dir.0, &kept).is_ok() {
            eprintln!("formation-bench: the stalled real run's directory is kept in {}", kept.display());
        }
    }

    let realtime = match mode {
        Mode::Realtime if !samples.stalled => Some(realtime_figures(&dir.0.join("flight.log"), missed_total)?),
        _ => None,
    };
    let latency = match &wrapped {
        Some(w) if !samples.stalled => Some(formation_ipc::latency::Latency::read(&w.histogram)?),
        _ => None,
    };
    let steady = SteadyCpu::of(&samples.series);
    let rss_kb_total = samples.rss_kb_max;
    let shm_bytes = samples.shm_max;
    let mut cpu: Vec<(String, f64)> = samples.kids.into_values().collect();
    if let Some((name, _)) = cpu.iter().find(|(l, _)| !is_role(l)) {
        eprintln!("formation-bench: a child of formation was not recognised ({name})");
    }
    cpu.push(("recorder".to_string(), samples.formation_with_children));
    Ok(RealOutcome {
        run_id,
        ticks,
        wall_s,
        process_wall_s,
        cpu,
        formation_cpu_s: samples.formation_last,
        total_cpu_s,
        stalled: samples.stalled,
        latency,
        rss_kb_total,
        shm_bytes,
        processes: samples.procs_max,
        realtime,
        steady,
    })
}

#[cfg(test)]
mod tests {
    use super::SteadyCpu;

    #[test]
    fn the_steady_window_leaves_out_start_up_and_teardown() {
        // 0.5 s of start-up at 2 CPU s/s with 3 processes, then 5 processes at 0.2 CPU s/s
        // (0.1 of it the followers') for 4 s, then teardown.
        let mut series = vec![(0.0, 0.0, 0.0, 1), (0.25, 0.5, 0.0, 3)];
        for i in 0..=40 {
            let t = 0.5 + 0.1 * i as f64;
            series.push((t, 1.0 + 0.2 * (t - 0.5), 0.1 * (t - 0.5), 5));
        }
        series.push((4.6, 2.5, 0.5, 4));
        let s = SteadyCpu::of(&series).unwrap();
        assert!((s.seconds - 3.0).abs() < 1e-9, "{s:?}");
        assert!((s.tree_s - 0.6).abs() < 1e-9 && (s.followers_s - 0.3).abs() < 1e-9, "{s:?}");
        // Too short to have a steady part.
        assert_eq!(SteadyCpu::of(&series[..15]), None);
    }

    #[test]
    fn roles() {
        for r in ["plant", "sensor", "leader", "f1", "f12"] {
            assert!(super::is_role(r), "{r}");
        }
        for r in ["formation", "?", "f", "fx", "follower"] {
            assert!(!super::is_role(r), "{r}");
        }
    }
}
