//! Micro-benchmarks of the flight log codec: one tick frame encoded (bincode + CRC, as
//! `LogWriter` frames it) and decoded (CRC check + bincode, as `parse_log` reads it), for 3 and
//! 9 robots, and `parse_log` of a whole 1000-tick log.

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)] // Benchmark code.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use formation_core::scenario::TimingMode;
use formation_log::codec;
use formation_log::flightlog::{FORMAT_VERSION, LogHeader, LogRecord, LogWriter, RowRecord, TickFrame, parse_log};
use std::hint::black_box;

fn frame(robots: usize, tick: u64) -> LogRecord {
    let row = |r: usize| {
        let f = r as f64 + tick as f64 * 1e-3;
        RowRecord {
            truth: [f, f + 0.5, 0.25],
            estimate: [f + 0.01, f + 0.49, 0.26],
            desired: [f - 1.0, f + 1.0],
            command: [0.98, -0.3],
            l: 1.5,
            phi: 2.09,
        }
    };
    LogRecord::Tick(TickFrame {
        tick,
        t: tick as f64 * 0.01,
        rows: (0..robots).map(row).collect(),
        missed: vec![],
        lost: vec![],
        rejected: vec![],
        period_error_ns: None,
    })
}

/// Encodes like `LogWriter`: 8-byte header (length, CRC) + bincode payload.
fn encode_frame(record: &LogRecord, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&[0; 8]);
    let n = codec::encode_into(record, out).unwrap();
    let crc = crc32fast::hash(&out[8..]);
    out[..4].copy_from_slice(&(n as u32).to_le_bytes());
    out[4..8].copy_from_slice(&crc.to_le_bytes());
}

/// Decodes like `parse_log`: CRC check, then bincode.
fn decode_frame(bytes: &[u8]) -> LogRecord {
    let len = u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]) as usize;
    let stored = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
    let payload = &bytes[8..8 + len];
    assert_eq!(crc32fast::hash(payload), stored);
    codec::decode::<LogRecord>(payload).unwrap().0
}

fn frames(c: &mut Criterion) {
    for robots in [3, 9] {
        let rec = frame(robots, 1234);
        let mut buf = Vec::with_capacity(2048);
        encode_frame(&rec, &mut buf);
        let mut g = c.benchmark_group(format!("flight log frame, {robots} robots"));
        g.throughput(Throughput::Bytes(buf.len() as u64));
        g.bench_function("encode (bincode + CRC)", |b| {
            let mut out = Vec::with_capacity(2048);
            b.iter(|| {
                encode_frame(black_box(&rec), &mut out);
                black_box(out.len())
            })
        });
        g.bench_function("decode (CRC + bincode)", |b| b.iter(|| black_box(decode_frame(black_box(&buf)))));
        g.finish();
    }
}

fn whole_log(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("formation-bench-flightlog-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("flight.log");
    let header = LogHeader {
        format_version: FORMAT_VERSION,
        run_id: "bench".into(),
        mode: TimingMode::Lockstep,
        scenario_toml: String::new(),
        robots: vec!["leader".into(), "f1".into(), "f2".into()],
        started_unix_ms: 0,
    };
    let mut w = LogWriter::create(&path, &header).unwrap();
    for k in 0..1000 {
        w.write(&frame(3, k)).unwrap();
    }
    w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let mut g = c.benchmark_group("flight log");
    g.throughput(Throughput::Bytes(bytes.len() as u64));
    g.bench_function("parse_log, 1000 ticks x 3 robots", |b| {
        b.iter(|| {
            let c = parse_log(black_box(&bytes));
            assert!(c.damage.is_none());
            black_box(c.records.len())
        })
    });
    g.finish();
}

criterion_group!(benches, frames, whole_log);
criterion_main!(benches);
