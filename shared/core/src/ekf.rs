//! The EKF-style observer of eqs. (3)-(7), with h(s) = s (C = I, SPEC §2).

use crate::angle::wrap;
use crate::model::{Command, Pose, jacobian_state, step};
use nalgebra::Matrix3;

/// Noise model of the observer: process noise Q, measurement noise R, initial covariance P0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverNoise {
    /// Q, added in the time update.
    pub q: Matrix3<f64>,
    /// R of the measurement (x, y, θ).
    pub r: Matrix3<f64>,
    /// P0, the covariance of the initial estimate.
    pub p0: Matrix3<f64>,
}

impl Default for ObserverNoise {
    /// SPEC §2 defaults: Q = 1e-6·I, R = diag(0.02², 0.02², 0.01²), P0 = diag(0.1², 0.1², 0.05²).
    fn default() -> Self {
        Self {
            q: Matrix3::identity() * 1e-6,
            r: Matrix3::from_diagonal(&nalgebra::Vector3::new(0.02f64.powi(2), 0.02f64.powi(2), 0.01f64.powi(2))),
            p0: Matrix3::from_diagonal(&nalgebra::Vector3::new(0.1f64.powi(2), 0.1f64.powi(2), 0.05f64.powi(2))),
        }
    }
}

/// An extended Kalman filter of one robot's pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Ekf {
    /// The current estimate ŝ (ŝ_{k|k} after [`Ekf::update`], ŝ_{k+1|k} after [`Ekf::predict`]).
    pub s: Pose,
    /// Its covariance P, kept symmetric.
    pub p: Matrix3<f64>,
    noise: ObserverNoise,
}

impl Ekf {
    /// Starts from the initial estimate ŝ_{0|0} with covariance P0.
    pub fn new(s0: Pose, noise: ObserverNoise) -> Self {
        Self { s: s0, p: noise.p0, noise }
    }

    /// Starts over from `s0` with covariance P0 (a restarted observer).
    pub fn restart(&mut self, s0: Pose) {
        self.s = s0;
        self.p = self.noise.p0;
    }

    /// Time update, eqs. (3) and (5): ŝ_{k+1|k} = f(ŝ_{k|k}, u_k), P ← Â P Âᵀ + Q with
    /// Â_k = ∂f/∂s at (ŝ_{k|k}, u_k).
    pub fn predict(&mut self, u: &Command, t: f64) {
        let a = jacobian_state(&self.s, u, t);
        self.s = step(&self.s, u, t);
        self.p = a * self.p * a.transpose() + self.noise.q;
        self.symmetrize();
    }

    /// Measurement update, eqs. (4) and (6) with Ĉ = I:
    /// L = P Cᵀ (C P Cᵀ + R)⁻¹, ŝ ← ŝ + L (Q − ŝ) (heading innovation wrapped), P ← (I − L C) P.
    pub fn update(&mut self, z: &Pose) {
        let mut innovation = z - self.s;
        innovation.z = wrap(innovation.z);
        let s = self.p + self.noise.r;
        // S is symmetric positive definite (P is PSD, R is PD); fall back to no update if not.
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        let gain = self.p * s_inv;
        self.s += gain * innovation;
        self.s.z = wrap(self.s.z);
        self.p = (Matrix3::identity() - gain) * self.p;
        self.symmetrize();
    }

    /// The observer gain L_{k+1} the next update would use (eq. (4)).
    pub fn gain(&self) -> Matrix3<f64> {
        self.p * (self.p + self.noise.r).try_inverse().unwrap_or_else(Matrix3::zeros)
    }

    fn symmetrize(&mut self) {
        self.p = (self.p + self.p.transpose()) * 0.5;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::jacobian_state;
    use nalgebra::SymmetricEigen;
    use proptest::prelude::*;

    #[test]
    fn eq7_error_propagation_noise_free() {
        // eq. (7): e_{k+1|k+1} = (I − L_{k+1} Ĉ) Â_k e_{k|k} to first order.
        let noise = ObserverNoise::default();
        let truth = Pose::new(1.0, 2.2, 2.0);
        let mut ekf = Ekf::new(Pose::new(1.01, 2.19, 2.005), noise);
        let u = Command::new(0.9, 0.3);
        let e0 = truth - ekf.s;
        let a = jacobian_state(&ekf.s, &u, 0.01);
        let t1 = step(&truth, &u, 0.01);
        ekf.predict(&u, 0.01);
        let l = ekf.gain();
        ekf.update(&t1);
        let predicted = (Matrix3::identity() - l) * a * e0;
        let actual = t1 - ekf.s;
        assert!((predicted - actual).norm() < 1e-6, "{predicted} vs {actual}");
    }

    #[test]
    fn eq4_gain_is_p_over_p_plus_r() {
        // eq. (4) with C = I: L = P (P + R)^-1; on the diagonal 0.01 / (0.01 + 0.0004).
        let ekf = Ekf::new(Pose::zeros(), ObserverNoise::default());
        let l = ekf.gain();
        assert!((l[(0, 0)] - 0.01 / 0.0104).abs() < 1e-12);
        assert!((l[(2, 2)] - 0.0025 / 0.0026).abs() < 1e-12);
    }

    #[test]
    fn converges_to_truth_noise_free() {
        let noise = ObserverNoise::default();
        let mut truth = Pose::new(1.0, 2.2, 2.0944);
        let mut ekf = Ekf::new(Pose::new(1.09, 2.14, 2.0944), noise);
        let u = Command::new(0.98, -0.5);
        for _ in 0..200 {
            truth = step(&truth, &u, 0.01);
            ekf.predict(&u, 0.01);
            ekf.update(&truth);
        }
        assert!((truth - ekf.s).norm() < 1e-6);
    }

    proptest! {
        #[test]
        fn covariance_stays_symmetric_psd(
            v in -2.0f64..2.0, w in -3.0f64..3.0, th in -3.0f64..3.0,
            steps in 1usize..200, zoff in -0.5f64..0.5,
        ) {
            let mut ekf = Ekf::new(Pose::new(0.0, 0.0, th), ObserverNoise::default());
            let u = Command::new(v, w);
            for k in 0..steps {
                ekf.predict(&u, 0.01);
                if k % 3 != 2 {
                    let z = ekf.s + Pose::new(zoff, -zoff, zoff * 0.1);
                    ekf.update(&z);
                }
                prop_assert!((ekf.p - ekf.p.transpose()).norm() == 0.0);
                let eig = SymmetricEigen::new(ekf.p).eigenvalues;
                prop_assert!(eig.min() >= -1e-15, "eigenvalues {eig}");
            }
        }
    }
}
