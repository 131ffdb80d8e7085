//! Renderer benchmark: full 3840×2160 frames of the paper scenario, and 256² training tiles.

use criterion::{Criterion, criterion_group, criterion_main};
use sagscope_sim::flight::Trajectory;
use sagscope_sim::render::{RenderOptions, Viewport};
use sagscope_sim::scenario::Scenario;

fn bench(c: &mut Criterion) {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper.toml");
    let s = Scenario::load(&p).unwrap();
    let scene = sagscope_sim::cli::scene(&s).unwrap();
    let tr = Trajectory::new(scene.world(), &s.flight);
    let pose = tr
        .state(60.0)
        .camera_pose(&nalgebra::UnitQuaternion::identity());
    let opts = RenderOptions::default();
    let full = Viewport::full(scene.camera());
    let mut g = c.benchmark_group("render");
    g.sample_size(10);
    g.bench_function("frame_3840x2160", |b| {
        b.iter(|| scene.render(&pose, &opts, &full))
    });
    let tile = Viewport {
        x0: 1800,
        y0: 900,
        width: 256,
        height: 256,
    };
    g.bench_function("tile_256", |b| b.iter(|| scene.render(&pose, &opts, &tile)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
