//! Decoded camera frames as they enter the onboard pipeline.
//!
//! A frame is a packed rgb24 image (row-major, 3 bytes per pixel, no row padding) plus its
//! capture time on the autopilot boot-time basis (see [`CapturedFrame`]).

use thiserror::Error;

/// A packed rgb24 image: `data.len() == width_px * height_px * 3`, row-major, no padding.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbFrame {
    /// Width in pixels.
    pub width_px: u32,
    /// Height in pixels.
    pub height_px: u32,
    /// rgb24, row-major.
    pub data: Vec<u8>,
}

/// Why an [`RgbFrame`] could not be built from raw parts.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum FrameError {
    /// Zero width or height.
    #[error("frame has an empty dimension: {width_px}x{height_px}")]
    EmptyDimension {
        /// Offending width.
        width_px: u32,
        /// Offending height.
        height_px: u32,
    },
    /// The buffer length does not match `width_px * height_px * 3`.
    #[error("frame {width_px}x{height_px} needs {expected} bytes, got {actual}")]
    WrongLength {
        /// Width in pixels.
        width_px: u32,
        /// Height in pixels.
        height_px: u32,
        /// Bytes required.
        expected: usize,
        /// Bytes supplied.
        actual: usize,
    },
}

impl RgbFrame {
    /// Number of bytes an rgb24 frame of this size occupies, or `None` on overflow.
    pub fn byte_len(width_px: u32, height_px: u32) -> Option<usize> {
        (width_px as usize)
            .checked_mul(height_px as usize)?
            .checked_mul(3)
    }

    /// Checked constructor: the buffer must hold exactly `width_px * height_px * 3` bytes.
    pub fn new(width_px: u32, height_px: u32, data: Vec<u8>) -> Result<Self, FrameError> {
        if width_px == 0 || height_px == 0 {
            return Err(FrameError::EmptyDimension {
                width_px,
                height_px,
            });
        }
        let expected = Self::byte_len(width_px, height_px).unwrap_or(usize::MAX);
        if data.len() != expected {
            return Err(FrameError::WrongLength {
                width_px,
                height_px,
                expected,
                actual: data.len(),
            });
        }
        Ok(Self {
            width_px,
            height_px,
            data,
        })
    }

    /// A frame filled with one colour.
    pub fn filled(width_px: u32, height_px: u32, rgb: [u8; 3]) -> Self {
        let n = (width_px as usize) * (height_px as usize);
        let mut data = Vec::with_capacity(n * 3);
        for _ in 0..n {
            data.extend_from_slice(&rgb);
        }
        Self {
            width_px,
            height_px,
            data,
        }
    }

    /// True when the buffer length matches the dimensions (a frame built with the struct
    /// literal may not).
    pub fn is_consistent(&self) -> bool {
        self.width_px > 0
            && self.height_px > 0
            && Self::byte_len(self.width_px, self.height_px) == Some(self.data.len())
    }

    /// The rgb triple at (col, row), or `None` when outside the frame or the buffer is short.
    pub fn pixel(&self, col: u32, row: u32) -> Option<[u8; 3]> {
        if col >= self.width_px || row >= self.height_px {
            return None;
        }
        let i = ((row as usize) * (self.width_px as usize) + col as usize) * 3;
        let px = self.data.get(i..i + 3)?;
        Some([px[0], px[1], px[2]])
    }
}

/// A frame with its capture time (µs, autopilot boot time basis) and its index in the source.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CapturedFrame {
    /// Index of the frame in its source (0-based, counts every frame the source produced).
    pub index: u64,
    /// Capture time in µs on the camera clock (before the configured camera–autopilot offset).
    pub capture_time_us: u64,
    /// The pixels.
    pub image: RgbFrame,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checked_constructor_rejects_wrong_length() {
        assert!(RgbFrame::new(4, 2, vec![0; 24]).is_ok());
        assert_eq!(
            RgbFrame::new(4, 2, vec![0; 23]),
            Err(FrameError::WrongLength {
                width_px: 4,
                height_px: 2,
                expected: 24,
                actual: 23
            })
        );
        assert!(matches!(
            RgbFrame::new(0, 2, vec![]),
            Err(FrameError::EmptyDimension { .. })
        ));
    }

    #[test]
    fn pixel_access_is_bounds_checked() {
        let mut f = RgbFrame::filled(3, 2, [1, 2, 3]);
        f.data[((3 + 2) * 3)..((3 + 2) * 3 + 3)].copy_from_slice(&[9, 8, 7]);
        assert_eq!(f.pixel(2, 1), Some([9, 8, 7]));
        assert_eq!(f.pixel(0, 0), Some([1, 2, 3]));
        assert_eq!(f.pixel(3, 0), None);
        f.data.truncate(5);
        assert!(!f.is_consistent());
        assert_eq!(f.pixel(2, 1), None);
    }
}
