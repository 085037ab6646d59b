//! A follower's rule for a lost leader: when the leader's state stops coming while the
//! measurements go on, the follower stops safely on its own (and comes back when the leader
//! does).

/// Realtime: ticks of measurements without the leader's state after which the leader is lost.
pub const LEADER_LOST_TICKS: u64 = 5;
/// Lockstep: how long (ns) a measurement may wait for the leader's state of its tick (the plant
/// gives up on a silent robot after the same time).
pub const LEADER_LOST_WAIT_NS: i64 = 1_000_000_000;

/// Whether a follower's leader is lost.
#[derive(Debug, Clone, Copy, Default)]
pub struct LeaderWatch {
    /// The tick whose leader state is awaited, and since when (ns).
    waiting: Option<(u64, i64)>,
    lost: bool,
}

impl LeaderWatch {
    /// Whether the leader is lost now.
    pub fn is_lost(&self) -> bool {
        self.lost
    }

    /// The leader's state of the current tick came. Returns whether the leader had been lost
    /// (it is back now).
    pub fn heard(&mut self) -> bool {
        self.waiting = None;
        std::mem::take(&mut self.lost)
    }

    /// Tick `k`'s measurement is here at `now_ns` without the leader's state of `k`;
    /// `leader_tick` is the newest one heard (`None`: never heard, and in realtime a leader never
    /// heard is never lost: a restarted follower waits for it). Realtime, the leader is lost
    /// [`LEADER_LOST_TICKS`] ticks behind; lockstep, after [`LEADER_LOST_WAIT_NS`] of waiting
    /// on one tick. Returns true only at the moment it becomes lost.
    pub fn missing(&mut self, k: u64, leader_tick: Option<u64>, realtime: bool, now_ns: i64) -> bool {
        let since = match self.waiting {
            Some((t, at)) if t == k => at,
            _ => {
                self.waiting = Some((k, now_ns));
                now_ns
            }
        };
        let lost = if realtime {
            leader_tick.is_some_and(|l| k.saturating_sub(l) >= LEADER_LOST_TICKS)
        } else {
            now_ns - since >= LEADER_LOST_WAIT_NS
        };
        let news = lost && !self.lost;
        self.lost |= lost;
        news
    }
}

/// How a follower's observers start again before a tick's control.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Restart {
    /// They go on from the last tick.
    None,
    /// A restarted follower: both observers start from this tick's measurements.
    Resume,
    /// This many ticks were missed (the process was stopped, or far too slow).
    CatchUp {
        /// Ticks missed since the last one this follower did.
        missed: u64,
    },
}

/// What a follower does with a tick whose measurement is here; `L` is the leader's state of
/// that tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FollowerTick<L> {
    /// The leader's state of this tick is here: normal control, after `restart`. `back`: the
    /// leader had been lost and is back (its observer starts again from its state).
    Control {
        /// The leader's state of this tick.
        leader: L,
        /// The leader had been lost.
        back: bool,
        /// How the observers start again first.
        restart: Restart,
    },
    /// The leader is lost: a safe stop. `restart_own`: ticks were missed, this robot's observer
    /// starts again from this tick's measurement first.
    Brake {
        /// The leader became lost at this tick.
        lost_now: bool,
        /// Ticks were missed.
        restart_own: bool,
    },
    /// No leader state for this tick (yet), and no brake: look again later.
    Wait {
        /// The leader became lost at this tick.
        lost_now: bool,
    },
}

impl<L> FollowerTick<L> {
    /// Whether the leader became lost at this tick (to be said once).
    pub fn lost_now(&self) -> bool {
        match self {
            Self::Control { .. } => false,
            Self::Brake { lost_now, .. } | Self::Wait { lost_now } => *lost_now,
        }
    }
}

/// A follower's leader-loss logic: its [`LeaderWatch`], whether it is a restarted follower that
/// has not yet started its observers (`--resume`), and the decision for each tick.
#[derive(Debug, Clone, Copy)]
pub struct LeaderLoss {
    watch: LeaderWatch,
    realtime: bool,
    resume: bool,
}

impl LeaderLoss {
    /// A follower's, in realtime or lockstep; `resume`: joining a run already under way.
    pub fn new(realtime: bool, resume: bool) -> Self {
        Self { watch: LeaderWatch::default(), realtime, resume }
    }

    /// Whether the leader is lost now.
    pub fn is_lost(&self) -> bool {
        self.watch.is_lost()
    }

    /// Tick `k`'s measurement is here at `now_ns`, `missed` ticks after the last one this
    /// follower did; `leader` is the leader's state of `k` if it is here, `leader_tick` the
    /// newest tick of the leader heard.
    pub fn decide<L>(
        &mut self,
        k: u64,
        leader: Option<L>,
        leader_tick: Option<u64>,
        now_ns: i64,
        missed: u64,
    ) -> FollowerTick<L> {
        if let Some(leader) = leader {
            // The leader's state of this tick is here: normal control.
            let back = self.watch.heard();
            // A restarted follower, or one that missed ticks (stopped, or far too slow): its
            // observers start again from this tick's measurements.
            let restart = if std::mem::take(&mut self.resume) {
                Restart::Resume
            } else if missed > 0 {
                Restart::CatchUp { missed }
            } else {
                Restart::None
            };
            return FollowerTick::Control { leader, back, restart };
        }
        // No leader state for this tick (yet): is the leader lost?
        let lost_now = self.watch.missing(k, leader_tick, self.realtime, now_ns);
        if self.watch.is_lost() && !self.resume {
            FollowerTick::Brake { lost_now, restart_own: missed > 0 }
        } else {
            FollowerTick::Wait { lost_now }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn realtime_a_leader_five_ticks_behind_is_lost_until_it_is_heard() {
        let mut w = LeaderWatch::default();
        assert!(!w.missing(100, None, true, 0), "never heard: waited for, not lost");
        assert!(!w.missing(104, Some(100), true, 0) && !w.is_lost());
        assert!(w.missing(105, Some(100), true, 0) && w.is_lost());
        assert!(!w.missing(106, Some(100), true, 0), "said once");
        assert!(w.heard() && !w.is_lost());
        assert!(!w.heard(), "back only once");
    }

    #[test]
    fn lockstep_a_tick_waited_on_for_a_second_loses_the_leader() {
        let mut w = LeaderWatch::default();
        assert!(!w.missing(7, Some(6), false, 5));
        assert!(!w.missing(7, Some(6), false, 5 + LEADER_LOST_WAIT_NS - 1));
        assert!(w.missing(7, Some(6), false, 5 + LEADER_LOST_WAIT_NS));
        // A new tick starts its own wait, but the leader stays lost until it is heard.
        assert!(!w.missing(8, Some(6), false, 10 * LEADER_LOST_WAIT_NS) && w.is_lost());
        assert!(w.heard());
    }

    #[test]
    fn a_follower_controls_with_its_leader_brakes_without_it_and_resumes_once() {
        use FollowerTick::{Brake, Control, Wait};
        let mut f = LeaderLoss::new(true, false);
        assert_eq!(
            f.decide(10, Some('l'), Some(10), 0, 0),
            Control { leader: 'l', back: false, restart: Restart::None }
        );
        assert_eq!(f.decide(11, None::<char>, Some(10), 0, 0), Wait { lost_now: false });
        assert_eq!(f.decide(15, None::<char>, Some(10), 0, 3), Brake { lost_now: true, restart_own: true });
        assert_eq!(f.decide(16, None::<char>, Some(10), 0, 0), Brake { lost_now: false, restart_own: false });
        let back = f.decide(18, Some('l'), Some(18), 0, 1);
        assert_eq!(back, Control { leader: 'l', back: true, restart: Restart::CatchUp { missed: 1 } });

        // A restarted follower waits for the leader, even a lost one, and resumes once.
        let mut r = LeaderLoss::new(false, true);
        assert_eq!(r.decide(3, None::<char>, None, 0, 0), Wait { lost_now: false });
        assert!(r.decide(3, None::<char>, None, LEADER_LOST_WAIT_NS, 0).lost_now() && r.is_lost());
        assert_eq!(
            r.decide(4, Some('l'), Some(4), 0, 0),
            Control { leader: 'l', back: true, restart: Restart::Resume }
        );
        assert_eq!(
            r.decide(6, Some('l'), Some(6), 0, 1),
            Control { leader: 'l', back: false, restart: Restart::CatchUp { missed: 1 } }
        );
    }
}
