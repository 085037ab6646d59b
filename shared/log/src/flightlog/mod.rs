//! The flight log: every tick of a multi-process run, as bincode frames behind a versioned
//! header, readable up to the first damaged byte.
//!
//! # File format (version 1)
//! - 8 bytes of magic, `FMLOG\0v1` ... see [`MAGIC`];
//! - then records, each `u32 LE payload length`, `u32 LE CRC-32 of the payload`, payload =
//!   [`crate::codec`] encoding of a [`LogRecord`]. The first record is a [`LogRecord::Header`].
//!
//! A reader stops at the first record that is short or fails its CRC or decode, reports the byte
//! offset where it starts, and returns everything before it.
//!
//! [`LogWriter`] writes a log; [`read_log`] / [`parse_log`] read one back into [`LogContents`];
//! [`export_csv`] turns it into the `trajectory.csv` and `summary.json` of `formation sim` and
//! [`export_json`] into one JSON document.

mod export;
mod faults;
mod format;
mod reader;
mod writer;

pub use export::{export_csv, export_json, summarise};
pub use faults::{FaultSummary, fault_summaries};
pub use format::{
    CorrectionRecord, EndRecord, FORMAT_VERSION, FaultRecord, LogHeader, LogRecord, MAGIC, RowRecord, TickFrame,
};
pub use reader::{LogContents, LogDamage, parse_log, read_log};
pub use writer::{FLUSH_EVERY, LogWriter};

/// Helpers the tests of the submodules share.
#[cfg(test)]
mod test_support {
    use super::format::{
        CorrectionRecord, EndRecord, FORMAT_VERSION, FRAME_HEADER, LogHeader, LogRecord, MAGIC, RowRecord, TickFrame,
    };
    use super::writer::LogWriter;
    use formation_core::ioaa::{EventKind, IoaaEvent, IoaaMode, Part};
    use formation_core::scenario::Scenario;
    use formation_core::sim::Simulation;
    use std::path::{Path, PathBuf};

    /// A fresh, empty directory for one test.
    pub(super) fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("formation-flightlog-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    pub(super) fn header(s: &Scenario) -> LogHeader {
        LogHeader {
            format_version: FORMAT_VERSION,
            run_id: "test-run".to_string(),
            mode: s.timing.mode,
            scenario_toml: s.to_toml(),
            robots: s.robot_names(),
            started_unix_ms: 1_700_000_000_000,
        }
    }

    /// A small log: header, three ticks, an IOAA event, a correction and the end.
    pub(super) fn small_log(dir: &Path) -> (Vec<u8>, Vec<LogRecord>) {
        let s = Scenario::load("paper-part3", &[]).unwrap();
        let mut sim = Simulation::new(&s);
        let mut records = Vec::new();
        for _ in 0..3 {
            let tick = sim.step();
            records.push(LogRecord::Tick(TickFrame {
                tick: tick.k,
                t: tick.t,
                rows: tick.rows.iter().map(RowRecord::from).collect(),
                missed: vec![2],
                lost: vec![2],
                rejected: vec![],
                period_error_ns: Some(-1500),
            }));
        }
        records.push(LogRecord::Ioaa(IoaaEvent {
            tick: 2,
            obstacle: 1,
            kind: EventKind::Detected,
            part: Part::Two,
            y: 0.75,
            l_d: None,
            decision: IoaaMode(IoaaMode::RAISE_LEFT),
        }));
        records.push(LogRecord::Correction(CorrectionRecord { tick: 2, du: [0.0, 0.5], lambda: vec![1.0, -2.0] }));
        records.push(LogRecord::End(EndRecord { ticks: 3, reason: "interrupted".to_string(), wall_time_s: 0.5 }));
        let path = dir.join("small.fmlog");
        let mut w = LogWriter::create(&path, &header(&s)).unwrap();
        for r in &records {
            w.write(r).unwrap();
        }
        w.finish().unwrap();
        (std::fs::read(&path).unwrap(), records)
    }

    /// Start offsets of every record (header first) and the end of the file.
    pub(super) fn record_offsets(bytes: &[u8]) -> Vec<usize> {
        let mut offsets = vec![MAGIC.len()];
        let mut o = MAGIC.len();
        while o < bytes.len() {
            o += FRAME_HEADER + u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap()) as usize;
            offsets.push(o);
        }
        assert_eq!(o, bytes.len());
        offsets
    }

    pub(super) fn test_header() -> LogHeader {
        header(&Scenario::load("paper-part1", &[]).unwrap())
    }
}
