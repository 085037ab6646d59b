//! `formation export --mcap`: a flight log as an MCAP file that Foxglove opens.
//!
//! Every channel carries JSON messages (message encoding `json`) described by a JSON Schema
//! (schema encoding `jsonschema`). Log time and publish time are both the run time of the tick
//! the message belongs to, in nanoseconds:
//!
//! * `/robots/<name>/pose`: the true pose, as a `foxglove.PoseInFrame` (frame `world`, yaw as a
//!   quaternion) with plain `x`, `y`, `theta` beside it for plotting;
//! * `/robots/<name>/estimate`: the robot's own estimate `{x, y, theta}`;
//! * `/robots/<name>/command`: the applied command `{v, omega}`;
//! * `/formation/shape`: every tick, each follower's slot `{name, l, phi}`;
//! * `/ioaa/events`: the IOAA records, at their tick's time;
//! * `/obstacles`: the scenario's obstacle positions, once, at t = 0.

use anyhow::Context;
use formation_core::scenario::Scenario;
use formation_log::flightlog::{LogContents, LogRecord};
use mcap::records::MessageHeader;
use serde::Serialize;
use serde_json::json;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// Run time (s) to MCAP time (ns); negative or non-finite times become 0.
fn nanos(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 { (t * 1e9).round() as u64 } else { 0 }
}

fn number() -> serde_json::Value {
    json!({ "type": "number" })
}

fn object(title: &str, properties: serde_json::Value) -> serde_json::Value {
    json!({ "title": title, "type": "object", "properties": properties })
}

fn pose_schema() -> serde_json::Value {
    let xyz = |extra: Option<&str>| {
        let mut p = serde_json::Map::new();
        for k in ["x", "y", "z"].into_iter().chain(extra) {
            p.insert(k.to_string(), number());
        }
        json!({ "type": "object", "properties": p })
    };
    object(
        "foxglove.PoseInFrame",
        json!({
            "timestamp": { "type": "object", "properties": {
                "sec": { "type": "integer" }, "nsec": { "type": "integer" } } },
            "frame_id": { "type": "string" },
            "pose": { "type": "object", "properties": { "position": xyz(None), "orientation": xyz(Some("w")) } },
            "x": number(), "y": number(), "theta": number(),
        }),
    )
}

/// One MCAP channel: its id and the sequence number of its next message.
struct Channel {
    id: u16,
    sequence: u32,
}

/// An MCAP writer that hands out channels and writes serialisable messages to them.
struct Out {
    writer: mcap::Writer<BufWriter<File>>,
}

impl Out {
    fn channel(&mut self, topic: &str, schema_name: &str, schema: &serde_json::Value) -> anyhow::Result<Channel> {
        let data = serde_json::to_vec(schema)?;
        let schema_id = self.writer.add_schema(schema_name, "jsonschema", &data)?;
        let id = self.writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
        Ok(Channel { id, sequence: 0 })
    }

    fn write(&mut self, ch: &mut Channel, time: u64, msg: &impl Serialize) -> anyhow::Result<()> {
        let data = serde_json::to_vec(msg)?;
        let header = MessageHeader { channel_id: ch.id, sequence: ch.sequence, log_time: time, publish_time: time };
        ch.sequence += 1;
        self.writer.write_to_known_channel(&header, &data)?;
        Ok(())
    }
}

/// What [`export_mcap`] wrote: messages per topic, in topic order.
pub type TopicCounts = BTreeMap<String, u64>;

/// Writes the log as an MCAP file at `path` (see the module documentation for the channels).
/// Fails if the log has no header, its scenario does not parse, or the file cannot be written.
pub fn export_mcap(contents: &LogContents, path: &Path) -> anyhow::Result<TopicCounts> {
    let header = contents.header.as_ref().context("the log has no header")?;
    let scenario =
        Scenario::from_toml(&header.scenario_toml, "flight log", &[]).context("the log's scenario does not parse")?;
    let file = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let writer =
        mcap::WriteOptions::new().compression(None).profile("").create(BufWriter::with_capacity(1 << 20, file))?;
    let mut out = Out { writer };
    out.writer.write_metadata(&mcap::records::Metadata {
        name: "formation".to_string(),
        metadata: BTreeMap::from([
            ("run_id".to_string(), header.run_id.clone()),
            ("mode".to_string(), format!("{:?}", header.mode)),
            ("scenario".to_string(), scenario.name.clone()),
            ("robots".to_string(), header.robots.join(",")),
            ("started_unix_ms".to_string(), header.started_unix_ms.to_string()),
        ]),
    })?;

    let xyt = object("formation.Pose2D", json!({ "x": number(), "y": number(), "theta": number() }));
    let command = object("formation.Command", json!({ "v": number(), "omega": number() }));
    let mut robots = Vec::new();
    for name in &header.robots {
        let pose = out.channel(&format!("/robots/{name}/pose"), "foxglove.PoseInFrame", &pose_schema())?;
        let estimate = out.channel(&format!("/robots/{name}/estimate"), "formation.Pose2D", &xyt)?;
        let cmd = out.channel(&format!("/robots/{name}/command"), "formation.Command", &command)?;
        robots.push((pose, estimate, cmd));
    }
    let point = object("formation.Point2", json!({ "x": number(), "y": number() }));
    let mut obstacles = out.channel(
        "/obstacles",
        "formation.Obstacles",
        &object("formation.Obstacles", json!({ "points": { "type": "array", "items": point } })),
    )?;
    let slot = object("formation.Slot", json!({ "name": { "type": "string" }, "l": number(), "phi": number() }));
    let mut shape = out.channel(
        "/formation/shape",
        "formation.Shape",
        &object("formation.Shape", json!({ "followers": { "type": "array", "items": slot } })),
    )?;
    let mut ioaa = out.channel(
        "/ioaa/events",
        "formation.IoaaEvent",
        &object(
            "formation.IoaaEvent",
            json!({
                "tick": { "type": "integer" }, "obstacle": { "type": "integer" },
                "kind": { "type": "string" }, "part": { "type": "string" }, "y": number(),
                "l_d": { "type": ["number", "null"] }, "decision": { "type": "string" },
            }),
        ),
    )?;

    let points: Vec<_> = scenario.obstacles.iter().map(|o| json!({ "x": o.position[0], "y": o.position[1] })).collect();
    out.write(&mut obstacles, 0, &json!({ "points": points }))?;

    // The IOAA records carry a tick number, the tick records its time.
    let tick_time: HashMap<u64, u64> = contents.ticks().map(|t| (t.tick, nanos(t.t))).collect();
    let mut last = 0;
    for record in &contents.records {
        match record {
            LogRecord::Tick(tick) => {
                let time = nanos(tick.t).max(last);
                last = time;
                let stamp = json!({ "sec": time / 1_000_000_000, "nsec": time % 1_000_000_000 });
                let mut followers = Vec::new();
                for (i, (row, (pose, estimate, cmd))) in tick.rows.iter().zip(robots.iter_mut()).enumerate() {
                    let [x, y, theta] = row.truth;
                    let half = theta / 2.0;
                    let msg = json!({
                        "timestamp": stamp, "frame_id": "world",
                        "pose": { "position": { "x": x, "y": y, "z": 0.0 },
                                  "orientation": { "x": 0.0, "y": 0.0, "z": half.sin(), "w": half.cos() } },
                        "x": x, "y": y, "theta": theta,
                    });
                    out.write(pose, time, &msg)?;
                    let [x, y, theta] = row.estimate;
                    out.write(estimate, time, &json!({ "x": x, "y": y, "theta": theta }))?;
                    out.write(cmd, time, &json!({ "v": row.command[0], "omega": row.command[1] }))?;
                    if i > 0 {
                        followers.push(json!({ "name": header.robots[i], "l": row.l, "phi": row.phi }));
                    }
                }
                out.write(&mut shape, time, &json!({ "followers": followers }))?;
            }
            LogRecord::Ioaa(event) => {
                let time = tick_time.get(&event.tick).copied().unwrap_or(last).max(last);
                last = time;
                out.write(&mut ioaa, time, event)?;
            }
            _ => {}
        }
    }
    out.writer.finish()?;
    let mut file = out.writer.into_inner();
    std::io::Write::flush(&mut file).with_context(|| format!("cannot write {}", path.display()))?;
    let mut counts = TopicCounts::new();
    for (i, name) in header.robots.iter().enumerate() {
        let (pose, estimate, cmd) = &robots[i];
        counts.insert(format!("/robots/{name}/pose"), pose.sequence.into());
        counts.insert(format!("/robots/{name}/estimate"), estimate.sequence.into());
        counts.insert(format!("/robots/{name}/command"), cmd.sequence.into());
    }
    counts.insert("/obstacles".to_string(), obstacles.sequence.into());
    counts.insert("/formation/shape".to_string(), shape.sequence.into());
    counts.insert("/ioaa/events".to_string(), ioaa.sequence.into());
    Ok(counts)
}
