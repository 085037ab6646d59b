//! The Foxglove channels of a run: what `formation view` serves live (the SDK's WebSocket server)
//! and `formation export --mcap` writes (the SDK's MCAP writer). Both feed the same [`Channels`]
//! from the same [`TickView`]s, so a recorded run and a live one have the same topics, schemas
//! and messages, and one layout (`launch/foxglove-layout.json`) opens both.
//!
//! Log time is the run time of the tick a message belongs to (tick · T, in ns from 0), never
//! wall time. In frame `world` (x east, y north, metres):
//!
//! * `/scene` (`foxglove.SceneUpdate`): each robot as an arrow along θ coloured by its state
//!   ([`RobotState`]), its estimate as a translucent ghost arrow, each follower's slot point
//!   p_d, the formation polygon (leader and slot points), and every obstacle with its d_s disc
//!   and its d_r + d_s disc;
//! * `/tf` (`foxglove.FrameTransforms`): `world` → `<robot>` for every robot;
//! * `/robots/<name>/pose` (`foxglove.PoseInFrame`): the true pose;
//! * `/robots/<name>/state` (JSON, `formation.RobotState`): plottable values: true pose,
//!   estimate, slot point, applied command, formation deviation |p − p_d|, estimation error
//!   |p − p̂| and wrap(θ − θ̂), slot l and φ, and the state;
//! * `/formation/shape` (JSON, `formation.Shape`): each follower's slot `{name, l, phi}`;
//! * `/events` (`foxglove.Log`): IOAA events, a robot's state changes (held, lost, braking,
//!   back to ok) and, in an export, the launcher's fault records (kill, stop, exit, restart).

use formation_core::angle::wrap;
use formation_core::faults::FaultKind;
use formation_core::ioaa::{EventKind, IoaaEvent};
use formation_core::scenario::Scenario;
use formation_ipc::messages::Record;
use formation_log::flightlog::{FaultRecord, RowRecord};
use foxglove::schemas::{
    ArrowPrimitive, Color, CylinderPrimitive, FrameTransform, FrameTransforms, LinePrimitive, Log, Point3, Pose,
    PoseInFrame, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3, line_primitive, log,
};
use foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema};
use serde_json::json;
use std::collections::BTreeMap;
use std::sync::Arc;

/// The fixed frame every pose is in.
pub const WORLD: &str = "world";
/// An export writes a scene every this many ticks (20 Hz at T = 10 ms), about the rate the live
/// viewer sends one; every other channel has a message per tick.
pub const SCENE_EVERY: u64 = 5;

/// Run time (s) to nanoseconds; negative or non-finite times become 0.
pub fn nanos(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 { (t * 1e9).round() as u64 } else { 0 }
}

fn stamp(ns: u64) -> Option<Timestamp> {
    Some(Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32))
}

/// A robot's state as its tick's status bits say ([`Record`]'s flags).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotState {
    /// Its command of this tick was applied.
    Ok,
    /// Its command missed the deadline or was rejected: the plant held the last one.
    Held,
    /// The plant counts it as lost (its process died or stopped answering) and brakes it.
    Lost,
    /// A follower whose leader is lost: it comes to a safe stop (the leader-loss rule).
    Braking,
}

impl RobotState {
    /// Robot `i`'s state from the status bits of every robot at one tick.
    pub fn of(status: &[u8], i: usize) -> Self {
        let s = status.get(i).copied().unwrap_or(0);
        if s & Record::LOST != 0 {
            Self::Lost
        } else if i > 0 && status.first().is_some_and(|l| l & Record::LOST != 0) {
            Self::Braking
        } else if s & (Record::MISSED | Record::REJECTED) != 0 {
            Self::Held
        } else {
            Self::Ok
        }
    }

    /// Its name in messages.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::Held => "held",
            Self::Lost => "lost",
            Self::Braking => "braking",
        }
    }

    /// The colour of its arrow: green, amber, red, orange.
    fn color(self, alpha: f64) -> Color {
        let (r, g, b) = match self {
            Self::Ok => (0.15, 0.75, 0.3),
            Self::Held => (0.95, 0.8, 0.1),
            Self::Lost => (0.9, 0.1, 0.1),
            Self::Braking => (1.0, 0.5, 0.0),
        };
        Color { r, g, b, a: alpha }
    }
}

/// One tick of a run, from a live [`Record`] or a flight log's tick frame.
#[derive(Debug, Clone, Copy)]
pub struct TickView<'a> {
    /// Tick k.
    pub tick: u64,
    /// Its run time (s).
    pub t: f64,
    /// One row per robot, leader first.
    pub rows: &'a [RowRecord],
    /// Per robot: [`Record::MISSED`] | [`Record::LOST`] | [`Record::REJECTED`].
    pub status: &'a [u8],
}

/// The rows and status bits of a live record, in the flight log's form (what [`TickView`]
/// borrows); `rows` and `status` are cleared first.
pub fn rows_of(r: &Record, rows: &mut Vec<RowRecord>, status: &mut Vec<u8>) {
    let n = (r.robots as usize).min(r.rows.len());
    rows.clear();
    rows.extend(r.rows[..n].iter().map(|r| {
        let c = &r.command;
        RowRecord { truth: r.truth, estimate: c.estimate, desired: c.desired, command: c.u, l: c.l, phi: c.phi }
    }));
    status.clear();
    status.extend_from_slice(&r.status[..n]);
}

/// Status bits per robot from a flight log's index lists.
pub fn status_of(robots: usize, missed: &[u16], lost: &[u16], rejected: &[u16]) -> Vec<u8> {
    let mut s = vec![0u8; robots];
    for (list, flag) in [(missed, Record::MISSED), (lost, Record::LOST), (rejected, Record::REJECTED)] {
        for &i in list {
            if let Some(b) = s.get_mut(usize::from(i)) {
                *b |= flag;
            }
        }
    }
    s
}

fn number() -> serde_json::Value {
    json!({ "type": "number" })
}

fn json_schema(title: &str, properties: serde_json::Value) -> anyhow::Result<Schema> {
    let s = json!({ "title": title, "type": "object", "properties": properties });
    Ok(Schema::new(title, "jsonschema", serde_json::to_vec(&s)?))
}

fn json_channel(ctx: &Arc<Context>, topic: &str, schema: Schema) -> anyhow::Result<Arc<RawChannel>> {
    Ok(ctx.channel_builder(topic).message_encoding("json").schema(schema).build_raw()?)
}

fn yaw(theta: f64) -> Quaternion {
    let half = theta / 2.0;
    Quaternion { x: 0.0, y: 0.0, z: half.sin(), w: half.cos() }
}

fn pose(x: f64, y: f64, theta: f64) -> Option<Pose> {
    Some(Pose { position: Some(Vector3 { x, y, z: 0.0 }), orientation: Some(yaw(theta)) })
}

fn arrow(p: [f64; 3], color: Color) -> ArrowPrimitive {
    ArrowPrimitive {
        pose: pose(p[0], p[1], p[2]),
        shaft_length: 0.35,
        shaft_diameter: 0.08,
        head_length: 0.2,
        head_diameter: 0.2,
        color: Some(color),
    }
}

fn disc(p: [f64; 2], radius: f64, color: Color) -> CylinderPrimitive {
    CylinderPrimitive {
        pose: pose(p[0], p[1], 0.0),
        size: Some(Vector3 { x: 2.0 * radius, y: 2.0 * radius, z: 0.01 }),
        bottom_scale: 1.0,
        top_scale: 1.0,
        color: Some(color),
    }
}

fn ball(p: [f64; 2], size: f64, color: Color) -> SpherePrimitive {
    SpherePrimitive {
        pose: pose(p[0], p[1], 0.0),
        size: Some(Vector3 { x: size, y: size, z: size }),
        color: Some(color),
    }
}

fn entity(id: String, ns: u64) -> SceneEntity {
    SceneEntity { timestamp: stamp(ns), frame_id: WORLD.to_string(), id, ..Default::default() }
}

/// Counts a message on `topic`.
fn bump(counts: &mut BTreeMap<String, u64>, topic: &str) {
    match counts.get_mut(topic) {
        Some(n) => *n += 1,
        None => {
            counts.insert(topic.to_string(), 1);
        }
    }
}

/// The channels of one run in one foxglove [`Context`] (a WebSocket server's or an MCAP
/// writer's), and what they need to remember between ticks.
pub struct Channels {
    /// The context the channels are in: a channel is closed when its context goes.
    _ctx: Arc<Context>,
    names: Vec<String>,
    obstacles: Vec<[f64; 2]>,
    d_s: f64,
    d_r: f64,
    scene: Channel<SceneUpdate>,
    tf: Channel<FrameTransforms>,
    poses: Vec<Channel<PoseInFrame>>,
    states: Vec<Arc<RawChannel>>,
    shape: Arc<RawChannel>,
    events: Channel<Log>,
    /// The state of each robot at the last tick, for the state-change events.
    last_state: Vec<RobotState>,
    counts: BTreeMap<String, u64>,
}

impl Channels {
    /// Creates the channels of `scenario`'s robots and obstacles in `ctx`.
    pub fn new(ctx: &Arc<Context>, scenario: &Scenario) -> anyhow::Result<Self> {
        let names = scenario.robot_names();
        let state_schema = json_schema(
            "formation.RobotState",
            json!({
                "tick": { "type": "integer" }, "t": number(), "state": { "type": "string" },
                "x": number(), "y": number(), "theta": number(),
                "x_hat": number(), "y_hat": number(), "theta_hat": number(),
                "x_d": number(), "y_d": number(), "v": number(), "omega": number(),
                "deviation": number(), "estimation_error": number(), "heading_error": number(),
                "l": number(), "phi": number(),
            }),
        )?;
        let slot = json!({ "type": "object", "properties": {
            "name": { "type": "string" }, "l": number(), "phi": number() } });
        let shape_schema = json_schema("formation.Shape", json!({ "followers": { "type": "array", "items": slot } }))?;
        let mut poses = Vec::new();
        let mut states = Vec::new();
        for name in &names {
            poses.push(ctx.channel_builder(format!("/robots/{name}/pose")).build::<PoseInFrame>());
            states.push(json_channel(ctx, &format!("/robots/{name}/state"), state_schema.clone())?);
        }
        Ok(Self {
            _ctx: ctx.clone(),
            last_state: vec![RobotState::Ok; names.len()],
            names,
            obstacles: scenario.obstacles.iter().map(|o| o.position).collect(),
            d_s: scenario.ioaa.d_s,
            d_r: scenario.ioaa.d_r,
            scene: ctx.channel_builder("/scene").build::<SceneUpdate>(),
            tf: ctx.channel_builder("/tf").build::<FrameTransforms>(),
            poses,
            states,
            shape: json_channel(ctx, "/formation/shape", shape_schema)?,
            events: ctx.channel_builder("/events").build::<Log>(),
            counts: BTreeMap::new(),
        })
    }

    /// Messages logged per topic so far.
    pub fn counts(&self) -> &BTreeMap<String, u64> {
        &self.counts
    }

    fn count(&mut self, topic: &str) {
        bump(&mut self.counts, topic);
    }

    /// Logs one tick on every channel but the scene: transforms, poses, states, shape, and the
    /// robots' state changes.
    pub fn tick(&mut self, k: &TickView<'_>) -> anyhow::Result<()> {
        let ns = nanos(k.t);
        let n = k.rows.len().min(self.names.len());
        let mut transforms = Vec::with_capacity(n);
        for (i, row) in k.rows[..n].iter().enumerate() {
            let [x, y, theta] = row.truth;
            let name = self.names[i].as_str();
            transforms.push(FrameTransform {
                timestamp: stamp(ns),
                parent_frame_id: WORLD.to_string(),
                child_frame_id: name.to_string(),
                translation: Some(Vector3 { x, y, z: 0.0 }),
                rotation: Some(yaw(theta)),
            });
            let msg = PoseInFrame { timestamp: stamp(ns), frame_id: WORLD.to_string(), pose: pose(x, y, theta) };
            self.poses[i].log_with_meta(&msg, PartialMetadata::with_log_time(ns));
            let state = RobotState::of(k.status, i);
            let [xh, yh, th] = row.estimate;
            let msg = json!({
                "tick": k.tick, "t": k.t, "state": state.as_str(),
                "x": x, "y": y, "theta": theta, "x_hat": xh, "y_hat": yh, "theta_hat": th,
                "x_d": row.desired[0], "y_d": row.desired[1], "v": row.command[0], "omega": row.command[1],
                "deviation": row.deviation(), "estimation_error": (x - xh).hypot(y - yh),
                "heading_error": wrap(theta - th), "l": row.l, "phi": row.phi,
            });
            self.states[i].log_with_meta(&serde_json::to_vec(&msg)?, PartialMetadata::with_log_time(ns));
            bump(&mut self.counts, self.states[i].topic());
            bump(&mut self.counts, self.poses[i].topic());
            if state != self.last_state[i] {
                let (level, what) = match state {
                    RobotState::Ok => (log::Level::Info, "back to ok".to_string()),
                    RobotState::Held => (log::Level::Warning, "command held (missed or rejected)".to_string()),
                    RobotState::Lost => (log::Level::Error, "lost: the plant brakes it".to_string()),
                    RobotState::Braking => {
                        (log::Level::Warning, format!("braking: its leader {} is lost", self.names[0]))
                    }
                };
                let message = format!("t = {:.2} s: {name} {what}", k.t);
                self.event(ns, level, "robot", message);
                self.last_state[i] = state;
            }
        }
        self.tf.log_with_meta(&FrameTransforms { transforms }, PartialMetadata::with_log_time(ns));
        self.count("/tf");
        let followers: Vec<_> = k.rows[..n]
            .iter()
            .zip(&self.names)
            .skip(1)
            .map(|(r, name)| json!({ "name": name, "l": r.l, "phi": r.phi }))
            .collect();
        self.shape.log_with_meta(
            &serde_json::to_vec(&json!({ "followers": followers }))?,
            PartialMetadata::with_log_time(ns),
        );
        self.count("/formation/shape");
        Ok(())
    }

    /// Logs the scene of one tick.
    pub fn scene(&mut self, k: &TickView<'_>) {
        let ns = nanos(k.t);
        let update = self.scene_update(k, ns);
        self.scene.log_with_meta(&update, PartialMetadata::with_log_time(ns));
        self.count("/scene");
    }

    /// The scene of one tick.
    fn scene_update(&self, k: &TickView<'_>, ns: u64) -> SceneUpdate {
        let n = k.rows.len().min(self.names.len());
        let mut entities = Vec::new();
        for (i, row) in k.rows[..n].iter().enumerate() {
            let name = &self.names[i];
            let state = RobotState::of(k.status, i);
            let mut e = entity(format!("robot/{name}"), ns);
            e.arrows.push(arrow(row.truth, state.color(1.0)));
            e.spheres.push(ball([row.truth[0], row.truth[1]], 2.0 * self.d_r, state.color(0.35)));
            e.metadata.push(foxglove::schemas::KeyValuePair { key: "state".into(), value: state.as_str().into() });
            entities.push(e);
            let mut ghost = entity(format!("estimate/{name}"), ns);
            ghost.arrows.push(arrow(row.estimate, Color { r: 0.6, g: 0.6, b: 0.9, a: 0.4 }));
            entities.push(ghost);
            if i > 0 {
                let mut slot = entity(format!("slot/{name}"), ns);
                slot.spheres.push(ball(row.desired, 0.12, Color { r: 0.3, g: 0.5, b: 1.0, a: 0.8 }));
                entities.push(slot);
            }
        }
        if n > 1 {
            let mut polygon = entity("formation".to_string(), ns);
            let leader = k.rows[0].truth;
            let points = std::iter::once([leader[0], leader[1]])
                .chain(k.rows[1..n].iter().map(|r| r.desired))
                .map(|[x, y]| Point3 { x, y, z: 0.0 })
                .collect();
            polygon.lines.push(LinePrimitive {
                r#type: line_primitive::Type::LineLoop as i32,
                thickness: 0.03,
                points,
                color: Some(Color { r: 0.3, g: 0.5, b: 1.0, a: 0.8 }),
                ..Default::default()
            });
            entities.push(polygon);
        }
        for (j, &p) in self.obstacles.iter().enumerate() {
            let mut e = entity(format!("obstacle/{j}"), ns);
            e.spheres.push(ball(p, 0.15, Color { r: 0.2, g: 0.2, b: 0.2, a: 1.0 }));
            e.cylinders.push(disc(p, self.d_s, Color { r: 0.9, g: 0.2, b: 0.2, a: 0.35 }));
            e.cylinders.push(disc(p, self.d_r + self.d_s, Color { r: 0.95, g: 0.6, b: 0.1, a: 0.15 }));
            entities.push(e);
        }
        SceneUpdate { deletions: Vec::new(), entities }
    }

    fn event(&mut self, ns: u64, level: log::Level, name: &str, message: String) {
        let msg =
            Log { timestamp: stamp(ns), level: level as i32, message, name: name.to_string(), ..Default::default() };
        self.events.log_with_meta(&msg, PartialMetadata::with_log_time(ns));
        self.count("/events");
    }

    /// Logs an IOAA event at run time `t`.
    pub fn ioaa(&mut self, e: &IoaaEvent, t: f64) {
        let what = match e.kind {
            EventKind::Detected => "detected",
            EventKind::Passed => "passed",
        };
        let l_d = e.l_d.map_or(String::new(), |l| format!(", l_d = {l:.3} m"));
        let message = format!(
            "t = {t:.2} s: obstacle {} {what} in part {} (y = {:.3} m{l_d}); IOAA: {}",
            e.obstacle,
            e.part.as_str(),
            e.y,
            e.decision
        );
        self.event(nanos(t), log::Level::Info, "ioaa", message);
    }

    /// Logs one of the launcher's fault records (at its run time).
    pub fn fault(&mut self, f: &FaultRecord) {
        let level = match f.kind {
            FaultKind::Restart | FaultKind::Cont => log::Level::Info,
            _ => log::Level::Warning,
        };
        self.event(nanos(f.at), level, "fault", format!("t = {:.2} s: {} {}", f.at, f.robot, f.kind.as_str()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_state_follows_the_status_bits_and_a_lost_leader_brakes_the_followers() {
        let ok = [0, 0, 0];
        assert_eq!(RobotState::of(&ok, 1), RobotState::Ok);
        let s = [0, Record::MISSED, Record::REJECTED];
        assert_eq!((RobotState::of(&s, 1), RobotState::of(&s, 2)), (RobotState::Held, RobotState::Held));
        let s = [Record::LOST, 0, Record::LOST];
        assert_eq!(
            (RobotState::of(&s, 0), RobotState::of(&s, 1), RobotState::of(&s, 2)),
            (RobotState::Lost, RobotState::Braking, RobotState::Lost)
        );
        assert_eq!(
            status_of(3, &[1], &[0, 2], &[2]),
            vec![Record::LOST, Record::MISSED, Record::LOST | Record::REJECTED]
        );
    }

    /// The layout in the repository plots only fields the state channel has, of robots a
    /// paper scenario has, and shows the scene and event topics.
    #[test]
    fn the_foxglove_layout_plots_fields_the_channels_have() {
        let layout: serde_json::Value =
            serde_json::from_str(include_str!("../foxglove-layout.json")).expect("the layout is JSON");
        let ctx = Context::new();
        let scenario = Scenario::load("paper-part3", &[]).expect("embedded scenario");
        let channels = Channels::new(&ctx, &scenario).expect("channels");
        let state = ctx.get_channel_by_topic("/robots/f1/state").expect("the state channel");
        let schema: serde_json::Value = serde_json::from_slice(&state.schema().expect("a schema").data).expect("JSON");
        let mut paths = 0;
        for (id, config) in layout["configById"].as_object().expect("panels") {
            for p in config["paths"].as_array().into_iter().flatten() {
                let value = p["value"].as_str().expect("a path");
                let (topic, field) = value.split_once('.').expect("topic.field");
                assert!(ctx.get_channel_by_topic(topic).is_some(), "{id}: {topic} is no channel");
                assert!(schema["properties"].get(field).is_some(), "{id}: {field} is not in the state schema");
                paths += 1;
            }
        }
        assert!(paths >= 6, "{paths} plotted paths");
        assert_eq!(layout["configById"]["RosOut!events"]["topicToRender"], "/events");
        assert!(layout["configById"]["3D!scene"]["topics"].get("/scene").is_some());
        assert_eq!(channels.names, ["leader", "f1", "f2"]);
    }
}
