//! Gain control (eqs. (8)-(16)) and corrective control (eqs. (17)-(24)).

use crate::angle::wrap;
use crate::model::{Command, Pose, jacobian_input, jacobian_state, pose_error, step};
use crate::reference::Reference;
use crate::riccati::{LqrSolver, RiccatiError};
use nalgebra::{DMatrix, DVector, Matrix2, Matrix2x3, Matrix3, Matrix3x2};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Gain control, eqs. (8), (13) and (25): the incremental sums telescope to
/// u_k = u_r,k − K_k (ŝ_k − s_r,k), K_k the LQR gain of eq. (14) for (A_k, B_k) linearised at
/// the reference (s_r,k, u_r,k) (SPEC §3). The heading error is wrapped.
pub fn gain_control(
    solver: &mut LqrSolver,
    estimate: &Pose,
    reference: &Reference,
    t: f64,
) -> Result<(Command, Matrix2x3<f64>), RiccatiError> {
    let a = jacobian_state(&reference.pose, &reference.input, t);
    let b = jacobian_input(&reference.pose, t);
    let k = solver.solve(&a, &b)?.k;
    let du = -(k * pose_error(estimate, &reference.pose));
    Ok((reference.input + du, k))
}

/// Which part of the state the changed trajectory constrains (P̄ of eq. (17)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Constraint {
    /// P̄(s) = θ, D̄ = [0 0 1] (SPEC §4; the paper's part 2).
    Heading,
    /// P̄(s) = (x, y), D̄ = [I₂ 0]: singular for a unicycle (it cannot step sideways).
    Position,
    /// P̄(s) = s, D̄ = I₃: singular for the same reason.
    Pose,
}

/// The weights W (state) and M (input) of eq. (17).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrectiveWeights {
    /// W, positive definite.
    pub w: Matrix3<f64>,
    /// M, positive definite.
    pub m: Matrix2<f64>,
}

/// Why corrective control could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CorrectiveError {
    /// D̄BΨBᵀD̄ᵀ, inverted in eq. (23), is singular.
    #[error(
        "the matrix D̄BΨBᵀD̄ᵀ inverted in eq. (23) is singular for the {0:?} constraint \
         (relative determinant {1:e}): a unicycle cannot satisfy it in one step (it cannot move \
         sideways); use the heading constraint"
    )]
    Singular(Constraint, f64),
}

/// The result of eqs. (21)-(23).
#[derive(Debug, Clone, PartialEq)]
pub struct Correction {
    /// Δu''_k of eq. (21).
    pub du: Command,
    /// λ of eq. (23), one entry per constrained component.
    pub lambda: Vec<f64>,
}

/// Eqs. (21)-(23) for a linear constraint D̄ s_{k+1} = p̄_{k+1} (D̄ has one row per constrained
/// component) with violation `violation` = p̄_{k+1} − P̄(s_{k+1}): Ψ = (BᵀWB + M)⁻¹,
/// λ = −(D̄BΨBᵀD̄ᵀ)⁻¹ violation, Δu'' = −ΨBᵀD̄ᵀλ. Dynamic sizes: it runs once per switch.
pub fn corrective_step(
    d: &DMatrix<f64>,
    violation: &DVector<f64>,
    b: &Matrix3x2<f64>,
    weights: &CorrectiveWeights,
    which: Constraint,
) -> Result<Correction, CorrectiveError> {
    let psi = (b.transpose() * weights.w * b + weights.m).try_inverse().ok_or(CorrectiveError::Singular(which, 0.0))?;
    let bd = DMatrix::from_column_slice(3, 2, b.as_slice());
    let psi = DMatrix::from_column_slice(2, 2, psi.as_slice());
    let db = d * &bd;
    let s = &db * &psi * db.transpose();
    // Rank test scaled to the matrix: a rank-deficient S has det ≈ round-off × scale^rows.
    let scale = s.amax();
    let rel_det = if scale > 0.0 { s.determinant() / scale.powi(s.nrows() as i32) } else { 0.0 };
    if rel_det.is_nan() || rel_det.abs() <= 1e-9 {
        return Err(CorrectiveError::Singular(which, rel_det));
    }
    let s_inv = s.try_inverse().ok_or(CorrectiveError::Singular(which, rel_det))?;
    let lambda = -(s_inv * violation);
    let du = -(psi * db.transpose() * &lambda);
    Ok(Correction { du: Command::new(du[0], du[1]), lambda: lambda.iter().copied().collect() })
}

impl Constraint {
    /// Corrective control at the tick where the trajectory constraint changes (SPEC §4):
    /// the nominal command `u_nominal` would give s_{k+1} = f(ŝ_k, u_nominal); the changed
    /// trajectory demands P̄(s_{k+1}) = p̄_{k+1} with p̄ from the new profile's input `u_new`,
    /// p̄_{k+1} = D̄ f(ŝ_k, u_new) (for the heading, θ_k + T ω̄(t_k)). B is B_k at ŝ_k.
    pub fn correct(
        self,
        estimate: &Pose,
        u_nominal: &Command,
        u_new: &Command,
        weights: &CorrectiveWeights,
        t: f64,
    ) -> Result<Correction, CorrectiveError> {
        let b = jacobian_input(estimate, t);
        let predicted = step(estimate, u_nominal, t);
        let demanded = step(estimate, u_new, t);
        match self {
            Constraint::Heading => {
                let d = DMatrix::from_row_slice(1, 3, &[0.0, 0.0, 1.0]);
                let v = DVector::from_vec(vec![wrap(demanded.z - predicted.z)]);
                corrective_step(&d, &v, &b, weights, self)
            }
            Constraint::Position => {
                let d = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
                let v = DVector::from_vec(vec![demanded.x - predicted.x, demanded.y - predicted.y]);
                corrective_step(&d, &v, &b, weights, self)
            }
            Constraint::Pose => {
                let d = DMatrix::identity(3, 3);
                let e = pose_error(&demanded, &predicted);
                corrective_step(&d, &DVector::from_column_slice(e.as_slice()), &b, weights, self)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Pose;
    use nalgebra::Vector3;

    fn weights() -> CorrectiveWeights {
        CorrectiveWeights { w: Matrix3::identity(), m: Matrix2::from_diagonal(&nalgebra::Vector2::new(100.0, 10.0)) }
    }

    #[test]
    fn spec_check_value_corrective_at_14s() {
        // eqs. (21)-(23), SPEC §4: Δu''(14 s) = [0, 0.545613], λ = −545.618 when the
        // profile switches from ω = −0.9 sin(1.1 t) to ω̄ = +0.9 sin(1.1 t) at t = 14 s.
        let t: f64 = 14.0;
        let s = Pose::new(3.0, 4.0, 0.7);
        let u_nom = Command::new(0.98, -0.9 * (1.1 * t).sin());
        let u_new = Command::new(0.98, 0.9 * (1.1 * t).sin());
        let c = Constraint::Heading.correct(&s, &u_nom, &u_new, &weights(), 0.01).unwrap();
        assert!(c.du.x.abs() < 1e-12);
        assert!((c.du.y - 0.545613).abs() < 5e-7, "{}", c.du);
        assert!((c.lambda[0] + 545.618).abs() < 5e-4, "{:?}", c.lambda);
        // eq. (24): the corrected state meets the constraint.
        let next = step(&s, &(u_nom + c.du), 0.01);
        assert!((next.z - step(&s, &u_new, 0.01).z).abs() < 1e-12);
    }

    #[test]
    fn position_constraint_is_singular() {
        // SPEC §4: a position-only constraint makes the matrix of eq. (23) singular.
        let s = Pose::new(0.0, 0.0, 0.4);
        let u = Command::new(1.0, 0.0);
        for c in [Constraint::Position, Constraint::Pose] {
            let err = c.correct(&s, &u, &Command::new(1.0, 0.5), &weights(), 0.01).unwrap_err();
            assert!(matches!(err, CorrectiveError::Singular(..)), "{err}");
        }
    }

    #[test]
    fn gain_control_on_reference_is_feedforward() {
        // eq. (13): Δs = 0 gives Δu' = 0, so u = u_r.
        let mut solver = LqrSolver::new(Matrix3::identity() * 10.0, Matrix2::identity() * 10.0);
        let r = Reference { pose: Pose::new(1.0, 2.0, 0.3), input: Command::new(0.98, -0.2) };
        let (u, _) = gain_control(&mut solver, &r.pose, &r, 0.01).unwrap();
        assert_eq!(u, r.input);
        // A lateral error to the left makes the robot turn right (ω decreases).
        let off = r.pose + Vector3::new(-0.3f64.sin() * 0.1, 0.3f64.cos() * 0.1, 0.0);
        let (u2, _) = gain_control(&mut solver, &off, &r, 0.01).unwrap();
        assert!(u2.y < r.input.y);
    }
}
