//! `formation`: the command users type. Runs scenarios as processes over iceoryx2 (`run`) or in
//! one process (`sim`), reads flight logs back (`export`), draws a run's figures (`plot`), lists
//! and prints the embedded scenarios (`scenarios`), shows a running one in the terminal (`top`)
//! or serves it to Foxglove (`view`).

mod export;
mod mcap_export;
mod plot;
mod progress;
mod report;
mod run;
mod top;
mod view;
mod viz;

use anyhow::Context;
use clap::{Parser, Subcommand};
use formation_core::scenario::{EMBEDDED, Scenario, ScenarioError, TimingMode};
use formation_core::sim::Simulation;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

/// Observer-based leader-following formation control with obstacle avoidance.
///
/// A SCENARIO is the name of an embedded scenario (see `formation scenarios`) or the path of a
/// TOML scenario file (start from `formation scenarios show paper-part3 > my.toml`).
#[derive(Debug, Parser)]
#[command(name = "formation", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a scenario as separate processes (plant, obstacle-sensor, leader, one follower per
    /// slot) over iceoryx2 shared memory, record a flight log, and write trajectory.csv and
    /// summary.json (with timing).
    ///
    /// Each run gets its own iceoryx2 namespace (run id), so runs never meet. The run directory
    /// holds scenario.toml (what every process was given), run-id, flight.log, trajectory.csv
    /// and summary.json. In lockstep mode trajectory.csv is byte-identical to `formation sim`.
    Run {
        /// Embedded scenario name or scenario file.
        #[arg(default_value = "paper-part3")]
        scenario: String,
        /// lockstep: the plant waits for every command of tick k (as fast as possible, same
        /// result as `sim`); realtime: the plant ticks at 1/T on absolute deadlines. Default:
        /// the scenario's `[timing] mode`.
        #[arg(long, value_enum)]
        mode: Option<Mode>,
        /// Output directory (default `runs/<run id>/`).
        #[arg(long, short)]
        out: Option<PathBuf>,
        /// Override a scenario field; repeatable (see `sim --help`).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Inject a fault; repeatable: kill:f1@5s (SIGKILL), stop:leader@3s (SIGSTOP: a hung
        /// process), cont:leader@4s (SIGCONT), kill:random-follower@every:2s,
        /// kill:random@every:500ms (any process: plant, sensor, leader or a follower),
        /// delay:f2:30ms (a slow controller), kill:plant@10s. Added to the scenario's
        /// `[supervision] inject`; `[supervision] restart = "on-failure"` restarts what died.
        #[arg(long = "inject", value_name = "FAULT")]
        inject: Vec<String>,
        /// Seconds every process has to connect before the run is abandoned.
        #[arg(long, default_value_t = 15.0, value_name = "S")]
        startup_timeout: f64,
        /// Print nothing but errors.
        #[arg(long, short)]
        quiet: bool,
        /// Do not draw the figures.
        #[arg(long)]
        no_plots: bool,
        /// Run only this host's share of a scenario with `[hosts]`: its processes and its
        /// bridge (`formation-bridge`, Zenoh over TLS). Start the same command with each host's
        /// name on each machine, with the same --run-id; the plant's host records the run.
        /// Without --host, a scenario's `[hosts]` is ignored and everything runs here.
        #[arg(long, value_name = "NAME", requires = "run_id")]
        host: Option<String>,
        /// The run id (1-40 of A-Z a-z 0-9 - _): the same on every host of a multi-host run;
        /// default a fresh one.
        #[arg(long, value_name = "ID")]
        run_id: Option<String>,
        /// Also start `formation view` beside the run (supervised by the launcher; the run does
        /// not depend on it): open ws://127.0.0.1:8765 (or --listen) in Foxglove.
        #[arg(long)]
        view: bool,
        /// Where the viewer of --view listens (IP:PORT).
        #[arg(long, value_name = "ADDR", default_value = view::DEFAULT_LISTEN, requires = "view")]
        listen: String,
    },
    /// Read a flight log back: as trajectory.csv and summary.json in a directory, or as JSON.
    ///
    /// A truncated or corrupt log is reported with the byte offset where it breaks; everything
    /// before it is still exported (and the exit status is 1).
    Export {
        /// The flight log (a run directory's flight.log).
        log: PathBuf,
        /// Write trajectory.csv and summary.json into this directory.
        #[arg(long, value_name = "DIR", required_unless_present_any = ["json", "mcap"])]
        csv: Option<PathBuf>,
        /// Write the whole log as one JSON document.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// Write an MCAP file for Foxglove with the channels `formation view` serves (scene,
        /// transforms, poses, plottable robot states, shape, events; log time = run time).
        #[arg(long, value_name = "FILE")]
        mcap: Option<PathBuf>,
    },
    /// Run random obstacle fields along a scenario's path in-process on all cores, in the
    /// paper's mode and with the safety layer, and report clearance and formation cost.
    ///
    /// A violation is a run where any robot came closer than d_s to an obstacle or to another
    /// robot. Fields are drawn beside the leader's obstacle-free path (seeded, reproducible).
    /// From 5 s on it also reports, per mode: fields where some follower is not back within
    /// 0.05 m of its slot at the end, the RMS and worst deviation, fields where a follower was
    /// ever more than 3 m from its slot, the median time from the last obstacle passed to every
    /// follower back in formation, and the worst field.
    Sweep {
        /// How obstacle fields are made (only `random`).
        #[arg(long, value_enum, default_value = "random")]
        obstacles: FieldKind,
        /// Number of fields.
        #[arg(long, default_value_t = 50)]
        count: usize,
        /// Seed of the field generator.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Run only this safety mode (default: both).
        #[arg(long, value_enum)]
        mode: Option<SweepMode>,
        /// Base scenario: its robots, gains and path (its own obstacles are replaced).
        #[arg(long, default_value = "paper-part1")]
        scenario: String,
        /// Obstacles per field.
        #[arg(long, default_value_t = 3)]
        per_field: usize,
        /// Largest lateral offset of an obstacle from the leader's path (m).
        #[arg(long, default_value_t = 2.5)]
        spread: f64,
        /// Length of every run (s); overrides the base scenario's `duration`.
        #[arg(long, default_value_t = 40.0)]
        duration: f64,
        /// No obstacle where the leader is in the last this many seconds of its path, so the
        /// formation has time to re-form before the end (s).
        #[arg(long, default_value_t = 13.0)]
        clear_tail: f64,
        /// Measurement noise on (`noise.enabled = true`, the scenario's sigmas and seed).
        #[arg(long)]
        noise: bool,
        /// Replace the base scenario's followers by a wedge of this many (rows 1.2 m apart, 1 m
        /// either side), starting at their slots.
        #[arg(long, value_name = "N")]
        wedge: Option<usize>,
        /// Override a field of the base scenario; repeatable.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Also write every run and the per-mode summary as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// Draw the trajectories of the worst field (largest deviation after 5 s, in the last
        /// mode run) to this PNG, and write that run (CSV, summary, scenario, every figure) to
        /// the directory `<FILE without extension>-run/` beside it.
        #[arg(long, value_name = "FILE")]
        worst_figure: Option<PathBuf>,
        /// Print nothing but the table.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Watch a running system: each robot's state (alive / lost / gone), pose, formation error,
    /// command, deadline misses and rejected commands, restarts seen while watching (a new node
    /// under a known name), the IOAA mode and φ/l, the tick rate, and the loop closure's p50
    /// and p99 over the last second (from the plant publishing a tick's measurements to the last
    /// robot sending its command of the tick, as the plant records it from each command's
    /// send stamp).
    ///
    /// It subscribes to the run's services (never publishes), so the 100 Hz loop does not notice
    /// it. Quit with q or Ctrl-C; the terminal is restored.
    Top {
        /// The run id (the only running one if omitted).
        run_id: Option<String>,
        /// Print one text frame after watching this many seconds, and exit (for scripts).
        #[arg(long, value_name = "S")]
        once: Option<f64>,
        /// The run's scenario, for a multi-host run's `[hosts]`: each host's processes and
        /// whether its link is up (default `runs/RUN_ID/scenario.toml` when it is there).
        #[arg(long, value_name = "FILE")]
        scenario: Option<PathBuf>,
    },
    /// Serve a running system to Foxglove, live, over the Foxglove WebSocket protocol: a 3D
    /// scene (robots coloured by state, estimates, slots, the formation polygon, obstacles with
    /// their d_s and d_r + d_s discs), transforms and poses per robot, plottable per-robot
    /// values (formation deviation, estimation error, command) and IOAA and state events.
    ///
    /// Like `top` it subscribes to the run's services and never publishes, so the run does not
    /// notice it or a client that comes and goes. In Foxglove: Open connection, Foxglove
    /// WebSocket, ws://127.0.0.1:8765; the layout is launch/foxglove-layout.json. It ends with
    /// the run, or on Ctrl-C.
    View {
        /// The run id (the only running one if omitted).
        run_id: Option<String>,
        /// Where to listen (IP:PORT).
        #[arg(long, value_name = "ADDR", default_value = view::DEFAULT_LISTEN)]
        listen: String,
        /// The run's scenario.toml (default runs/RUN_ID/scenario.toml, where `formation run`
        /// writes it without --out).
        #[arg(long, value_name = "FILE")]
        scenario: Option<PathBuf>,
    },
    /// Run a scenario in this one process and write trajectory.csv, summary.json,
    /// scenario.toml and the figures (see `plot`).
    ///
    /// Same scenario and seed give a byte-identical trajectory.csv.
    Sim {
        /// Embedded scenario name or scenario file.
        scenario: String,
        /// Output directory (created if missing).
        #[arg(long, short)]
        out: PathBuf,
        /// Override a scenario field, e.g. `--set duration=5 --set safety.mode=paper
        /// --set followers[1].l=2.0`. Repeatable; VALUE is read as TOML, else as a string.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Print nothing but errors.
        #[arg(long, short)]
        quiet: bool,
        /// Do not draw the figures.
        #[arg(long)]
        no_plots: bool,
    },
    /// Draw the figures of a run directory (from its trajectory.csv, summary.json and
    /// scenario.toml): trajectories, estimation_errors, deviations, deviations_log, shape and
    /// distances, one file each.
    Plot {
        /// A directory written by `formation sim` or `formation run`.
        run_dir: PathBuf,
        /// Where to write the figures (created if missing; default RUN_DIR).
        #[arg(long, short)]
        out: Option<PathBuf>,
        /// Image format.
        #[arg(long, value_enum, default_value_t = plot::Format::Png)]
        format: plot::Format,
    },
    /// Benchmarks: loop-closure latency against the raw iceoryx2 floor and a Unix-socket
    /// baseline, realtime timing, scaling with the followers, criterion micro-benchmarks.
    ///
    /// Runs `formation-bench` (next to this executable) with ARGS; `formation bench --help`
    /// shows its options. Build it in release: `cargo build --release --workspace`.
    #[command(disable_help_flag = true)]
    Bench {
        /// Passed to `formation-bench`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, value_name = "ARGS")]
        args: Vec<String>,
    },
    /// List the embedded scenarios, or print one as TOML.
    Scenarios {
        #[command(subcommand)]
        action: Option<ScenariosAction>,
    },
}

/// How `sweep` makes obstacle fields.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum FieldKind {
    /// Uniformly beside the leader's path.
    Random,
}

/// Safety mode of a sweep.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum SweepMode {
    /// IOAA only, as published.
    Paper,
    /// IOAA plus the safety layer.
    Filter,
}

/// Timing mode of `formation run`.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Mode {
    /// The plant waits for every robot's command of tick k.
    Lockstep,
    /// The plant ticks at 1/T on absolute deadlines.
    Realtime,
}

#[derive(Debug, Subcommand)]
enum ScenariosAction {
    /// Print an embedded scenario's full TOML (copy it to a file to edit it).
    Show {
        /// Embedded scenario name.
        name: String,
    },
}

/// An error that is the user's input, not a failure of the program (exit code 2).
#[derive(Debug)]
struct BadInput(String);

impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

impl From<ScenarioError> for BadInput {
    fn from(e: ScenarioError) -> Self {
        Self(e.to_string())
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    formation_ipc::process::quiet_iceoryx();
    formation_ipc::process::init_logging("formation");
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("formation: error: {e:#}");
            if e.downcast_ref::<BadInput>().is_some() { ExitCode::from(2) } else { ExitCode::from(1) }
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run {
            scenario,
            mode,
            out,
            set,
            inject,
            startup_timeout,
            quiet,
            no_plots,
            host,
            run_id,
            view,
            listen,
        } => {
            let mut s = Scenario::load(&scenario, &set).map_err(BadInput::from)?;
            if !inject.is_empty() {
                s.supervision.inject.extend(inject.iter().cloned());
                s.revalidate(&format!("{scenario} with --inject {}", inject.join(" --inject ")))
                    .map_err(BadInput::from)?;
            }
            if let Some(m) = mode {
                s.timing.mode = match m {
                    Mode::Lockstep => TimingMode::Lockstep,
                    Mode::Realtime => TimingMode::Realtime,
                };
                s.revalidate(&format!("{scenario} with --mode")).map_err(BadInput::from)?;
            }
            if let Some(id) = &run_id {
                formation_ipc::transport::check_run_id(id).map_err(|e| BadInput(format!("--run-id: {e}")))?;
            }
            if let Some(h) = &host {
                let hosts = s
                    .hosts
                    .as_ref()
                    .ok_or_else(|| BadInput(format!("--host {h}: {scenario} has no [hosts] section")))?;
                hosts.host(h).map_err(|e| BadInput(format!("--host: {e}")))?;
                let local = formation_core::hosts::local_run_id(run_id.as_deref().unwrap_or_default(), h);
                formation_ipc::transport::check_run_id(&local)
                    .map_err(|e| BadInput(format!("--run-id with --host {h}: together they name `{local}`: {e}")))?;
            }
            if !(startup_timeout.is_finite() && startup_timeout > 0.0) {
                return Err(BadInput(format!("--startup-timeout {startup_timeout}: must be > 0")).into());
            }
            let view = if view {
                let addr = view::parse_listen(&listen).map_err(|e| BadInput(e.to_string()))?;
                view::check_listen(addr).map_err(|e| BadInput(e.to_string()))?;
                Some(addr)
            } else {
                None
            };
            let outcome = run::run(run::RunOptions {
                scenario: s,
                out,
                startup_timeout: std::time::Duration::from_secs_f64(startup_timeout),
                quiet,
                host,
                run_id,
                view,
            })?;
            if !no_plots && outcome.recorded {
                draw_figures(&outcome.dir, quiet);
            }
            if !quiet {
                println!("run {} complete: {}", outcome.run_id, outcome.dir.display());
            }
            Ok(())
        }
        Command::Sweep {
            obstacles: FieldKind::Random,
            count,
            seed,
            mode,
            scenario,
            per_field,
            spread,
            duration,
            clear_tail,
            noise,
            wedge,
            set,
            json,
            worst_figure,
            quiet,
        } => {
            let mut set_all = vec![format!("duration={duration}")];
            if noise {
                set_all.push("noise.enabled=true".to_string());
            }
            set_all.extend(set.iter().cloned());
            // `with_wedge` validates like a file: 0 or too many followers are refused there.
            let base = Scenario::load(&scenario, &set_all)
                .and_then(|s| match wedge {
                    Some(n) => s.with_wedge(n),
                    None => Ok(s),
                })
                .map_err(BadInput::from)?;
            if !(clear_tail.is_finite() && clear_tail >= 0.0 && clear_tail < base.duration) {
                return Err(BadInput(format!(
                    "--clear-tail {clear_tail}: must be >= 0 s and shorter than the run ({} s)",
                    base.duration
                ))
                .into());
            }
            if count == 0 || per_field == 0 || per_field > formation_core::sensor::MAX_OBSTACLES {
                return Err(BadInput(format!(
                    "--count {count} --per-field {per_field}: need at least one field of 1 to {} obstacles",
                    formation_core::sensor::MAX_OBSTACLES
                ))
                .into());
            }
            if !(spread.is_finite() && spread >= 0.0) {
                return Err(BadInput(format!("--spread {spread}: must be a distance >= 0")).into());
            }
            use formation_core::scenario::SafetyMode;
            let modes = match mode {
                None => vec![SafetyMode::Paper, SafetyMode::Filter],
                Some(SweepMode::Paper) => vec![SafetyMode::Paper],
                Some(SweepMode::Filter) => vec![SafetyMode::Filter],
            };
            let cfg = formation_core::sweep::SweepConfig {
                base,
                count,
                seed,
                obstacles: per_field,
                spread,
                modes,
                threads: 0,
                clear_tail,
            };
            let bar = progress::bar("sweep", "runs", (cfg.count * cfg.modes.len()) as u64, quiet);
            let report = formation_core::sweep::run_sweep(&cfg, &|done, total| {
                if let Some(bar) = &bar {
                    bar.set_length(total as u64);
                    bar.set_position(done as u64);
                }
            });
            if let Some(bar) = bar {
                bar.finish_and_clear();
            }
            print!("{}", report.table());
            if let Some(path) = json {
                let text = serde_json::to_string_pretty(&report).context("encoding the sweep")?;
                std::fs::write(&path, text + "\n").with_context(|| format!("cannot write {}", path.display()))?;
                if !quiet {
                    println!("wrote {}", path.display());
                }
            }
            if let Some(path) = worst_figure {
                worst_field_figure(&cfg, &report, &path, quiet)?;
            }
            Ok(())
        }
        Command::Export { log, csv, json, mcap } => {
            let report = export::export(&log, csv.as_deref(), json.as_deref(), mcap.as_deref())?;
            println!("{report}");
            if report.damage.is_some() {
                anyhow::bail!("{} is damaged; exported what came before the damage", log.display());
            }
            Ok(())
        }
        Command::Top { run_id, once, scenario } => {
            let id = top::pick_run(run_id.as_deref()).map_err(|e| BadInput(format!("{e:#}")))?;
            let once = once.map(|s| std::time::Duration::from_secs_f64(s.clamp(0.0, 3600.0)));
            let path = scenario.clone().unwrap_or_else(|| view::default_scenario_path(&id));
            // A named scenario must load; the default one only when it is there.
            let hosts = match (scenario.is_some(), path.exists()) {
                (false, false) => None,
                _ => Scenario::load(&path.display().to_string(), &[]).map_err(BadInput::from)?.hosts,
            };
            top::top(&id, once, hosts)
        }
        Command::View { run_id, listen, scenario } => {
            let listen = view::parse_listen(&listen).map_err(|e| BadInput(e.to_string()))?;
            view::check_listen(listen).map_err(|e| BadInput(e.to_string()))?;
            let run_id = top::pick_run(run_id.as_deref()).map_err(|e| BadInput(format!("{e:#}")))?;
            let path = scenario.unwrap_or_else(|| view::default_scenario_path(&run_id));
            let path_text = path.display().to_string();
            if !path.exists() {
                return Err(BadInput(format!(
                    "{path_text}: no such file: give the run's scenario with --scenario RUN_DIR/scenario.toml"
                ))
                .into());
            }
            let scenario = Scenario::load(&path_text, &[]).map_err(BadInput::from)?;
            view::view(&view::ViewOptions { run_id, scenario, listen }).map_err(|e| {
                if e.downcast_ref::<view::ListenError>().is_some() { BadInput(format!("{e:#}")).into() } else { e }
            })
        }
        Command::Sim { scenario, out, set, quiet, no_plots } => sim(&scenario, &out, &set, quiet, no_plots),
        Command::Plot { run_dir, out, format } => {
            let data = plot::RunData::load(&run_dir).map_err(|e| BadInput(format!("{e:#}")))?;
            for (path, (w, h)) in plot::draw(&data, out.as_deref().unwrap_or(&run_dir), format)? {
                println!("wrote {} ({w}x{h})", path.display());
            }
            Ok(())
        }
        Command::Bench { args } => bench(&args),
        Command::Scenarios { action: None } => {
            let width = EMBEDDED.iter().map(|(n, _)| n.len()).max().unwrap_or(0);
            for (name, _) in EMBEDDED {
                let s = Scenario::load(name, &[]).map_err(BadInput::from)?;
                println!("{name:<width$}  {}", s.description);
            }
            Ok(())
        }
        Command::Scenarios { action: Some(ScenariosAction::Show { name }) } => {
            let text = formation_core::scenario::embedded(&name).ok_or_else(|| {
                BadInput(format!(
                    "no embedded scenario `{name}` (embedded: {})",
                    EMBEDDED.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
                ))
            })?;
            print!("{text}");
            Ok(())
        }
    }
}

/// Re-runs the worst field of the sweep's last mode with `sim`'s output into
/// `<path without extension>-run/` and copies its trajectories figure to `path`.
fn worst_field_figure(
    cfg: &formation_core::sweep::SweepConfig,
    report: &formation_core::sweep::SweepReport,
    path: &std::path::Path,
    quiet: bool,
) -> anyhow::Result<()> {
    let Some(mode) = report.modes.last() else { return Ok(()) };
    let Some(field) = mode.worst_field else { return Ok(()) };
    let obstacles = report.field_obstacles(field).unwrap_or_default();
    let mut scenario = cfg.base.clone();
    scenario.safety.mode = mode.mode;
    scenario.obstacles = obstacles.iter().map(|o| formation_core::scenario::Obstacle { position: *o }).collect();
    scenario.name = format!("{} field {field} (seed {})", cfg.base.name, cfg.seed);
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "worst".to_string());
    let dir = path.with_file_name(format!("{stem}-run"));
    let file = dir.join("scenario.toml");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    std::fs::write(&file, scenario.to_toml()).with_context(|| format!("cannot write {}", file.display()))?;
    sim(&file.to_string_lossy(), &dir, &[], true, false)?;
    let figure = dir.join("trajectories.png");
    std::fs::copy(&figure, path).with_context(|| format!("cannot copy {} to {}", figure.display(), path.display()))?;
    if !quiet {
        println!(
            "worst field {field} ({}: deviation {:.3} m after {} s): {} (run in {})",
            mode.mode.as_str(),
            mode.worst_deviation_after_5s,
            formation_core::sweep::JUDGED_FROM,
            path.display(),
            dir.display()
        );
    }
    Ok(())
}

fn sim(name: &str, out: &std::path::Path, set: &[String], quiet: bool, no_plots: bool) -> anyhow::Result<()> {
    let scenario = Scenario::load(name, set).map_err(BadInput::from)?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create output directory {}", out.display()))?;
    let csv_path = out.join("trajectory.csv");
    let file = std::fs::File::create(&csv_path).with_context(|| format!("cannot create {}", csv_path.display()))?;
    let mut csv = BufWriter::with_capacity(1 << 20, file);
    let bar = progress::bar(&scenario.name, "ticks", scenario.ticks(), quiet);
    let summary = Simulation::new(&scenario)
        .run(&mut csv, |k, n| {
            if let Some(bar) = &bar {
                bar.set_length(n);
                bar.set_position(k);
            }
        })
        .with_context(|| format!("writing {}", csv_path.display()))?;
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    csv.flush().with_context(|| format!("writing {}", csv_path.display()))?;
    let summary_path = out.join("summary.json");
    let json = serde_json::to_string_pretty(&summary).context("encoding summary.json")?;
    std::fs::write(&summary_path, json + "\n").with_context(|| format!("cannot write {}", summary_path.display()))?;
    let scenario_path = out.join("scenario.toml");
    std::fs::write(&scenario_path, scenario.to_toml())
        .with_context(|| format!("cannot write {}", scenario_path.display()))?;
    if !quiet {
        print!("{}", summary.human());
        println!("wrote {}, {} and {}", csv_path.display(), summary_path.display(), scenario_path.display());
    }
    if !no_plots {
        draw_figures(out, quiet);
    }
    Ok(())
}

/// Draws a finished run's figures as PNG into its directory. The figures are a convenience: the
/// run itself succeeded, so a failure here only warns.
fn draw_figures(dir: &std::path::Path, quiet: bool) {
    match plot::RunData::load(dir).and_then(|d| plot::draw(&d, dir, plot::Format::Png)) {
        Ok(files) if !quiet => println!("drew {} figures in {}", files.len(), dir.display()),
        Ok(_) => {}
        Err(e) => eprintln!("formation: warning: not all figures drawn: {e:#}"),
    }
}

/// `formation bench ARGS`: replaces this process with `formation-bench ARGS` from the directory
/// of this executable.
fn bench(args: &[String]) -> anyhow::Result<()> {
    use std::os::unix::process::CommandExt;
    let exe = std::env::current_exe().context("locating formation")?;
    let path = exe.with_file_name("formation-bench");
    anyhow::ensure!(path.exists(), "{} is missing: build it with `cargo build --release --workspace`", path.display());
    let e = std::process::Command::new(&path).args(args).exec();
    Err(anyhow::anyhow!("running {}: {e}", path.display()))
}
