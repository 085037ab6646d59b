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
}
