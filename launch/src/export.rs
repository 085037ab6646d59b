//! `formation export`: a flight log back to `trajectory.csv` + `summary.json`, or to one JSON
//! document, or to an MCAP file (see [`crate::mcap_export`]), as far as the log is readable.

use anyhow::Context;
use formation_core::record::Summary;
use formation_log::flightlog::{self, EndRecord, LogDamage, LogRecord};
use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

/// What [`export`] read and wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportReport {
    /// The flight log read.
    pub log: PathBuf,
    /// Tick records exported.
    pub ticks: usize,
    /// IOAA event records exported.
    pub ioaa_events: usize,
    /// Corrective-control records exported.
    pub corrections: usize,
    /// The End record; none if the run did not finish (or the log breaks before it).
    pub end: Option<EndRecord>,
    /// Where the log is damaged; everything before it was exported.
    pub damage: Option<LogDamage>,
    /// The summary written as `summary.json`, when CSV output was requested.
    pub summary: Option<Summary>,
    /// Messages written per MCAP topic, when MCAP output was requested.
    pub mcap_topics: Option<BTreeMap<String, u64>>,
    /// The files written, in order.
    pub written: Vec<PathBuf>,
}

impl fmt::Display for ExportReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {} ticks, {} IOAA events, {} corrections",
            self.log.display(),
            self.ticks,
            self.ioaa_events,
            self.corrections
        )?;
        match &self.end {
            Some(e) => write!(f, "; ended `{}` after {} ticks in {:.3} s", e.reason, e.ticks, e.wall_time_s)?,
            None => write!(f, "; no End record")?,
        }
        if let Some(d) = &self.damage {
            write!(f, "\ndamaged at {d}")?;
        }
        if let Some(s) = &self.summary {
            write!(f, "\n{}", s.human().trim_end())?;
        }
        if let Some(topics) = &self.mcap_topics {
            let messages: u64 = topics.values().sum();
            write!(f, "\nMCAP: {} channels, {messages} messages", topics.len())?;
        }
        for p in &self.written {
            write!(f, "\nwrote {}", p.display())?;
        }
        Ok(())
    }
}

/// Reads the flight log at `log` and writes `trajectory.csv` and `summary.json` into `csv_dir`
/// and/or the whole log as JSON to `json` and/or as MCAP to `mcap`. A damaged log is exported up to the damage, which
/// the report gives; it is not an error. Errors: the log cannot be read, an output cannot be
/// written, or (CSV and MCAP only) the log has no usable header (the JSON, if asked for, is
/// written first, then the MCAP).
pub fn export(
    log: &Path,
    csv_dir: Option<&Path>,
    json: Option<&Path>,
    mcap: Option<&Path>,
) -> anyhow::Result<ExportReport> {
    let contents = flightlog::read_log(log).with_context(|| format!("cannot read flight log {}", log.display()))?;
    let mut written = Vec::new();
    if let Some(path) = json {
        flightlog::export_json(&contents, path)
            .with_context(|| format!("cannot export {} as JSON to {}", log.display(), path.display()))?;
        written.push(path.to_path_buf());
    }
    let mcap_topics = match mcap {
        Some(path) => {
            let counts = crate::mcap_export::export_mcap(&contents, path)
                .with_context(|| format!("cannot export {} as MCAP to {}", log.display(), path.display()))?;
            written.push(path.to_path_buf());
            Some(counts)
        }
        None => None,
    };
    let summary = match csv_dir {
        Some(dir) => {
            let summary = flightlog::export_csv(&contents, dir)
                .with_context(|| format!("cannot export {} to {}", log.display(), dir.display()))?;
            written.push(dir.join("trajectory.csv"));
            written.push(dir.join("summary.json"));
            Some(summary)
        }
        None => None,
    };
    let count = |f: fn(&LogRecord) -> bool| contents.records.iter().filter(|r| f(r)).count();
    Ok(ExportReport {
        log: log.to_path_buf(),
        ticks: count(|r| matches!(r, LogRecord::Tick(_))),
        ioaa_events: count(|r| matches!(r, LogRecord::Ioaa(_))),
        corrections: count(|r| matches!(r, LogRecord::Correction(_))),
        end: contents.end().cloned(),
        damage: contents.damage,
        summary,
        mcap_topics,
        written,
    })
}
