//! The file format: the magic, the version, and the records a log holds.

use formation_core::ioaa::IoaaEvent;
use formation_core::record::Row;
use formation_core::scenario::TimingMode;
use serde::{Deserialize, Serialize};

/// The first 8 bytes of every flight log.
pub const MAGIC: &[u8; 8] = b"FMLOG\0v1";
/// The format version written in the header record (2: fault kinds, IOAA event kinds and
/// parts as enums, no longer strings).
pub const FORMAT_VERSION: u32 = 2;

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
    /// An IOAA event, as the leader's controller made it.
    Ioaa(IoaaEvent),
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
    /// What happened.
    pub kind: formation_core::faults::FaultKind,
    /// Run time (s) of the last tick recorded when it happened.
    pub at: f64,
}

impl LogRecord {
    /// The variant's name, for messages.
    pub(super) fn name(&self) -> &'static str {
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
pub(super) const FRAME_HEADER: usize = 8;
