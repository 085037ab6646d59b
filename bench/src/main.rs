//! `formation-floor`: the floor of the lockstep chain, timed against the real system.
//!
//! One lockstep tick of `formation run` is a chain of blocking wake-ups over iceoryx2: plant →
//! (truth) sensor → (scan) leader → (leader state) followers → (commands) plant, with the
//! plant's record going to the recorder, which acks with progress. The floor is that chain with
//! the same processes, services, QoS, payload types and sizes and the same WaitSet pattern, but
//! no control work: what it costs is the transport and the wake-ups alone. This binary runs the
//! floor and the real `formation run paper-part3 --mode lockstep --quiet --set duration=D`
//! alternately and prints the ticks per second of both and their ratio.

mod floor;
mod measure;
mod procs;
mod real;
mod roles;
mod uds;

use anyhow::Context;
use clap::Parser;
use roles::{RoleArgs, RoleKind};
use shared::messages::{CommandWire, LeaderState, MAX_ROBOTS, Measurement, Progress, Record, Scan, Truth};
use shared::scenario::Scenario;
use std::process::ExitCode;
use std::time::Duration;

/// The floor of the lockstep chain against `formation run`.
///
/// Runs, alternately and `--repeat` times each: (a) the floor, i.e. plant, obstacle sensor,
/// leader and one process per follower over the real iceoryx2 services and payloads but with no
/// control work (this executable re-executed in each role, the recorder in this process), for
/// `--ticks` ticks; (b) the real system, `formation run paper-part3 --mode lockstep --quiet --set
/// duration=D` with the binaries next to this one. Prints ticks, wall seconds (start event to
/// last record, as `formation run` times it), ticks/s and µs per tick of every run, the CPU
/// seconds of every process, the medians and the ratio real/floor of the per-tick time.
#[derive(Debug, Parser)]
#[command(name = "formation-floor", version, about, long_about)]
pub(crate) struct Cli {
    /// Ticks of each floor run.
    #[arg(long, default_value_t = 20000, value_name = "T")]
    pub(crate) ticks: u64,
    /// Followers of the floor (the real run has paper-part3's two).
    #[arg(long, default_value_t = 2, value_name = "N")]
    pub(crate) followers: usize,
    /// Simulated seconds of each real run (`--set duration=D`); default T × 0.01 s, i.e. T + 1
    /// ticks.
    #[arg(long, value_name = "D")]
    pub(crate) duration: Option<f64>,
    /// Runs of each kind, interleaved floor, real, floor, real, ….
    #[arg(long, default_value_t = 3, value_name = "R")]
    pub(crate) repeat: usize,
    /// Skip the real system.
    #[arg(long)]
    pub(crate) floor_only: bool,
    /// Seconds the floor's processes have to come up.
    #[arg(long, default_value_t = 15.0, value_name = "S")]
    pub(crate) startup_timeout: f64,
    /// Seconds without progress after which a run counts as stalled (deadlocked) and is stopped:
    /// no record (floor) or no CPU time used by any process of the run (real). Stalled runs are
    /// listed, left out of the medians, and make the exit status 1.
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    pub(crate) stall: f64,
    /// Loop-closure latency instead of throughput: HDR histograms of the time from the plant
    /// publishing tick k until every command of tick k is back, for `loop` (the real system,
    /// `plant --latency-histogram`) and `floor`; prints p50/p90/p99/p99.9/max and loop/floor.
    #[arg(long)]
    pub(crate) latency: bool,
    /// Scaling: for each follower count of `--followers-list`, lockstep ticks/s, loop p99, CPU %,
    /// RSS and shared memory of the floor and of the real system (paper-part1 with N followers
    /// on a wedge).
    #[arg(long)]
    pub(crate) scaling: bool,
    /// Follower counts of `--scaling` (1 to 64).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8", value_name = "N,N,...")]
    pub(crate) followers_list: Vec<usize>,
    /// Small and fast (a smoke test): 300 ticks, one run each, `--followers-list 1,2`.
    #[arg(long)]
    pub(crate) quick: bool,
    /// Also write the results as JSON to FILE (`--latency`, `--scaling`).
    #[arg(long, value_name = "FILE")]
    pub(crate) json: Option<std::path::PathBuf>,
    /// Internal: run as one of the floor's processes.
    #[arg(long, hide = true, value_enum)]
    pub(crate) role: Option<RoleKind>,
    /// Internal: the floor run's namespace.
    #[arg(long, hide = true)]
    pub(crate) run_id: Option<String>,
    /// Internal: run as one of the Unix-domain-socket baseline's processes.
    #[arg(long, hide = true, value_enum)]
    pub(crate) uds_role: Option<uds::UdsRole>,
    /// Internal: the baseline's socket directory.
    #[arg(long, hide = true)]
    pub(crate) uds_dir: Option<std::path::PathBuf>,
    /// Internal: where the plant role writes its latency histogram.
    #[arg(long, hide = true)]
    pub(crate) latency_file: Option<std::path::PathBuf>,
    /// Internal: the robot index of a follower role.
    #[arg(long, hide = true, default_value_t = 0)]
    pub(crate) index: usize,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(kind) = cli.role {
        let name = format!("formation-floor {}", kind.as_str());
        return shared::process::main_with(&name, || {
            let run_id = cli.run_id.clone().context("--role needs --run-id")?;
            roles::run(
                kind,
                &RoleArgs {
                    run_id,
                    index: cli.index,
                    followers: cli.followers,
                    ticks: cli.ticks,
                    latency_file: cli.latency_file.clone(),
                },
            )
        });
    }
    if let Some(kind) = cli.uds_role {
        return shared::process::main_with("formation-floor uds", || {
            let dir = cli.uds_dir.clone().context("--uds-role needs --uds-dir")?;
            uds::role(
                kind,
                &uds::UdsArgs {
                    dir,
                    index: cli.index,
                    followers: cli.followers,
                    ticks: cli.ticks,
                    latency_file: cli.latency_file.clone(),
                },
            )
        });
    }
    let r = if cli.latency || cli.scaling { measure::main(&cli) } else { bench(&cli) };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("formation-floor: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// One row of the table.
struct Row {
    pub(crate) name: String,
    pub(crate) ticks: u64,
    pub(crate) wall_s: f64,
    pub(crate) cpu: Vec<(String, f64)>,
    pub(crate) total_cpu_s: f64,
    pub(crate) stalled: bool,
}

impl Row {
    fn per_tick_us(&self) -> f64 {
        self.wall_s / self.ticks as f64 * 1e6
    }
    fn rate(&self) -> f64 {
        self.ticks as f64 / self.wall_s
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

fn bench(cli: &Cli) -> anyhow::Result<()> {
    anyhow::ensure!(cli.ticks >= 1, "--ticks must be at least 1");
    anyhow::ensure!(cli.followers < MAX_ROBOTS, "--followers: at most {}", MAX_ROBOTS - 1);
    anyhow::ensure!(cli.repeat >= 1, "--repeat must be at least 1");
    anyhow::ensure!(cli.startup_timeout.is_finite() && cli.startup_timeout > 0.0, "--startup-timeout must be > 0");
    anyhow::ensure!(cli.stall.is_finite() && cli.stall > 0.0, "--stall must be > 0");
    let startup = Duration::from_secs_f64(cli.startup_timeout);
    let stall = Duration::from_secs_f64(cli.stall);
    let exe = std::env::current_exe().context("locating formation-floor")?;
    let bin_dir = real::bin_dir()?;

    let base = Scenario::load("paper-part3", &[]).map_err(|e| anyhow::anyhow!("{e}"))?;
    let duration = cli.duration.unwrap_or_else(|| (cli.ticks as f64 * base.period * 1e6).round() / 1e6);
    let real_scenario = if cli.floor_only {
        None
    } else {
        Some(Scenario::load("paper-part3", &[format!("duration={duration}")]).map_err(|e| anyhow::anyhow!("{e}"))?)
    };
    let real_followers = real_scenario.as_ref().map_or(0, |s| s.followers.len());

    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    println!("formation-floor: lockstep chain floor vs the real system, {} runs each, interleaved", cli.repeat);
    println!("  floor: {} followers, {} ticks per run, no control work", cli.followers, cli.ticks);
    match &real_scenario {
        None => println!("  real:  skipped (--floor-only)"),
        Some(s) => {
            println!(
                "  real:  {} run paper-part3 --mode lockstep --quiet --set duration={duration}  ({} followers, {} ticks)",
                bin_dir.join("formation").display(),
                s.followers.len(),
                s.ticks() + 1
            );
            if s.followers.len() != cli.followers {
                println!("  note:  the floor's follower count differs from the real run's");
            }
        }
    }
    println!(
        "  payloads (bytes): Measurement {}, Truth {}, Scan {}, LeaderState {}, CommandWire {}, Record {}, Progress {}",
        size_of::<Measurement>(),
        size_of::<Truth>(),
        size_of::<Scan>(),
        size_of::<LeaderState>(),
        size_of::<CommandWire>(),
        size_of::<Record>(),
        size_of::<Progress>()
    );
    println!("  machine: {cpus} CPUs, load average {}", load.split_whitespace().take(3).collect::<Vec<_>>().join(" "));
    println!();

    let mut floors = Vec::new();
    let mut reals = Vec::new();
    for n in 1..=cli.repeat {
        let f = floor::run(&exe, cli.followers, cli.ticks, startup, stall)?;
        if f.stalled {
            println!("floor {n}: STALLED after {} ticks: no record for {:?} (run {})", f.ticks, stall, f.run_id);
        } else {
            println!("floor {n}: {} ticks in {:.3} s (run {})", f.ticks, f.wall_s, f.run_id);
        }
        floors.push(Row {
            name: format!("floor {n}"),
            ticks: f.ticks,
            wall_s: f.wall_s,
            cpu: f.cpu,
            total_cpu_s: f.total_cpu_s,
            stalled: f.stalled,
        });
        if !cli.floor_only {
            let r = real::run(&bin_dir, "paper-part3", duration, n, stall, false)?;
            if r.stalled {
                println!(
                    "real {n}: STALLED after {} recorded ticks: no process used CPU for {:?}, all blocked (run {})",
                    r.ticks, stall, r.run_id
                );
            } else {
                println!(
                    "real {n}: {} ticks in {:.3} s (run {}; whole command {:.3} s, formation CPU with its output {:.2} s)",
                    r.ticks, r.wall_s, r.run_id, r.process_wall_s, r.formation_cpu_s
                );
            }
            reals.push(Row {
                name: format!("real {n}"),
                ticks: r.ticks,
                wall_s: r.wall_s,
                cpu: r.cpu,
                total_cpu_s: r.total_cpu_s,
                stalled: r.stalled,
            });
        }
    }

    let mut columns: Vec<String> = roles::robot_names(cli.followers.max(real_followers));
    columns.splice(0..0, ["plant".to_string(), "sensor".to_string()]);
    columns.push("recorder".to_string());
    let ok = |v: &[Row]| v.iter().filter(|r| !r.stalled).count();
    let mut medians = Vec::new();
    if ok(&floors) > 0 {
        medians.push(summarise("floor", &floors, &columns));
    }
    if ok(&reals) > 0 {
        medians.push(summarise("real", &reals, &columns));
    }
    let rows: Vec<&Row> = floors.iter().chain(&reals).chain(&medians).collect();

    println!();
    println!("{:<14} {:>7} {:>8} {:>9} {:>8}", "run", "ticks", "wall s", "ticks/s", "µs/tick");
    for r in &rows {
        if r.stalled {
            println!("{:<14} {:>7} {:>8} {:>9} {:>8}", r.name, r.ticks, "STALLED", "-", "-");
        } else {
            println!("{:<14} {:>7} {:>8.3} {:>9.0} {:>8.2}", r.name, r.ticks, r.wall_s, r.rate(), r.per_tick_us());
        }
    }
    println!();
    let head: String = columns.iter().map(|c| format!(" {c:>8}")).collect();
    println!("{:<14}{head} {:>8}", "CPU s", "all");
    for r in &rows {
        let cpu: String = columns
            .iter()
            .map(|c| match r.cpu.iter().find(|(n, _)| n == c) {
                Some((_, v)) => format!(" {v:>8.2}"),
                None => format!(" {:>8}", "-"),
            })
            .collect();
        println!("{:<14}{cpu} {:>8.2}", r.name, r.total_cpu_s);
    }
    println!();
    println!("wall s: from the start event to the last record (as formation run's summary.json times it)");
    println!("CPU s: user+system per process from /proc/<pid>/stat (floor: read after the last tick; real: sampled");
    println!("       every 10 ms; recorder = formation while its children lived); all = getrusage of the whole run");
    if ok(&floors) > 0 && ok(&reals) > 0 {
        let best = |v: &[Row]| v.iter().filter(|r| !r.stalled).map(Row::per_tick_us).fold(f64::INFINITY, f64::min);
        let med = medians[1].per_tick_us() / medians[0].per_tick_us();
        println!(
            "ratio real/floor per-tick time: {med:.2}x (medians), {:.2}x (best runs); target <= 1.5x",
            best(&reals) / best(&floors)
        );
    }
    let stalled = (floors.len() - ok(&floors), reals.len() - ok(&reals));
    if stalled != (0, 0) {
        println!(
            "STALLED: {} of {} floor runs and {} of {} real runs stopped making progress (left out above)",
            stalled.0,
            floors.len(),
            stalled.1,
            reals.len()
        );
        anyhow::bail!("{} run(s) stalled", stalled.0 + stalled.1);
    }
    Ok(())
}

/// The median row of the runs in `rows` that did not stall: median wall per tick, median CPU
/// per process.
fn summarise(kind: &str, rows: &[Row], columns: &[String]) -> Row {
    let rows: Vec<&Row> = rows.iter().filter(|r| !r.stalled).collect();
    let mut per_tick: Vec<f64> = rows.iter().map(|r| r.wall_s / r.ticks as f64).collect();
    let ticks = rows.first().map_or(0, |r| r.ticks);
    let cpu = columns
        .iter()
        .filter_map(|c| {
            let mut v: Vec<f64> = rows.iter().filter_map(|r| r.cpu.iter().find(|(n, _)| n == c).map(|x| x.1)).collect();
            (!v.is_empty()).then(|| (c.clone(), median(&mut v)))
        })
        .collect();
    let mut total: Vec<f64> = rows.iter().map(|r| r.total_cpu_s).collect();
    Row {
        name: format!("median {kind}"),
        ticks,
        wall_s: median(&mut per_tick) * ticks as f64,
        cpu,
        total_cpu_s: median(&mut total),
        stalled: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medians() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(&mut []).is_nan());
    }

    #[test]
    fn cli_is_consistent() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }
}
