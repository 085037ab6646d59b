//! Random obstacle fields along a scenario's path, run in-process on all cores, in the paper's
//! mode and with the safety layer: how close robots come and what the formation pays.

use crate::scenario::{Obstacle, SafetyMode, Scenario};
use crate::sim::Simulation;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// What to sweep.
#[derive(Debug, Clone)]
pub struct SweepConfig {
    /// The scenario whose path and robots are used (its own obstacles are replaced).
    pub base: Scenario,
    /// Number of random fields.
    pub count: usize,
    /// Seed of the field generator.
    pub seed: u64,
    /// Obstacles per field.
    pub obstacles: usize,
    /// Largest lateral offset of an obstacle from the leader's path (m).
    pub spread: f64,
    /// Modes to run each field in.
    pub modes: Vec<SafetyMode>,
    /// Worker threads (0: all cores).
    pub threads: usize,
    /// The last this many seconds of the leader's path get no obstacle, so every run has time
    /// to re-form before it ends (s).
    pub clear_tail: f64,
}

/// Deviations are judged from this run time on (s): the first seconds are the start-up
/// transient from the scenario's initial poses.
pub const JUDGED_FROM: f64 = 5.0;

/// A follower farther than this from its slot after [`JUDGED_FROM`] has left the formation (m).
pub const LEFT_FORMATION: f64 = 3.0;

/// One field in one mode.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SweepRun {
    /// Field index.
    pub field: usize,
    /// Safety mode.
    pub mode: SafetyMode,
    /// The obstacles.
    pub obstacles: Vec<[f64; 2]>,
    /// Minimum robot-obstacle centre distance over the run (m).
    pub min_obstacle_distance: f64,
    /// Minimum robot-robot centre distance over the run (m).
    pub min_robot_distance: f64,
    /// Whether any distance went below d_s.
    pub violation: bool,
    /// RMS formation deviation of the followers over the whole run (m).
    pub formation_rms: f64,
    /// RMS formation deviation of the followers from [`JUDGED_FROM`] on (m).
    pub formation_rms_after_5s: f64,
    /// The largest deviation of any follower at any tick from [`JUDGED_FROM`] on (m).
    pub max_deviation_after_5s: f64,
    /// The largest deviation of any follower at the last tick (m).
    pub final_deviation: f64,
    /// Whether every follower ended within the settle threshold (0.05 m) of its slot.
    pub restored: bool,
    /// Run time of the last IOAA `passed` event: the last obstacle behind the rearmost
    /// follower (s); null if no obstacle was ever detected.
    pub last_passed: Option<f64>,
    /// Time from `last_passed` (or 0) until every follower is within 0.05 m of its slot and
    /// stays there to the end (s; 0 if it never left); null if that never happens.
    pub reform_time: Option<f64>,
}

/// Aggregates of one mode.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ModeSummary {
    /// Safety mode.
    pub mode: SafetyMode,
    /// Fields run.
    pub runs: usize,
    /// Runs where any distance went below d_s.
    pub violations: usize,
    /// Smallest robot-obstacle distance of any run (m).
    pub min_obstacle_distance: f64,
    /// Smallest robot-robot distance of any run (m).
    pub min_robot_distance: f64,
    /// Mean over runs of the followers' RMS formation deviation (m).
    pub mean_formation_rms: f64,
    /// Largest of them (m).
    pub max_formation_rms: f64,
    /// Mean over runs of the followers' RMS deviation from [`JUDGED_FROM`] on (m).
    pub mean_formation_rms_after_5s: f64,
    /// Largest of them (m).
    pub max_formation_rms_after_5s: f64,
    /// Runs where some follower did not end within 0.05 m of its slot.
    pub not_restored: usize,
    /// The largest deviation of any follower at any tick after [`JUDGED_FROM`], over all runs (m).
    pub worst_deviation_after_5s: f64,
    /// Runs where some follower was more than [`LEFT_FORMATION`] from its slot after
    /// [`JUDGED_FROM`].
    pub left_formation: usize,
    /// Median over the restored runs of the time from the last obstacle passed to every
    /// follower back in formation (s); null if no run was restored.
    pub median_reform_time: Option<f64>,
    /// The field with the largest `max_deviation_after_5s` (ties: the lowest index).
    pub worst_field: Option<usize>,
}

/// The sweep's result.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SweepReport {
    /// Base scenario name.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// d_s (m).
    pub d_s: f64,
    /// Per mode.
    pub modes: Vec<ModeSummary>,
    /// Every run.
    pub runs: Vec<SweepRun>,
}

/// The leader's path without obstacles (positions every tick).
fn leader_path(base: &Scenario) -> Vec<[f64; 2]> {
    let mut s = base.clone();
    s.obstacles.clear();
    let mut sim = Simulation::new(&s);
    let mut out = Vec::new();
    while !sim.done() {
        let t = sim.step();
        out.push([t.rows[0].truth.x, t.rows[0].truth.y]);
    }
    out
}

/// Field `i` of the sweep: obstacles beside the leader's path, none too close to a start.
fn field(cfg: &SweepConfig, path: &[[f64; 2]], i: usize) -> Vec<Obstacle> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(i as u64));
    let starts: Vec<[f64; 2]> = std::iter::once([cfg.base.leader.initial[0], cfg.base.leader.initial[1]])
        .chain(cfg.base.followers.iter().map(|f| [f.initial[0], f.initial[1]]))
        .collect();
    let keep = cfg.base.ioaa.d_s + cfg.base.ioaa.d_r + 0.5;
    let from = path.len() / 6;
    // The leader reaches an obstacle at tick k of its path: none in the last `clear_tail` s.
    let tail = (cfg.clear_tail.max(0.0) / cfg.base.period).round() as usize;
    let path = &path[..path.len().saturating_sub(tail).max(from + 2).min(path.len())];
    let mut out = Vec::with_capacity(cfg.obstacles);
    let mut tries = 0;
    while out.len() < cfg.obstacles && tries < 10_000 {
        tries += 1;
        let k = rng.random_range(from..path.len().max(from + 2) - 1);
        let (p, q) = (path[k], path[k + 1]);
        let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
        let n = dx.hypot(dy).max(1e-9);
        let off = rng.random_range(-cfg.spread..=cfg.spread);
        let o = [p[0] - dy / n * off, p[1] + dx / n * off];
        if starts.iter().all(|s| (s[0] - o[0]).hypot(s[1] - o[1]) > keep) {
            out.push(Obstacle { position: o });
        }
    }
    out
}

fn run_one(cfg: &SweepConfig, obstacles: &[Obstacle], field: usize, mode: SafetyMode) -> SweepRun {
    let mut s = cfg.base.clone();
    s.obstacles = obstacles.to_vec();
    s.safety.mode = mode;
    let pts: Vec<[f64; 2]> = obstacles.iter().map(|o| o.position).collect();
    let mut sim = Simulation::new(&s);
    let (mut min_o, mut min_r) = (f64::INFINITY, f64::INFINITY);
    let (mut sq, mut n) = (0.0, 0u64);
    let (mut sq5, mut n5, mut max5) = (0.0, 0u64, 0.0f64);
    let mut final_dev = 0.0f64;
    let mut last_passed = None;
    // The last tick time at which some follower was out of formation.
    let mut last_out: Option<f64> = None;
    while !sim.done() {
        let t = sim.step();
        if t.leader.events.iter().any(|e| e.kind == crate::ioaa::EventKind::Passed) {
            last_passed = Some(t.t);
        }
        let mut tick_max = 0.0f64;
        for (i, r) in t.rows.iter().enumerate() {
            let p = r.truth.xy();
            for o in &pts {
                min_o = min_o.min((p.x - o[0]).hypot(p.y - o[1]));
            }
            for q in &t.rows[i + 1..] {
                min_r = min_r.min((p - q.truth.xy()).norm());
            }
            if i > 0 {
                let d = r.deviation();
                sq += d * d;
                n += 1;
                if t.t >= JUDGED_FROM - 1e-9 {
                    sq5 += d * d;
                    n5 += 1;
                }
                // NaN counts as out of formation.
                tick_max = if d.is_nan() { f64::INFINITY } else { tick_max.max(d) };
            }
        }
        if t.t >= JUDGED_FROM - 1e-9 {
            max5 = max5.max(tick_max);
        }
        if tick_max >= crate::record::SETTLE_THRESHOLD {
            last_out = Some(t.t);
        }
        final_dev = tick_max;
    }
    let d_s = cfg.base.ioaa.d_s;
    let restored = final_dev < crate::record::SETTLE_THRESHOLD;
    let from = last_passed.unwrap_or(0.0);
    let reform_time = restored.then(|| last_out.map_or(0.0, |t| (t + s.period - from).max(0.0)));
    SweepRun {
        field,
        mode,
        obstacles: pts,
        min_obstacle_distance: min_o,
        min_robot_distance: min_r,
        violation: min_o < d_s || min_r < d_s,
        formation_rms: if n > 0 { (sq / n as f64).sqrt() } else { 0.0 },
        formation_rms_after_5s: if n5 > 0 { (sq5 / n5 as f64).sqrt() } else { 0.0 },
        max_deviation_after_5s: max5,
        final_deviation: final_dev,
        restored,
        last_passed,
        reform_time,
    }
}

/// The median of `v` (sorted in place); None if empty.
fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    (n > 0).then(|| if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

/// Runs the sweep; `progress(done, total)` is called as runs finish (from worker threads).
pub fn run_sweep(cfg: &SweepConfig, progress: &(dyn Fn(usize, usize) + Sync)) -> SweepReport {
    let path = leader_path(&cfg.base);
    let fields: Vec<Vec<Obstacle>> = (0..cfg.count).map(|i| field(cfg, &path, i)).collect();
    let jobs: Vec<(usize, SafetyMode)> = (0..cfg.count).flat_map(|f| cfg.modes.iter().map(move |m| (f, *m))).collect();
    let threads =
        if cfg.threads == 0 { std::thread::available_parallelism().map_or(1, |n| n.get()) } else { cfg.threads };
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results = Mutex::new(Vec::with_capacity(jobs.len()));
    std::thread::scope(|sc| {
        for _ in 0..threads.min(jobs.len().max(1)) {
            sc.spawn(|| {
                loop {
                    let j = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(f, m)) = jobs.get(j) else { break };
                    let r = run_one(cfg, &fields[f], f, m);
                    if let Ok(mut v) = results.lock() {
                        v.push(r);
                    }
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, jobs.len());
                }
            });
        }
    });
    let mut runs = results.into_inner().unwrap_or_default();
    runs.sort_by_key(|r| (r.field, r.mode as u8));
    let modes = cfg
        .modes
        .iter()
        .map(|m| {
            let rs: Vec<&SweepRun> = runs.iter().filter(|r| r.mode == *m).collect();
            let k = rs.len().max(1) as f64;
            ModeSummary {
                mode: *m,
                runs: rs.len(),
                violations: rs.iter().filter(|r| r.violation).count(),
                min_obstacle_distance: rs.iter().map(|r| r.min_obstacle_distance).fold(f64::INFINITY, f64::min),
                min_robot_distance: rs.iter().map(|r| r.min_robot_distance).fold(f64::INFINITY, f64::min),
                mean_formation_rms: rs.iter().map(|r| r.formation_rms).sum::<f64>() / k,
                max_formation_rms: rs.iter().map(|r| r.formation_rms).fold(0.0, f64::max),
                mean_formation_rms_after_5s: rs.iter().map(|r| r.formation_rms_after_5s).sum::<f64>() / k,
                max_formation_rms_after_5s: rs.iter().map(|r| r.formation_rms_after_5s).fold(0.0, f64::max),
                not_restored: rs.iter().filter(|r| !r.restored).count(),
                worst_deviation_after_5s: rs.iter().map(|r| r.max_deviation_after_5s).fold(0.0, f64::max),
                left_formation: rs.iter().filter(|r| r.max_deviation_after_5s > LEFT_FORMATION).count(),
                median_reform_time: median(&mut rs.iter().filter_map(|r| r.reform_time).collect::<Vec<_>>()),
                worst_field: rs
                    .iter()
                    .max_by(|a, b| {
                        a.max_deviation_after_5s.total_cmp(&b.max_deviation_after_5s).then(b.field.cmp(&a.field))
                    })
                    .map(|r| r.field),
            }
        })
        .collect();
    SweepReport { scenario: cfg.base.name.clone(), seed: cfg.seed, d_s: cfg.base.ioaa.d_s, modes, runs }
}

impl SweepReport {
    /// The per-mode table for a person: clearance, then what the formation paid.
    pub fn table(&self) -> String {
        let mut s = format!(
            "{} random obstacle fields along {} (seed {}), d_s = {} m\n",
            self.runs.iter().map(|r| r.field).max().map_or(0, |m| m + 1),
            self.scenario,
            self.seed,
            self.d_s
        );
        s += "mode     runs  violations  min obstacle dist  min robot dist  formation RMS mean / max\n";
        for m in &self.modes {
            let name = m.mode.as_str();
            s += &format!(
                "{name:<8} {:>4}  {:>10}  {:>15.3} m  {:>12.3} m  {:.4} / {:.4} m\n",
                m.runs,
                m.violations,
                m.min_obstacle_distance,
                m.min_robot_distance,
                m.mean_formation_rms,
                m.max_formation_rms
            );
        }
        s += &format!(
            "after {JUDGED_FROM} s: mode  not back at end  RMS mean / max        worst deviation  fields > {LEFT_FORMATION} m  median re-form  worst field\n"
        );
        for m in &self.modes {
            let name = m.mode.as_str();
            let reform = m.median_reform_time.map_or("-".to_string(), |t| format!("{t:.2} s"));
            let worst = m.worst_field.map_or("-".to_string(), |f| f.to_string());
            s += &format!(
                "              {name:<6} {:>15}  {:.4} / {:<8.4} m  {:>13.3} m  {:>13}  {reform:>14}  {worst:>11}\n",
                m.not_restored,
                m.mean_formation_rms_after_5s,
                m.max_formation_rms_after_5s,
                m.worst_deviation_after_5s,
                m.left_formation
            );
        }
        s
    }

    /// The obstacles of field `field`.
    pub fn field_obstacles(&self, field: usize) -> Option<&[[f64; 2]]> {
        self.runs.iter().find(|r| r.field == field).map(|r| r.obstacles.as_slice())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_sweep_has_no_violation_with_the_filter() {
        let base = Scenario::load("paper-part1", &["duration=20".to_string()]).unwrap_or_else(|e| panic!("{e}"));
        let cfg = SweepConfig {
            base,
            count: 6,
            seed: 11,
            obstacles: 3,
            spread: 2.0,
            modes: vec![SafetyMode::Paper, SafetyMode::Filter],
            threads: 0,
            clear_tail: 0.0,
        };
        let r = run_sweep(&cfg, &|_, _| {});
        assert_eq!(r.runs.len(), 12);
        let filter = r.modes.iter().find(|m| m.mode == SafetyMode::Filter).unwrap_or_else(|| panic!("no filter"));
        assert_eq!(filter.violations, 0, "{}", r.table());
        assert!(filter.min_obstacle_distance >= 0.6 && filter.min_robot_distance >= 0.6, "{}", r.table());
        // Same seed, same fields.
        let again = run_sweep(&cfg, &|_, _| {});
        assert_eq!(again, r);
    }

    #[test]
    fn filter_mode_re_forms_after_random_fields() {
        // 20 random fields of 3 obstacles along the part-1 path, 40 s runs with the last 13 s
        // obstacle-free: no violation, and the formation back (every follower within 0.05 m of
        // its slot at the end) in at least 18 of them. Measured when written: 20 of 20.
        let base = Scenario::load("paper-part1", &["duration=40".to_string()]).unwrap_or_else(|e| panic!("{e}"));
        let cfg = SweepConfig {
            base,
            count: 20,
            seed: 11,
            obstacles: 3,
            spread: 2.5,
            modes: vec![SafetyMode::Filter],
            threads: 0,
            clear_tail: 13.0,
        };
        let r = run_sweep(&cfg, &|_, _| {});
        let m = &r.modes[0];
        assert_eq!(m.violations, 0, "{}", r.table());
        assert!(m.runs - m.not_restored >= 18, "{}", r.table());
        assert!(m.median_reform_time.is_some(), "{}", r.table());
        for run in &r.runs {
            assert_eq!(run.restored, run.final_deviation < crate::record::SETTLE_THRESHOLD);
            assert!(run.max_deviation_after_5s >= run.final_deviation);
        }
    }

    #[test]
    fn obstacles_stay_out_of_the_clear_tail() {
        let base = Scenario::load("paper-part1", &["duration=40".to_string()]).unwrap_or_else(|e| panic!("{e}"));
        let cfg = SweepConfig {
            base,
            count: 30,
            seed: 2,
            obstacles: 4,
            spread: 0.0,
            modes: vec![],
            threads: 1,
            clear_tail: 13.0,
        };
        let path = leader_path(&cfg.base);
        // With no lateral spread every obstacle is on the path at or before 27 s.
        let cut = path.len() - 1300;
        for i in 0..cfg.count {
            for o in field(&cfg, &path, i) {
                let k = path
                    .iter()
                    .enumerate()
                    .min_by(|a, b| {
                        let d = |p: &[f64; 2]| (p[0] - o.position[0]).hypot(p[1] - o.position[1]);
                        d(a.1).total_cmp(&d(b.1))
                    })
                    .map_or(0, |(k, _)| k);
                assert!(k <= cut, "field {i}: obstacle at path tick {k} of {}", path.len());
            }
        }
    }

    #[test]
    fn eight_followers_keep_d_s_among_obstacles() {
        let t = crate::scenario::wedge("branch-b1", 8, std::f64::consts::FRAC_PI_2);
        let base = Scenario::from_toml(&t, "eight", &["duration=25".to_string()]).unwrap_or_else(|e| panic!("{e}"));
        let cfg = SweepConfig {
            base,
            count: 3,
            seed: 5,
            obstacles: 4,
            spread: 3.0,
            modes: vec![SafetyMode::Filter],
            threads: 0,
            clear_tail: 0.0,
        };
        let r = run_sweep(&cfg, &|_, _| {});
        assert_eq!(r.modes[0].violations, 0, "{}", r.table());
    }
}
