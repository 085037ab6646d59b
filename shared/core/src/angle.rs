//! Angle helpers: every heading in the system lives in [-π, π).

use std::f64::consts::{PI, TAU};

/// Wraps an angle to [-π, π).
///
/// Idempotent: an angle already in range is returned unchanged, bit for bit.
#[inline]
pub fn wrap(a: f64) -> f64 {
    if (-PI..PI).contains(&a) {
        return a;
    }
    if !a.is_finite() {
        return a;
    }
    let mut w = (a + PI).rem_euclid(TAU) - PI;
    if w >= PI {
        w -= TAU;
    }
    if w < -PI {
        w = -PI;
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn known_values() {
        assert_eq!(wrap(0.0), 0.0);
        assert_eq!(wrap(PI), -PI);
        assert_eq!(wrap(-PI), -PI);
        assert!((wrap(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap(-5.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn in_range_and_idempotent(a in -1.0e4f64..1.0e4) {
            let w = wrap(a);
            prop_assert!((-PI..PI).contains(&w), "wrap({a}) = {w}");
            prop_assert_eq!(wrap(w).to_bits(), w.to_bits());
            // Same direction as the input.
            prop_assert!((w.sin() - a.sin()).abs() < 1e-9 && (w.cos() - a.cos()).abs() < 1e-9);
        }
    }
}
