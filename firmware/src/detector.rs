//! The segmenter as the pipeline sees it: frame → [`SegmentationOutput`].
//!
//! [`TractDetector`] wraps the tract [`Segmenter`] (the `segment` module) with the model's
//! identity (first 4 bytes of the model file's sha256, as the SessionHeader carries it). Tests
//! and benchmarks inject other detectors (e.g. synthetic masks) through the same trait.

use crate::frame::RgbFrame;
use crate::segment::{SegmentError, SegmentationOutput, Segmenter, SegmenterConfig};
use sha2::{Digest, Sha256};
use std::path::Path;

/// Why a detector failed on one frame (the pipeline counts it and goes on).
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    /// The tract segmenter failed.
    #[error(transparent)]
    Segment(#[from] SegmentError),
    /// Any other detector's failure.
    #[error("detector: {0}")]
    Other(String),
}

/// Anything that segments a frame into background / conductor / spacer.
pub trait Detector: Send {
    /// Segment one frame.
    fn detect(&mut self, frame: &RgbFrame) -> Result<SegmentationOutput, DetectError>;
    /// Model identifier (first 4 bytes of the model's sha256, big-endian).
    fn model_id(&self) -> u32;
    /// Human-readable model version (≤ 24 bytes on the wire).
    fn model_version(&self) -> String;
}

impl<D: Detector + ?Sized> Detector for Box<D> {
    fn detect(&mut self, frame: &RgbFrame) -> Result<SegmentationOutput, DetectError> {
        (**self).detect(frame)
    }
    fn model_id(&self) -> u32 {
        (**self).model_id()
    }
    fn model_version(&self) -> String {
        (**self).model_version()
    }
}

/// Model identifier of a model file's bytes: the first 4 bytes of its sha256, big-endian.
pub fn model_id_of(bytes: &[u8]) -> u32 {
    let digest = Sha256::digest(bytes);
    u32::from_be_bytes([digest[0], digest[1], digest[2], digest[3]])
}

/// The tract segmenter with its model identity.
#[derive(Debug)]
pub struct TractDetector {
    segmenter: Segmenter,
    model_id: u32,
    version: String,
}

impl TractDetector {
    /// Load an ONNX model file.
    pub fn load(path: &Path, config: SegmenterConfig) -> Result<Self, DetectError> {
        let bytes = std::fs::read(path).map_err(|e| SegmentError::LoadModel {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        let segmenter = Segmenter::from_onnx_bytes(&bytes, config)?;
        let model_id = model_id_of(&bytes);
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "model".into());
        // Keep it within the wire limit: the stem, cut, plus the id.
        let mut version: String = stem.chars().filter(|c| c.is_ascii()).take(15).collect();
        version.push_str(&format!("@{model_id:08x}"));
        Ok(Self {
            segmenter,
            model_id,
            version,
        })
    }

    /// The wrapped segmenter.
    pub fn segmenter(&self) -> &Segmenter {
        &self.segmenter
    }
}

impl Detector for TractDetector {
    fn detect(&mut self, frame: &RgbFrame) -> Result<SegmentationOutput, DetectError> {
        Ok(self.segmenter.segment_frame(frame)?)
    }
    fn model_id(&self) -> u32 {
        self.model_id
    }
    fn model_version(&self) -> String {
        self.version.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_id_is_sha256_prefix() {
        // sha256("abc") = ba7816bf…
        assert_eq!(model_id_of(b"abc"), 0xba78_16bf);
    }
}
