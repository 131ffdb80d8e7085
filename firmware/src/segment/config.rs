//! Segmenter settings.

use super::SegmentError;

/// Tile sizes must be multiples of this (the network downsamples 16×).
pub const TILE_MULTIPLE_PX: u32 = 16;

/// How the segmenter cuts frames into tiles and which tiles it may skip.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmenterConfig {
    /// Edge of a square tile in input pixels (multiple of 16). Frames narrower or shorter than
    /// a tile use a smaller tile (rounded up to 16, padded by edge replication).
    pub tile_px: u32,
    /// Overlap between neighbouring tiles in input pixels (even, < tile_px / 2). Each output
    /// cell is taken from the tile where it lies furthest from that tile's border, so the net's
    /// border effects stay out of the result as long as the overlap covers them.
    pub overlap_px: u32,
    /// Worker threads; tiles are spread over them (each runs tract single-threaded).
    pub threads: usize,
    /// Skip tiles with no conductor evidence (see [`super::evidence`]).
    pub skip_empty_tiles: bool,
    /// Conductor evidence: a pixel counts when its luminance differs from the mean of its two
    /// neighbours `evidence_offset_px` away (vertically or horizontally) by at least this many
    /// grey levels (0–255) — the response of a thin dark or bright line.
    pub evidence_contrast: u8,
    /// Offset of the second difference, in pixels (about a conductor's width plus one).
    pub evidence_offset_px: u32,
    /// A tile runs when at least this many sampled pixels respond.
    pub evidence_min_pixels: u32,
    /// Sampling step of the evidence pass in pixels (rows and columns).
    pub evidence_step_px: u32,
}

impl Default for SegmenterConfig {
    fn default() -> Self {
        Self {
            tile_px: 512,
            overlap_px: 32,
            threads: 1,
            skip_empty_tiles: true,
            evidence_contrast: 10,
            evidence_offset_px: 3,
            evidence_min_pixels: 24,
            evidence_step_px: 2,
        }
    }
}

impl SegmenterConfig {
    /// Square tiles of `tile_px` without overlap, every tile run (no skipping), `threads`
    /// workers, the other settings default: one tile is one network run, as the fixture tests and
    /// the benchmarks want it.
    pub fn every_tile(tile_px: u32, threads: usize) -> Self {
        Self {
            tile_px,
            overlap_px: 0,
            threads,
            skip_empty_tiles: false,
            ..Self::default()
        }
    }

    /// Checks the settings; the segmenter refuses a config that fails.
    pub fn validate(&self) -> Result<(), SegmentError> {
        let err = |m: String| Err(SegmentError::Config(m));
        if self.tile_px == 0 || !self.tile_px.is_multiple_of(TILE_MULTIPLE_PX) {
            return err(format!(
                "tile_px {} must be a positive multiple of {TILE_MULTIPLE_PX}",
                self.tile_px
            ));
        }
        if self.tile_px > 8192 {
            return err(format!("tile_px {} is larger than 8192", self.tile_px));
        }
        if !self.overlap_px.is_multiple_of(2) || self.overlap_px * 2 >= self.tile_px {
            return err(format!(
                "overlap_px {} must be even and less than half of tile_px {}",
                self.overlap_px, self.tile_px
            ));
        }
        if self.threads == 0 || self.threads > 256 {
            return err(format!("threads {} must be in 1..=256", self.threads));
        }
        if self.evidence_step_px == 0 || self.evidence_offset_px == 0 {
            return err("evidence_step_px and evidence_offset_px must be positive".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_bad_values_are_refused() {
        assert!(SegmenterConfig::default().validate().is_ok());
        for bad in [
            SegmenterConfig {
                tile_px: 250,
                ..Default::default()
            },
            SegmenterConfig {
                tile_px: 0,
                ..Default::default()
            },
            SegmenterConfig {
                overlap_px: 31,
                ..Default::default()
            },
            SegmenterConfig {
                overlap_px: 256,
                ..Default::default()
            },
            SegmenterConfig {
                threads: 0,
                ..Default::default()
            },
            SegmenterConfig {
                evidence_step_px: 0,
                ..Default::default()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?} accepted");
        }
    }
}
