//! [`Segmenter`]: the tract model, one optimized plan per tile size, and the tiled frame run.

use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use tract_onnx::prelude::*;

use super::config::SegmenterConfig;
use super::decode::{CellBuffers, write_tile};
use super::evidence::{EvidenceGates, has_conductor_evidence};
use super::tiling::{Tile, TileGrid};
use super::{NUM_CLASSES, SegmentError, SegmentationOutput};
use crate::frame::RgbFrame;

type Plan = Arc<TypedRunnableModel>;

/// A planned tile size: the runnable model and its output geometry.
#[derive(Clone)]
struct TilePlan {
    plan: Plan,
    out_w_cells: usize,
    out_h_cells: usize,
}

/// How a tile's pixels enter the network.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum InputForm {
    /// The model's own input: float32 `value / 255`.
    Float,
    /// An int8 model whose input QuantizeLinear maps every pixel value `v` to exactly
    /// `v + zero_point` (scale 1/255): the tile is written in that type and the QuantizeLinear
    /// is cut off, which saves the float tile and the quantization pass. Same result, bit for bit.
    Quantized { signed: bool, zero_point: i32 },
}

/// The spacer segmenter (see the [module docs](super)).
pub struct Segmenter {
    config: SegmenterConfig,
    model: InferenceModel,
    input: InputForm,
    stride: u32,
    plans: Mutex<HashMap<(u32, u32), TilePlan>>,
}

impl std::fmt::Debug for Segmenter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Segmenter")
            .field("config", &self.config)
            .field("stride", &self.stride)
            .finish_non_exhaustive()
    }
}

impl Segmenter {
    /// Loads an ONNX segmenter (fp32 or QOperator int8, input `[1, 3, H, W]` float32 RGB in
    /// [0, 1], output logits `[1, 3, H/s, W/s]`) and plans it for `config.tile_px` tiles.
    pub fn load(path: impl AsRef<Path>, config: SegmenterConfig) -> Result<Self, SegmentError> {
        let path = path.as_ref();
        config.validate()?;
        let model =
            tract_onnx::onnx()
                .model_for_path(path)
                .map_err(|e| SegmentError::LoadModel {
                    path: path.display().to_string(),
                    reason: format!("{e:#}"),
                })?;
        Self::from_model(model, config)
    }

    /// Like [`Segmenter::load`] from the bytes of an ONNX file.
    pub fn from_onnx_bytes(bytes: &[u8], config: SegmenterConfig) -> Result<Self, SegmentError> {
        config.validate()?;
        let model = tract_onnx::onnx()
            .model_for_read(&mut std::io::Cursor::new(bytes))
            .map_err(|e| SegmentError::LoadModel {
                path: "<bytes>".into(),
                reason: format!("{e:#}"),
            })?;
        Self::from_model(model, config)
    }

    fn from_model(model: InferenceModel, config: SegmenterConfig) -> Result<Self, SegmentError> {
        Self::from_model_with(model, config, true)
    }

    /// `quantized_entry`: cut off an int8 model's input QuantizeLinear where that is exact
    /// ([`InputForm::Quantized`]); false keeps the float entry (tests compare the two).
    fn from_model_with(
        model: InferenceModel,
        config: SegmenterConfig,
        quantized_entry: bool,
    ) -> Result<Self, SegmentError> {
        let tile = config.tile_px;
        let (model, input) = match quantized_entry.then(|| exact_input_quantizer(&model)) {
            Some(Some((outlet, form @ InputForm::Quantized { signed, .. }))) => {
                let cut = cut_input_at(model, outlet, signed).map_err(|e| SegmentError::Plan {
                    width_px: tile,
                    height_px: tile,
                    reason: format!("{e:#}"),
                })?;
                (cut, form)
            }
            _ => (model, InputForm::Float),
        };
        let mut seg = Self {
            config,
            model,
            input,
            stride: 1,
            plans: Mutex::new(HashMap::new()),
        };
        let first = seg.build_plan(tile, tile)?;
        seg.stride = tile / first.out_w_cells as u32;
        if seg.stride == 0 || 16 % seg.stride != 0 || first.out_h_cells as u32 * seg.stride != tile
        {
            return Err(SegmentError::OutputShape {
                shape: vec![1, NUM_CLASSES, first.out_h_cells, first.out_w_cells],
                width_px: tile,
                height_px: tile,
            });
        }
        seg.plans
            .lock()
            .map_err(|_| SegmentError::WorkerPanicked)?
            .insert((tile, tile), first);
        Ok(seg)
    }

    /// The configuration in use.
    pub fn config(&self) -> &SegmenterConfig {
        &self.config
    }

    /// Output stride of the model (input pixels per output cell along each axis).
    pub fn stride(&self) -> u32 {
        self.stride
    }

    fn build_plan(&self, w: u32, h: u32) -> Result<TilePlan, SegmentError> {
        let plan_err = |e: TractError| SegmentError::Plan {
            width_px: w,
            height_px: h,
            reason: format!("{e:#}"),
        };
        let typed = concrete_model(&self.model, w, h)
            .and_then(|m| m.into_optimized())
            .map_err(plan_err)?;
        let fact = typed.output_fact(0).map_err(plan_err)?;
        let shape: Vec<usize> = match fact.shape.as_concrete() {
            Some(s) => s.to_vec(),
            None => {
                return Err(SegmentError::OutputShape {
                    shape: vec![],
                    width_px: w,
                    height_px: h,
                });
            }
        };
        let ok = shape.len() == 4
            && shape[0] == 1
            && shape[1] == NUM_CLASSES
            && shape[2] > 0
            && shape[3] > 0
            && (w as usize).is_multiple_of(shape[3])
            && (h as usize).is_multiple_of(shape[2])
            && w as usize / shape[3] == h as usize / shape[2];
        if !ok {
            return Err(SegmentError::OutputShape {
                shape,
                width_px: w,
                height_px: h,
            });
        }
        let plan = typed.into_runnable().map_err(plan_err)?;
        Ok(TilePlan {
            plan,
            out_w_cells: shape[3],
            out_h_cells: shape[2],
        })
    }

    fn plan_for(&self, w: u32, h: u32) -> Result<TilePlan, SegmentError> {
        if let Some(p) = self
            .plans
            .lock()
            .map_err(|_| SegmentError::WorkerPanicked)?
            .get(&(w, h))
        {
            return Ok(p.clone());
        }
        let p = self.build_plan(w, h)?;
        if w as usize / p.out_w_cells != self.stride as usize {
            return Err(SegmentError::OutputShape {
                shape: vec![1, NUM_CLASSES, p.out_h_cells, p.out_w_cells],
                width_px: w,
                height_px: h,
            });
        }
        self.plans
            .lock()
            .map_err(|_| SegmentError::WorkerPanicked)?
            .insert((w, h), p.clone());
        Ok(p)
    }

    /// Segments a whole frame: tiles with overlap, conductor-guided skipping, inference on
    /// `config.threads` worker threads, decoding into a [`SegmentationOutput`].
    pub fn segment_frame(&self, frame: &RgbFrame) -> Result<SegmentationOutput, SegmentError> {
        if !frame.is_consistent() {
            return Err(SegmentError::BadFrame {
                width_px: frame.width_px,
                height_px: frame.height_px,
                expected: RgbFrame::byte_len(frame.width_px, frame.height_px).unwrap_or(0),
                actual: frame.data.len(),
            });
        }
        let cfg = &self.config;
        let grid = TileGrid::new(
            frame.width_px,
            frame.height_px,
            cfg.tile_px,
            cfg.overlap_px,
            self.stride,
        );
        let tile_plan = self.plan_for(grid.tile_w_px, grid.tile_h_px)?;
        let gates = EvidenceGates {
            contrast: cfg.evidence_contrast,
            offset_px: cfg.evidence_offset_px,
            min_pixels: cfg.evidence_min_pixels,
            step_px: cfg.evidence_step_px,
        };
        let to_run: Vec<Tile> = grid
            .tiles
            .iter()
            .copied()
            .filter(|t| {
                !cfg.skip_empty_tiles
                    || has_conductor_evidence(
                        frame,
                        t.x_px,
                        t.y_px,
                        grid.tile_w_px,
                        grid.tile_h_px,
                        &gates,
                    )
            })
            .collect();
        let n_cells = grid.out_width as usize * grid.out_height as usize;
        let buffers = Mutex::new((vec![0u8; n_cells], vec![0u8; n_cells], vec![0u8; n_cells]));
        let next = AtomicUsize::new(0);
        let worker = || -> Result<(), SegmentError> {
            let mut state = tile_plan
                .plan
                .spawn()
                .map_err(|e| SegmentError::Inference {
                    x_px: 0,
                    y_px: 0,
                    reason: format!("{e:#}"),
                })?;
            loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some(tile) = to_run.get(k) else {
                    return Ok(());
                };
                let input = tile_input(frame, tile, grid.tile_w_px, grid.tile_h_px, self.input);
                let infer_err = |e: TractError| SegmentError::Inference {
                    x_px: tile.x_px,
                    y_px: tile.y_px,
                    reason: format!("{e:#}"),
                };
                let outputs = state.run(tvec!(input.into())).map_err(infer_err)?;
                let logits = outputs[0].to_plain_array_view::<f32>().map_err(infer_err)?;
                let logits = logits.as_slice().ok_or_else(|| SegmentError::Inference {
                    x_px: tile.x_px,
                    y_px: tile.y_px,
                    reason: "non-contiguous output".into(),
                })?;
                let mut guard = buffers.lock().map_err(|_| SegmentError::WorkerPanicked)?;
                let (classes, spacer_prob, conductor_prob) = &mut *guard;
                write_tile(
                    logits,
                    tile_plan.out_w_cells,
                    tile_plan.out_h_cells,
                    tile,
                    self.stride,
                    grid.out_width as usize,
                    &mut CellBuffers {
                        classes,
                        spacer_prob,
                        conductor_prob,
                    },
                );
            }
        };
        let threads = cfg.threads.min(to_run.len()).max(1);
        if threads == 1 {
            worker()?;
        } else {
            std::thread::scope(|s| -> Result<(), SegmentError> {
                let handles: Vec<_> = (0..threads).map(|_| s.spawn(worker)).collect();
                for h in handles {
                    h.join().map_err(|_| SegmentError::WorkerPanicked)??;
                }
                Ok(())
            })?;
        }
        let (classes, spacer_prob, conductor_prob) = buffers
            .into_inner()
            .map_err(|_| SegmentError::WorkerPanicked)?;
        Ok(SegmentationOutput {
            width_px: frame.width_px,
            height_px: frame.height_px,
            stride: self.stride,
            out_width: grid.out_width,
            out_height: grid.out_height,
            classes,
            spacer_prob,
            conductor_prob,
            tiles_run: to_run.len() as u32,
            tiles_skipped: (grid.tiles.len() - to_run.len()) as u32,
        })
    }
}

/// The model with every shape fact it declared dropped and a concrete `[1, 3, h, w]` input:
/// onnxruntime's quantizer writes intermediate shapes with a symbolic batch `n`, which tract
/// would otherwise refuse to unify with the concrete batch of 1. The input keeps its datum type
/// where the model states one (float32 otherwise).
pub fn concrete_model(model: &InferenceModel, w: u32, h: u32) -> TractResult<InferenceModel> {
    use tract_onnx::tract_hir::infer::Factoid;
    let dt = model
        .input_fact(0)?
        .datum_type
        .concretize()
        .unwrap_or_else(f32::datum_type);
    let mut m = model.clone();
    for id in 0..m.nodes().len() {
        for slot in 0..m.nodes()[id].outputs.len() {
            m.set_outlet_fact(OutletId::new(id, slot), InferenceFact::default())?;
        }
    }
    m.with_input_fact(
        0,
        InferenceFact::dt_shape(dt, [1, 3, h as usize, w as usize]),
    )
}

/// The model's input QuantizeLinear, when it maps every u8 pixel value `v` (fed as `v / 255`)
/// to exactly `v + zero_point` under both roundings in use (onnxruntime divides by the scale,
/// tract multiplies by its reciprocal), with no saturation: its output outlet and the form.
fn exact_input_quantizer(model: &InferenceModel) -> Option<(OutletId, InputForm)> {
    use tract_onnx::tract_core::ops::konst::Const;
    let input = *model.input_outlets().ok()?.first()?;
    let [inlet] = model.outlet_successors(input) else {
        return None;
    };
    let q = model.node(inlet.node);
    if q.op.name().as_ref() != "QuantizeLinear" || inlet.slot != 0 || q.inputs.len() != 3 {
        return None;
    }
    let konst = |o: OutletId| model.node(o.node).op_as::<Const>().map(|c| c.val().clone());
    let scale = konst(q.inputs[1])?.cast_to_scalar::<f32>().ok()?;
    let zp = konst(q.inputs[2])?;
    let (signed, zero_point, lo, hi) = if zp.datum_type() == i8::datum_type() {
        (true, zp.cast_to_scalar::<i32>().ok()?, -128, 127)
    } else if zp.datum_type() == u8::datum_type() {
        (false, zp.cast_to_scalar::<i32>().ok()?, 0, 255)
    } else {
        return None;
    };
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    let exact = (0..=255u8).all(|v| {
        let x = f32::from(v) / 255.0;
        let want = i32::from(v) + zero_point;
        (lo..=hi).contains(&want)
            && [x / scale, x * (1.0 / scale)]
                .iter()
                .all(|q| q.round_ties_even() as i32 + zero_point == want)
    });
    exact.then_some((
        OutletId::new(q.id, 0),
        InputForm::Quantized { signed, zero_point },
    ))
}

/// `model` with `outlet` as its input (a Source of the quantized type) and what fed it gone.
fn cut_input_at(
    mut model: InferenceModel,
    outlet: OutletId,
    signed: bool,
) -> TractResult<InferenceModel> {
    let dt = if signed {
        i8::datum_type()
    } else {
        u8::datum_type()
    };
    model.set_input_outlets(&[outlet])?;
    model.set_outlet_fact(outlet, InferenceFact::dt(dt))?;
    // Compaction drops the float Source and the quantizer's constants and turns the
    // QuantizeLinear, now an input, into a Source.
    model.compact()?;
    Ok(model)
}

/// The network input for one tile in the model's input form, pixels past the frame edge
/// replicated from the nearest edge pixel (exactly what training does at borders).
fn tile_input(frame: &RgbFrame, tile: &Tile, w: u32, h: u32, form: InputForm) -> Tensor {
    match form {
        InputForm::Float => fill_tile(frame, tile, w, h, |v| f32::from(v) / 255.0),
        InputForm::Quantized {
            signed: true,
            zero_point,
        } => fill_tile(frame, tile, w, h, |v| (i32::from(v) + zero_point) as i8),
        InputForm::Quantized {
            signed: false,
            zero_point,
        } => fill_tile(frame, tile, w, h, |v| (i32::from(v) + zero_point) as u8),
    }
}

/// NCHW `[1, 3, h, w]` tile of `map(pixel value)`.
fn fill_tile<T: Datum + Copy + Default>(
    frame: &RgbFrame,
    tile: &Tile,
    w: u32,
    h: u32,
    map: impl Fn(u8) -> T,
) -> Tensor {
    let (w, h) = (w as usize, h as usize);
    let mut arr = tract_ndarray::Array4::<T>::default((1, 3, h, w));
    let fw = frame.width_px as usize;
    let fh = frame.height_px as usize;
    if let Some(buf) = arr.as_slice_mut() {
        let plane = w * h;
        for ty in 0..h {
            let y = (tile.y_px as usize + ty).min(fh - 1);
            for tx in 0..w {
                let x = (tile.x_px as usize + tx).min(fw - 1);
                let i = (y * fw + x) * 3;
                if let Some(px) = frame.data.get(i..i + 3) {
                    let o = ty * w + tx;
                    buf[o] = map(px[0]);
                    buf[plane + o] = map(px[1]);
                    buf[2 * plane + o] = map(px[2]);
                }
            }
        }
    }
    arr.into_tensor()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn models() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
    }

    fn load(name: &str, quantized_entry: bool) -> Segmenter {
        let cfg = SegmenterConfig::every_tile(256, 1);
        let model = tract_onnx::onnx()
            .model_for_path(models().join(name))
            .unwrap();
        Segmenter::from_model_with(model, cfg, quantized_entry).unwrap()
    }

    fn fixture(name: &str) -> RgbFrame {
        let img = image::open(models().join(format!("fixtures/{name}.png")))
            .unwrap()
            .to_rgb8();
        let (w, h) = img.dimensions();
        RgbFrame::new(w, h, img.into_raw()).unwrap()
    }

    #[test]
    fn int8_model_takes_its_pixels_quantized_with_the_same_result() {
        let cut = load("spacer-seg-int8.onnx", true);
        let float = load("spacer-seg-int8.onnx", false);
        assert_eq!(
            cut.input,
            InputForm::Quantized {
                signed: true,
                zero_point: -128
            }
        );
        assert_eq!(float.input, InputForm::Float);
        for name in ["tile00", "tile01"] {
            // 256² fixture tiles, plus a frame that needs edge replication.
            let f = fixture(name);
            let a = cut.segment_frame(&f).unwrap();
            let b = float.segment_frame(&f).unwrap();
            assert_eq!(a.classes, b.classes, "{name}");
            assert_eq!(a.spacer_prob, b.spacer_prob, "{name}");
            assert_eq!(a.conductor_prob, b.conductor_prob, "{name}");
            let small = RgbFrame::new(200, 150, f.data[..200 * 150 * 3].to_vec()).unwrap();
            let a = cut.segment_frame(&small).unwrap();
            let b = float.segment_frame(&small).unwrap();
            assert_eq!(a.classes, b.classes, "{name} (200×150)");
            assert_eq!(a.spacer_prob, b.spacer_prob, "{name} (200×150)");
        }
    }

    #[test]
    fn an_input_quantizer_that_is_not_exact_stays() {
        use tract_onnx::tract_core::ops::konst::Const;
        let mut model = tract_onnx::onnx()
            .model_for_path(models().join("spacer-seg-int8.onnx"))
            .unwrap();
        assert!(exact_input_quantizer(&model).is_some());
        let input = model.input_outlets().unwrap()[0];
        let q = model.outlet_successors(input)[0].node;
        let scale = model.node(q).inputs[1].node;
        // 1/254: pixel 255 would quantize to 256 − 128, past i8.
        model.node_mut(scale).op = Box::new(Const::new(tensor0(1.0f32 / 254.0).into()).unwrap());
        assert_eq!(exact_input_quantizer(&model), None);
        model.node_mut(scale).op = Box::new(Const::new(tensor0(1.0f32 / 255.0).into()).unwrap());
        assert!(exact_input_quantizer(&model).is_some());
    }

    #[test]
    fn fp32_model_keeps_its_float_input() {
        assert_eq!(load("spacer-seg-fp32.onnx", true).input, InputForm::Float);
    }
}
