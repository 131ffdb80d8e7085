//! Segmenter speed: tract fp32 vs int8, one 256×256 tile and a full 3840×2160 frame (512-px
//! tiles, 32 px overlap, with and without conductor-guided skipping), 1 and 2 threads.
//!
//! `cargo bench -p sagscope-firmware --bench segment` prints a table. With onnxruntime numbers
//! from `training/bench_ort.py` in `models/bench_ort.json` they are printed side by side, and
//! with `SAGSEG_BENCH_MD=path` the table is also written there as markdown
//! (`training/bench.sh` does all of it and writes `models/bench.md`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use sagscope_firmware::frame::RgbFrame;
use sagscope_firmware::segment::synth::{SynthBundle, benchmark_frame, synthetic_frame};
use sagscope_firmware::segment::{Segmenter, SegmenterConfig};

fn models_dir() -> PathBuf {
    std::env::var_os("SAGSEG_MODELS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../models"))
}

fn median_ms(mut f: impl FnMut(), runs: usize) -> f64 {
    f(); // warm-up
    let mut v: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

struct Row {
    model: &'static str,
    case: String,
    threads: usize,
    tract_ms: f64,
    tiles: String,
}

fn ort_lookup(ort: &serde_json::Value, model: &str, case: &str, threads: usize) -> Option<f64> {
    ort.get(format!("{model}/{case}/{threads}"))?.as_f64()
}

/// `SAGSEG_BENCH_VARIANTS=DIR`: every `*.onnx` in DIR on one 256×256 tile, 1 thread, in
/// interleaved rounds (each round runs every model once, so load drifts hit all alike); the
/// median per model and its ratio to the `<tag>-fp32.onnx` of the same tag are printed
/// (`SAGSEG_BENCH_ROUNDS`, default 15).
fn bench_variants(dir: &Path, tile: &RgbFrame, rounds: usize) {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
                .collect()
        })
        .unwrap_or_default();
    paths.sort();
    let cfg = SegmenterConfig::every_tile(256, 1);
    let mut segs = Vec::new();
    for p in &paths {
        let name = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        match Segmenter::load(p, cfg.clone()) {
            Ok(s) => {
                s.segment_frame(tile).map(|_| ()).unwrap_or(());
                segs.push((name, s, Vec::new()));
            }
            Err(e) => eprintln!("{name}: {e}"),
        }
    }
    for _ in 0..rounds {
        for (_, seg, times) in &mut segs {
            let t = Instant::now();
            seg.segment_frame(tile).map(|_| ()).unwrap_or(());
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let rows: Vec<(String, f64)> = segs
        .into_iter()
        .map(|(n, _, mut t)| (n, med(&mut t)))
        .collect();
    println!("| variant | tract ms (tile256, 1 thread, median of {rounds}) | / fp32 of its net |");
    println!("| --- | --- | --- |");
    for (name, ms) in &rows {
        let tag = name.split('-').next().unwrap_or("");
        let base = rows
            .iter()
            .find(|(n, _)| *n == format!("{tag}-fp32"))
            .map(|r| r.1);
        let ratio = base.map_or("—".into(), |b| format!("{:.2}", ms / b));
        println!("| {name} | {ms:.2} | {ratio} |");
    }
}

fn main() {
    let dir = models_dir();
    let tile_frame: RgbFrame = synthetic_frame(
        256,
        256,
        &[SynthBundle {
            y0_px: 100.0,
            slope: 0.05,
            n_sub: 4,
            spacing_px: 22.0,
        }],
        1,
    );
    if let Some(vdir) = std::env::var_os("SAGSEG_BENCH_VARIANTS") {
        let rounds = std::env::var("SAGSEG_BENCH_ROUNDS")
            .ok()
            .and_then(|r| r.parse().ok())
            .unwrap_or(15);
        bench_variants(Path::new(&vdir), &tile_frame, rounds);
        return;
    }
    let full = benchmark_frame(2);
    let ort: serde_json::Value = std::fs::read_to_string(dir.join("bench_ort.json"))
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or(serde_json::Value::Null);
    let quick = std::env::var_os("SAGSEG_BENCH_QUICK").is_some();
    let runs_tile = if quick { 3 } else { 15 };
    let runs_full = if quick { 1 } else { 3 };
    let mut rows = Vec::new();
    for (model, file) in [
        ("fp32", "spacer-seg-fp32.onnx"),
        ("int8", "spacer-seg-int8.onnx"),
    ] {
        let path = dir.join(file);
        if !path.exists() {
            eprintln!("skipping {model}: {} not found", path.display());
            continue;
        }
        for threads in [1usize, 2] {
            let cfg = SegmenterConfig::every_tile(256, threads);
            let t = Instant::now();
            let seg = match Segmenter::load(&path, cfg) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("{model}: {e}");
                    continue;
                }
            };
            let load_ms = t.elapsed().as_secs_f64() * 1e3;
            let ms = median_ms(
                || {
                    seg.segment_frame(&tile_frame).map(|_| ()).unwrap_or(());
                },
                runs_tile,
            );
            rows.push(Row {
                model,
                case: "tile256".into(),
                threads,
                tract_ms: ms,
                tiles: format!("1 (load+plan {load_ms:.0} ms)"),
            });
            for skip in [false, true] {
                let cfg = SegmenterConfig {
                    tile_px: 512,
                    overlap_px: 32,
                    threads,
                    skip_empty_tiles: skip,
                    ..SegmenterConfig::default()
                };
                let Ok(seg) = Segmenter::load(&path, cfg) else {
                    continue;
                };
                let mut counts = (0, 0);
                let ms = median_ms(
                    || {
                        if let Ok(out) = seg.segment_frame(&full) {
                            counts = (out.tiles_run, out.tiles_skipped);
                        }
                    },
                    runs_full,
                );
                rows.push(Row {
                    model,
                    case: if skip {
                        "frame4k_skip".into()
                    } else {
                        "frame4k".into()
                    },
                    threads,
                    tract_ms: ms,
                    tiles: format!("{} run, {} skipped", counts.0, counts.1),
                });
            }
        }
    }
    let mut md = String::from(
        "| model | case | threads | tract ms | onnxruntime ms | tract / ort | tiles |\n| --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for r in &rows {
        let ort_case = r.case.as_str();
        let o = ort_lookup(&ort, r.model, ort_case, r.threads);
        let (os, ratio) = match o {
            Some(v) => (format!("{v:.1}"), format!("{:.2}", r.tract_ms / v)),
            None => ("—".into(), "—".into()),
        };
        md.push_str(&format!(
            "| {} | {} | {} | {:.1} | {} | {} | {} |\n",
            r.model, r.case, r.threads, r.tract_ms, os, ratio, r.tiles
        ));
    }
    println!("{md}");
    if let Some(p) = std::env::var_os("SAGSEG_BENCH_MD")
        && let Err(e) = std::fs::write(&p, &md)
    {
        eprintln!("cannot write {}: {e}", Path::new(&p).display());
    }
}
