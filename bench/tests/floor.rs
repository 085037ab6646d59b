//! `formation-bench --throughput` end to end: a short floor run (and a short real run when
//! `formation` was built next to it) completes, prints its table, and leaves no process and no
//! namespace. The other sections are tested through `formation bench` in `tests/bench.rs`.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Test code: a panic is the failure report.

use std::path::{Path, PathBuf};
use std::process::Command;

fn floor_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_formation-bench"))
}

/// Run ids printed as `(run <id>` in the output.
fn run_ids(out: &str) -> Vec<String> {
    out.split("(run ").skip(1).filter_map(|s| s.split([';', ')']).next()).map(str::to_string).collect()
}

fn assert_clean(out: &str, expect: usize) {
    let ids = run_ids(out);
    assert_eq!(ids.len(), expect, "{out}");
    for id in ids {
        assert!(formation_ipc::transport::namespace_files(&id).is_empty(), "namespace of {id} left behind");
        // No process of the run is left: none has the run id on its command line.
        for e in std::fs::read_dir("/proc").unwrap().flatten() {
            if let Ok(c) = std::fs::read(e.path().join("cmdline")) {
                assert!(!String::from_utf8_lossy(&c).contains(&id), "a process of {id} is still alive");
            }
        }
    }
}

#[test]
fn floor_only_runs_and_cleans_up() {
    let o = Command::new(floor_bin())
        .args(["--throughput", "--ticks", "300", "--followers", "3", "--repeat", "2", "--floor-only"])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{out}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("median floor"), "{out}");
    assert!(out.contains("floor 2: 300 ticks"), "{out}");
    assert!(!out.contains("ratio"), "{out}");
    assert_clean(&out, 2);
}

#[test]
fn floor_and_real() {
    let formation = floor_bin().parent().unwrap().join("formation");
    assert!(
        Path::new(&formation).exists(),
        "{} is missing: run `cargo build --workspace` before `cargo test --workspace`",
        formation.display()
    );
    let o = Command::new(floor_bin()).args(["--throughput", "--ticks", "100", "--repeat", "1"]).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{out}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("real 1: 101 ticks"), "{out}");
    assert!(out.contains("ratio real/floor per-tick time"), "{out}");
    assert_clean(&out, 2);
}

#[test]
fn bad_arguments_fail() {
    let o = Command::new(floor_bin()).args(["--throughput", "--ticks", "0"]).output().unwrap();
    assert!(!o.status.success());
    let o = Command::new(floor_bin()).args(["--role", "follower", "--run-id", "x", "--index", "3"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn a_stuck_run_is_reported_and_reaped() {
    use nix::sys::signal::{Signal, kill};
    use nix::unistd::Pid;
    use std::time::{Duration, Instant};
    let child = Command::new(floor_bin())
        .args(["--throughput", "--ticks", "100000000", "--repeat", "1", "--floor-only", "--stall", "1"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Freeze the sensor once the run is going: the chain stops, as when a wake-up is lost.
    let deadline = Instant::now() + Duration::from_secs(30);
    let sensor = loop {
        assert!(Instant::now() < deadline, "no sensor role appeared");
        let kids = std::fs::read_to_string(format!("/proc/{0}/task/{0}/children", child.id())).unwrap_or_default();
        let found = kids.split_whitespace().find(|p| {
            let c = std::fs::read(format!("/proc/{p}/cmdline")).unwrap_or_default();
            String::from_utf8_lossy(&c).contains("sensor")
        });
        if let Some(p) = found {
            break p.parse::<i32>().unwrap();
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(Duration::from_millis(500));
    kill(Pid::from_raw(sensor), Signal::SIGSTOP).unwrap();
    let o = child.wait_with_output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert_eq!(o.status.code(), Some(1), "{out}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("floor 1: STALLED after"), "{out}");
    assert!(out.contains("STALLED: 1 of 1 floor runs"), "{out}");
    assert!(!std::path::Path::new(&format!("/proc/{sensor}")).exists(), "the frozen sensor was not reaped");
    assert_clean(&out, 1);
}

#[test]
fn too_many_followers_is_refused_before_anything_starts() {
    let o = Command::new(floor_bin()).args(["--scaling", "--followers-list", "1,129"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("129 followers"), "{err}");
    assert!(String::from_utf8_lossy(&o.stdout).is_empty(), "it started something");
}
