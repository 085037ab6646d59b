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
}
