//! The obstacle sensor: obstacle-relative states s_ob (IOAA Step 1), range-limited to d_l.

use crate::model::Pose;
use nalgebra::{Vector2, Vector3};

/// Most obstacles a scenario may hold (the scan payload is sized for it).
pub const MAX_OBSTACLES: usize = 32;

/// One obstacle seen from a robot: s_ob = [x_ob, y_ob, θ_ob] in the robot's body frame
/// (x forward, y left; θ_ob the bearing atan2(y_ob, x_ob)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleReading {
    /// Index of the obstacle in the scenario.
    pub id: u16,
    /// s_ob.
    pub rel: Vector3<f64>,
}

/// IOAA Step 1: the relative state of point obstacle `o` seen from pose `s`.
#[inline]
pub fn relative_state(s: &Pose, o: &Vector2<f64>) -> Vector3<f64> {
    let (sin, cos) = s.z.sin_cos();
    let d = o - s.xy();
    let x = cos * d.x + sin * d.y;
    let y = -sin * d.x + cos * d.y;
    Vector3::new(x, y, y.atan2(x))
}

/// The scan of every obstacle within `range` (d_l) of `s`, in scenario order.
pub fn scan(s: &Pose, obstacles: &[Vector2<f64>], range: f64, out: &mut Vec<ObstacleReading>) {
    out.clear();
    for (i, o) in obstacles.iter().enumerate() {
        if (o - s.xy()).norm() <= range {
            out.push(ObstacleReading { id: i as u16, rel: relative_state(s, o) });
        }
    }
}

/// The world position of an obstacle from the observing robot's pose and its reading.
#[inline]
pub fn world_position(s: &Pose, rel: &Vector3<f64>) -> Vector2<f64> {
    let (sin, cos) = s.z.sin_cos();
    Vector2::new(s.x + cos * rel.x - sin * rel.y, s.y + sin * rel.x + cos * rel.y)
}

/// The last fresh scan a robot had, kept so it can go on through a short outage of the sensor
/// (a restarted `obstacle-sensor`): the obstacles are static points, so a reading taken from
/// pose z_j is carried to a later pose z_k exactly, up to the measurement noise, by way of the
/// obstacle's world position z_j ⊕ s_ob ([`world_position`], then [`relative_state`] from z_k).
/// What it cannot know is an obstacle that came into range after tick j; so it is held for a
/// bounded number of ticks only (the processes use [`SCAN_HOLD_TICKS`]).
#[derive(Debug, Clone, Default)]
pub struct HeldScan {
    tick: Option<u64>,
    world: Vec<(u16, Vector2<f64>)>,
}

/// How long (in ticks: 0.5 s at T = 0.01 s) a robot goes on with a carried scan before it stops
/// commanding and the plant brakes it.
pub const SCAN_HOLD_TICKS: u64 = 50;

/// A robot carrying its scan says so once it has done it this many ticks (a scan a tick late
/// under load is no news).
pub const SCAN_LATE_WARN: u64 = 10;

impl HeldScan {
    /// Keeps `readings`, the fresh scan of tick `tick` taken at pose `pose`.
    pub fn keep(&mut self, tick: u64, pose: &Pose, readings: &[ObstacleReading]) {
        self.tick = Some(tick);
        self.world.clear();
        self.world.extend(readings.iter().map(|r| (r.id, world_position(pose, &r.rel))));
    }

    /// The kept scan carried to pose `pose` at tick `tick`, into `out`; false (and `out` left
    /// alone) if there is none or it is more than `max_age` ticks old.
    pub fn carry(&self, tick: u64, pose: &Pose, max_age: u64, out: &mut Vec<ObstacleReading>) -> bool {
        match self.tick {
            Some(j) if tick >= j && tick - j <= max_age => {
                out.clear();
                out.extend(self.world.iter().map(|(id, o)| ObstacleReading { id: *id, rel: relative_state(pose, o) }));
                true
            }
            _ => false,
        }
    }

    /// The tick of the kept scan.
    pub fn tick(&self) -> Option<u64> {
        self.tick
    }
}

/// Realtime: when a robot's scan of each tick is due. The sensor scans on the plant's clock, so
/// scan k comes (k − j) periods after the last fresh one, j, came: anchored on arrivals, not on
/// the robot's own clock, it needs no agreement on time between processes.
#[derive(Debug, Clone, Copy)]
pub struct ScanClock {
    period_ns: i64,
    /// (tick, arrival time in ns) of the last fresh scan.
    fresh: Option<(u64, i64)>,
}

impl ScanClock {
    /// A clock for scans `period_ns` apart, with no scan seen yet.
    pub fn new(period_ns: i64) -> Self {
        Self { period_ns, fresh: None }
    }

    /// The fresh scan of tick `k` arrived at `now_ns`.
    pub fn fresh(&mut self, k: u64, now_ns: i64) {
        self.fresh = Some((k, now_ns));
    }

    /// When the scan of tick `k` is due; `None` before the first fresh scan.
    pub fn due(&self, k: u64) -> Option<i64> {
        self.fresh.map(|(j, at)| at + (k as i64 - j as i64) * self.period_ns)
    }

    /// Whether the scan of tick `k` is more than `wait_ns` overdue at `now_ns` (never before the
    /// first fresh scan: a robot waits for its sensor to start).
    pub fn late(&self, k: u64, now_ns: i64, wait_ns: i64) -> bool {
        self.due(k).is_some_and(|d| now_ns >= d + wait_ns)
    }

    /// When to look for the scan of tick `k` at the latest: `wait_ns` after it is due, and not
    /// sooner than `least_ns` from `now_ns`; `None` before the first fresh scan.
    pub fn look_at(&self, k: u64, now_ns: i64, wait_ns: i64, least_ns: i64) -> Option<i64> {
        self.due(k).map(|d| (d + wait_ns).max(now_ns + least_ns))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn north_heading_left_is_west() {
        let s = Pose::new(2.0, 2.0, FRAC_PI_2);
        let r = relative_state(&s, &Vector2::new(1.0, 14.0));
        assert!((r.x - 12.0).abs() < 1e-12 && (r.y - 1.0).abs() < 1e-12);
        let back = world_position(&s, &r);
        assert!((back - Vector2::new(1.0, 14.0)).norm() < 1e-12);
        let mut out = Vec::new();
        scan(&s, &[Vector2::new(1.0, 14.0), Vector2::new(2.0, 5.0)], 4.0, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].id, 1);
    }

    #[test]
    fn a_held_scan_carried_to_a_new_pose_is_the_scan_from_there() {
        let obstacles = [Vector2::new(3.0, 4.0), Vector2::new(1.0, 5.5), Vector2::new(9.0, 9.0)];
        let from = Pose::new(2.0, 2.0, FRAC_PI_2);
        let to = Pose::new(2.3, 2.6, 1.2);
        let (mut then, mut now) = (Vec::new(), Vec::new());
        scan(&from, &obstacles, 4.0, &mut then);
        scan(&to, &obstacles, 4.0, &mut now);
        let mut held = HeldScan::default();
        let mut out = Vec::new();
        assert!(!held.carry(10, &to, SCAN_HOLD_TICKS, &mut out), "nothing kept yet");
        held.keep(10, &from, &then);
        assert!(held.carry(10 + SCAN_HOLD_TICKS, &to, SCAN_HOLD_TICKS, &mut out));
        assert_eq!(out.len(), now.len());
        for (a, b) in out.iter().zip(&now) {
            assert_eq!(a.id, b.id);
            assert!((a.rel - b.rel).norm() < 1e-12, "{a:?} against {b:?}");
        }
        // Too old: refused, and the output is not touched.
        out.clear();
        assert!(!held.carry(11 + SCAN_HOLD_TICKS, &to, SCAN_HOLD_TICKS, &mut out) && out.is_empty());
        assert_eq!(held.tick(), Some(10));
    }

    #[test]
    fn a_scan_is_due_a_period_a_tick_after_the_last_fresh_one_came() {
        let ms = 1_000_000;
        let mut c = ScanClock::new(10 * ms);
        assert_eq!(c.due(3), None);
        assert!(!c.late(3, i64::MAX / 2, 2 * ms), "no scan yet: never late");
        assert_eq!(c.look_at(3, 0, 2 * ms, ms), None);
        c.fresh(5, 1_000 * ms);
        assert_eq!(c.due(5), Some(1_000 * ms));
        assert_eq!(c.due(8), Some(1_030 * ms));
        // Tick 6's scan: due at 1010 ms, late from 1012 ms on.
        assert!(!c.late(6, 1_011 * ms, 2 * ms));
        assert!(c.late(6, 1_012 * ms, 2 * ms));
        assert_eq!(c.look_at(6, 1_001 * ms, 2 * ms, ms), Some(1_012 * ms));
        // Already overdue: look again after the least wait.
        assert_eq!(c.look_at(6, 1_020 * ms, 2 * ms, ms), Some(1_021 * ms));
        // A new fresh scan moves the anchor (the sensor restarted, or the plant's clock slipped).
        c.fresh(7, 1_025 * ms);
        assert_eq!(c.due(8), Some(1_035 * ms));
    }
}
