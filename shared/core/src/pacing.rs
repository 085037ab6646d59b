//! Formation feedback (`filter` mode): the leader's reference waits for followers that fall
//! behind their slots.
//!
//! The paper's leader runs its reference on wall time whatever its followers do. When the
//! safety layer holds a follower back behind an obstacle, its slot (fixed to the leader) moves
//! on, and the follower is left metres behind. Formation feedback in the sense of Egerstedt and
//! Hu ("Formation constrained multi-agent control", IEEE Trans. Robotics and Automation 17(6),
//! 2001) and Ren and Beard ("Formation feedback control for multiple spacecraft via virtual
//! structures", IEE Proc. Control Theory Appl. 151(3), 2004) closes that loop: the reference
//! moves along its path with a progress rate σ ∈ [σ_min, 1] that falls as the largest
//! formation error grows. With progress κ (in ticks; κ = k as long as σ = 1),
//!
//! κ_{k+1} = κ_k + σ_k,   s_r(κ_{k+1}) = f(s_r(κ_k), σ_k · u_r(κ_k T))  (eq. (1)),
//!
//! so the reference keeps the path of the paper's profile (v and ω scaled together keep the
//! curvature) and slows down along it. σ follows its target
//!
//! σ* = 1                                    for e ≤ e₀,
//! σ* = 1 − (1 − σ_min) · smoothstep((e − e₀)/(e₁ − e₀))   for e₀ < e < e₁,
//! σ* = σ_min                                for e ≥ e₁,
//!
//! with e the largest distance of a follower (not lost) from its slot, at a rate bounded so the
//! reference's acceleration |v_r| · |Δσ| / T stays within `[limits] a_max`. The dead zone e₀ is
//! above the noise and the normal tracking error, so a formed formation never slows: with no
//! obstacle and followers on their slots, σ = 1 exactly and the run is the paper's. σ_min > 0:
//! a follower that is stuck does not stop the mission.
//!
//! The formation stops for a follower about to be left behind: with h the largest distance of
//! a follower (not lost) from the point it tracks (its slot moved out of the obstacles' discs,
//! the `x_d, y_d` of its CSV rows, one tick old), σ* is multiplied by
//! 1 − smoothstep((h − h₀)/(h₁ − h₀)), so the reference stands still from h₁ on. e (from the
//! slots as IOAA lays them out) and h differ where a slot is moved out of a disc: slowing down
//! for e and stopping only for h leaves a formation whose slot lies in an obstacle moving.

use crate::model::Pose;
use crate::reference::{Slot, slot_point};
use nalgebra::Vector2;

/// The pacing law's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PacingParams {
    /// e₀: formation errors up to this do not slow the reference (m).
    pub dead_zone: f64,
    /// e₁: from this error on the reference moves at `min_rate` (m).
    pub full: f64,
    /// σ_min: 0.15 by default. At 0.3 a follower held 3 m behind its slot by obstacles and
    /// the other followers still saw its slot move away at 0.3-0.7 m/s (an outer slot of a
    /// wedge in a turn moves faster than the leader), and 27 of 15200 fields (19 sweep seeds of
    /// 200 fields, two-follower and wedge, with and without noise) had a follower beyond 3 m,
    /// worst 5.75 m. At 0.15: 16, worst 4.19 m, lower on each of three groups of seeds (13
    /// seeds 15 → 9, three more 5 → 3, three run only after it was chosen 7 → 4). The cost is
    /// time: a formation that waits longer is still among its obstacles later, and fields
    /// not back at the end of a 40 s run went from 3 to 9 (at most 2 of 200). At 0.1 the
    /// worst field's RMS rose past 1 m and 9 wedge fields with noise were not back.
    pub min_rate: f64,
    /// Bound on the reference's acceleration from a change of σ (m/s²).
    pub a_max: f64,
    /// h₀: a follower this far from the point it tracks starts to stop the reference (m).
    pub stop_from: f64,
    /// h₁: from this distance of a follower from the point it tracks on, the reference stands
    /// still (m). At σ_min a follower held 3 m behind its slot by obstacles and the other
    /// followers still saw its slot move away, and 11 of 17600 fields (22 sweep seeds of 200
    /// fields, two-follower and wedge, with and without noise) had a follower beyond 3 m. With
    /// the stop from 2.4 to 2.8 m: 4 (13 seeds 7 → 3, the other nine 4 → 1; five seeds run
    /// only after the choice 6 → 4), fields not back at the end unchanged (12 and 4).
    /// Stopping for the slots' error e instead (from 2.5 to 2.9 m) left 41 of 10400 fields not
    /// back: e counts a slot moved out of an obstacle's disc as error, and the formation stood
    /// still while the slot lay in the obstacle. From 2.1 to 2.5 m: the worst field's RMS
    /// 1.01 m. Since lowered to 2.2-2.6 m: a follower held at the stop still moves away from
    /// the point it tracks by what backing out of a corner takes it
    /// ([`crate::safety::BACK_TIME`] at 0.5 m/s: 0.25 m), and at 2.8 m that crossed 3 m (sweep
    /// seed 36363 with noise, field 183: f2 backed out from 2.85 to 3.05 m, then 3.28 m). On 89
    /// sweep seeds (the 49 used to choose the filter's rules and 40 only run to check them; 356
    /// sweeps) fields beyond 2.8 m went from 33 to 13 and beyond 3 m from 3 to 1, the RMS mean
    /// unchanged (0.0489 → 0.0490 m), fields not back at the end 83 → 90. Two formations then
    /// stood still for the rest of the run, the leader waiting in the one way its follower had
    /// (RMS 1.43 and 1.44 m), which the leader's making way
    /// ([`crate::controllers::LeaderController`]) ends.
    pub stop_at: f64,
}

impl Default for PacingParams {
    fn default() -> Self {
        Self { dead_zone: 0.5, full: 3.0, min_rate: 0.15, a_max: 2.0, stop_from: 2.2, stop_at: 2.6 }
    }
}

/// σ* for the largest formation error `e`.
pub fn target_rate(p: &PacingParams, e: f64) -> f64 {
    if e <= p.dead_zone {
        return 1.0;
    }
    if e >= p.full {
        return p.min_rate;
    }
    let smooth = crate::tracking::smoothstep((e - p.dead_zone) / (p.full - p.dead_zone));
    1.0 - (1.0 - p.min_rate) * smooth
}

/// The pace σ below which what a follower tracks stands still with the formation
/// ([`moving_share`]).
///
/// The pacing stops the formation for a follower held back behind an obstacle, but two things
/// still moved that follower's tracked point away from it while the reference stood:
/// - the formation frame ([`crate::controllers`]' `FRAME_SWING`): the leader, stopped at its
///   reference, still turned on the spot toward the reference's heading at the 0.5 rad/s its
///   hold lets it, and the frame swung the slot with it, 1.3-2.2 m in 5 of the 7 fields with a
///   follower beyond 3 m on 38 sweep seeds (200 fields each, two-follower and wedge, with and
///   without noise);
/// - the chase floor ([`crate::safe_slot::CHASE_FLOOR`]): a tracked point apart from its
///   standing slot went on round a disc toward it, away from the follower (wedge sweep seed
///   31337 field 95, 1.2 m in 1.1 s, 3.13 m off).
///
/// Both are scaled by [`moving_share`]. With the frame's swing scaled, fields beyond 3 m went
/// from 7 to 2 and sweeps missing some target of issue 12 from 9 to 3 of 152 on those 38
/// seeds, fields not back at the end from 26 to 34 (README, "The frame stands still while the
/// formation does"); 0.15 (σ_min) gave 3 beyond 3 m and 6 sweeps missing a target, 0.6 gave 3
/// and 5 and 43 not back. With the chase floor scaled too (the same 0.3, not tuned again), on
/// 44 seeds fields beyond 3 m went from 4 to 0 of 35200 and sweeps missing a target from 5 to
/// 3 of 176 (README, "Nothing a follower tracks moves while the formation waits for it").
pub const WAITING_PACE: f64 = 0.3;

/// The share, min(1, σ / [`WAITING_PACE`]), of its own motion that what a follower tracks
/// keeps at the leader's pace σ (`pace`): all of it from [`WAITING_PACE`] on, none once the
/// formation stands still.
pub fn moving_share(pace: f64) -> f64 {
    (pace / WAITING_PACE).clamp(0.0, 1.0)
}

/// How much of σ* is left for a follower `h` from the point it tracks: 1 up to h₀, 0 from h₁
/// on, smooth in between.
pub fn stop_factor(p: &PacingParams, h: f64) -> f64 {
    1.0 - crate::tracking::smoothstep((h - p.stop_from) / (p.stop_at - p.stop_from))
}

/// The follower (not marked `lost`) at `positions[i]` farthest from the i-th of the points it
/// tracks, `tracked` (the last of equally far ones; a NaN distance counts as none): its
/// position, that point and the distance. `None` with no tracked points.
pub fn most_held(
    tracked: impl IntoIterator<Item = Vector2<f64>>,
    positions: &[Vector2<f64>],
    lost: &[bool],
) -> Option<(Vector2<f64>, Vector2<f64>, f64)> {
    tracked
        .into_iter()
        .zip(positions)
        .enumerate()
        .filter(|(i, _)| !lost.get(*i).copied().unwrap_or(false))
        .map(|(_, (d, p))| (*p, d, (p - d).norm()))
        .filter(|h| !h.2.is_nan())
        .max_by(|a, b| a.2.total_cmp(&b.2))
}

/// The largest distance of a follower (not marked `lost`) from the point it tracks
/// ([`most_held`]); 0 with no tracked points.
pub fn held_error(tracked: impl IntoIterator<Item = Vector2<f64>>, positions: &[Vector2<f64>], lost: &[bool]) -> f64 {
    most_held(tracked, positions, lost).map_or(0.0, |h| h.2)
}

/// The largest distance of a follower from its slot, over the followers not marked `lost`:
/// follower i at `positions[i]`, its slot `slots[i]` about the leader pose `leader`.
pub fn formation_error(
    leader: &Pose,
    slots: impl IntoIterator<Item = Slot>,
    positions: &[Vector2<f64>],
    lost: &[bool],
) -> f64 {
    held_error(slots.into_iter().map(|s| slot_point(leader, &s)), positions, lost)
}

/// The largest progress rate at which the reference and every slot stay feasible: σ_f =
/// min(1, v_cap / max |v_i|, ω_cap / max |ω_i|) over the leader's profile input and each slot's
/// reference input `(v_i, ω_i)` at the full rate (σ = 1).
///
/// A slot l metres from the leader moves at |v_l − ω_l·y, ω_l·x| (x, y its place in the
/// leader's frame): on the part-1 path (|ω_l| up to 1 rad/s) the rear row of an 8-follower wedge
/// (l = 6.2 m) needs 6.9 m/s, beyond any `v_max` = 5 m/s follower, which then never reaches its
/// slot, obstacles or not. Time scaling (Dahl and Nielsen, "Torque-limited path following by
/// on-line trajectory time scaling", IEEE Trans. Robotics and Automation 6(5), 1990) keeps
/// the path and slows the reference along it: v and ω of the leader and of every rigid slot
/// scale with σ together, so σ_f makes every slot's speed at most v_cap and its turn rate at
/// most ω_cap, leaving the follower `v_max − v_cap` to catch up with. A formation whose slots
/// are all feasible at full rate (the paper's: 2.4 m/s at most) has σ_f = 1 and is unchanged.
pub fn feasible_rate(inputs: impl IntoIterator<Item = (f64, f64)>, v_cap: f64, omega_cap: f64) -> f64 {
    let need = inputs.into_iter().map(|(v, w)| (v.abs() / v_cap).max(w.abs() / omega_cap)).fold(1.0, f64::max);
    1.0 / need
}

/// The progress rate σ, moved toward its target each tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pacing {
    params: PacingParams,
    rate: f64,
    engaged: bool,
}

impl Pacing {
    /// At full rate.
    pub fn new(params: PacingParams) -> Self {
        Self { params, rate: 1.0, engaged: false }
    }

    /// σ in force.
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// Moves σ toward σ*(e) · [`stop_factor`]`(h)` by at most a_max·T/|v_r| (|v_r| the
    /// profile's speed, at least 0.1 m/s), and returns it. Pacing engages only once the
    /// formation has formed (e ≤ e₀ at some tick): the start-up transient from the initial
    /// poses is the paper's. (Catching up the lost time afterwards, σ up to 1.5 while formed,
    /// was tried: more fields not re-formed at the end, 18 against 14 of 200.)
    ///
    /// `cap` is the largest rate at which every slot is feasible ([`feasible_rate`]): σ never
    /// exceeds it (it falls to it at once, and rises from it within the acceleration bound),
    /// engaged or not. With `cap` ≥ 1 this is the formation feedback alone.
    pub fn update(&mut self, e: f64, h: f64, speed: f64, period: f64, cap: f64) -> f64 {
        let step = self.params.a_max * period / speed.abs().max(0.1);
        let target = if self.engaged {
            target_rate(&self.params, e) * stop_factor(&self.params, h)
        } else {
            self.engaged = e <= self.params.dead_zone;
            1.0
        };
        self.rate += (target.min(cap) - self.rate).clamp(-step, step);
        self.rate = self.rate.min(cap);
        self.rate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_rate_inside_the_dead_zone_and_floor_beyond() {
        let p = PacingParams::default();
        assert_eq!(target_rate(&p, 0.0), 1.0);
        assert_eq!(target_rate(&p, p.dead_zone), 1.0);
        assert_eq!(target_rate(&p, p.full), p.min_rate);
        assert_eq!(target_rate(&p, 10.0), p.min_rate);
        // Monotone and continuous in between.
        let mut last = 1.0;
        for i in 1..=100 {
            let e = p.dead_zone + (p.full - p.dead_zone) * f64::from(i) / 100.0;
            let r = target_rate(&p, e);
            assert!(r <= last && last - r < 0.03, "σ*({e}) = {r} after {last}");
            last = r;
        }
    }

    #[test]
    fn rate_changes_within_the_acceleration_bound() {
        let mut pace = Pacing::new(PacingParams::default());
        let (v, t) = (1.0, 0.01);
        // Not engaged before the formation has formed.
        assert_eq!(pace.update(5.0, 0.0, v, t, 1.0), 1.0);
        pace.update(0.0, 0.0, v, t, 1.0);
        let mut last = pace.rate();
        for _ in 0..200 {
            let r = pace.update(5.0, 0.0, v, t, 1.0);
            assert!((last - r) * v / t <= 2.0 + 1e-9);
            last = r;
        }
        assert!((pace.rate() - PacingParams::default().min_rate).abs() < 1e-12);
        for _ in 0..200 {
            pace.update(0.0, 0.0, v, t, 1.0);
        }
        assert_eq!(pace.rate(), 1.0);
    }

    #[test]
    fn a_follower_far_from_its_tracked_point_stops_the_reference() {
        let p = PacingParams::default();
        assert_eq!(stop_factor(&p, 0.0), 1.0);
        assert_eq!(stop_factor(&p, p.stop_from), 1.0);
        assert_eq!(stop_factor(&p, p.stop_at), 0.0);
        assert_eq!(stop_factor(&p, 10.0), 0.0);
        let mid = stop_factor(&p, 0.5 * (p.stop_from + p.stop_at));
        assert!((mid - 0.5).abs() < 1e-12, "{mid}");
        let (v, t) = (1.0, 0.01);
        let mut pace = Pacing::new(p);
        pace.update(0.0, 0.0, v, t, 1.0);
        // e = 2 m slows the reference to σ*(2) > σ_min; h = 2.8 m stops it, within the
        // acceleration bound.
        let mut last = pace.rate();
        for _ in 0..200 {
            let r = pace.update(2.0, p.stop_at, v, t, 1.0);
            assert!(r <= last && (last - r) * v / t <= p.a_max + 1e-9);
            last = r;
        }
        assert_eq!(pace.rate(), 0.0);
        // Back within h₀: σ*(e) again.
        for _ in 0..200 {
            pace.update(2.0, p.stop_from, v, t, 1.0);
        }
        assert!((pace.rate() - target_rate(&p, 2.0)).abs() < 1e-12);
        // Before the formation has formed nothing stops it.
        let mut fresh = Pacing::new(p);
        assert_eq!(fresh.update(5.0, 5.0, v, t, 1.0), 1.0);
    }

    #[test]
    fn the_held_error_is_the_worst_follower_not_lost_from_its_tracked_point() {
        let tracked = [Vector2::new(0.0, 0.0), Vector2::new(5.0, 0.0)];
        let pos = [Vector2::new(0.0, 1.0), Vector2::new(5.0, 3.0)];
        assert!((held_error(tracked, &pos, &[false, false]) - 3.0).abs() < 1e-12);
        assert!((held_error(tracked, &pos, &[false, true]) - 1.0).abs() < 1e-12);
        assert_eq!(held_error(std::iter::empty(), &pos, &[false, false]), 0.0);
        // Which follower: its position, its tracked point, the distance.
        assert_eq!(most_held(tracked, &pos, &[false, false]), Some((pos[1], tracked[1], 3.0)));
        assert_eq!(most_held(tracked, &pos, &[false, true]), Some((pos[0], tracked[0], 1.0)));
    }

    #[test]
    fn the_feasible_rate_keeps_every_slot_within_the_caps() {
        assert_eq!(feasible_rate([(0.98, 1.0), (2.4, 1.0)], 4.0, 8.0), 1.0);
        // A rear slot at 6.9 m/s against a 4 m/s cap: σ = 4 / 6.9, so its speed is 4.
        let s = feasible_rate([(0.98, 1.0), (6.9, 1.2)], 4.0, 8.0);
        assert!((s - 4.0 / 6.9).abs() < 1e-12 && (6.9 * s - 4.0).abs() < 1e-12);
        // The turn rate binds too, in either sign.
        assert!((feasible_rate([(1.0, -16.0)], 4.0, 8.0) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn the_cap_binds_at_once_and_is_left_within_the_acceleration_bound() {
        let (v, t) = (1.0, 0.01);
        let mut pace = Pacing::new(PacingParams::default());
        // Not engaged (the formation has not formed): the cap still binds.
        assert_eq!(pace.update(5.0, 0.0, v, t, 0.6), 0.6);
        assert_eq!(pace.update(5.0, 0.0, v, t, 0.4), 0.4);
        let mut last = pace.rate();
        for _ in 0..100 {
            let r = pace.update(5.0, 0.0, v, t, 1.0);
            assert!(r >= last && (r - last) * v / t <= 2.0 + 1e-9);
            last = r;
        }
        assert_eq!(pace.rate(), 1.0);
    }

    #[test]
    fn error_is_the_worst_follower_not_lost() {
        let leader = Pose::new(0.0, 0.0, 0.0);
        let slots = [Slot { l: 1.0, phi: std::f64::consts::PI }, Slot { l: 1.0, phi: std::f64::consts::FRAC_PI_2 }];
        // f1 on its slot (−1, 0); f2 2 m from its slot (0, 1).
        let pos = [Vector2::new(-1.0, 0.0), Vector2::new(0.0, 3.0)];
        assert!((formation_error(&leader, slots, &pos, &[false, false]) - 2.0).abs() < 1e-12);
        assert!(formation_error(&leader, slots, &pos, &[false, true]) < 1e-12);
    }
}
