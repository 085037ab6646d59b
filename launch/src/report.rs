//! What a multi-process run leaves in its directory: `trajectory.csv` and `summary.json` made
//! from the flight log (the same files `formation sim` writes), plus the run's timing.

use anyhow::Context;
use formation_core::scenario::{Scenario, TimingMode};
use formation_log::flightlog::{LogContents, LogRecord, export_csv, read_log};
use serde::Serialize;
use std::path::Path;

/// Percentiles of a set of microsecond values.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
    /// How many values.
    pub samples: usize,
}

/// Percentiles of `v` (sorted in place); None if empty.
pub fn percentiles(v: &mut [f64]) -> Option<Percentiles> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((q * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
    Some(Percentiles { p50: at(0.5), p99: at(0.99), max: v[v.len() - 1], samples: v.len() })
}

/// `summary.json → timing`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Timing {
    /// lockstep or realtime.
    pub mode: TimingMode,
    /// Ticks recorded.
    pub ticks: u64,
    /// Ticks the plant published that the recorder never got (should be 0).
    pub lost_records: u64,
    /// Deadline misses per robot (commands not there at the tick; the last one was held).
    pub deadline_misses: std::collections::BTreeMap<String, u64>,
    /// Commands the plant rejected per robot (non-finite or beyond the limits).
    pub rejected_commands: std::collections::BTreeMap<String, u64>,
    /// The longest run of consecutive deadline misses of each robot while it was alive: a run
    /// of misses that ended with the plant losing the robot (a dead or stopped process) is its
    /// own fault and not counted. While the plant is down there are no ticks, so no misses.
    pub longest_miss_streak: std::collections::BTreeMap<String, u64>,
    /// Ticks each robot spent lost (braked by the plant).
    pub lost_ticks: std::collections::BTreeMap<String, u64>,
    /// |actual tick period − T| in µs (realtime).
    pub period_jitter_us: Option<Percentiles>,
    /// How late the plant woke after each deadline, in µs (realtime).
    pub wakeup_latency_us: Option<Percentiles>,
    /// Ticks per second of wall time.
    pub ticks_per_second: f64,
    /// Wall time of the run (s).
    pub wall_time_s: f64,
    /// CPU seconds (user + system) each process used, measured just before it was stopped.
    pub cpu_seconds: std::collections::BTreeMap<String, f64>,
    /// Their sum as a share of one core over the wall time (%).
    pub cpu_percent_of_one_core: f64,
}

/// One tick of the miss streaks, (current, longest) per robot: a miss lengthens the current
/// streak, a tick on time ends it, a loss drops it (the robot's own fault).
fn streak_step(streaks: &mut [(u64, u64)], missed: &[u16], lost: &[u16]) {
    for (r, (cur, best)) in streaks.iter_mut().enumerate() {
        let r = r as u16;
        if lost.contains(&r) {
            *cur = 0;
        } else if missed.contains(&r) {
            *cur += 1;
        } else {
            *best = (*best).max(std::mem::take(cur));
        }
    }
}

/// Timing of the run in `log`.
pub fn timing(log: &LogContents, mode: TimingMode, lost: u64, cpu: Vec<(String, f64)>) -> Timing {
    let names = log.header.as_ref().map(|h| h.robots.clone()).unwrap_or_default();
    let mut misses = vec![0u64; names.len()];
    let mut rejected = vec![0u64; names.len()];
    let mut lost_ticks = vec![0u64; names.len()];
    // (current streak, longest streak) per robot.
    let mut streaks = vec![(0u64, 0u64); names.len()];
    let mut late = Vec::new();
    let mut jitter = Vec::new();
    let mut prev: Option<(u64, i64)> = None;
    let mut ticks = 0u64;
    let mut wall = 0.0;
    for r in &log.records {
        match r {
            LogRecord::Tick(t) => {
                ticks += 1;
                for (list, counts) in
                    [(&t.missed, &mut misses), (&t.rejected, &mut rejected), (&t.lost, &mut lost_ticks)]
                {
                    for &m in list {
                        if let Some(c) = counts.get_mut(usize::from(m)) {
                            *c += 1;
                        }
                    }
                }
                streak_step(&mut streaks, &t.missed, &t.lost);
                if let Some(e) = t.period_error_ns {
                    late.push(e as f64 / 1e3);
                    if let Some((pk, pe)) = prev {
                        if t.tick == pk + 1 {
                            jitter.push(((e - pe) as f64 / 1e3).abs());
                        }
                    }
                    prev = Some((t.tick, e));
                }
            }
            LogRecord::End(e) => wall = e.wall_time_s,
            _ => {}
        }
    }
    let total: f64 = cpu.iter().map(|(_, c)| c).sum();
    Timing {
        cpu_percent_of_one_core: if wall > 0.0 { 100.0 * total / wall } else { 0.0 },
        cpu_seconds: cpu.into_iter().collect(),
        mode,
        ticks,
        lost_records: lost,
        deadline_misses: names.iter().cloned().zip(misses).collect(),
        rejected_commands: names.iter().cloned().zip(rejected).collect(),
        longest_miss_streak: names.iter().cloned().zip(streaks.iter().map(|(c, b)| *b.max(c))).collect(),
        lost_ticks: names.into_iter().zip(lost_ticks).collect(),
        period_jitter_us: percentiles(&mut jitter),
        wakeup_latency_us: percentiles(&mut late),
        ticks_per_second: if wall > 0.0 { ticks as f64 / wall } else { 0.0 },
        wall_time_s: wall,
    }
}

/// Writes `trajectory.csv` and `summary.json` (with `timing`) from the run's flight log and
/// prints the summary unless `quiet`.
pub fn write_run_outputs(
    log_path: &Path,
    dir: &Path,
    scenario: &Scenario,
    lost: u64,
    cpu: Vec<(String, f64)>,
    quiet: bool,
) -> anyhow::Result<()> {
    let log = read_log(log_path).with_context(|| format!("reading {}", log_path.display()))?;
    if let Some(d) = &log.damage {
        eprintln!("formation: warning: {} is damaged at byte {}: {}", log_path.display(), d.offset, d.reason);
    }
    let summary = export_csv(&log, dir).with_context(|| format!("writing results to {}", dir.display()))?;
    let timing = timing(&log, scenario.timing.mode, lost, cpu);
    let mut json = serde_json::to_value(&summary).context("encoding summary")?;
    if let Some(run_id) = log.header.as_ref().map(|h| h.run_id.clone()) {
        json["run_id"] = run_id.into();
    }
    json["timing"] = serde_json::to_value(&timing).context("encoding timing")?;
    let faults = formation_log::flightlog::fault_summaries(&log);
    json["faults"] = serde_json::to_value(&faults).context("encoding faults")?;
    let path = dir.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&json).context("encoding summary")? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    if !quiet {
        print!("{}", summary.human());
        let misses: u64 = timing.deadline_misses.values().sum();
        print!(
            "  timing: {:?}, {} ticks at {:.0} ticks/s, {} deadline misses",
            timing.mode, timing.ticks, timing.ticks_per_second, misses
        );
        if let Some(j) = &timing.period_jitter_us {
            print!(", period jitter p50 {:.1} µs p99 {:.1} µs max {:.1} µs", j.p50, j.p99, j.max);
        }
        println!(", CPU {:.1} % of one core", timing.cpu_percent_of_one_core);
        for f in &faults {
            let show = |x: Option<f64>| x.map_or("never".to_string(), |t| format!("{t:.2} s"));
            println!(
                "  fault: {} {} at {:.2} s, detected {}, restarted {}, back in formation {}",
                f.robot,
                f.kind,
                f.at,
                show(f.detected_at),
                show(f.restarted_at),
                show(f.back_in_formation_at)
            );
        }
        println!("wrote {}", dir.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_miss_streak_counts_while_alive_and_not_when_it_ends_in_a_loss() {
        let mut st = vec![(0, 0); 2];
        // Robot 0: two misses, on time, one miss (end). Robot 1: three misses then lost
        // (killed), back, one miss.
        let ticks: [(&[u16], &[u16]); 7] =
            [(&[0, 1], &[]), (&[0, 1], &[]), (&[1], &[]), (&[1], &[1]), (&[], &[1]), (&[1], &[]), (&[0], &[])];
        for (m, l) in ticks {
            streak_step(&mut st, m, l);
        }
        let longest: Vec<u64> = st.iter().map(|(c, b)| *b.max(c)).collect();
        assert_eq!(longest, [2, 1]);
    }
}
