//! `formation-floor` end to end: a short floor run (and a short real run when `formation` was
//! built next to it) completes, prints its table, and leaves no process and no namespace.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Test code: a panic is the failure report.

use std::path::{Path, PathBuf};
use std::process::Command;

fn floor_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_formation-floor"))
}

/// Run ids printed as `(run <id>` in the output.
fn run_ids(out: &str) -> Vec<String> {
    out.split("(run ").skip(1).filter_map(|s| s.split([';', ')']).next()).map(str::to_string).collect()
}

fn assert_clean(out: &str, expect: usize) {
    let ids = run_ids(out);
    assert_eq!(ids.len(), expect, "{out}");
    for id in ids {
        assert!(shared::transport::namespace_files(&id).is_empty(), "namespace of {id} left behind");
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
        .args(["--ticks", "300", "--followers", "3", "--repeat", "2", "--floor-only"])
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
    let o = Command::new(floor_bin()).args(["--ticks", "100", "--repeat", "1"]).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{out}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("real 1: 101 ticks"), "{out}");
    assert!(out.contains("ratio real/floor per-tick time"), "{out}");
    assert_clean(&out, 2);
}

#[test]
fn bad_arguments_fail() {
    let o = Command::new(floor_bin()).args(["--ticks", "0"]).output().unwrap();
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
        .args(["--ticks", "100000000", "--repeat", "1", "--floor-only", "--stall", "1"])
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
fn quick_latency_and_scaling_write_json_and_clean_up() {
    let json = std::env::temp_dir().join(format!("formation-floor-test-{}.json", std::process::id()));
    let o =
        Command::new(floor_bin()).args(["--latency", "--scaling", "--quick", "--json"]).arg(&json).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{out}\n{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let _ = std::fs::remove_file(&json);
    for k in ["loop", "floor", "uds", "machine", "scaling"] {
        assert!(v.get(k).is_some(), "no {k} in {v}");
    }
    for k in ["p50_us", "p90_us", "p99_us", "p999_us", "max_us", "samples"] {
        assert!(v["loop"][k].is_number(), "loop.{k} in {v}");
        assert!(v["floor"][k].is_number(), "floor.{k} in {v}");
        assert!(v["uds"][k].is_number(), "uds.{k} in {v}");
    }
    assert!(v["floor"]["samples"].as_u64().unwrap() >= 300, "{v}");
    for k in ["nproc", "model_name", "kernel"] {
        assert!(v["machine"].get(k).is_some(), "machine.{k} in {v}");
    }
    let rows = v["scaling"].as_array().unwrap();
    assert_eq!(rows.len(), 4, "{v}"); // floor and real, 1 and 2 followers
    for r in rows {
        for k in [
            "followers",
            "lockstep_ticks_per_s",
            "loop_p99_us",
            "realtime_misses",
            "cpu_percent",
            "rss_mb_total",
            "shm_mb",
        ] {
            assert!(r.get(k).is_some(), "scaling.{k} in {r}");
        }
        assert!(r["lockstep_ticks_per_s"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["shm_mb"].as_f64().unwrap() > 0.0, "{r}");
    }
    assert!(out.contains("loop/floor"), "{out}");
    assert!(out.contains("loop/uds"), "{out}");
    // 1 floor + 1 real (latency), 2 floor + 2 real (scaling).
    assert_clean(&out, 6);
    // The wrapped binary directories are gone.
    let dir = floor_bin().parent().unwrap().to_path_buf();
    for e in std::fs::read_dir(&dir).unwrap().flatten() {
        assert!(!e.file_name().to_string_lossy().starts_with(".formation-floor-"), "{:?} left behind", e.path());
    }
}

#[test]
fn too_many_followers_is_refused_before_anything_starts() {
    let o = Command::new(floor_bin()).args(["--scaling", "--followers-list", "1,65"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("65 followers"), "{err}");
    assert!(String::from_utf8_lossy(&o.stdout).is_empty(), "it started something");
}
