//! `formation export --mcap`: a flight log as an MCAP file that Foxglove opens, with the
//! channels and schemas the live viewer serves ([`crate::viz`]): written through the Foxglove
//! SDK's MCAP writer from the same [`Channels`] as `formation view`, so a recorded run and a
//! live one look the same. Log time and publish time are both the run time of the tick.
//!
//! Every tick gives a message on every channel but `/scene` (every [`viz::SCENE_EVERY`]th tick
//! and the last) and `/events` (IOAA events at their tick's time, the robots' state changes, the
//! launcher's fault records at their time).

use crate::viz::{self, Channels, TickView};
use anyhow::Context as _;
use formation_core::scenario::Scenario;
use formation_log::flightlog::{LogContents, LogRecord};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// What [`export_mcap`] wrote: messages per topic, in topic order.
pub type TopicCounts = BTreeMap<String, u64>;

/// Writes the log as an MCAP file at `path` (see the module documentation for the channels).
/// Fails if the log has no header, its scenario does not parse, or the file cannot be written.
pub fn export_mcap(contents: &LogContents, path: &Path) -> anyhow::Result<TopicCounts> {
    let header = contents.header.as_ref().context("the log has no header")?;
    let scenario =
        Scenario::from_toml(&header.scenario_toml, "flight log", &[]).context("the log's scenario does not parse")?;
    let file = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let ctx = foxglove::Context::new();
    let options = foxglove::McapWriteOptions::new().compression(None).profile("");
    let writer = ctx.mcap_writer_with_options(options).create(BufWriter::with_capacity(1 << 20, file))?;
    writer.write_metadata(
        "formation",
        BTreeMap::from([
            ("run_id".to_string(), header.run_id.clone()),
            ("mode".to_string(), format!("{:?}", header.mode)),
            ("scenario".to_string(), scenario.name.clone()),
            ("robots".to_string(), header.robots.join(",")),
            ("started_unix_ms".to_string(), header.started_unix_ms.to_string()),
        ]),
    )?;
    let mut channels = Channels::new(&ctx, &scenario)?;

    // The IOAA records carry a tick number, the tick records its time.
    let tick_time: HashMap<u64, f64> = contents.ticks().map(|t| (t.tick, t.t)).collect();
    let last_tick = contents.ticks().last().map(|t| t.tick);
    let mut last_t = 0.0_f64;
    for record in &contents.records {
        match record {
            LogRecord::Tick(tick) => {
                let t = tick.t.max(last_t);
                last_t = t;
                let status = viz::status_of(tick.rows.len(), &tick.missed, &tick.lost, &tick.rejected);
                let view = TickView { tick: tick.tick, t, rows: &tick.rows, status: &status };
                channels.tick(&view)?;
                if tick.tick % viz::SCENE_EVERY == 0 || Some(tick.tick) == last_tick {
                    channels.scene(&view);
                }
            }
            LogRecord::Ioaa(event) => {
                let t = tick_time.get(&event.tick).copied().unwrap_or(last_t).max(last_t);
                last_t = t;
                channels.ioaa(event, t);
            }
            LogRecord::Fault(f) => {
                // A fault is stamped with the last tick recorded when it happened: never before
                // what was written already.
                let mut f = f.clone();
                f.at = f.at.max(last_t);
                last_t = f.at;
                channels.fault(&f);
            }
            _ => {}
        }
    }
    let counts = channels.counts().clone();
    drop(channels);
    let mut file = writer.close().with_context(|| format!("cannot write {}", path.display()))?;
    std::io::Write::flush(&mut file).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(counts)
}
