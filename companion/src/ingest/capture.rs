//! Raw MAVLink capture files, tlog style: each record is an 8-byte big-endian timestamp (µs since the
//! Unix epoch, as MAVProxy and Mission Planner write them) followed by one raw MAVLink frame (v1 or v2,
//! signature included). `sagscope-ground serve --capture FILE` records every frame it receives;
//! `sagscope-ground replay FILE` feeds such a file through the same ingest path.
//!
//! The reader never panics on a damaged file: a record whose magic byte is wrong or whose frame runs past
//! the end stops the iteration with a [`CaptureError`] carrying the byte offset.

use std::io::{self, BufWriter, Read, Write};
use std::path::Path;

/// MAVLink 2 start byte.
pub const MAGIC_V2: u8 = 0xFD;
/// MAVLink 1 start byte.
pub const MAGIC_V1: u8 = 0xFE;
/// Length of a MAVLink 2 signature block.
const SIGNATURE_LEN: usize = 13;

/// A capture file that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("capture i/o: {0}")]
    Io(#[from] io::Error),
    #[error("capture record at byte {offset}: bad MAVLink start byte {byte:#04x}")]
    BadMagic { offset: usize, byte: u8 },
    #[error(
        "capture record at byte {offset} is truncated ({needed} bytes needed, {available} left)"
    )]
    Truncated {
        offset: usize,
        needed: usize,
        available: usize,
    },
}

/// One record of a capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CaptureRecord<'a> {
    /// Receive time, µs since the Unix epoch.
    pub timestamp_us: u64,
    /// One raw MAVLink frame.
    pub frame: &'a [u8],
}

/// Total length of the MAVLink frame that starts `bytes`, if the header is there.
pub fn frame_len(bytes: &[u8]) -> Option<Result<usize, u8>> {
    let magic = *bytes.first()?;
    match magic {
        MAGIC_V2 => {
            let len = usize::from(*bytes.get(1)?);
            let incompat = *bytes.get(2)?;
            let signed = if incompat & 0x01 != 0 {
                SIGNATURE_LEN
            } else {
                0
            };
            Some(Ok(10 + len + 2 + signed))
        }
        MAGIC_V1 => {
            let len = usize::from(*bytes.get(1)?);
            Some(Ok(6 + len + 2))
        }
        other => Some(Err(other)),
    }
}

/// Iterates the records of an in-memory capture.
#[derive(Debug, Clone)]
pub struct CaptureReader<'a> {
    bytes: &'a [u8],
    offset: usize,
    failed: bool,
}

impl<'a> CaptureReader<'a> {
    pub fn new(bytes: &'a [u8]) -> Self {
        Self {
            bytes,
            offset: 0,
            failed: false,
        }
    }
}

impl<'a> Iterator for CaptureReader<'a> {
    type Item = Result<CaptureRecord<'a>, CaptureError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed || self.offset >= self.bytes.len() {
            return None;
        }
        let offset = self.offset;
        let rest = &self.bytes[offset..];
        let truncated = |needed: usize| CaptureError::Truncated {
            offset,
            needed,
            available: rest.len(),
        };
        let fail = |this: &mut Self, e: CaptureError| {
            this.failed = true;
            Some(Err(e))
        };
        let Some(ts_bytes) = rest.get(..8) else {
            return fail(self, truncated(8));
        };
        let mut ts = [0u8; 8];
        ts.copy_from_slice(ts_bytes);
        let timestamp_us = u64::from_be_bytes(ts);
        let frame_part = &rest[8..];
        let len = match frame_len(frame_part) {
            None => return fail(self, truncated(8 + 3)),
            Some(Err(byte)) => {
                return fail(
                    self,
                    CaptureError::BadMagic {
                        offset: offset + 8,
                        byte,
                    },
                );
            }
            Some(Ok(len)) => len,
        };
        let Some(frame) = frame_part.get(..len) else {
            return fail(self, truncated(8 + len));
        };
        self.offset += 8 + len;
        Some(Ok(CaptureRecord {
            timestamp_us,
            frame,
        }))
    }
}

/// Reads a whole capture file into memory.
pub fn read_capture_file(path: &Path) -> Result<Vec<u8>, CaptureError> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)?.read_to_end(&mut bytes)?;
    Ok(bytes)
}

/// Appends records to a capture file.
#[derive(Debug)]
pub struct CaptureWriter {
    out: BufWriter<std::fs::File>,
    records: u64,
}

impl CaptureWriter {
    /// Creates (truncating) the capture file.
    pub fn create(path: &Path) -> Result<Self, CaptureError> {
        Ok(Self {
            out: BufWriter::new(std::fs::File::create(path)?),
            records: 0,
        })
    }

    /// Appends one raw frame received at `timestamp_us` (µs since the Unix epoch).
    pub fn write(&mut self, timestamp_us: u64, frame: &[u8]) -> Result<(), CaptureError> {
        self.out.write_all(&timestamp_us.to_be_bytes())?;
        self.out.write_all(frame)?;
        self.records += 1;
        Ok(())
    }

    /// Flushes buffered records to the file.
    pub fn flush(&mut self) -> Result<(), CaptureError> {
        self.out.flush()?;
        Ok(())
    }

    /// Records written so far.
    pub fn records(&self) -> u64 {
        self.records
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v2_frame(len: u8, signed: bool) -> Vec<u8> {
        let mut f = vec![
            MAGIC_V2,
            len,
            u8::from(signed),
            0,
            7,
            1,
            191,
            0x81,
            0x01,
            0x00,
        ];
        f.extend(std::iter::repeat_n(0x55, usize::from(len) + 2));
        if signed {
            f.extend([0xaa; SIGNATURE_LEN]);
        }
        f
    }

    #[test]
    fn round_trip_and_damage() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.tlog");
        let frames = [v2_frame(128, true), v2_frame(3, false), {
            let mut v1 = vec![MAGIC_V1, 2, 0, 1, 1, 0];
            v1.extend([1, 2, 3, 4]);
            v1
        }];
        let mut w = CaptureWriter::create(&path).unwrap();
        for (i, f) in frames.iter().enumerate() {
            w.write(1_000 + i as u64, f).unwrap();
        }
        w.flush().unwrap();
        let bytes = read_capture_file(&path).unwrap();
        let got: Vec<_> = CaptureReader::new(&bytes)
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(got.len(), 3);
        for (i, (g, f)) in got.iter().zip(&frames).enumerate() {
            assert_eq!(g.timestamp_us, 1_000 + i as u64);
            assert_eq!(g.frame, f.as_slice());
        }
        // Cut in the middle of the second frame: first record, then a Truncated error, then nothing.
        let cut = 8 + frames[0].len() + 8 + 5;
        let recs: Vec<_> = CaptureReader::new(&bytes[..cut]).collect();
        assert_eq!(recs.len(), 2);
        assert!(matches!(recs[1], Err(CaptureError::Truncated { .. })));
        // Garbage start byte.
        let mut bad = bytes.clone();
        bad[8] = 0x00;
        let recs: Vec<_> = CaptureReader::new(&bad).collect();
        assert!(matches!(
            recs[0],
            Err(CaptureError::BadMagic { offset: 8, byte: 0 })
        ));
        assert_eq!(recs.len(), 1);
    }
}
