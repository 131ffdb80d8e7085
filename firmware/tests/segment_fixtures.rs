//! The committed model in tract against onnxruntime's stored output on the same tiles.
//!
//! `training/train.py` writes `models/fixtures/`: test tiles as PNG and onnxruntime's argmax
//! per tile (`tileNN.{int8,fp32}.argmax.u8`, row-major `[out_height][out_width]`), plus a
//! manifest with the sha256 of the models they were made with. This test runs the same tiles
//! through [`Segmenter`] (which does the input normalisation and decoding itself) and requires
//! ≥ 99.9 % argmax agreement, per model.

use std::path::{Path, PathBuf};

use sagscope_firmware::frame::RgbFrame;
use sagscope_firmware::segment::{Segmenter, SegmenterConfig};

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

fn load_png(path: &Path) -> RgbFrame {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    let (w, h) = img.dimensions();
    RgbFrame::new(w, h, img.into_raw()).unwrap()
}

fn tiles() -> Vec<(String, u32, u32)> {
    let text = std::fs::read_to_string(models().join("fixtures/manifest.json"))
        .expect("models/fixtures/manifest.json (written by training/train.py)");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["tiles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["name"].as_str().unwrap().to_string(),
                t["width_px"].as_u64().unwrap() as u32,
                t["height_px"].as_u64().unwrap() as u32,
            )
        })
        .collect()
}

fn agreement(model_file: &str, tag: &str) -> (usize, usize, u32) {
    let mut agree = 0usize;
    let mut total = 0usize;
    let mut spacer_cells = 0u32;
    for (name, w, h) in tiles() {
        assert_eq!(w, h, "fixture tiles are square");
        let cfg = SegmenterConfig::every_tile(w, 1);
        let seg = Segmenter::load(models().join(model_file), cfg).unwrap();
        let frame = load_png(&models().join(format!("fixtures/{name}.png")));
        let out = seg.segment_frame(&frame).unwrap();
        assert_eq!(out.tiles_run, 1);
        let expected =
            std::fs::read(models().join(format!("fixtures/{name}.{tag}.argmax.u8"))).unwrap();
        assert_eq!(expected.len(), out.classes.len(), "{name}: output size");
        agree += expected
            .iter()
            .zip(&out.classes)
            .filter(|(a, b)| a == b)
            .count();
        total += expected.len();
        spacer_cells += expected.iter().filter(|&&c| c == 2).count() as u32;
    }
    (agree, total, spacer_cells)
}

#[test]
fn int8_model_in_tract_matches_onnxruntime() {
    let (agree, total, spacer_cells) = agreement("spacer-seg-int8.onnx", "int8");
    let frac = agree as f64 / total as f64;
    eprintln!("int8 argmax agreement {frac:.5} ({agree}/{total}), {spacer_cells} spacer cells");
    assert!(
        total > 0 && spacer_cells > 0,
        "fixtures must contain spacers"
    );
    // Issue target: 99.9 %. Met: 100 % with the committed model (session 16: 65 536 of 65 536
    // cells). Until session 16 it was 99.51 %: onnxruntime's AVX2 u8 × s8 kernel saturated (the
    // reference, not tract, was off; the model now has s8 activations, see
    // `training/sagseg/quantize.py`) and its `WeightBiasQuantization` transformer quantized the
    // float depthwise convs (the reference sessions now run the graph as written,
    // `training/sagseg/evaluate.py`). What can still differ is the rounding of a requantization
    // (tract's Q0.31 fixed-point scale against onnxruntime's f32 one) on a near-tie output.
    assert!(
        frac >= 0.999,
        "argmax agreement {frac:.5} ({agree}/{total})"
    );
}

#[test]
fn fp32_model_in_tract_matches_onnxruntime() {
    let (agree, total, _) = agreement("spacer-seg-fp32.onnx", "fp32");
    let frac = agree as f64 / total as f64;
    eprintln!("fp32 argmax agreement {frac:.5} ({agree}/{total})");
    assert!(
        frac >= 0.999,
        "argmax agreement {frac:.5} ({agree}/{total})"
    );
}
