//! Onboard pipeline benchmark (work in progress: spacer extraction only).
use criterion::{Criterion, criterion_group, criterion_main};
use sagscope_firmware::segment::SegmentationOutput;
use sagscope_firmware::spacers::{ExtractConfig, SpacerExtractor};

fn bench_extract(c: &mut Criterion) {
    let (w, h) = (1920u32, 1080u32);
    let mut classes = vec![0u8; (w * h) as usize];
    let mut probs = vec![0u8; (w * h) as usize];
    for row in [300u32, 320, 700, 720] {
        for j in 0..w {
            classes[(row * w + j) as usize] = 1;
        }
    }
    for k in 0..20u32 {
        let (cx, cy) = (90 + k * 90, 310 + (k % 2) * 400);
        for i in cy - 12..cy + 12 {
            for j in cx - 3..cx + 3 {
                classes[(i * w + j) as usize] = 2;
                probs[(i * w + j) as usize] = 230;
            }
        }
    }
    let seg = SegmentationOutput {
        width_px: 3840,
        height_px: 2160,
        stride: 2,
        out_width: w,
        out_height: h,
        classes,
        spacer_prob: probs,
        tiles_run: 1,
        tiles_skipped: 0,
    };
    let mut ex = SpacerExtractor::new(ExtractConfig::default());
    c.bench_function("extract_spacers_4k_stride2", |b| {
        b.iter(|| ex.extract(&seg).unwrap())
    });
}

criterion_group!(benches, bench_extract);
criterion_main!(benches);
