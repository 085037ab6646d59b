//! Loop-closure latency as an HDR histogram: from the plant publishing tick k until every
//! command of tick k is back. The plant (`plant --latency-histogram FILE`) and the benchmark's
//! floor write [`LatencyFile`]s; `formation-floor` merges and summarises them.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Highest latency the histogram holds (ns): 60 s; longer ones are clamped.
const MAX_NS: u64 = 60_000_000_000;

/// A latency histogram in nanoseconds, 3 significant digits.
#[derive(Debug, Clone)]
pub struct Latency {
    hist: hdrhistogram::Histogram<u64>,
}

/// The percentiles of a histogram (µs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Median (µs).
    pub p50_us: f64,
    /// 90th percentile (µs).
    pub p90_us: f64,
    /// 99th percentile (µs).
    pub p99_us: f64,
    /// 99.9th percentile (µs).
    pub p999_us: f64,
    /// Largest sample (µs).
    pub max_us: f64,
    /// Number of samples.
    pub samples: u64,
}

/// What a latency file holds: the percentiles and the histogram's recorded (value ns, count)
/// buckets, so that several runs merge exactly.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LatencyFile {
    /// The percentiles of `buckets`.
    pub summary: Percentiles,
    /// (value ns, count) of every non-empty bucket.
    pub buckets: Vec<(u64, u64)>,
}

impl Default for Latency {
    fn default() -> Self {
        Self::new()
    }
}

impl Latency {
    /// An empty histogram.
    pub fn new() -> Self {
        // 1 ns .. 60 s at 3 significant digits is a valid configuration.
        #[allow(clippy::expect_used)]
        let hist = hdrhistogram::Histogram::new_with_bounds(1, MAX_NS, 3).expect("valid histogram bounds");
        Self { hist }
    }

    /// Records one latency (ns), clamped to 1 ns .. 60 s.
    pub fn record_ns(&mut self, ns: i64) {
        self.record_n(ns.clamp(1, MAX_NS as i64) as u64, 1);
    }

    fn record_n(&mut self, ns: u64, n: u64) {
        self.hist.saturating_record_n(ns.clamp(1, MAX_NS), n);
    }

    /// Adds every sample of `other`.
    pub fn merge(&mut self, other: &Latency) {
        for v in other.hist.iter_recorded() {
            self.record_n(v.value_iterated_to(), v.count_at_value());
        }
    }

    /// Number of samples.
    pub fn len(&self) -> u64 {
        self.hist.len()
    }

    /// No sample yet.
    pub fn is_empty(&self) -> bool {
        self.hist.is_empty()
    }

    /// p50, p90, p99, p99.9, max and the sample count.
    pub fn percentiles(&self) -> Percentiles {
        let us = |q: f64| self.hist.value_at_quantile(q) as f64 / 1e3;
        Percentiles {
            p50_us: us(0.5),
            p90_us: us(0.9),
            p99_us: us(0.99),
            p999_us: us(0.999),
            max_us: self.hist.max() as f64 / 1e3,
            samples: self.hist.len(),
        }
    }

    /// The file form.
    pub fn to_file(&self) -> LatencyFile {
        LatencyFile {
            summary: self.percentiles(),
            buckets: self.hist.iter_recorded().map(|v| (v.value_iterated_to(), v.count_at_value())).collect(),
        }
    }

    /// Back from the file form.
    pub fn from_file(f: &LatencyFile) -> Self {
        let mut l = Self::new();
        for &(v, n) in &f.buckets {
            l.record_n(v, n);
        }
        l
    }

    /// Writes the file form as JSON to `path`.
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let text = serde_json::to_string(&self.to_file())?;
        std::fs::write(path, text).map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))
    }

    /// Reads a file written by [`Latency::write`].
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("reading {}: {e}", path.display()))?;
        let f: LatencyFile =
            serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("parsing {}: {e}", path.display()))?;
        Ok(Self::from_file(&f))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_and_round_trip() {
        let mut l = Latency::new();
        for us in 1..=1000 {
            l.record_ns(us * 1000);
        }
        let p = l.percentiles();
        assert_eq!(p.samples, 1000);
        assert!((p.p50_us - 500.0).abs() < 1.0, "{p:?}");
        assert!((p.max_us - 1000.0).abs() < 1.0, "{p:?}");
        let back = Latency::from_file(&l.to_file());
        assert_eq!(back.percentiles(), p);
        let mut m = Latency::new();
        m.merge(&l);
        m.merge(&l);
        assert_eq!(m.len(), 2000);
        l.record_ns(-5);
        assert_eq!(l.len(), 1001);
    }
}
