//! Frame sources behind one trait.
//!
//! - [`dir::DirSource`]: a directory of PNG/JPEG images listed in `frames.csv`
//!   (`file,capture_time_us`);
//! - [`video::RawVideoSource`]: raw rgb24 video on a byte stream (stdin from
//!   `ffmpeg -f rawvideo -pix_fmt rgb24 -`), size and frame rate given, capture time
//!   `t0 + k·1e6/fps`;
//! - [`ChannelSource`] and any other [`FrameSource`] implementation in process (the sim's
//!   renderer implements the trait; firmware does not depend on the sim).
//!
//! A source hands out `Some(Ok(frame))`, `Some(Err(e))` for a frame it could not produce (the
//! pipeline counts it and asks for the next one) and `None` at the end of the stream.

pub mod dir;
pub mod video;

use crate::frame::CapturedFrame;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::Duration;

/// Why one frame could not be produced. The source stays usable unless it then returns `None`.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// `frames.csv` line that does not parse.
    #[error("frames.csv line {line}: {reason}")]
    BadIndexLine {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// An image file that cannot be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// File.
        path: String,
        /// OS error.
        source: std::io::Error,
    },
    /// An image file that cannot be decoded (corrupt, truncated, unknown format).
    #[error("cannot decode {path}: {reason}")]
    Decode {
        /// File.
        path: String,
        /// Decoder message.
        reason: String,
    },
    /// The stream ended inside a frame.
    #[error("frame {index} truncated: {got} of {expected} bytes")]
    Truncated {
        /// Frame index.
        index: u64,
        /// Bytes read.
        got: usize,
        /// Bytes of a full frame.
        expected: usize,
    },
    /// Reading the stream failed.
    #[error("frame stream read failed: {0}")]
    Io(#[from] std::io::Error),
}

/// Anything that yields captured frames in capture order.
pub trait FrameSource: Send {
    /// The next frame, an error for a frame that could not be produced, or `None` at the end.
    fn next_frame(&mut self) -> Option<Result<CapturedFrame, SourceError>>;

    /// Short description for logs.
    fn describe(&self) -> String {
        "frame source".into()
    }
}

impl<S: FrameSource + ?Sized> FrameSource for Box<S> {
    fn next_frame(&mut self) -> Option<Result<CapturedFrame, SourceError>> {
        (**self).next_frame()
    }

    fn describe(&self) -> String {
        (**self).describe()
    }
}

/// An in-process source fed through a channel (the sender side is anyone's: a renderer, a
/// test). The stream ends when every sender is dropped.
#[derive(Debug)]
pub struct ChannelSource {
    rx: Receiver<CapturedFrame>,
    poll: Duration,
}

impl ChannelSource {
    /// A source reading `rx`.
    pub fn new(rx: Receiver<CapturedFrame>) -> Self {
        Self {
            rx,
            poll: Duration::from_millis(100),
        }
    }
}

impl FrameSource for ChannelSource {
    fn next_frame(&mut self) -> Option<Result<CapturedFrame, SourceError>> {
        loop {
            match self.rx.recv_timeout(self.poll) {
                Ok(f) => return Some(Ok(f)),
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => return None,
            }
        }
    }

    fn describe(&self) -> String {
        "in-process channel".into()
    }
}

/// A source over frames already in memory (tests, benchmarks).
#[derive(Debug)]
pub struct VecSource {
    frames: std::vec::IntoIter<CapturedFrame>,
}

impl VecSource {
    /// A source yielding `frames` in order.
    pub fn new(frames: Vec<CapturedFrame>) -> Self {
        Self {
            frames: frames.into_iter(),
        }
    }
}

impl FrameSource for VecSource {
    fn next_frame(&mut self) -> Option<Result<CapturedFrame, SourceError>> {
        self.frames.next().map(Ok)
    }

    fn describe(&self) -> String {
        "in-memory frames".into()
    }
}
