//! The launcher's child processes: spawned with their output prefixed by name, and always
//! reaped, even when the launcher fails or panics.

use anyhow::Context;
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

/// All children of a run. Dropping it terminates and reaps every one still running.
#[derive(Debug, Default)]
pub struct Children {
    procs: Vec<Proc>,
    /// Where each child's output is also written (`<dir>/<name>.log`, appended across restarts).
    pub log_dir: Option<PathBuf>,
}

/// Where the process binaries are: next to the running `formation`.
pub fn bin_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the formation binary")?;
    exe.parent().map(Path::to_path_buf).context("the formation binary has no directory")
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
    /// Spawns `bin` (a file name in [`bin_dir`]) as `name` with `args`, its output prefixed.
    pub fn spawn(&mut self, name: &str, bin: &str, args: &[String]) -> anyhow::Result<()> {
        let path = bin_dir()?.join(bin);
        anyhow::ensure!(
            path.exists(),
            "{} is missing: build the workspace (`cargo build --workspace`) so it sits next to formation",
            path.display()
        );
        let mut child = Command::new(&path)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting {name} ({})", path.display()))?;
        let log = self.log_dir.as_ref().and_then(|d| {
            let _ = std::fs::create_dir_all(d);
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(d.join(format!("{name}.log")))
                .ok()
                .map(|f| std::sync::Arc::new(std::sync::Mutex::new(f)))
        });
        let mut pumps = Vec::new();
        if let Some(o) = child.stdout.take() {
            pumps.push(pump(name.to_string(), o, false, log.clone()));
        }
        if let Some(e) = child.stderr.take() {
            pumps.push(pump(name.to_string(), e, true, log));
        }
        self.procs.push(Proc { name: name.to_string(), child, pumps, status: None });
        Ok(())
    }

    /// The first child that has exited since the last call, with its status.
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
            .filter_map(|p| Some((p.name.clone(), shared::process::proc_cpu_seconds(p.child.id())?)))
            .collect()
    }

    /// Sends SIGTERM to every running child, waits up to `grace` for them, then SIGKILLs the
    /// rest; reaps all and joins their output pumps.
    pub fn stop_all(&mut self, grace: Duration) {
        for p in &mut self.procs {
            if p.status.is_none() {
                if let Ok(pid) = i32::try_from(p.child.id()) {
                    let _ = kill(Pid::from_raw(pid), Signal::SIGTERM);
                }
            }
        }
        let deadline = Instant::now() + grace;
        for p in &mut self.procs {
            while p.status.is_none() {
                match p.child.try_wait() {
                    Ok(Some(st)) => p.status = Some(st),
                    Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(5)),
                    _ => {
                        let _ = p.child.kill();
                        p.status = p.child.wait().ok();
                        break;
                    }
                }
            }
            for h in p.pumps.drain(..) {
                let _ = h.join();
            }
        }
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.stop_all(Duration::from_secs(3));
    }
}
