//! What every process binary shares: the arguments that join a run, the scenario, and the exit
//! code convention (0 ok, 1 runtime failure, 2 bad usage or input).

use formation_core::scenario::{Scenario, ScenarioError};
use std::process::ExitCode;

/// The arguments that join a process to a run.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// Run id: the iceoryx2 namespace of the run to join (`formation run` prints it and writes
    /// it to the run directory).
    #[arg(long, value_name = "ID")]
    pub run_id: String,
    /// Scenario: an embedded name or a TOML file. Use the run's own `scenario.toml` (in its run
    /// directory) so every process agrees.
    #[arg(long, value_name = "SCENARIO")]
    pub scenario: String,
    /// Override a scenario field (as `formation --set`); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl RunArgs {
    /// Loads and validates the scenario.
    pub fn scenario(&self) -> Result<Scenario, ScenarioError> {
        Scenario::load(&self.scenario, &self.set)
    }
}

/// Runs `f` and maps its result to the exit code, printing the error chain as `NAME: error: …`.
pub fn main_with(name: &str, f: impl FnOnce() -> anyhow::Result<()>) -> ExitCode {
    quiet_iceoryx();
    init_logging(name);
    match f() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: error: {e:#}");
            if e.downcast_ref::<ScenarioError>().is_some() { ExitCode::from(2) } else { ExitCode::from(1) }
        }
    }
}

/// iceoryx2 logs warnings we do not act on (e.g. that no config file was loaded: every process
/// builds its run's config in code); show only errors unless `IOX2_LOG_LEVEL` says otherwise.
pub fn quiet_iceoryx() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

/// Logs through `tracing` to stderr: `RUST_LOG` filters (default `info`); each line names the
/// process (the launcher also copies it to the run directory's `logs/<name>.log`).
pub fn init_logging(name: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .without_time()
        .with_target(false)
        .with_level(true)
        .try_init();
    tracing::debug!("{name} logging through tracing");
}

/// The end of every process loop's WaitSet callback: go on after a good step, or keep the
/// error in `failure` and stop the loop (the caller returns it after the WaitSet).
pub fn keep_going(
    step: anyhow::Result<()>,
    failure: &mut Option<anyhow::Error>,
) -> iceoryx2::prelude::CallbackProgression {
    match step {
        Ok(()) => iceoryx2::prelude::CallbackProgression::Continue,
        Err(e) => {
            *failure = Some(e);
            iceoryx2::prelude::CallbackProgression::Stop
        }
    }
}

/// Clock ticks per second of `/proc/<pid>/stat` times (USER_HZ).
pub fn clock_ticks() -> f64 {
    match nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK) {
        Ok(Some(t)) if t > 0 => t as f64,
        _ => 100.0,
    }
}

/// utime + stime (fields 14, 15) of a `/proc/<pid>/stat` line, in clock ticks. The command name
/// (field 2) may hold spaces and parentheses, so fields are counted from the last `)`.
pub fn parse_cpu_ticks(line: &str) -> Option<u64> {
    let f: Vec<&str> = line[line.rfind(')')? + 1..].split_whitespace().collect();
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

/// Process `pid`'s CPU seconds (user + system, all threads) so far, if it still exists.
pub fn proc_cpu_seconds(pid: u32) -> Option<f64> {
    let line = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    parse_cpu_ticks(&line).map(|t| t as f64 / clock_ticks())
}

/// `[timing] priority` (realtime runs): puts this process on SCHED_FIFO at that priority and
/// locks its memory (`mlockall`, current and future pages, so no page fault or swap-in lands
/// on a tick), as control engineers run a real-time loop. Where the system does not permit it
/// (no CAP_SYS_NICE or RLIMIT_RTPRIO; a memory-lock limit) it warns with the reason and goes
/// on with what it got: normal scheduling, or SCHED_FIFO without the lock. Lockstep runs
/// ignore it: their chain runs flat out, and on SCHED_FIFO it would starve everything else on
/// the machine. Call it before the process starts threads (the policy is the calling
/// thread's, inherited by later ones).
pub fn realtime_scheduling(name: &str, scenario: &Scenario) {
    use formation_core::scenario::TimingMode;
    let Some(priority) = scenario.timing.priority else { return };
    if scenario.timing.mode != TimingMode::Realtime {
        tracing::warn!(
            "{name}: timing.priority = {priority} applies to realtime runs; lockstep keeps normal scheduling"
        );
        return;
    }
    if let Err(e) = set_fifo(priority) {
        tracing::warn!(
            "{name}: SCHED_FIFO priority {priority} refused ({e}: it needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO of {priority}); running at normal scheduling"
        );
        return;
    }
    match lock_memory() {
        Ok(()) => tracing::info!("{name}: SCHED_FIFO priority {priority}, memory locked"),
        Err(e) => tracing::warn!(
            "{name}: SCHED_FIFO priority {priority}, but memory not locked ({e}: raise `ulimit -l` or grant CAP_IPC_LOCK)"
        ),
    }
}

/// This thread back on normal scheduling (SCHED_OTHER), for a helper thread of a process on
/// SCHED_FIFO ([`realtime_scheduling`]); nothing changes for one already there.
#[allow(unsafe_code)]
pub fn normal_scheduling() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: a plain system call on the calling thread (pid 0) with an initialised argument.
    let _ = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
}

/// This thread on SCHED_FIFO at `priority` (1-99).
#[allow(unsafe_code)]
fn set_fifo(priority: u8) -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: i32::from(priority) };
    // SAFETY: a plain system call on the calling thread (pid 0) with an initialised argument.
    let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if r == 0 { Ok(()) } else { Err(std::io::Error::last_os_error()) }
}

/// Every page of this process locked in memory, those mapped later too.
#[allow(unsafe_code)]
fn lock_memory() -> std::io::Result<()> {
    // SAFETY: a plain system call with the documented flags; it touches no Rust memory.
    let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if r == 0 { Ok(()) } else { Err(std::io::Error::last_os_error()) }
}
