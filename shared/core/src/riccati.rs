//! The infinite-horizon LQR gain of eqs. (12)-(15).
//!
//! The paper writes the gain as eq. (14), K = N⁻¹Bᵀ(π⁻¹ + BN⁻¹Bᵀ)⁻¹A, with π the solution of
//! eq. (15), π = H + Aᵀ(π⁻¹ + BN⁻¹Bᵀ)⁻¹A. Eq. (15) is the discrete algebraic Riccati equation
//! (the paper calls it "differential"), and eq. (14) is the usual K = (N + BᵀπB)⁻¹BᵀπA by the
//! push-through identity. Three solvers live here and are tested to agree:
//! - [`solve_paper_form`]: the fixed-point iteration of eq. (15) as printed, gain by eq. (14);
//! - [`solve_sda`]: the structure-preserving doubling algorithm (Chu, Fan and Lin, 2005), a
//!   standard quadratically convergent DARE solver;
//! - [`solve_newton`]: Newton–Kleinman/Hewer iterations from a stabilising gain, e.g. the
//!   previous tick's (the warm start SPEC §3 suggests).
//!
//! [`LqrSolver`], what the controllers call every tick, uses SDA from scratch: measured here it
//! takes 1.04 µs against 1.79 µs for the warm-started Newton iteration (`cargo bench --bench
//! control`), and its answer depends only on this tick's (A, B), so a restarted process computes
//! exactly the gains the one it replaces would have.

use nalgebra::{Cholesky, Matrix2, Matrix2x3, Matrix3, Matrix3x2, SMatrix, SVector};
use thiserror::Error;

/// Why a Riccati solve failed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RiccatiError {
    /// The iteration did not settle: (A, B) is not stabilisable here (e.g. v = 0, where a
    /// unicycle cannot move sideways), or the weights are not positive.
    #[error("the Riccati equation (eq. 15) did not converge after {iterations} iterations")]
    NoConvergence {
        /// Iterations spent.
        iterations: usize,
    },
    /// A matrix that must be invertible was singular.
    #[error("singular matrix in the Riccati solve: {what}")]
    Singular {
        /// Which one.
        what: &'static str,
    },
}

/// A solved LQR problem: π of eq. (15) and K of eq. (14).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lqr {
    /// π, the stabilising solution of eq. (15).
    pub pi: Matrix3<f64>,
    /// K, the gain of eq. (14): Δu' = −K Δs (eq. (13)).
    pub k: Matrix2x3<f64>,
}

/// Eq. (14) as printed: K = N⁻¹Bᵀ(π⁻¹ + BN⁻¹Bᵀ)⁻¹A.
pub fn gain_eq14(
    a: &Matrix3<f64>,
    b: &Matrix3x2<f64>,
    n: &Matrix2<f64>,
    pi: &Matrix3<f64>,
) -> Result<Matrix2x3<f64>, RiccatiError> {
    let n_inv = n.try_inverse().ok_or(RiccatiError::Singular { what: "N" })?;
    let pi_inv = pi.try_inverse().ok_or(RiccatiError::Singular { what: "π" })?;
    let inner = (pi_inv + b * n_inv * b.transpose())
        .try_inverse()
        .ok_or(RiccatiError::Singular { what: "π⁻¹ + BN⁻¹Bᵀ" })?;
    Ok(n_inv * b.transpose() * inner * a)
}

/// The standard form of the same gain: K = (N + BᵀπB)⁻¹BᵀπA.
pub fn gain_standard(
    a: &Matrix3<f64>,
    b: &Matrix3x2<f64>,
    n: &Matrix2<f64>,
    pi: &Matrix3<f64>,
) -> Result<Matrix2x3<f64>, RiccatiError> {
    let bt_pi = b.transpose() * pi;
    let m = (n + bt_pi * b).try_inverse().ok_or(RiccatiError::Singular { what: "N + BᵀπB" })?;
    Ok(m * bt_pi * a)
}

/// Eq. (15) iterated as printed, π ← H + Aᵀ(π⁻¹ + BN⁻¹Bᵀ)⁻¹A from π = H, until the relative
/// change is below `tol`; then K by eq. (14). Slow (linear convergence), kept as the reference.
pub fn solve_paper_form(
    a: &Matrix3<f64>,
    b: &Matrix3x2<f64>,
    h: &Matrix3<f64>,
    n: &Matrix2<f64>,
    tol: f64,
    max_iterations: usize,
) -> Result<Lqr, RiccatiError> {
    let n_inv = n.try_inverse().ok_or(RiccatiError::Singular { what: "N" })?;
    let g = b * n_inv * b.transpose();
    let mut pi = *h;
    for _ in 0..max_iterations {
        let pi_inv = pi.try_inverse().ok_or(RiccatiError::Singular { what: "π" })?;
        let inner = (pi_inv + g).try_inverse().ok_or(RiccatiError::Singular { what: "π⁻¹ + BN⁻¹Bᵀ" })?;
        let next = h + a.transpose() * inner * a;
        let next = (next + next.transpose()) * 0.5;
        let change = (next - pi).amax();
        pi = next;
        if !pi.iter().all(|x| x.is_finite()) {
            break;
        }
        if change <= tol * pi.amax().max(1.0) {
            let k = gain_eq14(a, b, n, &pi)?;
            return Ok(Lqr { pi, k });
        }
    }
    Err(RiccatiError::NoConvergence { iterations: max_iterations })
}

/// The structure-preserving doubling algorithm for X = AᵀX(I + GX)⁻¹A + H with G = BN⁻¹Bᵀ
/// (the same equation as eq. (15)); K by the standard form.
pub fn solve_sda(
    a: &Matrix3<f64>,
    b: &Matrix3x2<f64>,
    h: &Matrix3<f64>,
    n: &Matrix2<f64>,
) -> Result<Lqr, RiccatiError> {
    const MAX: usize = 64;
    let n_inv = n.try_inverse().ok_or(RiccatiError::Singular { what: "N" })?;
    let mut ak = *a;
    let mut gk = b * n_inv * b.transpose();
    let mut hk = *h;
    let id = Matrix3::identity();
    for _ in 0..MAX {
        let w_inv = (id + gk * hk).try_inverse().ok_or(RiccatiError::Singular { what: "I + GH" })?;
        let aw = ak * w_inv;
        let a_next = aw * ak;
        let g_next = gk + aw * gk * ak.transpose();
        let h_next = hk + ak.transpose() * hk * w_inv * ak;
        let h_next = (h_next + h_next.transpose()) * 0.5;
        let g_next = (g_next + g_next.transpose()) * 0.5;
        let change = (h_next - hk).amax();
        ak = a_next;
        gk = g_next;
        hk = h_next;
        if !hk.iter().all(|x| x.is_finite()) {
            break;
        }
        if change <= 1e-14 * hk.amax().max(1.0) {
            let k = gain_standard(a, b, n, &hk)?;
            if !closed_loop_stable(a, b, &k) {
                break;
            }
            return Ok(Lqr { pi: hk, k });
        }
    }
    Err(RiccatiError::NoConvergence { iterations: MAX })
}

/// Whether the closed loop A − BK is Schur stable: ‖(A − BK)^4096‖ < 1 by repeated squaring
/// (the spectral radius is at most ‖M^n‖^{1/n}; for ρ ≤ 0.995, ρ^4096 < 1e-8).
pub fn closed_loop_stable(a: &Matrix3<f64>, b: &Matrix3x2<f64>, k: &Matrix2x3<f64>) -> bool {
    let mut m = a - b * k;
    for _ in 0..12 {
        m = m * m;
        let norm = m.amax();
        if !norm.is_finite() {
            return false;
        }
        if norm < 1e-12 {
            return true;
        }
    }
    m.norm() < 1.0
}

/// Solves the Stein (discrete Lyapunov) equation X = FᵀXF + Q for symmetric X.
fn solve_stein(f: &Matrix3<f64>, q: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    // vec(FᵀXF) = (Fᵀ ⊗ Fᵀ) vec(X), column-major vec.
    let ft = f.transpose();
    let mut m = SMatrix::<f64, 9, 9>::identity();
    // Direct construction: row index r = c + 3d (entry (c, d)), column s = a + 3b (entry (a, b)).
    for d in 0..3 {
        for c in 0..3 {
            for b in 0..3 {
                for a in 0..3 {
                    m[(c + 3 * d, a + 3 * b)] -= ft[(c, a)] * f[(b, d)];
                }
            }
        }
    }
    let rhs = SVector::<f64, 9>::from_column_slice(q.as_slice());
    let x = m.lu().solve(&rhs)?;
    let x = Matrix3::from_column_slice(x.as_slice());
    Some((x + x.transpose()) * 0.5)
}

/// Newton–Hewer iterations for eq. (15) from the stabilising gain `k0`: π from the Stein
/// equation π = (A − BK)ᵀπ(A − BK) + H + KᵀNK, then K ← (N + BᵀπB)⁻¹BᵀπA, until π settles.
/// `None` if `k0` is not stabilising or it does not settle in 12 iterations.
pub fn solve_newton(
    a: &Matrix3<f64>,
    b: &Matrix3x2<f64>,
    h: &Matrix3<f64>,
    n: &Matrix2<f64>,
    k0: Matrix2x3<f64>,
) -> Option<Lqr> {
    let mut k = k0;
    let mut prev_pi: Option<Matrix3<f64>> = None;
    for _ in 0..12 {
        let acl = a - b * k;
        let q = h + k.transpose() * n * k;
        let pi = solve_stein(&acl, &q)?;
        // A stabilising K gives a positive definite π.
        Cholesky::new(pi)?;
        k = gain_standard(a, b, n, &pi).ok()?;
        if let Some(pp) = prev_pi {
            if (pi - pp).amax() <= 1e-13 * pi.amax().max(1.0) {
                return closed_loop_stable(a, b, &k).then_some(Lqr { pi, k });
            }
        }
        prev_pi = Some(pi);
    }
    None
}

/// The per-tick LQR solver of the controllers (SPEC §3: re-solved every tick): eqs. (14)-(15)
/// by [`solve_sda`] for this tick's (A, B). Keeps the last solution for callers that fall back
/// to it when a solve fails.
#[derive(Debug, Clone, PartialEq)]
pub struct LqrSolver {
    h: Matrix3<f64>,
    n: Matrix2<f64>,
    last: Option<Lqr>,
}

impl LqrSolver {
    /// A solver for the weights H (eq. (12), positive semi-definite) and N (positive definite).
    pub fn new(h: Matrix3<f64>, n: Matrix2<f64>) -> Self {
        Self { h, n, last: None }
    }

    /// The weights H and N.
    pub fn weights(&self) -> (Matrix3<f64>, Matrix2<f64>) {
        (self.h, self.n)
    }

    /// The last successful solution.
    pub fn last(&self) -> Option<&Lqr> {
        self.last.as_ref()
    }

    /// Solves eqs. (14)-(15) for (A, B).
    pub fn solve(&mut self, a: &Matrix3<f64>, b: &Matrix3x2<f64>) -> Result<Lqr, RiccatiError> {
        let sol = solve_sda(a, b, &self.h, &self.n)?;
        self.last = Some(sol);
        Ok(sol)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Command, Pose, jacobian_input, jacobian_state};
    use nalgebra::{Complex, Matrix3, SymmetricEigen};
    use proptest::prelude::*;

    fn weights() -> (Matrix3<f64>, Matrix2<f64>) {
        (Matrix3::identity() * 10.0, Matrix2::identity() * 10.0)
    }

    fn straight() -> (Matrix3<f64>, Matrix3x2<f64>) {
        let s = Pose::new(0.0, 0.0, 0.0);
        let u = Command::new(0.98, 0.0);
        (jacobian_state(&s, &u, 0.01), jacobian_input(&s, 0.01))
    }

    fn spectral_radius(m: &Matrix3<f64>) -> f64 {
        m.complex_eigenvalues().iter().map(|c: &Complex<f64>| c.norm()).fold(0.0, f64::max)
    }

    #[test]
    fn spec_check_value_k() {
        // eq. (14)/(15), SPEC §3 check value.
        let (a, b) = straight();
        let (h, n) = weights();
        let expected = Matrix2x3::new(0.995012, 0.0, 0.0, 0.0, 0.991435, 1.715465);
        let sda = solve_sda(&a, &b, &h, &n).unwrap();
        let paper = solve_paper_form(&a, &b, &h, &n, 1e-15, 200_000).unwrap();
        assert!((sda.k - expected).amax() < 5e-7, "SDA K = {}", sda.k);
        assert!((paper.k - expected).amax() < 5e-7, "paper-form K = {}", paper.k);
        assert!((sda.k - paper.k).amax() < 1e-9);
        assert!((sda.pi - paper.pi).amax() < 1e-7 * sda.pi.amax());
        // eq. (14) and the standard form agree for the same π.
        let k14 = gain_eq14(&a, &b, &n, &sda.pi).unwrap();
        assert!((k14 - sda.k).amax() < 1e-12);
    }

    #[test]
    fn spec_check_value_eigenvalues() {
        // eq. (16): closed loop A − BK; SPEC §3: 0.990050 and 0.991423 ± 0.004857j.
        let (a, b) = straight();
        let (h, n) = weights();
        let k = solve_sda(&a, &b, &h, &n).unwrap().k;
        let mut eig: Vec<Complex<f64>> = (a - b * k).complex_eigenvalues().iter().copied().collect();
        eig.sort_by(|x, y| x.im.total_cmp(&y.im));
        let expected =
            [Complex::new(0.991423, -0.004857), Complex::new(0.990050, 0.0), Complex::new(0.991423, 0.004857)];
        for (e, x) in eig.iter().zip(expected) {
            assert!((e - x).norm() < 2e-6, "eigenvalues {eig:?}");
        }
    }

    #[test]
    fn warm_newton_matches_cold_sda_along_a_curve() {
        let (h, n) = weights();
        let mut warm: Option<Matrix2x3<f64>> = None;
        for i in 0..200 {
            let th = -3.0 + 0.03 * f64::from(i);
            let s = Pose::new(0.0, 0.0, th);
            let u = Command::new(0.6 + 0.002 * f64::from(i), (0.05 * f64::from(i)).sin());
            let a = jacobian_state(&s, &u, 0.01);
            let b = jacobian_input(&s, 0.01);
            let cold = solve_sda(&a, &b, &h, &n).unwrap();
            let newton = solve_newton(&a, &b, &h, &n, warm.unwrap_or(cold.k)).unwrap();
            assert!((newton.k - cold.k).amax() < 1e-10, "tick {i}");
            assert!((newton.pi - cold.pi).amax() < 1e-8 * cold.pi.amax(), "tick {i}");
            warm = Some(newton.k);
        }
    }

    #[test]
    fn standing_still_is_not_stabilisable() {
        let s = Pose::new(0.0, 0.0, 0.3);
        let u = Command::new(0.0, 0.0);
        let (h, n) = weights();
        let a = jacobian_state(&s, &u, 0.01);
        let b = jacobian_input(&s, 0.01);
        assert!(solve_sda(&a, &b, &h, &n).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn solution_spd_and_closed_loop_stable(
            v in 0.2f64..2.0, w in -2.0f64..2.0, th in -3.1f64..3.1,
            hd in 0.5f64..50.0, nd in 0.5f64..50.0,
        ) {
            let s = Pose::new(0.0, 0.0, th);
            let u = Command::new(v, w);
            let a = jacobian_state(&s, &u, 0.01);
            let b = jacobian_input(&s, 0.01);
            let h = Matrix3::identity() * hd;
            let n = Matrix2::identity() * nd;
            let sol = solve_sda(&a, &b, &h, &n).unwrap();
            prop_assert!((sol.pi - sol.pi.transpose()).amax() == 0.0);
            let eig = SymmetricEigen::new(sol.pi).eigenvalues;
            prop_assert!(eig.min() > 0.0, "π eigenvalues {}", eig);
            prop_assert!(spectral_radius(&(a - b * sol.k)) < 1.0);
            // The residual of eq. (15) is round-off.
            let g = b * n.try_inverse().unwrap() * b.transpose();
            let res = h + a.transpose() * (sol.pi.try_inverse().unwrap() + g).try_inverse().unwrap() * a - sol.pi;
            prop_assert!(res.amax() < 1e-9 * sol.pi.amax());
        }
    }
}
