//! Fault analysis: when each fault was detected, restarted and back in formation.

use super::format::{LogRecord, RowRecord};
use super::reader::LogContents;
use formation_core::faults::FaultKind;
use serde::Serialize;

/// One fault in `summary.json → faults`: seconds of run time, null where it never happened.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultSummary {
    /// The process.
    pub robot: String,
    /// What happened to it.
    pub kind: FaultKind,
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
            match f.kind {
                FaultKind::Restart | FaultKind::Cont => {
                    if let Some(open) = out.iter_mut().rev().find(|o| o.robot == f.robot && o.restarted_at.is_none()) {
                        open.restarted_at = Some(f.at);
                    }
                }
                FaultKind::Exit if out.iter().any(|o| o.robot == f.robot && o.restarted_at.is_none()) => {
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
                    kind: f.kind,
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
