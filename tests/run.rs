//! `formation run`: the real processes over iceoryx2.

use crate::util::{Launch, Scratch, assert_back_in_slot, exclusive, formation, processes_with, text};
use nix::sys::signal::Signal;
use std::time::Duration;

/// Runs `formation sim` of the same arguments and returns its trajectory.csv.
fn sim_csv(dir: &Scratch, name: &str, set: &[&str]) -> Vec<u8> {
    let out = dir.path().join(format!("sim-{name}"));
    let mut args = vec!["sim", name, "--out", out.to_str().unwrap(), "--quiet"];
    for s in set {
        args.extend(["--set", s]);
    }
    let o = formation(&args);
    assert!(o.status.success(), "{}", text(&o));
    std::fs::read(out.join("trajectory.csv")).unwrap()
}

fn run_args<'a>(name: &'a str, mode: &'a str, set: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![name, "--mode", mode, "--quiet"];
    for s in set {
        v.extend(["--set", *s]);
    }
    v
}

/// Asserts the run's namespace is gone and none of its processes are alive.
fn assert_clean(l: &Launch) {
    let id = l.run_id().expect("run id written");
    assert!(
        formation_ipc::transport::namespace_files(&id).is_empty(),
        "files left: {:?}",
        formation_ipc::transport::namespace_files(&id)
    );
    assert!(processes_with(&id).is_empty(), "processes left: {:?}", processes_with(&id));
}

fn lockstep_equals_sim(name: &str, set: &[&str]) {
    let _x = exclusive();
    let dir = Scratch::new(&format!("lockstep-{name}"));
    let expected = sim_csv(&dir, name, set);
    let out = dir.path().join("run");
    let mut l = Launch::start(&run_args(name, "lockstep", set), &out);
    let o = l.wait(Duration::from_secs(300)).clone();
    assert!(o.status.success(), "{}", text(&o));
    let got = std::fs::read(out.join("trajectory.csv")).unwrap();
    assert!(
        got == expected,
        "{name}: lockstep trajectory.csv differs from sim ({} vs {} bytes)",
        got.len(),
        expected.len()
    );
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["timing"]["mode"], "lockstep");
    assert_eq!(summary["timing"]["lost_records"], 0);
    assert_clean(&l);
}

#[test]
fn lockstep_equals_sim_part1() {
    lockstep_equals_sim("paper-part1", &[]);
}

#[test]
fn lockstep_equals_sim_part2() {
    lockstep_equals_sim("paper-part2", &["noise.enabled=true"]);
}

#[test]
fn lockstep_equals_sim_part3() {
    lockstep_equals_sim("paper-part3", &[]);
}

/// The field where f1 makes way for f2, which the formation waits for (sweep seed 76717, field
/// 39; `formation_core::sim`'s test of it): each follower process takes the others' tracked
/// points from the plant's measurement, as the simulator takes them from its rows.
#[test]
fn lockstep_equals_sim_when_a_follower_makes_way() {
    lockstep_equals_sim(
        "paper-part1",
        &[
            "duration=22",
            "obstacles=[{position=[10.454936832763307,7.667584828590498]},\
             {position=[18.606415379510583,15.754704886964968]},\
             {position=[10.185747710514313,9.349177628124956]}]",
        ],
    );
}

#[test]
fn realtime_run_has_every_robot_at_every_tick_and_converges() {
    let _x = exclusive();
    let dir = Scratch::new("realtime");
    let out = dir.path().join("run");
    let mut l = Launch::start(&run_args("paper-part1", "realtime", &["duration=8"]), &out);
    let o = l.wait(Duration::from_secs(120)).clone();
    assert!(o.status.success(), "{}", text(&o));
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 3 * 801);
    for (k, tick) in rows.chunks(3).enumerate() {
        let names: Vec<&str> = tick.iter().map(|r| r[1]).collect();
        assert_eq!(names, ["leader", "f1", "f2"], "tick {k}");
        assert!(tick.iter().all(|r| r[0] == tick[0][0]), "tick {k}");
    }
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["timing"]["mode"], "realtime");
    assert_eq!(summary["timing"]["ticks"], 801);
    assert!(summary["timing"]["period_jitter_us"]["p50"].is_number(), "{summary}");
    for f in ["f1", "f2"] {
        assert_back_in_slot(&summary, f);
    }
    assert_clean(&l);
}

/// Issue 15's check at scale: 64 followers (68 processes) in realtime for a few seconds; every
/// follower has a row at every tick. Deadline misses are printed, not asserted (CI machines are
/// loaded, and this is a debug build).
#[test]
fn sixty_four_followers_in_realtime_have_every_tick() {
    const N: usize = 64;
    let _x = exclusive();
    let dir = Scratch::new("wedge64");
    let scenario = dir.path().join("wedge64.toml");
    std::fs::write(&scenario, formation_core::scenario::wedge("paper-part1", N, std::f64::consts::FRAC_PI_2)).unwrap();
    let out = dir.path().join("run");
    let mut l = Launch::start(&run_args(scenario.to_str().unwrap(), "realtime", &["duration=3"]), &out);
    let o = l.wait(Duration::from_secs(180)).clone();
    assert!(o.status.success(), "{}", text(&o));
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), (N + 1) * 301);
    let names: Vec<String> = (0..=N).map(formation_core::scenario::robot_name).collect();
    for (k, tick) in rows.chunks(N + 1).enumerate() {
        assert!(tick.iter().zip(&names).all(|(r, n)| r[1] == n), "tick {k}: the robots are not leader, f1 … f{N}");
        assert!(tick.iter().all(|r| r[0] == tick[0][0]), "tick {k}");
    }
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["timing"]["ticks"], 301);
    let misses: u64 = summary["timing"]["deadline_misses"]
        .as_object()
        .map_or(0, |m| m.values().filter_map(serde_json::Value::as_u64).sum());
    eprintln!("64 followers in realtime, 3 s: {misses} deadline misses of {} commands", (N as u64 + 1) * 301);
    assert_clean(&l);
}

#[test]
fn two_runs_at_once_each_equal_their_own_sim() {
    let _x = exclusive();
    let dir = Scratch::new("two");
    let a_set = ["duration=6"];
    let b_set = ["duration=16", "noise.enabled=true", "noise.seed=7"];
    let ea = sim_csv(&dir, "paper-part3", &a_set);
    let eb = sim_csv(&dir, "paper-part2", &b_set);
    let (oa, ob) = (dir.path().join("a"), dir.path().join("b"));
    let mut la = Launch::start(&run_args("paper-part3", "lockstep", &a_set), &oa);
    let mut lb = Launch::start(&run_args("paper-part2", "lockstep", &b_set), &ob);
    let ra = la.wait(Duration::from_secs(300)).clone();
    let rb = lb.wait(Duration::from_secs(300)).clone();
    assert!(ra.status.success(), "{}", text(&ra));
    assert!(rb.status.success(), "{}", text(&rb));
    assert_ne!(la.run_id(), lb.run_id());
    assert!(std::fs::read(oa.join("trajectory.csv")).unwrap() == ea, "run a differs from its sim");
    assert!(std::fs::read(ob.join("trajectory.csv")).unwrap() == eb, "run b differs from its sim");
    assert_clean(&la);
    assert_clean(&lb);
}

fn interrupt(sig: Signal, whole_group: bool) {
    let _x = exclusive();
    let dir = Scratch::new("interrupt");
    let out = dir.path().join("run");
    let mut l = Launch::start(&run_args("paper-part3", "realtime", &[]), &out);
    // Wait until the run is under way: the flight log is growing.
    let running = l.wait_for(Duration::from_secs(60), |l| {
        std::fs::metadata(l.out.join("flight.log")).is_ok_and(|m| m.len() > 20_000)
    });
    assert!(running, "the run never got going");
    let id = l.run_id().unwrap();
    assert!(!formation_ipc::transport::namespace_files(&id).is_empty());
    if whole_group {
        l.signal(sig)
    } else {
        l.signal_launcher(sig)
    }
    let o = l.wait(Duration::from_secs(30)).clone();
    assert!(!o.status.success(), "an interrupted run must not report success: {}", text(&o));
    assert_ne!(o.status.code(), None, "the launcher must exit by itself, not be killed: {}", text(&o));
    assert_clean(&l);
    // What was recorded before the interruption is still there.
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert!(csv.lines().count() > 100, "{}", text(&o));
}

#[test]
fn ctrl_c_stops_everything_and_leaves_nothing() {
    interrupt(Signal::SIGINT, true);
}

#[test]
fn sigterm_to_the_launcher_stops_everything_and_leaves_nothing() {
    interrupt(Signal::SIGTERM, false);
}

#[test]
fn a_child_that_crashes_at_start_fails_the_run_with_its_name() {
    let _x = exclusive();
    // A copy of the binaries where the follower dies at once.
    let dir = Scratch::new("crash");
    let bin = dir.path().join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    for b in ["formation", "plant", "leader", "obstacle-sensor"] {
        std::fs::copy(crate::util::bin(b), bin.join(b)).unwrap();
    }
    let fake = bin.join("follower");
    std::fs::write(&fake, "#!/bin/sh\necho 'cannot start: simulated crash' >&2\nexit 3\n").unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let out = dir.path().join("run");
    let o = std::process::Command::new(bin.join("formation"))
        .args(["run", "paper-part1", "--quiet", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success(), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    let named = ["f1", "f2"].iter().any(|f| err.contains(&format!("{f} exited during start-up (exit status: 3)")));
    assert!(named, "{}", text(&o));
    assert!(err.contains("] cannot start: simulated crash"), "child output is prefixed: {}", text(&o));
    let id = std::fs::read_to_string(out.join("run-id")).unwrap();
    assert!(formation_ipc::transport::namespace_files(id.trim()).is_empty());
    assert!(processes_with(id.trim()).is_empty());
}

#[test]
fn export_reads_a_log_back_and_reports_where_a_damaged_one_breaks() {
    let _x = exclusive();
    let dir = Scratch::new("export");
    let out = dir.path().join("run");
    let mut l = Launch::start(&run_args("paper-part3", "lockstep", &["duration=4"]), &out);
    let o = l.wait(Duration::from_secs(120)).clone();
    assert!(o.status.success(), "{}", text(&o));
    let log = out.join("flight.log");
    // Intact: the export equals the run's own trajectory.csv.
    let e1 = dir.path().join("e1");
    let o = formation(&[
        "export",
        log.to_str().unwrap(),
        "--csv",
        e1.to_str().unwrap(),
        "--json",
        dir.path().join("all.json").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(std::fs::read(e1.join("trajectory.csv")).unwrap() == std::fs::read(out.join("trajectory.csv")).unwrap());
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.path().join("all.json")).unwrap()).unwrap();
    assert_eq!(json["ticks"].as_array().unwrap().len(), 401);
    // Truncated in the middle: reported with the offset, everything before it exported.
    let bytes = std::fs::read(&log).unwrap();
    let cut = dir.path().join("cut.log");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e2 = dir.path().join("e2");
    let o = formation(&["export", cut.to_str().unwrap(), "--csv", e2.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let all = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    assert!(all.contains("byte"), "the damage is reported with its offset: {all}");
    let rows = std::fs::read_to_string(e2.join("trajectory.csv")).unwrap().lines().count() - 1;
    assert!(rows > 3 * 100 && rows < 3 * 401, "{rows} rows exported");
    assert_eq!(rows % 3, 0);
}

#[test]
fn top_shows_a_live_run() {
    let _x = exclusive();
    let dir = Scratch::new("top");
    let out = dir.path().join("run");
    let l = Launch::start(&run_args("paper-part3", "realtime", &["duration=20"]), &out);
    assert!(l.wait_for(Duration::from_secs(60), |l| {
        std::fs::metadata(l.out.join("flight.log")).is_ok_and(|m| m.len() > 20_000)
    }));
    let id = l.run_id().unwrap();
    // The run's services and payloads are made for its 3 robots, not for the 129 of the largest
    // run: 4.6 MB of (sparse) shared memory, against 1187 MB when every service was made for 129.
    let shm: u64 = formation_ipc::transport::namespace_files(&id)
        .iter()
        .filter(|p| p.starts_with("/dev/shm"))
        .filter_map(|p| std::fs::metadata(p).ok())
        .map(|m| m.len())
        .sum();
    assert!(shm > 0 && shm < 10_000_000, "{shm} bytes of shared memory for 3 robots");
    let o = formation(&["top", &id, "--once", "0.6"]);
    assert!(o.status.success(), "{}", text(&o));
    let screen = String::from_utf8_lossy(&o.stdout);
    for want in [
        "formation top",
        &id,
        "ticks/s",
        "IOAA",
        "leader",
        "f1",
        "f2",
        "alive",
        "dev (m)",
        "missed",
        "rejected",
        "φ =",
        "loop closure",
        "µs, p99",
    ] {
        assert!(screen.contains(want), "`{want}` missing from\n{screen}");
    }
    let o = formation(&["top", "no-such-run"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
}

/// `[timing] priority`: every process of the chain says whether it got SCHED_FIFO (and the
/// memory lock) or why not, and the run goes on either way; as root it gets it. Lockstep
/// ignores it with a warning.
#[test]
fn a_realtime_priority_is_taken_or_refused_with_the_reason() {
    let _x = exclusive();
    let dir = Scratch::new("priority");
    for (mode, duration) in [("realtime", "duration=3"), ("lockstep", "duration=1")] {
        let out = dir.path().join(mode);
        let mut l = Launch::start(&run_args("paper-part1", mode, &[duration, "timing.priority=10"]), &out);
        let o = l.wait(Duration::from_secs(120)).clone();
        assert!(o.status.success(), "{mode}: {}", text(&o));
        for name in ["plant", "sensor", "leader", "f1", "f2"] {
            let log = std::fs::read_to_string(out.join("logs").join(format!("{name}.log"))).unwrap();
            let said = |s: &str| log.matches(s).count();
            if mode == "lockstep" {
                assert_eq!(said("lockstep keeps normal scheduling"), 1, "{name}: {log}");
                continue;
            }
            let (locked, unlocked, refused) = (
                said("SCHED_FIFO priority 10, memory locked"),
                said("SCHED_FIFO priority 10, but memory not locked"),
                said("SCHED_FIFO priority 10 refused ("),
            );
            assert_eq!(locked + unlocked + refused, 1, "{name}: {log}");
            if effective_uid() == Some(0) {
                assert_eq!(locked, 1, "{name} is root and was refused: {log}");
            }
        }
        assert_clean(&l);
    }
}

/// This process's effective user id (the second field of `Uid:` in /proc/self/status).
fn effective_uid() -> Option<u32> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("Uid:"))?;
    line.split_whitespace().nth(2)?.parse().ok()
}
