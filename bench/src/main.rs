//! `formation-bench` (also `formation bench`): the benchmarks of issue 5.
//!
//! One lockstep tick of `formation run` is a chain of blocking wake-ups over iceoryx2: plant →
//! (truth) sensor → (scan) leader → (leader state) followers → (commands) plant, with the
//! plant's record going to the recorder, which acks with progress. The floor is that chain with
//! the same processes, services, QoS, payload types and sizes and the same WaitSet pattern, but
//! no control work: what it costs is the transport and the wake-ups alone. The baseline is the
//! same chain over Unix domain sockets with bincode frames. This binary measures the real
//! system's loop-closure latency against both, the realtime tick timing, how the cost grows
//! with the followers, and runs the criterion micro-benchmarks (`measure`, `micro`, `plot`).

mod floor;
mod measure;
mod micro;
mod plot;
mod procs;
mod real;
mod remote;
mod roles;
mod uds;

use anyhow::Context;
use clap::Parser;
use formation_core::scenario::Scenario;
use formation_ipc::messages::{CommandWire, LeaderState, MAX_ROBOTS, Measurement, Progress, Record, Scan, Truth};
use roles::{RoleArgs, RoleKind};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Benchmarks of the formation system (release build; `formation bench` runs this).
///
/// Without a section flag it runs every section: `--latency` (loop-closure latency of the real
/// system, `loop`, against the raw iceoryx2 chain with no control work, `floor`, and the same
/// chain over Unix domain sockets, `uds`, in lockstep, interleaved), `--realtime` (a realtime
/// paper-part3 run: tick period error, wake-up lateness, deadline misses, loop closure),
/// `--scaling` (for each follower count: lockstep ticks/s and loop p99, and a realtime run's
/// deadline misses, CPU %, RSS and shared memory; a PNG plot), `--micro` (the criterion
/// benches through `cargo bench`), `--remote` (loop closure with one follower on another host,
/// over the Zenoh bridge, beside the same run all on one host). `--quick` makes every section
/// small (a few minutes in all).
/// `--throughput` is the older floor-vs-real ticks/s comparison alone.
///
/// Progress goes to stderr, the tables to stdout; `--json`, `--markdown` and `--plot` write
/// files.
#[derive(Debug, Parser)]
#[command(name = "formation-bench", version, about, long_about)]
pub(crate) struct Cli {
    /// Loop-closure latency: loop, floor and uds.
    #[arg(long)]
    pub(crate) latency: bool,
    /// A realtime paper-part3 run: period error, deadline misses, loop closure.
    #[arg(long)]
    pub(crate) realtime: bool,
    /// Scaling over `--followers-list`.
    #[arg(long)]
    pub(crate) scaling: bool,
    /// The criterion micro-benchmarks (`cargo bench -p formation-core -p formation-log`).
    #[arg(long)]
    pub(crate) micro: bool,
    /// Loop closure with f2 on another host: two `formation run --host` launchers on this
    /// machine, their bridges talking Zenoh over quic/127.0.0.1 with mutual TLS, against the
    /// same realtime scenario all on one host, run right before it.
    #[arg(long)]
    pub(crate) remote: bool,
    /// Seconds of each of the two realtime runs of `--remote` (default 60; 10 with --quick).
    #[arg(long, value_name = "S")]
    pub(crate) remote_seconds: Option<f64>,
    /// Leave the micro-benchmarks out of a run of every section.
    #[arg(long)]
    pub(crate) no_micro: bool,
    /// Floor vs real lockstep ticks/s alone (runs `--repeat` of each, interleaved).
    #[arg(long)]
    pub(crate) throughput: bool,
    /// Every section small: 3000 ticks, 10 s realtime, followers 1,4,16,64 with 500 lockstep
    /// ticks and 5 s realtime each, short criterion runs. Explicit flags still win.
    #[arg(long)]
    pub(crate) quick: bool,
    /// Ticks of each lockstep latency run (default: 20000; quick: 3000).
    #[arg(long, value_name = "T")]
    pub(crate) ticks: Option<u64>,
    /// Runs of each chain, interleaved loop, floor, uds, … (default: 5; quick: 1).
    #[arg(long, value_name = "R")]
    pub(crate) repeat: Option<usize>,
    /// Followers of the floor and uds chains in `--latency` (the real run has paper-part3's
    /// two).
    #[arg(long, default_value_t = 2, value_name = "N")]
    pub(crate) followers: usize,
    /// Seconds of the `--realtime` run (600 for the 10-minute run) (default: 120; quick: 10).
    #[arg(long, value_name = "S")]
    pub(crate) realtime_seconds: Option<f64>,
    /// `--realtime` twice, back to back: at normal scheduling, then with `[timing] priority`
    /// = P (SCHED_FIFO 1-99 and memory locked; needs root, CAP_SYS_NICE or RLIMIT_RTPRIO).
    #[arg(long, value_name = "P", value_parser = clap::value_parser!(u8).range(1..=99))]
    pub(crate) priority: Option<u8>,
    /// Follower counts of `--scaling`, 1 to 128 (default: 1,2,4,8,16,32,64,128; quick: 1,4,16,64).
    #[arg(long, value_delimiter = ',', value_name = "N,N,...")]
    pub(crate) followers_list: Option<Vec<usize>>,
    /// Lockstep ticks of each scaling run (default: 3000; quick: 500).
    #[arg(long, value_name = "T")]
    pub(crate) scaling_ticks: Option<u64>,
    /// Seconds of each scaling realtime run (default: 10; quick: 5).
    #[arg(long, value_name = "S")]
    pub(crate) scaling_realtime_seconds: Option<f64>,
    /// Simulated seconds of each real run of `--throughput` (`--set duration=D`); default T ×
    /// 0.01 s, i.e. T + 1 ticks.
    #[arg(long, value_name = "D")]
    pub(crate) duration: Option<f64>,
    /// Skip the real system (`--throughput`, `--latency`).
    #[arg(long)]
    pub(crate) floor_only: bool,
    /// Seconds the floor's processes have to come up.
    #[arg(long, default_value_t = 15.0, value_name = "S")]
    pub(crate) startup_timeout: f64,
    /// Seconds without progress after which a run counts as stalled (deadlocked) and is stopped:
    /// no record (floor) or no CPU time used by any process of the run (real).
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    pub(crate) stall: f64,
    /// Write the results as JSON to FILE (keys `loop`, `floor`, `uds`, `realtime`, `scaling`,
    /// `wake_floor_us`, `micro`, `machine`).
    #[arg(long, value_name = "FILE")]
    pub(crate) json: Option<PathBuf>,
    /// Write the tables as Markdown to FILE.
    #[arg(long, value_name = "FILE")]
    pub(crate) markdown: Option<PathBuf>,
    /// Where the scaling plot goes (PNG) (default: beside `--json` or `--markdown` as
    /// `<name>.png`, else `formation-bench.png`).
    #[arg(long, value_name = "FILE")]
    pub(crate) plot: Option<PathBuf>,
    /// Measure nothing: draw the scaling plot (`--plot`, default beside it) of a JSON file
    /// written by an earlier `--json`.
    #[arg(long, value_name = "JSON")]
    pub(crate) plot_from: Option<PathBuf>,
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
    /// Internal: ticks of a role's run.
    #[arg(long = "role-ticks", hide = true, default_value_t = 0)]
    pub(crate) role_ticks: u64,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(kind) = cli.role {
        let name = format!("formation-bench {}", kind.as_str());
        return formation_ipc::process::main_with(&name, || {
            let run_id = cli.run_id.clone().context("--role needs --run-id")?;
            roles::run(
                kind,
                &RoleArgs {
                    run_id,
                    index: cli.index,
                    followers: cli.followers,
                    ticks: cli.role_ticks,
                    latency_file: cli.latency_file.clone(),
                },
            )
        });
    }
    if let Some(kind) = cli.uds_role {
        return formation_ipc::process::main_with("formation-bench uds", || {
            let dir = cli.uds_dir.clone().context("--uds-role needs --uds-dir")?;
            uds::role(
                kind,
                &uds::UdsArgs {
                    dir,
                    index: cli.index,
                    followers: cli.followers,
                    ticks: cli.role_ticks,
                    latency_file: cli.latency_file.clone(),
                },
            )
        });
    }
    if cfg!(debug_assertions) {
        eprintln!(
            "formation-bench: warning: this is a debug build; its figures say little (cargo build --release --workspace)"
        );
    }
    let r = if cli.throughput { bench(&cli) } else { measure::main(&cli) };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("formation-bench: error: {e:#}");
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
    let ticks = cli.ticks.unwrap_or(20000);
    let repeat = cli.repeat.unwrap_or(3);
    anyhow::ensure!(ticks >= 1, "--ticks must be at least 1");
    anyhow::ensure!(cli.followers < MAX_ROBOTS, "--followers: at most {}", MAX_ROBOTS - 1);
    anyhow::ensure!(repeat >= 1, "--repeat must be at least 1");
    anyhow::ensure!(cli.startup_timeout.is_finite() && cli.startup_timeout > 0.0, "--startup-timeout must be > 0");
    anyhow::ensure!(cli.stall.is_finite() && cli.stall > 0.0, "--stall must be > 0");
    let startup = Duration::from_secs_f64(cli.startup_timeout);
    let stall = Duration::from_secs_f64(cli.stall);
    let exe = std::env::current_exe().context("locating formation-bench")?;
    let bin_dir = real::bin_dir()?;

    let base = Scenario::load("paper-part3", &[]).map_err(|e| anyhow::anyhow!("{e}"))?;
    let duration = cli.duration.unwrap_or_else(|| (ticks as f64 * base.period * 1e6).round() / 1e6);
    let real_scenario = if cli.floor_only {
        None
    } else {
        Some(Scenario::load("paper-part3", &[format!("duration={duration}")]).map_err(|e| anyhow::anyhow!("{e}"))?)
    };
    let real_followers = real_scenario.as_ref().map_or(0, |s| s.followers.len());

    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    println!("formation-bench: lockstep chain floor vs the real system, {} runs each, interleaved", repeat);
    println!("  floor: {} followers, {} ticks per run, no control work", cli.followers, ticks);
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
    for n in 1..=repeat {
        let f = floor::run(&exe, cli.followers, ticks, startup, stall)?;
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
            let r = real::run(&bin_dir, "paper-part3", real::Mode::Lockstep, duration, n, stall, false, &[])?;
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
