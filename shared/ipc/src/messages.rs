//! The payloads that cross process boundaries: `#[repr(C)]` [`ZeroCopySend`] structs with fixed
//! type names, defined here once so every process agrees on the layout. A process built with a
//! different layout of the same type name is refused when it opens the service.
//!
//! Arrays are sized for the largest system ([`MAX_ROBOTS`] robots, [`MAX_OBSTACLES`] obstacles);
//! `robots` says how many entries are in use. The records, the scans and the measurements are
//! the processes' form only: they cross as their fixed fields and the rows in use
//! ([`crate::payload`]), so their shared memory is sized by the run.

use formation_core::controllers::{FollowerOutput, LeaderMsg};
use formation_core::ioaa::{EventKind, IoaaEvent, IoaaMode, Part, SlotState};
use formation_core::model::{Command, Pose};
use formation_core::record::Row;
use formation_core::reference::Slot;
use formation_core::scenario::MAX_FOLLOWERS;
use formation_core::sensor::{MAX_OBSTACLES, ObstacleReading};
use iceoryx2::prelude::ZeroCopySend;

/// Leader plus followers.
pub const MAX_ROBOTS: usize = MAX_FOLLOWERS + 1;

/// Copying a payload that goes whole out of shared memory: only the rows in use. The arrays
/// are sized for [`MAX_ROBOTS`] (and [`MAX_OBSTACLES`]), so a whole copy of the leader state is
/// 6 kB whatever the run. Rows past the count in `into` keep what they held (nothing reads
/// them: every reader goes by the count, which a run never changes). The default copies the
/// whole value. (The payloads that cross as rows copy theirs in [`crate::payload`].)
pub trait CopyUsed: Copy {
    /// Copies the rows of `self` in use into `into`.
    fn copy_used(&self, into: &mut Self) {
        *into = *self;
    }
}

// Each copy names every field (no `..`), so a field added to a payload is a compile error here
// until it is copied.

impl CopyUsed for Truth {
    fn copy_used(&self, into: &mut Self) {
        let Truth { tick, robots, reserved, s } = self;
        let n = (*robots as usize).min(MAX_ROBOTS);
        (into.tick, into.robots, into.reserved) = (*tick, *robots, *reserved);
        into.s[..n].copy_from_slice(&s[..n]);
    }
}

impl CopyUsed for LeaderState {
    fn copy_used(&self, into: &mut Self) {
        let LeaderState {
            tick,
            followers,
            mode,
            gain_fallback,
            reserved,
            z,
            estimate,
            u,
            u_next,
            reference,
            pace,
            slots,
        } = self;
        let n = (*followers as usize).min(MAX_FOLLOWERS);
        (into.tick, into.followers, into.mode, into.gain_fallback, into.reserved) =
            (*tick, *followers, *mode, *gain_fallback, *reserved);
        (into.z, into.estimate, into.u, into.u_next, into.reference, into.pace) =
            (*z, *estimate, *u, *u_next, *reference, *pace);
        into.slots[..n].copy_from_slice(&slots[..n]);
    }
}

impl CopyUsed for LeaderEvents {}
impl CopyUsed for Progress {}

/// plant → robots: each robot's measurement Q_k (row 0 the leader, then f1, f2, …).
#[derive(Debug, Clone, Copy)]
pub struct Measurement {
    /// Tick k.
    pub tick: u64,
    /// Rows in use.
    pub robots: u32,
    /// Reserved.
    pub reserved: u32,
    /// Q_k per robot: [x, y, θ].
    pub z: [[f64; 3]; MAX_ROBOTS],
    /// 1 for each robot the plant counts as lost (its process died or stopped answering; the
    /// plant is braking it), so every robot learns of it with the next measurement.
    pub lost: [u8; MAX_ROBOTS],
    /// The command the plant actually applied from k−1 to k per robot (held or braked ones
    /// included), for the observers' time update.
    pub applied: [[f64; 2]; MAX_ROBOTS],
    /// The point each robot tracked with that command ([`CommandWire::desired`]), for the
    /// leader's pacing (`formation_core::pacing::stop_factor`).
    pub tracked: [[f64; 2]; MAX_ROBOTS],
}

/// plant → sensor: the true states s_k.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v1.Truth")]
pub struct Truth {
    /// Tick k.
    pub tick: u64,
    /// Rows in use.
    pub robots: u32,
    /// Reserved.
    pub reserved: u32,
    /// s_k per robot.
    pub s: [[f64; 3]; MAX_ROBOTS],
}

/// One obstacle-relative state s_ob.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v1.Reading")]
pub struct Reading {
    /// Obstacle index.
    pub id: u32,
    /// Reserved.
    pub reserved: u32,
    /// [x_ob, y_ob, θ_ob] in the robot's frame.
    pub rel: [f64; 3],
}

/// sensor → robots: every robot's obstacle scan within d_l.
#[derive(Debug, Clone, Copy)]
pub struct Scan {
    /// Tick k.
    pub tick: u64,
    /// Rows in use.
    pub robots: u32,
    /// Readings in use per robot.
    pub counts: [u32; MAX_ROBOTS],
    /// Readings per robot.
    pub readings: [[Reading; MAX_OBSTACLES]; MAX_ROBOTS],
}

/// A follower's slot as the leader commands it (filter state and target).
#[derive(Debug, Clone, Copy, ZeroCopySend, PartialEq)]
#[repr(C)]
#[type_name("formation.v1.SlotWire")]
pub struct SlotWire {
    /// Filtered l.
    pub l: f64,
    /// dl/dt.
    pub l_rate: f64,
    /// Filtered φ.
    pub phi: f64,
    /// dφ/dt.
    pub phi_rate: f64,
    /// Target l.
    pub target_l: f64,
    /// Target φ.
    pub target_phi: f64,
}

/// leader → followers: the leader state (SPEC §8).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v1.LeaderState")]
pub struct LeaderState {
    /// Tick k.
    pub tick: u64,
    /// Slots in use.
    pub followers: u32,
    /// IOAA decision flags ([`IoaaMode`]).
    pub mode: u8,
    /// 1 if the Riccati solve fell back to the last gain.
    pub gain_fallback: u8,
    /// Reserved.
    pub reserved: [u8; 2],
    /// The leader's measurement Q_k.
    pub z: [f64; 3],
    /// The leader's estimate.
    pub estimate: [f64; 3],
    /// u_l,k.
    pub u: [f64; 2],
    /// u_l,k+1 (planned).
    pub u_next: [f64; 2],
    /// The leader's reference point.
    pub reference: [f64; 2],
    /// σ, the pace of the leader's reference ([`LeaderMsg::pace`]).
    pub pace: f64,
    /// Each follower's slot.
    pub slots: [SlotWire; MAX_FOLLOWERS],
}

/// One IOAA event on the wire.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v1.EventWire")]
pub struct EventWire {
    /// Obstacle index.
    pub obstacle: u32,
    /// 0 detected, 1 passed.
    pub kind: u8,
    /// Part 1..=5.
    pub part: u8,
    /// Decision flags.
    pub decision: u8,
    /// 1 if `l_d` is set.
    pub has_l_d: u8,
    /// Latched y_ob.
    pub y: f64,
    /// l_d.
    pub l_d: f64,
}

/// leader → recorder: IOAA events and corrective control of one tick (sent only when any).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v1.LeaderEvents")]
pub struct LeaderEvents {
    /// Tick k.
    pub tick: u64,
    /// Events in use.
    pub events: u32,
    /// Entries of `lambda` in use; 0 if no corrective control at this tick.
    pub lambdas: u32,
    /// The events.
    pub event: [EventWire; MAX_OBSTACLES],
    /// Δu''.
    pub du: [f64; 2],
    /// λ.
    pub lambda: [f64; 3],
}

/// The user header of every command sample: when the robot sent it (CLOCK_MONOTONIC ns on the
/// plant's host; a bridge stamps the commands it republishes), so the plant knows when the loop
/// of a tick closed without waking on every command.
#[derive(Debug, Clone, Copy, ZeroCopySend, PartialEq, Eq, Default)]
#[repr(C)]
#[type_name("formation.v1.CommandStamp")]
pub struct CommandStamp {
    /// When the command was sent.
    pub sent_ns: i64,
}

/// robot → plant: the command for tick k, with what the recorder needs from the robot.
#[derive(Debug, Clone, Copy, ZeroCopySend, PartialEq)]
#[repr(C)]
#[type_name("formation.v1.CommandWire")]
pub struct CommandWire {
    /// Tick k.
    pub tick: u64,
    /// Robot index (0 leader, i for f_i).
    pub robot: u32,
    /// 1 if the Riccati solve fell back to the last gain.
    pub gain_fallback: u32,
    /// u_k.
    pub u: [f64; 2],
    /// The robot's estimate of itself.
    pub estimate: [f64; 3],
    /// Its desired slot point (reference point for the leader).
    pub desired: [f64; 2],
    /// Its slot l.
    pub l: f64,
    /// Its slot φ.
    pub phi: f64,
}

/// One robot in a [`Record`].
#[derive(Debug, Clone, Copy, ZeroCopySend, PartialEq)]
#[repr(C)]
#[type_name("formation.v1.RecordRow")]
pub struct RecordRow {
    /// True pose s_k.
    pub truth: [f64; 3],
    /// The command applied from k to k+1 and what its robot reported with it.
    pub command: CommandWire,
}

/// plant → recorder: everything of tick k.
#[derive(Debug, Clone, Copy)]
pub struct Record {
    /// Tick k.
    pub tick: u64,
    /// Rows in use.
    pub robots: u32,
    /// Bit 0: last tick of the run. Bit 1: `period_error_ns` is set.
    pub flags: u32,
    /// Realtime: how late the plant woke for this tick (ns).
    pub period_error_ns: i64,
    /// The tick's loop closure: from the plant publishing its measurements to the last robot
    /// sending its command of the tick (ns; set when every robot's came, flag
    /// [`Record::HAS_CLOSURE`]).
    pub closure_ns: i64,
    /// Per robot, [`Record::MISSED`] | [`Record::LOST`] | [`Record::REJECTED`] flags.
    pub status: [u8; MAX_ROBOTS],
    /// The rows.
    pub rows: [RecordRow; MAX_ROBOTS],
}

impl Record {
    /// Flag: last tick.
    pub const LAST: u32 = 1;
    /// Flag: `period_error_ns` is set.
    pub const HAS_PERIOD_ERROR: u32 = 2;
    /// Flag: `closure_ns` is set.
    pub const HAS_CLOSURE: u32 = 4;
    /// Status: the robot's command for this tick was not there (the last one was held).
    pub const MISSED: u8 = 1;
    /// Status: the robot is lost (its process died or stopped answering); it is being braked.
    pub const LOST: u8 = 2;
    /// Status: the robot's command was rejected (non-finite or beyond the limits).
    pub const REJECTED: u8 = 4;
}

/// recorder → plant: the last tick written to the flight log (lockstep flow control).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v1.Progress")]
pub struct Progress {
    /// Last tick recorded.
    pub tick: u64,
}

const ZERO_READING: Reading = Reading { id: 0, reserved: 0, rel: [0.0; 3] };
const ZERO_SLOT: SlotWire = SlotWire { l: 0.0, l_rate: 0.0, phi: 0.0, phi_rate: 0.0, target_l: 0.0, target_phi: 0.0 };
const ZERO_EVENT: EventWire = EventWire { obstacle: 0, kind: 0, part: 0, decision: 0, has_l_d: 0, y: 0.0, l_d: 0.0 };

impl CommandWire {
    /// An empty command of robot `robot`.
    pub const fn zero(robot: u32) -> Self {
        Self { tick: 0, robot, gain_fallback: 0, u: [0.0; 2], estimate: [0.0; 3], desired: [0.0; 2], l: 0.0, phi: 0.0 }
    }

    /// A follower's output for tick k.
    pub fn from_follower(tick: u64, robot: u32, o: &FollowerOutput) -> Self {
        Self {
            tick,
            robot,
            gain_fallback: u32::from(o.gain_fallback),
            u: [o.u.x, o.u.y],
            estimate: [o.estimate.x, o.estimate.y, o.estimate.z],
            desired: [o.desired.x, o.desired.y],
            l: o.slot.l,
            phi: o.slot.phi,
        }
    }

    /// The applied command.
    pub fn command(&self) -> Command {
        Command::new(self.u[0], self.u[1])
    }

    /// The CSV row of this robot with its true pose.
    pub fn row(&self, truth: &[f64; 3]) -> Row {
        Row {
            truth: Pose::from(*truth),
            estimate: Pose::from(self.estimate),
            desired: self.desired.into(),
            command: self.command(),
            l: self.l,
            phi: self.phi,
        }
    }
}

impl Measurement {
    /// An empty message.
    pub const ZERO: Self = Self {
        tick: 0,
        robots: 0,
        reserved: 0,
        z: [[0.0; 3]; MAX_ROBOTS],
        lost: [0; MAX_ROBOTS],
        applied: [[0.0; 2]; MAX_ROBOTS],
        tracked: [[0.0; 2]; MAX_ROBOTS],
    };
}

impl Truth {
    /// An empty message.
    pub const ZERO: Self = Self { tick: 0, robots: 0, reserved: 0, s: [[0.0; 3]; MAX_ROBOTS] };
}

impl Scan {
    /// An empty message.
    pub const ZERO: Self =
        Self { tick: 0, robots: 0, counts: [0; MAX_ROBOTS], readings: [[ZERO_READING; MAX_OBSTACLES]; MAX_ROBOTS] };

    /// Sets robot `r`'s readings.
    pub fn set(&mut self, r: usize, readings: &[ObstacleReading]) {
        let n = readings.len().min(MAX_OBSTACLES);
        self.counts[r] = n as u32;
        for (w, o) in self.readings[r].iter_mut().zip(&readings[..n]) {
            *w = Reading { id: u32::from(o.id), reserved: 0, rel: [o.rel.x, o.rel.y, o.rel.z] };
        }
    }

    /// Robot `r`'s readings, appended to `out` (cleared first).
    pub fn get(&self, r: usize, out: &mut Vec<ObstacleReading>) {
        out.clear();
        let n = (self.counts[r] as usize).min(MAX_OBSTACLES);
        out.extend(self.readings[r][..n].iter().map(|w| ObstacleReading { id: w.id as u16, rel: w.rel.into() }));
    }
}

impl From<&SlotState> for SlotWire {
    fn from(s: &SlotState) -> Self {
        Self {
            l: s.l.value,
            l_rate: s.l.rate,
            phi: s.phi.value,
            phi_rate: s.phi.rate,
            target_l: s.target.l,
            target_phi: s.target.phi,
        }
    }
}

impl From<&SlotWire> for SlotState {
    fn from(w: &SlotWire) -> Self {
        let mut s = SlotState::at(Slot { l: w.target_l, phi: w.target_phi });
        s.l.value = w.l;
        s.l.rate = w.l_rate;
        s.phi.value = w.phi;
        s.phi.rate = w.phi_rate;
        s
    }
}

impl LeaderState {
    /// An empty message.
    pub const ZERO: Self = Self {
        tick: 0,
        followers: 0,
        mode: 0,
        gain_fallback: 0,
        reserved: [0; 2],
        z: [0.0; 3],
        estimate: [0.0; 3],
        u: [0.0; 2],
        u_next: [0.0; 2],
        reference: [0.0; 2],
        pace: 1.0,
        slots: [ZERO_SLOT; MAX_FOLLOWERS],
    };

    /// The wire form of the leader's message.
    pub fn fill(&mut self, m: &LeaderMsg, reference: [f64; 2], gain_fallback: bool) {
        self.tick = m.tick;
        self.followers = m.slots.len().min(MAX_FOLLOWERS) as u32;
        self.mode = m.mode.0;
        self.gain_fallback = u8::from(gain_fallback);
        self.z = [m.z.x, m.z.y, m.z.z];
        self.estimate = [m.estimate.x, m.estimate.y, m.estimate.z];
        self.u = [m.u.x, m.u.y];
        self.u_next = [m.u_next.x, m.u_next.y];
        self.reference = reference;
        self.pace = m.pace;
        for (w, s) in self.slots.iter_mut().zip(&m.slots) {
            *w = s.into();
        }
    }

    /// The view one follower (0-based index) needs.
    pub fn view(&self, follower: usize) -> formation_core::controllers::LeaderView {
        formation_core::controllers::LeaderView {
            z: Pose::from(self.z),
            u: Command::new(self.u[0], self.u[1]),
            u_next: Command::new(self.u_next[0], self.u_next[1]),
            slot: (&self.slots[follower.min(MAX_FOLLOWERS - 1)]).into(),
            pace: self.pace,
        }
    }
}

fn part_code(p: Part) -> u8 {
    match p {
        Part::One => 1,
        Part::Two => 2,
        Part::Three => 3,
        Part::Four => 4,
        Part::Five => 5,
    }
}

fn part_of(c: u8) -> Part {
    match c {
        1 => Part::One,
        2 => Part::Two,
        3 => Part::Three,
        4 => Part::Four,
        _ => Part::Five,
    }
}

impl LeaderEvents {
    /// An empty message.
    pub const ZERO: Self =
        Self { tick: 0, events: 0, lambdas: 0, event: [ZERO_EVENT; MAX_OBSTACLES], du: [0.0; 2], lambda: [0.0; 3] };

    /// Sets the events of a tick.
    pub fn set_events(&mut self, events: &[IoaaEvent]) {
        let n = events.len().min(MAX_OBSTACLES);
        self.events = n as u32;
        for (w, e) in self.event.iter_mut().zip(&events[..n]) {
            *w = EventWire {
                obstacle: u32::from(e.obstacle),
                kind: u8::from(e.kind == EventKind::Passed),
                part: part_code(e.part),
                decision: e.decision.0,
                has_l_d: u8::from(e.l_d.is_some()),
                y: e.y,
                l_d: e.l_d.unwrap_or(0.0),
            };
        }
    }

    /// The events back.
    pub fn events(&self) -> impl Iterator<Item = IoaaEvent> + '_ {
        let n = (self.events as usize).min(MAX_OBSTACLES);
        self.event[..n].iter().map(move |w| IoaaEvent {
            tick: self.tick,
            obstacle: w.obstacle as u16,
            kind: if w.kind == 1 { EventKind::Passed } else { EventKind::Detected },
            part: part_of(w.part),
            y: w.y,
            l_d: (w.has_l_d == 1).then_some(w.l_d),
            decision: IoaaMode(w.decision),
        })
    }
}

impl Record {
    /// An empty record.
    pub const ZERO: Self = Self {
        tick: 0,
        robots: 0,
        flags: 0,
        period_error_ns: 0,
        closure_ns: 0,
        status: [0; MAX_ROBOTS],
        rows: [RecordRow { truth: [0.0; 3], command: CommandWire::zero(0) }; MAX_ROBOTS],
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_copy_of_the_rows_in_use_equals_the_payload_in_them() {
        let mut l = LeaderState::ZERO;
        (l.tick, l.followers, l.mode) = (4, 1, 3);
        l.u_next = [1.0, 0.2];
        l.pace = 0.3;
        l.slots[0].l = 1.5;
        l.slots[1].l = 9.0;
        let mut into = LeaderState::ZERO;
        l.copy_used(&mut into);
        assert_eq!(
            (into.tick, into.followers, into.mode, into.u_next, into.pace, into.slots[0]),
            (4, 1, 3, [1.0, 0.2], 0.3, l.slots[0])
        );
        // The followers read the pace their slots move at.
        assert_eq!(into.view(0).pace, 0.3);
        assert_eq!(into.slots[1].l, 0.0);
    }
}
