//! The sections of `formation-bench`: loop-closure latency of the real system against the
//! floor and the Unix-socket baseline, the realtime tick timing, scaling with the followers,
//! the criterion micro-benchmarks; and their JSON, Markdown and PNG output.

use crate::real::{self, Mode, RealOutcome};
use crate::{Cli, floor, micro, plot, uds};
use anyhow::Context;
use formation_core::scenario::Scenario;
use formation_ipc::latency::{Latency, Percentiles};
use formation_ipc::messages::MAX_ROBOTS;
use serde::Serialize;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Most followers `--scaling` takes (the services are sized for `MAX_ROBOTS` robots).
pub const MAX_FOLLOWERS: usize = formation_core::scenario::MAX_FOLLOWERS;

/// Longest realtime run the options take (s).
const MAX_REALTIME_S: f64 = 3600.0;

/// What the options come to, checked before anything starts.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Sections to run.
    pub latency: bool,
    /// A realtime paper-part3 run.
    pub realtime: bool,
    /// The two-host run and its all-local twin.
    pub remote: bool,
    /// Seconds of each of them.
    pub remote_s: f64,
    /// Scaling over `followers`.
    pub scaling: bool,
    /// The criterion benches.
    pub micro: bool,
    /// Ticks of each lockstep latency run.
    pub ticks: u64,
    /// Runs of each chain.
    pub repeat: usize,
    /// Seconds of the realtime run.
    pub realtime_s: f64,
    /// The realtime run again with this SCHED_FIFO priority, right after it.
    pub priority: Option<u8>,
    /// Follower counts of the scaling runs.
    pub followers: Vec<usize>,
    /// Lockstep ticks of each scaling run.
    pub scaling_ticks: u64,
    /// Seconds of each scaling realtime run.
    pub scaling_realtime_s: f64,
    /// Short criterion runs.
    pub quick: bool,
}

fn seconds(flag: &str, s: f64) -> anyhow::Result<f64> {
    anyhow::ensure!(
        s.is_finite() && (0.1..=MAX_REALTIME_S).contains(&s),
        "{flag} {s}: give 0.1 to {MAX_REALTIME_S} seconds"
    );
    Ok(s)
}

/// Checks the options; bad input is an error here, before any process starts.
pub fn plan(cli: &Cli) -> anyhow::Result<Plan> {
    let q = cli.quick;
    let any = cli.latency || cli.realtime || cli.scaling || cli.micro || cli.remote;
    let remote_s = seconds("--remote-seconds", cli.remote_seconds.unwrap_or(if q { 10.0 } else { 60.0 }))?;
    let ticks = cli.ticks.unwrap_or(if q { 3000 } else { 20000 });
    let repeat = cli.repeat.unwrap_or(if q { 1 } else { 5 });
    let realtime_s = seconds("--realtime-seconds", cli.realtime_seconds.unwrap_or(if q { 10.0 } else { 120.0 }))?;
    let scaling_ticks = cli.scaling_ticks.unwrap_or(if q { 500 } else { 3000 });
    let scaling_realtime_s =
        seconds("--scaling-realtime-seconds", cli.scaling_realtime_seconds.unwrap_or(if q { 5.0 } else { 10.0 }))?;
    let mut followers = cli
        .followers_list
        .clone()
        .unwrap_or_else(|| if q { vec![1, 4, 16, 64] } else { vec![1, 2, 4, 8, 16, 32, 64, 128] });
    anyhow::ensure!(ticks >= 1, "--ticks must be at least 1");
    anyhow::ensure!(scaling_ticks >= 1, "--scaling-ticks must be at least 1");
    anyhow::ensure!(repeat >= 1, "--repeat must be at least 1");
    anyhow::ensure!(!followers.is_empty(), "--followers-list is empty");
    let limit = MAX_FOLLOWERS.min(MAX_ROBOTS - 1);
    for &n in &followers {
        anyhow::ensure!(
            (1..=limit).contains(&n),
            "--followers-list: {n} followers: give 1 to {limit} (the services are sized for {MAX_ROBOTS} robots)"
        );
    }
    anyhow::ensure!(
        (1..=limit).contains(&cli.followers),
        "--followers: {} followers: give 1 to {limit}",
        cli.followers
    );
    anyhow::ensure!(cli.startup_timeout.is_finite() && cli.startup_timeout > 0.0, "--startup-timeout must be > 0");
    anyhow::ensure!(cli.stall.is_finite() && cli.stall > 0.0, "--stall must be > 0");
    anyhow::ensure!(!(cli.micro && cli.no_micro), "--micro and --no-micro contradict each other");
    followers.sort_unstable();
    followers.dedup();
    for &n in &followers {
        Scenario::from_toml(&wedge_scenario(n), &format!("the wedge of {n} followers"), &[])
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    Ok(Plan {
        latency: cli.latency || !any,
        realtime: cli.realtime || !any,
        scaling: cli.scaling || !any,
        micro: cli.micro || (!any && !cli.no_micro),
        remote: cli.remote || !any,
        remote_s,
        ticks,
        repeat,
        realtime_s,
        priority: cli.priority,
        followers,
        scaling_ticks,
        scaling_realtime_s,
        quick: q,
    })
}

/// The machine: nproc, CPU model, kernel, load average.
pub fn machine() -> Value {
    let nproc = std::thread::available_parallelism().map_or(0, |n| n.get());
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find_map(|l| l.strip_prefix("model name").map(|v| v.trim_start_matches([' ', '\t', ':']).to_string()))
        })
        .unwrap_or_default();
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap_or_default().trim().to_string();
    json!({ "nproc": nproc, "model_name": model, "kernel": kernel, "load_average_start": load_average() })
}

/// The 1, 5 and 15 minute load averages.
fn load_average() -> Vec<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .unwrap_or_default()
        .split_whitespace()
        .take(3)
        .filter_map(|v| v.parse().ok())
        .collect()
}

fn percentiles_json(p: &Percentiles) -> Value {
    json!({
        "p50_us": p.p50_us, "p90_us": p.p90_us, "p99_us": p.p99_us,
        "p999_us": p.p999_us, "max_us": p.max_us, "samples": p.samples,
    })
}

/// A scenario file of paper-part1 with `n` followers on a wedge behind the leader.
pub fn wedge_scenario(n: usize) -> String {
    formation_core::scenario::wedge("paper-part1", n, std::f64::consts::FRAC_PI_2)
}

/// A file removed when dropped.
struct TempPath(PathBuf);

impl Drop for TempPath {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Progress on stderr, with the time since the start.
struct Progress(Instant);

impl Progress {
    fn say(&self, what: &str) {
        eprintln!("[{:>7.1} s] {what}", self.0.elapsed().as_secs_f64());
    }
}

/// One follower count of the scaling section.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct ScalingRow {
    /// Followers N.
    pub followers: usize,
    /// Processes of the realtime run (formation, plant, sensor, leader, N followers).
    pub processes: usize,
    /// Lockstep ticks per second of the real system (paper-part1, N followers on a wedge).
    pub lockstep_ticks_per_s: f64,
    /// Its wall time per tick (µs).
    pub lockstep_us_per_tick: f64,
    /// Its loop-closure p99 (µs).
    pub loop_p99_us: Option<f64>,
    /// CPU of its processes over its wall time (%, 100 = one core).
    pub lockstep_cpu_percent: f64,
    /// Lockstep ticks per second of the floor with N followers.
    pub floor_ticks_per_s: f64,
    /// The floor's loop-closure p99 (µs).
    pub floor_loop_p99_us: Option<f64>,
    /// Lockstep ticks per second of the Unix-socket baseline with N followers (the same chain,
    /// each payload bincode-encoded and copied to every reader).
    #[serde(default)]
    pub uds_ticks_per_s: Option<f64>,
    /// The baseline's loop-closure p99 (µs).
    #[serde(default)]
    pub uds_loop_p99_us: Option<f64>,
    /// Deadline misses of the realtime run (summed over the robots).
    pub realtime_misses: u64,
    /// Ticks of the realtime run.
    pub realtime_ticks: u64,
    /// The realtime run's tick period error p99 (µs).
    pub realtime_period_error_p99_us: f64,
    /// The realtime run's loop-closure p99 (µs): none since the scaling section's realtime runs
    /// stopped timing it (a plant that times it wakes on every command; see `real_run`).
    pub realtime_loop_p99_us: Option<f64>,
    /// CPU of the realtime run's process tree over its wall time (%, 100 = one core).
    pub cpu_percent: f64,
    /// The realtime run's steady CPU (start-up and teardown left out; %, 100 = one core).
    #[serde(default)]
    pub steady_cpu_percent: Option<f64>,
    /// The realtime run's steady whole-tree CPU per follower per tick (µs).
    #[serde(default)]
    pub cpu_us_per_follower_tick: Option<f64>,
    /// The realtime run's steady CPU of one follower process per tick (µs).
    #[serde(default)]
    pub follower_cpu_us_per_tick: Option<f64>,
    /// Largest VmRSS sum of the realtime run's processes in one sample (MB).
    pub rss_mb_total: f64,
    /// That over the processes (MB).
    pub rss_mb_per_process: f64,
    /// Largest /dev/shm use of the realtime run (MB).
    pub shm_mb: f64,
    /// The floor's VmRSS sum (MB).
    pub floor_rss_mb_total: f64,
    /// The floor's /dev/shm use (MB).
    pub floor_shm_mb: f64,
}

/// The realtime section's figures.
#[derive(Debug)]
struct RealtimeResult {
    period_error: Percentiles,
    wakeup_late: Percentiles,
    loop_closure: Option<Percentiles>,
    misses: u64,
    ticks: u64,
    seconds: f64,
    cpu_percent: f64,
}

/// Everything measured, for the JSON, the Markdown and the plot.
#[derive(Debug, Default)]
struct Results {
    /// loop, floor, uds.
    latency: Option<[Percentiles; 3]>,
    realtime: Option<RealtimeResult>,
    /// The same run at SCHED_FIFO priority P, right after it.
    realtime_priority: Option<(u8, RealtimeResult)>,
    scaling: Vec<ScalingRow>,
    /// CPU of one wake-up from a 10 ms sleep on this machine (µs, p50 of 5 rounds).
    wake_floor_us: Option<f64>,
    micro: Option<(BTreeMap<String, f64>, Option<String>)>,
    /// The two-host run and the all-local loop closure of the same scenario.
    remote: Option<(crate::remote::RemoteOutcome, Option<Percentiles>, f64)>,
}

/// The CPU one wake-up costs on this machine: a thread that does nothing but sleep 10 ms,
/// 100 times, timed from its own `/proc/thread-self/schedstat` (ns of CPU, not jiffies).
/// The least a process woken once per tick can cost per tick; on a VM it includes the exit
/// from the idle halt and the cold caches after 10 ms away. Median of 5 rounds, in µs.
fn wake_floor_us() -> anyhow::Result<f64> {
    const WAKES: u32 = 100;
    let cpu_ns = || -> anyhow::Result<u64> {
        let t =
            std::fs::read_to_string("/proc/thread-self/schedstat").context("reading /proc/thread-self/schedstat")?;
        t.split_whitespace().next().and_then(|v| v.parse().ok()).context("parsing /proc/thread-self/schedstat")
    };
    let mut rounds = Vec::new();
    for _ in 0..5 {
        let a = cpu_ns()?;
        for _ in 0..WAKES {
            std::thread::sleep(Duration::from_millis(10));
        }
        rounds.push((cpu_ns()? - a) as f64 / f64::from(WAKES) / 1e3);
    }
    rounds.sort_by(f64::total_cmp);
    Ok(rounds[2])
}

fn cpu_sum(c: &[(String, f64)]) -> f64 {
    c.iter().map(|c| c.1).filter(|c| c.is_finite()).sum()
}

/// A real run that must not stall. With `timed` its plant times the loop closure (`plant
/// --latency-histogram`): a realtime plant that does wakes on every robot's command (to see when
/// the last is in); one that does not, as in `formation run`, wakes only at its deadlines. The
/// scaling section's realtime runs are the latter: what is measured there is the system as it
/// is run.
#[allow(clippy::too_many_arguments)]
fn real_run(
    bin_dir: &Path,
    scenario: &str,
    mode: Mode,
    duration: f64,
    tag: usize,
    stall: Duration,
    timed: bool,
    set: &[String],
) -> anyhow::Result<RealOutcome> {
    let r = real::run(bin_dir, scenario, mode, duration, tag, stall, timed, set)?;
    anyhow::ensure!(!r.stalled, "real run {} ({scenario}, {mode:?}) stalled after {} ticks", r.run_id, r.ticks);
    Ok(r)
}

/// A floor run, done again (up to 3 times) if it stalls (kept from before the floor's plant had
/// the real plant's 20 ms watchdog, which now bounds what a notification iceoryx2 loses costs).
fn floor_run(
    exe: &Path,
    followers: usize,
    ticks: u64,
    startup: Duration,
    stall: Duration,
    p: &Progress,
) -> anyhow::Result<floor::FloorOutcome> {
    for attempt in 1..=3 {
        let f = floor::run(exe, followers, ticks, startup, stall)?;
        if !f.stalled {
            return Ok(f);
        }
        p.say(&format!(
            "floor, {followers} followers: STALLED after {} ticks (run {}), attempt {attempt}",
            f.ticks, f.run_id
        ));
    }
    anyhow::bail!("floor runs with {followers} followers stalled 3 times")
}

/// `--plot-from JSON --plot PNG`: draws the scaling plot of a JSON file written earlier.
fn replot(json: &Path, cli: &Cli) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(json).with_context(|| format!("reading {}", json.display()))?;
    let v: Value = serde_json::from_str(&text).with_context(|| format!("parsing {}", json.display()))?;
    let rows: Vec<ScalingRow> =
        serde_json::from_value(v["scaling"].clone()).with_context(|| format!("{}: no scaling rows", json.display()))?;
    let path = cli.plot.clone().unwrap_or_else(|| json.with_extension("png"));
    plot::scaling(&path, &rows)?;
    eprintln!("plot: {}", path.display());
    Ok(())
}

/// Runs the sections of the plan.
pub fn main(cli: &Cli) -> anyhow::Result<()> {
    if let Some(json) = &cli.plot_from {
        return replot(json, cli);
    }
    let plan = plan(cli)?;
    let p = Progress(Instant::now());
    let startup = Duration::from_secs_f64(cli.startup_timeout);
    let stall = Duration::from_secs_f64(cli.stall);
    let exe = std::env::current_exe().context("locating formation-bench")?;
    let bin_dir = real::bin_dir()?;
    let base = Scenario::load("paper-part3", &[]).map_err(|e| anyhow::anyhow!("{e}"))?;
    let lockstep_duration = |ticks: u64| (ticks as f64 * base.period * 1e6).round() / 1e6;
    let mut res = Results::default();
    let mut machine = machine();
    p.say(&format!("formation-bench: machine {machine}; plan {plan:?}"));

    if plan.latency {
        let (mut floor_l, mut loop_l, mut uds_l) = (Latency::new(), Latency::new(), Latency::new());
        for n in 1..=plan.repeat {
            if !cli.floor_only {
                p.say(&format!("latency {n}/{}: loop (formation run paper-part3, {} ticks)", plan.repeat, plan.ticks));
                let r = real_run(
                    &bin_dir,
                    "paper-part3",
                    Mode::Lockstep,
                    lockstep_duration(plan.ticks),
                    n,
                    stall,
                    true,
                    &[],
                )?;
                p.say(&format!("  {} ticks in {:.3} s (run {})", r.ticks, r.wall_s, r.run_id));
                if let Some(l) = &r.latency {
                    loop_l.merge(l);
                }
            }
            p.say(&format!("latency {n}/{}: floor ({} followers)", plan.repeat, cli.followers));
            let f = floor_run(&exe, cli.followers, plan.ticks, startup, stall, &p)?;
            p.say(&format!("  {} ticks in {:.3} s (run {})", f.ticks, f.wall_s, f.run_id));
            if let Some(l) = &f.latency {
                floor_l.merge(l);
            }
            p.say(&format!("latency {n}/{}: uds", plan.repeat));
            let u = uds::run(&exe, cli.followers, plan.ticks, n, stall)?;
            p.say(&format!("  {} ticks in {:.3} s", u.ticks, u.wall_s));
            uds_l.merge(&u.latency);
        }
        res.latency = Some([loop_l.percentiles(), floor_l.percentiles(), uds_l.percentiles()]);
    }

    if plan.realtime {
        let priorities = std::iter::once(None).chain(plan.priority.map(Some));
        for priority in priorities {
            let set: Vec<String> = priority.iter().map(|p| format!("timing.priority={p}")).collect();
            let at = priority.map_or("normal scheduling".to_string(), |p| format!("SCHED_FIFO priority {p}"));
            p.say(&format!("realtime: formation run paper-part3 --mode realtime, {} s, {at}", plan.realtime_s));
            let r = real_run(&bin_dir, "paper-part3", Mode::Realtime, plan.realtime_s, 0, stall, true, &set)?;
            let rt = r.realtime.as_ref().context("the realtime run has no timing")?;
            p.say(&format!("  {} ticks, {} deadline misses (run {})", r.ticks, rt.deadline_misses, r.run_id));
            let result = RealtimeResult {
                period_error: rt.period_error.percentiles(),
                wakeup_late: rt.wakeup_late.percentiles(),
                loop_closure: r.latency.as_ref().map(Latency::percentiles),
                misses: rt.deadline_misses,
                ticks: r.ticks,
                seconds: plan.realtime_s,
                cpu_percent: cpu_sum(&r.cpu) / r.wall_s * 100.0,
            };
            match priority {
                None => res.realtime = Some(result),
                Some(p) => res.realtime_priority = Some((p, result)),
            }
        }
    }

    if plan.remote {
        p.say(&format!("remote: paper-part3 realtime {} s all on one host", plan.remote_s));
        let local = real_run(&bin_dir, "paper-part3", Mode::Realtime, plan.remote_s, 8000, stall, true, &[])?;
        p.say("remote: the same with f2 on host b (two launchers, Zenoh over quic/127.0.0.1)");
        let r = crate::remote::run(&bin_dir, plan.remote_s, startup)?;
        p.say(&format!("  loop p50 {:.0} µs remote, misses {}", r.remote.p50_us, r.misses));
        res.remote = Some((r, local.latency.as_ref().map(Latency::percentiles), plan.remote_s));
    }

    if plan.scaling {
        p.say("scaling: the CPU of one wake-up on this machine (a thread sleeping 10 ms, 5 × 100 times)");
        let floor = wake_floor_us()?;
        p.say(&format!("  {floor:.1} µs"));
        res.wake_floor_us = Some(floor);
        let dir = std::env::temp_dir();
        for &n in &plan.followers {
            let path = TempPath(dir.join(format!("formation-bench-{}-wedge{n}.toml", std::process::id())));
            std::fs::write(&path.0, wedge_scenario(n)).with_context(|| format!("writing {}", path.0.display()))?;
            let scenario = path.0.display().to_string();
            p.say(&format!("scaling, {n} followers: floor, {} lockstep ticks", plan.scaling_ticks));
            let f = floor_run(&exe, n, plan.scaling_ticks, startup, stall, &p)?;
            p.say(&format!("  {} ticks in {:.3} s (run {})", f.ticks, f.wall_s, f.run_id));
            p.say(&format!("scaling, {n} followers: real, {} lockstep ticks", plan.scaling_ticks));
            let l = real_run(
                &bin_dir,
                &scenario,
                Mode::Lockstep,
                lockstep_duration(plan.scaling_ticks),
                n,
                stall,
                true,
                &[],
            )?;
            p.say(&format!("  {} ticks in {:.3} s (run {})", l.ticks, l.wall_s, l.run_id));
            p.say(&format!("scaling, {n} followers: uds, {} lockstep ticks", plan.scaling_ticks));
            let u = uds::run(&exe, n, plan.scaling_ticks, n, stall)?;
            p.say(&format!("  {} ticks in {:.3} s", u.ticks, u.wall_s));
            p.say(&format!("scaling, {n} followers: real, realtime {} s", plan.scaling_realtime_s));
            let r = real_run(&bin_dir, &scenario, Mode::Realtime, plan.scaling_realtime_s, n, stall, false, &[])?;
            p.say(&format!("  {} ticks in {:.3} s (run {})", r.ticks, r.wall_s, r.run_id));
            let rt = r.realtime.as_ref().context("the realtime run has no timing")?;
            // Follower-ticks in `secs` of the realtime run.
            let follower_ticks = |secs: f64| secs / base.period * n as f64;
            let row = ScalingRow {
                followers: n,
                processes: r.processes,
                lockstep_ticks_per_s: l.ticks as f64 / l.wall_s,
                lockstep_us_per_tick: l.wall_s / l.ticks as f64 * 1e6,
                loop_p99_us: l.latency.as_ref().map(|h| h.percentiles().p99_us),
                lockstep_cpu_percent: cpu_sum(&l.cpu) / l.wall_s * 100.0,
                floor_ticks_per_s: f.ticks as f64 / f.wall_s,
                floor_loop_p99_us: f.latency.as_ref().map(|h| h.percentiles().p99_us),
                uds_ticks_per_s: Some(u.ticks as f64 / u.wall_s),
                uds_loop_p99_us: Some(u.latency.percentiles().p99_us),
                realtime_misses: rt.deadline_misses,
                realtime_ticks: r.ticks,
                realtime_period_error_p99_us: rt.period_error.percentiles().p99_us,
                realtime_loop_p99_us: r.latency.as_ref().map(|h| h.percentiles().p99_us),
                cpu_percent: cpu_sum(&r.cpu) / r.wall_s * 100.0,
                steady_cpu_percent: r.steady.map(|s| s.tree_s / s.seconds * 100.0),
                cpu_us_per_follower_tick: r.steady.map(|s| s.tree_s / follower_ticks(s.seconds) * 1e6),
                follower_cpu_us_per_tick: r.steady.map(|s| s.followers_s / follower_ticks(s.seconds) * 1e6),
                rss_mb_total: r.rss_kb_total as f64 / 1024.0,
                rss_mb_per_process: r.rss_kb_total as f64 / 1024.0 / r.processes.max(1) as f64,
                shm_mb: r.shm_bytes as f64 / (1024.0 * 1024.0),
                floor_rss_mb_total: f.rss_kb_total as f64 / 1024.0,
                floor_shm_mb: f.shm_bytes as f64 / (1024.0 * 1024.0),
            };
            p.say(&format!(
                "  {:.0} ticks/s lockstep, {} realtime misses, {:.1} % CPU realtime",
                row.lockstep_ticks_per_s, row.realtime_misses, row.cpu_percent
            ));
            res.scaling.push(row);
        }
    }

    if plan.micro {
        p.say("micro: cargo bench -p formation-core -p formation-log --bench control --bench flightlog");
        let m = micro::run(&bin_dir, plan.quick);
        if let Some(why) = &m.1 {
            p.say(&format!("micro: no figures: {why}"));
        }
        res.micro = Some(m);
    } else {
        res.micro = Some((BTreeMap::new(), Some("not run (--no-micro, or section flags without --micro)".to_string())));
    }
    if let Value::Object(m) = &mut machine {
        m.insert("load_average_end".into(), json!(load_average()));
    }

    let args: Vec<String> = std::env::args().skip(1).collect();
    let command = format!("formation bench {}", args.join(" "));
    let md = markdown(&res, &machine, &command);
    println!("{md}");
    let out = to_json(&res, machine, &command);
    if let Some(path) = &cli.json {
        write(path, &(serde_json::to_string_pretty(&out)? + "\n"))?;
    }
    if let Some(path) = &cli.markdown {
        write(path, &md)?;
    }
    if !res.scaling.is_empty() {
        let path = cli.plot.clone().unwrap_or_else(|| {
            cli.json
                .as_ref()
                .or(cli.markdown.as_ref())
                .map_or_else(|| PathBuf::from("formation-bench.png"), |f| f.with_extension("png"))
        });
        plot::scaling(&path, &res.scaling)?;
        p.say(&format!("plot: {}", path.display()));
    }
    p.say("done");
    Ok(())
}

fn to_json(res: &Results, machine: Value, command: &str) -> Value {
    let mut out = serde_json::Map::new();
    out.insert("machine".into(), machine);
    out.insert("command".into(), json!(command));
    if let Some([l, f, u]) = &res.latency {
        out.insert("loop".into(), if l.samples > 0 { percentiles_json(l) } else { Value::Null });
        out.insert("floor".into(), percentiles_json(f));
        out.insert("uds".into(), percentiles_json(u));
        let ratio = |a: f64, b: f64| if b > 0.0 && l.samples > 0 { json!(a / b) } else { Value::Null };
        out.insert(
            "ratios".into(),
            json!({
                "loop_floor_p50": ratio(l.p50_us, f.p50_us), "loop_floor_p99": ratio(l.p99_us, f.p99_us),
                "loop_uds_p50": ratio(l.p50_us, u.p50_us), "loop_uds_p99": ratio(l.p99_us, u.p99_us),
            }),
        );
    }
    let realtime_json = |r: &RealtimeResult| {
        json!({
            "seconds": r.seconds, "ticks": r.ticks,
            "period_error_us": percentiles_json(&r.period_error),
            "wakeup_late_us": percentiles_json(&r.wakeup_late),
            "loop": r.loop_closure.as_ref().map(percentiles_json),
            "deadline_misses": r.misses,
            "cpu_percent": r.cpu_percent,
        })
    };
    if let Some(r) = &res.realtime {
        out.insert("realtime".into(), realtime_json(r));
    }
    if let Some((p, r)) = &res.realtime_priority {
        let mut v = realtime_json(r);
        v["priority"] = json!(p);
        out.insert("realtime_priority".into(), v);
    }
    if let Some((r, local, seconds)) = &res.remote {
        let ratio = |a: f64, b: Option<f64>| b.filter(|b| *b > 0.0).map(|b| a / b);
        out.insert(
            "remote".into(),
            json!({
                "seconds": seconds,
                "setup": "paper-part3 realtime; host a: plant, sensor, leader, f1; host b: f2; two launchers on this machine, bridges over Zenoh quic/127.0.0.1 with mutual TLS",
                "loop": percentiles_json(&r.remote),
                "local_loop": local.as_ref().map(percentiles_json),
                "remote_local_p50": ratio(r.remote.p50_us, local.as_ref().map(|l| l.p50_us)),
                "remote_local_p99": ratio(r.remote.p99_us, local.as_ref().map(|l| l.p99_us)),
                "deadline_misses": r.misses,
                "bridge_dropped": r.bridge["dropped"],
            }),
        );
    }
    if !res.scaling.is_empty() {
        out.insert("scaling".into(), serde_json::to_value(&res.scaling).unwrap_or(Value::Null));
    }
    if let Some(w) = res.wake_floor_us {
        out.insert("wake_floor_us".into(), json!(w));
    }
    if let Some((m, why)) = &res.micro {
        out.insert("micro".into(), json!(m));
        if let Some(why) = why {
            out.insert("micro_missing".into(), json!(why));
        }
    }
    Value::Object(out)
}

fn opt(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |v| format!("{v:.0}"))
}

fn opt1(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |v| format!("{v:.1}"))
}

fn pct_row(md: &mut String, name: &str, p: &Percentiles) {
    let _ = writeln!(
        md,
        "| {name} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {} |",
        p.p50_us, p.p90_us, p.p99_us, p.p999_us, p.max_us, p.samples
    );
}

const PCT_HEAD: &str =
    "| µs | p50 | p90 | p99 | p99.9 | max | samples |\n| --- | --- | --- | --- | --- | --- | --- |\n";

fn markdown(res: &Results, machine: &Value, command: &str) -> String {
    let mut md = String::new();
    let load = |k: &str| {
        machine[k].as_array().map_or(String::new(), |v| {
            v.iter().filter_map(Value::as_f64).map(|x| format!("{x:.2}")).collect::<Vec<_>>().join(" ")
        })
    };
    let _ = writeln!(
        md,
        "Machine: {} CPUs, {}, kernel {}; load average {} at the start, {} at the end. Command: `{}`.\n",
        machine["nproc"],
        machine["model_name"].as_str().unwrap_or("?"),
        machine["kernel"].as_str().unwrap_or("?"),
        load("load_average_start"),
        load("load_average_end"),
        command.trim()
    );
    if let Some([l, f, u]) = &res.latency {
        md += "Loop closure in lockstep, plant publishes tick k → every command of tick k back (HDR histograms):\n\n";
        md += PCT_HEAD;
        if l.samples > 0 {
            pct_row(&mut md, "`loop` (real `formation run paper-part3`)", l);
        }
        pct_row(&mut md, "`floor` (raw iceoryx2 chain, no control work)", f);
        pct_row(&mut md, "`uds` (Unix sockets + bincode)", u);
        if l.samples > 0 && f.p50_us > 0.0 && u.p50_us > 0.0 {
            let _ = writeln!(
                md,
                "\nloop/floor: p50 {:.2}, p99 {:.2} (targets ≤ 1.2, ≤ 1.5); loop/uds: p50 {:.2}, p99 {:.2} (target p99 ≤ 1).",
                l.p50_us / f.p50_us,
                l.p99_us / f.p99_us,
                l.p50_us / u.p50_us,
                l.p99_us / u.p99_us
            );
        }
        md += "\n";
    }
    let runs = res.realtime.iter().map(|r| ("normal scheduling".to_string(), r));
    let fifo =
        res.realtime_priority.iter().map(|(p, r)| (format!("`timing.priority = {p}` (SCHED_FIFO where permitted)"), r));
    for (at, r) in runs.chain(fifo) {
        let _ = writeln!(
            md,
            "Realtime paper-part3, {} s, {} ticks at 100 Hz, {at}: {} deadline misses, CPU {:.1} % of one core.\n",
            r.seconds, r.ticks, r.misses, r.cpu_percent
        );
        md += PCT_HEAD;
        pct_row(&mut md, "tick period error abs(period − T)", &r.period_error);
        pct_row(&mut md, "wake-up lateness after the deadline", &r.wakeup_late);
        if let Some(lp) = &r.loop_closure {
            pct_row(&mut md, "loop closure (realtime)", lp);
        }
        md += "\n";
    }
    if let Some((r, local, seconds)) = &res.remote {
        let _ = writeln!(
            md,
            "Remote: paper-part3 realtime {seconds} s, f2 on a second host (two launchers on this machine, bridges \
             over Zenoh quic/127.0.0.1, mutual TLS), beside the same run all on one host; deadline misses {}.\n",
            r.misses
        );
        md += PCT_HEAD;
        if let Some(l) = local {
            pct_row(&mut md, "loop closure, all on one host", l);
        }
        pct_row(&mut md, "loop closure, f2 on host b", &r.remote);
        md += "\n";
    }
    if !res.scaling.is_empty() {
        md += "Scaling (paper-part1 with N followers on a wedge; lockstep run, then a realtime run at 100 Hz):\n\n";
        md += "| N | processes | lockstep ticks/s | µs/tick | loop p99 µs | floor ticks/s | uds ticks/s | iceoryx2/uds | uds loop p99 µs | realtime misses | period error p99 µs | CPU % (realtime: whole run / steady) | steady CPU µs per follower-tick (tree / follower) | RSS MB total | RSS MB/process | shm MB |\n";
        md += "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
        for r in &res.scaling {
            let _ = writeln!(
                md,
                "| {} | {} | {:.0} | {:.0} | {} | {:.0} | {} | {} | {} | {} of {} | {:.0} | {:.1} / {} | {} / {} | {:.1} | {:.1} | {:.1} |",
                r.followers,
                r.processes,
                r.lockstep_ticks_per_s,
                r.lockstep_us_per_tick,
                opt(r.loop_p99_us),
                r.floor_ticks_per_s,
                opt(r.uds_ticks_per_s),
                r.uds_ticks_per_s.map_or("-".into(), |u| format!("{:.2}", r.lockstep_ticks_per_s / u)),
                opt(r.uds_loop_p99_us),
                r.realtime_misses,
                r.realtime_ticks * (r.followers as u64 + 1),
                r.realtime_period_error_p99_us,
                r.cpu_percent,
                opt1(r.steady_cpu_percent),
                opt1(r.cpu_us_per_follower_tick),
                opt1(r.follower_cpu_us_per_tick),
                r.rss_mb_total,
                r.rss_mb_per_process,
                r.shm_mb
            );
        }
        if let Some(w) = res.wake_floor_us {
            let _ = writeln!(
                md,
                "\nOne wake-up from a 10 ms sleep costs {w:.1} µs of CPU on this machine (a thread doing nothing else, median of 5 × 100): the least a process woken once per tick costs per tick."
            );
        }
        md += "\n";
    }
    if let Some((m, why)) = &res.micro {
        md += "Micro-benchmarks (criterion, mean):\n\n| benchmark | ns per call |\n| --- | --- |\n";
        for (name, ns) in m {
            let _ = writeln!(md, "| {name} | {ns:.0} |");
        }
        if let Some(why) = why {
            let _ = writeln!(md, "\n(no figures: {why})");
        }
        md += "\n";
    }
    md
}

fn write(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}
