//! The spacer segmenter: a small int8 ONNX network run with tract over tiles of a frame.
//!
//! Pieces, in the order a frame goes through them:
//! - [`config`]: [`SegmenterConfig`] (tile size, overlap, threads, tile skipping gates);
//! - [`tiling`]: where the overlapping tiles sit and which output cells each tile owns;
//! - [`evidence`]: the cheap conductor-evidence pass that lets a tile be skipped;
//! - [`runtime`]: [`Segmenter`] loads the model, keeps one optimized tract plan per tile size,
//!   normalises the input exactly as training did (`rgb / 255`, NCHW float32) and runs tiles;
//! - [`synth`]: a deterministic synthetic frame for benchmarks and smoke tests;
//! - [`decode`]: logits → argmax class, spacer and conductor probabilities, written into the
//!   [`SegmentationOutput`] (contract 5).
//!
//! The network (`models/README.md`) outputs logits `[1, 3, H/2, W/2]` (background, conductor,
//! spacer), so the output stride is 2: output cell (col j, row i) covers input pixels
//! `[2j, 2j+2) × [2i, 2i+2)`.

pub mod config;
pub mod decode;
pub mod evidence;
pub mod runtime;
pub mod synth;
pub mod tiling;

pub use config::SegmenterConfig;
pub use runtime::Segmenter;

use thiserror::Error;

/// Class index of the background in [`SegmentationOutput::classes`].
pub const CLASS_BACKGROUND: u8 = 0;
/// Class index of a conductor.
pub const CLASS_CONDUCTOR: u8 = 1;
/// Class index of a spacer.
pub const CLASS_SPACER: u8 = 2;
/// Number of classes the network predicts.
pub const NUM_CLASSES: usize = 3;

/// The segmentation of one frame (contract 5).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SegmentationOutput {
    /// Width of the input frame in pixels.
    pub width_px: u32,
    /// Height of the input frame in pixels.
    pub height_px: u32,
    /// Output cell (col j, row i) covers input pixels `[stride*j, stride*j+stride) ×
    /// [stride*i, stride*i+stride)`; its centre is input pixel
    /// `(stride*j + (stride-1)/2, stride*i + (stride-1)/2)`.
    pub stride: u32,
    /// Output width in cells (`ceil(width_px / stride)`).
    pub out_width: u32,
    /// Output height in cells (`ceil(height_px / stride)`).
    pub out_height: u32,
    /// Row-major classes: 0 background, 1 conductor, 2 spacer.
    pub classes: Vec<u8>,
    /// Row-major `P(spacer) * 255`, rounded.
    pub spacer_prob: Vec<u8>,
    /// Row-major `P(conductor) * 255`, rounded: where a conductor's centre lies across its width
    /// ([`crate::conductors`]).
    pub conductor_prob: Vec<u8>,
    /// Tiles the network ran on.
    pub tiles_run: u32,
    /// Tiles skipped for lack of conductor evidence (their cells are background, probability 0).
    pub tiles_skipped: u32,
}

impl SegmentationOutput {
    /// An all-background segmentation of `out_width × out_height` cells at `stride` (one tile run): what a
    /// frame without anything looks like, and the canvas tests paint on.
    pub fn empty(out_width: u32, out_height: u32, stride: u32) -> Self {
        let n = out_width as usize * out_height as usize;
        Self {
            width_px: out_width * stride,
            height_px: out_height * stride,
            stride,
            out_width,
            out_height,
            classes: vec![CLASS_BACKGROUND; n],
            spacer_prob: vec![0; n],
            conductor_prob: vec![0; n],
            tiles_run: 1,
            tiles_skipped: 0,
        }
    }

    /// Row-major index of output cell (col, row), `None` outside.
    fn cell_index(&self, col: u32, row: u32) -> Option<usize> {
        (col < self.out_width && row < self.out_height)
            .then(|| row as usize * self.out_width as usize + col as usize)
    }

    /// Class of output cell (col, row), `None` outside.
    pub fn class_at(&self, col: u32, row: u32) -> Option<u8> {
        self.cell_index(col, row)
            .and_then(|k| self.classes.get(k).copied())
    }

    /// Spacer probability (0–255) of output cell (col, row), `None` outside.
    pub fn spacer_prob_at(&self, col: u32, row: u32) -> Option<u8> {
        self.cell_index(col, row)
            .and_then(|k| self.spacer_prob.get(k).copied())
    }

    /// Input-pixel coordinates of the centre of output cell (col, row).
    pub fn cell_centre_px(&self, col: u32, row: u32) -> (f64, f64) {
        let s = f64::from(self.stride);
        let half = (s - 1.0) / 2.0;
        (f64::from(col) * s + half, f64::from(row) * s + half)
    }
}

/// Why a model could not be loaded or a frame could not be segmented.
#[derive(Debug, Error)]
pub enum SegmentError {
    /// The model file could not be read or parsed.
    #[error("cannot load model {path}: {reason}")]
    LoadModel {
        /// The path given.
        path: String,
        /// tract's message.
        reason: String,
    },
    /// tract could not type, optimize or plan the model for a tile size.
    #[error("cannot plan the model for {width_px}x{height_px} tiles: {reason}")]
    Plan {
        /// Tile width.
        width_px: u32,
        /// Tile height.
        height_px: u32,
        /// tract's message.
        reason: String,
    },
    /// The model's output is not `[1, 3, H/s, W/s]` for an integer stride s.
    #[error("model output shape {shape:?} does not fit a {width_px}x{height_px} tile")]
    OutputShape {
        /// Shape reported by tract.
        shape: Vec<usize>,
        /// Tile width.
        width_px: u32,
        /// Tile height.
        height_px: u32,
    },
    /// Running a tile failed.
    #[error("inference failed on tile at ({x_px}, {y_px}): {reason}")]
    Inference {
        /// Tile origin column.
        x_px: u32,
        /// Tile origin row.
        y_px: u32,
        /// tract's message.
        reason: String,
    },
    /// The configuration is unusable.
    #[error("invalid segmenter config: {0}")]
    Config(String),
    /// The frame's buffer does not match its dimensions (or a dimension is zero).
    #[error("frame {width_px}x{height_px} has {actual} bytes, expected {expected}")]
    BadFrame {
        /// Frame width.
        width_px: u32,
        /// Frame height.
        height_px: u32,
        /// Bytes required.
        expected: usize,
        /// Bytes present.
        actual: usize,
    },
    /// A worker thread panicked (a bug in tract or here); reported rather than propagated.
    #[error("a segmentation worker thread panicked")]
    WorkerPanicked,
}
