//! Tracking from any error (`filter` mode): a Lyapunov tracking law for the unicycle, blended
//! with the paper's LQR gain control so that near the reference the paper's law is used
//! unchanged.
//!
//! # Why
//! The gain control of eqs. (11)-(16), u = u_r − K(ŝ − s_r), is linearised about the
//! reference: it stabilises locally. With a heading error near π a positive v drives the robot
//! away from its slot, and with metres of lateral error the ω term saturates and the robot
//! turns circles: after the safety layer has pushed a follower around an obstacle it may never
//! come back.
//!
//! # The law
//! Kanayama, Kimura, Miyazaki and Noguchi, "A stable tracking control method for an autonomous
//! mobile robot", IEEE ICRA 1990: with the error in the robot's frame
//! e_x = cos θ (x_r − x) + sin θ (y_r − y), e_y = −sin θ (x_r − x) + cos θ (y_r − y),
//! e_θ = θ_r − θ (wrapped),
//!
//! > v = v_r cos e_θ + k_x e_x,   ω = ω_r + k_y v_r e_y / (1 + e_x² + e_y²) + k_θ sin e_θ.
//!
//! Kanayama's ω has k_y v_r e_y (and his V = ½(e_x² + e_y²) + (1 − cos e_θ)/k_y); dividing
//! the lateral term by (1 + ρ²), ρ² = e_x² + e_y², bounds it (|·| ≤ k_y |v_r| / 2), so a robot
//! metres to the side of its slot does not spin in place. The matching Lyapunov function is
//! V = ½ ln(1 + ρ²) + (1 − cos e_θ)/k_y: with the unicycle's error dynamics
//! ė_x = ω e_y − v + v_r cos e_θ, ė_y = −ω e_x + v_r sin e_θ, ė_θ = ω_r − ω,
//!
//! > V̇ = e_x (v_r cos e_θ − v)/(1 + ρ²) − (k_θ / k_y) sin² e_θ ≤ 0.
//!
//! The cross term e_y v_r sin e_θ cancels exactly. Saturating v to |v| ≤ v_max keeps V̇ ≤ 0
//! whenever |v_r| < v_max, because sat(v_r cos e_θ + k_x e_x) − v_r cos e_θ keeps the sign of
//! e_x: a follower far behind catches up at up to v_max. By LaSalle's principle the errors go
//! to zero when v_r does not (persistent excitation, as in Kanayama's proof); e_θ = π with
//! e_x = e_y = 0 is an unstable equilibrium (V̇ < 0 around it), never an attractor. Tested
//! below from a heading error of 3 rad and 10 m behind.
//!
//! Linearised about zero error the law is v = v_r + k_x e_x, ω = ω_r + k_y v_r e_y + k_θ e_θ,
//! a linear state feedback like the LQR's; [`KanayamaGains::matching`] chooses the gains so that
//! the two are equal at the scenario's nominal speed.
//!
//! # The blend
//! With σ = 0 (position error ≤ `near` and heading error ≤ `near_heading`) the command is the
//! LQR's, bit for bit; with σ = 1 (twice those) it is Kanayama's; in between
//! u = (1 − σ) u_LQR + σ u_K with σ a C¹ smoothstep of the larger normalised error. Far from
//! the reference, and from a shorter distance when the reference stands still (where
//! Kanayama's law has no lateral correction), Kanayama's law blends into pursuit
//! ([`Blend::mix`]).

use crate::angle::wrap;
use crate::model::{Command, Pose};
use crate::reference::Reference;
use nalgebra::{Matrix2x3, Vector2};

/// Gains of the tracking law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KanayamaGains {
    /// k_x (1/s).
    pub kx: f64,
    /// k_y (1/m²).
    pub ky: f64,
    /// k_θ (1/s).
    pub ktheta: f64,
}

impl KanayamaGains {
    /// The gains whose linearisation equals the LQR gain `k` (the paper's u = u_r − K Δs, for
    /// a reference heading θ_r = 0 and speed `v`): k_x = K₁₁, k_y = K₂₂ / v, k_θ = K₂₃.
    /// Non-positive or non-finite entries (a degenerate gain) fall back to k_x = 1, k_y = 1,
    /// k_θ = 1.7, the values at the paper's v = 0.98.
    pub fn matching(k: &Matrix2x3<f64>, v: f64) -> Self {
        let ok = |x: f64, d: f64| if x.is_finite() && x > 1e-6 { x } else { d };
        let v = if v.abs() > 0.1 { v.abs() } else { 1.0 };
        Self { kx: ok(k[(0, 0)], 1.0), ky: ok(k[(1, 1)] / v, 1.0), ktheta: ok(k[(1, 2)], 1.7) }
    }
}

impl KanayamaGains {
    /// The same law `f` times faster: k_x and k_θ times f, k_y times f². Linearised about a
    /// straight reference at speed v, the heading-lateral loop ë_y + k_θ ė_y + k_y v² e_y = 0
    /// keeps its damping ratio and gets f times the natural frequency, and e_x decays at f·k_x.
    /// Any positive gains keep Kanayama et al.'s Lyapunov function decreasing.
    pub fn faster(self, f: f64) -> Self {
        Self { kx: self.kx * f, ky: self.ky * f * f, ktheta: self.ktheta * f }
    }
}

/// The tracking error (e_x, e_y, e_θ) in the robot's frame (Kanayama's).
#[inline]
pub fn robot_frame_error(s: &Pose, r: &Pose) -> (f64, f64, f64) {
    let (sin, cos) = s.z.sin_cos();
    let (dx, dy) = (r.x - s.x, r.y - s.y);
    (cos * dx + sin * dy, -sin * dx + cos * dy, wrap(r.z - s.z))
}

/// The tracking law of the module doc, unsaturated.
pub fn kanayama(s: &Pose, r: &Reference, g: &KanayamaGains) -> Command {
    let (ex, ey, et) = robot_frame_error(s, &r.pose);
    let (vr, wr) = (r.input.x, r.input.y);
    let rho2 = ex * ex + ey * ey;
    Command::new(vr * et.cos() + g.kx * ex, wr + g.ky * vr * ey / (1.0 + rho2) + g.ktheta * et.sin())
}

/// Pursuit of the reference point from far away: heading toward it (line of sight ψ,
/// α = ψ − θ wrapped), v = (v_r + k_x ρ) cos α, ω = ω_r + 2 k_θ α. Unlike the Kanayama law its
/// heading loop has no equilibrium at α = π: a robot whose slot is far behind it turns round
/// and drives forward rather than backing up (into what is behind it) toward it.
pub fn pursuit(s: &Pose, r: &Reference, g: &KanayamaGains) -> Command {
    let (dx, dy) = (r.pose.x - s.x, r.pose.y - s.y);
    let rho = dx.hypot(dy);
    let alpha = wrap(dy.atan2(dx) - s.z);
    Command::new((r.input.x.abs() + g.kx * rho) * alpha.cos(), r.input.y + 2.0 * g.ktheta * alpha)
}

/// Pursuit of a waypoint `w` on the way round obstacles to the reference, `remaining` (m) the
/// length of that way: heading toward `w` (α = ψ − θ wrapped), v = (v_r + k_x · remaining) cos α,
/// ω = 2 k_θ α. It is [`pursuit`] with the line of sight replaced by the first leg of the way
/// ([`crate::route`]), so the speed still grows with how far the robot has to go.
pub fn pursue_via(s: &Pose, w: Vector2<f64>, remaining: f64, v_r: f64, g: &KanayamaGains) -> Command {
    let (dx, dy) = (w.x - s.x, w.y - s.y);
    let alpha = wrap(dy.atan2(dx) - s.z);
    Command::new((v_r.abs() + g.kx * remaining) * alpha.cos(), 2.0 * g.ktheta * alpha)
}

/// The C¹ smoothstep 3x² − 2x³ of x clamped to [0, 1]: 0 up to 0, 1 from 1 on.
#[inline]
pub fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Where the blend switches from the LQR to the tracking law, and from it to pursuit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blend {
    /// Position error (m) up to which the LQR is used alone.
    pub near: f64,
    /// Heading error (rad) up to which the LQR is used alone.
    pub near_heading: f64,
    /// Distance (m) up to which the Kanayama law is used alone (pursuit alone from twice it).
    pub far: f64,
    /// Reference speed (m/s) below which the reference counts as still, and pursuit takes over
    /// from `still_from` on (see [`Blend::mix`]).
    pub still_speed: f64,
    /// Distance (m) from which a robot with a still reference pursues it (alone from twice it).
    pub still_from: f64,
}

/// The LQR alone within 0.05 m and 0.1 rad of the reference (0.05 m is where a follower counts
/// as back in formation), the faster tracking law from twice that. With the LQR up to 0.25 m
/// and 0.5 rad, a follower the safety layer had pushed 0.2-0.3 m off came back at the LQR's
/// own rate (k_x ≈ 1/s: 3-4 s to within 0.05 m), and that was most of a typical obstacle
/// field's formation RMS: the 200-field sweeps of seeds 39972 and 7 went from 0.111 and 0.114 m
/// mean to 0.083 and 0.091 m, the median re-forming time from 2.3-2.7 s to 0.8 s (0.1 m and
/// 0.2 rad gave 0.090 and 0.096 m). Fields never used to choose it: see the README's sweep
/// table.
///
/// Pursuit of a still reference (below 0.1 m/s) from 0.3 m (alone from 0.6 m): on forty sweep
/// seeds (200 fields each, two-follower and wedge, with and without noise: 160 sweeps), from
/// 0.1 m sweeps missing a target of issue 12 were 2 (one new), fields with a follower beyond
/// 2.8 m 10 and not back at the end 14; from 0.3 m 1, 2 and 11; without it 2, 1 and 12 (why
/// 0.1 m did worse in the tail was not looked into). On twenty seeds never used to choose it
/// (README: "A follower beside a still point") 1 sweep of 80 missed a target without it and
/// none with it.
impl Default for Blend {
    fn default() -> Self {
        Self { near: 0.05, near_heading: 0.1, far: 1.0, still_speed: 0.1, still_from: 0.3 }
    }
}

impl Blend {
    /// σ ∈ [0, 1]: 0 near the reference, 1 from twice the thresholds.
    pub fn weight(&self, s: &Pose, r: &Pose) -> f64 {
        let e = ((s.x - r.x).hypot(s.y - r.y) / self.near).max(wrap(s.z - r.z).abs() / self.near_heading);
        smoothstep(e - 1.0)
    }

    /// (1 − σ) u_lqr + σ u_far, and σ, where u_far is the Kanayama law blended into pursuit
    /// from `far` to `2 far`, and for a still reference (speed 0, fading out up to
    /// `still_speed`) from `still_from` to `2 still_from`; `u_lqr` unchanged when σ = 0.
    ///
    /// Why the still reference: Kanayama's lateral term is k_y v_r e_y, so with v_r = 0 the law
    /// is v = k_x e_x, ω = k_θ sin e_θ and a robot beside its reference, facing along it, is an
    /// equilibrium (e_x = e_θ = 0, any e_y): its convergence needs v_r ≠ 0 (the module doc).
    /// The formation stops for a follower held back (σ* = 0, [`crate::pacing`]), so the
    /// references of all stand still just when followers are off their points: sweep seed
    /// 345328, field 57, f2 stood 0.76 m to the side of the point it aimed at for 15 s
    /// (v = −0.01 m/s), its 2.9 rad heading the reference's, and f1, which the formation waited
    /// for, behind it. Pursuit of a still point has no such equilibrium: ρ̇ = −k_x ρ cos² α.
    pub fn mix(&self, s: &Pose, r: &Reference, u_lqr: Command, g: &KanayamaGains) -> (Command, f64) {
        let w = self.weight(s, &r.pose);
        if w == 0.0 {
            return (u_lqr, 0.0);
        }
        let rho = (s.x - r.pose.x).hypot(s.y - r.pose.y);
        let still = 1.0 - smoothstep(r.input.x.abs() / self.still_speed);
        let p = smoothstep(rho / self.far - 1.0).max(still * smoothstep(rho / self.still_from - 1.0));
        let u_far = if p == 0.0 {
            kanayama(s, r, g)
        } else if p == 1.0 {
            pursuit(s, r, g)
        } else {
            kanayama(s, r, g) * (1.0 - p) + pursuit(s, r, g) * p
        };
        (u_lqr * (1.0 - w) + u_far * w, w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::step;
    use crate::riccati::LqrSolver;

    fn gains() -> KanayamaGains {
        let mut solver = LqrSolver::new(nalgebra::Matrix3::identity() * 10.0, nalgebra::Matrix2::identity() * 10.0);
        let r = Pose::new(0.0, 0.0, 0.0);
        let u = Command::new(0.98, 0.0);
        let a = crate::model::jacobian_state(&r, &u, 0.01);
        let b = crate::model::jacobian_input(&r, 0.01);
        let k = solver.solve(&a, &b).unwrap_or_else(|e| panic!("{e}")).k;
        KanayamaGains::matching(&k, 0.98)
    }

    /// A reference moving like the paper's leader: v = 0.98, ω = −sin(1.1 t).
    fn reference_at(k: usize, start: &Pose, t: f64) -> (Vec<Reference>, Pose) {
        let mut p = *start;
        let mut out = Vec::with_capacity(k);
        for j in 0..k {
            let u = Command::new(0.98, -(1.1 * j as f64 * t).sin());
            out.push(Reference { pose: p, input: u });
            p = step(&p, &u, t);
        }
        (out, p)
    }

    fn sat(u: Command) -> Command {
        Command::new(u.x.clamp(-5.0, 5.0), u.y.clamp(-10.0, 10.0))
    }

    #[test]
    fn gains_match_the_lqr_at_the_paper_speed() {
        // SPEC §3: K = [[0.995012, 0, 0], [0, 0.991435, 1.715465]] at v = 0.98.
        let g = gains();
        assert!((g.kx - 0.995012).abs() < 1e-5, "{g:?}");
        assert!((g.ky - 0.991435 / 0.98).abs() < 1e-5, "{g:?}");
        assert!((g.ktheta - 1.715465).abs() < 1e-5, "{g:?}");
    }

    #[test]
    fn linearisation_equals_the_lqr_near_the_reference() {
        // Small errors: Kanayama's correction u − u_r equals −K Δs to first order.
        let g = gains();
        let r = Reference { pose: Pose::new(0.0, 0.0, 0.0), input: Command::new(0.98, 0.0) };
        let s = Pose::new(-1e-4, 2e-4, -1e-4);
        let u = kanayama(&s, &r, &g);
        let k = Matrix2x3::new(0.995012, 0.0, 0.0, 0.0, 0.991435, 1.715465);
        let lqr = r.input - k * (s - r.pose);
        assert!((u - lqr).norm() < 1e-7, "{u} vs {lqr}");
    }

    #[test]
    fn converges_from_heading_error_3_rad_and_10_m_behind() {
        // The robot faces almost backwards (3 rad off) 10 m behind its reference, and drives
        // with the tracking law alone, saturated to the limits.
        let g = gains();
        let t = 0.01;
        let start = Pose::new(0.0, 0.0, 0.0);
        let (refs, _) = reference_at(4000, &start, t);
        let mut s = Pose::new(-10.0, 0.0, 3.0);
        let mut worst_late = 0.0f64;
        for (j, r) in refs.iter().enumerate() {
            s = step(&s, &sat(kanayama(&s, r, &g)), t);
            if j >= 2000 {
                worst_late = worst_late.max((s.xy() - refs[(j + 1).min(refs.len() - 1)].pose.xy()).norm());
            }
        }
        let last = refs[refs.len() - 1].pose;
        assert!(worst_late < 0.05, "still {worst_late} m off after 20 s");
        assert!((s.xy() - last.xy()).norm() < 0.02);
        assert!(wrap(s.z - last.z).abs() < 0.02);
    }

    #[test]
    fn the_faster_law_keeps_the_damping_and_comes_back_sooner() {
        // From 0.6 m beside a straight reference (what the safety layer leaves a follower
        // with), time to within 0.05 m under the law alone, saturated.
        let t = 0.01;
        let back = |g: &KanayamaGains| {
            let mut r = Pose::new(0.0, 0.0, 0.0);
            let mut s = Pose::new(-0.3, 0.6, 0.0);
            let u_r = Command::new(0.98, 0.0);
            for j in 0..3000 {
                s = step(&s, &sat(kanayama(&s, &Reference { pose: r, input: u_r }, g)), t);
                r = step(&r, &u_r, t);
                if (s.xy() - r.xy()).norm() < 0.05 {
                    return j as f64 * t;
                }
            }
            f64::INFINITY
        };
        let g = gains();
        let f = g.faster(3.0);
        let zeta = |g: &KanayamaGains| g.ktheta / (2.0 * 0.98 * g.ky.sqrt());
        assert!((zeta(&g) - zeta(&f)).abs() < 1e-12);
        let (slow, fast) = (back(&g), back(&f));
        assert!(fast < 0.5 * slow, "{fast} s against {slow} s");
    }

    #[test]
    fn lyapunov_function_never_increases_from_large_errors() {
        // V = ½ ln(1 + ρ²) + (1 − cos e_θ)/k_y along the saturated closed loop, from errors of
        // metres and every heading: V̇ ≤ 0 holds in continuous time; a 1 ms step keeps the
        // discretisation error below the tolerance.
        for g in [gains(), gains().faster(3.0)] {
            lyapunov_decreases(&g);
        }
    }

    fn lyapunov_decreases(g: &KanayamaGains) {
        let t = 0.001;
        let v_of = |s: &Pose, r: &Pose| {
            let (ex, ey, et) = robot_frame_error(s, r);
            0.5 * (1.0 + ex * ex + ey * ey).ln() + (1.0 - et.cos()) / g.ky
        };
        for (i, (x, y, th)) in
            [(-10.0, 0.0, 3.0), (0.0, 6.0, -1.0), (5.0, -5.0, 2.0), (2.0, 2.0, -3.1)].iter().enumerate()
        {
            let mut r = Pose::new(0.0, 0.0, 0.5);
            let mut s = Pose::new(*x, *y, *th);
            let v0 = v_of(&s, &r);
            let mut v = v0;
            for j in 0..40_000 {
                let u_r = Command::new(0.98, 0.3 * (j as f64 * t).sin());
                let u = sat(kanayama(&s, &Reference { pose: r, input: u_r }, g));
                s = step(&s, &u, t);
                r = step(&r, &u_r, t);
                let v1 = v_of(&s, &r);
                assert!(v1 <= v + 1e-5, "case {i} step {j}: V rose from {v} to {v1}");
                v = v1;
            }
            assert!(v < 0.05 * v0, "case {i}: V = {v} after 40 s, from {v0}");
        }
    }

    #[test]
    fn the_follower_s_blend_converges_from_heading_error_3_rad_and_10_m_behind() {
        // What a follower runs in `filter` mode: the LQR of eqs. (11)-(16) near, the tracking
        // law and pursuit far, saturated to the limits.
        let g = gains();
        let b = Blend::default();
        let t = 0.01;
        let mut solver = LqrSolver::new(nalgebra::Matrix3::identity() * 10.0, nalgebra::Matrix2::identity() * 10.0);
        let (refs, _) = reference_at(3000, &Pose::new(0.0, 0.0, 0.0), t);
        let mut s = Pose::new(-10.0, 0.0, 3.0);
        let mut back_at = None;
        for (j, r) in refs.iter().enumerate() {
            let (u_lqr, _) = crate::control::gain_control(&mut solver, &s, r, t).unwrap_or_else(|e| panic!("{e}"));
            let (u, _) = b.mix(&s, r, u_lqr, &g);
            s = step(&s, &sat(u), t);
            let next = refs[(j + 1).min(refs.len() - 1)].pose;
            let d = (s.xy() - next.xy()).norm();
            if d >= 0.05 {
                back_at = None;
            } else if back_at.is_none() {
                back_at = Some(j);
            }
        }
        let back = back_at.unwrap_or_else(|| panic!("not back within 0.05 m in 30 s"));
        assert!(back < 1500, "back only after {} s", back as f64 * t);
    }

    #[test]
    fn blend_is_the_lqr_near_and_the_law_far() {
        let g = gains();
        let b = Blend::default();
        let r = Reference { pose: Pose::new(1.0, 2.0, 0.3), input: Command::new(0.98, 0.1) };
        let lqr = Command::new(1.234, -0.567);
        let (u, w) = b.mix(&Pose::new(1.02, 2.03, 0.35), &r, lqr, &g);
        assert_eq!((u, w), (lqr, 0.0));
        // 1.5 m off (between `far` and 2 `far`): Kanayama's law and pursuit, half each.
        let off = Pose::new(-0.5, 2.0, 0.3);
        let (u, w) = b.mix(&off, &r, lqr, &g);
        assert_eq!(w, 1.0);
        assert!((u - (kanayama(&off, &r, &g) + pursuit(&off, &r, &g)) * 0.5).norm() < 1e-12);
        // 4 m off: pursuit alone.
        let far = Pose::new(-3.0, 2.0, 0.3);
        let (u, w) = b.mix(&far, &r, lqr, &g);
        assert_eq!(w, 1.0);
        assert_eq!(u, pursuit(&far, &r, &g));
        let mid = Pose::new(1.0 - 1.5 * b.near, 2.0, 0.3);
        let (_, w) = b.mix(&mid, &r, lqr, &g);
        assert!((w - 0.5).abs() < 1e-12, "{w}");
        // A still reference 0.7 m off: pursuit alone, though within `far`.
        let still = Reference { pose: r.pose, input: Command::zeros() };
        let beside = Pose::new(1.0, 2.7, 0.3);
        let (u, w) = b.mix(&beside, &still, lqr, &g);
        assert_eq!(w, 1.0);
        assert_eq!(u, pursuit(&beside, &still, &g));
    }

    #[test]
    fn a_robot_beside_a_still_reference_reaches_it() {
        // A formation stopped for a follower held back (sweep seed 345328, field 57): f2 stood
        // 0.76 m beside the still point it aimed at, facing along the reference's heading,
        // an equilibrium of the tracking law when v_r = 0.
        let g = gains().faster(3.0);
        let b = Blend::default();
        let t = 0.01;
        let r = Reference { pose: Pose::new(0.0, 0.0, 2.9), input: Command::zeros() };
        let start = Pose::new(0.76 * 2.9f64.sin(), -0.76 * 2.9f64.cos(), 2.9);
        let run = |mix: &dyn Fn(&Pose) -> Command| {
            let mut s = start;
            for _ in 0..1000 {
                s = step(&s, &sat(mix(&s)), t);
            }
            (s.xy() - r.pose.xy()).norm()
        };
        let kanayama_alone = run(&|s| kanayama(s, &r, &g));
        assert!(kanayama_alone > 0.75, "the tracking law alone: {kanayama_alone} m");
        let blended = run(&|s| b.mix(s, &r, Command::zeros(), &g).0);
        // Pursuit brings it to within `still_from` (0.3 m), where the tracking law takes over.
        assert!(blended < 0.3, "the blend after 10 s: {blended} m");
    }
}
