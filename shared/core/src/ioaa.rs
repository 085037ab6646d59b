//! IOAA, the improved obstacle avoidance algorithm (Section III, Table 1, Steps 1-8, Remark 2),
//! as a pure state machine run by the leader once per tick, read as SPEC §5 says.
//!
//! - Step 1: obstacle-relative states come from the sensor ([`crate::sensor`]).
//! - y_ob^l is latched on first detection (within d_l): the signed lateral offset of the obstacle
//!   at the leader's closest approach along its own planned path, until the obstacle is behind
//!   the rearmost follower by d_r + d_s (or out of range).
//! - Step 2: Table 1 (with "−d_1" read as −d_l) classifies it by the nominal shape.
//! - Step 3 (part one): the leader's reference is shifted sideways by a smooth detour that puts
//!   the obstacle at d_r + d_s + margin; the obstacle's offset from the shifted path then puts it
//!   in part two or three, so Steps 6/7 move the follower on that side clear as well.
//! - Steps 4-5: with obstacles in part two and part three, l_d = l_ob − (4d_r + 3d_s); l_d < 0
//!   gives the single column (φ_i = π, l2 = l1 + l2). With more than two followers (beyond
//!   the paper) the k-th in order of nominal distance (k = 0, 1, ...) takes l_(k) + k·l_(0): its
//!   own distance plus one nearest-follower spacing per follower ahead of it. For two this is
//!   the paper's rule; the cumulative sum l_(0) + ... + l_(k), the other reading of it, put the
//!   last of an 8-follower wedge 31 m behind the leader and sent it 25 m back in 3 s.
//! - Step 6: φ1 ≥ π − asin((y1 − d_r − d_s − margin)/l1); Step 7 with SPEC's corrected sign:
//!   φ2 ≤ π − asin((y2 + d_r + d_s + margin)/l2). Both sides and l_d ≥ 0: both.
//! - Remark 2: if the target slots bring two followers closer than d_s + margin, the farther one
//!   moves back (its l grows, its lateral offset kept).
//! - Step 8: otherwise the nominal shape.
//!
//! `margin` (default 0.1 m, the clearance SPEC gives the Step 3 detour) also pads Steps 6, 7 and
//! Remark 2: with the bounds as printed, the set-point filter approaches them from the unsafe
//! side, so a follower would pass at slightly less than d_r + d_s. `margin = 0` is the literal
//! reading. Shape changes go through critically damped set-point filters ([`SlotState`]); the
//! nominal shape is restored once every obstacle is passed.

use crate::angle::wrap;
use crate::filter::SetPointFilter;
use crate::model::Pose;
use crate::reference::Slot;
use crate::sensor::{ObstacleReading, relative_state, world_position};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};
use std::fmt;

/// IOAA parameters (SPEC §5 defaults: d_s = 0.6, d_r = 0.2, d_l = 4.0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IoaaConfig {
    /// d_s, the safe threshold between robot and obstacle or between robots (m).
    pub d_s: f64,
    /// d_r, the robot radius (m).
    pub d_r: f64,
    /// d_l, the sensor's range (m).
    pub d_l: f64,
    /// Extra clearance on every bound (m).
    pub margin: f64,
    /// ω_n of the shape set-point filter (rad/s).
    pub filter_omega: f64,
    /// The fastest a slot may move relative to the leader while the shape changes (m/s; see
    /// [`SlotState::advanced`]); `f64::INFINITY` in `paper` mode.
    pub shape_speed: f64,
    /// Duration of the Step 3 detour's sideways ramp (s).
    pub detour_time: f64,
    /// `filter` mode: the detour's sideways rate stays about this or below (m/s): a longer
    /// shift takes a longer ramp instead of a steeper one. `f64::INFINITY` in `paper` mode.
    pub detour_speed: f64,
    /// T_c (s).
    pub period: f64,
    /// `filter` mode: the Step 3 detour clears every active obstacle, not only the one in part
    /// one (see [`shortest_shift`]); `false` is the paper's Step 3.
    pub clear_all: bool,
}

/// The five parts of the detection range (Table 1, Fig. 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Part {
    /// [−(d_r + d_s), d_r + d_s]: in the leader's way.
    One,
    /// [d_r + d_s, l1 sin φ1 + d_r + d_s]: in the left follower's way.
    Two,
    /// [l2 sin φ2 − (d_r + d_s), −(d_r + d_s)]: in the right follower's way.
    Three,
    /// Beyond the left follower.
    Four,
    /// Beyond the right follower.
    Five,
}

/// What IOAA is doing, as flags (published to the followers as one byte).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct IoaaMode(pub u8);

impl IoaaMode {
    /// Step 3: the leader detours.
    pub const DETOUR: u8 = 1;
    /// Step 6: φ of the left followers raised.
    pub const RAISE_LEFT: u8 = 2;
    /// Step 7: φ of the right followers lowered.
    pub const LOWER_RIGHT: u8 = 4;
    /// Step 5: single column.
    pub const SINGLE_COLUMN: u8 = 8;
    /// Remark 2: a follower's l increased to keep d_s between followers.
    pub const REMARK2: u8 = 16;
    /// Flag names in display order.
    const NAMES: [(u8, &'static str); 5] = [
        (Self::DETOUR, "detour"),
        (Self::SINGLE_COLUMN, "single_column"),
        (Self::RAISE_LEFT, "raise_phi1"),
        (Self::LOWER_RIGHT, "lower_phi2"),
        (Self::REMARK2, "remark2_increase_l2"),
    ];

    /// Whether flag `f` is set.
    pub fn has(self, f: u8) -> bool {
        self.0 & f != 0
    }
}

impl fmt::Display for IoaaMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0 == 0 {
            return f.write_str("nominal");
        }
        let mut first = true;
        for (bit, name) in Self::NAMES {
            if self.has(bit) {
                if !first {
                    f.write_str("+")?;
                }
                f.write_str(name)?;
                first = false;
            }
        }
        Ok(())
    }
}

impl Serialize for IoaaMode {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for IoaaMode {
    /// From the [`fmt::Display`] form (as written by [`Serialize`]).
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// What happened to an obstacle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EventKind {
    /// First detected within d_l; y_ob^l latched.
    Detected,
    /// Behind the rearmost follower by d_r + d_s, or out of range.
    Passed,
}

/// One IOAA event, for the summary and the flight log.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IoaaEvent {
    /// Tick of the event.
    pub tick: u64,
    /// Obstacle index in the scenario.
    pub obstacle: u16,
    /// Detected or passed.
    pub kind: EventKind,
    /// The latched part (Table 1).
    pub part: Part,
    /// The latched y_ob^l (m).
    pub y: f64,
    /// l_d of Step 4 when both sides were occupied.
    pub l_d: Option<f64>,
    /// The decision in force after the event.
    pub decision: IoaaMode,
}

/// A name that is not one of [`Part`], [`EventKind`] or [`IoaaMode`]'s (reading a flight log).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown IOAA {what} `{value}`")]
pub struct ParseNameError {
    /// What was being read: `part`, `event kind` or `decision`.
    pub what: &'static str,
    /// The offending text.
    pub value: String,
}

impl Part {
    /// The name `summary.json` and the flight log use: `one` … `five`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::One => "one",
            Self::Two => "two",
            Self::Three => "three",
            Self::Four => "four",
            Self::Five => "five",
        }
    }
}

impl std::str::FromStr for Part {
    type Err = ParseNameError;

    /// The inverse of [`Part::as_str`].
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [Self::One, Self::Two, Self::Three, Self::Four, Self::Five]
            .into_iter()
            .find(|p| p.as_str() == s)
            .ok_or_else(|| ParseNameError { what: "part", value: s.to_string() })
    }
}

impl EventKind {
    /// The name `summary.json` and the flight log use: `detected` or `passed`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Detected => "detected",
            Self::Passed => "passed",
        }
    }
}

impl std::str::FromStr for EventKind {
    type Err = ParseNameError;

    /// The inverse of [`EventKind::as_str`].
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [Self::Detected, Self::Passed]
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| ParseNameError { what: "event kind", value: s.to_string() })
    }
}

impl std::str::FromStr for IoaaMode {
    type Err = ParseNameError;

    /// The inverse of the [`fmt::Display`] form: `nominal`, or flag names joined by `+` (in
    /// any order).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "nominal" {
            return Ok(Self(0));
        }
        let mut bits = 0;
        for part in s.split('+') {
            let (bit, _) = Self::NAMES
                .iter()
                .find(|(_, name)| *name == part)
                .ok_or_else(|| ParseNameError { what: "decision", value: s.to_string() })?;
            bits |= bit;
        }
        Ok(Self(bits))
    }
}

/// One follower's slot as the leader commands it: filtered l and φ, and their targets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotState {
    /// Filtered l.
    pub l: SetPointFilter,
    /// Filtered φ.
    pub phi: SetPointFilter,
    /// Where the filters are heading.
    pub target: Slot,
}

impl SlotState {
    /// At rest on `slot`.
    pub fn at(slot: Slot) -> Self {
        Self { l: SetPointFilter::new(slot.l), phi: SetPointFilter::new(slot.phi), target: slot }
    }

    /// The current slot.
    pub fn slot(&self) -> Slot {
        Slot { l: self.l.value, phi: self.phi.value }
    }

    /// The state one tick later with the same target (what the followers use for p_d,k+1 and
    /// p_d,k+2, so the reference stays feasible while the shape moves).
    ///
    /// `shape_speed` caps how fast the slot may move relative to the leader (m/s):
    /// where the filtered step of l and φ would carry the slot point l(cos φ, sin φ) further
    /// than `shape_speed · t`, both steps and both rates are scaled down by the same factor, so
    /// the slot moves along the filter's path at that speed. `f64::INFINITY` is the filter
    /// alone (`paper` mode).
    pub fn advanced(&self, omega_n: f64, shape_speed: f64, t: f64) -> Self {
        let mut s = *self;
        s.l.step(self.target.l, omega_n, t);
        s.phi.step(self.target.phi, omega_n, t);
        if shape_speed.is_finite() {
            let point = |l: f64, phi: f64| Vector2::new(l * phi.cos(), l * phi.sin());
            let moved = (point(s.l.value, s.phi.value) - point(self.l.value, self.phi.value)).norm();
            let reach = shape_speed * t;
            if moved > reach {
                let k = reach / moved;
                s.l.value = self.l.value + k * (s.l.value - self.l.value);
                s.phi.value = self.phi.value + k * (s.phi.value - self.phi.value);
                s.l.rate *= k;
                s.phi.rate *= k;
            }
        }
        s
    }
}

/// The lateral ramp of the Step 3 detour.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ramp {
    from: f64,
    to: f64,
    /// In ticks of the plan's progress κ, as `len` ([`Ioaa::step`]).
    start: f64,
    len: u64,
    /// Lateral rate and acceleration at `start` (m per ramp length, and per its square): a
    /// ramp that takes over from one still moving continues it, C², instead of starting from
    /// rest (`filter` mode; both 0 in `paper` mode, whose ramp is the plain smoothstep).
    v0: f64,
    a0: f64,
}

impl Ramp {
    fn at_rest(from: f64, to: f64, start: f64, len: u64) -> Self {
        Self { from, to, start, len, v0: 0.0, a0: 0.0 }
    }

    /// Position, and the derivatives in m/tick and m/tick², at progress `tick`.
    fn state(&self, tick: f64) -> (f64, f64, f64) {
        if tick <= self.start || self.len == 0 {
            return if tick <= self.start {
                let l = self.len.max(1) as f64;
                (self.from, self.v0 / l, self.a0 / (l * l))
            } else {
                (self.to, 0.0, 0.0)
            };
        }
        let l = self.len as f64;
        let x = (tick - self.start) / l;
        if x >= 1.0 {
            return (self.to, 0.0, 0.0);
        }
        let (h, v, a) = (self.to - self.from, self.v0, self.a0);
        let c3 = 10.0 * h - 6.0 * v - 1.5 * a;
        let c4 = -15.0 * h + 8.0 * v + 1.5 * a;
        let c5 = 6.0 * h - 3.0 * v - 0.5 * a;
        let p = self.from + x * (v + x * (0.5 * a + x * (c3 + x * (c4 + x * c5))));
        let dp = v + x * (a + x * (3.0 * c3 + x * (4.0 * c4 + x * 5.0 * c5)));
        let ddp = a + x * (6.0 * c3 + x * (12.0 * c4 + x * 20.0 * c5));
        (p, dp / l, ddp / (l * l))
    }

    fn offset(&self, tick: f64) -> f64 {
        if self.v0 != 0.0 || self.a0 != 0.0 {
            return self.state(tick).0;
        }
        if tick <= self.start || self.len == 0 {
            return if tick <= self.start { self.from } else { self.to };
        }
        let x = (tick - self.start) / self.len as f64;
        if x >= 1.0 {
            return self.to;
        }
        // Quintic smoothstep: C² so the leader's ω stays continuous.
        let s = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
        self.from + (self.to - self.from) * s
    }

    /// `filter` mode: a ramp from where this one is at `tick` to `to`, continuing its motion
    /// (C²), `1.875 |to − from| / speed` long (the peak rate of a smoothstep from rest over
    /// that is `speed`, m/s), and never shorter than `min_len` ticks. A ramp that must first
    /// undo a move the other way goes back faster than `speed` (at most about as fast as the
    /// move it undoes): a minimum-jerk ramp carrying its initial rate overshoots further the
    /// longer it is made, so no length bounds that.
    fn retarget(&self, tick: f64, to: f64, min_len: u64, speed: f64, period: f64) -> Self {
        let (_, dv, da) = self.state(tick);
        let from = self.offset(tick);
        let need =
            if speed.is_finite() && speed > 0.0 { (1.875 * (to - from).abs() / (speed * period)).ceil() } else { 0.0 };
        let len = (need as u64).max(min_len).max(1);
        let l = len as f64;
        Self { from, to, start: tick, len, v0: dv * l, a0: da * l * l }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Track {
    Unseen,
    /// `leave`: the progress κ at which the leader's planned path, past its closest approach,
    /// is the clearance (d_r + d_s + margin) beyond the obstacle along the path.
    Active {
        y: f64,
        part: Part,
        world: Vector2<f64>,
        leave: f64,
    },
    Passed,
}

/// The IOAA state machine.
#[derive(Debug, Clone, PartialEq)]
pub struct Ioaa {
    cfg: IoaaConfig,
    nominal: Vec<Slot>,
    slots: Vec<SlotState>,
    tracks: Vec<Track>,
    mode: IoaaMode,
    detour: Ramp,
    detour_cause: Option<u16>,
    events: Vec<IoaaEvent>,
    scratch: Scratch,
}

/// Buffers reused every tick, so the 100 Hz loop does not allocate.
#[derive(Debug, Clone, PartialEq, Default)]
struct Scratch {
    seen: Vec<bool>,
    pending: Vec<(u16, EventKind)>,
    targets: Vec<Slot>,
    left: Vec<(f64, Vector2<f64>)>,
    right: Vec<(f64, Vector2<f64>)>,
    ys: Vec<f64>,
}

impl Ioaa {
    /// IOAA for the followers' nominal slots.
    pub fn new(cfg: IoaaConfig, nominal: Vec<Slot>) -> Self {
        let slots = nominal.iter().copied().map(SlotState::at).collect();
        Self {
            cfg,
            nominal,
            slots,
            tracks: Vec::new(),
            mode: IoaaMode::default(),
            detour: Ramp::at_rest(0.0, 0.0, 0.0, 0),
            detour_cause: None,
            events: Vec::new(),
            scratch: Scratch::default(),
        }
    }

    /// The parameters.
    pub fn config(&self) -> &IoaaConfig {
        &self.cfg
    }

    /// The followers' slots as commanded now (after the last [`Ioaa::step`]).
    pub fn slots(&self) -> &[SlotState] {
        &self.slots
    }

    /// The decision in force.
    pub fn mode(&self) -> IoaaMode {
        self.mode
    }

    /// The leader's sideways detour offset (m, left positive) at progress κ = `progress` (in
    /// ticks of the plan; see [`Ioaa::step`]), as planned now.
    pub fn detour_offset(&self, progress: f64) -> f64 {
        self.detour.offset(progress)
    }

    /// Table 1: the part of a lateral offset y for the nominal shape.
    pub fn classify(&self, y: f64) -> Part {
        let d = self.cfg.d_r + self.cfg.d_s;
        let (left, right) = extents(&self.nominal);
        if y.abs() <= d {
            Part::One
        } else if y > 0.0 {
            if y <= left + d { Part::Two } else { Part::Four }
        } else if y >= right - d {
            Part::Three
        } else {
            Part::Five
        }
    }

    /// One tick of IOAA. `leader` is the leader's pose estimate, `scan` the sensor's readings
    /// from the leader, `plan` yields the leader's planned (undetoured) path from this
    /// progress on (a pose a tick of κ), called only when a new obstacle must be latched.
    /// Returns this tick's events (at `tick`).
    ///
    /// `pace` is σ, the rate at which the reference moves along its path this tick (1 in
    /// `paper` mode): the shape's set-point filters advance by σ·T, so a shape change, like the
    /// detour, is laid out along the path and the slots move no faster relative to the leader
    /// than the path brings the obstacle nearer. With the filters on time, a follower the
    /// formation waited for (σ = 0.3, the leader at 0.3 m/s) had its slot move away at 1.3-2 m/s
    /// while IOAA changed the shape; fields of 200 with a follower beyond 3 m went from 50 to 23
    /// on thirteen seeds of four cases (see the README).
    ///
    /// `progress` is how far (in ticks of the plan, κ) the leader's reference has come: the
    /// tick itself while it keeps the plan's pace, as in `paper` mode. The Step 3 detour is
    /// laid out along it, so it is the same shift along the path whatever the pace: `filter`
    /// mode slows the reference for followers left behind ([`crate::pacing`]), and with the
    /// detour's sideways ramp in time a reference slowed to 0.3 of its pace turned 1.4 rad off
    /// its path within a second (ω_r 2.7 rad/s); the leader, 2 m off it, chased it at 4 m/s and
    /// the eight-follower wedge's rear slots swung 5-7 m with it (sweep seed 8642 field 104).
    pub fn step(
        &mut self,
        tick: u64,
        progress: f64,
        pace: f64,
        leader: &Pose,
        scan: &[ObstacleReading],
        plan: &mut dyn FnMut() -> Vec<Pose>,
    ) -> &[IoaaEvent] {
        self.events.clear();
        let d = self.cfg.d_r + self.cfg.d_s;
        let clearance = d + self.cfg.margin;
        let rear = self.slots.iter().map(|s| s.slot().l * s.slot().phi.cos()).fold(0.0f64, f64::min);
        let mut path: Option<Vec<Pose>> = None;
        let mut sc = std::mem::take(&mut self.scratch);
        let (seen, pending) = (&mut sc.seen, &mut sc.pending);
        seen.clear();
        seen.resize(self.tracks.len(), false);
        pending.clear();
        for r in scan {
            let id = usize::from(r.id);
            if id >= self.tracks.len() {
                self.tracks.resize(id + 1, Track::Unseen);
                seen.resize(id + 1, false);
            }
            seen[id] = true;
            match self.tracks[id] {
                Track::Unseen => {
                    let world = world_position(leader, &r.rel);
                    let p = path.get_or_insert_with(&mut *plan);
                    let (y, leave) = match closest_approach(p, &world, clearance) {
                        Some((y, at, half)) => (y, progress + (at + half) as f64),
                        None => (r.rel.y, progress),
                    };
                    let part = self.classify(y);
                    self.tracks[id] = Track::Active { y, part, world, leave };
                    pending.push((r.id, EventKind::Detected));
                }
                Track::Active { .. } => {
                    if r.rel.x < rear - d {
                        pending.push((r.id, EventKind::Passed));
                    }
                }
                Track::Passed => {}
            }
        }
        for (id, s) in seen.iter().enumerate() {
            if !s {
                match self.tracks[id] {
                    Track::Active { .. } => pending.push((id as u16, EventKind::Passed)),
                    Track::Passed => self.tracks[id] = Track::Unseen,
                    Track::Unseen => {}
                }
            }
        }
        // Passing is recorded with the latched values, then the track is closed.
        for &(id, kind) in pending.iter() {
            if let Track::Active { y, part, .. } = self.tracks[usize::from(id)] {
                self.events.push(IoaaEvent { tick, obstacle: id, kind, part, y, l_d: None, decision: IoaaMode(0) });
                if kind == EventKind::Passed {
                    self.tracks[usize::from(id)] = Track::Passed;
                }
            }
        }
        self.update_detour(progress, &mut sc.ys);
        let (mode, l_d) = self.decide(&mut sc);
        self.mode = mode;
        for (s, t) in self.slots.iter_mut().zip(&sc.targets) {
            s.target = *t;
        }
        self.scratch = sc;
        let (w, c, t) = (self.cfg.filter_omega, self.cfg.shape_speed, self.cfg.period * pace);
        for s in &mut self.slots {
            *s = s.advanced(w, c, t);
        }
        for e in &mut self.events {
            e.l_d = l_d;
            e.decision = mode;
        }
        &self.events
    }

    fn update_detour(&mut self, tick: f64, ys: &mut Vec<f64>) {
        let len = (self.cfg.detour_time / self.cfg.period).round().max(1.0) as u64;
        if self.cfg.clear_all {
            // Only the obstacles the leader has still to pass bound its detour (the followers'
            // slots give way to an obstacle until the last of them is past it): the shift for
            // obstacles passed seconds before made detours metres wide (one at +0.7 m and the
            // next at −0.7 m along the path asked for 1.6 m), every turn of the leader's heading
            // swinging its slots by l·Δθ. That took the 200-field RMS mean of seeds 39972, 7
            // and 555 from 0.081, 0.091, 0.075 m to 0.062, 0.071, 0.066 m. (Also making the
            // ramp end before the leader reaches the first obstacle ahead, however short
            // that made it, raised them to 0.10-0.13 m: a faster detour swings the slots more.)
            // Past is read from the plan's progress κ (`leave`), so a leader slower than its
            // plan (waiting for its followers) keeps an obstacle until its reference is past
            // it. (When `leave` was in time and dropped obstacles early, reading it from the
            // scan instead, the obstacle the clearance behind the leader, was no better: 24
            // fields beyond 3 m on seven 200-field sweeps against 21.)
            let r = self.cfg.d_r + self.cfg.d_s + self.cfg.margin;
            ys.clear();
            ys.extend(self.tracks.iter().filter_map(|t| match t {
                Track::Active { y, leave, .. } if *leave >= tick => Some(*y),
                _ => None,
            }));
            let to = shortest_shift(ys, r, self.detour.to);
            if to != self.detour.to {
                self.detour = self.detour.retarget(tick, to, len, self.cfg.detour_speed, self.cfg.period);
            }
            return;
        }
        if let Some(c) = self.detour_cause {
            if !matches!(self.tracks.get(usize::from(c)), Some(Track::Active { .. })) {
                let from = self.detour.offset(tick);
                self.detour = Ramp::at_rest(from, 0.0, tick, len);
                self.detour_cause = None;
            }
        }
        if self.detour_cause.is_none() {
            let d = self.cfg.d_r + self.cfg.d_s + self.cfg.margin;
            let cause = self.tracks.iter().enumerate().find_map(|(i, t)| match t {
                Track::Active { y, part: Part::One, .. } => Some((i, *y)),
                _ => None,
            });
            if let Some((i, y)) = cause {
                let to = if y >= 0.0 { y - d } else { y + d };
                let from = self.detour.offset(tick);
                self.detour = Ramp::at_rest(from, to, tick, len);
                self.detour_cause = Some(i as u16);
            }
        }
    }

    /// Steps 4-8 and Remark 2 on the active obstacles: the target slots and the decision.
    fn decide(&self, sc: &mut Scratch) -> (IoaaMode, Option<f64>) {
        let cfg = &self.cfg;
        let d = cfg.d_r + cfg.d_s;
        let m = cfg.margin;
        let mut mode = 0u8;
        let detouring = if cfg.clear_all { self.detour.to != 0.0 } else { self.detour_cause.is_some() };
        let shift = if detouring {
            mode |= IoaaMode::DETOUR;
            self.detour.to
        } else {
            0.0
        };
        let (left, right, targets) = (&mut sc.left, &mut sc.right, &mut sc.targets);
        left.clear();
        right.clear();
        targets.clear();
        targets.extend_from_slice(&self.nominal);
        for t in &self.tracks {
            if let Track::Active { y, world, .. } = t {
                let y_eff = y - shift;
                match self.classify(y_eff) {
                    Part::Two => left.push((y_eff, *world)),
                    Part::Three => right.push((y_eff, *world)),
                    _ => {}
                }
            }
        }
        let mut l_d = None;
        if !left.is_empty() && !right.is_empty() {
            // Step 4: the closest pair across the two sides.
            let l_ob = left
                .iter()
                .flat_map(|(_, a)| right.iter().map(move |(_, b)| (a - b).norm()))
                .fold(f64::INFINITY, f64::min);
            let ld = l_ob - (4.0 * cfg.d_r + 3.0 * cfg.d_s);
            l_d = Some(ld);
            if ld < 0.0 {
                // Step 5: single column, in order of nominal distance.
                let mut order: Vec<usize> = (0..targets.len()).collect();
                order.sort_by(|&a, &b| self.nominal[a].l.total_cmp(&self.nominal[b].l).then(a.cmp(&b)));
                let first = order.first().map_or(0.0, |&i| self.nominal[i].l);
                for (rank, i) in order.into_iter().enumerate() {
                    targets[i] = Slot { l: self.nominal[i].l + rank as f64 * first, phi: PI };
                }
                return (IoaaMode(mode | IoaaMode::SINGLE_COLUMN), l_d);
            }
        }
        if let Some(y1) = left.iter().map(|(y, _)| *y).reduce(f64::min) {
            // Step 6: every left follower whose lateral offset is within y1 − d − margin.
            let c = y1 - d - m;
            for (t, n) in targets.iter_mut().zip(&self.nominal) {
                let lat = n.l * n.phi.sin();
                if n.phi.sin() > 1e-9 && lat > c {
                    let a = (c / n.l).clamp(-1.0, 1.0).asin();
                    t.phi = if n.phi.cos() < 0.0 { (PI - a).max(n.phi) } else { a.min(n.phi) };
                    mode |= IoaaMode::RAISE_LEFT;
                }
            }
        }
        if let Some(y2) = right.iter().map(|(y, _)| *y).reduce(f64::max) {
            // Step 7 (sign as corrected in SPEC §5).
            let c = y2 + d + m;
            for (t, n) in targets.iter_mut().zip(&self.nominal) {
                let lat = n.l * n.phi.sin();
                if n.phi.sin() < -1e-9 && lat < c {
                    let a = (c / n.l).clamp(-1.0, 1.0).asin();
                    t.phi = if n.phi.cos() < 0.0 { (PI - a).min(n.phi) } else { (TAU + a).max(n.phi) };
                    mode |= IoaaMode::LOWER_RIGHT;
                }
            }
        }
        if mode & (IoaaMode::RAISE_LEFT | IoaaMode::LOWER_RIGHT) != 0 && remark2(targets, &self.nominal, cfg.d_s + m) {
            mode |= IoaaMode::REMARK2;
        }
        (IoaaMode(mode), l_d)
    }
}

/// `filter` mode: on the inside of a turn the detour's offset is at most this fraction of the
/// plan's radius of curvature ([`offset_within_turn`]).
pub const INSIDE_TURN: f64 = 0.8;

/// `filter` mode: the detour offset `d` (m, left positive) the leader's reference takes where
/// its plan turns with input `u` (v, ω). The curve at offset d from a path of curvature
/// κ = ω/v moves at v (1 − κd): on the inside of a turn (κd > 0) an offset beyond the radius of
/// curvature makes it stop and run backward through a cusp. A 1.25 m detour to the left of
/// paper-part1's path where it turns left at 1.02 rad/m did that: the leader's reference stood
/// still and reversed, the leader turned round on the spot and its slots 1.5-1.7 m behind it
/// swung 3 m in 0.7 s (sweep seed 91, field 56). So there κd is held to [`INSIDE_TURN`]: the
/// reference keeps (1 − [`INSIDE_TURN`]) of the plan's speed, and comes back out to d as the
/// turn eases (the safety layer, not the detour, keeps the leader off the obstacle in between).
/// The leader applies the bound ahead of time ([`offsets_within_turns`]).
pub fn offset_within_turn(d: f64, u: &crate::model::Command) -> f64 {
    d.signum() * d.abs().min(inside_turn_bound(d.signum(), u))
}

/// The largest |offset| on `side` (+1 left, −1 right) of a plan turning with `u`
/// ([`offset_within_turn`]): [`INSIDE_TURN`]/|κ| on the inside of a turn, ∞ elsewhere.
pub fn inside_turn_bound(side: f64, u: &crate::model::Command) -> f64 {
    if u.x.abs() < 1e-9 {
        return f64::INFINITY;
    }
    let kappa = side * u.y / u.x;
    if kappa > 0.0 { INSIDE_TURN / kappa } else { f64::INFINITY }
}

/// `filter` mode: how fast (m/s) the leader's detour may be drawn in ahead of a turn
/// ([`offsets_within_turns`]).
pub const TURN_APPROACH_SPEED: f64 = 0.3;

/// `filter` mode: how far ahead (s) the leader looks for the turns that bound its detour.
pub const TURN_LOOKAHEAD: f64 = 3.0;

/// `filter` mode: the leader's detour offsets `raw` (m, left positive, at the next ticks)
/// bounded inside the turns of its plan ([`offset_within_turn`]) so that they are drawn in to
/// the bound no faster than `approach` (m per tick); out of a turn they widen as its bound
/// does. `input(i)` is the plan's input i ticks on, for i < `horizon` + N. Clamped tick by
/// tick, the offset followed INSIDE_TURN/κ as κ grew into a turn, at up to 2.9 m/s sideways
/// against the reference's 0.2 m/s forward: its heading jumped by 1.4-1.6 rad in one tick
/// (ω_r of 55-170 rad/s), the leader turned on the spot at its 10 rad/s limit and swung its
/// slots several metres (in 6 of the 9 fields of sweep seed 62595 where a follower was beyond
/// 3 m). Here the bound is the envelope
/// E_i = min over j ≥ i of (B_j + approach·(j − i)), which falls by at most `approach` a tick,
/// computed backward from the horizon in one pass.
pub fn offsets_within_turns<const N: usize>(
    raw: [f64; N],
    input: impl Fn(usize) -> crate::model::Command,
    horizon: usize,
    approach: f64,
) -> [f64; N] {
    let Some(side) = raw.iter().copied().find(|d| *d != 0.0).map(f64::signum) else {
        return raw;
    };
    let mut out = raw;
    let mut envelope = f64::INFINITY;
    for i in (0..horizon + N).rev() {
        envelope = inside_turn_bound(side, &input(i)).min(envelope + approach);
        if let Some(d) = out.get_mut(i) {
            if *d * side > 0.0 {
                *d = side * d.abs().min(envelope);
            }
        }
    }
    out
}

/// The leader's sideways shift (m, left positive) of the shortest detour that keeps every
/// obstacle of lateral offset `ys` (on the undetoured path) at least `r` from the shifted path:
/// the δ of smallest |δ| outside every interval (y − r, y + r) (0 if no interval holds 0). The
/// side in force (the sign of `current`) is kept while a clear shift on it is no more than
/// 0.5 m longer than the shortest, so a newly seen obstacle does not flip the detour across.
pub fn shortest_shift(ys: &[f64], r: f64, current: f64) -> f64 {
    let clear = |d: f64| ys.iter().all(|y| (y - d).abs() >= r - 1e-9);
    let mut best: Option<f64> = None;
    let mut best_same: Option<f64> = None;
    let candidates = std::iter::once(0.0).chain(ys.iter().flat_map(|y| [y - r, y + r]));
    for d in candidates.filter(|d| clear(*d)) {
        // Shorter wins; between equals, the left (positive) one, so the choice is unique.
        let better = |b: Option<f64>| b.is_none_or(|b: f64| d.abs() < b.abs() || (d.abs() == b.abs() && d > b));
        if better(best) {
            best = Some(d);
        }
        if d * current > 0.0 && better(best_same) {
            best_same = Some(d);
        }
    }
    let best = best.unwrap_or(0.0);
    match best_same {
        Some(d) if d.abs() <= best.abs() + 0.5 => d,
        _ => best,
    }
}

/// Lateral extents of the nominal shape: max l sin φ on the left, min on the right.
fn extents(nominal: &[Slot]) -> (f64, f64) {
    let mut left = 0.0f64;
    let mut right = 0.0f64;
    for s in nominal {
        let lat = s.l * s.phi.sin();
        left = left.max(lat);
        right = right.min(lat);
    }
    (left, right)
}

/// Remark 2: moves followers back (keeping their lateral offsets) until every pair of slots is
/// at least `min_gap` apart. Returns whether anything moved.
fn remark2(targets: &mut [Slot], nominal: &[Slot], min_gap: f64) -> bool {
    let mut order: Vec<usize> = (0..targets.len()).collect();
    order.sort_by(|&a, &b| targets[a].l.total_cmp(&targets[b].l).then(a.cmp(&b)));
    let mut moved = false;
    for (pos, &i) in order.iter().enumerate() {
        for &j in &order[..pos] {
            let (xi, ci) = (targets[i].l * targets[i].phi.cos(), targets[i].l * targets[i].phi.sin());
            let (xj, cj) = (targets[j].l * targets[j].phi.cos(), targets[j].l * targets[j].phi.sin());
            let dc = ci - cj;
            if (xi - xj).hypot(dc) >= min_gap || dc.abs() >= min_gap {
                continue;
            }
            let x_new = xj - (min_gap * min_gap - dc * dc).sqrt();
            if x_new < xi {
                let phi = ci.atan2(x_new);
                targets[i] = Slot { l: x_new.hypot(ci), phi: nominal[i].phi + wrap(phi - nominal[i].phi) };
                moved = true;
            }
        }
    }
    moved
}

/// The signed lateral offset of `o` at the first closest approach along `path` (one pose a
/// tick), the index of that pose, and how many ticks the path takes to cover `reach` (m) there
/// (at least 1).
fn closest_approach(path: &[Pose], o: &Vector2<f64>, reach: f64) -> Option<(f64, u64, u64)> {
    let mut best = 0;
    let mut best_d = (o - path.first()?.xy()).norm();
    for (i, p) in path.iter().enumerate().skip(1) {
        let d = (o - p.xy()).norm();
        if d > best_d {
            break;
        }
        best = i;
        best_d = d;
    }
    let step = match (path.get(best.saturating_sub(1)), path.get(best + 1)) {
        (Some(a), Some(b)) if best > 0 => (b.xy() - a.xy()).norm() / 2.0,
        (_, Some(b)) => (b.xy() - path[best].xy()).norm(),
        (Some(a), None) => (path[best].xy() - a.xy()).norm(),
        _ => 0.0,
    };
    let half = if step > 1e-9 { (reach / step).ceil().min(1e6) as u64 } else { 1 };
    Some((relative_state(&path[best], o).y, best as u64, half.max(1)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Command, step};
    use crate::reference::slot_point;
    use std::f64::consts::FRAC_PI_2;

    fn cfg() -> IoaaConfig {
        IoaaConfig {
            d_s: 0.6,
            d_r: 0.2,
            d_l: 4.0,
            margin: 0.1,
            filter_omega: 2.5,
            shape_speed: f64::INFINITY,
            detour_time: 2.0,
            detour_speed: f64::INFINITY,
            period: 0.01,
            clear_all: false,
        }
    }

    fn nominal() -> Vec<Slot> {
        vec![Slot { l: 1.5, phi: 2.0 * PI / 3.0 }, Slot { l: 1.7, phi: 4.0 * PI / 3.0 }]
    }

    fn straight_plan(from: Pose) -> Vec<Pose> {
        let mut v = vec![from];
        for _ in 0..1000 {
            let n = step(v.last().unwrap_or(&from), &Command::new(0.98, 0.0), 0.01);
            v.push(n);
        }
        v
    }

    /// Runs IOAA along the straight branch path and returns (events, max target φ1, min φ2, modes).
    fn run(obstacles: &[Vector2<f64>]) -> (Vec<IoaaEvent>, Vec<IoaaMode>, Ioaa) {
        let mut ioaa = Ioaa::new(cfg(), nominal());
        let mut leader = Pose::new(2.0, 2.0, FRAC_PI_2);
        let mut events = Vec::new();
        let mut modes = Vec::new();
        let mut scan = Vec::new();
        for k in 0..3000u64 {
            crate::sensor::scan(&leader, obstacles, 4.0, &mut scan);
            let l = leader;
            events.extend_from_slice(ioaa.step(k, k as f64, 1.0, &l, &scan, &mut || straight_plan(l)));
            modes.push(ioaa.mode());
            leader = step(&leader, &Command::new(0.98, 0.0), 0.01);
        }
        (events, modes, ioaa)
    }

    #[test]
    fn table1_parts_for_the_nominal_triangle() {
        let ioaa = Ioaa::new(cfg(), nominal());
        assert_eq!(ioaa.classify(0.0), Part::One);
        assert_eq!(ioaa.classify(0.8), Part::One);
        assert_eq!(ioaa.classify(1.0), Part::Two);
        assert_eq!(ioaa.classify(2.0), Part::Two);
        assert_eq!(ioaa.classify(2.2), Part::Four);
        assert_eq!(ioaa.classify(-1.2), Part::Three);
        assert_eq!(ioaa.classify(-2.3), Part::Five);
    }

    #[test]
    fn step6_raises_phi1_to_the_bound() {
        // B1: obstacle (1.0, 14) → part two; Step 6 bound φ1 ≥ π − asin((1.0 − 0.8 − 0.1)/1.5).
        let (events, modes, _) = run(&[Vector2::new(1.0, 14.0)]);
        assert_eq!(events[0].part, Part::Two);
        assert_eq!(events[0].decision, IoaaMode(IoaaMode::RAISE_LEFT));
        assert!((events[0].y - 1.0).abs() < 1e-9);
        assert!(modes.iter().any(|m| m.has(IoaaMode::RAISE_LEFT)));
        assert_eq!(*modes.last().unwrap_or(&IoaaMode(99)), IoaaMode(0), "restored after passing");
        assert_eq!(events.len(), 2);
        assert_eq!(events[1].kind, EventKind::Passed);
    }

    #[test]
    fn steps_target_values() {
        let mut ioaa = Ioaa::new(cfg(), nominal());
        let leader = Pose::new(2.0, 10.5, FRAC_PI_2);
        let mut scan = Vec::new();
        crate::sensor::scan(&leader, &[Vector2::new(0.6, 14.0), Vector2::new(3.4, 14.0)], 4.0, &mut scan);
        ioaa.step(0, 0.0, 1.0, &leader, &scan, &mut || straight_plan(leader));
        let t = [ioaa.slots()[0].target, ioaa.slots()[1].target];
        // B3: y1 = 1.4, y2 = −1.4; l_d = 2.8 − 2.6 ≥ 0: Step 6 and Step 7.
        assert!((t[0].phi - (PI - ((1.4 - 0.9) / 1.5f64).asin())).abs() < 1e-9);
        assert!((t[1].phi - (PI - ((-1.4 + 0.9) / 1.7f64).asin())).abs() < 1e-9);
        assert!((t[0].l * t[0].phi.sin() - 0.5).abs() < 1e-9);
        assert!((t[1].l * t[1].phi.sin() + 0.5).abs() < 1e-9);
        assert_eq!(ioaa.mode(), IoaaMode(IoaaMode::RAISE_LEFT | IoaaMode::LOWER_RIGHT));
    }

    #[test]
    fn step5_single_column() {
        // B4: y = 1.0 and −1.1, l_ob = 2.1, l_d = −0.5 < 0.
        let (events, modes, _) = run(&[Vector2::new(1.0, 14.0), Vector2::new(3.1, 14.0)]);
        assert!(modes.iter().any(|m| m.has(IoaaMode::SINGLE_COLUMN)));
        // The first obstacle is seen alone (part two), the second one tick later makes both sides.
        let d: Vec<_> = events.iter().filter(|e| e.kind == EventKind::Detected).collect();
        assert_eq!((d[0].part, d[1].part), (Part::Two, Part::Three));
        assert_eq!(d[0].l_d, None);
        assert!((d[1].l_d.unwrap() + 0.5).abs() < 1e-6, "{:?}", d[1].l_d);
        assert!(d[1].decision.has(IoaaMode::SINGLE_COLUMN));
    }

    #[test]
    fn a_shape_change_is_laid_out_along_the_path_at_any_pace() {
        // Step 5's column (B4) with the leader at its plan's pace, and at a third of it: σ = 1/3,
        // its reference three times slower along the same path.
        let obstacles = [Vector2::new(1.0, 14.0), Vector2::new(3.1, 14.0)];
        let drive = |pace: f64, ticks: u64| {
            let mut ioaa = Ioaa::new(cfg(), nominal());
            let mut leader = Pose::new(2.0, 2.0, FRAC_PI_2);
            let mut scan = Vec::new();
            let mut out = Vec::new();
            for k in 0..ticks {
                crate::sensor::scan(&leader, &obstacles, 4.0, &mut scan);
                let l = leader;
                ioaa.step(k, k as f64 * pace, pace, &l, &scan, &mut || straight_plan(l));
                let s = ioaa.slots()[1].slot();
                out.push(Vector2::new(s.l * s.phi.cos(), s.l * s.phi.sin()));
                leader = step(&leader, &Command::new(0.98 * pace, 0.0), 0.01);
            }
            out
        };
        let full = drive(1.0, 1500);
        let slow = drive(1.0 / 3.0, 4500);
        // The column forms: f2's slot moves back by metres relative to the leader.
        let moved = full.iter().map(|p| (p - full[0]).norm()).fold(0.0, f64::max);
        assert!(moved > 1.0, "{moved}");
        // At the same point of the path the slot is where it is at the full pace (to the shape
        // filter's discretisation), and it moves a third as fast relative to the leader.
        let apart = (0..1500).map(|k| (slow[3 * k] - full[k]).norm()).fold(0.0, f64::max);
        assert!(apart < 0.02, "{apart} m");
        let speed = |p: &[Vector2<f64>]| p.windows(2).map(|w| (w[1] - w[0]).norm()).fold(0.0, f64::max);
        assert!(speed(&slow) < 0.34 * speed(&full), "{} against {}", speed(&slow), speed(&full));
    }

    #[test]
    fn single_column_of_more_than_two_spaces_by_the_nearest_follower() {
        let shape = [
            Slot { l: 1.5, phi: 2.4 },
            Slot { l: 1.5, phi: 3.9 },
            Slot { l: 3.0, phi: 2.4 },
            Slot { l: 3.0, phi: 3.9 },
        ];
        let mut ioaa = Ioaa::new(cfg(), shape.to_vec());
        let leader = Pose::new(2.0, 11.0, FRAC_PI_2);
        let mut scan = Vec::new();
        crate::sensor::scan(&leader, &[Vector2::new(1.0, 14.0), Vector2::new(3.1, 14.0)], 4.0, &mut scan);
        ioaa.step(0, 0.0, 1.0, &leader, &scan, &mut || straight_plan(leader));
        assert!(ioaa.mode().has(IoaaMode::SINGLE_COLUMN), "{:?}", ioaa.mode());
        let l: Vec<f64> = ioaa.slots().iter().map(|s| s.target.l).collect();
        assert_eq!(l, [1.5, 3.0, 6.0, 7.5]);
        assert!(ioaa.slots().iter().all(|s| s.target.phi == PI));
    }

    #[test]
    fn shape_speed_caps_how_fast_a_slot_moves_and_it_still_arrives() {
        let (w, c, t) = (2.5, 1.0, 0.01);
        let point = |s: &SlotState| Vector2::new(s.l.value * s.phi.value.cos(), s.l.value * s.phi.value.sin());
        let mut s = SlotState::at(Slot { l: 6.0, phi: 2.4 });
        s.target = Slot { l: 12.0, phi: PI };
        let (mut fastest, mut prev_l) = (0.0f64, s.l.value);
        for _ in 0..3000 {
            let next = s.advanced(w, c, t);
            fastest = fastest.max((point(&next) - point(&s)).norm() / t);
            assert!(next.l.value >= prev_l && next.l.value <= 12.0 + 1e-12, "monotone, no overshoot");
            prev_l = next.l.value;
            s = next;
        }
        assert!(fastest <= c + 1e-9 && fastest > 0.99 * c, "{fastest}");
        assert!((s.l.value - 12.0).abs() < 1e-6 && (s.phi.value - PI).abs() < 1e-6, "{s:?}");
        // Uncapped, the same change moves the slot at up to 6.2 m/s.
        let mut u = SlotState::at(Slot { l: 6.0, phi: 2.4 });
        u.target = s.target;
        let next = (0..40).fold(u, |u, _| u.advanced(w, f64::INFINITY, t));
        assert!(point(&next).metric_distance(&point(&u)) > 2.0);
    }

    #[test]
    fn a_retargeted_detour_continues_smoothly_and_keeps_its_sideways_speed() {
        let (t, speed) = (0.01, 0.4);
        let first = Ramp::at_rest(0.0, 0.9, 0.0, 200);
        // Half way, the detour is sent to the other side.
        let second = first.retarget(100.0, -1.0, 200, speed, t);
        let (p0, v0, a0) = first.state(100.0);
        let (p1, v1, a1) = second.state(100.0);
        assert!((p0 - p1).abs() < 1e-12 && (v0 - v1).abs() < 1e-12 && (a0 - a1).abs() < 1e-12);
        assert_eq!(first.offset(100.0).to_bits(), second.offset(100.0).to_bits());
        let rates: Vec<f64> =
            (100..100 + second.len).map(|k| (second.offset((k + 1) as f64) - second.offset(k as f64)) / t).collect();
        let fastest = rates.iter().fold(0.0f64, |m, r| m.max(r.abs()));
        // It starts at the first ramp's 0.84 m/s to the left, stops, and goes right no faster
        // than that; a ramp from rest keeps to `speed`.
        assert!((rates[0] - v0 / t).abs() < 0.01, "{} {}", rates[0], v0 / t);
        assert!(fastest <= v0 / t * 1.01, "{fastest}");
        let calm = Ramp::at_rest(0.0, 0.0, 0.0, 0).retarget(0.0, 1.9, 200, speed, t);
        let calm_peak =
            (0..calm.len).map(|k| (calm.offset((k + 1) as f64) - calm.offset(k as f64)).abs() / t).fold(0.0, f64::max);
        assert!(calm_peak <= speed * 1.001 && calm_peak > 0.99 * speed, "{calm_peak}");
        // From 0.45 m (half way to 0.9) to −1.0: 1.45 m.
        assert!((second.len as f64 * t - 1.875 * 1.45 / speed).abs() < 0.02, "{} ticks", second.len);
        assert_eq!(second.offset((100 + second.len) as f64), -1.0);
        // Without a speed, the minimum length is kept.
        assert_eq!(first.retarget(100.0, -1.0, 200, f64::INFINITY, t).len, 200);
    }

    #[test]
    fn step3_detour_then_step7() {
        // B5: obstacle (2.3, 14): y = −0.3 → part one; detour left by 0.6 m, then the obstacle
        // is part three of the shifted path and Step 7 moves follower 2.
        let (events, modes, _) = run(&[Vector2::new(2.3, 14.0)]);
        assert_eq!(events[0].part, Part::One);
        assert!(events[0].decision.has(IoaaMode::DETOUR));
        assert!(events[0].decision.has(IoaaMode::LOWER_RIGHT));
        assert!(modes.last().map(|m| m.0) == Some(0));
    }

    #[test]
    fn remark2_increases_l2() {
        // B6: (1.05, 14) then (2.95, 16.4): both sides with l_d ≥ 0 and the slots too close.
        let (events, modes, _) = run(&[Vector2::new(1.05, 14.0), Vector2::new(2.95, 16.4)]);
        assert!(modes.iter().any(|m| m.has(IoaaMode::REMARK2)));
        assert!(events.iter().any(|e| e.decision.has(IoaaMode::REMARK2)));
    }

    #[test]
    fn remark2_keeps_followers_apart_and_lateral_offsets() {
        let mut t = vec![Slot { l: 1.5, phi: PI - 0.0333 }, Slot { l: 1.7, phi: PI + 0.0294 }];
        let lat = t[1].l * t[1].phi.sin();
        assert!(remark2(&mut t, &nominal(), 0.7));
        let leader = Pose::new(0.0, 0.0, 0.0);
        let gap = (slot_point(&leader, &t[0]) - slot_point(&leader, &t[1])).norm();
        assert!((gap - 0.7).abs() < 1e-9, "gap {gap}");
        assert!((t[1].l * t[1].phi.sin() - lat).abs() < 1e-12);
        assert!(t[1].l > 1.7);
    }

    #[test]
    fn a_detour_no_longer_clears_obstacles_the_leader_has_passed() {
        // `filter` mode, straight north: 0.7 m left of the path at y = 8, then 0.7 m right at
        // y = 11, both in view at once. Clearing both at once needs 1.6 m; once the leader is
        // past the first, 0.2 m left clears the second.
        let c = IoaaConfig { clear_all: true, detour_speed: 0.4, ..cfg() };
        let obstacles = [Vector2::new(1.3, 8.0), Vector2::new(2.7, 11.0)];
        let mut ioaa = Ioaa::new(c, nominal());
        let mut leader = Pose::new(2.0, 2.0, FRAC_PI_2);
        let mut scan = Vec::new();
        let (mut widest, mut at_second) = (0.0f64, f64::NAN);
        for k in 0..1500u64 {
            crate::sensor::scan(&leader, &obstacles, 4.0, &mut scan);
            let l = leader;
            ioaa.step(k, k as f64, 1.0, &l, &scan, &mut || straight_plan(l));
            let shift = ioaa.detour_offset(k as f64);
            widest = widest.max(shift.abs());
            if (leader.y - 11.0).abs() < 0.005 {
                at_second = shift;
            }
            leader = step(&leader, &Command::new(0.98, 0.0), 0.01);
        }
        assert!(widest < 1.0, "a detour {widest} m wide");
        // Passing the second, the path is shifted left (away from it), by at most the 0.2 m
        // its clearance needs (the 0.4 m/s ramp from the first one's shift is still on its way).
        assert!(at_second > 0.0 && at_second <= 0.2 + 1e-9, "{at_second}");
    }

    #[test]
    fn a_detour_inside_a_turn_tighter_than_it_never_runs_backward() {
        // paper-part1's sharpest left turn, v = 0.98 m/s, ω = 1 rad/s, and the 1.25 m detour to
        // the left of sweep seed 91's field 56.
        let (u, d, t) = (Command::new(0.98, 1.0), 1.25, 0.01);
        let points = |bounded: bool| {
            let mut b = Pose::new(0.0, 0.0, 0.0);
            let mut out = Vec::new();
            for _ in 0..100 {
                let off = if bounded { offset_within_turn(d, &u) } else { d };
                let (s, c) = b.z.sin_cos();
                out.push((b.xy() + off * Vector2::new(-s, c), Vector2::new(c, s)));
                b = step(&b, &u, t);
            }
            out
        };
        let forward = |p: &[(Vector2<f64>, Vector2<f64>)]| {
            p.windows(2).map(|w| (w[1].0 - w[0].0).dot(&w[1].1) / t).fold(f64::INFINITY, f64::min)
        };
        // As planned, the reference runs backward at v (κd − 1) = 0.27 m/s ...
        assert!(forward(&points(false)) < -0.2);
        // ... bounded, it keeps (1 − INSIDE_TURN) of the plan's speed.
        let v = forward(&points(true));
        assert!((v - (1.0 - INSIDE_TURN) * 0.98).abs() < 1e-3, "{v}");
        // Outside a turn, on a straight line, and standing still: the offset as planned.
        assert_eq!(offset_within_turn(-d, &u), -d);
        assert_eq!(offset_within_turn(d, &Command::new(0.98, 0.0)), d);
        assert_eq!(offset_within_turn(d, &Command::new(0.0, 1.0)), d);
        assert_eq!(offset_within_turn(0.3, &u), 0.3);
    }

    #[test]
    fn a_detour_is_drawn_in_ahead_of_a_turn_no_faster_than_its_approach_speed() {
        // paper-part1's plan from a straight stretch into its sharpest left turn, and a 1.5 m
        // detour to the left: tick by tick the bound falls at up to 3 m/s as κ grows.
        let t = 0.01;
        let plan = |i: usize| Command::new(0.98, (1.1 * i as f64 * t).sin());
        let approach = TURN_APPROACH_SPEED * t;
        let horizon = (TURN_LOOKAHEAD / t) as usize;
        let d = 1.5;
        let mut last = None::<f64>;
        let (mut fastest, mut fastest_clamped) = (0.0f64, 0.0f64);
        for k in 0..200 {
            let off = offsets_within_turns([d; 3], |i| plan(k + i), horizon, approach);
            // Never beyond the tick's own bound, never beyond the plan, on its side.
            assert!(off[0] <= offset_within_turn(d, &plan(k)) + 1e-12 && off[0] > 0.0, "{k}: {off:?}");
            // The ticks ahead agree with what the next call computes for them.
            let next = offsets_within_turns([d; 3], |i| plan(k + 1 + i), horizon, approach);
            assert!((next[0] - off[1]).abs() < 1e-12);
            // Drawn in (falling): at most `approach` a tick; tick by tick it fell far faster.
            // (Out of the turn it may widen as fast as the bound rises.)
            if let Some(l) = last {
                fastest = fastest.max(l - off[0]);
                let clamped = offset_within_turn(d, &plan(k - 1)) - offset_within_turn(d, &plan(k));
                fastest_clamped = fastest_clamped.max(clamped);
            }
            last = Some(off[0]);
        }
        assert!(fastest <= approach + 1e-12, "{fastest}");
        assert!(fastest_clamped > 5.0 * approach, "{fastest_clamped}");
        // The other side of the turn, and no detour: as planned.
        assert_eq!(offsets_within_turns([-d; 3], plan, horizon, approach), [-d; 3]);
        assert_eq!(offsets_within_turns([0.0; 3], plan, horizon, approach), [0.0; 3]);
    }

    #[test]
    fn shortest_shift_clears_every_obstacle() {
        let r = 0.9;
        // Nothing in the way: no shift.
        assert_eq!(shortest_shift(&[1.5, -2.0], r, 0.0), 0.0);
        // One obstacle 0.6 m right of the path: 0.3 m left clears it.
        assert!((shortest_shift(&[-0.6], r, 0.0) - 0.3).abs() < 1e-12);
        // The field of issue 12: 0.8 m left and 0.6 m right, 1.4 m apart (less than 2r): the
        // leader cannot pass between them; right of both (−1.5) is shorter than left (+1.7).
        let d = shortest_shift(&[0.8, -0.6], r, 0.0);
        assert!((d + 1.5).abs() < 1e-12, "{d}");
        for y in [0.8, -0.6] {
            assert!((y - d).abs() >= r - 1e-9);
        }
        // A detour already going left stays left while that is at most 0.5 m longer.
        assert!((shortest_shift(&[0.8, -0.6], r, 0.3) - 1.7).abs() < 1e-12);
        assert!((shortest_shift(&[2.0, -0.6], r, 0.3) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn a_decision_reads_back_from_its_name_and_an_unknown_one_is_refused() {
        let m = IoaaMode(IoaaMode::DETOUR | IoaaMode::LOWER_RIGHT);
        let text = serde_json::to_string(&m).unwrap();
        assert_eq!(serde_json::from_str::<IoaaMode>(&text).unwrap(), m);
        let e = serde_json::from_str::<IoaaMode>("\"raise_phi1+sideways\"").unwrap_err();
        assert!(e.to_string().contains("unknown IOAA decision `raise_phi1+sideways`"), "{e}");
    }

    #[test]
    fn mode_display() {
        assert_eq!(IoaaMode(0).to_string(), "nominal");
        assert_eq!(IoaaMode(IoaaMode::DETOUR | IoaaMode::LOWER_RIGHT).to_string(), "detour+lower_phi2");
    }

    #[test]
    fn names_round_trip_and_match_serde() {
        for p in [Part::One, Part::Two, Part::Three, Part::Four, Part::Five] {
            assert_eq!(serde_json::to_value(p).unwrap(), p.as_str());
            assert_eq!(p.as_str().parse::<Part>(), Ok(p));
        }
        for k in [EventKind::Detected, EventKind::Passed] {
            assert_eq!(serde_json::to_value(k).unwrap(), k.as_str());
            assert_eq!(k.as_str().parse::<EventKind>(), Ok(k));
        }
        for bits in 0..32u8 {
            let m = IoaaMode(bits);
            assert_eq!(m.to_string().parse::<IoaaMode>(), Ok(m), "{m}");
        }
        assert_eq!(
            "lower_phi2+raise_phi1".parse::<IoaaMode>(),
            Ok(IoaaMode(IoaaMode::RAISE_LEFT | IoaaMode::LOWER_RIGHT))
        );
        let e = "raise_phi1+sideways".parse::<IoaaMode>().unwrap_err();
        assert_eq!(e.to_string(), "unknown IOAA decision `raise_phi1+sideways`");
        assert!("".parse::<IoaaMode>().is_err());
        assert!("six".parse::<Part>().is_err());
        assert!("Detected".parse::<EventKind>().is_err());
    }
}
