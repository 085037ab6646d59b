//! `formation`: the command users type. Runs scenarios in one process (`sim`), lists and
//! prints the embedded scenarios (`scenarios`).

use anyhow::Context;
use clap::{Parser, Subcommand};
use shared::scenario::{EMBEDDED, Scenario, ScenarioError};
use shared::sim::Simulation;
use std::io::{BufWriter, IsTerminal, Write};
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
    /// Run a scenario in this one process and write trajectory.csv and summary.json.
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
    },
    /// List the embedded scenarios, or print one as TOML.
    Scenarios {
        #[command(subcommand)]
        action: Option<ScenariosAction>,
    },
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
        Command::Sim { scenario, out, set, quiet } => sim(&scenario, &out, &set, quiet),
        Command::Scenarios { action: None } => {
            let width = EMBEDDED.iter().map(|(n, _)| n.len()).max().unwrap_or(0);
            for (name, _) in EMBEDDED {
                let s = Scenario::load(name, &[]).map_err(BadInput::from)?;
                println!("{name:<width$}  {}", s.description);
            }
            Ok(())
        }
        Command::Scenarios { action: Some(ScenariosAction::Show { name }) } => {
            let text = shared::scenario::embedded(&name).ok_or_else(|| {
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

fn sim(name: &str, out: &std::path::Path, set: &[String], quiet: bool) -> anyhow::Result<()> {
    let scenario = Scenario::load(name, set).map_err(BadInput::from)?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create output directory {}", out.display()))?;
    let csv_path = out.join("trajectory.csv");
    let file = std::fs::File::create(&csv_path).with_context(|| format!("cannot create {}", csv_path.display()))?;
    let mut csv = BufWriter::with_capacity(1 << 20, file);
    let show_progress = !quiet && std::io::stderr().is_terminal();
    let mut last_pct = u64::MAX;
    let summary = Simulation::new(&scenario)
        .run(&mut csv, |k, n| {
            if show_progress {
                let pct = k * 100 / n.max(1);
                if pct != last_pct {
                    last_pct = pct;
                    eprint!("\r{}: tick {k}/{n} ({pct}%)", scenario.name);
                    if k == n {
                        eprintln!();
                    }
                }
            }
        })
        .with_context(|| format!("writing {}", csv_path.display()))?;
    csv.flush().with_context(|| format!("writing {}", csv_path.display()))?;
    let summary_path = out.join("summary.json");
    let json = serde_json::to_string_pretty(&summary).context("encoding summary.json")?;
    std::fs::write(&summary_path, json + "\n").with_context(|| format!("cannot write {}", summary_path.display()))?;
    if !quiet {
        print!("{}", summary.human());
        println!("wrote {} and {}", csv_path.display(), summary_path.display());
    }
    Ok(())
}
