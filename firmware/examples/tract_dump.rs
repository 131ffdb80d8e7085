//! Writes named tensors of a model as tract computes them on one image, for a layer-by-layer
//! comparison with onnxruntime (a diagnostic; `training/int8_layers.py` drives it).
//!
//! ```text
//! cargo run --release -p sagscope-firmware --example tract_dump -- MODEL.onnx IMAGE.png OUT_DIR NAME...
//! ```
//!
//! The image is fed as the segmenter feeds a tile (NCHW float32 RGB, `value / 255`); each `NAME`
//! is an ONNX tensor name, written to `OUT_DIR/NAME.bin` with `/` replaced by `_`: raw bytes for
//! 8-bit tensors, little-endian f32 otherwise. This is how the 0.5 % of argmax cells on which
//! tract and onnxruntime disagreed were traced to onnxruntime (`training/sagseg/quantize.py`).

use sagscope_firmware::segment::runtime::concrete_model;
use tract_onnx::prelude::*;

fn main() -> TractResult<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 {
        eprintln!("usage: tract_dump MODEL.onnx IMAGE.png OUT_DIR NAME...");
        std::process::exit(2);
    }
    let (path, png, out) = (&args[0], &args[1], &args[2]);
    let names = &args[3..];
    let img = image::open(png)
        .map_err(|e| anyhow::anyhow!("{png}: {e}"))?
        .to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    let raw = img.into_raw();
    let input: Tensor =
        tract_ndarray::Array4::<f32>::from_shape_fn((1, 3, h, w), |(_, c, y, x)| {
            f32::from(raw[(y * w + x) * 3 + c]) / 255.0
        })
        .into();

    let mut model = tract_onnx::onnx().model_for_path(path)?;
    let outlets = names
        .iter()
        .map(|n| {
            model
                .find_outlet_label(n)
                .ok_or_else(|| anyhow::anyhow!("{path}: no tensor named {n}"))
        })
        .collect::<TractResult<Vec<_>>>()?;
    model.select_output_outlets(&outlets)?;
    let plan = concrete_model(&model, w as u32, h as u32)?
        .into_optimized()?
        .into_runnable()?;
    let outs = plan.run(tvec!(input.into()))?;

    std::fs::create_dir_all(out)?;
    for (name, t) in names.iter().zip(outs.iter()) {
        let t = t.clone().into_tensor();
        let bytes: Vec<u8> = if t.datum_type().size_of() == 1 {
            t.as_bytes().to_vec()
        } else {
            t.cast_to::<f32>()?
                .to_plain_array_view::<f32>()?
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect()
        };
        let file = format!("{out}/{}.bin", name.replace('/', "_"));
        std::fs::write(&file, bytes)?;
        println!("{name}: {:?} {:?} -> {file}", t.datum_type(), t.shape());
    }
    Ok(())
}
