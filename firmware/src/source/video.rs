//! Raw rgb24 video on a byte stream (stdin): `ffmpeg -i flight.mp4 -f rawvideo -pix_fmt rgb24 -`.
//!
//! Frame k is `width·height·3` bytes; its capture time is `t0_us + round(k·1e6/fps)`. A stream
//! that ends inside a frame yields one [`SourceError::Truncated`] and then ends.

use super::{FrameSource, SourceError};
use crate::frame::{CapturedFrame, RgbFrame};
use std::io::{ErrorKind, Read};

/// Raw video geometry and timing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RawVideoFormat {
    /// Frame width, pixels.
    pub width_px: u32,
    /// Frame height, pixels.
    pub height_px: u32,
    /// Frames per second (> 0).
    pub fps: f64,
    /// Capture time of frame 0, µs (camera clock).
    pub t0_us: u64,
}

/// Why a raw video format is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FormatError {
    /// Bad `WxH`.
    #[error("bad frame size {0:?} (expected WxH, e.g. 3840x2160)")]
    Size(String),
    /// Zero, negative or non-finite frame rate.
    #[error("bad frame rate {0}")]
    Fps(f64),
}

impl RawVideoFormat {
    /// A checked format.
    pub fn new(width_px: u32, height_px: u32, fps: f64, t0_us: u64) -> Result<Self, FormatError> {
        if width_px == 0 || height_px == 0 || RgbFrame::byte_len(width_px, height_px).is_none() {
            return Err(FormatError::Size(format!("{width_px}x{height_px}")));
        }
        if !(fps.is_finite() && fps > 0.0 && fps <= 1000.0) {
            return Err(FormatError::Fps(fps));
        }
        Ok(Self {
            width_px,
            height_px,
            fps,
            t0_us,
        })
    }

    /// Parse `WxH`.
    pub fn parse_size(text: &str) -> Result<(u32, u32), FormatError> {
        let bad = || FormatError::Size(text.to_string());
        let (w, h) = text.split_once(['x', 'X']).ok_or_else(bad)?;
        let w: u32 = w.trim().parse().map_err(|_| bad())?;
        let h: u32 = h.trim().parse().map_err(|_| bad())?;
        if w == 0 || h == 0 || w > 16384 || h > 16384 {
            return Err(bad());
        }
        Ok((w, h))
    }

    /// Capture time of frame `k`, µs.
    pub fn capture_time_us(&self, k: u64) -> u64 {
        self.t0_us + (k as f64 * 1e6 / self.fps).round() as u64
    }
}

/// Raw rgb24 frames from any reader.
pub struct RawVideoSource<R> {
    reader: R,
    format: RawVideoFormat,
    next_index: u64,
    done: bool,
}

impl<R: Read + Send> RawVideoSource<R> {
    /// A source reading `reader`.
    pub fn new(reader: R, format: RawVideoFormat) -> Self {
        Self {
            reader,
            format,
            next_index: 0,
            done: false,
        }
    }

    /// Fill `buf` as far as the stream allows; returns the bytes read.
    fn fill(&mut self, buf: &mut [u8]) -> Result<usize, std::io::Error> {
        let mut got = 0;
        while got < buf.len() {
            match self.reader.read(&mut buf[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(got)
    }
}

impl<R: Read + Send> FrameSource for RawVideoSource<R> {
    fn next_frame(&mut self) -> Option<Result<CapturedFrame, SourceError>> {
        if self.done {
            return None;
        }
        let expected = RgbFrame::byte_len(self.format.width_px, self.format.height_px)?;
        let mut data = vec![0u8; expected];
        let index = self.next_index;
        match self.fill(&mut data) {
            Ok(0) => {
                self.done = true;
                None
            }
            Ok(got) if got < expected => {
                self.done = true;
                Some(Err(SourceError::Truncated {
                    index,
                    got,
                    expected,
                }))
            }
            Ok(_) => {
                self.next_index += 1;
                Some(Ok(CapturedFrame {
                    index,
                    capture_time_us: self.format.capture_time_us(index),
                    image: RgbFrame {
                        width_px: self.format.width_px,
                        height_px: self.format.height_px,
                        data,
                    },
                }))
            }
            Err(e) => {
                self.done = true;
                Some(Err(SourceError::Io(e)))
            }
        }
    }

    fn describe(&self) -> String {
        format!(
            "raw rgb24 video {}x{} at {} fps",
            self.format.width_px, self.format.height_px, self.format.fps
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reader that hands out at most 7 bytes per call and fails with `Interrupted` every
    /// other call.
    struct Choppy {
        data: Vec<u8>,
        pos: usize,
        calls: usize,
    }

    impl Read for Choppy {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            self.calls += 1;
            if self.calls.is_multiple_of(2) {
                return Err(ErrorKind::Interrupted.into());
            }
            let n = buf.len().min(7).min(self.data.len() - self.pos);
            buf[..n].copy_from_slice(&self.data[self.pos..self.pos + n]);
            self.pos += n;
            Ok(n)
        }
    }

    #[test]
    fn frames_times_and_truncated_tail() {
        let fmt = RawVideoFormat::new(4, 2, 25.0, 1_000_000).unwrap();
        let mut data: Vec<u8> = (0..24 * 2).map(|i| i as u8).collect();
        data.extend_from_slice(&[9; 10]); // a partial third frame
        let mut src = RawVideoSource::new(
            Choppy {
                data,
                pos: 0,
                calls: 0,
            },
            fmt,
        );
        let f0 = src.next_frame().unwrap().unwrap();
        assert_eq!((f0.index, f0.capture_time_us), (0, 1_000_000));
        assert_eq!(f0.image.data[23], 23);
        let f1 = src.next_frame().unwrap().unwrap();
        assert_eq!((f1.index, f1.capture_time_us), (1, 1_040_000));
        assert_eq!(f1.image.data[0], 24);
        assert!(matches!(
            src.next_frame(),
            Some(Err(SourceError::Truncated {
                index: 2,
                got: 10,
                expected: 24
            }))
        ));
        assert!(src.next_frame().is_none());
    }

    #[test]
    fn format_checks() {
        assert_eq!(RawVideoFormat::parse_size("3840x2160"), Ok((3840, 2160)));
        assert!(RawVideoFormat::parse_size("3840*2160").is_err());
        assert!(RawVideoFormat::parse_size("0x10").is_err());
        assert!(RawVideoFormat::new(4, 4, 0.0, 0).is_err());
        assert!(RawVideoFormat::new(4, 4, f64::NAN, 0).is_err());
        let f = RawVideoFormat::new(4, 4, 29.97, 0).unwrap();
        assert_eq!(f.capture_time_us(30), 1_001_001);
    }
}
