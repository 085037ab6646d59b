//! CPU time from `/proc/<pid>/stat` and `getrusage`, memory and shared memory in use, and the
//! children of a process (the child processes themselves are `formation_ipc::children`).

use anyhow::Context;
use nix::sys::resource::{UsageWho, getrusage};

pub use formation_ipc::children::{Children, StartFailure, check_statuses, wait_until_ready};
pub use formation_ipc::process::{clock_ticks, parse_cpu_ticks};

/// The fields of a `/proc/<pid>/stat` line after the `(comm)`: index 0 is field 3 (state).
fn stat_fields(line: &str) -> Option<Vec<&str>> {
    let close = line.rfind(')')?;
    Some(line[close + 1..].split_whitespace().collect())
}

/// The parent pid (field 4) of a `/proc/<pid>/stat` line.
pub fn parse_ppid(line: &str) -> Option<u32> {
    stat_fields(line)?.get(1)?.parse().ok()
}

/// Process `pid`'s CPU seconds (user + system, all threads) so far, if it still exists.
pub fn proc_cpu_s(pid: u32, hz: f64) -> Option<f64> {
    let line = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    parse_cpu_ticks(&line).map(|t| t as f64 / hz)
}

/// The children of `pid`: from `/proc/<pid>/task/*/children`, or by scanning `/proc` for its
/// parent pid where the kernel lacks that file.
pub fn children_of(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    let mut have_file = false;
    if let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for t in tasks.flatten() {
            if let Ok(s) = std::fs::read_to_string(t.path().join("children")) {
                have_file = true;
                out.extend(s.split_whitespace().filter_map(|p| p.parse::<u32>().ok()));
            }
        }
    }
    if !have_file {
        if let Ok(rd) = std::fs::read_dir("/proc") {
            for e in rd.flatten() {
                let Some(p) = e.file_name().to_str().and_then(|n| n.parse::<u32>().ok()) else { continue };
                if let Ok(line) = std::fs::read_to_string(e.path().join("stat")) {
                    if parse_ppid(&line) == Some(pid) {
                        out.push(p);
                    }
                }
            }
        }
    }
    out.sort_unstable();
    out.dedup();
    out
}

/// The role name of a real process from its argv: `plant`, `sensor`, `leader`, `f1`, ….
pub fn label_from_argv(argv: &[&str]) -> String {
    let bin = argv.first().map_or("?", |a| a.rsplit('/').next().unwrap_or(a));
    match bin {
        "obstacle-sensor" => "sensor".to_string(),
        "follower" => match argv.iter().position(|a| *a == "--slot").and_then(|i| argv.get(i + 1)?.parse().ok()) {
            Some(n) => formation_core::scenario::robot_name(n),
            None => "follower".to_string(),
        },
        b => b.to_string(),
    }
}

/// [`label_from_argv`] of process `pid`.
pub fn label_of(pid: u32) -> String {
    let raw = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
    let text = String::from_utf8_lossy(&raw);
    let argv: Vec<&str> = text.split('\0').filter(|a| !a.is_empty()).collect();
    label_from_argv(&argv)
}

fn usage_s(who: UsageWho) -> anyhow::Result<f64> {
    let u = getrusage(who).context("getrusage")?;
    let s = |t: nix::sys::time::TimeVal| t.tv_sec() as f64 + t.tv_usec() as f64 * 1e-6;
    Ok(s(u.user_time()) + s(u.system_time()))
}

/// CPU seconds of every descendant reaped so far (including what they reaped).
pub fn reaped_children_cpu_s() -> anyhow::Result<f64> {
    usage_s(UsageWho::RUSAGE_CHILDREN)
}

/// CPU seconds of the calling thread so far.
pub fn thread_cpu_s() -> anyhow::Result<f64> {
    usage_s(UsageWho::RUSAGE_THREAD)
}

/// VmRSS of `pid` from `/proc/<pid>/status` (kB), if it is alive.
pub fn rss_kb(pid: u32) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    text.lines().find_map(|l| l.strip_prefix("VmRSS:")).and_then(|v| v.split_whitespace().next()?.parse().ok())
}

/// Total size of the run's files in `/dev/shm` (bytes): shared memory in use.
pub fn shm_bytes(run_id: &str) -> u64 {
    let pre = formation_ipc::transport::prefix(run_id);
    std::fs::read_dir("/dev/shm").map_or(0, |rd| {
        rd.flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&pre))
            .filter_map(|e| e.metadata().ok())
            .map(|m| m.len())
            .sum()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;
    use std::time::Duration;

    #[test]
    fn parses_stat_with_odd_comm() {
        let line = "4242 (a b) c) S 7 4242 4242 0 -1 4194560 10 0 0 0 123 45 6 7 20 0 1 0 1 1 1";
        assert_eq!(parse_cpu_ticks(line), Some(168));
        assert_eq!(parse_ppid(line), Some(7));
        assert_eq!(parse_cpu_ticks("garbage"), None);
    }

    #[test]
    fn reads_own_stat() {
        let me = std::process::id();
        assert!(proc_cpu_s(me, clock_ticks()).is_some());
        let line = std::fs::read_to_string("/proc/self/stat").unwrap();
        assert_eq!(parse_ppid(&line), Some(std::os::unix::process::parent_id()));
    }

    #[test]
    fn labels() {
        assert_eq!(label_from_argv(&["/x/target/release/plant", "--run-id", "r"]), "plant");
        assert_eq!(label_from_argv(&["/x/obstacle-sensor"]), "sensor");
        assert_eq!(label_from_argv(&["follower", "--run-id", "r", "--slot", "2"]), "f2");
        assert_eq!(label_from_argv(&["leader"]), "leader");
    }

    #[test]
    fn children_are_found_and_reaped() {
        let mut c = Children::default();
        c.spawn("sleeper", Path::new("/bin/sleep"), &["30".to_string()]).unwrap();
        let pid = c.procs()[0].pid();
        assert!(children_of(std::process::id()).contains(&pid));
        let st = c.stop_all(Duration::from_secs(2));
        assert_eq!(st.len(), 1);
        assert!(check_statuses(&st).is_err());
        assert!(!children_of(std::process::id()).contains(&pid));
    }
}
