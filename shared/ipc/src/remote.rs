//! What crosses hosts: the bridge's messages on Zenoh and their checks.
//!
//! Each Zenoh sample carries one [`Envelope`] encoded with [`formation_log::codec`]: a magic number, the
//! wire version, the run id and one [`Body`]. Bodies carry only the rows in use (a measurement
//! of 3 robots is ~200 bytes, not the 129-row shared-memory payload). A receiver accepts a sample
//! only if it is at most [`MAX_WIRE_BYTES`], decodes completely, has this version and run id,
//! arrived under the key its body belongs to, and its rows fit the payloads; anything else is
//! dropped and counted by [`DropReason`].

use crate::messages::{
    CommandWire, EventWire, LeaderEvents, LeaderState, MAX_ROBOTS, Measurement, Reading, Scan, SlotWire,
};
use crate::transport::Topic;
use formation_core::scenario::MAX_FOLLOWERS;
use formation_core::sensor::MAX_OBSTACLES;
use serde::{Deserialize, Serialize};

/// "FMZ1".
pub const MAGIC: u32 = 0x464d_5a31;
/// Bumped whenever a [`Body`] changes.
pub const WIRE_VERSION: u16 = 3;
/// Largest sample accepted (a full 129-robot scan with 32 readings each is ~130 kB).
pub const MAX_WIRE_BYTES: usize = 256 * 1024;

/// One sample on Zenoh.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    /// [`MAGIC`].
    pub magic: u32,
    /// [`WIRE_VERSION`].
    pub version: u16,
    /// The run this belongs to.
    pub run_id: String,
    /// The message.
    pub body: Body,
}

/// The messages that cross hosts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Body {
    /// plant → robots.
    Measurement {
        /// Tick k.
        tick: u64,
        /// Q_k per robot.
        z: Vec<[f64; 3]>,
        /// Lost flags per robot.
        lost: Vec<u8>,
        /// Applied command per robot.
        applied: Vec<[f64; 2]>,
        /// Tracked point per robot.
        tracked: Vec<[f64; 2]>,
    },
    /// sensor → robots: per robot, its readings.
    Scan {
        /// Tick k.
        tick: u64,
        /// Per robot: (obstacle id, relative state).
        readings: Vec<Vec<(u32, [f64; 3])>>,
    },
    /// leader → followers.
    Leader {
        /// Tick k.
        tick: u64,
        /// IOAA mode flags.
        mode: u8,
        /// Gain fallback flag.
        gain_fallback: u8,
        /// z, estimate, u, u_next, reference.
        z: [f64; 3],
        /// The leader's estimate.
        estimate: [f64; 3],
        /// u_l,k.
        u: [f64; 2],
        /// u_l,k+1.
        u_next: [f64; 2],
        /// Reference point.
        reference: [f64; 2],
        /// σ, the pace of the reference.
        pace: f64,
        /// Slots in use: l, l_rate, phi, phi_rate, target_l, target_phi.
        slots: Vec<[f64; 6]>,
    },
    /// leader → recorder.
    LeaderEvents {
        /// Tick k.
        tick: u64,
        /// (obstacle, kind, part, decision, has_l_d, y, l_d).
        events: Vec<(u32, u8, u8, u8, u8, f64, f64)>,
        /// Δu''.
        du: [f64; 2],
        /// λ in use.
        lambda: Vec<f64>,
    },
    /// robot → plant.
    Command {
        /// Tick k.
        tick: u64,
        /// Robot index.
        robot: u32,
        /// Gain fallback flag.
        gain_fallback: u32,
        /// u_k.
        u: [f64; 2],
        /// Estimate of itself.
        estimate: [f64; 3],
        /// Desired point.
        desired: [f64; 2],
        /// Slot l.
        l: f64,
        /// Slot φ.
        phi: f64,
    },
}

/// Why a sample was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum DropReason {
    /// Larger than [`MAX_WIRE_BYTES`].
    Size,
    /// Not decodable, or bytes left over.
    Decode,
    /// Wrong magic or version.
    Version,
    /// Another run's.
    RunId,
    /// A key this bridge does not read, or a body that does not belong under its key.
    Key,
    /// Rows beyond what the payloads hold, or a robot index that is not the key's.
    Content,
}

impl DropReason {
    /// All reasons, for reports.
    pub const ALL: [DropReason; 6] = [
        DropReason::Size,
        DropReason::Decode,
        DropReason::Version,
        DropReason::RunId,
        DropReason::Key,
        DropReason::Content,
    ];

    /// A short name.
    pub fn as_str(self) -> &'static str {
        match self {
            DropReason::Size => "size",
            DropReason::Decode => "decode",
            DropReason::Version => "version",
            DropReason::RunId => "run_id",
            DropReason::Key => "key",
            DropReason::Content => "content",
        }
    }
}

/// The Zenoh key of `topic` in run `run_id`: `formation/<run id>/<topic>`.
pub fn key(run_id: &str, topic: &Topic) -> String {
    let name = topic.name();
    format!("formation/{run_id}/{}", name.strip_prefix("formation/").unwrap_or(&name))
}

/// The key of the liveliness token of one bridge instance (a restarted bridge is another
/// instance: its predecessor's token may outlive it until the Zenoh lease expires).
pub fn alive_key(run_id: &str, host: &str, instance: &str) -> String {
    format!("formation/{run_id}/alive/{host}/{instance}")
}

/// The key of the liveliness token that says a process is up (ready) on its host, declared
/// by bridge instance `instance`.
pub fn ready_key(run_id: &str, process: &str, instance: &str) -> String {
    format!("formation/{run_id}/ready/{process}/{instance}")
}

/// The name (process or host) and the instance of a liveliness key made by [`alive_key`] or
/// [`ready_key`].
pub fn token_parts(key: &str) -> Option<(&str, &str)> {
    let mut it = key.rsplitn(3, '/');
    let instance = it.next()?;
    let name = it.next()?;
    it.next()?;
    Some((name, instance))
}

/// The key the main host's bridge puts to when the run is over.
pub fn done_key(run_id: &str) -> String {
    format!("formation/{run_id}/done")
}

/// A message that can cross hosts.
pub trait Remote: Sized {
    /// Its wire form.
    fn to_body(&self) -> Body;
    /// Back into the shared-memory payload `into`; false if the body is not of this type or
    /// does not fit.
    fn from_body(body: &Body, into: &mut Self) -> bool;
}

fn fits<T>(v: &[T], max: usize) -> bool {
    v.len() <= max
}

impl Remote for Measurement {
    fn to_body(&self) -> Body {
        let n = (self.robots as usize).min(MAX_ROBOTS);
        Body::Measurement {
            tick: self.tick,
            z: self.z[..n].to_vec(),
            lost: self.lost[..n].to_vec(),
            applied: self.applied[..n].to_vec(),
            tracked: self.tracked[..n].to_vec(),
        }
    }
    fn from_body(body: &Body, m: &mut Self) -> bool {
        let Body::Measurement { tick, z, lost, applied, tracked } = body else { return false };
        if !fits(z, MAX_ROBOTS) || lost.len() != z.len() || applied.len() != z.len() || tracked.len() != z.len() {
            return false;
        }
        *m = Measurement::ZERO;
        m.tick = *tick;
        m.robots = z.len() as u32;
        m.z[..z.len()].copy_from_slice(z);
        m.lost[..z.len()].copy_from_slice(lost);
        m.applied[..z.len()].copy_from_slice(applied);
        m.tracked[..z.len()].copy_from_slice(tracked);
        true
    }
}

impl Remote for Scan {
    fn to_body(&self) -> Body {
        let n = (self.robots as usize).min(MAX_ROBOTS);
        Body::Scan {
            tick: self.tick,
            readings: (0..n)
                .map(|r| {
                    let c = (self.counts[r] as usize).min(MAX_OBSTACLES);
                    self.readings[r][..c].iter().map(|x| (x.id, x.rel)).collect()
                })
                .collect(),
        }
    }
    fn from_body(body: &Body, s: &mut Self) -> bool {
        let Body::Scan { tick, readings } = body else { return false };
        if !fits(readings, MAX_ROBOTS) || readings.iter().any(|r| !fits(r, MAX_OBSTACLES)) {
            return false;
        }
        *s = Scan::ZERO;
        s.tick = *tick;
        s.robots = readings.len() as u32;
        for (r, rs) in readings.iter().enumerate() {
            s.counts[r] = rs.len() as u32;
            for (i, (id, rel)) in rs.iter().enumerate() {
                s.readings[r][i] = Reading { id: *id, reserved: 0, rel: *rel };
            }
        }
        true
    }
}

impl Remote for LeaderState {
    fn to_body(&self) -> Body {
        let n = (self.followers as usize).min(MAX_FOLLOWERS);
        Body::Leader {
            tick: self.tick,
            mode: self.mode,
            gain_fallback: self.gain_fallback,
            z: self.z,
            estimate: self.estimate,
            u: self.u,
            u_next: self.u_next,
            reference: self.reference,
            pace: self.pace,
            slots: self.slots[..n]
                .iter()
                .map(|s| [s.l, s.l_rate, s.phi, s.phi_rate, s.target_l, s.target_phi])
                .collect(),
        }
    }
    fn from_body(body: &Body, l: &mut Self) -> bool {
        let Body::Leader { tick, mode, gain_fallback, z, estimate, u, u_next, reference, pace, slots } = body else {
            return false;
        };
        if !fits(slots, MAX_FOLLOWERS) {
            return false;
        }
        *l = LeaderState::ZERO;
        l.tick = *tick;
        l.followers = slots.len() as u32;
        l.mode = *mode;
        l.gain_fallback = *gain_fallback;
        l.z = *z;
        l.estimate = *estimate;
        l.u = *u;
        l.u_next = *u_next;
        l.reference = *reference;
        l.pace = *pace;
        for (i, s) in slots.iter().enumerate() {
            l.slots[i] =
                SlotWire { l: s[0], l_rate: s[1], phi: s[2], phi_rate: s[3], target_l: s[4], target_phi: s[5] };
        }
        true
    }
}

impl Remote for LeaderEvents {
    fn to_body(&self) -> Body {
        let n = (self.events as usize).min(MAX_OBSTACLES);
        Body::LeaderEvents {
            tick: self.tick,
            events: self.event[..n]
                .iter()
                .map(|e| (e.obstacle, e.kind, e.part, e.decision, e.has_l_d, e.y, e.l_d))
                .collect(),
            du: self.du,
            lambda: self.lambda[..(self.lambdas as usize).min(3)].to_vec(),
        }
    }
    fn from_body(body: &Body, ev: &mut Self) -> bool {
        let Body::LeaderEvents { tick, events, du, lambda } = body else { return false };
        if !fits(events, MAX_OBSTACLES) || !fits(lambda, 3) {
            return false;
        }
        *ev = LeaderEvents::ZERO;
        ev.tick = *tick;
        ev.events = events.len() as u32;
        for (i, e) in events.iter().enumerate() {
            ev.event[i] =
                EventWire { obstacle: e.0, kind: e.1, part: e.2, decision: e.3, has_l_d: e.4, y: e.5, l_d: e.6 };
        }
        ev.du = *du;
        ev.lambdas = lambda.len() as u32;
        ev.lambda[..lambda.len()].copy_from_slice(lambda);
        true
    }
}

impl Remote for CommandWire {
    fn to_body(&self) -> Body {
        Body::Command {
            tick: self.tick,
            robot: self.robot,
            gain_fallback: self.gain_fallback,
            u: self.u,
            estimate: self.estimate,
            desired: self.desired,
            l: self.l,
            phi: self.phi,
        }
    }
    fn from_body(body: &Body, c: &mut Self) -> bool {
        let Body::Command { tick, robot, gain_fallback, u, estimate, desired, l, phi } = body else { return false };
        if *robot as usize >= MAX_ROBOTS {
            return false;
        }
        *c = CommandWire {
            tick: *tick,
            robot: *robot,
            gain_fallback: *gain_fallback,
            u: *u,
            estimate: *estimate,
            desired: *desired,
            l: *l,
            phi: *phi,
        };
        true
    }
}

/// Encodes `msg` of run `run_id` for Zenoh.
pub fn encode<T: Remote>(run_id: &str, msg: &T, out: &mut Vec<u8>) -> Result<(), formation_log::codec::CodecError> {
    out.clear();
    let env = Envelope { magic: MAGIC, version: WIRE_VERSION, run_id: run_id.to_string(), body: msg.to_body() };
    formation_log::codec::encode_into(&env, out).map(|_| ())
}

/// Checks a sample that arrived for `topic` of run `run_id` and decodes it into `into`.
pub fn decode<T: Remote>(run_id: &str, topic: &Topic, bytes: &[u8], into: &mut T) -> Result<(), DropReason> {
    if bytes.len() > MAX_WIRE_BYTES {
        return Err(DropReason::Size);
    }
    let (env, used): (Envelope, usize) = formation_log::codec::decode(bytes).map_err(|_| DropReason::Decode)?;
    if used != bytes.len() {
        return Err(DropReason::Decode);
    }
    if env.magic != MAGIC || env.version != WIRE_VERSION {
        return Err(DropReason::Version);
    }
    if env.run_id != run_id {
        return Err(DropReason::RunId);
    }
    let belongs = matches!(
        (&env.body, topic),
        (Body::Measurement { .. }, Topic::Measurement)
            | (Body::Scan { .. }, Topic::Scan)
            | (Body::Leader { .. }, Topic::Leader)
            | (Body::LeaderEvents { .. }, Topic::LeaderEvents)
            | (Body::Command { .. }, Topic::Command(_))
    );
    if !belongs {
        return Err(DropReason::Key);
    }
    if T::from_body(&env.body, into) { Ok(()) } else { Err(DropReason::Content) }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn measurement() -> Measurement {
        let mut m = Measurement::ZERO;
        m.tick = 42;
        m.robots = 3;
        for r in 0..3 {
            m.z[r] = [r as f64, -(r as f64), 0.5];
            m.applied[r] = [1.0, 0.1 * r as f64];
            m.tracked[r] = [2.0 * r as f64, 0.25];
        }
        m.lost[2] = 1;
        m
    }

    #[test]
    fn every_message_survives_the_trip() {
        let mut buf = Vec::new();
        let m = measurement();
        encode("r1", &m, &mut buf).unwrap();
        assert!(buf.len() < 300, "{} bytes", buf.len());
        let mut back = Measurement::ZERO;
        decode("r1", &Topic::Measurement, &buf, &mut back).unwrap();
        assert_eq!(
            (back.tick, back.robots, back.z, back.lost, back.applied),
            (m.tick, m.robots, m.z, m.lost, m.applied)
        );

        let mut s = Scan::ZERO;
        s.tick = 7;
        s.robots = 2;
        s.counts[1] = 2;
        s.readings[1][1] = Reading { id: 3, reserved: 0, rel: [1.0, 2.0, 3.0] };
        encode("r1", &s, &mut buf).unwrap();
        let mut sb = Scan::ZERO;
        decode("r1", &Topic::Scan, &buf, &mut sb).unwrap();
        assert_eq!((sb.tick, sb.robots, sb.counts, sb.readings[1][1].rel), (7, 2, s.counts, [1.0, 2.0, 3.0]));

        let mut l = LeaderState::ZERO;
        l.tick = 9;
        l.followers = 2;
        l.slots[1].target_phi = 4.0;
        l.u_next = [1.0, -0.5];
        l.pace = 0.3;
        encode("r1", &l, &mut buf).unwrap();
        let mut lb = LeaderState::ZERO;
        decode("r1", &Topic::Leader, &buf, &mut lb).unwrap();
        assert_eq!((lb.tick, lb.followers, lb.slots[1], lb.u_next, lb.pace), (9, 2, l.slots[1], l.u_next, 0.3));

        let c = CommandWire {
            tick: 5,
            robot: 2,
            gain_fallback: 0,
            u: [0.5, 0.1],
            estimate: [1.0; 3],
            desired: [2.0; 2],
            l: 1.0,
            phi: 4.0,
        };
        encode("r1", &c, &mut buf).unwrap();
        let mut cb = CommandWire::zero(0);
        decode("r1", &Topic::Command("f2".into()), &buf, &mut cb).unwrap();
        assert_eq!(cb, c);

        let mut e = LeaderEvents::ZERO;
        e.tick = 3;
        e.events = 1;
        e.event[0].y = 0.25;
        e.lambdas = 3;
        e.lambda = [1.0, 2.0, 3.0];
        encode("r1", &e, &mut buf).unwrap();
        let mut eb = LeaderEvents::ZERO;
        decode("r1", &Topic::LeaderEvents, &buf, &mut eb).unwrap();
        assert_eq!((eb.tick, eb.events, eb.event[0].y, eb.lambda), (3, 1, 0.25, [1.0, 2.0, 3.0]));
    }

    #[test]
    fn bad_samples_are_dropped_for_their_reason() {
        let mut buf = Vec::new();
        encode("r1", &measurement(), &mut buf).unwrap();
        let mut m = Measurement::ZERO;
        assert_eq!(decode("r2", &Topic::Measurement, &buf, &mut m), Err(DropReason::RunId));
        assert_eq!(decode("r1", &Topic::Leader, &buf, &mut m), Err(DropReason::Key));
        assert_eq!(decode("r1", &Topic::Measurement, &buf[..buf.len() - 1], &mut m), Err(DropReason::Decode));
        let mut longer = buf.clone();
        longer.push(0);
        assert_eq!(decode("r1", &Topic::Measurement, &longer, &mut m), Err(DropReason::Decode));
        assert_eq!(decode("r1", &Topic::Measurement, &vec![0; MAX_WIRE_BYTES + 1], &mut m), Err(DropReason::Size));
        assert_eq!(decode("r1", &Topic::Measurement, b"hello", &mut m), Err(DropReason::Decode));
        // Another version of the wire.
        let env =
            Envelope { magic: MAGIC, version: WIRE_VERSION + 1, run_id: "r1".into(), body: measurement().to_body() };
        let mut other = Vec::new();
        formation_log::codec::encode_into(&env, &mut other).unwrap();
        assert_eq!(decode("r1", &Topic::Measurement, &other, &mut m), Err(DropReason::Version));
        // More rows than the payload holds.
        let env = Envelope {
            magic: MAGIC,
            version: WIRE_VERSION,
            run_id: "r1".into(),
            body: Body::Measurement {
                tick: 1,
                z: vec![[0.0; 3]; MAX_ROBOTS + 1],
                lost: vec![0; MAX_ROBOTS + 1],
                applied: vec![[0.0; 2]; MAX_ROBOTS + 1],
                tracked: vec![[0.0; 2]; MAX_ROBOTS + 1],
            },
        };
        other.clear();
        formation_log::codec::encode_into(&env, &mut other).unwrap();
        assert_eq!(decode("r1", &Topic::Measurement, &other, &mut m), Err(DropReason::Content));
    }

    #[test]
    fn keys_name_the_run_and_the_topic() {
        assert_eq!(key("r1", &Topic::Measurement), "formation/r1/measurement");
        assert_eq!(key("r1", &Topic::Command("f2".into())), "formation/r1/command/f2");
        assert_eq!(ready_key("r1", "f2", "z1"), "formation/r1/ready/f2/z1");
        assert_eq!(token_parts(&alive_key("r1", "b", "z2")), Some(("b", "z2")));
        assert_eq!(token_parts("x"), None);
    }
}
