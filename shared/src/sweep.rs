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
}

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
    while !sim.done() {
        let t = sim.step();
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
            }
        }
    }
    let d_s = cfg.base.ioaa.d_s;
    SweepRun {
        field,
        mode,
        obstacles: pts,
        min_obstacle_distance: min_o,
        min_robot_distance: min_r,
        violation: min_o < d_s || min_r < d_s,
        formation_rms: if n > 0 { (sq / n as f64).sqrt() } else { 0.0 },
    }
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
            }
        })
        .collect();
    SweepReport { scenario: cfg.base.name.clone(), seed: cfg.seed, d_s: cfg.base.ioaa.d_s, modes, runs }
}

impl SweepReport {
    /// The per-mode table for a person.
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
            let name =
                serde_json::to_value(m.mode).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default();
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
        s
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
        };
        let r = run_sweep(&cfg, &|_, _| {});
        assert_eq!(r.modes[0].violations, 0, "{}", r.table());
    }
}
