//! `formation export --mcap`: the MCAP file read back with the `mcap` crate.

use crate::util::{Launch, Scratch, exclusive, formation, text};
use formation_log::flightlog::{LogRecord, read_log};
use std::collections::BTreeMap;
use std::time::Duration;

#[test]
fn export_mcap_has_every_channel_with_a_message_per_tick_in_time_order() {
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
    let mut last = 0;
    let mut first_pose = None;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.channel.message_encoding, "json");
        let schema = m.channel.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        serde_json::from_slice::<serde_json::Value>(&schema.data).expect("the schema is JSON");
        let msg: serde_json::Value = serde_json::from_slice(&m.data).expect("the message is JSON");
        assert_eq!(m.log_time, m.publish_time);
        assert!(m.log_time >= last, "log times are monotone: {} after {last} on {}", m.log_time, m.channel.topic);
        last = m.log_time;
        if m.channel.topic == format!("/robots/{}/pose", robots[1]) && first_pose.is_none() {
            first_pose = Some((m.log_time, msg.clone()));
        }
        if m.channel.topic == "/obstacles" {
            assert_eq!(m.log_time, 0);
            assert!(!msg["points"].as_array().unwrap().is_empty());
        }
        if m.channel.topic == "/formation/shape" {
            assert_eq!(msg["followers"].as_array().unwrap().len(), robots.len() - 1);
        }
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
    }
    let mut expected = BTreeMap::new();
    for name in &robots {
        for what in ["pose", "estimate", "command"] {
            expected.insert(format!("/robots/{name}/{what}"), 301);
        }
    }
    expected.insert("/obstacles".to_string(), 1);
    expected.insert("/formation/shape".to_string(), 301);
    expected.insert("/ioaa/events".to_string(), ioaa);
    assert_eq!(counts, expected);
    // The last message is at the last tick's time (3 s), the first pose at the first tick's.
    assert_eq!(last, (ticks[300].t * 1e9).round() as u64);
    let (t0, pose) = first_pose.unwrap();
    assert_eq!(t0, (ticks[0].t * 1e9).round() as u64);
    assert_eq!(pose["x"].as_f64().unwrap(), ticks[0].rows[1].truth[0]);
    assert_eq!(pose["pose"]["position"]["y"].as_f64().unwrap(), ticks[0].rows[1].truth[1]);

    // The summary section agrees.
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary section");
    let stats = summary.stats.expect("statistics");
    assert_eq!(stats.message_count, counts.values().sum::<usize>() as u64);
    assert_eq!(stats.channel_count as usize, expected.len());
}
