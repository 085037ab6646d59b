//! `--latency` and `--scaling`: loop-closure latency histograms of the real system and the
//! floor, and how ticks/s, latency, CPU, memory and shared memory grow with the followers.

use crate::{Cli, floor, real, uds};
use anyhow::Context;
use serde_json::{Value, json};
use shared::latency::{Latency, Percentiles};
use shared::messages::MAX_ROBOTS;
use shared::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Most followers `--scaling` takes.
pub const MAX_FOLLOWERS: usize = 64;

/// What the options come to, checked before anything starts.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Ticks of each run.
    pub ticks: u64,
    /// Runs of each kind.
    pub repeat: usize,
    /// Follower counts of the scaling runs.
    pub followers: Vec<usize>,
}

/// Checks the options; bad input is an error here, before any process starts.
pub fn plan(cli: &Cli) -> anyhow::Result<Plan> {
    let (ticks, repeat, mut followers) =
        if cli.quick { (300, 1, vec![1, 2]) } else { (cli.ticks, cli.repeat, cli.followers_list.clone()) };
    anyhow::ensure!(ticks >= 1, "--ticks must be at least 1");
    anyhow::ensure!(repeat >= 1, "--repeat must be at least 1");
    anyhow::ensure!(!followers.is_empty(), "--followers-list is empty");
    let limit = MAX_FOLLOWERS.min(MAX_ROBOTS - 1);
    for &n in &followers {
        anyhow::ensure!((1..=limit).contains(&n), "--followers-list: {n} followers: give 1 to {limit}");
    }
    anyhow::ensure!(
        (1..=limit).contains(&cli.followers),
        "--followers: {} followers: give 1 to {limit}",
        cli.followers
    );
    anyhow::ensure!(cli.startup_timeout.is_finite() && cli.startup_timeout > 0.0, "--startup-timeout must be > 0");
    anyhow::ensure!(cli.stall.is_finite() && cli.stall > 0.0, "--stall must be > 0");
    followers.dedup();
    Ok(Plan { ticks, repeat, followers })
}

/// The machine: nproc, CPU model, kernel.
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
    json!({ "nproc": nproc, "model_name": model, "kernel": kernel })
}

fn percentiles_json(p: &Percentiles) -> Value {
    json!({
        "p50_us": p.p50_us, "p90_us": p.p90_us, "p99_us": p.p99_us,
        "p999_us": p.p999_us, "max_us": p.max_us, "samples": p.samples,
    })
}

fn print_row(name: &str, p: &Percentiles) {
    println!(
        "{name:<8} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9}",
        p.p50_us, p.p90_us, p.p99_us, p.p999_us, p.max_us, p.samples
    );
}

/// A scenario file of paper-part1 with `n` followers on a wedge behind the leader.
pub fn wedge_scenario(n: usize) -> String {
    let base = shared::scenario::embedded("paper-part1").unwrap_or_default();
    let mut t = base.split("[[followers]]").next().unwrap_or_default().to_string();
    for i in 0..n {
        let side = if i % 2 == 0 { 1.0 } else { -1.0 };
        let row = (i / 2 + 1) as f64;
        let (x, y) = (-1.2 * row, side * row);
        let phi = y.atan2(x).rem_euclid(std::f64::consts::TAU);
        t += &format!(
            "\n[[followers]]\nl = {}\nphi = {phi}\ninitial = [{}, {}, 1.5707963267948966]\n",
            x.hypot(y),
            2.0 - y,
            2.0 + x
        );
    }
    t
}

/// A file removed when dropped.
struct TempPath(PathBuf);

impl Drop for TempPath {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Runs `--latency` and/or `--scaling`.
pub fn main(cli: &Cli) -> anyhow::Result<()> {
    let plan = plan(cli)?;
    let startup = Duration::from_secs_f64(cli.startup_timeout);
    let stall = Duration::from_secs_f64(cli.stall);
    let exe = std::env::current_exe().context("locating formation-floor")?;
    let bin_dir = real::bin_dir()?;
    let base = Scenario::load("paper-part3", &[]).map_err(|e| anyhow::anyhow!("{e}"))?;
    let duration = cli.duration.unwrap_or_else(|| (plan.ticks as f64 * base.period * 1e6).round() / 1e6);
    let mut out = serde_json::Map::new();
    out.insert("machine".into(), machine());

    if cli.latency {
        let (mut floor_l, mut loop_l, mut uds_l) = (Latency::new(), Latency::new(), Latency::new());
        for n in 1..=plan.repeat {
            let f = floor::run(&exe, cli.followers, plan.ticks, startup, stall)?;
            anyhow::ensure!(!f.stalled, "floor run {} stalled after {} ticks", f.run_id, f.ticks);
            println!("floor {n}: {} ticks in {:.3} s (run {})", f.ticks, f.wall_s, f.run_id);
            if let Some(l) = &f.latency {
                floor_l.merge(l);
            }
            let u = uds::run(&exe, cli.followers, plan.ticks, n, stall)?;
            println!("uds {n}: {} ticks in {:.3} s, {:.0} ticks/s", u.ticks, u.wall_s, u.ticks as f64 / u.wall_s);
            uds_l.merge(&u.latency);
            if !cli.floor_only {
                let r = real::run(&bin_dir, "paper-part3", duration, n, stall, true)?;
                anyhow::ensure!(!r.stalled, "real run {} stalled after {} ticks", r.run_id, r.ticks);
                println!("real {n}: {} ticks in {:.3} s (run {})", r.ticks, r.wall_s, r.run_id);
                if let Some(l) = &r.latency {
                    loop_l.merge(l);
                }
            }
        }
        let (fp, lp, up) = (floor_l.percentiles(), loop_l.percentiles(), uds_l.percentiles());
        println!(
            "loop-closure latency (µs), plant publishes tick k → every command of tick k back; {} run(s) of {} ticks",
            plan.repeat, plan.ticks
        );
        println!("{:<8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}", "", "p50", "p90", "p99", "p99.9", "max", "samples");
        if !cli.floor_only {
            print_row("loop", &lp);
        }
        print_row("floor", &fp);
        print_row("uds", &up);
        if !cli.floor_only && fp.p50_us > 0.0 {
            println!(
                "loop/floor: p50 {:.2}x, p99 {:.2}x, p99.9 {:.2}x",
                lp.p50_us / fp.p50_us,
                lp.p99_us / fp.p99_us,
                lp.p999_us / fp.p999_us
            );
            println!(
                "loop/uds:   p50 {:.2}x, p99 {:.2}x, p99.9 {:.2}x",
                lp.p50_us / up.p50_us,
                lp.p99_us / up.p99_us,
                lp.p999_us / up.p999_us
            );
        }
        println!("floor/uds:  p50 {:.2}x, p99 {:.2}x", fp.p50_us / up.p50_us, fp.p99_us / up.p99_us);
        out.insert("loop".into(), if cli.floor_only { Value::Null } else { percentiles_json(&lp) });
        out.insert("floor".into(), percentiles_json(&fp));
        out.insert("uds".into(), percentiles_json(&up));
    }

    if cli.scaling {
        let mut rows = Vec::new();
        println!();
        println!(
            "{:<6} {:>9} {:>10} {:>10} {:>8} {:>9} {:>8}",
            "system", "followers", "ticks/s", "p99 µs", "CPU %", "RSS MB", "shm MB"
        );
        let dir = std::env::temp_dir();
        for &n in &plan.followers {
            // The floor's plant has no watchdog: a notification iceoryx2 loses (see the real
            // plant) stalls it, rarely; such a run is reported and done again, up to 3 times.
            let mut attempt = 1;
            let f = loop {
                let f = floor::run(&exe, n, plan.ticks, startup, stall)?;
                if !f.stalled {
                    break f;
                }
                println!("floor, {n} followers: STALLED after {} ticks (run {}), attempt {attempt}", f.ticks, f.run_id);
                anyhow::ensure!(attempt < 3, "floor runs with {n} followers stalled {attempt} times");
                attempt += 1;
            };
            println!("floor, {n} followers: {} ticks in {:.3} s (run {})", f.ticks, f.wall_s, f.run_id);
            let cpu: f64 = f.cpu.iter().map(|c| c.1).filter(|c| c.is_finite()).sum();
            rows.push(scaling_row("floor", n, f.ticks, f.wall_s, f.latency.as_ref(), cpu, f.rss_kb_total, f.shm_bytes));
            if !cli.floor_only {
                let path = TempPath(dir.join(format!("formation-floor-{}-wedge{n}.toml", std::process::id())));
                std::fs::write(&path.0, wedge_scenario(n)).with_context(|| format!("writing {}", path.0.display()))?;
                let scenario = path.0.display().to_string();
                let r = real::run(&bin_dir, &scenario, duration, n, stall, true)?;
                anyhow::ensure!(!r.stalled, "real run {} ({n} followers) stalled", r.run_id);
                println!("real, {n} followers: {} ticks in {:.3} s (run {})", r.ticks, r.wall_s, r.run_id);
                let cpu: f64 = r.cpu.iter().map(|c| c.1).filter(|c| c.is_finite()).sum();
                rows.push(scaling_row(
                    "real",
                    n,
                    r.ticks,
                    r.wall_s,
                    r.latency.as_ref(),
                    cpu,
                    r.rss_kb_total,
                    r.shm_bytes,
                ));
            }
        }
        out.insert("scaling".into(), Value::Array(rows));
    }

    if let Some(path) = &cli.json {
        write_json(path, &Value::Object(out))?;
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn scaling_row(
    system: &str,
    followers: usize,
    ticks: u64,
    wall_s: f64,
    latency: Option<&Latency>,
    cpu_s: f64,
    rss_kb: u64,
    shm_bytes: u64,
) -> Value {
    let rate = ticks as f64 / wall_s;
    let p99 = latency.map(|l| l.percentiles().p99_us);
    let cpu_percent = cpu_s / wall_s * 100.0;
    let rss_mb = rss_kb as f64 / 1024.0;
    let shm_mb = shm_bytes as f64 / (1024.0 * 1024.0);
    println!(
        "{system:<6} {followers:>9} {rate:>10.0} {:>10} {cpu_percent:>8.0} {rss_mb:>9.1} {shm_mb:>8.1}",
        p99.map_or("-".to_string(), |p| format!("{p:.1}"))
    );
    json!({
        "system": system,
        "followers": followers,
        "lockstep_ticks_per_s": rate,
        "loop_p99_us": p99,
        "realtime_misses": Value::Null,
        "cpu_percent": cpu_percent,
        "rss_mb_total": rss_mb,
        "shm_mb": shm_mb,
    })
}

fn write_json(path: &Path, v: &Value) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(v)?;
    std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
}
