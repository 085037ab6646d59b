//! Export: the `trajectory.csv` and `summary.json` of `formation sim`, or one JSON document.

use super::format::{CorrectionRecord, EndRecord, FaultRecord, LogHeader, LogRecord, TickFrame};
use super::reader::{LogContents, LogDamage};
use formation_core::ioaa::IoaaEvent;
use formation_core::model::Command;
use formation_core::record::{CSV_HEADER, Metrics, Row, Summary, write_row};
use formation_core::scenario::Scenario;
use serde::Serialize;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

fn invalid_data(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, msg)
}

/// `e` with `path` in its message (same kind).
fn at_path(e: io::Error, path: &Path) -> io::Error {
    io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

/// The header and its scenario, checked against the ticks (robot names and row counts).
fn prepare(contents: &LogContents) -> io::Result<(&LogHeader, Scenario)> {
    let header = contents.header.as_ref().ok_or_else(|| {
        invalid_data(match &contents.damage {
            Some(d) => format!("the flight log has no readable header ({d})"),
            None => "the flight log has no header".to_string(),
        })
    })?;
    let scenario = Scenario::from_toml(&header.scenario_toml, "flight log", &[])
        .map_err(|e| invalid_data(format!("the scenario in the flight log header: {e}")))?;
    let names = scenario.robot_names();
    if names != header.robots {
        return Err(invalid_data(format!("the header's robots {:?} are not the scenario's {names:?}", header.robots)));
    }
    if let Some(t) = contents.ticks().find(|t| t.rows.len() != names.len()) {
        return Err(invalid_data(format!("tick {} has {} rows for {} robots", t.tick, t.rows.len(), names.len())));
    }
    Ok((header, scenario))
}

fn summary_of(contents: &LogContents, scenario: &Scenario) -> io::Result<Summary> {
    let mut metrics = Metrics::new(scenario);
    let mut rows: Vec<Row> = Vec::with_capacity(scenario.followers.len() + 1);
    for record in &contents.records {
        match record {
            LogRecord::Tick(f) => {
                rows.clear();
                rows.extend(f.rows.iter().map(Row::from));
                metrics.add_tick(f.t, &rows);
            }
            LogRecord::Ioaa(e) => metrics.add_events(scenario.time(e.tick), std::slice::from_ref(e)),
            LogRecord::Correction(c) => {
                metrics.add_correction(scenario.time(c.tick), Command::new(c.du[0], c.du[1]), &c.lambda);
            }
            LogRecord::Header(_) | LogRecord::End(_) | LogRecord::Fault(_) => {}
        }
    }
    Ok(metrics.finish(contents.end().map_or(0.0, |e| e.wall_time_s)))
}

/// The `summary.json` of a log, as [`record::Metrics`](formation_core::record::Metrics) builds it for
/// `formation sim`: the scenario comes from the header, every Tick's rows are added at its `t`,
/// IOAA and correction records at the scenario time of their tick, and the wall time is the
/// End record's (0 without one). `gain_fallbacks` is 0: the log does not record them.
pub fn summarise(contents: &LogContents) -> io::Result<Summary> {
    let (_, scenario) = prepare(contents)?;
    summary_of(contents, &scenario)
}

fn write_trajectory<W: Write>(w: &mut W, header: &LogHeader, contents: &LogContents) -> io::Result<()> {
    writeln!(w, "{CSV_HEADER}")?;
    for tick in contents.ticks() {
        for (name, r) in header.robots.iter().zip(&tick.rows) {
            write_row(w, tick.t, name, &Row::from(r))?;
        }
    }
    w.flush()
}

/// Writes `dir/trajectory.csv` (byte for byte what `formation sim` writes for the same rows) and
/// `dir/summary.json` (see [`summarise`]), creating `dir` if needed, and returns the summary.
/// Fails, writing nothing, if the log has no header or its contents are inconsistent (robots
/// that do not match the scenario, a tick with the wrong number of rows, an unknown IOAA name).
pub fn export_csv(contents: &LogContents, dir: impl AsRef<Path>) -> io::Result<Summary> {
    let dir = dir.as_ref();
    let (header, scenario) = prepare(contents)?;
    let summary = summary_of(contents, &scenario)?;
    std::fs::create_dir_all(dir).map_err(|e| at_path(e, dir))?;
    let csv_path = dir.join("trajectory.csv");
    let file = File::create(&csv_path).map_err(|e| at_path(e, &csv_path))?;
    write_trajectory(&mut BufWriter::with_capacity(1 << 20, file), header, contents)
        .map_err(|e| at_path(e, &csv_path))?;
    let summary_path = dir.join("summary.json");
    let json = serde_json::to_string_pretty(&summary).map_err(io::Error::from)?;
    std::fs::write(&summary_path, json + "\n").map_err(|e| at_path(e, &summary_path))?;
    Ok(summary)
}

/// The whole log as one JSON document.
#[derive(Serialize)]
struct JsonLog<'a> {
    header: Option<&'a LogHeader>,
    ticks: Vec<&'a TickFrame>,
    ioaa: Vec<&'a IoaaEvent>,
    corrections: Vec<&'a CorrectionRecord>,
    faults: Vec<&'a FaultRecord>,
    end: Option<&'a EndRecord>,
    damage: Option<&'a LogDamage>,
}

/// Writes the log as one pretty-printed JSON document at `path`:
/// `{"header", "ticks", "ioaa", "corrections", "end", "damage"}`, with `null` for a missing
/// header, End record or damage. Non-finite floats come out as `null` (JSON has no NaN).
pub fn export_json(contents: &LogContents, path: impl AsRef<Path>) -> io::Result<()> {
    let path = path.as_ref();
    let mut doc = JsonLog {
        header: contents.header.as_ref(),
        ticks: Vec::new(),
        ioaa: Vec::new(),
        corrections: Vec::new(),
        faults: Vec::new(),
        end: contents.end(),
        damage: contents.damage.as_ref(),
    };
    for record in &contents.records {
        match record {
            LogRecord::Tick(t) => doc.ticks.push(t),
            LogRecord::Ioaa(e) => doc.ioaa.push(e),
            LogRecord::Correction(c) => doc.corrections.push(c),
            LogRecord::Fault(f) => doc.faults.push(f),
            LogRecord::Header(_) | LogRecord::End(_) => {}
        }
    }
    let file = File::create(path).map_err(|e| at_path(e, path))?;
    let mut w = BufWriter::with_capacity(1 << 20, file);
    let write = |w: &mut BufWriter<File>| -> io::Result<()> {
        serde_json::to_writer_pretty(&mut *w, &doc).map_err(io::Error::from)?;
        w.write_all(b"\n")?;
        w.flush()
    };
    write(&mut w).map_err(|e| at_path(e, path))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flightlog::format::RowRecord;
    use crate::flightlog::test_support::{header, record_offsets, small_log, temp_dir};
    use crate::flightlog::{LogWriter, parse_log, read_log};
    use formation_core::sim::Simulation;

    /// Runs `name` with `set` through `Simulation::run` (the reference CSV and summary) and,
    /// tick by tick, into a flight log at `log`, as the multi-process run would record it.
    fn log_simulation(name: &str, set: &[&str], log: &Path) -> (Vec<u8>, Summary) {
        let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
        let s = Scenario::load(name, &set).unwrap();
        let mut csv = Vec::new();
        let summary = Simulation::new(&s).run(&mut csv, |_, _| {}).unwrap();
        let mut w = LogWriter::create(log, &header(&s)).unwrap();
        let mut sim = Simulation::new(&s);
        let mut ticks = 0;
        while !sim.done() {
            let tick = sim.step();
            let frame = TickFrame {
                tick: tick.k,
                t: tick.t,
                rows: tick.rows.iter().map(RowRecord::from).collect(),
                missed: Vec::new(),
                lost: Vec::new(),
                rejected: Vec::new(),
                period_error_ns: None,
            };
            w.write(&LogRecord::Tick(frame)).unwrap();
            for e in &tick.leader.events {
                w.write(&LogRecord::Ioaa(*e)).unwrap();
            }
            if let Some(c) = &tick.leader.correction {
                let c = CorrectionRecord { tick: tick.k, du: [c.du.x, c.du.y], lambda: c.lambda.clone() };
                w.write(&LogRecord::Correction(c)).unwrap();
            }
            ticks += 1;
        }
        w.write(&LogRecord::End(EndRecord { ticks, reason: "completed".to_string(), wall_time_s: 1.25 })).unwrap();
        w.finish().unwrap();
        (csv, summary)
    }

    /// Logs a simulation, reads it back, exports it, and checks the outputs against
    /// `Simulation::run`'s.
    fn round_trip(name: &str, set: &[&str]) -> Summary {
        let dir = temp_dir(&format!("round-trip-{name}"));
        let log = dir.join("run.fmlog");
        let (expected_csv, mut expected) = log_simulation(name, set, &log);
        let contents = read_log(&log).unwrap();
        assert_eq!(contents.damage, None);
        let s = Scenario::load(name, &set.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap();
        assert_eq!(contents.header.as_ref(), Some(&header(&s)));
        assert_eq!(contents.ticks().count() as u64, s.ticks() + 1);
        let summary = export_csv(&contents, dir.join("out")).unwrap();
        let csv = std::fs::read(dir.join("out/trajectory.csv")).unwrap();
        assert!(csv == expected_csv, "{name}: trajectory.csv differs from Simulation::run's");
        // The log does not record gain fallbacks (ticks where a Riccati solve failed and the
        // last good gain was used); everything else must come back the same.
        assert_eq!(summary.gain_fallbacks, 0);
        expected.gain_fallbacks = 0;
        expected.wall_time_s = 1.25;
        assert_eq!(summary, expected);
        let json = std::fs::read_to_string(dir.join("out/summary.json")).unwrap();
        assert_eq!(json, serde_json::to_string_pretty(&expected).unwrap() + "\n");
        let _ = std::fs::remove_dir_all(&dir);
        summary
    }

    #[test]
    fn simulation_round_trips_to_identical_csv() {
        round_trip("paper-part1", &["duration=2"]);
    }

    #[test]
    fn ioaa_events_and_corrections_round_trip() {
        let s = round_trip("paper-part3", &[]);
        assert!(!s.ioaa_events.is_empty());
        let s = round_trip("paper-part2", &["duration=15"]);
        assert_eq!(s.corrective.len(), 1);
    }

    #[test]
    fn json_export_has_every_section() {
        let dir = temp_dir("json");
        let log = dir.join("run.fmlog");
        log_simulation("paper-part3", &["duration=3"], &log);
        let contents = read_log(&log).unwrap();
        export_json(&contents, dir.join("log.json")).unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("log.json")).unwrap()).unwrap();
        assert_eq!(v["header"]["run_id"], "test-run");
        assert_eq!(v["header"]["mode"], "lockstep");
        assert_eq!(v["header"]["robots"], serde_json::json!(["leader", "f1", "f2"]));
        assert_eq!(v["ticks"].as_array().unwrap().len(), 301);
        assert_eq!(v["ticks"][1]["t"], 0.01);
        assert_eq!(v["ticks"][1]["rows"].as_array().unwrap().len(), 3);
        assert!(v["ioaa"].is_array());
        assert!(v["corrections"].is_array());
        assert_eq!(v["end"]["reason"], "completed");
        assert!(v["damage"].is_null());

        let bytes = std::fs::read(&log).unwrap();
        let cut = parse_log(&bytes[..bytes.len() - 3]);
        export_json(&cut, dir.join("cut.json")).unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("cut.json")).unwrap()).unwrap();
        assert!(v["end"].is_null());
        assert_eq!(v["damage"]["offset"], cut.damage.as_ref().unwrap().offset);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn damaged_log_exports_what_precedes_the_damage() {
        let dir = temp_dir("damaged-export");
        let log = dir.join("run.fmlog");
        let (full_csv, _) = log_simulation("paper-part1", &["duration=1"], &log);
        let bytes = std::fs::read(&log).unwrap();
        let offsets = record_offsets(&bytes);
        // Cut inside tick 50 (record 51: the header is record 0).
        let c = parse_log(&bytes[..offsets[51] + 20]);
        assert_eq!(c.damage.as_ref().map(|d| d.offset), Some(offsets[51] as u64));
        let s = export_csv(&c, &dir).unwrap();
        assert_eq!(s.ticks, 50);
        assert_eq!(s.wall_time_s, 0.0);
        let csv = std::fs::read(dir.join("trajectory.csv")).unwrap();
        let lines = 1 + 3 * 50;
        let expected: Vec<&[u8]> = full_csv.split_inclusive(|b| *b == b'\n').take(lines).collect();
        assert_eq!(csv, expected.concat());

        // No header: nothing to name the robots by.
        let e = export_csv(&parse_log(&bytes[..20]), dir.join("none")).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidData);
        assert!(e.to_string().contains("no readable header (byte 8: truncated payload"), "{e}");
        assert!(!dir.join("none").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn inconsistent_contents_are_refused() {
        let dir = temp_dir("inconsistent");
        let (bytes, _) = small_log(&dir);
        let good = parse_log(&bytes);

        let mut c = good.clone();
        if let Some(LogRecord::Tick(t)) = c.records.get_mut(1) {
            t.rows.pop();
        }
        assert_eq!(summarise(&c).unwrap_err().to_string(), "tick 1 has 2 rows for 3 robots");

        let mut c = good.clone();
        if let Some(h) = &mut c.header {
            h.robots.pop();
        }
        let e = export_csv(&c, dir.join("out")).unwrap_err();
        assert!(e.to_string().contains(r#"robots ["leader", "f1"] are not the scenario's"#), "{e}");
        assert!(!dir.join("out").exists());

        let mut c = good;
        if let Some(h) = &mut c.header {
            h.scenario_toml = "duration = -1".to_string();
        }
        assert!(summarise(&c).unwrap_err().to_string().starts_with("the scenario in the flight log header"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
