//! Renderer benchmark: full 3840×2160 frames of the paper scenario on one thread, the current renderer beside
//! the reference path (the per-pixel background and effects it replaced), and 256² training tiles.
//!
//! Prints a table: wall-clock and on-CPU time per frame (the thread's own CPU time from
//! `/proc/thread-self/schedstat`, so the number stays meaningful on a loaded machine) and frames/s from each.
//!
//! `cargo bench -p sagscope-sim` (release); `SAGSCOPE_BENCH_FRAMES=N` frames per row (default 5).

use std::time::Instant;

use sagscope_sim::flight::Trajectory;
use sagscope_sim::render::{CameraPose, RenderOptions, Scene, Viewport};
use sagscope_sim::scenario::Scenario;

/// This thread's on-CPU time, seconds, if the kernel reports it.
fn thread_cpu_s() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns / 1e9)
}

struct Row {
    name: String,
    wall_s: f64,
    cpu_s: Option<f64>,
}

fn time(name: &str, n: usize, mut f: impl FnMut()) -> Row {
    f(); // warm-up (noise table, page faults)
    let (w0, c0) = (Instant::now(), thread_cpu_s());
    for _ in 0..n {
        f();
    }
    let wall_s = w0.elapsed().as_secs_f64() / n as f64;
    let cpu_s = c0.zip(thread_cpu_s()).map(|(a, b)| (b - a) / n as f64);
    Row {
        name: name.to_string(),
        wall_s,
        cpu_s,
    }
}

fn poses(scene: &Scene, s: &Scenario) -> Vec<CameraPose> {
    let tr = Trajectory::new(scene.world(), &s.flight);
    [40.0, 60.0, 150.0, 300.0]
        .iter()
        .map(|t| {
            tr.state(*t)
                .camera_pose(&nalgebra::UnitQuaternion::identity())
        })
        .collect()
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return; // `cargo bench -- --list` and test harness probes
    }
    let frames: usize = std::env::var("SAGSCOPE_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5)
        .max(1);
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper.toml");
    let s = Scenario::load(&p).expect("paper scenario");
    let mut scene = sagscope_sim::cli::scene(&s).expect("paper scene");
    let poses = poses(&scene, &s);
    let opts = RenderOptions::default();
    let full = Viewport::full(scene.camera());
    let tile = Viewport {
        x0: 1800,
        y0: 900,
        width: 256,
        height: 256,
    };
    let mut rows = Vec::new();
    for (reference, label) in [(true, "reference"), (false, "current")] {
        scene.set_reference_path(reference);
        let mut k = 0;
        rows.push(time(&format!("frame 3840x2160, {label}"), frames, || {
            let v = scene.render(&poses[k % poses.len()], &opts, &full);
            std::hint::black_box(v);
            k += 1;
        }));
        rows.push(time(&format!("tile 256x256, {label}"), frames * 20, || {
            std::hint::black_box(scene.render(&poses[1], &opts, &tile));
        }));
    }
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "\nrenderer, paper scenario, 1 thread, {frames} frames per row; load average {}",
        load.split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    );
    println!(
        "{:<34} {:>10} {:>10} {:>12} {:>12}",
        "case", "wall ms", "cpu ms", "frames/s wall", "frames/s cpu"
    );
    for r in &rows {
        let cpu_ms = r
            .cpu_s
            .map_or("n/a".to_string(), |c| format!("{:.1}", c * 1e3));
        let cpu_fps = r
            .cpu_s
            .map_or("n/a".to_string(), |c| format!("{:.2}", 1.0 / c));
        println!(
            "{:<34} {:>10.1} {:>10} {:>12.2} {:>12}",
            r.name,
            r.wall_s * 1e3,
            cpu_ms,
            1.0 / r.wall_s,
            cpu_fps
        );
    }
    println!("target: ≥ 2 frames/s for a 3840x2160 frame on one core (issue 3)");
}
