//! The safety layer (SPEC §6): a minimal change to a robot's nominal command that keeps its
//! centre at least d_s from every obstacle and every other robot, within the v/ω limits.
//!
//! # The condition, and why it holds in discrete time
//! With eq. (1) the centre moves linearly in v over one tick: p_{k+1} = p_k + T v_k e(θ_k),
//! e(θ) = [cos θ, sin θ]. For an obstacle o let d = p_k − o and h_k = |d|² − d_s². Then
//! h_{k+1} = h_k + 2T v (d·e) + T²v² ≥ h_k + 2T v (d·e), so the linear condition
//!
//! > 2T v (d·e) ≥ −γ h_k          (C_obs, γ = α T ∈ (0, 1])
//!
//! gives h_{k+1} ≥ (1 − γ) h_k: once h ≥ 0 it stays ≥ 0 at every tick, exactly, not just in
//! the continuous-time limit. d comes straight from the sensor's relative state (d·e = −x_ob,
//! |d|² = x_ob² + y_ob²). For two robots i, j with d = p_i − p_j both move:
//! |d + Δ_i − Δ_j|² ≥ |d|² + 2d·Δ_i − 2d·Δ_j, so if each takes half the budget,
//!
//! > 2T v_i (d·e_i) ≥ −γ h_k / 2   (C_rob, robot i's share; j imposes the mirror image)
//!
//! the pair again has h_{k+1} ≥ (1 − γ) h_k. Every robot filters its own command and reads the
//! others' positions from the plant's measurements: exact when noise is off; with noise the
//! measured distance is off by the noise of both robots, so between robots d_s is raised by
//! `robot_margin`, a stated bound on that error (5 σ of the measurement noise of the
//! difference, [`crate::scenario::Scenario::noise_margin`]), and the true distance stays
//! ≥ d_s while the noise stays within it. Obstacle readings come from the sensor's relative
//! states of the true pose and need no margin.
//!
//! Both conditions restrict v alone and v = 0 always meets them (h_{k+1} = h_k): braking is
//! always safe. To steer around rather than stop, obstacles also get a look-ahead condition on
//! the point p_a = p + a e(θ), whose one-step motion T(v e + a ω e⊥) is linear in (v, ω) to
//! first order: 2T (p_a − o)·(v e + a ω e⊥) ≥ −γ (|p_a − o|² − (d_s + a)²). It is advisory:
//! the command is the closest one, in the metric diag(1, a²), to the nominal that meets all
//! conditions and the limits (a QP in two variables, solved exactly by enumerating the active
//! sets); if the look-ahead conditions cannot all be met they are dropped, and if even the
//! centre conditions cannot be met (the robot is already inside d_s and cannot back out within
//! its limits) the robot brakes: v = 0, turning in place, which leaves its position unchanged.
//! A robot the centre conditions hold still while its nominal command drives (it is at d_s,
//! facing into the boundary) turns in place toward the boundary's tangent on the side it faces,
//! a little outward so the conditions let it move, instead of keeping the nominal turn: that
//! points it at a goal behind the obstacle and keeps it there for good.
//! A nominal command that meets every condition is returned unchanged, bit for bit (but for
//! the [`BACK_TIME`] of backing out of a corner, below).
//!
//! Three additions for robots among robots (`filter` mode's formation keeping):
//! - **Steering round robots.** While the controller asks for it
//!   ([`SafetyFilter::steer_round_robots`]: a follower away from its slot, a leader away from
//!   its reference), other robots get the look-ahead condition too, at half the budget like
//!   their centre condition: 2T (p_a − q)·(v e + a ω e⊥) ≥ −γ (|p_a − q|² − (d_s' + a)²) / 2,
//!   d_s' the robots' d_s. Without it nothing steers a robot round another: the centre
//!   condition only brakes it, and with measurement noise its speed at the boundary jitters
//!   (by up to 1 m/s from one tick to the next, from the ±3 cm of the measured distance), so the turn along the boundary
//!   below, which needs it to stand still, hardly ever came: a follower stood face to face with
//!   the other for 6 s while its slot moved 3 m away (sweep seed 4040 `--noise`, field 24).
//!   In formation the robots keep the paper's command (the condition is off).
//! - **Backing out of a corner** ([`HOLD_TIME`]): a robot that has not moved [`HELD_RADIUS`]
//!   in that long while its nominal command drives and the filter changes it, held by
//!   conditions it cannot leave forward, drives for [`BACK_TIME`] along the sum of the outward
//!   normals of the boundaries it is at (backward if that points behind it), through the same
//!   filter. Two followers that entered a gap between two obstacles abreast, each held by an
//!   obstacle and the other, stood there for the last 26 s of a run (a deadlock of the kind
//!   Grover et al., "Deadlock analysis and resolution for multi-robot systems", WAFR 2020,
//!   describe for barrier-filtered robots): the free directions of a robot in such a corner
//!   all point back.
//! - **Turning aside when held by a robot** ([`ESCAPE_AFTER`]): a robot held that long (as
//!   for backing out) against another robot's centre condition turns toward the boundary's
//!   tangent, as one standing still does, whatever its speed this tick. With measurement noise
//!   the measured distance between two robots at the boundary is off by ±3 cm from one tick to
//!   the next, and the centre condition lets the speed jitter by ±0.5 m/s with it: a robot held
//!   face to face with another never stood still for a tick, kept its nominal turn toward a
//!   goal behind the other, and the pair came on, backed out and came on again (sweep seeds
//!   98989 and 24680 with noise, the leader and f1 for the last 27 and 15 s of a run).
//!   Obstacle readings are exact and need no such rule.

use crate::model::{Command, Pose};
use crate::sensor::ObstacleReading;
use nalgebra::Vector2;

/// Parameters of the safety layer (`[safety]` of a scenario).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyParams {
    /// α (1/s): how fast h may decay toward the boundary; γ = α T.
    pub decay: f64,
    /// Look-ahead distance a (m) of the steering condition.
    pub lookahead: f64,
    /// Robots closer than this (m) are considered.
    pub robot_range: f64,
    /// Added to d_s between robots (m): the bound on the error of a measured robot-robot
    /// distance ([`crate::scenario::Scenario::noise_margin`]); 0 when measurements are exact.
    pub robot_margin: f64,
}

impl Default for SafetyParams {
    fn default() -> Self {
        Self { decay: 20.0, lookahead: 0.3, robot_range: 4.0, robot_margin: 0.0 }
    }
}

/// What the filter did to a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Intervention {
    /// The nominal command met every condition.
    #[default]
    None,
    /// The command was changed.
    Adjusted,
    /// No command met the centre conditions: braked.
    Braked,
}

/// A half-plane a·u ≥ b in (v, ω).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Half {
    a: [f64; 2],
    b: f64,
}

impl Half {
    #[inline]
    fn holds(&self, u: [f64; 2]) -> bool {
        self.a[0] * u[0] + self.a[1] * u[1] >= self.b - 1e-12 * (1.0 + self.b.abs())
    }
}

/// The safety filter of one robot. Keeps its constraint buffer between ticks.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyFilter {
    params: SafetyParams,
    d_s: f64,
    period: f64,
    v_max: f64,
    omega_max: f64,
    hard: Vec<Half>,
    soft: Vec<Half>,
    /// The body-frame unit normal (pointing away) of each centre condition in `hard`.
    normals: Vec<Vector2<f64>>,
    /// How far (m) the robot is outside the boundary of each centre condition in `hard`.
    gaps: Vec<f64>,
    /// The side (+1 left, −1 right, in the body frame) to which the last boundary turn that
    /// had a clear one sent the robot: kept when the way ahead is blocked head-on, so a robot
    /// does not rock between sides.
    escape_side: f64,
    /// Whether other robots get the look-ahead condition this tick.
    steer_robots: bool,
    /// Where the robot was when it was last seen to move (or its nominal command did not
    /// drive, or the filter let it pass), and for how many ticks it has stayed within
    /// [`HELD_RADIUS`] of it since.
    anchor: Option<Vector2<f64>>,
    held: u32,
    /// Ticks of backing out of a corner left.
    backing: u32,
    /// [`HOLD_TIME`] (s).
    hold_time: f64,
    /// [`ESCAPE_AFTER`] (s).
    escape_after: f64,
}

/// What the robot knows around it this tick.
#[derive(Debug, Clone, Copy)]
pub struct Surroundings<'a> {
    /// Its own measured pose.
    pub own: Pose,
    /// Positions of the other robots (measured), not including itself.
    pub others: &'a [Vector2<f64>],
    /// Its obstacle scan (relative states within d_l).
    pub scan: &'a [ObstacleReading],
}

impl SafetyFilter {
    /// A filter keeping `d_s` at period `period` within |v| ≤ v_max, |ω| ≤ omega_max.
    pub fn new(params: SafetyParams, d_s: f64, period: f64, v_max: f64, omega_max: f64) -> Self {
        Self {
            params,
            d_s,
            period,
            v_max,
            omega_max,
            hard: Vec::new(),
            soft: Vec::new(),
            normals: Vec::new(),
            gaps: Vec::new(),
            escape_side: 1.0,
            steer_robots: false,
            anchor: None,
            held: 0,
            backing: 0,
            hold_time: HOLD_TIME,
            escape_after: ESCAPE_AFTER,
        }
    }

    /// Whether the other robots get the look-ahead (steering) condition from now on: the
    /// controller turns it on while its robot is away from its reference (module docs).
    pub fn steer_round_robots(&mut self, on: bool) {
        self.steer_robots = on;
    }

    /// Filters `nominal` (already within the limits); a robot held in a corner backs out of
    /// it (module docs).
    pub fn filter(&mut self, nominal: Command, env: &Surroundings<'_>) -> (Command, Intervention) {
        let drives = nominal.x.abs() > 4.0 * STALL_V;
        let back = self.backing > 0;
        self.backing = self.backing.saturating_sub(1);
        let (u, intervention) = self.filter_nominal(nominal, env, back);
        let p = env.own.xy();
        let stayed = self.anchor.is_some_and(|a| (p - a).norm() <= HELD_RADIUS);
        if drives && stayed && intervention != Intervention::None && self.backing == 0 {
            self.held += 1;
        } else {
            self.held = 0;
            self.anchor = Some(p);
        }
        if self.held as f64 * self.period >= self.hold_time {
            self.backing = (BACK_TIME / self.period).round() as u32;
            self.held = 0;
            self.anchor = None;
        }
        (u, intervention)
    }

    /// The command that backs out of a corner: along the sum of the outward normals of the
    /// centre conditions whose boundary is within [`BACK_NEAR`] (conditions built this tick),
    /// forward if that points ahead, else backward, turning toward it; `None` when no boundary
    /// is that near.
    fn back_out(&self) -> Option<Command> {
        let n = self
            .normals
            .iter()
            .zip(&self.gaps)
            .filter(|(_, g)| **g < BACK_NEAR)
            .fold(Vector2::zeros(), |acc, (n, _)| acc + n);
        let n = n.try_normalize(1e-9)?;
        let (v, turn) = if n.x >= 0.0 { (BACK_SPEED, n.y.atan2(n.x)) } else { (-BACK_SPEED, (-n.y).atan2(-n.x)) };
        Some(Command::new(
            v.clamp(-self.v_max, self.v_max),
            (ESCAPE_GAIN * turn).clamp(-self.omega_max, self.omega_max),
        ))
    }

    /// [`Self::filter`] without the corner rule's bookkeeping; `back`: the nominal command is
    /// replaced by [`Self::back_out`]'s.
    fn filter_nominal(&mut self, nominal: Command, env: &Surroundings<'_>, back: bool) -> (Command, Intervention) {
        let t = self.period;
        // Held for at least ESCAPE_AFTER, counted up to the last tick (0 while backing out).
        let held = self.held as f64 * t >= self.escape_after;
        let gamma = (self.params.decay * t).clamp(1e-6, 1.0);
        // The boundary itself, 1 µm out: h_{k+1} ≥ (1 − γ) h_k holds exactly in real numbers,
        // and this keeps round-off from ever putting a robot a hair inside d_s.
        let ds = self.d_s + 1e-6;
        let ds2 = ds * ds;
        let a = self.params.lookahead;
        self.hard.clear();
        self.soft.clear();
        self.normals.clear();
        self.gaps.clear();
        let (sin, cos) = env.own.z.sin_cos();
        let e = Vector2::new(cos, sin);
        for r in env.scan {
            // d = p − o in the body frame is −(x, y): d·e = −x.
            let (x, y) = (r.rel.x, r.rel.y);
            let h = x * x + y * y - ds2;
            self.hard.push(Half { a: [-2.0 * t * x, 0.0], b: -gamma * h });
            let dist = (x * x + y * y).sqrt();
            self.normals.push(-Vector2::new(x, y) / dist.max(1e-9));
            self.gaps.push(dist - ds);
            // Look-ahead point: p_a − o = (a − x, −y) in the body frame.
            let (dx, dy) = (a - x, -y);
            let ra = ds + a;
            let ha = dx * dx + dy * dy - ra * ra;
            self.soft.push(Half { a: [2.0 * t * dx, 2.0 * t * a * dy], b: -gamma * ha });
        }
        let p = env.own.xy();
        let dr = ds + self.params.robot_margin;
        let dr2 = dr * dr;
        for q in env.others {
            let d = p - q;
            let n2 = d.norm_squared();
            if n2 > self.params.robot_range * self.params.robot_range {
                continue;
            }
            let h = n2 - dr2;
            self.hard.push(Half { a: [2.0 * t * d.dot(&e), 0.0], b: -gamma * h / 2.0 });
            // d in the body frame: rotated by −θ.
            let body = Vector2::new(cos * d.x + sin * d.y, -sin * d.x + cos * d.y);
            self.normals.push(body / n2.sqrt().max(1e-9));
            self.gaps.push(n2.sqrt() - dr);
            if self.steer_robots {
                // Look-ahead point: p_a − q = d + a e; e⊥ = (−sin θ, cos θ).
                let da = d + a * e;
                let ha = da.norm_squared() - (dr + a) * (dr + a);
                let normal = Vector2::new(-sin, cos);
                self.soft.push(Half { a: [2.0 * t * da.dot(&e), 2.0 * t * a * da.dot(&normal)], b: -gamma * ha / 2.0 });
            }
        }
        let nominal = if back { self.back_out().unwrap_or(nominal) } else { nominal };
        let u0 = [nominal.x, nominal.y];
        if self.hard.iter().chain(&self.soft).all(|c| c.holds(u0)) {
            return (nominal, Intervention::None);
        }
        let w = [1.0, a * a];
        let bounds = [self.v_max, self.omega_max];
        if let Some(u) = solve_qp(u0, w, bounds, &self.hard, &self.soft) {
            // Look-ahead conditions whose half-planes all pass near the origin can leave only
            // u ≈ 0: the robot would stand still for good (it does not move, so nothing
            // changes). Then they are dropped like infeasible ones; the centre conditions
            // still hold.
            // Likewise when they leave it standing and turn it against its nominal turn:
            // turning in place moves nothing, and the look-ahead point held a robot facing
            // the one free way out of a corner (an obstacle on one side, a robot at d_s on
            // the other) rocking on the spot for 20 s.
            // And when they send it back against a nominal drive: between two obstacles less
            // than 2 (d_s + a) apart they cannot all be met going forward, and the robot
            // backed and crept at a few cm/s between them for good, its leader's reference
            // running away (the centre conditions alone let it through).
            let turned = u[1] * u0[1] < 0.0;
            let reversed = u[0] * u0[0] < 0.0 && u0[0].abs() > 4.0 * STALL_V;
            let stalled = reversed || u[0].abs() < STALL_V && (u0[0].abs() > 4.0 * STALL_V || turned);
            if !stalled {
                return (Command::new(u[0], u[1]), Intervention::Adjusted);
            }
        }
        // The centre conditions alone. If they hold a robot that wants to drive still (it is
        // at d_s, facing into the boundary), the nominal turn would keep it there for good
        // when it points at a goal behind the obstacle: it turns to the way along the
        // boundary instead. So does one held against another robot for [`ESCAPE_AFTER`],
        // whose speed jitters with the measured distance (module docs).
        let wants = u0[0].abs() > 4.0 * STALL_V;
        let held_by_robot = held && self.hard[env.scan.len()..].iter().any(|c| !c.holds(probe(u0[0])));
        if let Some(u) = solve_qp(u0, w, bounds, &self.hard, &[]) {
            let omega = if wants && (u[0].abs() < STALL_V || held_by_robot) {
                self.escape_turn(u0[0]).unwrap_or(u[1])
            } else {
                u[1]
            };
            return (Command::new(u[0], omega), Intervention::Adjusted);
        }
        let omega = wants.then(|| self.escape_turn(u0[0])).flatten().unwrap_or(nominal.y);
        (Command::new(0.0, omega.clamp(-self.omega_max, self.omega_max)), Intervention::Braked)
    }

    /// The turn in place (rad/s) toward the nearest heading along which the centre conditions
    /// that block a drive in the direction of `v` let the robot move: its direction of travel
    /// projected onto the tangent of the boundary (the sum of the blocking conditions'
    /// normals), on the side it already faces (the remembered side when it faces the boundary
    /// head-on). `None` when no condition blocks it.
    fn escape_turn(&mut self, v: f64) -> Option<f64> {
        let s = if v < 0.0 { -1.0 } else { 1.0 };
        let probe = probe(v);
        let blocking = self.hard.iter().zip(&self.normals).filter(|(c, _)| !c.holds(probe));
        let n = blocking.fold(Vector2::zeros(), |acc, (_, n)| acc + n);
        let n = n.try_normalize(1e-9)?;
        // The direction of travel in the body frame, and its part along the boundary.
        let f = Vector2::new(s, 0.0);
        let mut g = f - n * n.dot(&f);
        if g.norm() < ESCAPE_HEAD_ON {
            // The tangent, on the remembered side (left: +y in the body frame).
            let t = Vector2::new(-n.y, n.x);
            g = if t.y * self.escape_side >= 0.0 { t } else { -t };
        } else {
            self.escape_side = if g.y >= 0.0 { 1.0 } else { -1.0 };
        }
        // The heading that travels along g, turned a little outward so the centre conditions
        // let it move (along the tangent itself, at h = 0, they allow no speed either way),
        // the opposite heading when reversing.
        let h = s * (g.normalize() + ESCAPE_OUT * n);
        let turn = h.y.atan2(h.x);
        Some((ESCAPE_GAIN * turn).clamp(-self.omega_max, self.omega_max))
    }
}

/// The command a condition blocks if it blocks a drive in the direction of `v`: a crawl at
/// four times [`STALL_V`] that way, not turning.
fn probe(v: f64) -> [f64; 2] {
    [if v < 0.0 { -4.0 } else { 4.0 } * STALL_V, 0.0]
}

/// How fast a robot held at the boundary turns to the way along it (1/s, times the heading
/// error).
const ESCAPE_GAIN: f64 = 5.0;

/// How long (s) a robot may stand held (within [`HELD_RADIUS`], its nominal command driving,
/// the filter changing it) before it backs out of the corner it is in. Chosen on sweep seeds
/// 8642, 2468, 4040, 31415, 97531, 12121, 555111 and 20261220 and five more (200 fields, four
/// cases): in a trial build 0.5 s left more fields with a follower beyond 3 m (22 of 10400
/// against 14): it backed robots out of places they would have passed a moment later. 2 s did
/// no better than 1 s (14 against 15 with this build) and left the two followers of wedge +
/// noise seed 60606 field 165 in their corner 1 s longer (3.9 m from a slot against 1.8 m).
pub const HOLD_TIME: f64 = 1.0;

/// How long (s) a robot may stand held against another robot (within [`HELD_RADIUS`], its
/// nominal command driving, the filter changing it, as for [`HOLD_TIME`]) before it turns along
/// the boundary whatever its speed this tick (module docs). Below [`HOLD_TIME`], so it turns
/// aside before it backs out. Chosen on the 49 sweep seeds of the README (200 fields, four
/// cases each): sweeps missing some target 4 without the rule, 4 at 0.2 s (the three noise
/// standoffs ended, but three wedge + noise fields went beyond 3 m: followers in a jam turned
/// aside where they would have passed a moment later), 1 at 0.5 s; on twenty seeds never run
/// before, 0 without and 0 with it (worst field's RMS 0.92 → 0.68 m on the first ten). For obstacles too
/// (0.2 s), a leader among three obstacles turned in place for 2 s and a follower went 3.7 m
/// off its slot (two-follower seed 271828, field 25).
pub const ESCAPE_AFTER: f64 = 0.5;

/// How far (m) a robot may move and still count as standing: its measured position jitters by
/// centimetres with noise on, and the filter lets it rock at the boundary.
pub const HELD_RADIUS: f64 = 0.15;

/// How long (s) a robot backs out of a corner, and how fast (m/s).
pub const BACK_TIME: f64 = 0.5;
const BACK_SPEED: f64 = 0.5;

/// A boundary within this distance (m) of the robot counts for backing out.
const BACK_NEAR: f64 = 0.1;

/// How far outward of the tangent the escape heading points (the tangent plus this times the
/// outward normal: 0.2 is 11°).
const ESCAPE_OUT: f64 = 0.2;

/// Below this length of its tangential part, the direction of travel counts as head-on into
/// the boundary (the side is then the remembered one).
const ESCAPE_HEAD_ON: f64 = 0.2;

/// Below this speed (m/s) a look-ahead-constrained command counts as standing still (while the
/// nominal one is at least four times as fast).
const STALL_V: f64 = 0.05;

/// min Σ w_i (u_i − u0_i)² s.t. every half-plane of `a` and `b` and |u_i| ≤ bounds_i, by
/// active-set enumeration (at most two constraints are active at the optimum in two
/// dimensions). No allocation.
fn solve_qp(u0: [f64; 2], w: [f64; 2], bounds: [f64; 2], a: &[Half], b: &[Half]) -> Option<[f64; 2]> {
    let limits = [
        Half { a: [1.0, 0.0], b: -bounds[0] },
        Half { a: [-1.0, 0.0], b: -bounds[0] },
        Half { a: [0.0, 1.0], b: -bounds[1] },
        Half { a: [0.0, -1.0], b: -bounds[1] },
    ];
    let n = a.len() + b.len() + limits.len();
    let get = |i: usize| -> Half {
        if i < a.len() {
            a[i]
        } else if i < a.len() + b.len() {
            b[i - a.len()]
        } else {
            limits[i - a.len() - b.len()]
        }
    };
    let feasible = |u: [f64; 2]| (0..n).all(|i| get(i).holds(u));
    let cost = |u: [f64; 2]| w[0] * (u[0] - u0[0]).powi(2) + w[1] * (u[1] - u0[1]).powi(2);
    if feasible(u0) {
        return Some(u0);
    }
    let mut best: Option<([f64; 2], f64)> = None;
    let mut consider = |u: [f64; 2]| {
        if u.iter().all(|x| x.is_finite()) && feasible(u) {
            let c = cost(u);
            if best.is_none_or(|(_, bc)| c < bc) {
                best = Some((u, c));
            }
        }
    };
    // One active constraint: the weighted projection onto its line.
    for i in 0..n {
        let c = get(i);
        let (a0, a1) = (c.a[0], c.a[1]);
        let denom = a0 * a0 / w[0] + a1 * a1 / w[1];
        if denom <= 0.0 {
            continue;
        }
        let lam = (c.b - (a0 * u0[0] + a1 * u0[1])) / denom;
        consider([u0[0] + lam * a0 / w[0], u0[1] + lam * a1 / w[1]]);
    }
    // Two active constraints: their intersection.
    for i in 0..n {
        for j in (i + 1)..n {
            let (p, q) = (get(i), get(j));
            let det = p.a[0] * q.a[1] - p.a[1] * q.a[0];
            if det.abs() < 1e-15 {
                continue;
            }
            consider([(p.b * q.a[1] - p.a[1] * q.b) / det, (p.a[0] * q.b - p.b * q.a[0]) / det]);
        }
    }
    best.map(|(u, _)| u)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::step;
    use crate::sensor::scan;
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    fn filter() -> SafetyFilter {
        SafetyFilter::new(SafetyParams::default(), 0.6, 0.01, 5.0, 10.0)
    }

    #[test]
    fn far_from_everything_the_command_is_unchanged() {
        let mut f = filter();
        let env = Surroundings { own: Pose::new(0.0, 0.0, 0.3), others: &[Vector2::new(5.0, 5.0)], scan: &[] };
        let u = Command::new(0.98, -0.37);
        let (out, i) = f.filter(u, &env);
        assert_eq!(out, u);
        assert_eq!(i, Intervention::None);
    }

    #[test]
    fn driving_at_an_obstacle_never_gets_inside_d_s() {
        // Straight at an obstacle 3 m ahead with a controller that only wants to go forward.
        let mut f = filter();
        let obstacles = [Vector2::new(3.0, 0.0)];
        let mut s = Pose::new(0.0, 0.05, 0.0);
        let mut readings = Vec::new();
        let mut min_d = f64::INFINITY;
        for _ in 0..3000 {
            scan(&s, &obstacles, 4.0, &mut readings);
            let env = Surroundings { own: s, others: &[], scan: &readings };
            let (u, _) = f.filter(Command::new(1.0, 0.0), &env);
            s = step(&s, &u, 0.01);
            min_d = min_d.min((s.xy() - obstacles[0]).norm());
        }
        assert!(min_d >= 0.6, "came {min_d} m close");
    }

    #[test]
    fn a_standing_robot_may_turn_to_the_way_out() {
        // Field 157 of seed 7: f1 facing north, an obstacle ahead to its right whose
        // look-ahead disc its look-ahead point is in; the free way is east (turn right). At a
        // standstill the look-ahead condition alone forced a left turn; now the nominal turn
        // stands (turning in place moves nothing).
        let mut f = crate::scenario::Scenario::load("paper-part1", &[]).unwrap().safety_filter().unwrap();
        let s = Pose::new(8.466, 8.448, 1.616);
        let mut readings = Vec::new();
        scan(&s, &[Vector2::new(9.069, 9.383)], 4.0, &mut readings);
        let other = [Vector2::new(8.097, 7.975)];
        let env = Surroundings { own: s, others: &other, scan: &readings };
        let (u, _) = f.filter(Command::new(-0.19, -5.5), &env);
        assert!(u.y < 0.0, "{u:?}");
        assert!(u.x.abs() < 0.05, "{u:?}");
    }

    /// Drives from `s` toward `goal` with a nominal pursuit command (1 m/s, turning at 3 times
    /// the bearing error) through the filter, `ticks` ticks; returns the closest it came to
    /// the goal and to any obstacle.
    fn pursue(s: Pose, goal: Vector2<f64>, obstacles: &[Vector2<f64>], ticks: usize) -> (f64, f64) {
        let mut f = filter();
        let mut s = s;
        let mut readings = Vec::new();
        let (mut to_goal, mut to_obstacle) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..ticks {
            scan(&s, obstacles, 4.0, &mut readings);
            let d = goal - s.xy();
            let bearing = crate::angle::wrap(d.y.atan2(d.x) - s.z);
            let nominal = Command::new(1.0, (3.0 * bearing).clamp(-10.0, 10.0));
            let (u, _) = f.filter(nominal, &Surroundings { own: s, others: &[], scan: &readings });
            s = step(&s, &u, 0.01);
            to_goal = to_goal.min(d.norm());
            to_obstacle = obstacles.iter().map(|o| (s.xy() - o).norm()).fold(to_obstacle, f64::min);
        }
        (to_goal, to_obstacle)
    }

    #[test]
    fn a_robot_held_at_the_boundary_turns_along_it_and_drives_on() {
        // Field 137 of sweep seed 39972: the leader at d_s below an obstacle, facing past it at
        // its reference 1.5 m beyond. The look-ahead conditions stalled it, the centre ones
        // let it turn only as the nominal turn said (into the obstacle, toward the goal): it
        // stood there for the last 20 s of the run.
        let o = [Vector2::new(13.6069, 11.0273)];
        let (to_goal, to_obstacle) = pursue(Pose::new(13.6666, 10.4302, 0.788), Vector2::new(14.56, 11.71), &o, 500);
        assert!(to_goal < 0.1, "got only within {to_goal} m of the goal");
        assert!(to_obstacle >= 0.6, "{to_obstacle}");
    }

    #[test]
    fn a_gap_narrower_than_the_look_ahead_needs_is_driven_through() {
        // Field 180 of seed 39972: obstacles 1.79 m apart, wide enough for d_s = 0.6 on both
        // sides but not for the look-ahead point's d_s + a = 0.9. The look-ahead conditions
        // kept the leader backing and creeping at a few cm/s between them for good.
        let o = [Vector2::new(0.0, -0.895), Vector2::new(0.0, 0.895)];
        let (to_goal, to_obstacle) = pursue(Pose::new(-2.0, 0.1, 0.0), Vector2::new(3.0, 0.0), &o, 800);
        assert!(to_goal < 0.1, "got only within {to_goal} m of the goal");
        assert!(to_obstacle >= 0.6, "{to_obstacle}");
    }

    #[test]
    fn a_robot_away_from_its_slot_steers_round_another_instead_of_stopping_at_it() {
        // Straight at a robot standing 2 m ahead, 5 cm off the line, nominal 1 m/s ahead.
        let other = [Vector2::new(2.0, 0.05)];
        let run = |steer: bool| {
            let mut f = filter();
            f.steer_round_robots(steer);
            let (mut s, mut closest) = (Pose::new(0.0, 0.0, 0.0), f64::INFINITY);
            for _ in 0..400 {
                let (u, _) = f.filter(Command::new(1.0, 0.0), &Surroundings { own: s, others: &other, scan: &[] });
                s = step(&s, &u, 0.01);
                closest = closest.min((s.xy() - other[0]).norm());
            }
            (s, closest)
        };
        let (held, _) = run(false);
        assert!(held.x < 1.45, "without steering the centre condition holds it behind: {held:?}");
        let (past, closest) = run(true);
        assert!(past.x > 2.2, "it went round: {past:?}");
        assert!(closest >= 0.6, "{closest}");
    }

    /// Two robots pursuing `goals` (1 m/s, turning at 3 times the bearing error) from `start`
    /// past `obstacles`, steering round each other, for `ticks`; the robots' d_s is 0.7 m. The
    /// closest each came to its goal, and the least clearance to an obstacle and between them.
    fn pursue_two(
        start: [Pose; 2],
        goals: [Vector2<f64>; 2],
        obstacles: &[Vector2<f64>],
        hold_time: f64,
        ticks: usize,
    ) -> ([f64; 2], f64, f64) {
        pursue_two_measured(start, goals, obstacles, [hold_time, ESCAPE_AFTER], 0.0, ticks)
    }

    /// [`pursue_two`] with [`ESCAPE_AFTER`] set too (`times`: hold time, escape-after), each
    /// robot seeing the other's position with the plant's measurement noise (`sigma` (m) in x
    /// and y, drawn as [`crate::plant`] draws it, from a fixed seed, so the run is the same
    /// every time).
    fn pursue_two_measured(
        start: [Pose; 2],
        goals: [Vector2<f64>; 2],
        obstacles: &[Vector2<f64>],
        times: [f64; 2],
        sigma: f64,
        ticks: usize,
    ) -> ([f64; 2], f64, f64) {
        let params = SafetyParams { robot_margin: 0.1, ..SafetyParams::default() };
        let mut filters = [0, 1].map(|_| SafetyFilter::new(params, 0.6, 0.01, 5.0, 10.0));
        for f in &mut filters {
            f.steer_round_robots(true);
            f.hold_time = times[0];
            f.escape_after = times[1];
        }
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut noise = || sigma * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, &mut rng);
        let mut s = start;
        let (mut to_goal, mut to_obstacle, mut apart) = ([f64::INFINITY; 2], f64::INFINITY, f64::INFINITY);
        let mut readings = Vec::new();
        for _ in 0..ticks {
            let now = s;
            for i in 0..2 {
                scan(&now[i], obstacles, 4.0, &mut readings);
                let d = goals[i] - now[i].xy();
                to_goal[i] = to_goal[i].min(d.norm());
                let bearing = crate::angle::wrap(d.y.atan2(d.x) - now[i].z);
                let nominal = Command::new(1.0, (3.0 * bearing).clamp(-10.0, 10.0));
                let other = [now[1 - i].xy() + Vector2::new(noise(), noise())];
                let (u, _) = filters[i].filter(nominal, &Surroundings { own: now[i], others: &other, scan: &readings });
                s[i] = step(&now[i], &u, 0.01);
                to_obstacle = obstacles.iter().map(|o| (s[i].xy() - o).norm()).fold(to_obstacle, f64::min);
            }
            apart = apart.min((s[0].xy() - s[1].xy()).norm());
        }
        (to_goal, to_obstacle, apart)
    }

    #[test]
    fn two_robots_abreast_in_a_gap_for_one_back_out_of_it_and_pass() {
        // Field 165 of wedge sweep seed 60606 with noise: f1 and f2 abreast at the mouth of a
        // 1.6 m gap between two obstacles, each at d_s from an obstacle and d_s + margin from
        // the other, their slots beyond the gap. Every way forward of either closes on the
        // obstacle or the other robot: they stood there for the last 26 s of the run.
        let obstacles = [Vector2::new(2.432, 11.891), Vector2::new(0.949, 12.528)];
        let start = [Pose::new(1.302, 12.02, 1.3), Pose::new(1.877, 11.614, 0.2)];
        let goals = [Vector2::new(1.27, 16.4), Vector2::new(3.18, 16.6)];
        // Without the corner rule (nor turning aside when held, which parts them too) neither
        // moves.
        let never = [f64::INFINITY; 2];
        let (to_goal, to_obstacle, apart) = pursue_two_measured(start, goals, &obstacles, never, 0.0, 1500);
        assert!(to_goal.iter().all(|d| *d > 4.0), "{to_goal:?}");
        assert!(to_obstacle >= 0.6 && apart >= 0.7, "{to_obstacle} {apart}");
        // With the corner rule f1 backs out and f2 goes through (f1's goal is behind the
        // obstacle, and a pursuit straight at it has no way round: in a run the route gives it
        // one).
        let (to_goal, to_obstacle, apart) =
            pursue_two_measured(start, goals, &obstacles, [HOLD_TIME, f64::INFINITY], 0.0, 1500);
        assert!(to_goal[1] < 0.05, "{to_goal:?}");
        assert!(to_obstacle >= 0.6 && apart >= 0.7, "{to_obstacle} {apart}");
        // With turning aside as well, f1, held by f2 first, turns along f2's boundary and goes
        // through before it backs out; f2 is then left with its goal straight behind an
        // obstacle, the same pursuit without a way round.
        let (to_goal, to_obstacle, apart) = pursue_two(start, goals, &obstacles, HOLD_TIME, 1500);
        assert!(to_goal[0] < 0.05, "{to_goal:?}");
        assert!(to_obstacle >= 0.6 && apart >= 0.7, "{to_obstacle} {apart}");
    }

    #[test]
    fn two_robots_face_to_face_with_noisy_measurements_turn_aside_and_pass() {
        // Two-follower + noise sweep seed 98989, field 17, at 12 s: the leader (its reference
        // beyond f1) and f1 (its point beyond the leader) face to face 0.75 m apart, an
        // obstacle on f1's right. The centre condition let each one's speed jitter by ±0.5 m/s
        // with the ±3 cm of the measured distance, so neither ever stood still long enough to
        // turn along the boundary, and each kept turning toward its goal behind the other:
        // forward, held, backed out, forward again for the last 27 s of the run. The noise is
        // the sweep's, σ = 2 cm in x and y.
        let obstacles = [Vector2::new(7.959, 7.439), Vector2::new(6.887, 6.203)];
        let start = [Pose::new(9.012, 6.433, 1.16), Pose::new(8.871, 7.167, -1.85)];
        let goals = [Vector2::new(10.47, 9.0), Vector2::new(8.19, 5.22)];
        let never = f64::INFINITY;
        // Exact measurements: they pass.
        let (to_goal, ..) = pursue_two_measured(start, goals, &obstacles, [HOLD_TIME, never], 0.0, 1000);
        assert!(to_goal.iter().all(|d| *d < 0.05), "{to_goal:?}");
        // With the noise, the rule of turning at a standstill alone does not part them.
        let (to_goal, to_obstacle, apart) =
            pursue_two_measured(start, goals, &obstacles, [HOLD_TIME, never], 0.02, 1000);
        assert!(to_goal.iter().all(|d| *d > 1.0), "{to_goal:?}");
        assert!(to_obstacle >= 0.6 && apart >= 0.7 - 0.06, "{to_obstacle} {apart}");
        // Held for ESCAPE_AFTER, each turns along the boundary: they pass.
        let (to_goal, to_obstacle, apart) =
            pursue_two_measured(start, goals, &obstacles, [HOLD_TIME, ESCAPE_AFTER], 0.02, 1000);
        assert!(to_goal.iter().all(|d| *d < 0.05), "{to_goal:?}");
        assert!(to_obstacle >= 0.6 && apart >= 0.7 - 0.06, "{to_obstacle} {apart}");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]
        #[test]
        fn centre_condition_is_invariant(
            x in -3.0f64..3.0, y in -3.0f64..3.0, th in -3.1f64..3.1,
            v in -5.0f64..5.0, w in -10.0f64..10.0,
        ) {
            // From any pose outside d_s, any nominal command, one filtered step stays outside.
            let o = Vector2::new(0.0, 0.0);
            let s = Pose::new(x, y, th);
            prop_assume!((s.xy() - o).norm() >= 0.6);
            let mut readings = Vec::new();
            scan(&s, &[o], 10.0, &mut readings);
            let other = [Vector2::new(x + 0.7, y)];
            let mut f = filter();
            let env = Surroundings { own: s, others: &other, scan: &readings };
            let (u, _) = f.filter(Command::new(v, w), &env);
            prop_assert!(u.x.abs() <= 5.0 + 1e-12 && u.y.abs() <= 10.0 + 1e-12);
            let n = step(&s, &u, 0.01);
            prop_assert!((n.xy() - o).norm() >= 0.6 - 1e-9, "{} from the obstacle", (n.xy() - o).norm());
        }
    }
}
