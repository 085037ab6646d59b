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
//! Overlapping discs are handled by repeating the projections (alternating projections onto
//! the circles, at most 12 passes).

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
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SlotGuard {
    last: Option<Vector2<f64>>,
}

/// Projection passes over the discs (overlapping discs need several).
const PASSES: usize = 12;

/// The nearest point to `p` outside every disc, by alternating radial projections onto the
/// circles of the discs `p` is in (exact for one disc; a few passes for overlapping ones).
pub fn push_out(p: Vector2<f64>, discs: &[Disc]) -> Vector2<f64> {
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
    /// [`push_out`] of `p` by at most `step` (m), then pushed out itself.
    fn chase(from: Option<Vector2<f64>>, p: Vector2<f64>, discs: &[Disc], step: f64) -> Vector2<f64> {
        let target = push_out(p, discs);
        let Some(q) = from else { return target };
        let d = target - q;
        let n = d.norm();
        if n <= step {
            return target;
        }
        let next = push_out(q + d * (step / n), discs);
        if (next - q).norm() >= 0.5 * step {
            return next;
        }
        // Heading straight through a disc (the projection undoes the step): go round it
        // instead, along the tangent of the disc the point is on, on the side of the target
        // (the left one when the target is dead ahead).
        let Some(c) = discs.iter().min_by(|a, b| {
            ((q - a.centre).norm() - a.radius).abs().total_cmp(&((q - b.centre).norm() - b.radius).abs())
        }) else {
            return next;
        };
        let r = q - c.centre;
        let tangent = Vector2::new(-r.y, r.x) / r.norm().max(1e-9);
        let side = if tangent.dot(&d) < 0.0 { -1.0 } else { 1.0 };
        let round = push_out(q + tangent * (side * step), discs);
        // Caught in the corner where two discs overlap: neither way moves it, so it goes to
        // the slot's own pushed-out point at once (the one jump this allows).
        if (round - q).norm() >= 0.5 * step { round } else { target }
    }

    /// The tracked points for the slot points `p` of ticks k, k+1, k+2, and advances the
    /// memory by one tick. `speed` (m/s) bounds how fast the tracked point may move while it
    /// differs from the slot (it is then at most `speed` · T from where it was); `t` is T.
    pub fn guard(&mut self, p: [Vector2<f64>; 3], discs: &[Disc], speed: f64, t: f64) -> [Vector2<f64>; 3] {
        let step = speed * t;
        let q0 = Self::chase(self.last, p[0], discs, step);
        let q1 = Self::chase(Some(q0), p[1], discs, step);
        let q2 = Self::chase(Some(q1), p[2], discs, step);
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

    #[test]
    fn a_slot_crossing_the_centre_goes_round_without_jumping() {
        // The slot moves straight through the centre at 1 m/s: the tracked point stays on or
        // outside the circle and never moves more than speed·T (plus the slot's own motion).
        let mut g = SlotGuard::new();
        let d = [disc(0.0, 0.0, 0.9)];
        let t = 0.01;
        let mut last: Option<Vector2<f64>> = None;
        for k in 0..400 {
            let x = -2.0 + k as f64 * t;
            let p = |j: f64| Vector2::new(x + j * t, 1e-6);
            let q = g.guard([p(0.0), p(1.0), p(2.0)], &d, 2.5, t);
            for qi in q {
                assert!(qi.norm() >= 0.9 - 1e-9, "inside at k = {k}: {qi}");
            }
            if let Some(l) = last {
                assert!((q[0] - l).norm() <= 2.5 * t + 1e-9, "jump at k = {k}: {l} -> {}", q[0]);
            }
            last = Some(q[0]);
        }
        // Past the disc the tracked point is the slot again.
        assert!((last.unwrap_or_default() - Vector2::new(2.0 - t, 1e-6)).norm() < 1e-9);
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
