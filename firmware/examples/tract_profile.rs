//! Where tract spends its time on one tile: the optimized plan of a segmenter model is run a few
//! times on a synthetic square tile and each node is timed, then summed by operator and listed
//! with the kernel tract picked (a diagnostic; the benchmarks are `benches/segment.rs`).
//!
//! ```text
//! cargo run --release -p sagscope-firmware --example tract_profile -- models/spacer-seg-int8.onnx [side] [rounds]
//! ```
//!
//! `side` is the tile's edge in pixels (default 256), `rounds` how many runs are averaged (5).
//! This is how the SSE/AVX transition stall in tract-linalg's AVX2 int8 kernel was found
//! (`vendor/README.md`).

use sagscope_firmware::segment::runtime::concrete_model;
use std::collections::HashMap;
use std::time::Instant;
use tract_onnx::prelude::*;
use tract_onnx::tract_core::plan::{SimpleState, eval};

fn main() -> TractResult<()> {
    let mut args = std::env::args().skip(1);
    let Some(path) = args.next() else {
        eprintln!("usage: tract_profile MODEL.onnx [side=256] [rounds=5]");
        std::process::exit(2);
    };
    let side: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(256);
    let rounds: usize = args
        .next()
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(5)
        .max(1);

    // The plan `Segmenter` builds for a tile of this size.
    let model = tract_onnx::onnx().model_for_path(&path)?;
    let plan = concrete_model(&model, side as u32, side as u32)?
        .into_optimized()?
        .into_runnable()?;
    let input: Tensor =
        tract_ndarray::Array4::<f32>::from_shape_fn((1, 3, side, side), |(_, c, y, x)| {
            ((x * 7 + y * 13 + c * 29) % 255) as f32 / 255.0
        })
        .into();

    let mut per_node: HashMap<usize, f64> = HashMap::new();
    for _ in 0..rounds {
        let mut state = SimpleState::new(&plan)?;
        state.run_plan_with_eval(
            tvec!(input.clone().into()),
            |session, op_state, node, inputs| {
                let t0 = Instant::now();
                let out = eval(session, op_state, node, inputs);
                *per_node.entry(node.id).or_default() +=
                    t0.elapsed().as_secs_f64() * 1e3 / rounds as f64;
                out
            },
        )?;
    }

    let model = plan.model();
    let mut nodes: Vec<(usize, f64)> = per_node.into_iter().collect();
    nodes.sort_by(|a, b| b.1.total_cmp(&a.1));
    let total: f64 = nodes.iter().map(|n| n.1).sum();
    println!("{path}: {side}x{side} tile, mean of {rounds} runs, {total:.2} ms");
    let mut per_op: HashMap<String, f64> = HashMap::new();
    for (id, ms) in &nodes {
        *per_op
            .entry(model.node(*id).op().name().to_string())
            .or_default() += ms;
    }
    let mut ops: Vec<(String, f64)> = per_op.into_iter().collect();
    ops.sort_by(|a, b| b.1.total_cmp(&a.1));
    for (op, ms) in ops {
        println!("  {op:<24} {ms:8.2} ms");
    }
    println!("slowest nodes:");
    for (id, ms) in nodes.iter().take(15) {
        let node = model.node(*id);
        let info = node.op().info().unwrap_or_default().join(" | ");
        println!(
            "{id:5} {ms:8.3} ms  {} {}  [{info}]",
            node.op().name(),
            node.name
        );
    }
    Ok(())
}
