//! The set-point filter for formation-shape changes (SPEC §5).

/// A critically damped second-order filter, ẍ = ω_n²(r − x) − 2ω_n ẋ, discretised exactly for
/// a set point r held over each step (zero-order hold), so it never overshoots a step change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetPointFilter {
    /// The filtered value x.
    pub value: f64,
    /// Its rate ẋ.
    pub rate: f64,
}

impl SetPointFilter {
    /// At rest at `value`.
    pub fn new(value: f64) -> Self {
        Self { value, rate: 0.0 }
    }

    /// Advances by `t` toward `target` with natural frequency `omega_n` (rad/s).
    pub fn step(&mut self, target: f64, omega_n: f64, t: f64) {
        let e0 = self.value - target;
        let d0 = self.rate;
        let c = d0 + omega_n * e0;
        let decay = (-omega_n * t).exp();
        let e = (e0 + c * t) * decay;
        let d = (d0 - omega_n * c * t) * decay;
        self.value = target + e;
        self.rate = d;
        if self.value == target && self.rate.abs() < 1e-300 {
            self.rate = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_response_is_critically_damped() {
        // x(t) = r (1 − (1 + ω t) e^{−ω t}) from rest at 0.
        let mut f = SetPointFilter::new(0.0);
        let (w, t) = (2.5, 0.01);
        let mut prev = 0.0;
        for k in 1..=400 {
            f.step(1.0, w, t);
            let tk = k as f64 * t;
            let exact = 1.0 - (1.0 + w * tk) * (-w * tk).exp();
            assert!((f.value - exact).abs() < 1e-12, "k = {k}");
            assert!(f.value >= prev && f.value <= 1.0, "monotone, no overshoot");
            prev = f.value;
        }
    }

    #[test]
    fn at_rest_on_target_stays_bit_exact() {
        let mut f = SetPointFilter::new(2.0943951023931953);
        for _ in 0..1000 {
            f.step(2.0943951023931953, 2.5, 0.01);
        }
        assert_eq!(f.value.to_bits(), 2.0943951023931953f64.to_bits());
        assert_eq!(f.rate, 0.0);
    }
}
