//! Slots that are safe to track (`filter` mode): where the formation slot p_d falls inside an
//! obstacle's clearance disc (radius d_r + d_s + margin) or another robot's (d_s + margin),
//! the follower tracks the nearest point outside instead, so the safety layer rarely has to act
//! and never fights the reference for seconds.
//!
//! IOAA as printed moves the slots by φ and l from one latched lateral offset per obstacle; on
//! a snaking path (turn radius below l) the body-frame slots sweep sideways through obstacles
//! that IOAA classified as clear, and a follower that tracks its slot faithfully drives into
//! the safety layer. This module moves the tracked point the least distance out of every disc
//! it is in: radially onto the circle, p' = c + R (p − c)/|p − c|.
//!
//! Radial projection jumps when p passes the centre (the nearest boundary point changes side).
//! So the direction of the tracked point from the centre of each disc is remembered from the
//! tick before and may turn by at most `speed` · T per tick along the circle: a slot that
//! crosses the centre makes the tracked point go round the circle at that speed instead of
//! jumping across, and a slot that leaves the disc before the tracked point has caught up is
//! followed at that speed too (at the slot's distance from the centre), never by a jump. With the three slot points of
//! tick k, k+1 and k+2 projected in order (each from the directions the previous one left),
//! the reference through them (SPEC §1's [`crate::reference::through_points`]) is feasible.
//! For overlapping discs [`push_out`] takes the nearest of the radial projections and circle
//! crossings that is outside every disc; a tracked point whose straight line to the pushed-out
//! slot is blocked (heading through a disc, or caught where two overlapping discs meet) goes
//! along the shortest way round them ([`crate::route`]).

use crate::route::{Router, advance};
use nalgebra::Vector2;

/// A disc the tracked slot must stay out of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disc {
    /// Centre (m).
    pub centre: Vector2<f64>,
    /// Radius (m).
    pub radius: f64,
}

/// The tracked point of one follower, remembered while it differs from the slot.
#[derive(Debug, Clone, Default)]
pub struct SlotGuard {
    last: Option<Vector2<f64>>,
    router: Router,
}

/// How many times its slot's speed the tracked point may move at while it differs from the
/// slot ([`chase_speed`]). A slot that crosses a disc of radius R straight through its centre
/// covers 2R while the tracked point goes πR round the circle, π/2 times as far; at twice the
/// slot's speed the point keeps up with it.
pub const CHASE_GAIN: f64 = 2.0;

/// The speed (m/s) the tracked point may move at, on top of [`CHASE_GAIN`] times its slot's,
/// while it differs from the slot ([`chase_speed`]): what it closes a lag behind a slot that
/// stands still with.
pub const CHASE_FLOOR: f64 = 1.0;

/// The speed (m/s) the tracked point may move at for the slot points `p` of ticks k, k+1, k+2
/// (period `t`) at the leader's pace `pace`: [`CHASE_GAIN`] times the slot's speed plus
/// [`CHASE_FLOOR`] (times [`crate::pacing::moving_share`]`(pace)`: while the formation stands
/// still, a point apart from its standing slot stays where it is), at most `v_max`.
///
/// At `v_max` whatever the slot did, a slot that stood still, or crept at the formation's
/// waiting pace, near the centre of a disc had its tracked point run round the disc at 5 m/s
/// to the side away from its follower: with the formation coming to a stop for a follower
/// boxed in beside an obstacle, a slot 4.7 m behind the leader crept past the centre of a
/// disc, and its tracked point went 2.5 m round to the far side in 0.8 s, 3.2 m from the
/// follower (wedge sweep seed 2658, field 190). Bound by the slot's speed, the point moves
/// about as fast as what it stands for. On 30 sweep seeds (200 fields each, two-follower and
/// wedge, with and without noise; README, "The tracked point moves as fast as its slot")
/// fields with a follower beyond 3 m went from 10 to 4 and the formation RMS mean fell in 118
/// of the 120 sweeps.
pub fn chase_speed(p: &[Vector2<f64>; 3], t: f64, v_max: f64, pace: f64) -> f64 {
    let slot = (p[1] - p[0]).norm().max((p[2] - p[1]).norm()) / t;
    (CHASE_GAIN * slot + CHASE_FLOOR * crate::pacing::moving_share(pace)).min(v_max)
}

/// Projection passes over the discs (overlapping discs need several).
const PASSES: usize = 12;

/// The nearest point to `p` outside every disc. The boundary of the union of discs is made of
/// circle arcs and the points where two circles cross, so the nearest point outside is the
/// nearest, among the radial projections of `p` onto each circle and the crossings of each
/// pair, of those outside every disc. (Alternating projections alone, as before, bounce
/// forever along the line through two centres for a point on it: the slot half-way between
/// two overlapping discs stayed inside one.) Walled in (no candidate outside), the
/// alternating projections' last point.
pub fn push_out(p: Vector2<f64>, discs: &[Disc]) -> Vector2<f64> {
    let outside = |q: Vector2<f64>| discs.iter().all(|d| (q - d.centre).norm() >= d.radius - 1e-9);
    if outside(p) {
        return p;
    }
    let mut best: Option<(Vector2<f64>, f64)> = None;
    let mut consider = |q: Vector2<f64>| {
        let c = (q - p).norm_squared();
        if best.is_none_or(|(_, b)| c < b) && outside(q) {
            best = Some((q, c));
        }
    };
    for (i, d) in discs.iter().enumerate() {
        let r = p - d.centre;
        let n = r.norm();
        consider(d.centre + d.radius * if n > 1e-9 { r / n } else { Vector2::new(1.0, 0.0) });
        for e in &discs[i + 1..] {
            for x in crossings(d, e).into_iter().flatten() {
                consider(x);
            }
        }
    }
    match best {
        Some((q, _)) => q,
        None => alternate(p, discs),
    }
}

/// The two points where the circles of `a` and `b` cross (`None` if they do not).
fn crossings(a: &Disc, b: &Disc) -> Option<[Vector2<f64>; 2]> {
    let d = b.centre - a.centre;
    let l = d.norm();
    if l <= 1e-12 || l >= a.radius + b.radius || l <= (a.radius - b.radius).abs() {
        return None;
    }
    let x = (l * l + a.radius * a.radius - b.radius * b.radius) / (2.0 * l);
    let h = (a.radius * a.radius - x * x).max(0.0).sqrt();
    let u = d / l;
    let (m, n) = (a.centre + u * x, Vector2::new(-u.y, u.x) * h);
    Some([m + n, m - n])
}

/// Alternating radial projections onto the circles of the discs the point is in.
fn alternate(p: Vector2<f64>, discs: &[Disc]) -> Vector2<f64> {
    let mut q = p;
    for _ in 0..PASSES {
        let mut moved = false;
        for d in discs {
            let r = q - d.centre;
            let n = r.norm();
            if n >= d.radius - 1e-12 {
                continue;
            }
            let dir = if n > 1e-9 { r / n } else { Vector2::new(1.0, 0.0) };
            q = d.centre + d.radius * dir;
            moved = true;
        }
        if !moved {
            break;
        }
    }
    q
}

impl SlotGuard {
    /// A guard with no memory.
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets the tracked point (a respawned follower).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// One step of the tracked point from `from` toward the slot point `p`: toward
    /// [`push_out`] of `p` by at most `step` (m), then pushed out itself; where the straight
    /// line to it is blocked it goes `step` along the shortest way round the discs
    /// ([`crate::route`]). Going round the nearest disc on the target's side instead left a
    /// point in such a corner with nowhere to go: it stood there 2 s while its slot went round
    /// the pair, then jumped 3 m to it (sweep seed 39972, field 139).
    fn chase(
        router: &mut Router,
        from: Option<Vector2<f64>>,
        p: Vector2<f64>,
        discs: &[Disc],
        step: f64,
    ) -> Vector2<f64> {
        let target = push_out(p, discs);
        let Some(q) = from else { return target };
        let d = target - q;
        let n = d.norm();
        if n <= step {
            return target;
        }
        if crate::route::clear(q, target, discs) {
            return push_out(q + d * (step / n), discs);
        }
        if router.shortest(q, target, discs).is_some() {
            let round = push_out(advance(router.path(), step), discs);
            if (round - q).norm() >= 0.5 * step {
                return round;
            }
        }
        // Walled in, or no way round moves it: it goes to the slot's own pushed-out point at
        // once (the one jump this allows).
        target
    }

    /// The tracked points for the slot points `p` of ticks k, k+1, k+2, and advances the
    /// memory by one tick. `speed` (m/s) bounds how fast the tracked point may move while it
    /// differs from the slot (it is then at most `speed` · T from where it was); `t` is T.
    pub fn guard(&mut self, p: [Vector2<f64>; 3], discs: &[Disc], speed: f64, t: f64) -> [Vector2<f64>; 3] {
        let step = speed * t;
        let r = &mut self.router;
        let q0 = Self::chase(r, self.last, p[0], discs, step);
        let q1 = Self::chase(r, Some(q0), p[1], discs, step);
        let q2 = Self::chase(r, Some(q1), p[2], discs, step);
        // Back on the slot: nothing to remember.
        self.last = (q0 != p[0]).then_some(q0);
        [q0, q1, q2]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disc(x: f64, y: f64, r: f64) -> Disc {
        Disc { centre: Vector2::new(x, y), radius: r }
    }

    #[test]
    fn outside_every_disc_nothing_moves() {
        let mut g = SlotGuard::new();
        let p = [Vector2::new(0.0, 0.0), Vector2::new(0.01, 0.0), Vector2::new(0.02, 0.0)];
        assert_eq!(g.guard(p, &[disc(2.0, 0.0, 0.9)], 2.5, 0.01), p);
    }

    #[test]
    fn a_point_inside_goes_radially_onto_the_circle() {
        let mut g = SlotGuard::new();
        let p = Vector2::new(0.5, 0.0);
        let q = g.guard([p; 3], &[disc(0.0, 0.0, 0.9)], 5.0, 0.01);
        assert!((q[0] - Vector2::new(0.9, 0.0)).norm() < 1e-12);
    }

    /// A slot moving at 1 m/s from `start` along `dir` for 4 s through `discs`, tracked at
    /// 2.5 m/s: the tracked point stays on or outside every circle, never moves more than
    /// speed·T (plus the slot's own motion), and past the discs it is the slot again.
    fn assert_goes_round_without_jumping(discs: &[Disc], start: Vector2<f64>, dir: Vector2<f64>) {
        let mut g = SlotGuard::new();
        let t = 0.01;
        let mut last: Option<Vector2<f64>> = None;
        let slot = |k: f64| start + dir * (k * t);
        for k in 0..400 {
            let p = |j: f64| slot(k as f64 + j);
            let q = g.guard([p(0.0), p(1.0), p(2.0)], discs, 2.5, t);
            for qi in q {
                assert!(discs.iter().all(|d| (qi - d.centre).norm() >= d.radius - 1e-9), "inside at k = {k}: {qi:?}");
            }
            if let Some(l) = last {
                assert!((q[0] - l).norm() <= 2.5 * t + 1e-9, "jump at k = {k}: {l:?} -> {:?}, slot {:?}", q[0], p(0.0));
            }
            last = Some(q[0]);
        }
        assert!((last.unwrap_or_default() - slot(399.0)).norm() < 1e-9, "{last:?}");
    }

    #[test]
    fn a_slot_crossing_the_centre_goes_round_without_jumping() {
        // The slot moves straight through the centre.
        assert_goes_round_without_jumping(&[disc(0.0, 0.0, 0.9)], Vector2::new(-2.0, 1e-6), Vector2::new(1.0, 0.0));
    }

    #[test]
    fn a_slot_crossing_between_overlapping_discs_goes_round_the_pair_without_jumping() {
        // Sweep seed 39972, field 139: obstacles 0.93 m apart (discs of 0.9 overlap), the slot
        // crossing the pair from below to above through the middle. The tracked point went
        // into the corner where the discs meet, stood there 2 s and jumped 3 m.
        let d = [disc(-0.465, 0.0, 0.9), disc(0.465, 0.0, 0.9)];
        assert_goes_round_without_jumping(&d, Vector2::new(1e-6, -2.0), Vector2::new(0.0, 1.0));
    }

    #[test]
    fn the_tracked_point_moves_at_a_multiple_of_its_slots_speed() {
        let t = 0.01;
        let at = |v: f64| [Vector2::new(0.0, 0.0), Vector2::new(v * t, 0.0), Vector2::new(2.0 * v * t, 0.0)];
        assert!((chase_speed(&at(0.0), t, 5.0, 1.0) - CHASE_FLOOR).abs() < 1e-12);
        assert!((chase_speed(&at(1.0), t, 5.0, 1.0) - (CHASE_GAIN + CHASE_FLOOR)).abs() < 1e-9);
        assert_eq!(chase_speed(&at(4.0), t, 5.0, 1.0), 5.0);
        // Speeding up between k+1 and k+2 counts.
        let p = [Vector2::new(0.0, 0.0), Vector2::new(0.0, 0.0), Vector2::new(0.01, 0.0)];
        assert!((chase_speed(&p, t, 5.0, 1.0) - (CHASE_GAIN + CHASE_FLOOR)).abs() < 1e-9);
    }

    #[test]
    fn the_tracked_point_of_a_standing_slot_stands_while_the_formation_does() {
        let t = 0.01;
        let still = [Vector2::new(0.0, 0.01); 3];
        // The formation stopped: no floor, the point stays where it is.
        assert_eq!(chase_speed(&still, t, 5.0, 0.0), 0.0);
        let mut g = SlotGuard::new();
        let d = [disc(0.0, 0.0, 0.9)];
        let first = g.guard([Vector2::new(0.0, -0.05); 3], &d, 5.0, t)[0];
        for _ in 0..50 {
            assert_eq!(g.guard(still, &d, chase_speed(&still, t, 5.0, 0.0), t)[0], first);
        }
        // Half of WAITING_PACE: half the floor; from it on the whole floor.
        assert!((chase_speed(&still, t, 5.0, 0.5 * crate::pacing::WAITING_PACE) - 0.5 * CHASE_FLOOR).abs() < 1e-12);
        assert_eq!(chase_speed(&still, t, 5.0, crate::pacing::WAITING_PACE), CHASE_FLOOR);
        assert_eq!(chase_speed(&still, t, 5.0, 1.0), CHASE_FLOOR);
        // A moving slot is still chased at twice its speed.
        let moving = [Vector2::new(0.0, 0.0), Vector2::new(0.01, 0.0), Vector2::new(0.02, 0.0)];
        assert!((chase_speed(&moving, t, 5.0, 0.0) - CHASE_GAIN).abs() < 1e-9);
    }

    #[test]
    fn a_slot_standing_at_a_centre_does_not_send_its_point_round() {
        // The slot stands just past the centre of a disc from the point's side (seed 2658,
        // field 190): the point goes round toward its projection at the chase speed only.
        let mut g = SlotGuard::new();
        let d = [disc(0.0, 0.0, 0.9)];
        let t = 0.01;
        let first = g.guard([Vector2::new(0.0, -0.05); 3], &d, 5.0, t)[0];
        assert!((first - Vector2::new(0.0, -0.9)).norm() < 1e-9);
        let slot = [Vector2::new(0.0, 0.01); 3];
        let mut last = first;
        for _ in 0..50 {
            let q = g.guard(slot, &d, chase_speed(&slot, t, 5.0, 1.0), t)[0];
            assert!((q - last).norm() <= CHASE_FLOOR * t + 1e-9, "{last:?} -> {q:?}");
            last = q;
        }
        // Half a second at the floor: half a metre along the circle, still on the near half.
        assert!(last.y < 0.0, "{last:?}");
    }

    #[test]
    fn overlapping_discs_end_outside_both() {
        let mut g = SlotGuard::new();
        let d = [disc(0.0, 0.0, 0.9), disc(1.5, 0.0, 0.9)];
        let q = g.guard([Vector2::new(0.75, 0.3); 3], &d, 2.5, 0.01);
        for di in &d {
            assert!((q[0] - di.centre).norm() >= di.radius - 1e-3, "{q:?}");
        }
    }
}
