//! What a run leaves behind: `trajectory.csv` rows (SPEC §8) and the `summary.json` metrics,
//! produced the same way by `formation sim` and `formation run`.

use crate::ioaa::{EventKind, IoaaEvent, IoaaMode, Part};
use crate::model::{Command, Pose};
use crate::scenario::Scenario;
use nalgebra::Vector2;
use serde::Serialize;
use serde::ser::SerializeMap;
use std::io::{self, Write};

/// The CSV header, SPEC §8 columns in order.
pub const CSV_HEADER: &str = "t,robot,x,y,theta,x_hat,y_hat,theta_hat,x_d,y_d,v,omega,l,phi";

/// Formation deviation below which a robot counts as settled (m).
pub const SETTLE_THRESHOLD: f64 = 0.05;

/// One robot at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// True pose s_k.
    pub truth: Pose,
    /// Its estimate ŝ_k|k.
    pub estimate: Pose,
    /// The desired slot point (the reference point for the leader).
    pub desired: Vector2<f64>,
    /// The command u_k applied from k to k+1.
    pub command: Command,
    /// The current slot (l, φ); zero for the leader.
    pub l: f64,
    /// See `l`.
    pub phi: f64,
}

impl Row {
    /// |p − p_d|, the formation deviation.
    pub fn deviation(&self) -> f64 {
        (self.truth.xy() - self.desired).norm()
    }
}

/// Writes one CSV line. Floats use Rust's shortest round-trip form, so they read back to the
/// same f64.
pub fn write_row<W: Write>(w: &mut W, t: f64, robot: &str, r: &Row) -> io::Result<()> {
    writeln!(
        w,
        "{t},{robot},{},{},{},{},{},{},{},{},{},{},{},{}",
        r.truth.x,
        r.truth.y,
        r.truth.z,
        r.estimate.x,
        r.estimate.y,
        r.estimate.z,
        r.desired.x,
        r.desired.y,
        r.command.x,
        r.command.y,
        r.l,
        r.phi
    )
}

/// A minimum with when it happened.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MinAt {
    /// The minimum distance (m).
    pub distance: f64,
    /// When (s).
    pub t: f64,
}

/// Per-robot metrics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobotSummary {
    /// Time from which the formation deviation stays below 0.05 m (s); null if it never does.
    pub settle_time: Option<f64>,
    /// RMS formation deviation over the last 5 s (m).
    pub rms_deviation_last_5s: f64,
    /// Largest formation deviation (m).
    pub max_deviation: f64,
    /// Deviation at the last tick (m).
    pub final_deviation: f64,
    /// Minimum distance to each obstacle, in scenario order.
    pub min_obstacle_distance: Vec<MinAt>,
    /// Followers: for how long the point tracked (`x_d, y_d`) was moved away from the formation
    /// slot of the leader's estimate by more than [`SLOT_MOVED`] (`filter` mode moves it out of
    /// obstacle clearance) (s); 0 for the leader.
    pub slot_moved_s: f64,
    /// Followers: the farthest it was moved (m).
    pub slot_moved_max: f64,
}

/// A tracked point farther than this from the slot counts as moved (m): above the difference
/// of the leader's and a follower's estimate of the leader.
pub const SLOT_MOVED: f64 = 0.01;

/// The closest two robots came.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairMin {
    /// Distance (m).
    pub distance: f64,
    /// The two robots.
    pub pair: [String; 2],
    /// When (s).
    pub t: f64,
}

/// An IOAA event as reported.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EventSummary {
    /// When (s).
    pub t: f64,
    /// Obstacle index.
    pub obstacle: u16,
    /// detected / passed.
    pub kind: EventKind,
    /// The Table 1 part.
    pub part: Part,
    /// The latched lateral offset y_ob^l (m).
    pub y: f64,
    /// l_d of Step 4, when both sides were occupied.
    pub l_d: Option<f64>,
    /// The decision in force after it.
    pub decision: IoaaMode,
}

impl EventSummary {
    /// Event `e`, which happened at time `t` (s).
    pub fn at(t: f64, e: &IoaaEvent) -> Self {
        Self { t, obstacle: e.obstacle, kind: e.kind, part: e.part, y: e.y, l_d: e.l_d, decision: e.decision }
    }
}

/// Corrective control applied (eqs. (21)-(23)).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CorrectiveSummary {
    /// When (s).
    pub t: f64,
    /// Δu''.
    pub du: [f64; 2],
    /// λ.
    pub lambda: Vec<f64>,
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Safety mode.
    pub safety_mode: crate::scenario::SafetyMode,
    /// Run time simulated (s).
    pub duration: f64,
    /// T_c (s).
    pub period: f64,
    /// Ticks recorded (including t = 0).
    pub ticks: u64,
    /// d_r + d_s, the clearance IOAA should keep from obstacles (m).
    pub clearance_required: f64,
    /// Per robot, in order leader, f1, f2, ….
    pub robots: Robots,
    /// Minimum robot-robot distance.
    pub min_robot_distance: Option<PairMin>,
    /// IOAA events.
    pub ioaa_events: Vec<EventSummary>,
    /// Corrective control events.
    pub corrective: Vec<CorrectiveSummary>,
    /// Ticks where a Riccati solve failed and the last good gain was used.
    pub gain_fallbacks: u64,
    /// Wall time of the run (s).
    pub wall_time_s: f64,
}

/// Robots in order, serialised as a JSON object keyed by name.
#[derive(Debug, Clone, PartialEq)]
pub struct Robots(pub Vec<(String, RobotSummary)>);

impl Serialize for Robots {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

/// Accumulates the metrics tick by tick.
#[derive(Debug, Clone)]
pub struct Metrics {
    names: Vec<String>,
    obstacles: Vec<Vector2<f64>>,
    last5_from: f64,
    last_unsettled: Vec<Option<f64>>,
    settled_from: Vec<Option<f64>>,
    sq_sum: Vec<f64>,
    sq_n: Vec<u64>,
    max_dev: Vec<f64>,
    final_dev: Vec<f64>,
    moved_s: Vec<f64>,
    moved_max: Vec<f64>,
    min_obs: Vec<Vec<MinAt>>,
    min_pair: Option<PairMin>,
    events: Vec<EventSummary>,
    corrective: Vec<CorrectiveSummary>,
    gain_fallbacks: u64,
    ticks: u64,
    scenario: Scenario,
}

impl Metrics {
    /// Metrics for a run of `scenario`.
    pub fn new(scenario: &Scenario) -> Self {
        let names = scenario.robot_names();
        let n = names.len();
        let obstacles = scenario.obstacle_points();
        let inf = MinAt { distance: f64::INFINITY, t: 0.0 };
        Self {
            min_obs: vec![vec![inf; obstacles.len()]; n],
            names,
            obstacles,
            last5_from: scenario.duration - 5.0,
            last_unsettled: vec![None; n],
            settled_from: vec![None; n],
            sq_sum: vec![0.0; n],
            sq_n: vec![0; n],
            max_dev: vec![0.0; n],
            final_dev: vec![0.0; n],
            moved_s: vec![0.0; n],
            moved_max: vec![0.0; n],
            min_pair: None,
            events: Vec::new(),
            corrective: Vec::new(),
            gain_fallbacks: 0,
            ticks: 0,
            scenario: scenario.clone(),
        }
    }

    /// Adds one tick's rows (robot order).
    pub fn add_tick(&mut self, t: f64, rows: &[Row]) {
        self.ticks += 1;
        for (i, r) in rows.iter().enumerate() {
            let d = r.deviation();
            if d >= SETTLE_THRESHOLD || !d.is_finite() {
                self.last_unsettled[i] = Some(t);
                self.settled_from[i] = None;
            } else if self.settled_from[i].is_none() {
                self.settled_from[i] = Some(t);
            }
            if t >= self.last5_from - 1e-9 {
                self.sq_sum[i] += d * d;
                self.sq_n[i] += 1;
            }
            self.max_dev[i] = self.max_dev[i].max(d);
            self.final_dev[i] = d;
            if i > 0 {
                let slot = crate::reference::Slot { l: r.l, phi: r.phi };
                let shift = (r.desired - crate::reference::slot_point(&rows[0].estimate, &slot)).norm();
                if shift > SLOT_MOVED {
                    self.moved_s[i] += self.scenario.period;
                    self.moved_max[i] = self.moved_max[i].max(shift);
                }
            }
            for (j, o) in self.obstacles.iter().enumerate() {
                let dist = (r.truth.xy() - o).norm();
                if dist < self.min_obs[i][j].distance {
                    self.min_obs[i][j] = MinAt { distance: dist, t };
                }
            }
            for (j, q) in rows.iter().enumerate().skip(i + 1) {
                let dist = (r.truth.xy() - q.truth.xy()).norm();
                if self.min_pair.as_ref().is_none_or(|p| dist < p.distance) {
                    self.min_pair =
                        Some(PairMin { distance: dist, pair: [self.names[i].clone(), self.names[j].clone()], t });
                }
            }
        }
    }

    /// Adds IOAA events that happened at time `t`.
    pub fn add_events(&mut self, t: f64, events: &[IoaaEvent]) {
        self.events.extend(events.iter().map(|e| EventSummary::at(t, e)));
    }

    /// Records corrective control applied at `t`.
    pub fn add_correction(&mut self, t: f64, du: Command, lambda: &[f64]) {
        self.corrective.push(CorrectiveSummary { t, du: [du.x, du.y], lambda: lambda.to_vec() });
    }

    /// Counts a tick where a robot's Riccati solve failed.
    pub fn add_gain_fallback(&mut self) {
        self.gain_fallbacks += 1;
    }

    /// The summary.
    pub fn finish(self, wall_time_s: f64) -> Summary {
        let robots = (0..self.names.len())
            .map(|i| {
                (
                    self.names[i].clone(),
                    RobotSummary {
                        settle_time: self.settled_from[i],
                        rms_deviation_last_5s: if self.sq_n[i] > 0 {
                            (self.sq_sum[i] / self.sq_n[i] as f64).sqrt()
                        } else {
                            0.0
                        },
                        max_deviation: self.max_dev[i],
                        final_deviation: self.final_dev[i],
                        min_obstacle_distance: self.min_obs[i].clone(),
                        slot_moved_s: self.moved_s[i],
                        slot_moved_max: self.moved_max[i],
                    },
                )
            })
            .collect();
        Summary {
            scenario: self.scenario.name.clone(),
            safety_mode: self.scenario.safety.mode,
            duration: self.scenario.duration,
            period: self.scenario.period,
            ticks: self.ticks,
            clearance_required: self.scenario.ioaa.d_r + self.scenario.ioaa.d_s,
            robots: Robots(robots),
            min_robot_distance: self.min_pair,
            ioaa_events: self.events,
            corrective: self.corrective,
            gain_fallbacks: self.gain_fallbacks,
            wall_time_s,
        }
    }
}

impl Summary {
    /// A few lines for a person.
    pub fn human(&self) -> String {
        let mut s = format!(
            "{}: {} ticks ({} s at T = {} s) in {:.3} s wall time\n",
            self.scenario, self.ticks, self.duration, self.period, self.wall_time_s
        );
        for (name, r) in &self.robots.0 {
            let settle = r.settle_time.map_or("never".to_string(), |t| format!("{t:.2} s"));
            let clearance = r.min_obstacle_distance.iter().map(|m| m.distance).fold(f64::INFINITY, f64::min);
            s += &format!(
                "  {name:<7} settles {settle:>8}   rms(last 5 s) {:.4} m   final {:.4} m",
                r.rms_deviation_last_5s, r.final_deviation
            );
            if clearance.is_finite() {
                let flag = if clearance < self.clearance_required { "  < d_r + d_s!" } else { "" };
                s += &format!("   min obstacle distance {clearance:.3} m{flag}");
            }
            s += "\n";
        }
        if let Some(p) = &self.min_robot_distance {
            s += &format!(
                "  closest robots: {} and {} at {:.3} m (t = {:.2} s)\n",
                p.pair[0], p.pair[1], p.distance, p.t
            );
        }
        for e in &self.ioaa_events {
            s += &format!(
                "  IOAA t = {:6.2} s: obstacle {} {:?} in part {:?} (y = {:.3} m) -> {}\n",
                e.t, e.obstacle, e.kind, e.part, e.y, e.decision
            );
        }
        for c in &self.corrective {
            s += &format!(
                "  corrective control t = {:.2} s: du'' = [{:.6}, {:.6}], lambda = {:?}\n",
                c.t, c.du[0], c.du[1], c.lambda
            );
        }
        s
    }
}
