//! Formation slots and the feasible discrete follower reference (SPEC §1).

use crate::angle::wrap;
use crate::model::{Command, Pose, step};
use nalgebra::Vector2;

/// One follower's slot in the formation: distance l_i and view angle φ_i (Fig. 1), φ measured
/// counter-clockwise from the leader's heading.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Slot {
    /// l_i (m).
    pub l: f64,
    /// φ_i (rad).
    pub phi: f64,
}

/// The slot point p_d = p_l + l·[cos(θ_l + φ), sin(θ_l + φ)] of a leader pose (SPEC §1).
#[inline]
pub fn slot_point(leader: &Pose, slot: &Slot) -> Vector2<f64> {
    let (sin, cos) = (leader.z + slot.phi).sin_cos();
    Vector2::new(leader.x + slot.l * cos, leader.y + slot.l * sin)
}

/// A reference the tracking controller follows: pose s_r,k and input u_r,k, with
/// s_r,k+1 = f(s_r,k, u_r,k) (eq. (1)) up to round-off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// s_r,k.
    pub pose: Pose,
    /// u_r,k.
    pub input: Command,
}

/// The feasible discrete reference through three consecutive points p_k, p_k+1, p_k+2
/// (SPEC §1): θ_r,k = atan2(p_k+1 − p_k), v_r,k = |p_k+1 − p_k| / T,
/// ω_r,k = wrap(θ_r,k+1 − θ_r,k) / T. It satisfies eq. (1) exactly, so the deviation can go to
/// zero as Theorem 1 claims.
pub fn through_points(p0: Vector2<f64>, p1: Vector2<f64>, p2: Vector2<f64>, t: f64) -> Reference {
    let d1 = p1 - p0;
    let d2 = p2 - p1;
    let th0 = d1.y.atan2(d1.x);
    let th1 = d2.y.atan2(d2.x);
    Reference { pose: Pose::new(p0.x, p0.y, wrap(th0)), input: Command::new(d1.norm() / t, wrap(th1 - th0) / t) }
}

/// The follower reference of SPEC §1: from the (estimated) leader pose at k, its current input
/// u_l,k and its planned next input u_l,k+1, the slot points at k, k+1 and k+2, then
/// [`through_points`].
pub fn follower_reference(leader: &Pose, u_now: &Command, u_next: &Command, slot: &Slot, t: f64) -> Reference {
    let l1 = step(leader, u_now, t);
    let l2 = step(&l1, u_next, t);
    through_points(slot_point(leader, slot), slot_point(&l1, slot), slot_point(&l2, slot), t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn default_slots_are_behind_left_and_right() {
        let leader = Pose::new(2.0, 2.0, FRAC_PI_2);
        let p1 = slot_point(&leader, &Slot { l: 1.5, phi: 2.0 * PI / 3.0 });
        let p2 = slot_point(&leader, &Slot { l: 1.7, phi: 4.0 * PI / 3.0 });
        // Heading north: behind is south (y < 2), left is west (x < 2).
        assert!(p1.x < 2.0 && p1.y < 2.0);
        assert!(p2.x > 2.0 && p2.y < 2.0);
        assert!(((p1 - leader.xy()).norm() - 1.5).abs() < 1e-12);
    }

    #[test]
    fn reference_satisfies_eq1() {
        // SPEC §1: s_r,k+1 = f(s_r,k, u_r,k) for the slot trajectory of a turning leader.
        let t = 0.01;
        let slot = Slot { l: 1.7, phi: 4.0 * PI / 3.0 };
        let mut leader = Pose::new(2.0, 2.0, FRAC_PI_2);
        let u = |k: usize| Command::new(0.98, -(1.1 * k as f64 * t).sin());
        for k in 0..500 {
            let r0 = follower_reference(&leader, &u(k), &u(k + 1), &slot, t);
            let next_leader = step(&leader, &u(k), t);
            let r1 = follower_reference(&next_leader, &u(k + 1), &u(k + 2), &slot, t);
            let predicted = step(&r0.pose, &r0.input, t);
            assert!((predicted.xy() - r1.pose.xy()).norm() < 1e-12, "tick {k}");
            assert!(wrap(predicted.z - r1.pose.z).abs() < 1e-9, "tick {k}");
            leader = next_leader;
        }
    }
}
