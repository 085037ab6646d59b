//! Test helpers: where the binaries are, unique scratch directories, running a command.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};

/// The directory holding the workspace's binaries: the test executable lives in
/// `target/<profile>/deps/`, the binaries in `target/<profile>/`.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent().and_then(Path::parent).expect("target/<profile>").to_path_buf()
}

/// The path of binary `name`, failing with a clear message if it has not been built.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.exists(),
        "{} is missing: run `cargo build --workspace --all-targets` before `cargo test --workspace`",
        p.display()
    );
    p
}

/// A fresh directory under the target dir, removed when dropped.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(tag: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let p = bin_dir().join("test-scratch").join(format!(
            "{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("scratch dir");
        Self(p)
    }
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        // A failed test keeps its directory to look at; so does every test with
        // FORMATION_TEST_KEEP set.
        if !std::thread::panicking() && std::env::var_os("FORMATION_TEST_KEEP").is_none() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Runs `formation` with `args`, returning its output.
pub fn formation(args: &[&str]) -> Output {
    Command::new(bin("formation")).args(args).output().expect("run formation")
}

/// Stdout and stderr for assertion messages.
pub fn text(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A `formation run` in the background. Dropping it ends the run (SIGINT to its process group,
/// then SIGKILL), kills anything of its run still alive, removes its iceoryx2 files, and on
/// failure prints its output.
pub struct Launch {
    pub child: Option<std::process::Child>,
    pub out: std::path::PathBuf,
    pub output: Option<Output>,
}

impl Launch {
    /// Starts `formation run ARGS --out OUT` in its own process group (as a shell would).
    pub fn start(args: &[&str], out: &Path) -> Self {
        let formation = bin("formation").display().to_string();
        Self::start_with(&[&formation], args, out)
    }

    /// Starts `PREFIX... run ARGS --out OUT`, e.g. `ip netns exec NS formation run …`.
    pub fn start_with(prefix: &[&str], args: &[&str], out: &Path) -> Self {
        use std::os::unix::process::CommandExt;
        let child = Command::new(prefix[0])
            .args(&prefix[1..])
            .arg("run")
            .args(args)
            .arg("--out")
            .arg(out)
            .process_group(0)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("spawn formation run");
        Self { child: Some(child), out: out.to_path_buf(), output: None }
    }

    /// Waits for the run to end by itself, up to `limit`.
    pub fn wait(&mut self, limit: std::time::Duration) -> &Output {
        let deadline = std::time::Instant::now() + limit;
        let mut child = self.child.take().expect("running");
        loop {
            if child.try_wait().expect("try_wait").is_some() {
                break;
            }
            if std::time::Instant::now() > deadline {
                signal_group(&child, nix::sys::signal::Signal::SIGKILL);
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        self.output = Some(child.wait_with_output().expect("wait formation"));
        self.output.as_ref().expect("output")
    }

    /// The run id, once the launcher has written it.
    pub fn run_id(&self) -> Option<String> {
        std::fs::read_to_string(self.out.join("run-id")).ok().map(|s| s.trim().to_string())
    }

    /// Waits until `cond` holds (polling), up to `limit`; returns whether it did.
    pub fn wait_for(&self, limit: std::time::Duration, mut cond: impl FnMut(&Self) -> bool) -> bool {
        let deadline = std::time::Instant::now() + limit;
        while std::time::Instant::now() < deadline {
            if cond(self) {
                return true;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        false
    }

    /// Sends `sig` to the launcher's whole process group (what Ctrl-C in a terminal does).
    pub fn signal(&self, sig: nix::sys::signal::Signal) {
        if let Some(c) = &self.child {
            signal_group(c, sig);
        }
    }

    /// Sends `sig` to the launcher alone.
    pub fn signal_launcher(&self, sig: nix::sys::signal::Signal) {
        if let Some(c) = &self.child {
            let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(c.id() as i32), sig);
        }
    }
}

fn signal_group(c: &std::process::Child, sig: nix::sys::signal::Signal) {
    let _ = nix::sys::signal::killpg(nix::unistd::Pid::from_raw(c.id() as i32), sig);
}

/// Processes whose command line mentions `needle`.
pub fn processes_with(needle: &str) -> Vec<i32> {
    let me = std::process::id() as i32;
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir("/proc") {
        for e in rd.flatten() {
            let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else { continue };
            if pid == me {
                continue;
            }
            if let Ok(cmd) = std::fs::read(e.path().join("cmdline")) {
                if String::from_utf8_lossy(&cmd).contains(needle) {
                    out.push(pid);
                }
            }
        }
    }
    out
}

impl Drop for Launch {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            signal_group(&c, nix::sys::signal::Signal::SIGINT);
            let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
            while std::time::Instant::now() < deadline && c.try_wait().ok().flatten().is_none() {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            signal_group(&c, nix::sys::signal::Signal::SIGKILL);
            self.output = c.wait_with_output().ok();
        }
        if let Some(id) = self.run_id() {
            for pid in processes_with(&id) {
                let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), nix::sys::signal::Signal::SIGKILL);
            }
            let _ = formation_ipc::transport::remove_namespace(&id);
        }
        if std::thread::panicking() {
            if let Some(o) = &self.output {
                eprintln!("--- formation run output ---\n{}", text(o));
            }
        }
    }
}

/// Multi-process runs take both cores (lockstep runs as fast as it can): every test that starts
/// a `formation` process holds this, so a realtime run is never starved by another test's
/// lockstep run, nor by a burst of short-lived processes (CI's bridge bench once kept 91 of 200
/// loop samples beside the bad-scenario checks).
pub fn exclusive() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Whether the plant itself could not keep 100 Hz in this run (its wake-up p99 over 2 ms): then
/// every robot is braked for a tick or two whenever the plant wakes late, and tests that count
/// lost ticks or look at a single tick must allow for it. Lockstep runs never are.
pub fn plant_overloaded(s: &serde_json::Value) -> bool {
    s["timing"]["mode"] == "realtime" && s["timing"]["wakeup_latency_us"]["p99"].as_f64().is_some_and(|p| p >= 2000.0)
}

/// `name` is back in its slot at the end of the run described by summary `s`: within 5 cm at the
/// last tick. On an overloaded machine (see `plant_overloaded`) the last tick may fall in a brake
/// (CI once braked every robot two ticks before the end, leaving f1 5.6 cm off after 13 s back in
/// its slot), so there the RMS deviation over the last 5 s must be within 5 cm instead.
pub fn assert_back_in_slot(s: &serde_json::Value, name: &str) {
    let r = &s["robots"][name];
    let last = r["final_deviation"].as_f64().expect("final_deviation");
    if last < 0.05 {
        return;
    }
    let rms = r["rms_deviation_last_5s"].as_f64().expect("rms_deviation_last_5s");
    assert!(
        plant_overloaded(s) && rms < 0.05,
        "{name} is {last} m from its slot at the end (RMS over the last 5 s {rms} m): {s}"
    );
    eprintln!("{name}: {last:.3} m off at the last tick of an overloaded run, RMS over the last 5 s {rms:.3} m");
}
