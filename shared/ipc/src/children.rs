//! The child processes of a run, for `formation run` and `formation bench` alike: spawned, always
//! reaped (even when the parent fails or panics), and waited for until each has joined the run.

use crate::transport::{self, Ipc, Timer};
use anyhow::Context;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// One child process.
#[derive(Debug)]
pub struct Proc {
    /// Its name in the run (`plant`, `sensor`, `leader`, `f1`, …).
    pub name: String,
    child: Child,
    pumps: Vec<JoinHandle<()>>,
    /// Its exit status once reaped.
    pub status: Option<ExitStatus>,
}

impl Proc {
    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }
}

/// The children of one run. Dropping it terminates and reaps every one still running, so no
/// child outlives a failed or panicking run.
#[derive(Debug, Default)]
pub struct Children {
    procs: Vec<Proc>,
    /// Each child's output copied line by line, prefixed with its name (`[f1] …`), to this
    /// process's stdout and stderr. Without it a child's stderr is passed through and its
    /// stdout dropped.
    pub prefix_output: bool,
    /// With `prefix_output`: where each child's output is also written (`<dir>/<name>.log`,
    /// appended across restarts).
    pub log_dir: Option<PathBuf>,
}

/// Copies a child's output line by line to ours, prefixed with its name, and to its log file.
fn pump<R: std::io::Read + Send + 'static>(
    name: String,
    src: R,
    to_stderr: bool,
    log: Option<std::sync::Arc<std::sync::Mutex<std::fs::File>>>,
) -> JoinHandle<()> {
    std::thread::spawn(move || {
        for line in BufReader::new(src).lines() {
            let Ok(line) = line else { break };
            if to_stderr {
                let _ = writeln!(std::io::stderr(), "[{name}] {line}");
            } else {
                let _ = writeln!(std::io::stdout(), "[{name}] {line}");
            }
            if let Some(Ok(mut f)) = log.as_ref().map(|l| l.lock()) {
                let _ = writeln!(f, "{line}");
            }
        }
    })
}

impl Children {
    /// Children whose output is prefixed with their names and also written to `log_dir`.
    pub fn prefixed(log_dir: Option<PathBuf>) -> Self {
        Self { procs: Vec::new(), prefix_output: true, log_dir }
    }

    /// The processes, in spawn order (restarts included).
    pub fn procs(&self) -> &[Proc] {
        &self.procs
    }

    /// Spawns `path` with `args` as `name`; stdin null.
    pub fn spawn(&mut self, name: &str, path: &Path, args: &[String]) -> anyhow::Result<()> {
        self.spawn_with_env(name, path, args, &[])
    }

    /// [`Children::spawn`] with extra environment variables.
    pub fn spawn_with_env(
        &mut self,
        name: &str,
        path: &Path,
        args: &[String],
        env: &[(&str, &str)],
    ) -> anyhow::Result<()> {
        anyhow::ensure!(
            path.exists(),
            "{} is missing: build the workspace (`cargo build --workspace`) so it sits next to formation",
            path.display()
        );
        let (out, err) =
            if self.prefix_output { (Stdio::piped(), Stdio::piped()) } else { (Stdio::null(), Stdio::inherit()) };
        let mut child = Command::new(path)
            .args(args)
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .with_context(|| format!("starting {name} ({})", path.display()))?;
        let mut pumps = Vec::new();
        if self.prefix_output {
            let log = self.log_dir.as_ref().and_then(|d| {
                let _ = std::fs::create_dir_all(d);
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(d.join(format!("{name}.log")))
                    .ok()
                    .map(|f| std::sync::Arc::new(std::sync::Mutex::new(f)))
            });
            if let Some(o) = child.stdout.take() {
                pumps.push(pump(name.to_string(), o, false, log.clone()));
            }
            if let Some(e) = child.stderr.take() {
                pumps.push(pump(name.to_string(), e, true, log));
            }
        }
        self.procs.push(Proc { name: name.to_string(), child, pumps, status: None });
        Ok(())
    }

    /// The first child that has exited and not been reported yet, with its status.
    pub fn exited(&mut self) -> Option<(String, ExitStatus)> {
        for p in &mut self.procs {
            if p.status.is_none() {
                if let Ok(Some(st)) = p.child.try_wait() {
                    p.status = Some(st);
                    return Some((p.name.clone(), st));
                }
            }
        }
        None
    }

    /// Sends `sig` to the running process called `name`; returns whether there was one.
    pub fn signal(&self, name: &str, sig: Signal) -> bool {
        self.procs
            .iter()
            .filter(|p| p.status.is_none() && p.name == name)
            .any(|p| i32::try_from(p.child.id()).is_ok_and(|pid| kill(Pid::from_raw(pid), sig).is_ok()))
    }

    /// Whether a process called `name` is running.
    pub fn running(&self, name: &str) -> bool {
        self.procs.iter().any(|p| p.status.is_none() && p.name == name)
    }

    /// CPU time (user + system, seconds) each running child has used so far, from
    /// `/proc/<pid>/stat`.
    pub fn cpu_seconds(&self) -> Vec<(String, f64)> {
        self.procs
            .iter()
            .filter(|p| p.status.is_none())
            .filter_map(|p| Some((p.name.clone(), crate::process::proc_cpu_seconds(p.child.id())?)))
            .collect()
    }

    /// Waits (blocking) for every child to end by itself; returns their statuses.
    pub fn wait_all(&mut self) -> anyhow::Result<Vec<(String, ExitStatus)>> {
        for p in &mut self.procs {
            if p.status.is_none() {
                p.status = Some(p.child.wait().with_context(|| format!("waiting for {}", p.name))?);
            }
        }
        Ok(self.statuses())
    }

    /// Waits up to `grace` for every child to end by itself; then stops the rest as
    /// [`Children::stop_all`] does. Returns whether all ended by themselves, and the statuses.
    pub fn wait_all_for(&mut self, grace: Duration) -> (bool, Vec<(String, ExitStatus)>) {
        let all = self.reap_until(Instant::now() + grace);
        (all, self.stop_all(Duration::from_secs(1)))
    }

    /// Reaps every child that ends before `deadline` (checking every 2 ms, sleeping in between);
    /// returns whether all have ended.
    fn reap_until(&mut self, deadline: Instant) -> bool {
        let mut all = true;
        for p in &mut self.procs {
            while p.status.is_none() {
                match p.child.try_wait() {
                    Ok(Some(st)) => p.status = Some(st),
                    Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(2)),
                    _ => {
                        all = false;
                        break;
                    }
                }
            }
        }
        all
    }

    /// Sends SIGTERM to every running child, gives them `grace` to end (checking every 2 ms,
    /// sleeping in between), SIGKILLs the rest, reaps all and joins their output pumps.
    /// Returns every child's status.
    pub fn stop_all(&mut self, grace: Duration) -> Vec<(String, ExitStatus)> {
        for p in &self.procs {
            if p.status.is_none() {
                if let Ok(pid) = i32::try_from(p.pid()) {
                    let _ = kill(Pid::from_raw(pid), Signal::SIGTERM);
                }
            }
        }
        self.reap_until(Instant::now() + grace);
        for p in &mut self.procs {
            if p.status.is_none() {
                let _ = p.child.kill();
                p.status = p.child.wait().ok();
            }
            for h in p.pumps.drain(..) {
                let _ = h.join();
            }
        }
        self.statuses()
    }

    fn statuses(&self) -> Vec<(String, ExitStatus)> {
        self.procs.iter().filter_map(|p| p.status.map(|s| (p.name.clone(), s))).collect()
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.stop_all(Duration::from_secs(3));
    }
}

/// Fails naming the first child that did not exit with status 0.
pub fn check_statuses(st: &[(String, ExitStatus)]) -> anyhow::Result<()> {
    match st.iter().find(|(_, s)| !s.success()) {
        Some((name, s)) => anyhow::bail!("{name} ended with {s}"),
        None => Ok(()),
    }
}

/// Why the processes of a run did not all join it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StartFailure {
    /// A child ended during start-up.
    Exited {
        /// Its name.
        name: String,
        /// How it ended.
        status: ExitStatus,
    },
    /// These processes did not announce themselves within the start-up time.
    Missing(Vec<String>),
    /// A signal (Ctrl-C, SIGTERM) ended the wait.
    Interrupted,
}

/// Waits until every process in `expected` (its ready event id on `formation/ready`, its
/// name) has announced itself on `ready`, a child of `children` ended, `timeout` passed or a
/// signal came. `timer` paces the checks (every 20 ms) and is left running. On return
/// `expected` holds the processes still missing.
pub fn wait_until_ready(
    ready: &iceoryx2::port::listener::Listener<Ipc>,
    timer: &Timer,
    children: &mut Children,
    expected: &mut Vec<(EventId, String)>,
    timeout: Duration,
) -> anyhow::Result<Result<(), StartFailure>> {
    let ws = transport::waitset()?;
    let g_ready = transport::attach(&ws, "ready", ready)?;
    let g_timer = transport::attach(&ws, "timer", timer)?;
    timer.every(Duration::from_millis(20))?;
    let deadline = Instant::now() + timeout;
    let mut failure: Option<StartFailure> = None;
    let r = transport::wait_and_process(&ws, "waiting for the processes", |id| {
        // `formation/ready` has a notifier per process: iceoryx2 0.10 can leave such a
        // listener NOTIFIED with an empty socket, after which the WaitSet never reports it
        // again (../shared/SPEC.md §9). It is drained on every timer tick too.
        if id.has_event_from(&g_ready) || id.has_event_from(&g_timer) {
            let _ = ready.try_wait(|e| expected.retain(|(x, _)| *x != e.id));
        }
        if id.has_event_from(&g_timer) {
            timer.ack();
            if let Some((name, status)) = children.exited() {
                failure = Some(StartFailure::Exited { name, status });
            } else if Instant::now() > deadline {
                failure = Some(StartFailure::Missing(expected.iter().map(|(_, n)| n.clone()).collect()));
            }
        }
        if expected.is_empty() || failure.is_some() { CallbackProgression::Stop } else { CallbackProgression::Continue }
    })?;
    Ok(match failure {
        Some(f) => Err(f),
        None if !matches!(r, WaitSetRunResult::StopRequest) => Err(StartFailure::Interrupted),
        None => Ok(()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn children_are_reaped_and_their_statuses_checked() {
        let mut c = Children::default();
        c.spawn("sleeper", Path::new("/bin/sleep"), &["30".to_string()]).unwrap();
        assert!(c.running("sleeper"));
        let st = c.stop_all(Duration::from_secs(2));
        assert_eq!(st.len(), 1);
        assert!(check_statuses(&st).is_err(), "a terminated child did not succeed");
        assert!(!c.running("sleeper"));
        let e = c.spawn("nothing", Path::new("/no/such/binary"), &[]).unwrap_err();
        assert!(format!("{e}").contains("is missing"), "{e}");
    }

    #[test]
    fn prefixed_output_goes_to_the_log_file() {
        let dir = std::env::temp_dir().join(format!("formation-children-{}", std::process::id()));
        let mut c = Children::prefixed(Some(dir.clone()));
        c.spawn("echo", Path::new("/bin/echo"), &["hello".to_string()]).unwrap();
        let (all, st) = c.wait_all_for(Duration::from_secs(10));
        assert!(all && check_statuses(&st).is_ok());
        let log = std::fs::read_to_string(dir.join("echo.log")).unwrap();
        assert_eq!(log, "hello\n");
        let _ = std::fs::remove_dir_all(dir);
    }
}
