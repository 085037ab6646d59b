//! `formation export --mcap`: the MCAP file read back with the `mcap` crate.

use crate::util::{Launch, Scratch, exclusive, formation, text};
use formation_log::flightlog::{LogRecord, read_log};
use foxglove::Decode;
use foxglove::schemas::{Log, PoseInFrame, SceneUpdate};
use std::collections::BTreeMap;
use std::time::Duration;

#[test]
fn export_mcap_has_the_viewers_channels_and_schemas_with_a_message_per_tick_in_time_order() {
    let _x = exclusive();
    let dir = Scratch::new("mcap");
    let out = dir.path().join("run");
    let args = ["paper-part3", "--mode", "lockstep", "--quiet", "--set", "duration=3", "--no-plots"];
    let mut l = Launch::start(&args, &out);
    let o = l.wait(Duration::from_secs(120)).clone();
    assert!(o.status.success(), "{}", text(&o));
    let log = out.join("flight.log");
    let file = dir.path().join("run.mcap");
    // --mcap alone is enough (no --csv).
    let o = formation(&["export", log.to_str().unwrap(), "--mcap", file.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("MCAP:"), "{}", text(&o));

    let contents = read_log(&log).unwrap();
    let robots = contents.header.as_ref().unwrap().robots.clone();
    assert_eq!(robots.len(), 3);
    let ticks: Vec<_> = contents.ticks().collect();
    assert_eq!(ticks.len(), 301);
    let ioaa = contents.records.iter().filter(|r| matches!(r, LogRecord::Ioaa(_))).count();
    assert!(ioaa > 0, "paper-part3 has IOAA events");

    let bytes = std::fs::read(&file).unwrap();
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    let mut schemas: BTreeMap<String, (String, String, String)> = BTreeMap::new();
    let mut last = 0;
    let mut first_pose = None;
    let mut first_state = None;
    let mut scene = None;
    let mut ioaa_logs = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().expect("every channel has a schema");
        schemas.insert(
            m.channel.topic.clone(),
            (m.channel.message_encoding.clone(), schema.name.clone(), schema.encoding.clone()),
        );
        assert_eq!(m.log_time, m.publish_time);
        assert!(m.log_time >= last, "log times are monotone: {} after {last} on {}", m.log_time, m.channel.topic);
        last = m.log_time;
        match m.channel.topic.as_str() {
            t if t == format!("/robots/{}/pose", robots[1]) && first_pose.is_none() => {
                first_pose = Some((m.log_time, PoseInFrame::decode(&m.data[..]).expect("a PoseInFrame")));
            }
            t if t == format!("/robots/{}/state", robots[1]) && first_state.is_none() => {
                let v: serde_json::Value = serde_json::from_slice(&m.data).expect("JSON");
                first_state = Some(v);
            }
            "/scene" => scene = Some(SceneUpdate::decode(&m.data[..]).expect("a SceneUpdate")),
            "/events" => {
                let log = Log::decode(&m.data[..]).expect("a Log");
                ioaa_logs += usize::from(log.name == "ioaa");
            }
            "/formation/shape" => {
                let msg: serde_json::Value = serde_json::from_slice(&m.data).expect("JSON");
                assert_eq!(msg["followers"].as_array().unwrap().len(), robots.len() - 1);
            }
            _ => {}
        }
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
    }
    // The schemas `formation view` serves: Foxglove's well-known ones in protobuf, the plottable
    // values as JSON.
    let proto = |name: &str| ("protobuf".to_string(), name.to_string(), "protobuf".to_string());
    let json = |name: &str| ("json".to_string(), name.to_string(), "jsonschema".to_string());
    let mut expected_schemas = BTreeMap::from([
        ("/scene".to_string(), proto("foxglove.SceneUpdate")),
        ("/tf".to_string(), proto("foxglove.FrameTransforms")),
        ("/events".to_string(), proto("foxglove.Log")),
        ("/formation/shape".to_string(), json("formation.Shape")),
    ]);
    let mut expected = BTreeMap::new();
    for name in &robots {
        expected_schemas.insert(format!("/robots/{name}/pose"), proto("foxglove.PoseInFrame"));
        expected_schemas.insert(format!("/robots/{name}/state"), json("formation.RobotState"));
        expected.insert(format!("/robots/{name}/pose"), 301);
        expected.insert(format!("/robots/{name}/state"), 301);
    }
    assert_eq!(schemas, expected_schemas);
    expected.insert("/tf".to_string(), 301);
    expected.insert("/formation/shape".to_string(), 301);
    expected.insert("/scene".to_string(), 61); // every 5th tick of 0..=300
    // A lockstep run holds no command and loses no robot: the events are the IOAA ones.
    expected.insert("/events".to_string(), ioaa);
    assert_eq!(counts, expected);
    assert_eq!(ioaa_logs, ioaa);
    // The last message is at the last tick's time (3 s), the first pose at the first tick's.
    assert_eq!(last, (ticks[300].t * 1e9).round() as u64);
    let (t0, pose) = first_pose.unwrap();
    assert_eq!(t0, (ticks[0].t * 1e9).round() as u64);
    let p = pose.pose.unwrap().position.unwrap();
    assert_eq!((p.x, p.y), (ticks[0].rows[1].truth[0], ticks[0].rows[1].truth[1]));
    let state = first_state.unwrap();
    // (serde_json reads a float back to within an ulp or so.)
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1.0);
    assert!(close(state["x"].as_f64().unwrap(), ticks[0].rows[1].truth[0]), "{state}");
    assert!(close(state["deviation"].as_f64().unwrap(), ticks[0].rows[1].deviation()), "{state}");
    // The last scene (tick 300) has the robots where the last tick has them, and the obstacles.
    let scene = scene.unwrap();
    let f1 = scene.entities.iter().find(|e| e.id == format!("robot/{}", robots[1])).expect("f1 in the scene");
    let x = f1.arrows[0].pose.unwrap().position.unwrap().x;
    assert_eq!(x, ticks[300].rows[1].truth[0]);
    assert_eq!(scene.entities.iter().filter(|e| e.id.starts_with("obstacle/")).count(), 2);

    // The summary section agrees.
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary section");
    let stats = summary.stats.expect("statistics");
    assert_eq!(stats.message_count, counts.values().sum::<usize>() as u64);
    assert_eq!(stats.channel_count as usize, expected.len());
}
