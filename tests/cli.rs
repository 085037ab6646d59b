//! The `formation` command line: scenarios, sim output, bad input.

use crate::util::{Scratch, exclusive, formation, text};

const EMBEDDED: [&str; 9] = [
    "paper-part1",
    "paper-part2",
    "paper-part3",
    "branch-b1",
    "branch-b2",
    "branch-b3",
    "branch-b4",
    "branch-b5",
    "branch-b6",
];

#[test]
fn scenarios_lists_every_embedded_one_on_a_line() {
    let _x = exclusive();
    let o = formation(&["scenarios"]);
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(out.lines().count(), EMBEDDED.len(), "{out}");
    for name in EMBEDDED {
        assert!(out.lines().any(|l| l.starts_with(name) && l.len() > name.len() + 5), "{name} in {out}");
    }
}

#[test]
fn scenarios_show_prints_toml_that_runs_as_a_file() {
    let _x = exclusive();
    let dir = Scratch::new("show");
    let o = formation(&["scenarios", "show", "paper-part3"]);
    assert!(o.status.success(), "{}", text(&o));
    let file = dir.path().join("mine.toml");
    std::fs::write(&file, &o.stdout).unwrap();
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    let f = file.to_str().unwrap();
    let o1 = formation(&["sim", f, "--out", a.to_str().unwrap(), "--quiet"]);
    assert!(o1.status.success(), "{}", text(&o1));
    let o2 = formation(&["sim", "paper-part3", "--out", b.to_str().unwrap(), "--quiet"]);
    assert!(o2.status.success(), "{}", text(&o2));
    assert_eq!(std::fs::read(a.join("trajectory.csv")).unwrap(), std::fs::read(b.join("trajectory.csv")).unwrap());
    let o = formation(&["scenarios", "show", "nope"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
}

#[test]
fn sim_writes_csv_and_summary_and_is_byte_identical() {
    let _x = exclusive();
    let dir = Scratch::new("sim");
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    for d in [&a, &b] {
        let o = formation(&["sim", "paper-part2", "--out", d.to_str().unwrap(), "--set", "noise.enabled=true"]);
        assert!(o.status.success(), "{}", text(&o));
        assert!(String::from_utf8_lossy(&o.stdout).contains("corrective control"), "{}", text(&o));
    }
    let csv = std::fs::read_to_string(a.join("trajectory.csv")).unwrap();
    assert_eq!(csv, std::fs::read_to_string(b.join("trajectory.csv")).unwrap());
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t,robot,x,y,theta,x_hat,y_hat,theta_hat,x_d,y_d,v,omega,l,phi"));
    assert_eq!(lines.count(), 3 * 3001);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("summary.json")).unwrap()).unwrap();
    for r in ["leader", "f1", "f2"] {
        let rs = &summary["robots"][r];
        assert!(rs["rms_deviation_last_5s"].is_number(), "{summary}");
        assert!(rs.get("settle_time").is_some());
    }
    assert!(summary["wall_time_s"].is_number());
    assert!(summary["ioaa_events"].is_array());
}

#[test]
fn bad_scenarios_exit_2_naming_file_field_and_value() {
    let _x = exclusive();
    let dir = Scratch::new("bad");
    let cases: &[(&str, &str, &str)] = &[
        ("unknown.toml", "[safety]\nmood = \"x\"", "mood"),
        ("type.toml", "duration = \"long\"", "duration = \"long\""),
        ("negative.toml", "[[followers]]\nl = -1.5\nphi = 2.0\ninitial = [0.0, 0.0, 0.0]", "followers[0].l = -1.5"),
    ];
    let full = String::from_utf8(formation(&["scenarios", "show", "paper-part1"]).stdout).unwrap();
    for (file, snippet, expect) in cases {
        let path = dir.path().join(file);
        let text_in = match *file {
            "unknown.toml" => full.replace("[safety]", snippet),
            "type.toml" => full.replace("duration = 30.0", snippet),
            _ => full.split("[[followers]]").next().unwrap().to_string() + snippet + "\n",
        };
        std::fs::write(&path, text_in).unwrap();
        let o = formation(&["sim", path.to_str().unwrap(), "--out", dir.path().join("o").to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{file}: {}", text(&o));
        assert!(err.contains(path.to_str().unwrap()) && err.contains(expect), "{file}: {err}");
    }
    let o =
        formation(&["sim", "paper-part1", "--out", dir.path().join("o").to_str().unwrap(), "--set", "period=-0.01"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("period = -0.01"), "{}", text(&o));
    let o = formation(&["sim", "no-such-scenario", "--out", "x"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
}

#[test]
fn sim_writes_the_resolved_scenario_and_it_runs_to_the_same_csv() {
    let _x = exclusive();
    let dir = Scratch::new("sim-toml");
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let o = formation(&["sim", "paper-part3", "--out", a.to_str().unwrap(), "--quiet", "--set", "duration=2"]);
    assert!(o.status.success(), "{}", text(&o));
    let toml = a.join("scenario.toml");
    assert!(std::fs::read_to_string(&toml).unwrap().contains("duration = 2.0"));
    let o = formation(&["sim", toml.to_str().unwrap(), "--out", b.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(std::fs::read(a.join("trajectory.csv")).unwrap(), std::fs::read(b.join("trajectory.csv")).unwrap());
}
