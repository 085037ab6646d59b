//! Faults: a killed follower is detected and braked, the rest carry on, it rejoins.

use crate::util::{Launch, Scratch, assert_back_in_slot, exclusive, plant_overloaded, processes_with, text};
use std::time::Duration;

fn summary(out: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap()
}

/// (t, robot) → (x, y, x_d, y_d, v) from trajectory.csv.
fn rows(out: &std::path::Path) -> Vec<(f64, String, [f64; 5])> {
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    csv.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let g = |i: usize| f[i].parse::<f64>().unwrap();
            (g(0), f[1].to_string(), [g(2), g(3), g(8), g(9), g(10)])
        })
        .collect()
}

/// A run that ended well: its launcher (which reaps its children when dropped), where it wrote,
/// its summary and its scratch directory (dropped after the launcher: fields drop in order).
struct Finished {
    launch: Launch,
    out: std::path::PathBuf,
    summary: serde_json::Value,
    dir: Scratch,
}

/// Runs `formation run ARGS` into a fresh scratch directory named after `tag`, waits at most
/// `limit_s` for it to end, and asserts that it succeeded. The caller holds `exclusive()`.
fn run_to_end(tag: &str, args: &[&str], limit_s: u64) -> Finished {
    let dir = Scratch::new(tag);
    let out = dir.path().join("run");
    let mut launch = Launch::start(args, &out);
    let o = launch.wait(Duration::from_secs(limit_s)).clone();
    assert!(o.status.success(), "{}", text(&o));
    let summary = summary(&out);
    Finished { launch, out, summary, dir }
}

fn assert_clean(l: &Launch) {
    let id = l.run_id().expect("run id");
    assert!(
        formation_ipc::transport::namespace_files(&id).is_empty(),
        "files left: {:?}",
        formation_ipc::transport::namespace_files(&id)
    );
    assert!(processes_with(&id).is_empty(), "processes left");
}

fn kill_and_rejoin(mode: &str) {
    let _x = exclusive();
    // Lockstep runs ~17 times faster than real time, so the 100 ms backoff and the respawn cost
    // 1.3-2 s of run time: the new f1 starts 3.5 m from its slot, soft-starts within a_max and
    // needs 6-9 s to settle (a loaded CI machine once took longer than the 11.5 s a 20 s run
    // left it). Lockstep ticks are cheap: it gets 30 s.
    let duration = if mode == "lockstep" { 30 } else { 20 };
    let set_duration = format!("duration={duration}");
    let args = [
        "paper-part1",
        "--mode",
        mode,
        "--quiet",
        "--set",
        &set_duration,
        "--set",
        "supervision.restart=on-failure",
        "--set",
        "supervision.backoff_ms=100",
        "--inject",
        "kill:f1@6s",
    ];
    let run = run_to_end(&format!("kill-{mode}"), &args, 300);
    let (out, s) = (&run.out, &run.summary);
    let faults = s["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 1, "{s}");
    let f = &faults[0];
    assert_eq!(f["robot"], "f1");
    assert_eq!(f["kind"], "kill");
    let (at, detected) = (f["at"].as_f64().unwrap(), f["detected_at"].as_f64().expect("detected"));
    assert!(detected >= at, "{f}");
    if mode == "realtime" {
        // 3 missed ticks; a plant catching up after waking late excuses the misses of the ticks
        // it gave no time to answer, and then finds a silent robot after 10 ticks.
        let bound = if plant_overloaded(s) { 0.11 } else { 0.05 };
        assert!(detected - at <= bound + 1e-9, "realtime detection within {bound} s: {f}");
    }
    let restarted = f["restarted_at"].as_f64().expect("restarted");
    assert!(f["back_in_formation_at"].as_f64().is_some_and(|b| b >= restarted), "{f}");
    // Every robot at every tick, the survivors never lost.
    let r = rows(out);
    assert_eq!(r.len(), 3 * (100 * duration + 1));
    // No survivor is lost because of the kill. On a machine so loaded that the plant itself
    // wakes late (other builds on both cores), survivors miss deadlines of their own, so the
    // strict check needs a machine that keeps 100 Hz.
    if !plant_overloaded(s) {
        assert_eq!(s["timing"]["lost_ticks"]["f2"], 0, "{s}");
        assert_eq!(s["timing"]["lost_ticks"]["leader"], 0, "{s}");
    } else {
        eprintln!("machine too loaded for the survivor check: {}", s["timing"]["wakeup_latency_us"]);
    }
    // While lost, f1 is braked (never accelerated) to a stop.
    let f1: Vec<&(f64, String, [f64; 5])> =
        r.iter().filter(|x| x.1 == "f1" && x.0 > detected && x.0 < restarted).collect();
    // A plant that woke late detects the loss late, and a restart at once can then come
    // within a tick of it: nothing to check in between, but only then.
    assert!(!f1.is_empty() || restarted - detected < 0.02, "no f1 row between {detected} and {restarted}");
    for w in f1.windows(2) {
        assert!(w[1].2[4].abs() <= w[0].2[4].abs() + 1e-12, "braking: {:?}", w);
    }
    // Back in its slot at the end.
    for name in ["f1", "f2"] {
        assert_back_in_slot(s, name);
    }
    assert_clean(&run.launch);
}

#[test]
fn killed_follower_is_braked_and_rejoins_realtime() {
    kill_and_rejoin("realtime");
}

#[test]
fn killed_follower_is_braked_and_rejoins_lockstep() {
    kill_and_rejoin("lockstep");
}

#[test]
fn twenty_kills_leave_no_crashed_survivor_and_no_shared_memory() {
    let _x = exclusive();
    let args = [
        "paper-part1",
        "--mode",
        "realtime",
        "--quiet",
        "--set",
        "duration=14",
        "--set",
        "supervision.restart=on-failure",
        "--set",
        "supervision.max_restarts=30",
        "--set",
        "supervision.backoff_ms=50",
        "--inject",
        "kill:random-follower@every:0.6s",
    ];
    let run = run_to_end("twenty", &args, 120);
    let s = &run.summary;
    let faults = s["faults"].as_array().unwrap();
    let kills = faults.iter().filter(|f| f["kind"] == "kill").count();
    assert!(kills >= 20, "{kills} kills: {s}");
    // Nothing but the injected kills: no survivor (nor a restarted follower) crashed.
    assert!(faults.iter().all(|f| f["kind"] == "kill" && f["robot"] != "leader"), "{s}");
    assert_eq!(s["timing"]["ticks"], 1401);
    assert_clean(&run.launch);
}

#[test]
fn a_fault_storm_over_every_process_kind_keeps_every_tick_and_leaves_nothing() {
    // `kill:random` draws any process: plant, sensor, leader or a follower. A shortened storm
    // (the is 60 s with a kill every 0.5 s): 15 s, a kill every 0.7 s, restarts on.
    let _x = exclusive();
    let args = [
        "paper-part1",
        "--mode",
        "realtime",
        "--quiet",
        "--set",
        "duration=15",
        "--set",
        "supervision.restart=on-failure",
        "--set",
        "supervision.max_restarts=100",
        "--set",
        "supervision.backoff_ms=0",
        "--inject",
        "kill:random@every:0.7s",
    ];
    let run = run_to_end("storm", &args, 180);
    let (out, s) = (&run.out, &run.summary);
    let faults = s["faults"].as_array().unwrap();
    assert!(faults.len() >= 20, "{s}");
    // Only the injected kills, and every one was restarted.
    assert!(faults.iter().all(|f| f["kind"] == "kill" && f["restarted_at"].is_number()), "{s}");
    assert_eq!(s["timing"]["ticks"], 1501, "every tick recorded through the storm: {s}");
    // The flight log reads back end to end.
    let e = run.dir.path().join("e");
    let x = crate::util::formation(&["export", out.join("flight.log").to_str().unwrap(), "--csv", e.to_str().unwrap()]);
    assert!(x.status.success(), "{}", text(&x));
    let rows = std::fs::read_to_string(e.join("trajectory.csv")).unwrap().lines().count() - 1;
    assert_eq!(rows, 3 * 1501);
    assert_clean(&run.launch);
}

#[test]
fn leader_loss_stops_the_followers_apart() {
    let _x = exclusive();
    let args = ["paper-part1", "--mode", "realtime", "--quiet", "--set", "duration=9", "--inject", "kill:leader@5s"];
    let run = run_to_end("leader-loss", &args, 120);
    let out = &run.out;
    let r = rows(out);
    let last_t = r.last().unwrap().0;
    let at_end: Vec<&(f64, String, [f64; 5])> = r.iter().filter(|x| x.0 == last_t).collect();
    for x in &at_end {
        assert!(x.2[4].abs() < 1e-9, "{} still moving at the end: v = {}", x.1, x.2[4]);
    }
    let (a, b) = (at_end[1].2, at_end[2].2);
    let gap = (a[0] - b[0]).hypot(a[1] - b[1]);
    assert!(gap >= 0.6, "followers {gap} m apart");
    assert_clean(&run.launch);
}

#[test]
fn a_restarted_leader_resumes_from_the_flight_log_and_the_formation_comes_back() {
    let _x = exclusive();
    let args = [
        "paper-part1",
        "--mode",
        "realtime",
        "--quiet",
        "--set",
        "duration=20",
        "--set",
        "supervision.restart=on-failure",
        "--inject",
        "kill:leader@4s",
    ];
    let run = run_to_end("leader-restart", &args, 120);
    let (out, s) = (&run.out, &run.summary);
    let f = &s["faults"][0];
    assert_eq!((f["robot"].as_str(), f["kind"].as_str()), (Some("leader"), Some("kill")), "{s}");
    for key in ["detected_at", "restarted_at", "back_in_formation_at"] {
        assert!(f[key].as_f64().is_some(), "{key}: {s}");
    }
    // It took up its predecessor's reference where it was: the leader does not jump, and
    // every robot ends on its slot (the followers, stopped while it was gone, need 6-9 s to
    // re-form: a follower that stopped mid-turn starts with a heading error of ~2 rad).
    let r = rows(out);
    let mine: Vec<&(f64, String, [f64; 5])> = r.iter().filter(|x| x.1 == "leader").collect();
    for w in mine.windows(2) {
        let step = (w[1].2[0] - w[0].2[0]).hypot(w[1].2[1] - w[0].2[1]);
        assert!(step < 0.06, "the leader jumped {step} m at t = {}", w[1].0);
    }
    for name in ["leader", "f1", "f2"] {
        assert_back_in_slot(s, name);
    }
    // No jump in the commands when the followers (and the new leader) start again from the
    // stop: the soft start ramps within [limits] a_max = 2 m/s² (before, 38-60 m/s² in one
    // tick). The paper's tracking itself is not bound by a_max (2.3 m/s² seen once, 10 s
    // later, on a loaded CI machine), so the bound checked is twice a_max. A tick a loaded
    // machine missed (the plant held a robot's last command: its (v, ω) repeated exactly while
    // it moves) is spread by a brief soft start that lets go within a few ticks whatever the
    // law's rate, by design (`SoftStart::arm_brief`), and a leader's held command reaches the
    // followers' observers (after 4-tick stalls on a loaded machine, 5-8 m/s² within 8 ticks):
    // the 15 ticks after a held command of any robot are not checked.
    let speeds = commanded_speeds(out);
    let held: std::collections::BTreeSet<usize> = speeds
        .values()
        .flat_map(|v| {
            (1..v.len()).filter(|&i| v[i].1 == v[i - 1].1 && v[i].2 == v[i - 1].2 && (v[i].1, v[i].2) != (0.0, 0.0))
        })
        .collect();
    for (name, v) in &speeds {
        for i in (1..v.len()).filter(|&i| v[i - 1].0 >= 3.9 && held.range(i.saturating_sub(15)..i).next().is_none()) {
            let a = (v[i].1 - v[i - 1].1).abs() / 0.01;
            assert!(a <= 4.0, "{name}: {a} m/s² at t = {}", v[i].0);
        }
    }
    assert_clean(&run.launch);
}

/// Each robot's (t, v, ω) from trajectory.csv: (v, ω) is the command the plant applied.
fn commanded_speeds(out: &std::path::Path) -> std::collections::BTreeMap<String, Vec<(f64, f64, f64)>> {
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut m = std::collections::BTreeMap::<String, Vec<(f64, f64, f64)>>::new();
    for l in csv.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        let num = |i: usize| f[i].parse::<f64>().unwrap();
        m.entry(f[1].to_string()).or_default().push((num(0), num(10), num(11)));
    }
    m
}

#[test]
fn stopped_and_continued_follower_comes_back() {
    let _x = exclusive();
    let args = [
        "paper-part1",
        "--mode",
        "realtime",
        "--quiet",
        "--set",
        "duration=16",
        "--inject",
        "stop:f2@5s",
        "--inject",
        "cont:f2@6s",
    ];
    let run = run_to_end("stop-cont", &args, 120);
    let s = &run.summary;
    let f = s["faults"].as_array().unwrap().iter().find(|f| f["kind"] == "stop").cloned().expect("stop fault");
    assert!(f["detected_at"].as_f64().is_some(), "{s}");
    assert!(f["back_in_formation_at"].as_f64().is_some(), "{s}");
    assert_back_in_slot(s, "f2");
    assert_clean(&run.launch);
}

#[test]
fn a_second_controller_cannot_drive_a_robot() {
    let _x = exclusive();
    let dir = Scratch::new("second");
    let out = dir.path().join("run");
    let l = Launch::start(&["paper-part3", "--mode", "realtime", "--quiet", "--set", "duration=20"], &out);
    assert!(l.wait_for(Duration::from_secs(60), |l| {
        std::fs::metadata(l.out.join("flight.log")).is_ok_and(|m| m.len() > 5000)
    }));
    let id = l.run_id().unwrap();
    let o = std::process::Command::new(crate::util::bin("follower"))
        .args(["--run-id", &id, "--scenario", out.join("scenario.toml").to_str().unwrap(), "--slot", "1"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("formation/command/f1") && err.contains("already driving"), "{err}");
}

#[test]
fn a_dead_plant_ends_the_run_with_a_report_and_an_intact_log() {
    let _x = exclusive();
    let dir = Scratch::new("plant-dead");
    let out = dir.path().join("run");
    let args = ["paper-part1", "--mode", "realtime", "--quiet", "--set", "duration=10", "--inject", "kill:plant@2s"];
    let mut l = Launch::start(&args, &out);
    let o = l.wait(Duration::from_secs(120)).clone();
    assert!(!o.status.success(), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("the plant ended"), "{}", text(&o));
    // The log reads back whole up to the last tick.
    let e = dir.path().join("e");
    let x = crate::util::formation(&["export", out.join("flight.log").to_str().unwrap(), "--csv", e.to_str().unwrap()]);
    assert!(x.status.success(), "{}", text(&x));
    let rows = std::fs::read_to_string(e.join("trajectory.csv")).unwrap().lines().count() - 1;
    assert!(rows >= 3 * 150 && rows % 3 == 0, "{rows}");
    assert_clean(&l);
}

#[test]
fn a_restarted_plant_resumes_from_the_flight_log() {
    let _x = exclusive();
    let args = [
        "paper-part1",
        "--mode",
        "realtime",
        "--quiet",
        "--set",
        "duration=10",
        "--set",
        "supervision.restart=on-failure",
        "--inject",
        "kill:plant@4s",
    ];
    let run = run_to_end("plant-restart", &args, 120);
    let (out, s) = (&run.out, &run.summary);
    assert_eq!(s["timing"]["ticks"], 1001, "every tick recorded across the restart: {s}");
    let f = &s["faults"][0];
    assert_eq!((f["robot"].as_str(), f["kind"].as_str()), (Some("plant"), Some("kill")), "{s}");
    assert!(f["restarted_at"].as_f64().is_some(), "{s}");
    assert!(f["detected_at"].as_f64().is_some() && f["back_in_formation_at"].as_f64().is_some(), "{s}");
    // Time goes on from the resumed tick: the run is late by the dead time only (before, the
    // resumed plant waited k·T for its next tick, and this 10 s run took 14 s and more).
    let wall = s["timing"]["wall_time_s"].as_f64().unwrap();
    assert!(wall < 11.5, "the resumed plant froze the run: {wall} s of wall time for 10 s: {s}");
    // The trajectory is continuous across the restart: no robot jumps.
    let r = rows(out);
    for name in ["leader", "f1", "f2"] {
        let mine: Vec<&(f64, String, [f64; 5])> = r.iter().filter(|x| x.1 == name).collect();
        for w in mine.windows(2) {
            let step = (w[1].2[0] - w[0].2[0]).hypot(w[1].2[1] - w[0].2[1]);
            assert!(step < 0.06, "{name} jumped {step} m at t = {}", w[1].0);
        }
    }
    assert_clean(&run.launch);
}

#[test]
fn a_lying_controllers_nan_commands_are_rejected_and_counted() {
    let _x = exclusive();
    let args = ["paper-part1", "--mode", "lockstep", "--quiet", "--set", "duration=12", "--inject", "lie:f2@5s"];
    let run = run_to_end("lie", &args, 120);
    let (out, s) = (&run.out, &run.summary);
    assert_eq!(s["timing"]["rejected_commands"]["f2"], 50, "{s}");
    assert_eq!(s["timing"]["rejected_commands"]["f1"], 0, "{s}");
    assert_eq!(s["timing"]["rejected_commands"]["leader"], 0, "{s}");
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert!(!csv.contains("NaN") && !csv.contains("inf"), "a rejected command never reaches the plant");
    assert_back_in_slot(s, "f2");
    assert_clean(&run.launch);
}

#[test]
fn a_killed_sensor_in_lockstep_leaves_the_run_equal_to_the_simulator() {
    // The leader waits for the scan of its tick, the plant for the leader's command; the
    // restarted sensor gets the plant's last truth at once (the plant hands late subscribers
    // the history while it waits), so the run goes on where it was, bit for bit. Before, the
    // new sensor never saw that truth: 1 s later the plant lost every robot for the rest of
    // the run.
    let _x = exclusive();
    let args = [
        "paper-part3",
        "--mode",
        "lockstep",
        "--quiet",
        "--set",
        "duration=10",
        "--set",
        "supervision.restart=on-failure",
        "--inject",
        "kill:sensor@4s",
    ];
    let run = run_to_end("sensor-lockstep", &args, 120);
    let (out, s) = (&run.out, &run.summary);
    let f = &s["faults"][0];
    assert_eq!((f["robot"].as_str(), f["kind"].as_str()), (Some("sensor"), Some("kill")), "{s}");
    assert!(f["detected_at"].is_number() && f["restarted_at"].is_number(), "{s}");
    for name in ["leader", "f1", "f2"] {
        assert_eq!(s["timing"]["lost_ticks"][name], 0, "{name}: {s}");
    }
    let sim = run.dir.path().join("sim");
    let x = crate::util::formation(&[
        "sim",
        "paper-part3",
        "--set",
        "duration=10",
        "--out",
        sim.to_str().unwrap(),
        "--quiet",
        "--no-plots",
    ]);
    assert!(x.status.success(), "{}", text(&x));
    let a = std::fs::read(out.join("trajectory.csv")).unwrap();
    assert!(a == std::fs::read(sim.join("trajectory.csv")).unwrap(), "the run left the simulator's trajectory");
    assert_clean(&run.launch);
}

#[test]
fn a_stopped_sensor_is_bridged_for_half_a_second_then_the_robots_are_braked() {
    // Realtime: the leader and the followers carry their last scan to their new poses while
    // the sensor is silent, for 0.5 s at most (`SCAN_HOLD_TICKS`), then stop commanding, and
    // the plant brakes them. A 0.3 s outage costs nothing; a 1 s one about 0.5 s of braking.
    // (Before, each outage cost its whole length plus the time to come back.)
    let _x = exclusive();
    let args = [
        "paper-part3",
        "--mode",
        "realtime",
        "--quiet",
        "--set",
        "duration=20",
        "--inject",
        "stop:sensor@3s",
        "--inject",
        "cont:sensor@3.3s",
        "--inject",
        "stop:sensor@6s",
        "--inject",
        "cont:sensor@7s",
    ];
    let run = run_to_end("sensor-stop", &args, 120);
    let s = &run.summary;
    // Back within 0.05 m at the end, on a quiet machine and on a loaded one alike (a plant
    // waking 13-18 ms late at p99 with debug builds on a 2-vCPU VM: there the soft start was
    // armed at every missed tick and, never letting go, kept f1 weaving 0.1-1.5 m off its slot
    // to the end; issue 14).
    for name in ["leader", "f1", "f2"] {
        // 0.5 s of the second outage, plus the 3 misses that tell the plant, plus what a
        // loaded machine adds; well below the 1.3 s that both outages would cost unbridged.
        let lost = s["timing"]["lost_ticks"][name].as_u64().unwrap();
        assert!((40..=90).contains(&lost), "{name}: lost for {lost} ticks: {s}");
        assert_back_in_slot(s, name);
    }
    assert_clean(&run.launch);
}
