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
//! A nominal command that meets every condition is returned unchanged, bit for bit.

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
        Self { params, d_s, period, v_max, omega_max, hard: Vec::new(), soft: Vec::new() }
    }

    /// Filters `nominal` (already within the limits).
    pub fn filter(&mut self, nominal: Command, env: &Surroundings<'_>) -> (Command, Intervention) {
        let t = self.period;
        let gamma = (self.params.decay * t).clamp(1e-6, 1.0);
        // The boundary itself, 1 µm out: h_{k+1} ≥ (1 − γ) h_k holds exactly in real numbers,
        // and this keeps round-off from ever putting a robot a hair inside d_s.
        let ds = self.d_s + 1e-6;
        let ds2 = ds * ds;
        let a = self.params.lookahead;
        self.hard.clear();
        self.soft.clear();
        let (sin, cos) = env.own.z.sin_cos();
        let e = Vector2::new(cos, sin);
        for r in env.scan {
            // d = p − o in the body frame is −(x, y): d·e = −x.
            let (x, y) = (r.rel.x, r.rel.y);
            let h = x * x + y * y - ds2;
            self.hard.push(Half { a: [-2.0 * t * x, 0.0], b: -gamma * h });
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
        }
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
            let turned = u[1] * u0[1] < 0.0;
            let stalled = u[0].abs() < STALL_V && (u0[0].abs() > 4.0 * STALL_V || turned);
            if !stalled {
                return (Command::new(u[0], u[1]), Intervention::Adjusted);
            }
        }
        if let Some(u) = solve_qp(u0, w, bounds, &self.hard, &[]) {
            return (Command::new(u[0], u[1]), Intervention::Adjusted);
        }
        (Command::new(0.0, nominal.y.clamp(-self.omega_max, self.omega_max)), Intervention::Braked)
    }
}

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
