//! The plant: the true state of every robot, integrated by eq. (1), and their measurements.

use crate::angle::wrap;
use crate::model::{Command, Pose, step};
use crate::scenario::Scenario;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Whether the plant accepts a command: finite and within the scenario's v/ω limits (a
/// controller that sends anything else is rejected and its last good command held).
pub fn acceptable(u: &Command, limits: &crate::scenario::Limits) -> bool {
    let tol = 1.0 + 1e-9;
    u.x.is_finite() && u.y.is_finite() && u.x.abs() <= limits.v_max * tol && u.y.abs() <= limits.omega_max * tol
}

/// True states of all robots (index 0 the leader, then f1, f2, …).
#[derive(Debug, Clone)]
pub struct Plant {
    period: f64,
    states: Vec<Pose>,
    noise: Option<(ChaCha8Rng, [f64; 3])>,
}

impl Plant {
    /// The robots of `scenario` at their initial states, with its measurement noise.
    pub fn new(scenario: &Scenario) -> Self {
        let mut states = vec![scenario.leader_initial()];
        states.extend(scenario.followers.iter().map(|f| Pose::from(f.initial)));
        for s in &mut states {
            s.z = wrap(s.z);
        }
        let noise =
            scenario.noise.enabled.then(|| (ChaCha8Rng::seed_from_u64(scenario.noise.seed), scenario.noise.sigma));
        Self { period: scenario.period, states, noise }
    }

    /// The true states.
    pub fn states(&self) -> &[Pose] {
        &self.states
    }

    /// Replaces the true states (a restarted plant resuming from a log).
    pub fn set_states(&mut self, states: Vec<Pose>) {
        self.states = states;
    }

    /// The measurement of every robot this tick, Q_k = h(s_k) + noise (h(s) = s), drawn in robot
    /// order x, y, θ from the seeded generator, θ wrapped.
    pub fn measure(&mut self, out: &mut Vec<Pose>) {
        out.clear();
        for s in &self.states {
            let mut z = *s;
            if let Some((rng, sigma)) = &mut self.noise {
                let mut draw = |s: f64| s * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, rng);
                z.x += draw(sigma[0]);
                z.y += draw(sigma[1]);
                z.z = wrap(z.z + draw(sigma[2]));
            }
            out.push(z);
        }
    }

    /// Eq. (1) for every robot with its command.
    pub fn integrate(&mut self, commands: &[Command]) {
        for (s, u) in self.states.iter_mut().zip(commands) {
            *s = step(s, u, self.period);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Limits;

    #[test]
    fn rejects_non_finite_and_over_limit_commands() {
        let l = Limits::default();
        assert!(acceptable(&Command::new(0.98, -1.0), &l));
        assert!(acceptable(&Command::new(-l.v_max, l.omega_max), &l));
        assert!(!acceptable(&Command::new(f64::NAN, 0.0), &l));
        assert!(!acceptable(&Command::new(0.0, f64::INFINITY), &l));
        assert!(!acceptable(&Command::new(l.v_max * 1.01, 0.0), &l));
        assert!(!acceptable(&Command::new(0.0, -l.omega_max * 1.01), &l));
    }
}
