//! `formation top`: what it counts while it watches.

use crate::util::{Launch, Scratch, exclusive, formation, text};
use std::time::Duration;

/// A follower killed and restarted while `top` watches shows one restart in its row; the
/// others none.
#[test]
fn top_counts_a_restart_it_sees() {
    let _x = exclusive();
    let dir = Scratch::new("top-restart");
    let out = dir.path().join("run");
    let args = [
        "paper-part3",
        "--mode",
        "realtime",
        "--quiet",
        "--no-plots",
        "--set",
        "duration=10",
        "--set",
        "supervision.restart=on-failure",
        "--inject",
        "kill:f1@3s",
    ];
    let mut l = Launch::start(&args, &out);
    // Attach before the kill (the flight log grows from the first tick on; 3 s is ~70 kB).
    assert!(l.wait_for(Duration::from_secs(60), |l| {
        std::fs::metadata(l.out.join("flight.log")).is_ok_and(|m| m.len() > 1_000)
    }));
    let id = l.run_id().unwrap();
    let o = formation(&["top", &id, "--once", "5"]);
    assert!(o.status.success(), "{}", text(&o));
    let screen = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(screen.contains("restarts"), "{screen}");
    let restarts = |robot: &str| -> u64 {
        let row = screen
            .lines()
            .find(|l| l.trim_start_matches('│').trim_start().starts_with(&format!("{robot} ")))
            .unwrap_or_else(|| panic!("no row of {robot} in\n{screen}"));
        let cells: Vec<&str> = row.trim_matches(|c: char| c == '│' || c.is_whitespace()).split_whitespace().collect();
        cells.last().unwrap().parse().unwrap_or_else(|_| panic!("{row}"))
    };
    assert_eq!(restarts("f1"), 1, "{screen}");
    assert_eq!((restarts("leader"), restarts("f2")), (0, 0), "{screen}");
    let o = l.wait(Duration::from_secs(60)).clone();
    assert!(o.status.success(), "{}", text(&o));
}
