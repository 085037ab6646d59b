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

use crate::codec;
use formation_core::ioaa::IoaaEvent;
use formation_core::model::Command;
use formation_core::record::{CSV_HEADER, EventSummary, Metrics, Row, Summary, write_row};
use formation_core::scenario::{Scenario, TimingMode};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

/// The first 8 bytes of every flight log.
pub const MAGIC: &[u8; 8] = b"FMLOG\0v1";
/// The format version written in the header record.
pub const FORMAT_VERSION: u32 = 1;

/// Who ran, what and how (the first record).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogHeader {
    /// [`FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    /// The run id (iceoryx2 namespace).
    pub run_id: String,
    /// Timing mode.
    pub mode: TimingMode,
    /// The resolved scenario, as TOML (every `--set` applied).
    pub scenario_toml: String,
    /// Robot names in row order: leader, f1, f2, ….
    pub robots: Vec<String>,
    /// Wall-clock start, ms since the Unix epoch.
    pub started_unix_ms: u64,
}

/// One robot at one tick, as recorded (the columns of `trajectory.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RowRecord {
    /// True pose.
    pub truth: [f64; 3],
    /// The robot's own estimate.
    pub estimate: [f64; 3],
    /// Desired slot point (reference point for the leader).
    pub desired: [f64; 2],
    /// Applied command.
    pub command: [f64; 2],
    /// Slot l (0 for the leader).
    pub l: f64,
    /// Slot φ (0 for the leader).
    pub phi: f64,
}

impl RowRecord {
    /// |p − p_d|, the formation deviation (as [`Row::deviation`]).
    pub fn deviation(&self) -> f64 {
        (self.truth[0] - self.desired[0]).hypot(self.truth[1] - self.desired[1])
    }
}

impl From<&Row> for RowRecord {
    fn from(r: &Row) -> Self {
        Self {
            truth: [r.truth.x, r.truth.y, r.truth.z],
            estimate: [r.estimate.x, r.estimate.y, r.estimate.z],
            desired: [r.desired.x, r.desired.y],
            command: [r.command.x, r.command.y],
            l: r.l,
            phi: r.phi,
        }
    }
}

impl From<&RowRecord> for Row {
    fn from(r: &RowRecord) -> Self {
        Self {
            truth: r.truth.into(),
            estimate: r.estimate.into(),
            desired: r.desired.into(),
            command: r.command.into(),
            l: r.l,
            phi: r.phi,
        }
    }
}

/// One tick of the plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TickFrame {
    /// Tick k.
    pub tick: u64,
    /// Its run time (s).
    pub t: f64,
    /// One row per robot, in header order.
    pub rows: Vec<RowRecord>,
    /// Indices (into rows) of robots whose command for this tick missed the deadline (held).
    pub missed: Vec<u16>,
    /// Indices of robots the plant counts as lost (braking them).
    pub lost: Vec<u16>,
    /// Indices of robots whose command the plant rejected (non-finite or beyond the limits).
    pub rejected: Vec<u16>,
    /// Realtime: the plant's wake-up error for this tick (ns); lockstep: none.
    pub period_error_ns: Option<i64>,
}

/// An IOAA event as logged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IoaaRecord {
    /// Tick.
    pub tick: u64,
    /// Obstacle index.
    pub obstacle: u16,
    /// `detected` or `passed`.
    pub kind: String,
    /// Table-1 part, `one` … `five`.
    pub part: String,
    /// Latched y_ob (m).
    pub y: f64,
    /// l_d of Step 4, if both sides were occupied.
    pub l_d: Option<f64>,
    /// Decision after the event, e.g. `raise_phi1+lower_phi2`.
    pub decision: String,
}

/// Corrective control applied by the leader.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CorrectionRecord {
    /// Tick.
    pub tick: u64,
    /// Δu''.
    pub du: [f64; 2],
    /// λ.
    pub lambda: Vec<f64>,
}

/// How the run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EndRecord {
    /// Ticks recorded.
    pub ticks: u64,
    /// `completed`, `interrupted`, or what failed.
    pub reason: String,
    /// Wall time of the run (s).
    pub wall_time_s: f64,
}

/// One record of the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum LogRecord {
    /// Always first.
    Header(LogHeader),
    /// A plant tick.
    Tick(TickFrame),
    /// An IOAA event.
    Ioaa(IoaaRecord),
    /// Corrective control.
    Correction(CorrectionRecord),
    /// A fault: injected, or a process that failed, and what the supervisor did.
    Fault(FaultRecord),
    /// Last.
    End(EndRecord),
}

/// A fault event as the launcher saw it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultRecord {
    /// The process (`f1`, `leader`, `plant`, …).
    pub robot: String,
    /// `kill`, `stop`, `cont`, `exit` (it ended by itself), `restart`.
    pub kind: String,
    /// Run time (s) of the last tick recorded when it happened.
    pub at: f64,
}

/// One fault in `summary.json → faults`: seconds of run time, null where it never happened.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultSummary {
    /// The process.
    pub robot: String,
    /// What happened to it.
    pub kind: String,
    /// When.
    pub at: f64,
    /// When the plant first counted it lost.
    pub detected_at: Option<f64>,
    /// When it was started again.
    pub restarted_at: Option<f64>,
    /// When its formation deviation was back below 0.05 m after the restart (or after a
    /// SIGCONT).
    pub back_in_formation_at: Option<f64>,
}

/// The fault timeline of a log: each kill/stop/exit with its detection, restart and return.
pub fn fault_summaries(contents: &LogContents) -> Vec<FaultSummary> {
    let names = contents.header.as_ref().map(|h| h.robots.clone()).unwrap_or_default();
    let mut out: Vec<FaultSummary> = Vec::new();
    for r in &contents.records {
        if let LogRecord::Fault(f) = r {
            match f.kind.as_str() {
                "restart" | "cont" => {
                    if let Some(open) = out.iter_mut().rev().find(|o| o.robot == f.robot && o.restarted_at.is_none()) {
                        open.restarted_at = Some(f.at);
                    }
                }
                "exit" if out.iter().any(|o| o.robot == f.robot && o.restarted_at.is_none()) => {
                    // A process that drives no robot (the plant, the sensor) is detected when
                    // the launcher sees it gone; a robot's when the plant counts it lost.
                    if !names.contains(&f.robot) {
                        if let Some(open) =
                            out.iter_mut().rev().find(|o| o.robot == f.robot && o.restarted_at.is_none())
                        {
                            open.detected_at.get_or_insert(f.at);
                        }
                    }
                }
                _ => out.push(FaultSummary {
                    robot: f.robot.clone(),
                    kind: f.kind.clone(),
                    at: f.at,
                    detected_at: None,
                    restarted_at: None,
                    back_in_formation_at: None,
                }),
            }
        }
    }
    for o in &mut out {
        let Some(idx) = names.iter().position(|n| *n == o.robot) else {
            // Not a robot: back in formation when, after its restart, every follower is.
            if let Some(back) = o.restarted_at {
                o.back_in_formation_at = contents
                    .ticks()
                    .filter(|t| t.t >= back)
                    .find(|t| {
                        t.rows.iter().skip(1).all(|row| row.deviation() < formation_core::record::SETTLE_THRESHOLD)
                    })
                    .map(|t| t.t);
            }
            continue;
        };
        for t in contents.ticks() {
            if t.t < o.at {
                continue;
            }
            if o.detected_at.is_none() && t.lost.contains(&(idx as u16)) {
                o.detected_at = Some(t.t);
            }
            // Back: restarted, no longer lost (a restart can come before the plant has
            // counted the robot lost: then from the detection on) and on its slot; for the
            // leader, every follower on its slot too (the formation is back).
            if let (Some(back), None) = (o.restarted_at, o.back_in_formation_at) {
                let since = o.detected_at.map_or(back, |d| d.max(back));
                if t.t >= since && !t.lost.contains(&(idx as u16)) {
                    let on_slot = |row: &RowRecord| row.deviation() < formation_core::record::SETTLE_THRESHOLD;
                    let formed =
                        if idx == 0 { t.rows.iter().all(on_slot) } else { t.rows.get(idx).is_some_and(on_slot) };
                    if formed {
                        o.back_in_formation_at = Some(t.t);
                    }
                }
            }
        }
    }
    out
}

impl From<&IoaaEvent> for IoaaRecord {
    /// The event with its kind, part and decision in the names `summary.json` uses.
    fn from(e: &IoaaEvent) -> Self {
        Self {
            tick: e.tick,
            obstacle: e.obstacle,
            kind: e.kind.as_str().to_string(),
            part: e.part.as_str().to_string(),
            y: e.y,
            l_d: e.l_d,
            decision: e.decision.to_string(),
        }
    }
}

impl LogRecord {
    /// The variant's name, for messages.
    fn name(&self) -> &'static str {
        match self {
            Self::Header(_) => "Header",
            Self::Tick(_) => "Tick",
            Self::Ioaa(_) => "Ioaa",
            Self::Correction(_) => "Correction",
            Self::Fault(_) => "Fault",
            Self::End(_) => "End",
        }
    }
}

/// Length prefix and CRC in front of every payload.
const FRAME_HEADER: usize = 8;
/// [`LogWriter`] flushes once this many records are pending.
pub const FLUSH_EVERY: u32 = 100;
/// [`LogWriter`]'s buffer (bytes): larger than [`FLUSH_EVERY`] ticks of a few robots, so the
/// periodic flush, not the buffer filling, decides when records reach the file.
const WRITE_BUFFER: usize = 64 * 1024;

fn invalid_input(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, msg)
}

fn invalid_data(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, msg)
}

/// `e` with `path` in its message (same kind).
fn at_path(e: io::Error, path: &Path) -> io::Error {
    io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

/// Writes a flight log: magic, the header, then one frame per [`LogWriter::write`].
///
/// Records are buffered and flushed once [`FLUSH_EVERY`] records are pending (the header is
/// flushed at once; an explicit [`LogWriter::flush`] restarts the count), so a crash loses at
/// most the last [`FLUSH_EVERY`] records and leaves the file readable up to them. Each record is
/// encoded into one reused buffer; no allocation per record otherwise. If a write fails the file
/// may end in a partial record, which a reader reports as damage.
#[derive(Debug)]
pub struct LogWriter {
    out: BufWriter<File>,
    frame: Vec<u8>,
    unflushed: u32,
}

impl LogWriter {
    /// Creates (truncates) `path` and writes the magic and `header`. The header's
    /// `format_version` must be [`FORMAT_VERSION`].
    pub fn create(path: impl AsRef<Path>, header: &LogHeader) -> io::Result<Self> {
        if header.format_version != FORMAT_VERSION {
            return Err(invalid_input(format!(
                "header format_version {} is not {FORMAT_VERSION}, the version this writer writes",
                header.format_version
            )));
        }
        let file = File::create(path)?;
        let mut w =
            Self { out: BufWriter::with_capacity(WRITE_BUFFER, file), frame: Vec::with_capacity(1024), unflushed: 0 };
        w.out.write_all(MAGIC)?;
        w.write_frame(&LogRecord::Header(header.clone()))?;
        w.flush()?;
        Ok(w)
    }

    /// Appends one record. A [`LogRecord::Header`] is refused: [`LogWriter::create`] wrote it.
    pub fn write(&mut self, record: &LogRecord) -> io::Result<()> {
        if let LogRecord::Header(h) = record {
            return Err(invalid_input(format!(
                "a Header record (run_id `{}`) can only be the first record, which LogWriter::create wrote",
                h.run_id
            )));
        }
        self.write_frame(record)
    }

    fn write_frame(&mut self, record: &LogRecord) -> io::Result<()> {
        self.frame.clear();
        self.frame.extend_from_slice(&[0; FRAME_HEADER]);
        codec::encode_into(record, &mut self.frame)
            .map_err(|e| invalid_input(format!("cannot encode {} record: {e}", record.name())))?;
        let payload = &self.frame[FRAME_HEADER..];
        let len = u32::try_from(payload.len()).map_err(|_| {
            invalid_input(format!("{} record of {} bytes is too long for a u32 length", record.name(), payload.len()))
        })?;
        let crc = crc32fast::hash(payload);
        self.frame[..4].copy_from_slice(&len.to_le_bytes());
        self.frame[4..FRAME_HEADER].copy_from_slice(&crc.to_le_bytes());
        self.out.write_all(&self.frame)?;
        self.unflushed += 1;
        if self.unflushed >= FLUSH_EVERY {
            self.flush()?;
        }
        Ok(())
    }

    /// Writes buffered records to the file.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()?;
        self.unflushed = 0;
        Ok(())
    }

    /// Flushes and syncs the file to disk.
    pub fn finish(mut self) -> io::Result<()> {
        self.flush()?;
        self.out.get_ref().sync_all()
    }
}

/// Where and why a log stops being readable.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LogDamage {
    /// Byte offset where the first bad record (or the magic) starts.
    pub offset: u64,
    /// What is wrong there.
    pub reason: String,
}

impl fmt::Display for LogDamage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "byte {}: {}", self.offset, self.reason)
    }
}

/// A flight log as read: everything before the first damage.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LogContents {
    /// The header record (none if the magic or the first record is bad).
    pub header: Option<LogHeader>,
    /// The records after the header, in file order (never a [`LogRecord::Header`]).
    pub records: Vec<LogRecord>,
    /// The first damage, if any; `None` means the whole file read cleanly.
    pub damage: Option<LogDamage>,
}

impl LogContents {
    /// The tick records, in file order.
    pub fn ticks(&self) -> impl Iterator<Item = &TickFrame> {
        self.records.iter().filter_map(|r| if let LogRecord::Tick(t) = r { Some(t) } else { None })
    }

    /// The last End record, if any (a run that crashed has none).
    pub fn end(&self) -> Option<&EndRecord> {
        self.records.iter().rev().find_map(|r| if let LogRecord::End(e) = r { Some(e) } else { None })
    }
}

/// Reads the log at `path`; see [`parse_log`]. Fails only if the file cannot be read.
pub fn read_log(path: impl AsRef<Path>) -> io::Result<LogContents> {
    Ok(parse_log(&std::fs::read(path)?))
}

/// Parses a whole log, stopping at the first damage: bad or short magic (offset 0), a short
/// length prefix, CRC or payload, a CRC mismatch, a payload that does not decode to exactly one
/// [`LogRecord`], a first record that is not a header (or a header after the first record),
/// an unsupported `format_version`, or no header at all. Everything before it is returned.
pub fn parse_log(bytes: &[u8]) -> LogContents {
    let mut contents = LogContents::default();
    if let Err(damage) = parse_into(bytes, &mut contents) {
        contents.damage = Some(damage);
    }
    contents
}

fn parse_into(bytes: &[u8], out: &mut LogContents) -> Result<(), LogDamage> {
    let n = bytes.len().min(MAGIC.len());
    if bytes[..n] != MAGIC[..n] {
        return Err(LogDamage {
            offset: 0,
            reason: format!(
                "not a version {FORMAT_VERSION} flight log: starts with b\"{}\", expected b\"{}\"",
                bytes[..n].escape_ascii(),
                MAGIC.escape_ascii()
            ),
        });
    }
    if n < MAGIC.len() {
        return Err(LogDamage { offset: 0, reason: format!("truncated magic: {n} of {} bytes", MAGIC.len()) });
    }
    let mut offset = MAGIC.len();
    while offset < bytes.len() {
        let damage = |reason: String| LogDamage { offset: offset as u64, reason };
        let rest = &bytes[offset..];
        if rest.len() < 4 {
            return Err(damage(format!("truncated length prefix: {} of 4 bytes", rest.len())));
        }
        if rest.len() < FRAME_HEADER {
            return Err(damage(format!("truncated CRC: {} of 4 bytes", rest.len() - 4)));
        }
        let len = u32::from_le_bytes([rest[0], rest[1], rest[2], rest[3]]) as usize;
        let stored = u32::from_le_bytes([rest[4], rest[5], rest[6], rest[7]]);
        let body = &rest[FRAME_HEADER..];
        if body.len() < len {
            return Err(damage(format!("truncated payload: the record declares {len} bytes, {} remain", body.len())));
        }
        let payload = &body[..len];
        let computed = crc32fast::hash(payload);
        if computed != stored {
            return Err(damage(format!(
                "CRC mismatch: stored {stored:#010x}, computed {computed:#010x} over {len} payload bytes"
            )));
        }
        let (record, used) = codec::decode::<LogRecord>(payload)
            .map_err(|e| damage(format!("cannot decode the {len}-byte payload: {e}")))?;
        if used != len {
            return Err(damage(format!("the payload decodes from {used} of its {len} bytes")));
        }
        match record {
            LogRecord::Header(h) if out.header.is_none() => {
                if h.format_version != FORMAT_VERSION {
                    return Err(damage(format!(
                        "unsupported format_version {} (this reader reads {FORMAT_VERSION})",
                        h.format_version
                    )));
                }
                out.header = Some(h);
            }
            LogRecord::Header(h) => {
                return Err(damage(format!("a second Header record (run_id `{}`)", h.run_id)));
            }
            other if out.header.is_none() => {
                return Err(damage(format!("the first record is {}, not Header", other.name())));
            }
            other => out.records.push(other),
        }
        offset += FRAME_HEADER + len;
    }
    if out.header.is_none() {
        return Err(LogDamage { offset: offset as u64, reason: "no Header record after the magic".to_string() });
    }
    Ok(())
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

fn event_summary(e: &IoaaRecord, t: f64) -> io::Result<EventSummary> {
    let bad =
        |err: formation_core::ioaa::ParseNameError| invalid_data(format!("IOAA record at tick {}: {err}", e.tick));
    Ok(EventSummary {
        t,
        obstacle: e.obstacle,
        kind: e.kind.parse().map_err(bad)?,
        part: e.part.parse().map_err(bad)?,
        y: e.y,
        l_d: e.l_d,
        decision: e.decision.parse().map_err(bad)?,
    })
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
            LogRecord::Ioaa(e) => metrics.add_event_summary(event_summary(e, scenario.time(e.tick))?),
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
    ioaa: Vec<&'a IoaaRecord>,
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
    use formation_core::sim::Simulation;
    use std::path::PathBuf;

    /// A fresh, empty directory for one test.
    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("formation-flightlog-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn header(s: &Scenario) -> LogHeader {
        LogHeader {
            format_version: FORMAT_VERSION,
            run_id: "test-run".to_string(),
            mode: s.timing.mode,
            scenario_toml: s.to_toml(),
            robots: s.robot_names(),
            started_unix_ms: 1_700_000_000_000,
        }
    }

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
                w.write(&LogRecord::Ioaa(e.into())).unwrap();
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

    /// A small log: header, three ticks, an IOAA event, a correction and the end.
    fn small_log(dir: &Path) -> (Vec<u8>, Vec<LogRecord>) {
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
        records.push(LogRecord::Ioaa(IoaaRecord {
            tick: 2,
            obstacle: 1,
            kind: "detected".to_string(),
            part: "two".to_string(),
            y: 0.75,
            l_d: None,
            decision: "raise_phi1".to_string(),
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
    fn record_offsets(bytes: &[u8]) -> Vec<usize> {
        let mut offsets = vec![MAGIC.len()];
        let mut o = MAGIC.len();
        while o < bytes.len() {
            o += FRAME_HEADER + u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap()) as usize;
            offsets.push(o);
        }
        assert_eq!(o, bytes.len());
        offsets
    }

    #[test]
    fn small_log_reads_back() {
        let dir = temp_dir("small");
        let (bytes, records) = small_log(&dir);
        assert_eq!(&bytes[..8], MAGIC);
        let contents = parse_log(&bytes);
        assert_eq!(contents.damage, None);
        assert_eq!(contents.records, records);
        assert_eq!(contents.end().map(|e| e.reason.as_str()), Some("interrupted"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn truncation_reports_the_record_offset_and_keeps_what_precedes() {
        let dir = temp_dir("truncation");
        let (bytes, records) = small_log(&dir);
        let offsets = record_offsets(&bytes);
        assert_eq!(offsets.len(), records.len() + 2);
        for cut in [0, 1, 5, 7] {
            let c = parse_log(&bytes[..cut]);
            let d = c.damage.unwrap();
            assert_eq!(d.offset, 0, "cut at {cut}: {d}");
            assert!(d.reason.contains("truncated magic"), "{d}");
            assert_eq!(c.header, None);
            assert!(c.records.is_empty());
        }
        let c = parse_log(&bytes[..8]);
        assert_eq!(c.damage.map(|d| d.offset), Some(8));
        for (i, w) in offsets.windows(2).enumerate() {
            let (start, end) = (w[0], w[1]);
            for (cut, what) in [
                (start + 1, "length prefix"),
                (start + 3, "length prefix"),
                (start + 4, "CRC"),
                (start + 7, "CRC"),
                (start + 8, "payload"),
                (start + 11, "payload"),
                (end - 1, "payload"),
            ] {
                let c = parse_log(&bytes[..cut]);
                let d = c.damage.unwrap_or_else(|| panic!("cut at {cut}: no damage"));
                assert_eq!(d.offset, start as u64, "cut at {cut}: {d}");
                assert!(d.reason.contains(&format!("truncated {what}")), "cut at {cut}: {d}");
                assert_eq!(c.header.is_some(), i > 0, "cut at {cut}");
                assert_eq!(c.records, records[..i.saturating_sub(1)], "cut at {cut}");
            }
            // Cut on the boundary: clean, with every record before it.
            let c = parse_log(&bytes[..end]);
            assert_eq!(c.damage, None, "cut at {end}");
            assert_eq!(c.records, records[..i]);
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn flipped_payload_byte_is_a_crc_error_at_its_record() {
        let dir = temp_dir("flip");
        let (bytes, records) = small_log(&dir);
        let offsets = record_offsets(&bytes);
        for i in 0..=records.len() {
            let mut b = bytes.clone();
            b[offsets[i] + FRAME_HEADER + 5] ^= 0x10;
            let c = parse_log(&b);
            let d = c.damage.unwrap();
            assert_eq!(d.offset, offsets[i] as u64, "{d}");
            assert!(d.reason.starts_with("CRC mismatch"), "{d}");
            assert_eq!(c.records, records[..i.saturating_sub(1)]);
        }
        let mut b = bytes.clone();
        b[offsets[2] + 4] ^= 1; // the stored CRC itself
        assert_eq!(parse_log(&b).damage.map(|d| d.offset), Some(offsets[2] as u64));
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// One frame around `payload`, with a correct CRC.
    fn frame(payload: &[u8]) -> Vec<u8> {
        let mut f = (payload.len() as u32).to_le_bytes().to_vec();
        f.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
        f.extend_from_slice(payload);
        f
    }

    fn encoded(record: &LogRecord) -> Vec<u8> {
        let mut b = Vec::new();
        codec::encode_into(record, &mut b).unwrap();
        b
    }

    fn test_header() -> LogHeader {
        header(&Scenario::load("paper-part1", &[]).unwrap())
    }

    #[test]
    fn wrong_version_is_rejected() {
        let dir = temp_dir("version");
        let h = LogHeader { format_version: 2, ..test_header() };
        let e = LogWriter::create(dir.join("v2.fmlog"), &h).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidInput);
        assert!(e.to_string().contains("format_version 2"), "{e}");

        let mut b = MAGIC.to_vec();
        b.extend(frame(&encoded(&LogRecord::Header(h))));
        b.extend(frame(&encoded(&LogRecord::End(EndRecord { ticks: 0, reason: "x".into(), wall_time_s: 0.0 }))));
        let c = parse_log(&b);
        assert_eq!(c.header, None);
        assert!(c.records.is_empty());
        let d = c.damage.unwrap();
        assert_eq!(d.offset, 8);
        assert!(d.reason.contains("unsupported format_version 2"), "{d}");

        let mut b = b"FMLOG\0v2".to_vec();
        b.extend(frame(&encoded(&LogRecord::Header(test_header()))));
        let d = parse_log(&b).damage.unwrap();
        assert_eq!(d.offset, 0);
        assert!(d.reason.contains(r#"b"FMLOG\x00v2""#), "{d}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn structural_damage() {
        let end = LogRecord::End(EndRecord { ticks: 0, reason: "completed".into(), wall_time_s: 0.0 });
        let head = frame(&encoded(&LogRecord::Header(test_header())));

        // First record not a header.
        let mut b = MAGIC.to_vec();
        b.extend(frame(&encoded(&end)));
        let d = parse_log(&b).damage.unwrap();
        assert_eq!((d.offset, d.reason.as_str()), (8, "the first record is End, not Header"));

        // A payload with a good CRC that is not a record, and one with trailing bytes.
        let mut b = MAGIC.to_vec();
        b.extend(&head);
        b.extend(frame(&[0xff; 5]));
        let c = parse_log(&b);
        let d = c.damage.unwrap();
        assert_eq!(d.offset, 8 + head.len() as u64);
        assert!(d.reason.starts_with("cannot decode"), "{d}");
        assert_eq!(c.header, Some(test_header()));
        let mut long = encoded(&end);
        long.push(0);
        let mut b = MAGIC.to_vec();
        b.extend(&head);
        b.extend(frame(&long));
        assert!(parse_log(&b).damage.unwrap().reason.contains("decodes from"));

        // A second header.
        let mut b = MAGIC.to_vec();
        b.extend(&head);
        b.extend(frame(&encoded(&end)));
        b.extend(&head);
        let c = parse_log(&b);
        assert_eq!(c.records, vec![end]);
        let d = c.damage.unwrap();
        assert_eq!(d.offset, 8 + head.len() as u64 + frame(&encoded(&c.records[0])).len() as u64);
        assert!(d.reason.contains("second Header"), "{d}");

        // Not a flight log at all.
        let d = parse_log(b"t,robot,x,y\n").damage.unwrap();
        assert_eq!(d.offset, 0);
        assert!(d.reason.starts_with("not a version 1 flight log"), "{d}");
    }

    #[test]
    fn writer_flushes_every_hundred_records() {
        let dir = temp_dir("flush");
        let path = dir.join("live.fmlog");
        let mut w = LogWriter::create(&path, &test_header()).unwrap();
        let c = read_log(&path).unwrap();
        assert_eq!((c.header.is_some(), c.records.len(), c.damage), (true, 0, None));
        let rec = LogRecord::Correction(CorrectionRecord { tick: 1, du: [0.0; 2], lambda: vec![] });
        let on_disk = || read_log(&path).unwrap().records.len() as u32;
        for _ in 0..FLUSH_EVERY - 1 {
            w.write(&rec).unwrap();
        }
        assert_eq!(on_disk(), 0, "buffered");
        w.write(&rec).unwrap();
        let c = read_log(&path).unwrap();
        assert_eq!(c.records.len() as u32, FLUSH_EVERY, "the 100th record after the header flushes");
        assert_eq!(c.damage, None);
        w.write(&rec).unwrap();
        assert_eq!(on_disk(), FLUSH_EVERY, "buffered until the next flush");
        w.flush().unwrap();
        assert_eq!(on_disk(), FLUSH_EVERY + 1);
        let e = w.write(&LogRecord::Header(test_header())).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidInput);
        for _ in 0..2 * FLUSH_EVERY {
            w.write(&rec).unwrap();
        }
        assert_eq!(on_disk(), 3 * FLUSH_EVERY + 1);
        w.write(&rec).unwrap();
        w.finish().unwrap();
        assert_eq!(on_disk(), 3 * FLUSH_EVERY + 2);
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
        if let Some(LogRecord::Ioaa(e)) = c.records.iter_mut().find(|r| matches!(r, LogRecord::Ioaa(_))) {
            e.decision = "raise_phi1+sideways".to_string();
        }
        let e = summarise(&c).unwrap_err();
        assert_eq!(e.to_string(), "IOAA record at tick 2: unknown IOAA decision `raise_phi1+sideways`");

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
