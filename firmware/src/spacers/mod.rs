//! Spacer instances from a [`SegmentationOutput`]: connected components of the spacer class,
//! the merge of one spacer's fragments, the split of touching instances, sub-pixel centroids, mask area, score, the paper's
//! false-detection filter and the 10 % border flag.
//!
//! Centroid: the paper takes the centre of gravity of the mask polygon (triangulated). For a
//! mask made of grid cells that is the mean of the cell centres ([`CentroidWeighting::Area`]).
//! The default, [`CentroidWeighting::Probability`], weights each cell by its `spacer_prob`
//! (a soft mask: an edge cell half covered by the spacer counts half), which gives sub-cell
//! precision on the segmenter's stride-2 grid; it equals the area centroid for a hard mask.
//! Cell (col j, row i) has its centre at input pixel `(s·j + (s−1)/2, s·i + (s−1)/2)` for
//! stride `s` (contract 5), so centroids are in input-frame (observed, distorted) pixels.
//!
//! False-detection filter (paper §4.1): keep a spacer only if at least `min_conductor_px`
//! conductor pixels (cells × s²) lie within `filter_radius_px` plus half the mask's larger
//! bounding-box side of its centroid. The paper's fixed radius suits spacers of one size; a
//! spacer clamps its conductors at its ends, so the conductors of a near (large) spacer lie
//! further from its centroid than a fixed radius reaches: on 800 training-cover sim tiles a fixed
//! 24 px disc dropped 56 of 193 correct detections (29 %, median area 2600 px); with the disc
//! grown by half the extent (and the 48 px / 32 px defaults) none. A detection with fewer conductor
//! pixels, down to `min_conductor_px_confirmed`, passes where the image's point symmetry confirms it
//! (the refinement below succeeds): a spacer whose conductors the net sees only in pieces (session 18:
//! held-out recall fp32 88.9 → 90.2 %, int8 86.9 → 87.6 %, false detections unchanged).
//!
//! With the frame at hand ([`SpacerExtractor::extract_with_image`]) every kept detection's centroid is
//! then moved to the image's centre of point symmetry ([`symmetry`]): 1.45 → 0.46 px median error on
//! the held-out tiles (`models/README.md`).

pub mod components;
pub mod support;
pub mod symmetry;

use crate::frame::RgbFrame;
use crate::segment::{CLASS_SPACER, SegmentationOutput};
pub use components::{Instance, Labeller, MergeConfig, SplitConfig};
use nalgebra::Vector2;
use serde::Deserialize;
pub use symmetry::SymmetryConfig;

/// How cells are weighted in the centroid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CentroidWeighting {
    /// Every mask cell counts the same: the paper's polygon centre of gravity.
    Area,
    /// Every mask cell counts `spacer_prob / 255` (soft area); the default.
    #[default]
    Probability,
}

/// Gates of spacer extraction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExtractConfig {
    /// Centroid weighting.
    pub weighting: CentroidWeighting,
    /// Drop masks smaller than this many input pixels (cells × stride²).
    pub min_area_px: u32,
    /// Radius of the conductor-support search around a centroid, input pixels (paper's R), to
    /// which half the mask's larger bounding-box side is added.
    pub filter_radius_px: f64,
    /// Conductor pixels needed within the radius (paper's n), input pixels (cells × stride²).
    pub min_conductor_px: u32,
    /// Fewer conductor pixels, down to this many, suffice where the symmetry refinement succeeds
    /// (with the frame and the refinement on; values above `min_conductor_px` act as it).
    pub min_conductor_px_confirmed: u32,
    /// Keep detections that fail the filter (flagged without conductor support) instead of
    /// dropping them.
    pub keep_unsupported: bool,
    /// Border fraction for the border flag (0.1 = the outer 10 % on every side).
    pub border_fraction: f64,
    /// Most components examined per frame; more are counted and ignored.
    pub max_components: usize,
    /// Touching-instance split.
    pub split: SplitConfig,
    /// Merge of the fragments of one spacer (before the split; a merged group is not split).
    pub merge: MergeConfig,
    /// Centroid refinement by the image's point symmetry (with the frame only).
    pub symmetry: SymmetryConfig,
}

impl Default for ExtractConfig {
    fn default() -> Self {
        Self {
            weighting: CentroidWeighting::Probability,
            min_area_px: 8,
            filter_radius_px: 48.0,
            min_conductor_px: 32,
            min_conductor_px_confirmed: 4,
            keep_unsupported: false,
            border_fraction: 0.1,
            max_components: 4096,
            split: SplitConfig::default(),
            merge: MergeConfig::default(),
            symmetry: SymmetryConfig::default(),
        }
    }
}

/// One spacer detection in input-frame pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct SpacerDetection {
    /// Sub-pixel centre (observed pixels; origin = centre of the top-left pixel): the symmetry centre
    /// where it was refined, else the mask centroid.
    pub centroid_px: Vector2<f64>,
    /// The mask's weighted centroid, before any refinement.
    pub mask_centroid_px: Vector2<f64>,
    /// `centroid_px` is the image's symmetry centre ([`symmetry::refine`]).
    pub refined: bool,
    /// Mask area in input pixels (cells × stride²).
    pub mask_area_px: u32,
    /// Mean `P(spacer)` over the mask, 0..=1.
    pub score: f64,
    /// Conductor pixels within the filter radius (cells × stride²).
    pub conductor_support_px: u32,
    /// The filter passed: at least `min_conductor_px` conductor pixels, or at least
    /// `min_conductor_px_confirmed` and a symmetry-refined centre.
    pub has_conductor_support: bool,
    /// The centroid lies in the border band.
    pub in_border: bool,
    /// The mask reaches the outermost cells of the frame: the frame may cut the spacer, whose centroid then
    /// lies inward of its centre (the symmetry refinement cannot see the part outside either).
    pub frame_cut: bool,
    /// The mask came out of a split of touching instances.
    pub split: bool,
}

/// Counts from one frame's extraction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ExtractStats {
    /// Connected components of the spacer class.
    pub components: u32,
    /// Components beyond `max_components`, ignored.
    pub components_ignored: u32,
    /// Extra instances produced by splitting touching components.
    pub split_extra: u32,
    /// Components merged into another one's instance (fragments of one spacer).
    pub merged: u32,
    /// Instances dropped for being smaller than `min_area_px`.
    pub too_small: u32,
    /// Instances that failed the conductor-support filter.
    pub unsupported: u32,
    /// Detections kept.
    pub kept: u32,
    /// Kept detections flagged in the border.
    pub border: u32,
    /// Kept detections whose mask reaches the frame's edge.
    pub frame_cut: u32,
    /// Kept detections whose centroid the image's symmetry refined.
    pub refined: u32,
}

/// Why a segmentation could not be used.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ExtractError {
    /// The grids' lengths do not match `out_width × out_height`, or the stride is zero.
    #[error(
        "segmentation grid {out_width}x{out_height} (stride {stride}) has {classes} classes and {probs} probabilities"
    )]
    InconsistentGrid {
        /// Output width.
        out_width: u32,
        /// Output height.
        out_height: u32,
        /// Stride.
        stride: u32,
        /// Length of `classes`.
        classes: usize,
        /// Length of `spacer_prob`.
        probs: usize,
    },
    /// The frame given for the refinement is not the one segmented.
    #[error("frame {frame_width}x{frame_height} is not the segmented {width}x{height}")]
    FrameMismatch {
        /// Frame width.
        frame_width: u32,
        /// Frame height.
        frame_height: u32,
        /// Segmented width.
        width: u32,
        /// Segmented height.
        height: u32,
    },
}

/// Spacer extraction with reusable scratch buffers.
#[derive(Debug, Default)]
pub struct SpacerExtractor {
    config: ExtractConfig,
    labeller: Labeller,
}

impl SpacerExtractor {
    /// An extractor with the given gates.
    pub fn new(config: ExtractConfig) -> Self {
        Self {
            config,
            labeller: Labeller::new(),
        }
    }

    /// The gates in use.
    pub fn config(&self) -> &ExtractConfig {
        &self.config
    }

    /// All spacer detections of one segmentation, sorted by descending score, at their mask centroids.
    pub fn extract(
        &mut self,
        seg: &SegmentationOutput,
    ) -> Result<(Vec<SpacerDetection>, ExtractStats), ExtractError> {
        self.extract_inner(seg, None)
    }

    /// [`Self::extract`], each kept detection's centre then refined by the point symmetry of `frame`
    /// (the segmented frame) when the config enables it.
    pub fn extract_with_image(
        &mut self,
        seg: &SegmentationOutput,
        frame: &RgbFrame,
    ) -> Result<(Vec<SpacerDetection>, ExtractStats), ExtractError> {
        if (frame.width_px, frame.height_px) != (seg.width_px, seg.height_px) {
            return Err(ExtractError::FrameMismatch {
                frame_width: frame.width_px,
                frame_height: frame.height_px,
                width: seg.width_px,
                height: seg.height_px,
            });
        }
        self.extract_inner(seg, Some(frame))
    }

    fn extract_inner(
        &mut self,
        seg: &SegmentationOutput,
        frame: Option<&RgbFrame>,
    ) -> Result<(Vec<SpacerDetection>, ExtractStats), ExtractError> {
        let (w, h) = (seg.out_width as usize, seg.out_height as usize);
        let n = w.checked_mul(h);
        if seg.stride == 0 || n != Some(seg.classes.len()) || n != Some(seg.spacer_prob.len()) {
            return Err(ExtractError::InconsistentGrid {
                out_width: seg.out_width,
                out_height: seg.out_height,
                stride: seg.stride,
                classes: seg.classes.len(),
                probs: seg.spacer_prob.len(),
            });
        }
        let mut stats = ExtractStats::default();
        let mut out = Vec::new();
        if w == 0 || h == 0 {
            return Ok((out, stats));
        }
        let config = self.config;
        let classes = &seg.classes;
        let (comps, overflow) =
            self.labeller
                .components(w, h, |i| classes[i] == CLASS_SPACER, config.max_components);
        stats.components = comps.len() as u32;
        stats.components_ignored = overflow as u32;
        let groups = components::merge_fragments(&comps, w, &config.merge);
        for group in groups {
            if let [_, _, ..] = group[..] {
                // A merge stands only where the image's point symmetry confirms the merged
                // instance's centre (the fragments' union is one spacer); otherwise (a spacer
                // joined with false spacer cells along its conductors, or no image) the
                // fragments go on alone.
                let cells: Vec<u32> = group
                    .iter()
                    .flat_map(|&k| comps[k].iter().copied())
                    .collect();
                let merged = Instance {
                    shares: vec![1.0; cells.len()],
                    cells,
                    split: false,
                };
                if let Outcome::Kept(d) = detect_instance(seg, frame, &merged, &config)
                    && d.refined
                    && d.has_conductor_support
                {
                    stats.merged += (group.len() - 1) as u32;
                    record(Outcome::Kept(d), &mut stats, &mut out);
                    continue;
                }
            }
            for &k in &group {
                let instances = components::split_component(comps[k], w, &config.split);
                stats.split_extra += instances.len().saturating_sub(1) as u32;
                for inst in instances {
                    record(
                        detect_instance(seg, frame, &inst, &config),
                        &mut stats,
                        &mut out,
                    );
                }
            }
        }
        out.sort_by(|a, b| b.score.total_cmp(&a.score));
        stats.kept = out.len() as u32;
        Ok((out, stats))
    }
}

/// What became of one instance.
enum Outcome {
    /// Smaller than `min_area_px`.
    TooSmall,
    /// Without conductor support, and `keep_unsupported` is off.
    Unsupported,
    /// A detection (flagged when unsupported).
    Kept(SpacerDetection),
}

/// One instance's detection: area, centroid, the conductor filter, the symmetry refinement.
fn detect_instance(
    seg: &SegmentationOutput,
    frame: Option<&RgbFrame>,
    inst: &Instance,
    config: &ExtractConfig,
) -> Outcome {
    let cell_area = f64::from(seg.stride) * f64::from(seg.stride);
    let cells_area: f64 = inst.shares.iter().map(|&s| f64::from(s)).sum();
    let area_px = (cells_area * cell_area).round().min(f64::from(u32::MAX)) as u32;
    if area_px < config.min_area_px {
        return Outcome::TooSmall;
    }
    let (mask_centroid_px, score) = centroid(seg, inst, config.weighting);
    let bbox = CellBox::of(seg, inst);
    let extent = bbox.map_or(0.0, |b| b.extent_px(seg.stride));
    let frame_cut = bbox.is_some_and(|b| b.reaches_edge(seg.out_width, seg.out_height));
    let radius_px = config.filter_radius_px + 0.5 * extent;
    let support_px = support::conductor_pixels_within(seg, &mask_centroid_px, radius_px);
    let strong = support_px >= config.min_conductor_px;
    let weak = support_px
        >= config
            .min_conductor_px_confirmed
            .min(config.min_conductor_px);
    if !weak && !config.keep_unsupported {
        return Outcome::Unsupported;
    }
    let symmetric =
        frame.and_then(|f| symmetry::refine(f, &mask_centroid_px, extent, &config.symmetry));
    let supported = strong || (weak && symmetric.is_some());
    if !supported && !config.keep_unsupported {
        return Outcome::Unsupported;
    }
    let centroid_px = symmetric.unwrap_or(mask_centroid_px);
    let in_border = support::in_border(
        &centroid_px,
        seg.width_px,
        seg.height_px,
        config.border_fraction,
    );
    Outcome::Kept(SpacerDetection {
        centroid_px,
        mask_centroid_px,
        refined: symmetric.is_some(),
        mask_area_px: area_px,
        score,
        conductor_support_px: support_px,
        has_conductor_support: supported,
        in_border,
        frame_cut,
        split: inst.split,
    })
}

/// Counts an outcome and keeps its detection.
fn record(outcome: Outcome, stats: &mut ExtractStats, out: &mut Vec<SpacerDetection>) {
    match outcome {
        Outcome::TooSmall => stats.too_small += 1,
        Outcome::Unsupported => stats.unsupported += 1,
        Outcome::Kept(d) => {
            stats.unsupported += u32::from(!d.has_conductor_support);
            stats.refined += u32::from(d.refined);
            stats.border += u32::from(d.in_border);
            stats.frame_cut += u32::from(d.frame_cut);
            out.push(d);
        }
    }
}

/// An instance's bounding box in output cells, inclusive: columns `c0..=c1`, rows `r0..=r1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct CellBox {
    c0: u32,
    c1: u32,
    r0: u32,
    r1: u32,
}

impl CellBox {
    /// The box of an instance's cells; `None` for an empty one.
    fn of(seg: &SegmentationOutput, inst: &Instance) -> Option<Self> {
        let w = seg.out_width.max(1);
        let mut b = Self {
            c0: u32::MAX,
            c1: 0,
            r0: u32::MAX,
            r1: 0,
        };
        for &c in &inst.cells {
            let (col, row) = (c % w, c / w);
            b.c0 = b.c0.min(col);
            b.c1 = b.c1.max(col);
            b.r0 = b.r0.min(row);
            b.r1 = b.r1.max(row);
        }
        (!inst.cells.is_empty()).then_some(b)
    }

    /// The larger side, input pixels (cells × stride).
    fn extent_px(&self, stride: u32) -> f64 {
        f64::from(stride) * f64::from(1 + (self.c1 - self.c0).max(self.r1 - self.r0))
    }

    /// The box reaches the outermost cells of a grid `out_width × out_height`.
    fn reaches_edge(&self, out_width: u32, out_height: u32) -> bool {
        self.c0 == 0 || self.r0 == 0 || self.c1 + 1 >= out_width || self.r1 + 1 >= out_height
    }
}

/// Weighted centroid (input pixels) and mean probability of an instance's cells (each cell
/// counted by its share).
fn centroid(
    seg: &SegmentationOutput,
    inst: &Instance,
    weighting: CentroidWeighting,
) -> (Vector2<f64>, f64) {
    let w = seg.out_width as usize;
    let (mut sw, mut sx, mut sy, mut sp, mut n) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (&c, &share) in inst.cells.iter().zip(&inst.shares) {
        let c = c as usize;
        let share = f64::from(share);
        let p = f64::from(seg.spacer_prob[c]) / 255.0;
        sp += share * p;
        n += share;
        let weight = share
            * match weighting {
                CentroidWeighting::Area => 1.0,
                // A spacer-class cell always has some probability; keep a floor so a cell the
                // network labelled spacer is never weightless.
                CentroidWeighting::Probability => p.max(1.0 / 255.0),
            };
        sw += weight;
        sx += weight * (c % w) as f64;
        sy += weight * (c / w) as f64;
    }
    let s = f64::from(seg.stride);
    let half = (s - 1.0) / 2.0;
    let (cx, cy) = if sw > 0.0 {
        (sx / sw, sy / sw)
    } else {
        (0.0, 0.0)
    };
    (Vector2::new(s * cx + half, s * cy + half), sp / n.max(1e-9))
}
