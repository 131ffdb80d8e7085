//! The committed int8 model on a rendered frame: detections against ground truth.
//!
//! `models/fixtures/frame00.png` is a 2048×1024 mosaic of held-out rendered tiles (test seeds and
//! background families never used in training), `frame00.truth.json` the centres of the spacers
//! that lie wholly inside the frame. The frame goes through the real tiling (256-px tiles, 32 px
//! overlap, so tile borders fall elsewhere than the mosaic seams) and conductor-guided skipping;
//! detections are the onboard's own (`SpacerExtractor` on `ExtractConfig::default()`: 8-connected
//! spacer components, the split of touching instances, P(spacer)-weighted centroid, the
//! conductor-support filter, and the centre refined by the frame's point symmetry).

use std::path::{Path, PathBuf};

use sagscope_firmware::frame::RgbFrame;
use sagscope_firmware::segment::{SegmentationOutput, Segmenter, SegmenterConfig};
use sagscope_firmware::spacers::{ExtractConfig, SpacerExtractor};

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

fn load_png(path: &Path) -> RgbFrame {
    let img = image::open(path).unwrap().to_rgb8();
    let (w, h) = img.dimensions();
    RgbFrame::new(w, h, img.into_raw()).unwrap()
}

fn frame() -> RgbFrame {
    load_png(&models().join("fixtures/frame00.png"))
}

/// Centres (input px) of the detections the onboard keeps: its own extractor on its defaults, with
/// the frame (symmetry-refined centres, as onboard) or without it (mask centroids).
fn detect(seg: &SegmentationOutput, frame: Option<&RgbFrame>) -> Vec<(f64, f64)> {
    let mut ex = SpacerExtractor::new(ExtractConfig::default());
    let (dets, _) = match frame {
        Some(f) => ex.extract_with_image(seg, f),
        None => ex.extract(seg),
    }
    .expect("a consistent segmentation grid");
    dets.iter()
        .map(|d| (d.centroid_px.x, d.centroid_px.y))
        .collect()
}

/// Recall and median error (px) of detections against the truth, matched within 8 px.
fn score(dets: &[(f64, f64)], truth: &[(f64, f64)]) -> (f64, f64) {
    let mut errors = Vec::new();
    let mut used = vec![false; dets.len()];
    for &(tx, ty) in truth {
        let best = dets
            .iter()
            .enumerate()
            .filter(|(j, _)| !used[*j])
            .map(|(j, &(x, y))| (j, (x - tx).hypot(y - ty)))
            .filter(|&(_, d)| d <= 8.0)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((j, d)) = best {
            used[j] = true;
            errors.push(d);
        }
    }
    let recall = errors.len() as f64 / truth.len() as f64;
    errors.sort_by(f64::total_cmp);
    let median = errors
        .get(errors.len() / 2)
        .copied()
        .unwrap_or(f64::INFINITY);
    (recall, median)
}

fn truth_json() -> serde_json::Value {
    let text = std::fs::read_to_string(models().join("fixtures/frame00.truth.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn truth() -> Vec<(f64, f64)> {
    let v = truth_json();
    v["spacers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| (s["x_px"].as_f64().unwrap(), s["y_px"].as_f64().unwrap()))
        .collect()
}

fn segment(skip: bool) -> SegmentationOutput {
    let cfg = SegmenterConfig {
        tile_px: 256,
        overlap_px: 32,
        threads: 2,
        skip_empty_tiles: skip,
        ..SegmenterConfig::default()
    };
    let seg = Segmenter::load(models().join("spacer-seg-int8.onnx"), cfg).unwrap();
    seg.segment_frame(&frame()).unwrap()
}

#[test]
fn detections_match_ground_truth() {
    let out = segment(true);
    assert_eq!(out.stride, 2);
    let spec = truth_json();
    let (w, h) = (
        spec["width_px"].as_u64().unwrap() as u32,
        spec["height_px"].as_u64().unwrap() as u32,
    );
    assert_eq!((out.out_width, out.out_height), (w / 2, h / 2));
    let truth = truth();
    assert!(truth.len() >= 5, "fixture has {} spacers", truth.len());
    let f = frame();
    let dets = detect(&out, Some(&f));
    let (recall, median) = score(&dets, &truth);
    let (mask_recall, mask_median) = score(&detect(&out, None), &truth);
    eprintln!(
        "truth {}, detections {}, recall {recall:.3}, median error {median:.3} px (mask centroids: \
         recall {mask_recall:.3}, {mask_median:.3} px), tiles run {} skipped {}",
        truth.len(),
        dets.len(),
        out.tiles_run,
        out.tiles_skipped
    );
    // Issue targets: recall >= 0.98, median <= 0.5 px. The committed model does NOT meet them:
    // measured on this frame (13 spacers) with the onboard's extractor: recall 0.846 (11 of 13),
    // median error 0.382 px with the symmetry-refined centres (session 14's model, and the same with
    // session 16's s8-activation quantization of it; mask centroids: 0.690 px), 90 detections kept (on
    // the 600-tile test set: int8 recall 86 %, median 0.49 px refined, 1.17 px mask, see
    // models/README.md). The session-10 model gave 10 of 13, 0.490 px refined and
    // 1.973 px mask, 119 kept; until session 8 this test had its own simpler detector (≥ 3 conductor
    // cells within 24 px, no split), which gave recall 0.615 and 0.875 px. Asserted just below the
    // measurement (recall: one spacer of slack, 10 of 13: the graph's float parts, the depthwise convs
    // and adds, may round differently in another CPU's kernels), so a regression of the model or of
    // the runtime (tiling, normalisation, decoding, extraction; a broken runtime gives recall near 0)
    // fails, and so does a refinement that stops paying. Session 17's fragment merge
    // (`spacers::MergeConfig`) keeps 79 detections instead of 90, recall and errors unchanged.
    assert!(recall >= 10.0 / 13.0 - 1e-9, "recall {recall}");
    assert!(median <= 0.6, "median centroid error {median} px");
    assert!(
        median < mask_median - 0.2,
        "refined {median} px vs mask {mask_median} px"
    );
    assert!(dets.len() <= 95, "{} detections kept", dets.len());
}

#[test]
fn skipping_tiles_loses_no_detection() {
    let with_skip = segment(true);
    let without = segment(false);
    assert_eq!(
        with_skip.tiles_run + with_skip.tiles_skipped,
        without.tiles_run
    );
    let f = frame();
    assert_eq!(detect(&with_skip, Some(&f)), detect(&without, Some(&f)));
}
