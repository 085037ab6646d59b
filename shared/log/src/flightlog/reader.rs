//! The reader: a log's records up to the first damage.

use super::format::{EndRecord, FORMAT_VERSION, FRAME_HEADER, LogHeader, LogRecord, MAGIC, TickFrame};
use crate::codec;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::io;
use std::path::Path;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flightlog::LogWriter;
    use crate::flightlog::test_support::{record_offsets, small_log, temp_dir, test_header};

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

    #[test]
    fn wrong_version_is_rejected() {
        let dir = temp_dir("version");
        // A version this reader does not read (the last one, or the next).
        let other = FORMAT_VERSION + 1;
        let h = LogHeader { format_version: other, ..test_header() };
        let e = LogWriter::create(dir.join("other.fmlog"), &h).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidInput);
        assert!(e.to_string().contains(&format!("format_version {other}")), "{e}");

        let mut b = MAGIC.to_vec();
        b.extend(frame(&encoded(&LogRecord::Header(h))));
        b.extend(frame(&encoded(&LogRecord::End(EndRecord { ticks: 0, reason: "x".into(), wall_time_s: 0.0 }))));
        let c = parse_log(&b);
        assert_eq!(c.header, None);
        assert!(c.records.is_empty());
        let d = c.damage.unwrap();
        assert_eq!(d.offset, 8);
        assert!(d.reason.contains(&format!("unsupported format_version {other}")), "{d}");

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
        assert!(d.reason.starts_with(&format!("not a version {FORMAT_VERSION} flight log")), "{d}");
    }
}
