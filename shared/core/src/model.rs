//! The unicycle model of eq. (1) and its Jacobians (Assumption 1).

use crate::angle::wrap;
use nalgebra::{Matrix3, Matrix3x2, Vector2, Vector3};

/// A robot pose s = [x, y, θ] (m, m, rad; θ in [-π, π)).
pub type Pose = Vector3<f64>;
/// A command u = [v, ω] (m/s, rad/s).
pub type Command = Vector2<f64>;

/// Eq. (1): one forward-Euler step of the unicycle, s_{k+1} = f(s_k, u_k), θ wrapped.
#[inline]
pub fn step(s: &Pose, u: &Command, t: f64) -> Pose {
    let (sin, cos) = s.z.sin_cos();
    Pose::new(s.x + t * u.x * cos, s.y + t * u.x * sin, wrap(s.z + t * u.y))
}

/// A_k = ∂f/∂s of eq. (1) at (s, u) (eqs. (5), (10)).
#[inline]
pub fn jacobian_state(s: &Pose, u: &Command, t: f64) -> Matrix3<f64> {
    let (sin, cos) = s.z.sin_cos();
    Matrix3::new(1.0, 0.0, -t * u.x * sin, 0.0, 1.0, t * u.x * cos, 0.0, 0.0, 1.0)
}

/// B_k = ∂f/∂u of eq. (1) at s (eq. (10)).
#[inline]
pub fn jacobian_input(s: &Pose, t: f64) -> Matrix3x2<f64> {
    let (sin, cos) = s.z.sin_cos();
    Matrix3x2::new(t * cos, 0.0, t * sin, 0.0, 0.0, t)
}

/// Pose error a − b with the heading difference wrapped (used wherever eq. (13) forms Δs).
#[inline]
pub fn pose_error(a: &Pose, b: &Pose) -> Vector3<f64> {
    Vector3::new(a.x - b.x, a.y - b.y, wrap(a.z - b.z))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn eq1_straight_and_turn() {
        // eq. (1)
        let s = Pose::new(2.0, 2.0, FRAC_PI_2);
        let n = step(&s, &Command::new(0.98, -1.0), 0.01);
        assert!((n.x - 2.0).abs() < 1e-15);
        assert!((n.y - 2.0098).abs() < 1e-15);
        assert!((n.z - (FRAC_PI_2 - 0.01)).abs() < 1e-15);
    }

    #[test]
    fn jacobians_match_finite_differences() {
        // Assumption 1: A_k, B_k are the Jacobians of eq. (1).
        let s = Pose::new(0.3, -1.2, 0.7);
        let u = Command::new(0.9, 0.4);
        let t = 0.01;
        let a = jacobian_state(&s, &u, t);
        let b = jacobian_input(&s, t);
        let h = 1e-6;
        for j in 0..3 {
            let mut sp = s;
            sp[j] += h;
            let mut sm = s;
            sm[j] -= h;
            let d = pose_error(&step(&sp, &u, t), &step(&sm, &u, t)) / (2.0 * h);
            for i in 0..3 {
                assert!((d[i] - a[(i, j)]).abs() < 1e-8, "A[{i},{j}]");
            }
        }
        for j in 0..2 {
            let mut up = u;
            up[j] += h;
            let mut um = u;
            um[j] -= h;
            let d = pose_error(&step(&s, &up, t), &step(&s, &um, t)) / (2.0 * h);
            for i in 0..3 {
                assert!((d[i] - b[(i, j)]).abs() < 1e-8, "B[{i},{j}]");
            }
        }
    }
}
