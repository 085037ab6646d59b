//! The writer: [`LogWriter`] appends CRC-checked frames to a log file.

use super::format::{FORMAT_VERSION, FRAME_HEADER, LogHeader, LogRecord, MAGIC};
use crate::codec;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

/// [`LogWriter`] flushes once this many records are pending.
pub const FLUSH_EVERY: u32 = 100;
/// [`LogWriter`]'s buffer (bytes): larger than [`FLUSH_EVERY`] ticks of a few robots, so the
/// periodic flush, not the buffer filling, decides when records reach the file.
const WRITE_BUFFER: usize = 64 * 1024;

fn invalid_input(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, msg)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flightlog::format::CorrectionRecord;
    use crate::flightlog::read_log;
    use crate::flightlog::test_support::{temp_dir, test_header};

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
}
