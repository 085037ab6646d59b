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

/// What the plant does, when tick k is due, with the newest command a robot has sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// The command of tick k, acceptable: applied.
    OnTime,
    /// Tick k's command, or a late one newer than any handled, but unacceptable: rejected, the applied one held.
    Rejected,
    /// Not tick k's command but one newer than any handled (a robot behind a slow link,
    /// or a slow controller): applied now, a tick or two late. A deadline miss, but the robot
    /// is talking: it does not count toward being lost.
    Late,
    /// Nothing newer than the commands handled: a deadline miss, the applied command held.
    Missing,
}

/// The plant's rule for one robot at tick k (realtime; in lockstep every live robot's command
/// is on time). `newest` is the newest command received (its tick, whether it is acceptable),
/// `handled` the tick of the newest one already applied or rejected (`None` before the first). A lost robot is
/// braked until it is on time again: a late command does not bring it back.
pub fn arrival(newest: Option<(u64, bool)>, k: u64, handled: Option<u64>, lost: bool) -> Arrival {
    match newest {
        Some((t, ok)) if t == k => {
            if ok {
                Arrival::OnTime
            } else {
                Arrival::Rejected
            }
        }
        Some((t, ok)) if t < k && !lost && handled.is_none_or(|a| t > a) => {
            if ok {
                Arrival::Late
            } else {
                Arrival::Rejected
            }
        }
        _ => Arrival::Missing,
    }
}

/// Realtime: ticks in a row with nothing new from a robot after which it is lost (30 ms at
/// 100 Hz).
pub const SILENT_TICKS: u32 = 3;
/// Realtime: ticks in a row without an on-time command after which a robot is lost even while
/// its late commands keep coming (100 ms at 100 Hz): a controller that cannot keep the period is
/// stopped, not driven on stale commands. An odd late tick (a slow link) costs nothing.
pub const BEHIND_TICKS: u32 = 10;

/// Realtime: whether a deadline miss at a tick is the plant's own doing: it published the tick's
/// measurement less than half a period before the deadline (it woke late, tens of milliseconds
/// on a loaded machine, and is catching up tick after tick), so no robot had the time to answer.
/// Such a miss still holds the robot's command and is recorded as missed, but does not count
/// toward the robot being lost: before, one late wake-up of the plant braked every robot at once.
pub fn excused(answer_window_ns: i64, period_ns: i64) -> bool {
    answer_window_ns < period_ns / 2
}

/// A robot's punctuality as the realtime plant counts it, tick by tick.
#[derive(Debug, Clone, Copy, Default)]
pub struct Punctuality {
    /// Ticks in a row with nothing new.
    silent: u32,
    /// Of those, the ticks not [`excused`]: the robot's own misses.
    missed: u32,
    /// Ticks in a row without an on-time command.
    behind: u32,
}

impl Punctuality {
    /// Counts one tick's [`Arrival`]; returns why the robot is lost, once it is (a rejected
    /// command leaves the counts alone: the last good command is held). An `excused` tick (see
    /// [`excused`]) counts no miss against the robot, but a robot silent for [`BEHIND_TICKS`]
    /// is lost all the same: a plant late by that much cannot tell a dead robot from one it
    /// gave no time, and a dead one must not be driven on its last command.
    pub fn count(&mut self, a: Arrival, excused: bool) -> Option<&'static str> {
        match a {
            Arrival::OnTime => *self = Self::default(),
            Arrival::Late => {
                self.silent = 0;
                self.missed = 0;
                self.behind += u32::from(!excused);
            }
            Arrival::Rejected => {}
            Arrival::Missing => {
                self.silent += 1;
                self.missed += u32::from(!excused);
                self.behind += u32::from(!excused);
            }
        }
        if self.missed >= SILENT_TICKS {
            Some("missed 3 deadlines")
        } else if self.silent >= BEHIND_TICKS {
            Some("silent for 10 ticks")
        } else if self.behind >= BEHIND_TICKS {
            Some("no command on time for 10 ticks")
        } else {
            None
        }
    }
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

    #[test]
    fn a_late_command_newer_than_the_applied_one_is_applied_late() {
        // On time, good or bad.
        assert_eq!(arrival(Some((7, true)), 7, Some(6), false), Arrival::OnTime);
        assert_eq!(arrival(Some((7, false)), 7, Some(6), false), Arrival::Rejected);
        // On time brings a lost robot back.
        assert_eq!(arrival(Some((7, true)), 7, Some(3), true), Arrival::OnTime);
        // Tick 6's command came after tick 6 was due: applied at 7 (and 8, if it is still the
        // newest at 8, it is held: nothing new).
        assert_eq!(arrival(Some((6, true)), 7, Some(5), false), Arrival::Late);
        assert_eq!(arrival(Some((6, true)), 8, Some(6), false), Arrival::Missing);
        assert_eq!(arrival(Some((6, false)), 7, Some(5), false), Arrival::Rejected);
        // A rejected command, once handled, is not rejected again: the robot then is silent.
        assert_eq!(arrival(Some((6, false)), 8, Some(6), false), Arrival::Missing);
        // The first command of a run, late.
        assert_eq!(arrival(Some((0, true)), 1, None, false), Arrival::Late);
        // Nothing at all, or nothing new.
        assert_eq!(arrival(None, 7, Some(5), false), Arrival::Missing);
        assert_eq!(arrival(Some((5, true)), 7, Some(5), false), Arrival::Missing);
        // A lost robot stays braked on late commands.
        assert_eq!(arrival(Some((6, true)), 7, Some(3), true), Arrival::Missing);
    }

    #[test]
    fn a_silent_robot_is_lost_after_3_ticks_a_chronically_late_one_after_10() {
        let mut p = Punctuality::default();
        assert_eq!(p.count(Arrival::Missing, false), None);
        assert_eq!(p.count(Arrival::Missing, false), None);
        assert_eq!(p.count(Arrival::Missing, false), Some("missed 3 deadlines"));
        // Late commands keep a robot talking, for a while.
        let mut p = Punctuality::default();
        for _ in 0..2 {
            assert_eq!(p.count(Arrival::Missing, false), None);
            assert_eq!(p.count(Arrival::Late, false), None);
        }
        assert_eq!(p.count(Arrival::OnTime, false), None);
        for _ in 0..BEHIND_TICKS - 1 {
            assert_eq!(p.count(Arrival::Late, false), None);
        }
        assert_eq!(p.count(Arrival::Late, false), Some("no command on time for 10 ticks"));
        // Rejections hold the last good command and count nothing.
        let mut p = Punctuality::default();
        for _ in 0..50 {
            assert_eq!(p.count(Arrival::Rejected, false), None);
        }
    }

    #[test]
    fn misses_while_the_plant_catches_up_count_nothing_against_a_robot() {
        let period = 10_000_000;
        // On time: the measurement went out a period before the deadline; a plant that woke
        // 30 ms late catches up with ticks whose measurement went out microseconds before it.
        assert!(!excused(period - 200_000, period));
        assert!(excused(40_000, period));
        assert!(excused(-20_000_000, period));
        // A plant that woke late, again and again, loses no one who answers ...
        let mut p = Punctuality::default();
        for _ in 0..20 {
            assert_eq!(p.count(Arrival::Missing, true), None);
            assert_eq!(p.count(Arrival::Late, true), None);
        }
        // ... but one silent for 10 ticks is lost however late the plant was.
        let mut p = Punctuality::default();
        for _ in 0..BEHIND_TICKS - 1 {
            assert_eq!(p.count(Arrival::Missing, true), None);
        }
        assert_eq!(p.count(Arrival::Missing, true), Some("silent for 10 ticks"));
        // ... and an excused tick does not clear what the robot missed on its own.
        let mut p = Punctuality::default();
        assert_eq!(p.count(Arrival::Missing, false), None);
        assert_eq!(p.count(Arrival::Missing, false), None);
        assert_eq!(p.count(Arrival::Missing, true), None);
        assert_eq!(p.count(Arrival::Missing, false), Some("missed 3 deadlines"));
    }
}
