//! One real run: `formation run paper-part3 --mode lockstep --quiet --set duration=D`, with the
//! release binaries next to this executable, its processes' CPU time sampled from `/proc`.

use crate::procs::{self, Children};
use anyhow::Context;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// How often the processes of a real run are sampled (the `/proc` times count in 10 ms ticks).
const SAMPLE_EVERY: Duration = Duration::from_millis(10);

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
}

/// A directory removed when dropped.
struct TempDir(PathBuf);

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
fn sample(pid: u32, stall: Duration, stop: &mpsc::Receiver<()>) -> Samples {
    let hz = procs::clock_ticks();
    let mut s = Samples::default();
    let mut last_sum = f64::NAN;
    let mut last_change = Instant::now();
    let mut terminated_at: Option<Instant> = None;
    loop {
        if let Some(c) = procs::proc_cpu_s(pid, hz) {
            s.formation_last = c;
            let kids = procs::children_of(pid);
            let mut sum = 0.0;
            for k in &kids {
                if let Some(c) = procs::proc_cpu_s(*k, hz) {
                    let e = s.kids.entry(*k).or_insert_with(|| (procs::label_of(*k), 0.0));
                    if !is_role(&e.0) {
                        // First seen between fork and exec (the launcher's argv) or without argv.
                        e.0 = procs::label_of(*k);
                    }
                    e.1 = c;
                    sum += c;
                }
            }
            if !kids.is_empty() && terminated_at.is_none() {
                s.formation_with_children = c;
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
    let exe = std::env::current_exe().context("locating formation-floor")?;
    exe.parent().map(Path::to_path_buf).context("formation-floor has no directory")
}

/// Runs the real system once for `duration` simulated seconds; a run that makes no progress
/// for `stall` is terminated and reported as stalled.
pub fn run(bin_dir: &Path, duration: f64, n: usize, stall: Duration) -> anyhow::Result<RealOutcome> {
    let formation = bin_dir.join("formation");
    anyhow::ensure!(
        formation.exists(),
        "{} is missing: build the workspace (`cargo build --release --workspace`)",
        formation.display()
    );
    let dir = TempDir(std::env::temp_dir().join(format!("formation-floor-{}-real{n}", std::process::id())));
    let _ = std::fs::remove_dir_all(&dir.0);
    let args: Vec<String> = ["run", "paper-part3", "--mode", "lockstep", "--quiet", "--set"]
        .iter()
        .map(|s| s.to_string())
        .chain([format!("duration={duration}"), "--out".to_string(), dir.0.display().to_string()])
        .collect();
    let cpu0 = procs::reaped_children_cpu_s()?;
    let t0 = Instant::now();
    let mut children = Children::default();
    children.spawn("formation", &formation, &args)?;
    let pid = children.procs[0].pid();
    let (tx, rx) = mpsc::channel();
    let sampler = std::thread::spawn(move || sample(pid, stall, &rx));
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
                anyhow::ensure!(missed == 0, "the real run missed {missed} commands in lockstep");
            }
            (v["run_id"].as_str().unwrap_or("?").to_string(), ticks, wall_s)
        }
        // Killed before it could write its summary.
        (Err(_), true) => ("?".to_string(), 0, f64::NAN),
        (Err(e), false) => return Err(anyhow::anyhow!("{e:#}")),
    };
    if samples.stalled {
        // Keep what it wrote (flight log, partial summary) for a look.
        let kept = std::env::temp_dir().join(format!("formation-floor-stalled-{run_id}"));
        if std::fs::rename(&dir.0, &kept).is_ok() {
            eprintln!("formation-floor: the stalled real run's directory is kept in {}", kept.display());
        }
    }

    let mut cpu: Vec<(String, f64)> = samples.kids.into_values().collect();
    if let Some((name, _)) = cpu.iter().find(|(l, _)| !is_role(l)) {
        eprintln!("formation-floor: a child of formation was not recognised ({name})");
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
    })
}

#[cfg(test)]
mod tests {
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
